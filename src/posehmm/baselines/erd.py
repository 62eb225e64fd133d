"""Encoder-Recurrent-Decoder network (Fragkiadaki et al., ICCV 2015): a neural baseline.

Per frame, an MLP encoder (ReLU) feeds a stack of LSTM layers whose top state goes through an
MLP decoder (ReLU hidden layers, linear output) that predicts the **next** frame:
:math:`\\hat x_{t+1} = \\mathrm{dec}(\\mathrm{LSTM}(\\mathrm{enc}(x_t), s_t))`. Training minimises the
next-frame mean squared error over random training windows with Gaussian noise injected into the
inputs (the paper's remedy for error accumulation when the network later feeds on its own
predictions); the noise standard deviation ramps linearly from 0 to ``noise_std`` over the first
half of training. Optimiser: Adam with global-norm gradient clipping (optax).

Reconstruction conditions on the observed channels frame by frame: the input at frame t is the
observed part of :math:`x_t` with the hidden part filled by the network's prediction made at
:math:`t-1` (the training mean at :math:`t=0`). Synthesis warms the LSTM up on a training seed window,
then runs free, feeding back its own predictions.

The network is an :class:`equinox.Module` holding plain arrays (initialised from NumPy, so a new
shape costs no PRNG compilation); training is one ``eqx.filter_jit`` step defined at module level.
"""

from __future__ import annotations

import math
from functools import lru_cache

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax import lax

from .._progress import progress_bar
from ..errors import InvalidValueError, ModelFileError
from ..configs.baselines import ERDConfig
from ..registry import register_kind
from .common import (Baseline, check_reconstruct_inputs, check_sample_args, check_sequences,
                     choose_seed_windows, float_dtype, host_rng, jit, pick_seed_windows, timer)

__all__ = ["ERD", "ERDNet", "init_erd_net", "window_loss", "batch_loss"]


