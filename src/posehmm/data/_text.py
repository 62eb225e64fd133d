"""Text helpers the motion readers share: decoding, line splitting and number parsing with
``path:line`` errors. Pure Python/NumPy; imports no sibling reader."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import DataFormatError
from .motion import MAX_ABS_VALUE, bound_text


def load_text(path) -> tuple[str, str]:
    """``(text, source)`` of a file; bytes that are not UTF-8 become U+FFFD (then fail as tokens)."""
    p = Path(path)
    if p.is_dir():
        raise DataFormatError(f"{p}: is a directory, expected a motion file")
    data = p.read_bytes()
    return decode(data), str(p)


def decode(data: str | bytes) -> str:
    """``data`` as text: a ``str`` unchanged, bytes as UTF-8 with bad bytes replaced."""
    if isinstance(data, str):
        return data
    return data.decode("utf-8", errors="replace")


def split_lines(text: str) -> list[str]:
    """Lines without their ``\\n`` / ``\\r\\n`` ends (only ``\\n`` splits, so odd bytes keep line numbers)."""
    lines = text.split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    return lines


def parse_float(token: str, where: str, what: str = "a number", *, allow_inf: bool = False,
                allow_nan: bool = False, bounded: bool = False) -> float:
    """``float(token)``, finite, or :class:`DataFormatError` ``"<where>: expected <what>, got '<token>'"``.

    ``bounded``: also refuse a finite magnitude above :data:`~posehmm.data.motion.MAX_ABS_VALUE`
    (lengths, offsets: values that meet the channels in forward kinematics); with ``allow_inf``,
    ``inf`` and ``-inf`` themselves still pass. ``allow_nan``: a NaN token (a missing value) passes.
    """
    try:
        value = float(token)
    except ValueError:
        raise DataFormatError(f"{where}: expected {what}, got {_show(token)}") from None
    if (math.isnan(value) and not allow_nan) or (math.isinf(value) and not allow_inf):
        raise DataFormatError(f"{where}: expected {what} (finite), got {_show(token)}")
    if bounded and math.isfinite(value) and abs(value) > MAX_ABS_VALUE:
        raise DataFormatError(f"{where}: expected {what} within ±{bound_text()}, got {_show(token)}")
    return value


def numeric_table(rows, row_lines, source: str) -> np.ndarray:
    """``rows`` (lists of tokens of equal length, from lines ``row_lines``) as a float64 array.

    Fast path: one ``np.array`` call. On a non-numeric or non-finite token, raises
    :class:`DataFormatError` naming ``source:line`` and the column of the first bad token.
    """
    try:
        data = np.array(rows, dtype=np.float64)
        ok = bool(np.isfinite(data).all())
    except ValueError:
        ok = False
    if not ok:
        for parts, lineno in zip(rows, row_lines):
            for k, tok in enumerate(parts):
                parse_float(tok, f"{source}:{lineno}", f"a number in column {k + 1}")
        raise DataFormatError(f"{source}: could not read the values")  # pragma: no cover
    return data


def parse_floats(tokens, where: str, what: str = "a number", *, allow_inf: bool = False,
                 allow_nan: bool = False, bounded: bool = False) -> list[float]:
    """:func:`parse_float` of every token."""
    return [parse_float(t, where, what, allow_inf=allow_inf, allow_nan=allow_nan, bounded=bounded) for t in tokens]


def _show(token: str, limit: int = 40) -> str:
    """``repr(token)``, cut to about ``limit`` characters for error messages."""
    s = repr(token)
    return s if len(s) <= limit else s[:limit] + "...'"
