"""Configurations of the HMM family: the plain HMM (:class:`HMMConfig`) and HHMM-M, Algorithm 1
(:class:`EBConfig`), with the bounds of every field (:mod:`posehmm.configs.fields`). No JAX."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from .fields import check, option

__all__ = ["HMMConfig", "EBConfig", "TRANSITION_UPDATES", "MAX_STATES", "MAX_SEED"]

TRANSITION_UPDATES = ("mean", "mode")
"""How MAP-EM updates :math:`A_n`: the Dirichlet posterior mean or its mode."""
MAX_STATES = 1000
"""Largest ``num_states`` a configuration accepts."""
MAX_SEED = 2 ** 63 - 1
"""Largest seed a configuration accepts (every seed is an int in ``[0, MAX_SEED]``)."""

CENTRE_HELP = ("centre every sequence on its observed mean before fitting, scoring and imputing (the mean is "
               "added back to imputations; samples draw a person's mean and scale from a prior learned over the "
               "training sequences): carries a model over to "
               "subjects it was not trained on (docs/cross_subject.md). Off in Algorithm 1 as the paper states it; "
               "'posehmm fit' turns it on for hmm and hhmm-m unless --paper (--no-centre turns it off)")
SCALE_FLOOR_HELP = ("with --centre, also divide each channel by max(its observed std, S) per sequence (z-units; 1 is "
                    "a good start); with --subject-offset, rescale each channel about its observed mean by the same "
                    "factor")


DELTAS_HELP = ("dynamic features: the states also model each channel's delta (1) and delta-delta (2), HTS's "
               "regression windows, and imputations and samples are the maximum-likelihood smooth trajectories "
               "(Tokuda et al. 2000) instead of state means; 0 is frame-wise, the paper's model ('posehmm fit' "
               "uses 2 for hmm and hhmm-m unless --paper)")


GLOBAL_VARIANCE_HELP = ("with --deltas: scale each sampled channel about its mean so that its variance over the "
                        "sequence is the training sequences' mean variance (the global-variance postfilter of "
                        "HMM-based speech synthesis; trajectories alone are too smooth); --no-global-variance "
                        "samples the trajectory model as it is")


SUBJECT_OFFSET_HELP = ("a subject level in the hierarchy: every take (file) has its own offset of the joint angles, "
                       "shared by its states and windows, with a Gaussian prior learned by empirical Bayes; it is "
                       "estimated inside MAP-EM for every new sequence and drawn from its prior for every sample (a new "
                       "person). Replaces --centre (docs/cross_subject.md)")
OFFSET_SHRINKAGE_HELP = ("with --subject-offset: shrink the offsets' prior covariance towards its diagonal by this "
                         "weight (1: channels independent; below 1, a hidden joint's offset is predicted from the "
                         "observed joints')")
EB_EXPECTATIONS_HELP = ("empirical Bayes from posterior expectations rather than modes: s0^2 includes each sequence's "
                        "posterior variance of its means and the Dirichlet is fitted to expected log transition "
                        "probabilities (Algorithm 1 as printed uses the modes)")


def subject_options():
    """The subject level's fields: ``subject_offset``, ``offset_shrinkage``, ``min_offset_variance``."""
    return (option(False, flag="--subject-offset", help=SUBJECT_OFFSET_HELP),
            option(1.0, low=0.0, high=1.0, flag="--offset-shrinkage", metavar="W", help=OFFSET_SHRINKAGE_HELP),
            option(1e-4, low=1e-12, high=1e6))


def _check_subject(config) -> None:
    if config.subject_offset and config.centre:
        from ..errors import InvalidValueError

        raise InvalidValueError("subject_offset replaces centre (each take's offset is then learned rather than "
                                "taken from its observed mean): use one of them")


DELTA_WINDOWS_HELP = ("with --deltas: the dynamic regression windows instead of HTS's (-0.5,0,0.5 and 1,-2,1), as "
                      "coefficients centred on the frame, windows separated by ';', one per delta "
                      "(e.g. --delta-windows=-0.2,-0.1,0,0.1,0.2 for a 5-frame delta, with '=' since it starts with a "
                      "minus; odd lengths up to 15, coefficients summing to 0); sets --deltas to the number of windows; "
                      "stored in the model file")
MAX_WINDOW = 15
"""Longest regression window (``delta_windows``): 0.5 s at 30 fps."""


