"""Checks of a stored preprocessing record (:meth:`posehmm.data.preprocess.Pipeline.from_dict`).

A model file stores its pipeline as JSON; a hand-edited or corrupt record must fail on load with
one :class:`~posehmm.errors.ModelFileError` line naming the file and the field, not later as an
overflow (``frame_rate = 1e-300``: an allocation of 1e300 frames; ``mean = 1e308``: NaN
log-likelihoods). NumPy only.
"""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np

from ..errors import InvalidValueError, ModelFileError
from .heading import has_asf_root
from .motion import FRAME_RATE_RANGE, MAX_ABS_VALUE
from .stages import FRAME_RATE_RTOL, downsample_factor, euler_mask

__all__ = ["MAX_WINDOW", "MIN_SCALE", "RECORD_FIELDS", "RecordChecker", "checked_config", "checked_record", "show"]

MAX_WINDOW = 100_000
"""Longest ``window`` (and ``stride``) in model-space frames: 55 minutes at 30 fps, as the most frames
``posehmm sample`` draws per sequence. A shorter sequence is resampled to ``window`` frames, so a
larger one would only allocate."""

MIN_SCALE = 1e-100
"""Smallest z-score scale a stored pipeline may hold. ``Pipeline.fit`` gives ``max(std, std_floor)``,
2 degrees or more by default; with ``drop_std = std_floor = 0`` a kept near-constant channel's std
can be as small as float rounding (some 1e-16 of its magnitude), still far above this. With a
scale of at least 1e-100, the z-score of a value within ``±MAX_ABS_VALUE`` stays below 2e106 and its
square finite; a hand-edited 1e-300 would overflow to inf and give NaN log-likelihoods."""


RECORD_FIELDS = ("format", "version", "config", "channel_names", "source_fps", "frame_rate", "heading", "kept",
                 "mean", "scale", "fill", "std", "angle_center", "num_training_frames")
"""The fields :meth:`~posehmm.data.preprocess.Pipeline.to_dict` writes; any other is refused."""
_OPTIONAL_FIELDS = ("num_training_frames",)


def show(value, limit: int = 60) -> str:
    """``repr(value)`` cut to about ``limit`` characters, for one-line messages."""
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _within(v, low: float, high: float) -> bool:
    """Whether ``v`` is a number (not a bool) from ``low`` to ``high`` (a JSON integer too large for a float is not)."""
    if not _is_number(v):
        return False
    try:
        x = float(v)
    except OverflowError:
        return False
    return math.isfinite(x) and low <= x <= high


def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


class RecordChecker:
    """Checks of one stored pipeline record; every failure is one ``ModelFileError`` line naming
    ``where`` and the field."""

    def __init__(self, where: str):
        self.where = where

    def fail(self, name: str, text: str) -> ModelFileError:
        return ModelFileError(f"{self.where}: preprocessing field {name}: {text}")

    def boolean(self, name: str, v) -> bool:
        if not isinstance(v, (bool, np.bool_)):
            raise self.fail(name, f"expected true or false, got {show(v)}")
        return bool(v)

    def number(self, name: str, v, low: float, high: float, what: str = "a number") -> float:
        if not _within(v, low, high):
            raise self.fail(name, f"expected {what} from {low:g} to {high:g}, got {show(v)}")
        return float(v)

    def rate(self, name: str, v) -> float:
        if not _within(v, *FRAME_RATE_RANGE):
            raise self.fail(name, f"expected a frame rate from {FRAME_RATE_RANGE[0]:g} to {FRAME_RATE_RANGE[1]:g} "
                                  f"fps, got {show(v)}")
        return float(v)

    def integer(self, name: str, v, low: int, high: int) -> int:
        if not _is_int(v) or not low <= int(v) <= high:
            raise self.fail(name, f"expected a whole number from {low} to {high}, got {show(v)}")
        return int(v)

    def sequence(self, name: str, v, length: int | None = None, what: str = "a list") -> list:
        if isinstance(v, np.ndarray) and v.ndim == 1:
            v = v.tolist()
        if not isinstance(v, (list, tuple)):
            raise self.fail(name, f"expected {what}, got {show(v)}")
        if length is not None and len(v) != length:
            raise self.fail(name, f"expected {what}, got {len(v)} values (inconsistent)")
        return list(v)

    def numbers(self, name: str, v, length: int, low: float, high: float, what: str) -> np.ndarray:
        values = self.sequence(name, v, length, what)
        for i, x in enumerate(values):
            if not _within(x, low, high):
                raise self.fail(f"{name}[{i}]", f"expected a number from {low:g} to {high:g}, got {show(x)}")
        return np.array(values, dtype=np.float64).reshape(length)


