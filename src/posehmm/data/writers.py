"""Write motion back to ASF/AMC and BVH, atomically (temp file in the target folder + ``os.replace``).

Numbers are written as the shortest text that reads back to the same float64 (``repr``), so
read -> write -> read reproduces channel values exactly; pass ``precision`` for shorter files.
A motion on an ASF skeleton can also be exported as BVH (:func:`asf_to_bvh`), which most tools
(Blender and others) open directly.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .._files import atomic_write_text
from ..errors import InvalidValueError
from .motion import Motion
from .rotations import axis_frame, matrices_to_euler, rotation_matrices
from .skeleton import DOF_TO_BVH_CHANNEL, AsfSkeleton, BvhJoint, BvhSkeleton

__all__ = ["write_asf", "write_amc", "write_bvh", "asf_to_bvh", "format_asf", "format_amc", "format_bvh"]


_TRAILING_ZERO = re.compile(r"\.0(?=, |$)")


def _texts(x: np.ndarray, precision: int | None) -> list[str]:
    """The text of every entry of ``x``, row-major, as :func:`_number` writes it: without
    ``precision`` the C ``repr`` of the whole list at once (the shortest round-trip text, a
    trailing ``.0`` dropped by one regular expression) instead of a Python call per number (``precision``
    is checked by :func:`_number`)."""
    values = np.asarray(x, np.float64).ravel().tolist()
    if precision is not None:
        f = _number(precision)
        return [f(v) for v in values]
    if not values:
        return []
    return _TRAILING_ZERO.sub("", repr(values)[1:-1]).split(", ")


def _number(precision: int | None):
    if precision is None:
        def fmt(x: float) -> str:
            r = repr(float(x))
            return r[:-2] if r.endswith(".0") else r
    else:
        if int(precision) < 1:
            raise InvalidValueError(f"precision must be >= 1 significant digits, got {precision}")
        spec = f".{int(precision)}g"

        def fmt(x: float) -> str:
            return format(float(x), spec)
    return fmt


# --------------------------------------------------------------------------- ASF


def format_asf(skeleton: AsfSkeleton, precision: int | None = None) -> str:
    """ASF text of a skeleton (the inverse of :func:`posehmm.data.asf_amc.parse_asf`)."""
    if not isinstance(skeleton, AsfSkeleton):
        raise InvalidValueError(f"an ASF needs an AsfSkeleton, got {type(skeleton).__name__}")
    f = _number(precision)
    out = ["# ASF file written by posehmm", f":version {skeleton.version}", f":name {skeleton.name}", ":units"]
    out += [f"  {k} {v}" for k, v in skeleton.units]
    if skeleton.documentation:
        out.append(":documentation")
        for line in skeleton.documentation.split("\n"):
            if line.lstrip().startswith(":"):
                raise InvalidValueError(f"ASF documentation lines cannot start with ':', got {line[:40]!r}")
            out.append(f"   {line}")
    out += [":root",
            f"   order {' '.join(d.upper() for d in skeleton.root_order)}",
            f"   axis {skeleton.root_axis_order}",
            f"   position {' '.join(f(v) for v in skeleton.root_position)}",
            f"   orientation {' '.join(f(v) for v in skeleton.root_orientation)}",
            ":bonedata"]
    for k, b in enumerate(skeleton.bones, start=1):
        out += ["  begin", f"     id {b.id if b.id is not None else k}", f"     name {b.name}",
                f"     direction {' '.join(f(v) for v in b.direction)}", f"     length {f(b.length)}",
                f"     axis {' '.join(f(v) for v in b.axis)} {b.axis_order}"]
        if b.dofs:
            out.append(f"    dof {' '.join(b.dofs)}")
        for i, (lo, hi) in enumerate(b.limits):
            out.append(f"    {'limits' if i == 0 else '      '} ({f(lo)} {f(hi)})")
        out.append("  end")
    out += [":hierarchy", "  begin"]
    out += [f"    {p} {' '.join(cs)}" for p, cs in skeleton.hierarchy if cs]
    out += ["  end", ""]
    return "\n".join(out)


def write_asf(path, skeleton: AsfSkeleton, *, precision: int | None = None) -> Path:
    """Write an ASF skeleton file; returns the path."""
    return atomic_write_text(path, format_asf(skeleton, precision))


# --------------------------------------------------------------------------- AMC


def _asf_columns(motion: Motion, skeleton: AsfSkeleton) -> list[tuple[str, list[int]]]:
    """``[(segment, [column per dof])]`` in the motion's segment order, checking every dof is present."""
    layout = skeleton.dof_layout()
    col = {n: i for i, n in enumerate(motion.channel_names)}
    extra = [n for n in motion.channel_names if n not in set(skeleton.channel_names)]
    if extra:
        raise InvalidValueError(f"motion channels not in the skeleton {skeleton.name!r}: {', '.join(extra[:8])}")
    missing = [n for n in skeleton.channel_names if n not in col]
    if missing:
        raise InvalidValueError(f"an AMC needs every skeleton dof; the motion lacks {', '.join(missing[:8])}"
                                f"{' ...' if len(missing) > 8 else ''}")
    seen, order = set(), []
    for n in motion.channel_names:
        seg = next(s for s in layout if n.startswith(s + "_") and n[len(s) + 1:] in layout[s])
        if seg not in seen:
            seen.add(seg)
            order.append(seg)
    return [(seg, [col[f"{seg}_{d}"] for d in layout[seg]]) for seg in order]


