"""Adversarial learning of the hierarchical HMM, HHMM-A (method.md §3.2).

The generator is the HHMM (:mod:`posehmm.learn.generator`), moved in unconstrained coordinates;
the discriminator is either the HMM pair of :mod:`posehmm.learn.discriminator` (``"hmm"``, default)
or the temporal CNN of :mod:`posehmm.learn.cnn_discriminator` (``"cnn"``). Each minibatch step
draws as many fresh generated sequences as real ones (each generated sequence takes the length of
a real one), makes one discriminator step on :math:`-V`, then draws fresh sequences again and makes
one generator step on :math:`\\mathbb E_G[L(X)]` with :math:`L = -\\log D` (``"nonsaturating"``,
default) or :math:`L = \\log(1 - D)` (``"minimax"``).

Generator gradient estimators (``estimator=``), all unbiased for :math:`\\nabla_\\alpha \\mathbb E[L]`:

* ``"score"``: the score function over :math:`(\\theta, X)` with a leave-one-out batch-mean
  baseline :math:`b_n`,
  :math:`(L_n - b_n)\\,[\\nabla_{\\hat\\alpha}\\log P(\\theta_n\\mid\\hat\\alpha) + \\nabla_{\\hat\\theta}\\log P(X_n\\mid\\theta_n,\\hat\\theta)]`
  (closed-form Dirichlet/Gaussian scores; the HMM gradient for :math:`\\pi, \\kappa` from
  :func:`posehmm.hmm.gradients.loglik_grad`).
* ``"reparam"``: as ``"score"`` but :math:`\\mu = \\mu_0 + s_0\\odot\\varepsilon`, so
  :math:`\\mu_0` gets :math:`(L-b)\\nabla_\\mu\\log P(X\\mid\\theta)` and :math:`\\tau = \\log s_0` gets
  :math:`(L-b)\\nabla_\\mu\\log P(X\\mid\\theta)\\odot s_0\\odot\\varepsilon` (method.md §3.2,
  lower-variance option).
* ``"pathwise"``: additionally :math:`x_t = \\mu_{z_t} + \\sigma_{z_t}\\epsilon_t` is differentiated
  through the discriminator, :math:`\\partial L/\\partial x_t` (§4.5), for :math:`\\mu_0, \\tau, \\kappa`;
  :math:`\\eta` and :math:`\\pi` keep the score function.

Training follows the §3.2 schedule (defaults of :class:`AdversarialConfig`): learning rate 5e-2,
decayed x0.9 every 10 epochs, log-scale parameters at lr/10, momentum 0.1 (C20's ``a = 0.9``),
element-wise clipping at 1, non-finite per-sample gradients skipped and counted, 120 epochs,
minibatch 8. A checkpoint is written after every epoch; ``resume=True`` continues from it
bit-for-bit (every random draw is keyed by ``(seed, epoch, step)``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from functools import partial
from pathlib import Path
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .._files import atomic_savez
from .._progress import progress_bar
from .._validate import check_batch_mask, check_hyper, check_sequences
from ..errors import InvalidValueError, ModelFileError, ShapeError
from ..hmm.batch import pad_batch
from ..hmm.gradients import softmax_logit_grad
from .generator import (GeneratedBatch, GeneratorParams, prior_score, sample_batch, sequence_hmm,
                                to_hyper, to_unconstrained)
from ..configs.adversarial import COMPARE, DISCRIMINATORS, ESTIMATORS, GENERATOR_LOSSES, LEARNABLE, AdversarialConfig
from ..params import HHMMHyper
from . import cnn_discriminator as _cnn
from . import discriminator as _hmmd

__all__ = [
    "AdversarialConfig",
    "AdversarialInfo",
    "AdvState",
    "standardise_batch",
    "LEARNABLE",
    "COMPARE",
    "state_mean_path",
    "moving_average",
    "discriminator_view",
    "DISCRIMINATORS",
    "ESTIMATORS",
    "GENERATOR_LOSSES",
    "fit_adversarial",
    "generator_gradient",
    "generator_gradients",
    "generator_losses",
    "gradient_variance",
    "init_discriminator",
    "HISTORY_FIELDS",
    "LOSS_FIELDS",
    "DIAGNOSTIC_FIELDS",
    "epoch_diagnostics",
    "velocity_log_spectrum",
]

CHECKPOINT_NAME = "adversarial_checkpoint.npz"
CHECKPOINT_FORMAT = "posehmm.adversarial-checkpoint"
CHECKPOINT_VERSION = 2


class AdvState(NamedTuple):
    """Everything a training step updates (a pytree).

    Attributes:
        generator: :class:`~posehmm.learn.generator.GeneratorParams`.
        discriminator: :class:`~posehmm.learn.discriminator.HMMPairParams` or
            :class:`~posehmm.learn.cnn_discriminator.TemporalCNN`.
        generator_opt: optax state of the generator optimiser.
        discriminator_opt: optax state of the discriminator optimiser.
    """

    generator: Any
    discriminator: Any
    generator_opt: Any
    discriminator_opt: Any


class AdversarialInfo(NamedTuple):
    """Per-epoch diagnostics of :func:`fit_adversarial` (arrays of length ``num_epochs``).

    Attributes:
        d_loss: discriminator loss :math:`-V` (mean over the epoch's minibatches; ``2 log 2`` at chance).
        g_loss: generator loss :math:`\\mathbb E_G[L]`.
        d_accuracy_real, d_accuracy_fake: fraction of real (generated) sequences D classifies right.
        d_skipped, g_skipped: per-sample gradients dropped as non-finite, per epoch.
        num_epochs: epochs completed (including those restored by ``resume``).
        resumed_from: epochs restored from the checkpoint (0 for a fresh run).
        seconds: wall time of the epochs run in this call (excluding initialisation).
        discriminator: the final discriminator parameters.
        config: the :class:`AdversarialConfig` used.
        diagnostics: ``{field: (num_epochs,) array}`` for every field of :data:`DIAGNOSTIC_FIELDS`
            (gradient norms, the hyperparameters' distance from their start, generated-sample
            statistics against the real data; see :func:`epoch_diagnostics`).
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


LOSS_FIELDS = ("d_loss", "g_loss", "d_accuracy_real", "d_accuracy_fake", "d_skipped", "g_skipped")
DIAGNOSTIC_FIELDS = ("g_grad_norm", "d_grad_norm", "shift_prior_means", "shift_prior_log_scale",
                     "shift_log_concentration", "shift_log_sigma", "shift_initial", "prior_scale_mean", "sigma_mean",
                     "sample_mean_error", "sample_log_var_ratio", "sample_velocity_log_ratio",
                     "velocity_spectrum_distance")
"""Per-epoch diagnostics beyond the losses (:func:`epoch_diagnostics`; the two gradient norms are
the epoch's mean over minibatches of the gradient's global norm before clipping, the generator's
after the ``anchor`` pull and with the parameters ``learn`` leaves out at zero)."""
HISTORY_FIELDS = LOSS_FIELDS + DIAGNOSTIC_FIELDS


# ---------------------------------------------------------------------------------------------
# Discriminator dispatch


def _disc_logit(kind: str, disc, x, mask):
    if kind == "hmm":
        return _hmmd.hmm_pair_logit(disc, x, mask)
    return _cnn.cnn_logit(disc, x, mask)


def _disc_loss_and_grad(kind: str, disc, xr, mr, xf, mf):
    if kind == "hmm":
        return _hmmd.hmm_pair_loss_and_grad(disc, xr, mr, xf, mf)
    return _cnn.cnn_loss_and_grad(disc, xr, mr, xf, mf)


def standardise_batch(x, mask, centre: bool, scale_floor: float):
    """The per-sequence transform on a padded batch ``x (N, T, D)``, ``mask (N, T)``: each channel of
    each sequence minus its mean over the valid frames, divided by ``max(its std, scale_floor)``
    when ``scale_floor > 0`` (the batched, differentiable form of
    :func:`posehmm.models.base.centre_on_observed` with every entry observed). Padding stays 0."""
    if not centre:
        return x
    w = mask[..., None].astype(x.dtype)
    count = jnp.maximum(jnp.sum(w, axis=1, keepdims=True), 1.0)
    mean = jnp.sum(x * w, axis=1, keepdims=True) / count
    out = (x - mean) * w
    if scale_floor > 0:
        var = jnp.sum(out ** 2, axis=1, keepdims=True) / count
        out = out / jnp.sqrt(jnp.maximum(var, scale_floor ** 2))     # max(std, floor), with a finite gradient
    return out


def moving_average(x, mask, width: int):
    """Centred moving average over ``width`` (odd) frames of a padded batch ``x (N, T, D)``,
    ``mask (N, T)``, over the valid frames in each window only (the ends average fewer frames);
    padding stays 0."""
    if width <= 1:
        return x
    h = width // 2
    w = mask[..., None].astype(x.dtype)
    xp = jnp.pad(x * w, ((0, 0), (h, h), (0, 0)))
    wp = jnp.pad(w, ((0, 0), (h, h), (0, 0)))
    t = x.shape[1]
    total = sum(xp[:, k:k + t] for k in range(width))
    count = sum(wp[:, k:k + t] for k in range(width))
    return jnp.where(mask[..., None], total / jnp.maximum(count, 1.0), 0.0)


def discriminator_view(x, mask, *, centre: bool = False, scale_floor: float = 0.0, smoothing: int = 1,
                       transformed: bool = False):
    """What the discriminator sees of a padded batch: :func:`standardise_batch` (unless
    ``transformed``: real sequences are transformed once, up front), then :func:`moving_average`."""
    if not transformed:
        x = standardise_batch(x, mask, centre, scale_floor)
    return moving_average(x, mask, smoothing)


def _loss_from_logit(logit, generator_loss: str):
    # The generator minimises E[L]: -log D (non-saturating) or log(1 - D) (minimax).
    if generator_loss == "nonsaturating":
        return jax.nn.softplus(-logit)
    return -jax.nn.softplus(logit)


def generator_losses(kind: str, disc, x, mask, *, generator_loss: str = "nonsaturating",
                     with_grad: bool = False, centre: bool = False, scale_floor: float = 0.0,
                     smoothing: int = 1):
    """Per-sequence generator loss :math:`L(X_n)` under discriminator ``disc`` (``kind`` ``"hmm"`` or
    ``"cnn"``), for a batch ``x (N, T, D)``, ``mask (N, T)``; the discriminator sees
    :func:`discriminator_view` of ``x``.

    Returns ``(losses (N,), dloss_dx (N, T, D) or None)``; the gradient (with respect to the
    untransformed ``x``) only if ``with_grad``.
    """
    def one(xn, mn):
        xt = discriminator_view(xn[None], mn[None], centre=centre, scale_floor=scale_floor, smoothing=smoothing)[0]
        return _loss_from_logit(_disc_logit(kind, disc, xt, mn), generator_loss)

    if with_grad:
        losses, gx = jax.vmap(jax.value_and_grad(one))(x, mask)
        return losses, gx
    return jax.vmap(one)(x, mask), None


# ---------------------------------------------------------------------------------------------
# Generator gradient


def _loglik_grad(params, x, mask):
    return _hmmd._loglik_grad(params, x, mask)


def _sample_terms(gen: GeneratorParams, log_a, means, x, mask):
    """Per-sequence :math:`\\nabla\\log P(\\theta\\mid\\hat\\alpha)` and the HMM partials for
    :math:`\\pi` (softmax logits), :math:`\\kappa` and :math:`\\mu`."""
    params = sequence_hmm(gen, log_a, means)
    g = _loglik_grad(params, x, mask)
    g_logits = softmax_logit_grad(params.initial_probs, g.initial_probs)
    return prior_score(gen, log_a, means), g_logits, g.log_sigma, g.means


def _leave_one_out(losses, valid):
    dtype = losses.dtype
    v = valid.astype(dtype)
    safe = jnp.where(valid, losses, jnp.zeros_like(losses))
    total = jnp.sum(safe)
    count = jnp.sum(v)
    return jnp.where(count > 1, (total - safe) / jnp.maximum(count - 1, 1), jnp.zeros_like(losses))


def _batch_rows(a, n):
    return jnp.all(jnp.isfinite(a.reshape(n, -1)), axis=1)


def generator_gradient(gen: GeneratorParams, batch: GeneratedBatch, mask, losses, dloss_dx=None, *,
                       estimator: str = "pathwise", valid=None, mean_path: bool = False
                       ) -> tuple[GeneratorParams, jax.Array]:
    """Monte Carlo estimate of :math:`\\nabla_\\alpha \\mathbb E_{\\theta, X \\sim G_\\alpha}[L(X)]` from one batch.

    Args:
        gen: the generator that drew ``batch``.
        batch: :class:`~posehmm.learn.generator.GeneratedBatch` of ``N`` sequences ``(N, T, D)``.
        mask: ``(N, T)`` valid frames of each generated sequence (the loss sees only those).
        losses: ``(N,)`` :math:`L(X_n)`.
        dloss_dx: ``(N, T, D)`` :math:`\\partial L/\\partial X_n`; required for ``"pathwise"``.
        estimator: ``"score"``, ``"reparam"`` or ``"pathwise"`` (module docstring).
        valid: optional ``(N,)`` bool: samples to use at all (default all), e.g. to leave out
            filler sequences of a partial batch.

    Returns:
        ``(grad, valid)``: a :class:`~posehmm.learn.generator.GeneratorParams` gradient (mean over
        the valid samples) and the ``(N,)`` bool mask of samples used; a sample with a non-finite
        loss or gradient is left out of both the mean and the others' baselines.
    """
    return generator_gradients(gen, batch, mask, losses, dloss_dx, estimators=(estimator,),
                               valid=valid, mean_path=mean_path)[estimator]


def generator_gradients(gen: GeneratorParams, batch: GeneratedBatch, mask, losses, dloss_dx=None, *,
                        estimators: tuple[str, ...] = ESTIMATORS, valid=None, mean_path: bool = False) -> dict:
    """:func:`generator_gradient` for several estimators on the same draws, sharing the per-sample
    HMM gradients: ``{estimator: (grad, valid)}``.

    With ``mean_path`` the loss was computed on ``batch.x`` = the state-mean path
    :math:`\\mu_{z_t}` (a function of :math:`\\theta` and :math:`Z` only): :math:`\\pi` then gets
    the score of the initial state, :math:`e_{z_1} - \\pi`, and :math:`\\sigma` nothing."""
    for estimator in estimators:
        if estimator not in ESTIMATORS:
            raise InvalidValueError(f"estimator must be one of {', '.join(map(repr, ESTIMATORS))}, "
                                    f"got {estimator!r}")
        if estimator == "pathwise" and dloss_dx is None:
            raise InvalidValueError("estimator='pathwise' needs dloss_dx (the loss gradient w.r.t. the frames)")
    n = losses.shape[0]
    dtype = losses.dtype
    mask = jnp.asarray(mask, bool)
    prior, g_logits, g_kappa, g_mu = jax.vmap(_sample_terms, in_axes=(None, 0, 0, 0, 0))(
        gen, batch.log_transition, batch.means, batch.x, mask)
    if mean_path:
        if "reparam" in estimators:
            raise InvalidValueError("mean_path gradients need estimator 'pathwise' or 'score'")
        q = gen.prior_means.shape[0]
        g_logits = jax.nn.one_hot(batch.states[:, 0], q, dtype=dtype) - jax.nn.softmax(gen.initial_logits)[None]
        g_kappa = jnp.zeros_like(g_kappa)
    valid0 = jnp.isfinite(losses)
    if valid is not None:
        valid0 = valid0 & jnp.asarray(valid, bool)
    for leaf in jax.tree_util.tree_leaves((prior, g_logits, g_kappa, g_mu)):
        valid0 = valid0 & _batch_rows(leaf, n)
    s0 = jnp.exp(gen.prior_log_scale)
    out = {}
    for estimator in estimators:
        use = valid0 & _batch_rows(dloss_dx, n) if estimator == "pathwise" else valid0
        centred = jnp.where(use, losses - _leave_one_out(losses, use), jnp.zeros_like(losses))

        def w(a, centred=centred):
            return centred.reshape((n,) + (1,) * (a.ndim - 1)) * a

        if estimator == "score":
            mu0, tau, kappa = w(prior.prior_means), w(prior.prior_log_scale), w(g_kappa)
        elif estimator == "reparam":
            mu0, tau, kappa = w(g_mu), w(g_mu * s0 * batch.mean_noise), w(g_kappa)
        else:
            # x_t = mu_{z_t} + sigma_{z_t} eps_t: dL/dmu_q = sum_{t: z_t = q} dL/dx_t.
            q = gen.prior_means.shape[0]
            onehot = jax.nn.one_hot(batch.states, q, dtype=dtype) * mask[..., None].astype(dtype)  # (N, T, Q)
            gx = jnp.where(mask[..., None], dloss_dx, jnp.zeros_like(dloss_dx))
            dmu = jnp.einsum("ntq,ntd->nqd", onehot, gx)
            resid = batch.x - jnp.take_along_axis(batch.means, batch.states[..., None], axis=1)
            mu0 = dmu
            tau = dmu * s0 * batch.mean_noise
            kappa = jnp.einsum("ntq,ntd->nqd", onehot, gx * resid)
        per_sample = GeneratorParams(w(g_logits), kappa, w(prior.log_concentration), mu0, tau)
        out[estimator] = _hmmd.average_finite(per_sample, use)
    return out


# ---------------------------------------------------------------------------------------------
# Optimisers (rebuilt identically inside and outside jit from the static config)


def _schedule(lr: float, cfg: AdversarialConfig, steps_per_epoch: int):
    return optax.exponential_decay(lr, transition_steps=cfg.decay_every * steps_per_epoch,
                                   decay_rate=cfg.decay_rate, staircase=True)


def _factor_tree(params, log_scale_names: tuple[str, ...], factor: float):
    """Per-leaf learning-rate factors: ``factor`` on the named NamedTuple fields, 1 elsewhere."""
    def walk(node):
        if isinstance(node, tuple) and hasattr(node, "_fields"):
            return type(node)(*(jax.tree_util.tree_map(lambda _: factor, getattr(node, f))
                                if f in log_scale_names else walk(getattr(node, f)) for f in node._fields))
        return jax.tree_util.tree_map(lambda _: 1.0, node)

    return walk(params)


def _scale_leaves(factors):
    def f(updates, params=None):
        del params
        return jax.tree_util.tree_map(lambda u, c: u * c, updates, factors)

    return optax.stateless(f)


def _generator_optimizer(gen, cfg: AdversarialConfig, steps_per_epoch: int):
    factors = _factor_tree(gen, ("log_sigma", "prior_log_scale"), cfg.log_scale_factor)
    sched = _schedule(cfg.learning_rate, cfg, steps_per_epoch)
    return optax.chain(optax.clip(cfg.clip), optax.trace(decay=cfg.momentum),
                       optax.scale_by_schedule(lambda c: -sched(c)), _scale_leaves(factors))


def _discriminator_optimizer(disc, cfg: AdversarialConfig, steps_per_epoch: int):
    if cfg.discriminator == "hmm":
        factors = _factor_tree(disc, ("log_sigma",), cfg.log_scale_factor)
        sched = _schedule(cfg.learning_rate, cfg, steps_per_epoch)
        return optax.chain(optax.clip(cfg.clip), optax.trace(decay=cfg.momentum),
                           optax.scale_by_schedule(lambda c: -sched(c)), _scale_leaves(factors))
    sched = _schedule(cfg.cnn_learning_rate, cfg, steps_per_epoch)
    return optax.chain(optax.clip(cfg.clip), optax.scale_by_adam(), optax.scale_by_schedule(lambda c: -sched(c)))


# ---------------------------------------------------------------------------------------------
# One jitted training step


class _StepMetrics(NamedTuple):
    d_loss: jax.Array
    d_accuracy_real: jax.Array
    d_accuracy_fake: jax.Array
    d_skipped: jax.Array
    g_loss: jax.Array
    g_skipped: jax.Array
    g_grad_norm: jax.Array
    d_grad_norm: jax.Array


def state_mean_path(batch: GeneratedBatch, mask) -> jax.Array:
    """``(N, T, D)`` the state-mean path :math:`\\mu_{n, z_{nt}}` of generated sequences (0 on padding)."""
    path = jnp.take_along_axis(batch.means, batch.states[..., None], axis=1)
    return jnp.where(mask[..., None], path, jnp.zeros_like(path))


def _draw(key, gen, mask):
    n, t = mask.shape
    fake = sample_batch(key, gen, n, t)
    x = jnp.where(mask[..., None], fake.x, jnp.zeros_like(fake.x))  # padding is zeros, never garbage
    return fake._replace(x=x)


def _global_norm(tree) -> jax.Array:
    return jnp.sqrt(sum(jnp.sum(leaf ** 2) for leaf in jax.tree_util.tree_leaves(tree)))


def _anchor_and_freeze(grads: GeneratorParams, gen: GeneratorParams, start: GeneratorParams,
                       cfg: AdversarialConfig) -> GeneratorParams:
    """Add the ``anchor`` pull towards ``start`` and zero the parameters ``learn`` leaves out."""
    out = []
    for short, name in zip(LEARNABLE, GeneratorParams._fields):
        g, u, u0 = getattr(grads, name), getattr(gen, name), getattr(start, name)
        if cfg.anchor > 0:
            pull = (u - u0) / jnp.exp(2.0 * start.prior_log_scale) if name == "prior_means" else u - u0
            g = g + cfg.anchor * pull
        out.append(g if short in cfg.learn else jnp.zeros_like(g))
    return GeneratorParams(*out)


def _step(state: AdvState, x_all, m_all, idx, key, start: GeneratorParams, cfg: AdversarialConfig,
          steps_per_epoch: int):
    kind = cfg.discriminator
    xr, mr = x_all[idx], m_all[idx]          # x_all: the real sequences as the discriminator sees them
    b = idx.shape[0]
    # Fresh generated sequences for both players in one draw (paired with the real lengths): the
    # first half for the discriminator step, the second for the generator step.
    both = _draw(key, state.generator, jnp.concatenate([mr, mr], axis=0))
    if cfg.compare == "mean_path":
        both = both._replace(x=state_mean_path(both, jnp.concatenate([mr, mr], axis=0)))
    fake_d = jax.tree_util.tree_map(lambda a: a[:b], both)
    fake = jax.tree_util.tree_map(lambda a: a[b:], both)
    xd = discriminator_view(fake_d.x, mr, centre=cfg.centre, scale_floor=cfg.scale_floor, smoothing=cfg.smoothing)
    d_grads, d_stats = _disc_loss_and_grad(kind, state.discriminator, xr, mr, xd, mr)
    d_opt = _discriminator_optimizer(state.discriminator, cfg, steps_per_epoch)
    with jax.numpy_dtype_promotion("standard"):  # optax mixes its int32 step count with floats
        upd, d_opt_state = d_opt.update(d_grads, state.discriminator_opt, state.discriminator)
    disc = optax.apply_updates(state.discriminator, upd)
    # Generator step against the updated discriminator.
    losses, gx = generator_losses(kind, disc, fake.x, mr, generator_loss=cfg.generator_loss,
                                  with_grad=cfg.estimator == "pathwise", centre=cfg.centre,
                                  scale_floor=cfg.scale_floor, smoothing=cfg.smoothing)
    g_grads, valid = generator_gradient(state.generator, fake, mr, losses, gx, estimator=cfg.estimator,
                                        mean_path=cfg.compare == "mean_path")
    g_grads = _anchor_and_freeze(g_grads, state.generator, start, cfg)
    g_opt = _generator_optimizer(state.generator, cfg, steps_per_epoch)
    with jax.numpy_dtype_promotion("standard"):
        upd, g_opt_state = g_opt.update(g_grads, state.generator_opt, state.generator)
    gen = optax.apply_updates(state.generator, upd)
    dtype = losses.dtype
    g_loss = jnp.sum(jnp.where(valid, losses, jnp.zeros_like(losses))) / jnp.maximum(jnp.sum(valid), 1).astype(dtype)
    metrics = _StepMetrics(d_stats.loss, d_stats.accuracy_real, d_stats.accuracy_fake, d_stats.num_skipped,
                           g_loss, jnp.sum(~valid).astype(jnp.int32), _global_norm(g_grads), _global_norm(d_grads))
    return AdvState(gen, disc, g_opt_state, d_opt_state), metrics


_train_step = jax.jit(_step, static_argnames=("cfg", "steps_per_epoch"))


# ---------------------------------------------------------------------------------------------
# Per-epoch diagnostics


def velocity_log_spectrum(x, mask):
    """``(F,)`` mean over sequences and channels of the log power spectrum of the velocities
    :math:`x_{t+1} - x_t` of a padded batch ``x (N, T, D)``, ``mask (N, T)`` (invalid frames and
    their differences are zero, so sequences shorter than ``T`` are zero-padded),
    ``F = (T - 1) // 2 + 1`` (the real FFT of ``T - 1`` velocities)."""
    m = mask[:, 1:] & mask[:, :-1]
    v = jnp.where(m[..., None], x[:, 1:] - x[:, :-1], 0.0)
    count = jnp.maximum(jnp.sum(m, axis=1), 1).astype(x.dtype)
    power = jnp.abs(jnp.fft.rfft(v, axis=1)) ** 2 / count[:, None, None]
    return jnp.log(jnp.mean(power, axis=(0, 2)) + jnp.finfo(x.dtype).tiny)


def _moments(x, mask):
    w = mask[..., None].astype(x.dtype)
    count = jnp.maximum(jnp.sum(w, axis=(0, 1)), 1.0)
    mean = jnp.sum(x * w, axis=(0, 1)) / count
    var = jnp.sum(((x - mean) * w) ** 2, axis=(0, 1)) / count
    mv = (mask[:, 1:] & mask[:, :-1])[..., None].astype(x.dtype)
    vel = jnp.sum(((x[:, 1:] - x[:, :-1]) * mv) ** 2, axis=(0, 1)) / jnp.maximum(jnp.sum(mv, axis=(0, 1)), 1.0)
    return mean, var, vel


@partial(jax.jit, static_argnames=("centre", "scale_floor"))
def epoch_diagnostics(gen: GeneratorParams, start: GeneratorParams, key, x_real, m_real, *,
                      centre: bool = False, scale_floor: float = 0.0) -> tuple[dict, jax.Array]:
    """How far the generator has moved and how its samples compare with the real data.

    Draws one generated sequence per real one (same lengths, sampled frames, with the per-sequence
    transform applied but not the discriminator's ``smoothing`` or ``mean_path`` view: these
    describe the generator's output) and returns ``(stats, spectrum)``:

    * ``shift_prior_means``: RMS of :math:`(\\mu_0 - \\mu_0^{start}) / s_0^{start}`;
    * ``shift_prior_log_scale``, ``shift_log_concentration``, ``shift_log_sigma``: RMS change of
      :math:`\\log s_0`, :math:`\\log\\eta`, :math:`\\log\\sigma`; ``shift_initial``: total
      variation between :math:`\\pi` and its start;
    * ``prior_scale_mean``, ``sigma_mean``: mean :math:`s_0` and :math:`\\sigma` (is the prior
      tight enough to matter against the emission noise?);
    * ``sample_mean_error``: RMS over channels of the pooled mean difference, in real standard
      deviations (0 by construction under ``centre``, which removes every sequence's mean);
    * ``sample_log_var_ratio``: RMS over channels of :math:`\\log(\\mathrm{var}_G/\\mathrm{var}_{data})`;
    * ``sample_velocity_log_ratio``: mean over channels of :math:`\\log(E|\\Delta x_G|^2/E|\\Delta x_{data}|^2)`
      (positive: generated motion is rougher than real motion);
    * ``velocity_spectrum_distance``: RMS over frequencies of the difference of the
      :func:`velocity_log_spectrum` of generated and real data;

    and ``spectrum``, the generated sequences' ``(F,)`` velocity log spectrum.
    """
    fake = standardise_batch(_draw(key, gen, m_real).x, m_real, centre, scale_floor)
    s0 = jnp.exp(start.prior_log_scale)
    rms = lambda a: jnp.sqrt(jnp.mean(a ** 2))  # noqa: E731
    mr, vr, velr = _moments(x_real, m_real)
    mf, vf, velf = _moments(fake, m_real)
    tiny = jnp.finfo(x_real.dtype).tiny
    sr = velocity_log_spectrum(x_real, m_real)
    sf = velocity_log_spectrum(fake, m_real)
    stats = {
        "shift_prior_means": rms((gen.prior_means - start.prior_means) / s0),
        "shift_prior_log_scale": rms(gen.prior_log_scale - start.prior_log_scale),
        "shift_log_concentration": rms(gen.log_concentration - start.log_concentration),
        "shift_log_sigma": rms(gen.log_sigma - start.log_sigma),
        "shift_initial": 0.5 * jnp.sum(jnp.abs(jax.nn.softmax(gen.initial_logits)
                                               - jax.nn.softmax(start.initial_logits))),
        "prior_scale_mean": jnp.mean(jnp.exp(gen.prior_log_scale)),
        "sigma_mean": jnp.mean(jnp.exp(gen.log_sigma)),
        "sample_mean_error": rms((mf - mr) / jnp.sqrt(vr + tiny)),
        "sample_log_var_ratio": rms(jnp.log((vf + tiny) / (vr + tiny))),
        "sample_velocity_log_ratio": jnp.mean(jnp.log((velf + tiny) / (velr + tiny))),
        "velocity_spectrum_distance": rms(sf - sr),
    }
    return stats, sf


# ---------------------------------------------------------------------------------------------
# Estimator variance on a fixed model and batch


@partial(jax.jit, static_argnames=("kind", "estimators", "generator_loss", "num_repeats"))
def _repeat_gradients(key, gen, disc, mask, kind, estimators, generator_loss, num_repeats):
    def one(k):
        fake = _draw(k, gen, mask)
        losses, gx = generator_losses(kind, disc, fake.x, mask, generator_loss=generator_loss,
                                      with_grad="pathwise" in estimators)
        out = generator_gradients(gen, fake, mask, losses, gx, estimators=estimators)
        return {e: out[e][0] for e in estimators}

    return jax.lax.map(one, jax.random.split(key, num_repeats))


def gradient_variance(key: jax.Array, gen: GeneratorParams, disc, mask, *, discriminator: str = "hmm",
                      estimators=ESTIMATORS, generator_loss: str = "nonsaturating",
                      num_repeats: int = 256) -> dict:
    """Variance of each estimator's minibatch gradient, for a fixed generator and discriminator.

    Every repeat draws a fresh batch of ``N = mask.shape[0]`` generated sequences (lengths from
    ``mask (N, T)``); all estimators see the same draws.

    Returns:
        ``{estimator: {field: mean over entries of the variance across repeats}}``, plus
        ``{estimator: {field + "_mean": mean over entries of |mean gradient|}}`` for scale.
    """
    mask = jnp.asarray(mask, bool)
    estimators = tuple(estimators)
    grads = _repeat_gradients(key, gen, disc, mask, discriminator, estimators, generator_loss, int(num_repeats))
    out = {}
    for est in estimators:
        row = {}
        for name in GeneratorParams._fields:
            a = np.asarray(getattr(grads[est], name))
            row[name] = float(np.mean(np.var(a, axis=0, ddof=1)))
            row[name + "_mean"] = float(np.mean(np.abs(np.mean(a, axis=0))))
        out[est] = row
    return out


# ---------------------------------------------------------------------------------------------
# Public entry point


def _as_batch(sequences, mask, dtype):
    if isinstance(sequences, (list, tuple)):
        if mask is not None:
            raise InvalidValueError("fit_adversarial: pass mask only with a padded (N, T, D) array")
        x, m = pad_batch(check_sequences(sequences), dtype=dtype)
    else:
        x = np.asarray(sequences)
        if x.ndim != 3:
            raise ShapeError(f"sequences must be a list of (T, D) arrays or a padded (N, T, D) array, "
                             f"got shape {x.shape}")
        m = np.ones(x.shape[:2], bool) if mask is None else np.asarray(mask)
        if m.shape != x.shape[:2]:
            raise ShapeError(f"mask must have shape {x.shape[:2]} (N, T), got {m.shape}")
        m = check_batch_mask("mask", m)
        bad = ~np.all(np.isfinite(x) | ~m[..., None], axis=(1, 2))
        if bad.any():
            raise InvalidValueError(f"sequences[{int(np.argmax(bad))}] has non-finite values on valid frames")
        x = np.where(m[..., None], x, 0.0).astype(dtype)
    return np.ascontiguousarray(x, dtype=dtype), m


def init_discriminator(key: jax.Array, gen: GeneratorParams, x, mask, cfg: AdversarialConfig, *, seed: int):
    """The initial discriminator for real batch ``(x (N, T, D), mask (N, T))`` (as the discriminator
    sees it, :func:`discriminator_view`): the HMM pair of
    :func:`~posehmm.learn.discriminator.init_hmm_pair` (its :math:`\\phi^-` fitted to ``N``
    sequences from ``gen`` with the real lengths) or a freshly initialised CNN."""
    dtype = jnp.result_type(gen.prior_means)
    if cfg.discriminator == "cnn":
        return _cnn.TemporalCNN(x.shape[-1], key=key, hidden=cfg.cnn_hidden, kernel_size=cfg.cnn_kernel,
                                dtype=dtype)
    m = jnp.asarray(mask, bool)
    drawn = _draw(key, gen, m)
    fake = discriminator_view(state_mean_path(drawn, m) if cfg.compare == "mean_path" else drawn.x, m,
                              centre=cfg.centre, scale_floor=cfg.scale_floor,
                              smoothing=cfg.smoothing)
    return _hmmd.init_hmm_pair((x, mask), (np.asarray(fake), mask), cfg.discriminator_states, seed=seed,
                               em_iters=cfg.em_iters, negative=cfg.discriminator_init)


def _fingerprint(x, m) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(x).tobytes())
    h.update(np.ascontiguousarray(m).tobytes())
    h.update(str(x.shape).encode())
    return h.hexdigest()


