"""Acclaim ASF skeletons and AMC motion (the CMU mocap format). Pure Python/NumPy.

* :func:`read_asf` / :func:`parse_asf`: ``.asf`` -> :class:`~posehmm.data.skeleton.AsfSkeleton`
  (units, root order, per-bone direction, length, axis, dof order and limits, hierarchy).
* :func:`read_amc` / :func:`parse_amc`: ``.amc`` + skeleton -> :class:`~posehmm.data.motion.Motion`
  with channels ``"<bone>_<dof>"`` in the order the first frame lists them (CMU: ``root_tx`` ...
  ``ltoes_rx``, 62 channels), values as written (degrees under ``:DEGREES``).

CRLF and LF line endings both work. CMU files do not store the frame rate; it is 120 fps.
An AMC can be read with another subject's ASF when the DOF layout matches (the CMU layout is
shared by all subjects), though forward kinematics then uses the other subject's bone lengths.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from ..errors import DataFormatError, InvalidValueError
from ._text import decode, load_text, parse_float, parse_floats, split_lines
from .motion import MAX_ABS_VALUE, Motion, bound_text, check_channel_bound, checked_frame_rate
from .skeleton import AsfBone, AsfSkeleton

__all__ = ["read_asf", "parse_asf", "read_amc", "parse_amc", "CMU_FRAME_RATE"]

CMU_FRAME_RATE = 120.0
_SECTIONS = (":version", ":name", ":units", ":documentation", ":root", ":bonedata", ":hierarchy")


# --------------------------------------------------------------------------- ASF


def read_asf(path) -> AsfSkeleton:
    """Parse an ASF skeleton file (see :func:`parse_asf`)."""
    text, source = load_text(path)
    return parse_asf(text, source)


def _tokens(line: str) -> list[str]:
    # The ASF spec treats commas and parentheses as whitespace.
    return line.replace("(", " ").replace(")", " ").replace(",", " ").split()


def parse_asf(text: str | bytes, source: str = "<asf>") -> AsfSkeleton:
    """Parse ASF text into an :class:`~posehmm.data.skeleton.AsfSkeleton`.

    Raises:
        DataFormatError: ``"<source>:<line>: expected ..."`` for a missing section, a malformed
            field, an unknown bone in the hierarchy, a dof/limit count mismatch, or a root
            ``position``/``orientation``, bone ``direction``, ``length``, ``axis`` or finite
            ``limits`` value beyond ``MAX_ABS_VALUE`` (:mod:`posehmm.data.motion`; the message
            names the bone and the field).
    """
    lines = split_lines(decode(text))
    fields: dict = {"name": "skeleton", "version": "1.10", "documentation": ""}
    units: list[tuple[str, str]] = []
    root: dict = {}
    bones: list[AsfBone] = []
    hierarchy: list[tuple[str, tuple[str, ...]]] = []
    seen: set[str] = set()
    section = None
    doc: list[str] = []
    bone: dict | None = None
    bone_line = 0
    in_hier = False
    hier_line = 0
    limits_open = False  # inside a multi-line "limits" list
    for lineno, raw in enumerate(lines, start=1):
        where = f"{source}:{lineno}"
        line = raw.rstrip("\r")
        if section == ":documentation" and not line.lstrip().startswith(":"):
            doc.append(line.strip())
            continue
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        if line.startswith(":"):
            key, _, rest = line.partition(" ")
            key = key.lower()
            if bone is not None:
                raise DataFormatError(f"{source}:{bone_line}: bone block has no 'end' before {key}")
            if in_hier:
                raise DataFormatError(f"{source}:{hier_line}: hierarchy block has no 'end' before {key}")
            section = key
            seen.add(key)
            rest = rest.strip()
            if key in (":version", ":name"):
                if not rest:
                    raise DataFormatError(f"{where}: expected a value after {key}")
                fields[key[1:]] = rest
            elif key not in _SECTIONS:
                pass  # unknown section (e.g. :skin): skipped up to the next keyword
            limits_open = False
            continue
        if section is None:
            raise DataFormatError(f"{where}: expected an ASF keyword such as ':version' or ':root', got {line[:40]!r}")
        toks = _tokens(line)
        if not toks:
            continue
        head = toks[0].lower()
        if section == ":units":
            if len(toks) != 2:
                raise DataFormatError(f"{where}: expected 'key value' in :units, got {line[:40]!r}")
            if head in ("mass", "length"):
                parse_float(toks[1], where, f"a number for units {head}")
            if head == "angle" and toks[1].lower() not in ("deg", "rad"):
                raise DataFormatError(f"{where}: expected angle unit 'deg' or 'rad', got {toks[1]!r}")
            units.append((head, toks[1]))
        elif section == ":root":
            if head == "order":
                root["order"] = tuple(t.lower() for t in toks[1:])
                root["order_line"] = lineno
            elif head == "axis":
                if len(toks) != 2:
                    raise DataFormatError(f"{where}: expected 'axis XYZ' in :root, got {line[:40]!r}")
                root["axis"] = toks[1]
                root["axis_line"] = lineno
            elif head in ("position", "orientation"):
                if len(toks) != 4:
                    raise DataFormatError(f"{where}: expected 3 numbers after {head}, got {len(toks) - 1}")
                root[head] = tuple(parse_floats(toks[1:], where, f"a number for root {head}", bounded=True))
            else:
                raise DataFormatError(f"{where}: expected order/axis/position/orientation in :root, got {toks[0]!r}")
        elif section == ":bonedata":
            if head == "begin":
                if bone is not None:
                    raise DataFormatError(f"{where}: 'begin' inside a bone block (missing 'end' for line {bone_line})")
                bone, bone_line, limits_open = {"limits": [], "limit_lines": []}, lineno, False
                continue
            if bone is None:
                raise DataFormatError(f"{where}: expected 'begin' of a bone block, got {toks[0]!r}")
            if head == "end":
                bones.append(_make_bone(bone, source, bone_line))
                bone, limits_open = None, False
                continue
            if limits_open and head not in ("id", "name", "direction", "length", "axis", "dof", "limits",
                                            "bodymass", "cofmass"):
                values = parse_floats(toks, where, "a limit value", allow_inf=True)
                bone["limits"].extend(values)
                bone["limit_lines"].extend([lineno] * len(values))
                continue
            limits_open = False
            if head == "id":
                if len(toks) != 2:
                    raise DataFormatError(f"{where}: expected 'id N'")
                try:
                    bone["id"] = int(toks[1])
                except ValueError:
                    raise DataFormatError(f"{where}: expected an integer bone id, got {toks[1]!r}") from None
            elif head == "name":
                if len(toks) != 2:
                    raise DataFormatError(f"{where}: expected 'name BONE' (one word)")
                bone["name"] = toks[1]
            elif head == "direction":
                if len(toks) != 4:
                    raise DataFormatError(f"{where}: expected 3 numbers after direction, got {len(toks) - 1}")
                bone["direction"] = tuple(parse_floats(toks[1:], where, "a direction number"))
                bone["direction_line"] = lineno
            elif head == "length":
                if len(toks) != 2:
                    raise DataFormatError(f"{where}: expected 'length L'")
                bone["length"] = parse_float(toks[1], where, "a bone length")
                bone["length_line"] = lineno
            elif head == "axis":
                if len(toks) != 5:
                    raise DataFormatError(f"{where}: expected 'axis ax ay az ORDER', got {line[:40]!r}")
                bone["axis"] = tuple(parse_floats(toks[1:4], where, "an axis angle"))
                bone["axis_order"] = toks[4]
                bone["axis_line"] = lineno
            elif head == "dof":
                bone["dofs"] = tuple(t.lower() for t in toks[1:])
                bone["dof_line"] = lineno
            elif head == "limits":
                values = parse_floats(toks[1:], where, "a limit value", allow_inf=True)
                bone["limits"].extend(values)
                bone["limit_lines"].extend([lineno] * len(values))
                bone["limits_line"] = lineno
                limits_open = True
            elif head in ("bodymass", "cofmass"):
                pass
            else:
                raise DataFormatError(f"{where}: unknown bone field {toks[0]!r}")
        elif section == ":hierarchy":
            if head == "begin":
                in_hier, hier_line = True, lineno
            elif head == "end":
                if not in_hier:
                    raise DataFormatError(f"{where}: 'end' without 'begin' in :hierarchy")
                in_hier = False
            elif not in_hier:
                raise DataFormatError(f"{where}: expected 'begin' in :hierarchy, got {toks[0]!r}")
            else:
                hierarchy.append((toks[0], tuple(toks[1:])))
        # other sections (:documentation handled above, unknown ones skipped)
    if bone is not None:
        raise DataFormatError(f"{source}:{bone_line}: bone block never closed with 'end' (file truncated?)")
    if in_hier:
        raise DataFormatError(f"{source}:{hier_line}: hierarchy block never closed with 'end' (file truncated?)")
    if ":root" not in seen or "order" not in root:
        raise DataFormatError(f"{source}: expected a ':root' section with an 'order' line")
    if ":bonedata" not in seen:
        raise DataFormatError(f"{source}: expected a ':bonedata' section")
    if bones and ":hierarchy" not in seen:
        raise DataFormatError(f"{source}: expected a ':hierarchy' section")
    root_axis = root.get("axis", "XYZ")
    try:
        return AsfSkeleton(
            bones=tuple(bones), hierarchy=tuple(hierarchy), root_order=root["order"], root_axis_order=root_axis,
            root_position=root.get("position", (0.0, 0.0, 0.0)),
            root_orientation=root.get("orientation", (0.0, 0.0, 0.0)),
            name=fields["name"], version=fields["version"], units=tuple(units) or AsfSkeleton.units,
            documentation="\n".join(doc).strip())
    except InvalidValueError as exc:
        raise DataFormatError(f"{source}: {exc}") from None


def _make_bone(b: dict, source: str, line: int) -> AsfBone:
    for key in ("name", "direction", "length"):
        if key not in b:
            raise DataFormatError(f"{source}:{line}: bone block has no '{key}' line")
    _check_bone_bounds(b, source)
    dofs = b.get("dofs", ())
    limits = b["limits"]
    if limits and len(limits) != 2 * len(dofs):
        raise DataFormatError(f"{source}:{b.get('limits_line', line)}: bone {b['name']}: expected "
                              f"{len(dofs)} (low high) limit pairs for dof {' '.join(dofs)}, got {len(limits)} values")
    try:
        return AsfBone(name=b["name"], direction=b["direction"], length=b["length"], axis=b.get("axis", (0, 0, 0)),
                       axis_order=b.get("axis_order", "XYZ"), dofs=dofs,
                       limits=tuple(zip(limits[0::2], limits[1::2])), id=b.get("id"))
    except InvalidValueError as exc:
        raise DataFormatError(f"{source}:{line}: {exc}") from None


def _check_bone_bounds(b: dict, source: str) -> None:
    """Refuse a bone's ``direction``, ``length``, ``axis`` or ``limits`` value beyond
    :data:`~posehmm.data.motion.MAX_ABS_VALUE` in magnitude (file units, axis angles and limits in
    the skeleton's angle unit), with ``"<source>:<line>: bone <name>: expected ..."``.

    These meet the channels in forward kinematics (``direction * length``, the axis rotations), where
    a 1e308 overflows to inf and then NaN positions; CMU files hold unit directions, lengths under 20,
    axis angles and limits within ±180. A limit may be ``-inf`` or ``inf`` (an unlimited dof, as in
    the ASF specification); a zero direction is a zero-length bone, as is ``length 0`` (directions
    are used as written, not normalised).
    """
    name = b["name"]
    checks = [("a direction component", b["direction"], [b["direction_line"]] * 3, False),
              ("a length", (b["length"],), [b["length_line"]], False)]
    if "axis" in b:
        checks.append(("an axis angle", b["axis"], [b["axis_line"]] * 3, False))
    checks.append(("a limit", b["limits"], b["limit_lines"], True))
    for what, values, lines, inf_ok in checks:
        for value, lineno in zip(values, lines):
            if abs(value) > MAX_ABS_VALUE and not (inf_ok and math.isinf(value)):
                extra = " (or -inf / inf)" if inf_ok else ""
                raise DataFormatError(f"{source}:{lineno}: bone {name}: expected {what} within ±{bound_text()}"
                                      f"{extra}, got {value:.6g}")


# --------------------------------------------------------------------------- AMC


def read_amc(path, asf, *, frame_rate: float = CMU_FRAME_RATE, allow_missing: bool = False) -> Motion:
    """Read an AMC motion file.

    Args:
        path: the ``.amc`` file.
        asf: its skeleton: an ASF path or an :class:`~posehmm.data.skeleton.AsfSkeleton` (another
            subject's ASF works when the DOF layout matches).
        frame_rate: frames per second (not stored in AMC files; CMU captures at 120).
        allow_missing: read a ``nan`` value as a missing value (NaN, counted in ``meta["missing"]``)
            instead of refusing it; ``inf`` is still refused.

    Returns:
        A :class:`Motion` with ``(T, C)`` channel values as written in the file, the skeleton,
        and ``meta`` keys ``format``, ``asf``, ``angle_unit``, ``first_frame`` (and ``missing``).

    Raises:
        DataFormatError: ``"<path>:<line>: ..."`` for an unknown bone, a wrong value count, a
            non-numeric value, a value beyond ``MAX_ABS_VALUE`` (:mod:`posehmm.data.motion`; the
            message names the channel and frame), a missing or repeated bone line, a bad frame
            number, a truncated last frame or no frames at all.
    """
    skeleton, asf_source = _skeleton(asf)
    text, source = load_text(path)
    return parse_amc(text, skeleton, source, frame_rate=frame_rate, asf_source=asf_source,
                     allow_missing=allow_missing)


def _skeleton(asf) -> tuple[AsfSkeleton, str | None]:
    if isinstance(asf, AsfSkeleton):
        return asf, None
    if asf is None:
        raise InvalidValueError("read_amc needs the skeleton: pass asf=<path to .asf> or an AsfSkeleton")
    return read_asf(asf), str(Path(asf))


def parse_amc(text: str | bytes, skeleton: AsfSkeleton, source: str = "<amc>", *,
              frame_rate: float = CMU_FRAME_RATE, asf_source: str | None = None,
              allow_missing: bool = False) -> Motion:
    """Parse AMC text with a given skeleton (see :func:`read_amc`; ``allow_missing`` reads ``nan`` as NaN)."""
    if not isinstance(skeleton, AsfSkeleton):
        raise InvalidValueError(f"skeleton must be an AsfSkeleton, got {type(skeleton).__name__}")
    frame_rate = checked_frame_rate(frame_rate)
    layout = skeleton.dof_layout()  # {segment: dofs}
    text = decode(text)
    header: list[str] = []
    angle_unit = skeleton.angle_unit
    # Header: comment and keyword lines up to the first frame number (scanned without splitting the file).
    pos, lineno, size = 0, 0, len(text)
    while pos < size:
        nl = text.find("\n", pos)
        nl = size if nl < 0 else nl
        s = text[pos:nl].strip()
        if s.isascii() and s.isdigit():
            break
        lineno += 1
        if s and not s.startswith(("#", ":")):
            raise DataFormatError(f"{source}:{lineno}: expected a header keyword (':DEGREES') or a frame number, "
                                  f"got {s[:40]!r}")
        if s.startswith(":"):
            header.append(s)
            key = s.upper()
            if key == ":DEGREES":
                angle_unit = "deg"
            elif key == ":RADIANS":
                angle_unit = "rad"
        pos = nl + 1
    if pos >= size:
        raise DataFormatError(f"{source}:{lineno + 1}: expected a frame number (the file has no frames)")
    meta = {"format": "amc", "asf": asf_source, "angle_unit": angle_unit,
            "first_frame": int(text[pos:nl].strip()), "header": header}
    fast = _parse_body_fast(text, pos, layout, allow_missing)
    if fast is not None:
        channel_names, data = fast
    else:
        lines = split_lines(text)
        channel_names, data = _parse_body(lines, lineno, layout, skeleton, source, allow_missing)
    if allow_missing:
        meta["missing"] = int(np.isnan(data).sum())
    check_channel_bound(data, channel_names, source, _amc_locator(text, lineno, meta["first_frame"], channel_names))
    return Motion(channels=data, channel_names=channel_names, frame_rate=frame_rate, skeleton=skeleton,
                  source=source if not source.startswith("<") else None, meta=meta)


# Number (or nan) tokens: stricter than the line parser, so any other file takes the slow path.
_TOKEN_RUN = r"((?:[ \t]++[-+0-9.eEnNaA]++){%d})[ \t]*+\r?\n"


def _amc_locator(text: str, first_index: int, first_frame: int, channel_names):
    """``locate(row, column)`` for :func:`~posehmm.data.motion.check_channel_bound`: the frame number
    written in the file and the line of the bone that holds the channel (found when asked: errors only)."""

    def locate(t: int, c: int) -> tuple[str, int | None]:
        frame = first_frame + t
        bone = channel_names[c].rsplit("_", 1)[0]
        lines = split_lines(text)
        in_frame = False
        for idx in range(first_index, len(lines)):
            parts = lines[idx].split()
            if not parts:
                continue
            if parts[0].isascii() and parts[0].isdigit():
                if in_frame:
                    break
                in_frame = int(parts[0]) == frame
            elif in_frame and parts[0] == bone:
                return f"frame {frame}", idx + 1
        return f"frame {frame}", None

    return locate


def _parse_body_fast(text: str, start: int, layout: dict,
                     allow_nan: bool = False) -> tuple[tuple[str, ...], np.ndarray] | None:
    """Regex fast path for the usual layout (same bone order in every frame, one line per bone).

    Returns None whenever anything deviates; the line-by-line parser then reads the file (and
    raises the precise error), so both paths accept exactly the same files.
    """
    head = text[start:start + 200 * (len(layout) + 2)].split("\n")
    first_number = head[0].strip()
    order = []
    for line in head[1:len(layout) + 2]:
        parts = line.split()
        if not parts or parts[0].isdigit():
            break
        order.append(parts[0])
    if sorted(order) != sorted(layout) or len(set(order)) != len(order):
        return None
    frame_re = re.compile(r"([0-9]+)[ \t]*\r?\n" + "".join(re.escape(b) + _TOKEN_RUN % len(layout[b]) for b in order))
    body = text if text.endswith("\n") else text + "\n"
    pos, end = start, len(body)
    expected = int(first_number)
    chunks: list[str] = []
    match = frame_re.match
    while pos < end:
        m = match(body, pos)
        if m is None or int(m.group(1)) != expected:
            return None
        chunks.append(" ".join(m.groups()[1:]))
        expected += 1
        pos = m.end()
    try:
        data = np.array(" ".join(chunks).split(), dtype=np.float64)
    except ValueError:
        return None
    if (np.isinf(data) if allow_nan else ~np.isfinite(data)).any():
        return None
    names = tuple(f"{seg}_{d}" for seg in order for d in layout[seg])
    return names, data.reshape(len(chunks), len(names))


def _parse_body(lines: list[str], i: int, layout: dict, skeleton: AsfSkeleton, source: str,
                allow_nan: bool = False):
    """Line-by-line AMC frames parser: any bone order per frame, blank lines, precise errors."""
    n = len(lines)
    ref_order: tuple[str, ...] | None = None
    flat: list[str] = []
    frame_lines: list[int] = []  # line index of each frame-number line
    first_frame = int(lines[i].strip())
    expected_frame = first_frame
    counts = {seg: len(d) for seg, d in layout.items()}
    while i < n:
        s = lines[i].strip()
        if not (s.isascii() and s.isdigit()):
            if not s:
                i += 1
                continue
            raise DataFormatError(f"{source}:{i + 1}: expected frame number {expected_frame}, got {s[:40]!r}")
        number = int(s)
        if number != expected_frame:
            raise DataFormatError(f"{source}:{i + 1}: expected frame number {expected_frame}, got {number}")
        frame_lines.append(i)
        names: list[str] = []
        values: list[list[str]] = []
        i += 1
        while i < n:
            parts = lines[i].split()
            if not parts:
                i += 1
                continue
            name = parts[0]
            if name.isascii() and name.isdigit():
                break
            k = counts.get(name)
            if k is None:
                what = "has no dofs in" if name in skeleton.joint_names else "is not in"
                raise DataFormatError(f"{source}:{i + 1}: unknown bone {name[:40]!r} (it {what} the skeleton "
                                      f"{skeleton.name!r}); expected one of {', '.join(counts)}")
            if len(parts) - 1 != k:
                raise DataFormatError(f"{source}:{i + 1}: expected {k} values for {name} "
                                      f"({' '.join(layout[name])}), got {len(parts) - 1}")
            names.append(name)
            values.append(parts[1:])
            i += 1
        order = tuple(names)
        if ref_order is None:
            if len(set(order)) != len(order) or len(order) != len(counts):
                _frame_error(source, frame_lines[-1], number, order, counts, i, i >= n)
            ref_order = order
        if order == ref_order:
            for v in values:
                flat.extend(v)
        else:
            if len(set(order)) != len(order) or set(order) != set(ref_order):
                _frame_error(source, frame_lines[-1], number, order, counts, i, i >= n)
            slot = {nm: v for nm, v in zip(order, values)}
            for nm in ref_order:
                flat.extend(slot[nm])
        expected_frame += 1

    assert ref_order is not None
    channel_names = tuple(f"{seg}_{d}" for seg in ref_order for d in layout[seg])
    num_frames = len(frame_lines)
    try:
        data = np.array(flat, dtype=np.float64)
        ok = not (np.isinf(data) if allow_nan else ~np.isfinite(data)).any()
    except ValueError:
        ok = False
    if not ok:
        _locate_bad_number(lines, frame_lines, source, allow_nan)
    return channel_names, data.reshape(num_frames, len(channel_names))


def _frame_error(source, frame_line, number, order, counts, end, at_eof) -> None:
    dup = sorted({nm for nm in order if order.count(nm) > 1})
    if dup:
        raise DataFormatError(f"{source}:{frame_line + 1}: frame {number} lists bone(s) {', '.join(dup)} twice")
    missing = [nm for nm in counts if nm not in order]
    raise DataFormatError(f"{source}:{end}: frame {number} (from line {frame_line + 1}) is missing the line(s) for "
                          f"{', '.join(missing)}" + (" (truncated file?)" if at_eof else ""))


def _locate_bad_number(lines, frame_lines, source, allow_nan: bool = False) -> None:
    start = frame_lines[0]
    for idx in range(start, len(lines)):
        parts = lines[idx].split()
        if not parts or (parts[0].isascii() and parts[0].isdigit()):
            continue
        parse_floats(parts[1:], f"{source}:{idx + 1}", f"a number for {parts[0][:40]}", allow_nan=allow_nan)
    raise DataFormatError(f"{source}: could not read the channel values")  # pragma: no cover
