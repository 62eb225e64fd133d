"""Eager input checks at the API boundary.

They run only on concrete (non-traced) values, so they cost nothing inside ``jit``/``vmap``
and raise readable :mod:`posehmm.errors` that name the argument, what was expected and what
was given.
"""

from __future__ import annotations

import jax
import numpy as np

from .errors import InvalidValueError, ProbabilityError, ShapeError


def is_concrete(*arrays) -> bool:
    """True when none of ``arrays`` (pytrees allowed) is a JAX tracer."""
    leaves = jax.tree_util.tree_leaves(arrays)
    return not any(isinstance(a, jax.core.Tracer) for a in leaves)


def _shape(a) -> tuple:
    return tuple(np.shape(a))


def check_probability_vector(name: str, p, atol: float = 1e-4) -> None:
    p = np.asarray(p)
    if p.ndim != 1 or p.size == 0:
        raise ShapeError(f"{name} must be a non-empty 1-D probability vector, got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ProbabilityError(f"{name} must be finite, got {p}")
    if np.any(p < 0):
        raise ProbabilityError(f"{name} must be non-negative, got minimum {p.min():.3g}")
    s = float(p.sum())
    if abs(s - 1.0) > atol:
        raise ProbabilityError(f"{name} must sum to 1, got sum {s:.6g}")


def check_stochastic_matrix(name: str, a, num_states: int, atol: float = 1e-4) -> None:
    a = np.asarray(a)
    if a.shape != (num_states, num_states):
        raise ShapeError(f"{name} must have shape ({num_states}, {num_states}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ProbabilityError(f"{name} must be finite")
    if np.any(a < 0):
        raise ProbabilityError(f"{name} must be non-negative, got minimum {a.min():.3g}")
    s = a.sum(axis=1)
    bad = np.flatnonzero(np.abs(s - 1.0) > atol)
    if bad.size:
        raise ProbabilityError(f"{name} rows must sum to 1 (got row sums {np.round(s, 6).tolist()})")


def check_params(params) -> tuple[int, int]:
    """Validate an :class:`~posehmm.hmm.HMMParams`; returns ``(Q, D)``."""
    means = np.asarray(params.means)
    if means.ndim != 2 or means.shape[0] == 0 or means.shape[1] == 0:
        raise ShapeError(f"params.means must have shape (Q, D) with Q, D >= 1, got {means.shape}")
    q, d = means.shape
    log_sigma = np.asarray(params.log_sigma)
    if log_sigma.shape != (q, d):
        raise ShapeError(f"params.log_sigma must have shape ({q}, {d}) like params.means, got {log_sigma.shape}")
    if not np.all(np.isfinite(means)):
        raise InvalidValueError("params.means must be finite")
    if not np.all(np.isfinite(log_sigma)):
        raise InvalidValueError("params.log_sigma must be finite")
    pi = np.asarray(params.initial_probs)
    if pi.shape != (q,):
        raise ShapeError(f"params.initial_probs must have shape ({q},), got {pi.shape}")
    check_probability_vector("params.initial_probs", pi)
    check_stochastic_matrix("params.transition_matrix", params.transition_matrix, q)
    return q, d


def check_observations(name: str, x, emission_dim: int | None = None) -> tuple[int, int]:
    """Validate one sequence ``(T, D)``: 2-D, non-empty, finite; returns ``(T, D)``."""
    shape = _shape(x)
    if len(shape) != 2:
        raise ShapeError(f"{name} must be a 2-D array (num_timesteps, emission_dim), got shape {shape}")
    t, d = shape
    if t == 0:
        raise InvalidValueError(f"{name} is empty (0 frames); expected at least one frame")
    if emission_dim is not None and d != emission_dim:
        raise ShapeError(f"{name} has {d} channels but the model expects emission_dim={emission_dim}")
    xa = np.asarray(x)
    if not np.all(np.isfinite(xa)):
        rows = np.flatnonzero(~np.all(np.isfinite(xa), axis=1))
        raise InvalidValueError(
            f"{name} has non-finite values (NaN or inf) in {rows.size} frame(s), first at frame {rows[0]}; "
            "mark missing channels with `observed` and padded frames with `mask` instead")
    return t, d


def check_mask(name: str, mask, num_timesteps: int) -> None:
    m = np.asarray(mask)
    if m.shape != (num_timesteps,):
        raise ShapeError(f"{name} must have shape ({num_timesteps},), got {m.shape}")
    if m.dtype != bool and not np.all((m == 0) | (m == 1)):
        raise InvalidValueError(f"{name} must be boolean (or 0/1)")
    mb = m.astype(bool)
    if not mb[0]:
        raise InvalidValueError(f"{name} masks out the first frame; a sequence needs at least one valid frame")
    n = int(mb.sum())
    if not np.all(mb[:n]) or np.any(mb[n:]):
        raise InvalidValueError(f"{name} must be right-padded: valid frames first, then padding")


def check_observed(name: str, observed, shape: tuple[int, int]) -> None:
    o = np.asarray(observed)
    if o.shape != tuple(shape):
        raise ShapeError(f"{name} must have the shape of x {tuple(shape)}, got {o.shape}")
    if o.dtype != bool and not np.all((o == 0) | (o == 1)):
        raise InvalidValueError(f"{name} must be boolean (or 0/1)")


def check_inputs(params, x, mask=None, observed=None, *, validate_params: bool = True) -> None:
    """All checks of one ``(params, x, mask, observed)`` call; no-op on traced values."""
    if not is_concrete(params, x, mask, observed):
        return
    if validate_params:
        _, d = check_params(params)
    else:
        d = np.shape(params.means)[-1]
    t, _ = check_observations("x", x, d)
    if mask is not None:
        check_mask("mask", mask, t)
    if observed is not None:
        check_observed("observed", observed, (t, d))


def check_sequences(sequences, *, name: str = "sequences", emission_dim: int | None = None, min_frames: int = 1,
                    finite: bool = True, allow_single: bool = True) -> list[np.ndarray]:
    """The one validator of a list of ``(T_n, D)`` sequences; returns them as NumPy arrays.

    Checks: a list (or, with ``allow_single``, one ``(T, D)`` array), not empty; every item numeric,
    2-D, with ``T_n >= max(1, min_frames)`` frames, the same ``D >= 1`` (``emission_dim`` when given)
    and, with ``finite``, no NaN or inf. Errors name the item (``sequences[3]``) and what was expected.
    """
    if not isinstance(sequences, (list, tuple)) and hasattr(sequences, "shape") and np.ndim(sequences) == 2:
        if not allow_single:
            raise ShapeError(f"{name} must be a list of (T, D) arrays, got one array of shape {_shape(sequences)}; "
                             "wrap it in a list")
        sequences = [sequences]
    try:
        seqs = list(sequences)
    except TypeError:
        raise ShapeError(f"{name} must be a list of (T, D) arrays, got {type(sequences).__name__}") from None
    if not seqs:
        raise InvalidValueError(f"{name} is empty; expected at least one sequence of shape (T, D)")
    out, d = [], emission_dim
    for n, s in enumerate(seqs):
        a = np.asarray(s)
        item = f"{name}[{n}]"
        if a.dtype.kind not in "fiub":
            raise InvalidValueError(f"{item} must be numeric, got dtype {a.dtype}")
        if a.ndim != 2:
            raise ShapeError(f"{item} must be a 2-D array (num_timesteps, emission_dim), got shape {a.shape}")
        t, dn = a.shape
        if d is None:
            d = dn
        if dn != d or dn == 0:
            what = f"the model's emission_dim={d}" if emission_dim is not None else f"{d} like {name}[0]"
            raise ShapeError(f"{item} has {dn} channels but expected {what}")
        if t == 0:
            raise InvalidValueError(f"{item} is empty (0 frames); expected at least one frame")
        if t < min_frames:
            raise InvalidValueError(f"{item} has {t} frames; this model needs at least {min_frames}")
        if finite:
            check_observations(item, a)
        out.append(a)
    return out


def check_batch_mask(name: str, mask) -> np.ndarray:
    """Validate an ``(N, T)`` right-padded mask of a padded batch (each row: valid frames first,
    at least one); returns it as bool."""
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ShapeError(f"{name} must have shape (N, T), got {m.shape}")
    m = m.astype(bool)
    if not np.all(m[:, 0]):
        raise InvalidValueError(f"{name} masks out the first frame of sequence {int(np.argmin(m[:, 0]))}")
    if np.any(m[:, 1:] & ~m[:, :-1]):
        raise InvalidValueError(f"{name} must be right-padded: valid frames first, then padding")
    return m


def check_hyper(name: str, hyper, emission_dim: int | None = None) -> tuple[int, int]:
    """Validate an :class:`~posehmm.params.HHMMHyper` (shapes, finite values, ``eta > 0``, ``pi`` a
    probability vector, ``D == emission_dim`` when given); returns ``(Q, D)``."""
    means = np.asarray(hyper.prior_means)
    if means.ndim != 2 or 0 in means.shape:
        raise ShapeError(f"{name}.prior_means must have shape (Q, D), got {means.shape}")
    q, d = means.shape
    if emission_dim is not None and d != emission_dim:
        raise ShapeError(f"{name} has emission_dim {d} but the sequences have D={emission_dim} channels")
    for field, shape in (("initial_probs", (q,)), ("log_sigma", (q, d)), ("concentration", (q, q)),
                         ("prior_log_scale", (q, d))):
        if np.shape(getattr(hyper, field)) != shape:
            raise ShapeError(f"{name}.{field} must have shape {shape}, got {np.shape(getattr(hyper, field))}")
    for field in ("initial_probs", "log_sigma", "concentration", "prior_means", "prior_log_scale"):
        if not np.all(np.isfinite(np.asarray(getattr(hyper, field)))):
            raise InvalidValueError(f"{name}.{field} must be finite")
    check_probability_vector(f"{name}.initial_probs", hyper.initial_probs)
    if np.any(np.asarray(hyper.concentration) <= 0):
        raise InvalidValueError(f"{name}.concentration must be > 0")
    return q, d


def check_sample_args(num_sequences, num_timesteps) -> tuple[int, int]:
    """``(N, T)`` of a ``sample`` call: positive ints (bools and floats refused)."""
    for name, v in (("num_sequences", num_sequences), ("num_timesteps", num_timesteps)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise InvalidValueError(f"{name} must be a positive int, got {v!r}")
    return int(num_sequences), int(num_timesteps)


def check_missing(name: str, x, observed, *, emission_dim: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The one check of a sequence with missing entries (``reconstruct``'s input): ``x (T, D)``
    numeric with at least one frame (``D = emission_dim`` when given), ``observed (T, D)`` bool or
    0/1, and ``x`` finite where observed (anything, NaN included, where not).

    Returns ``(x, observed)``: ``x`` as a float array (float64 unless it is already a float type)
    with 0 at the missing entries, ``observed`` as bool.
    """
    a = np.asarray(x)
    if a.ndim != 2:
        raise ShapeError(f"{name} must be 2-D (num_timesteps, emission_dim), got shape {a.shape}")
    if emission_dim is not None and a.shape[1] != emission_dim:
        raise ShapeError(f"{name} has {a.shape[1]} channels but the model expects emission_dim={emission_dim}")
    if a.shape[0] == 0:
        raise InvalidValueError(f"{name} is empty (0 frames)")
    if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer) or a.dtype == bool):
        raise InvalidValueError(f"{name} must be numeric, got dtype {a.dtype}")
    a = a if np.issubdtype(a.dtype, np.floating) else a.astype(np.float64)
    check_observed("observed", observed, a.shape)
    o = np.asarray(observed).astype(bool)
    bad = o & ~np.isfinite(a)
    if bad.any():
        t = int(np.flatnonzero(bad.any(axis=1))[0])
        raise InvalidValueError(f"{name} has non-finite values at observed entries (first at frame {t}); only "
                                f"hidden entries may be NaN")
    return np.where(o, a, 0.0).astype(a.dtype), o
