"""Diagonal Gaussian prior on the state means (method.md §1.2, §2.3, §2.4).

:math:`\\mu_{n,q} \\sim \\mathcal N(\\mu_{0,q}, \\mathrm{diag}\\, s_{0,q}^2)` with the emission noise
:math:`\\sigma_q^2` known given the states, so the prior is conjugate.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import InvalidValueError, ShapeError

__all__ = ["log_density", "score", "conjugate_update", "moment_match", "moment_match_tied"]

_LOG_2PI = math.log(2.0 * math.pi)


def log_density(means, prior_means, prior_log_scale) -> jax.Array:
    """:math:`\\sum_{q,d} \\log\\mathcal N(\\mu_{qd}; \\mu_{0,qd}, s_{0,qd}^2)` over the last two axes.

    Args:
        means: ``(..., Q, D)`` state means.
        prior_means: ``(Q, D)`` :math:`\\mu_0`. prior_log_scale: ``(Q, D)`` :math:`\\log s_0`.

    Returns:
        ``(...)`` log-densities.
    """
    z = (means - prior_means) * jnp.exp(-prior_log_scale)
    return jnp.sum(-0.5 * z * z - prior_log_scale - 0.5 * _LOG_2PI, axis=(-2, -1))


def score(prior_means, prior_log_scale, means) -> tuple[jax.Array, jax.Array]:
    """:math:`\\partial \\log \\mathcal N(\\mu; \\mu_0, s_0^2)` w.r.t. :math:`\\mu_0` and :math:`\\tau = \\log s_0`:
    ``((mu - mu0) / s0^2, (mu - mu0)^2 / s0^2 - 1)``, both ``(Q, D)``."""
    inv_var = jnp.exp(-2.0 * prior_log_scale)
    diff = means - prior_means
    return diff * inv_var, diff * diff * inv_var - 1.0


def conjugate_update(occupancy, sum_x, prior_means, prior_log_scale, log_sigma, centre=None) -> jax.Array:
    """MAP (= posterior mean) of the state means given E-step statistics (method.md §2.3).

    :math:`\\mu_{qd} = (\\mu_{0,qd}/s^2_{0,qd} + m_{qd}/\\sigma^2_{qd}) / (1/s^2_{0,qd} + g_{qd}/\\sigma^2_{qd})`,
    computed relative to ``centre`` for precision.

    Args:
        occupancy: ``(..., Q, D)`` :math:`g_{qd} = \\sum_t \\gamma_t(q) o_{td}`.
        sum_x: ``(..., Q, D)`` :math:`\\sum_t \\gamma_t(q) o_{td} (x_{td} - c_d)`.
        prior_means, prior_log_scale, log_sigma: ``(Q, D)``.
        centre: ``(D,)`` the :math:`c` the statistics were accumulated about (default 0).

    Returns:
        ``(..., Q, D)`` means.
    """
    c = 0.0 if centre is None else centre
    prior_prec = jnp.exp(-2.0 * prior_log_scale)
    noise_prec = jnp.exp(-2.0 * log_sigma)
    num = (prior_means - c) * prior_prec + sum_x * noise_prec
    return num / (prior_prec + occupancy * noise_prec) + c


def _check_means(means: np.ndarray) -> np.ndarray:
    m = np.asarray(means, dtype=np.float64)
    if m.ndim != 3 or m.shape[0] < 1:
        raise ShapeError(f"means must have shape (N, Q, D) with N >= 1, got {m.shape}")
    if not np.all(np.isfinite(m)):
        raise InvalidValueError("means must be finite")
    return m


def moment_match(means, min_variance: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form MLE of :math:`(\\mu_0, s_0^2)` from per-sequence means ``(N, Q, D)`` (method.md §2.4).

    :math:`\\mu_0 = \\frac1N\\sum_n\\mu_n`, :math:`s_0^2 = \\frac1N\\sum_n(\\mu_n-\\mu_0)^2 + \\epsilon`
    with :math:`\\epsilon` = ``min_variance``. Returns ``(prior_means (Q, D), prior_variance (Q, D))``.
    """
    m = _check_means(means)
    mu0 = m.mean(axis=0)
    return mu0, ((m - mu0) ** 2).mean(axis=0) + min_variance


def moment_match_tied(means, min_variance: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """One Gaussian fitted over the ``Q`` state means ``(Q, D)`` (the ``tie_means`` rule, method.md §1.3).

    Returns ``(prior_means, prior_variance)``, each ``(Q, D)`` with identical rows.
    """
    m = np.asarray(means, dtype=np.float64)
    if m.ndim != 2:
        raise ShapeError(f"tied means must have shape (Q, D), got {m.shape}")
    mu0, var = moment_match(m[:, None, :], min_variance)  # treat the Q states as the samples
    return np.broadcast_to(mu0, m.shape).copy(), np.broadcast_to(var, m.shape).copy()
