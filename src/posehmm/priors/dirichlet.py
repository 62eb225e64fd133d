"""Dirichlet prior on transition rows: density, MAP/posterior-mean updates, Minka's MLE (method.md §2.3-§2.4).

The density, mode and posterior mean are JAX functions (usable inside ``jit``/``vmap``); the
maximum-likelihood fit of the concentrations (:func:`fit_dirichlet`) is a small NumPy/SciPy
loop run on the host once per outer iteration of the empirical-Bayes learner.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import digamma, gammaln
from scipy import special

from ..errors import InvalidValueError, ShapeError

__all__ = [
    "log_density",
    "log_density_of_logs",
    "log_probs",
    "log_concentration_score",
    "posterior_mean",
    "posterior_mode",
    "inverse_digamma",
    "moment_match",
    "fit_dirichlet",
    "DirichletFit",
]


def log_density(probs, concentration) -> jax.Array:
    """:math:`\\log \\mathrm{Dir}(p; \\eta)` over the last axis (broadcasting over leading axes).

    Args:
        probs: ``(..., K)`` points on the simplex (strictly positive where ``concentration < 1``).
        concentration: ``(..., K)`` :math:`\\eta > 0`.

    Returns:
        ``(...)`` log-densities.
    """
    eta = jnp.asarray(concentration)
    return log_density_of_logs(log_probs(jnp.asarray(probs, eta.dtype)), eta)


def log_probs(probs) -> jax.Array:
    """``log(probs)``, ``-inf`` where a probability is 0, with a finite gradient everywhere."""
    p = jnp.asarray(probs)
    return jnp.where(p > 0, jnp.log(jnp.where(p > 0, p, 1.0)), -jnp.inf)


def log_density_of_logs(log_probs, concentration) -> jax.Array:
    """:func:`log_density` of ``p = exp(log_probs)``, from the logs (finite even where ``p`` underflows,
    as in the generator's log-space Dirichlet draws)."""
    eta = jnp.asarray(concentration)
    # xlogy-style guard: (eta - 1) * log p is 0 where eta == 1 and p == 0 (a uniform factor).
    term = jnp.where(eta == 1.0, 0.0, (eta - 1.0) * log_probs)
    return gammaln(jnp.sum(eta, axis=-1)) - jnp.sum(gammaln(eta), axis=-1) + jnp.sum(term, axis=-1)


def log_concentration_score(log_concentration, log_probs) -> jax.Array:
    """:math:`\\partial \\log \\mathrm{Dir}(p \\mid \\eta) / \\partial \\rho` with :math:`\\eta = e^\\rho`,
    per row: :math:`\\eta_{qj}[\\psi(\\sum_k \\eta_{qk}) - \\psi(\\eta_{qj}) + \\log p_{qj}]` (method.md §3.2)."""
    eta = jnp.exp(log_concentration)
    return eta * (digamma(jnp.sum(eta, axis=-1, keepdims=True)) - digamma(eta) + log_probs)


def posterior_mean(counts, concentration) -> jax.Array:
    """Posterior mean :math:`(n_j + \\eta_j) / \\sum_k (n_k + \\eta_k)` of a Dirichlet-multinomial row.

    The default transition update of MAP-EM (method.md §2.3, as in the authors' code): robust for
    :math:`\\eta < 1`. It is the exact maximiser of :math:`\\sum_j n_j \\log p_j + \\log\\mathrm{Dir}(p; \\eta + 1)`.
    """
    post = jnp.asarray(counts) + concentration
    return post / jnp.sum(post, axis=-1, keepdims=True)


def posterior_mode(counts, concentration) -> jax.Array:
    """MAP mode :math:`(n_j + \\eta_j - 1) / (\\sum_k n_k + \\sum_k \\eta_k - K)` (method.md §2.3).

    Entries with :math:`n_j + \\eta_j < 1` are clipped at 0 and the row renormalised (the mode is
    then on the boundary). A row whose clipped values are all 0 falls back to the posterior mean.
    """
    post = jnp.asarray(counts) + concentration
    num = jnp.maximum(post - 1.0, 0.0)
    tot = jnp.sum(num, axis=-1, keepdims=True)
    mean = post / jnp.sum(post, axis=-1, keepdims=True)
    return jnp.where(tot > 0, num / jnp.where(tot > 0, tot, 1.0), mean)


# ---------------------------------------------------------------------------------------------
# Maximum-likelihood estimation of the concentrations (host side, NumPy/SciPy)
# ---------------------------------------------------------------------------------------------

_EULER_GAMMA = 0.5772156649015329


def inverse_digamma(y, num_iters: int = 5) -> np.ndarray:
    """:math:`\\psi^{-1}(y)` by Newton's method with Minka's initialisation (Minka 2000, App. C).

    Five Newton steps give full double precision for every finite ``y``.
    """
    y = np.asarray(y, dtype=np.float64)
    big = y >= -2.22
    x = np.where(big, np.exp(np.where(big, y, 0.0)) + 0.5, -1.0 / (np.where(big, -1.0, y) + _EULER_GAMMA))
    for _ in range(num_iters):
        x = x - (special.digamma(x) - y) / special.polygamma(1, x)
    return x


def _clean_probs(probs: np.ndarray) -> np.ndarray:
    """Replace zeros by machine epsilon, taking the mass from each row's largest entry (§2.4)."""
    p = np.array(probs, dtype=np.float64)
    eps = np.finfo(np.float64).eps
    small = p < eps
    if small.any():
        add = np.where(small, eps - p, 0.0)
        p = np.where(small, eps, p)
        top = np.argmax(p, axis=-1)
        rows = np.arange(p.shape[0])
        p[rows, top] -= add.sum(axis=-1)
    return p / p.sum(axis=-1, keepdims=True)


def moment_match(probs: np.ndarray) -> np.ndarray | None:
    """Moment-matching concentrations :math:`\\eta = s E` with :math:`s = \\exp \\mathrm{mean}_j \\log(E_j(1-E_j)/V_j - 1)`.

    Args:
        probs: ``(N, K)`` probability vectors.

    Returns:
        ``(K,)`` concentrations, or None when the moments do not define one (no spread, or a
        spread larger than any Dirichlet allows).
    """
    p = np.asarray(probs, dtype=np.float64)
    e = p.mean(axis=0)
    v = p.var(axis=0)
    ok = (v > 0) & (e > 0) & (e < 1)
    if not ok.any():
        return None
    ratio = e[ok] * (1.0 - e[ok]) / v[ok] - 1.0
    ratio = ratio[ratio > 0]
    if ratio.size == 0:
        return None
    s = float(np.exp(np.mean(np.log(ratio))))
    return s * e


class DirichletFit(NamedTuple):
    """Result of :func:`fit_dirichlet`.

    Attributes:
        concentration: ``(K,)`` fitted (or kept) :math:`\\eta`.
        num_iterations: fixed-point iterations done (0 when skipped).
        converged: the relative change fell below ``tol``.
        skipped: the update was skipped because the rows barely vary; ``concentration`` then
            keeps the previous precision with the mean set to the average row.
    """

    concentration: np.ndarray
    num_iterations: int
    converged: bool
    skipped: bool


def fit_dirichlet(probs, *, previous=None, max_iter: int = 30, tol: float = 1e-3,
                  min_std: float = 1e-3, max_precision: float = 1e6, mean_log=None) -> DirichletFit:
    """Maximum-likelihood Dirichlet concentrations from ``N`` probability vectors (Minka's fixed point).

    Iterates :math:`\\eta_j \\leftarrow \\psi^{-1}(\\psi(\\sum_k \\eta_k) + \\overline{\\log p_j})`
    (Minka 2000, eq. 9) from the moment-matching estimate, with the safeguards of method.md §2.4:
    zeros are replaced by machine epsilon (mass taken from the largest entry); at most ``max_iter``
    iterations, stopping at a relative change ``< tol``; the update is skipped when the largest
    per-entry standard deviation across vectors is below ``min_std`` (then the MLE is near infinite
    precision: the previous precision is kept and only the mean moves to the average vector).
    The precision :math:`\\sum_j \\eta_j` is capped at ``max_precision``.

    Args:
        probs: ``(N, K)`` probability vectors (rows sum to 1).
        previous: ``(K,)`` current concentrations (used when skipping, and as the fallback start).
        mean_log: ``(K,)`` the sufficient statistic :math:`\\overline{\\log p_j}` to fit instead of the mean
            log of ``probs`` (e.g. expected log probabilities under each vector's posterior Dirichlet,
            as variational Bayes fits LDA's :math:`\\alpha`); ``probs`` then only give the start and the skip test.

    Returns:
        :class:`DirichletFit`.

    Raises:
        ShapeError, InvalidValueError: on malformed input.
    """
    p = np.asarray(probs, dtype=np.float64)
    if p.ndim != 2 or p.shape[0] < 1 or p.shape[1] < 2:
        raise ShapeError(f"probs must have shape (N, K) with N >= 1, K >= 2, got {p.shape}")
    if not np.all(np.isfinite(p)) or np.any(p < 0):
        raise InvalidValueError("probs must be finite and non-negative")
    sums = p.sum(axis=1)
    if np.any(np.abs(sums - 1.0) > 1e-6):
        raise InvalidValueError(f"probs rows must sum to 1; row sums range {sums.min():.6g}..{sums.max():.6g}")
    k = p.shape[1]
    prev = None if previous is None else np.asarray(previous, dtype=np.float64)
    if prev is not None and (prev.shape != (k,) or np.any(~np.isfinite(prev)) or np.any(prev <= 0)):
        raise InvalidValueError(f"previous must be ({k},) positive finite concentrations, got {prev}")
    p = _clean_probs(p)
    mean = p.mean(axis=0)

    def fallback_start():
        prec = float(prev.sum()) if prev is not None else float(k)
        return prec * mean

    if p.shape[0] < 2 or float(p.std(axis=0).max()) < min_std:
        eta = fallback_start()
        return DirichletFit(_cap(eta, max_precision), 0, False, True)

    log_p_bar = np.log(p).mean(axis=0) if mean_log is None else np.asarray(mean_log, np.float64)
    if log_p_bar.shape != (k,) or not np.all(np.isfinite(log_p_bar)):
        raise InvalidValueError(f"mean_log must be ({k},) finite, got {log_p_bar}")
    eta = moment_match(p)
    if eta is None or not np.all(np.isfinite(eta)) or np.any(eta <= 0):
        eta = fallback_start()
    eta = _cap(eta, max_precision)
    converged = False
    it = 0
    for it in range(1, max_iter + 1):
        new = inverse_digamma(special.digamma(eta.sum()) + log_p_bar)
        new = _cap(new, max_precision)
        change = np.max(np.abs(new - eta) / eta)
        eta = new
        if change < tol:
            converged = True
            break
    return DirichletFit(eta, it, converged, False)


def _cap(eta: np.ndarray, max_precision: float) -> np.ndarray:
    s = float(eta.sum())
    return eta * (max_precision / s) if s > max_precision else eta


def log_likelihood_np(probs, concentration) -> float:
    """Total :math:`\\sum_n \\log\\mathrm{Dir}(p_n; \\eta)` in NumPy float64 (for tests and diagnostics)."""
    p = np.asarray(probs, dtype=np.float64)
    eta = np.asarray(concentration, dtype=np.float64)
    n = p.shape[0]
    return float(n * (special.gammaln(eta.sum()) - special.gammaln(eta).sum()) + ((eta - 1.0) * np.log(p)).sum())
