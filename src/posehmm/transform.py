"""The per-sequence transform of the HMM family: one invertible affine map per sequence and channel.

``x' = (x - mean) / scale``, with ``mean`` each channel's mean over the sequence's observed
entries and ``scale`` 1 or, with a floor, ``max(observed std, scale_floor)``; without ``centre``
but with a floor it rescales about the mean and keeps it, ``x' = mean + (x - mean) / scale`` (the
subject level of :class:`~posehmm.models.HHMM` then models the offsets). It removes a
subject's constant posture offsets (and rescales its range of motion) before the states see the
data, in the spirit of cepstral mean (and variance) normalisation. It is the ``centre`` /
``scale_floor`` option of :class:`~posehmm.models.GaussianHMM`, :class:`~posehmm.models.HHMM` and
the adversarial learner (docs/cross_subject.md).

One definition, :func:`affine_stats`, written against an array namespace, serves both sides: the
NumPy side (:meth:`SequenceTransform.forward`, one ``(T, D)`` sequence with missing entries,
float64) and the JAX side (:meth:`SequenceTransform.forward_batch`, a padded ``(N, T, D)`` batch,
differentiable, jit-able), the way :class:`posehmm.data.preprocess.Pipeline` is one object.

Examples:
    >>> import numpy as np
    >>> from posehmm.transform import SequenceTransform
    >>> t = SequenceTransform(centre=True, scale_floor=0.5)
    >>> x = np.array([[1.0, 10.0], [3.0, 10.0]])
    >>> xt, off = t.forward(x)
    >>> xt.tolist(), off.mean.tolist(), off.scale.tolist()
    ([[-1.0, 0.0], [1.0, 0.0]], [2.0, 10.0], [1.0, 0.5])
    >>> np.allclose(t.inverse(xt, off), x)
    True
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Offset", "SequenceTransform", "TransformPrior", "affine_stats", "centre_on_observed", "IDENTITY"]


class Offset(NamedTuple):
    """The transform of one sequence: ``x' = (x - mean) / scale`` per channel; ``mean``, ``scale`` ``(D,)``."""

    mean: np.ndarray
    scale: np.ndarray


def affine_stats(xp, x, weights, scale_floor: float):
    """``(mean, scale)`` of ``x (..., T, D)`` over the entries where ``weights (..., T, D)`` is True,
    per channel (shapes ``(..., 1, D)``), in the array namespace ``xp`` (``numpy`` or ``jax.numpy``).

    A channel with no weighted entry gets mean 0 and scale 1; ``scale`` is
    :math:`\\sqrt{\\max(\\mathrm{var}, \\mathrm{floor}^2)}` (= ``max(std, floor)``, with a finite
    gradient at var = 0) when ``scale_floor > 0``, else 1.
    """
    zero = xp.zeros_like(x)
    count = xp.sum(xp.where(weights, 1.0, 0.0).astype(x.dtype), axis=-2, keepdims=True)
    some = count > 0
    safe = xp.maximum(count, 1.0)
    mean = xp.where(some, xp.sum(xp.where(weights, x, zero), axis=-2, keepdims=True) / safe, 0.0)
    if scale_floor > 0:
        dev = xp.where(weights, x - mean, zero)
        var = xp.sum(dev * dev, axis=-2, keepdims=True) / safe
        scale = xp.where(some, xp.sqrt(xp.maximum(var, float(scale_floor) ** 2)), 1.0)
    else:
        scale = xp.ones_like(mean)
    return mean, scale


