"""HMM-pair discriminator of HHMM-A (method.md §3.2).

Two Gaussian HMMs, :math:`\\phi^+` (real) and :math:`\\phi^-` (generated), form a generative
classifier

.. math:: D_\\phi(X) = \\sigma\\Big(\\tfrac1T\\big[\\log P(X\\mid\\phi^+) - \\log P(X\\mid\\phi^-)\\big]\\Big),

with :math:`T` the number of valid frames of :math:`X` (C20's per-frame scaling). It is trained by
gradient ascent on the GAN value :math:`V = \\mathbb E_{data}\\log D + \\mathbb E_G \\log(1-D)`, i.e. by
descent on the binary cross-entropy :math:`-V`. Each HMM is held in softmax-logit coordinates
(:class:`HMMLogits`), so :math:`\\pi` and the rows of :math:`A` stay on the simplex whatever the step.

Per sequence, :math:`\\partial V/\\partial\\phi^\\pm` is exact: the chain rule through the sigmoid
times the engine's log-likelihood gradient (:func:`posehmm.hmm.gradients.loglik_grad`, Fisher form,
mapped to logits). Per-sample gradients that are not finite are dropped from the average and
counted (:func:`average_finite`).

This module also defines the discriminator protocol, :class:`Discriminator`: a named tuple of pure
functions (in the style of optax's ``GradientTransformation``) through which
:mod:`posehmm.learn.adversarial` trains any discriminator without knowing which it is.
:data:`HMM_PAIR` is the HMM pair's instance; :data:`posehmm.learn.cnn_discriminator.TEMPORAL_CNN`
the CNN's. A new discriminator needs its own module with one such instance and one entry in
:data:`posehmm.learn.adversarial.discriminators.DISCRIMINATORS_BY_NAME` (and its name in
:data:`posehmm.configs.adversarial.DISCRIMINATORS`, which the configuration validates against).
"""

from __future__ import annotations

import warnings
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..configs.adversarial import AdversarialConfig
from ..hmm.gradients import logit_grads, loglik_grad
from ..hmm.inference import log_likelihood
from ..params import HMMParams

__all__ = [
    "Discriminator",
    "HMM_PAIR",
    "HMMLogits",
    "HMMPairParams",
    "DiscriminatorStats",
    "hmm_to_logits",
    "logits_to_hmm",
    "hmm_pair_logit",
    "hmm_pair_logit_and_grad",
    "hmm_pair_loss",
    "hmm_pair_loss_and_grad",
    "init_hmm_pair",
    "hmm_pair_init",
    "hmm_pair_template",
    "hmm_pair_optimizer",
    "average_finite",
    "bce_terms",
]


class HMMLogits(NamedTuple):
    """A Gaussian HMM in unconstrained coordinates.

    Attributes:
        initial_logits: ``(Q,)`` softmax logits of :math:`\\pi`.
        transition_logits: ``(Q, Q)`` row-wise softmax logits of :math:`A`.
        means: ``(Q, D)``.
        log_sigma: ``(Q, D)`` :math:`\\kappa`.
    """

    initial_logits: jax.Array
    transition_logits: jax.Array
    means: jax.Array
    log_sigma: jax.Array


class HMMPairParams(NamedTuple):
    """The discriminator :math:`\\phi = \\{\\phi^+, \\phi^-\\}`: ``positive`` models real data,
    ``negative`` generated data."""

    positive: HMMLogits
    negative: HMMLogits


class DiscriminatorStats(NamedTuple):
    """Minibatch diagnostics of a discriminator step (scalars).

    Attributes:
        loss: :math:`-V` = mean BCE on real + mean BCE on generated (``2 log 2`` at chance).
        accuracy_real: fraction of real sequences with :math:`D > 1/2`.
        accuracy_fake: fraction of generated sequences with :math:`D < 1/2`.
        num_skipped: per-sample gradients dropped as non-finite.
    """

    loss: jax.Array
    accuracy_real: jax.Array
    accuracy_fake: jax.Array
    num_skipped: jax.Array


