"""What every HMM-family model does with its input and output: validated, transformed, padded
batches (:func:`prepare`), the posterior-mean imputation (:func:`impute`) and the way back to the
data's coordinates (:func:`restore`).

:class:`~posehmm.models.gaussian_hmm.GaussianHMM`, :class:`~posehmm.models.hhmm.HHMM` and
:class:`~posehmm.models.hhmm.AdversarialHHMM` share these; the per-sequence transform itself is
:mod:`posehmm.transform`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._validate import check_missing
from ..errors import InvalidValueError, ShapeError
from ..hmm.batch import check_sequences, prepare_batch, prepare_observed
from ..hmm.inference import posteriors
from ..params import HMMParams
from ..transform import Offset, SequenceTransform
from .._jit import jit

__all__ = ["Batch", "prepare", "impute", "restore", "as_lists", "require_mask"]


class Batch(NamedTuple):
    """A padded batch of ``N`` sequences in the model's coordinates.

    Attributes:
        seqs: the ``(T_n, D)`` sequences after the transform (missing entries 0).
        x: ``(N, T, D)`` padded frames; mask: ``(N, T)`` valid frames; observed: ``(N, T, D)``.
        lengths: ``(N,)`` ``T_n``.
        offsets: the :class:`~posehmm.transform.Offset` of each sequence (None without a transform).
    """

    seqs: list
    x: jax.Array
    mask: jax.Array
    observed: jax.Array
    lengths: np.ndarray
    offsets: list[Offset] | None


def as_lists(x, observed) -> tuple[list, list | None, bool]:
    """``(xs, observed, single)``: one ``(T, D)`` array (and mask) as one-item lists, or the lists as given."""
    single = isinstance(x, np.ndarray | jax.Array) and np.ndim(x) == 2
    if single:
        return [x], None if observed is None else [observed], True
    return list(x), None if observed is None else list(observed), False


def prepare(sequences, observed, emission_dim: int, dtype, transform: SequenceTransform) -> Batch:
    """Validate and pad ``sequences`` (with per-sequence ``observed`` masks; all True when None,
    and then no value may be missing), transformed on their observed entries."""
    if observed is None:
        seqs = check_sequences(sequences, emission_dim=emission_dim)
        obs = [np.ones(s.shape, bool) for s in seqs]
    else:
        sequences, observed, _ = as_lists(sequences, observed)
        if len(sequences) != len(observed):
            raise ShapeError(f"got {len(sequences)} sequences but {len(observed)} observed masks")
        pairs = [check_missing(f"sequences[{n}]", s, o) for n, (s, o) in enumerate(zip(sequences, observed))]
        # float64 before the transform, whatever the input's float type (the transform computes in float64)
        seqs = check_sequences([p[0].astype(np.float64) for p in pairs], emission_dim=emission_dim)
        obs = [p[1] for p in pairs]
    offsets = None
    if not transform.identity:
        pairs = [transform.forward(s, o) for s, o in zip(seqs, obs)]
        seqs, offsets = [p[0] for p in pairs], [p[1] for p in pairs]
    x, mask, lengths = prepare_batch(seqs, dtype)
    return Batch(seqs, x, mask, prepare_observed(obs, seqs, x.shape[1]), lengths, offsets)


@jit
def impute(initial_probs, log_sigma, a, mu, x, mask, observed):
    """Posterior-mean imputation :math:`\\hat x_{td} = \\sum_q \\gamma_t(q) \\mu_{qd}` (method.md §5.3) of
    a padded batch, under per-sequence ``a (N, Q, Q)`` and ``mu (N, Q, D)``: ``(N, T, D)``, observed
    entries as given."""

    def one(an, mn, xn, maskn, on):
        post = posteriors(HMMParams(initial_probs, an, mn, log_sigma), xn, maskn, on)
        return jnp.where(on, xn, post.smoothed_probs @ mn)

    return jax.vmap(one)(a, mu, x, mask, observed)


def restore(out, batch: Batch, transform: SequenceTransform, xs, observed) -> list[np.ndarray]:
    """Imputations ``out (N, T, D)`` of ``batch`` back in the data's coordinates, one ``(T_n, D)``
    NumPy array each, with the observed entries exactly as given in ``xs``."""
    out = np.asarray(out)
    rec = [out[i, : int(t)] for i, t in enumerate(batch.lengths)]
    offsets = batch.offsets if batch.offsets is not None else [None] * len(rec)
    if observed is None:
        return [transform.inverse(r, off) for r, off in zip(rec, offsets)]
    return [np.where(np.asarray(o, bool), np.asarray(x, np.float64), transform.inverse(r, off))
            for r, off, x, o in zip(rec, offsets, xs, observed)]


def require_mask(observed) -> None:
    """``reconstruct``'s check that a mask of the observed entries was given."""
    if observed is None:
        raise InvalidValueError("reconstruct needs an observed mask (T, D)")
