"""The common skeleton interface and its vectorised forward kinematics (pure NumPy).

A :class:`Skeleton` (:class:`~posehmm.data.skeleton.AsfSkeleton`,
:class:`~posehmm.data.skeleton.BvhSkeleton`) compiles its joints into one :class:`JointPlan` each,
parents first; :meth:`Skeleton.forward_kinematics` runs the plans over all frames at once,
``(T, C) channels -> (T, J, 3)`` positions. The conventions of each format are documented in
:mod:`posehmm.data.skeleton`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..errors import InvalidValueError, ShapeError
from .motion import Motion

__all__ = ["Skeleton", "JointPlan"]

_EYE = np.eye(3)


@dataclass(frozen=True)
class JointPlan:
    """Precomputed kinematics of one joint, built by a skeleton for :class:`Skeleton`.

    FK carries per joint a frame ``H`` (world rotation times the joint's axis frame ``C``):
    ``H_j = H_parent @ pre_j @ R_1 @ R_2 ...`` with the elementary rotations applied as cheap
    column updates; the position is ``p_j = p_parent + F @ (vec_j + t_j)`` with ``F = H_j``
    (``offset_in_own_frame``, ASF) or ``H_parent`` (BVH) and ``t_j`` the translation channels.

    Attributes:
        parent: index of the parent joint's plan, -1 for the root.
        offset: ``(3,)`` rest vector parent -> joint in world axes.
        pre: ``(3, 3)`` constant factor, or None for the identity (a factor within 1e-14 of the
            identity is stored as None).
        rot_axes: axis letters of the rotation channels, in matrix-product order.
        rot_names: the channel names of ``rot_axes``, same order.
        vec: ``(3,)`` offset in the frame ``F``.
        trans_names: channel names of the x, y, z translations (None where there is none).
        offset_in_own_frame: ASF: True (the bone vector rotates with the bone); BVH: False.
    """

    parent: int
    offset: np.ndarray
    pre: np.ndarray | None
    rot_axes: str
    rot_names: tuple[str, ...]
    vec: np.ndarray
    trans_names: tuple[str | None, str | None, str | None]
    offset_in_own_frame: bool

    def __post_init__(self):
        if self.pre is not None and float(np.max(np.abs(self.pre - _EYE))) <= 1e-14:
            object.__setattr__(self, "pre", None)


_COLUMNS = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}


def _right_rotate(cols: np.ndarray, axis: str, c: np.ndarray, s: np.ndarray) -> None:
    """In place ``H <- H @ R_axis(theta)``.

    ``cols`` holds the columns of ``H``: ``cols[j, i, t] = H_t[i, j]`` (shape ``(3, 3, T)``, so every
    update below is a contiguous ``(3, T)`` operation); ``c, s`` are ``cos, sin`` of shape ``(T,)``.
    """
    u, v = _COLUMNS[axis]
    hu = cols[u].copy()
    cols[u] = hu * c + cols[v] * s
    cols[v] = cols[v] * c - hu * s


class Skeleton:
    """Common interface of :class:`~posehmm.data.skeleton.AsfSkeleton` and
    :class:`~posehmm.data.skeleton.BvhSkeleton`.

    A subclass sets ``_plan`` (one :class:`JointPlan` per joint, parents first), ``_joint_names``
    and ``_channel_names`` when it is built.

    Attributes (set by subclasses):
        joint_names: ``J`` joint names, parents before children.
        parents: ``(J,)`` int parent index per joint, -1 for the root.
        channel_names: the channels that drive the skeleton, ``"<joint>_<dof>"``.
        offsets: ``(J, 3)`` rest-pose vector from each joint's parent to the joint (zero for the root).
    """

    kind: str = "skeleton"
    _plan: tuple[JointPlan, ...]
    _joint_names: tuple[str, ...]

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._joint_names

    @property
    def parents(self) -> np.ndarray:
        return np.array([p.parent for p in self._plan], dtype=np.int64)

    @property
    def num_joints(self) -> int:
        return len(self._plan)

    @property
    def channel_names(self) -> tuple[str, ...]:
        return self._channel_names

    @property
    def offsets(self) -> np.ndarray:
        return np.stack([p.offset for p in self._plan])

    @property
    def angle_unit(self) -> str:
        return "deg"

    def rest_positions(self) -> np.ndarray:
        """``(J, 3)`` joint positions with every channel zero."""
        zeros = np.zeros((1, len(self.channel_names)))
        return self.forward_kinematics(zeros, self.channel_names)[0]

    def bone_lengths(self) -> np.ndarray:
        """``(J,)`` rest distance of each joint from its parent (0 for the root)."""
        return np.linalg.norm(self.offsets, axis=1)

    def forward_kinematics(self, channels, channel_names: Sequence[str] | None = None, *,
                           degrees: bool | None = None, fill_missing: bool = False) -> np.ndarray:
        """World positions of every joint for every frame.

        Args:
            channels: ``(T, C)`` channel values, or a :class:`~posehmm.data.motion.Motion` (then its
                channel names and ``meta["angle_unit"]`` are used).
            channel_names: the ``C`` column names; default ``self.channel_names``. Extra columns
                (e.g. channels this skeleton does not have) are ignored.
            degrees: angles in degrees; default from the skeleton / motion (degrees unless radians
                are declared).
            fill_missing: treat channels the skeleton needs but ``channel_names`` lacks as 0 instead
                of raising.

        Returns:
            ``(T, J, 3)`` float64 positions in file length units.
        """
        if isinstance(channels, Motion):
            if degrees is None:
                degrees = channels.meta.get("angle_unit", self.angle_unit) != "rad"
            channel_names = channels.channel_names if channel_names is None else channel_names
            channels = channels.channels
        if degrees is None:
            degrees = self.angle_unit != "rad"
        x = np.asarray(channels, dtype=np.float64)
        names = tuple(self.channel_names if channel_names is None else channel_names)
        if x.ndim != 2 or x.shape[1] != len(names):
            raise ShapeError(f"channels must have shape (T, {len(names)}) to match channel_names, got {x.shape}")
        col = {n: i for i, n in enumerate(names)}
        missing = [n for n in self.channel_names if n not in col]
        if missing and not fill_missing:
            raise InvalidValueError(f"forward kinematics needs channels missing from the input: "
                                    f"{', '.join(missing[:8])}{' ...' if len(missing) > 8 else ''}")
        t = x.shape[0]
        zeros = np.zeros(t)
        scale = math.pi / 180.0 if degrees else 1.0

        def column(name):
            i = col.get(name)
            return zeros if i is None else x[:, i]

        # cos/sin of every rotation channel at once, as contiguous (R, T) rows.
        rot_names = [n for p in self._plan for n in p.rot_names]
        rot_row = {n: r for r, n in enumerate(rot_names)}
        angles = np.zeros((len(rot_names), t))
        for r, n in enumerate(rot_names):
            if n in col:
                angles[r] = x[:, col[n]]
        angles *= scale
        cos, sin = np.cos(angles), np.sin(angles)
        num = len(self._plan)
        pos = np.empty((num, 3, t))  # component-major while computing
        frames: list[np.ndarray | None] = [None] * num  # columns of H per joint, (3, 3, T); None = identity
        for j, p in enumerate(self._plan):
            h_parent = frames[p.parent] if p.parent >= 0 else None
            if p.pre is not None:
                # (H @ A) columns: new_col_k = sum_j A[j, k] col_j.
                h = np.repeat(p.pre.T[:, :, None], t, axis=2) if h_parent is None else \
                    (p.pre.T @ h_parent.reshape(3, 3 * t)).reshape(3, 3, t)
            elif p.rot_axes:
                h = np.repeat(np.eye(3)[:, :, None], t, axis=2) if h_parent is None else h_parent.copy()
            else:
                h = h_parent
            for ch, name in zip(p.rot_axes, p.rot_names):
                r = rot_row[name]
                _right_rotate(h, ch, cos[r], sin[r])
            frames[j] = h
            frame = h if p.offset_in_own_frame else h_parent
            if all(n is None for n in p.trans_names):
                moved = p.vec[:, None] if frame is None else (p.vec @ frame.reshape(3, 3 * t)).reshape(3, t)
            else:
                vec = p.vec[:, None] + np.stack([column(n) if n else zeros for n in p.trans_names])
                moved = vec if frame is None else np.einsum("jit,jt->it", frame, vec)
            pos[j] = moved if p.parent < 0 else pos[p.parent] + moved
        pos = np.ascontiguousarray(pos.transpose(2, 0, 1))
        return pos
