"""Step 3 of Algorithm 1: MAP-EM of the per-sequence parameters :math:`\\theta_n = \\{A_n, \\mu_n\\}`.

With the hyperparameters :math:`\\alpha = \\{\\eta, \\mu_0, s_0^2, \\pi, \\sigma^2\\}` fixed, every
sequence's :math:`\\theta_n` is moved uphill on

.. math:: J_n(\\theta_n) = \\log P(X_n \\mid \\theta_n, \\hat\\theta) + \\log P(\\theta_n \\mid \\hat\\alpha)

by EM (Gauvain & Lee 1994): a scaled forward-backward E-step (vmapped over the padded batch) and
a closed-form M-step (method.md §2.3). The whole loop, up to ``num_iters`` iterations or a
relative change of the batch objective below ``tol``, is one jitted call.

Transition update. ``"mode"`` is the exact MAP M-step for :math:`\\mathrm{Dir}(\\eta)` rows;
``"mean"`` (default, as in the authors' code) uses the posterior mean, which is the exact MAP
M-step for :math:`\\mathrm{Dir}(\\eta + 1)`. The objective traced inside MAP-EM (and checked for
monotonicity) is the one the M-step ascends, i.e. it uses :math:`\\eta + 1` for ``"mean"``; the
objective reported for Algorithm 1 is always eq. (18) with :math:`\\mathrm{Dir}(\\eta)`.

``tie_means``: one :math:`\\mu` shared by all sequences (method.md §1.3); its M-step pools the
statistics of the batch and its prior term is counted once.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from ..configs.hmm import TRANSITION_UPDATES
from ..params import HHMMHyper, HMMParams, SequenceParams, hmm_params
from ..priors import dirichlet, gaussian, log_prior_terms
from .em import SufficientStats, e_step
from .._jit import jit

__all__ = ["MapEMResult", "map_em", "batch_stats", "log_prior", "TRANSITION_UPDATES"]


class MapEMResult(NamedTuple):
    """Output of :func:`map_em` for a batch of ``N`` sequences.

    Attributes:
        theta: :class:`SequenceParams` with ``(N, Q, Q)`` transitions and ``(N, Q, D)`` means.
        stats: per-sequence :class:`~posehmm.learn.em.SufficientStats` at ``theta``.
        log_likelihood: ``(N,)`` :math:`\\log P(X_n \\mid \\theta_n, \\hat\\theta)` at ``theta``.
        objective: scalar eq. (18) at ``theta``: total log-likelihood plus
            :math:`\\log P(\\theta \\mid \\hat\\alpha)` (Dirichlet with :math:`\\eta`).
        trace: ``(num_iters + 1,)`` the MAP-EM objective before the first and after every
            M-step; entries past ``num_iterations`` repeat the last value.
        num_iterations: number of M-steps done.
        offset: ``(N, S)`` each sequence's subject offset :math:`b_{g(n)}` (its group's; ``S = 0``
            columns without the subject level), the static channels' shift shared by all states.
    """

    theta: SequenceParams
    stats: SufficientStats
    log_likelihood: jax.Array
    objective: jax.Array
    trace: jax.Array
    num_iterations: jax.Array
    offset: jax.Array | None = None


batch_stats = jax.vmap(e_step, in_axes=(HMMParams(None, 0, 0, None), 0, 0, 0, None))
"""``batch_stats(params, x, mask, observed, centre) -> SufficientStats``: the E-step statistics of
every sequence of a padded batch, each under its own :math:`\\theta_n`: :func:`~posehmm.learn.em.e_step`
vmapped over the sequences and the per-sequence leaves of ``params`` (``hmm_params(hyper, theta)``:
``pi`` and ``log_sigma`` shared, ``A (N, Q, Q)`` and ``means (N, Q, D)``); ``observed`` may be None."""


def log_prior(hyper: HHMMHyper, theta: SequenceParams, *, tie_means, eta_shift=0.0) -> jax.Array:
    """:math:`\\log P(\\theta \\mid \\hat\\alpha)` (:func:`posehmm.priors.log_prior`) summed over the batch (scalar).

    ``eta_shift`` adds a constant to :math:`\\eta` (1 gives the objective of the posterior-mean
    M-step). With ``tie_means`` (a bool, traced or not) the mean prior is counted once, on
    ``theta.means[0]``.
    """
    eta = hyper.concentration + eta_shift
    log_a = dirichlet.log_probs(jnp.asarray(theta.transition_matrix, jnp.result_type(eta)))
    rows, lp_each = log_prior_terms(eta, hyper.prior_means, hyper.prior_log_scale, log_a, theta.means)  # (N, Q), (N,)
    return jnp.sum(rows) + jnp.where(tie_means, lp_each[0], jnp.sum(lp_each))


def _m_step(hyper: HHMMHyper, theta: SequenceParams, stats: SufficientStats, centre, use_mode, tie_means,
            fixed_means) -> SequenceParams:
    """Closed-form M-step (method.md §2.3); the flags are traced booleans (one compiled program for all)."""
    eta = hyper.concentration
    a = jnp.where(use_mode, dirichlet.posterior_mode(stats.transitions, eta),
                  dirichlet.posterior_mean(stats.transitions, eta))
    args = (hyper.prior_means, hyper.prior_log_scale, hyper.log_sigma, centre)
    mu_each = gaussian.conjugate_update(stats.occupancy, stats.sum_x, *args)
    mu_tied = gaussian.conjugate_update(jnp.sum(stats.occupancy, axis=0), jnp.sum(stats.sum_x, axis=0), *args)
    mu = jnp.where(tie_means, jnp.broadcast_to(mu_tied, mu_each.shape), mu_each)
    return SequenceParams(a, jnp.where(fixed_means, theta.means, mu))


def shifted(x, offset):
    """``x (N, T, F)`` with each sequence's offset ``(N, S)`` subtracted from its first ``S`` channels."""
    s = offset.shape[-1]
    if s == 0:
        return x
    return jnp.concatenate([x[..., :s] - offset[:, None, :], x[..., s:]], axis=-1)


