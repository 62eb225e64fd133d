"""What the discriminator sees of a sequence batch: the per-sequence transform
(:func:`standardise_batch`), the moving average (:func:`moving_average`), both together
(:func:`discriminator_view`), and the generated batches they apply to (:func:`draw_generated`,
:func:`state_mean_path`). All on padded ``(N, T, D)`` batches with right-padded ``(N, T)`` masks;
padding stays 0."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ...transform import SequenceTransform
from ..generator import GeneratedBatch, GeneratorParams, sample_batch

__all__ = ["standardise_batch", "moving_average", "discriminator_view", "state_mean_path", "draw_generated"]


def standardise_batch(x, mask, centre: bool, scale_floor: float):
    """The per-sequence transform on a padded batch ``x (N, T, D)``, ``mask (N, T)``: each channel of
    each sequence minus its mean over the valid frames, divided by ``max(its std, scale_floor)``
    when ``scale_floor > 0``: :meth:`posehmm.transform.SequenceTransform.forward_batch`, the
    batched, differentiable side of the models' transform. Padding stays 0."""
    return SequenceTransform(bool(centre), float(scale_floor)).forward_batch(x, mask)


def moving_average(x, mask, width: int):
    """Centred moving average over ``width`` (odd) frames of a padded batch ``x (N, T, D)``,
    ``mask (N, T)``, over the valid frames in each window only (the ends average fewer frames);
    padding stays 0."""
    if width <= 1:
        return x
    h = width // 2
    w = mask[..., None].astype(x.dtype)
    xp = jnp.pad(x * w, ((0, 0), (h, h), (0, 0)))
    wp = jnp.pad(w, ((0, 0), (h, h), (0, 0)))
    t = x.shape[1]
    total = sum(xp[:, k:k + t] for k in range(width))
    count = sum(wp[:, k:k + t] for k in range(width))
    return jnp.where(mask[..., None], total / jnp.maximum(count, 1.0), 0.0)


def discriminator_view(x, mask, *, centre: bool = False, scale_floor: float = 0.0, smoothing: int = 1,
                       transformed: bool = False):
    """What the discriminator sees of a padded batch: :func:`standardise_batch` (unless
    ``transformed``: real sequences are transformed once, up front), then :func:`moving_average`."""
    if not transformed:
        x = standardise_batch(x, mask, centre, scale_floor)
    return moving_average(x, mask, smoothing)


def state_mean_path(batch: GeneratedBatch, mask) -> jax.Array:
    """``(N, T, D)`` the state-mean path :math:`\\mu_{n, z_{nt}}` of generated sequences (0 on padding)."""
    path = jnp.take_along_axis(batch.means, batch.states[..., None], axis=1)
    return jnp.where(mask[..., None], path, jnp.zeros_like(path))


def draw_generated(key: jax.Array, gen: GeneratorParams, mask, *, deltas: int = 0,
                   noise: bool = True) -> GeneratedBatch:
    """``N = mask.shape[0]`` fresh sequences from the generator, of ``T = mask.shape[1]`` frames
    (:func:`~posehmm.learn.generator.sample_batch`), with the frames outside ``mask (N, T)`` set to 0:
    generated sequences paired with real lengths, padded as real batches are.

    With ``deltas`` the frames are static trajectories along the state paths, each solved over
    its real length (``noise=False``: the noise-free maximum-likelihood trajectories)."""
    n, t = mask.shape
    if deltas:
        lengths = jnp.sum(jnp.asarray(mask, bool), axis=1).astype(jnp.int32)
        fake = sample_batch(key, gen, n, t, deltas=deltas if isinstance(deltas, tuple) else int(deltas), lengths=lengths, noise=bool(noise))
    else:
        fake = sample_batch(key, gen, n, t)
    x = jnp.where(mask[..., None], fake.x, jnp.zeros_like(fake.x))  # padding is zeros, never garbage
    return fake._replace(x=x)