def parse_windows(text: str) -> tuple[tuple[float, ...], ...]:
    """The dynamic windows of a ``delta_windows`` string (``"-0.5,0,0.5;1,-2,1"``), checked: each an odd
    number (at most :data:`MAX_WINDOW`) of finite coefficients, not all zero, summing to 0 (so a
    per-sequence offset, the transform's or the subject level's, leaves the dynamic features alone)."""
    import math

    from ..errors import InvalidValueError

    windows = []
    for i, part in enumerate(str(text).split(";"), start=1):
        try:
            w = tuple(float(v) for v in part.split(","))
        except ValueError:
            raise InvalidValueError(f"delta_windows: window {i} ({part.strip()!r}) is not comma-separated numbers") from None
        if len(w) % 2 != 1 or len(w) > MAX_WINDOW:
            raise InvalidValueError(f"delta_windows: window {i} has {len(w)} coefficients; a window has an odd "
                                    f"number, centred on the frame, at most {MAX_WINDOW}")
        if not all(math.isfinite(v) for v in w) or not any(w):
            raise InvalidValueError(f"delta_windows: window {i} must have finite coefficients, not all zero")
        if abs(sum(w)) > 1e-9 * sum(abs(v) for v in w):
            raise InvalidValueError(f"delta_windows: window {i}'s coefficients sum to {sum(w):g}; a dynamic window "
                                    "measures change, so its coefficients sum to 0 (a constant offset has no delta)")
        windows.append(w)
    return tuple(windows)


HTS_WINDOWS = ((-0.5, 0.0, 0.5), (1.0, -2.0, 1.0))
"""HTS's dynamic windows (:data:`posehmm.hmm.trajectory.DELTA_WINDOWS` without the static one)."""


def dynamic_order(config):
    """What the dynamic-feature functions take as ``order``: ``config.deltas``, or the parsed
    ``config.delta_windows`` (a tuple of windows) when given and not HTS's own (which are then the int,
    so they share the default's compiled programs and numbers)."""
    if not config.delta_windows:
        return int(config.deltas)
    windows = parse_windows(config.delta_windows)
    return int(config.deltas) if windows == HTS_WINDOWS[: len(windows)] else windows


def check_windows(config) -> None:
    if config.delta_windows is None:
        return
    from ..errors import InvalidValueError

    n = len(parse_windows(config.delta_windows))
    if n != config.deltas:
        raise InvalidValueError(f"delta_windows has {n} window(s) but deltas={config.deltas}: give one window per delta")


def delta_windows_option():
    """The ``delta_windows`` field (``--delta-windows W``): custom dynamic windows, or None for HTS's."""
    return option(None, kind="str", flag="--delta-windows", metavar="W", help=DELTA_WINDOWS_HELP)


def global_variance_option():
    """The ``global_variance`` field: the samples' global-variance postfilter (with deltas)."""
    return option(True, flag="--global-variance", help=GLOBAL_VARIANCE_HELP)


def deltas_option():
    """The ``deltas`` field: the number of dynamic windows (0, 1, 2; ``--deltas N``)."""
    return option(0, low=0, high=2, flag="--deltas", metavar="N", help=DELTAS_HELP)


def centre_option():
    """The ``centre`` field of the per-sequence transform (``--centre``)."""
    return option(False, flag="--centre", help=CENTRE_HELP)


def scale_floor_option():
    """The ``scale_floor`` field of the per-sequence transform (``--scale-floor S``, S > 0)."""
    return option(0.0, low=0.0, high=1e6, flag="--scale-floor", metavar="S", help=SCALE_FLOOR_HELP,
                  flag_bounds={"low_open": True})


