"""Gaussian Process Dynamical Model (Wang, Fleet & Hertzmann, PAMI 2008): the reconstruction baseline.

Training frames :math:`Y\\in\\mathbb R^{N\\times D}` (centred) get latent positions
:math:`X\\in\\mathbb R^{N\\times d}` (``d = 3``). Two Gaussian processes tie them together:

* observation map :math:`Y\\mid X`, per channel, kernel
  :math:`k_Y(x,x') = \\beta_1\\exp(-\\tfrac{\\beta_2}2\\lVert x-x'\\rVert^2) + \\beta_3^{-1}\\delta_{xx'}`;
* latent dynamics :math:`x_t\\mid x_{t-1}`, per latent dimension, kernel
  :math:`k_X(x,x') = \\alpha_1\\exp(-\\tfrac{\\alpha_2}2\\lVert x-x'\\rVert^2)
  + \\alpha_3 x^\\top x' + \\alpha_4^{-1}\\delta_{xx'}`
  over the pairs :math:`(x_{t-1}, x_t)` within each sequence; the first latent of every
  sequence has prior :math:`\\mathcal N(0, I)`.

MAP learning minimises, over :math:`X`, :math:`\\beta` and :math:`\\alpha` (the paper's eq. (16), with its
:math:`p(\\bar\\alpha)\\propto\\prod_i\\alpha_i^{-1}`, :math:`p(\\bar\\beta)\\propto\\prod_i\\beta_i^{-1}` and unit
channel scales :math:`W = I`, which z-scored data make natural)

.. math:: \\mathcal L = \\tfrac D2\\ln|K_Y| + \\tfrac12\\operatorname{tr}(K_Y^{-1}YY^\\top)
   + \\lambda\\big[\\tfrac d2\\ln|K_X| + \\tfrac12\\operatorname{tr}(K_X^{-1}X_{out}X_{out}^\\top)\\big]
   + \\tfrac12\\sum_{\\text{seq}}\\lVert x_1\\rVert^2 + \\sum_i\\ln\\alpha_i + \\sum_i\\ln\\beta_i,

with :math:`\\lambda = D/d` by default (the paper's "balanced GPDM", §4.1, which keeps the latent
trajectories smooth when D is much larger than d). The hyperparameters are optimised in log
space; the latents start at PCA scores plus a small seeded perturbation (standard deviation
:data:`INIT_NOISE`, so the seed picks the start). Optimiser: SciPy L-BFGS-B on a jitted JAX value-and-grad.
Training cost is :math:`O(N^3)`: when there are more than ``max_frames`` training frames, every
sequence is cut to its central contiguous segment, all by the same fraction, so that the
dynamics keep the data's frame rate (subsampling in time would learn steps of several frames).

Reconstruction of a test sequence with hidden entries: its latent trajectory :math:`Z` is found by
minimising the negative log of the GP predictive densities of the **observed** entries given
:math:`Z` plus the dynamics prior :math:`\\prod_t\\mathcal N(z_t\\mid\\mu_X(z_{t-1}),\\sigma_X^2(z_{t-1})I)`
(model fixed, each latent started at the latent of the training frame nearest in the observed
channels); the hidden entries are then the GP mean :math:`\\mu_Y(z_t)`. Synthesis iterates the mean
dynamics :math:`z_{t+1}=\\mu_X(z_t)` from a training latent (optionally adding the predictive noise).

Same seed, same numbers, whatever the number of cores: every sum over the training frames runs in
a fixed order. Squared distances and inner products of latents are elementwise sums over the
``d`` latent dimensions (a matrix product there would have a gradient that contracts over all
``N`` frames); products that contract over ``N`` go through :func:`_matmul` (blocks of
:data:`K_BLOCK`, summed in sequence); the GP terms' gradient is the closed form
:math:`\\partial/\\partial K = \\tfrac12(cK^{-1} - K^{-1}TT^\\top K^{-1})` from the Cholesky
factor (:func:`gp_fit_terms`), not the autodiff of the Cholesky; the LAPACK/BLAS calls run
single-threaded (:func:`~posehmm.baselines.common.blas_single_thread`) and the programs without
YNNPACK (:func:`~posehmm.baselines.common.xla_options`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.scipy.linalg import cho_solve, solve_triangular

from .._progress import progress_bar
from ..errors import InvalidValueError, ModelFileError
from ..configs.baselines import GPDMConfig
from ..registry import register_kind
from .common import (Baseline, blas_single_thread, check_reconstruct_inputs, check_sample_args,
                     check_sequences, float_dtype, host_rng, jit, timer)

__all__ = ["GPDM", "GPDMParams", "neg_log_posterior", "gp_fit_terms", "sequence_pairs", "INIT_NOISE", "K_BLOCK"]

_T_BUCKET = 32  # test sequences are padded to a multiple of this many frames in reconstruct
_LOG_BOUND = 9.0  # |log hyperparameter| <= this in L-BFGS-B (keeps kernels well conditioned)
INIT_NOISE = 0.01
"""Standard deviation of the seeded Gaussian perturbation added to the (unit-variance) PCA latents
that start training: small against the latent scale, so every seed starts from the PCA
solution's basin, yet a different seed gives a different L-BFGS-B path."""
K_BLOCK = 64
"""Longest contraction :func:`_matmul` hands to one dot: shorter than any cache block Eigen's CPU
matrix product picks (which depends on the thread count and the L1 size), so each block is
summed in one pass whatever the machine's cores."""