def _save_checkpoint(path: Path, state: AdvState, history: dict, meta: dict, start: GeneratorParams) -> None:
    leaves = jax.tree_util.tree_leaves(state)
    arrays = {f"leaf_{i:04d}": np.asarray(a) for i, a in enumerate(leaves)}
    for k, v in history.items():
        arrays[f"history_{k}"] = np.asarray(v)
    for k in GeneratorParams._fields:
        arrays[f"start_{k}"] = np.asarray(getattr(start, k))
    arrays["meta"] = np.array(json.dumps(meta, sort_keys=True))
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_savez(path, arrays)


def _load_checkpoint(path: Path, template: AdvState, meta: dict) -> tuple[AdvState, dict, int, GeneratorParams]:
    try:
        with np.load(path, allow_pickle=False) as z:
            files = dict(z.items())
    except Exception as exc:  # noqa: BLE001 - any unreadable file is a corrupt checkpoint
        raise ModelFileError(f"{path}: cannot read the adversarial checkpoint ({exc})") from None
    try:
        saved = json.loads(str(files["meta"]))
    except (KeyError, ValueError):
        raise ModelFileError(f"{path}: checkpoint has no readable metadata") from None
    if saved.get("format") != CHECKPOINT_FORMAT or saved.get("version") != CHECKPOINT_VERSION:
        raise ModelFileError(f"{path}: not a {CHECKPOINT_FORMAT} v{CHECKPOINT_VERSION} file "
                             f"(format {saved.get('format')!r}, version {saved.get('version')!r})")
    for k in ("config", "seed", "data", "dtype", "num_states", "emission_dim"):
        if saved.get(k) != meta[k]:
            raise InvalidValueError(f"{path}: cannot resume: the checkpoint's {k} ({saved.get(k)!r}) differs "
                                    f"from this run's ({meta[k]!r})")
    leaves, treedef = jax.tree_util.tree_flatten(template)
    restored = []
    for i, ref in enumerate(leaves):
        a = files.get(f"leaf_{i:04d}")
        if a is None or a.shape != np.shape(ref) or a.dtype != np.asarray(ref).dtype:
            raise ModelFileError(f"{path}: checkpoint array {i} is missing or has the wrong shape/dtype")
        restored.append(jnp.asarray(a))
    if f"leaf_{len(leaves):04d}" in files:
        raise ModelFileError(f"{path}: checkpoint holds more arrays than this configuration expects")
    try:
        history = {k: list(files[f"history_{k}"]) for k in (*HISTORY_FIELDS, "spectrum_generated")}
        start = GeneratorParams(*(jnp.asarray(files[f"start_{k}"]) for k in GeneratorParams._fields))
        for k, ref in zip(GeneratorParams._fields, template.generator):
            a = getattr(start, k)
            if a.shape != np.shape(ref) or a.dtype != np.asarray(ref).dtype:
                raise ModelFileError(f"{path}: checkpoint array start_{k} has the wrong shape or dtype")
    except KeyError as exc:
        raise ModelFileError(f"{path}: checkpoint lacks {exc.args[0]}") from None
    return jax.tree_util.tree_unflatten(treedef, restored), history, int(saved["epoch"]), start


