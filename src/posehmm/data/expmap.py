"""CMU exponential-map text (the Li et al. CVPR 2018 release). Pure Python/NumPy.

Each row is one frame of 117 comma-separated numbers: the root translation (ASF units, as AMC
``root_tx ty tz``) and 38 exponential-map rotation vectors in radians, root orientation first.
Row 0 is a T-pose added by the BVH conversion the files were made from, not a captured frame,
and is dropped by default. Frames are at 120 fps.

Channel names: ``root_tx, root_ty, root_tz``, then ``joint<k>_ex, joint<k>_ey, joint<k>_ez`` for
``k = 0 .. 37`` (``joint0`` is the root orientation). The 38-joint hierarchy is not stored in the
files, so the motion has no skeleton.
"""

from __future__ import annotations

from ..errors import DataFormatError, InvalidValueError
from ._text import decode, load_text, numeric_table, split_lines
from .motion import Motion, check_channel_bound, checked_frame_rate

__all__ = ["read_expmap", "parse_expmap", "expmap_channel_names", "EXPMAP_COLUMNS", "EXPMAP_FRAME_RATE"]

EXPMAP_COLUMNS = 117
EXPMAP_FRAME_RATE = 120.0


def expmap_channel_names(num_columns: int = EXPMAP_COLUMNS) -> tuple[str, ...]:
    """``root_tx, root_ty, root_tz, joint0_ex, ...`` for a row of ``num_columns = 3 + 3k`` numbers."""
    if num_columns < 6 or num_columns % 3:
        raise InvalidValueError(f"exp-map rows need 3 + 3k columns (k >= 1), got {num_columns}")
    names = ["root_tx", "root_ty", "root_tz"]
    for k in range((num_columns - 3) // 3):
        names += [f"joint{k}_ex", f"joint{k}_ey", f"joint{k}_ez"]
    return tuple(names)


def read_expmap(path, *, frame_rate: float = EXPMAP_FRAME_RATE, drop_first: bool = True,
                num_columns: int | None = EXPMAP_COLUMNS) -> Motion:
    """Read a CMU exp-map text file.

    Args:
        path: the ``.txt`` file.
        frame_rate: frames per second (120 for the CMU release).
        drop_first: drop row 0 (the T-pose).
        num_columns: required columns per row (117); None accepts any ``3 + 3k`` used consistently.

    Returns:
        A :class:`Motion` with ``(T, 117)`` channels (radians for rotations), no skeleton, and
        ``meta["t_pose"]`` holding the dropped row (or None).

    Raises:
        DataFormatError: ``"<path>:<line>: ..."`` for an empty file, a wrong column count, a
            non-numeric or non-finite value, a value beyond ``MAX_ABS_VALUE``
            (:mod:`posehmm.data.motion`), or no frames after the T-pose row.
    """
    text, source = load_text(path)
    return parse_expmap(text, source, frame_rate=frame_rate, drop_first=drop_first, num_columns=num_columns)


def parse_expmap(text: str | bytes, source: str = "<expmap>", *, frame_rate: float = EXPMAP_FRAME_RATE,
                 drop_first: bool = True, num_columns: int | None = EXPMAP_COLUMNS) -> Motion:
    """Parse exp-map text (see :func:`read_expmap`)."""
    frame_rate = checked_frame_rate(frame_rate)
    lines = split_lines(decode(text))
    rows: list[list[str]] = []
    row_lines: list[int] = []
    width = num_columns
    for lineno, line in enumerate(lines, start=1):
        s = line.strip()
        if not s:
            continue
        parts = s.split(",")
        if width is None:
            if len(parts) < 6 or len(parts) % 3:
                raise DataFormatError(f"{source}:{lineno}: expected 3 + 3k comma-separated values, got {len(parts)}")
            width = len(parts)
        if len(parts) != width:
            raise DataFormatError(f"{source}:{lineno}: expected {width} comma-separated values, got {len(parts)}")
        rows.append(parts)
        row_lines.append(lineno)
    if not rows:
        raise DataFormatError(f"{source}:1: expected rows of {num_columns or '3 + 3k'} comma-separated numbers, "
                              f"the file is empty")
    data = numeric_table(rows, row_lines, source)

    def locate(t: int, c: int) -> tuple[str, int]:
        if drop_first:
            return ("row 1 (the T-pose)" if t == 0 else f"frame {t}"), row_lines[t]
        return f"frame {t + 1}", row_lines[t]

    check_channel_bound(data, expmap_channel_names(width), source, locate)
    t_pose = None
    if drop_first:
        if len(rows) < 2:
            raise DataFormatError(f"{source}:{row_lines[0]}: only the T-pose row is present, expected captured "
                                  f"frames after it")
        t_pose, data = data[0].copy(), data[1:]
    meta = {"format": "expmap", "angle_unit": "rad", "t_pose": t_pose, "first_line": row_lines[1 if drop_first else 0]}
    return Motion(channels=data, channel_names=expmap_channel_names(width), frame_rate=frame_rate, skeleton=None,
                  source=source if not source.startswith("<") else None, meta=meta)
