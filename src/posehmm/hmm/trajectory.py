"""Dynamic features and maximum-likelihood trajectories (HMM-based speech synthesis, Tokuda et al. 2000).

Each frame's observation is the static vector with its dynamic features, ``o = W c``: window ``j``
(odd length ``2 h_j + 1``, centred) maps the static trajectory ``c (T,)`` of one channel to
``(W_j c)_t = sum_a w_j[a + h_j] c_{t+a}``. Given per-frame Gaussian precisions ``p_j (T,)`` and
means ``m_j (T,)`` of every window's feature (e.g. posterior-weighted state parameters), the most
likely static trajectory solves ``A c = b`` with ``A = sum_j W_j^T P_j W_j`` and
``b = sum_j W_j^T P_j m_j``: a symmetric banded system (half-bandwidth ``B = 2 max h_j``), solved here
by a banded Cholesky factorisation fused with the forward substitution in one ``lax.scan`` over
frames, then one reverse scan (``O(T B^2)``). Entries of ``c`` that are observed are fixed: their rows
and columns leave the system and enter the right-hand side, so they come back exactly. ``A^{-1}`` is
the trajectory's covariance: :func:`sample_trajectory` draws smooth, correlated deviations from it
instead of white noise, and :func:`inverse_diagonal` gives its diagonal (the posterior variances,
Takahashi's recursion on the factor).

Layout: time is the leading axis (of ``c``, ``b``, the band and the factor; the second of per-window
``(K, T, ...)`` arrays) and any trailing axes are independent channels solved together, so every
step of a scan works on whole ``(...)`` vectors: one channel is ``(T,)``, a batch of ``N`` sequences
of ``D`` channels ``(T, N, D)`` (``jax.vmap`` over channels works too, but runs a scan step per
channel slice). :func:`local_system` and :func:`factor_system` take their inputs with time along
any axis (e.g. a batch's own ``(N, T, D)``), so the conditioned band is built in a few passes over
shifted views and never transposed; the factor comes back time-major.

A window reaching outside the sequence or over a missing static frame makes that dynamic feature
missing (:func:`window_valid`): its precision is zero.

Band storage: ``band[t, k] = A[t, t - k]`` for ``k = 0..B`` (zero where ``t - k < 0``), shape
``(T, B + 1, ...)``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

__all__ = ["DELTA_WINDOWS", "Windows", "Trajectory", "delta_windows", "bandwidth", "window_valid",
           "dynamic_features", "band_system", "normal_equations", "condition_on_observed", "banded_cholesky",
           "cholesky_solve_lower", "pad_time", "local_system", "factor_system", "conditioned_factor", "solve_lower",
           "solve_upper", "ml_trajectory", "sample_trajectory", "inverse_diagonal", "band_matvec"]

Windows = tuple[tuple[float, ...], ...]
"""Regression windows, static first: each an odd-length tuple of coefficients centred on the frame."""

DELTA_WINDOWS: Windows = ((1.0,), (-0.5, 0.0, 0.5), (1.0, -2.0, 1.0))
"""HTS's default windows: static, delta ``(c_{t+1} - c_{t-1}) / 2`` and delta-delta ``c_{t-1} - 2 c_t + c_{t+1}``."""


def delta_windows(order=2) -> Windows:
    """The static window and HTS's first ``order`` dynamic windows (``order`` in 0, 1, 2), or, when
    ``order`` is a tuple of dynamic windows (each an odd-length tuple of floats), the static window
    followed by those."""
    if isinstance(order, tuple):
        for w in order:
            _half(w)
        return ((1.0,),) + tuple(tuple(float(v) for v in w) for w in order)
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


def _shift(v, a: int, axis: int = 0):
    """``out[t] = v[t - a]`` along ``axis`` (zero where ``t - a`` is outside ``v``)."""
    t = v.shape[axis]
    if a == 0:
        return v
    if abs(a) >= t:
        return jnp.zeros_like(v)
    pad = list(v.shape)
    pad[axis] = abs(a)
    zeros = jnp.zeros(pad, v.dtype)
    if a > 0:
        return jnp.concatenate([zeros, lax.slice_in_dim(v, 0, t - a, axis=axis)], axis=axis)
    return jnp.concatenate([lax.slice_in_dim(v, -a, t, axis=axis), zeros], axis=axis)