class SequenceTransform(NamedTuple):
    """The per-sequence transform of a model (``centre`` off: the identity).

    Attributes:
        centre: subtract each sequence's observed channel means.
        scale_floor: with ``centre``, also divide by ``max(observed std, scale_floor)`` (0: centre only).
    """

    centre: bool = False
    scale_floor: float = 0.0

    @property
    def identity(self) -> bool:
        return not self.centre and not self.scale_floor > 0

    @property
    def keeps_mean(self) -> bool:
        """Rescaling only (``scale_floor`` without ``centre``): the mean stays in the data."""
        return not self.centre and self.scale_floor > 0

    def forward(self, x, observed=None) -> tuple[np.ndarray, Offset | None]:
        """``(x', offset)`` of one ``(T, D)`` sequence (NumPy, computed in float64, returned in ``x``'s
        float dtype): the transform fitted on the ``observed`` entries (all without a mask) and
        applied to them; unobserved entries of ``x'`` are 0. ``offset`` is None for the identity."""
        if self.identity:
            return x, None
        a = np.asarray(x)
        dtype = a.dtype if np.issubdtype(a.dtype, np.floating) else np.float64
        a = a.astype(np.float64)
        o = np.ones(a.shape, bool) if observed is None else np.asarray(observed, bool)
        mean, scale = affine_stats(np, a, o, float(self.scale_floor))
        out = (a - mean) / scale + (mean if self.keeps_mean else 0.0)
        return np.where(o, out, 0.0).astype(dtype), Offset(mean[0], scale[0])

    def forward_batch(self, x, mask):
        """The transform of every sequence of a padded batch ``x (N, T, D)``, ``mask (N, T)`` (JAX,
        differentiable): fitted on and applied to the valid frames; padding stays 0."""
        if self.identity:
            return x
        import jax.numpy as jnp

        w = jnp.broadcast_to(mask[..., None], x.shape)
        mean, scale = affine_stats(jnp, x, w, float(self.scale_floor))
        out = (x - mean) / scale + (mean if self.keeps_mean else 0.0)
        return jnp.where(w, out, jnp.zeros_like(x))

    def inverse(self, x, offset: Offset | None):
        """A ``(T, D)`` array in the transformed coordinates back in the data's (``x * scale + mean``, or
        ``mean + (x - mean) * scale`` when the mean was kept)."""
        if offset is None:
            return x
        if self.keeps_mean:
            return (x - offset.mean) * offset.scale + offset.mean
        return x * offset.scale + offset.mean

    def log_jacobian(self, offsets, lengths) -> np.ndarray:
        """``(N,)`` :math:`T_n \\sum_d \\log s_{nd}`, the log-Jacobian of the rescaling (0 for the identity
        or centring only). The transform depends on the sequence itself, so a transformed model's
        score is conditional on the sequence's own mean and scale: compare it only with models that
        use the same transform."""
        if offsets is None:
            return np.zeros(len(lengths))
        return np.array([int(t) * float(np.log(off.scale).sum()) for off, t in zip(offsets, lengths)])


class TransformPrior(NamedTuple):
    """A learned prior over a person's transform, so that samples are new people in the data's coordinates:
    per channel, ``mean ~ N(mean_mean, mean_var)`` and ``log scale ~ N(log_scale_mean, log_scale_var)``
    (each ``(D,)``), fitted by maximum likelihood to the training sequences' :class:`Offset` s. A draw's
    scale is floored at the transform's ``scale_floor`` (1 without a floor)."""

    mean_mean: np.ndarray
    mean_var: np.ndarray
    log_scale_mean: np.ndarray
    log_scale_var: np.ndarray

    @classmethod
    def fit(cls, offsets) -> "TransformPrior":
        """The maximum-likelihood prior of a list of :class:`Offset` (at least one)."""
        m = np.stack([np.asarray(o.mean, np.float64) for o in offsets])
        ls = np.log(np.stack([np.asarray(o.scale, np.float64) for o in offsets]))
        return cls(m.mean(axis=0), m.var(axis=0), ls.mean(axis=0), ls.var(axis=0))

    def to_array(self) -> np.ndarray:
        """``(4, D)``: the four fields stacked (as model files store them)."""
        return np.stack([np.asarray(v, np.float64) for v in self])

    @classmethod
    def from_array(cls, a) -> "TransformPrior":
        a = np.asarray(a, np.float64)
        return cls(a[0], a[1], a[2], a[3])

    def draw(self, z_mean, z_scale, scale_floor: float) -> Offset:
        """The :class:`Offset` s ``(N, D)`` of standard normal draws ``z_mean``, ``z_scale`` ``(N, D)``."""
        mean = self.mean_mean + np.sqrt(self.mean_var) * z_mean
        if scale_floor > 0:
            scale = np.maximum(np.exp(self.log_scale_mean + np.sqrt(self.log_scale_var) * z_scale), scale_floor)
        else:
            scale = np.ones_like(mean)
        return Offset(mean, scale)


IDENTITY = SequenceTransform()
"""The transform of a model without the ``centre`` option."""


def centre_on_observed(x, observed=None, scale_floor: float = 0.0) -> tuple[np.ndarray, Offset]:
    """``(x', offset)`` of one ``(T, D)`` sequence under the ``centre`` transform with ``scale_floor``:
    :meth:`SequenceTransform.forward` of ``SequenceTransform(True, scale_floor)``."""
    return SequenceTransform(True, float(scale_floor)).forward(x, observed)
