"""Missing-body-part reconstruction scores: PCC and MSE over the hidden entries.

Protocol (method.md §5.3): hide the channels of one body part for the first half of each test
sequence, impute them, then score

* **PCC**: Pearson correlation between imputed and true values over the hidden frames, per
  hidden channel; averaged over channels, then over sequences.
* **MSE**: mean squared error over all hidden entries, in the (z-scored) units of the inputs.

Pure NumPy; no JAX import. Arrays are ``(T, D)``: frames by channels.

Undefined correlations. Pearson's r needs spread on both sides. Over the hidden frames of a
channel:

* the **true** values are constant (or fewer than 2 frames are hidden): r is undefined and
  the channel is **excluded** from the mean (counted in ``num_undefined_channels``);
* the true values vary but the **prediction** is constant (for instance an imputation that
  sits in one state for the whole hidden stretch): a plain Pearson r is undefined too, but
  excluding the channel would reward a model for predicting no motion at all. By default
  :func:`reconstruction_scores` scores such a channel as **0** (no linear association
  captured) and counts it in ``num_constant_prediction_channels``; pass
  ``constant_prediction="exclude"`` to drop it instead.

"Constant" means a standard deviation at most ``1e-10`` times the largest magnitude of that
channel over its hidden frames (so float rounding of a constant does not yield a spurious r).
:func:`pcc_per_channel` itself returns NaN in every undefined case.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

from ..errors import InvalidValueError, ShapeError
from .checks import as_float_array, check_finite

__all__ = ["hide_mask", "pcc_per_channel", "reconstruction_scores"]

# Relative standard deviation below which a channel counts as constant over its hidden frames.
_CONSTANT_RTOL = 1e-10


# --------------------------------------------------------------------------- checks


def _as_bool_array(name: str, a, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(a)
    if arr.shape != tuple(shape):
        raise ShapeError(f"{name} must have shape {tuple(shape)}, got {arr.shape}")
    if arr.dtype != bool:
        if not (np.issubdtype(arr.dtype, np.number) and np.all((arr == 0) | (arr == 1))):
            raise InvalidValueError(f"{name} must be boolean (or 0/1), got dtype {arr.dtype}")
        arr = arr.astype(bool)
    return arr


# --------------------------------------------------------------------------- masks


def hide_mask(num_frames: int, num_channels: int, channel_idx: Sequence[int],
              frames: Literal["first-half", "all"] = "first-half") -> np.ndarray:
    """Which entries of a ``(T, D)`` sequence are hidden.

    Args:
        num_frames: ``T``.
        num_channels: ``D``.
        channel_idx: indices (``0 <= i < D``) of the hidden channels, e.g. the left leg's.
        frames: ``"first-half"`` hides frames ``0 .. ceil(T/2) - 1`` (30 of 60; for odd T the
            middle frame is hidden too, as MATLAB's ``1:round(T/2)`` does); ``"all"`` hides
            every frame.

    Returns:
        ``(T, D)`` bool, True where the entry is hidden.

    Raises:
        InvalidValueError: non-positive sizes, no channel, an index out of range, unknown ``frames``.
    """
    for name, v in (("num_frames", num_frames), ("num_channels", num_channels)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise InvalidValueError(f"{name} must be a positive integer, got {v!r}")
    idx = np.asarray(channel_idx)
    if idx.ndim != 1 or idx.size == 0:
        raise InvalidValueError(f"channel_idx must be a non-empty 1-D list of channel indices, got {channel_idx!r}")
    if not np.issubdtype(idx.dtype, np.integer):
        raise InvalidValueError(f"channel_idx must hold integers, got dtype {idx.dtype}")
    bad = idx[(idx < 0) | (idx >= num_channels)]
    if bad.size:
        raise InvalidValueError(
            f"channel_idx must lie in [0, {num_channels - 1}] (num_channels={num_channels}), got {bad.tolist()}")
    if frames == "first-half":
        n_hidden = (int(num_frames) + 1) // 2
    elif frames == "all":
        n_hidden = int(num_frames)
    else:
        raise InvalidValueError(f"frames must be 'first-half' or 'all', got {frames!r}")
    mask = np.zeros((int(num_frames), int(num_channels)), dtype=bool)
    mask[:n_hidden, idx] = True
    return mask


# --------------------------------------------------------------------------- PCC


def _check_triplet(true, pred, hidden, prefix: str = "") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = as_float_array(f"{prefix}true", true, 2)
    p = as_float_array(f"{prefix}pred", pred, 2)
    if p.shape != t.shape:
        raise ShapeError(f"{prefix}pred must have the shape of {prefix}true {t.shape}, got {p.shape}")
    h = _as_bool_array(f"{prefix}hidden", hidden, t.shape)
    if not h.any():
        raise InvalidValueError(f"{prefix}hidden hides no entry; nothing to score")
    check_finite(f"{prefix}true", t, h)
    check_finite(f"{prefix}pred", p, h)
    return t, p, h


def _pcc_detail(t: np.ndarray, p: np.ndarray, h: np.ndarray):
    """Per channel: (r, true_varies, pred_varies); r is NaN where undefined or not hidden."""
    n = h.sum(axis=0).astype(np.float64)                       # hidden frames per channel
    safe_n = np.maximum(n, 1.0)
    tz = np.where(h, t, 0.0)
    pz = np.where(h, p, 0.0)
    tc = np.where(h, t - tz.sum(axis=0) / safe_n, 0.0)         # centred over hidden frames
    pc = np.where(h, p - pz.sum(axis=0) / safe_n, 0.0)
    ss_t = np.sum(tc * tc, axis=0)
    ss_p = np.sum(pc * pc, axis=0)
    scale_t = np.max(np.abs(tz), axis=0)
    scale_p = np.max(np.abs(pz), axis=0)
    # "constant": std <= rtol * max|x| (sum of squares compared, no sqrt of n needed twice)
    true_varies = (n >= 2) & (ss_t > n * (_CONSTANT_RTOL * scale_t) ** 2) & (ss_t > 0)
    pred_varies = (n >= 2) & (ss_p > n * (_CONSTANT_RTOL * scale_p) ** 2) & (ss_p > 0)
    ok = true_varies & pred_varies
    denom = np.sqrt(np.where(ok, ss_t * ss_p, 1.0))
    r = np.where(ok, np.clip(np.sum(tc * pc, axis=0) / denom, -1.0, 1.0), np.nan)
    return r, true_varies, pred_varies


def pcc_per_channel(true, pred, hidden) -> np.ndarray:
    """Pearson correlation between ``pred`` and ``true`` over each channel's hidden frames.

    Args:
        true: ``(T, D)`` true values.
        pred: ``(T, D)`` imputed values; only hidden entries are read (others may be NaN).
        hidden: ``(T, D)`` bool, True where the entry was hidden from the model. Each channel
            uses its own hidden frames.

    Returns:
        ``(D,)`` float64: r per channel; NaN for channels with no hidden entry, fewer than two
        hidden frames, or a constant ``true`` or ``pred`` over the hidden frames (see the
        module docstring).

    Raises:
        ShapeError, InvalidValueError: wrong ranks or shapes, no hidden entry, NaN/inf on a
            hidden entry.

    Examples:
        >>> import numpy as np
        >>> true = np.stack([np.arange(6.0), np.arange(6.0) ** 2], axis=1)
        >>> pcc_per_channel(true, -true, hide_mask(6, 2, [0])).round(6).tolist()
        [-1.0, nan]
    """
    t, p, h = _check_triplet(true, pred, hidden)
    return _pcc_detail(t, p, h)[0]


def _nanstat(values: list[float]) -> tuple[float, float, int]:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), float("nan"), 0
    return float(v.mean()), float(v.std()), int(v.size)


def reconstruction_scores(sequences, *, constant_prediction: Literal["zero", "exclude"] = "zero",
                          degrees_per_unit=None) -> dict:
    """PCC and MSE of imputed hidden entries over a set of test sequences (method.md §5.3).

    Args:
        sequences: a non-empty list of ``(true, pred, hidden)`` triples, each ``(T_n, D_n)``
            (lengths and channel counts may differ between sequences).
        constant_prediction: how a hidden channel whose true values vary but whose prediction
            is constant counts: ``"zero"`` (r = 0, default) or ``"exclude"`` (dropped like an
            undefined channel).
        degrees_per_unit: optional ``(D,)`` factor from a channel's units to degrees (the
            preprocessing's z-score scale of an angle channel; NaN for channels that are no
            angle). With it the result also has ``rmse_deg``: the RMSE over the hidden entries
            of angle channels in degrees, independent of the scaling (per sequence too).

    Returns:
        A JSON-ready dict:

        * ``pcc``: mean over sequences of the per-sequence PCC (itself the mean over that
          sequence's scored hidden channels); ``pcc_std``: population std (ddof=0) over
          sequences. Sequences with no scored channel are left out
          (``num_sequences_pcc`` says how many remain); NaN when none remains.
        * ``mse``: mean of the squared error over **all** hidden entries of all sequences
          (pooled; equals the mean of per-sequence MSEs when every sequence hides as many
          entries); ``mse_std``: population std over the per-sequence MSEs;
          ``mse_sequence_mean``: the plain mean of the per-sequence MSEs.
        * ``num_sequences``, ``num_hidden_entries``, ``num_undefined_channels``,
          ``num_constant_prediction_channels``, ``constant_prediction``; ``rmse_deg`` with
          ``degrees_per_unit``.
        * ``per_sequence``: one dict per sequence with ``pcc``, ``mse``,
          ``num_hidden_entries``, ``hidden_channels`` (indices), ``pcc_per_channel`` (r of
          those channels, NaN where undefined), ``num_undefined_channels``,
          ``num_constant_prediction_channels``.

    Raises:
        ShapeError, InvalidValueError: an empty list, a bad triple (the message names
            ``sequences[i].true`` / ``.pred`` / ``.hidden``), an unknown ``constant_prediction``.
    """
    if constant_prediction not in ("zero", "exclude"):
        raise InvalidValueError(f"constant_prediction must be 'zero' or 'exclude', got {constant_prediction!r}")
    if isinstance(sequences, np.ndarray) or not isinstance(sequences, Sequence) or len(sequences) == 0:
        raise InvalidValueError("sequences must be a non-empty list of (true, pred, hidden) triples")
    deg = None if degrees_per_unit is None else np.asarray(degrees_per_unit, dtype=np.float64)
    per_sequence = []
    total_sq, total_n = 0.0, 0
    deg_sq, deg_n = 0.0, 0
    for i, item in enumerate(sequences):
        if not isinstance(item, (tuple, list)) or len(item) != 3:
            raise InvalidValueError(f"sequences[{i}] must be a (true, pred, hidden) triple")
        t, p, h = _check_triplet(*item, prefix=f"sequences[{i}].")
        r, true_varies, pred_varies = _pcc_detail(t, p, h)
        channels = np.flatnonzero(h.any(axis=0))
        undefined = channels[~true_varies[channels]]
        const_pred = channels[true_varies[channels] & ~pred_varies[channels]]
        scored = r.copy()
        if constant_prediction == "zero":
            scored[const_pred] = 0.0
        scored = scored[channels]
        finite = np.isfinite(scored)
        seq_pcc = float(scored[finite].mean()) if finite.any() else float("nan")
        sq = np.where(h, (p - t) ** 2, 0.0)
        n_hidden = int(h.sum())
        total_sq += float(sq.sum())
        total_n += n_hidden
        per_sequence.append({
            "pcc": seq_pcc,
            "mse": float(sq.sum()) / n_hidden,
            "num_hidden_entries": n_hidden,
            "hidden_channels": channels.tolist(),
            "pcc_per_channel": [float(v) for v in r[channels]],
            "num_undefined_channels": int(undefined.size),
            "num_constant_prediction_channels": int(const_pred.size),
        })
        if deg is not None:
            if deg.shape != (t.shape[1],):
                raise ShapeError(f"degrees_per_unit must have shape ({t.shape[1]},) like sequences[{i}], "
                                 f"got {deg.shape}")
            angle = h & np.isfinite(deg)[None, :]
            err = np.where(angle, (p - t) * np.where(np.isfinite(deg), deg, 0.0)[None, :], 0.0)
            n_angle = int(angle.sum())
            deg_sq += float((err ** 2).sum())
            deg_n += n_angle
            per_sequence[-1]["rmse_deg"] = float(np.sqrt((err ** 2).sum() / n_angle)) if n_angle else float("nan")
    pcc, pcc_std, n_pcc = _nanstat([s["pcc"] for s in per_sequence])
    mses = np.array([s["mse"] for s in per_sequence])
    return {
        "pcc": pcc,
        "pcc_std": pcc_std,
        "mse": total_sq / total_n,
        "mse_std": float(mses.std()),
        "mse_sequence_mean": float(mses.mean()),
        "num_sequences": len(per_sequence),
        "num_sequences_pcc": n_pcc,
        "num_hidden_entries": total_n,
        "num_undefined_channels": sum(s["num_undefined_channels"] for s in per_sequence),
        "num_constant_prediction_channels": sum(s["num_constant_prediction_channels"] for s in per_sequence),
        "constant_prediction": constant_prediction,
        **({"rmse_deg": float(np.sqrt(deg_sq / deg_n)) if deg_n else float("nan")} if deg is not None else {}),
        "per_sequence": per_sequence,
    }
