"""The plain Gaussian HMM baseline (one :math:`\\theta` for all sequences), learned by Baum-Welch.

Same API as :class:`~posehmm.models.hhmm.HHMM` (``fit``, ``adapt``, ``score``, ``sample``,
``reconstruct``, ``save``/``load``), on the same engine (:func:`posehmm.learn.em.fit_em`) and the
same k-means initialisation (method.md §2.5, §6).

Examples:
    >>> import numpy as np
    >>> from posehmm.models import GaussianHMM
    >>> rng = np.random.default_rng(0)
    >>> model = GaussianHMM(num_states=2, max_iter=5).fit([rng.normal(size=(50, 3)) for _ in range(4)])
    >>> model.params.means.shape
    (2, 3)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._random import as_key
from .._validate import check_sample_args
from ..configs.hmm import HMMConfig
from ..errors import InvalidValueError
from ..params import HMMParams, SequenceParams
from ..learn.em import fit_em
from ..learn.generator import sample_paths
from ..hmm.batch import check_sequences, default_dtype, prepare_batch
from ..learn.init import kmeans_params
from ..registry import register_kind
from ..hmm.inference import log_likelihood
from ..transform import SequenceTransform
from . import dynamic
from .trajectory_scale import (TrajectoryCalibration, fit_trajectory_scale, scaled_log_sigma,
                               training_global_variance)
from .subject import SubjectLevel
from .base import FitInfo, MotionModel, Samples, Score, iteration_bar, make_score
from .batch import as_lists, impute, prepare, require_mask, restore
from .._jit import jit

__all__ = ["GaussianHMM", "HMMConfig"]


@jit
def batch_log_likelihood(params: HMMParams, x, mask, observed) -> jax.Array:
    """``(N,)`` :math:`\\log P(X_n)` of a padded batch under one HMM: the engine's
    :func:`~posehmm.hmm.log_likelihood`, vmapped."""
    return jax.vmap(log_likelihood, in_axes=(None, 0, 0, 0))(params, x, mask, observed)


@register_kind("hmm")
class GaussianHMM(SubjectLevel, TrajectoryCalibration, MotionModel):
    """Diagonal-Gaussian HMM fitted by Baum-Welch; the ``"hmm"`` baseline of method.md §6.

    Args: ``num_states``, ``dtype`` (as :class:`~posehmm.models.hhmm.HHMM`) and any :class:`HMMConfig` field.

    Attributes (after ``fit`` or ``load``): ``params`` (:class:`~posehmm.hmm.HMMParams`), ``info``
    (:class:`~posehmm.models.hhmm.FitInfo`), ``kind = "hmm"``, ``preprocessing``, ``extra``.
    """

    accepts_groups = True

    def __init__(self, num_states: int = 10, *, dtype=None, **config):
        self.config = HMMConfig(num_states=num_states, **config)
        self.dtype = dtype
        self.kind = "hmm"
        self.params: HMMParams | None = None
        self.trajectory_scale: np.ndarray | None = None
        """With deltas: ``(D,)`` the trajectory covariance scale of samples (:mod:`posehmm.models.trajectory_scale`)."""
        self.trajectory_gv: np.ndarray | None = None
        """With deltas: ``(D,)`` the training data's global variance, the target of the samples' postfilter."""
        self.offset_cov: np.ndarray | None = None
        """With ``subject_offset``: ``(D, D)`` the prior covariance of a take's offset."""
        self.train_offsets: np.ndarray | None = None
        """With ``subject_offset``: ``(N, D)`` the training sequences' MAP offsets (after ``fit`` only)."""
        self.transform_prior = None
        """With ``centre``: the :class:`~posehmm.transform.TransformPrior` of a person's mean and scale,
        from which samples draw theirs (samples are then in the data's coordinates)."""
        self.info: FitInfo | None = None
        self.preprocessing: dict | None = None
        self.extra: dict[str, np.ndarray] = {}
        self.data_info: dict | None = None

    @classmethod
    def from_params(cls, params: HMMParams, *, info: FitInfo | None = None, preprocessing: dict | None = None,
                    extra: dict | None = None, **config) -> "GaussianHMM":
        """Wrap given HMM parameters as a fitted model (validated)."""
        from .._validate import check_params

        params = HMMParams(*(jnp.asarray(v) for v in params))
        q, _ = check_params(params)
        config.setdefault("num_states", q)
        model = cls(**config)
        if model.config.num_states != q:
            raise InvalidValueError(f"num_states={model.config.num_states} does not match the params' Q={q}")
        model.params, model.info, model.preprocessing = params, info, preprocessing
        model.extra = dict(extra or {})
        return model

    @property
    def num_states(self) -> int:
        return self.config.num_states

    @property
    def emission_dim(self) -> int:
        """``D``, the channels of the data (the model's emissions are ``(deltas + 1) D`` features)."""
        self._require_fitted()
        return self.params.emission_dim // (self.config.deltas + 1)

    @property
    def is_fitted(self) -> bool:
        return self.params is not None

    def _require_fitted(self):
        if self.params is None:
            raise InvalidValueError("this GaussianHMM is not fitted yet; call fit() or load() first")

    def hmm_params(self, theta=None) -> HMMParams:
        self._require_fitted()
        return self.params

    def fit(self, sequences, *, callback=None, progress: bool = False, groups=None) -> "GaussianHMM":
        """Baum-Welch from the k-means initialisation; returns ``self``.

        ``callback(iteration, log_likelihood)`` is called before every update; ``progress`` shows a bar.
        ``groups``: with ``subject_offset``, the take of each sequence (as :meth:`HHMM.fit
        <posehmm.models.HHMM.fit>`).
        """
        import time

        start = time.perf_counter()
        seqs = check_sequences(sequences)
        self._fit_transform_prior(seqs)
        if not self.transform.identity:
            seqs = [self.transform.forward(s)[0] for s in seqs]
        statics = seqs
        s_dim = seqs[0].shape[1]
        if self.config.deltas:
            seqs = dynamic.training_features(seqs, self._order)
            if any(s.shape[0] == 0 for s in seqs):
                raise InvalidValueError(f"with deltas every training sequence needs at least "
                                        f"{2 * dynamic.half_width(self._order) + 1} frames (its longest window)")
        dtype = default_dtype(seqs) if self.dtype is None else jax.dtypes.canonicalize_dtype(self.dtype)
        c = self.config
        start_seqs = seqs
        if c.subject_offset:      # k-means on the frames with each take's raw offset removed
            from ..learn.subject import initial_offsets

            group, raw = initial_offsets(seqs, groups, s_dim)
            start_seqs = [np.concatenate([np.asarray(q, np.float64)[:, :s_dim] - raw[group[i]],
                                          np.asarray(q, np.float64)[:, s_dim:]], axis=1) for i, q in enumerate(seqs)]
        pi, a, means, var = kmeans_params(start_seqs, c.num_states, seed=c.seed, n_init=c.n_init,
                                          min_variance=c.min_variance)
        init = HMMParams(jnp.asarray(pi, dtype), jnp.asarray(a, dtype), jnp.asarray(means, dtype),
                         jnp.asarray(0.5 * np.log(var), dtype))
        x, mask, _ = prepare_batch(seqs, dtype)
        self.offset_cov = self.train_offsets = None
        if c.max_iter == 0 and not c.subject_offset:
            params, trace, conv = init, np.zeros(0), False
        elif c.subject_offset:
            from ..learn.subject import fit_em_with_offsets

            with iteration_bar(f"fit {self.kind} Q={self.num_states}", callback, progress) as cb:
                params, offsets, cov, trace, conv = fit_em_with_offsets(init, x, mask, groups, c, s_dim=s_dim,
                                                                        seqs=seqs, callback=cb)
            self.offset_cov, self.train_offsets = cov, offsets
            statics = [np.asarray(q, np.float64) - b for q, b in zip(statics, offsets)]
        else:
            with iteration_bar(f"fit {self.kind} Q={self.num_states}", callback, progress) as cb:
                params, info = fit_em(init, x, mask, num_iters=c.max_iter, tol=c.tol, min_variance=c.min_variance,
                                      callback=cb)
            trace, conv = info.log_likelihoods, info.converged
        self.params = params
        self.trajectory_scale = self.trajectory_gv = None
        if self.config.deltas:
            self.trajectory_gv = training_global_variance(statics)
            self.trajectory_scale = fit_trajectory_scale(params.initial_probs, params.transition_matrix, params.means,
                                                         params.log_sigma, statics, self._order)
        self.info = FitInfo("hmm", trace, len(trace), conv, time.perf_counter() - start, None)
        return self

    @property
    def transform(self) -> SequenceTransform:
        """The per-sequence transform of the ``centre`` / ``scale_floor`` options (:mod:`posehmm.transform`)."""
        c = self.config
        return SequenceTransform(c.centre, c.scale_floor if (c.centre or c.subject_offset) else 0.0)

    def _dtype(self):
        return self.params.means.dtype

    def hierarchy(self) -> dict:
        """The subject level's prior spread (:meth:`~posehmm.models.subject.SubjectLevel._offset_summary`; {} without)."""
        self._require_fitted()
        return self._offset_summary()

    def _posture_params(self):
        """``(A, means)`` of the model (:class:`~posehmm.models.subject.SubjectLevel`)."""
        return self.params.transition_matrix, self.params.means

    def _subject_offsets(self, b) -> np.ndarray:
        """``(N, D)`` the MAP subject offsets of a static batch ``b`` (zeros without the subject level)."""
        n = b.x.shape[0]
        if not self.config.subject_offset:
            return np.zeros((n, self.emission_dim))
        from ..learn.subject import hmm_offsets

        fb = dynamic.to_features(b, self._order) if self.config.deltas else b
        res = hmm_offsets(self.params, fb.x, fb.mask, fb.observed, self._offset_prec(),
                          self._start_offsets(fb.x, fb.mask, fb.observed))
        return np.asarray(res.offset, np.float64)

    def _batch(self, sequences, observed=None, *, features: bool = True):
        """The padded batch of the data (``features``: in the model's feature space, with deltas)."""
        self._require_fitted()
        b = prepare(sequences, observed, self.emission_dim, self.params.means.dtype, self.transform)
        return dynamic.to_features(b, self._order) if features and self.config.deltas else b

    def _theta_batch(self, n: int) -> SequenceParams:
        p = self.params
        return SequenceParams(jnp.broadcast_to(p.transition_matrix, (n,) + p.transition_matrix.shape),
                              jnp.broadcast_to(p.means, (n,) + p.means.shape))

    def adapt(self, x, observed=None, *, num_iters: int | None = None) -> SequenceParams:
        """The shared :math:`\\{A, \\mu\\}` (a plain HMM has nothing per sequence to adapt)."""
        self._require_fitted()
        return SequenceParams(self.params.transition_matrix, self.params.means)

    def score(self, sequences, *, adapt: bool = True, num_samples: int = 0, key=None) -> Score:
        """Per-frame log-likelihood :math:`\\log P(X_n)/T_n` (``adapt``/``num_samples``/``key`` are accepted and
        ignored, for API parity with :class:`~posehmm.models.hhmm.HHMM`)."""
        b = self._batch(sequences)
        if self.config.subject_offset:      # at each take's MAP offset
            from ..learn.subject import hmm_offsets

            ll = hmm_offsets(self.params, b.x, b.mask, b.observed, self._offset_prec(),
                             self._start_offsets(b.x, b.mask, b.observed)).log_likelihood
        else:
            ll = batch_log_likelihood(self.params, b.x, b.mask, b.observed)
        return make_score(np.asarray(ll) - self.transform.log_jacobian(b.offsets, b.lengths), b.lengths)

    def sample(self, key, num_sequences: int, num_timesteps: int, *, sequences: slice | None = None) -> Samples:
        """``num_sequences`` independent sequences of ``num_timesteps`` frames (NumPy arrays).

        ``sequences`` (a ``slice`` of ``range(num_sequences)``, step 1) returns only those sequences,
        equal to the matching rows of the whole call and drawn at the cost of the chunks
        (:func:`~posehmm.learn.generator.sample_chunks`) they fall in.
        """
        self._require_fitted()
        n, t = check_sample_args(num_sequences, num_timesteps)
        key = as_key(key)
        out = self._sample_frames(key, n, t, sequences)
        return out._replace(x=self._with_offsets(out.x, key, n, sequences))     # each sample a new person

    def _sample_frames(self, key, n: int, t: int, sequences) -> Samples:
        """:meth:`sample` without the subject level's offsets."""
        if self.config.deltas:
            return self._sample_trajectories(key, n, t, sequences)
        if sequences is None:
            theta = self._theta_batch(n)
            states, x = sample_paths(as_key(key), self.params.initial_probs, self.params.log_sigma, theta, t)
            return Samples(x, states, SequenceParams(np.asarray(theta.transition_matrix), np.asarray(theta.means)))
        a, mu = np.asarray(self.params.transition_matrix), np.asarray(self.params.means)
        views = SequenceParams(np.broadcast_to(a, (n,) + a.shape), np.broadcast_to(mu, (n,) + mu.shape))  # no copies
        states, x = sample_paths(as_key(key), self.params.initial_probs, self.params.log_sigma, views, t,
                                 sequences=sequences)
        k = states.shape[0]
        return Samples(x, states, SequenceParams(np.broadcast_to(a, (k,) + a.shape).copy(),
                                                 np.broadcast_to(mu, (k,) + mu.shape).copy()))

    def _sample_trajectories(self, key, n: int, t: int, sequences) -> Samples:
        """:meth:`sample` with deltas: state paths as without, frames the trajectories along them."""
        key = as_key(key)
        a, mu = np.asarray(self.params.transition_matrix), np.asarray(self.params.means)
        views = SequenceParams(np.broadcast_to(a, (n,) + a.shape), np.broadcast_to(mu, (n,) + mu.shape))
        states, _ = sample_paths(key, self.params.initial_probs, self.params.log_sigma, views, t, sequences=sequences)
        first = 0 if sequences is None else sequences.indices(n)[0]
        k = states.shape[0]
        x = dynamic.sample_trajectories(jax.random.fold_in(key, dynamic.TRAJECTORY_KEY), jnp.asarray(states),
                                        jnp.broadcast_to(self.params.means, (k,) + mu.shape),
                                        scaled_log_sigma(self.params.log_sigma, self._scale(), self._order),
                                        first, order=self._order, num_timesteps=t)
        return Samples(self._postfilter(x), states,
                       SequenceParams(np.broadcast_to(a, (k,) + a.shape).copy(), np.broadcast_to(mu, (k,) + mu.shape).copy()))

    def reconstruct(self, x, observed, *, adapt: bool = True, em_iters: int = 0):
        """Imputation of missing channels of a ``(T, D)`` sequence (or a list), as NumPy: the posterior
        mean, or with deltas the maximum-likelihood trajectory (:mod:`posehmm.models.dynamic`;
        ``em_iters``: then that many EM updates of it, :func:`~posehmm.models.dynamic.impute_trajectory`)."""
        require_mask(observed)
        xs, obs, single = as_lists(x, observed)
        b = self._batch(xs, obs, features=False)
        theta = self._theta_batch(b.x.shape[0])
        off = self._subject_offsets(b)
        xb = b.x - jnp.asarray(off[:, None, :], b.x.dtype)      # each take's offset removed
        if self.config.deltas:
            out = dynamic.impute_trajectory(self.params.initial_probs, self.params.log_sigma, theta.transition_matrix,
                                            theta.means, xb, b.mask, b.observed, b.lengths, order=self._order,
                                            em_iters=em_iters)
        else:
            out = impute(self.params.initial_probs, self.params.log_sigma, theta.transition_matrix, theta.means, xb,
                         b.mask, b.observed)
        rec = restore(np.asarray(out) + off[:, None, :], b, self.transform, xs, obs)
        return rec[0] if single else rec

    def reconstruct_std(self, x, observed, *, adapt: bool = True):
        """Posterior standard deviation of :meth:`reconstruct`'s imputation, ``(T, D)`` NumPy (a list for
        list input) in the data's coordinates, 0 at observed entries: the per-frame mixture's, or with
        deltas that of the trajectory (:func:`posehmm.models.dynamic.impute_std`, times the square root of
        :attr:`trajectory_scale`). ``adapt`` as in
        :meth:`reconstruct`."""
        require_mask(observed)
        xs, obs, single = as_lists(x, observed)
        b = self._batch(xs, obs, features=False)
        theta = self._theta_batch(b.x.shape[0])
        b = b._replace(x=b.x - jnp.asarray(self._subject_offsets(b)[:, None, :], b.x.dtype))
        std = dynamic.impute_std(self.params.initial_probs, self.params.log_sigma, theta.transition_matrix,
                                 theta.means, b.x, b.mask, b.observed, b.lengths, order=self._order)
        rec = dynamic.restore_std(std, b)
        if self.config.deltas:      # the trajectory covariance's fitted scale (posehmm.models.trajectory_scale)
            rec = [r * np.sqrt(self._scale()) for r in rec]
        return rec[0] if single else rec

    def _posterior_parts(self, b, adapt: bool):
        """``(theta, offsets, params)`` of :meth:`reconstruct_draws`: the fitted parameters, each take's offset."""
        return self._theta_batch(b.x.shape[0]), self._subject_offsets(b), self.params

    def to_file(self) -> tuple[dict, dict]:
        """Arrays :data:`~posehmm.models.io.HMM_ARRAYS` and the metadata of a model file."""
        from .io import HMM_ARRAYS

        arrays = {name: np.asarray(getattr(self.params, name)) for name in HMM_ARRAYS}
        if self.config.deltas:
            arrays["trajectory_scale"] = self._scale()
            if self.trajectory_gv is not None:
                arrays["trajectory_gv"] = np.asarray(self.trajectory_gv, np.float64)
        meta = {"num_states": self.params.num_states, "emission_dim": self.params.emission_dim,
                "config": self.config.to_dict(), "seed": self.config.seed}
        if self.config.subject_offset:
            arrays["offset_cov"] = np.asarray(self.offset_cov, np.float64)
            meta["hierarchy"] = self._offset_summary()
        if self.transform_prior is not None:
            arrays["transform_prior"] = self.transform_prior.to_array()
        return arrays, meta

    @classmethod
    def from_file(cls, path, arrays: dict, meta: dict) -> "GaussianHMM":
        """Rebuild from a model file's arrays and metadata (see :mod:`posehmm.models.io`)."""
        from .io import HMM_ARRAYS, file_config, file_fit_info, require_arrays, trajectory_arrays_of

        q, d, config = file_config(path, meta, HMMConfig)
        require_arrays(path, arrays, HMM_ARRAYS, q, d)
        params = HMMParams(*(jnp.asarray(arrays[name]) for name in HMM_ARRAYS))
        extra_arrays = trajectory_arrays_of(path, arrays, config)
        model = cls.from_params(params, info=file_fit_info(meta), **config)
        model.trajectory_scale, model.trajectory_gv = extra_arrays["trajectory_scale"], extra_arrays["trajectory_gv"]
        if model.config.subject_offset:
            from .io import offset_cov_of

            model.offset_cov = offset_cov_of(path, arrays, d // (model.config.deltas + 1))
        from .io import transform_prior_of

        model.transform_prior = transform_prior_of(path, arrays, model.config, d // (model.config.deltas + 1))
        return model

    def __repr__(self) -> str:
        return f"GaussianHMM(num_states={self.num_states}, {'fitted' if self.is_fitted else 'unfitted'})"
