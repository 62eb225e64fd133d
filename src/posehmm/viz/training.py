"""Training curves of the adversarial learner (HHMM-A): the picture of ``posehmm fit --log-dir``.

Reads the JSON-ready log of :meth:`posehmm.learn.adversarial.AdversarialInfo.log` (a dict with a
per-epoch ``history`` list and the velocity spectra), so it needs nothing from the learner itself.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .._files import atomic_path
from ..errors import InvalidValueError

__all__ = ["plot_adversarial_log", "PANELS"]

PANELS: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("discriminator and generator losses", ("d_loss", "g_loss"), "loss"),
    ("discriminator accuracy", ("d_accuracy_real", "d_accuracy_fake"), "fraction right"),
    ("raw gradient norms (before clipping)", ("g_grad_norm", "d_grad_norm"), "global norm"),
    ("hyperparameters' distance from the HHMM-M start",
     ("shift_prior_means", "shift_prior_log_scale", "shift_log_concentration", "shift_log_sigma", "shift_initial"),
     "RMS change"),
    ("prior scale against emission noise", ("prior_scale_mean", "sigma_mean"), "mean"),
    ("generated samples against the data",
     ("sample_mean_error", "sample_log_var_ratio", "sample_velocity_log_ratio", "velocity_spectrum_distance"), ""),
)
"""(title, history fields, y label) of each curve panel; a last panel shows the velocity spectra."""

_NAMES = {
    "d_loss": "D loss −V (chance 2 log 2)", "g_loss": "G loss E[L]",
    "d_accuracy_real": "on real", "d_accuracy_fake": "on generated",
    "g_grad_norm": "generator", "d_grad_norm": "discriminator",
    "shift_prior_means": "μ₀ (in s₀ at start)", "shift_prior_log_scale": "log s₀",
    "shift_log_concentration": "log η", "shift_log_sigma": "log σ", "shift_initial": "π (total variation)",
    "prior_scale_mean": "s₀", "sigma_mean": "σ",
    "sample_mean_error": "mean error (in data std)", "sample_log_var_ratio": "|log variance ratio|",
    "sample_velocity_log_ratio": "log velocity-energy ratio", "velocity_spectrum_distance": "velocity log-spectrum RMS",
}


def plot_adversarial_log(log: dict, path, *, dpi: int = 120, title: str | None = None) -> Path:
    """Draw the curves of an adversarial training log into ``path`` (``.png``, ``.pdf`` or ``.svg``),
    written atomically.

    Args:
        log: :meth:`~posehmm.learn.adversarial.AdversarialInfo.log` (``history``: one dict per epoch;
            optional ``spectrum_real (F,)`` and ``spectrum_generated (E, F)``).
        path: output file.
        dpi: raster resolution.
        title: figure title.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    history = log.get("history") or []
    if not history:
        raise InvalidValueError("the training log has no epochs to plot")
    path = Path(path)
    if path.suffix.lower() not in (".png", ".pdf", ".svg"):
        raise InvalidValueError(f"{path}: the training plot must be .png, .pdf or .svg")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = np.array([row["epoch"] for row in history])
    panels = [(t, [f for f in fields if f in history[0]], y) for t, fields, y in PANELS]
    panels = [p for p in panels if p[1]]
    spectra = log.get("spectrum_real") is not None and log.get("spectrum_generated")
    n = len(panels) + bool(spectra)
    cols = 2
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(12, 3.2 * rows), squeeze=False, layout="constrained")
    for ax, (panel_title, fields, ylabel) in zip(axes.flat, panels):
        for f in fields:
            ax.plot(epochs, [row[f] for row in history], label=_NAMES.get(f, f), lw=1.5)
        if "d_loss" in fields:
            ax.axhline(2 * math.log(2), color="0.6", lw=0.8, ls=":")
        if "d_accuracy_real" in fields:
            ax.axhline(0.5, color="0.6", lw=0.8, ls=":")
        if fields[0].startswith("sample_"):
            ax.axhline(0.0, color="0.6", lw=0.8, ls=":")
        ax.set_title(panel_title, fontsize=10)
        ax.set_xlabel("epoch")
        if ylabel:
            ax.set_ylabel(ylabel)
        ax.legend(fontsize=8, loc="best")
        ax.grid(alpha=0.3)
    used = len(panels)
    if spectra:
        ax = axes.flat[used]
        real = np.asarray(log["spectrum_real"], float)
        gen = np.asarray(log["spectrum_generated"], float)
        freq = np.arange(real.shape[0])
        ax.plot(freq, real, color="k", lw=2, label="real")
        ax.plot(freq, gen[0], color="tab:blue", lw=1.2, ls="--", label=f"generated, epoch {history[0]['epoch']}")
        ax.plot(freq, gen[-1], color="tab:red", lw=1.2, label=f"generated, epoch {history[-1]['epoch']}")
        ax.set_title("velocity log power spectrum", fontsize=10)
        ax.set_xlabel("frequency bin")
        ax.set_ylabel("log power")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        used += 1
    for ax in list(axes.flat)[used:]:
        ax.set_visible(False)
    if title:
        fig.suptitle(title)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".").lower())
    plt.close(fig)
    return path
