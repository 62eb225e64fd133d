"""The subject level's learning: each take's offset of the static channels, shared by all states
and windows of the take, with the prior :math:`b_g \\sim \\mathcal N(0, S)`.

* :func:`initial_offsets`: where the offsets start (each take's mean minus the mean of all frames);
* :func:`offset_prior_update`: Step 4 of ``S``, from the offsets' posterior means and covariances;
* :func:`fit_em_with_offsets`: Baum-Welch of the plain HMM with the subject level (generalised EM:
  a Baum-Welch step on the data with the offsets removed, then the offsets' closed-form MAP update
  by :func:`posehmm.learn.map_em.map_em` with the HMM's parameters held, then ``S``).

HHMM-M estimates the offsets inside its MAP-EM (:func:`posehmm.learn.map_em.map_em`).
"""

from __future__ import annotations

import time

import jax.numpy as jnp
import numpy as np

from ..errors import ShapeError

__all__ = ["initial_offsets", "offset_prior_update", "shrink_covariance", "fit_em_with_offsets"]


def offset_prior_update(hyper, result, centre, group, offset_prec, config) -> np.ndarray:
    """The subject level's Step 4: the prior covariance ``S`` of the offsets from their posterior
    expectations, :math:`\\hat S = \\frac1G\\sum_g (E[b_g] E[b_g]^\\top + \\mathrm{Cov}[b_g])` over the ``G``
    groups (the offsets' posterior given the last E-step: precision :math:`S^{-1} + \\mathrm{diag}\\,p_g`),
    shrunk to ``(1 - w) S + w diag S`` (``w`` = ``offset_shrinkage``) plus ``min_offset_variance`` on the
    diagonal. Returns ``S (S, S)`` (NumPy float64)."""
    from .map_em import offset_information

    off = jnp.asarray(result.offset)
    s = off.shape[-1]
    _, p = offset_information(hyper, result.theta.means, result.stats, off, jnp.asarray(centre), s)
    p = np.asarray(p, np.float64)
    b = np.asarray(off, np.float64)
    g = np.asarray(group)
    groups = np.unique(g)
    prec = np.asarray(offset_prec, np.float64)
    acc = np.zeros((s, s))
    for k in groups:
        first = int(np.flatnonzero(g == k)[0])
        cov = np.linalg.inv(prec + np.diag(p[g == k].sum(axis=0)))
        acc += np.outer(b[first], b[first]) + cov
    return shrink_covariance(acc / len(groups), config)


def shrink_covariance(cov, config) -> np.ndarray:
    """``(1 - w) cov + w diag(cov) + min_offset_variance I`` with ``w`` = ``config.offset_shrinkage``."""
    cov = 0.5 * (cov + cov.T)
    w = float(config.offset_shrinkage)
    return (1.0 - w) * cov + w * np.diag(np.diag(cov)) + config.min_offset_variance * np.eye(cov.shape[0])



def initial_offsets(seqs, groups, s_dim: int) -> tuple[np.ndarray, np.ndarray]:
    """``(group (N,) int in [0, N), raw (N, S))``: each sequence's take index and, per take slot, the
    mean of its frames' first ``S`` channels minus the mean over all frames (zeros for unused slots)."""
    n = len(seqs)
    if groups is None:
        group = np.arange(n)
    else:
        labels = list(groups)
        if len(labels) != n:
            raise ShapeError(f"got {len(labels)} group labels for {n} sequences")
        index: dict = {}
        group = np.array([index.setdefault(lab, len(index)) for lab in labels])
    frames = [np.asarray(sq, np.float64)[:, :s_dim] for sq in seqs]
    grand = np.concatenate(frames).mean(axis=0)
    raw = np.zeros((n, s_dim))
    for k in np.unique(group):
        raw[k] = np.concatenate([f for f, g in zip(frames, group) if g == k]).mean(axis=0) - grand
    return group, raw


def offset_hyper(params):
    """The HMM ``params`` as an :class:`~posehmm.params.HHMMHyper` whose prior terms are constants, for
    :func:`~posehmm.learn.map_em.map_em` with ``adapt_theta=False`` (only the offsets move); with the
    per-sequence ``theta`` of :func:`hmm_theta`."""
    from ..params import HHMMHyper

    q, f = params.means.shape
    dtype = params.means.dtype
    return HHMMHyper(params.initial_probs, params.log_sigma, jnp.ones((q, q), dtype), params.means,
                     jnp.zeros((q, f), dtype))