def window_valid(observed, windows: Windows, axis: int = 0):
    """``(K,) + observed.shape`` bool: window ``j``'s feature at frame ``t`` (along ``axis``) exists,
    i.e. every static frame it touches (nonzero coefficient) lies inside the sequence and is
    ``observed`` (bool, e.g. ``(T,)``)."""
    observed = jnp.asarray(observed, bool)
    rows = []
    for w in windows:
        h = _half(w)
        ok = jnp.ones_like(observed)
        for i, coef in enumerate(w):
            if coef != 0.0:
                ok = ok & _shift(observed, -(i - h), axis)
        rows.append(ok)
    return jnp.stack(rows)


def dynamic_features(c, windows: Windows, axis: int = 0):
    """``(K,) + c.shape``: ``(W_j c)_t`` along ``axis`` for every window (zero-padded at the ends; see
    :func:`window_valid`)."""
    c = jnp.asarray(c)
    out = []
    for w in windows:
        h = _half(w)
        f = jnp.zeros_like(c)
        for i, coef in enumerate(w):
            if coef != 0.0:
                f = f + coef * _shift(c, -(i - h), axis)
        out.append(f)
    return jnp.stack(out)


def normal_equations(precisions, weighted_means, windows: Windows):
    """:func:`band_system` from ``precisions`` and ``weighted_means = precisions * means``, both
    ``(K, T, ...)``: ``(band (T, B + 1, ...), b (T, ...))``."""
    precisions, weighted_means = jnp.asarray(precisions), jnp.asarray(weighted_means)
    t_len = precisions.shape[1]
    nb = bandwidth(windows)
    dtype = jnp.result_type(precisions, weighted_means)
    rest = precisions.shape[2:]
    band = [jnp.zeros((t_len,) + rest, dtype) for _ in range(nb + 1)]
    b = jnp.zeros((t_len,) + rest, dtype)
    for j, w in enumerate(windows):
        h = _half(w)
        p, pm = precisions[j], weighted_means[j]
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
    band = [jnp.where((jnp.arange(t_len) >= k).reshape((t_len,) + (1,) * len(rest)), col, 0.0)
            if k else col for k, col in enumerate(band)]
    return jnp.stack(band, axis=1), b


def band_system(precisions, means, windows: Windows):
    """``(band (T, B + 1, ...), b (T, ...))`` of the normal equations for per-window ``precisions``
    and ``means`` ``(K, T, ...)`` (a zero precision drops that feature)."""
    precisions = jnp.asarray(precisions)
    return normal_equations(precisions, precisions * jnp.asarray(means), windows)


def band_matvec(band, v):
    """``A v`` for the symmetric banded ``A`` in ``band (T, B + 1, ...)``, ``v (T, ...)``."""
    out = band[:, 0] * v
    for k in range(1, band.shape[1]):
        out = out + band[:, k] * _shift(v, k) + _shift(band[:, k] * v, -k)
        # lower part: A[t, t-k] v[t-k];  upper part: A[t, t+k] v[t+k] = band[t+k, k] v[t+k]
    return out


def condition_on_observed(band, b, observed, values):
    """The system of the hidden entries with ``observed`` (``(T, ...)`` bool) entries fixed at ``values``:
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


def _chol_init(nb: int, batch, dtype):
    """The factor scan's carry before frame 0: identity rows and zero ``z`` (see :func:`_chol_step`)."""
    one, zero = jnp.ones(batch, dtype), jnp.zeros(batch, dtype)
    return tuple((one,) + (zero,) * (nb - k) for k in range(1, nb + 1)), (zero,) * nb


def _chol_step(rows, zs, a_row, bt):
    """One row of the banded Cholesky and of the forward substitution.

    ``rows[k - 1] = (L[t-k, t-k], ..., L[t-k, t-B])`` (the ``B - k + 1`` entries row ``t`` needs) and
    ``zs[k - 1] = z[t-k]``; ``a_row`` the ``B + 1`` entries ``A[t, t-k]``, ``bt`` the right-hand side (or
    None). Returns the next ``(rows, zs)``, row ``t`` of ``L`` (a list) and ``z[t]`` (None without ``bt``).
    """
    nb = len(rows)
    new = [None] * (nb + 1)
    for k in range(nb, 0, -1):             # L[t, t-k] = (A[t, t-k] - sum_m L[t, t-m] L[t-k, t-m]) / L[t-k, t-k]
        r = rows[k - 1]
        s = a_row[k]
        for m in range(k + 1, nb + 1):
            s = s - new[m] * r[m - k]
        new[k] = s / r[0]
    d = a_row[0]
    for k in range(1, nb + 1):
        d = d - new[k] * new[k]
    new[0] = jnp.sqrt(d)
    rows = (tuple(new[:nb]),) + tuple(r[: nb - k] for k, r in enumerate(rows[:-1], start=1))
    if bt is None:
        return rows, zs, new, None
    s = bt
    for k in range(1, nb + 1):
        s = s - new[k] * zs[k - 1]
    z = s / new[0]
    return rows, (z,) + zs[:-1], new, z