def checked_config(raw, check: RecordChecker, config_type):
    """``config_type(**raw)`` (a :class:`~posehmm.data.preprocess.PreprocessConfig`) after checking the
    type and range of every stored ``config`` field; unknown keys are refused, missing ones default."""
    if not isinstance(raw, dict):
        raise check.fail("config", f"expected an object of PreprocessConfig fields, got {show(raw)}")
    known = [f.name for f in fields(config_type)]
    unknown = sorted(str(k) for k in raw if k not in known)
    if unknown:
        raise check.fail("config", f"unknown keys {', '.join(unknown)} (known: {', '.join(known)})")
    cfg: dict = {}
    for key, v in raw.items():                   # missing keys keep their defaults
        name = f"config.{key}"
        if key == "target_fps":
            cfg[key] = None if v is None else check.rate(name, v)
        elif key == "heading":
            if not (isinstance(v, (bool, np.bool_)) or v == "auto"):
                raise check.fail(name, f"expected true, false or \"auto\", got {show(v)}")
            cfg[key] = v if isinstance(v, str) else bool(v)
        elif key in ("unwrap", "velocity"):
            cfg[key] = check.boolean(name, v)
        elif key in ("drop_std", "std_floor"):
            cfg[key] = check.number(name, v, 0.0, MAX_ABS_VALUE)
        elif key == "drop":
            items = check.sequence(name, v, what="a list of channel names or patterns")
            for i, pat in enumerate(items):
                if not isinstance(pat, str):
                    raise check.fail(f"{name}[{i}]", f"expected a channel name or pattern, got {show(pat)}")
            cfg[key] = tuple(items)
        elif key == "window":
            cfg[key] = None if v is None else check.integer(name, v, 2, MAX_WINDOW)
        elif key == "stride":
            cfg[key] = None if v is None else check.integer(name, v, 1, MAX_WINDOW)
        elif key == "short":
            if v not in ("resample", "drop") or not isinstance(v, str):
                raise check.fail(name, f"expected \"resample\" or \"drop\", got {show(v)}")
            cfg[key] = v
    try:
        return config_type(**cfg)
    except InvalidValueError as exc:             # a combination, e.g. a stride without a window
        raise check.fail("config", str(exc)) from None