def offset_log_prior(offset, offset_prec, used) -> jax.Array:
    """:math:`\\sum_g \\log\\mathcal N(b_g; 0, P^{-1})` over the group slots in use (``used (G,)`` bool),
    ``offset (G, S)``, prior precision ``offset_prec (S, S)`` (scalar 0 when ``S = 0``)."""
    s = offset.shape[-1]
    if s == 0:
        return jnp.zeros((), offset.dtype)
    _, logdet = jnp.linalg.slogdet(offset_prec)
    quad = jnp.einsum("gi,ij,gj->g", offset, offset_prec, offset)
    each = -0.5 * quad + 0.5 * logdet - 0.5 * s * jnp.log(2.0 * jnp.pi)
    return jnp.sum(jnp.where(used, each, 0.0))


def offset_information(hyper: HHMMHyper, means, stats: SufficientStats, offset, centre, s: int):
    """``(h, p)``, each ``(N, S)``: per sequence, :math:`\\sum_q o\\,\\gamma (x - \\mu_q)/\\sigma_q^2` of the
    unshifted data and :math:`\\sum_q o\\,\\gamma/\\sigma_q^2`, on the first ``S`` channels, from the
    statistics of the data shifted by ``offset (N, S)`` (sums about ``centre``) and the means ``(N, Q, F)``."""
    inv_var = jnp.exp(-2.0 * hyper.log_sigma[:, :s])                       # (Q, S)
    occ, sx = stats.occupancy[..., :s], stats.sum_x[..., :s]              # (N, Q, S)
    resid = sx + occ * (offset[:, None, :] + centre[:s] - means[..., :s])
    return jnp.sum(resid * inv_var, axis=1), jnp.sum(occ * inv_var, axis=1)


