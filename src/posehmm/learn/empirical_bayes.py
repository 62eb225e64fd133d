"""Algorithm 1 (HHMM-M): per-sequence MAP-EM alternating with empirical-Bayes hyperparameter updates.

Outer iteration (method.md §2.1, §2.4):

* Step 3: :math:`\\theta^*_n = \\arg\\max_{\\theta_n}` of eq. (18) with :math:`\\alpha` fixed, by
  MAP-EM (:func:`posehmm.learn.map_em.map_em`, all sequences at once);
* Step 4: with :math:`\\theta^*` fixed, :math:`\\eta` by Minka's fixed point per row of
  :math:`A`, :math:`(\\mu_0, s_0^2)` by moment matching (plus a floor), and :math:`(\\pi, \\sigma^2)`
  by one generalised-EM M-step from the statistics of the last E-step (plus a variance floor).

It stops when the relative change of eq. (18) is below ``tol`` or after ``max_iter`` updates.
Initialisation (method.md §2.5): k-means on all frames gives :math:`\\pi`, :math:`A_{init}`,
cluster means and variances; :math:`\\eta = c A_{init} + \\epsilon_\\eta`, :math:`\\mu_0` = cluster
means, :math:`s_0^2` = cluster variances; :math:`\\theta_n` starts at the prior mean.
"""

from __future__ import annotations

import time
from functools import partial
import warnings
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..configs.hmm import EBConfig
from ..errors import ConvergenceWarning, InvalidValueError, ShapeError
from ..hmm.batch import check_sequences, default_dtype, prepare_batch
from ..params import HHMMHyper, SequenceParams, prior_mean
from ..priors import dirichlet, gaussian
from .init import kmeans_params
from .map_em import MapEMResult, map_em
from .subject import initial_offsets as _initial_offsets, offset_prior_update, shrink_covariance

__all__ = ["EBConfig", "EBInfo", "fit_empirical_bayes", "initial_hyper", "hyper_update"]

ETA_EPS = 1e-2
"""The :math:`\\epsilon_\\eta` added to the initial concentrations :math:`c A_{init}`."""


class EBInfo(NamedTuple):
    """Diagnostics of :func:`fit_empirical_bayes`.

    Attributes:
        objective: eq. (18) after every Step 3 (length ``num_iterations + 1``).
        log_likelihood: :math:`\\sum_n \\log P(X_n \\mid \\theta^*_n, \\hat\\theta)` at the same points.
        num_iterations: Step-4 updates done.
        converged: stopped on ``tol`` (not on ``max_iter``).
        seconds: wall time of the fit (including compilation).
        map_em_iterations: MAP-EM iterations of every Step 3.
        map_em_traces: the MAP-EM objective trace of every Step 3.
        dirichlet_skipped: per outer update, the number of rows of :math:`\\eta` whose precision update was skipped.
    """

    objective: np.ndarray
    log_likelihood: np.ndarray
    num_iterations: int
    converged: bool
    seconds: float
    map_em_iterations: list
    map_em_traces: list
    dirichlet_skipped: list
    offset_cov: np.ndarray | None = None
    offsets: np.ndarray | None = None


# ---------------------------------------------------------------------------------------------
# Initialisation and Step 4
# ---------------------------------------------------------------------------------------------

def initial_hyper(seqs: Sequence[np.ndarray], config: EBConfig, dtype) -> tuple[HHMMHyper, jax.Array]:
    """Initial :math:`\\alpha` per method.md §2.5; returns ``(hyper, cluster_means (Q, D))``."""
    q = config.num_states
    pi0, a0, means, var = kmeans_params(seqs, q, seed=config.seed, n_init=config.n_init,
                                        min_variance=config.min_variance)
    c = float(q if config.concentration is None else config.concentration)
    eta = c * a0 + ETA_EPS
    if config.transition_update == "mode":
        eta = np.maximum(eta, 1.0)     # the MAP mode exists only for eta >= 1 (method.md §2.3)
    if config.tie_means:
        mu0, s0 = gaussian.moment_match_tied(means, config.min_prior_variance)
    else:
        mu0, s0 = means, var
    hyper = HHMMHyper(jnp.asarray(pi0, dtype), jnp.asarray(0.5 * np.log(var), dtype),
                      jnp.asarray(eta, dtype), jnp.asarray(mu0, dtype), jnp.asarray(0.5 * np.log(s0), dtype))
    return hyper, jnp.asarray(means, dtype)