def checked_record(obj: dict, check: RecordChecker, config_type) -> dict:
    """The keyword arguments of a :class:`~posehmm.data.preprocess.Pipeline` from a stored record
    (:meth:`~posehmm.data.preprocess.Pipeline.to_dict`), every field checked; ``config_type`` is
    :class:`~posehmm.data.preprocess.PreprocessConfig` (built from the checked ``config`` fields)."""
    unknown = sorted(str(k) for k in obj if k not in RECORD_FIELDS)
    if unknown:
        raise ModelFileError(f"{check.where}: preprocessing record has unknown fields {', '.join(unknown)} "
                             f"(known: {', '.join(RECORD_FIELDS)})")
    missing = [k for k in RECORD_FIELDS if k not in obj and k not in _OPTIONAL_FIELDS]
    if missing:
        raise ModelFileError(f"{check.where}: preprocessing record has no field {', '.join(missing)}")
    config = checked_config(obj["config"], check, config_type)

    names = check.sequence("channel_names", obj["channel_names"], what="a list of channel names")
    for i, n in enumerate(names):
        if not isinstance(n, str):
            raise check.fail(f"channel_names[{i}]", f"expected a channel name, got {show(n)}")
    if not names:
        raise check.fail("channel_names", "expected at least one channel, got none")
    if len(set(names)) != len(names):
        dup = next(n for i, n in enumerate(names) if n in names[:i])
        raise check.fail("channel_names", f"channel {dup!r} is listed twice")
    c = len(names)

    source_fps = check.rate("source_fps", obj["source_fps"])
    frame_rate = check.rate("frame_rate", obj["frame_rate"])
    ratio = source_fps / frame_rate
    k = int(round(ratio))
    if k < 1 or abs(ratio - k) > FRAME_RATE_RTOL * ratio:
        raise check.fail("frame_rate", f"{frame_rate:.6g} fps is not source_fps {source_fps:.6g} fps divided by a "
                                       f"whole number")
    try:
        expected = downsample_factor(source_fps, config.target_fps, None)
    except InvalidValueError:
        expected = None
    if expected != k:
        raise check.fail("frame_rate", f"{frame_rate:.6g} fps is not what config.target_fps "
                                       f"{show(config.target_fps)} gives from source_fps {source_fps:.6g} fps")

    heading = check.boolean("heading", obj["heading"])
    if heading and not has_asf_root(names):
        raise check.fail("heading", "heading removal needs the six root_* channels (root_rx, root_ry, root_rz in "
                                    "this order), which channel_names lack")

    kept = check.sequence("kept", obj["kept"], what="a list of channel indices")
    for i, j in enumerate(kept):
        if not _is_int(j) or not 0 <= int(j) < c:
            raise check.fail(f"kept[{i}]", f"expected a channel index from 0 to {c - 1}, got {show(j)}")
    if not kept:
        raise check.fail("kept", "expected at least one kept channel, got none")
    if any(int(a) >= int(b) for a, b in zip(kept, kept[1:])):
        raise check.fail("kept", "expected increasing channel indices")
    d = len(kept)
    kept_arr = np.array(kept, dtype=np.int64)

    big = MAX_ABS_VALUE
    per_kept, per_channel = f"{d} values, one per kept channel", f"{c} values, one per channel name"
    mean = check.numbers("mean", obj["mean"], d, -big, big, per_kept)
    std = check.numbers("std", obj["std"], c, 0.0, big, per_channel)
    scale = check.numbers("scale", obj["scale"], d, MIN_SCALE, big, per_kept)
    fill = check.numbers("fill", obj["fill"], c, -big, big, per_channel)
    low = np.flatnonzero(scale < std[kept_arr])
    if low.size:
        i = int(low[0])
        raise check.fail(f"scale[{i}]", f"{scale[i]:.6g} is below the std {std[kept_arr[i]]:.6g} of its channel "
                                        f"{names[kept_arr[i]]} (scale = max(std, std_floor))")
    centres = check.sequence("angle_center", obj["angle_center"], c, per_channel)
    euler = euler_mask(names)
    angle_center = np.full(c, np.nan)
    for i, v in enumerate(centres):
        if v is None:
            if config.unwrap and euler[i]:
                raise check.fail(f"angle_center[{i}]", f"expected the centre in degrees of Euler channel {names[i]}, "
                                                       f"got null")
            continue
        angle_center[i] = check.number(f"angle_center[{i}]", v, -180.0, 180.0, "an angle in degrees")

    n = obj.get("num_training_frames", 0)
    num_training_frames = check.integer("num_training_frames", n, 0, 2**53)
    return dict(config=config, channel_names=tuple(names), source_fps=source_fps, frame_rate=frame_rate,
                heading=heading, kept=kept_arr, mean=mean, scale=scale, fill=fill, std=std,
                angle_center=angle_center, num_training_frames=num_training_frames)