def _template_state(cfg: AdversarialConfig, gen: GeneratorParams, d: int, steps: int) -> AdvState:
    dtype = jnp.result_type(gen.prior_means)
    if cfg.discriminator == "cnn":
        disc = _cnn.TemporalCNN(d, key=jax.random.PRNGKey(0), hidden=cfg.cnn_hidden,
                                kernel_size=cfg.cnn_kernel, dtype=dtype)
    else:
        qd = cfg.discriminator_states
        u = _hmmd.HMMLogits(jnp.zeros((qd,), dtype), jnp.zeros((qd, qd), dtype), jnp.zeros((qd, d), dtype),
                            jnp.zeros((qd, d), dtype))
        disc = _hmmd.HMMPairParams(u, u)
    return AdvState(gen, disc, _generator_optimizer(gen, cfg, steps).init(gen),
                    _discriminator_optimizer(disc, cfg, steps).init(disc))


def _init_from_hhmm_m(x, m, num_states, seed, dtype):
    """HHMM-M (Algorithm 1, :mod:`posehmm.learn.empirical_bayes`) with its defaults: the §3.2 start
    (on the already transformed sequences, when the transform is on)."""
    from .empirical_bayes import EBConfig, fit_empirical_bayes

    seqs = [x[n][m[n]] for n in range(x.shape[0])]
    (hyper, _), _ = fit_empirical_bayes(seqs, EBConfig(num_states=num_states, seed=int(seed)), dtype=dtype)
    return hyper


