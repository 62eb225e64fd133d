"""Berkeley MHAD optical motion capture (``moc_sXX_aYY_rZZ.txt``) and skeleton BVH files.

Marker text: one frame per line, whitespace-separated: 43 markers x (x, y, z) in mm, then the
frame index and a Unix timestamp in seconds (131 columns). Capture runs at about 480 Hz; the
frame rate is estimated from the timestamps. Channel names are ``marker00_x ... marker42_z``.
The MHAD skeleton files (``skl_sXX_aYY_rZZ.bvh``) are ordinary BVH: :func:`read_mhad_skeleton`.
"""

from __future__ import annotations

import numpy as np

from ..errors import DataFormatError
from ._text import decode, load_text, numeric_table, split_lines
from .bvh import read_bvh
from .motion import FRAME_RATE_RANGE, Motion, check_channel_bound, checked_frame_rate, frame_rate_in_range

__all__ = ["read_mhad_markers", "parse_mhad_markers", "read_mhad_skeleton", "MHAD_MARKERS", "MHAD_FRAME_RATE"]

MHAD_MARKERS = 43
MHAD_FRAME_RATE = 480.0


def marker_channel_names(num_markers: int = MHAD_MARKERS) -> tuple[str, ...]:
    return tuple(f"marker{m:02d}_{ax}" for m in range(num_markers) for ax in "xyz")


def read_mhad_markers(path, *, frame_rate: float | None = None, num_markers: int = MHAD_MARKERS) -> Motion:
    """Read an MHAD optical-marker text file.

    Args:
        path: the ``.txt`` file.
        frame_rate: override; default ``(T - 1) / (last - first timestamp)`` (480 when ``T == 1``).
        num_markers: markers per frame (43).

    Returns:
        A :class:`Motion` with ``(T, 3 * num_markers)`` positions in mm, no skeleton;
        ``meta["frame_index"]`` ``(T,)`` int, ``meta["timestamps"]`` ``(T,)`` seconds and
        ``meta["occluded"]`` ``(T, num_markers)`` bool (markers written as ``0 0 0``).

    Raises:
        DataFormatError: ``"<path>:<line>: ..."`` for an empty file, a wrong column count, a
            non-numeric value, a non-integer frame index, a marker coordinate beyond
            ``MAX_ABS_VALUE`` (the message names the frame by the file's own frame-index column),
            timestamps that do not increase or that give a rate outside ``FRAME_RATE_RANGE``.
    """
    text, source = load_text(path)
    return parse_mhad_markers(text, source, frame_rate=frame_rate, num_markers=num_markers)


def parse_mhad_markers(text: str | bytes, source: str = "<mhad>", *, frame_rate: float | None = None,
                       num_markers: int = MHAD_MARKERS) -> Motion:
    """Parse MHAD marker text (see :func:`read_mhad_markers`)."""
    if frame_rate is not None:
        frame_rate = checked_frame_rate(frame_rate)
    width = 3 * num_markers + 2
    lines = split_lines(decode(text))
    rows: list[list[str]] = []
    row_lines: list[int] = []
    for lineno, line in enumerate(lines, start=1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != width:
            raise DataFormatError(f"{source}:{lineno}: expected {width} values ({num_markers} markers x 3, frame "
                                  f"index, timestamp), got {len(parts)}")
        rows.append(parts)
        row_lines.append(lineno)
    if not rows:
        raise DataFormatError(f"{source}:1: expected rows of {width} whitespace-separated numbers, the file is empty")
    data = numeric_table(rows, row_lines, source)
    index, stamps = data[:, -2], data[:, -1]
    bad = np.flatnonzero((index != np.round(index)) | (np.abs(index) > 2**53))
    if bad.size:
        raise DataFormatError(f"{source}:{row_lines[bad[0]]}: expected an integer frame index in column {width - 1}, "
                              f"got {rows[bad[0]][-2]!r}")
    # The frame as the file numbers it (its frame-index column, 0-based in MHAD), as AMC errors do.
    check_channel_bound(data[:, :-2], marker_channel_names(num_markers), source,
                        lambda t, c: (f"frame {int(index[t])}", row_lines[t]))
    steps = np.diff(stamps)
    if steps.size and not np.all(steps > 0):
        k = int(np.flatnonzero(~(steps > 0))[0]) + 1
        raise DataFormatError(f"{source}:{row_lines[k]}: expected timestamps to increase, got {rows[k][-1]} after "
                              f"{rows[k - 1][-1]}")
    if frame_rate is None:
        span = float(stamps[-1] - stamps[0])
        frame_rate = (len(rows) - 1) / span if len(rows) > 1 else MHAD_FRAME_RATE
        if not frame_rate_in_range(frame_rate):
            raise DataFormatError(f"{source}:{row_lines[-1]}: the timestamps (lines {row_lines[0]} to {row_lines[-1]}) "
                                  f"span {span:.6g} s for {len(rows)} frames, {frame_rate:.6g} fps; expected "
                                  f"{FRAME_RATE_RANGE[0]:g} to {FRAME_RATE_RANGE[1]:g} fps")
    markers = data[:, :-2].reshape(len(rows), num_markers, 3)
    # MHAD writes an occluded marker as (0, 0, 0).
    meta = {"format": "mhad", "units": "mm", "frame_index": index.astype(np.int64), "timestamps": stamps.copy(),
            "occluded": np.all(markers == 0.0, axis=-1)}
    return Motion(channels=data[:, :-2].copy(), channel_names=marker_channel_names(num_markers),
                  frame_rate=float(frame_rate), skeleton=None,
                  source=source if not source.startswith("<") else None, meta=meta)


def read_mhad_skeleton(path, **kwargs) -> Motion:
    """Read an MHAD skeleton BVH file (``skl_sXX_aYY_rZZ.bvh``, 480 Hz); see :func:`posehmm.data.bvh.read_bvh`."""
    motion = read_bvh(path, **kwargs)
    motion.meta["dataset"] = "berkeley_mhad"
    return motion
