"""The learner's pytrees and records: :class:`State` (what a step updates, and what a checkpoint
holds), :class:`Batch` (a real minibatch), :class:`StepInfo` (one step's diagnostics) and
:class:`AdversarialInfo` (what :func:`~posehmm.learn.adversarial.fit_adversarial` returns), with the
names of the per-epoch history fields."""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import numpy as np

from ...configs.adversarial import AdversarialConfig

__all__ = ["State", "AdvState", "Batch", "StepInfo", "AdversarialInfo", "LOSS_FIELDS", "DIAGNOSTIC_FIELDS",
           "HISTORY_FIELDS"]


class State(NamedTuple):
    """Everything a training step updates (a pytree; its leaves, in
    ``jax.tree_util.tree_leaves`` order, are the arrays of a checkpoint).

    Attributes:
        generator: :class:`~posehmm.learn.generator.GeneratorParams`.
        discriminator: the discriminator's parameters, e.g.
            :class:`~posehmm.learn.discriminator.HMMPairParams` or
            :class:`~posehmm.learn.cnn_discriminator.TemporalCNN`.
        generator_opt: optax state of the generator optimiser.
        discriminator_opt: optax state of the discriminator optimiser.
    """

    generator: Any
    discriminator: Any
    generator_opt: Any
    discriminator_opt: Any


AdvState = State
"""The name :class:`State` had before the learner became a package (kept for callers)."""


class Batch(NamedTuple):
    """One minibatch of real sequences, as the discriminator sees them
    (:func:`~posehmm.learn.adversarial.discriminator_view`).

    Attributes:
        x: ``(B, T, D)`` frames, zero on padding.
        mask: ``(B, T)`` bool, right-padded; each generated sequence of the step takes one of these lengths.
    """

    x: jax.Array
    mask: jax.Array


class StepInfo(NamedTuple):
    """Diagnostics of one training step (scalars).

    Attributes:
        d_loss: the discriminator loss :math:`-V` on the step's minibatch (before its update).
        d_accuracy_real, d_accuracy_fake: fraction of real (generated) sequences D classifies right.
        d_skipped: discriminator per-sample gradients dropped as non-finite.
        g_loss: the generator loss :math:`\\mathbb E_G[L]` against the updated discriminator.
        g_skipped: generated samples left out of the generator gradient as non-finite.
        g_grad_norm: global norm of the generator gradient before clipping (after the ``anchor``
            pull, with the parameters ``learn`` leaves out at zero).
        d_grad_norm: global norm of the discriminator gradient before clipping.
    """

    d_loss: jax.Array
    d_accuracy_real: jax.Array
    d_accuracy_fake: jax.Array
    d_skipped: jax.Array
    g_loss: jax.Array
    g_skipped: jax.Array
    g_grad_norm: jax.Array
    d_grad_norm: jax.Array


LOSS_FIELDS = ("d_loss", "g_loss", "d_accuracy_real", "d_accuracy_fake", "d_skipped", "g_skipped")
DIAGNOSTIC_FIELDS = ("g_grad_norm", "d_grad_norm", "shift_prior_means", "shift_prior_log_scale",
                     "shift_log_concentration", "shift_log_sigma", "shift_initial", "prior_scale_mean", "sigma_mean",
                     "sample_mean_error", "sample_log_var_ratio", "sample_velocity_log_ratio",
                     "velocity_spectrum_distance")
"""Per-epoch diagnostics beyond the losses (:func:`~posehmm.learn.adversarial.epoch_diagnostics`;
the two gradient norms are the epoch's mean over minibatches of :attr:`StepInfo.g_grad_norm` and
:attr:`StepInfo.d_grad_norm`)."""
HISTORY_FIELDS = LOSS_FIELDS + DIAGNOSTIC_FIELDS


class AdversarialInfo(NamedTuple):
    """Per-epoch diagnostics of :func:`~posehmm.learn.adversarial.fit_adversarial` (arrays of length
    ``num_epochs``).

    Attributes:
        d_loss: discriminator loss :math:`-V` (mean over the epoch's minibatches; ``2 log 2`` at chance).
        g_loss: generator loss :math:`\\mathbb E_G[L]`.
        d_accuracy_real, d_accuracy_fake: fraction of real (generated) sequences D classifies right.
        d_skipped, g_skipped: per-sample gradients dropped as non-finite, per epoch.
        num_epochs: epochs completed (including those restored by ``resume``).
        resumed_from: epochs restored from the checkpoint (0 for a fresh run).
        seconds: wall time of the epochs run in this call (excluding initialisation).
        discriminator: the final discriminator parameters.
        config: the :class:`~posehmm.configs.adversarial.AdversarialConfig` used.
        diagnostics: ``{field: (num_epochs,) array}`` for every field of :data:`DIAGNOSTIC_FIELDS`
            (gradient norms, the hyperparameters' distance from their start, generated-sample
            statistics against the real data; see :func:`~posehmm.learn.adversarial.epoch_diagnostics`).
        spectrum_real: ``(F,)`` mean log power spectrum of the real sequences' velocities.
        spectrum_generated: ``(num_epochs, F)`` the same for generated sequences after each epoch.
    """

    d_loss: np.ndarray
    g_loss: np.ndarray
    d_accuracy_real: np.ndarray
    d_accuracy_fake: np.ndarray
    d_skipped: np.ndarray
    g_skipped: np.ndarray
    num_epochs: int
    resumed_from: int
    seconds: float
    discriminator: Any
    config: AdversarialConfig
    diagnostics: dict = {}
    spectrum_real: np.ndarray | None = None
    spectrum_generated: np.ndarray | None = None

    def history(self) -> list[dict]:
        """One JSON-ready dict per epoch (for ``--json`` and logs): the losses, accuracies, skip
        counts and every diagnostic."""
        rows = []
        for e in range(self.num_epochs):
            row = {"epoch": e + 1, "d_loss": float(self.d_loss[e]), "g_loss": float(self.g_loss[e]),
                   "d_accuracy_real": float(self.d_accuracy_real[e]),
                   "d_accuracy_fake": float(self.d_accuracy_fake[e]),
                   "d_skipped": int(self.d_skipped[e]), "g_skipped": int(self.g_skipped[e])}
            row.update({k: float(v[e]) for k, v in self.diagnostics.items()})
            rows.append(row)
        return rows

    def log(self) -> dict:
        """Everything for a training log (``posehmm fit --log-dir``): config, per-epoch history and
        the velocity spectra, JSON-ready."""
        return {"config": dataclasses.asdict(self.config), "num_epochs": self.num_epochs,
                "resumed_from": self.resumed_from, "seconds": self.seconds, "history": self.history(),
                "spectrum_real": None if self.spectrum_real is None else np.asarray(self.spectrum_real).tolist(),
                "spectrum_generated": None if self.spectrum_generated is None
                else np.asarray(self.spectrum_generated).tolist()}
