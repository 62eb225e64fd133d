"""The figures of ``posehmm reproduce``: Fig. 1 (PCC, MSE and log-likelihood against Q, every
method that ran) and the sample animations."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from .. import registry
from .tables import atomic_bytes, baseline_kinds, label

__all__ = ["FIGURE_FORMATS", "fig1", "animate_samples"]

FIGURE_FORMATS = ("png", "pdf", "svg")


def fig1(path: Path, action: str, act: dict, table_q: int) -> None:
    """Fig. 1 for one action: PCC, MSE and per-frame log-likelihood against Q for the swept
    methods (error bars: std over seeds where several ran), each other method at the table's Q
    (a point with its error bar), and the baselines, which have no Q, as a line with a ± std band.
    The format follows ``path``'s suffix (``.png``, ``.pdf`` or ``.svg``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = (("pcc", "reconstruction PCC"), ("mse", "reconstruction MSE (z-units)"),
            ("log_likelihood", "test log-likelihood / frame"))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    baselines = set(baseline_kinds())
    for k, method in enumerate(act["table"]):
        lab, color = label(method), f"C{k % 10}"
        curve = act["sweep"].get(method, {})
        qs = [int(q) for q in curve]
        for ax, (key, _) in zip(axes, keys):
            if len(qs) >= 2:
                mean = [curve[q][key] for q in curve]
                std = [curve[q].get(key + "_std", float("nan")) for q in curve]
                if not all(np.isfinite(mean)):
                    continue
                ax.errorbar(qs, mean, yerr=np.nan_to_num(std), marker="o", capsize=3, color=color, label=lab)
                continue
            cell = act["table"][method].get(key)
            if not cell or not np.isfinite(cell[0]):
                continue
            m, sd = cell[0], (cell[1] if np.isfinite(cell[1]) else 0.0)
            if method in baselines:
                bound = key == "log_likelihood" and getattr(registry.model_class(method), "likelihood_is_bound", False)
                ax.axhline(m, color=color, ls="--", lw=1.2, label=f"{lab} (no Q{', lower bound' if bound else ''})")
                if sd > 0:
                    ax.axhspan(m - sd, m + sd, color=color, alpha=0.12, lw=0)
            else:
                ax.errorbar([table_q], [m], yerr=[sd], marker="s", ms=7, capsize=4, ls="none", color=color,
                            label=f"{lab} (Q = {table_q})")
    for ax, (_, title) in zip(axes, keys):
        ax.set_xlabel("number of hidden states Q")
        ax.set_title(f"{action}: {title}", fontsize=11)
        ax.grid(alpha=0.3)
    bounds = [(h, lab) for h, lab in zip(*axes[2].get_legend_handles_labels()) if "lower bound" in lab]
    if bounds:                                      # a bound is not a likelihood: say so where it is drawn
        axes[2].legend(*zip(*bounds), fontsize=8, loc="best")
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 7), fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, 0.1 if handles else 0, 1, 1))
    buf = io.BytesIO()
    fmt = path.suffix.lstrip(".").lower()
    fig.savefig(buf, format=fmt, dpi=150)
    plt.close(fig)
    atomic_bytes(path, buf.getvalue())


def animate_samples(path: Path, pipeline, sequences, skeleton, titles: list[str]) -> None:
    """An animated GIF of model-space ``sequences`` drawn on ``skeleton`` through ``pipeline.inverse``."""
    from ..viz.animate import animate_motions

    motions = [pipeline.inverse(s, skeleton=skeleton) for s in sequences]
    animate_motions(motions, path, titles=titles)
