"""One HHMM-A training step as pure functions, in the style of blackjax: :func:`init` builds the
:class:`~posehmm.learn.adversarial.state.State`, :func:`step` advances it by one minibatch.

Everything static (the :class:`~posehmm.configs.adversarial.AdversarialConfig`, from which the
discriminator, both optimisers, the estimator and the losses follow, and the number of steps per
epoch, which the learning-rate schedule counts in) is a keyword argument of :func:`init` and a
static argument of the jitted :func:`step`; the anchor's target ``start`` is an ordinary argument.
:func:`trainer` binds them once and returns the blackjax pair ``init(generator, discriminator)``
and ``step(key, state, batch)``. :func:`init_discriminator` makes the discriminator to start from.
"""

from __future__ import annotations

from functools import partial
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ...configs.adversarial import LEARNABLE, AdversarialConfig
from ..generator import GeneratorParams
from .discriminators import get_discriminator
from .estimators import generator_gradient, generator_losses
from .optim import discriminator_optimizer, generator_optimizer, global_norm
from .state import Batch, State, StepInfo
from .view import discriminator_view, draw_generated, state_mean_path
from ..._jit import jit

__all__ = ["init_discriminator", "init", "anchor_and_freeze", "step", "Trainer", "trainer"]


def init_discriminator(key: jax.Array, gen: GeneratorParams, x, mask, cfg: AdversarialConfig, *, seed: int):
    """The initial discriminator of kind ``cfg.discriminator`` for the real batch
    ``(x (N, T, D), mask (N, T))`` as the discriminator sees it
    (:func:`~posehmm.learn.adversarial.discriminator_view`), by its
    :attr:`~posehmm.learn.discriminator.Discriminator.init`: for the HMM pair
    :func:`~posehmm.learn.discriminator.init_hmm_pair`, its :math:`\\phi^-` fitted to ``N`` sequences
    drawn from ``gen`` with ``key`` and the real lengths (in the same view); for the CNN fresh
    weights from ``key``."""
    def sample_fake(k):
        m = jnp.asarray(mask, bool)
        drawn = _draw(k, gen, m, cfg)
        fake = discriminator_view(drawn.x, m, centre=cfg.centre, scale_floor=cfg.scale_floor, smoothing=cfg.smoothing)
        return np.asarray(fake), mask

    return get_discriminator(cfg.discriminator).init(key, (x, mask), sample_fake, cfg, seed=seed)


def _draw(key, gen: GeneratorParams, mask, cfg: AdversarialConfig):
    """Generated sequences for the real lengths of ``mask``, as ``cfg.compare`` has the
    discriminator judge them: sampled frames (trajectories with ``cfg.deltas``), or the state-mean
    path (the noise-free maximum-likelihood trajectories with ``cfg.deltas``)."""
    mean_path = cfg.compare == "mean_path"
    drawn = draw_generated(key, gen, mask, deltas=cfg.order, noise=not mean_path)
    if mean_path and not cfg.deltas:
        drawn = drawn._replace(x=state_mean_path(drawn, mask))
    return drawn


def init(generator: GeneratorParams, discriminator, *, cfg: AdversarialConfig, steps_per_epoch: int) -> State:
    """The training state at ``generator`` and ``discriminator``, with fresh optimiser states
    (:func:`~posehmm.learn.adversarial.optim.generator_optimizer`,
    :func:`~posehmm.learn.adversarial.optim.discriminator_optimizer`)."""
    return State(generator, discriminator, generator_optimizer(cfg, steps_per_epoch).init(generator),
                 discriminator_optimizer(cfg, steps_per_epoch).init(discriminator))


def anchor_and_freeze(grads: GeneratorParams, gen: GeneratorParams, start: GeneratorParams,
                      cfg: AdversarialConfig) -> GeneratorParams:
    """``grads`` plus the ``cfg.anchor`` pull towards ``start``, with the parameters ``cfg.learn``
    leaves out at zero (:class:`~posehmm.configs.adversarial.AdversarialConfig`)."""
    out = []
    for short, name in zip(LEARNABLE, GeneratorParams._fields):
        g, u, u0 = getattr(grads, name), getattr(gen, name), getattr(start, name)
        if cfg.anchor > 0:
            pull = (u - u0) / jnp.exp(2.0 * start.prior_log_scale) if name == "prior_means" else u - u0
            g = g + cfg.anchor * pull
        out.append(g if short in cfg.learn else jnp.zeros_like(g))
    return GeneratorParams(*out)


