"""Open any supported motion file: :func:`read_motion` picks the reader by extension and content.

The readers' shared text helpers live in :mod:`posehmm.data._text`; atomic file writes in
:mod:`posehmm._files`. Pure Python/NumPy.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

import numpy as np

from ..errors import DataFormatError
from ._text import decode
from .asf_amc import parse_asf, read_amc
from .bvh import parse_bvh, read_bvh
from .expmap import read_expmap
from .mhad import read_mhad_markers
from .motion import Motion
from .skeleton import AsfSkeleton, BvhSkeleton
from .writers import format_asf, format_bvh

__all__ = ["read_motion", "detect_format", "FORMATS", "skeleton_record", "skeleton_from_record"]

FORMATS = ("amc", "bvh", "expmap", "mhad")


def detect_format(path, head: str | None = None) -> str:
    """Format name (one of :data:`FORMATS`) of a motion file, from its extension and first line."""
    p = Path(path)
    ext = p.suffix.lower()
    if ext == ".amc":
        return "amc"
    if ext == ".bvh":
        return "bvh"
    if ext == ".asf":
        raise DataFormatError(f"{p}: an ASF file holds a skeleton, not motion; read an AMC file with --asf {p}")
    if head is None:
        with open(p, "rb") as f:
            head = decode(f.read(4096))
    first = next((ln.strip() for ln in head.split("\n") if ln.strip()), "")
    if first.upper().startswith("HIERARCHY"):
        return "bvh"
    if first.startswith(("#!OML", ":FULLY-SPECIFIED", ":DEGREES", ":RADIANS")):
        return "amc"
    if "," in first:
        return "expmap"
    if len(first.split()) > 3:
        return "mhad"
    raise DataFormatError(f"{p}:1: cannot tell the format (expected .amc, .bvh, comma-separated exp-map "
                          f"text or whitespace-separated MHAD marker text)")


def find_asf(amc_path) -> Path:
    """The ASF beside an AMC: ``NN.asf`` for ``NN_MM.amc``, else the only ``.asf`` in the folder."""
    p = Path(amc_path)
    subject = p.stem.split("_")[0]
    candidate = p.with_name(f"{subject}.asf")
    if candidate.is_file():
        return candidate
    others = sorted(p.parent.glob("*.asf"))
    if len(others) == 1:
        return others[0]
    tried = f"{candidate}" + (f" (and {len(others)} other .asf files there)" if others else "")
    raise DataFormatError(f"{p}: no skeleton found for this AMC (looked for {tried}); pass one with --asf FILE")


def read_motion(path, asf=None, *, frame_rate: float | None = None, format: str | None = None,
                allow_missing: bool = False):
    """Read a motion file of any supported format into a :class:`~posehmm.data.motion.Motion`.

    Args:
        path: ``.amc`` (needs an ASF: ``asf``, or ``NN.asf`` / the only ``.asf`` beside it),
            ``.bvh``, CMU exp-map text (comma-separated) or Berkeley MHAD marker text.
        asf: ASF path or :class:`~posehmm.data.skeleton.AsfSkeleton` for AMC files.
        frame_rate: override the format's frame rate (AMC and exp-map: 120; MHAD: from timestamps).
        format: force a format from :data:`FORMATS` instead of detecting it.
        allow_missing: read ``nan`` values as missing (NaN, counted in ``meta["missing"]``); AMC and BVH only.

    Raises:
        DataFormatError: malformed file (``path:line: ...``), unknown format, missing ASF, or
            ``allow_missing`` for an exp-map or MHAD file.
        OSError: the file cannot be opened.
    """
    if not Path(path).exists():
        raise FileNotFoundError(errno.ENOENT, os.strerror(errno.ENOENT), str(path))
    fmt = format or detect_format(path)
    if fmt not in FORMATS:
        raise DataFormatError(f"unknown motion format {fmt!r}; expected one of {', '.join(FORMATS)}")
    kwargs = {} if frame_rate is None else {"frame_rate": frame_rate}
    if allow_missing:
        if fmt not in ("amc", "bvh"):
            raise DataFormatError(f"{path}: missing values are only read from AMC and BVH files")
        kwargs["allow_missing"] = True
    if fmt == "amc":
        return read_amc(path, asf if asf is not None else find_asf(path), **kwargs)
    if asf is not None:
        raise DataFormatError(f"{path}: an ASF skeleton only applies to AMC files, this is {fmt}")
    if fmt == "bvh":
        return read_bvh(path, **kwargs)
    if fmt == "expmap":
        return read_expmap(path, **kwargs)
    return read_mhad_markers(path, **kwargs)


def skeleton_record(motion) -> dict | None:
    """The skeleton of ``motion`` as text (ASF, or a one-frame BVH), for storing with a model so that
    samples can be written as motion files; None without a skeleton."""
    sk = motion.skeleton
    if isinstance(sk, AsfSkeleton):
        return {"format": "asf", "text": format_asf(sk)}
    if isinstance(sk, BvhSkeleton):
        still = Motion(np.zeros((1, motion.num_channels)), motion.channel_names, motion.frame_rate, skeleton=sk)
        return {"format": "bvh", "text": format_bvh(still, sk)}
    return None


def skeleton_from_record(record):
    """The skeleton stored by :func:`skeleton_record` (None for anything else)."""
    if not isinstance(record, dict) or "text" not in record:
        return None
    if record.get("format") == "asf":
        return parse_asf(record["text"], source="<model skeleton>")
    if record.get("format") == "bvh":
        return parse_bvh(record["text"], source="<model skeleton>").skeleton
    return None
