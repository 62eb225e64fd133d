"""Dynamic features and maximum-likelihood trajectories (HMM-based speech synthesis, Tokuda et al. 2000).

Each frame's observation is the static vector with its dynamic features, ``o = W c``: window ``j``
(odd length ``2 h_j + 1``, centred) maps the static trajectory ``c (T,)`` of one channel to
``(W_j c)_t = sum_a w_j[a + h_j] c_{t+a}``. Given per-frame Gaussian precisions ``p_j (T,)`` and
means ``m_j (T,)`` of every window's feature (e.g. posterior-weighted state parameters), the most
likely static trajectory solves ``A c = b`` with ``A = sum_j W_j^T P_j W_j`` and
``b = sum_j W_j^T P_j m_j``: a symmetric banded system (half-bandwidth ``B = 2 max h_j``), solved here
by a banded Cholesky factorisation in one ``lax.scan`` over frames (``O(T B^2)``). Entries of ``c``
that are observed are fixed: their rows and columns leave the system and enter the right-hand side,
so they come back exactly. ``A^{-1}`` is the trajectory's covariance: :func:`sample_trajectory` draws
smooth, correlated deviations from it instead of white noise.

Everything here is one channel of one sequence; ``jax.vmap`` over channels and sequences. A window
reaching outside the sequence or over a missing static frame makes that dynamic feature missing
(:func:`window_valid`): its precision is zero.

Band storage: ``band[t, k] = A[t, t - k]`` for ``k = 0..B`` (zero where ``t - k < 0``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

__all__ = ["DELTA_WINDOWS", "Windows", "Trajectory", "delta_windows", "bandwidth", "window_valid",
           "dynamic_features", "band_system", "condition_on_observed", "banded_cholesky", "solve_lower",
           "solve_upper", "ml_trajectory", "sample_trajectory", "band_matvec"]

Windows = tuple[tuple[float, ...], ...]
"""Regression windows, static first: each an odd-length tuple of coefficients centred on the frame."""

DELTA_WINDOWS: Windows = ((1.0,), (-0.5, 0.0, 0.5), (1.0, -2.0, 1.0))
"""HTS's default windows: static, delta ``(c_{t+1} - c_{t-1}) / 2`` and delta-delta ``c_{t-1} - 2 c_t + c_{t+1}``."""


def delta_windows(order: int = 2) -> Windows:
    """The static window and HTS's first ``order`` dynamic windows (``order`` in 0, 1, 2)."""
    if order not in (0, 1, 2):
        raise ValueError(f"order must be 0, 1 or 2, got {order}")
    return DELTA_WINDOWS[: order + 1]


def _half(w) -> int:
    if len(w) % 2 != 1:
        raise ValueError(f"a regression window has odd length, got {len(w)}")
    return len(w) // 2


def bandwidth(windows: Windows) -> int:
    """Half-bandwidth ``B`` of ``A = sum_j W_j^T P_j W_j``."""
    return 2 * max(_half(w) for w in windows)


def _shift(v, a: int):
    """``out[t] = v[t - a]`` (zero where ``t - a`` is outside ``v``)."""
    t = v.shape[0]
    if a == 0:
        return v
    if abs(a) >= t:
        return jnp.zeros_like(v)
    if a > 0:
        return jnp.concatenate([jnp.zeros((a,), v.dtype), v[: t - a]])
    return jnp.concatenate([v[-a:], jnp.zeros((-a,), v.dtype)])


def window_valid(observed, windows: Windows):
    """``(K, T)`` bool: window ``j``'s feature at frame ``t`` exists, i.e. every static frame it
    touches (nonzero coefficient) lies inside the sequence and is ``observed`` (``(T,)`` bool)."""
    observed = jnp.asarray(observed, bool)
    rows = []
    for w in windows:
        h = _half(w)
        ok = jnp.ones_like(observed)
        for i, coef in enumerate(w):
            if coef != 0.0:
                ok = ok & _shift(observed.astype(jnp.int8), -(i - h)).astype(bool)
        rows.append(ok)
    return jnp.stack(rows)


def dynamic_features(c, windows: Windows):
    """``(K, T)``: ``(W_j c)_t`` for every window (zero-padded at the ends; see :func:`window_valid`)."""
    c = jnp.asarray(c)
    out = []
    for w in windows:
        h = _half(w)
        f = jnp.zeros_like(c)
        for i, coef in enumerate(w):
            if coef != 0.0:
                f = f + coef * _shift(c, -(i - h))
        out.append(f)
    return jnp.stack(out)


def band_system(precisions, means, windows: Windows):
    """``(band (T, B + 1), b (T,))`` of the normal equations for per-window ``precisions`` and
    ``means`` ``(K, T)`` (a zero precision drops that feature)."""
    precisions, means = jnp.asarray(precisions), jnp.asarray(means)
    t_len = precisions.shape[1]
    nb = bandwidth(windows)
    dtype = jnp.result_type(precisions, means)
    band = [jnp.zeros((t_len,), dtype) for _ in range(nb + 1)]
    b = jnp.zeros((t_len,), dtype)
    for j, w in enumerate(windows):
        h = _half(w)
        p, pm = precisions[j], precisions[j] * means[j]
        for ia, wa in enumerate(w):            # offset a = ia - h: frame u = t - a contributes to row t
            if wa == 0.0:
                continue
            a = ia - h
            p_at = _shift(p, a)                # p[t - a]
            b = b + wa * _shift(pm, a)
            for k in range(nb + 1):            # column t - k, offset a - k within the window
                ib = a - k + h
                if 0 <= ib < len(w) and w[ib] != 0.0:
                    band[k] = band[k] + wa * w[ib] * p_at
    band = jnp.stack(band, axis=1)
    rows = jnp.arange(t_len)[:, None]
    return jnp.where(rows - jnp.arange(nb + 1)[None, :] >= 0, band, 0.0), b


