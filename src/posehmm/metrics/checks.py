"""Input checks shared by the metric modules (pure NumPy).

Every metric validates its arrays the same way and raises :mod:`posehmm.errors` that name the
argument: :func:`as_float_array` for the type, rank and emptiness, :func:`check_finite` for NaN
and inf. (:mod:`posehmm._validate` does the same for the engine but loads JAX; the metrics do not.)
"""

from __future__ import annotations

import numpy as np

from ..errors import InvalidValueError, ShapeError

__all__ = ["as_float_array", "check_finite"]


def as_float_array(name: str, a, ndim: int) -> np.ndarray:
    """``a`` as a float64 array of rank ``ndim`` with no zero-length axis.

    Args:
        name: the argument's name, for the error message.
        a: array-like.
        ndim: the rank required.

    Raises:
        InvalidValueError: ``a`` is not numeric, or an axis has length 0.
        ShapeError: ``a`` has another rank.
    """
    try:
        arr = np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidValueError(f"{name} must be a numeric array; {exc}") from None
    if arr.ndim != ndim:
        raise ShapeError(f"{name} must be a {ndim}-D array, got shape {arr.shape}")
    if 0 in arr.shape:
        raise InvalidValueError(f"{name} is empty (shape {arr.shape}); expected at least one element per axis")
    return arr


def check_finite(name: str, a: np.ndarray, where: np.ndarray | None = None) -> None:
    """Raise :class:`~posehmm.errors.InvalidValueError` when ``a`` holds NaN or inf.

    Args:
        name: the argument's name, for the error message (which also gives the count and the
            index of the first bad value).
        a: the array.
        where: optional bool mask of ``a``'s shape: only those entries are checked ("on hidden
            entries" in the message).
    """
    bad = ~np.isfinite(a) if where is None else (~np.isfinite(a) & where)
    if np.any(bad):
        first = tuple(int(i) for i in np.argwhere(bad)[0])
        scope = "" if where is None else " on hidden entries"
        raise InvalidValueError(
            f"{name} has {int(bad.sum())} non-finite value(s) (NaN or inf){scope}, first at index {first}")
