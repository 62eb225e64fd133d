"""Configuration of HHMM-A's adversarial phase (method.md §3.2), with the bounds of every field
(:mod:`posehmm.configs.fields`) and the flags ``posehmm fit`` builds from them. No JAX."""

from __future__ import annotations

import dataclasses

from ..errors import InvalidValueError
from .fields import check, option
from .hmm import MAX_STATES

__all__ = ["AdversarialConfig", "DISCRIMINATORS", "ESTIMATORS", "GENERATOR_LOSSES", "COMPARE", "LEARNABLE"]

DISCRIMINATORS = ("hmm", "cnn")
ESTIMATORS = ("score", "reparam", "pathwise")
GENERATOR_LOSSES = ("nonsaturating", "minimax")
COMPARE = ("frames", "mean_path")
LEARNABLE = ("pi", "sigma", "eta", "mu0", "s0")
"""Short names of the generator's parameters, in :class:`~posehmm.learn.generator.GeneratorParams` order."""


@dataclasses.dataclass(frozen=True)
class AdversarialConfig:
    """Hyperparameters of the adversarial schedule (defaults: method.md §3.2 / C20 CMU config).

    Attributes:
        discriminator: ``"hmm"`` (HMM pair) or ``"cnn"``.
        estimator: generator gradient, ``"score"``, ``"reparam"`` or ``"pathwise"`` (default: on CMU
            walking at the HHMM-M solution its variance for :math:`\\mu_0, \\tau, \\kappa` is about
            1e-4 of the score function's; ``"reparam"`` is *not* always lower than ``"score"``:
            with a tight prior, small :math:`s_0`, the prior score is the quieter one).
        generator_loss: ``"nonsaturating"`` (:math:`-\\log D`) or ``"minimax"`` (:math:`\\log(1-D)`).
        epochs: passes over the real sequences.
        batch_size: real sequences per minibatch (as many generated ones are drawn).
        learning_rate: both players' initial learning rate (HMM discriminator and generator).
        decay_rate, decay_every: the learning rate is multiplied by ``decay_rate`` every
            ``decay_every`` epochs.
        log_scale_factor: learning-rate factor of log-scale parameters (:math:`\\kappa`, :math:`\\tau`).
        momentum: fraction of the previous velocity kept (C20: ``1 - a = 0.1``).
        clip: element-wise gradient clipping threshold.
        discriminator_states: :math:`Q_d` of each HMM of the pair (C20 CMU: 3).
        discriminator_init: ``"fit"`` (EM of :math:`\\phi^-` on initial generator samples) or ``"copy"``.
        em_iters: Baum-Welch iterations of the pair's initialisation.
        cnn_hidden, cnn_kernel: width and temporal kernel of the CNN.
        cnn_learning_rate: Adam learning rate of the CNN (same decay and clipping).
        centre: the per-sequence transform of the HMM family (``HHMM(centre=True)``): real
            sequences are centred on their own channel means before training, and so is every
            generated sequence before the discriminator sees it (differentiably, so the pathwise
            gradient flows through it). The discriminator then judges the shape of the motion, not
            a subject's posture offsets, which the transform removes at test time anyway.
        scale_floor: with ``centre``, also divide each channel by ``max(its std, scale_floor)``.
        smoothing: the discriminator sees real and generated sequences through a centred moving
            average of this many frames (odd; 1 = as they are). An HMM's frames scatter
            independently around their state means, so its motion is rougher than real motion
            whatever the prior; smoothing hides that cue, which no hyperparameter of the prior can
            change, and leaves the discriminator the state-level structure the prior governs.
        learn: which generator parameters move (:data:`LEARNABLE`): ``pi`` (:math:`\\pi`), ``sigma``
            (:math:`\\sigma`), ``eta`` (:math:`\\eta`), ``mu0`` (:math:`\\mu_0`), ``s0`` (:math:`s_0`);
            the others keep their HHMM-M values.
        anchor: weight :math:`\\lambda` of a quadratic pull towards the start (the HHMM-M solution),
            :math:`\\tfrac\\lambda2\\lVert(\\mu_0-\\mu_0^{start})/s_0^{start}\\rVert^2` plus
            :math:`\\tfrac\\lambda2\\lVert u-u^{start}\\rVert^2` for the other unconstrained parameters
            :math:`u` (a trust region around the maximum-likelihood hyperparameters); 0 = none.
        compare: what of a generated sequence the discriminator judges: ``"frames"``, the sampled
            :math:`x_t = \\mu_{z_t} + \\sigma_{z_t}\\epsilon_t` (method.md §3.2), or ``"mean_path"``,
            its noise-free state-mean path :math:`\\mu_{z_t}`, the quantity an imputation
            :math:`\\sum_q\\gamma_t(q)\\mu_q` is made of (with ``smoothing`` to round its steps).
            :math:`\\sigma` then gets no gradient and :math:`\\pi` the score of :math:`z_1`.
            Needs ``estimator`` ``"pathwise"`` or ``"score"``. With ``deltas`` the mean path is the
            noise-free maximum-likelihood trajectory along the state path.
        delta_windows: with ``deltas``, its dynamic regression windows (:func:`posehmm.configs.hmm.parse_windows`;
            None: HTS's).
        deltas: dynamic features of the generator (``HHMM(deltas=...)``, :mod:`posehmm.models.dynamic`):
            0 frame-wise (the paper); 1 or 2, its states model ``[static, delta(, delta-delta)]``
            and a generated sequence is the static trajectory along its state path (the
            maximum-likelihood trajectory plus a draw from its covariance), which the discriminator
            compares with the real static motion. Needs ``estimator="pathwise"``: the score-function
            and ``reparam`` estimators use the frame-wise emission score
            :math:`\\nabla\\log P(X \\mid \\theta, \\hat\\theta)` of an HMM, which a trajectory's
            density is not.
    """

    discriminator: str = option("hmm", choices=DISCRIMINATORS, flag="--discriminator",
                                help="HMM-pair (default) or temporal-CNN discriminator")
    estimator: str = option("pathwise", choices=ESTIMATORS)
    generator_loss: str = option("nonsaturating", choices=GENERATOR_LOSSES)
    epochs: int = option(120, low=1, high=1_000_000, flag="--epochs", help="training epochs (default 120)")
    batch_size: int = option(8, low=1, high=100_000)
    learning_rate: float = option(5e-2, low=0.0, low_open=True, flag="--learning-rate", metavar="LR",
                                  help="learning rate of the generator and of the HMM-pair discriminator (default "
                                       "0.05, method.md §3.2; the CNN discriminator has its own)")
    decay_rate: float = option(0.9, low=0.0, low_open=True)
    decay_every: int = option(10, low=1, high=1_000_000)
    log_scale_factor: float = option(0.1, low=0.0, low_open=True)
    momentum: float = option(0.1, low=0.0, high=1.0, high_open=True)
    clip: float = option(1.0, low=0.0, low_open=True)
    discriminator_states: int = option(3, low=1, high=MAX_STATES)
    discriminator_init: str = option("fit", choices=("fit", "copy"))
    em_iters: int = option(20, low=0, high=100_000)
    cnn_hidden: int = option(32, low=1, high=4096)
    cnn_kernel: int = option(5, low=1, high=255, odd=True)
    cnn_learning_rate: float = option(1e-3, low=0.0, low_open=True)
    centre: bool = option(False)
    scale_floor: float = option(0.0, low=0.0, high=1e6)
    smoothing: int = option(1, low=1, high=1001, odd=True, flag="--smoothing", metavar="K",
                            help="the discriminator sees real and generated sequences through a K-frame moving "
                                 "average (odd; default 1 = as they are)")
    learn: tuple[str, ...] = option(LEARNABLE, choices=LEARNABLE, flag="--learn", metavar="LIST",
                                    help=f"the parameters the adversarial phase moves, comma-separated from "
                                         f"{','.join(LEARNABLE)} (default all)")
    anchor: float = option(0.0, low=0.0, flag="--anchor", metavar="LAMBDA",
                           help="weight of a quadratic pull of the hyperparameters towards the HHMM-M start "
                                "(default 0: none; docs/adversarial.md)")
    compare: str = option("frames", choices=COMPARE, flag="--compare",
                          help="what of a generated sequence the discriminator judges: its sampled frames "
                               "(default, method.md §3.2) or its noise-free state-mean path")
    deltas: int = option(0, low=0, high=2)
    delta_windows: str | None = option(None, kind="str")

    def __post_init__(self):
        check(self)             # plain types; learn a tuple, so the config hashes (a static jit argument)
        from .hmm import check_windows

        check_windows(self)
        if self.scale_floor > 0 and not self.centre:
            raise InvalidValueError("scale_floor > 0 needs centre=True")
        if self.compare == "mean_path" and self.estimator == "reparam":
            raise InvalidValueError("compare='mean_path' needs estimator 'pathwise' or 'score' (the reparam "
                                    "estimator differentiates the frames' density, which a mean path does not have)")
        if self.deltas and self.estimator != "pathwise":
            raise InvalidValueError(f"estimator={self.estimator!r} is not available with deltas={self.deltas}: it uses "
                                    "the frame-wise HMM emission score, and a trajectory's density given its state "
                                    "path is not the product of per-frame emissions; use estimator='pathwise'")

    @property
    def order(self):
        """The generator's dynamic windows: ``deltas``, or the parsed ``delta_windows``
        (:func:`posehmm.configs.hmm.dynamic_order`)."""
        from .hmm import dynamic_order

        return dynamic_order(self)

    def resume_key(self) -> dict:
        """Fields a resumed run must share with the checkpoint (all but ``epochs``)."""
        d = dataclasses.asdict(self)
        d.pop("epochs")
        d["learn"] = list(d["learn"])             # as JSON gives it back
        return d