def _offset_update(hyper, means, stats, offset, centre, offset_prec, group):
    """The closed-form MAP subject offset of every group given the E-step statistics and the new means:
    :math:`b_g = (P + \\mathrm{diag}\\sum_{n\\in g} p_n)^{-1} \\sum_{n\\in g} h_n`; ``(N, S)`` per sequence."""
    s = offset.shape[-1]
    n = offset.shape[0]
    h, p = offset_information(hyper, means, stats, offset, centre, s)
    hg, pg = jax.ops.segment_sum(h, group, n), jax.ops.segment_sum(p, group, n)        # (G = N slots, S)
    prec = offset_prec[None] + jax.vmap(jnp.diag)(pg)
    bg = jax.vmap(lambda a, b: jax.scipy.linalg.solve(a, b, assume_a="pos"))(prec, hg)
    return bg[group]


def _map_em(hyper, theta0, x, mask, observed, centre, tol, num_iters, use_mode, tie_means, fixed_means,
            offset0, offset_prec, group, adapt_theta, *, trace_len: int) -> MapEMResult:
    dtype = jnp.result_type(x)
    shift = jnp.where(use_mode, 0.0, 1.0).astype(dtype)
    n = x.shape[0]
    used = jax.ops.segment_sum(jnp.ones(n, jnp.int32), group, n) > 0

    def objective(stats, theta, offset):
        slots = jnp.zeros((n, offset.shape[-1]), dtype).at[group].set(offset)
        return (jnp.sum(stats.log_likelihood) + log_prior(hyper, theta, tie_means=tie_means, eta_shift=shift)
                + offset_log_prior(slots, offset_prec, used))

    # One E-step per loop turn (so the compiled program holds a single forward-backward):
    # evaluate J at theta, stop on the iteration budget or the relative change, else M-step.
    stats_shape = jax.eval_shape(batch_stats, hmm_params(hyper, theta0), x, mask, observed, centre)
    stats0 = jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), stats_shape)
    steps = jnp.arange(trace_len, dtype=jnp.int32)

    def cond(carry):
        return jnp.logical_not(carry[-1])

    def body(carry):
        theta, offset, _, j_prev, it, trace, _ = carry
        stats = batch_stats(hmm_params(hyper, theta), shifted(x, offset), mask, observed, centre)
        j = objective(stats, theta, offset)
        trace = jnp.where(steps >= it, j, trace)
        small = jnp.abs(j - j_prev) <= tol * jnp.abs(j_prev)
        done = jnp.logical_or(it >= num_iters, jnp.logical_and(it > 0, small))
        theta_new = _m_step(hyper, theta, stats, centre, use_mode, tie_means, fixed_means)
        theta_new = jax.tree_util.tree_map(lambda old, new: jnp.where(adapt_theta, new, old), theta, theta_new)
        if offset.shape[-1]:       # then the subject offset given the new means (a generalised EM step)
            offset_new = _offset_update(hyper, theta_new.means, stats, offset, centre, offset_prec, group)
            offset = jnp.where(done, offset, offset_new)
        theta = jax.tree_util.tree_map(lambda old, new: jnp.where(done, old, new), theta, theta_new)
        return theta, offset, stats, j, jnp.where(done, it, it + 1), trace, done

    init = (theta0, offset0, stats0, jnp.zeros((), dtype), jnp.zeros((), jnp.int32), jnp.zeros((trace_len,), dtype),
            jnp.asarray(False))
    theta, offset, stats, _, it, trace, _ = lax.while_loop(cond, body, init)
    eq18 = jnp.sum(stats.log_likelihood) + log_prior(hyper, theta, tie_means=tie_means)
    return MapEMResult(theta, stats, stats.log_likelihood, eq18, trace, it, offset)


_map_em_jit = jit(_map_em, static_argnames=("trace_len",))


def _trace_len(num_iters: int) -> int:
    n = 16
    while n < num_iters + 1:
        n *= 2
    return n


