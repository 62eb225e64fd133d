"""Conditional RBM (Taylor, Hinton & Roweis, NIPS 2006): the paper's synthesis baseline.

One frame :math:`v_t\\in\\mathbb R^D` (Gaussian visible units, unit variance on z-scored data) and
binary hidden units :math:`h\\in\\{0,1\\}^H`, both conditioned on the past
:math:`p_t = (v_{t-1},\\ldots,v_{t-n})\\in\\mathbb R^{nD}` through dynamic biases

.. math:: \\hat a = a + p_t A, \\qquad \\hat b = b + p_t B,

with energy :math:`E(v,h\\mid p) = \\tfrac12\\lVert v-\\hat a\\rVert^2 - h^\\top\\hat b - v^\\top W h`. So
:math:`P(h_j=1\\mid v,p)=\\sigma(\\hat b_j + (v W)_j)`, :math:`v\\mid h,p\\sim\\mathcal N(\\hat a + W h, I)`, and the
free energy is
:math:`F(v\\mid p) = \\tfrac12\\lVert v-\\hat a\\rVert^2 - \\sum_j\\operatorname{softplus}(\\hat b_j+(vW)_j)`.

Training is CD-k on minibatches of (frame, past) pairs with momentum and weight decay on
``W, A, B`` (Taylor's recipe: sampled hidden states drive the reconstruction, whose visible
part is the conditional mean). The CD step is the difference of free-energy gradients at the data
and at the reconstruction, :func:`cd_gradients` (checked against ``jax.grad`` in the tests).

Reconstruction of hidden channels runs frame by frame: the past is the already imputed frames,
observed entries are clamped, and the hidden entries are found by conditional mean-field
iterations :math:`h\\leftarrow\\sigma(\\hat b + vW)`, :math:`v_{hid}\\leftarrow(\\hat a + W h)_{hid}`.
Synthesis is free-running generation from a training seed window: alternating Gibbs steps per
frame (sampled hidden units, visible means), the frame then joins the past.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .._progress import progress_bar
from ..errors import InvalidValueError, ModelFileError
from ..configs.baselines import CRBMConfig
from ..registry import register_kind
from .common import (Baseline, check_sample_args, check_sequences,
                     choose_seed_windows, float_dtype, host_rng, jit, pick_seed_windows, timer)

__all__ = ["CRBM", "CRBMParams", "free_energy", "cd_gradients", "past_windows"]


class CRBMParams(NamedTuple):
    """CRBM parameters.

    Attributes:
        weights: ``(D, H)`` visible-hidden weights :math:`W`.
        visible_bias: ``(D,)`` static visible bias :math:`a`.
        hidden_bias: ``(H,)`` static hidden bias :math:`b`.
        past_visible: ``(n D, D)`` autoregressive weights :math:`A` (past -> visible).
        past_hidden: ``(n D, H)`` weights :math:`B` (past -> hidden).
    """

    weights: jax.Array
    visible_bias: jax.Array
    hidden_bias: jax.Array
    past_visible: jax.Array
    past_hidden: jax.Array


def past_windows(x: np.ndarray, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Training pairs of one sequence: frames ``(T-n, D)`` and pasts ``(T-n, n D)``, newest frame first."""
    t = x.shape[0]
    cur = x[order:]
    past = np.concatenate([x[order - k:t - k] for k in range(1, order + 1)], axis=1)
    return cur, past


def _dynamic_biases(params: CRBMParams, past):
    return params.visible_bias + past @ params.past_visible, params.hidden_bias + past @ params.past_hidden


def free_energy(params: CRBMParams, v, past):
    """:math:`F(v\\mid p)` for one frame ``v (D,)`` and past ``(n D,)`` (batch axes broadcast)."""
    a_dyn, b_dyn = _dynamic_biases(params, past)
    return 0.5 * jnp.sum((v - a_dyn) ** 2, axis=-1) - jnp.sum(jax.nn.softplus(b_dyn + v @ params.weights), axis=-1)


