"""Diagonal-Gaussian emission log-likelihoods, computed as one matrix product."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from .params import HMMParams

_LOG_2PI = math.log(2.0 * math.pi)


def _centre(params: HMMParams):
    """The point data and means are centred on before squaring: the mean of the means in float32,
    ``None`` (no centring) in float64.

    Centring removes large common offsets (mm-scale mocap) before the expansion
    (x - mu)^2 = x^2 - 2 x mu + mu^2, which would cancel in float32. In float64 the expansion keeps
    ~1e-10 absolute accuracy even at offsets of 1e3, so the (T, D) centred copy, whose fresh memory
    costs as much as the matrix product, is skipped.
    """
    if jnp.finfo(jnp.result_type(params.means)).eps > 1e-10:
        return jnp.mean(params.means, axis=0)
    return None


def _features(params: HMMParams, x, observed=None):
    """``(centre, xo, xo2)``: the centred data (``(T, D)``, zeroed where unobserved) and its square.

    The E-step statistics and the Fisher gradient compute these once and pass them to the emission,
    so a program holds no second centred copy of the data (each ``(T, D)`` temporary is a fresh,
    page-faulted allocation on every call once it exceeds malloc's mmap threshold, 32 MiB).
    """
    dtype = jnp.result_type(params.means)
    x = jnp.asarray(x, dtype)
    centre = _centre(params)
    xc = x if centre is None else x - centre
    if observed is None:
        xo, xo2 = xc, xc * xc
    else:
        xo = xc * jnp.asarray(observed, dtype)
        xo2 = xo * xc
    return centre, xo, xo2


def _emission_ll(params: HMMParams, x: jax.Array, observed: jax.Array | None, features=None) -> jax.Array:
    dtype = jnp.result_type(params.means)
    centre, xo, xo2 = _features(params, x, observed) if features is None else features
    means = params.means if centre is None else params.means - centre
    log_sigma = params.log_sigma
    prec = jnp.exp(-2.0 * log_sigma)                                   # (Q, D)
    const = means * means * prec + 2.0 * log_sigma + _LOG_2PI          # (Q, D)
    if observed is None:
        return -0.5 * (xo2 @ prec.T + xo @ (-2.0 * means * prec).T + jnp.sum(const, axis=-1))
    o = jnp.asarray(observed, dtype)
    return -0.5 * (xo2 @ prec.T + xo @ (-2.0 * means * prec).T + o @ const.T)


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