def map_em(hyper: HHMMHyper, theta0: SequenceParams, x, mask, observed, centre, tol, *, num_iters: int,
           transition_update: str = "mean", tie_means: bool = False, fixed_means: bool = False,
           offset_prec=None, group=None, offset0=None, adapt_theta: bool = True) -> MapEMResult:
    """MAP-EM on a padded batch (one jitted program, compiled once per data shape).

    The settings are passed to the compiled program as traced values, so fitting, adapting
    (``num_iters=0`` evaluates the prior mean), tied and untied models all share one
    compilation for a given ``(N, T, D, Q)``.

    Args:
        hyper: :class:`~posehmm.params.HHMMHyper` (fixed).
        theta0: starting :class:`SequenceParams` ``(N, Q, Q)``, ``(N, Q, D)`` (usually the prior mean).
        x: ``(N, T, D)`` padded observations; mask: ``(N, T)`` bool; observed: ``(N, T, D)`` bool or None.
        centre: ``(D,)`` offset the statistics are accumulated about (e.g. the data mean).
        tol: stop when the batch objective changes by ``<= tol`` relative.
        num_iters: maximum number of M-steps (``>= 0``).
        transition_update: ``"mean"`` or ``"mode"``.
        tie_means: share :math:`\\mu` across the batch.
        fixed_means: keep ``theta0.means`` (adapt only the transitions, e.g. a tied model on a new sequence).
        offset_prec: ``(S, S)`` precision of the subject level's prior :math:`b_g \\sim \\mathcal N(0, P^{-1})`
            on the first ``S`` channels (None: no subject level). Each M-step then also sets every
            group's offset to its closed-form MAP value given the new means (``eq18`` excludes its prior;
            ``trace`` includes it).
        group: ``(N,)`` int, the group (take) of each sequence in ``[0, N)``; sequences of a group share
            one offset (default: each its own).
        offset0: ``(N, S)`` starting offsets per sequence (default 0).
        adapt_theta: update :math:`\\theta_n` (False: only the offsets move).

    Returns:
        :class:`MapEMResult` (``trace`` has length ``>= num_iters + 1``; entries past
        ``num_iterations`` repeat the last value).
    """
    if transition_update not in TRANSITION_UPDATES:
        raise ValueError(f"transition_update must be one of {TRANSITION_UPDATES}, got {transition_update!r}")
    num_iters = int(num_iters)
    if num_iters < 0:
        raise ValueError(f"num_iters must be >= 0, got {num_iters}")
    dtype = jnp.result_type(x)
    n = x.shape[0]
    prec = jnp.zeros((0, 0), dtype) if offset_prec is None else jnp.asarray(offset_prec, dtype)
    s = prec.shape[0]
    group = jnp.arange(n, dtype=jnp.int32) if group is None else jnp.asarray(group, jnp.int32)
    offset0 = jnp.zeros((n, s), dtype) if offset0 is None else jnp.asarray(offset0, dtype)
    return _map_em_jit(hyper, theta0, x, mask, observed, centre, jnp.asarray(tol, dtype),
                       jnp.asarray(num_iters, jnp.int32), jnp.asarray(transition_update == "mode"),
                       jnp.asarray(bool(tie_means)), jnp.asarray(bool(fixed_means)), offset0, prec, group,
                       jnp.asarray(bool(adapt_theta)), trace_len=_trace_len(num_iters))


@jit
def eq18_objective(hyper: HHMMHyper, theta: SequenceParams, x, mask, centre, tie_means) -> jax.Array:
    """Eq. (18) at ``(theta, hyper)``: :math:`\\sum_n \\log P(X_n\\mid\\theta_n,\\hat\\theta) + \\log P(\\theta\\mid\\hat\\alpha)`."""
    stats = batch_stats(hmm_params(hyper, theta), x, mask, None, centre)
    return jnp.sum(stats.log_likelihood) + log_prior(hyper, theta, tie_means=tie_means)