def hyper_update(hyper: HHMMHyper, result: MapEMResult, centre, config: EBConfig) -> tuple[HHMMHyper, int]:
    """Step 4 (eqs. 20, 21) from the MAP-EM output; returns ``(new_hyper, rows_skipped)``.

    NumPy float64 on the host: the arrays are ``(N, Q, Q)`` and ``(N, Q, D)``, small.
    """
    dtype = hyper.concentration.dtype
    a = np.asarray(result.theta.transition_matrix, np.float64)         # (N, Q, Q)
    mu = np.asarray(result.theta.means, np.float64)                     # (N, Q, D)
    st = jax.tree_util.tree_map(lambda v: np.asarray(v, np.float64), result.stats)
    c = np.asarray(centre, np.float64)
    q = a.shape[1]

    # eq. (20), Dirichlet part: Minka's fixed point per row.
    eta_old = np.asarray(hyper.concentration, np.float64)
    eta = np.empty_like(eta_old)
    skipped = 0
    mean_log = None
    if config.eb_expectations:     # E[log a_n] under each sequence's posterior Dir(eta + expected counts)
        from scipy.special import digamma

        post = eta_old[None] + st.transitions
        mean_log = (digamma(post) - digamma(post.sum(axis=-1, keepdims=True))).mean(axis=0)     # (Q, Q)
    for i in range(q):
        fit = dirichlet.fit_dirichlet(a[:, i, :], previous=eta_old[i], min_std=config.dirichlet_min_std,
                                      max_precision=config.max_precision,
                                      mean_log=None if mean_log is None else mean_log[i])
        eta[i] = fit.concentration
        skipped += int(fit.skipped)
    if config.transition_update == "mode":
        eta = np.maximum(eta, 1.0)     # keep the MAP mode defined (and the objective finite)

    # eq. (20), Gaussian part: moment matching (one Gaussian over the states when tied).
    if config.tie_means:
        mu0, s0 = gaussian.moment_match_tied(mu[0], config.min_prior_variance)
    else:
        mu0, s0 = gaussian.moment_match(mu, config.min_prior_variance)
        if config.eb_expectations:     # plus the mean posterior variance of each mu_nqd
            noise_prec = np.exp(-2.0 * np.asarray(hyper.log_sigma, np.float64))
            prior_prec = np.exp(-2.0 * np.asarray(hyper.prior_log_scale, np.float64))
            s0 = s0 + (1.0 / (prior_prec + st.occupancy * noise_prec)).mean(axis=0)

    # eq. (21): one generalised-EM step for pi and sigma^2 from the last E-step statistics.
    pi = st.initial.sum(axis=0)
    pi = pi / pi.sum()
    delta = mu - c                                                      # (N, Q, D)
    sq = st.sum_xx - 2.0 * delta * st.sum_x + delta * delta * st.occupancy
    occ = st.occupancy.sum(axis=0)
    old_var = np.exp(2.0 * np.asarray(hyper.log_sigma, np.float64))
    var = np.where(occ > 1e-10, np.maximum(sq.sum(axis=0), 0.0) / np.where(occ > 1e-10, occ, 1.0)
                   + config.min_variance, old_var)
    if not config.tie_means:
        s0 = s0 + config.prior_variance_floor * var
    new = HHMMHyper(jnp.asarray(pi, dtype), jnp.asarray(0.5 * np.log(var), dtype), jnp.asarray(eta, dtype),
                    jnp.asarray(mu0, dtype), jnp.asarray(0.5 * np.log(s0), dtype))
    return new, skipped


def _check_monotone(trace: np.ndarray, iters: int, dtype, where: str) -> None:
    tr = trace[: iters + 1]
    tol = float(np.sqrt(np.finfo(dtype).eps))
    drops = tr[:-1] - tr[1:]
    bad = drops > tol * np.maximum(np.abs(tr[:-1]), 1.0)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        warnings.warn(f"MAP-EM objective decreased from {tr[k]:.8g} to {tr[k + 1]:.8g} at iteration {k + 1} ({where})",
                      ConvergenceWarning, stacklevel=3)


# ---------------------------------------------------------------------------------------------
# The outer loop
# ---------------------------------------------------------------------------------------------