class Discriminator(NamedTuple):
    """A discriminator of HHMM-A: five pure functions (an optax-style named tuple; hashable, so it
    can be a static argument of ``jax.jit``). ``params`` is the discriminator's own pytree.

    Attributes:
        init: ``init(key, real, sample_fake, cfg, *, seed) -> params``, the initial discriminator.
            ``real`` is ``(x (N, T, D), mask (N, T))``, the real sequences as the discriminator sees
            them; ``sample_fake(key) -> (x, mask)`` draws as many generated sequences with the real
            lengths, in the same view (call it only if the initialisation needs them); ``cfg`` is the
            :class:`~posehmm.configs.adversarial.AdversarialConfig`; ``seed`` an int for host-side
            randomness. Runs eagerly (not traced). The parameters take the dtype of ``real``'s ``x``.
        logit: ``logit(params, x (T, D), mask (T,) or None) -> ()``, :math:`\\log D/(1-D)` of one
            sequence; traceable and differentiable in ``x`` (the pathwise generator gradient).
        loss_and_grad: ``loss_and_grad(params, x_real, mask_real, x_fake, mask_fake) ->
            (grads, DiscriminatorStats)``: the gradient of :math:`-V` on one minibatch of padded
            ``(N, T, D)`` batches, non-finite per-sample terms skipped and counted; traceable.
        template: ``template(emission_dim, cfg, dtype) -> params`` with the leaves (shapes, dtypes,
            order) that ``init`` returns and arbitrary values: what a checkpoint is restored into.
        optimizer: ``optimizer(cfg, steps_per_epoch) -> optax.GradientTransformation``, the
            discriminator's update rule (the schedule counts steps, ``steps_per_epoch`` per epoch).
    """

    init: Callable[..., Any]
    logit: Callable[..., jax.Array]
    loss_and_grad: Callable[..., tuple[Any, DiscriminatorStats]]
    template: Callable[..., Any]
    optimizer: Callable[..., Any]


def hmm_to_logits(params: HMMParams) -> HMMLogits:
    """Softmax logits of an :class:`~posehmm.hmm.HMMParams` (zero probabilities -> ``log(tiny)``)."""
    dtype = jnp.result_type(params.means)
    tiny = jnp.finfo(dtype).tiny
    return HMMLogits(jnp.log(jnp.maximum(jnp.asarray(params.initial_probs, dtype), tiny)),
                     jnp.log(jnp.maximum(jnp.asarray(params.transition_matrix, dtype), tiny)),
                     jnp.asarray(params.means, dtype), jnp.asarray(params.log_sigma, dtype))


def logits_to_hmm(u: HMMLogits) -> HMMParams:
    """The :class:`~posehmm.hmm.HMMParams` of softmax-logit coordinates ``u``."""
    return HMMParams(jax.nn.softmax(u.initial_logits), jax.nn.softmax(u.transition_logits, axis=-1),
                     u.means, u.log_sigma)


def _logit_grad_coords(params: HMMParams, g: HMMParams) -> HMMLogits:
    """Unconstrained partials -> softmax-logit coordinates (:func:`~posehmm.hmm.gradients.logit_grads`)."""
    return HMMLogits(*logit_grads(params, g))


def _num_frames(x, mask):
    dtype = jnp.result_type(x)
    if mask is None:
        return jnp.asarray(x.shape[0], dtype)
    return jnp.sum(jnp.asarray(mask, dtype))


def _stacked(pair: HMMPairParams) -> HMMLogits:
    """:math:`\\phi^+` and :math:`\\phi^-` stacked on a leading axis of 2 (one trace for both under vmap)."""
    return jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), pair.positive, pair.negative)


def _log_lik(u: HMMLogits, x, mask):
    return log_likelihood(logits_to_hmm(u), x, mask)


def _log_lik_and_grad(u: HMMLogits, x, mask):
    p = logits_to_hmm(u)
    return log_likelihood(p, x, mask), _logit_grad_coords(p, loglik_grad(p, x, mask, method="fisher"))


def hmm_pair_logit(pair: HMMPairParams, x, mask=None) -> jax.Array:
    """Discriminator logit :math:`(\\log P(X\\mid\\phi^+) - \\log P(X\\mid\\phi^-)) / T` of one sequence
    ``x (T, D)`` with optional right-padded ``mask (T,)``; :math:`D = \\sigma(\\text{logit})`."""
    ll = jax.vmap(_log_lik, in_axes=(0, None, None))(_stacked(pair), x, mask)
    return (ll[0] - ll[1]) / _num_frames(x, mask)


