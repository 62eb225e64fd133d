"""Stick-figure animations of joint positions: GIF, MP4 or a PNG strip of key frames.

matplotlib is imported lazily (Agg backend) inside the functions, so importing this module is
cheap. Several sequences are drawn side by side, each panel on fixed axes (one cube size for all
panels, each centred on its own sequence), Y up as in CMU and BVH files.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from .._files import atomic_path
from .._progress import progress_bar
from ..errors import InvalidValueError, ShapeError

__all__ = ["FORMATS", "animate_positions", "animate_motions", "motion_positions", "check_output_path"]

FORMATS = (".gif", ".mp4", ".png")


def check_output_path(out) -> Path:
    """``out`` as a Path after checking its extension (one of :data:`FORMATS`)."""
    p = Path(out)
    if p.suffix.lower() not in FORMATS:
        raise InvalidValueError(f"--out {p}: unsupported extension {p.suffix or '(none)'!r}; "
                                f"use one of {', '.join(FORMATS)}")
    return p


def motion_positions(motion, skeleton=None) -> tuple[np.ndarray, np.ndarray | None]:
    """``(positions (T, J, 3), parents (J,) or None)`` of a :class:`~posehmm.data.motion.Motion`.

    Uses forward kinematics of ``skeleton`` (default ``motion.skeleton``); a motion of markers
    (channels ``*_x, *_y, *_z``) gives its points with no bones (occluded markers are NaN).
    """
    sk = skeleton if skeleton is not None else motion.skeleton
    if sk is not None:
        return np.asarray(sk.forward_kinematics(motion), dtype=np.float64), np.asarray(sk.parents)
    names = motion.channel_names
    c = len(names)
    if c % 3 == 0 and all(names[i].endswith(("_x", "_y", "_z")[i % 3]) for i in range(c)):
        pos = motion.channels.reshape(motion.num_frames, c // 3, 3).copy()
        occluded = motion.meta.get("occluded")
        if occluded is not None and np.shape(occluded) == pos.shape[:2]:
            pos[np.asarray(occluded, dtype=bool)] = np.nan
        return pos, None
    fmt = motion.meta.get("format", "this")
    raise InvalidValueError(f"{motion.source or 'motion'}: {fmt} motion has no skeleton to animate (and its "
                            f"channels are not marker positions); animate AMC (with its ASF), BVH or marker files")


def animate_positions(positions, parents, out, *, fps: float = 30.0, titles: Sequence[str] | None = None,
                      max_frames: int | None = None, key_frames: int = 6, dpi: int = 72,
                      panel_size: float = 6.7, azim: float | None = None, elev: float = 10.0,
                      follow: bool = False, progress: bool = False, highlight=None) -> Path:
    """Animate one or more sequences of joint positions side by side.

    Args:
        positions: ``(T, J, 3)`` array or a list of them (``T`` and ``J`` may differ); Y is up.
        parents: ``(J,)`` parent index per joint (-1 for the root), a list of those (one per
            sequence), or None to draw points only.
        out: ``.gif`` (Pillow), ``.mp4`` (needs ffmpeg) or ``.png`` (a strip of ``key_frames``
            evenly spaced frames, one row per sequence).
        fps: frame rate of ``positions`` and of the output animation.
        max_frames: at most this many output frames: longer sequences are subsampled evenly
            (and the output frame rate lowered so playback stays real time).
        titles: one title per sequence.
        azim: camera azimuth in degrees about the vertical axis (0 looks along -Z with +X to
            the right); default per sequence: a side view of the root's travel, or -35 for
            motion in place.
        elev: camera elevation in degrees.
        follow: keep the root horizontally centred (axes then fixed relative to the body)
            instead of fixed world axes.
        dpi: resolution, in dots per inch (20 to 1200).
        panel_size: height of each panel in inches (the default, 6.7 in at 72 dpi, gives panels
            482 pixels high); titles are wrapped to the panel's width.
        progress: a progress bar of the written frames on stderr.
        highlight: optional, per sequence, joint indices (or None) whose bones (the bone ending at
            the joint) are drawn in another colour, e.g. an imputed body part.

    Returns:
        ``out`` as a Path (written atomically: a temporary file in the same folder, then
        ``os.replace``).

    Raises:
        InvalidValueError: bad extension, ``.mp4`` without ffmpeg, empty input.
        ShapeError: positions are not ``(T, J, 3)`` or parents do not match ``J``.
    """
    out = check_output_path(out)
    if not 20 <= int(dpi) <= 1200:
        raise InvalidValueError(f"dpi must be between 20 and 1200, got {dpi}")
    seqs = [positions] if isinstance(positions, np.ndarray) and positions.ndim == 3 else list(positions)
    seqs = [np.asarray(p, dtype=np.float64) for p in seqs]
    if not seqs:
        raise InvalidValueError("animate_positions needs at least one sequence")
    for i, p in enumerate(seqs):
        if p.ndim != 3 or p.shape[2] != 3 or p.shape[0] == 0 or p.shape[1] == 0:
            raise ShapeError(f"positions[{i}] must have shape (T, J, 3) with T, J >= 1, got {p.shape}")
        if not np.any(np.isfinite(p)):
            raise InvalidValueError(f"positions[{i}] has no finite values")
    if parents is None:
        plist = [None] * len(seqs)
    elif (isinstance(parents, np.ndarray) and parents.ndim == 1) or (
            isinstance(parents, (list, tuple)) and all(isinstance(v, (int, np.integer)) for v in parents)):
        plist = [np.asarray(parents, dtype=np.int64)] * len(seqs)
    else:
        plist = [None if q is None else np.asarray(q, dtype=np.int64) for q in parents]
    if len(plist) != len(seqs):
        raise ShapeError(f"got {len(seqs)} sequences but {len(plist)} parent arrays")
    for i, (p, q) in enumerate(zip(seqs, plist)):
        if q is not None and q.shape != (p.shape[1],):
            raise ShapeError(f"parents[{i}] must have shape ({p.shape[1]},), got {q.shape}")
    if titles is not None and len(titles) != len(seqs):
        raise ShapeError(f"got {len(seqs)} sequences but {len(titles)} titles")
    if not (fps > 0):
        raise InvalidValueError(f"fps must be > 0, got {fps}")
    ext = out.suffix.lower()
    if ext == ".mp4":
        from matplotlib import animation

        if not animation.writers.is_available("ffmpeg"):
            raise InvalidValueError(f"--out {out}: writing .mp4 needs ffmpeg on PATH (not found); use .gif instead")

    # A bare Figure on an Agg canvas: no pyplot, no change to the user's backend. Bones are
    # drawn as a 2-D LineCollection of an orthographic view (fast; no mplot3d).
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    azims = [_auto_azimuth(p) if azim is None else float(azim) for p in seqs]  # from the world travel
    if follow:
        seqs = [p - np.concatenate([p[:, :1, :1], np.zeros_like(p[:, :1, :1]), p[:, :1, 2:]], axis=2)
                for p in seqs]
    views = [_project(p, a, elev) for p, a in zip(seqs, azims)]
    lims = _limits(views)
    (x0, x1), (y0, y1) = lims[0]
    aspect = float(np.clip((x1 - x0) / (y1 - y0), 0.5, 4.0))
    num_t = max(p.shape[0] for p in seqs)
    n = len(seqs)

    def figure(w, h):
        fig = Figure(figsize=(w, h))
        FigureCanvasAgg(fig)
        return fig

    def panel(ax, i, title):
        (x0, x1), (y0, y1) = lims[i]
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.axhline(views[i][1], color="0.8", lw=1, zorder=0)  # ground line at the lowest point
        if title:
            import textwrap

            width_pt = panel_size * aspect * 72.0
            size = float(np.clip(panel_size * 1.7, 7, 12))
            ax.set_title(textwrap.fill(title, max(12, int(width_pt / (0.6 * size)))), fontsize=size)
        bones = LineCollection([], colors="C0", linewidths=2)
        ax.add_collection(bones)
        (points,) = ax.plot([], [], "o", color="C3", ms=2.5)
        return bones, points

    marked = [set() if highlight is None or highlight[i] is None else {int(j) for j in highlight[i]}
              for i in range(n)]

    def show(artists, i, t):
        bones, points = artists
        frame = views[i][0][min(t, views[i][0].shape[0] - 1)]
        q = plist[i]
        if q is not None:
            child = np.flatnonzero(q >= 0)
            bones.set_segments(np.stack([frame[q[child]], frame[child]], axis=1))
            if marked[i]:
                bones.set_color(["C1" if int(c) in marked[i] else "C0" for c in child])
        points.set_data(frame[:, 0], frame[:, 1])

    def name(i):
        return None if titles is None else str(titles[i])

    with atomic_path(out) as tmp:
        if ext == ".png":
            k = max(1, min(int(key_frames), num_t))
            frames = np.unique(np.linspace(0, num_t - 1, k).round().astype(int))
            fig = figure(panel_size * aspect * len(frames), panel_size * n)
            for i in range(n):
                for col, t in enumerate(frames):
                    ax = fig.add_subplot(n, len(frames), i * len(frames) + col + 1)
                    label = f"t={t / fps:.2f}s" if name(i) is None or col else f"{name(i)}\nt={t / fps:.2f}s"
                    show(panel(ax, i, label), i, t)
            fig.tight_layout()
            fig.savefig(tmp, dpi=dpi)
        else:
            from matplotlib import animation

            step = 1 if not max_frames or num_t <= max_frames else math.ceil(num_t / int(max_frames))
            frames = list(range(0, num_t, step))
            fig = figure(panel_size * aspect * n, panel_size)
            artists = [panel(fig.add_subplot(1, n, i + 1), i, name(i)) for i in range(n)]
            fig.tight_layout()

            writer = (animation.PillowWriter(fps=fps / step) if ext == ".gif"
                      else animation.FFMpegWriter(fps=fps / step, codec="libx264",
                                                  extra_args=["-pix_fmt", "yuv420p"]))
            # One draw per frame (FuncAnimation would draw each frame more than once).
            with writer.saving(fig, tmp, dpi):
                for t in progress_bar(frames, desc=f"animate {out.name}", unit="frames", disable=not progress):
                    for i, a in enumerate(artists):
                        show(a, i, t)
                    writer.grab_frame()
    return out


def _auto_azimuth(p: np.ndarray) -> float:
    """Azimuth of a side view of the root's travel (joint 0), or -35 degrees for motion in place."""
    root = p[:, 0, [0, 2]]
    ok = np.all(np.isfinite(root), axis=1)
    if ok.sum() < 2:
        return -35.0
    d = root[ok][-1] - root[ok][0]
    height = float(np.nanmax(p[..., 1]) - np.nanmin(p[..., 1]))
    if np.hypot(*d) < 0.5 * max(height, 1e-9):
        return -35.0
    return float(np.rad2deg(np.arctan2(-d[1], d[0])))


