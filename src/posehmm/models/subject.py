"""People in the HMM family (a mixin): the subject level, one offset of the static channels per take,
:math:`b_g \\sim \\mathcal N(0, S)`, shared by all states and all windows of the take; and, for a model
with the per-sequence transform, samples drawn as people through a prior over the transform
(:class:`~posehmm.transform.TransformPrior`).

Fitting estimates every training take's offset inside the learner (MAP-EM for
:class:`~posehmm.models.HHMM`, :func:`posehmm.learn.subject.fit_em_with_offsets` for
:class:`~posehmm.models.GaussianHMM`) and learns ``S`` by empirical Bayes. A new sequence gets its
MAP offset in the same closed form, starting from its observed channel means; samples draw a new
person's offset from the prior. The reasoning and the measurements: docs/cross_subject.md.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["SubjectLevel", "OFFSET_KEY", "stationary_posture"]

OFFSET_KEY = 0x5B0FF
"""``fold_in`` constant of the key the subject offsets of samples are drawn from."""
PERSON_KEY = 0x9E850
"""``fold_in`` constant of the key a transformed model's samples draw their person's mean and scale from."""


def stationary_posture(transition, means, d: int) -> np.ndarray:
    """``(d,)`` the mean of the first ``d`` channels under the stationary distribution of ``transition (Q, Q)``
    with state means ``means (Q, F)``: a model's average posture."""
    a = np.asarray(transition, np.float64)
    w, v = np.linalg.eig(a.T)
    p = np.abs(np.real(v[:, np.argmin(np.abs(w - 1.0))]))
    return (p / p.sum()) @ np.asarray(means, np.float64)[:, :d]


class SubjectLevel:
    """Needs ``config.subject_offset``, ``offset_cov`` (``(D, D)`` or None), ``transform_prior`` (a
    :class:`~posehmm.transform.TransformPrior` or None), ``transform``, ``emission_dim`` (``D``), a
    ``_dtype()`` and ``_posture_params()`` (``(A (Q, Q), means (Q, F))`` of the model's average sequence)."""

    def _offset_prec(self):
        """The prior precision ``(D, D)`` of a take's offset (None without the subject level)."""
        if not self.config.subject_offset:
            return None
        return jnp.asarray(np.linalg.inv(np.asarray(self.offset_cov, np.float64)), self._dtype())

    def _start_offsets(self, x, mask, observed):
        """``(N, D)`` where the MAP offsets of new sequences start: each channel's observed mean minus the
        model's average posture (:func:`stationary_posture`), 0 for a channel with no observed entry.
        (The training takes start likewise, at their mean minus the mean of all training frames; from
        0 the first E-step of a new person sees every state far away and gives its frames to one or
        two of them.)"""
        d = self.emission_dim
        a, means = self._posture_params()
        posture = stationary_posture(a, means, d)
        o = np.asarray(mask)[..., None] & np.asarray(observed)[..., :d]
        cnt = o.sum(axis=1)
        mean = np.where(o, np.asarray(x, np.float64)[..., :d], 0.0).sum(axis=1) / np.maximum(cnt, 1)
        return jnp.asarray(np.where(cnt > 0, mean - posture, 0.0), self._dtype())

    def _draw_offsets(self, key, num_sequences: int, sequences: slice | None) -> np.ndarray:
        """``(N, D)`` offsets :math:`b \\sim \\mathcal N(0, S)` of samples, row ``i`` drawn from
        ``fold_in(fold_in(key, OFFSET_KEY), i)`` (a slice of the sequences gets the rows of the whole call)."""
        rows = range(num_sequences) if sequences is None else range(*sequences.indices(num_sequences))
        chol = np.linalg.cholesky(np.asarray(self.offset_cov, np.float64))
        k = jax.random.fold_in(key, OFFSET_KEY)
        dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
        if not len(rows):
            return np.zeros((0, chol.shape[0]))
        z = np.stack([np.asarray(jax.random.normal(jax.random.fold_in(k, i), (chol.shape[0],), dtype), np.float64)
                      for i in rows])
        return z @ chol.T

    def _with_offsets(self, x, key, num_sequences: int, sequences: slice | None) -> np.ndarray:
        """Samples ``x (N, T, D)`` as new people, in the data's coordinates: plus an offset drawn from the
        subject level's prior, or through the inverse of the per-sequence transform with a person's
        mean and scale drawn from :attr:`transform_prior`; as given for a model with neither (or a model
        file written before the transform's prior existed: samples then stay in the transformed
        coordinates)."""
        if self.config.subject_offset:
            return np.asarray(x) + self._draw_offsets(key, num_sequences, sequences)[:, None, :]
        prior = self.transform_prior
        if prior is None or self.transform.identity:
            return x
        rows = range(num_sequences) if sequences is None else range(*sequences.indices(num_sequences))
        d = np.asarray(prior.mean_mean).shape[0]
        k = jax.random.fold_in(key, PERSON_KEY)
        dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
        z = (np.stack([np.asarray(jax.random.normal(jax.random.fold_in(k, i), (2, d), dtype), np.float64) for i in rows])
             if len(rows) else np.zeros((0, 2, d)))
        people = prior.draw(z[:, 0], z[:, 1], float(self.transform.scale_floor))
        x = np.asarray(x, np.float64)
        return x * people.scale[:, None, :] + people.mean[:, None, :]

    def _fit_transform_prior(self, sequences) -> None:
        """Learn :attr:`transform_prior` from the training ``sequences`` (as given, before the transform)
        when the model centres (None otherwise)."""
        self.transform_prior = None
        if self.transform.centre:
            from ..transform import TransformPrior

            self.transform_prior = TransformPrior.fit([self.transform.forward(s)[1] for s in sequences])

    def _offset_summary(self) -> dict:
        """``{"offset_std": [p10, p50, p90]}`` of the prior's per-channel standard deviations ({} without)."""
        if not self.config.subject_offset or self.offset_cov is None:
            return {}
        std = np.sqrt(np.diag(np.asarray(self.offset_cov, np.float64)))
        return {"offset_std": [float(v) for v in np.percentile(std, [10, 50, 90])]}
