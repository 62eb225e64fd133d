"""A self-contained interactive HTML viewer of motion: real files, model samples, reconstructions.

The Python side is small: each :class:`Panel` (3-D joint positions, bones, optional highlighted
joints, an optional "ghost" skeleton drawn behind, and channel traces) becomes JSON, written into
the page template ``viewer_template.html``. The page draws the stick figures itself on a 2-D
canvas with an orthographic camera (orbit by dragging, zoom by scrolling, one camera for all
panels), with play/pause, a frame slider, speed control and the traces under each figure. It
loads nothing from the network and needs no WebGL, so it opens the same in any browser, offline,
on a remote desktop or headless.

Long sequences are decimated *for display* (every ``stride``-th frame, at most ``max_frames``
per panel, at ``fps / stride``); the page states each panel's source frame numbers. Positions are
rounded to 0.1 mm-scale precision (4 significant decimals of the data's units).
"""

from __future__ import annotations

import html
import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from .._files import atomic_write_text
from ..errors import InvalidValueError, ShapeError

__all__ = ["Panel", "Trace", "motion_panel", "reconstruction_panel", "viewer_html", "write_viewer", "TEMPLATE", "CMU_ACKNOWLEDGEMENT"]

TEMPLATE = "viewer_template.html"
CMU_ACKNOWLEDGEMENT = ("The data used in this project was obtained from mocap.cs.cmu.edu. The database was created "
                       "with funding from NSF EIA-0196217.")
TRUTH_COLOR, IMPUTED_COLOR, SERIES_COLORS = "#9a9a9a", "#e8710a", ("#1f4e8c", "#2ca02c", "#9467bd", "#8c564b")


@dataclass
class Trace:
    """One channel under a figure: ``series`` of ``(label, (T,) values, colour)``; ``shade`` an
    optional ``(first, last)`` frame range to shade (e.g. the hidden frames)."""

    name: str
    series: list[tuple[str, np.ndarray, str]]
    shade: tuple[int, int] | None = None


@dataclass
class Panel:
    """One figure of the viewer.

    Attributes:
        title: shown above the figure.
        positions: ``(T, J, 3)`` Y-up joint positions (NaN = not drawn).
        parents: ``(J,)`` parent of each joint (-1: root), or None for points without bones.
        fps: frame rate of ``positions``.
        highlight: optional ``(J,)`` bool: joints (and the bones to them) drawn in orange.
        ghost: optional ``(T, J, 3)`` positions drawn in grey behind (the truth of a reconstruction).
        traces: channel traces drawn under the figure.
        trace_unit: unit of the traces' values (for the legend).
    """

    title: str
    positions: np.ndarray
    parents: np.ndarray | None
    fps: float
    highlight: np.ndarray | None = None
    ghost: np.ndarray | None = None
    traces: list[Trace] = field(default_factory=list)
    trace_unit: str = "degrees"

    def check(self, where: str) -> None:
        p = np.asarray(self.positions)
        if p.ndim != 3 or p.shape[2] != 3 or p.shape[0] < 1 or p.shape[1] < 1:
            raise ShapeError(f"{where}: positions must have shape (T, J, 3) with T, J >= 1, got {p.shape}")
        j = p.shape[1]
        if self.parents is not None and np.shape(self.parents) != (j,):
            raise ShapeError(f"{where}: parents must have shape ({j},), got {np.shape(self.parents)}")
        if self.highlight is not None and np.shape(self.highlight) != (j,):
            raise ShapeError(f"{where}: highlight must have shape ({j},), got {np.shape(self.highlight)}")
        if self.ghost is not None and np.shape(self.ghost) != p.shape:
            raise ShapeError(f"{where}: ghost must have the positions' shape {p.shape}, got {np.shape(self.ghost)}")
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise InvalidValueError(f"{where}: fps must be positive, got {self.fps}")
        for tr in self.traces:
            for label, values, _ in tr.series:
                if np.shape(values) != (p.shape[0],):
                    raise ShapeError(f"{where}: trace {tr.name!r} ({label}) must have {p.shape[0]} values, "
                                     f"got shape {np.shape(values)}")


def _rounded(a: np.ndarray, digits: int) -> list:
    flat = np.round(np.asarray(a, np.float64).ravel(), digits)
    return [None if not math.isfinite(v) else float(v) for v in flat.tolist()]