def _factor(cols, b=None, axis: int = 0, unroll: int = 1):
    """Banded Cholesky of the band given as its ``B + 1`` columns ``cols[k][t] = A[t, t - k]`` (arrays
    with time along ``axis``) and (when ``b`` of the same shape is given) ``z = L^{-1} b``, in one
    forward scan; ``(chol (T, B + 1, *batch), z (T, *batch))`` time-major (``z`` None without ``b``)."""
    nb = len(cols) - 1
    t_len = cols[0].shape[axis]

    def at(v, t):
        return lax.dynamic_index_in_dim(v, t, axis, keepdims=False)

    if nb == 0:
        chol = jnp.sqrt(jnp.moveaxis(cols[0], axis, 0))[:, None]
        return chol, None if b is None else jnp.moveaxis(b, axis, 0) / chol[:, 0]
    batch = cols[0].shape[:axis] + cols[0].shape[axis + 1:]

    def step(carry, t):
        bt = None if b is None else at(b, t)
        rows, zs, new, z = _chol_step(*carry, [at(c, t) for c in cols], bt)
        return (rows, zs), (jnp.stack(new) if z is None else (jnp.stack(new), z))

    _, out = lax.scan(step, _chol_init(nb, batch, cols[0].dtype), jnp.arange(t_len), unroll=unroll)
    return (out, None) if b is None else out


def _local_terms(windows: Windows):
    """Static coefficients of one row of the normal equations from the frames around it.

    With ``u = t + a`` (``a`` in ``-H..H``, ``H`` the largest half-width): ``A[t, t - k]`` (``low[k]``,
    ``k = 0..B``), ``A[t, t + k]`` (``up[k - 1]``, ``k = 1..B``) and ``b[t]`` (``rhs``) as lists of
    ``(j, a, coef)`` meaning ``coef * p_j[t + a]`` (``pm_j`` for ``rhs``), from
    ``A[r, s] = sum_j sum_u p_j[u] W_j[u, r] W_j[u, s]`` with ``W_j[u, s] = w_j[s - u + h_j]``.
    """
    nb = bandwidth(windows)
    hmax = nb // 2

    def coef(w, i):
        return w[i] if 0 <= i < len(w) else 0.0

    def entry(k):                               # A[t, t + k] for k in -B..B
        terms = []
        for j, w in enumerate(windows):
            h = _half(w)
            for a in range(-hmax, hmax + 1):
                c = coef(w, h - a) * coef(w, h - a + k)
                if c != 0.0:
                    terms.append((j, a, c))
        return terms

    rhs = [(j, a, coef(w, _half(w) - a)) for j, w in enumerate(windows) for a in range(-hmax, hmax + 1)
           if coef(w, _half(w) - a) != 0.0]
    return [entry(-k) for k in range(nb + 1)], [entry(k) for k in range(1, nb + 1)], rhs


def pad_time(v, before: int, after: int, axis: int = 0):
    """``v`` with ``before`` and ``after`` zero frames added along ``axis`` (the inputs of :func:`local_system`)."""
    pads = [(0, 0)] * v.ndim
    pads[axis] = (before, after)
    return jnp.pad(v, pads)


