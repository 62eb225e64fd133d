"""The optimisers of HHMM-A, in optax (method.md §3.2).

Both players of the HMM family follow one rule, :func:`momentum_sgd`: element-wise clipping
(``optax.clip``), momentum (``optax.trace``, C20's ``a = 0.9`` is ``momentum=0.1``), the step decay
of :func:`schedule` (``optax.exponential_decay`` via ``optax.scale_by_learning_rate``), and the
log-scale parameters at a fraction of the rate (``optax.masked`` of ``optax.scale``). The optimisers
are rebuilt from the static configuration wherever they are needed, inside ``jit`` and outside, so
they are the same objects every time; none of their transformations holds state except the
momentum and the step count, so the optimiser state's leaves are ``trace`` (the parameters' shapes)
and ``count``.
"""

from __future__ import annotations

from typing import Callable

import jax
import optax

from ...configs.adversarial import AdversarialConfig
from .discriminators import get_discriminator

__all__ = ["schedule", "field_mask", "momentum_sgd", "generator_optimizer", "discriminator_optimizer",
           "global_norm", "GENERATOR_LOG_SCALE_FIELDS"]

GENERATOR_LOG_SCALE_FIELDS = ("log_sigma", "prior_log_scale")
"""The generator's log-scale parameters, :math:`\\kappa` and :math:`\\tau = \\log s_0`."""

# optax >= 0.2.5 names the global L2 norm optax.tree_utils.tree_norm (and deprecates global_norm);
# the same sum of squares, leaf by leaf in tree order.
global_norm: Callable[..., jax.Array] = getattr(optax.tree_utils, "tree_norm", None) or optax.global_norm
"""The global L2 norm of a pytree (``optax.tree_utils.tree_norm``, or ``optax.global_norm`` before optax 0.2.5)."""


def schedule(learning_rate: float, cfg: AdversarialConfig, steps_per_epoch: int) -> optax.Schedule:
    """``learning_rate`` multiplied by ``cfg.decay_rate`` every ``cfg.decay_every`` epochs of
    ``steps_per_epoch`` steps (``optax.exponential_decay``, staircase)."""
    return optax.exponential_decay(learning_rate, transition_steps=cfg.decay_every * steps_per_epoch,
                                   decay_rate=cfg.decay_rate, staircase=True)


def field_mask(names: tuple[str, ...]) -> Callable:
    """An ``optax.masked`` mask function: True on every leaf under a NamedTuple field (or other
    attribute) named in ``names``, at any depth, False elsewhere."""
    names = frozenset(names)

    def mask(tree):
        return jax.tree_util.tree_map_with_path(
            lambda path, _: any(isinstance(k, jax.tree_util.GetAttrKey) and k.name in names for k in path), tree)

    return mask


def momentum_sgd(learning_rate: float, cfg: AdversarialConfig, steps_per_epoch: int, *,
                 log_scale_fields: tuple[str, ...]) -> optax.GradientTransformation:
    """Clipped momentum descent: ``optax.clip(cfg.clip)``, ``optax.trace(cfg.momentum)``, the
    :func:`schedule` from ``learning_rate`` (descent), and the leaves under ``log_scale_fields``
    scaled by ``cfg.log_scale_factor``."""
    return optax.chain(optax.clip(cfg.clip), optax.trace(decay=cfg.momentum),
                       optax.scale_by_learning_rate(schedule(learning_rate, cfg, steps_per_epoch)),
                       optax.masked(optax.scale(cfg.log_scale_factor), field_mask(log_scale_fields)))


def generator_optimizer(cfg: AdversarialConfig, steps_per_epoch: int) -> optax.GradientTransformation:
    """The generator's :func:`momentum_sgd` at ``cfg.learning_rate``, :data:`GENERATOR_LOG_SCALE_FIELDS`
    at ``cfg.log_scale_factor`` times the rate."""
    return momentum_sgd(cfg.learning_rate, cfg, steps_per_epoch, log_scale_fields=GENERATOR_LOG_SCALE_FIELDS)


def discriminator_optimizer(cfg: AdversarialConfig, steps_per_epoch: int) -> optax.GradientTransformation:
    """The configured discriminator's own rule (:attr:`~posehmm.learn.discriminator.Discriminator.optimizer`)."""
    return get_discriminator(cfg.discriminator).optimizer(cfg, steps_per_epoch)
