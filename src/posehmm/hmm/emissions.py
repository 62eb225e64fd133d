"""Diagonal-Gaussian emission log-likelihoods, computed as one matrix product."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from .params import HMMParams

_LOG_2PI = math.log(2.0 * math.pi)


def _emission_ll(params: HMMParams, x: jax.Array, observed: jax.Array | None) -> jax.Array:
    dtype = jnp.result_type(params.means)
    x = jnp.asarray(x, dtype)
    means = params.means
    log_sigma = params.log_sigma
    prec = jnp.exp(-2.0 * log_sigma)                                   # (Q, D)
    if jnp.finfo(dtype).eps > 1e-10:
        # Centre data and means on the mean of the means: removes large common offsets (mm-scale
        # mocap) before the expansion (x - mu)^2 = x^2 - 2 x mu + mu^2, which would cancel in float32.
        # In float64 the expansion keeps ~1e-10 absolute accuracy even at offsets of 1e3, so the
        # (T, D) centred copy, whose fresh memory costs as much as the matrix product, is skipped.
        centre = jnp.mean(means, axis=0)
        x = x - centre
        means = means - centre
    const = means * means * prec + 2.0 * log_sigma + _LOG_2PI          # (Q, D)
    if observed is None:
        return -0.5 * ((x * x) @ prec.T + x @ (-2.0 * means * prec).T + jnp.sum(const, axis=-1))
    o = jnp.asarray(observed, dtype)
    xo = x * o
    return -0.5 * ((xo * x) @ prec.T + xo @ (-2.0 * means * prec).T + o @ const.T)


_emission_ll_jit = jax.jit(_emission_ll)


def emission_log_likelihoods(params: HMMParams, x, observed=None) -> jax.Array:
    """Per-frame, per-state log densities :math:`\\log \\mathcal N(x_t; \\mu_q, \\mathrm{diag}\\,\\sigma_q^2)`.

    Args:
        params: the HMM; only ``means`` and ``log_sigma`` are used.
        x: ``(T, D)`` observations.
        observed: optional ``(T, D)`` bool; unobserved channels are marginalised out exactly
            (dropped from the diagonal Gaussian). A frame with nothing observed gets log-likelihood 0.

    Returns:
        ``(T, Q)`` log-likelihoods in the dtype of ``params.means``.
    """
    from .._validate import check_observations, check_observed, is_concrete

    if is_concrete(params, x, observed):
        t, _ = check_observations("x", x, params.means.shape[-1])
        if observed is not None:
            check_observed("observed", observed, (t, params.means.shape[-1]))
    return _emission_ll_jit(params, x, observed)