class GPDMParams(NamedTuple):
    """GPDM parameters.

    Attributes:
        latents: ``(N, d)`` latent positions of the training frames.
        log_obs: ``(3,)`` :math:`\\ln(\\beta_1, \\beta_2, \\beta_3)`: observation RBF amplitude, inverse
            squared length-scale and noise precision.
        log_dyn: ``(4,)`` :math:`\\ln(\\alpha_1,\\ldots,\\alpha_4)`: dynamics RBF amplitude, inverse squared
            length-scale, linear-term weight and noise precision.
    """

    latents: jax.Array
    log_obs: jax.Array
    log_dyn: jax.Array


def sequence_pairs(lengths) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row indices into the stacked frames: ``(inputs, outputs)`` of the dynamics pairs and the first frames."""
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    ins = np.concatenate([o + np.arange(n - 1) for o, n in zip(offsets, lengths)])
    return ins, ins + 1, offsets


def _sqdist(a, b):
    """``(n, m)`` squared distances of the rows of ``a (n, d)`` and ``b (m, d)``, summed over the
    ``d`` columns elementwise (exactly 0 on coinciding rows; no matrix product, whose gradient
    would contract over ``n`` or ``m``)."""
    diff = a[:, None, :] - b[None, :, :]
    return jnp.sum(diff * diff, axis=-1)


def _inner(a, b):
    """``(n, m)`` inner products of the rows of ``a (n, d)`` and ``b (m, d)`` (``a @ b.T``, as an
    elementwise sum over the ``d`` columns, for the reason of :func:`_sqdist`)."""
    return jnp.sum(a[:, None, :] * b[None, :, :], axis=-1)


def _matmul(a, b):
    """``a (m, k) @ b (k, n)`` with the sum over ``k`` in a fixed order: blocks of :data:`K_BLOCK`
    (zero-padded), one dot each, then the block products summed one after the other. XLA's CPU
    dot with a long contraction rounds differently with another number of threads."""
    k = a.shape[-1]
    if k <= K_BLOCK:
        return a @ b
    blocks = -(-k // K_BLOCK)
    pad = blocks * K_BLOCK - k
    ab = jnp.pad(a, ((0, 0), (0, pad))).reshape(a.shape[0], blocks, K_BLOCK).transpose(1, 0, 2)
    bb = jnp.pad(b, ((0, pad), (0, 0))).reshape(blocks, K_BLOCK, b.shape[1])

    def add(acc, blk):
        return acc + blk[0] @ blk[1], None

    out, _ = lax.scan(add, ab[0] @ bb[0], (ab[1:], bb[1:]))
    return out


def _obs_kernel(log_obs, a, b):
    return jnp.exp(log_obs[0]) * jnp.exp(-0.5 * jnp.exp(log_obs[1]) * _sqdist(a, b))


def _dyn_kernel(log_dyn, a, b):
    return (jnp.exp(log_dyn[0]) * jnp.exp(-0.5 * jnp.exp(log_dyn[1]) * _sqdist(a, b))
            + jnp.exp(log_dyn[2]) * _inner(a, b))


@jax.custom_vjp
def gp_fit_terms(k, targets):
    """``0.5 * c * ln|K| + 0.5 * tr(K^-1 T T^T)`` for a symmetric positive definite ``K (n, n)`` and
    targets ``T (n, c)``, from the Cholesky factor of ``K``.

    Its gradient is the closed form :math:`\\bar K = \\tfrac12(cK^{-1} - AA^\\top)`,
    :math:`\\bar T = A` with :math:`A = K^{-1}T` (symmetrised, as ``K`` enters only through its
    symmetric part), all from triangular solves; JAX's autodiff of the Cholesky would multiply
    ``n x n`` matrices, a contraction over ``n`` whose rounding depends on the thread count.
    """
    return _gp_fit_fwd(k, targets)[0]


def _gp_fit_fwd(k, targets):
    chol = jnp.linalg.cholesky(k)
    white = solve_triangular(chol, targets, lower=True)  # tr(K^-1 T T^T) = |L^-1 T|_F^2
    value = targets.shape[1] * jnp.sum(jnp.log(jnp.diagonal(chol))) + 0.5 * jnp.sum(white * white)
    return value, (chol, white)


def _gp_fit_bwd(res, g):
    chol, white = res
    n, c = white.shape
    alpha = solve_triangular(chol, white, lower=True, trans=1)            # K^-1 T
    k_inv = cho_solve((chol, True), jnp.eye(n, dtype=chol.dtype))
    gk = 0.5 * (c * k_inv - _matmul(alpha, alpha.T))
    return g * 0.5 * (gk + gk.T), g * alpha


gp_fit_terms.defvjp(_gp_fit_fwd, _gp_fit_bwd)


def _gp_fit_terms(kernel, log_h, noise_log_precision, x, targets, jitter):
    """:func:`gp_fit_terms` for K = kernel(x, x) + noise I."""
    k = kernel(log_h, x, x) + (jnp.exp(-noise_log_precision) + jitter) * jnp.eye(x.shape[0], dtype=x.dtype)
    return gp_fit_terms(k, targets)


def neg_log_posterior(params: GPDMParams, y, in_idx, out_idx, first_idx, dynamics_weight, jitter):
    """:math:`\\mathcal L` of the module docstring (constants dropped); ``y (N, D)`` centred frames."""
    x = params.latents
    obs = _gp_fit_terms(_obs_kernel, params.log_obs, params.log_obs[2], x, y, jitter)
    dyn = _gp_fit_terms(_dyn_kernel, params.log_dyn, params.log_dyn[3], x[in_idx], x[out_idx], jitter)
    init = 0.5 * jnp.sum(x[first_idx] ** 2)
    return obs + dynamics_weight * dyn + init + jnp.sum(params.log_obs) + jnp.sum(params.log_dyn)


def _unflatten(theta, num_frames: int, latent_dim: int) -> GPDMParams:
    k = num_frames * latent_dim
    return GPDMParams(theta[:k].reshape(num_frames, latent_dim), theta[k:k + 3], theta[k + 3:k + 7])


@jit(static_argnames=("latent_dim",))
def _train_value_and_grad(theta, y, in_idx, out_idx, first_idx, dynamics_weight, jitter, *, latent_dim: int):
    def f(th):
        return neg_log_posterior(_unflatten(th, y.shape[0], latent_dim), y, in_idx, out_idx, first_idx,
                                 dynamics_weight, jitter)

    return jax.value_and_grad(f)(theta)


class _Predictor(NamedTuple):
    """Cached GP solves for prediction (derived from the fitted parameters, never stored)."""

    latents: jax.Array      # (N, d)
    obs_chol: jax.Array     # (N, N) Cholesky of K_Y
    obs_alpha: jax.Array    # (N, D) K_Y^-1 Y
    dyn_inputs: jax.Array   # (M, d)
    dyn_chol: jax.Array     # (M, M)
    dyn_alpha: jax.Array    # (M, d) K_X^-1 X_out
    log_obs: jax.Array
    log_dyn: jax.Array


@jit
def _make_predictor(params: GPDMParams, y, in_idx, out_idx, jitter) -> _Predictor:
    x = params.latents
    eye_n = jnp.eye(x.shape[0], dtype=x.dtype)
    k_y = _obs_kernel(params.log_obs, x, x) + (jnp.exp(-params.log_obs[2]) + jitter) * eye_n
    c_y = jnp.linalg.cholesky(k_y)
    xin = x[in_idx]
    k_x = _dyn_kernel(params.log_dyn, xin, xin) + (jnp.exp(-params.log_dyn[3]) + jitter) * jnp.eye(
        xin.shape[0], dtype=x.dtype)
    c_x = jnp.linalg.cholesky(k_x)
    return _Predictor(x, c_y, cho_solve((c_y, True), y), xin, c_x, cho_solve((c_x, True), x[out_idx]),
                      params.log_obs, params.log_dyn)


def _predict_obs(pred: _Predictor, z):
    """GP predictive mean ``(T, D)`` (centred) and variance ``(T,)`` of frames at latents ``z (T, d)``."""
    ks = _obs_kernel(pred.log_obs, z, pred.latents)
    v = solve_triangular(pred.obs_chol, ks.T, lower=True)
    var = jnp.exp(pred.log_obs[0]) - jnp.sum(v * v, axis=0) + jnp.exp(-pred.log_obs[2])
    return _matmul(ks, pred.obs_alpha), jnp.maximum(var, jnp.exp(-pred.log_obs[2]))


def _predict_dyn(pred: _Predictor, z):
    """Mean ``(T, d)`` and variance ``(T,)`` of the next latent given ``z (T, d)``."""
    ks = _dyn_kernel(pred.log_dyn, z, pred.dyn_inputs)
    v = solve_triangular(pred.dyn_chol, ks.T, lower=True)
    prior = jnp.exp(pred.log_dyn[0]) + jnp.exp(pred.log_dyn[2]) * jnp.sum(z * z, axis=-1)
    var = prior - jnp.sum(v * v, axis=0) + jnp.exp(-pred.log_dyn[3])
    return _matmul(ks, pred.dyn_alpha), jnp.maximum(var, jnp.exp(-pred.log_dyn[3]))


def reconstruction_objective(pred: _Predictor, z, y, observed, valid):
    """Negative log density of the observed entries of ``y (T, D)`` (centred) and of the latent
    trajectory ``z (T, d)`` under the learned dynamics; ``valid (T,)`` marks real (not padded) frames."""
    mean, var = _predict_obs(pred, z)
    obs = observed.astype(z.dtype)
    r = obs * (y - mean)
    fit = 0.5 * jnp.sum(r * r / var[:, None]) + 0.5 * jnp.sum(jnp.sum(obs, axis=1) * jnp.log(var))
    m, v = _predict_dyn(pred, z[:-1])
    pair = valid[1:].astype(z.dtype)
    dyn = 0.5 * jnp.sum(pair[:, None] * (z[1:] - m) ** 2 / v[:, None]) + 0.5 * z.shape[1] * jnp.sum(pair * jnp.log(v))
    return fit + dyn + 0.5 * jnp.sum(z[0] ** 2)


@jit
def _recon_value_and_grad(flat_z, pred: _Predictor, y, observed, valid):
    shape = (y.shape[0], pred.latents.shape[1])
    return jax.value_and_grad(lambda f: reconstruction_objective(pred, f.reshape(shape), y, observed, valid))(flat_z)


@jit
def _predict_frames(pred: _Predictor, z):
    return _predict_obs(pred, z)[0]


@jit
def _generate(pred: _Predictor, z0, noise):
    """Latent rollouts from ``z0 (N, d)``; ``noise (N, T, d)`` standard normals scaled by the predictive
    std (zeros for mean prediction). Returns frames ``(N, T, D)`` (centred)."""

    def one(z_start, eps):
        def f(z, e):
            m, v = _predict_dyn(pred, z[None])
            z_next = m[0] + jnp.sqrt(v[0]) * e
            return z_next, z_next

        _, zs = lax.scan(f, z_start, eps)
        return _predict_obs(pred, zs)[0]

    return jax.vmap(one)(z0, noise)


@register_kind("gpdm")
class GPDM(Baseline):
    """Gaussian Process Dynamical Model with MAP-learned latents and kernel hyperparameters.

    Args:
        latent_dim: latent dimension d (the paper: 3).
        num_iters: L-BFGS-B iterations of training.
        recon_iters: L-BFGS-B iterations of the test-latent optimisation in :meth:`reconstruct`.
        max_frames: training frames kept (above it, every sequence is cut to its central segment,
            all by the same fraction).
        dynamics_weight: :math:`\\lambda`; ``None`` means the balanced choice ``D / d``.
        jitter: added to kernel diagonals; ``None`` means 1e-6 in float64, 1e-4 in float32.
        seed: seed of the start of training: a Gaussian perturbation of standard deviation
            :data:`INIT_NOISE` added to the unit-variance PCA latents (``numpy.random.default_rng(seed)``).
            L-BFGS-B is deterministic from there, so two seeds end at different (nearby or
            equally good) optima and the same seed gives the same model, bit for bit, whatever
            the number of cores. :meth:`sample` takes its own seed.

    References:
        Wang, Fleet & Hertzmann (2008), "Gaussian process dynamical models for human motion",
        IEEE TPAMI 30(2); method.md §6.
    """

    method = "gpdm"

    def __init__(self, latent_dim: int = 3, *, num_iters: int = 300, recon_iters: int = 200, max_frames: int = 600,
                 dynamics_weight: float | None = None, jitter: float | None = None, seed: int = 0):
        self._use_config(GPDMConfig(**{k: v for k, v in locals().items() if k != "self"}))
        self.params: GPDMParams | None = None
        self.y: np.ndarray | None = None
        self.y_mean: np.ndarray | None = None
        self.lengths: np.ndarray | None = None
        self.info = None
        self._pred: _Predictor | None = None
        self._fitted = False

    # ------------------------------------------------------------------ config / state

    def _state_arrays(self) -> dict:
        return {"latents": np.asarray(self.params.latents), "log_obs": np.asarray(self.params.log_obs),
                "log_dyn": np.asarray(self.params.log_dyn), "y": self.y, "y_mean": self.y_mean,
                "lengths": self.lengths}

    def _set_state(self, arrays, state) -> None:
        self.params = GPDMParams(jnp.asarray(arrays["latents"]), jnp.asarray(arrays["log_obs"]),
                                 jnp.asarray(arrays["log_dyn"]))
        self.y, self.y_mean = np.asarray(arrays["y"]), np.asarray(arrays["y_mean"])
        self.lengths = np.asarray(arrays["lengths"]).astype(np.int64)
        n = int(self.lengths.sum())
        if self.params.latents.shape != (n, self.latent_dim) or self.y.shape[0] != n or self.y.ndim != 2:
            raise ModelFileError(f"GPDM arrays disagree: latents {self.params.latents.shape}, y {self.y.shape}, "
                                 f"sequence lengths summing to {n}, latent_dim={self.latent_dim}")
        self._pred = None

    @property
    def emission_dim(self) -> int:
        self._require_fitted("emission_dim")
        return int(self.y.shape[1])

    def _jitter(self, dtype) -> float:
        if self.jitter is not None:
            return self.jitter
        return 1e-6 if jnp.dtype(dtype) == jnp.float64 else 1e-4

    def _predictor(self) -> _Predictor:
        if self._pred is None:
            ins, outs, _ = sequence_pairs(self.lengths)
            dtype = self.params.latents.dtype
            # JAX dispatches asynchronously: block inside the single-thread context, else the
            # Cholesky may run after it has exited (and round differently with more threads).
            with blas_single_thread():
                self._pred = jax.block_until_ready(_make_predictor(
                    self.params, jnp.asarray(self.y, dtype), jnp.asarray(ins), jnp.asarray(outs),
                    jnp.asarray(self._jitter(dtype), dtype)))
        return self._pred

    # ------------------------------------------------------------------ learning

    def fit(self, sequences, *, callback=None, progress: bool = True) -> "GPDM":
        """MAP fit on ``sequences`` (list of ``(T_n, D)``), subsampled in time to ``max_frames`` frames."""
        from scipy.optimize import minimize
        seqs = check_sequences(sequences, min_frames=2)
        dtype = float_dtype(seqs[0])
        start = timer()
        total = sum(x.shape[0] for x in seqs)
        if total > self.max_frames:
            frac = self.max_frames / total
            keep = [int(x.shape[0] * frac) for x in seqs]
            if min(keep) < 2:
                raise InvalidValueError(f"GPDM: cutting the {total} training frames to max_frames={self.max_frames} "
                                        "leaves a sequence with fewer than 2 frames; raise max_frames")
            seqs = [x[(x.shape[0] - k) // 2:(x.shape[0] - k) // 2 + k] for x, k in zip(seqs, keep)]
        lengths = np.array([x.shape[0] for x in seqs], dtype=np.int64)
        y_all = np.concatenate(seqs)
        y_mean = y_all.mean(axis=0)
        y = y_all - y_mean
        n, d_obs = y.shape
        d = self.latent_dim
        if d > d_obs:
            raise InvalidValueError(f"GPDM latent_dim={d} exceeds the {d_obs} data channels")
        # PCA initialisation, scaled to unit variance per latent dimension, plus the seeded
        # perturbation (the SVD runs single-threaded: the same bits whatever the cores).
        with blas_single_thread():
            u, s, _ = np.linalg.svd(y, full_matrices=False)
        x0 = u[:, :d] * s[:d]
        x0 = x0 / np.maximum(x0.std(axis=0), 1e-12)
        x0 = x0 + INIT_NOISE * np.random.default_rng(self.seed).standard_normal(x0.shape)
        theta0 = np.concatenate([x0.ravel(), np.log([1.0, 1.0, 100.0]), np.log([1.0, 1.0, 0.1, 100.0])])
        bounds = [(None, None)] * (n * d) + [(-_LOG_BOUND, _LOG_BOUND)] * 7
        ins, outs, firsts = sequence_pairs(lengths)
        weight = d_obs / d if self.dynamics_weight is None else self.dynamics_weight
        args = (jnp.asarray(y, dtype), jnp.asarray(ins), jnp.asarray(outs), jnp.asarray(firsts),
                jnp.asarray(weight, dtype), jnp.asarray(self._jitter(dtype), dtype))

        losses: list[float] = []

        def fun(theta):
            value, grad = _train_value_and_grad(jnp.asarray(theta, dtype), *args, latent_dim=d)
            return float(value), np.asarray(grad, dtype=np.float64)

        bar = progress_bar(total=self.num_iters, desc="gpdm", unit="iter", disable=not progress)

        def on_step(intermediate_result):
            losses.append(float(intermediate_result.fun))
            if callback is not None:
                callback(len(losses), losses[-1])
            bar.update(1)
            if progress:
                bar.set_postfix(nlp=f"{losses[-1]:.2f}")

        with blas_single_thread():
            res = minimize(fun, theta0, jac=True, method="L-BFGS-B", bounds=bounds, callback=on_step,
                           options={"maxiter": self.num_iters})
        bar.close()
        if not np.all(np.isfinite(res.x)) or not np.isfinite(res.fun):
            raise InvalidValueError(f"GPDM training produced non-finite values ({res.message})")
        self.params = _unflatten(jnp.asarray(res.x, dtype), n, d)
        self.y, self.y_mean, self.lengths = y, y_mean, lengths
        self._pred = None
        self.info = self._fit_info(np.asarray(losses), int(res.nit), timer() - start,
                                   details={"message": str(res.message), "num_frames": int(n),
                                   "frames_in_data": int(total)})
        self._fitted = True
        return self

    # ------------------------------------------------------------------ inference

    def infer_latents(self, x, observed) -> np.ndarray:
        """MAP latent trajectory ``(T, d)`` of ``x (T, D)`` given its ``observed (T, D)`` entries."""
        from scipy.optimize import minimize

        self._require_fitted("infer_latents")
        x, obs = check_reconstruct_inputs(x, observed, self.emission_dim)
        pred = self._predictor()
        dtype = self.params.latents.dtype
        yc = np.where(obs, x - self.y_mean, 0.0)
        # Initialise each frame at the latent of the training frame nearest in the observed channels;
        # a frame with nothing observed copies the previous frame's start.
        dist = ((yc[:, None, :] - self.y[None, :, :]) ** 2 * obs[:, None, :]).sum(-1)
        nearest = np.argmin(dist, axis=1)
        lat = np.asarray(self.params.latents)
        z0 = lat[nearest]
        for t in range(1, z0.shape[0]):
            if not obs[t].any():
                z0[t] = z0[t - 1]
        # Pad to a multiple of _T_BUCKET frames (masked out) so sequences of similar length share
        # one compiled objective.
        t_len = x.shape[0]
        t_pad = -(-t_len // _T_BUCKET) * _T_BUCKET
        pad = t_pad - t_len
        y_j = jnp.asarray(np.pad(yc, ((0, pad), (0, 0))), dtype)
        o_j = jnp.asarray(np.pad(obs, ((0, pad), (0, 0))))
        valid = jnp.asarray(np.arange(t_pad) < t_len)
        z_start = np.concatenate([z0, np.repeat(z0[-1:], pad, axis=0)])

        def fun(flat):
            value, grad = _recon_value_and_grad(jnp.asarray(flat, dtype), pred, y_j, o_j, valid)
            return float(value), np.asarray(grad, dtype=np.float64)

        with blas_single_thread():
            res = minimize(fun, z_start.ravel(), jac=True, method="L-BFGS-B", options={"maxiter": self.recon_iters})
        return res.x.reshape(z_start.shape)[:t_len]

    def predict(self, latents) -> np.ndarray:
        """GP mean frames ``(T, D)`` (data units) at ``latents (T, d)``."""
        self._require_fitted("predict")
        dtype = self.params.latents.dtype
        pred = self._predictor()
        with blas_single_thread():
            return np.asarray(_predict_frames(pred, jnp.asarray(latents, dtype))) + self.y_mean

    def _reconstruct_one(self, x, obs) -> np.ndarray:
        return self.predict(self.infer_latents(x, obs))

    def _sample_list(self, seed_or_key, num_sequences: int, num_timesteps: int, *, stochastic: bool = False
               ) -> list[np.ndarray]:
        """Roll the latent dynamics from random training latents (mean prediction unless ``stochastic``)."""
        self._require_fitted("sample")
        n, t = check_sample_args(num_sequences, num_timesteps)
        rng = host_rng(seed_or_key)
        lat = np.asarray(self.params.latents)
        z0 = lat[rng.integers(0, lat.shape[0], size=n)]
        noise = rng.standard_normal((n, t, self.latent_dim)) if stochastic else np.zeros((n, t, self.latent_dim))
        dtype = self.params.latents.dtype
        pred = self._predictor()
        with blas_single_thread():
            out = np.asarray(_generate(pred, jnp.asarray(z0, dtype), jnp.asarray(noise, dtype)))
        return list(out + self.y_mean)
