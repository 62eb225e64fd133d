"""Expectation-maximisation for a diagonal-Gaussian HMM (Baum-Welch) on a padded batch.

``e_step`` works on one sequence and returns its expected sufficient statistics; callers
``jax.vmap`` it over a batch and sum (or, for per-sequence MAP-EM, keep the batch axis).
Statistics are accumulated about a per-dimension ``centre`` so variances computed from them
do not lose precision when the data carry a large offset.
"""

from __future__ import annotations

import time
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ConvergenceWarning
from ..hmm.emissions import batch_moments, centre_point, emission_log_likelihoods, sequence_moments
from ..hmm.kernels import as_mask, batch_smoother_summed, smoother_kernel
from ..params import HMMParams
from .._jit import jit


class SufficientStats(NamedTuple):
    """Expected sufficient statistics of one sequence (or a sum over sequences).

    Attributes:
        log_likelihood: scalar :math:`\\log P(X)`.
        initial: ``(Q,)`` :math:`\\gamma_1`.
        transitions: ``(Q, Q)`` :math:`\\sum_t \\xi_t`.
        occupancy: ``(Q, D)`` :math:`\\sum_t \\gamma_t(q)\\, o_{td}` (``o`` = observed indicator).
        sum_x: ``(Q, D)`` :math:`\\sum_t \\gamma_t(q)\\, o_{td} (x_{td} - c_d)`.
        sum_xx: ``(Q, D)`` :math:`\\sum_t \\gamma_t(q)\\, o_{td} (x_{td} - c_d)^2`.
    """

    log_likelihood: jax.Array
    initial: jax.Array
    transitions: jax.Array
    occupancy: jax.Array
    sum_x: jax.Array
    sum_xx: jax.Array


def e_step(params: HMMParams, x, mask=None, observed=None, centre=None) -> SufficientStats:
    """Expected sufficient statistics of one sequence ``x (T, D)`` under ``params``.

    A building block of jitted learners (``jax.vmap`` it over a padded batch; ``params`` and ``mask``
    are not validated, and ``x`` only when it is concrete). The emission log-likelihoods are computed once and go straight into the
    smoother (:func:`posehmm.hmm.kernels.smoother_kernel`); the moments come from ``x`` and the
    smoothed probabilities.
    """
    dtype = jnp.result_type(params.means)
    x = jnp.asarray(x, dtype)
    ll = emission_log_likelihoods(params, x, observed)
    a = jnp.asarray(params.transition_matrix, dtype)
    _, log_c, gamma, _, counts = smoother_kernel(a, jnp.asarray(params.initial_probs, dtype), ll,
                                                 as_mask(mask, ll.shape[0]))
    if observed is None:
        occ = jnp.broadcast_to(jnp.sum(gamma, axis=0)[:, None], params.means.shape)
    else:
        occ = gamma.T @ jnp.asarray(observed, dtype)
    # Moments about the emission's own centre, then shifted exactly to the requested one.
    s1, s2 = sequence_moments(params.means, x, gamma, observed)
    sx, sxx = _shift_moments(centre_point(params.means), centre, occ, s1, s2)
    return SufficientStats(jnp.sum(log_c), gamma[0], a * counts, occ, sx, sxx)


def _shift_moments(c_from, c_to, occ, s1, s2):
    """Exact change of centre: ``sum w (x - c_from)`` and ``sum w (x - c_from)^2`` (``s1``, ``s2``) to the
    same sums about ``c_to`` (``None`` means 0 for either centre)."""
    zero = jnp.zeros(s1.shape[-1], s1.dtype)
    delta = (zero if c_from is None else c_from) - (zero if c_to is None else jnp.asarray(c_to, s1.dtype))
    return s1 + occ * delta, s2 + 2.0 * delta * s1 + occ * delta * delta


def batch_e_step(params: HMMParams, x, mask, observed=None, centre=None) -> SufficientStats:
    """:func:`e_step` vmapped over a padded batch ``x (N, T, D)``, ``mask (N, T)``; per-sequence stats."""
    in_axes = (None, 0, 0, None if observed is None else 0, None)
    return jax.vmap(e_step, in_axes=in_axes)(params, x, mask, observed, centre)


