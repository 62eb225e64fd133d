"""The engine's kernels on arrays: unjitted, unchecked, one sequence each (``jax.vmap`` for batches).

This is the engine's lower tier (the upper one is the checked entry points of :mod:`posehmm.hmm.inference`,
:mod:`posehmm.hmm.viterbi`, :mod:`posehmm.hmm.sample`, :mod:`posehmm.hmm.emissions` and
:mod:`posehmm.hmm.gradients`, which validate concrete input and call these). Public:
:func:`forward_kernel` ``(A, phi_1, log_lik, mask)``, :func:`smoother_kernel` ``(A, pi, log_lik, mask)``,
:func:`viterbi_kernel` ``(log A, log pi, log_lik, mask)`` and :func:`batch_smoother_summed` (a batch
under one model, transition counts summed); ``log_lik`` is ``(T, Q)``, ``mask`` ``(T,)`` right-padded
(:func:`as_mask` turns an optional mask into one). Helpers: :func:`lik_ratios` (the max-shifted
likelihoods every recursion uses), :func:`vmap_specialised`, :func:`vmap_in_blocks`. They check
nothing and jit nothing: compose them inside your own ``jit``/``vmap``/``grad``.

Batch rules of the time recursions: under ``jax.vmap`` the scans run state-major, batch-minor.

Each recursion below is written for one sequence (``(T, Q)`` arrays); that code is what ``jit``
runs unbatched and what every derivative differentiates. Under ``jax.vmap`` a plain per-sequence
scan carries ``(N, Q)`` rows and multiplies them by the ``(Q, Q)`` transition matrix with a
matrix product whose inner dimension is only Q; measured on 2 cores that runs at a few GFLOP/s.
The batch rules here carry ``(Q, N)`` instead: every elementwise operation runs along the batch
(contiguous, vectorised) and the transition is one ``(Q, Q) @ (Q, N)`` product (or, for small
batches or per-sequence matrices, Q fused multiply-adds of ``(Q, N)`` rows). Measured forward
passes, float32, same process: 4-6x faster on (N, T, Q) = (64, 256, 10) and (1024, 128, 10),
2.4x on (8, 2048, 20).

Derivatives never see the batch rules: :func:`vmap_specialised` wraps each kernel in a
``custom_jvp`` whose tangent is the per-sequence code's, so forward, reverse and higher-order
derivatives, under ``vmap`` or not, are exactly the plain scans' (only the primal value uses the
batch rule). Blocking (:func:`vmap_in_blocks`) likewise applies to the primal only.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.custom_batching import custom_vmap

# Below this batch size a shared transition matrix is applied as Q multiply-adds of (Q, N) rows;
# at and above it as one (Q, Q) @ (Q, N) matrix product (measured crossover on 2 cores).
_MATMUL_MIN_BATCH = 32


def vmap_specialised(plain, batched):
    """A per-sequence kernel ``plain(*arrays)`` that calls ``batched(axis_size, in_batched, *arrays)``
    under ``jax.vmap`` (which must return every output with a leading batch axis) and has ``plain``'s
    derivatives of every order."""
    cv = custom_vmap(plain)

    @cv.def_vmap
    def _rule(axis_size, in_batched, *args):
        out = batched(axis_size, list(in_batched), *args)
        return out, jax.tree_util.tree_map(lambda _: True, out)

    # Derivatives are the per-sequence code's (its jvp; reverse mode transposes it), so forward,
    # reverse and higher-order differentiation all work; only the primal value uses the batch rule.
    @jax.custom_jvp
    def kernel(*args):
        return cv(*args)

    @kernel.defjvp
    def _jvp(primals, tangents):
        return cv(*primals), jax.jvp(plain, primals, tangents)[1]

    return kernel


# A batch whose batched inputs exceed twice this many bytes is processed in blocks of sequences of
# about this size. XLA allocates each program's temporaries as one block, and glibc serves any
# block above its mmap threshold (32 MiB) with a fresh mapping, every 4 KiB page of which faults on
# first touch, on every call: an (N, T, D) temporary of a large batch cost as much in page faults
# as its arithmetic (measured: faults per call = the compiled temp size).
_BLOCK_BYTES = 4 << 20


def in_blocks(total_bytes: int) -> bool:
    """Whether a batch whose batched inputs take ``total_bytes`` is processed in blocks."""
    return total_bytes > 2 * _BLOCK_BYTES


def block_items(item_bytes: int) -> int:
    """Items (sequences) per block when each takes ``item_bytes``."""
    return max(1, _BLOCK_BYTES // max(item_bytes, 1))


def vmap_in_blocks(fn, n: int, in_batched, *args):
    """``jax.vmap(fn)`` over the ``n`` items of the batched ``args`` (arrays or ``None``; ``in_batched``
    as a ``custom_vmap`` rule receives it), computed a block of items at a time when the batched
    inputs are large, so no temporary of ``fn`` ever spans the whole batch. Every output gets a
    leading axis of size ``n``.

    The last block is shifted back to end at ``n`` (it recomputes, and rewrites with the same
    values, a few items of the previous block) so all blocks have one shape and no input is copied.
    """
    axes = [0 if (a is not None and ib) else None for a, ib in zip(args, in_batched)]
    per_item = sum(a.size * a.dtype.itemsize for a, ax in zip(args, axes) if ax is not None) // max(n, 1)
    batched_fn = lambda size: jax.vmap(fn, in_axes=axes, axis_size=size)
    if not in_blocks(n * per_item):
        return batched_fn(n)(*args)
    bs = block_items(per_item)
    nb = -(-n // bs)

    def take(start):
        return [a if ax is None else lax.dynamic_slice_in_dim(a, start, bs, 0) for a, ax in zip(args, axes)]

    def one_block(start):
        return batched_fn(bs)(*take(start))

    shapes = jax.eval_shape(one_block, 0)
    init = jax.tree_util.tree_map(lambda sd: jnp.zeros((n,) + sd.shape[1:], sd.dtype), shapes)

    def body(i, out):
        start = jnp.minimum(i * bs, n - bs)
        res = one_block(start)
        return jax.tree_util.tree_map(lambda o, r: lax.dynamic_update_slice_in_dim(o, r, start, 0), out, res)

    return lax.fori_loop(0, nb, body, init)


def _bcast(v, batched: bool, n: int):
    v = jnp.asarray(v)
    return v if batched else jnp.broadcast_to(v, (n,) + v.shape)


def _tree(op, vals):
    """``vals[0] op vals[1] op ...`` combined pairwise (a balanced tree, left operand first).

    A left-to-right chain of Q elementwise operations is a dependency chain Q long; the tree's depth
    is log2 Q, so the vector units overlap independent operations. Measured, float32, the max-plus
    scan alone: Q = 40 (N = 64, T = 256) 4.3 -> 2.8 ms, Q = 20 (N = 8, T = 2048) 1.1 -> 0.9 ms.
    """
    vals = list(vals)
    while len(vals) > 1:
        pairs = [op(vals[k], vals[k + 1]) for k in range(0, len(vals) - 1, 2)]
        vals = pairs + vals[len(pairs) * 2:]
    return vals[0]


def _rows_times(a, a_batched: bool, n: int, transpose: bool):
    """``u (Q, N) -> (A^T u)`` (``transpose``) or ``(A u)``, per column, for a shared ``a (Q, Q)`` or a
    per-sequence ``a (N, Q, Q)``."""
    q = a.shape[-1]
    if a_batched:
        at = jnp.transpose(a, (2, 1, 0) if transpose else (1, 2, 0))   # (Q_out, Q_in, N)
        return lambda u: _tree(jnp.add, [at[:, i] * u[i][None] for i in range(q)])
    m = a.T if transpose else a                                           # out = m @ u
    if n >= _MATMUL_MIN_BATCH:
        return lambda u: m @ u
    return lambda u: _tree(jnp.add, [m[:, i][:, None] * u[i][None] for i in range(q)])


def as_mask(mask, num_timesteps: int):
    """The ``(T,)`` bool mask of one sequence: ``mask`` as bool, or all True when it is ``None``."""
    return jnp.ones((num_timesteps,), bool) if mask is None else jnp.asarray(mask, bool)


# --------------------------------------------------------------------------- forward filter

def lik_ratios(ll, axis: int = -1):
    """``(lik, shift)``: emission likelihoods divided by their per-frame maximum ``exp(shift)``.

    Likelihood ratios to the best state are floored just above the smallest normal number, so
    c_t = sum_i phi_t(i) f_i never underflows to 0 even when every state the chain can reach has
    a likelihood e^-700 (float64; e^-79 in float32) times smaller than an unreachable one.
    """
    shift = jnp.max(ll, axis=axis, keepdims=True)
    floor = float(np.log(np.finfo(ll.dtype).tiny)) + 8.0
    return jnp.exp(jnp.maximum(ll - shift, floor)), jnp.squeeze(shift, axis)


def _forward_plain(a, phi0, ll, m):
    """Scaled forward recursion (supplement eq. 10) on one sequence.

    ``a (Q, Q)``, ``phi0 (Q,)``, ``ll (T, Q)`` emission log-likelihoods, ``m (T,)`` bool. Returns
    ``(phis (T, Q), alphas (T, Q), log_c (T,), phi_last (Q,))`` with ``log_c = 0`` at padded frames.
    """
    lik, shift = lik_ratios(ll)

    def step(phi, inp):
        f, valid = inp
        u = phi * f
        # c >= the likelihood-ratio floor (phi sums to 1), so 1/c is finite. Normalising after the
        # product, (u A) / c, lets XLA fuse the division into the masking: fewer kernels per step.
        c = jnp.sum(u)
        inv = 1.0 / c
        alpha = jnp.where(valid, u * inv, phi)
        phi_next = jnp.where(valid, (u @ a) * inv, phi)
        return phi_next, (phi, alpha, jnp.where(valid, c, 1.0))

    phi_last, (phis, alphas, cs) = lax.scan(step, phi0, (lik, m))
    return phis, alphas, jnp.where(m, jnp.log(cs) + shift, 0.0), phi_last


def _forward_scan_t(trans, phi0_t, ll, m_t):
    """The forward scan in the batch layout: ``ll (N, T, Q)``, ``phi0_t (Q, N)``, ``m_t (T, N)``;
    ``trans(u)`` applies the transition to ``(Q, N)``. Returns ``phis``, ``alphas`` and ``lik_t`` in
    ``(T, Q, N)``, ``log_c (T, N)`` and ``phi_last (Q, N)``."""
    lik, shift = lik_ratios(ll)            # in the (N, T, Q) layout: a contiguous max over Q
    lik_t, shift = jnp.transpose(lik, (1, 2, 0)), shift.T              # (T, Q, N), (T, N)

    def step(phi, inp):
        f, valid = inp
        u = phi * f
        c = jnp.sum(u, axis=0)
        inv = 1.0 / c
        alpha = jnp.where(valid, u * inv, phi)
        phi_next = jnp.where(valid, trans(u) * inv, phi)
        return phi_next, (phi, alpha, jnp.where(valid, c, 1.0))

    phi_last, (phis, alphas, cs) = lax.scan(step, phi0_t, (lik_t, m_t))
    return phis, alphas, lik_t, jnp.where(m_t, jnp.log(cs) + shift, 0.0), phi_last


def _back(v):
    return jnp.transpose(v, (2, 0, 1))                                 # (T, Q, N) -> (N, T, Q)


def _forward_batched(n, in_b, a, phi0, ll, m):
    a_b, phi0_b, ll_b, m_b = in_b
    m_t = _bcast(m, m_b, n).T                                          # (T, N)
    phi0_t = _bcast(phi0, phi0_b, n).T                                 # (Q, N)
    phis, alphas, _, log_c, phi_last = _forward_scan_t(
        _rows_times(a, a_b, n, transpose=True), phi0_t, _bcast(ll, ll_b, n), m_t)
    return _back(phis), _back(alphas), log_c.T, phi_last.T


forward_kernel = vmap_specialised(_forward_plain, _forward_batched)


# --------------------------------------------------------------------------- smoother

def _safe_div(num, den):
    return jnp.where(den > 0, num / jnp.where(den > 0, den, 1.0), 0.0)


def _smoother_plain(a, pi, ll, m):
    r"""Forward filter and the scaled backward pass of one sequence, with what the E-step and the
    Fisher gradient need from them.

    :math:`\hat\beta_t = A (\tilde f_{t+1} \odot \hat\beta_{t+1}) / z_t` with
    :math:`z_t = \hat\alpha_t^\top A (\tilde f_{t+1} \odot \hat\beta_{t+1})` (which equals
    :math:`\tilde c_{t+1}` in exact arithmetic, so :math:`\hat\alpha_t^\top\hat\beta_t = 1`).
    Messages of states the filter gives (numerically) zero probability can still grow without bound
    when a frame is very improbable; they (and ``r``) are clipped at :math:`\sqrt{\text{max float}}`,
    which changes nothing they are multiplied by. With :math:`W_t = \tilde f_{t+1} \odot \hat\beta_{t+1}`:

    * :math:`\gamma_t = \hat\alpha_t \odot \hat\beta_t / (\hat\alpha_t^\top \hat\beta_t)`;
    * :math:`\xi_t(i, j) = \hat\alpha_t(i) A_{ij} r_{t+1}(j)` with :math:`r_{t+1} = W_t / z_t`;
    * :math:`r_1 = \tilde f_1 \odot \hat\beta_1 / \pi^\top(\tilde f_1 \odot \hat\beta_1) = \gamma_1 / \pi`.

    ``a (Q, Q)``, ``pi (Q,)``, ``ll (T, Q)`` emission log-likelihoods, ``m (T,)``. Returns
    ``(alphas (T, Q), log_c (T,), gamma (T, Q), r1 (Q,), counts (Q, Q))`` with
    ``counts = sum_t alpha_t r_{t+1}^T`` (so the expected transition counts are ``A * counts``);
    ``gamma`` and ``log_c`` are zero at padded frames.
    """
    _, alphas, log_c, _ = _forward_plain(a, pi, ll, m)
    lik, _ = lik_ratios(ll)                 # recomputed (elementwise) rather than kept from the filter
    dtype = lik.dtype
    q = lik.shape[-1]
    big = float(np.sqrt(np.finfo(dtype).max))

    def gamma_of(alpha, beta, valid):
        ab = alpha * beta
        return _safe_div(ab, jnp.sum(ab)) * valid.astype(dtype)

    def step(beta_next, inp):
        f_next, alpha, valid, valid_next = inp
        w = f_next * beta_next
        b = a @ w
        z = jnp.dot(alpha, b)
        inv = jnp.where(z > 0, 1.0 / jnp.where(z > 0, z, 1.0), 0.0)    # one scalar division per step
        r_next = jnp.where(valid_next, jnp.minimum(w * inv, big), 0.0)
        beta = jnp.where(valid_next, jnp.minimum(b * inv, big), jnp.ones_like(beta_next))
        return beta, (gamma_of(alpha, beta, valid), r_next)

    ones = jnp.ones((q,), dtype)
    beta1, (gammas, r_next) = lax.scan(step, ones, (lik[1:], alphas[:-1], m[:-1], m[1:]), reverse=True)
    gamma = jnp.concatenate([gammas, gamma_of(alphas[-1], ones, m[-1])[None]], axis=0)
    w0 = lik[0] * beta1
    r1 = jnp.minimum(_safe_div(w0, jnp.dot(jnp.asarray(pi, dtype), w0)), big)
    return alphas, log_c, gamma, r1, alphas[:-1].T @ r_next


def _smoother_scan_t(n, in_b, a, pi, ll, m, *, per_sequence: bool = False):
    """The smoother over a batch of ``n`` sequences in the time-major layout.

    With ``per_sequence`` (the batch rule of :data:`smoother_kernel`) it returns what
    :func:`_smoother_plain` returns, each with a leading batch axis; otherwise (for
    :func:`batch_smoother_summed`) ``(alphas, log_c, gamma, r_next)`` in ``(T, Q, N)`` (``log_c``
    ``(T, N)``) and ``r1 (Q, N)``."""
    a_b, pi_b, ll_b, m_b = in_b
    q = ll.shape[-1]
    dtype = ll.dtype
    big = float(np.sqrt(np.finfo(dtype).max))
    m_t = _bcast(m, m_b, n).T                                          # (T, N)
    pi_t = _bcast(pi, pi_b, n).T                                       # (Q, N)
    _, alphas, lik_t, log_c, _ = _forward_scan_t(
        _rows_times(a, a_b, n, transpose=True), pi_t, _bcast(ll, ll_b, n), m_t)
    trans = _rows_times(a, a_b, n, transpose=False)

    def gamma_of(alpha, beta, valid):
        ab = alpha * beta
        return _safe_div(ab, jnp.sum(ab, axis=0)) * valid.astype(dtype)

    t_len = ll.shape[-2]

    # Over all T frames, indexing the (T, Q, N) arrays in place: scanning over lik_t[1:] and
    # alphas[:-1] would copy both, and concatenating the last frame's gamma a third array.
    def step(beta_next, t):
        tn = jnp.minimum(t + 1, t_len - 1)
        f_next, alpha, valid = lik_t[tn], alphas[t], m_t[t]
        valid_next = m_t[tn] & (t + 1 < t_len)
        w = f_next * beta_next
        b = trans(w)
        z = jnp.sum(alpha * b, axis=0)
        inv = jnp.where(z > 0, 1.0 / jnp.where(z > 0, z, 1.0), 0.0)
        r_next = jnp.where(valid_next, jnp.minimum(w * inv, big), 0.0)
        beta = jnp.where(valid_next, jnp.minimum(b * inv, big), 1.0)
        return beta, (gamma_of(alpha, beta, valid), r_next)

    beta1, (gamma, r_next) = lax.scan(step, jnp.ones((q, n), dtype), jnp.arange(t_len), reverse=True)
    w0 = lik_t[0] * beta1
    r1 = jnp.minimum(_safe_div(w0, jnp.sum(pi_t.astype(dtype) * w0, axis=0)), big)
    if not per_sequence:
        return alphas, log_c, gamma, r_next, r1
    counts = jnp.einsum("tin,tjn->nij", alphas, r_next)           # r_next = 0 at the last frame
    return _back(alphas), log_c.T, _back(gamma), r1.T, counts


smoother_kernel = vmap_specialised(_smoother_plain, partial(_smoother_scan_t, per_sequence=True))


def _smoother_summed_plain(a, pi, ll, m):
    a, pi = jnp.asarray(a, ll.dtype), jnp.asarray(pi, ll.dtype)
    alphas, log_c, gamma, r1, counts = jax.vmap(_smoother_plain, in_axes=(None, None, 0, 0))(a, pi, ll, m)
    return log_c, gamma, r1, jnp.sum(counts, axis=0)


@jax.custom_jvp
def batch_smoother_summed(a, pi, ll, m):
    """The smoother of a padded batch under one shared model, for the batch E-step and gradient:
    ``a (Q, Q)``, ``pi (Q,)``, ``ll (N, T, Q)``, ``m (N, T)`` bool. Returns ``(log_c (N, T),
    gamma (N, T, Q), r1 (N, Q), counts (Q, Q))`` with ``counts`` summed over the batch, as T
    products contracting the batch axis and their sum, instead of N per-sequence products
    contracting time (measured, (N, T, Q) = (64, 256, 40), the smoother with its counts: float64
    17.0 -> 15.2 ms, float32 8.4 -> 6.6 ms). Derivatives are those of the per-sequence code, as for
    :func:`vmap_specialised` kernels; ``a`` and ``pi`` are cast to the dtype of ``ll``.
    """
    a, pi = jnp.asarray(a, ll.dtype), jnp.asarray(pi, ll.dtype)
    alphas, log_c, gamma, r_next, r1 = _smoother_scan_t(ll.shape[0], [False, False, True, True], a, pi, ll, m)
    # T products (Q, N) @ (N, Q), each contracting the contiguous batch axis, then their sum:
    # measured 2-3.7x faster than one product contracting (t, n), which transposes both arrays first
    counts = jnp.sum(jnp.einsum("tin,tjn->tij", alphas, r_next), axis=0)   # r_next = 0 at the last frame
    return log_c.T, _back(gamma), r1.T, counts


@batch_smoother_summed.defjvp
def _batch_smoother_summed_jvp(primals, tangents):
    return batch_smoother_summed(*primals), jax.jvp(_smoother_summed_plain, primals, tangents)[1]


# --------------------------------------------------------------------------- Viterbi
#
# Two forms, chosen by the number of states. With back-pointers (Q < 24), each step takes, per
# "to" state and "from" state, an add, a compare and two selects, and the traceback is one lookup
# per step. With Q >= 24 the max-product pass keeps the messages delta_t instead: one add and one
# max per pair of states, and the traceback recomputes the one back-pointer it follows,
# argmax_i delta_t(i) + log A[i, s_{t+1}], from the same stored values with the same operations,
# so it picks exactly the maximiser the recursion maximised over (the first one on ties, like
# argmax). Both passes are chains of elementwise operations over rows, which XLA vectorises; a
# (variadic) argmax reduction inside the scan was ~7x slower at Q = 40.

# Measured with left-to-right chains (before :func:`_tree`), float32, batch rule, ms: Q = 10
# (N = 64, T = 256) back-pointers 0.8, recompute 1.6; Q = 20 (N = 8, T = 2048) 2.0 and 1.8; Q = 40
# (N = 64, T = 256) 7.9 and 6.4. With the trees, Q = 40: 5.3 and 3.8 (a later run, both forms;
# the crossover, between Q = 16 and 24, stays).
_VITERBI_RECOMPUTE_MIN_STATES = 24


def _first_argmax_rows(vals):
    """``(max, first argmax)`` over the rows ``vals[i]`` (an array's axis 0 or a list of equally shaped
    arrays) as a tree of elementwise operations (:func:`_tree`). Every pair combined has the lower
    indices on the left, and strict ``>`` keeps the left one on ties: the first maximiser, as
    ``jnp.argmax``. Values must be finite or ``-inf`` (a NaN would hide the rows paired after it)."""
    def better_of(l, r):
        take = r[0] > l[0]
        return jnp.where(take, r[0], l[0]), jnp.where(take, r[1], l[1])

    first = vals[0]
    cands = [(vals[i], jnp.full(first.shape, i, jnp.int32)) for i in range(len(vals))]
    return _tree(better_of, cands)


def _max_rows(delta, rows):
    """``max_i delta[i] + rows[i]`` (``rows[i]`` broadcasts against ``delta[i]``'s "to" axis)."""
    return _tree(jnp.maximum, [delta[i] + rows[i] for i in range(delta.shape[0])])


def _viterbi_recompute_plain(log_a, log_pi, ll, m):
    delta0 = log_pi + ll[0]

    def step(delta, inp):
        l_t, valid = inp
        return jnp.where(valid, _max_rows(delta, log_a) + l_t, delta), delta

    delta_last, deltas = lax.scan(step, delta0, (ll[1:], m[1:]))          # deltas[t] = delta_t
    last = jnp.argmax(delta_last).astype(jnp.int32)

    def trace(state, inp):
        delta, valid_next = inp
        _, prev = _first_argmax_rows(delta + log_a[:, state])
        prev = jnp.where(valid_next, prev, state)
        return prev, prev

    _, prevs = lax.scan(trace, last, (deltas, m[1:]), reverse=True)
    return jnp.concatenate([prevs, last[None]]), delta_last[last]


def _viterbi_recompute_batched(n, in_b, log_a, log_pi, ll, m):
    la_b, lp_b, ll_b, m_b = in_b
    t_len = ll.shape[-2]
    ll_t = jnp.transpose(_bcast(ll, ll_b, n), (1, 2, 0))                # (T, Q, N)
    m_t = _bcast(m, m_b, n).T                                          # (T, N)
    delta0_t = (log_pi.T if lp_b else log_pi[:, None]) + ll_t[0]        # (Q, N)
    # row i of log A as a (Q_to, 1) column (shared) or (Q_to, N) block (per sequence)
    rows = jnp.transpose(log_a, (1, 2, 0)) if la_b else log_a[:, :, None]

    def step(delta, t):
        valid = m_t[t]
        return jnp.where(valid[None], _max_rows(delta, rows) + ll_t[t], delta), delta

    delta_last, deltas = lax.scan(step, delta0_t, jnp.arange(1, t_len))   # deltas (T-1, Q, N)
    last = jnp.argmax(delta_last, axis=0).astype(jnp.int32)              # (N,)
    cols = (lambda s: jnp.take_along_axis(log_a, s[:, None, None], axis=2)[:, :, 0].T) if la_b else \
        (lambda s: log_a.T[s].T)                                        # log A[:, s_n] as (Q, N)

    def trace(state, inp):
        delta, valid_next = inp
        _, prev = _first_argmax_rows(delta + cols(state))
        prev = jnp.where(valid_next, prev, state)
        return prev, prev

    _, prevs = lax.scan(trace, last, (deltas, m_t[1:]), reverse=True)   # (T-1, N)
    path = jnp.concatenate([prevs, last[None]], axis=0).T               # (N, T)
    return path, jnp.take_along_axis(delta_last, last[None], axis=0)[0]


def _viterbi_backs_plain(log_a, log_pi, ll, m):
    delta0 = log_pi + ll[0]
    q = ll.shape[-1]
    idx = jnp.arange(q, dtype=jnp.int32)

    def step(delta, inp):
        l_t, valid = inp
        best, back = _first_argmax_rows([delta[i] + log_a[i] for i in range(q)])
        return jnp.where(valid, best + l_t, delta), jnp.where(valid, back, idx)

    delta_last, backs = lax.scan(step, delta0, (ll[1:], m[1:]))
    last = jnp.argmax(delta_last).astype(jnp.int32)

    def trace(state, back):
        prev = back[state]
        return prev, prev

    _, prevs = lax.scan(trace, last, backs, reverse=True)
    return jnp.concatenate([prevs, last[None]]), delta_last[last]


def _viterbi_backs_batched(n, in_b, log_a, log_pi, ll, m):
    la_b, lp_b, ll_b, m_b = in_b
    q = ll.shape[-1]
    ll_t = jnp.transpose(_bcast(ll, ll_b, n), (1, 2, 0))                # (T, Q, N)
    delta0_t = (log_pi.T if lp_b else log_pi[:, None]) + ll_t[0]        # (Q, N)
    ll_t = ll_t[1:]
    m_t = _bcast(m, m_b, n).T[1:]
    # row i of log A as a (Q_to, 1) column (shared) or (Q_to, N) block (per sequence)
    rows = jnp.transpose(log_a, (1, 2, 0)) if la_b else log_a[:, :, None]
    idx = jnp.broadcast_to(jnp.arange(q, dtype=jnp.int32)[:, None], (q, n))

    def step(delta, inp):
        l_t, valid = inp
        best, back = _first_argmax_rows([jnp.broadcast_to(delta[i][None] + rows[i], (q, n)) for i in range(q)])
        return jnp.where(valid[None], best + l_t, delta), jnp.where(valid[None], back, idx)

    delta_last, backs = lax.scan(step, delta0_t, (ll_t, m_t))           # backs (T-1, Q, N)
    last = jnp.argmax(delta_last, axis=0).astype(jnp.int32)            # (N,)

    def trace(state, back):
        prev = jnp.take_along_axis(back, state[None], axis=0)[0]
        return prev, prev

    _, prevs = lax.scan(trace, last, backs, reverse=True)               # (T-1, N)
    path = jnp.concatenate([prevs, last[None]], axis=0).T               # (N, T)
    return path, jnp.take_along_axis(delta_last, last[None], axis=0)[0]


def _viterbi_plain(log_a, log_pi, ll, m):
    """Max-product recursion and traceback of one sequence: ``log_a (Q, Q)``, ``log_pi (Q,)``,
    ``ll (T, Q)`` emission log-likelihoods, ``m (T,)``. Returns ``(path (T,) int32, log_prob)``."""
    impl = _viterbi_recompute_plain if ll.shape[-1] >= _VITERBI_RECOMPUTE_MIN_STATES else _viterbi_backs_plain
    return impl(log_a, log_pi, ll, m)


def _viterbi_batched(n, in_b, log_a, log_pi, ll, m):
    impl = _viterbi_recompute_batched if ll.shape[-1] >= _VITERBI_RECOMPUTE_MIN_STATES else _viterbi_backs_batched
    return impl(n, in_b, log_a, log_pi, ll, m)


viterbi_kernel = vmap_specialised(_viterbi_plain, _viterbi_batched)