def cd_gradients(params: CRBMParams, v, past, v_neg) -> CRBMParams:
    """Contrastive-divergence ascent direction, ``-(mean dF/dθ at v - mean dF/dθ at v_neg)``.

    ``v``, ``v_neg``: ``(B, D)`` data and reconstructed frames; ``past``: ``(B, n D)``. The hidden
    statistics are the conditional probabilities (not samples), as in Hinton's CD recipe.
    """
    a_dyn, b_dyn = _dynamic_biases(params, past)
    h_pos = jax.nn.sigmoid(b_dyn + v @ params.weights)
    h_neg = jax.nn.sigmoid(b_dyn + v_neg @ params.weights)
    n = v.shape[0]
    dv = v - v_neg
    dh = h_pos - h_neg
    return CRBMParams(
        weights=(v.T @ h_pos - v_neg.T @ h_neg) / n,
        visible_bias=jnp.mean(dv, axis=0),
        hidden_bias=jnp.mean(dh, axis=0),
        past_visible=past.T @ dv / n,
        past_hidden=past.T @ dh / n,
    )


def _cd_negative(params: CRBMParams, v, past, uniforms):
    """CD-k reconstruction: sampled hidden states, visible conditional means.

    ``uniforms``: ``(k, B, H)`` U(0, 1) draws, one per hidden unit and Gibbs step (drawn on the
    host from the fit seed, which keeps the compiled program free of a PRNG).
    """
    a_dyn, b_dyn = _dynamic_biases(params, past)

    def gibbs(v_cur, u):
        p = jax.nn.sigmoid(b_dyn + v_cur @ params.weights)
        h = (u < p).astype(v.dtype)
        return a_dyn + h @ params.weights.T, None

    v_neg, _ = lax.scan(gibbs, v, uniforms)
    return v_neg


@jit
def _crbm_epoch(params, velocity, cur, past, batches, uniforms, learning_rate, momentum, weight_decay):
    """One epoch of CD-k with momentum; returns ``(params, velocity, mean reconstruction MSE)``.

    ``batches``: ``(num_batches, B)`` example indices; ``uniforms``: ``(num_batches, k, B, H)``.
    """
    decay = CRBMParams(weights=weight_decay, visible_bias=0.0, hidden_bias=0.0, past_visible=weight_decay,
                       past_hidden=weight_decay)

    def step(carry, inp):
        prm, vel = carry
        idx, u = inp
        v, p = cur[idx], past[idx]
        v_neg = _cd_negative(prm, v, p, u)
        grads = cd_gradients(prm, v, p, v_neg)
        vel = jax.tree_util.tree_map(lambda m, g, w, d: momentum * m + learning_rate * (g - d * w),
                                     vel, grads, prm, decay)
        prm = jax.tree_util.tree_map(jnp.add, prm, vel)
        return (prm, vel), jnp.mean((v - v_neg) ** 2)

    (params, velocity), err = lax.scan(step, (params, velocity), (batches, uniforms))
    return params, velocity, jnp.mean(err)


@jit(static_argnames=("num_iters",))
def _crbm_reconstruct(params, x, observed, init_frame, *, num_iters: int):
    """Impute hidden entries of ``x (T, D)`` frame by frame by conditional mean-field."""
    order = params.past_visible.shape[0] // x.shape[1]
    history0 = jnp.broadcast_to(init_frame, (order, x.shape[1]))

    def frame(history, inp):
        x_t, o_t = inp
        a_dyn, b_dyn = _dynamic_biases(params, history.reshape(-1))

        def meanfield(v, _):
            h = jax.nn.sigmoid(b_dyn + v @ params.weights)
            return jnp.where(o_t, x_t, a_dyn + params.weights @ h), None

        v, _ = lax.scan(meanfield, jnp.where(o_t, x_t, a_dyn), None, length=num_iters)
        return jnp.concatenate([v[None], history[:-1]], axis=0), v

    _, out = lax.scan(frame, history0, (x, observed))
    return out


