"""The hierarchical HMM (HHMM) as a fitted-model object: fit (HHMM-M), adapt, score, sample, reconstruct.

Each sequence ``n`` has its own :math:`\\theta_n = \\{A_n, \\mu_n\\}` drawn from the learned prior
:math:`P(\\theta \\mid \\hat\\alpha)` (method.md §1); :math:`\\pi` and :math:`\\sigma^2` are shared.
The object holds the configuration and, once fitted, an immutable :class:`HHMMHyper`.

Examples:
    >>> import numpy as np
    >>> from posehmm.models import HHMM
    >>> rng = np.random.default_rng(0)
    >>> seqs = [rng.normal(size=(40, 2)) + (i % 2) for i in range(6)]
    >>> model = HHMM(num_states=2, max_iter=3).fit(seqs)
    >>> model.info.num_iterations <= 3
    True
    >>> model.score(seqs).per_sequence.shape
    (6,)
"""

from __future__ import annotations

import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .._deprecation import moved
from .._random import as_key
from .._validate import check_hyper, check_sample_args
from ..errors import InvalidValueError, ShapeError
from ..hmm.batch import check_sequences
from ..learn.empirical_bayes import EBConfig, fit_empirical_bayes
from ..learn import generator
from ..learn.map_em import map_em
from ..params import HHMMHyper, HMMParams, SequenceParams, hmm_params, prior_mean
from ..registry import register_kind
from ..transform import SequenceTransform
from . import dynamic
from .trajectory_scale import (TrajectoryCalibration, fit_trajectory_scale, scaled_log_sigma,
                               training_global_variance)
from .subject import SubjectLevel
from .base import FitInfo, MotionModel, Samples, Score, iteration_bar, make_score
from .batch import as_lists, impute, prepare, require_mask, restore

__all__ = ["HHMM", "AdversarialHHMM", "FitInfo", "Score", "Samples", "batch_log_likelihood"]


def batch_log_likelihood(hyper: HHMMHyper, theta: SequenceParams, x, mask, observed) -> jax.Array:
    """``(N,)`` :math:`\\log P(X_n \\mid \\theta_n, \\hat\\theta)` at fixed :math:`\\theta_n`.

    Runs the MAP-EM program with zero iterations (one E-step), so it shares its compilation.
    """
    centre = jnp.zeros(x.shape[-1], x.dtype)
    return map_em(hyper, theta, x, mask, observed, centre, 0.0, num_iters=0).log_likelihood


def _checked_hyper(hyper: HHMMHyper) -> HHMMHyper:
    """``hyper`` as JAX arrays of strong dtype (one jit cache entry), checked by :func:`~posehmm._validate.check_hyper`."""
    hyper = HHMMHyper(*(jnp.asarray(np.asarray(v)) for v in hyper))
    check_hyper("hyper", hyper)
    return hyper