def m_step(stats: SufficientStats, centre, min_variance: float = 1e-3,
           old: HMMParams | None = None) -> HMMParams:
    """Closed-form maximum-likelihood M-step from summed statistics.

    States (or dimensions) with no occupancy keep their ``old`` values. Variances are floored at
    ``min_variance``.
    """
    pi = stats.initial / jnp.sum(stats.initial)
    rows = jnp.sum(stats.transitions, axis=1, keepdims=True)
    a = stats.transitions / jnp.where(rows > 0, rows, 1.0)
    if old is not None:
        a = jnp.where(rows > 0, a, old.transition_matrix)
    n = stats.occupancy
    safe_n = jnp.where(n > 1e-10, n, 1.0)
    mean_c = stats.sum_x / safe_n
    var = jnp.maximum(stats.sum_xx / safe_n - mean_c * mean_c, 0.0) + min_variance
    means = mean_c + centre
    if old is not None:
        means = jnp.where(n > 1e-10, means, old.means)
        var = jnp.where(n > 1e-10, var, old.variances)
    return HMMParams(pi, a, means, 0.5 * jnp.log(var))


def _em_step(params: HMMParams, x, mask, centre, min_variance):
    params = params.astype(jnp.result_type(params.means))     # one dtype, that of the means
    x = jnp.asarray(x, params.means.dtype)
    ll = jax.vmap(emission_log_likelihoods, in_axes=(None, 0))(params, x)   # once; only the smoother uses it
    log_c, gamma, _, counts = batch_smoother_summed(params.transition_matrix, params.initial_probs, ll,
                                                    jnp.asarray(mask, bool))   # counts summed over the batch
    q, d = params.means.shape                                     # gamma (N, T, Q), zero at padded frames
    occ = jnp.broadcast_to(jnp.sum(gamma, axis=(0, 1))[:, None], (q, d))
    s1, s2 = batch_moments(params.means, x, gamma)
    sx, sxx = _shift_moments(centre_point(params.means), centre, occ, s1, s2)
    total = SufficientStats(jnp.sum(log_c), jnp.sum(gamma[:, 0], axis=0),
                            params.transition_matrix * counts, occ, sx, sxx)
    return m_step(total, centre, min_variance, params), total.log_likelihood


em_step = jit(_em_step)
"""One Baum-Welch iteration on a padded batch: ``(params, x, mask, centre, min_variance) ->
(new_params, log_likelihood_before_update)``. Jitted once at import: repeated fits with the same
shapes compile nothing new."""


class EMInfo(NamedTuple):
    """Diagnostics of :func:`fit_em`: the log-likelihood before every update, iterations, seconds."""

    log_likelihoods: np.ndarray
    num_iterations: int
    converged: bool
    seconds: float


def fit_em(params: HMMParams, x, mask, *, num_iters: int = 100, tol: float = 1e-4,
           min_variance: float = 1e-3, callback=None) -> tuple[HMMParams, EMInfo]:
    """Baum-Welch on a padded batch until the relative change of the log-likelihood is below ``tol``.

    Args:
        params: initial parameters.
        x: ``(N, T, D)`` padded observations; ``mask``: ``(N, T)``.
        num_iters: maximum number of iterations.
        tol: stop when ``|L_k - L_{k-1}| <= tol * |L_{k-1}|``.
        min_variance: variance floor.
        callback: optional ``callback(iteration, log_likelihood)`` (progress display).

    Returns:
        ``(params, EMInfo)``. Warns :class:`~posehmm.errors.ConvergenceWarning` if the
        log-likelihood decreases by more than ``max(tol, 1e-6)`` relative.
    """
    dtype = jnp.result_type(params.means)
    x = jnp.asarray(x, dtype)
    mask = jnp.asarray(mask, bool)
    w = mask[..., None].astype(dtype)
    centre = jnp.sum(x * w, axis=(0, 1)) / jnp.sum(w, axis=(0, 1))
    mv = jnp.asarray(min_variance, dtype)
    trace: list[float] = []
    converged = False
    start = time.perf_counter()
    for it in range(num_iters):
        new, ll = em_step(params, x, mask, centre, mv)
        ll = float(ll)
        if callback is not None:
            callback(it, ll)
        if trace:
            prev = trace[-1]
            # The additive variance floor makes Baum-Welch slightly non-monotone (measured: 2e-6
            # relative with dynamic features on CMU running); a decrease within the stopping
            # tolerance ends the fit as converged, a larger one warns.
            if ll < prev - max(tol, 1e-6) * abs(prev) - 1e-8:
                warnings.warn(f"EM log-likelihood decreased from {prev:.6g} to {ll:.6g} at iteration {it}",
                              ConvergenceWarning, stacklevel=2)
            if abs(ll - prev) <= tol * abs(prev):
                trace.append(ll)
                converged = True
                break
        trace.append(ll)
        params = new
    return params, EMInfo(np.array(trace), len(trace), converged, time.perf_counter() - start)