def fit_empirical_bayes(sequences, config: EBConfig, *, init: HHMMHyper | None = None,
                        callback: Callable[[int, float], None] | None = None,
                        dtype=None, groups=None, offset_dim: int | None = None
                        ) -> tuple[tuple[HHMMHyper, SequenceParams], EBInfo]:
    """Fit the HHMM by Algorithm 1 (maximum likelihood of the joint-mode objective, eq. 18).

    Args:
        sequences: ``N`` arrays ``(T_n, D)`` (``T_n >= 1``; a 1-frame sequence contributes no transitions).
        config: :class:`EBConfig`.
        init: optional starting hyperparameters (skips the k-means initialisation).
        callback: ``callback(iteration, objective)`` after every Step 3 (iteration 0 = initial).
        dtype: computation dtype (default: :func:`~posehmm.hmm.batch.default_dtype`).
        groups: with ``config.subject_offset``, ``(N,)`` the take of each sequence (any hashable labels;
            default: every sequence its own take); the sequences of a take share one offset.
        offset_dim: with ``config.subject_offset``, the number ``S`` of leading channels the offset shifts
            (the static channels; default all).

    Returns:
        ``((hyper, theta), info)``: the fitted :class:`HHMMHyper`, the training sequences'
        :math:`\\theta^*` (``(N, Q, Q)`` and ``(N, Q, D)``; identical means when tied) and :class:`EBInfo`.

    Raises:
        ShapeError, InvalidValueError: malformed sequences, or more states than frames.

    References:
        method.md §2 (Algorithm 1 of the supplement, eqs. 17-21).
    """
    start = time.perf_counter()
    seqs = check_sequences(sequences)
    dtype = default_dtype(seqs) if dtype is None else jax.dtypes.canonicalize_dtype(dtype)
    x, mask, _ = prepare_batch(seqs, dtype)
    frames = np.concatenate([np.asarray(s, np.float64) for s in seqs])
    centre = jnp.asarray(frames.mean(axis=0), dtype)
    n = len(seqs)
    offset_kw: dict = {}
    group = None
    if config.subject_offset:
        s_dim = seqs[0].shape[1] if offset_dim is None else int(offset_dim)
        group, raw = _initial_offsets(seqs, groups, s_dim)
        offset_cov = shrink_covariance(np.cov(raw[np.unique(group)].T, bias=True).reshape(s_dim, s_dim)
                                       if len(np.unique(group)) > 1 else np.zeros((s_dim, s_dim)), config)
        start_offset = jnp.asarray(raw[group], dtype)
        offset_kw = {"group": jnp.asarray(group, jnp.int32), "offset0": start_offset,
                     "offset_prec": jnp.asarray(np.linalg.inv(offset_cov), dtype)}
        # k-means on the frames with each take's raw offset removed (a subject-free start)
        init_seqs = [np.concatenate([np.asarray(sq, np.float64)[:, :s_dim] - raw[group[i]],
                                     np.asarray(sq, np.float64)[:, s_dim:]], axis=1) for i, sq in enumerate(seqs)]
    else:
        init_seqs = seqs
    if init is None:
        hyper, cluster_means = initial_hyper(init_seqs, config, dtype)
    else:
        hyper = HHMMHyper(*(jnp.asarray(v, dtype) for v in init))
        if hyper.emission_dim != x.shape[-1]:
            raise ShapeError(f"init has emission_dim={hyper.emission_dim}, the data have {x.shape[-1]} channels")
        cluster_means = hyper.prior_means
    q, d = hyper.num_states, hyper.emission_dim

    def start_theta(h):
        pm = prior_mean(h)
        mu = cluster_means if config.tie_means else pm.means
        return SequenceParams(jnp.broadcast_to(pm.transition_matrix, (n, q, q)), jnp.broadcast_to(mu, (n, q, d)))

    observed = jnp.ones(x.shape, bool)   # all observed: shares the compiled MAP-EM with adapt/reconstruct

    # Step 3 (MAP-EM of every theta_n under the current prior), one compiled program for every call
    step3 = partial(map_em, x=x, mask=mask, observed=observed, centre=centre, tol=config.map_em_tol,
                    num_iters=config.map_em_iters, transition_update=config.transition_update,
                    tie_means=config.tie_means)

    def record(res):
        trace = np.asarray(res.trace)
        iters = int(res.num_iterations)
        _check_monotone(trace, iters, dtype, f"outer iteration {len(objective)}")
        map_iters.append(iters)
        map_traces.append(trace[: iters + 1])
        objective.append(float(res.objective))
        loglik.append(float(jnp.sum(res.log_likelihood)))
        if not np.isfinite(objective[-1]):
            raise InvalidValueError(f"the HHMM objective became non-finite ({objective[-1]}) at outer iteration "
                                    f"{len(objective) - 1}; check the data for extreme values")
        if callback is not None:
            callback(len(objective) - 1, objective[-1])
        return res

    objective: list[float] = []
    loglik: list[float] = []
    map_iters: list[int] = []
    map_traces: list[np.ndarray] = []
    skipped: list[int] = []
    res = record(step3(hyper, start_theta(hyper), **offset_kw))
    converged = False
    for _ in range(config.max_iter):
        new_hyper, nskip = hyper_update(hyper, res, centre, config)
        if config.subject_offset:
            offset_cov = offset_prior_update(hyper, res, centre, group, offset_kw["offset_prec"], config)
            offset_kw["offset_prec"] = jnp.asarray(np.linalg.inv(offset_cov), dtype)
        theta0 = res.theta if config.warm_start else start_theta(new_hyper)
        if config.subject_offset and config.warm_start:
            offset_kw["offset0"] = res.offset
        new_res = record(step3(new_hyper, theta0, **offset_kw))
        skipped.append(nskip)
        hyper, res = new_hyper, new_res
        prev, cur = objective[-2], objective[-1]
        if abs(cur - prev) <= config.tol * abs(prev):
            converged = True
            break
    info = EBInfo(np.array(objective), np.array(loglik), len(objective) - 1, converged,
                  time.perf_counter() - start, map_iters, map_traces, skipped,
                  offset_cov if config.subject_offset else None,
                  np.asarray(res.offset, np.float64) if config.subject_offset else None)
    return (hyper, res.theta), info