@jit
def _crbm_generate_frame(params, history, uniforms):
    """One generated frame for each of N sequences.

    ``history``: ``(N, n, D)`` past frames, newest first; ``uniforms``: ``(G, N, H)`` U(0, 1)
    draws for G alternating Gibbs steps (sampled hidden units, visible means), started at the
    previous frame. The returned frame is the visible mean given the last hidden probabilities.
    Returns ``(new history, frame (N, D))``.
    """
    a_dyn, b_dyn = _dynamic_biases(params, history.reshape(history.shape[0], -1))

    def gibbs(v, u):
        h = (u < jax.nn.sigmoid(b_dyn + v @ params.weights)).astype(v.dtype)
        return a_dyn + h @ params.weights.T, None

    v, _ = lax.scan(gibbs, history[:, 0], uniforms)
    v = a_dyn + jax.nn.sigmoid(b_dyn + v @ params.weights) @ params.weights.T
    return jnp.concatenate([v[:, None], history[:, :-1]], axis=1), v


@register_kind("crbm")
class CRBM(Baseline):
    """Conditional RBM with Gaussian visibles, binary hiddens and an order-``n`` autoregressive past.

    Args:
        num_hidden: number of binary hidden units H.
        order: number of past frames n the dynamic biases see.
        learning_rate, momentum, weight_decay: SGD with momentum; weight decay on ``W, A, B``.
        num_epochs, batch_size: passes over all (frame, past) pairs, pairs per update.
        cd_steps: k of CD-k.
        num_meanfield: mean-field iterations per frame in :meth:`reconstruct`.
        num_gibbs: alternating Gibbs steps per generated frame in :meth:`sample`.
        init_scale: standard deviation of the initial weights.
        num_seed_windows: training windows kept in the model for seeding :meth:`sample`.
        seed: integer seed of initialisation, shuffling and CD sampling.

    References:
        Taylor, Hinton & Roweis (2006), "Modeling human motion using binary latent variables";
        method.md §6.
    """

    method = "crbm"

    def __init__(self, num_hidden: int = 100, order: int = 3, *, learning_rate: float = 1e-3,
                 momentum: float = 0.9, weight_decay: float = 2e-4, num_epochs: int = 200, batch_size: int = 100,
                 cd_steps: int = 1, num_meanfield: int = 20, num_gibbs: int = 30, init_scale: float = 0.01,
                 num_seed_windows: int = 256, seed: int = 0):
        self._use_config(CRBMConfig(**{k: v for k, v in locals().items() if k != "self"}))
        self.params: CRBMParams | None = None
        self.seed_windows: np.ndarray | None = None
        self.frame_mean: np.ndarray | None = None
        self.info = None
        self._fitted = False

    # ------------------------------------------------------------------ config / state

    def _state_arrays(self) -> dict:
        return {**{f"param_{k}": np.asarray(v) for k, v in self.params._asdict().items()},
                "seed_windows": self.seed_windows, "frame_mean": self.frame_mean}

    def _set_state(self, arrays, state) -> None:
        p = {k: np.asarray(arrays[f"param_{k}"]) for k in CRBMParams._fields}
        d, h = p["weights"].shape if p["weights"].ndim == 2 else (-1, -1)
        nd = self.order * d
        expected = {"weights": (d, h), "visible_bias": (d,), "hidden_bias": (h,), "past_visible": (nd, d),
                    "past_hidden": (nd, h)}
        for k, shape in expected.items():
            if p[k].shape != shape or h != self.num_hidden:
                raise ModelFileError(f"CRBM array param_{k} has shape {p[k].shape}; order={self.order} and "
                                     f"num_hidden={self.num_hidden} imply {shape}")
        self.params = CRBMParams(**{k: jnp.asarray(v) for k, v in p.items()})
        self.seed_windows = np.asarray(arrays["seed_windows"])
        self.frame_mean = np.asarray(arrays["frame_mean"])

    @property
    def emission_dim(self) -> int:
        self._require_fitted("emission_dim")
        return int(self.params.weights.shape[0])

    # ------------------------------------------------------------------ learning

    def fit(self, sequences, *, callback=None, progress: bool = True) -> "CRBM":
        """CD-k training on all (frame, past) pairs of ``sequences`` (list of ``(T_n, D)``, ``T_n > order``)."""
        seqs = check_sequences(sequences, min_frames=self.order + 1)
        dtype = float_dtype(seqs[0])
        start = timer()
        pairs = [past_windows(x, self.order) for x in seqs]
        cur = jnp.asarray(np.concatenate([c for c, _ in pairs]), dtype=dtype)
        past = jnp.asarray(np.concatenate([p for _, p in pairs]), dtype=dtype)
        d, h, nd = cur.shape[1], self.num_hidden, past.shape[1]
        batch = min(self.batch_size, cur.shape[0])
        num_batches = cur.shape[0] // batch

        rng = np.random.default_rng(self.seed)
        s = self.init_scale
        params = CRBMParams(
            weights=jnp.asarray(s * rng.standard_normal((d, h)), dtype),
            visible_bias=jnp.zeros((d,), dtype), hidden_bias=jnp.zeros((h,), dtype),
            past_visible=jnp.asarray(s * rng.standard_normal((nd, d)), dtype),
            past_hidden=jnp.asarray(s * rng.standard_normal((nd, h)), dtype))
        velocity = jax.tree_util.tree_map(jnp.zeros_like, params)
        hyper = [jnp.asarray(v, dtype) for v in (self.learning_rate, self.momentum, self.weight_decay)]
        losses = []
        bar = progress_bar(range(self.num_epochs), desc="crbm", unit="epoch", disable=not progress)
        for epoch in bar:
            batches = rng.permutation(cur.shape[0])[:num_batches * batch].reshape(num_batches, batch)
            uniforms = rng.random((num_batches, self.cd_steps, batch, h))
            params, velocity, err = _crbm_epoch(params, velocity, cur, past, jnp.asarray(batches),
                                                jnp.asarray(uniforms, dtype), *hyper)
            losses.append(err)
            if callback is not None:
                callback(epoch + 1, float(err))
            if progress and epoch % 10 == 0:
                bar.set_postfix(recon_mse=f"{float(err):.4f}")
        bar.close()
        losses = np.array([float(e) for e in losses])
        if not np.all(np.isfinite(losses)):
            raise InvalidValueError("CRBM training diverged (non-finite reconstruction error); lower learning_rate")
        self.params = params
        self.frame_mean = np.mean(np.concatenate(seqs), axis=0)
        self.seed_windows = choose_seed_windows(seqs, self.order, self.num_seed_windows, rng)
        self.info = self._fit_info(losses, self.num_epochs, timer() - start,
                                   details={"num_pairs": int(cur.shape[0]), "batch_size": batch})
        self._fitted = True
        return self

    # ------------------------------------------------------------------ inference

    def _reconstruct_one(self, x, obs) -> np.ndarray:
        # Frames before t = 0 are copies of frame 0 with its hidden entries at the training mean.
        dtype = self.params.weights.dtype
        init = np.where(obs[0], x[0], self.frame_mean)
        out = _crbm_reconstruct(self.params, jnp.asarray(x, dtype), jnp.asarray(obs), jnp.asarray(init, dtype),
                                num_iters=self.num_meanfield)
        return np.asarray(out)

    def _sample_list(self, seed_or_key, num_sequences: int, num_timesteps: int) -> list[np.ndarray]:
        """Generate ``num_sequences`` sequences of ``num_timesteps`` frames (seed window not included)."""
        self._require_fitted("sample")
        n, t = check_sample_args(num_sequences, num_timesteps)
        rng = host_rng(seed_or_key)
        pick = pick_seed_windows(rng, self.seed_windows.shape[0], n)
        dtype = self.params.weights.dtype
        history = jnp.asarray(self.seed_windows[pick][:, ::-1], dtype)
        frames = []
        for _ in range(t):  # one compiled call per frame; the Gibbs noise is drawn on the host
            uniforms = jnp.asarray(rng.random((self.num_gibbs, n, self.num_hidden)), dtype)
            history, v = _crbm_generate_frame(self.params, history, uniforms)
            frames.append(v)
        return list(np.stack([np.asarray(f) for f in frames], axis=1))
