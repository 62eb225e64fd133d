"""Diagonal-Gaussian emission log-likelihoods, computed as one matrix product.

Public: the checked :func:`emission_log_likelihoods` (jitted; its checks are skipped under tracing, so
the engine's other entry points and the learners call it inside their own programs), and the
posterior-weighted moments the E-step and the Fisher gradient need: :func:`centre_point`,
:func:`sequence_moments` (one sequence, unchecked) and :func:`batch_moments` (summed over a batch).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from . import kernels
from .kernels import vmap_in_blocks, vmap_specialised
from ..params import HMMParams
from .._jit import jit

_LOG_2PI = math.log(2.0 * math.pi)


def centre_point(means):
    """The point data and means are centred on before squaring: the mean of the means in float32,
    ``None`` (no centring) in float64.

    Centring removes large common offsets (mm-scale mocap) before the expansion
    (x - mu)^2 = x^2 - 2 x mu + mu^2, which would cancel in float32. In float64 the expansion keeps
    ~1e-10 absolute accuracy even at offsets of 1e3, so the (T, D) centred copy, whose fresh memory
    costs as much as the matrix product, is skipped.
    """
    if jnp.finfo(jnp.result_type(means)).eps > 1e-10:
        return jnp.mean(means, axis=0)
    return None


def _features(means, x, observed=None):
    """``(centre, xo, xo2)``: the centre (see :func:`centre_point`), the centred data (``(T, D)``, zeroed
    where unobserved) and its square."""
    dtype = jnp.result_type(means)
    x = jnp.asarray(x, dtype)
    centre = centre_point(means)
    xc = x if centre is None else x - centre
    if observed is None:
        return centre, xc, xc * xc
    xo = xc * jnp.asarray(observed, dtype)
    return centre, xo, xo * xc


def _emission_plain(means, log_sigma, x, observed):
    """``(T, Q)`` log densities of one sequence (see :func:`emission_log_likelihoods`)."""
    dtype = jnp.result_type(means)
    centre, xo, xo2 = _features(means, x, observed)
    mc = means if centre is None else means - centre
    prec = jnp.exp(-2.0 * log_sigma)                                   # (Q, D)
    const = mc * mc * prec + 2.0 * log_sigma + _LOG_2PI               # (Q, D)
    if observed is None:
        return -0.5 * (xo2 @ prec.T + xo @ (-2.0 * mc * prec).T + jnp.sum(const, axis=-1))
    o = jnp.asarray(observed, dtype)
    return -0.5 * (xo2 @ prec.T + xo @ (-2.0 * mc * prec).T + o @ const.T)


def _moments_plain(means, x, gamma, observed):
    """Posterior-weighted moments of one sequence about ``centre_point(means)``: ``(sum_t gamma_t o_t xc_t,
    sum_t gamma_t o_t xc_t^2)``, both ``(Q, D)``, with ``gamma (T, Q)`` and ``xc = x - centre``."""
    _, xo, xo2 = _features(means, x, observed)
    return gamma.T @ xo, gamma.T @ xo2


def batch_moments(means, x, gamma):
    """``(sum gamma^T xc, sum gamma^T xc^2)``, each ``(Q, D)``, summed over a batch ``x (N, T, D)``,
    ``gamma (N, T, Q)`` (zero at padded frames), about ``centre_point(means)``.

    Uncentred (float64): two flat ``(Q, N*T) @ (N*T, D)`` products. Centred (float32): N
    per-sequence products and their sum, whose centring fuses per sequence (measured inside the
    batch gradient, calls round-robin in one process, (N, T, Q) = (64, 256, 10) and (64, 256, 40):
    float32 per-sequence 4.2 and 10.9 ms against flat 5.4 and 13.1; float64 flat 9.0 and 32.7 against
    per-sequence 10.6 and 39.2). For a large batch, flat products per block of sequences (no
    (N, T, D) temporary; the last block ends at N and gives the sequences it repeats weight 0).
    """
    n, _, d = x.shape
    q = gamma.shape[-1]

    def flat(xb, gb):
        return _moments_plain(means, xb.reshape(-1, d), gb.reshape(-1, q), None)

    if not kernels.in_blocks(x.size * x.dtype.itemsize):
        if centre_point(means) is not None:
            per_seq = jax.vmap(sequence_moments, in_axes=(None, 0, 0, None))(means, x, gamma, None)
            return tuple(jnp.sum(v, axis=0) for v in per_seq)
        return flat(x, gamma)
    bs = kernels.block_items(x.size // n * x.dtype.itemsize)

    def block(i, acc):
        start = jnp.minimum(i * bs, n - bs)
        fresh = ((start + jnp.arange(bs)) >= i * bs).astype(gamma.dtype)
        gb = jax.lax.dynamic_slice_in_dim(gamma, start, bs, 0) * fresh[:, None, None]
        sb = flat(jax.lax.dynamic_slice_in_dim(x, start, bs, 0), gb)
        return acc[0] + sb[0], acc[1] + sb[1]

    zero = jnp.zeros((q, d), jnp.result_type(means, x, gamma))
    return jax.lax.fori_loop(0, -(-n // bs), block, (zero, zero))


def _blocked(fn):
    return lambda n, in_batched, *args: vmap_in_blocks(fn, n, in_batched, *args)


# Under vmap both run a block of sequences at a time once the batch is large (no (N, T, D)
# temporary; see hmm.kernels._BLOCK_BYTES). The E-step and the Fisher gradient compute the centred
# data twice, in the emission and in the moments: cheap, elementwise, and each within its block.
_emission_vmappable = vmap_specialised(_emission_plain, _blocked(_emission_plain))
sequence_moments = vmap_specialised(_moments_plain, _blocked(_moments_plain))
"""Posterior-weighted moments of one sequence about ``centre_point(means)``, unchecked and
unjitted: ``(sum_t gamma_t o_t xc_t, sum_t gamma_t o_t xc_t^2)``, both ``(Q, D)``, from ``means (Q, D)``,
``x (T, D)``, ``gamma (T, Q)`` and ``observed (T, D)`` bool or ``None``. Under ``jax.vmap`` a large batch
is processed a block of sequences at a time (:func:`~posehmm.hmm.kernels.vmap_in_blocks`)."""


def _emission_log_likelihoods(params: HMMParams, x, observed):
    dtype = jnp.result_type(params.means)
    return _emission_vmappable(params.means, params.log_sigma, jnp.asarray(x, dtype), observed)


_emission_ll_jit = jit(_emission_log_likelihoods)


def emission_log_likelihoods(params: HMMParams, x, observed=None) -> jax.Array:
    """Per-frame, per-state log densities :math:`\\log \\mathcal N(x_t; \\mu_q, \\mathrm{diag}\\,\\sigma_q^2)`.

    Args:
        params: the HMM; only ``means`` and ``log_sigma`` are used.
        x: ``(T, D)`` observations.
        observed: optional ``(T, D)`` bool; unobserved channels are marginalised out exactly
            (dropped from the diagonal Gaussian). A frame with nothing observed gets log-likelihood 0.

    Returns:
        ``(T, Q)`` log-likelihoods in the dtype of ``params.means``.

    The checks run on concrete values only (skipped under ``jit``, ``vmap`` and ``grad``), so the
    engine's other entry points, the learners and ``jax.vmap`` over a padded batch call this directly.
    """
    from .._validate import check_observations, check_observed, is_concrete

    if is_concrete(params, x, observed):
        t, _ = check_observations("x", x, params.means.shape[-1])
        if observed is not None:
            check_observed("observed", observed, (t, params.means.shape[-1]))
    return _emission_ll_jit(params, x, observed)
