"""The generator loss and the Monte Carlo estimators of its gradient (method.md §3.2, §4.5).

:func:`generator_losses` scores generated sequences under a discriminator; :func:`generator_gradient`
turns the losses (and, for ``"pathwise"``, their frame gradients) into an unbiased estimate of
:math:`\\nabla_\\alpha \\mathbb E_{\\theta, X \\sim G_\\alpha}[L(X)]` by one of
:data:`~posehmm.configs.adversarial.ESTIMATORS` (the package docstring defines them);
:func:`gradient_variance` measures their variance on a fixed model.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ...configs.adversarial import ESTIMATORS
from ...errors import InvalidValueError
from ...hmm.gradients import loglik_grad, softmax_logit_grad
from ..discriminator import Discriminator, average_finite
from ..generator import GeneratedBatch, GeneratorParams, path_frames, prior_score, sequence_hmm
from .discriminators import get_discriminator
from .view import discriminator_view, draw_generated
from ..._jit import jit

__all__ = ["generator_losses", "generator_gradient", "generator_gradients", "trajectory_cotangents",
           "gradient_variance"]


def _loss_from_logit(logit, generator_loss: str):
    # The generator minimises E[L]: -log D (non-saturating) or log(1 - D) (minimax).
    if generator_loss == "nonsaturating":
        return jax.nn.softplus(-logit)
    return -jax.nn.softplus(logit)


def generator_losses(kind: str | Discriminator, disc, x, mask, *, generator_loss: str = "nonsaturating",
                     with_grad: bool = False, centre: bool = False, scale_floor: float = 0.0,
                     smoothing: int = 1):
    """Per-sequence generator loss :math:`L(X_n)` under discriminator ``disc`` (of ``kind``, a name of
    :data:`~posehmm.configs.adversarial.DISCRIMINATORS` or a
    :class:`~posehmm.learn.discriminator.Discriminator`), for a batch ``x (N, T, D)``,
    ``mask (N, T)``; the discriminator sees :func:`~posehmm.learn.adversarial.discriminator_view` of ``x``.

    Returns ``(losses (N,), dloss_dx (N, T, D) or None)``; the gradient (with respect to the
    untransformed ``x``) only if ``with_grad``.
    """
    logit = get_discriminator(kind).logit

    def one(xn, mn):
        xt = discriminator_view(xn[None], mn[None], centre=centre, scale_floor=scale_floor, smoothing=smoothing)[0]
        return _loss_from_logit(logit(disc, xt, mn), generator_loss)

    if with_grad:
        losses, gx = jax.vmap(jax.value_and_grad(one))(x, mask)
        return losses, gx
    return jax.vmap(one)(x, mask), None


def _sample_terms(gen: GeneratorParams, log_a, means, x, mask):
    """Per-sequence :math:`\\nabla\\log P(\\theta\\mid\\hat\\alpha)` and the HMM partials for
    :math:`\\pi` (softmax logits), :math:`\\kappa` and :math:`\\mu`."""
    params = sequence_hmm(gen, log_a, means)
    g = loglik_grad(params, x, mask, method="fisher")
    g_logits = softmax_logit_grad(params.initial_probs, g.initial_probs)
    return prior_score(gen, log_a, means), g_logits, g.log_sigma, g.means


def trajectory_cotangents(gen: GeneratorParams, batch: GeneratedBatch, mask, dloss_dx, order: int):
    """Per-sample :math:`\\partial L/\\partial\\mu_n` and :math:`\\partial L/\\partial\\kappa`
    (``(N, Q, K D)`` each) of generated trajectories (``deltas = order``): the frames
    :math:`c_n = \\bar c(\\mu_n, \\sigma) + L(\\sigma)^{-T} z_n` along the drawn paths
    (:func:`~posehmm.learn.generator.path_frames`) differentiated by reverse mode through the banded
    solve, for the cotangents ``dloss_dx (N, T, D)`` (0 outside ``mask``)."""
    lengths = jnp.sum(jnp.asarray(mask, bool), axis=1).astype(jnp.int32)
    gx = jnp.where(mask[..., None], dloss_dx, jnp.zeros_like(dloss_dx))

    def one(states, means, z, length, g):
        _, vjp = jax.vjp(lambda mu, ls: path_frames(states, mu, ls, z, length, order), means, gen.log_sigma)
        return vjp(g)

    return jax.vmap(one)(batch.states, batch.means, batch.trajectory_noise, lengths, gx)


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
                       estimator: str = "pathwise", valid=None, mean_path: bool = False, deltas: int = 0
                       ) -> tuple[GeneratorParams, jax.Array]:
    """Monte Carlo estimate of :math:`\\nabla_\\alpha \\mathbb E_{\\theta, X \\sim G_\\alpha}[L(X)]` from one batch.

    Args:
        gen: the generator that drew ``batch``.
        batch: :class:`~posehmm.learn.generator.GeneratedBatch` of ``N`` sequences ``(N, T, D)``.
        mask: ``(N, T)`` valid frames of each generated sequence (the loss sees only those).
        losses: ``(N,)`` :math:`L(X_n)`.
        dloss_dx: ``(N, T, D)`` :math:`\\partial L/\\partial X_n`; required for ``"pathwise"``.
        estimator: ``"score"``, ``"reparam"`` or ``"pathwise"`` (package docstring).
        valid: optional ``(N,)`` bool: samples to use at all (default all), e.g. to leave out
            filler sequences of a partial batch.
        mean_path: the loss was computed on the state-mean path (:func:`generator_gradients`).
        deltas: the generator's dynamic windows; with ``deltas > 0`` ``batch.x`` are static
            trajectories and only ``"pathwise"`` is valid (:func:`generator_gradients`).

    Returns:
        ``(grad, valid)``: a :class:`~posehmm.learn.generator.GeneratorParams` gradient (mean over
        the valid samples) and the ``(N,)`` bool mask of samples used; a sample with a non-finite
        loss or gradient is left out of both the mean and the others' baselines.
    """
    return generator_gradients(gen, batch, mask, losses, dloss_dx, estimators=(estimator,),
                               valid=valid, mean_path=mean_path, deltas=deltas)[estimator]


def generator_gradients(gen: GeneratorParams, batch: GeneratedBatch, mask, losses, dloss_dx=None, *,
                        estimators: tuple[str, ...] = ESTIMATORS, valid=None, mean_path: bool = False,
                        deltas: int = 0) -> dict:
    """:func:`generator_gradient` for several estimators on the same draws, sharing the per-sample
    HMM gradients: ``{estimator: (grad, valid)}``.

    With ``mean_path`` the loss was computed on ``batch.x`` = the state-mean path
    :math:`\\mu_{z_t}` (a function of :math:`\\theta` and :math:`Z` only): :math:`\\pi` then gets
    the score of the initial state, :math:`e_{z_1} - \\pi`, and :math:`\\sigma` nothing.

    With ``deltas > 0`` ``batch.x`` are the static trajectories along the drawn paths (from
    ``batch.trajectory_noise``; noise-free ones for ``mean_path``), and only ``"pathwise"`` is
    valid: :math:`\\mu_0, \\tau, \\kappa` get the exact reverse-mode gradient through the banded
    solve (:func:`trajectory_cotangents`); :math:`\\eta` the Dirichlet score of :math:`A_n` and
    :math:`\\pi` the score of the initial state, :math:`e_{z_1} - \\pi`, which is all the path's
    law owes to them (the trajectory given the path involves neither)."""
    for estimator in estimators:
        if estimator not in ESTIMATORS:
            raise InvalidValueError(f"estimator must be one of {', '.join(map(repr, ESTIMATORS))}, "
                                    f"got {estimator!r}")
        if estimator == "pathwise" and dloss_dx is None:
            raise InvalidValueError("estimator='pathwise' needs dloss_dx (the loss gradient w.r.t. the frames)")
        if deltas and estimator != "pathwise":
            raise InvalidValueError(f"estimator={estimator!r} is not available with deltas={deltas}: it uses the "
                                    "frame-wise HMM emission score, and a trajectory's density given its state path "
                                    "is not the product of per-frame emissions; use estimator='pathwise'")
    n = losses.shape[0]
    dtype = losses.dtype
    mask = jnp.asarray(mask, bool)
    if deltas:
        return {"pathwise": _trajectory_pathwise(gen, batch, mask, losses, dloss_dx, valid, _order(deltas))}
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
        out[estimator] = average_finite(per_sample, use)
    return out


def _trajectory_pathwise(gen: GeneratorParams, batch: GeneratedBatch, mask, losses, dloss_dx, valid, order: int):
    """The ``"pathwise"`` estimate for trajectories (:func:`generator_gradients` with ``deltas``)."""
    if batch.trajectory_noise is None:
        raise InvalidValueError("deltas > 0 needs a batch of trajectories (sample_batch(..., deltas=...))")
    n = losses.shape[0]
    dtype = losses.dtype
    q = gen.prior_means.shape[0]
    prior = jax.vmap(prior_score, in_axes=(None, 0, 0))(gen, batch.log_transition, batch.means)
    g_logits = jax.nn.one_hot(batch.states[:, 0], q, dtype=dtype) - jax.nn.softmax(gen.initial_logits)[None]
    dmu, dkappa = trajectory_cotangents(gen, batch, mask, dloss_dx, order)
    use = jnp.isfinite(losses)
    if valid is not None:
        use = use & jnp.asarray(valid, bool)
    for leaf in (prior.log_concentration, dloss_dx, dmu, dkappa):
        use = use & _batch_rows(leaf, n)
    centred = jnp.where(use, losses - _leave_one_out(losses, use), jnp.zeros_like(losses))

    def w(a):
        return centred.reshape((n,) + (1,) * (a.ndim - 1)) * a

    s0 = jnp.exp(gen.prior_log_scale)
    per_sample = GeneratorParams(w(g_logits), dkappa, w(prior.log_concentration), dmu, dmu * s0 * batch.mean_noise)
    return average_finite(per_sample, use)


def _order(deltas):
    """``deltas`` as a static argument: an int (HTS's windows) or a tuple of custom windows, as given."""
    return deltas if isinstance(deltas, tuple) else int(deltas)


@partial(jit, static_argnames=("kind", "estimators", "generator_loss", "num_repeats", "deltas"))
def _repeat_gradients(key, gen, disc, mask, kind, estimators, generator_loss, num_repeats, deltas=0):
    def one(k):
        fake = draw_generated(k, gen, mask, deltas=deltas)
        losses, gx = generator_losses(kind, disc, fake.x, mask, generator_loss=generator_loss,
                                      with_grad="pathwise" in estimators)
        out = generator_gradients(gen, fake, mask, losses, gx, estimators=estimators, deltas=deltas)
        return {e: out[e][0] for e in estimators}

    return jax.lax.map(one, jax.random.split(key, num_repeats))


def gradient_variance(key: jax.Array, gen: GeneratorParams, disc, mask, *, discriminator: str = "hmm",
                      estimators=None, generator_loss: str = "nonsaturating",
                      num_repeats: int = 256, deltas: int = 0) -> dict:
    """Variance of each estimator's minibatch gradient, for a fixed generator and discriminator
    (``disc``, of kind ``discriminator``).

    Every repeat draws a fresh batch of ``N = mask.shape[0]`` generated sequences (lengths from
    ``mask (N, T)``); all estimators see the same draws. ``estimators`` defaults to all of
    :data:`~posehmm.configs.adversarial.ESTIMATORS`, or ``("pathwise",)`` with ``deltas``
    (trajectories; the only valid one there).

    Returns:
        ``{estimator: {field: mean over entries of the variance across repeats}}``, plus
        ``{estimator: {field + "_mean": mean over entries of |mean gradient|}}`` for scale.
    """
    mask = jnp.asarray(mask, bool)
    estimators = tuple(estimators) if estimators is not None else (("pathwise",) if deltas else ESTIMATORS)
    grads = _repeat_gradients(key, gen, disc, mask, get_discriminator(discriminator), estimators, generator_loss,
                              int(num_repeats), _order(deltas))
    out = {}
    for est in estimators:
        row = {}
        for name in GeneratorParams._fields:
            a = np.asarray(getattr(grads[est], name))
            row[name] = float(np.mean(np.var(a, axis=0, ddof=1)))
            row[name + "_mean"] = float(np.mean(np.abs(np.mean(a, axis=0))))
        out[est] = row
    return out
