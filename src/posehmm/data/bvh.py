"""BVH (Biovision hierarchy + motion) reader. Pure Python/NumPy.

Own parser rather than a PyPI one: ``bvh`` (0.3) keeps frames as strings behind per-value
lookups and has no kinematics, writer or line-numbered errors; ``bvhio`` (1.5) builds an
object per joint per frame on top of PyGLM. This parser is a small token-stream reader with
``path:line`` errors, any channel order, any rotation order, ``End Site`` blocks, and vectorised
frame parsing.

Channels become ``"<joint>_<dof>"`` with dofs ``tx ty tz rx ry rz`` (``Xposition`` -> ``tx``,
``Zrotation`` -> ``rz``) in file order; see :mod:`posehmm.data.skeleton` for the kinematics.
"""

from __future__ import annotations

import numpy as np

from ..errors import DataFormatError, InvalidValueError
from ._text import decode, load_text, parse_float, split_lines
from .motion import FRAME_RATE_RANGE, Motion, check_channel_bound, checked_frame_rate, frame_rate_in_range
from .skeleton import BVH_CHANNEL_TO_DOF, BvhJoint, BvhSkeleton

__all__ = ["read_bvh", "parse_bvh"]


def read_bvh(path, *, frame_rate: float | None = None, allow_missing: bool = False) -> Motion:
    """Read a BVH file.

    Args:
        path: the ``.bvh`` file.
        frame_rate: override the rate given by ``Frame Time``.
        allow_missing: read a ``nan`` channel value as a missing value (NaN, counted in
            ``meta["missing"]``) instead of refusing it; ``inf`` is still refused.

    Returns:
        A :class:`Motion` with ``(T, C)`` channel values (degrees, file length units), a
        :class:`~posehmm.data.skeleton.BvhSkeleton`, and ``meta["frame_time"]`` (and ``missing``).

    Raises:
        DataFormatError: ``"<path>:<line>: expected ..."`` for a missing ``HIERARCHY``/``MOTION``
            header, unbalanced braces, a bad ``OFFSET``/``CHANNELS`` line, a wrong number of values
            in a frame, a non-numeric value, a value or OFFSET beyond ``MAX_ABS_VALUE``, a frame
            rate outside ``FRAME_RATE_RANGE`` (both :mod:`posehmm.data.motion`), or fewer/more
            frames than ``Frames:`` says.
    """
    text, source = load_text(path)
    return parse_bvh(text, source, frame_rate=frame_rate, allow_missing=allow_missing)