def format_amc(motion: Motion, skeleton: AsfSkeleton | None = None, *, asf_name: str = "skeleton.asf",
               precision: int | None = None) -> str:
    """AMC text of a motion with joint-angle channels (the inverse of ``parse_amc``)."""
    skeleton = skeleton if skeleton is not None else motion.skeleton
    if not isinstance(skeleton, AsfSkeleton):
        raise InvalidValueError("writing AMC needs an AsfSkeleton (motion.skeleton or skeleton=)")
    x = motion.channels
    if not np.isfinite(x).all():
        raise InvalidValueError("motion channels must be finite to write an AMC file")
    columns = _asf_columns(motion, skeleton)
    unit = motion.meta.get("angle_unit", skeleton.angle_unit)
    first = int(motion.meta.get("first_frame", 1))
    out = [f"#!OML:ASF {asf_name}", ":FULLY-SPECIFIED", ":RADIANS" if unit == "rad" else ":DEGREES"]
    # One template per frame: its number, then "segment v v v" per segment (the values in segment order).
    order = [c for _, cols in columns for c in cols]
    width = len(order)
    template = "\n".join(["{}"] + [seg.replace("{", "{{").replace("}", "}}") + (" {}" * len(cols) if cols else " ")
                                   for seg, cols in columns])
    text = _texts(x[:, order], precision)
    out += [template.format(first + t, *text[t * width:(t + 1) * width]) for t in range(x.shape[0])]
    out.append("")
    return "\n".join(out)


def write_amc(path, motion: Motion, skeleton: AsfSkeleton | None = None, *, asf_path=None,
              precision: int | None = None) -> tuple[Path, Path | None]:
    """Write an AMC file and (by default) its ASF.

    Args:
        path: the ``.amc`` to write.
        motion: joint-angle motion whose channels cover every dof of the skeleton.
        skeleton: default ``motion.skeleton``.
        asf_path: where to write the ASF; default ``path`` with suffix ``.asf``; ``False`` writes
            no ASF (the AMC header still names ``<stem>.asf``).
        precision: significant digits; None writes exact (round-trip) values.

    Returns:
        ``(amc_path, asf_path or None)``.
    """
    path = Path(path)
    skeleton = skeleton if skeleton is not None else motion.skeleton
    asf = path.with_suffix(".asf") if asf_path is None else (None if asf_path is False else Path(asf_path))
    text = format_amc(motion, skeleton, asf_name=(asf.name if asf else path.with_suffix(".asf").name),
                      precision=precision)
    written_asf = write_asf(asf, skeleton, precision=precision) if asf is not None else None
    return atomic_write_text(path, text), written_asf