def band_matvec(band, v):
    """``A v`` for the symmetric banded ``A`` in ``band (T, B + 1)``."""
    out = band[:, 0] * v
    for k in range(1, band.shape[1]):
        out = out + band[:, k] * _shift(v, k) + _shift(band[:, k] * v, -k)
        # lower part: A[t, t-k] v[t-k];  upper part: A[t, t+k] v[t+k] = band[t+k, k] v[t+k]
    return out


def condition_on_observed(band, b, observed, values):
    """The system of the hidden entries with ``observed`` (``(T,)`` bool) entries fixed at ``values``:
    their rows and columns become identity rows with right-hand side ``values``."""
    observed = jnp.asarray(observed, bool)
    fixed = jnp.where(observed, values, 0.0)
    hidden = (~observed).astype(band.dtype)
    b = jnp.where(observed, fixed, b - band_matvec(band, fixed))
    nb = band.shape[1]
    cols = [band[:, 0] * hidden + observed.astype(band.dtype)]
    for k in range(1, nb):
        cols.append(band[:, k] * hidden * _shift(hidden, k))
    return jnp.stack(cols, axis=1), b


def banded_cholesky(band):
    """Lower factor ``L`` of ``A = L L^T`` in the same storage (``L[t, t - k] = out[t, k]``)."""
    t_len, nb1 = band.shape
    nb = nb1 - 1
    dtype = band.dtype
    if nb == 0:
        return jnp.sqrt(band)
    init = jnp.zeros((nb, nb1), dtype).at[:, 0].set(1.0)    # rows t-1..t-B (before the start: identity)

    def row(prev, a_row):
        # prev[i] is row t-1-i of L. New row: L[t, t-k] for k = B..1, then the diagonal.
        new = jnp.zeros((nb1,), dtype)
        for k in range(nb, 0, -1):
            r = prev[k - 1]                                 # row t-k
            s = a_row[k]
            for m in range(k + 1, nb + 1):                  # sum_m L[t, t-m] L[t-k, t-m]
                s = s - new[m] * r[m - k]
            new = new.at[k].set(s / r[0])
        d = a_row[0] - jnp.sum(new[1:] ** 2)
        new = new.at[0].set(jnp.sqrt(d))
        return jnp.concatenate([new[None], prev[:-1]], axis=0), new

    _, rows = lax.scan(row, init, band)
    return rows


def solve_lower(chol, b):
    """``z`` with ``L z = b``."""
    nb = chol.shape[1] - 1

    def step(prev, xs):
        l_row, bt = xs
        s = bt - jnp.sum(l_row[1:] * prev) if nb else bt
        z = s / l_row[0]
        return (jnp.concatenate([z[None], prev[:-1]]) if nb else prev), z

    _, z = lax.scan(step, jnp.zeros((nb,), chol.dtype), (chol, b))
    return z


def solve_upper(chol, z):
    """``c`` with ``L^T c = z``: ``c[t] = (z[t] - sum_k L[t+k, t] c[t+k]) / L[t, t]``."""
    nb = chol.shape[1] - 1
    if nb == 0:
        return z / chol[:, 0]
    # column t of L below the diagonal: L[t+k, t] = chol[t+k, k]
    below = jnp.stack([_shift(chol[:, k], -k) for k in range(1, nb + 1)], axis=1)     # (T, B)

    def step(nxt, xs):
        diag, col, zt = xs
        c = (zt - jnp.sum(col * nxt)) / diag
        return jnp.concatenate([c[None], nxt[:-1]]), c

    _, c = lax.scan(step, jnp.zeros((nb,), chol.dtype), (chol[:, 0], below, z), reverse=True)
    return c


class Trajectory(NamedTuple):
    """The most likely static trajectory ``mean (T,)`` and the Cholesky factor ``chol (T, B + 1)``
    of its precision (the inverse covariance), for :func:`sample_trajectory`."""

    mean: jax.Array
    chol: jax.Array


def ml_trajectory(precisions, means, windows: Windows, observed=None, values=None) -> Trajectory:
    """The maximum-likelihood static trajectory of one channel.

    Args:
        precisions, means: ``(K, T)`` per-window feature precisions and means (zero precision: no
            such feature at that frame; use :func:`window_valid`).
        windows: the regression windows (static first).
        observed: optional ``(T,)`` bool, entries fixed at ``values`` ``(T,)`` (returned exactly).
    """
    band, b = band_system(precisions, means, windows)
    if observed is not None:
        band, b = condition_on_observed(band, b, observed, values)
    chol = banded_cholesky(band)
    return Trajectory(solve_upper(chol, solve_lower(chol, b)), chol)


def sample_trajectory(key, traj: Trajectory, observed=None):
    """A draw from ``N(traj.mean, A^{-1})``; ``observed`` entries (if given) stay at the mean."""
    z = jax.random.normal(key, traj.mean.shape, traj.mean.dtype)
    if observed is not None:
        z = jnp.where(jnp.asarray(observed, bool), 0.0, z)
    return traj.mean + solve_upper(traj.chol, z)
