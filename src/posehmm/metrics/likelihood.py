r"""Test log-likelihood normalised per frame (method.md §5.3, Fig. 1 c-d).

Convention (explicit, because papers differ): for sequence $n$ with $T_n$ frames and total
log-likelihood $\log p(X_n)$ (natural log),

$$\ell_n = \frac{\log p(X_n)}{T_n}\quad\text{(per frame)},\qquad
  \ell_n = \frac{\log p(X_n)}{T_n D}\quad\text{(per frame and channel, ``num_channels=D``)},$$

and the reported value is the **mean over sequences** $\frac1N\sum_n \ell_n$ (each sequence
weighs the same, whatever its length). :func:`log_likelihood_summary` also gives the pooled
alternative $\sum_n \log p(X_n) / \sum_n T_n$ (each frame weighs the same) for comparison.
The per-channel form is C20's HMM ``scale`` option; the per-frame one its HSMM option.

Pure NumPy; the log-likelihoods themselves come from the models (e.g. ``posehmm.hmm``).
"""

from __future__ import annotations

import numpy as np

from ..errors import InvalidValueError, ShapeError
from .checks import check_finite

__all__ = ["per_sequence_log_likelihood", "per_frame_log_likelihood", "log_likelihood_summary"]


def _inputs(total_log_likelihoods, lengths, num_channels) -> tuple[np.ndarray, np.ndarray, int]:
    try:
        ll = np.atleast_1d(np.asarray(total_log_likelihoods, dtype=np.float64))
    except (TypeError, ValueError) as exc:
        raise InvalidValueError(f"total_log_likelihoods must be numeric; {exc}") from None
    lens = np.atleast_1d(np.asarray(lengths))
    if ll.ndim != 1 or ll.size == 0:
        raise ShapeError(f"total_log_likelihoods must be a non-empty 1-D array (N,), got shape {ll.shape}")
    if lens.shape != ll.shape:
        raise ShapeError(f"lengths must have the shape of total_log_likelihoods {ll.shape}, got {lens.shape}")
    check_finite("total_log_likelihoods", ll)
    if not np.issubdtype(lens.dtype, np.integer):
        whole = np.issubdtype(lens.dtype, np.floating) and np.all(np.isfinite(lens)) and np.all(lens == np.round(lens))
        if not whole:
            raise InvalidValueError(f"lengths must be integer frame counts, got {lens.tolist()}")
    lens = lens.astype(np.int64)
    if np.any(lens < 1):
        bad = int(np.flatnonzero(lens < 1)[0])
        raise InvalidValueError(f"lengths must be >= 1; lengths[{bad}] = {int(lens[bad])}")
    d = 1
    if num_channels is not None:
        if isinstance(num_channels, bool) or not isinstance(num_channels, (int, np.integer)) or num_channels < 1:
            raise InvalidValueError(f"num_channels must be a positive integer or None, got {num_channels!r}")
        d = int(num_channels)
    return ll, lens, d


def per_sequence_log_likelihood(total_log_likelihoods, lengths, *, num_channels: int | None = None) -> np.ndarray:
    """Each sequence's log-likelihood divided by its frame count (and by D if given).

    Args:
        total_log_likelihoods: ``(N,)`` natural-log $\\log p(X_n)$ (a scalar counts as N = 1).
        lengths: ``(N,)`` frame counts $T_n \\ge 1$ (valid frames, not padding).
        num_channels: D; when given, also divide by D (per frame and channel).

    Returns:
        ``(N,)`` float64.
    """
    ll, lens, d = _inputs(total_log_likelihoods, lengths, num_channels)
    return ll / (lens * d)


def per_frame_log_likelihood(total_log_likelihoods, lengths, *, num_channels: int | None = None) -> float:
    """Mean over sequences of the per-frame log-likelihood (the module's convention).

    Examples:
        >>> per_frame_log_likelihood([-120.0, -60.0], [60, 20])   # (-2 + -3) / 2
        -2.5
        >>> per_frame_log_likelihood([-120.0, -60.0], [60, 20], num_channels=2)
        -1.25
    """
    return float(per_sequence_log_likelihood(total_log_likelihoods, lengths, num_channels=num_channels).mean())


def log_likelihood_summary(total_log_likelihoods, lengths, *, num_channels: int | None = None) -> dict:
    """JSON-ready summary: ``mean``, ``std`` (population, ddof=0) over sequences, ``per_sequence``,
    ``pooled`` (total log-likelihood over total frames, same D scaling), ``num_sequences``,
    ``num_frames`` and ``normalization`` (``"per_frame"`` or ``"per_frame_per_channel"``)."""
    ll, lens, d = _inputs(total_log_likelihoods, lengths, num_channels)
    per = ll / (lens * d)
    return {
        "mean": float(per.mean()),
        "std": float(per.std()),
        "per_sequence": [float(v) for v in per],
        "pooled": float(ll.sum() / (lens.sum() * d)),
        "num_sequences": int(ll.size),
        "num_frames": int(lens.sum()),
        "normalization": "per_frame" if num_channels is None else "per_frame_per_channel",
    }