def _project(p: np.ndarray, azim: float, elev: float) -> tuple[np.ndarray, float]:
    """Orthographic view of ``(T, J, 3)`` Y-up positions: ``((T, J, 2) screen coords, ground y)``.

    The camera turns ``azim`` degrees about the vertical axis (0 looks along -Z, so +X is to
    the right) and looks down by ``elev`` degrees.
    """
    a, e = np.deg2rad(azim), np.deg2rad(elev)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    right = np.cos(a) * x - np.sin(a) * z
    depth = np.sin(a) * x + np.cos(a) * z
    up = np.cos(e) * y + np.sin(e) * depth
    screen = np.stack([right, up], axis=-1)
    return screen, float(np.nanmin(up))


def _limits(views) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Fixed axis limits per panel: one common size, each centred on its own sequence."""
    spans, centres = [], []
    for screen, _ in views:
        lo, hi = np.nanmin(screen, axis=(0, 1)), np.nanmax(screen, axis=(0, 1))
        spans.append(hi - lo)
        centres.append((lo + hi) / 2)
    span = np.max(np.array(spans), axis=0) * 1.08 + 1e-6
    return [((c[0] - span[0] / 2, c[0] + span[0] / 2), (c[1] - span[1] / 2, c[1] + span[1] / 2)) for c in centres]


def animate_motions(motions, out, *, skeletons=None, fps: float = 30.0, max_frames: int | None = None,
                    titles: Sequence[str] | None = None, highlight=None, **kwargs) -> Path:
    """Animate :class:`~posehmm.data.motion.Motion` values by forward kinematics.

    Each motion is subsampled by the integer factor ``round(frame_rate / fps)`` (no
    upsampling), so the output plays in real time at about ``fps``. The other arguments are as
    in :func:`animate_positions`.

    Args:
        motions: one Motion or a list.
        skeletons: optional skeleton per motion (default each motion's own).
        highlight: optional, per motion, joint names (or None) drawn in another colour.
    """
    from ..data.motion import Motion

    ms = [motions] if isinstance(motions, Motion) else list(motions)
    if not ms:
        raise InvalidValueError("animate_motions needs at least one motion")
    sks = [None] * len(ms) if skeletons is None else list(skeletons)
    if len(sks) != len(ms):
        raise ShapeError(f"got {len(ms)} motions but {len(sks)} skeletons")
    pos, par, marks = [], [], []
    for i, (m, sk) in enumerate(zip(ms, sks)):
        p, q = motion_positions(m, sk)
        names = highlight[i] if highlight is not None else None
        joints = list(getattr(sk if sk is not None else m.skeleton, "joint_names", []))
        marks.append(None if not names else [joints.index(j) for j in names if j in joints])
        step = max(1, int(round(m.frame_rate / fps)))
        pos.append(p[::step])
        par.append(q)
    out_fps = float(ms[0].frame_rate) / max(1, int(round(ms[0].frame_rate / fps)))
    if titles is None:
        titles = [(m.source.split(":", 1)[-1] if m.source.startswith("synthetic:") else Path(m.source).name)
                  if m.source else f"motion {i}" for i, m in enumerate(ms)]
    return animate_positions(pos, par, out, fps=out_fps, titles=titles, max_frames=max_frames,
                             highlight=marks if highlight is not None else None, **kwargs)
