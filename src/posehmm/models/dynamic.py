"""Dynamic features for the HMM family: the states model ``o_t = [c_t, Δc_t, Δ²c_t]`` and motion comes
back as the maximum-likelihood static trajectory (:mod:`posehmm.hmm.trajectory`).

Feature layout: ``K`` blocks of the ``D`` static channels, window-major (``[static D | Δ D | Δ² D]``),
so a model of ``D`` channels with ``order`` dynamic windows has ``emission_dim = (order + 1) D``.

* Training (:func:`training_features`): a frame's features exist only where every window fits, so
  each sequence loses its first and last ``H`` frames (``H`` = the largest half-width, 1 for HTS's
  windows).
* Reconstruction (:func:`features_with_mask`, :func:`posterior_trajectory`): a dynamic feature is
  missing where its window reaches a missing static or the sequence's end; the state posteriors come
  from the observed features; per frame, the posterior-weighted precisions
  ``p_t = sum_q gamma_t(q) / sigma_q^2`` and precision-weighted means of every feature give the banded
  system whose solution, with the observed statics fixed, is the imputation.
* Sampling (:func:`path_trajectory`): a state path's means and precisions, the trajectory mean plus
  a draw from its covariance.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..hmm import trajectory as tr

__all__ = ["windows_of", "num_windows", "training_features", "features_with_mask", "posterior_trajectory",
           "path_trajectory", "to_features", "impute_trajectory", "sample_trajectories", "TRAJECTORY_KEY"]

TRAJECTORY_KEY = 0x7AC7
"""Folded into a sample's key for the trajectory draws (the states and theta keep their own stream)."""


def windows_of(order: int) -> tr.Windows:
    """The regression windows of ``order`` dynamic features (0: static only; 1: + Δ; 2: + Δ²)."""
    return tr.delta_windows(order)


def num_windows(order: int) -> int:
    return order + 1


def _half(windows) -> int:
    return max(len(w) // 2 for w in windows)


def training_features(seqs, order: int) -> list[np.ndarray]:
    """``(T_n - 2H, (order + 1) D)`` features of fully observed ``(T_n, D)`` sequences (float64)."""
    windows = windows_of(order)
    h = _half(windows)
    out = []
    for s in seqs:
        s = np.asarray(s, np.float64)
        feats = np.asarray(jax.vmap(lambda c: tr.dynamic_features(c, windows), in_axes=1, out_axes=2)(
            jnp.asarray(s)))                                           # (K, T, D)
        f = np.concatenate(list(feats), axis=1)
        out.append(f[h: s.shape[0] - h] if s.shape[0] > 2 * h else f[:0])
    return out


def features_with_mask(x, observed, lengths, order: int):
    """Features ``(N, T, K D)`` of a padded static batch ``x (N, T, D)`` and their observed mask:
    a feature is observed where its window's statics are all observed and inside the sequence."""
    windows = windows_of(order)
    t_max = x.shape[1]
    inside = jnp.arange(t_max)[None, :] < jnp.asarray(lengths)[:, None]          # (N, T)
    obs = jnp.asarray(observed, bool) & inside[..., None]

    def one_channel(c, o):
        return tr.dynamic_features(jnp.where(o, c, 0.0), windows), tr.window_valid(o, windows)

    f, v = jax.vmap(jax.vmap(one_channel, in_axes=(1, 1), out_axes=(2, 2)))(x, obs)   # (N, K, T, D)
    n, k, t, d = f.shape
    f = jnp.transpose(f, (0, 2, 1, 3)).reshape(n, t, k * d)
    v = jnp.transpose(v, (0, 2, 1, 3)).reshape(n, t, k * d)
    return f, v


def _solve(prec, means, windows, observed, values):
    """Per-channel trajectories: ``prec``/``means`` ``(T, K, D)``, ``observed``/``values`` ``(T, D)``."""
    def one(p, m, o, y):
        return tr.ml_trajectory(p.T, m.T, windows, o, y).mean

    return jax.vmap(one, in_axes=(2, 2, 1, 1), out_axes=1)(prec, means, observed, values)


def _frame_system(gamma, means, log_sigma, valid, k: int):
    """Per-frame ``(precision, mean)`` ``(T, K, D)`` of every feature under the state weights
    ``gamma (T, Q)`` (posteriors, or one-hot for a path) and ``means``/``log_sigma`` ``(Q, K D)``;
    zero precision where the feature is not ``valid (T, K D)``."""
    inv_var = jnp.exp(-2.0 * log_sigma)                                  # (Q, KD)
    p = gamma @ inv_var                                                  # (T, KD)
    pm = gamma @ (means * inv_var)
    m = pm / jnp.where(p > 0, p, 1.0)
    p = jnp.where(valid, p, 0.0)
    t = gamma.shape[0]
    return p.reshape(t, k, -1), m.reshape(t, k, -1)


def posterior_trajectory(gamma, means, log_sigma, x, observed, length, order: int):
    """The imputation of one padded sequence: ``x (T, D)`` with ``observed (T, D)``, state posteriors
    ``gamma (T, Q)`` (zero rows past ``length``), the model's ``means``/``log_sigma`` ``(Q, K D)``.
    Frames past ``length`` come back as zeros."""
    windows = windows_of(order)
    k = num_windows(order)
    t_max = x.shape[0]
    inside = jnp.arange(t_max) < length
    obs = jnp.asarray(observed, bool) & inside[:, None]
    valid = jax.vmap(lambda o: tr.window_valid(o, windows), in_axes=1, out_axes=2)(inside[:, None]
                                                                                   & jnp.ones_like(obs))
    valid = jnp.transpose(valid, (1, 0, 2)).reshape(t_max, -1)           # (T, KD): inside the sequence
    p, m = _frame_system(gamma, means, log_sigma, valid, k)
    fixed = obs | ~inside[:, None]                                        # padding: fixed at zero
    values = jnp.where(obs, x, 0.0)
    return _solve(p, m, windows, fixed, values)


def path_trajectory(key, states, means, log_sigma, length, order: int, *, noise: bool = True):
    """A sampled sequence along a state path ``states (T,)``: the trajectory mean under the states'
    ``means``/``log_sigma`` ``(Q, K D)`` plus (``noise``) a draw from its covariance, ``(T, D)``."""
    windows = windows_of(order)
    k = num_windows(order)
    q = means.shape[0]
    t_max = states.shape[0]
    inside = jnp.arange(t_max) < length
    gamma = jax.nn.one_hot(states, q, dtype=means.dtype) * inside[:, None].astype(means.dtype)
    d = means.shape[1] // k
    valid = jax.vmap(lambda o: tr.window_valid(o, windows), in_axes=1, out_axes=2)(
        jnp.broadcast_to(inside[:, None], (t_max, d)))
    valid = jnp.transpose(valid, (1, 0, 2)).reshape(t_max, -1)
    p, m = _frame_system(gamma, means, log_sigma, valid, k)
    fixed = jnp.broadcast_to(~inside[:, None], (t_max, d))
    values = jnp.zeros((t_max, d), means.dtype)

    def one(pc, mc, oc, yc, kc):
        traj = tr.ml_trajectory(pc.T, mc.T, windows, oc, yc)
        return tr.sample_trajectory(kc, traj, oc) if noise else traj.mean

    keys = jax.random.split(key, d)
    return jax.vmap(one, in_axes=(2, 2, 1, 1, 0), out_axes=1)(p, m, fixed, values, keys)


def to_features(batch, order: int):
    """The :class:`~posehmm.models.batch.Batch` of a static ``batch`` in feature space: ``x`` and
    ``observed`` ``(N, T, K D)`` (a feature is observed where its window's statics are); ``seqs``,
    ``mask``, ``lengths`` and ``offsets`` as given."""
    f, o = features_with_mask(batch.x, batch.observed, batch.lengths, order)
    return batch._replace(x=f.astype(batch.x.dtype), observed=o)


@partial(jax.jit, static_argnames="order")
def impute_trajectory(initial_probs, log_sigma, a, mu, x, mask, observed, lengths, *, order: int):
    """The maximum-likelihood-trajectory imputation of a padded static batch ``x (N, T, D)`` under
    per-sequence ``a (N, Q, Q)`` and ``mu (N, Q, K D)``: the state posteriors of the observed
    features, then :func:`posterior_trajectory`; ``(N, T, D)``, observed entries as given."""
    from ..hmm.inference import posteriors
    from ..params import HMMParams

    f, fo = features_with_mask(x, observed, lengths, order)

    def one(an, mn, xn, fn, maskn, on, fon, length):
        post = posteriors(HMMParams(initial_probs, an, mn, log_sigma), fn, maskn, fon)
        return posterior_trajectory(post.smoothed_probs, mn, log_sigma, xn, on, length, order)

    return jax.vmap(one)(a, mu, x, f.astype(x.dtype), mask, observed, fo, jnp.asarray(lengths))


@partial(jax.jit, static_argnames=("order", "num_timesteps"))
def sample_trajectories(key, states, mu, log_sigma, first, *, order: int, num_timesteps: int):
    """Static trajectories ``(N, T, D)`` along sampled state paths ``states (N, T)`` under per-sequence
    means ``mu (N, Q, K D)``: each the trajectory mean plus a draw from its covariance, sequence
    ``n`` keyed by ``fold_in(key, first + n)`` (so a slice of a request draws what the whole would)."""
    n = states.shape[0]

    def one(i, s, m):
        return path_trajectory(jax.random.fold_in(key, first + i), s, m, log_sigma, num_timesteps, order)

    return jax.vmap(one)(jnp.arange(n), states, mu)