def parse_bvh(text: str | bytes, source: str = "<bvh>", *, frame_rate: float | None = None,
              allow_missing: bool = False) -> Motion:
    """Parse BVH text (see :func:`read_bvh`; ``allow_missing`` reads ``nan`` channel values as NaN)."""
    lines = split_lines(decode(text))
    # Hierarchy: a stream of (token, line) up to MOTION.
    tokens: list[tuple[str, int]] = []
    motion_line = None
    for lineno, line in enumerate(lines, start=1):
        parts = line.replace("{", " { ").replace("}", " } ").split()
        if parts and parts[0].upper() == "MOTION":
            if len(parts) != 1:
                raise DataFormatError(f"{source}:{lineno}: expected 'MOTION' alone on its line")
            motion_line = lineno
            break
        tokens.extend((p, lineno) for p in parts)
    if not tokens or tokens[0][0].upper() != "HIERARCHY":
        where = tokens[0][1] if tokens else 1
        raise DataFormatError(f"{source}:{where}: expected 'HIERARCHY' at the start of a BVH file")
    joints = _parse_hierarchy(tokens, source)
    if motion_line is None:
        raise DataFormatError(f"{source}:{len(lines) + 1}: expected a 'MOTION' section after the hierarchy")
    try:
        skeleton = BvhSkeleton(joints=tuple(joints))
    except InvalidValueError as exc:
        raise DataFormatError(f"{source}: {exc}") from None
    num_channels = len(skeleton.channel_names)

    # MOTION header: "Frames: N" and "Frame Time: dt" (the first non-blank lines after MOTION).
    i = motion_line  # index of the line after MOTION
    header = []
    while i < len(lines) and len(header) < 2:
        if lines[i].strip():
            header.append((lines[i].strip(), i + 1))
        i += 1
    if len(header) < 2:
        raise DataFormatError(f"{source}:{len(lines) + 1}: expected 'Frames: N' and 'Frame Time: dt' after MOTION")
    (frames_text, frames_line), (time_text, time_line) = header
    key, _, value = frames_text.partition(":")
    if key.strip().lower() != "frames":
        raise DataFormatError(f"{source}:{frames_line}: expected 'Frames: N', got {frames_text[:40]!r}")
    value = value.strip()
    if not (value.isascii() and value.isdigit()):
        raise DataFormatError(f"{source}:{frames_line}: expected a whole number of frames, got {value[:40]!r}")
    num_frames = int(value)
    key, _, value = time_text.partition(":")
    if " ".join(key.lower().split()) != "frame time":
        raise DataFormatError(f"{source}:{time_line}: expected 'Frame Time: dt', got {time_text[:40]!r}")
    frame_time = parse_float(value.strip(), f"{source}:{time_line}", "a frame time in seconds")
    if frame_time <= 0:
        raise DataFormatError(f"{source}:{time_line}: expected a positive frame time, got {frame_time}")
    if frame_rate is None:
        frame_rate = 1.0 / frame_time
        if not frame_rate_in_range(frame_rate):
            raise DataFormatError(f"{source}:{time_line}: frame time {frame_time:.6g} s is {frame_rate:.6g} fps; "
                                  f"expected {FRAME_RATE_RANGE[0]:g} to {FRAME_RATE_RANGE[1]:g} fps")
    else:
        frame_rate = checked_frame_rate(frame_rate)

    rows: list[str] = []
    row_lines: list[int] = []
    for idx in range(i, len(lines)):
        s = lines[idx].strip()
        if not s:
            continue
        if len(rows) == num_frames:
            raise DataFormatError(f"{source}:{idx + 1}: expected {num_frames} frames as 'Frames:' says, found more")
        n_values = len(s.split())
        if n_values != num_channels:
            raise DataFormatError(f"{source}:{idx + 1}: expected {num_channels} channel values in frame "
                                  f"{len(rows) + 1}, got {n_values}")
        rows.append(s)
        row_lines.append(idx + 1)
    if len(rows) != num_frames:
        raise DataFormatError(f"{source}:{len(lines) + 1}: expected {num_frames} frames as 'Frames:' says, got "
                              f"{len(rows)} (truncated file?)")
    try:
        data = np.array(" ".join(rows).split(), dtype=np.float64)
        ok = not (np.isinf(data) if allow_missing else ~np.isfinite(data)).any()
    except ValueError:
        ok = False
    if not ok:
        for row, lineno in zip(rows, row_lines):
            for k, tok in enumerate(row.split()):
                parse_float(tok, f"{source}:{lineno}", f"a number for channel {skeleton.channel_names[k]}",
                            allow_nan=allow_missing)
        raise DataFormatError(f"{source}: could not read the channel values")  # pragma: no cover
    data = data.reshape(num_frames, num_channels)
    check_channel_bound(data, skeleton.channel_names, source, lambda t, c: (f"frame {t + 1}", row_lines[t]))
    meta = {"format": "bvh", "angle_unit": "deg", "frame_time": frame_time}
    if allow_missing:
        meta["missing"] = int(np.isnan(data).sum())
    return Motion(channels=data, channel_names=skeleton.channel_names, frame_rate=float(frame_rate),
                  skeleton=skeleton, source=source if not source.startswith("<") else None, meta=meta)


