"""Gap filling: repair the missing entries of a real take with a model, or by interpolation.

A gap is a body part (one of :data:`~posehmm.data.body_parts.BODY_PARTS`), a joint of the skeleton
or ``all`` (in-betweening), missing from ``start`` to ``end`` seconds of the take (:class:`Gap`);
values that are NaN in the motion are missing too (:func:`missing_mask`). :func:`fill` returns the
motion with only the missing entries replaced; every observed entry comes back exactly as given.

Methods (:data:`METHODS`):

* ``linear`` and ``spline``: per channel, linear or cubic-spline (not-a-knot) interpolation in time
  through the observed frames, what mocap packages ship; past the first or last observed frame the
  nearest observed value is held. Euler angles are interpolated unwrapped, then put back on the
  turn (multiple of 360 degrees) of the observed frame before the gap.
* ``model``: the model's imputation (:meth:`~posehmm.models.HHMM.reconstruct`: with deltas the
  maximum-likelihood trajectory) at its own frame rate, through its stored preprocessing pipeline:

  1. the missing entries are first filled by spline, so that the heading (root yaw and horizontal
     translation, removed by the pipeline) and the channels the model does not carry (the pipeline
     dropped them) have values; those channels keep the spline (:attr:`FillResult.interpolated`);
  2. the take is prepared at the file's rate (heading removed, angles unwrapped and centred) and
     z-scored; every ``k``-th frame is a model frame (``k`` = file rate / model rate); a model
     channel is missing at a model frame when the file's entry is (with heading removal, the root's
     three rotations are missing together, since each prepared one mixes all three);
  3. the model imputes the missing model frames given the observed ones, over the whole take as one
     sequence (a hierarchical model first adapts its per-sequence parameters to the observed part);
  4. the model-rate trajectory (observed and imputed model frames) is brought to the file's rate by a
     cubic spline, and the residual of the observed file frame on either side of each missing run (the
     detail between model frames) is ramped linearly across the run, so the filled span joins the
     observed frames without a jump (a spline through the imputed model frames and the observed file
     frames instead bent sharply at the seams: seam velocity 2.2x the observed, and a higher RMSE in
     ``benchmarks/gap_filling.py``);
  5. the pipeline is inverted (the heading put back) and the observed entries are written back
     exactly as given.

  ``blend``: for gaps of at most ``blend`` seconds (per channel and gap) the spline's values are kept
  instead of the model's (:data:`DEFAULT_BLEND`; measured in ``benchmarks/gap_filling.py``: there the
  spline is better).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from .data.body_parts import BODY_PARTS, body_part_channels
from .data.motion import Motion
from .data.stages import euler_mask
from .errors import InvalidValueError, ShapeError

__all__ = ["Gap", "METHODS", "DEFAULT_BLEND", "FillResult", "parse_gap", "gap_channels", "gap_frames",
           "missing_mask", "interpolate", "fill", "gap_runs"]

METHODS = ("model", "linear", "spline")
"""What :func:`fill` can fill with."""

DEFAULT_BLEND = 0.0
"""Gaps of at most this many seconds are filled by spline even with ``method="model"`` (0: never)."""


@dataclass(frozen=True)
class Gap:
    """Entries of a take to treat as missing: the channels of ``part`` (a body part, a joint or ``"all"``)
    from ``start`` to ``end`` seconds (file time, frame ``i`` at ``i / frame_rate``: frames with
    ``start <= i / rate < end``, and at least the first frame at or after ``start``)."""

    part: str
    start: float
    end: float

    def __str__(self) -> str:
        return f"{self.part}:{self.start:g}:{self.end:g}"


_GAP = re.compile(r"^([^:]+):([^:]+):([^:]+)$")


def parse_gap(text: str) -> Gap:
    """A :class:`Gap` from ``"PART:START:END"`` (seconds); an error names what is wrong."""
    m = _GAP.match(str(text).strip())
    if not m:
        raise InvalidValueError(f"gap {text!r}: expected PART:START:END (a body part, joint or 'all', then two "
                                f"times in seconds), e.g. left_leg:1.0:1.5")
    part, a, b = m.group(1).strip(), m.group(2).strip(), m.group(3).strip()
    try:
        start, end = float(a), float(b)
    except ValueError:
        raise InvalidValueError(f"gap {text!r}: START and END must be numbers of seconds, got {a!r} and {b!r}") from None
    if not (math.isfinite(start) and math.isfinite(end)):
        raise InvalidValueError(f"gap {text!r}: START and END must be finite")
    if start < 0:
        raise InvalidValueError(f"gap {text!r}: starts before the take (START {start:g} s < 0)")
    if not end > start:
        raise InvalidValueError(f"gap {text!r}: END must be after START")
    return Gap(part, start, end)


def _joint(name: str) -> str:
    return name.rsplit("_", 1)[0] if "_" in name else name


def gap_channels(channel_names: Sequence[str], part: str) -> list[int]:
    """Column indices of ``part``'s channels: ``"all"``, a body part of :data:`BODY_PARTS` or a joint
    (``"<joint>_<dof>"`` channels); :class:`~posehmm.errors.InvalidValueError` listing the choices otherwise."""
    names = list(channel_names)
    if part == "all":
        return list(range(len(names)))
    if part in BODY_PARTS:
        groups = body_part_channels(names)
        idx = [names.index(n) for n in groups.get(part, [])]
        if not idx:
            have = [p for p in BODY_PARTS if groups.get(p)]
            raise InvalidValueError(f"the skeleton has no {part} channels (body parts with channels: "
                                    f"{', '.join(have)})")
        return idx
    idx = [i for i, n in enumerate(names) if _joint(n) == part]
    if not idx:
        joints = list(dict.fromkeys(_joint(n) for n in names))
        raise InvalidValueError(f"the skeleton has no joint or body part {part!r}; expected 'all', a body part "
                                f"({', '.join(BODY_PARTS)}) or a joint with channels ({', '.join(joints[:40])}"
                                f"{' ...' if len(joints) > 40 else ''})")
    return idx


def gap_frames(gap: Gap, num_frames: int, frame_rate: float, source: str | None = None) -> slice:
    """The frames of ``gap`` in a take of ``num_frames`` at ``frame_rate``; an error when it lies
    outside the take (an ``end`` up to the take's end, ``num_frames / frame_rate``, touches the end)."""
    duration = num_frames / frame_rate
    where = f"{source}: " if source else ""
    eps = 1e-9 * max(1.0, duration)
    if gap.start >= duration - eps:
        raise InvalidValueError(f"{where}gap {gap} starts at or after the end of the take ({duration:.6g} s, "
                                f"{num_frames} frames at {frame_rate:g} fps)")
    if gap.end > duration + 0.5 / frame_rate:
        raise InvalidValueError(f"{where}gap {gap} ends after the take ({duration:.6g} s, {num_frames} frames at "
                                f"{frame_rate:g} fps)")
    first = int(math.ceil(gap.start * frame_rate - 1e-9))
    last = int(math.ceil(gap.end * frame_rate - 1e-9))
    if first >= num_frames:
        raise InvalidValueError(f"{where}gap {gap} starts after the last frame ({(num_frames - 1) / frame_rate:.6g} s, "
                                f"{num_frames} frames at {frame_rate:g} fps)")
    first, last = max(0, first), min(num_frames, max(last, first + 1))
    return slice(first, last)


def missing_mask(motion: Motion, gaps: Sequence[Gap] = ()) -> np.ndarray:
    """``(T, C)`` bool: True where the motion's value is NaN or inside one of ``gaps`` (which may overlap)."""
    x = np.asarray(motion.channels, np.float64)
    miss = np.isnan(x)
    for g in gaps:
        rows = gap_frames(g, motion.num_frames, motion.frame_rate, motion.source)
        try:
            cols = gap_channels(motion.channel_names, g.part)
        except InvalidValueError as exc:
            raise InvalidValueError(f"gap {g}: {exc}") from None
        miss[rows, cols] = True
    return miss


def gap_runs(missing_column: np.ndarray) -> list[tuple[int, int]]:
    """``[(first, stop)]`` of every run of True in a ``(T,)`` bool column."""
    m = np.concatenate([[False], np.asarray(missing_column, bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def _check_fillable(motion: Motion, missing: np.ndarray) -> None:
    if missing.shape != motion.channels.shape:
        raise ShapeError(f"missing mask has shape {missing.shape}, the motion's channels {motion.channels.shape}")
    if motion.num_frames < 2:
        raise InvalidValueError(f"{motion.source or 'motion'}: a take of {motion.num_frames} frame(s) has nothing "
                                f"to fill from")
    if missing.all():
        raise InvalidValueError(f"{motion.source or 'motion'}: every frame is missing (the gaps and NaN values "
                                f"cover the whole take); there is nothing to fill from")
    x = np.asarray(motion.channels)
    if np.isinf(x[~missing]).any():
        raise InvalidValueError(f"{motion.source or 'motion'}: infinite values are not motion")


def _turns(out: np.ndarray, original: np.ndarray, missing: np.ndarray, euler: np.ndarray) -> np.ndarray:
    """Filled Euler entries made continuous within each missing run and moved by whole turns (360
    degrees) so that the run continues from the observed frame before it (after it, for a run at
    the start of the take): the take's own wrapping convention."""
    out = out.copy()
    t_len = out.shape[0]
    for c in np.flatnonzero(euler & missing.any(axis=0)):
        for a, b in gap_runs(missing[:, c]):
            seg = np.unwrap(out[a:b, c], period=360.0)
            if a > 0:
                ref, near = original[a - 1, c], seg[0]
            elif b < t_len:
                ref, near = original[b, c], seg[-1]
            else:
                out[a:b, c] = seg
                continue
            out[a:b, c] = seg + 360.0 * np.round((ref - near) / 360.0)
    return out


def interpolate(channels, missing, method: str = "spline", *, euler=None, default=None,
                channel_names: Sequence[str] | None = None) -> np.ndarray:
    """``(T, C)`` channels with the ``missing`` entries filled by per-channel interpolation in time.

    Args:
        channels: ``(T, C)`` values (missing entries may hold anything, NaN included).
        missing: ``(T, C)`` bool.
        method: ``"linear"`` or ``"spline"`` (cubic, not-a-knot; linear through two observed frames).
        euler: ``(C,)`` bool, the Euler-angle channels (degrees): interpolated unwrapped, each filled
            run then put on the turn of the observed frame before it.
        default: ``(C,)`` values for a channel with no observed frame (else an error naming it).
        channel_names: for the error message.

    Past the first and last observed frame of a channel, its nearest observed value is held.
    Observed entries come back unchanged.
    """
    from scipy.interpolate import CubicSpline

    if method not in ("linear", "spline"):
        raise InvalidValueError(f"interpolation method must be 'linear' or 'spline', got {method!r}")
    x = np.array(channels, dtype=np.float64)
    miss = np.asarray(missing, bool)
    if miss.shape != x.shape:
        raise ShapeError(f"missing mask has shape {miss.shape}, channels {x.shape}")
    t_all = np.arange(x.shape[0], dtype=np.float64)
    euler = np.zeros(x.shape[1], bool) if euler is None else np.asarray(euler, bool)
    out = x.copy()
    for c in np.flatnonzero(miss.any(axis=0)):
        obs = ~miss[:, c]
        if not obs.any():
            if default is None:
                name = channel_names[c] if channel_names is not None else f"column {c}"
                raise InvalidValueError(f"channel {name} is missing in every frame; nothing to interpolate from")
            out[:, c] = default[c]
            continue
        t, y = t_all[obs], x[obs, c]
        if euler[c]:
            y = np.unwrap(y, period=360.0)
        q = t_all[~obs]
        if method == "linear" or t.size < 3:
            v = np.interp(q, t, y)
        else:
            v = CubicSpline(t, y, bc_type="not-a-knot", extrapolate=False)(q)
            v = np.where(q < t[0], y[0], np.where(q > t[-1], y[-1], v))
        out[~obs, c] = v
    return _turns(out, x, miss, euler)


class FillResult(NamedTuple):
    """What :func:`fill` returns.

    Attributes:
        motion: the take with its missing entries filled (same channels, rate and skeleton; observed
            entries exactly as given).
        missing: ``(T, C)`` bool, the entries that were filled.
        method: the method used.
        std: ``(T, C)`` posterior standard deviation of the filled entries in channel units (method
            ``model`` with a model that has one; 0 where observed or interpolated), else None.
        interpolated: names of the channels whose missing entries were filled by spline although the
            method was ``model`` (the heading and the channels the model does not carry).
        draws: ``K`` posterior draws of the filled take (:class:`Motion` each; ``draws > 0``).
        model_rate: the model's frame rate (``model``), else None.
    """

    motion: Motion
    missing: np.ndarray
    method: str
    std: np.ndarray | None
    interpolated: tuple[str, ...]
    draws: list
    model_rate: float | None


def fill(motion: Motion, missing, *, method: str = "model", model=None, pipeline=None, draws: int = 0,
         key=0, blend: float | None = None, gaps: Sequence[Gap] | None = None, std: bool = True) -> FillResult:
    """Fill the ``missing`` entries of ``motion`` (see the module docstring).

    Args:
        motion: the take (NaN allowed where missing).
        missing: ``(T, C)`` bool, or None for :func:`missing_mask` of ``gaps``.
        method: one of :data:`METHODS`.
        model, pipeline: for ``"model"``: a fitted model (``reconstruct``; e.g. ``posehmm.models.io.load``) and
            its :class:`~posehmm.data.preprocess.Pipeline` (default: the one the model file stores).
        draws: ``K`` posterior draws of the filled take besides the fill (models with ``reconstruct_draws``).
        key: PRNG key or int seed of the draws.
        blend: gaps of at most this many seconds keep the spline (default :data:`DEFAULT_BLEND`).
        gaps: the gaps (when ``missing`` is None).
        std: return the posterior standard deviation (``model``; False: ``FillResult.std`` is None).
    """
    if method not in METHODS:
        raise InvalidValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    miss = missing_mask(motion, gaps or ()) if missing is None else np.asarray(missing, bool)
    if miss.shape == motion.channels.shape:
        miss = miss | np.isnan(np.asarray(motion.channels, np.float64))       # NaN is missing, marked or not
    if isinstance(draws, bool) or int(draws) != draws or draws < 0:
        raise InvalidValueError(f"draws must be a whole number >= 0, got {draws!r}")
    if motion.meta.get("angle_unit", "deg") != "deg":
        raise InvalidValueError(f"{motion.source or 'motion'}: fill works on angles in degrees; this take's are in "
                                f"{motion.meta.get('angle_unit')}")
    _check_fillable(motion, miss)
    euler = euler_mask(motion.channel_names)
    x = np.asarray(motion.channels, np.float64)
    if method in ("linear", "spline"):
        if draws:
            raise InvalidValueError(f"draws need a model; method {method!r} interpolates")
        out = interpolate(x, miss, method, euler=euler, channel_names=motion.channel_names)
        return FillResult(_filled(motion, out, miss), miss, method, None, (), [], None)
    if model is None:
        raise InvalidValueError("method 'model' needs a model (and its preprocessing pipeline)")
    if pipeline is None:
        from .data.preprocess import Pipeline

        if not getattr(model, "preprocessing", None):
            raise InvalidValueError("the model stores no preprocessing pipeline; pass pipeline=")
        pipeline = Pipeline.from_dict(model.preprocessing, where="model")
    return _model_fill(motion, miss, model, pipeline, int(draws), key,
                       DEFAULT_BLEND if blend is None else float(blend), std)


def _filled(motion: Motion, out: np.ndarray, miss: np.ndarray) -> Motion:
    x = np.asarray(motion.channels, np.float64)
    meta = {k: v for k, v in motion.meta.items() if k != "missing"}
    return motion.with_channels(np.where(miss, out, x), meta={**meta, "filled": int(miss.sum())})


def _model_frames(motion: Motion, pipeline) -> int:
    """``k``: file frames per model frame (an error unless the file's rate is a whole multiple of the model's)."""
    ratio = motion.frame_rate / pipeline.frame_rate
    k = int(round(ratio))
    if k < 1 or abs(ratio - k) > 1e-4 * ratio:
        raise InvalidValueError(f"{motion.source or 'motion'}: its frame rate {motion.frame_rate:g} fps is not a "
                                f"whole multiple of the model's {pipeline.frame_rate:g} fps")
    return k


def _check_channels(motion: Motion, pipeline) -> None:
    have, want = set(motion.channel_names), set(pipeline.channel_names)
    if have != want:
        lacks = [n for n in pipeline.channel_names if n not in have]
        extra = [n for n in motion.channel_names if n not in want]
        parts = ([f"lacks {', '.join(lacks[:6])}{' ...' if len(lacks) > 6 else ''}"] if lacks else []) + \
                ([f"has channels the model never saw: {', '.join(extra[:6])}{' ...' if len(extra) > 6 else ''}"]
                 if extra else [])
        raise ShapeError(f"{motion.source or 'motion'}: the model was trained on a skeleton with other channels; "
                         f"the file {'; '.join(parts)}")
    if pipeline.config.velocity:
        raise InvalidValueError("fill needs a model without the pipeline's velocity features (fit with --deltas "
                                "instead of --velocity)")


def _model_fill(motion: Motion, miss: np.ndarray, model, pipeline, num_draws: int, key, blend: float,
                want_std: bool) -> FillResult:
    from .data.heading import ROOT_CHANNELS, remove_heading, restore_heading

    _check_channels(motion, pipeline)
    k = _model_frames(motion, pipeline)
    names = pipeline.channel_names
    order = [motion.channel_names.index(n) for n in names]          # pipeline column -> motion column
    x = np.asarray(motion.channels, np.float64)[:, order]
    m = miss[:, order]
    euler = euler_mask(names)
    default = np.where(np.isfinite(pipeline.fill), pipeline.fill, 0.0)
    pre = interpolate(x, m, "spline", euler=euler, default=default, channel_names=names)   # complete
    # Step 2: prepare at the file's rate; the root's rotations mix under heading removal.
    head = None
    if pipeline.heading:
        prep, head = remove_heading(pre, names)
        root_rot = [names.index(n) for n in ROOT_CHANNELS[3:]]
        m_prep = m.copy()
        m_prep[:, root_rot] = m[:, root_rot].any(axis=1, keepdims=True)
    else:
        prep, m_prep = pre.copy(), m
    shift = np.zeros(len(names))
    if pipeline.config.unwrap and euler.any():
        unwrapped = prep.copy()
        unwrapped[:, euler] = np.unwrap(prep[:, euler], period=360.0, axis=0)
        centre = pipeline.angle_center
        shift[euler] = 360.0 * np.round((unwrapped[:, euler].mean(axis=0) - centre[euler]) / 360.0)
        prep = unwrapped - shift
    kept = pipeline.kept
    z = pipeline.scale_frames(prep)                                  # (T, D) at the file's rate
    oz = ~m_prep[:, kept]
    rows = np.arange(0, x.shape[0], k)
    zm, om = z[rows], oz[rows]
    std_m, draws_m = None, []
    if (~om).any():
        zin = np.where(om, zm, 0.0)
        if callable(getattr(model, "reconstruct_posterior", None)):       # the HMM family: one adaptation
            if num_draws and not callable(getattr(model, "reconstruct_draws", None)):
                raise InvalidValueError(f"a {model.kind} model has no posterior to draw from")
            rec, std_m, draws_m = model.reconstruct_posterior(zin, om, num_draws=num_draws, key=key)
            std_m = std_m if want_std else None
        else:
            if num_draws:
                raise InvalidValueError(f"a {model.kind} model has no posterior to draw from; --draws needs hmm, "
                                        f"hhmm-m or hhmm-a")
            rec = model.reconstruct(zin, om)
        rec = np.asarray(rec, np.float64)
        std_m = None if std_m is None else np.asarray(std_m, np.float64)
        draws_m = [np.asarray(d, np.float64) for d in draws_m]
    else:                   # every missing entry lies between model frames: the ramp alone fills them
        rec = zm
        if want_std and callable(getattr(model, "reconstruct_std", None)):
            std_m = np.zeros_like(zm)
        if num_draws:
            draws_m = [zm] * num_draws

    t_all = np.arange(x.shape[0], dtype=np.float64)

    def upsample(zmodel):
        """Model-rate values at the missing model frames -> every missing file frame (:func:`_upsample`)."""
        return _upsample(z, oz, rows, om, zmodel)

    def back(zf):
        """Model space at the file's rate -> the motion's channels, observed entries as given."""
        out = prep.copy()
        out[:, kept] = np.where(oz, prep[:, kept], zf * pipeline.scale + pipeline.mean)
        out = out + shift
        if head is not None:
            out = restore_heading(out, names, head)
        full = np.empty_like(x)
        full[:, order] = out
        if head is not None:
            full = _root_branch(full, np.asarray(motion.channels, np.float64), miss,
                                [motion.channel_names.index(n) for n in ROOT_CHANNELS[3:]])
        if blend > 0:
            full = _blend(full, pre_motion, miss, blend * motion.frame_rate)
        full = _turns(np.where(miss, full, np.asarray(motion.channels, np.float64)),
                      np.asarray(motion.channels, np.float64), miss, euler_mask(motion.channel_names))
        return full

    pre_motion = np.empty_like(x)
    pre_motion[:, order] = pre
    filled = back(upsample(rec))
    std = None
    if std_m is not None:
        s_kept = np.zeros_like(z)
        for d in range(z.shape[1]):
            s_kept[:, d] = np.interp(t_all, rows.astype(np.float64), std_m[:, d])
        s_kept = np.where(oz, 0.0, s_kept) * pipeline.scale
        s = np.zeros((x.shape[0], len(names)))
        s[:, kept] = s_kept
        std = np.zeros_like(x)
        std[:, order] = s
        std = np.where(miss, std, 0.0)
    modelled = np.zeros(len(names), bool)
    modelled[kept] = True
    if head is not None:
        for n in ("root_tx", "root_tz"):
            modelled[names.index(n)] = False
    spline_only = [n for i, n in enumerate(names) if not modelled[i] and m[:, i].any()]
    if head is not None and m[:, [names.index(n) for n in ROOT_CHANNELS[3:]]].any():
        spline_only.append("heading (root yaw)")
    draws = [_filled(motion, back(upsample(dm)), miss) for dm in draws_m]
    return FillResult(_filled(motion, filled, miss), miss, "model", std, tuple(spline_only), draws,
                      float(pipeline.frame_rate))


def _upsample(z, oz, rows, om, zmodel):
    """``(T, D)`` model space at the file's rate with the missing entries (``~oz``) filled: the model-rate
    trajectory (``z[rows]`` where observed, ``zmodel`` where imputed) by cubic spline through every model
    frame, plus the residual ``z - spline`` of the observed file frame on each side of a missing run,
    ramped linearly across it, so the run starts and ends on the observed frames next to it."""
    from scipy.interpolate import CubicSpline

    t_len = z.shape[0]
    t_all = np.arange(t_len, dtype=np.float64)
    zf = z.copy()
    traj = np.where(om, z[rows], zmodel)
    for d in np.flatnonzero((~oz).any(axis=0)):
        u = CubicSpline(rows.astype(np.float64), traj[:, d], bc_type="not-a-knot", extrapolate=True)(t_all) \
            if rows.size >= 3 else np.interp(t_all, rows, traj[:, d])
        for a, b in gap_runs(~oz[:, d]):
            ea = z[a - 1, d] - u[a - 1] if a > 0 else None
            eb = z[b, d] - u[b] if b < t_len else None
            ea = eb if ea is None else ea
            eb = ea if eb is None else eb
            ea = 0.0 if ea is None else ea
            eb = 0.0 if eb is None else eb
            w = (t_all[a:b] - (a - 1)) / (b - a + 1)
            zf[a:b, d] = u[a:b] + (1 - w) * ea + w * eb
    return zf


def _root_branch(out: np.ndarray, original: np.ndarray, miss: np.ndarray, idx: list[int]) -> np.ndarray:
    """The ASF root rotations ``idx`` = ``(rx, ry, rz)`` of the missing frames on the Euler branch that
    continues the take: put back by :func:`~posehmm.data.heading.restore_heading` they come with ``ry`` in
    [-90, 90], while a take may hold the equal rotation ``(rx + 180, 180 - ry, rz + 180)`` (a turn past
    ``|ry| = 90``: boxing's 13_17). Frame by frame from the observed frame before each run (after it, for a
    run at the start), each takes whichever of the two triples, moved by whole turns, is nearer the last."""
    out = out.copy()
    t_len = out.shape[0]
    rows = miss[:, idx].any(axis=1)
    for a, b in gap_runs(rows):
        ref = a - 1 if a > 0 else b if b < t_len else None
        if ref is None:
            continue
        prev = original[ref, idx].copy()
        for t in (range(a, b) if ref < a else range(b - 1, a - 1, -1)):
            r = out[t, idx]
            best = None
            for c in (r, np.array([r[0] + 180.0, 180.0 - r[1], r[2] + 180.0])):
                c = c + 360.0 * np.round((prev - c) / 360.0)
                if best is None or np.abs(c - prev).sum() < np.abs(best - prev).sum():
                    best = c
            cols = [i for i, k in zip(idx, miss[t, idx]) if k]
            out[t, cols] = best[[j for j, k in enumerate(miss[t, idx]) if k]]
            prev = best
    return out


def _blend(full: np.ndarray, spline: np.ndarray, miss: np.ndarray, max_frames: float) -> np.ndarray:
    """``full`` with every missing run of at most ``max_frames`` frames taken from ``spline`` instead."""
    out = full.copy()
    for c in np.flatnonzero(miss.any(axis=0)):
        for a, b in gap_runs(miss[:, c]):
            if b - a <= max_frames:
                out[a:b, c] = spline[a:b, c]
    return out