# --------------------------------------------------------------------------- BVH


def asf_to_bvh(motion: Motion, skeleton: AsfSkeleton | None = None, *, rotation_order: str = "zyx") -> Motion:
    """Re-express an ASF/AMC motion on an equivalent BVH skeleton (same joint positions).

    Each ASF bone ``b`` becomes a BVH joint at the bone's start (offset = the parent bone's
    vector); its rotation channels are the Euler angles (``rotation_order``, BVH convention) of
    the bone's rotation relative to its parent, ``C_b @ M_b @ C_b^T``; leaf bones get an End Site
    at their end. The root keeps its position channels.
    """
    skeleton = skeleton if skeleton is not None else motion.skeleton
    if not isinstance(skeleton, AsfSkeleton):
        raise InvalidValueError("asf_to_bvh needs a motion on an AsfSkeleton")
    order = rotation_order.lower()
    if len(order) != 3 or sorted(order) != ["x", "y", "z"]:
        raise InvalidValueError(f"rotation_order must be a permutation of 'xyz', got {rotation_order!r}")
    degrees = motion.meta.get("angle_unit", skeleton.angle_unit) != "rad"
    x, names = motion.channels, motion.channel_names
    col = {n: i for i, n in enumerate(names)}
    t = x.shape[0]
    zeros = np.zeros(t)
    unit_deg = skeleton.angle_unit == "deg"
    layout = skeleton.dof_layout()
    joint_names = skeleton.joint_names
    parents = skeleton.parents
    children = {j: [] for j in range(len(joint_names))}
    for j, p in enumerate(parents):
        if p >= 0:
            children[int(p)].append(j)
    axis = {"root": axis_frame(skeleton.root_orientation, skeleton.root_axis_order, degrees=unit_deg)}
    vectors = {"root": np.zeros(3)}
    for b in skeleton.bones:
        axis[b.name] = axis_frame(b.axis, b.axis_order, degrees=unit_deg)
        vectors[b.name] = np.array(b.direction) * b.length

    def local_rotation(seg: str) -> np.ndarray:
        dofs = [d for d in layout.get(seg, ()) if d[0] == "r"][::-1]  # fixed axes: first dof rightmost
        if not dofs:
            return np.broadcast_to(np.eye(3), (t, 3, 3))
        ang = np.stack([x[:, col[f"{seg}_{d}"]] if f"{seg}_{d}" in col else zeros for d in dofs], axis=-1)
        m = rotation_matrices(ang, "".join(d[1] for d in dofs), degrees=degrees)
        c = axis[seg]
        return c @ m @ c.T

    joints: list[BvhJoint] = []
    columns: list[np.ndarray] = []
    channels = tuple(f"r{a}" for a in order)
    index_of: dict[int, int] = {}
    # Depth-first over the ASF joints (already parents-first) to keep BVH pre-order.
    stack = [0]
    while stack:
        j = stack.pop()
        name = joint_names[j]
        p = int(parents[j])
        if p < 0:
            dofs = ("tx", "ty", "tz") + channels
            offset = np.array(skeleton.root_position)
            trans = [x[:, col[f"root_{d}"]] if f"root_{d}" in col else zeros for d in ("tx", "ty", "tz")]
        else:
            dofs = channels
            offset = vectors[joint_names[p]]
            trans = []
        angles = matrices_to_euler(local_rotation(name), order, degrees=True)
        joints.append(BvhJoint(name=name, parent=-1 if p < 0 else index_of[p], offset=offset, dofs=dofs))
        index_of[j] = len(joints) - 1
        columns.extend(trans + [angles[:, k] for k in range(3)])
        if not children[j]:
            if p >= 0:
                joints.append(BvhJoint(name=f"{name}_end", parent=index_of[j], offset=vectors[name], end_site=True))
        stack.extend(reversed(children[j]))
    bvh = BvhSkeleton(joints=tuple(joints))
    data = np.stack(columns, axis=-1) if columns else np.zeros((t, 0))
    meta = {"format": "bvh", "angle_unit": "deg", "converted_from": motion.meta.get("format", "amc")}
    return Motion(channels=data, channel_names=bvh.channel_names, frame_rate=motion.frame_rate, skeleton=bvh,
                  source=motion.source, meta=meta)


