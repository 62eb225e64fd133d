"""The one ragged-batch boundary: lists of ``(T_n, D)`` sequences become padded ``(x, mask, lengths)``.

Every learner, model and baseline goes through here: :func:`~posehmm._validate.check_sequences`
validates, :func:`pad_batch` zero-pads (never NaN: NaN padding poisons gradients),
:func:`prepare_batch` pads to a bucketed length as JAX arrays so similar data sets share compiled
programs, and :func:`prepare_observed` pads per-sequence missing-data masks alike.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .._validate import check_observed, check_sequences
from ..errors import InvalidValueError

__all__ = ["check_sequences", "pad_batch", "prepare_batch", "prepare_observed", "default_dtype", "bucket_length"]

BUCKET = 16
"""Padded lengths of :func:`prepare_batch` are multiples of this."""


def bucket_length(t: int) -> int:
    """Padded length for ``t`` frames: the next multiple of :data:`BUCKET` (at least one bucket)."""
    return max(BUCKET, -(-int(t) // BUCKET) * BUCKET)


def pad_batch(sequences: Sequence, max_len: int | None = None, dtype=None) -> tuple[np.ndarray, np.ndarray]:
    """Stack ragged sequences into a zero-padded batch.

    Args:
        sequences: ``N`` arrays of shape ``(T_n, D)`` (same ``D``).
        max_len: optional padded length (default ``max_n T_n``); must be ``>= max_n T_n``.
        dtype: output dtype (default: the common dtype of the inputs, at least float32).

    Returns:
        ``(X, mask)``: ``(N, T_max, D)`` observations padded with zeros (never NaN) and
        ``(N, T_max)`` bool mask, True on real frames.
    """
    seqs = check_sequences(sequences, finite=False, allow_single=False)
    lengths = np.array([s.shape[0] for s in seqs])
    t_max = int(lengths.max()) if max_len is None else int(max_len)
    if t_max < lengths.max():
        raise InvalidValueError(f"max_len={t_max} is shorter than the longest sequence ({lengths.max()} frames)")
    if dtype is None:
        dtype = np.result_type(np.float32, *[s.dtype for s in seqs])
    x = np.zeros((len(seqs), t_max, seqs[0].shape[1]), dtype=dtype)
    mask = np.zeros((len(seqs), t_max), dtype=bool)
    for n, s in enumerate(seqs):
        x[n, : s.shape[0]] = s
        mask[n, : s.shape[0]] = True
    return x, mask


def prepare_batch(seqs: Sequence[np.ndarray], dtype) -> tuple[jax.Array, jax.Array, np.ndarray]:
    """Zero-pad validated sequences to a bucketed length: ``(x (N, T, D), mask (N, T), lengths (N,))``
    as JAX arrays of ``dtype`` (lengths as NumPy)."""
    lengths = np.array([s.shape[0] for s in seqs])
    x, mask = pad_batch(seqs, max_len=bucket_length(lengths.max()), dtype=np.float64)
    return jnp.asarray(x, dtype), jnp.asarray(mask), lengths


def prepare_observed(observed, seqs: Sequence[np.ndarray], t_max: int) -> jax.Array:
    """Pad per-sequence ``(T_n, D)`` observed masks to ``(N, t_max, D)`` (padding observed, masked anyway)."""
    out = np.ones((len(seqs), t_max, seqs[0].shape[1]), dtype=bool)
    for n, (o, s) in enumerate(zip(observed, seqs, strict=True)):
        o = np.asarray(o)
        check_observed(f"observed[{n}]", o, s.shape)
        out[n, : s.shape[0]] = o.astype(bool)
    return jnp.asarray(out)


def default_dtype(seqs: Sequence[np.ndarray]):
    """float64 when x64 is enabled and the data are float64, else float32 (JAX's default)."""
    return jax.dtypes.canonicalize_dtype(np.result_type(np.float32, *[s.dtype for s in seqs]))
