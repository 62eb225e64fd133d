"""Heading normalisation of the ASF root (step 2 of :mod:`posehmm.data.preprocess`; NumPy/SciPy).

ASF root convention: rotation ``R = Rz(rz) Ry(ry) Rx(rx)`` (fixed axes x, y, z; degrees), Y up,
the skeleton's rest pose facing +Z. :func:`remove_heading` takes the yaw and the horizontal
translation out of every frame, :func:`restore_heading` puts them back.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..errors import InvalidValueError, ShapeError
from .rotations import fixed_axis_angles, fixed_axis_rotations, rotation_matrices

__all__ = ["ROOT_CHANNELS", "has_asf_root", "euler_asf_to_matrix", "matrix_to_euler_asf", "remove_heading",
           "restore_heading"]

ROOT_CHANNELS = ("root_tx", "root_ty", "root_tz", "root_rx", "root_ry", "root_rz")
"""The six root channels heading normalisation needs."""


def has_asf_root(channel_names: Sequence[str]) -> bool:
    """True when all :data:`ROOT_CHANNELS` are present and the root rotations come in ASF order
    ``rx, ry, rz`` (what ``heading="auto"`` of a pipeline checks)."""
    names = list(channel_names)
    return all(n in names for n in ROOT_CHANNELS) and (
        names.index("root_rx") < names.index("root_ry") < names.index("root_rz"))


def euler_asf_to_matrix(rx, ry, rz) -> np.ndarray:
    """``(T, 3, 3)`` rotation matrices ``Rz(rz) @ Ry(ry) @ Rx(rx)`` from ``(T,)`` angles in degrees."""
    angles = np.stack(np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (rx, ry, rz))), axis=-1)
    return fixed_axis_rotations(angles, "xyz", degrees=True)


def matrix_to_euler_asf(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`euler_asf_to_matrix`: ``(rx, ry, rz)`` in degrees, ``ry`` in [-90, 90]."""
    angles = fixed_axis_angles(m, "xyz", degrees=True)
    return angles[..., 0], angles[..., 1], angles[..., 2]


def _root_index(channel_names: Sequence[str]) -> list[int]:
    names = list(channel_names)
    missing = [n for n in ROOT_CHANNELS if n not in names]
    if missing:
        raise InvalidValueError(f"heading normalisation needs root channels {list(ROOT_CHANNELS)}; missing {missing}")
    return [names.index(n) for n in ROOT_CHANNELS]


def remove_heading(channels: np.ndarray, channel_names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Remove root yaw and horizontal translation (ASF root convention).

    The heading ``psi`` of a frame is the yaw of the rotated forward axis ``R e_z`` about the
    vertical Y axis; the root rotation becomes ``Ry(-psi) R`` and ``root_tx``/``root_tz``
    become 0.

    Args:
        channels: ``(T, C)`` channels with the six ``root_*`` channels among ``channel_names``.

    Returns:
        ``(normalised (T, C), heading (T, 3))`` where ``heading[:, 0]`` is ``psi`` in degrees
        (unwrapped over time) and ``heading[:, 1:]`` are the removed ``root_tx``, ``root_tz``.
    """
    x = np.array(channels, dtype=np.float64)
    itx, _, itz, irx, iry, irz = _root_index(channel_names)
    r = euler_asf_to_matrix(x[:, irx], x[:, iry], x[:, irz])
    fwd = r[:, :, 2]  # R e_z
    yaw = np.rad2deg(np.unwrap(np.arctan2(fwd[:, 0], fwd[:, 2])))
    rel = np.einsum("tij,tjk->tik", rotation_matrices(-yaw[:, None], "y"), r)
    x[:, irx], x[:, iry], x[:, irz] = matrix_to_euler_asf(rel)
    heading = np.stack([yaw, x[:, itx], x[:, itz]], axis=1)
    x[:, itx] = 0.0
    x[:, itz] = 0.0
    return x, heading


def restore_heading(channels: np.ndarray, channel_names: Sequence[str], heading: np.ndarray) -> np.ndarray:
    """Inverse of :func:`remove_heading`: ``(T, C)`` channels with yaw and ``root_tx/tz`` put back.

    Of the two Euler solutions of each frame's root rotation, the one with the smaller pitch
    and roll (``|rx| + |rz|``) is taken, then unwrapped over time.
    """
    x = np.array(channels, dtype=np.float64)
    heading = np.asarray(heading, dtype=np.float64)
    if heading.shape != (x.shape[0], 3):
        raise ShapeError(f"heading must have shape (T, 3) = ({x.shape[0]}, 3), got {heading.shape}")
    itx, _, itz, irx, iry, irz = _root_index(channel_names)
    rel = euler_asf_to_matrix(x[:, irx], x[:, iry], x[:, irz])
    r = np.einsum("tij,tjk->tik", rotation_matrices(heading[:, :1], "y"), rel)
    angles = np.stack(matrix_to_euler_asf(r), axis=1)
    # Both Euler branches give the same rotation: (rx, ry, rz) and (rx+180, 180-ry, rz+180).
    # Take the one with the smaller pitch and roll (upright bodies), so a heading beyond ±90°
    # lands in ry as in the original files.
    other = np.stack([angles[:, 0] + 180.0, 180.0 - angles[:, 1], angles[:, 2] + 180.0], axis=1)
    other = (other + 180.0) % 360.0 - 180.0
    tilt = np.abs(angles[:, 0]) + np.abs(angles[:, 2])
    tilt_other = np.abs(other[:, 0]) + np.abs(other[:, 2])
    angles = np.where((tilt_other < tilt)[:, None], other, angles)
    x[:, [irx, iry, irz]] = np.unwrap(angles, period=360.0, axis=0)
    x[:, itx] = heading[:, 1]
    x[:, itz] = heading[:, 2]
    return x