def _batch_logit_and_grad(pair: HMMPairParams, x, mask):
    """Logits ``(N,)`` and their gradients (leading axis ``N``) for a batch ``x (N, T, D)``."""
    f = jax.vmap(jax.vmap(_log_lik_and_grad, in_axes=(None, 0, 0)), in_axes=(0, None, None))
    ll, g = f(_stacked(pair), x, mask)                      # (2, N), leaves (2, N, ...)
    inv = 1.0 / jax.vmap(_num_frames)(x, mask)             # (N,)

    def scale(a, sign):
        return sign * a * inv.reshape((-1,) + (1,) * (a.ndim - 1))

    gp = jax.tree_util.tree_map(lambda a: scale(a[0], 1.0), g)
    gn = jax.tree_util.tree_map(lambda a: scale(a[1], -1.0), g)
    return (ll[0] - ll[1]) * inv, HMMPairParams(gp, gn)


def hmm_pair_logit_and_grad(pair: HMMPairParams, x, mask=None) -> tuple[jax.Array, HMMPairParams]:
    """The logit of one sequence and its gradient w.r.t. ``pair`` (engine Fisher gradients, §4.4)."""
    m = jnp.ones(x.shape[:1], bool) if mask is None else jnp.asarray(mask, bool)
    logit, g = _batch_logit_and_grad(pair, x[None], m[None])
    return logit[0], jax.tree_util.tree_map(lambda a: a[0], g)


def bce_terms(logit_real, logit_fake):
    """Per-sample BCE :math:`-\\log D` (real) and :math:`-\\log(1-D)` (generated), and their
    derivatives w.r.t. the logits: ``(loss_real, loss_fake, dloss_real, dloss_fake)``."""
    return (jax.nn.softplus(-logit_real), jax.nn.softplus(logit_fake),
            -jax.nn.sigmoid(-logit_real), jax.nn.sigmoid(logit_fake))


def average_finite(per_sample, weights=None):
    """Mean over the leading axis of a pytree, dropping samples with any non-finite entry.

    Args:
        per_sample: pytree whose leaves all have leading axis ``N``.
        weights: optional ``(N,)`` bool: samples to consider at all (default all).

    Returns:
        ``(mean_tree, valid)``: the mean over valid samples (zeros when none is valid) and the
        ``(N,)`` bool mask of samples used.
    """
    leaves = jax.tree_util.tree_leaves(per_sample)
    n = leaves[0].shape[0]
    valid = jnp.ones((n,), bool) if weights is None else jnp.asarray(weights, bool)
    for leaf in leaves:
        valid = valid & jnp.all(jnp.isfinite(leaf.reshape(n, -1)), axis=1)
    count = jnp.sum(valid)

    def mean(leaf):
        v = valid.reshape((n,) + (1,) * (leaf.ndim - 1))
        total = jnp.sum(jnp.where(v, leaf, jnp.zeros_like(leaf)), axis=0)
        return total / jnp.maximum(count, 1).astype(leaf.dtype)

    return jax.tree_util.tree_map(mean, per_sample), valid


def hmm_pair_loss(pair: HMMPairParams, x_real, mask_real, x_fake, mask_fake) -> jax.Array:
    """:math:`-V`: mean :math:`-\\log D` on the real batch plus mean :math:`-\\log(1-D)` on the generated
    batch (``(N, T, D)`` arrays, ``(N, T)`` masks). Plain ``jax.grad`` target (tests)."""
    nr = x_real.shape[0]
    x = jnp.concatenate([x_real, jnp.asarray(x_fake, x_real.dtype)], axis=0)
    m = jnp.concatenate([jnp.asarray(mask_real, bool), jnp.asarray(mask_fake, bool)], axis=0)
    logits = jax.vmap(hmm_pair_logit, in_axes=(None, 0, 0))(pair, x, m)   # one pass for both halves
    a, b, _, _ = bce_terms(logits[:nr], logits[nr:])
    return jnp.mean(a) + jnp.mean(b)