def local_system(precisions, weighted_means, windows: Windows, hidden, fixed, axis: int = 0):
    """The conditioned normal equations as ``(cols, b)``: the ``B + 1`` band columns
    ``cols[k][t] = A[t, t - k]`` and the right-hand side, each of shape ``(..., T, ...)`` (time along
    ``axis``), from inputs padded in time, so that every output is one pass over shifted views.

    Args:
        precisions, weighted_means: ``K`` arrays each (window ``j``'s precision and precision-weighted
            mean ``p_j m_j``), padded by ``H = B / 2`` frames at both ends along ``axis``; zero outside
            the sequence and where the feature is missing.
        hidden: 1.0 where solved for, 0.0 where fixed; ``fixed``: the fixed values (0 where hidden);
            both padded by ``B`` frames at both ends (zero there).

    Fixed entries get identity rows with right-hand side their value; the rest
    ``b - A x_fixed`` (as :func:`condition_on_observed`).
    """
    nb = bandwidth(windows)
    hmax = nb // 2
    t_len = hidden.shape[axis] - 2 * nb
    low, up, rhs = _local_terms(windows)

    def view(v, pad, a):
        return lax.slice_in_dim(v, pad + a, pad + a + t_len, axis=axis)

    def comb(terms, src):
        out = None
        for j, a, c in terms:
            v = c * view(src[j], hmax, a)
            out = v if out is None else out + v
        return jnp.zeros_like(view(hidden, nb, 0)) if out is None else out

    a_low = [comb(terms, precisions) for terms in low]
    a_up = [comb(terms, precisions) for terms in up]
    h0 = view(hidden, nb, 0)
    cols = [a_low[0] * h0 + (1.0 - h0)] + [a_low[k] * h0 * view(hidden, nb, -k) for k in range(1, nb + 1)]
    r = comb(rhs, weighted_means)
    for k in range(1, nb + 1):
        r = r - a_low[k] * view(fixed, nb, -k) - a_up[k - 1] * view(fixed, nb, k)
    return cols, jnp.where(h0 > 0, r, view(fixed, nb, 0))


def factor_system(cols, b, axis: int = 0, *, unroll: int = 4):
    """``(chol (T, B + 1, *batch), z (T, *batch))``: the banded Cholesky factor and ``z = L^{-1} b`` of the
    band given as columns (:func:`local_system`; time along ``axis``), in one forward scan, time-major."""
    return _factor(cols, b, axis, unroll)


