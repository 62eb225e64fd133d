"""The HHMM as a generator (method.md §3.2): unconstrained hyperparameters, batched sampling and
the closed-form score functions :math:`\\nabla_\\alpha \\log P(\\theta \\mid \\hat\\alpha)`.

The adversarial learner moves the generator in an unconstrained parameterisation
(:class:`GeneratorParams`): softmax logits for :math:`\\pi`, :math:`\\kappa = \\log\\sigma`,
:math:`\\rho = \\log\\eta`, :math:`\\mu_0` and :math:`\\tau = \\log s_0`. A generated sequence is
:math:`A_{q\\cdot} \\sim \\mathrm{Dir}(\\eta_{q\\cdot})`, :math:`\\mu = \\mu_0 + s_0 \\odot \\varepsilon`,
:math:`Z \\sim (\\pi, A)`, :math:`x_t = \\mu_{z_t} + \\sigma_{z_t} \\odot \\epsilon_t`. The Dirichlet rows
are drawn in log space (log-gamma variates), so :math:`\\log A` stays finite even for small
:math:`\\eta`, where :math:`A` itself underflows to 0.

This is the one implementation of the HHMM's generative process: :func:`sample_hhmm` (what
``HHMM.sample`` draws) and :func:`sample_paths` (a fixed :math:`\\theta`, ``GaussianHMM.sample``)
as well as the adversarial learner's :func:`sample_batch`. The gamma variates come from a
loop-free Marsaglia-Tsang sampler on pre-drawn noise (:func:`_log_gamma_from_noise`) rather than
``jax.random.gamma`` / ``loggamma``: those are rejection while-loops that cost seconds of
compilation per batch shape on CPU (measured when the sampler was written, the reason the
HHMM's samples were once drawn on the host), and the learner needs every draw as a function of
noise drawn up front (one uniform draw per batch, no random-number generation inside a loop).

With ``deltas > 0`` (:func:`sample_batch`'s ``deltas``) the states model dynamic features
``o = W c`` (HTS, :mod:`posehmm.hmm.trajectory`): :math:`\\mu` and :math:`\\sigma` have
``(deltas + 1) D`` columns, ``[static | delta | delta-delta]``, and a sequence's frames are the
static trajectory :math:`c = \\bar c + L^{-T} z` along its state path: :math:`\\bar c` the
maximum-likelihood trajectory of the path's means and precisions, :math:`A = L L^T` its precision
and :math:`z` standard normal noise drawn up front (:func:`path_frames`, :func:`trajectory_frames`;
pure and differentiable in :math:`\\mu_n` and :math:`\\log\\sigma`, the banded solve included).
These are the frames ``posehmm.models.dynamic.path_trajectory`` samples, with the noise given
instead of keyed.

Nothing here validates traced values.
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.scipy.special import ndtri

from ..hmm import trajectory as tr
from ..hmm.sample import inverse_cdf_draw, inverse_cdf_table
from .. import priors
from ..params import HHMMHyper, HMMParams, SequenceParams
from .._jit import jit

__all__ = [
    "GeneratorParams",
    "GeneratedBatch",
    "to_unconstrained",
    "to_hyper",
    "sample_one",
    "sample_batch",
    "path_frames",
    "trajectory_frames",
    "sample_hhmm",
    "sample_paths",
    "sample_theta",
    "SAMPLE_BUCKETS",
    "sample_chunks",
    "log_prior",
    "prior_score",
    "sequence_hmm",
]


class GeneratorParams(NamedTuple):
    """Unconstrained generator parameters (the coordinates gradient steps move).

    Attributes:
        initial_logits: ``(Q,)`` softmax logits of :math:`\\pi`.
        log_sigma: ``(Q, D)`` :math:`\\kappa = \\log\\sigma` of the emissions.
        log_concentration: ``(Q, Q)`` :math:`\\rho = \\log\\eta` (Dirichlet rows of :math:`A`).
        prior_means: ``(Q, D)`` :math:`\\mu_0`.
        prior_log_scale: ``(Q, D)`` :math:`\\tau = \\log s_0`.
    """

    initial_logits: jax.Array
    log_sigma: jax.Array
    log_concentration: jax.Array
    prior_means: jax.Array
    prior_log_scale: jax.Array


class GeneratedBatch(NamedTuple):
    """Sequences drawn from the HHMM together with the draws that produced them.

    Leading axis ``N`` when from :func:`sample_batch`, none from :func:`sample_one`.

    Attributes:
        log_transition: ``(N, Q, Q)`` :math:`\\log A_n` (finite even where :math:`A_n` underflows).
        means: ``(N, Q, D)`` :math:`\\mu_n`.
        mean_noise: ``(N, Q, D)`` :math:`\\varepsilon_n`, with :math:`\\mu_n = \\mu_0 + s_0 \\varepsilon_n`.
        states: ``(N, T)`` int32 state paths.
        x: ``(N, T, D)`` frames (with ``deltas``: the static trajectories, ``D`` static channels
            while ``means`` has ``(deltas + 1) D`` columns).
        trajectory_noise: with ``deltas``, ``(N, T, D)`` the standard normal :math:`z` of
            :func:`trajectory_frames` (zeros for noise-free trajectories, 0 on padding); None without.
    """

    log_transition: jax.Array
    means: jax.Array
    mean_noise: jax.Array
    states: jax.Array
    x: jax.Array
    trajectory_noise: jax.Array | None = None


def to_unconstrained(hyper: HHMMHyper) -> GeneratorParams:
    """:class:`GeneratorParams` of an :class:`~posehmm.params.HHMMHyper`.

    Zero entries of :math:`\\pi` become the most negative finite logit of the dtype's
    ``tiny`` (``log(tiny)``), so the logits stay finite.
    """
    dtype = jnp.result_type(hyper.prior_means)
    pi = jnp.asarray(hyper.initial_probs, dtype)
    tiny = jnp.finfo(dtype).tiny
    return GeneratorParams(
        initial_logits=jnp.log(jnp.maximum(pi, tiny)),
        log_sigma=jnp.asarray(hyper.log_sigma, dtype),
        log_concentration=jnp.log(jnp.asarray(hyper.concentration, dtype)),
        prior_means=jnp.asarray(hyper.prior_means, dtype),
        prior_log_scale=jnp.asarray(hyper.prior_log_scale, dtype),
    )


def to_hyper(gen: GeneratorParams) -> HHMMHyper:
    """The :class:`~posehmm.params.HHMMHyper` that ``gen`` parameterises."""
    return HHMMHyper(
        initial_probs=jax.nn.softmax(gen.initial_logits),
        log_sigma=gen.log_sigma,
        concentration=jnp.exp(gen.log_concentration),
        prior_means=gen.prior_means,
        prior_log_scale=gen.prior_log_scale,
    )


def sequence_hmm(gen: GeneratorParams, log_transition, means) -> HMMParams:
    """The bottom-layer HMM :math:`P(X \\mid \\theta_n, \\hat\\theta)` of one drawn :math:`\\theta_n`."""
    return HMMParams(jax.nn.softmax(gen.initial_logits), jnp.exp(log_transition), means, gen.log_sigma)


_GAMMA_PROPOSALS = 16


def _log_gamma_from_noise(a, z, log_u, log_ub) -> jax.Array:
    """:math:`\\log G` with :math:`G \\sim \\mathrm{Gamma}(a, 1)` from pre-drawn noise, loop-free.

    Marsaglia-Tsang squeeze on :math:`a' = a` (:math:`a \\ge 1`) or :math:`a + 1` with the boost
    :math:`G = G' U^{1/a}` (:math:`a < 1`), evaluated for ``K`` proposals at once (``z``, ``log_u``:
    ``(K, *a.shape)`` standard normals and log-uniforms; ``log_ub``: ``a.shape`` log-uniforms) and the
    first accepted one kept. Each proposal is accepted with probability :math:`\\ge 0.95`, so with
    ``K = 16`` all fail with probability :math:`< 10^{-20}` (then the last one is kept).
    """
    boost = a < 1.0
    a1 = jnp.where(boost, a + 1.0, a)
    d = a1 - 1.0 / 3.0
    c = 1.0 / jnp.sqrt(9.0 * d)
    v = 1.0 + c * z
    v_pos = v > 0
    log_v = 3.0 * jnp.log(jnp.where(v_pos, v, 1.0))
    v3 = jnp.where(v_pos, v * v * v, 0.0)
    accept = v_pos & (log_u < 0.5 * z * z + d - d * v3 + d * log_v)
    accept = accept.at[-1].set(True)
    first = jnp.argmax(accept, axis=0)
    log_g = jnp.log(d) + jnp.take_along_axis(log_v, first[None], axis=0)[0]
    return log_g + jnp.where(boost, log_ub / a, 0.0)


def _log_gamma_variates(key: jax.Array, shape_param, shape: tuple[int, ...], dtype) -> jax.Array:
    """``shape`` independent :math:`\\log \\mathrm{Gamma}(a, 1)` variates (see :func:`_log_gamma_from_noise`)."""
    a = jnp.broadcast_to(jnp.asarray(shape_param, dtype), shape)
    size = math.prod(shape)
    u = jax.random.uniform(key, (2 * _GAMMA_PROPOSALS * size + size,), dtype, minval=jnp.finfo(dtype).tiny)
    k = _GAMMA_PROPOSALS * size
    z = ndtri(u[:k]).reshape((_GAMMA_PROPOSALS,) + shape)
    log_u = jnp.log(u[k:2 * k]).reshape((_GAMMA_PROPOSALS,) + shape)
    return _log_gamma_from_noise(a, z, log_u, jnp.log(u[2 * k:]).reshape(shape))


def _state_paths(initial_probs, log_a, u):
    """States ``(N, T)`` of ``N`` Markov chains ``(pi, exp(log_a[n]))`` from pre-drawn uniforms
    ``u (T, N)`` (by inverse CDF: no random-number generation inside the scan)."""
    n = log_a.shape[0]
    z0 = inverse_cdf_draw(inverse_cdf_table(initial_probs), u[0])
    a_rows = inverse_cdf_table(jnp.exp(log_a))          # every row of every sequence once, not per step
    rows = jnp.arange(n)

    def step(z, u_t):
        z_next = inverse_cdf_draw(tuple(r[rows, z] for r in a_rows), u_t)
        return z_next, z_next

    _, zs = lax.scan(step, z0, u[1:])
    return jnp.concatenate([z0[None], zs], axis=0).T                         # (N, T)


def _paths(initial_probs, log_a, means, log_sigma, u, noise):
    """States ``(N, T)`` and frames ``(N, T, D)`` of ``N`` HMMs ``(pi, exp(log_a[n]), means[n], sigma)``
    from pre-drawn noise: uniforms ``u (T, N)`` (states, by inverse CDF: no random-number
    generation inside the scan) and standard normals ``noise (N, T, D)``."""
    states = _state_paths(initial_probs, log_a, u)
    mu_t = jnp.take_along_axis(means, states[..., None], axis=1)             # (N, T, D)
    return states, mu_t + jnp.exp(log_sigma[states]) * noise


def path_frames(states, means, log_sigma, noise, length, order: int):
    """The static trajectory ``(T, D)`` along one state path: :math:`\\bar c + L^{-T} z`.

    Args:
        states: ``(T,)`` int state path.
        means, log_sigma: ``(Q, K D)`` the sequence's state means and the emission log-scales of
            the ``K = order + 1`` feature blocks (``[static | delta | delta-delta]``).
        noise: ``(T, D)`` standard normal :math:`z` (zeros: the maximum-likelihood trajectory itself).
        length: frames of the sequence (``<= T``); frames past it come back as 0.
        order: dynamic windows (1 or 2; :func:`posehmm.hmm.trajectory.delta_windows`).

    Per channel, the frame precisions :math:`1/\\sigma^2_{z_t}` and means :math:`\\mu_{z_t}` of
    every window's feature (zero precision where a window reaches past the ends) give the banded
    system :math:`A c = b` (:func:`posehmm.hmm.trajectory.ml_trajectory`); the draw is
    :math:`\\bar c + L^{-T} z` with :math:`A = L L^T`, i.e. :math:`N(\\bar c, A^{-1})`. Pure ``jnp``,
    differentiable in ``means`` and ``log_sigma``.
    """
    windows = tr.delta_windows(order)
    k = len(windows)
    t_max = states.shape[0]
    d = means.shape[-1] // k
    inside = jnp.arange(t_max, dtype=jnp.int32) < jnp.asarray(length, jnp.int32)
    valid = tr.window_valid(inside, windows)                                 # (K, T)
    p = jnp.exp(-2.0 * log_sigma)[states].reshape(t_max, k, d)               # (T, K, D)
    p = jnp.where(valid.T[:, :, None], p, jnp.zeros_like(p))
    m = means[states].reshape(t_max, k, d)
    values = jnp.zeros((t_max,), means.dtype)

    def one(pc, mc, zc):
        traj = tr.ml_trajectory(pc.T, mc.T, windows, ~inside, values)
        return traj.mean + tr.solve_upper(traj.chol, jnp.where(inside, zc, jnp.zeros_like(zc)))

    return jax.vmap(one, in_axes=(2, 2, 1), out_axes=1)(p, m, noise)


def trajectory_frames(states, means, log_sigma, noise, lengths, order: int):
    """:func:`path_frames` of a batch: ``states (N, T)``, ``means (N, Q, K D)``, shared
    ``log_sigma (Q, K D)``, ``noise (N, T, D)``, ``lengths (N,)``; ``(N, T, D)``."""
    return jax.vmap(path_frames, in_axes=(0, 0, None, 0, 0, None))(states, means, log_sigma, noise, lengths, order)


def _sample(key: jax.Array, gen: GeneratorParams, num_sequences: int, num_timesteps: int, *, deltas: int = 0,
            lengths=None, noise: bool = True) -> GeneratedBatch:
    dtype = jnp.result_type(gen.prior_means)
    n, t = num_sequences, num_timesteps
    q, d_feat = gen.prior_means.shape
    d = d_feat // len(tr.delta_windows(deltas))      # the frames' channels: the static ones with deltas
    # One uniform draw for everything (each separate RNG call costs compile time), split into
    # normals (by the inverse normal CDF) and uniforms. The inverse CDF is taken of each slice, not
    # of one array of every normal: the same values, and XLA then keeps no (N, T, D) array of
    # normals beside the frames (temporaries for N = 16, T = 1e5, D = 48: 0.95 GB, not 3.7 GB).
    k = _GAMMA_PROPOSALS * n * q * q
    sizes = {"gamma_z": k, "mean_eps": n * q * d_feat, "noise": n * t * d,
             "gamma_u": k, "boost_u": n * q * q, "state_u": t * n}
    u = jax.random.uniform(key, (sum(sizes.values()),), dtype, minval=jnp.finfo(dtype).tiny)
    num_normal = sizes["gamma_z"] + sizes["mean_eps"] + sizes["noise"]
    offs = {}
    pos = 0
    for name, size in sizes.items():  # disjoint slices of the one draw
        piece = u[pos:pos + size]
        offs[name] = ndtri(piece) if pos < num_normal else piece
        pos += size
    # Dirichlet rows as normalised Gamma variates, in log space.
    log_g = _log_gamma_from_noise(jnp.broadcast_to(jnp.exp(gen.log_concentration), (n, q, q)),
                                  offs["gamma_z"].reshape(_GAMMA_PROPOSALS, n, q, q),
                                  jnp.log(offs["gamma_u"]).reshape(_GAMMA_PROPOSALS, n, q, q),
                                  jnp.log(offs["boost_u"]).reshape(n, q, q))
    log_a = log_g - jax.nn.logsumexp(log_g, axis=-1, keepdims=True)
    eps = offs["mean_eps"].reshape(n, q, d_feat)
    means = gen.prior_means + jnp.exp(gen.prior_log_scale) * eps
    if not deltas:
        states, x = _paths(jax.nn.softmax(gen.initial_logits), log_a, means, gen.log_sigma,
                           offs["state_u"].reshape(t, n), offs["noise"].reshape(n, t, d))
        return GeneratedBatch(log_a, means, eps, states, x)
    # Trajectories: the same states, then c = ML trajectory + L^{-T} z along each path.
    states = _state_paths(jax.nn.softmax(gen.initial_logits), log_a, offs["state_u"].reshape(t, n))
    lengths = jnp.full((n,), t, jnp.int32) if lengths is None else jnp.asarray(lengths, jnp.int32)
    inside = jnp.arange(t, dtype=jnp.int32)[None, :] < lengths[:, None]
    z = offs["noise"].reshape(n, t, d)
    z = jnp.where(inside[..., None] & noise, z, jnp.zeros_like(z))
    x = trajectory_frames(states, means, gen.log_sigma, z, lengths, deltas)
    return GeneratedBatch(log_a, means, eps, states, x, z)


def sample_one(key: jax.Array, gen: GeneratorParams, num_timesteps: int, *, deltas: int = 0) -> GeneratedBatch:
    """Draw :math:`\\theta \\sim P(\\theta \\mid \\hat\\alpha)`, then one sequence of ``num_timesteps``
    frames (a :class:`GeneratedBatch` without the leading axis; trajectories with ``deltas``)."""
    out = sample_batch(key, gen, 1, int(num_timesteps), deltas=deltas if isinstance(deltas, tuple) else int(deltas))
    return jax.tree_util.tree_map(lambda a: a[0], out)


sample_batch = jit(_sample, static_argnames=("num_sequences", "num_timesteps", "deltas", "noise"))
"""``sample_batch(key, gen, num_sequences, num_timesteps, *, deltas=0, lengths=None, noise=True) -> GeneratedBatch``:
independent draws, a fresh :math:`\\theta_n` for every sequence, leading axis ``N``; jitted once at import.

