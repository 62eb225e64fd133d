"""Evaluation protocols on model-space arrays (method.md §5.3-5.4), for any fitted model.

A model here is anything with ``reconstruct(x, observed) -> (T, D)`` and, for likelihood and
synthesis, ``score(sequences)`` (an object with ``per_sequence`` and ``log_likelihood``) and
``sample(key_or_seed, num_sequences, num_timesteps)``. The HMM, HHMM-M/-A and the baselines all
qualify.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import InvalidValueError, ShapeError
from ..metrics.reconstruction import hide_mask, reconstruction_scores
from ..metrics.synthesis import synthesis_scores

__all__ = ["evaluate_reconstruction", "reconstruct_hidden", "evaluate_likelihood", "evaluate_synthesis", "sample_arrays",
           "json_safe"]


def _check_sequences(sequences: Sequence[np.ndarray], emission_dim: int | None, what: str) -> list[np.ndarray]:
    seqs = [np.asarray(s, dtype=np.float64) for s in sequences]
    if not seqs:
        raise InvalidValueError(f"{what}: no test sequences (empty file list or every file too short)")
    for n, s in enumerate(seqs):
        if s.ndim != 2:
            raise ShapeError(f"{what}: sequence {n} must be (T, D), got shape {s.shape}")
        if emission_dim is not None and s.shape[1] != emission_dim:
            raise ShapeError(f"{what}: sequence {n} has {s.shape[1]} channels but the model has "
                             f"{emission_dim} (trained on another skeleton or preprocessing?)")
    return seqs


def evaluate_reconstruction(model, sequences: Sequence[np.ndarray], channel_idx: Sequence[int], *,
                            frames: str = "first-half", emission_dim: int | None = None,
                            subsets: dict[str, Sequence[int]] | None = None, degrees_per_unit=None) -> dict:
    """Missing-body-part reconstruction (method.md §5.3).

    For every sequence ``(T, D)``: hide ``channel_idx`` for the chosen ``frames``
    (``"first-half"`` or ``"all"``), impute with ``model.reconstruct`` from what remains observed,
    score PCC per hidden channel and MSE over hidden entries (z-units).

    Args:
        subsets: optional named lists of sequence indices (e.g. the cross-subject windows); each
            non-empty one is also scored alone, from the same imputations, under ``subsets[name]``.
        degrees_per_unit: optional ``(D,)`` (:meth:`~posehmm.data.preprocess.Pipeline.degrees_per_unit`):
            adds ``rmse_deg``, the hidden joint angles' RMSE in degrees.

    Returns:
        The dict of :func:`posehmm.metrics.reconstruction.reconstruction_scores` (``pcc``,
        ``mse``, ``pcc_std``, ``mse_std``, ``per_sequence``, ...), plus ``subsets`` when asked.
    """
    seqs = _check_sequences(sequences, emission_dim, "reconstruction")
    if len(channel_idx) == 0:
        raise InvalidValueError("reconstruction: the body part to hide has no channels in this model")
    for name, idx in (subsets or {}).items():
        bad = [i for i in idx if not 0 <= int(i) < len(seqs)]
        if bad:
            raise InvalidValueError(f"reconstruction: subset {name!r} has indices {bad} outside 0..{len(seqs) - 1}")
    triplets = reconstruct_hidden(model, seqs, channel_idx, frames=frames)
    out = reconstruction_scores(triplets, degrees_per_unit=degrees_per_unit)
    if subsets:
        out["subsets"] = {name: reconstruction_scores([triplets[int(i)] for i in idx], degrees_per_unit=degrees_per_unit)
                          for name, idx in subsets.items() if len(idx)}
    return out


def reconstruct_hidden(model, sequences: Sequence[np.ndarray], channel_idx: Sequence[int], *,
                       frames: str = "first-half") -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``(true, imputed, hidden)`` per sequence: ``channel_idx`` hidden for ``frames`` and imputed by
    ``model.reconstruct`` from what remains (what :func:`evaluate_reconstruction` scores)."""
    triplets = []
    for x in sequences:
        x = np.asarray(x, dtype=np.float64)
        hidden = hide_mask(x.shape[0], x.shape[1], list(channel_idx), frames=frames)
        observed = ~hidden
        pred = np.asarray(model.reconstruct(np.where(observed, x, 0.0), observed), dtype=np.float64)
        triplets.append((x, pred, hidden))
    return triplets


def evaluate_likelihood(model, sequences: Sequence[np.ndarray], *, emission_dim: int | None = None) -> dict:
    """Per-frame held-out log-likelihood: mean over sequences of :math:`\\log P(X_n)/T_n`.

    Also reports the per-dimension normalisation :math:`\\log P(X_n)/(T_n D)`, and
    ``lower_bound``: True where the model's score is a lower bound on it (TSBN).
    """
    seqs = _check_sequences(sequences, emission_dim, "likelihood")
    score = model.score(seqs)
    per_seq = np.asarray(score.per_sequence, dtype=np.float64)
    d = seqs[0].shape[1]
    return {
        "per_frame_log_likelihood": float(per_seq.mean()),
        "per_frame_log_likelihood_std": float(per_seq.std()),
        "per_frame_per_dim_log_likelihood": float(per_seq.mean() / d),
        "lower_bound": bool(getattr(model, "likelihood_is_bound", False)),
        "per_sequence": [float(v) for v in per_seq],
        "num_sequences": len(seqs),
        "num_frames": [int(s.shape[0]) for s in seqs],
    }


def sample_arrays(model, seed: int, num_sequences: int, num_timesteps: int) -> list[np.ndarray]:
    """``num_sequences`` generated ``(T, D)`` arrays from any model, deterministic under ``seed``."""
    return [np.asarray(s, dtype=np.float64) for s in model.sample(seed, num_sequences, num_timesteps).x]


def evaluate_synthesis(model, num_sequences: int, num_timesteps: int, reference: Sequence[np.ndarray] | None,
                       *, seed: int = 0) -> tuple[dict, list[np.ndarray]]:
    """Generate ``num_sequences`` sequences and score them (average largest SSIM, MMD, diversity).

    Returns:
        ``(scores, generated)``; with no ``reference`` only the generated-vs-generated SSIM and the
        diversity are available.
    """
    if num_sequences < 2:
        raise InvalidValueError(f"synthesis needs at least 2 generated sequences, got {num_sequences}")
    gen = sample_arrays(model, seed, num_sequences, num_timesteps)
    if reference is None:
        from ..metrics.synthesis import average_largest_ssim, diversity

        return {"ssim_vs_generated": float(average_largest_ssim(gen)), "diversity": float(diversity(gen)),
                "num_generated": len(gen)}, gen
    ref = _check_sequences(reference, gen[0].shape[1], "synthesis reference")
    return synthesis_scores(gen, ref), gen


def json_safe(obj):
    """Replace NaN/inf floats by None and NumPy scalars/arrays by Python values (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if np.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj
