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
  system whose solution, with the observed statics fixed, is the imputation; the diagonal of its
  inverse is the imputation's posterior variance (:func:`impute_std`).
* Sampling (:func:`path_trajectory`): a state path's means and precisions, the trajectory mean plus
  a draw from its covariance.

The batched functions solve all ``N x D`` channels of a batch together: the band is built in the
batch's own ``(N, T, D)`` layout and factored by one scan over frames whose every step works on
``(N, D)`` arrays (:func:`posehmm.hmm.trajectory.local_system`, :func:`~posehmm.hmm.trajectory.factor_system`);
:func:`impute_trajectory` solves only the channels with a hidden entry. The posteriors' emission
log-likelihoods are made window by window from the statics (:func:`_feature_log_likelihoods`).
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..hmm import trajectory as tr
from .._jit import jit

LOG_2PI = math.log(2.0 * math.pi)

__all__ = ["windows_of", "num_windows", "half_width", "training_features", "features_with_mask", "posterior_trajectory",
           "path_trajectory", "to_features", "impute_trajectory", "impute_std", "restore_std",
           "sample_trajectories", "imputation_draws", "trajectory_posterior", "TRAJECTORY_KEY"]

TRAJECTORY_KEY = 0x7AC7
"""Folded into a sample's key for the trajectory draws (the states and theta keep their own stream)."""


def windows_of(order) -> tr.Windows:
    """The regression windows of ``order`` dynamic features (0: static only; 1: + Δ; 2: + Δ²; or a tuple
    of dynamic windows, a model's ``delta_windows``: :func:`posehmm.hmm.trajectory.delta_windows`)."""
    return tr.delta_windows(order)


def num_windows(order) -> int:
    return len(windows_of(order))


def half_width(order) -> int:
    """``H``, the half-length of the longest window (a sequence loses ``H`` frames at each end in training)."""
    return _half(windows_of(order))


def _half(windows) -> int:
    return max(len(w) // 2 for w in windows)


def training_features(seqs, order: int) -> list[np.ndarray]:
    """``(T_n - 2H, (order + 1) D)`` features of fully observed ``(T_n, D)`` sequences (float64)."""
    windows = windows_of(order)
    h = _half(windows)
    out = []
    for s in seqs:
        s = np.asarray(s, np.float64)
        feats = np.asarray(tr.dynamic_features(jnp.asarray(s), windows))          # (K, T, D)
        f = np.concatenate(list(feats), axis=1)
        out.append(f[h: s.shape[0] - h] if s.shape[0] > 2 * h else f[:0])
    return out


def _window_features(x, observed, lengths, order: int):
    """``(f, v)``: per window, the features ``(N, T, D)`` of a padded static batch ``x (N, T, D)`` and where
    they exist (see :func:`features_with_mask`)."""
    windows = windows_of(order)
    t_max = x.shape[1]
    inside = jnp.arange(t_max)[None, :] < jnp.asarray(lengths)[:, None]          # (N, T)
    obs = jnp.asarray(observed, bool) & inside[..., None]
    xo = jnp.where(obs, x, 0.0)
    return ([tr.dynamic_features(xo, (w,), axis=1)[0] for w in windows],
            [tr.window_valid(obs, (w,), axis=1)[0] for w in windows])


def _stacked_features(x, observed, lengths, order: int):
    """``(f, fo)`` ``(N, T, K, D)``: :func:`_window_features` stacked window-major per frame."""
    f, v = _window_features(x, observed, lengths, order)
    return jnp.stack(f, axis=2), jnp.stack(v, axis=2)


def _features_with_mask(x, observed, lengths, order: int):
    f, v = _stacked_features(x, observed, lengths, order)
    n, t, k, d = f.shape
    return f.reshape(n, t, k * d), v.reshape(n, t, k * d)


_features_with_mask_jit = jit(_features_with_mask, static_argnames="order")


def features_with_mask(x, observed, lengths, order: int):
    """Features ``(N, T, K D)`` of a padded static batch ``x (N, T, D)`` and their observed mask:
    a feature is observed where its window's statics are all observed and inside the sequence."""
    return _features_with_mask_jit(x, observed, jnp.asarray(lengths), order=order)


def _weighted(g, w):
    """``sum_q g[n, t, q] w[n, q, f]`` ``(N, T, F)`` as ``Q`` fused multiply-adds (``Q`` is small: faster
    than a batched product contracting it); ``w`` ``(Q, F)`` or ``(N, Q, F)``."""
    w = jnp.broadcast_to(w, g.shape[:1] + w.shape[-2:])
    out = g[:, :, 0, None] * w[:, None, 0]
    for q in range(1, g.shape[-1]):
        out = out + g[:, :, q, None] * w[:, None, q]
    return out


def _valid(lengths, t_max: int, order: int):
    """``(N, T + 2H, K)`` bool: window ``j`` at (padded) frame ``t`` fits inside the sequence."""
    windows = windows_of(order)
    h = _half(windows)
    frames = jnp.arange(-h, t_max + h)
    inside = (frames[None, :] < jnp.asarray(lengths)[:, None]) & (frames >= 0)[None, :]
    return jnp.moveaxis(tr.window_valid(inside, windows, axis=1), 0, -1)


def _conditioning(x, observed, lengths, nb: int):
    """``(hidden, fixed)`` of a padded batch ``x (N, T, D)``, each ``(N, T + 2B, D)``: 1.0 where solved
    for, and the fixed values (observed entries; padding is fixed at zero)."""
    t_max = x.shape[1]
    inside = jnp.arange(t_max)[None, :] < jnp.asarray(lengths)[:, None]
    obs = jnp.asarray(observed, bool) & inside[..., None]
    hidden = (~obs & inside[..., None]).astype(x.dtype)
    fixed = jnp.where(obs, x, 0.0)
    return tr.pad_time(hidden, nb, nb, 1), tr.pad_time(fixed, nb, nb, 1)


def _state_weighted(gamma, mu, log_sigma, lengths, order: int):
    """``(p, pm)`` ``(N, T + 2H, K, D)``: per frame (padded by ``H`` at both ends, zero there) the
    posterior-weighted precision ``sum_q gamma_q / sigma_q^2`` and precision-weighted mean of every
    feature, zero where its window leaves the sequence; ``gamma (N, T, Q)``, ``mu (N, Q, K D)``."""
    windows = windows_of(order)
    k, h = num_windows(order), _half(windows)
    n, t_max, _ = gamma.shape
    inv_var = jnp.exp(-2.0 * log_sigma)                                  # (Q, KD)
    g = jnp.pad(gamma, ((0, 0), (h, h), (0, 0)))                          # zero weight outside the sequence
    v = _valid(lengths, t_max, order)[..., None].astype(g.dtype)
    shape = (n, t_max + 2 * h, k, -1)
    return _weighted(g, inv_var).reshape(shape) * v, _weighted(g, mu * inv_var).reshape(shape) * v


def _posterior_factor(gamma, mu, log_sigma, x, observed, lengths, order: int):
    """``(chol, z)`` (time-major ``(T, B + 1, N, D)``, ``(T, N, D)``) of the imputation systems of every
    channel of a padded batch under state posteriors ``gamma (N, T, Q)``."""
    windows = windows_of(order)
    k = num_windows(order)
    p, pm = _state_weighted(gamma, mu, log_sigma, lengths, order)
    hidden, fixed = _conditioning(x, observed, lengths, tr.bandwidth(windows))
    p, pm, hidden, fixed = jax.lax.optimization_barrier((p, pm, hidden, fixed))   # see _selected_trajectory
    cols, b = tr.local_system([p[:, :, j] for j in range(k)], [pm[:, :, j] for j in range(k)], windows,
                              hidden, fixed, axis=1)
    return tr.factor_system(cols, b, axis=1)


def _batch_trajectory(gamma, mu, log_sigma, x, observed, lengths, order: int):
    """``(N, T, D)`` imputations of a padded batch (see :func:`posterior_trajectory`)."""
    chol, z = _posterior_factor(gamma, mu, log_sigma, x, observed, lengths, order)
    return jnp.transpose(tr.solve_upper(chol, z), (1, 0, 2))


def _selected_trajectory(gamma, mu, log_sigma, x, observed, lengths, chans, cols, order: int):
    """:func:`_batch_trajectory` solving only some channels: ``chans (C,)`` the static channels that have a
    hidden entry in some sequence, ``cols (M,)`` the solved ones as indices into the flattened
    ``(N, C)`` (repeats allowed in both); every other channel is fully observed and comes back as given."""
    windows = windows_of(order)
    k, nb = num_windows(order), tr.bandwidth(windows)
    n, t_max, d = x.shape
    feats = (jnp.arange(k, dtype=chans.dtype)[:, None] * d + chans[None, :]).reshape(-1)   # their K C features
    ni, ci = cols // chans.shape[0], cols % chans.shape[0]
    di = chans[ci]
    p, pm = _state_weighted(gamma, mu[:, :, feats], log_sigma[:, feats], lengths, order)   # (N, T + 2H, K, C)
    p, pm = (jnp.transpose(v[ni, :, :, ci], (1, 2, 0)) for v in (p, pm))          # (T + 2H, K, M)
    inside = jnp.arange(t_max)[None, :] < jnp.asarray(lengths)[ni][:, None]      # (M, T)
    obs = jnp.asarray(observed, bool)[ni, :, di] & inside
    hidden = tr.pad_time((~obs & inside).astype(x.dtype).T, nb, nb)              # (T + 2B, M)
    fixed = tr.pad_time(jnp.where(obs, x[ni, :, di], 0.0).T, nb, nb)
    # materialised here: fused into every band entry that reads them, they would be recomputed for each
    p, pm, hidden, fixed = jax.lax.optimization_barrier((p, pm, hidden, fixed))
    cols_, b = tr.local_system([p[:, j] for j in range(k)], [pm[:, j] for j in range(k)], windows, hidden, fixed)
    c = tr.solve_upper(*tr.factor_system(cols_, b))                               # (T, M)
    inside = jnp.arange(t_max)[None, :] < jnp.asarray(lengths)[:, None]
    out = jnp.where(jnp.asarray(observed, bool) & inside[..., None], x, 0.0)
    return out.at[ni, :, di].set(c.T)


def posterior_trajectory(gamma, means, log_sigma, x, observed, length, order: int):
    """The imputation of one padded sequence: ``x (T, D)`` with ``observed (T, D)``, state posteriors
    ``gamma (T, Q)`` (zero rows past ``length``), the model's ``means``/``log_sigma`` ``(Q, K D)``.
    Frames past ``length`` come back as zeros."""
    return _batch_trajectory(gamma[None], means[None], log_sigma, x[None], observed[None],
                             jnp.asarray(length)[None], order)[0]


def _path_trajectories(keys, states, mu, log_sigma, lengths, order: int, noise: bool = True):
    """``(N, T, D)`` trajectories along ``states (N, T)`` under ``mu (N, Q, K D)``, plus (``noise``) draws
    from their covariances, sequence ``n``'s channel ``c`` from ``split(keys[n], D)[c]``."""
    windows = windows_of(order)
    k, h, nb = num_windows(order), _half(windows), tr.bandwidth(windows)
    n, t_max = states.shape
    q = mu.shape[1]
    d = mu.shape[-1] // k
    inv_var = jnp.exp(-2.0 * log_sigma)
    inside = jnp.arange(t_max)[None, :] < jnp.asarray(lengths)[:, None]          # (N, T)
    s = jnp.pad(jnp.where(inside, states, q), ((0, 0), (h, h)), constant_values=q)   # state Q: no frame
    valid = _valid(lengths, t_max, order)[..., None].astype(inv_var.dtype)
    p = jnp.concatenate([inv_var, jnp.zeros((1, k * d), inv_var.dtype)])[s].reshape(n, t_max + 2 * h, k, d)
    wmu = jnp.concatenate([mu * inv_var, jnp.zeros((n, 1, k * d), mu.dtype)], axis=1)
    pm = jnp.take_along_axis(wmu, s[..., None], axis=1).reshape(n, t_max + 2 * h, k, d)
    p, pm = p * valid, pm * valid
    hidden = tr.pad_time(jnp.broadcast_to(inside[..., None], (n, t_max, d)).astype(mu.dtype), nb, nb, 1)
    cols, b = tr.local_system([p[:, :, j] for j in range(k)], [pm[:, :, j] for j in range(k)], windows,
                              hidden, jnp.zeros_like(hidden), axis=1)
    chol, z = tr.factor_system(cols, b, axis=1)
    if noise:
        def draws(kn):
            return jax.vmap(lambda kc: jax.random.normal(kc, (t_max,), z.dtype))(jax.random.split(kn, d))

        eps = jnp.transpose(jax.vmap(draws)(keys), (2, 0, 1))                     # (T, N, D)
        z = z + jnp.where(inside.T[..., None], eps, 0.0)   # mean + L^{-T} eps = L^{-T} (L^{-1} b + eps)
    return jnp.transpose(tr.solve_upper(chol, z), (1, 0, 2))


def path_trajectory(key, states, means, log_sigma, length, order: int, *, noise: bool = True):
    """A sampled sequence along a state path ``states (T,)``: the trajectory mean under the states'
    ``means``/``log_sigma`` ``(Q, K D)`` plus (``noise``) a draw from its covariance, ``(T, D)``."""
    return _path_trajectories(key[None], states[None], means[None], log_sigma,
                              jnp.asarray(length)[None], order, noise)[0]


def to_features(batch, order: int):
    """The :class:`~posehmm.models.batch.Batch` of a static ``batch`` in feature space: ``x`` and
    ``observed`` ``(N, T, K D)`` (a feature is observed where its window's statics are); ``seqs``,
    ``mask``, ``lengths`` and ``offsets`` as given."""
    f, o = features_with_mask(batch.x, batch.observed, batch.lengths, order)
    return batch._replace(x=f.astype(batch.x.dtype), observed=o)


def _feature_log_likelihoods(mu, log_sigma, x, observed, lengths, order: int):
    """``(N, T, Q)`` diagonal-Gaussian log-likelihoods of the observed features of a padded static batch
    ``x (N, T, D)`` under per-sequence ``mu (N, Q, K D)``: the engine's matrix-product form
    (:func:`posehmm.hmm.emissions.emission_log_likelihoods`), summed over the ``K`` windows, each
    window's operands made straight from the statics (no ``(N, T, K D)`` feature array)."""
    from ..hmm.emissions import centre_point

    d = x.shape[-1]
    f, v = _window_features(x, observed, lengths, order)
    if centre_point(mu[0]) is not None:                     # float32: about the mean of each sequence's means
        centre = jnp.mean(mu, axis=1, keepdims=True)                             # (N, 1, K D)
        f = [fj - centre[..., j * d:(j + 1) * d] for j, fj in enumerate(f)]
        mu = mu - centre
    prec = jnp.exp(-2.0 * log_sigma)                                              # (Q, K D)
    const = mu * mu * prec + 2.0 * log_sigma + LOG_2PI                            # (N, Q, K D)
    lin = -2.0 * mu * prec
    out = None
    for j, (fj, vj) in enumerate(zip(f, v)):
        cols = slice(j * d, (j + 1) * d)
        xo = jnp.where(vj, fj, 0.0)
        term = (jnp.einsum("ntf,qf->ntq", xo * fj, prec[:, cols]) + jnp.einsum("ntf,nqf->ntq", xo, lin[:, :, cols])
                + jnp.einsum("ntf,nqf->ntq", vj.astype(x.dtype), const[:, :, cols]))
        out = term if out is None else out + term
    return -0.5 * out


def _feature_posteriors(initial_probs, log_sigma, a, mu, x, mask, observed, lengths, order: int):
    """``(N, T, Q)`` state posteriors of a padded static batch given its observed features."""
    from ..hmm.kernels import smoother_kernel

    ll = _feature_log_likelihoods(mu, log_sigma, x, observed, lengths, order)
    pi = jnp.asarray(initial_probs, ll.dtype)
    gamma = jax.vmap(lambda an, ln, mn: smoother_kernel(jnp.asarray(an, ll.dtype), pi, ln, jnp.asarray(mn, bool))[2])(
        a, ll, mask)
    # materialised: fused into its consumers (which read it Q times per feature), the smoother's last
    # elementwise steps would be recomputed for each read
    return jax.lax.optimization_barrier(gamma)


def _posteriors(initial_probs, log_sigma, a, mu, x, mask, observed):
    """``(N, T, Q)`` state posteriors of a padded batch (``x``, ``observed`` ``(N, T, F)``), by the engine."""
    from ..hmm.inference import posteriors
    from ..params import HMMParams

    def one(an, mn, xn, maskn, on):
        return posteriors(HMMParams(initial_probs, an, mn, log_sigma), xn, maskn, on).smoothed_probs

    return jax.vmap(one)(a, mu, x, mask, observed)


@partial(jit, static_argnames="order")
def _impute_dense(initial_probs, log_sigma, a, mu, x, mask, observed, lengths, *, order: int):
    gamma = _feature_posteriors(initial_probs, log_sigma, a, mu, x, mask, observed, lengths, order)
    return _batch_trajectory(gamma, mu, log_sigma, x, observed, lengths, order)


@partial(jit, static_argnames="order")
def _impute_selected(initial_probs, log_sigma, a, mu, x, mask, observed, lengths, chans, cols, *, order: int):
    gamma = _feature_posteriors(initial_probs, log_sigma, a, mu, x, mask, observed, lengths, order)
    return _selected_trajectory(gamma, mu, log_sigma, x, observed, lengths, chans, cols, order)


def _bucket(m: int) -> int:
    """``m`` rounded up to ``2^k`` or ``3 * 2^(k-2)`` (few distinct shapes to compile, at most a third unused)."""
    p2 = 1 << max(0, (m - 1).bit_length())
    return 3 * (p2 // 4) if p2 >= 4 and 3 * (p2 // 4) >= m else p2


def _padded(idx, size: int) -> np.ndarray:
    return np.concatenate([idx, np.full(size - idx.size, idx[-1])]).astype(np.int32)


def _hidden_columns(observed, lengths):
    """``(chans, cols)``: the static channels with a hidden entry in some sequence ``(C,)`` and the
    channels to solve ``(M,)`` as indices into the flattened ``(N, C)``, each padded to a bucket size
    by repeating its last; or None when ``observed`` is traced or most channels are hidden somewhere
    (then every channel is solved)."""
    try:
        obs, lengths = np.asarray(observed, bool), np.asarray(lengths)
    except jax.errors.TracerArrayConversionError:
        return None
    n, t, d = obs.shape
    inside = np.arange(t)[None, :] < lengths[:, None]
    need = (~obs & inside[..., None]).any(axis=1)                                  # (N, D)
    real = np.flatnonzero(need.any(axis=0))
    n_idx, r_idx = np.nonzero(need[:, real])                                       # row-major: by sequence
    if real.size == 0:                                      # nothing hidden: one (fixed) channel stands in
        real = n_idx = r_idx = np.zeros(1, np.int64)
    chans = _padded(real, min(_bucket(real.size), d))
    size = _bucket(n_idx.size)
    if 2 * size > n * d:
        return None
    return chans, _padded(n_idx * chans.size + r_idx, size)


def impute_trajectory(initial_probs, log_sigma, a, mu, x, mask, observed, lengths, *, order: int,
                      em_iters: int = 0):
    """The maximum-likelihood-trajectory imputation of a padded static batch ``x (N, T, D)`` under
    per-sequence ``a (N, Q, Q)`` and ``mu (N, Q, K D)``: the state posteriors of the observed
    features, then :func:`posterior_trajectory`; ``(N, T, D)``, observed entries as given.

    Only the channels with a hidden entry are solved for (when ``observed`` is concrete and they are
    at most half of them; the rest come back as given); jitted per shape.

    ``em_iters > 0``: then that many updates of Tokuda et al.'s EM-based generation (:func:`_em_step`):
    the state posteriors from every feature of the completed trajectory, and the solve again.
    """
    sel = _hidden_columns(observed, lengths)
    if sel is None:
        out = _impute_dense(initial_probs, log_sigma, a, mu, x, mask, observed, lengths, order=order)
    else:
        out = _impute_selected(initial_probs, log_sigma, a, mu, x, mask, observed, lengths, *sel, order=order)
    for _ in range(int(em_iters)):
        out = _em_step(initial_probs, log_sigma, a, mu, x, out, mask, observed, lengths, order=order)
    return out


@partial(jit, static_argnames="order")
def _em_step(initial_probs, log_sigma, a, mu, x, current, mask, observed, lengths, *, order: int):
    """One EM update of the imputation (Tokuda et al. 2000, generation over all state paths): the
    state posteriors of every feature of the completed trajectory ``current (N, T, D)``, then the
    posterior-weighted solve with the ``observed`` statics of ``x`` fixed."""
    full = jnp.broadcast_to(jnp.asarray(mask, bool)[..., None], x.shape)
    gamma = _feature_posteriors(initial_probs, log_sigma, a, mu, current, mask, full, lengths, order)
    return _batch_trajectory(gamma, mu, log_sigma, jnp.where(observed, x, current), observed, lengths, order)


@partial(jit, static_argnames="order")
def impute_std(initial_probs, log_sigma, a, mu, x, mask, observed, lengths, *, order: int):
    """Posterior standard deviations ``(N, T, D)`` of the imputation of a padded static batch ``x (N, T, D)``
    (model coordinates; 0 at observed entries and padding), under per-sequence ``a (N, Q, Q)`` and
    ``mu (N, Q, K D)``.

    ``order > 0`` (:func:`impute_trajectory`): the square root of ``diag(A_hh^{-1})``, ``A_hh`` the
    banded precision of the hidden statics given the observed ones
    (:func:`posehmm.hmm.trajectory.inverse_diagonal`). ``order == 0`` (the posterior-mean imputation):
    the per-frame mixture's ``sqrt(sum_q gamma_q (sigma_q^2 + mu_q^2) - mean^2)``, computed as
    ``sum_q gamma_q (sigma_q^2 + (mu_q - mean)^2)`` (no cancellation).
    """
    if order == 0:
        gamma = _posteriors(initial_probs, log_sigma, a, mu, x, mask, observed)      # (N, T, Q)
        mean = jnp.einsum("ntq,nqd->ntd", gamma, mu)
        dev = mu[:, None, :, :] - mean[:, :, None, :]                                 # (N, T, Q, D)
        var = gamma @ jnp.exp(2.0 * log_sigma) + jnp.einsum("ntq,ntqd->ntd", gamma, dev * dev)
        return jnp.where(observed, 0.0, jnp.sqrt(var))
    gamma = _feature_posteriors(initial_probs, log_sigma, a, mu, x, mask, observed, lengths, order)
    chol, _ = _posterior_factor(gamma, mu, log_sigma, x, observed, lengths, order)
    nb = tr.bandwidth(windows_of(order))
    hidden, _ = _conditioning(x, observed, lengths, nb)
    var = jnp.transpose(tr.inverse_diagonal(chol), (1, 0, 2))
    return jnp.where(hidden[:, nb: hidden.shape[1] - nb] > 0, jnp.sqrt(var), 0.0)


@partial(jit, static_argnames=("order", "num_draws"))
def _trajectory_posterior(key, initial_probs, log_sigma, a, mu, x, mask, observed, lengths, scale, *, order: int,
                          num_draws: int):
    gamma = _feature_posteriors(initial_probs, log_sigma, a, mu, x, mask, observed, lengths, order)
    chol, z = _posterior_factor(gamma, mu, log_sigma, x, observed, lengths, order)     # (T, B + 1, N, D), (T, N, D)
    nb = tr.bandwidth(windows_of(order))
    hidden, _ = _conditioning(x, observed, lengths, nb)
    hidden = jnp.transpose(hidden[:, nb: hidden.shape[1] - nb], (1, 0, 2))            # (T, N, D)
    mean = tr.solve_upper(chol, z)
    std = jnp.where(hidden > 0, jnp.sqrt(scale * tr.inverse_diagonal(chol)), 0.0)

    def one(k):        # L^{-T} eps ~ N(0, A_hh^{-1}); the fixed rows are identity rows, so they stay at 0
        eps = jax.random.normal(k, z.shape, z.dtype) * hidden
        return mean + jnp.sqrt(scale) * tr.solve_upper(chol, eps)

    draws = jax.vmap(one)(jax.random.split(key, num_draws)) if num_draws else jnp.zeros((0,) + mean.shape, mean.dtype)
    return jnp.transpose(mean, (1, 0, 2)), jnp.transpose(std, (1, 0, 2)), jnp.transpose(draws, (0, 2, 1, 3))


def trajectory_posterior(key, initial_probs, log_sigma, a, mu, x, mask, observed, lengths, *, order: int,
                         num_draws: int = 0, scale=None):
    """``(mean (N, T, D), std (N, T, D), draws (S, N, T, D))`` of the imputation of a padded static batch in one
    program (one set of state posteriors, one factorisation): :func:`impute_trajectory`'s mean (every channel
    solved), :func:`impute_std` times ``sqrt(scale)`` and :func:`imputation_draws` (``order > 0`` only)."""
    if order == 0:
        raise ValueError("trajectory_posterior needs dynamic features (order > 0)")
    scale = jnp.ones(x.shape[-1], x.dtype) if scale is None else jnp.asarray(scale, x.dtype)
    out = _trajectory_posterior(key, initial_probs, log_sigma, a, mu, x, mask, observed, jnp.asarray(lengths), scale,
                                order=order, num_draws=int(num_draws))
    return tuple(np.asarray(v) for v in out)


def imputation_draws(key, initial_probs, log_sigma, a, mu, x, mask, observed, lengths, *, order: int,
                     num_draws: int, scale=None) -> np.ndarray:
    """``(S, N, T, D)`` draws of the missing entries of a padded static batch ``x (N, T, D)`` (model
    coordinates; observed entries as given, padding 0), under per-sequence ``a (N, Q, Q)``, ``mu (N, Q, K D)``.

    ``order > 0``: draws from the Gaussian of :func:`impute_trajectory`'s solve, ``N(mean, scale * A_hh^{-1})``
    given the state posteriors of the observed features: smooth, correlated across frames (``scale``
    ``(D,)``, the trajectory covariance's fitted scale, default 1). ``order == 0``: the posterior mean plus
    independent per-frame noise of :func:`impute_std`'s standard deviation (the mixture's moments).
    Draw ``s`` uses ``split(key, S)[s]``.
    """
    num_draws = int(num_draws)
    if order == 0:
        from .batch import impute

        mean = np.asarray(impute(initial_probs, log_sigma, a, mu, x, mask, observed))
        std = np.asarray(impute_std(initial_probs, log_sigma, a, mu, x, mask, observed, lengths, order=0))
        eps = np.stack([np.asarray(jax.random.normal(k, mean.shape, mean.dtype))
                        for k in jax.random.split(key, num_draws)])
        return mean[None] + std[None] * eps
    return trajectory_posterior(key, initial_probs, log_sigma, a, mu, x, mask, observed, lengths, order=order,
                                num_draws=num_draws, scale=scale)[2]


def restored_draws(key, b, theta, off, xs, obs, single: bool, initial_probs, log_sigma, *, order, num_draws: int,
                   transform, scale=None):
    """:func:`imputation_draws` of a model's static batch ``b`` under ``theta`` with per-take offsets ``off (N, D)``,
    back in the data's coordinates (:func:`~posehmm.models.batch.restore`): ``[draw][sequence]`` lists of
    ``(T_n, D)`` arrays transposed to ``[sequence][draw]`` (just ``[draw]`` when ``single``)."""
    from .._random import as_key
    from .batch import restore

    xb = b.x - jnp.asarray(off[:, None, :], b.x.dtype)
    d = imputation_draws(as_key(key), initial_probs, log_sigma, theta.transition_matrix, theta.means, xb, b.mask,
                         b.observed, b.lengths, order=order, num_draws=num_draws, scale=scale)
    rec = [restore(np.asarray(ds) + off[:, None, :], b, transform, xs, obs) for ds in d]
    per_seq = [[r[i] for r in rec] for i in range(len(xs))]
    return per_seq[0] if single else per_seq


def restore_std(std, batch) -> list[np.ndarray]:
    """:func:`impute_std`'s ``(N, T, D)`` back in the data's coordinates: one ``(T_n, D)`` NumPy array per
    sequence, times the per-sequence transform's scale (:mod:`posehmm.transform`) when there is one."""
    std = np.asarray(std, np.float64)
    out = [std[i, : int(t)] for i, t in enumerate(batch.lengths)]
    if batch.offsets is None:
        return out
    return [s * np.asarray(off.scale, np.float64) for s, off in zip(out, batch.offsets)]


@partial(jit, static_argnames=("order", "num_timesteps"))
def sample_trajectories(key, states, mu, log_sigma, first, *, order: int, num_timesteps: int):
    """Static trajectories ``(N, T, D)`` along sampled state paths ``states (N, T)`` under per-sequence
    means ``mu (N, Q, K D)``: each the trajectory mean plus a draw from its covariance, sequence
    ``n`` keyed by ``fold_in(key, first + n)`` (so a slice of a request draws what the whole would)."""
    n = states.shape[0]
    keys = jax.vmap(lambda i: jax.random.fold_in(key, first + i))(jnp.arange(n))
    return _path_trajectories(keys, states, mu, log_sigma, jnp.full((n,), num_timesteps), order)