@dataclass(frozen=True)
class HMMConfig:
    """Settings of :class:`~posehmm.models.gaussian_hmm.GaussianHMM` (JSON-serialisable): ``num_states``,
    Baum-Welch ``max_iter`` and relative ``tol``, variance floor ``min_variance``, k-means ``n_init``
    and ``seed``; ``centre``, ``scale_floor``, ``deltas``, ``global_variance`` and the subject level
    (``subject_offset``, ``offset_shrinkage``, ``min_offset_variance``) and ``delta_windows`` as in
    :class:`EBConfig`."""

    num_states: int = option(10, low=1, high=MAX_STATES)
    max_iter: int = option(100, low=0, high=100_000)
    tol: float = option(1e-4, low=0.0)
    min_variance: float = option(1e-3, low=0.0, low_open=True)
    n_init: int = option(10, low=1, high=1000)
    seed: int = option(0, low=0, high=MAX_SEED)
    centre: bool = centre_option()
    scale_floor: float = scale_floor_option()
    deltas: int = deltas_option()
    global_variance: bool = global_variance_option()
    subject_offset: bool = subject_options()[0]
    offset_shrinkage: float = subject_options()[1]
    min_offset_variance: float = subject_options()[2]
    delta_windows: str | None = delta_windows_option()

    def __post_init__(self):
        check(self)
        _check_subject(self)
        check_windows(self)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class EBConfig:
    """Settings of HHMM-M, Algorithm 1 (:func:`~posehmm.learn.empirical_bayes.fit_empirical_bayes`;
    all JSON-serialisable).

    Attributes:
        num_states: ``Q``.
        tie_means: share :math:`\\mu` across sequences (method.md §1.3).
        transition_update: ``"mean"`` (posterior mean, default) or ``"mode"`` (MAP mode; then
            :math:`\\eta` is kept :math:`\\ge 1`, where the mode exists).
        concentration: :math:`c` of the initial :math:`\\eta = c A_{init} + 0.01`; None means ``Q``.
        max_iter: maximum number of outer (Step 4) updates.
        tol: outer stop: relative change of eq. (18).
        map_em_iters: maximum MAP-EM iterations per Step 3.
        map_em_tol: MAP-EM stop: relative change of its objective.
        min_variance: floor :math:`\\epsilon_\\Sigma` added to the emission variances.
        min_prior_variance: absolute floor :math:`\\epsilon` added to :math:`s_0^2`.
        prior_variance_floor: also add this fraction of :math:`\\sigma^2_{qd}` to :math:`s_{0,qd}^2`,
            i.e. the prior on a state mean is worth at most ``1/prior_variance_floor`` frames. Without
            it the joint-mode fixed point collapses :math:`s_0^2` to :math:`\\epsilon` whenever the
            between-sequence spread is below ~3 times the per-sequence estimation noise
            (few sequences), and adaptation to a new subject becomes impossible.
        dirichlet_min_std: skip the precision update of a row of :math:`\\eta` whose entries vary
            across sequences by less than this standard deviation.
        max_precision: cap on :math:`\\sum_j \\eta_{qj}`.
        warm_start: start each Step 3 from the previous :math:`\\theta^*` (True) or from the prior
            mean (False); the first Step 3 always starts at the prior mean.
        n_init: k-means restarts.
        seed: seed of the k-means initialisation (the only random step).
        centre: (used by the model classes) centre every sequence on the mean of its observed
            entries before fitting, adapting, scoring and imputing, and add the mean back to the
            imputation: a per-sequence offset shared by all states that removes a subject's
            posture offsets (docs/cross_subject.md). ``adapt``'s parameters live in the transformed
            coordinates; samples are people in the data's coordinates (each draws its mean and scale
            from :class:`~posehmm.transform.TransformPrior`, learned by ``fit``). Scores are then
            conditional on each sequence's own mean: compare them only between models with the
            same transform. False is Algorithm 1 as the paper states it.
        scale_floor: with ``centre``, also divide each channel by ``max(its observed std,
            scale_floor)`` (per sequence; the imputation is scaled back and scores include the
            log-Jacobian); 0 centres only. With ``subject_offset`` (and no ``centre``) the same factor
            rescales each channel about its observed mean; without either it is unused.
        deltas: dynamic features (:mod:`posehmm.models.dynamic`): 0 frame-wise (the paper), 1 adds
            each channel's delta, 2 also its delta-delta; the model's emissions are then
            ``(deltas + 1) D`` features and imputations and samples are maximum-likelihood
            trajectories.
        global_variance: with deltas, samples pass the global-variance postfilter
            (:mod:`posehmm.models.trajectory_scale`).
        subject_offset: the subject level: one offset :math:`b_g` of the static channels per take
            (group of sequences), shared by all states, :math:`b_g \\sim \\mathcal N(0, S)`, MAP-estimated
            inside MAP-EM and drawn from the prior for samples; ``S`` is learned by empirical Bayes from
            the offsets' posterior means and covariances. Not with ``centre``.
        offset_shrinkage: weight :math:`\\lambda` of ``S = (1 - \\lambda) \\hat S + \\lambda\\, \\mathrm{diag}\\hat S``.
        min_offset_variance: floor added to the diagonal of ``S``.
        delta_windows: with ``deltas``, the dynamic regression windows (``"-0.5,0,0.5;1,-2,1"``: coefficients
            centred on the frame, windows separated by ``;``, one per delta; :func:`parse_windows`) instead
            of HTS's; None: HTS's.
        eb_expectations: Step 4 from posterior expectations (the spread of the means includes their
            posterior variances; the Dirichlet is fitted to expected log probabilities) instead of the
            modes of Algorithm 1.
    """

    num_states: int = option(10, low=1, high=MAX_STATES)
    tie_means: bool = option(False)
    transition_update: str = option("mean", choices=TRANSITION_UPDATES)
    concentration: float | None = option(None, kind="float", low=0.0, low_open=True)
    max_iter: int = option(30, low=0, high=100_000)
    tol: float = option(1e-4, low=0.0)
    map_em_iters: int = option(10, low=0, high=100_000)
    map_em_tol: float = option(1e-4, low=0.0)
    min_variance: float = option(1e-3, low=0.0, low_open=True)
    min_prior_variance: float = option(1e-6, low=0.0, low_open=True)
    prior_variance_floor: float = option(0.1, low=0.0)
    dirichlet_min_std: float = option(1e-3, low=0.0)
    max_precision: float = option(1e6, low=0.0, low_open=True)
    warm_start: bool = option(True)
    n_init: int = option(10, low=1, high=1000)
    seed: int = option(0, low=0, high=MAX_SEED)
    centre: bool = centre_option()
    scale_floor: float = scale_floor_option()
    deltas: int = deltas_option()
    global_variance: bool = global_variance_option()
    subject_offset: bool = subject_options()[0]
    offset_shrinkage: float = subject_options()[1]
    min_offset_variance: float = subject_options()[2]
    eb_expectations: bool = option(False, flag="--eb-expectations", help=EB_EXPECTATIONS_HELP)
    delta_windows: str | None = delta_windows_option()

    def __post_init__(self):
        check(self)
        _check_subject(self)
        check_windows(self)

    def to_dict(self) -> dict:
        return asdict(self)
