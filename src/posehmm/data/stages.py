"""The frame-level steps of :class:`posehmm.data.preprocess.Pipeline`, as functions of arrays.

Steps 1-4 of the pipeline (reorder, heading, unwrap, centre and downsample) and the helpers of
its windowing (:func:`resample`), so that fitting and transforming share one implementation.
NumPy only.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ..errors import InvalidValueError, ShapeError
from .heading import remove_heading
from .motion import Motion, describe_out_of_bound, first_out_of_bound

__all__ = ["is_euler_channel", "is_rotation_channel", "euler_mask", "align_channels", "prepare_frames",
           "circular_centre", "centre_and_downsample", "downsample_factor", "resample", "FRAME_RATE_RTOL",
           "same_frame_rate", "format_rates"]

FRAME_RATE_RTOL = 1e-4
"""Relative tolerance under which two frame rates are the same rate.

Files store rates with few digits: a BVH ``Frame Time: 0.00833333`` is 120.000048 fps, an AMC
(no rate in the file) 120 fps. Rates within a relative 1e-4 (0.012 fps at 120 fps: 1.2 frames
of drift in 10,000 frames, about 83 s) are treated as equal, and the first motion's rate is used
for all: frames are taken as they are, without resampling. The same tolerance decides whether a
downsampling ratio is a whole number.
"""


def same_frame_rate(a: float, b: float) -> bool:
    """Whether frame rates ``a`` and ``b`` agree within :data:`FRAME_RATE_RTOL` (relative)."""
    a, b = float(a), float(b)
    return abs(a - b) <= FRAME_RATE_RTOL * max(abs(a), abs(b))


def format_rates(*rates: float) -> list[str]:
    """``rates`` as text with the fewest significant digits (at least 6) that tell unequal ones apart
    (``120`` and ``120.000048``, where ``{:g}`` would print 120 twice)."""
    values = [float(r) for r in rates]
    for digits in range(6, 18):
        texts = [f"{v:.{digits}g}" for v in values]
        if all((texts[i] == texts[j]) == (values[i] == values[j])
               for i in range(len(values)) for j in range(i + 1, len(values))):
            return texts
    return [repr(v) for v in values]


def is_euler_channel(name: str) -> bool:
    """True for Euler-angle channels in degrees: ``*_rx``/``*_ry``/``*_rz`` or ``*rotation``."""
    low = name.lower()
    return low.endswith(("_rx", "_ry", "_rz")) or low.endswith("rotation")


def is_rotation_channel(name: str) -> bool:
    """True for rotation channels: Euler angles (:func:`is_euler_channel`) or exp-map ``*_ex``/``*_ey``/``*_ez``."""
    return is_euler_channel(name) or name.lower().endswith(("_ex", "_ey", "_ez"))


def euler_mask(channel_names: Sequence[str]) -> np.ndarray:
    """``(C,)`` bool: which channels are Euler angles (:func:`is_euler_channel`)."""
    return np.array([is_euler_channel(n) for n in channel_names], dtype=bool)


def align_channels(motion: Motion, channel_names: Sequence[str], source_fps: float) -> np.ndarray:
    """Step 1: the motion's ``(T, C)`` channels in the order of ``channel_names``, as a float64 copy.

    Raises:
        ShapeError: a channel of ``channel_names`` is missing from the motion.
        InvalidValueError: another frame rate than ``source_fps`` (beyond :data:`FRAME_RATE_RTOL`), no
            frames, a non-finite value, or a magnitude above :data:`~posehmm.data.motion.MAX_ABS_VALUE`.
    """
    names = tuple(motion.channel_names)
    channel_names = tuple(channel_names)
    x = motion.channels
    if names != channel_names:
        missing = [n for n in channel_names if n not in names]
        if missing:
            raise ShapeError(f"{motion.source or 'motion'}: channels the preprocessing expects are missing: "
                             f"{', '.join(missing[:8])}{' ...' if len(missing) > 8 else ''} ({len(missing)} of "
                             f"{len(channel_names)})")
        x = x[:, [names.index(n) for n in channel_names]]
    if not same_frame_rate(motion.frame_rate, source_fps):
        have, fitted = format_rates(motion.frame_rate, source_fps)
        raise InvalidValueError(f"{motion.source or 'motion'}: frame rate {have} fps, but the preprocessing was "
                                f"fitted at {fitted} fps")
    if x.shape[0] == 0:
        raise InvalidValueError(f"{motion.source or 'motion'}: motion has no frames")
    if not np.all(np.isfinite(x)):
        bad = np.argwhere(~np.isfinite(x))[0]
        raise InvalidValueError(f"{motion.source or 'motion'}: non-finite value at frame {bad[0] + 1}, channel "
                                f"{channel_names[bad[1]]}")
    bad = first_out_of_bound(x)
    if bad is not None:
        raise InvalidValueError(f"{motion.source or 'motion'}: "
                                f"{describe_out_of_bound(channel_names[bad[1]], f'frame {bad[0] + 1}', x[bad])}")
    return np.array(x, dtype=np.float64)


def prepare_frames(motion: Motion, channel_names: Sequence[str], source_fps: float, *, heading: bool,
                   unwrap: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """Steps 1-3 at the full frame rate: reorder, remove the heading, unwrap Euler channels.

    Returns:
        ``(x (T, C), heading)``: ``heading`` is the removed ``(T, 3)`` track of
        :func:`~posehmm.data.heading.remove_heading`, or None when ``heading`` is off.
    """
    x = align_channels(motion, channel_names, source_fps)
    track = None
    if heading:
        x, track = remove_heading(x, channel_names)
    euler = euler_mask(channel_names)
    if unwrap and euler.any():
        x[:, euler] = np.unwrap(x[:, euler], period=360.0, axis=0)
    return x, track


def circular_centre(angles: np.ndarray) -> np.ndarray:
    """``(C,)`` circular mean in degrees of each column of ``(T, C)`` angles in degrees."""
    rad = np.deg2rad(angles)
    return np.rad2deg(np.arctan2(np.sin(rad).mean(0), np.cos(rad).mean(0)))


def centre_and_downsample(x: np.ndarray, mask: np.ndarray, centre: np.ndarray, factor: int) -> np.ndarray:
    """Steps 3-4: shift each channel of ``mask`` by a multiple of 360 so that its mean lies within
    180 of its ``centre`` (``(C,)`` degrees), then keep every ``factor``-th frame."""
    if mask.any():
        shift = 360.0 * np.round((x[:, mask].mean(axis=0) - centre[mask]) / 360.0)
        x = x.copy()
        x[:, mask] -= shift
    return x[::factor]


def downsample_factor(fps: float, target: float | None, source: str | None) -> int:
    """The integer factor from ``fps`` down to ``target`` fps (1 when ``target`` is None or not lower).

    Raises:
        InvalidValueError: the ratio is not an integer (``source`` names the motion in the message).
    """
    if target is None or fps <= target * (1 + FRAME_RATE_RTOL):
        return 1
    ratio = fps / target
    k = int(round(ratio))
    if abs(ratio - k) > FRAME_RATE_RTOL * ratio:
        low, high = max(1, math.floor(ratio)), math.ceil(ratio)
        fps_text, target_text = format_rates(fps, target)
        raise InvalidValueError(f"{source or 'motion'}: cannot downsample {fps_text} fps to {target_text} fps by "
                                f"an integer factor (ratio {ratio:.4g}); choose a target rate of {fps_text}/k fps "
                                f"(posehmm fit --fps), e.g. {fps / high:.6g} or {fps / low:.6g}")
    return k


def resample(x: np.ndarray, length: int) -> np.ndarray:
    """Linear resampling of ``(T, D)`` to ``(length, D)`` (end points kept)."""
    t_old = np.linspace(0.0, 1.0, x.shape[0])
    t_new = np.linspace(0.0, 1.0, length)
    return np.stack([np.interp(t_new, t_old, x[:, d]) for d in range(x.shape[1])], axis=1)