def format_bvh(motion: Motion, skeleton: BvhSkeleton | None = None, *, precision: int | None = None) -> str:
    """BVH text of a motion on a BVH skeleton (the inverse of :func:`posehmm.data.bvh.parse_bvh`)."""
    skeleton = skeleton if skeleton is not None else motion.skeleton
    if not isinstance(skeleton, BvhSkeleton):
        raise InvalidValueError("writing BVH needs a BvhSkeleton (use asf_to_bvh for ASF motion)")
    if not np.isfinite(motion.channels).all():
        raise InvalidValueError("motion channels must be finite to write a BVH file")
    f = _number(precision)
    col = {n: i for i, n in enumerate(motion.channel_names)}
    missing = [n for n in skeleton.channel_names if n not in col]
    if missing:
        raise InvalidValueError(f"BVH needs every skeleton channel; the motion lacks {', '.join(missing[:8])}")
    x = motion.channels[:, [col[n] for n in skeleton.channel_names]]
    joints = skeleton.joints
    kids: dict[int, list[int]] = {i: [] for i in range(len(joints))}
    for i, jt in enumerate(joints):
        if jt.parent >= 0:
            kids[jt.parent].append(i)
    out = ["HIERARCHY"]
    # Iterative pre-order walk emitting opening lines, then closing braces.
    stack: list[tuple[int, int, bool]] = [(0, 0, False)]
    while stack:
        i, depth, closing = stack.pop()
        pad = "\t" * depth
        if closing:
            out.append(pad + "}")
            continue
        jt = joints[i]
        if jt.end_site:
            out.append(f"{pad}End Site")
        else:
            out.append(f"{pad}{'ROOT' if jt.parent < 0 else 'JOINT'} {jt.name}")
        out.append(pad + "{")
        out.append(f"{pad}\tOFFSET {' '.join(f(v) for v in jt.offset)}")
        if not jt.end_site:
            out.append(f"{pad}\tCHANNELS {len(jt.dofs)}" + "".join(" " + DOF_TO_BVH_CHANNEL[d] for d in jt.dofs))
        stack.append((i, depth, True))
        stack.extend((k, depth + 1, False) for k in reversed(kids[i]))
    frame_time = motion.meta.get("frame_time")
    if not (isinstance(frame_time, float) and abs(1.0 / frame_time - motion.frame_rate) <= 1e-9 * motion.frame_rate):
        frame_time = 1.0 / motion.frame_rate
    out += ["MOTION", f"Frames: {x.shape[0]}", f"Frame Time: {repr(float(frame_time))}"]
    text, width = _texts(x, precision), x.shape[1]
    out += [" ".join(text[t * width:(t + 1) * width]) for t in range(x.shape[0])]
    out.append("")
    return "\n".join(out)


def write_bvh(path, motion: Motion, skeleton: BvhSkeleton | None = None, *, precision: int | None = None,
              rotation_order: str = "zyx") -> Path:
    """Write a BVH file; an ASF motion is converted first with :func:`asf_to_bvh`."""
    skeleton = skeleton if skeleton is not None else motion.skeleton
    if isinstance(skeleton, AsfSkeleton):
        motion = asf_to_bvh(motion, skeleton, rotation_order=rotation_order)
        skeleton = motion.skeleton
    return atomic_write_text(path, format_bvh(motion, skeleton, precision=precision))