def _floor(p: np.ndarray) -> dict | None:
    finite = p[np.all(np.isfinite(p), axis=-1)]
    if finite.size == 0:
        return None
    lo, hi = finite.min(axis=0), finite.max(axis=0)
    pad = 0.15 * max(hi[0] - lo[0], hi[2] - lo[2], hi[1] - lo[1], 1e-9)
    return {"x0": float(lo[0] - pad), "x1": float(hi[0] + pad), "z0": float(lo[2] - pad), "z1": float(hi[2] + pad),
            "y": float(lo[1])}


def _azimuth(panels: Sequence[Panel]) -> float:
    """A side view of the first panel's root travel (joint 0), or -35 degrees for motion in place."""
    p = np.asarray(panels[0].positions, np.float64)
    root = p[:, 0, [0, 2]]
    ok = np.all(np.isfinite(root), axis=1)
    if ok.sum() < 2:
        return -35.0
    d = root[ok][-1] - root[ok][0]
    height = float(np.nanmax(p[..., 1]) - np.nanmin(p[..., 1])) if np.isfinite(p[..., 1]).any() else 0.0
    if np.hypot(*d) < 0.5 * max(height, 1e-9):
        return -35.0
    return float(np.rad2deg(np.arctan2(-d[1], d[0])))


def _panel_json(panel: Panel, max_frames: int) -> dict:
    p = np.asarray(panel.positions, np.float64)
    t = p.shape[0]
    stride = max(1, math.ceil(t / max_frames))
    keep = np.arange(0, t, stride)
    scale = float(np.nanmax(np.abs(p))) if np.isfinite(p).any() else 1.0
    digits = max(0, 4 - int(math.floor(math.log10(max(scale, 1e-12)))))
    out = {"title": panel.title, "frames": int(keep.size), "fps": float(panel.fps) / stride, "source_frames": int(t), "stride": int(stride),
           "joints": int(p.shape[1]), "positions": _rounded(p[keep], digits),
           "parents": None if panel.parents is None else [int(v) for v in np.asarray(panel.parents)],
           "highlight": None if panel.highlight is None else [bool(v) for v in np.asarray(panel.highlight)],
           "ghost": None if panel.ghost is None else _rounded(np.asarray(panel.ghost, np.float64)[keep], digits),
           "floor": _floor(p), "trace_unit": panel.trace_unit, "traces": []}
    for tr in panel.traces:
        shade = None if tr.shade is None else [int(tr.shade[0]) // stride, int(tr.shade[1]) // stride]
        out["traces"].append({"name": tr.name, "shade": shade,
                              "series": [{"label": label, "color": color, "values": _rounded(np.asarray(v)[keep], 3)}
                                         for label, v, color in tr.series]})
    return out


def viewer_html(panels: Sequence[Panel], *, title: str = "posehmm viewer", max_frames: int = 2000,
                acknowledgement: str | None = None, view_size: tuple[int, int] = (480, 480),
                trace_height: int = 160) -> str:
    """The viewer page for ``panels`` as one HTML string (data as JSON inside the template).

    Args:
        panels: one or more :class:`Panel`.
        title: page title.
        max_frames: frames per panel kept for display (decimated by a whole stride beyond that).
        acknowledgement: a line printed under the panels (e.g. :data:`CMU_ACKNOWLEDGEMENT`).
        view_size: ``(width, height)`` of each figure in CSS pixels.
        trace_height: height of each panel's trace area.
    """
    panels = list(panels)
    if not panels:
        raise InvalidValueError("the viewer needs at least one panel")
    if int(max_frames) < 2:
        raise InvalidValueError(f"max_frames must be >= 2, got {max_frames}")
    for i, panel in enumerate(panels):
        panel.check(f"panel {i} ({panel.title!r})")
    specs = [_panel_json(p, int(max_frames)) for p in panels]
    fps = max(spec["fps"] for spec in specs)          # the page's clock; each panel keeps its own rate
    payload = {"title": title, "fps": fps, "azimuth": _azimuth(panels), "panels": specs,
               "acknowledgement": acknowledgement or "", "view_width": int(view_size[0]),
               "view_height": int(view_size[1]), "trace_height": int(trace_height)}
    text = json.dumps(payload, separators=(",", ":"), allow_nan=False)
    text = text.replace("<", "\\u003c")            # nothing in the data can open or close a script element
    template = resources.files("posehmm.viz").joinpath(TEMPLATE).read_text(encoding="utf-8")
    return _fill_template(template, {"TITLE": html.escape(title, quote=True), "DATA": text})


_MARKER = re.compile(r"__POSEHMM_([A-Z]+)__")


def _fill_template(template: str, values: dict[str, str]) -> str:
    """``template`` with each ``__POSEHMM_<KEY>__`` marker replaced by ``values[KEY]``, in one pass.

    The replacement text is never scanned again, so a value (a user's title, the JSON payload)
    that contains a marker cannot pull another value into the page; every marker of the
    template must have a value and every value must have exactly one marker.
    """
    found = [m.group(1) for m in _MARKER.finditer(template)]
    if sorted(found) != sorted(values):
        raise RuntimeError(f"viewer template markers {found} do not match the values {sorted(values)}")
    return _MARKER.sub(lambda m: values[m.group(1)], template)


def write_viewer(panels: Sequence[Panel], out, **kwargs) -> Path:
    """Write :func:`viewer_html` to ``out`` (``.html``), atomically; returns the path."""
    out = Path(out)
    if out.suffix.lower() not in (".html", ".htm"):
        raise InvalidValueError(f"{out}: the viewer is an .html file")
    atomic_write_text(out, viewer_html(panels, **kwargs))
    return out


def _angle_traces(motion, names: Sequence[str] | None, limit: int) -> list[Trace]:
    ch = np.asarray(motion.channels, np.float64)
    all_names = list(motion.channel_names)
    if names is None:                                 # the most varying rotation channels
        rot = [i for i, n in enumerate(all_names) if not n.endswith(("_tx", "_ty", "_tz"))] or list(range(len(all_names)))
        order = sorted(rot, key=lambda i: -float(np.nanstd(ch[:, i])))
        idx = order[:limit]
    else:
        idx = [all_names.index(n) for n in names if n in all_names][:limit]
    return [Trace(all_names[i], [("motion", ch[:, i], SERIES_COLORS[k % len(SERIES_COLORS)])]) for k, i in enumerate(idx)]


def motion_panel(motion, title: str | None = None, *, skeleton=None, traces: int = 3) -> Panel:
    """A :class:`Panel` of a :class:`~posehmm.data.motion.Motion` (forward kinematics of its
    skeleton, or its markers), with the ``traces`` most varying channels under it."""
    from .animate import motion_positions

    pos, parents = motion_positions(motion, skeleton)
    return Panel(title or str(motion.source or "motion"), pos, parents, float(motion.frame_rate),
                 traces=_angle_traces(motion, None, int(traces)),
                 trace_unit="degrees" if parents is not None else "data units")


def reconstruction_panel(truth_motion, imputed_motion, hidden_joints: set[str], hidden_frames: tuple[int, int],
                         title: str, *, skeleton=None, channels: Sequence[str] = (), traces: int = 3) -> Panel:
    """A reconstruction: the imputed motion with the hidden joints in orange, the truth in grey
    behind it, and the hidden channels' truth and imputation as traces (hidden frames shaded)."""
    from .animate import motion_positions

    pos, parents = motion_positions(imputed_motion, skeleton)
    ghost, _ = motion_positions(truth_motion, skeleton)
    sk = skeleton if skeleton is not None else imputed_motion.skeleton
    joint_names = list(getattr(sk, "joint_names", []) or [])
    highlight = np.array([n in hidden_joints for n in joint_names], bool) if joint_names else None
    names = list(truth_motion.channel_names)
    rows = np.arange(np.asarray(truth_motion.channels).shape[0])
    outside = (rows < hidden_frames[0]) | (rows > hidden_frames[1])
    tr = []
    for n in list(channels)[:traces]:
        if n in names:
            i = names.index(n)
            tr.append(Trace(n, [("truth", np.asarray(truth_motion.channels, np.float64)[:, i], TRUTH_COLOR),
                                ("imputed", np.where(outside, np.nan,
                                                     np.asarray(imputed_motion.channels, np.float64)[:, i]),
                                 IMPUTED_COLOR)],
                            shade=hidden_frames))
    return Panel(title, pos, parents, float(imputed_motion.frame_rate), highlight=highlight, ghost=ghost, traces=tr)