def hmm_theta(params, n: int):
    """``(N, Q, Q)``, ``(N, Q, F)`` copies of the HMM's transitions and means (a :class:`SequenceParams`)."""
    from ..params import SequenceParams

    return SequenceParams(jnp.broadcast_to(params.transition_matrix, (n,) + params.transition_matrix.shape),
                          jnp.broadcast_to(params.means, (n,) + params.means.shape))


def hmm_offsets(params, x, mask, observed, offset_prec, offset0, *, group=None, num_iters: int = 10,
                tol: float = 1e-4):
    """The MAP offsets ``(N, S)`` of a padded batch under the HMM ``params`` (held fixed), from ``offset0``:
    a :class:`~posehmm.learn.map_em.MapEMResult` (``log_likelihood`` at the offsets returned)."""
    from .map_em import map_em

    w = (mask[..., None] & observed).astype(x.dtype)
    cnt = jnp.sum(w, axis=(0, 1))
    centre = jnp.where(cnt > 0, jnp.sum(x * w, axis=(0, 1)) / jnp.where(cnt > 0, cnt, 1.0), 0.0)
    return map_em(offset_hyper(params), hmm_theta(params, x.shape[0]), x, mask, observed, centre, tol,
                  num_iters=num_iters, offset_prec=offset_prec, group=group, offset0=offset0, adapt_theta=False)


def fit_em_with_offsets(params, x, mask, groups, config, *, s_dim: int, seqs, callback=None):
    """Baum-Welch of the plain HMM with the subject level, on a padded batch ``x (N, T, F)``.

    Each iteration: the offsets' MAP update under the current parameters (one E-step, closed form),
    a Baum-Welch step on the data with the new offsets removed, and ``S`` from the offsets' posterior
    expectations (empirical Bayes, as for HHMM-M: the objective is monotone between updates of ``S``,
    not across them). Stops when the objective (log-likelihood plus the offsets' log prior, at the
    current parameters and the new offsets) changes by at most ``config.tol`` relative.

    Args:
        params: the starting :class:`~posehmm.params.HMMParams` (k-means on the offset-free frames).
        groups: the take of each sequence (labels; None: each its own).
        config: an :class:`~posehmm.configs.hmm.HMMConfig` (``max_iter``, ``tol``, ``min_variance`` and
            the subject level's fields).
        s_dim: the number of leading (static) channels the offsets shift.
        seqs: the ``N`` unpadded sequences (for the starting offsets).

    Returns:
        ``(params, offsets (N, S), S (S, S), trace, converged)``.
    """
    from .em import em_step
    from .map_em import offset_log_prior, shifted

    group, raw = initial_offsets(seqs, groups, s_dim)
    used = np.unique(group)
    cov = shrink_covariance(np.cov(raw[used].T, bias=True).reshape(s_dim, s_dim) if len(used) > 1
                            else np.zeros((s_dim, s_dim)), config)
    dtype = x.dtype
    observed = jnp.ones(x.shape, bool)
    offset = jnp.asarray(raw[group], dtype)
    w = mask[..., None].astype(dtype)
    centre = jnp.sum(x * w, axis=(0, 1)) / jnp.sum(w, axis=(0, 1))
    mv = jnp.asarray(config.min_variance, dtype)
    gj = jnp.asarray(group, jnp.int32)
    trace: list[float] = []
    converged = False
    for it in range(config.max_iter):
        prec = jnp.asarray(np.linalg.inv(cov), dtype)
        res = hmm_offsets(params, x, mask, observed, prec, offset, group=gj, num_iters=1, tol=0.0)
        slots = np.zeros((x.shape[0], s_dim))
        slots[group] = np.asarray(res.offset)           # the objective at (params, the new offsets)
        j = float(jnp.sum(res.log_likelihood)) + float(offset_log_prior(
            jnp.asarray(slots, dtype), prec, jnp.asarray(np.isin(np.arange(x.shape[0]), used))))
        if callback is not None:
            callback(it, j)
        if trace and abs(j - trace[-1]) <= config.tol * abs(trace[-1]):
            trace.append(j)
            converged = True
            break
        trace.append(j)
        cov = offset_prior_update(offset_hyper(params), res, centre, group, prec, config)
        offset = res.offset
        params, _ = em_step(params, shifted(x, offset), mask, centre, mv)
    return params, np.asarray(offset, np.float64), cov, np.array(trace), converged
