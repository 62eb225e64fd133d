"""Temporal sigmoid belief network (TSBN; Gan, Li, Henao, Carlson & Carin, NIPS 2015), the paper's
strongest baseline, with Gaussian visible units for real-valued motion.

Generative model (one hidden layer, order 1, :math:`h_0 = 0`, :math:`v_0 = 0`):

.. math::
    p(h_{jt} = 1 \\mid h_{t-1}, v_{t-1}) &= \\sigma(W_1^\\top h_{t-1} + W_3^\\top v_{t-1} + b)_j \\\\
    p(v_t \\mid h_t, v_{t-1}) &= \\mathcal N\\big(W_2^\\top h_t + W_4^\\top v_{t-1} + c,\\ \\mathrm{diag}\\, e^{s}\\big)

with binary :math:`h_t \\in \\{0,1\\}^H`. Recognition model (Gan et al.'s :math:`q`):
:math:`q(h_{jt} = 1 \\mid h_{t-1}, v_t, v_{t-1}) = \\sigma(U_1^\\top h_{t-1} + U_2^\\top v_t + U_3^\\top v_{t-1} + d)_j`.

Training maximises the variational lower bound :math:`\\mathcal L = E_q[\\log p(v, h) - \\log q(h\\mid v)]`.
Its generative gradient is exact for each sampled path; the recognition gradient uses the
score-function (NVIL-style) estimator with a variance-reducing baseline. Each sequence gets ``K``
paths, and each path's learning signal is centred on the mean of the other ``K - 1``
(leave-one-out), which keeps the estimator unbiased. Adam takes the steps.

``reconstruct`` fills hidden entries by a fixed point: mean-field recognition probabilities, then
the generative mean of each frame, repeated. ``score`` reports the importance-weighted lower bound
:math:`\\log \\frac1K\\sum_k p(v, h_k)/q(h_k\\mid v)` (Burda et al. 2016). It is a **bound** on the
log-likelihood, not the log-likelihood itself (:attr:`TSBN.likelihood_is_bound`). Up to
:data:`BOUND_CHUNK` paths are drawn in one block, ``uniform(key, (N, K, T, H))``; more are drawn
:data:`BOUND_CHUNK` at a time (block ``c`` from ``fold_in(key, c)``) and summed by a running
log-sum-exp, so the memory of ``score`` is that of :data:`BOUND_CHUNK` paths whatever ``K`` is. (On
the demo data -- ``N = 8`` sequences of ``T = 120`` frames, ``H = 100``, float64 -- one block costs
about 1.9 MB a path: 1024 paths peaked at 2 GB and 100 000 would need about 190 GB; drawn in blocks,
1024 or 4096 paths peak at about 220 MB.)
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .._progress import progress_bar
from ..errors import InvalidValueError, ModelFileError
from ..hmm.batch import pad_batch
from ..configs.baselines import TSBNConfig
from ..registry import register_kind
from .common import Baseline, as_key, check_sample_args, check_sequences, float_dtype, jit, timer

__all__ = ["TSBN", "TSBNParams", "init_params", "log_weights", "exact_bound", "exact_log_likelihood", "BOUND_CHUNK"]

_LOG_2PI = math.log(2.0 * math.pi)
_MIN_LOG_VAR = math.log(1e-4)                    # variance floor of the visible units (z-units squared)
BOUND_CHUNK = 64
"""Most importance-weighted paths :meth:`TSBN.score` draws at once (the default ``num_bound_samples``)."""


class TSBNParams(NamedTuple):
    """Generative (``W1, W3, b, W2, W4, c, log_var``) and recognition (``U1, U2, U3, d``) weights.

    Shapes: ``W1 (H, H)``, ``W3 (D, H)``, ``b (H,)``, ``W2 (H, D)``, ``W4 (D, D)``, ``c (D,)``,
    ``log_var (D,)``; ``U1 (H, H)``, ``U2 (D, H)``, ``U3 (D, H)``, ``d (H,)``.
    """

    W1: jax.Array
    W3: jax.Array
    b: jax.Array
    W2: jax.Array
    W4: jax.Array
    c: jax.Array
    log_var: jax.Array
    U1: jax.Array
    U2: jax.Array
    U3: jax.Array
    d: jax.Array


GENERATIVE = ("W1", "W3", "b", "W2", "W4", "c", "log_var")


def init_params(key, num_hidden: int, emission_dim: int, *, scale: float = 0.01, dtype=jnp.float32) -> TSBNParams:
    """Small random weights, zero biases, unit visible variance."""
    h, d = int(num_hidden), int(emission_dim)
    shapes = {"W1": (h, h), "W3": (d, h), "b": (h,), "W2": (h, d), "W4": (d, d), "c": (d,), "log_var": (d,),
              "U1": (h, h), "U2": (d, h), "U3": (d, h), "d": (h,)}
    keys = jax.random.split(key, len(shapes))
    out = {}
    for k, (name, shape) in zip(keys, shapes.items()):
        out[name] = (scale * jax.random.normal(k, shape, dtype) if len(shape) == 2 else jnp.zeros(shape, dtype))
    return TSBNParams(**out)


def _log_var(p: TSBNParams):
    return jnp.maximum(p.log_var, _MIN_LOG_VAR)


def _log_bernoulli(h, logits):
    return jnp.sum(h * logits - jax.nn.softplus(logits), axis=-1)


def _log_normal(v, mean, log_var):
    return -0.5 * jnp.sum(_LOG_2PI + log_var + (v - mean) ** 2 * jnp.exp(-log_var), axis=-1)


def _step_terms(p: TSBNParams, h_prev, v_prev, h, v):
    """``(log p(h_t | ...), log p(v_t | h_t, v_{t-1}), log q(h_t | ...))`` of one frame."""
    prior_logits = h_prev @ p.W1 + v_prev @ p.W3 + p.b
    mean = h @ p.W2 + v_prev @ p.W4 + p.c
    q_logits = h_prev @ p.U1 + v @ p.U2 + v_prev @ p.U3 + p.d
    return _log_bernoulli(h, prior_logits), _log_normal(v, mean, _log_var(p)), _log_bernoulli(h, q_logits)


def _path_terms(p: TSBNParams, x, mask, uniforms):
    """Draw one path ``h ~ q(h | x)`` (``uniforms (T, H)``) and return ``(log p(x, h), log q(h | x))``
    summed over the valid frames of ``x (T, D)``."""
    hdim = p.b.shape[0]

    def step(carry, inp):
        h_prev, v_prev = carry
        v, m, u = inp
        q_logits = h_prev @ p.U1 + v @ p.U2 + v_prev @ p.U3 + p.d
        h = jax.lax.stop_gradient((u < jax.nn.sigmoid(q_logits)).astype(x.dtype))
        lph, lpv, lq = _step_terms(p, h_prev, v_prev, h, v)
        w = m.astype(x.dtype)
        return (h, v), (w * (lph + lpv), w * lq)

    init = (jnp.zeros((hdim,), x.dtype), jnp.zeros((x.shape[1],), x.dtype))
    _, (lp, lq) = jax.lax.scan(step, init, (x, mask, uniforms))
    return jnp.sum(lp), jnp.sum(lq)


def log_weights(p: TSBNParams, x, mask, uniforms):
    """``(log p(x, h_k), log q(h_k | x))`` for ``K`` paths: ``uniforms (K, T, H)`` -> two ``(K,)`` arrays."""
    return jax.vmap(lambda u: _path_terms(p, x, mask, u))(uniforms)


def _paths(hdim: int, t: int) -> np.ndarray:
    bits = (np.arange(2 ** (hdim * t))[:, None] >> np.arange(hdim * t)[None, :]) & 1
    return bits.reshape(-1, t, hdim).astype(np.float64)


def _exact_terms(p: TSBNParams, x):
    """Every hidden path of a tiny model: ``(log p(x, h), log q(h | x))`` for all ``2^(H T)`` paths."""
    hdim, t = p.b.shape[0], x.shape[0]
    paths = jnp.asarray(_paths(hdim, t), x.dtype)

    def one(hs):
        def step(carry, inp):
            h_prev, v_prev = carry
            h, v = inp
            lph, lpv, lq = _step_terms(p, h_prev, v_prev, h, v)
            return (h, v), (lph + lpv, lq)

        init = (jnp.zeros((hdim,), x.dtype), jnp.zeros((x.shape[1],), x.dtype))
        _, (lp, lq) = jax.lax.scan(step, init, (hs, x))
        return jnp.sum(lp), jnp.sum(lq)

    return jax.vmap(one)(paths)


def exact_log_likelihood(p: TSBNParams, x):
    """:math:`\\log p(x) = \\log\\sum_h p(x, h)` by enumerating every hidden path (tiny models only)."""
    lp, _ = _exact_terms(p, x)
    return jax.scipy.special.logsumexp(lp)


def exact_bound(p: TSBNParams, x):
    """The lower bound :math:`\\sum_h q(h\\mid x)[\\log p(x, h) - \\log q(h\\mid x)]` by enumeration (tiny models only)."""
    lp, lq = _exact_terms(p, x)
    return jnp.sum(jnp.exp(lq) * (lp - lq))


def _surrogate(p: TSBNParams, x, mask, uniforms):
    """Per-sequence surrogate whose gradient is the estimator: generative parts pathwise (exact for
    each path), recognition parts by the score function with a leave-one-out baseline over ``K``."""
    lp, lq = log_weights(p, x, mask, uniforms)
    signal = jax.lax.stop_gradient(lp - lq)
    k = signal.shape[0]
    baseline = (jnp.sum(signal) - signal) / max(k - 1, 1)
    centred = signal - baseline if k > 1 else signal
    return jnp.mean(lp - jax.lax.stop_gradient(lq) + centred * lq), jnp.mean(signal)


@lru_cache(maxsize=16)
def _optimizer(learning_rate: float, clip: float) -> optax.GradientTransformation:
    # One object per setting: the (static) optimizer of _train_step then compiles once, not per fit.
    return optax.chain(optax.clip_by_global_norm(clip), optax.adam(learning_rate))


@jit(static_argnames=("optimizer",))
def _train_step(params, opt_state, x, mask, uniforms, optimizer):
    frames = jnp.sum(mask).astype(x.dtype)

    def loss(pp):
        sur, bound = jax.vmap(lambda xn, mn, un: _surrogate(pp, xn, mn, un))(x, mask, uniforms)
        return -jnp.sum(sur) / frames, jnp.sum(bound) / frames

    (_, bound), grads = jax.value_and_grad(loss, has_aux=True)(params)
    with jax.numpy_dtype_promotion("standard"):        # optax mixes its int32 step count with floats
        updates, opt_state = optimizer.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state, bound


@jit
def _iw_bound(params, x, mask, uniforms):
    """Importance-weighted bound per sequence: ``x (N, T, D)``, ``uniforms (N, K, T, H)`` -> ``(N,)``."""
    def one(xn, mn, un):
        lp, lq = log_weights(params, xn, mn, un)
        return jax.scipy.special.logsumexp(lp - lq) - jnp.log(lp.shape[0])

    return jax.vmap(one)(x, mask, uniforms)


@jit(static_argnames=("chunk",))
def _iw_bound_chunked(params, x, mask, key, num_samples, *, chunk: int):
    """:func:`_iw_bound` with ``num_samples`` paths per sequence drawn ``chunk`` at a time (block ``c``:
    ``uniform(fold_in(key, c), (N, chunk, T, H))``, paths past ``num_samples`` in the last block left
    out) and combined by a running log-sum-exp: memory of ``chunk`` paths, whatever ``num_samples``."""
    n, t, h = x.shape[0], x.shape[1], params.b.shape[0]

    def body(c, acc):
        u = jax.random.uniform(jax.random.fold_in(key, c), (n, chunk, t, h), x.dtype)
        lp, lq = jax.vmap(lambda xn, mn, un: log_weights(params, xn, mn, un))(x, mask, u)     # (N, chunk)
        valid = c * chunk + jnp.arange(chunk, dtype=num_samples.dtype) < num_samples
        w = jnp.where(valid[None, :], lp - lq, -jnp.inf)
        return jnp.logaddexp(acc, jax.scipy.special.logsumexp(w, axis=1))

    num_chunks = (num_samples + (chunk - 1)) // chunk
    acc = jax.lax.fori_loop(jnp.zeros_like(num_chunks), num_chunks, body, jnp.full((n,), -jnp.inf, x.dtype))
    return acc - jnp.log(num_samples.astype(x.dtype))


@jit(static_argnames=("num_iters",))
def _reconstruct(params, x, observed, fill, *, num_iters: int):
    """Fixed point: mean-field recognition probabilities given the filled frames, then each frame's
    generative mean replaces the hidden entries."""
    hdim = params.b.shape[0]

    def means(xf):
        def step(carry, v):
            h_prev, v_prev = carry
            h = jax.nn.sigmoid(h_prev @ params.U1 + v @ params.U2 + v_prev @ params.U3 + params.d)
            return (h, v), h @ params.W2 + v_prev @ params.W4 + params.c

        _, mu = jax.lax.scan(step, (jnp.zeros((hdim,), x.dtype), jnp.zeros((x.shape[1],), x.dtype)), xf)
        return mu

    def body(xf, _):
        return jnp.where(observed, x, means(xf)), None

    out, _ = jax.lax.scan(body, jnp.where(observed, x, fill), None, length=num_iters)
    return out


@jit(static_argnames=("num_timesteps",))
def _sample(params, key, num_timesteps: int):
    hdim, d = params.b.shape[0], params.c.shape[0]
    std = jnp.exp(0.5 * _log_var(params))

    def step(carry, k):
        h_prev, v_prev = carry
        ku, kn = jax.random.split(k)
        p_on = jax.nn.sigmoid(h_prev @ params.W1 + v_prev @ params.W3 + params.b)
        h = (jax.random.uniform(ku, p_on.shape, p_on.dtype) < p_on).astype(p_on.dtype)
        v = h @ params.W2 + v_prev @ params.W4 + params.c + std * jax.random.normal(kn, (d,), p_on.dtype)
        return (h, v), v

    dtype = params.c.dtype
    _, x = jax.lax.scan(step, (jnp.zeros((hdim,), dtype), jnp.zeros((d,), dtype)),
                        jax.random.split(key, num_timesteps))
    return x


@register_kind("tsbn")
class TSBN(Baseline):
    """Temporal sigmoid belief network with Gaussian visibles (Gan et al. 2015), trained by the
    variational bound with a recognition model and a leave-one-out score-function estimator.

    Args:
        num_hidden: binary hidden units H (Gan et al. use 100 for CMU motion).
        num_epochs: passes over the training sequences.
        batch_size: sequences per Adam step.
        num_samples: hidden paths per sequence and step (``K`` of the estimator, >= 2).
        learning_rate: Adam step size.
        clip: global gradient-norm clipping.
        init_scale: standard deviation of the initial weights.
        num_meanfield: fixed-point iterations of :meth:`reconstruct`.
        num_bound_samples: paths of the importance-weighted bound in :meth:`score` (drawn
            :data:`BOUND_CHUNK` at a time: memory does not grow with it, run time does).
        seed: seed of initialisation, minibatch order and path sampling.
    """

    method = "tsbn"
    has_likelihood = True
    likelihood_is_bound = True
    """:meth:`score` is the importance-weighted *lower bound* on the log-likelihood."""

    def __init__(self, num_hidden: int = 100, *, num_epochs: int = 300, batch_size: int = 16, num_samples: int = 4,
                 learning_rate: float = 3e-3, clip: float = 10.0, init_scale: float = 0.01, num_meanfield: int = 20,
                 num_bound_samples: int = 64, seed: int = 0):
        self._use_config(TSBNConfig(**{k: v for k, v in locals().items() if k != "self"}))
        self.params: TSBNParams | None = None
        self.frame_mean: np.ndarray | None = None
        self.info = None
        self._fitted = False

    # ------------------------------------------------------------------ config / state

    def _state_arrays(self) -> dict:
        return {**{f"param_{k}": np.asarray(v) for k, v in self.params._asdict().items()},
                "frame_mean": self.frame_mean}

    def _set_state(self, arrays, state) -> None:
        p = {k: np.asarray(arrays[f"param_{k}"]) for k in TSBNParams._fields}
        if p["W2"].ndim != 2:
            raise ModelFileError(f"TSBN array param_W2 must be 2-D, got shape {p['W2'].shape}")
        h, d = p["W2"].shape
        expected = {"W1": (h, h), "W3": (d, h), "b": (h,), "W2": (h, d), "W4": (d, d), "c": (d,), "log_var": (d,),
                    "U1": (h, h), "U2": (d, h), "U3": (d, h), "d": (h,)}
        for k, shape in expected.items():
            if p[k].shape != shape or h != self.num_hidden:
                raise ModelFileError(f"TSBN array param_{k} has shape {p[k].shape}; num_hidden={self.num_hidden} "
                                     f"and D={d} imply {shape}")
        self.params = TSBNParams(**{k: jnp.asarray(v) for k, v in p.items()})
        self.frame_mean = np.asarray(arrays["frame_mean"])

    @property
    def emission_dim(self) -> int:
        self._require_fitted("emission_dim")
        return int(self.params.c.shape[0])

    # ------------------------------------------------------------------ learning

    def fit(self, sequences, *, callback=None, progress: bool = True) -> "TSBN":
        """Maximise the variational bound on ``sequences`` (list of ``(T_n, D)``, ``T_n >= 2``)."""
        seqs = check_sequences(sequences, min_frames=2)
        dtype = float_dtype(seqs[0])
        start = timer()
        x, mask = pad_batch(seqs, dtype=np.dtype(dtype))
        x, mask = jnp.asarray(x), jnp.asarray(mask)
        n, t, d = x.shape
        key = jax.random.PRNGKey(self.seed)
        k_init, k_train = jax.random.split(key)
        params = init_params(k_init, self.num_hidden, d, scale=self.init_scale, dtype=dtype)
        optimizer = _optimizer(float(self.learning_rate), float(self.clip))
        opt_state = optimizer.init(params)
        b = min(self.batch_size, n)
        steps = -(-n // b)
        rng = np.random.default_rng(self.seed)
        bounds = []
        bar = progress_bar(range(self.num_epochs), desc="tsbn", unit="epoch", disable=not progress)
        for epoch in bar:
            order = rng.permutation(n)
            order = np.concatenate([order, order[: steps * b - n]])
            total = 0.0
            for s in range(steps):
                idx = jnp.asarray(order[s * b:(s + 1) * b])
                u = jax.random.uniform(jax.random.fold_in(k_train, epoch * steps + s),
                                       (b, self.num_samples, t, self.num_hidden), dtype)
                params, opt_state, bound = _train_step(params, opt_state, x[idx], mask[idx], u, optimizer)
                total += float(bound)
            bounds.append(total / steps)
            if callback is not None:
                callback(epoch + 1, bounds[-1])
            if progress and epoch % 10 == 0:
                bar.set_postfix(bound=f"{bounds[-1]:.3f}")
        bar.close()
        bounds = np.asarray(bounds)
        if not np.all(np.isfinite(bounds)):
            raise InvalidValueError("TSBN training diverged (non-finite bound); lower learning_rate")
        self.params = params
        self.frame_mean = np.mean(np.concatenate(seqs), axis=0)
        # FitInfo.loss is minimised by convention: the negative per-frame bound
        self.info = self._fit_info(-bounds, self.num_epochs, timer() - start,
                                   details={"objective": "negative variational bound per frame"})
        self._fitted = True
        return self

    # ------------------------------------------------------------------ inference

    def score(self, sequences, *, adapt: bool = True, num_samples: int | None = None, key=None):
        """Importance-weighted lower bound on each sequence's log-likelihood (:class:`~posehmm.models.base.Score`,
        per frame and total), with ``num_samples`` paths (default ``num_bound_samples``) drawn under
        ``key`` (default: from the model's seed). A **bound**: compare it with exact log-likelihoods
        only as such. ``adapt`` is accepted for the common interface and ignored (nothing is adapted).

        Up to :data:`BOUND_CHUNK` paths are drawn in one block (``uniform(key, (N, K, T, H))``);
        more are drawn :data:`BOUND_CHUNK` at a time, block ``c`` from ``fold_in(key, c)``, so memory
        stays that of :data:`BOUND_CHUNK` paths and run time grows linearly with ``num_samples``."""
        del adapt
        from ..models.base import make_score

        self._require_fitted("score")
        seqs = check_sequences(sequences, min_frames=1, emission_dim=self.emission_dim)
        k = num_samples or self.num_bound_samples                 # None or 0 (the CLI's "no --mc"): the default
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k < 2 ** 31 - BOUND_CHUNK:
            raise InvalidValueError(f"TSBN score: num_samples must be an int >= 1 (and below 2**31), got {k!r}")
        k = int(k)
        dtype = self.params.c.dtype
        x, mask = pad_batch(seqs, dtype=np.dtype(dtype))
        x, mask = jnp.asarray(x), jnp.asarray(mask)
        key = as_key(self.seed + 1 if key is None else key)
        if k <= BOUND_CHUNK:
            u = jax.random.uniform(key, (x.shape[0], k, x.shape[1], self.num_hidden), dtype)
            ll = _iw_bound(self.params, x, mask, u)
        else:
            ll = _iw_bound_chunked(self.params, x, mask, key, jnp.asarray(k, jnp.int32), chunk=BOUND_CHUNK)
        return make_score(np.asarray(ll, np.float64), [s.shape[0] for s in seqs])

    def _reconstruct_one(self, x, obs) -> np.ndarray:
        dtype = self.params.c.dtype
        out = _reconstruct(self.params, jnp.asarray(x, dtype), jnp.asarray(obs), jnp.asarray(self.frame_mean, dtype),
                           num_iters=self.num_meanfield)
        return np.asarray(out)

    def _sample_list(self, seed_or_key, num_sequences: int, num_timesteps: int) -> list[np.ndarray]:
        """Ancestral samples of ``num_timesteps`` frames from :math:`h_0 = 0, v_0 = 0`."""
        self._require_fitted("sample")
        n, t = check_sample_args(num_sequences, num_timesteps)
        keys = jax.random.split(as_key(seed_or_key), n)
        return list(np.asarray(jax.vmap(lambda k: _sample(self.params, k, t))(keys)))