def hmm_pair_loss_and_grad(pair: HMMPairParams, x_real, mask_real, x_fake,
                           mask_fake) -> tuple[HMMPairParams, DiscriminatorStats]:
    """Gradient of :math:`-V` w.r.t. ``pair`` on one minibatch, with non-finite samples skipped.

    Per real sequence the gradient is :math:`-(1-D)\\nabla\\text{logit}`, per generated one
    :math:`D\\,\\nabla\\text{logit}` (method.md §3.2 D-gradients, sign for descent). Real and generated
    halves are averaged separately over their valid samples.

    Returns:
        ``(grads, stats)``: an :class:`HMMPairParams` of gradients and :class:`DiscriminatorStats`.
    """
    nr = x_real.shape[0]
    x = jnp.concatenate([x_real, jnp.asarray(x_fake, x_real.dtype)], axis=0)
    m = jnp.concatenate([jnp.asarray(mask_real, bool), jnp.asarray(mask_fake, bool)], axis=0)
    logits, g = _batch_logit_and_grad(pair, x, m)          # real and generated in one pass
    lr, lf = logits[:nr], logits[nr:]
    gr = jax.tree_util.tree_map(lambda a: a[:nr], g)
    gf = jax.tree_util.tree_map(lambda a: a[nr:], g)
    loss_r, loss_f, d_r, d_f = bce_terms(lr, lf)

    def scale(g, c):
        return jax.tree_util.tree_map(lambda a: a * c.reshape((-1,) + (1,) * (a.ndim - 1)), g)

    mean_r, valid_r = average_finite((scale(gr, d_r), loss_r))
    mean_f, valid_f = average_finite((scale(gf, d_f), loss_f))
    grads = jax.tree_util.tree_map(jnp.add, mean_r[0], mean_f[0])
    dtype = jnp.result_type(lr)
    acc_r = jnp.sum(jnp.where(valid_r, lr > 0, False)) / jnp.maximum(jnp.sum(valid_r), 1)
    acc_f = jnp.sum(jnp.where(valid_f, lf < 0, False)) / jnp.maximum(jnp.sum(valid_f), 1)
    skipped = jnp.sum(~valid_r) + jnp.sum(~valid_f)
    stats = DiscriminatorStats(mean_r[1] + mean_f[1], acc_r.astype(dtype), acc_f.astype(dtype),
                               skipped.astype(jnp.int32))
    return grads, stats


def _mix_uniform(params: HMMParams, weight: float) -> HMMParams:
    """:math:`\\pi` and the rows of :math:`A` mixed with the uniform distribution (weight ``weight``).

    Every state then keeps predicted probability :math:`\\ge` ``weight / Q``, so no sequence is
    impossible under the HMM (EM leaves exact zeros; with float32 emissions that underflow,
    a zero would make :math:`\\log P(X)` and the discriminator logit infinite).
    """
    q = params.initial_probs.shape[-1]
    w = jnp.asarray(weight, params.means.dtype)
    return params._replace(initial_probs=(1 - w) * params.initial_probs + w / q,
                           transition_matrix=(1 - w) * params.transition_matrix + w / q)