def _checkpoint_meta(path: Path) -> dict | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            return json.loads(str(z["meta"]))
    except Exception:  # noqa: BLE001 - reported properly by _load_checkpoint
        return None


def _placeholder_hyper(q: int, d: int, dtype) -> HHMMHyper:
    """Shapes-only hyperparameters (a resumed run takes every value from its checkpoint)."""
    return HHMMHyper(jnp.full((q,), 1.0 / q, dtype), jnp.zeros((q, d), dtype), jnp.ones((q, q), dtype),
                     jnp.zeros((q, d), dtype), jnp.zeros((q, d), dtype))


def fit_adversarial(sequences, init_hyper: HHMMHyper | None = None, *, seed: int, mask=None,
                    num_states: int | None = None, discriminator: str = "hmm", epochs: int = 120,
                    batch_size: int = 8, checkpoint_dir: str | os.PathLike | None = None,
                    resume: bool = False, callback: Callable[[int, dict], Any] | None = None,
                    progress: bool = False, **config) -> tuple[HHMMHyper, AdversarialInfo]:
    """Learn HHMM hyperparameters adversarially (HHMM-A, method.md §3.2).

    Args:
        sequences: list of ``(T_n, D)`` arrays, or a padded ``(N, T, D)`` array with ``mask``.
        init_hyper: starting :class:`~posehmm.params.HHMMHyper` (e.g. the HHMM-M solution);
            ``None`` runs HHMM-M (:mod:`posehmm.learn.empirical_bayes`) with ``num_states`` (not
            needed when resuming from a checkpoint, which holds every value).
        seed: seeds every random draw (sampling, minibatch order, initialisation).
        mask: ``(N, T)`` bool for a padded array (right-padded).
        num_states: ``Q`` when ``init_hyper`` is None.
        discriminator: ``"hmm"`` (HMM pair) or ``"cnn"``.
        epochs: total epochs (a resumed run continues up to this number).
        batch_size: real sequences per minibatch (capped at ``N``).
        checkpoint_dir: if given, ``adversarial_checkpoint.npz`` is (atomically) rewritten there
            after every epoch.
        resume: continue from the checkpoint in ``checkpoint_dir`` if one exists; the result equals
            an uninterrupted run bit-for-bit.
        callback: ``callback(epoch, metrics)`` after every epoch (1-based epoch; metrics as in
            :meth:`AdversarialInfo.history`).
        progress: show a progress bar (:func:`posehmm._progress.progress_bar`) with D/G losses and D accuracies.
        **config: any other :class:`AdversarialConfig` field (``estimator``, ``learning_rate``, ...).

    Returns:
        ``(hyper, info)``: the learned :class:`~posehmm.params.HHMMHyper` and
        :class:`AdversarialInfo`.

    Raises:
        InvalidValueError, ShapeError: bad data, hyperparameters or configuration.
        ModelFileError: an unreadable or mismatched checkpoint when resuming.
    """
    unknown = set(config) - {f.name for f in dataclasses.fields(AdversarialConfig)}
    if unknown:
        raise InvalidValueError(f"fit_adversarial: unknown option(s) {sorted(unknown)}")
    cfg = AdversarialConfig(discriminator=discriminator, epochs=int(epochs), batch_size=int(batch_size),
                            **config)
    cfg.validate()
    if resume and checkpoint_dir is None:
        raise InvalidValueError("fit_adversarial: resume=True needs checkpoint_dir")
    ckpt = Path(checkpoint_dir) / CHECKPOINT_NAME if checkpoint_dir is not None else None
    saved = _checkpoint_meta(ckpt) if resume and ckpt.exists() else None
    if init_hyper is not None:
        dtype = jnp.result_type(jnp.asarray(init_hyper.prior_means))
    elif saved is not None and "dtype" in saved:
        dtype = np.dtype(saved["dtype"])
    else:
        dtype = jnp.result_type(float)
    x, m = _as_batch(sequences, mask, np.dtype(dtype))
    x = np.asarray(standardise_batch(jnp.asarray(x), jnp.asarray(m), cfg.centre, cfg.scale_floor))
    n, t_max, d = x.shape
    if saved is not None and num_states is not None and isinstance(saved.get("num_states"), int) \
            and int(num_states) != saved["num_states"]:
        raise InvalidValueError(f"{ckpt}: the checkpoint has Q={saved['num_states']} states but num_states="
                                f"{num_states} was asked for; resume with the same number of states")
    if init_hyper is None:
        if saved is not None and isinstance(saved.get("num_states"), int):
            init_hyper = _placeholder_hyper(saved["num_states"], d, dtype)   # values come from the checkpoint
        elif num_states is None or int(num_states) < 1:
            raise InvalidValueError("fit_adversarial: give init_hyper or num_states >= 1")
        else:
            init_hyper = _init_from_hhmm_m(x, m, int(num_states), seed, dtype)
    check_hyper("init_hyper", init_hyper, d)
    gen = to_unconstrained(jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), init_hyper))

    b = min(cfg.batch_size, n)
    steps = -(-n // b)
    root = jax.random.PRNGKey(int(seed))
    k_init, k_perm, k_train = jax.random.split(root, 3)
    meta = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "config": cfg.resume_key(),
            "seed": int(seed), "data": _fingerprint(x, m), "dtype": str(np.dtype(dtype)),
            "num_states": int(gen.prior_means.shape[0]), "emission_dim": int(d)}
    history: dict = {k: [] for k in (*HISTORY_FIELDS, "spectrum_generated")}
    start = 0
    gen_start = gen
    x_view = np.asarray(discriminator_view(jnp.asarray(x), jnp.asarray(m), smoothing=cfg.smoothing, transformed=True))
    if resume and ckpt.exists():
        state, history, start, gen_start = _load_checkpoint(ckpt, _template_state(cfg, gen, d, steps), meta)
    else:
        disc = init_discriminator(k_init, gen, x_view, m, cfg, seed=int(seed))
        state = AdvState(gen, disc, _generator_optimizer(gen, cfg, steps).init(gen),
                         _discriminator_optimizer(disc, cfg, steps).init(disc))
    x_dev, m_dev, x_view_dev = jnp.asarray(x), jnp.asarray(m), jnp.asarray(x_view)
    k_diag = jax.random.fold_in(root, 0x5EED)      # the same draws every epoch: smooth curves
    spectrum_real = np.asarray(velocity_log_spectrum(x_dev, m_dev))
    step_cfg = dataclasses.replace(cfg, epochs=1)  # the step does not depend on the epoch count: one compile

    bar = progress_bar(total=cfg.epochs, initial=min(start, cfg.epochs), desc=f"HHMM-A ({cfg.discriminator})",
                       unit="epoch", disable=not progress)
    t0 = time.perf_counter()
    try:
        for epoch in range(start, cfg.epochs):
            perm = jax.random.permutation(jax.random.fold_in(k_perm, epoch), n)
            perm = jnp.concatenate([perm, perm[: steps * b - n]])
            k_epoch = jax.random.fold_in(k_train, epoch)
            acc = []
            for s in range(steps):
                idx = perm[s * b:(s + 1) * b]
                state, metrics = _train_step(state, x_view_dev, m_dev, idx, jax.random.fold_in(k_epoch, s),
                                             gen_start, cfg=step_cfg, steps_per_epoch=steps)
                acc.append(metrics)
            acc = jax.device_get(acc)
            row = {"d_loss": float(np.mean([a.d_loss for a in acc])),
                   "g_loss": float(np.mean([a.g_loss for a in acc])),
                   "d_accuracy_real": float(np.mean([a.d_accuracy_real for a in acc])),
                   "d_accuracy_fake": float(np.mean([a.d_accuracy_fake for a in acc])),
                   "d_skipped": int(np.sum([a.d_skipped for a in acc])),
                   "g_skipped": int(np.sum([a.g_skipped for a in acc])),
                   "g_grad_norm": float(np.mean([a.g_grad_norm for a in acc])),
                   "d_grad_norm": float(np.mean([a.d_grad_norm for a in acc]))}
            stats, spectrum = epoch_diagnostics(state.generator, gen_start, k_diag, x_dev, m_dev, centre=cfg.centre,
                                                scale_floor=float(cfg.scale_floor))
            row.update({k: float(v) for k, v in jax.device_get(stats).items()})
            for k in HISTORY_FIELDS:
                history[k].append(row[k])
            history["spectrum_generated"].append(np.asarray(spectrum))
            if ckpt is not None:
                _save_checkpoint(ckpt, state, history, {**meta, "epoch": epoch + 1}, gen_start)
            bar.set_postfix(D=f"{row['d_loss']:.3f}", G=f"{row['g_loss']:.3f}",
                            acc_real=f"{row['d_accuracy_real']:.2f}", acc_fake=f"{row['d_accuracy_fake']:.2f}")
            bar.update(1)
            if callback is not None:
                callback(epoch + 1, {"epoch": epoch + 1, **row})
    finally:
        bar.close()
    seconds = time.perf_counter() - t0
    num_epochs = len(history["d_loss"])
    info = AdversarialInfo(
        d_loss=np.asarray(history["d_loss"], float), g_loss=np.asarray(history["g_loss"], float),
        d_accuracy_real=np.asarray(history["d_accuracy_real"], float),
        d_accuracy_fake=np.asarray(history["d_accuracy_fake"], float),
        d_skipped=np.asarray(history["d_skipped"], np.int64), g_skipped=np.asarray(history["g_skipped"], np.int64),
        num_epochs=num_epochs, resumed_from=start, seconds=seconds, discriminator=state.discriminator, config=cfg,
        diagnostics={k: np.asarray(history[k], float) for k in DIAGNOSTIC_FIELDS}, spectrum_real=spectrum_real,
        spectrum_generated=np.asarray(history["spectrum_generated"], float).reshape(num_epochs, -1))
    return to_hyper(state.generator), info