With ``deltas`` (1 or 2; ``gen`` then has ``(deltas + 1) D`` feature columns) the frames are the
static trajectories along the state paths (:func:`trajectory_frames`) of ``lengths (N,)`` frames
each (default ``num_timesteps``; 0 past them), from the same uniform draw (its frame-noise slice
holds the ``(N, T, D)`` trajectory noise :math:`z`, zero with ``noise=False``: the
maximum-likelihood trajectories). Without ``deltas`` the draws are those of earlier versions."""


SAMPLE_BUCKETS = (1, 2, 4, 8, 16)
"""Batch sizes the samplers compile for: ``N`` sequences are drawn in chunks of 16, the last one
in the smallest bucket that holds it (so ``N = 1`` costs one sequence, and the compiled shapes do
not grow with ``N``)."""


def _chunks(n: int):
    """``(start, stop, size)`` of the chunks :data:`SAMPLE_BUCKETS` cut ``n`` sequences into."""
    top = SAMPLE_BUCKETS[-1]
    for start in range(0, n, top):
        stop = min(start + top, n)
        yield start, stop, next(b for b in SAMPLE_BUCKETS if b >= stop - start)


def sample_chunks(num_sequences: int) -> list[tuple[int, int]]:
    """``(start, stop)`` of the chunks :func:`sample_hhmm` and :func:`sample_paths` draw ``num_sequences``
    sequences in (each drawn by one call, keyed by its own ``fold_in(key, c)``): asking for the
    ``sequences=slice(start, stop)`` of one of them costs that chunk alone, so a caller that writes
    sequences as they come (``posehmm sample``) can go chunk by chunk and get the one-call draws."""
    return [(start, stop) for start, stop, _ in _chunks(int(num_sequences))]


def _selection(n: int, sequences, who: str) -> tuple[int, int]:
    """``(start, stop)`` of ``sequences`` (None: all ``n``), a non-empty slice with step 1."""
    from ..errors import InvalidValueError

    if sequences is None:
        return 0, n
    if not isinstance(sequences, slice):
        raise InvalidValueError(f"{who}: sequences must be a slice, got {type(sequences).__name__}")
    start, stop, step = sequences.indices(n)
    if step != 1 or start >= stop:
        raise InvalidValueError(f"{who}: sequences must be a non-empty slice with step 1 of the {n} sequences, "
                                f"got {sequences}")
    return start, stop


def _overlapping(n: int, start: int, stop: int):
    """``(c, first, last, size, lo, hi)`` per chunk ``c`` of :func:`_chunks` that overlaps
    ``[start, stop)``: its sequences ``[first, last)``, the bucket ``size`` it is drawn in and the
    rows ``[lo, hi)`` of its draw that fall inside."""
    for c, (first, last, size) in enumerate(_chunks(n)):
        if last > start and first < stop:
            yield c, first, last, size, max(first, start) - first, min(last, stop) - first


def sample_hhmm(key: jax.Array, hyper: HHMMHyper, num_sequences: int, num_timesteps: int, *,
                tied_means=None, sequences: slice | None = None) -> tuple[SequenceParams, jax.Array, jax.Array]:
    """Synthesis from an HHMM (method.md §1.3), the one implementation of its generative process: a
    fresh :math:`\\theta_n \\sim P(\\theta \\mid \\hat\\alpha)` per sequence (``tied_means`` ``(Q, D)``
    replaces the draw of the means), then states, then frames (:func:`sample_batch`, in chunks of
    :data:`SAMPLE_BUCKETS`; chunk ``c`` is keyed by ``fold_in(key, c)``).

    ``sequences`` (a ``slice`` of ``range(num_sequences)``, step 1) returns only those sequences of
    the ``num_sequences`` drawn, the same values as the matching rows of the whole call, and draws
    only the chunks (:func:`sample_chunks`) they fall in.

    Returns:
        ``(theta, states, x)``: :class:`~posehmm.params.SequenceParams` with leading axis
        ``N`` (the selected count with ``sequences``), ``(N, T)`` int32 states and ``(N, T, D)``
        frames, as NumPy arrays.
    """
    from ..errors import InvalidValueError

    n, t = int(num_sequences), int(num_timesteps)
    if n < 1 or t < 1:
        raise InvalidValueError(f"sample_hhmm needs num_sequences >= 1 and num_timesteps >= 1, "
                                f"got {num_sequences} and {num_timesteps}")
    start, stop = _selection(n, sequences, "sample_hhmm")
    gen = to_unconstrained(hyper)
    if tied_means is not None:
        gen = gen._replace(prior_means=jnp.asarray(tied_means, gen.prior_means.dtype),
                           prior_log_scale=jnp.full_like(gen.prior_log_scale, -jnp.inf))
    parts = []
    for c, _, _, size, lo, hi in _overlapping(n, start, stop):
        out = sample_batch(jax.random.fold_in(key, c), gen, size, t)
        parts.append(jax.tree_util.tree_map(lambda a, lo=lo, hi=hi: np.asarray(a)[lo:hi], out))
    out = jax.tree_util.tree_map(lambda *a: np.concatenate(a), *parts)   # writable copies, as always
    return SequenceParams(np.exp(out.log_transition), out.means), out.states, out.x


def sample_theta(key: jax.Array, hyper: HHMMHyper, num_sequences: int, tied_means=None) -> SequenceParams:
    """:math:`\\theta_n \\sim P(\\theta \\mid \\hat\\alpha)` alone, drawn by the one generative process
    (:func:`sample_hhmm` with one frame; the draws of ``theta`` depend on the length, so they are
    not those of a longer :func:`sample_hhmm` call with the same key): ``(N, Q, Q)`` and ``(N, Q, D)``
    NumPy leaves."""
    return sample_hhmm(key, hyper, num_sequences, 1, tied_means=tied_means)[0]


@partial(jit, static_argnames="num_timesteps")
def _sample_paths(key, initial_probs, log_transition, means, log_sigma, *, num_timesteps: int):
    n, t, d = means.shape[0], num_timesteps, means.shape[-1]
    dtype = jnp.result_type(means)
    u = jax.random.uniform(key, (t * n + n * t * d,), dtype, minval=jnp.finfo(dtype).tiny)
    return _paths(initial_probs, log_transition, means, log_sigma, u[: t * n].reshape(t, n),
                  ndtri(u[t * n:]).reshape(n, t, d))


def sample_paths(key: jax.Array, initial_probs, log_sigma, theta: SequenceParams,
                 num_timesteps: int, *, sequences: slice | None = None) -> tuple[np.ndarray, np.ndarray]:
    """States and frames of one sequence per given :math:`\\theta_n` (``(N, Q, Q)``, ``(N, Q, D)``):
    the second half of the generative process of :func:`sample_hhmm`, for a model whose
    :math:`\\theta` is fixed (the plain HMM). Drawn in chunks of :data:`SAMPLE_BUCKETS`.

    ``sequences`` (a ``slice`` of ``range(N)``, step 1) returns only those sequences, the same
    values as the matching rows of the whole call, drawing only the chunks they fall in (``theta``
    still has all ``N`` rows; a read-only ``np.broadcast_to`` view costs nothing).

    Returns ``(states (N, T) int32, x (N, T, D))`` as NumPy arrays (the selected rows with ``sequences``).
    """
    dtype = jnp.result_type(log_sigma)
    a = np.asarray(theta.transition_matrix)
    mu = np.asarray(theta.means)
    n = a.shape[0]
    start, stop = _selection(n, sequences, "sample_paths")
    states, xs = [], []
    for c, first, last, size, lo, hi in _overlapping(n, start, stop):
        idx = np.concatenate([np.arange(first, last), np.full(size - (last - first), first)])
        with np.errstate(divide="ignore"):
            log_a = np.log(a[idx])                     # elementwise: the rows of log(a) the chunk uses
        z, x = _sample_paths(jax.random.fold_in(key, c), jnp.asarray(initial_probs, dtype),
                             jnp.asarray(log_a, dtype), jnp.asarray(mu[idx], dtype), log_sigma,
                             num_timesteps=int(num_timesteps))
        states.append(np.asarray(z)[lo:hi])
        xs.append(np.asarray(x)[lo:hi])
    return np.concatenate(states), np.concatenate(xs)


def log_prior(gen: GeneratorParams, log_transition, means) -> jax.Array:
    """:math:`\\log P(\\theta \\mid \\hat\\alpha)` of one :math:`\\theta = (A, \\mu)` in generator coordinates
    (:func:`posehmm.priors.log_prior`; written for ``jax.grad`` cross-checks of :func:`prior_score`)."""
    return priors.log_prior(jnp.exp(gen.log_concentration), gen.prior_means, gen.prior_log_scale,
                            log_transition, means)


def prior_score(gen: GeneratorParams, log_transition, means) -> GeneratorParams:
    """:math:`\\nabla_\\alpha \\log P(\\theta \\mid \\hat\\alpha)` in :class:`GeneratorParams` coordinates
    (zero for :math:`\\pi` and :math:`\\kappa`, which the prior does not involve)."""
    g_mu0, g_tau = priors.gaussian.score(gen.prior_means, gen.prior_log_scale, means)
    return GeneratorParams(jnp.zeros_like(gen.initial_logits), jnp.zeros_like(gen.log_sigma),
                           priors.dirichlet.log_concentration_score(gen.log_concentration, log_transition), g_mu0,
                           g_tau)
