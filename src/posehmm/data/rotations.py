"""Euler-angle rotations of the mocap formats, by :class:`scipy.spatial.transform.Rotation`.

Two readings of an axis string, both used by the formats:

* **moving axes** (intrinsic, BVH ``CHANNELS`` order): :func:`rotation_matrices` with
  ``"zxy"`` is ``Rz @ Rx @ Ry``, the product left to right (SciPy's upper-case sequences);
* **fixed axes** (extrinsic, ASF ``axis`` and ``dof`` orders): :func:`fixed_axis_rotations` with
  ``"XYZ"`` applies ``Rx`` first, so it is ``Rz @ Ry @ Rx`` (SciPy's lower-case sequences).

Every function works on any batch shape ``(...)`` and returns float64 arrays. Pure NumPy/SciPy.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InvalidValueError, ShapeError

__all__ = ["rotation_matrices", "matrices_to_euler", "fixed_axis_rotations", "fixed_axis_angles", "axis_frame"]

AXES = "xyz"
"""The axis letters; an axis string is made of them (any case)."""


def _check_permutation(axes: str, what: str = "axes") -> str:
    if len(axes) != 3 or sorted(axes.lower()) != list(AXES):
        raise InvalidValueError(f"{what} must be a permutation of 'xyz', got {axes!r}")
    return axes.lower()


def _chunks(axes: str) -> list[str]:
    """``axes`` cut into SciPy Euler sequences: at most 3 letters, no letter twice in a row."""
    out = [""]
    for ch in axes:
        if len(out[-1]) == 3 or out[-1][-1:] == ch:
            out.append("")
        out[-1] += ch
    return out


def rotation_matrices(angles, axes: str, *, degrees: bool = True) -> np.ndarray:
    """Product of rotations about the listed axes, left to right.

    ``rotation_matrices(a, "zxy")`` is ``Rz(a[..., 0]) @ Rx(a[..., 1]) @ Ry(a[..., 2])``: read as
    intrinsic (moving-axis) rotations in BVH order, or as fixed-axis rotations with the *last*
    letter applied first (ASF ``XYZ`` about fixed axes is ``rotation_matrices(a[..., ::-1], "zyx")``,
    or :func:`fixed_axis_rotations`).

    Args:
        angles: ``(..., len(axes))`` angles.
        axes: letters from ``xyz`` (any case), one per angle column.
        degrees: angles in degrees (default) or radians.

    Returns:
        ``(..., 3, 3)`` float64 rotation matrices.
    """
    a = np.asarray(angles, dtype=np.float64)
    axes = axes.lower()
    if a.shape[-1:] != (len(axes),) or any(ch not in AXES for ch in axes):
        raise ShapeError(f"angles must have last axis {len(axes)} for axes {axes!r}, got shape {a.shape}")
    if not axes:
        return np.array(np.broadcast_to(np.eye(3), a.shape[:-1] + (3, 3)))
    rot, start = None, 0
    for seq in _chunks(axes):
        r = Rotation.from_euler(seq.upper(), a[..., start:start + len(seq)], degrees=degrees)
        rot = r if rot is None else rot * r
        start += len(seq)
    return np.asarray(rot.as_matrix(), dtype=np.float64)


def _as_euler(r, seq: str, degrees: bool) -> np.ndarray:
    with warnings.catch_warnings():
        # At gimbal lock SciPy sets the third angle to 0 (the documented convention here) and warns.
        warnings.filterwarnings("ignore", message="Gimbal lock detected", category=UserWarning)
        return np.asarray(Rotation.from_matrix(r).as_euler(seq, degrees=degrees), dtype=np.float64)


def matrices_to_euler(r, axes: str, *, degrees: bool = True) -> np.ndarray:
    """Inverse of :func:`rotation_matrices` for three distinct axes (Tait-Bryan angles).

    Returns ``(..., 3)`` angles ``a`` with ``rotation_matrices(a, axes) == r``; the middle angle lies
    in ``[-90, 90]`` degrees, the others in ``[-180, 180]``. At gimbal lock (middle angle +-90) the
    first angle absorbs the combined rotation and the last is 0.
    """
    r = np.asarray(r, dtype=np.float64)
    axes = _check_permutation(axes)
    return _as_euler(r, axes.upper(), degrees)


def fixed_axis_rotations(angles, order: str, *, degrees: bool = True) -> np.ndarray:
    """Rotations about fixed axes in ``order``, the first letter applied first.

    Args:
        angles: ``(..., 3)`` angles about x, y and z, in that column order whatever ``order`` is
            (ASF ``axis`` values; ``(rx, ry, rz)``).
        order: a permutation of ``xyz`` (any case): ``"XYZ"`` gives ``Rz(az) @ Ry(ay) @ Rx(ax)``.
        degrees: angles in degrees (default) or radians.

    Returns:
        ``(..., 3, 3)`` float64 rotation matrices.
    """
    a = np.asarray(angles, dtype=np.float64)
    order = _check_permutation(order, "order")
    if a.shape[-1:] != (3,):
        raise ShapeError(f"angles must have last axis 3 (x, y, z), got shape {a.shape}")
    ordered = a[..., [AXES.index(ch) for ch in order]]
    return np.asarray(Rotation.from_euler(order, ordered, degrees=degrees).as_matrix(), dtype=np.float64)


def fixed_axis_angles(r, order: str, *, degrees: bool = True) -> np.ndarray:
    """Inverse of :func:`fixed_axis_rotations`: ``(..., 3)`` angles about x, y, z.

    The angle of the middle axis of ``order`` lies in ``[-90, 90]`` degrees; at gimbal lock the
    angle of the *last* axis of ``order`` is 0.
    """
    r = np.asarray(r, dtype=np.float64)
    order = _check_permutation(order, "order")
    ordered = _as_euler(r, order, degrees)
    return ordered[..., [order.index(ch) for ch in AXES]]


def axis_frame(angles, order: str, *, degrees: bool = True) -> np.ndarray:
    """The ``(3, 3)`` local frame ``C`` of an ASF bone (or of the root's ``orientation``).

    ``angles`` are the bone's ``axis`` values ``(ax, ay, az)``, applied about fixed axes in
    ``order`` (first first): :func:`fixed_axis_rotations` of one triple.
    """
    return fixed_axis_rotations(np.asarray(angles, dtype=np.float64).reshape(3), order, degrees=degrees)
