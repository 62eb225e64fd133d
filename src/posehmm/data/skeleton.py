"""Skeletons (ASF and BVH) and vectorised forward kinematics (pure NumPy).

A skeleton knows its joints (``joint_names``, ``parents`` with -1 for the root, in an order
where every parent comes before its children), the channels that drive it
(``channel_names``, ``"<joint>_<dof>"`` with dof ``tx ty tz rx ry rz``) and how to turn
channel values into joint positions (:meth:`Skeleton.forward_kinematics`, ``(T, C) -> (T, J, 3)``).

Conventions (documented once here, used by readers, writers and FK):

* **ASF/AMC** (Acclaim, as used by CMU). Each bone has a unit ``direction``, a ``length`` and an
  ``axis`` (three angles and an order such as ``XYZ``) giving its local frame
  ``C`` relative to the world frame in the rest pose. An order string lists rotations about
  fixed axes, the first applied first, so ``XYZ`` means ``C = Rz(az) @ Ry(ay) @ Rx(ax)``. The
  motion rotation ``M`` of a bone is built the same way from its rotation dofs *in the order of
  its ``dof`` line* (CMU: ``rx ry rz`` -> ``Rz @ Ry @ Rx``); the root uses its ``order`` line.
  World rotation: ``G_b = G_parent @ C_b @ M_b @ C_b^T``; the bone's end point is
  ``p_b = p_parent + G_b @ (length_b * direction_b)``. The root sits at ``position + (tx, ty, tz)``
  with ``G_root = C_root @ M_root @ C_root^T`` (``C_root`` from ``orientation``). Joint ``b``'s
  position is the *end* of bone ``b``, so drawing parent -> joint draws every bone.
* **BVH**. Joint ``j`` has an ``OFFSET`` from its parent and ``CHANNELS`` in file order; the
  rotation channels compose in the listed order (``Zrotation Xrotation Yrotation`` ->
  ``Rz @ Rx @ Ry``), position channels add to the offset:
  ``G_j = G_parent @ R_j``, ``p_j = p_parent + G_parent @ (offset_j + t_j)``. ``End Site`` blocks
  become channel-less joints named ``"<parent>_end"``.

Angles are degrees unless a skeleton or motion says radians. Lengths are file units (CMU ASF:
multiply by ``0.0254 / 0.45`` for metres).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

import numpy as np

from ..errors import InvalidValueError, ShapeError
from .motion import Motion

__all__ = [
    "Skeleton",
    "AsfBone",
    "AsfSkeleton",
    "BvhJoint",
    "BvhSkeleton",
    "make_asf_skeleton",
    "rotation_matrices",
    "matrices_to_euler",
    "body_part_channels",
    "BODY_PARTS",
]

ROTATION_DOFS = ("rx", "ry", "rz")
TRANSLATION_DOFS = ("tx", "ty", "tz")
_AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


# --------------------------------------------------------------------------- rotations


def _elementary(axis: str, theta: np.ndarray) -> np.ndarray:
    """Rotation matrices about one coordinate axis, ``(...,) radians -> (..., 3, 3)``."""
    c, s = np.cos(theta), np.sin(theta)
    one, zero = np.ones_like(theta), np.zeros_like(theta)
    if axis == "x":
        rows = (one, zero, zero, zero, c, -s, zero, s, c)
    elif axis == "y":
        rows = (c, zero, s, zero, one, zero, -s, zero, c)
    else:
        rows = (c, -s, zero, s, c, zero, zero, zero, one)
    return np.stack(rows, axis=-1).reshape(theta.shape + (3, 3))


def rotation_matrices(angles, axes: str, *, degrees: bool = True) -> np.ndarray:
    """Product of rotations about the listed axes, left to right.

    ``rotation_matrices(a, "zxy")`` is ``Rz(a[..., 0]) @ Rx(a[..., 1]) @ Ry(a[..., 2])``: read as
    intrinsic (moving-axis) rotations in BVH order, or as fixed-axis rotations with the *last*
    letter applied first (ASF ``XYZ`` about fixed axes is ``rotation_matrices(a[..., ::-1], "zyx")``).

    Args:
        angles: ``(..., len(axes))`` angles.
        axes: letters from ``xyz`` (any case), one per angle column.
        degrees: angles in degrees (default) or radians.

    Returns:
        ``(..., 3, 3)`` float64 rotation matrices.
    """
    a = np.asarray(angles, dtype=np.float64)
    axes = axes.lower()
    if a.shape[-1:] != (len(axes),) or any(ch not in _AXIS_INDEX for ch in axes):
        raise ShapeError(f"angles must have last axis {len(axes)} for axes {axes!r}, got shape {a.shape}")
    if degrees:
        a = np.deg2rad(a)
    out = np.broadcast_to(np.eye(3), a.shape[:-1] + (3, 3))
    for k, ch in enumerate(axes):
        out = out @ _elementary(ch, a[..., k])
    return np.array(out)


def matrices_to_euler(r, axes: str, *, degrees: bool = True) -> np.ndarray:
    """Inverse of :func:`rotation_matrices` for three distinct axes (Tait-Bryan angles).

    Returns ``(..., 3)`` angles ``a`` with ``rotation_matrices(a, axes) == r``; the middle angle lies
    in ``[-90, 90]`` degrees. At gimbal lock (middle angle +-90) the first angle absorbs the
    combined rotation and the last is 0.
    """
    r = np.asarray(r, dtype=np.float64)
    axes = axes.lower()
    if len(axes) != 3 or sorted(axes) != ["x", "y", "z"]:
        raise InvalidValueError(f"axes must be a permutation of 'xyz', got {axes!r}")
    i, j, k = (_AXIS_INDEX[ch] for ch in axes)
    # Sign of the permutation: +1 for cyclic orders (xyz, yzx, zxy).
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    # For R = R_i(a) R_j(b) R_k(c): R[i, k] = sign * sin(b), R[j, k] = -sign * sin(a) cos(b),
    # R[k, k] = cos(a) cos(b), R[i, j] = -sign * cos(b) sin(c), R[i, i] = cos(b) cos(c).
    sb = np.clip(sign * r[..., i, k], -1.0, 1.0)
    b = np.arcsin(sb)
    cb = np.sqrt(np.maximum(0.0, 1.0 - sb * sb))
    locked = cb < 1e-9
    a = np.arctan2(-sign * r[..., j, k], r[..., k, k])
    c = np.arctan2(-sign * r[..., i, j], r[..., i, i])
    if np.any(locked):
        # b = +-90: only a +- c is defined; put it all in a (c = 0): R[k, j] = ..., R[j, j] = cos(a +- c).
        a_locked = np.arctan2(sign * r[..., k, j], r[..., j, j])
        a = np.where(locked, a_locked, a)
        c = np.where(locked, 0.0, c)
    out = np.stack([a, b, c], axis=-1)
    return np.rad2deg(out) if degrees else out


# --------------------------------------------------------------------------- base class


@dataclass(frozen=True)
class _JointPlan:
    """Precomputed kinematics of one joint (internal).

    FK carries per joint a frame ``H`` (world rotation times the joint's axis frame ``C``):
    ``H_j = H_parent @ pre_j @ R_1 @ R_2 ...`` with the elementary rotations applied as cheap
    column updates; the position is ``p_j = p_parent + F @ vec_j`` with ``F = H_j`` (ASF) or
    ``H_parent`` (BVH).
    """

    parent: int
    offset: np.ndarray  # (3,) rest vector parent -> joint in world axes
    pre: np.ndarray | None  # (3, 3) constant factor, None for identity
    rot_axes: str  # axis letters in matrix-product order
    rot_names: tuple[str, ...]  # channel names, same order as rot_axes
    vec: np.ndarray  # (3,) offset in the frame F
    trans_names: tuple[str | None, str | None, str | None]
    offset_in_own_frame: bool  # ASF: True (bone vector rotates with the bone); BVH: False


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


_EYE = np.eye(3)


def _near_identity(m: np.ndarray) -> bool:
    return float(np.max(np.abs(m - _EYE))) <= 1e-14


class Skeleton:
    """Common interface of :class:`AsfSkeleton` and :class:`BvhSkeleton`.

    Attributes (set by subclasses):
        joint_names: ``J`` joint names, parents before children.
        parents: ``(J,)`` int parent index per joint, -1 for the root.
        channel_names: the channels that drive the skeleton, ``"<joint>_<dof>"``.
        offsets: ``(J, 3)`` rest-pose vector from each joint's parent to the joint (zero for the root).
    """

    kind: str = "skeleton"
    _plan: tuple[_JointPlan, ...]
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


# --------------------------------------------------------------------------- ASF


def _tuple3(v, what: str) -> tuple[float, float, float]:
    try:
        out = tuple(float(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v))
    except (TypeError, ValueError):
        raise InvalidValueError(f"{what} must be 3 finite numbers, got {v!r}") from None
    if len(out) != 3 or not all(math.isfinite(x) for x in out):
        raise InvalidValueError(f"{what} must be 3 finite numbers, got {v!r}")
    return out


_VALID_DOFS = ("tx", "ty", "tz", "rx", "ry", "rz", "l")


@dataclass(frozen=True)
class AsfBone:
    """One ASF bone.

    Attributes:
        name: bone name (e.g. ``"lfemur"``).
        direction: rest direction in world coordinates (a unit vector in valid files).
        length: bone length in file units.
        axis: ``(ax, ay, az)`` angles of the bone's local frame (skeleton angle units).
        axis_order: order of the axis rotations about fixed axes, e.g. ``"XYZ"``.
        dofs: degrees of freedom in AMC order, from ``tx ty tz rx ry rz l``.
        limits: one ``(low, high)`` per dof, or empty.
        id: the ASF ``id`` (None when unnumbered).
    """

    name: str
    direction: tuple[float, float, float]
    length: float
    axis: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis_order: str = "XYZ"
    dofs: tuple[str, ...] = ()
    limits: tuple[tuple[float, float], ...] = ()
    id: int | None = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name or any(c.isspace() for c in self.name):
            raise InvalidValueError(f"bone name must be a non-empty word, got {self.name!r}")
        object.__setattr__(self, "direction", _tuple3(self.direction, f"bone {self.name} direction"))
        object.__setattr__(self, "axis", _tuple3(self.axis, f"bone {self.name} axis"))
        length = float(self.length)
        if not math.isfinite(length) or length < 0:
            raise InvalidValueError(f"bone {self.name} length must be finite and >= 0, got {self.length!r}")
        object.__setattr__(self, "length", length)
        order = str(self.axis_order).upper()
        if len(order) != 3 or sorted(order) != ["X", "Y", "Z"]:
            raise InvalidValueError(f"bone {self.name} axis order must be a permutation of XYZ, got {self.axis_order!r}")
        object.__setattr__(self, "axis_order", order)
        dofs = tuple(str(d).lower() for d in self.dofs)
        bad = [d for d in dofs if d not in _VALID_DOFS]
        if bad or len(set(dofs)) != len(dofs):
            raise InvalidValueError(f"bone {self.name} dofs must be distinct tokens from {_VALID_DOFS}, got {dofs}")
        object.__setattr__(self, "dofs", dofs)
        limits = tuple((float(lo), float(hi)) for lo, hi in self.limits)
        if limits and len(limits) != len(dofs):
            raise InvalidValueError(f"bone {self.name} has {len(dofs)} dofs but {len(limits)} limits")
        object.__setattr__(self, "limits", limits)


def _axis_frame(angles: tuple[float, float, float], order: str, degrees: bool) -> np.ndarray:
    """``C`` for axis angles ``(ax, ay, az)`` applied about fixed axes in ``order`` (first first)."""
    out = np.eye(3)
    for ch in order:  # each later fixed-axis rotation multiplies from the left
        theta = angles["XYZ".index(ch)]
        theta = math.radians(theta) if degrees else theta
        c, s = math.cos(theta), math.sin(theta)
        if ch == "X":
            r = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
        elif ch == "Y":
            r = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
        else:
            r = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        out = r @ out
    return out


@dataclass(frozen=True)
class AsfSkeleton(Skeleton):
    """An Acclaim (ASF) skeleton; see the module docstring for the kinematic conventions.

    Build one from a file with :func:`posehmm.data.asf_amc.read_asf`, or in code with
    :func:`make_asf_skeleton`.

    Attributes:
        bones: the bones in ASF ``:bonedata`` order (the root is implicit).
        hierarchy: ``(parent, children)`` pairs as in the ASF ``:hierarchy`` section.
        root_order: root dofs in AMC order, e.g. ``("tx", "ty", "tz", "rx", "ry", "rz")``.
        root_axis_order: order of the root orientation rotations.
        root_position, root_orientation: root presets (zero in CMU files).
        name, version, documentation: ASF header fields.
        units: ``(key, value)`` pairs of the ``:units`` section (``length``, ``angle``, ``mass``).
    """

    bones: tuple[AsfBone, ...]
    hierarchy: tuple[tuple[str, tuple[str, ...]], ...]
    root_order: tuple[str, ...] = ("tx", "ty", "tz", "rx", "ry", "rz")
    root_axis_order: str = "XYZ"
    root_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    root_orientation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = "skeleton"
    version: str = "1.10"
    units: tuple[tuple[str, str], ...] = (("mass", "1.0"), ("length", "1.0"), ("angle", "deg"))
    documentation: str = ""
    kind: str = field(default="asf", init=False, repr=False)

    def __post_init__(self):
        bones = tuple(self.bones)
        if not all(isinstance(b, AsfBone) for b in bones):
            raise InvalidValueError("AsfSkeleton.bones must be AsfBone values")
        object.__setattr__(self, "bones", bones)
        hier = tuple((str(p), tuple(str(c) for c in cs)) for p, cs in
                     (self.hierarchy.items() if isinstance(self.hierarchy, Mapping) else self.hierarchy))
        object.__setattr__(self, "hierarchy", hier)
        object.__setattr__(self, "root_order", tuple(str(d).lower() for d in self.root_order))
        object.__setattr__(self, "root_axis_order", str(self.root_axis_order).upper())
        object.__setattr__(self, "root_position", _tuple3(self.root_position, "root position"))
        object.__setattr__(self, "root_orientation", _tuple3(self.root_orientation, "root orientation"))
        object.__setattr__(self, "units", tuple((str(k), str(v)) for k, v in self.units))
        ro = self.root_order
        if len(set(ro)) != len(ro) or any(d not in TRANSLATION_DOFS + ROTATION_DOFS for d in ro):
            raise InvalidValueError(f"root order must be distinct tokens from tx ty tz rx ry rz, got {ro}")
        if len(self.root_axis_order) != 3 or sorted(self.root_axis_order) != ["X", "Y", "Z"]:
            raise InvalidValueError(f"root axis order must be a permutation of XYZ, got {self.root_axis_order!r}")
        angle = dict(self.units).get("angle", "deg").lower()
        if angle not in ("deg", "rad"):
            raise InvalidValueError(f"ASF angle unit must be 'deg' or 'rad', got {angle!r}")
        by_name: dict[str, AsfBone] = {}
        for b in bones:
            if b.name in by_name or b.name == "root":
                raise InvalidValueError(f"duplicate bone name {b.name!r}")
            by_name[b.name] = b
        parent_of: dict[str, str] = {}
        for p, cs in hier:
            if p != "root" and p not in by_name:
                raise InvalidValueError(f"hierarchy names unknown parent bone {p!r}")
            for c in cs:
                if c not in by_name:
                    raise InvalidValueError(f"hierarchy names unknown bone {c!r}")
                if c in parent_of:
                    raise InvalidValueError(f"bone {c!r} has two parents ({parent_of[c]!r} and {p!r})")
                parent_of[c] = p
        children: dict[str, list[str]] = {}
        for p, cs in hier:
            children.setdefault(p, []).extend(cs)
        # Depth-first order from the root; parents before children.
        order, stack = [], ["root"]
        while stack:
            n = stack.pop()
            order.append(n)
            stack.extend(reversed(children.get(n, [])))
        unreachable = [b.name for b in bones if b.name not in order]
        if unreachable:
            raise InvalidValueError(f"bones not connected to the root by the hierarchy: {', '.join(unreachable)}")
        degrees = angle == "deg"
        index = {n: i for i, n in enumerate(order)}
        axis_frame = {"root": _axis_frame(self.root_orientation, self.root_axis_order, degrees)}
        for b in bones:
            axis_frame[b.name] = _axis_frame(b.axis, b.axis_order, degrees)
        plan = []
        for n in order:
            c = axis_frame[n]
            if n == "root":
                # H_root = C_root @ M_root; the root sits at position + t (no rotation of its offset).
                seq = [d for d in ro if d in ROTATION_DOFS][::-1]
                trans = tuple(f"root_{d}" if d in ro else None for d in TRANSLATION_DOFS)
                plan.append(_JointPlan(-1, np.array(self.root_position), None if _near_identity(c) else c,
                                       "".join(d[1] for d in seq), tuple(f"root_{d}" for d in seq),
                                       np.array(self.root_position), trans, False))
                continue
            b = by_name[n]
            if any(d in TRANSLATION_DOFS + ("l",) for d in b.dofs):
                object.__setattr__(self, "_unsupported", (n, [d for d in b.dofs if d not in ROTATION_DOFS]))
            # Fixed-axis order: the first dof is applied first, so it is the rightmost factor.
            seq = [d for d in b.dofs if d in ROTATION_DOFS][::-1]
            # H_b = G_b C_b = H_parent C_parent^T C_b M_b; bone end = p_parent + H_b (C_b^T v_b).
            pre = axis_frame[parent_of[n]].T @ c
            v = np.array(b.direction) * b.length
            plan.append(_JointPlan(index[parent_of[n]], v, None if _near_identity(pre) else pre,
                                   "".join(d[1] for d in seq), tuple(f"{n}_{d}" for d in seq), c.T @ v,
                                   (None, None, None), True))
        object.__setattr__(self, "_plan", tuple(plan))
        object.__setattr__(self, "_joint_names", tuple(order))
        names = [f"root_{d}" for d in ro]
        for b in bones:
            names.extend(f"{b.name}_{d}" for d in b.dofs)
        object.__setattr__(self, "_channel_names", tuple(names))

    @property
    def angle_unit(self) -> str:
        return dict(self.units).get("angle", "deg").lower()

    @property
    def length_unit(self) -> float:
        """The ASF ``:units length`` value (CMU: 0.45; metres = value * 0.0254 / length_unit)."""
        try:
            return float(dict(self.units).get("length", "1.0"))
        except ValueError:
            return 1.0

    def bone(self, name: str) -> AsfBone:
        for b in self.bones:
            if b.name == name:
                return b
        raise KeyError(f"no bone {name!r} in skeleton {self.name!r}")

    def dof_layout(self) -> dict[str, tuple[str, ...]]:
        """``{segment: dofs}`` for the root and every bone with dofs, in file order."""
        out = {"root": self.root_order}
        out.update({b.name: b.dofs for b in self.bones if b.dofs})
        return out

    def forward_kinematics(self, channels, channel_names=None, *, degrees=None, fill_missing=False):
        unsupported = getattr(self, "_unsupported", None)
        if unsupported:
            raise InvalidValueError(f"forward kinematics supports rotation dofs only; bone {unsupported[0]} "
                                    f"has {', '.join(unsupported[1])}")
        return super().forward_kinematics(channels, channel_names, degrees=degrees, fill_missing=fill_missing)

    forward_kinematics.__doc__ = Skeleton.forward_kinematics.__doc__


def make_asf_skeleton(bones: Iterable[AsfBone | Mapping], hierarchy: Mapping[str, Sequence[str]]
                      | Sequence[tuple[str, Sequence[str]]], **fields) -> AsfSkeleton:
    """Build an :class:`AsfSkeleton` in code.

    Args:
        bones: :class:`AsfBone` values or dicts of its fields (``name``, ``direction``, ``length``,
            optional ``axis``, ``axis_order``, ``dofs``, ``limits``).
        hierarchy: ``{parent: [children...]}`` with ``"root"`` as the top parent.
        **fields: other :class:`AsfSkeleton` fields (``root_order``, ``units``, ``name``, ...).

    Examples:
        >>> sk = make_asf_skeleton(
        ...     [dict(name="thigh", direction=(0, -1, 0), length=2.0, dofs=("rx",)),
        ...      dict(name="shin", direction=(0, -1, 0), length=1.0, dofs=("rx",))],
        ...     {"root": ["thigh"], "thigh": ["shin"]})
        >>> sk.joint_names, sk.channel_names[-2:]
        (('root', 'thigh', 'shin'), ('thigh_rx', 'shin_rx'))
    """
    built = []
    for i, b in enumerate(bones, start=1):
        if isinstance(b, AsfBone):
            built.append(b)
        else:
            kw = dict(b)
            kw.setdefault("id", i)
            built.append(AsfBone(**kw))
    return AsfSkeleton(bones=tuple(built), hierarchy=hierarchy, **fields)


# --------------------------------------------------------------------------- BVH


BVH_CHANNEL_TO_DOF = {"xposition": "tx", "yposition": "ty", "zposition": "tz",
                      "xrotation": "rx", "yrotation": "ry", "zrotation": "rz"}
DOF_TO_BVH_CHANNEL = {"tx": "Xposition", "ty": "Yposition", "tz": "Zposition",
                      "rx": "Xrotation", "ry": "Yrotation", "rz": "Zrotation"}


@dataclass(frozen=True)
class BvhJoint:
    """One BVH joint.

    Attributes:
        name: joint name (``"<parent>_end"`` for End Sites).
        parent: index of the parent joint in :attr:`BvhSkeleton.joints`, -1 for the root.
        offset: ``OFFSET`` from the parent joint.
        dofs: channels in file order as dofs (``tx ty tz rx ry rz``); empty for End Sites.
        end_site: True for an ``End Site`` block.
    """

    name: str
    parent: int
    offset: tuple[float, float, float]
    dofs: tuple[str, ...] = ()
    end_site: bool = False

    def __post_init__(self):
        object.__setattr__(self, "offset", _tuple3(self.offset, f"joint {self.name} offset"))
        dofs = tuple(str(d).lower() for d in self.dofs)
        if len(set(dofs)) != len(dofs) or any(d not in TRANSLATION_DOFS + ROTATION_DOFS for d in dofs):
            raise InvalidValueError(f"joint {self.name} channels must be distinct tx ty tz rx ry rz, got {dofs}")
        if self.end_site and dofs:
            raise InvalidValueError(f"End Site {self.name} cannot have channels")
        object.__setattr__(self, "dofs", dofs)


@dataclass(frozen=True)
class BvhSkeleton(Skeleton):
    """A BVH hierarchy; joints in file (depth-first) order, so parents precede children."""

    joints: tuple[BvhJoint, ...]
    kind: str = field(default="bvh", init=False, repr=False)

    def __post_init__(self):
        joints = tuple(self.joints)
        object.__setattr__(self, "joints", joints)
        if not joints:
            raise InvalidValueError("a BVH skeleton needs at least one joint")
        names = set()
        plan = []
        for j, jt in enumerate(joints):
            if jt.name in names:
                raise InvalidValueError(f"duplicate BVH joint name {jt.name!r}")
            names.add(jt.name)
            if (j == 0) != (jt.parent == -1) or jt.parent >= j:
                raise InvalidValueError(f"joint {jt.name!r}: parent index {jt.parent} must be -1 for the first "
                                        f"joint only and precede the joint otherwise")
            if jt.parent >= 0 and joints[jt.parent].end_site:
                raise InvalidValueError(f"joint {jt.name!r} has an End Site as parent")
            rot = [d for d in jt.dofs if d in ROTATION_DOFS]
            trans = tuple(f"{jt.name}_{d}" if d in jt.dofs else None for d in TRANSLATION_DOFS)
            plan.append(_JointPlan(jt.parent, np.array(jt.offset), None, "".join(d[1] for d in rot),
                                   tuple(f"{jt.name}_{d}" for d in rot), np.array(jt.offset), trans, False))
        object.__setattr__(self, "_plan", tuple(plan))
        object.__setattr__(self, "_joint_names", tuple(jt.name for jt in joints))
        object.__setattr__(self, "_channel_names", tuple(f"{jt.name}_{d}" for jt in joints for d in jt.dofs))


# --------------------------------------------------------------------------- body parts

BODY_PARTS = ("left_leg", "right_leg", "left_arm", "right_arm", "torso", "head")

_CMU_PARTS = {
    **{b: "left_leg" for b in ("lhipjoint", "lfemur", "ltibia", "lfoot", "ltoes")},
    **{b: "right_leg" for b in ("rhipjoint", "rfemur", "rtibia", "rfoot", "rtoes")},
    **{b: "left_arm" for b in ("lclavicle", "lhumerus", "lradius", "lwrist", "lhand", "lfingers", "lthumb")},
    **{b: "right_arm" for b in ("rclavicle", "rhumerus", "rradius", "rwrist", "rhand", "rfingers", "rthumb")},
    **{b: "torso" for b in ("root", "lowerback", "upperback", "thorax")},
    **{b: "head" for b in ("lowerneck", "upperneck", "head")},
}
_LEG_WORDS = ("upleg", "leg", "thigh", "knee", "shin", "calf", "foot", "toe", "ankle", "hip", "femur", "tibia")
_ARM_WORDS = ("shoulder", "shldr", "clavicle", "collar", "arm", "humerus", "elbow", "radius", "wrist", "hand",
              "finger", "thumb", "index", "middle", "ring", "pinky", "palm")
_HEAD_WORDS = ("neck", "head", "jaw", "eye", "nose", "skull")
_TORSO_WORDS = ("hips", "hip", "pelvis", "root", "spine", "chest", "back", "abdomen", "waist", "torso", "thorax")
_SIDE = re.compile(r"^(?:([Ll]eft|[Rr]ight|LEFT|RIGHT)[_\-.: ]?|([LlRr])[_\-.:]|([LlRr])(?=[A-Z]))(.*)$")
_SUFFIX = re.compile(r"^(.*?)(?:[_\-.: ](left|right|[lr]))$", re.IGNORECASE)


def _classify_joint(joint: str) -> str | None:
    """Body part of a joint name (CMU bone names exactly, other names by keywords)."""
    if joint in _CMU_PARTS:
        return _CMU_PARTS[joint]
    base = joint.rsplit(":", 1)[-1]  # drop namespaces like "mixamorig:"
    if base.endswith("_end"):
        base = base[:-4]
    side, rest = None, base
    m = _SIDE.match(base)
    if m and (m.group(1) or m.group(2) or m.group(3)):
        side = (m.group(1) or m.group(2) or m.group(3))[0].lower()
        rest = m.group(4)
    else:
        m = _SUFFIX.match(base)
        if m:
            side, rest = m.group(2)[0].lower(), m.group(1)
        elif base[:1] in "lr" and any(base[1:].lower().startswith(w) for w in _LEG_WORDS + _ARM_WORDS):
            side, rest = base[0], base[1:]  # CMU-like lowercase: lfemur, rhand
    low = rest.lower()
    if side:
        limb = "leg" if any(w in low for w in _LEG_WORDS) else "arm" if any(w in low for w in _ARM_WORDS) else None
        if limb:
            return f"{'left' if side == 'l' else 'right'}_{limb}"
    if any(w in low for w in _HEAD_WORDS):
        return "head"
    if any(w in low for w in _TORSO_WORDS):
        return "torso"
    return None


def body_part_channels(skeleton_or_channel_names) -> dict[str, list[str]]:
    """Group channels by body part.

    Args:
        skeleton_or_channel_names: a :class:`Skeleton`, a :class:`~posehmm.data.motion.Motion` or a
            sequence of ``"<joint>_<dof>"`` channel names.

    Returns:
        ``{part: [channel names]}`` for every part in :data:`BODY_PARTS` (lists may be empty), in the
        input channel order, plus ``"other"`` only when some channel matches no part.
    """
    obj = skeleton_or_channel_names
    if isinstance(obj, Motion):
        names = obj.channel_names
    elif isinstance(obj, Skeleton):
        names = obj.channel_names
    elif isinstance(obj, str):
        raise InvalidValueError("body_part_channels needs a skeleton, a motion or a list of channel names, got a string")
    else:
        names = tuple(obj)
    out: dict[str, list[str]] = {p: [] for p in BODY_PARTS}
    for n in names:
        joint = n.rsplit("_", 1)[0] if "_" in n else n
        part = _classify_joint(joint)
        out.setdefault(part or "other", []).append(n)
    return out