@partial(jit, static_argnames=("cfg", "steps_per_epoch"))
def step(key: jax.Array, state: State, batch: Batch, start: GeneratorParams, *, cfg: AdversarialConfig,
         steps_per_epoch: int) -> tuple[State, StepInfo]:
    """One minibatch step of both players (jitted; ``cfg`` and ``steps_per_epoch`` are static).

    Draws ``2B`` generated sequences with ``key``, paired with the real lengths of ``batch`` (``B``
    real sequences as the discriminator sees them): the first ``B`` for one discriminator step on
    :math:`-V`, the other ``B`` for one generator step on :math:`\\mathbb E_G[L]` against the
    updated discriminator, by ``cfg.estimator``, with :func:`anchor_and_freeze` towards ``start``.

    Returns:
        ``(state, info)``: the new :class:`~posehmm.learn.adversarial.state.State` and the step's
        :class:`~posehmm.learn.adversarial.state.StepInfo`.
    """
    disc_kind = get_discriminator(cfg.discriminator)
    xr, mr = batch
    b = mr.shape[0]
    # Fresh generated sequences for both players in one draw (paired with the real lengths): the
    # first half for the discriminator step, the second for the generator step.
    both = _draw(key, state.generator, jnp.concatenate([mr, mr], axis=0), cfg)
    fake_d = jax.tree_util.tree_map(lambda a: a[:b], both)
    fake = jax.tree_util.tree_map(lambda a: a[b:], both)
    xd = discriminator_view(fake_d.x, mr, centre=cfg.centre, scale_floor=cfg.scale_floor, smoothing=cfg.smoothing)
    d_grads, d_stats = disc_kind.loss_and_grad(state.discriminator, xr, mr, xd, mr)
    with jax.numpy_dtype_promotion("standard"):  # optax mixes its int32 step count with floats
        upd, d_opt_state = discriminator_optimizer(cfg, steps_per_epoch).update(
            d_grads, state.discriminator_opt, state.discriminator)
    disc = optax.apply_updates(state.discriminator, upd)
    # Generator step against the updated discriminator.
    losses, gx = generator_losses(disc_kind, disc, fake.x, mr, generator_loss=cfg.generator_loss,
                                  with_grad=cfg.estimator == "pathwise", centre=cfg.centre,
                                  scale_floor=cfg.scale_floor, smoothing=cfg.smoothing)
    g_grads, valid = generator_gradient(state.generator, fake, mr, losses, gx, estimator=cfg.estimator,
                                        mean_path=cfg.compare == "mean_path", deltas=cfg.order)
    g_grads = anchor_and_freeze(g_grads, state.generator, start, cfg)
    with jax.numpy_dtype_promotion("standard"):
        upd, g_opt_state = generator_optimizer(cfg, steps_per_epoch).update(
            g_grads, state.generator_opt, state.generator)
    gen = optax.apply_updates(state.generator, upd)
    dtype = losses.dtype
    g_loss = jnp.sum(jnp.where(valid, losses, jnp.zeros_like(losses))) / jnp.maximum(jnp.sum(valid), 1).astype(dtype)
    info = StepInfo(d_stats.loss, d_stats.accuracy_real, d_stats.accuracy_fake, d_stats.num_skipped,
                    g_loss, jnp.sum(~valid).astype(jnp.int32), global_norm(g_grads), global_norm(d_grads))
    return State(gen, disc, g_opt_state, d_opt_state), info


class Trainer(NamedTuple):
    """:func:`init` and :func:`step` with the configuration bound (blackjax's ``SamplingAlgorithm``).

    Attributes:
        init: ``init(generator, discriminator) -> State``.
        step: ``step(key, state, batch) -> (State, StepInfo)``; pure, and jitted once per
            configuration and batch shape (the compiled :func:`step` is shared by every trainer).
    """

    init: Callable[..., State]
    step: Callable[..., tuple[State, StepInfo]]


def trainer(cfg: AdversarialConfig, *, steps_per_epoch: int, start: GeneratorParams) -> Trainer:
    """The HHMM-A step for configuration ``cfg`` (its ``epochs`` is irrelevant: give every run the
    same value, e.g. 1, to share one compiled step), ``steps_per_epoch`` minibatches per epoch and
    the anchor's target ``start`` (the generator a run starts from)."""
    def init_fn(generator, discriminator) -> State:
        return init(generator, discriminator, cfg=cfg, steps_per_epoch=steps_per_epoch)

    def step_fn(key, state: State, batch: Batch) -> tuple[State, StepInfo]:
        return step(key, state, batch, start, cfg=cfg, steps_per_epoch=steps_per_epoch)

    return Trainer(init_fn, step_fn)
