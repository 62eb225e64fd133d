"""A small temporal convolutional discriminator (the ``cnn`` option of HHMM-A).

:class:`TemporalCNN` is an :class:`equinox.Module` on **one** sequence ``(T, D)`` with a
right-padded mask ``(T,)``; callers ``jax.vmap`` it. Two 1-D convolutions over frames (the second
dilated) with ReLU, a masked mean over valid frames, then a linear read-out to one logit
:math:`\\text{logit} = \\log D/(1-D)`. Padded frames are zeroed before every convolution and
excluded from the pooling, so a sequence scores the same however much padding follows it.
It is trained with optax on the same binary cross-entropy as the HMM pair
(:func:`cnn_loss_and_grad`), with per-sample gradients so non-finite ones can be skipped, by Adam
(:func:`cnn_optimizer`). :data:`TEMPORAL_CNN` is the network as a
:class:`~posehmm.learn.discriminator.Discriminator`.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import optax

from ..configs.adversarial import AdversarialConfig
from .discriminator import Discriminator, DiscriminatorStats, bce_terms

__all__ = ["TemporalCNN", "TEMPORAL_CNN", "cnn_logit", "cnn_loss", "cnn_loss_and_grad", "cnn_init", "cnn_template",
           "cnn_optimizer"]


class TemporalCNN(eqx.Module):
    """Conv1d(D -> H, k) -> ReLU -> Conv1d(H -> H, k, dilation 2) -> ReLU -> masked mean -> Linear(H -> 1).

    Args:
        emission_dim: ``D``.
        key: PRNG key for the initial weights.
        hidden: channels ``H`` (default 32).
        kernel_size: temporal width ``k`` (default 5; odd, "same" padding).
        dtype: parameter dtype (default JAX's float default).
    """

    conv1: eqx.nn.Conv1d
    conv2: eqx.nn.Conv1d
    head: eqx.nn.Linear

    def __init__(self, emission_dim: int, *, key: jax.Array, hidden: int = 32, kernel_size: int = 5,
                 dtype=None):
        k1, k2, k3 = jax.random.split(key, 3)
        self.conv1 = eqx.nn.Conv1d(emission_dim, hidden, kernel_size, padding="SAME", dtype=dtype, key=k1)
        self.conv2 = eqx.nn.Conv1d(hidden, hidden, kernel_size, padding="SAME", dilation=2, dtype=dtype,
                                   key=k2)
        self.head = eqx.nn.Linear(hidden, 1, dtype=dtype, key=k3)

    def __call__(self, x: jax.Array, mask: jax.Array | None = None) -> jax.Array:
        """Logit of one sequence ``x (T, D)``; ``mask (T,)`` True on valid frames."""
        dtype = self.head.weight.dtype
        x = jnp.asarray(x, dtype)
        m = jnp.ones((x.shape[0],), dtype) if mask is None else jnp.asarray(mask, dtype)
        h = jax.nn.relu(self.conv1(x.T * m[None])) * m[None]          # (H, T)
        h = jax.nn.relu(self.conv2(h)) * m[None]
        pooled = jnp.sum(h, axis=1) / jnp.maximum(jnp.sum(m), 1.0)
        return self.head(pooled)[0]


def cnn_logit(model: TemporalCNN, x, mask=None) -> jax.Array:
    """Logit of one sequence (the single-sequence kernel callers ``vmap``)."""
    return model(x, mask)


def cnn_loss(model: TemporalCNN, x_real, mask_real, x_fake, mask_fake) -> jax.Array:
    """:math:`-V`: mean :math:`-\\log D` on real plus mean :math:`-\\log(1-D)` on generated sequences."""
    lr = jax.vmap(model)(x_real, mask_real)
    lf = jax.vmap(model)(x_fake, mask_fake)
    a, b, _, _ = bce_terms(lr, lf)
    return jnp.mean(a) + jnp.mean(b)


def cnn_loss_and_grad(model: TemporalCNN, x_real, mask_real, x_fake,
                      mask_fake) -> tuple[TemporalCNN, DiscriminatorStats]:
    """Gradient of :math:`-V` w.r.t. the network on one minibatch, non-finite samples skipped.

    A sample is skipped when its frames or its loss are not finite: its input is zeroed and its
    loss left out of the mean (so it contributes exactly zero to the one backward pass over the
    batch). Should the gradient still be non-finite (an overflow inside the network), the step's
    gradient is zero and every sample is counted as skipped.

    Returns ``(grads, stats)``: a :class:`TemporalCNN`-shaped gradient and
    :class:`~posehmm.learn.discriminator.DiscriminatorStats`.
    """
    dtype = model.head.weight.dtype
    nr = x_real.shape[0]
    x = jnp.concatenate([jnp.asarray(x_real, dtype), jnp.asarray(x_fake, dtype)], axis=0)
    m = jnp.concatenate([jnp.asarray(mask_real, bool), jnp.asarray(mask_fake, bool)], axis=0)
    is_real = jnp.arange(x.shape[0]) < nr
    finite_in = jnp.all(jnp.isfinite(x), axis=(1, 2))
    x = jnp.where(finite_in[:, None, None], x, jnp.zeros_like(x))

    def mean_loss(mo):
        logits = jax.vmap(mo)(x, m)
        per = jnp.where(is_real, jax.nn.softplus(-logits), jax.nn.softplus(logits))
        valid = finite_in & jnp.isfinite(per)
        n_r = jnp.maximum(jnp.sum(valid & is_real), 1).astype(dtype)
        n_f = jnp.maximum(jnp.sum(valid & ~is_real), 1).astype(dtype)
        weight = jnp.where(is_real, 1.0 / n_r, 1.0 / n_f)
        loss = jnp.sum(jnp.where(valid, per * weight, jnp.zeros_like(per)))
        return loss, (logits, valid)

    (loss, (logits, valid)), grads = jax.value_and_grad(mean_loss, has_aux=True)(model)
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(g)) for g in jax.tree_util.tree_leaves(grads)]))
    grads = jax.tree_util.tree_map(lambda g: jnp.where(finite, g, jnp.zeros_like(g)), grads)
    valid = valid & finite
    correct = jnp.where(is_real, logits > 0, logits < 0) & valid
    acc_r = jnp.sum(correct & is_real) / jnp.maximum(jnp.sum(valid & is_real), 1)
    acc_f = jnp.sum(correct & ~is_real) / jnp.maximum(jnp.sum(valid & ~is_real), 1)
    skipped = jnp.sum(~valid).astype(jnp.int32)
    return grads, DiscriminatorStats(loss, acc_r.astype(dtype), acc_f.astype(dtype), skipped)


# ---------------------------------------------------------------------------------------------
# The CNN as a Discriminator


def cnn_init(key: jax.Array, real, sample_fake, cfg: AdversarialConfig, *, seed: int) -> TemporalCNN:
    """:attr:`~posehmm.learn.discriminator.Discriminator.init` of the CNN: fresh weights from ``key``
    (``cfg.cnn_hidden`` channels, kernel ``cfg.cnn_kernel``) in the dtype of ``real``'s frames; draws
    no generated sequences and uses no ``seed``."""
    del sample_fake, seed
    x = real[0]
    return TemporalCNN(x.shape[-1], key=key, hidden=cfg.cnn_hidden, kernel_size=cfg.cnn_kernel,
                       dtype=jnp.result_type(x))


def cnn_template(emission_dim: int, cfg: AdversarialConfig, dtype) -> TemporalCNN:
    """:attr:`~posehmm.learn.discriminator.Discriminator.template` of the CNN (weights of a fixed key)."""
    return TemporalCNN(emission_dim, key=jax.random.PRNGKey(0), hidden=cfg.cnn_hidden, kernel_size=cfg.cnn_kernel,
                       dtype=dtype)


def cnn_optimizer(cfg: AdversarialConfig, steps_per_epoch: int) -> optax.GradientTransformation:
    """:attr:`~posehmm.learn.discriminator.Discriminator.optimizer` of the CNN: element-wise clipping
    at ``cfg.clip``, then Adam at ``cfg.cnn_learning_rate`` with the run's step decay
    (:func:`posehmm.learn.adversarial.optim.schedule`)."""
    from .adversarial.optim import schedule          # imported on use: that package imports this module

    return optax.chain(optax.clip(cfg.clip), optax.scale_by_adam(),
                       optax.scale_by_learning_rate(schedule(cfg.cnn_learning_rate, cfg, steps_per_epoch)))


TEMPORAL_CNN = Discriminator(init=cnn_init, logit=cnn_logit, loss_and_grad=cnn_loss_and_grad, template=cnn_template,
                             optimizer=cnn_optimizer)
"""The temporal CNN (``discriminator="cnn"``) as a :class:`~posehmm.learn.discriminator.Discriminator`."""
