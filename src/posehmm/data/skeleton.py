"""Skeletons (ASF and BVH): their definitions and the kinematic conventions (pure NumPy).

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

The pieces live in sibling modules and are importable from here too: the :class:`Skeleton` base
class and its forward kinematics in :mod:`posehmm.data.kinematics`, the Euler-angle rotations
(:func:`rotation_matrices`, :func:`matrices_to_euler`; SciPy's ``Rotation``) in
:mod:`posehmm.data.rotations`, and :func:`body_part_channels` / :data:`BODY_PARTS` in
:mod:`posehmm.data.body_parts`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

import numpy as np

from ..errors import InvalidValueError
from .body_parts import BODY_PARTS, body_part_channels
from .kinematics import JointPlan, Skeleton
from .motion import MAX_ABS_VALUE, bound_text
from .rotations import axis_frame, matrices_to_euler, rotation_matrices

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


# --------------------------------------------------------------------------- ASF


def _tuple3(v, what: str) -> tuple[float, float, float]:
    """3 finite numbers within ±MAX_ABS_VALUE (:mod:`posehmm.data.motion`): they meet the channels in
    forward kinematics, where a larger one overflows to inf and NaN."""
    try:
        out = tuple(float(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v))
    except (TypeError, ValueError):
        raise InvalidValueError(f"{what} must be 3 finite numbers, got {v!r}") from None
    if len(out) != 3 or not all(math.isfinite(x) for x in out):
        raise InvalidValueError(f"{what} must be 3 finite numbers, got {v!r}")
    if any(abs(x) > MAX_ABS_VALUE for x in out):
        raise InvalidValueError(f"{what} must be 3 numbers within ±{bound_text()}, got {v!r}")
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
        if not math.isfinite(length) or not 0 <= length <= MAX_ABS_VALUE:
            raise InvalidValueError(f"bone {self.name} length must be a number from 0 to {bound_text()}, "
                                    f"got {self.length!r}")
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
        if any(math.isnan(x) or (math.isfinite(x) and abs(x) > MAX_ABS_VALUE) for lim in limits for x in lim):
            raise InvalidValueError(f"bone {self.name} limits must be numbers within ±{bound_text()} or ±inf, "
                                    f"got {limits}")
        if limits and len(limits) != len(dofs):
            raise InvalidValueError(f"bone {self.name} has {len(dofs)} dofs but {len(limits)} limits")
        object.__setattr__(self, "limits", limits)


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
        frame = {"root": axis_frame(self.root_orientation, self.root_axis_order, degrees=degrees)}
        for b in bones:
            frame[b.name] = axis_frame(b.axis, b.axis_order, degrees=degrees)
        plan = []
        for n in order:
            c = frame[n]
            if n == "root":
                # H_root = C_root @ M_root; the root sits at position + t (no rotation of its offset).
                seq = [d for d in ro if d in ROTATION_DOFS][::-1]
                trans = tuple(f"root_{d}" if d in ro else None for d in TRANSLATION_DOFS)
                plan.append(JointPlan(-1, np.array(self.root_position), c,
                                       "".join(d[1] for d in seq), tuple(f"root_{d}" for d in seq),
                                       np.array(self.root_position), trans, False))
                continue
            b = by_name[n]
            if any(d in TRANSLATION_DOFS + ("l",) for d in b.dofs):
                object.__setattr__(self, "_unsupported", (n, [d for d in b.dofs if d not in ROTATION_DOFS]))
            # Fixed-axis order: the first dof is applied first, so it is the rightmost factor.
            seq = [d for d in b.dofs if d in ROTATION_DOFS][::-1]
            # H_b = G_b C_b = H_parent C_parent^T C_b M_b; bone end = p_parent + H_b (C_b^T v_b).
            pre = frame[parent_of[n]].T @ c
            v = np.array(b.direction) * b.length
            plan.append(JointPlan(index[parent_of[n]], v, pre,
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
            plan.append(JointPlan(jt.parent, np.array(jt.offset), None, "".join(d[1] for d in rot),
                                   tuple(f"{jt.name}_{d}" for d in rot), np.array(jt.offset), trans, False))
        object.__setattr__(self, "_plan", tuple(plan))
        object.__setattr__(self, "_joint_names", tuple(jt.name for jt in joints))
        object.__setattr__(self, "_channel_names", tuple(f"{jt.name}_{d}" for jt in joints for d in jt.dofs))
