"""Adversarial learning of the hierarchical HMM, HHMM-A (method.md §3.2).

The generator is the HHMM (:mod:`posehmm.learn.generator`), moved in unconstrained coordinates;
the discriminator is either the HMM pair of :mod:`posehmm.learn.discriminator` (``"hmm"``, default)
or the temporal CNN of :mod:`posehmm.learn.cnn_discriminator` (``"cnn"``). Each minibatch step
draws as many fresh generated sequences as real ones (each generated sequence takes the length of
a real one), makes one discriminator step on :math:`-V`, then draws fresh sequences again and makes
one generator step on :math:`\\mathbb E_G[L(X)]` with :math:`L = -\\log D` (``"nonsaturating"``,
default) or :math:`L = \\log(1 - D)` (``"minimax"``).

Generator gradient estimators (``estimator=``), all unbiased for :math:`\\nabla_\\alpha \\mathbb E[L]`:

* ``"score"``: the score function over :math:`(\\theta, X)` with a leave-one-out batch-mean
  baseline :math:`b_n`,
  :math:`(L_n - b_n)\\,[\\nabla_{\\hat\\alpha}\\log P(\\theta_n\\mid\\hat\\alpha) + \\nabla_{\\hat\\theta}\\log P(X_n\\mid\\theta_n,\\hat\\theta)]`
  (closed-form Dirichlet/Gaussian scores; the HMM gradient for :math:`\\pi, \\kappa` from
  :func:`posehmm.hmm.gradients.loglik_grad`).
* ``"reparam"``: as ``"score"`` but :math:`\\mu = \\mu_0 + s_0\\odot\\varepsilon`, so
  :math:`\\mu_0` gets :math:`(L-b)\\nabla_\\mu\\log P(X\\mid\\theta)` and :math:`\\tau = \\log s_0` gets
  :math:`(L-b)\\nabla_\\mu\\log P(X\\mid\\theta)\\odot s_0\\odot\\varepsilon` (method.md §3.2,
  lower-variance option).
* ``"pathwise"``: additionally :math:`x_t = \\mu_{z_t} + \\sigma_{z_t}\\epsilon_t` is differentiated
  through the discriminator, :math:`\\partial L/\\partial x_t` (§4.5), for :math:`\\mu_0, \\tau, \\kappa`;
  :math:`\\eta` and :math:`\\pi` keep the score function.

On trajectories (``deltas=1`` or ``2``, the HTS dynamic features of :mod:`posehmm.models.dynamic`):
the generator's states model ``[static, delta(, delta-delta)]`` features, and a generated sequence
is the static trajectory along its state path, :math:`c = \\bar c(\\mu_n, \\sigma) + L^{-T} z`
(the maximum-likelihood trajectory plus a draw from its covariance,
:func:`posehmm.learn.generator.path_frames`), which the discriminator compares with the real static
motion. Only ``"pathwise"`` is valid there: :math:`\\mu_0, \\tau, \\kappa` get the reverse-mode
gradient through the banded solve (:func:`trajectory_cotangents`), :math:`\\eta` the Dirichlet
score of :math:`A_n` and :math:`\\pi` the score of the first state; ``"score"`` and ``"reparam"``
need the frame-wise emission score :math:`\\nabla\\log P(X\\mid\\theta,\\hat\\theta)` of an HMM,
which a trajectory's density given its path is not, and are refused.

Training follows the §3.2 schedule (defaults of
:class:`~posehmm.configs.adversarial.AdversarialConfig`): learning rate 5e-2, decayed x0.9 every 10
epochs, log-scale parameters at lr/10, momentum 0.1 (C20's ``a = 0.9``), element-wise clipping at
1, non-finite per-sample gradients skipped and counted, 120 epochs, minibatch 8. A checkpoint is written after every epoch; ``resume=True`` continues from it
bit-for-bit (every random draw is keyed by ``(seed, epoch, step)``).

The package, one concern a module:

* :mod:`.state`: the pytrees and records, :class:`State` (a checkpoint's leaves), :class:`Batch`,
  :class:`StepInfo`, :class:`AdversarialInfo` and the history field names;
* :mod:`.algorithm`: the step, blackjax style: pure :func:`init` ``-> State`` and jitted
  :func:`step` ``(key, state, batch, start) -> (State, StepInfo)`` with the configuration static,
  :func:`trainer` binding it to ``init(generator, discriminator)`` / ``step(key, state, batch)``,
  and :func:`init_discriminator`;
* :mod:`.estimators`: :func:`generator_losses`, the gradient estimators and :func:`gradient_variance`;
* :mod:`.view`: what the discriminator sees (:func:`standardise_batch`, :func:`moving_average`,
  :func:`discriminator_view`, :func:`state_mean_path`) and :func:`draw_generated`;
* :mod:`.optim`: the optax optimisers; :mod:`.diagnostics`: :func:`epoch_diagnostics`;
  :mod:`.checkpoint`: the resume file; :mod:`.loop`: :func:`fit_adversarial`;
* :mod:`.discriminators`: the one table from a ``discriminator`` name to its
  :class:`~posehmm.learn.discriminator.Discriminator` (the protocol both discriminators implement).
"""

from ...configs.adversarial import COMPARE, DISCRIMINATORS, ESTIMATORS, GENERATOR_LOSSES, LEARNABLE, AdversarialConfig
from ..discriminator import Discriminator
from .algorithm import Trainer, anchor_and_freeze, init, init_discriminator, step, trainer
from .checkpoint import CHECKPOINT_FORMAT, CHECKPOINT_NAME, CHECKPOINT_VERSION
from .diagnostics import epoch_diagnostics, velocity_log_spectrum
from .discriminators import DISCRIMINATORS_BY_NAME, get_discriminator
from .estimators import (generator_gradient, generator_gradients, generator_losses, gradient_variance,
                         trajectory_cotangents)
from .loop import fit_adversarial
from .state import DIAGNOSTIC_FIELDS, HISTORY_FIELDS, LOSS_FIELDS, AdversarialInfo, AdvState, Batch, State, StepInfo
from .view import discriminator_view, draw_generated, moving_average, standardise_batch, state_mean_path

__all__ = [
    "AdversarialConfig",
    "AdversarialInfo",
    "AdvState",
    "standardise_batch",
    "LEARNABLE",
    "COMPARE",
    "state_mean_path",
    "moving_average",
    "discriminator_view",
    "DISCRIMINATORS",
    "ESTIMATORS",
    "GENERATOR_LOSSES",
    "fit_adversarial",
    "generator_gradient",
    "generator_gradients",
    "generator_losses",
    "gradient_variance",
    "trajectory_cotangents",
    "init_discriminator",
    "HISTORY_FIELDS",
    "LOSS_FIELDS",
    "DIAGNOSTIC_FIELDS",
    "epoch_diagnostics",
    "velocity_log_spectrum",
    # the step, blackjax style
    "State",
    "Batch",
    "StepInfo",
    "init",
    "step",
    "Trainer",
    "trainer",
    "anchor_and_freeze",
    "draw_generated",
    # the discriminator protocol and the resume checkpoint
    "Discriminator",
    "DISCRIMINATORS_BY_NAME",
    "get_discriminator",
    "CHECKPOINT_NAME",
    "CHECKPOINT_FORMAT",
    "CHECKPOINT_VERSION",
]