def _parse_hierarchy(tokens: list[tuple[str, int]], source: str) -> list[BvhJoint]:
    """Iterative recursive-descent over ROOT/JOINT/End Site blocks (no recursion-depth limit)."""
    pos = 1
    n = len(tokens)

    def peek() -> tuple[str, int]:
        if pos >= n:
            last = tokens[-1][1] if tokens else 1
            raise DataFormatError(f"{source}:{last}: the hierarchy ends early (expected more, e.g. '}}' or 'MOTION')")
        return tokens[pos]

    def take(expected: str | None = None) -> tuple[str, int]:
        nonlocal pos
        tok = peek()
        if expected is not None and tok[0].upper() != expected.upper():
            raise DataFormatError(f"{source}:{tok[1]}: expected {expected!r}, got {tok[0][:40]!r}")
        pos += 1
        return tok

    def line_rest(lineno: int) -> list[str]:
        nonlocal pos
        out = []
        while pos < n and tokens[pos][1] == lineno and tokens[pos][0] not in ("{", "}"):
            out.append(tokens[pos][0])
            pos += 1
        return out

    joints: list[BvhJoint] = []
    # Each open block on the stack: [joint index, saw OFFSET, is end site, line of the opening keyword].
    tok, line = take()
    if tok.upper() != "ROOT":
        raise DataFormatError(f"{source}:{line}: expected 'ROOT <name>' after HIERARCHY, got {tok[:40]!r}")
    stack: list[dict] = []

    def open_block(kind: str, line: int, parent: int) -> None:
        if kind == "END":
            take("Site")
            name = f"{joints[parent].name}_end"
            k = 1
            existing = {j.name for j in joints}
            while name in existing:
                k += 1
                name = f"{joints[parent].name}_end{k}"
        else:
            rest = line_rest(line)
            if not rest:
                raise DataFormatError(f"{source}:{line}: expected a joint name after {kind}")
            name = " ".join(rest)
        take("{")
        stack.append({"name": name, "parent": parent, "offset": None, "dofs": (), "end": kind == "END",
                      "line": line, "index": None, "channels_seen": False})

    def commit(block: dict) -> int:
        if block["index"] is None:
            if block["offset"] is None:
                raise DataFormatError(f"{source}:{block['line']}: {block['name']!r} has no OFFSET line")
            try:
                joints.append(BvhJoint(name=block["name"], parent=block["parent"], offset=block["offset"],
                                       dofs=block["dofs"], end_site=block["end"]))
            except InvalidValueError as exc:
                raise DataFormatError(f"{source}:{block['line']}: {exc}") from None
            block["index"] = len(joints) - 1
        return block["index"]

    open_block("ROOT", line, -1)
    while stack:
        block = stack[-1]
        tok, line = take()
        key = tok.upper()
        if key == "OFFSET":
            if block["offset"] is not None or block["index"] is not None:
                raise DataFormatError(f"{source}:{line}: OFFSET must come once, before child joints")
            vals = line_rest(line)
            if len(vals) != 3:
                raise DataFormatError(f"{source}:{line}: expected 3 numbers after OFFSET, got {len(vals)}")
            block["offset"] = tuple(parse_float(v, f"{source}:{line}", "an OFFSET number", bounded=True)
                                    for v in vals)
        elif key == "CHANNELS":
            if block["end"]:
                raise DataFormatError(f"{source}:{line}: an End Site cannot have CHANNELS")
            if block["channels_seen"] or block["index"] is not None:
                raise DataFormatError(f"{source}:{line}: CHANNELS must come once, before child joints")
            vals = line_rest(line)
            if not vals or not (vals[0].isascii() and vals[0].isdigit()):
                raise DataFormatError(f"{source}:{line}: expected 'CHANNELS N name...'")
            count = int(vals[0])
            if count != len(vals) - 1:
                raise DataFormatError(f"{source}:{line}: CHANNELS says {count} but lists {len(vals) - 1} names")
            dofs = []
            for v in vals[1:]:
                dof = BVH_CHANNEL_TO_DOF.get(v.lower())
                if dof is None:
                    raise DataFormatError(f"{source}:{line}: unknown channel {v[:40]!r} (expected X/Y/Z position "
                                          f"or rotation)")
                if dof in dofs:
                    raise DataFormatError(f"{source}:{line}: channel {v!r} listed twice")
                dofs.append(dof)
            block["dofs"] = tuple(dofs)
            block["channels_seen"] = True
        elif key in ("JOINT", "END"):
            if block["end"]:
                raise DataFormatError(f"{source}:{line}: an End Site cannot have child joints")
            parent = commit(block)
            open_block(key, line, parent)
        elif key == "}":
            commit(block)
            stack.pop()
        else:
            raise DataFormatError(f"{source}:{line}: expected OFFSET, CHANNELS, JOINT, End Site or '}}', "
                                  f"got {tok[:40]!r}")
    if pos != n:
        tok, line = tokens[pos]
        raise DataFormatError(f"{source}:{line}: expected 'MOTION' after the ROOT block, got {tok[:40]!r}")
    return joints