def conditioned_factor(precisions, weighted_means, windows: Windows, observed=None, values=None):
    """``(chol (T, B + 1, ...), z (T, ...))``: the banded Cholesky factor ``L`` and ``z = L^{-1} b`` of the
    normal equations of ``precisions`` and ``weighted_means = precisions * means`` (both ``(K, T, ...)``),
    conditioned on ``observed`` (``(T, ...)`` bool, or None) entries fixed at ``values``.

    The same as :func:`normal_equations`, :func:`condition_on_observed` and :func:`cholesky_solve_lower`,
    fused (:func:`local_system`, :func:`factor_system`); the mean is then ``solve_upper(chol, z)``.
    """
    p, pm = jnp.asarray(precisions), jnp.asarray(weighted_means)
    dtype = jnp.result_type(p, pm)
    t_len, batch = p.shape[1], p.shape[2:]
    nb = bandwidth(windows)
    if observed is None:
        hidden = jnp.ones((t_len,) + batch, dtype)
        fixed = jnp.zeros((t_len,) + batch, dtype)
    else:
        observed = jnp.asarray(observed, bool)
        hidden = (~observed).astype(dtype)
        fixed = jnp.where(observed, values, 0.0).astype(dtype)
    pp = [pad_time(v.astype(dtype), nb // 2, nb // 2) for v in p]
    ppm = [pad_time(v.astype(dtype), nb // 2, nb // 2) for v in pm]
    cols, b = local_system(pp, ppm, windows, pad_time(hidden, nb, nb), pad_time(fixed, nb, nb))
    return factor_system(cols, b)


def banded_cholesky(band):
    """Lower factor ``L`` of ``A = L L^T`` in the same storage (``L[t, t - k] = out[t, k]``), ``(T, B + 1, ...)``."""
    return _factor([band[:, k] for k in range(band.shape[1])])[0]


def cholesky_solve_lower(band, b):
    """``(L, z)``: the factor of :func:`banded_cholesky` and ``z = L^{-1} b`` (``b (T, ...)``), in one scan."""
    return _factor([band[:, k] for k in range(band.shape[1])], b)


def solve_lower(chol, b):
    """``z`` with ``L z = b`` (``b (T, ...)``)."""
    nb = chol.shape[1] - 1
    if nb == 0:
        return b / chol[:, 0]

    def step(zs, xs):
        l_row, bt = xs
        s = bt
        for k in range(1, nb + 1):
            s = s - l_row[k] * zs[k - 1]
        z = s / l_row[0]
        return (z,) + zs[:-1], z

    _, z = lax.scan(step, (jnp.zeros(b.shape[1:], chol.dtype),) * nb, (chol, b))
    return z


def solve_upper(chol, z, *, unroll: int = 4):
    """``c`` with ``L^T c = z`` (``z (T, ...)``): ``c[t] = (z[t] - sum_k L[t+k, t] c[t+k]) / L[t, t]``, in
    one reverse scan over the rows of ``L`` (each row's products go to the pending sums of the
    frames before it)."""
    nb = chol.shape[1] - 1
    if nb == 0:
        return z / chol[:, 0]

    def step(acc, xs):
        # acc[i] = sum over the rows done so far of L[s, t-1-i] c[s]
        l_row, zt = xs
        c = (zt - acc[0]) / l_row[0]
        return tuple(acc[k] + l_row[k] * c for k in range(1, nb)) + (l_row[nb] * c,), c

    _, c = lax.scan(step, (jnp.zeros(z.shape[1:], chol.dtype),) * nb, (chol, z), reverse=True, unroll=unroll)
    return c


def inverse_diagonal(chol):
    """``diag(A^{-1})`` ``(T, ...)`` from the banded factor ``chol (T, B + 1, ...)`` of ``A = L L^T``.

    Takahashi's recursion in one reverse scan (``O(T B^2)``): with ``S = A^{-1}``, ``L^T S = L^{-1}``
    gives, for ``j`` in ``i + 1 .. i + B``, ``S[i, j] = -sum_k L[k, i] S[k, j] / L[i, i]`` and
    ``S[i, i] = (1 / L[i, i] - sum_k L[k, i] S[k, i]) / L[i, i]`` (``k`` in ``i + 1 .. i + B``), so
    only the ``B x B`` window of ``S`` below frame ``i`` is carried.
    """
    nb = chol.shape[1] - 1
    if nb == 0:
        return 1.0 / chol[:, 0] ** 2
    below = jnp.stack([_shift(chol[:, a], -a) for a in range(1, nb + 1)], axis=1)   # L[t+a, t], (T, B, ...)
    zero = jnp.zeros(chol.shape[2:], chol.dtype)

    def step(win, xs):
        # win[a][b] = S[i+1+a, i+1+b] (a, b = 0..B-1)
        diag, col = xs
        inv = 1.0 / diag
        off = []
        for j in range(nb):                     # S[i, i+1+j]
            s = col[0] * win[0][j]
            for a in range(1, nb):
                s = s + col[a] * win[a][j]
            off.append(-s * inv)
        s = col[0] * off[0]
        for a in range(1, nb):
            s = s + col[a] * off[a]
        sii = (inv - s) * inv
        head = (sii,) + tuple(off[: nb - 1])
        win = (head,) + tuple((off[a],) + tuple(win[a][: nb - 1]) for a in range(nb - 1))
        return win, sii

    win0 = tuple((zero,) * nb for _ in range(nb))
    _, var = lax.scan(step, win0, (chol[:, 0], below), reverse=True)
    return var


class Trajectory(NamedTuple):
    """The most likely static trajectory ``mean (T, ...)`` and the Cholesky factor ``chol (T, B + 1, ...)``
    of its precision (the inverse covariance), for :func:`sample_trajectory` and :func:`inverse_diagonal`."""

    mean: jax.Array
    chol: jax.Array


def ml_trajectory(precisions, means, windows: Windows, observed=None, values=None) -> Trajectory:
    """The maximum-likelihood static trajectory of every channel.

    Args:
        precisions, means: ``(K, T, ...)`` per-window feature precisions and means (zero precision: no
            such feature at that frame; use :func:`window_valid`).
        windows: the regression windows (static first).
        observed: optional ``(T, ...)`` bool, entries fixed at ``values`` ``(T, ...)`` (returned exactly).
    """
    precisions = jnp.asarray(precisions)
    chol, z = conditioned_factor(precisions, precisions * jnp.asarray(means), windows, observed, values)
    return Trajectory(solve_upper(chol, z), chol)


def sample_trajectory(key, traj: Trajectory, observed=None):
    """A draw from ``N(traj.mean, A^{-1})``; ``observed`` entries (if given) stay at the mean."""
    z = jax.random.normal(key, traj.mean.shape, traj.mean.dtype)
    if observed is not None:
        z = jnp.where(jnp.asarray(observed, bool), 0.0, z)
    return traj.mean + solve_upper(traj.chol, z)