def init_hmm_pair(real, fake, num_states: int, *, seed: int, em_iters: int = 20,
                  negative: str = "fit", min_variance: float = 1e-3, floor: float = 1e-3) -> HMMPairParams:
    """Initial discriminator (method.md §3.2): :math:`\\phi^+` by k-means + EM on the real sequences,
    :math:`\\phi^-` by EM on generated sequences started from :math:`\\phi^+` (``negative="fit"``) or
    as a copy of :math:`\\phi^+` (``negative="copy"``).

    Args:
        real, fake: ``(x, mask)`` padded batches, ``(N, T, D)`` and ``(N, T)`` (``fake`` is not
            used, and may be None, with ``negative="copy"``).
        num_states: :math:`Q_d`.
        seed: k-means seed.
        em_iters: Baum-Welch iterations for each HMM.
        floor: weight of the uniform distribution mixed into :math:`\\pi` and :math:`A` after EM.

    Returns:
        :class:`HMMPairParams` in the dtype of ``real[0]``.
    """
    from ..errors import ConvergenceWarning, InvalidValueError
    from .em import fit_em
    from .init import kmeans_init

    if negative not in ("fit", "copy"):
        raise InvalidValueError(f"init_hmm_pair: negative must be 'fit' or 'copy', got {negative!r}")
    x_r, m_r = (np.asarray(a) for a in real)
    dtype = x_r.dtype
    seqs = [x_r[n][m_r[n].astype(bool)] for n in range(x_r.shape[0])]
    num_frames = sum(s.shape[0] for s in seqs)
    if num_states > num_frames:
        raise InvalidValueError(f"discriminator_states={num_states} exceeds the {num_frames} real frames")
    init, _ = kmeans_init(seqs, num_states, seed=seed, min_variance=min_variance)
    init = init.astype(dtype)
    with warnings.catch_warnings():  # an initialisation only: EM rounding noise is not an error here
        warnings.simplefilter("ignore", ConvergenceWarning)
        pos, _ = fit_em(init, jnp.asarray(x_r), jnp.asarray(m_r, bool), num_iters=em_iters,
                        min_variance=min_variance)
        pos = _mix_uniform(pos, floor)
        if negative == "copy":
            neg = pos
        else:
            x_f, m_f = (np.asarray(a) for a in fake)
            neg, _ = fit_em(pos, jnp.asarray(x_f, dtype), jnp.asarray(m_f, bool), num_iters=em_iters,
                            min_variance=min_variance)
            neg = _mix_uniform(neg, floor)
    for name, p in (("positive", pos), ("negative", neg)):
        if not all(np.all(np.isfinite(np.asarray(a))) for a in p):
            raise InvalidValueError(f"init_hmm_pair: the EM fit of the {name} HMM is not finite "
                                    f"(dtype {np.dtype(dtype).name}); try float64 data")
    return HMMPairParams(hmm_to_logits(pos), hmm_to_logits(neg))


# ---------------------------------------------------------------------------------------------
# The HMM pair as a Discriminator


def hmm_pair_init(key: jax.Array, real, sample_fake, cfg: AdversarialConfig, *, seed: int) -> HMMPairParams:
    """:attr:`Discriminator.init` of the pair: :func:`init_hmm_pair` with ``cfg.discriminator_states``
    states, ``cfg.em_iters`` EM iterations and ``negative=cfg.discriminator_init``; the generated
    sequences for :math:`\\phi^-` are ``sample_fake(key)`` (drawn only for ``"fit"``)."""
    fake = sample_fake(key) if cfg.discriminator_init == "fit" else None
    return init_hmm_pair(real, fake, cfg.discriminator_states, seed=seed, em_iters=cfg.em_iters,
                         negative=cfg.discriminator_init)


def hmm_pair_template(emission_dim: int, cfg: AdversarialConfig, dtype) -> HMMPairParams:
    """:attr:`Discriminator.template` of the pair: zeros of the shapes :func:`hmm_pair_init` gives."""
    qd, d = cfg.discriminator_states, emission_dim
    u = HMMLogits(jnp.zeros((qd,), dtype), jnp.zeros((qd, qd), dtype), jnp.zeros((qd, d), dtype),
                  jnp.zeros((qd, d), dtype))
    return HMMPairParams(u, u)


def hmm_pair_optimizer(cfg: AdversarialConfig, steps_per_epoch: int):
    """:attr:`Discriminator.optimizer` of the pair: the generator's rule
    (:func:`posehmm.learn.adversarial.optim.momentum_sgd` at ``cfg.learning_rate``), with
    :math:`\\kappa` (``log_sigma``) of both HMMs at ``cfg.log_scale_factor`` times the rate."""
    from .adversarial.optim import momentum_sgd      # imported on use: that package imports this module

    return momentum_sgd(cfg.learning_rate, cfg, steps_per_epoch, log_scale_fields=("log_sigma",))


HMM_PAIR = Discriminator(init=hmm_pair_init, logit=hmm_pair_logit, loss_and_grad=hmm_pair_loss_and_grad,
                         template=hmm_pair_template, optimizer=hmm_pair_optimizer)
"""The HMM pair (``discriminator="hmm"``) as a :class:`Discriminator`."""
