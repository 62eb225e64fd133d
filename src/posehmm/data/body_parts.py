"""Body parts of skeleton joints and channels (CMU bone names exactly, other names by keywords).

Pure Python: :func:`body_part_channels` groups ``"<joint>_<dof>"`` channels into
:data:`BODY_PARTS` (the parts the reconstruction experiments hide); :func:`channel_body_parts`
gives the same groups as column indices.
"""

from __future__ import annotations

import re
from typing import Sequence

from ..errors import InvalidValueError
from .kinematics import Skeleton
from .motion import Motion

__all__ = ["BODY_PARTS", "body_part_channels", "channel_body_parts", "classify_joint"]

BODY_PARTS = ("left_leg", "right_leg", "left_arm", "right_arm", "torso", "head")
"""The body parts, in report order."""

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


def classify_joint(joint: str) -> str | None:
    """The body part of :data:`BODY_PARTS` a joint name belongs to, or None.

    CMU bone names map exactly; other names by side (``Left``/``l``/``_L`` ...) and keywords
    (``UpLeg``, ``Shoulder``, ``Neck``, ``Spine`` ...), after dropping a namespace (``mixamorig:``) and an
    ``_end`` suffix.
    """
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
        part = classify_joint(joint)
        out.setdefault(part or "other", []).append(n)
    return out


def channel_body_parts(channel_names: Sequence[str]) -> dict[str, list[int]]:
    """Map each body part of :data:`BODY_PARTS` to the indices of ``channel_names`` it contains.

    Uses :func:`body_part_channels` (CMU bone names, BVH joint names); channels that match no
    part (markers, unknown names) are in no group.
    """
    index = {n: i for i, n in enumerate(channel_names)}
    groups = body_part_channels(list(channel_names))
    return {p: [index[n] for n in groups.get(p, [])] for p in BODY_PARTS}