@register_kind("hhmm-m")
class HHMM(SubjectLevel, TrajectoryCalibration, MotionModel):
    """Hierarchical Gaussian HMM learned by Algorithm 1 (HHMM-M), in the spirit of hmmlearn.

    Args:
        num_states: ``Q``.
        dtype: computation dtype (default: float64 when x64 is enabled and the data are float64).
        **config: any other field of :class:`~posehmm.learn.empirical_bayes.EBConfig` (``tie_means``,
            ``max_iter``, ``seed``, ...), with its defaults.

    Attributes (after ``fit`` or ``load``):
        hyper: the fitted :class:`HHMMHyper`.
        tied_means: ``(Q, D)`` shared means when ``tie_means``, else None.
        train_theta: :math:`\\theta^*` of the training sequences (after ``fit`` only).
        info: :class:`FitInfo`.
        kind: ``"hhmm-m"`` (fitted here) or e.g. ``"hhmm-a"`` (adversarially learned hyperparameters).
        preprocessing: the preprocessing pipeline as a JSON-ready dict (or None), stored with the model.
        extra: additional named arrays a learner wants saved with the model.
    """

    hierarchical = True
    accepts_groups = True

    def __init__(self, num_states: int = 10, *, dtype=None, **config):
        self.config = EBConfig(num_states=num_states, **config)
        self.dtype = dtype
        self.kind = type(self).kind
        self.hyper: HHMMHyper | None = None
        self.tied_means = None
        self.train_theta: SequenceParams | None = None
        self.trajectory_scale: np.ndarray | None = None
        """With deltas: ``(D,)`` the trajectory covariance scale of samples (:mod:`posehmm.models.trajectory_scale`)."""
        self.trajectory_gv: np.ndarray | None = None
        """With deltas: ``(D,)`` the training data's global variance, the target of the samples' postfilter."""
        self.offset_cov: np.ndarray | None = None
        """With ``subject_offset``: ``(D, D)`` the prior covariance of a take's offset (the subject level)."""
        self.train_offsets: np.ndarray | None = None
        """With ``subject_offset``: ``(N, D)`` the training sequences' MAP offsets (after ``fit`` only)."""
        self.transform_prior = None
        """With ``centre``: the :class:`~posehmm.transform.TransformPrior` of a person's mean and scale,
        from which samples draw theirs (samples are then in the data's coordinates)."""
        self.info: FitInfo | None = None
        self.preprocessing: dict | None = None
        self.extra: dict[str, np.ndarray] = {}
        self.data_info: dict | None = None

    # -- construction --------------------------------------------------------------------------

    @classmethod
    def from_hyper(cls, hyper: HHMMHyper, *, kind: str | None = None, tied_means=None, info: FitInfo | None = None,
                   preprocessing: dict | None = None, extra: dict | None = None, **config) -> "HHMM":
        """Wrap given hyperparameters as a fitted model of this class's kind.

        ``config`` takes the constructor's keyword arguments (``num_states`` defaults to the hyper's);
        ``kind`` (default: the class's) is only recorded.
        """
        hyper = _checked_hyper(hyper)
        q, d = hyper.num_states, hyper.emission_dim
        config.setdefault("num_states", q)
        if int(config["num_states"]) != q:
            raise ShapeError(f"num_states={config['num_states']} does not match the hyper's Q={q}")
        model = cls(**config)
        model.kind = cls.kind if kind is None else str(kind)
        model.hyper = hyper
        if tied_means is not None:
            tm = jnp.asarray(tied_means, hyper.prior_means.dtype)
            if tm.shape != (q, d):
                raise ShapeError(f"tied_means must have shape {(q, d)}, got {tm.shape}")
            model.tied_means = tm
        elif model.config.tie_means:
            raise InvalidValueError("a tie_means model needs tied_means")
        model.info = info
        model.preprocessing = preprocessing
        model.extra = dict(extra or {})
        return model

    # -- properties ------------------------------------------------------------------------------

    @property
    def num_states(self) -> int:
        return self.config.num_states

    @property
    def emission_dim(self) -> int:
        """``D``, the channels of the data (the model's emissions are ``(deltas + 1) D`` features)."""
        self._require_fitted()
        return self.hyper.emission_dim // (self.config.deltas + 1)

    @property
    def is_fitted(self) -> bool:
        return self.hyper is not None

    def _require_fitted(self):
        if self.hyper is None:
            raise InvalidValueError(f"this {type(self).__name__} is not fitted yet; call fit() or load() first")

    def _dtype(self):
        return self.hyper.prior_means.dtype

    def prior_theta(self) -> SequenceParams:
        """:math:`E[\\theta \\mid \\hat\\alpha]` (``(Q, Q)``, ``(Q, D)``; the tied means when tied)."""
        self._require_fitted()
        pm = prior_mean(self.hyper)
        return pm if self.tied_means is None else pm._replace(means=self.tied_means)

    def hmm_params(self, theta: SequenceParams | None = None) -> HMMParams:
        """The bottom-layer HMM of one :math:`\\theta` (default: the prior mean)."""
        return hmm_params(self.hyper, self.prior_theta() if theta is None else theta)

    def hierarchy(self) -> dict:
        """The state of the hierarchy, JSON-ready (``fit --json`` and the model file report it).

        * ``row_precision``: min / median / max over the states of the Dirichlet precision
          :math:`\\sum_j \\eta_{qj}` (large: the sequences' transitions hardly differ);
        * ``s0_over_sigma``: 10th / 50th / 90th percentiles of :math:`s_{0,qd} / \\sigma_{qd}` over the
          static channels (small: the state means hardly vary between sequences);
        * ``share_at_floor``: the share of the :math:`s_{0,qd}^2` within 1 % of their floor
          (``min_prior_variance + prior_variance_floor * sigma^2``);
        * with the subject level, ``offset_std``: 10th / 50th / 90th percentiles over the channels of
          the prior standard deviation of a take's offset, in the model's units.
        """
        self._require_fitted()
        d = self.emission_dim
        prec = np.asarray(self.hyper.concentration, np.float64).sum(axis=1)
        s0 = np.exp(np.asarray(self.hyper.prior_log_scale, np.float64))[:, :d]
        sig = np.exp(np.asarray(self.hyper.log_sigma, np.float64))[:, :d]
        floor = self.config.min_prior_variance + self.config.prior_variance_floor * sig ** 2
        out = {"row_precision": [float(v) for v in (prec.min(), np.median(prec), prec.max())],
               "s0_over_sigma": [float(v) for v in np.percentile(s0 / sig, [10, 50, 90])],
               "share_at_floor": float(np.mean(s0 ** 2 <= 1.01 * floor))}
        return {**out, **self._offset_summary()}

    # -- learning --------------------------------------------------------------------------------

    def fit(self, sequences, *, callback=None, progress: bool = False, groups=None) -> "HHMM":
        """Fit by Algorithm 1 (:func:`~posehmm.learn.empirical_bayes.fit_empirical_bayes`); returns ``self``.

        Args:
            sequences: list of ``(T_n, D)`` arrays (or one ``(T, D)`` array).
            callback: ``callback(iteration, objective)`` after every outer iteration.
            progress: show a progress bar of the outer iterations on stderr.
            groups: with ``subject_offset``, the take (file) of each sequence, any hashable labels:
                windows of one take share its offset (default: every sequence its own take).
        """
        self._fit_transform_prior(check_sequences(sequences))
        if not self.transform.identity:
            sequences = [self.transform.forward(s)[0] for s in check_sequences(sequences)]
        statics = sequences
        if self.config.deltas:
            statics = check_sequences(sequences)
            sequences = dynamic.training_features(statics, self._order)
            if any(s.shape[0] == 0 for s in sequences):
                raise InvalidValueError(f"with deltas every training sequence needs at least "
                                        f"{2 * dynamic.half_width(self._order) + 1} frames (its longest window)")
        s_dim = check_sequences(statics)[0].shape[1]
        with iteration_bar(f"fit {self.kind} Q={self.num_states}", callback, progress, first=1) as cb:
            (hyper, theta), info = fit_empirical_bayes(sequences, self.config, callback=cb, dtype=self.dtype,
                                                       groups=groups, offset_dim=s_dim)
        self.hyper = hyper
        self.train_theta = theta
        self.tied_means = theta.means[0] if self.config.tie_means else None
        self.trajectory_scale = self.trajectory_gv = None
        self.offset_cov = self.train_offsets = None
        if self.config.subject_offset:
            self.offset_cov, self.train_offsets = info.offset_cov, info.offsets
            statics = [np.asarray(x, np.float64) - b for x, b in zip(check_sequences(statics), info.offsets)]
        if self.config.deltas:
            self.trajectory_gv = training_global_variance(statics)
            self.trajectory_scale = fit_trajectory_scale(hyper.initial_probs, jnp.asarray(theta.transition_matrix),
                                                         jnp.asarray(theta.means), hyper.log_sigma, statics,
                                                         self._order)
        self.kind = "hhmm-m"
        self.info = FitInfo("hhmm-m", info.objective, info.num_iterations, info.converged, info.seconds, info)
        return self

    # -- using a fitted model ----------------------------------------------------------------------

    @property
    def transform(self) -> SequenceTransform:
        """The per-sequence transform of the ``centre`` / ``scale_floor`` options (:mod:`posehmm.transform`)."""
        c = self.config
        return SequenceTransform(c.centre, c.scale_floor if (c.centre or c.subject_offset) else 0.0)

    def _batch(self, sequences, observed=None, *, features: bool = True):
        """A validated, padded :class:`~posehmm.models.batch.Batch`; ``observed`` is all True when not
        given; transformed on the observed entries when ``config.centre``; in the model's feature
        space (with deltas) when ``features``."""
        self._require_fitted()
        b = prepare(sequences, observed, self.emission_dim, self._dtype(), self.transform)
        return dynamic.to_features(b, self._order) if features and self.config.deltas else b

    def _theta_batch(self, n: int, theta: SequenceParams | None = None) -> SequenceParams:
        pm = self.prior_theta() if theta is None else theta
        q, d = self.hyper.num_states, self.hyper.emission_dim
        dtype = self._dtype()
        return SequenceParams(jnp.broadcast_to(jnp.asarray(pm.transition_matrix, dtype), (n, q, q)),
                              jnp.broadcast_to(jnp.asarray(pm.means, dtype), (n, q, d)))

    def _posture_params(self):
        """``(A, means)`` of the prior mean (:class:`~posehmm.models.subject.SubjectLevel`)."""
        pt = self.prior_theta()
        return pt.transition_matrix, pt.means

    def _adapt_batch(self, x, mask, observed, num_iters: int | None, *, adapt_theta: bool = True):
        iters = self.config.map_em_iters if num_iters is None else int(num_iters)
        if iters < 0:
            raise InvalidValueError(f"num_iters must be >= 0, got {iters}")
        w = (mask[..., None] & observed).astype(x.dtype)
        cnt = jnp.sum(w, axis=(0, 1))
        centre = jnp.where(cnt > 0, jnp.sum(x * w, axis=(0, 1)) / jnp.where(cnt > 0, cnt, 1.0), 0.0)
        offset0 = None
        if self.config.subject_offset:
            if iters == 0 and not adapt_theta:
                iters = self.config.map_em_iters
            offset0 = self._start_offsets(x, mask, observed)
        return map_em(self.hyper, self._theta_batch(x.shape[0]), x, mask, observed, centre, self.config.map_em_tol,
                      num_iters=iters, transition_update=self.config.transition_update, tie_means=False,
                      fixed_means=self.tied_means is not None, offset_prec=self._offset_prec(),
                      offset0=offset0, adapt_theta=adapt_theta)

    def _offsets(self, res, n: int):
        """``(N, D)`` NumPy offsets of a MAP-EM result (zeros without the subject level)."""
        if not self.config.subject_offset:
            return np.zeros((n, self.emission_dim))
        return np.asarray(res.offset, np.float64)

    def adapt(self, x, observed=None, *, num_iters: int | None = None) -> SequenceParams:
        """MAP-EM of :math:`\\theta_n` for one new sequence under the learned prior.

        Starts at the prior mean (``num_iters=0`` returns it unchanged); a tied model adapts
        only the transitions.

        Args:
            x: ``(T, D)``; observed: optional ``(T, D)`` bool (False = missing, may be NaN in ``x``).
            num_iters: MAP-EM iterations (default ``map_em_iters``).

        Returns:
            :class:`SequenceParams` with ``(Q, Q)`` and ``(Q, D)`` leaves.
        """
        _, xb, mask, o, _, _ = self._batch([x], None if observed is None else [observed])
        res = self._adapt_batch(xb, mask, o, num_iters)
        return jax.tree_util.tree_map(lambda v: v[0], res.theta)

    def adapt_batch(self, sequences, observed=None, *, num_iters: int | None = None) -> SequenceParams:
        """:meth:`adapt` for a list of sequences at once: ``(N, Q, Q)``, ``(N, Q, D)``."""
        _, xb, mask, o, _, _ = self._batch(sequences, observed)
        return self._adapt_batch(xb, mask, o, num_iters).theta

    def score(self, sequences, *, adapt: bool = True, num_samples: int = 0, key=None) -> Score:
        """Per-frame test log-likelihood (method.md §5.3).

        Args:
            sequences: list of ``(T_n, D)`` arrays.
            adapt: evaluate at :math:`\\theta_n` MAP-adapted to each sequence (default), else at
                the prior mean.
            num_samples: if > 0, instead estimate the marginal likelihood
                :math:`\\log \\frac1S\\sum_s P(X_n \\mid \\theta_s)` with ``S`` draws
                :math:`\\theta_s \\sim P(\\theta\\mid\\hat\\alpha)`, independent per sequence (needs ``key``).
            key: JAX PRNG key (Monte Carlo only).

        Returns:
            :class:`Score`.
        """
        seqs, x, mask, o, lengths, offsets = self._batch(sequences)
        n = x.shape[0]
        if num_samples:
            if key is None:
                raise InvalidValueError("score(num_samples > 0) needs a PRNG key")
            if int(num_samples) < 1:
                raise InvalidValueError(f"num_samples must be >= 0, got {num_samples}")
            if self.config.subject_offset:      # theta is marginalised; each take's offset is its MAP value
                from ..learn.map_em import shifted

                off = self._adapt_batch(x, mask, o, None, adapt_theta=False).offset
                x = shifted(x, off)
            s = int(num_samples)
            draws = generator.sample_theta(key, self.hyper, s * n, self.tied_means)
            lls = np.stack([np.asarray(batch_log_likelihood(
                self.hyper, self._theta_batch(n, SequenceParams(*(jnp.asarray(v[i * n:(i + 1) * n], self._dtype())
                                                                  for v in draws))), x, mask, o))
                for i in range(s)])                                               # (S, N)
            top = lls.max(axis=0)
            ll = top + np.log(np.exp(lls - top).mean(axis=0))
        elif adapt:
            ll = self._adapt_batch(x, mask, o, None).log_likelihood
        elif self.config.subject_offset:        # the offsets still adapt; theta stays at the prior mean
            ll = self._adapt_batch(x, mask, o, None, adapt_theta=False).log_likelihood
        else:
            ll = batch_log_likelihood(self.hyper, self._theta_batch(n), x, mask, o)
        return make_score(np.asarray(ll) - self.transform.log_jacobian(offsets, lengths), lengths)

    def sample(self, key, num_sequences: int, num_timesteps: int, *, sequences: slice | None = None) -> Samples:
        """Generate (method.md §1.3): :math:`\\theta_n \\sim P(\\theta\\mid\\hat\\alpha)` per sequence, then states, then frames.

        ``key`` is a JAX PRNG key or an int seed (``PRNGKey(seed)``). ``sequences`` (a ``slice`` of
        ``range(num_sequences)``, step 1) returns only those sequences of the ``num_sequences``,
        equal to the matching rows of the whole call and drawn at the cost of the chunks
        (:func:`~posehmm.learn.generator.sample_chunks`) they fall in.

        Returns:
            :class:`Samples` with NumPy arrays ``x (N, T, D)``, ``states (N, T)`` and ``theta``.
        """
        self._require_fitted()
        num_sequences, num_timesteps = check_sample_args(num_sequences, num_timesteps)
        key = as_key(key)
        theta, states, x = generator.sample_hhmm(key, self.hyper, num_sequences, num_timesteps,
                                                 tied_means=self.tied_means, sequences=sequences)
        if self.config.deltas:      # the frames are the trajectories along the paths, under each theta_n
            first = 0 if sequences is None else sequences.indices(num_sequences)[0]
            x = np.asarray(dynamic.sample_trajectories(
                jax.random.fold_in(key, dynamic.TRAJECTORY_KEY), jnp.asarray(states),
                jnp.asarray(theta.means, self._dtype()),
                scaled_log_sigma(self.hyper.log_sigma, self._scale(), self._order), first, order=self._order,
                num_timesteps=num_timesteps))
            x = self._postfilter(x)
        x = self._with_offsets(x, key, num_sequences, sequences)      # every sample a new person
        return Samples(x, states, theta)

    def reconstruct(self, x, observed, *, adapt: bool = True, em_iters: int = 0):
        """Fill missing channels by the posterior mean :math:`\\sum_q \\gamma_t(q)\\mu_q` (method.md §5.3), or
        with deltas by the maximum-likelihood trajectory (:mod:`posehmm.models.dynamic`).

        Args:
            x: ``(T, D)`` (missing entries may hold anything, NaN included), or a list of such arrays.
            observed: ``(T, D)`` bool, False where missing (a list when ``x`` is a list).
            adapt: MAP-adapt :math:`\\theta` to the observed part first (else use the prior mean).
            em_iters: with deltas, that many EM updates of the trajectory after the first solve
                (:func:`~posehmm.models.dynamic.impute_trajectory`).

        Returns:
            ``(T, D)`` NumPy array (a list for list input): observed entries as given, missing ones imputed.
        """
        require_mask(observed)
        xs, obs, single = as_lists(x, observed)
        b = self._batch(xs, obs, features=False)
        theta, off = self._posterior_theta(b, adapt)
        xb = b.x - jnp.asarray(off[:, None, :], b.x.dtype)      # the data with each take's offset removed
        if self.config.deltas:      # the maximum-likelihood trajectory (posehmm.models.dynamic)
            out = dynamic.impute_trajectory(self.hyper.initial_probs, self.hyper.log_sigma, theta.transition_matrix,
                                            theta.means, xb, b.mask, b.observed, b.lengths, order=self._order,
                                            em_iters=em_iters)
        else:
            out = impute(self.hyper.initial_probs, self.hyper.log_sigma, theta.transition_matrix, theta.means, xb,
                         b.mask, b.observed)
        out = np.asarray(out) + off[:, None, :]
        rec = restore(out, b, self.transform, xs, obs)   # observed entries exactly as given, not x' s + m
        return rec[0] if single else rec

    def reconstruct_std(self, x, observed, *, adapt: bool = True):
        """Posterior standard deviation of :meth:`reconstruct`'s imputation, ``(T, D)`` NumPy (a list for
        list input) in the data's coordinates, 0 at observed entries: the per-frame mixture's, or with
        deltas that of the trajectory (:func:`posehmm.models.dynamic.impute_std`, times the square root of
        :attr:`trajectory_scale`), under the same
        (adapted, when ``adapt``) :math:`\\theta`."""
        require_mask(observed)
        xs, obs, single = as_lists(x, observed)
        b = self._batch(xs, obs, features=False)
        theta, off = self._posterior_theta(b, adapt)
        b = b._replace(x=b.x - jnp.asarray(off[:, None, :], b.x.dtype))
        std = dynamic.impute_std(self.hyper.initial_probs, self.hyper.log_sigma, theta.transition_matrix, theta.means,
                                 b.x, b.mask, b.observed, b.lengths, order=self._order)
        rec = dynamic.restore_std(std, b)
        if self.config.deltas:      # the trajectory covariance's fitted scale (posehmm.models.trajectory_scale)
            rec = [r * np.sqrt(self._scale()) for r in rec]
        return rec[0] if single else rec

    def _posterior_parts(self, b, adapt: bool):
        """``(theta, offsets, params)`` of :meth:`reconstruct_draws` (see :meth:`_posterior_theta`)."""
        return (*self._posterior_theta(b, adapt), self.hyper)

    def _posterior_theta(self, b, adapt: bool):
        """``(theta, offsets (N, D))`` for a static batch ``b``: MAP-adapted (when ``adapt``) or the prior
        mean, and each sequence's MAP subject offset (zeros without the subject level)."""
        n = b.x.shape[0]
        if not adapt and not self.config.subject_offset:
            return self._theta_batch(n), np.zeros((n, self.emission_dim))
        fb = dynamic.to_features(b, self._order) if self.config.deltas else b
        res = self._adapt_batch(fb.x, fb.mask, fb.observed, None, adapt_theta=adapt)
        return (res.theta if adapt else self._theta_batch(n)), self._offsets(res, n)

    # -- files -------------------------------------------------------------------------------------

    def to_file(self) -> tuple[dict, dict]:
        """Arrays :data:`~posehmm.models.io.HYPER_ARRAYS` (+ ``tied_means``) and the metadata of a model file."""
        from .io import HYPER_ARRAYS

        arrays = {name: np.asarray(getattr(self.hyper, name)) for name in HYPER_ARRAYS}
        if self.tied_means is not None:
            arrays["tied_means"] = np.asarray(self.tied_means)
        if self.config.deltas:
            arrays["trajectory_scale"] = self._scale()
            if self.trajectory_gv is not None:
                arrays["trajectory_gv"] = np.asarray(self.trajectory_gv, np.float64)
        if self.config.subject_offset:
            arrays["offset_cov"] = np.asarray(self.offset_cov, np.float64)
        if self.transform_prior is not None:
            arrays["transform_prior"] = self.transform_prior.to_array()
        return arrays, {"num_states": self.hyper.num_states, "emission_dim": self.hyper.emission_dim,
                        "config": self.config.to_dict(), "seed": self.config.seed, "hierarchy": self.hierarchy()}

    @classmethod
    def from_file(cls, path, arrays: dict, meta: dict) -> "HHMM":
        """Rebuild from a model file's arrays and metadata (see :mod:`posehmm.models.io`)."""
        from .io import (HYPER_ARRAYS, file_config, file_fit_info, offset_cov_of, require_arrays,
                         trajectory_arrays_of, transform_prior_of)

        q, d, config = file_config(path, meta, EBConfig)
        tied = "tied_means" in arrays
        config["tie_means"] = tied
        require_arrays(path, arrays, HYPER_ARRAYS + (("tied_means",) if tied else ()), q, d)
        hyper = HHMMHyper(*(jnp.asarray(arrays[name]) for name in HYPER_ARRAYS))
        extra_arrays = trajectory_arrays_of(path, arrays, config)
        model = cls.from_hyper(hyper, kind=meta.get("kind"), tied_means=arrays.get("tied_means"),
                               info=file_fit_info(meta), **config)
        model.trajectory_scale, model.trajectory_gv = extra_arrays["trajectory_scale"], extra_arrays["trajectory_gv"]
        if model.config.subject_offset:
            model.offset_cov = offset_cov_of(path, arrays, hyper.emission_dim // (model.config.deltas + 1))
        model.transform_prior = transform_prior_of(path, arrays, model.config,
                                                   hyper.emission_dim // (model.config.deltas + 1))
        return model

    def __repr__(self) -> str:
        state = "fitted" if self.is_fitted else "unfitted"
        return f"HHMM(num_states={self.num_states}, kind={self.kind!r}, tie_means={self.config.tie_means}, {state})"


@register_kind("hhmm-a")
class AdversarialHHMM(HHMM):
    """HHMM-A: the hierarchical HMM whose hyperparameters are learned adversarially (method.md §3.2),
    started from HHMM-M (:func:`posehmm.learn.adversarial.fit_adversarial`).

    Args:
        num_states: ``Q``.
        discriminator: ``"hmm"`` (HMM pair, default) or ``"cnn"``.
        epochs: adversarial epochs.
        checkpoint_dir: if given, the adversarial state is checkpointed there after every epoch.
        resume: continue from the checkpoint in ``checkpoint_dir`` (the HHMM-M stage is then skipped).
        dtype: computation dtype.
        **config: fields of :class:`~posehmm.learn.empirical_bayes.EBConfig` (the HHMM-M start and
            the adaptation, ``seed`` included) and of :class:`~posehmm.learn.adversarial.AdversarialConfig`.
            ``deltas`` (an EBConfig field) fits the HHMM-M start on dynamic features and has the
            generator draw static trajectories (``AdversarialConfig.deltas``; the ``pathwise``
            estimator only); sampling and reconstruction are HHMM's, by maximum-likelihood trajectory.

    After ``fit``, ``info.details`` is the :class:`~posehmm.learn.adversarial.AdversarialInfo` and the
    per-epoch history is in ``extra`` (saved with the model).
    """

    accepts_groups = False

    def __init__(self, num_states: int = 10, *, discriminator: str = "hmm", epochs: int = 120,
                 checkpoint_dir=None, resume: bool = False, dtype=None, **config):
        from ..configs.adversarial import AdversarialConfig

        shared = {"discriminator", "epochs", "centre", "scale_floor", "deltas", "delta_windows"}  # EBConfig's, or arguments
        adv_fields = {f for f in AdversarialConfig.__dataclass_fields__} - shared
        self.adversarial_options = {k: config.pop(k) for k in list(config) if k in adv_fields}
        super().__init__(num_states, dtype=dtype, **config)
        AdversarialConfig(discriminator=discriminator, epochs=max(int(epochs), 1), deltas=self.config.deltas,
                          delta_windows=self.config.delta_windows,
                          **self.adversarial_options)        # checks every field: bad options fail now, not after HHMM-M
        if self.config.subject_offset:
            raise InvalidValueError("HHMM-A does not learn the subject level yet (subject_offset): its generator and "
                                    "discriminator see the per-sequence transform (centre, scale_floor) instead")
        if self.config.tie_means:
            raise InvalidValueError("AdversarialHHMM learns the prior over per-sequence means; tie_means=True "
                                    "has none (fit an HHMM with tie_means instead)")
        self.discriminator, self.epochs = discriminator, int(epochs)
        self.checkpoint_dir, self.resume = checkpoint_dir, bool(resume)

    def fit(self, sequences, *, callback=None, progress: bool = False, init: HHMM | None = None) -> "AdversarialHHMM":
        """HHMM-M (or ``init``, an already fitted :class:`HHMM`), then the adversarial phase; returns ``self``.

        ``callback(step, value)`` is called after every HHMM-M iteration and every adversarial epoch
        (``value`` = the discriminator loss :math:`-V`).
        """
        from ..learn.adversarial import CHECKPOINT_NAME, LOSS_FIELDS, fit_adversarial

        t0 = time.perf_counter()
        q, seed = self.config.num_states, self.config.seed
        ckpt = Path(self.checkpoint_dir) / CHECKPOINT_NAME if self.checkpoint_dir is not None else None
        start = None
        if init is not None:
            if not isinstance(init, HHMM) or not init.is_fitted or init.tied_means is not None:
                raise InvalidValueError("init must be a fitted HHMM without tied means (the HHMM-M start)")
            if (init.config.centre, init.config.scale_floor) != (self.config.centre, self.config.scale_floor):
                raise InvalidValueError(f"init uses centre={init.config.centre}, scale_floor={init.config.scale_floor} "
                                        f"but this model centre={self.config.centre}, "
                                        f"scale_floor={self.config.scale_floor}: the start must see the same transform")
            if init.num_states != q:
                raise ShapeError(f"init has Q={init.num_states} states but this model has num_states={q}")
            if (init.config.deltas, init.config.delta_windows) != (self.config.deltas, self.config.delta_windows):
                raise InvalidValueError(f"init has deltas={init.config.deltas} (windows {init.config.delta_windows or 'HTS'}) "
                                        f"but this model deltas={self.config.deltas} (windows "
                                        f"{self.config.delta_windows or 'HTS'}): the start must model the same features")
        if not (self.resume and ckpt is not None and ckpt.exists()):
            if init is None:
                init = HHMM(num_states=q, dtype=self.dtype,
                            **{k: v for k, v in self.config.to_dict().items() if k != "num_states"})
                init.fit(sequences, callback=callback, progress=progress)
            start = init.hyper

        def on_epoch(epoch, row):
            if callback is not None:
                callback(epoch, row["d_loss"])

        hyper, info = fit_adversarial(list(sequences), start, seed=seed, num_states=q,
                                      discriminator=self.discriminator, epochs=self.epochs,
                                      checkpoint_dir=self.checkpoint_dir, resume=self.resume, callback=on_epoch,
                                      progress=progress, centre=self.config.centre,
                                      scale_floor=self.config.scale_floor if self.config.centre else 0.0,
                                      deltas=self.config.deltas, delta_windows=self.config.delta_windows,
                                      **self.adversarial_options)
        self.hyper = _checked_hyper(hyper)
        self.tied_means = None
        self.train_theta = None
        self._fit_transform_prior(check_sequences(sequences))
        self.trajectory_scale = self.trajectory_gv = None
        if self.config.deltas:      # the samples' calibrations, under the learned prior's mean
            statics = check_sequences(sequences)
            if self.config.centre:
                statics = [self.transform.forward(s)[0] for s in statics]
            pt = self.prior_theta()
            self.trajectory_gv = training_global_variance(statics)
            self.trajectory_scale = fit_trajectory_scale(self.hyper.initial_probs, pt.transition_matrix, pt.means,
                                                         self.hyper.log_sigma, statics, self._order)
        self.info = FitInfo("hhmm-a", np.asarray(info.d_loss, np.float64), info.num_epochs, True,
                            time.perf_counter() - t0, info)
        self.extra = {f"adversarial_{k}": np.asarray(getattr(info, k)) for k in LOSS_FIELDS}
        self.extra.update({f"adversarial_{k}": np.asarray(v) for k, v in info.diagnostics.items()})
        return self


__getattr__ = moved(__name__, {"sample_theta": "posehmm.learn.generator:sample_theta",
                               "sample_sequences": "posehmm.learn.generator:sample_paths"})