class ERDNet(eqx.Module):
    """Encoder MLP -> stacked LSTM -> decoder MLP, one frame at a time.

    Attributes:
        encoder: ``(weight (out, in), bias (out,))`` per encoder layer (ReLU after each).
        lstm: ``(w_input (4H, in), w_hidden (4H, H), bias (4H,))`` per LSTM layer; gate order
            input, forget, cell, output.
        decoder: ``(weight, bias)`` per decoder layer (ReLU between, linear output of size D).
    """

    encoder: tuple
    lstm: tuple
    decoder: tuple

    def initial_state(self) -> tuple:
        """Zero ``(h, c)`` per LSTM layer."""
        return tuple((jnp.zeros_like(b[: b.shape[0] // 4]), jnp.zeros_like(b[: b.shape[0] // 4]))
                     for _, _, b in self.lstm)

    def step(self, state: tuple, x: jax.Array) -> tuple[tuple, jax.Array]:
        """One frame ``x (D,)`` -> ``(new state, prediction of the next frame (D,))``."""
        z = x
        for w, b in self.encoder:
            z = jax.nn.relu(w @ z + b)
        new_state = []
        for (wx, wh, b), (h, c) in zip(self.lstm, state):
            i, f, g, o = jnp.split(wx @ z + wh @ h + b, 4)
            c = jax.nn.sigmoid(f) * c + jax.nn.sigmoid(i) * jnp.tanh(g)
            h = jax.nn.sigmoid(o) * jnp.tanh(c)
            new_state.append((h, c))
            z = h
        for j, (w, b) in enumerate(self.decoder):
            z = w @ z + b
            if j < len(self.decoder) - 1:
                z = jax.nn.relu(z)
        return tuple(new_state), z


def init_erd_net(rng: np.random.Generator, emission_dim: int, encoder_sizes, num_hidden: int, num_layers: int,
                 decoder_sizes, dtype) -> ERDNet:
    """Uniform(-1/sqrt(fan_in), 1/sqrt(fan_in)) weights, zero biases (forget-gate bias 1)."""

    def linear(n_in, n_out):
        lim = 1.0 / math.sqrt(n_in)
        return (jnp.asarray(rng.uniform(-lim, lim, (n_out, n_in)), dtype), jnp.zeros((n_out,), dtype))

    encoder, n = [], emission_dim
    for size in encoder_sizes:
        encoder.append(linear(n, size))
        n = size
    lstm = []
    lim = 1.0 / math.sqrt(num_hidden)
    for _ in range(num_layers):
        bias = np.zeros(4 * num_hidden)
        bias[num_hidden:2 * num_hidden] = 1.0
        lstm.append((jnp.asarray(rng.uniform(-lim, lim, (4 * num_hidden, n)), dtype),
                     jnp.asarray(rng.uniform(-lim, lim, (4 * num_hidden, num_hidden)), dtype),
                     jnp.asarray(bias, dtype)))
        n = num_hidden
    decoder = []
    for size in (*decoder_sizes, emission_dim):
        decoder.append(linear(n, size))
        n = size
    return ERDNet(encoder=tuple(encoder), lstm=tuple(lstm), decoder=tuple(decoder))


def erd_net_shapes(emission_dim: int, encoder_sizes, num_hidden: int, num_layers: int, decoder_sizes,
                   dtype) -> ERDNet:
    """The :class:`ERDNet` :func:`init_erd_net` builds, as ``jax.ShapeDtypeStruct`` leaves (nothing
    allocated: a model file's shapes are checked against its config before any array is made)."""
    def spec(*shape):
        return jax.ShapeDtypeStruct(tuple(int(v) for v in shape), dtype)

    encoder, n = [], emission_dim
    for size in encoder_sizes:
        encoder.append((spec(size, n), spec(size)))
        n = size
    lstm = []
    for _ in range(num_layers):
        lstm.append((spec(4 * num_hidden, n), spec(4 * num_hidden, num_hidden), spec(4 * num_hidden)))
        n = num_hidden
    decoder = []
    for size in (*decoder_sizes, emission_dim):
        decoder.append((spec(size, n), spec(size)))
        n = size
    return ERDNet(encoder=tuple(encoder), lstm=tuple(lstm), decoder=tuple(decoder))


def window_loss(net: ERDNet, inputs: jax.Array, targets: jax.Array) -> jax.Array:
    """Mean squared next-frame error of one window: ``inputs``, ``targets`` ``(L, D)``."""

    def f(state, x):
        return net.step(state, x)

    _, preds = lax.scan(f, net.initial_state(), inputs)
    return jnp.mean((preds - targets) ** 2)


def batch_loss(net: ERDNet, windows: jax.Array, noise: jax.Array) -> jax.Array:
    """Loss of ``windows (B, L+1, D)``: noisy frames ``0..L-1`` (``noise (B, L, D)``) predict ``1..L``."""
    losses = jax.vmap(window_loss, in_axes=(None, 0, 0))(net, windows[:, :-1] + noise, windows[:, 1:])
    return jnp.mean(losses)


_CHUNK = 25  # optimiser steps per compiled call


@lru_cache(maxsize=16)
def _optimizer(learning_rate: float, clip_norm: float) -> optax.GradientTransformation:
    # Cached so the (static) optimizer object is the same across fits and the step is not recompiled.
    return optax.chain(optax.clip_by_global_norm(clip_norm), optax.adam(learning_rate))


@jit(filter=True)
def _erd_init_opt(net, optimizer):
    return optimizer.init(eqx.filter(net, eqx.is_array))


@jit(filter=True)
def _erd_train_chunk(net, opt_state, data, starts, noise, active, optimizer):
    """``S`` Adam steps in one call; step s uses windows ``data[i, j:j+L+1]`` for ``(i, j)`` in
    ``starts[s] (B, 2)`` and input noise ``noise[s] (B, L, D)``; steps with ``active[s]`` False
    leave the state unchanged (padding of the last chunk). Returns ``(net, opt_state, losses (S,))``."""
    length = noise.shape[2] + 1
    params, static = eqx.partition(net, eqx.is_array)

    def step(carry, inp):
        params, opt_state = carry
        st, nz, on = inp
        windows = jax.vmap(lambda i, j: lax.dynamic_slice_in_dim(data[i], j, length, axis=0))(st[:, 0], st[:, 1])
        loss, grads = jax.value_and_grad(lambda p: batch_loss(eqx.combine(p, static), windows, nz))(params)
        # optax's Adam bias correction mixes its int32 step count with Python floats, which strict
        # dtype promotion rejects; allow standard promotion for the optimizer update only.
        with jax.numpy_dtype_promotion("standard"):
            updates, new_opt = optimizer.update(grads, opt_state, params)
        new_params = eqx.apply_updates(params, updates)
        keep = lambda new, old: jnp.where(on, new, old)  # noqa: E731
        carry = (jax.tree_util.tree_map(keep, new_params, params), jax.tree_util.tree_map(keep, new_opt, opt_state))
        return carry, loss

    (params, opt_state), losses = lax.scan(step, (params, opt_state), (starts, noise, active))
    return eqx.combine(params, static), opt_state, losses


@jit(filter=True)
def _erd_reconstruct(net, x, observed, init_frame):
    def f(carry, inp):
        state, pred = carry
        x_t, o_t = inp
        v = jnp.where(o_t, x_t, pred)
        state, pred = net.step(state, v)
        return (state, pred), v

    _, out = lax.scan(f, (net.initial_state(), init_frame), (x, observed))
    return out


@jit(filter=True)
def _erd_predict(net, x):
    def f(state, v):
        return net.step(state, v)

    return lax.scan(f, net.initial_state(), x)[1]


@jit(filter=True)
def _erd_generate(net, seed_windows, num_timesteps):
    """Warm up on each seed window ``(S, D)``, then run free for ``num_timesteps`` frames."""

    def one(window):
        def warm(state, x):
            return net.step(state, x)

        state, preds = lax.scan(warm, net.initial_state(), window)

        def free(carry, _):
            state, x = carry
            state, y = net.step(state, x)
            return (state, y), x

        _, out = lax.scan(free, (state, preds[-1]), None, length=num_timesteps)
        return out

    return jax.vmap(one)(seed_windows)


@register_kind("erd")
class ERD(Baseline):
    """Encoder-Recurrent-Decoder next-frame predictor.

    Args:
        num_hidden: units per LSTM layer (the paper: 1000; the defaults are sized for a 2-core
            CPU: about 50 ms per step in float32 for D = 49).
        num_layers: LSTM layers (the paper: 2).
        encoder_sizes, decoder_sizes: hidden widths of the encoder and decoder MLPs (the
            decoder's linear output layer of size D is added).
        window: frames per training window (inputs; the targets are shifted by one). Cut to the
            shortest sequence when longer.
        batch_size, num_steps, learning_rate, clip_norm: Adam on minibatches of windows.
        noise_std: final standard deviation of the input noise (z-units).
        seed_length: frames of the training seed window the LSTM warms up on in :meth:`sample`.
        num_seed_windows: training windows kept in the model for :meth:`sample`; generation is
            deterministic given its seed window, so distinct samples need distinct windows.
        seed: integer seed of initialisation, window draws and noise.

    References:
        Fragkiadaki, Levine, Felsen & Malik (2015), "Recurrent network models for human dynamics";
        method.md §6.
    """

    method = "erd"

    def __init__(self, num_hidden: int = 128, num_layers: int = 2, *, encoder_sizes=(128,), decoder_sizes=(128,),
                 window: int = 30, batch_size: int = 16, num_steps: int = 1000, learning_rate: float = 1e-3,
                 clip_norm: float = 5.0, noise_std: float = 0.1, seed_length: int = 10, num_seed_windows: int = 1024,
                 seed: int = 0):
        self._use_config(ERDConfig(**{k: v for k, v in locals().items() if k != "self"}))
        self.net: ERDNet | None = None
        self.seed_windows: np.ndarray | None = None
        self.frame_mean: np.ndarray | None = None
        self.info = None
        self._fitted = False

    # ------------------------------------------------------------------ config / state

    def _state_arrays(self) -> dict:
        leaves = jax.tree_util.tree_leaves(self.net)
        return {**{f"net_{i:03d}": np.asarray(v) for i, v in enumerate(leaves)},
                "seed_windows": self.seed_windows, "frame_mean": self.frame_mean}

    def _set_state(self, arrays, state) -> None:
        d = int(np.asarray(arrays["frame_mean"]).shape[0])
        dtype = np.asarray(arrays["net_000"]).dtype
        skeleton = erd_net_shapes(d, self.encoder_sizes, self.num_hidden, self.num_layers, self.decoder_sizes, dtype)
        leaves, treedef = jax.tree_util.tree_flatten(skeleton)
        loaded = [np.asarray(arrays[f"net_{i:03d}"]) for i in range(len(leaves))]
        for i, (a, b) in enumerate(zip(leaves, loaded)):
            if a.shape != b.shape:
                raise ModelFileError(f"ERD array net_{i:03d} has shape {b.shape}, the config implies {a.shape}")
        self.net = jax.tree_util.tree_unflatten(treedef, [jnp.asarray(v) for v in loaded])
        self.seed_windows = np.asarray(arrays["seed_windows"])
        self.frame_mean = np.asarray(arrays["frame_mean"])

    @property
    def emission_dim(self) -> int:
        self._require_fitted("emission_dim")
        return int(self.frame_mean.shape[0])

    # ------------------------------------------------------------------ learning

    def fit(self, sequences, *, callback=None, progress: bool = True) -> "ERD":
        """Adam on next-frame prediction over random windows of ``sequences`` (list of ``(T_n, D)``)."""
        seqs = check_sequences(sequences, min_frames=max(2, self.seed_length))
        dtype = float_dtype(seqs[0])
        start = timer()
        d = seqs[0].shape[1]
        length = min(self.window, min(x.shape[0] for x in seqs) - 1)  # inputs per window
        t_max = max(x.shape[0] for x in seqs)
        data = np.zeros((len(seqs), t_max, d))
        for i, x in enumerate(seqs):
            data[i, :x.shape[0]] = x
        starts = np.array([(i, s) for i, x in enumerate(seqs) for s in range(x.shape[0] - length)], dtype=np.int32)
        data = jnp.asarray(data, dtype)

        rng = np.random.default_rng(self.seed)
        net = init_erd_net(rng, d, self.encoder_sizes, self.num_hidden, self.num_layers, self.decoder_sizes, dtype)
        optimizer = _optimizer(self.learning_rate, self.clip_norm)
        opt_state = _erd_init_opt(net, optimizer)
        ramp = max(1, self.num_steps // 2)
        chunk = min(_CHUNK, self.num_steps)
        losses = []
        bar = progress_bar(total=self.num_steps, desc="erd", unit="step", disable=not progress)
        for first in range(0, self.num_steps, chunk):
            steps = np.arange(first, first + chunk)
            pick = starts[rng.integers(0, starts.shape[0], size=(chunk, self.batch_size))]
            sd = self.noise_std * np.minimum(1.0, steps / ramp)
            noise = sd[:, None, None, None] * rng.standard_normal((chunk, self.batch_size, length, d))
            active = steps < self.num_steps
            net, opt_state, loss = _erd_train_chunk(net, opt_state, data, jnp.asarray(pick),
                                                    jnp.asarray(noise, dtype), jnp.asarray(active), optimizer)
            losses.append(np.asarray(loss)[active])
            if callback is not None:
                callback(len(losses), float(losses[-1][-1]))
            bar.update(int(active.sum()))
            if progress:
                bar.set_postfix(mse=f"{float(losses[-1][-1]):.4f}")
        bar.close()
        losses = np.concatenate(losses)
        if not np.all(np.isfinite(losses)):
            raise InvalidValueError("ERD training diverged (non-finite loss); lower learning_rate")
        self.net = net
        self.frame_mean = np.mean(np.concatenate(seqs), axis=0)
        self.seed_windows = choose_seed_windows(seqs, self.seed_length, self.num_seed_windows, rng)
        self.info = self._fit_info(losses, self.num_steps, timer() - start,
                                   details={"window": int(length), "num_windows": int(starts.shape[0])})
        self._fitted = True
        return self

    # ------------------------------------------------------------------ inference

    def _reconstruct_one(self, x, obs) -> np.ndarray:
        # The hidden part of frame t is the prediction made at t - 1 (the training mean at t = 0).
        dtype = jax.tree_util.tree_leaves(self.net)[0].dtype
        out = _erd_reconstruct(self.net, jnp.asarray(x, dtype), jnp.asarray(obs), jnp.asarray(self.frame_mean, dtype))
        return np.asarray(out)

    def predict_next(self, x) -> np.ndarray:
        """One-step predictions ``(T, D)``: row t is the prediction of frame t+1 from frames 0..t."""
        self._require_fitted("predict_next")
        x, _ = check_reconstruct_inputs(x, np.ones(np.shape(x), bool), self.emission_dim)
        dtype = jax.tree_util.tree_leaves(self.net)[0].dtype
        return np.asarray(_erd_predict(self.net, jnp.asarray(x, dtype)))

    def _sample_list(self, seed_or_key, num_sequences: int, num_timesteps: int) -> list[np.ndarray]:
        """``num_sequences`` free-running sequences of ``num_timesteps`` frames (seed window not included)."""
        self._require_fitted("sample")
        n, t = check_sample_args(num_sequences, num_timesteps)
        pick = pick_seed_windows(host_rng(seed_or_key), self.seed_windows.shape[0], n)
        dtype = jax.tree_util.tree_leaves(self.net)[0].dtype
        out = _erd_generate(self.net, jnp.asarray(self.seed_windows[pick], dtype), t)
        return list(np.asarray(out))
