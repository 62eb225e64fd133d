"""Pictures of a missing-body-part reconstruction: true and imputed traces with the hidden span
shaded and, where the model gives one, the imputation's posterior band (:func:`plot_reconstruction`),
and the truth beside the reconstruction as stick figures (:func:`animate_reconstruction`).

Matplotlib is imported inside the function (Agg canvas, no pyplot state); the file is written
atomically. ``.png`` is raster, ``.pdf``/``.svg`` vector.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from .._files import atomic_path
from ..errors import InvalidValueError

__all__ = ["plot_reconstruction", "animate_reconstruction", "FIGURE_FORMATS"]

FIGURE_FORMATS = (".png", ".pdf", ".svg")


def plot_reconstruction(triplets, out, *, stds=None, channel_names: Sequence[str] | None = None,
                        titles: Sequence[str] | None = None, frame_rate: float | None = None,
                        max_sequences: int = 4, max_channels: int = 6, dpi: int = 150, per_row: bool = False) -> Path:
    """One row per test sequence, one column per hidden channel: true (black) and imputed (orange)
    traces, the hidden frames shaded, and (with ``stds``) the imputation's posterior band
    ``pred ± 2 std`` filled in light orange.

    Args:
        triplets: ``(true, pred, hidden)`` per sequence, each ``(T, D)`` (as scored by
            :func:`posehmm.metrics.reconstruction.reconstruction_scores`).
        out: ``.png``, ``.pdf`` or ``.svg``.
        stds: optional ``(T, D)`` posterior standard deviations of ``pred`` per sequence (e.g. a model's
            ``reconstruct_std``; 0 where observed), or None (no band).
        channel_names: ``D`` names for the column titles.
        titles: one label per sequence (row).
        frame_rate: label the time axis in seconds (else frames).
        max_sequences, max_channels: the first sequences, and the hidden channels that vary most.
        per_row: each row shows its own hidden channels (titled per panel), not the first row's.
    """
    out = Path(out)
    if out.suffix.lower() not in FIGURE_FORMATS:
        raise InvalidValueError(f"{out}: use one of {', '.join(FIGURE_FORMATS)}")
    triplets = list(triplets)[: max(1, int(max_sequences))]
    if not triplets:
        raise InvalidValueError("plot_reconstruction needs at least one (true, pred, hidden) triple")
    stds = [None] * len(triplets) if stds is None else list(stds)[: len(triplets)]
    if len(stds) != len(triplets):
        raise InvalidValueError(f"stds has {len(stds)} arrays for {len(triplets)} sequences")
    def columns(true, hidden, which: str):
        cols = np.flatnonzero(np.asarray(hidden, bool).any(axis=0))
        if cols.size == 0:
            raise InvalidValueError(f"the {which} sequence hides no channel")
        t = np.asarray(true, np.float64)[:, cols]
        spread = np.array([np.nanstd(v) if np.isfinite(v).any() else 0.0 for v in t.T])   # NaN: no truth there
        return cols[np.argsort(-spread, kind="stable")[: max(1, int(max_channels))]]

    row_cols = [columns(t, h, f"{i + 1}.") for i, (t, _, h) in enumerate(triplets)] if per_row else \
        [columns(triplets[0][0], triplets[0][2], "first")] * len(triplets)
    cols = max(row_cols, key=len)

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = len(triplets)
    fig = Figure(figsize=(2.6 * len(cols), 1.9 * rows + 0.4))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, len(cols), squeeze=False, sharex=False)
    for i, ((t, p, h), sd) in enumerate(zip(triplets, stds)):
        t, p, h = np.asarray(t, float), np.asarray(p, float), np.asarray(h, bool)
        if sd is not None and np.shape(sd) != p.shape:
            raise InvalidValueError(f"stds[{i}] has shape {np.shape(sd)}, the imputation {p.shape}")
        time = np.arange(t.shape[0]) / (frame_rate or 1.0)
        for j in range(len(cols)):
            ax = axes[i, j]
            if j >= len(row_cols[i]):
                ax.set_axis_off()
                continue
            c = row_cols[i][j]
            hid = np.flatnonzero(h[:, c])
            if hid.size:
                ax.axvspan(time[hid[0]], time[hid[-1]], color="0.9", lw=0, label="hidden")
            if sd is not None:
                s = 2.0 * np.asarray(sd, float)[:, c]
                ax.fill_between(time, p[:, c] - s, p[:, c] + s, color="C1", alpha=0.25, lw=0, label="± 2 std")
            ax.plot(time, t[:, c], color="k", lw=1.2, label="true")
            ax.plot(time, p[:, c], color="C1", lw=1.2, ls="--", label="imputed")
            ax.tick_params(labelsize=7)
            if i == 0 or per_row:
                ax.set_title(channel_names[c] if channel_names is not None else f"channel {c}", fontsize=8)
            if j == 0 and titles is not None:
                ax.set_ylabel(str(titles[i]), fontsize=7)
            if i == rows - 1:
                ax.set_xlabel("s" if frame_rate else "frame", fontsize=7)
    axes[0, 0].legend(fontsize=6, loc="upper right", frameon=False)
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=dpi, format=out.suffix.lower()[1:])
    return out


def animate_reconstruction(pipeline, true, imputed, hidden_idx, skeleton, out, *, part: str = "hidden part",
                           progress: bool = False) -> Path:
    """The truth beside its reconstruction as stick figures, the imputed part's bones in orange.

    Args:
        pipeline: the :class:`~posehmm.data.preprocess.Pipeline` of the model (maps features back
            to joint angles).
        true, imputed: ``(T, D)`` model-space windows.
        hidden_idx: the hidden feature columns (their joints are highlighted).
        skeleton: the training skeleton (forward kinematics).
        out: ``.gif``, ``.mp4`` or ``.png``.
    """
    from .animate import animate_motions

    joints = {pipeline.channel_names[pipeline.kept[i % pipeline.dim]].rsplit("_", 1)[0] for i in hidden_idx}
    motions = [pipeline.inverse(np.asarray(a), skeleton=skeleton, source=title)
               for a, title in ((true, "truth"), (imputed, f"imputed {part}"))]
    return animate_motions(motions, out, fps=pipeline.frame_rate, titles=[m.source for m in motions],
                           highlight=[None, joints], progress=progress)
