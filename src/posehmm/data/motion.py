"""The one value every mocap reader returns, and the bound on the values a reader accepts."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from ..errors import DataFormatError, InvalidValueError

__all__ = ["Motion", "MAX_ABS_VALUE", "FRAME_RATE_RANGE", "first_out_of_bound", "describe_out_of_bound",
           "check_channel_bound", "bound_text", "frame_rate_in_range", "checked_frame_rate"]

MAX_ABS_VALUE = 1e6
"""Largest magnitude of a channel value that the motion readers (and :class:`~posehmm.data.preprocess.Pipeline`)
accept, for every channel kind in its file unit:

* translations: ASF length units (CMU: 1/0.05644 = 17.7 per metre, so 1e6 is some 56 km), BVH
  file units (cm or inches: 10 km or more) and MHAD marker positions (mm: 1 km);
* Euler angles in degrees (1e6 is about 2,800 turns, even unwrapped) and exponential maps or
  Euler angles in radians.

No real capture comes near it. The largest magnitudes in the real data of this project
(``shared/data``: every AMC, BVH, exp-map and MHAD file) are 1,961 mm (MHAD, a marker's y),
1,070 degrees (AMC ``root_rx`` of CMU 13_17, a root orientation past ±180), 276 (BVH
``root_tz``), 52 (AMC ``root_tz``) and 2.35 radians (exp-map): a margin of more than 500x. A
larger finite value (1e308, say) is a corrupt file, and would overflow to inf or NaN in squares
and sums downstream; the readers refuse it with a :class:`~posehmm.errors.DataFormatError` naming
the file, channel, frame and line.
"""


FRAME_RATE_RANGE = (1e-2, 1e6)
"""Frame rates (frames per second) that the readers accept, from a file or given by the caller.

Capture rates are 30 to a few thousand fps (CMU 120, Berkeley MHAD 480); 0.01 fps is a frame
every 100 s, 1e6 fps a microsecond. A rate outside comes from a corrupt ``Frame Time`` or
timestamp (a 1e308 timestamp gives 1e-305 fps) and would overflow durations and frame times
downstream.
"""


def frame_rate_in_range(rate: float) -> bool:
    """Whether ``rate`` is a number within :data:`FRAME_RATE_RANGE`."""
    try:
        r = float(rate)
    except (TypeError, ValueError, OverflowError):
        return False
    return FRAME_RATE_RANGE[0] <= r <= FRAME_RATE_RANGE[1]


def checked_frame_rate(rate) -> float:
    """``float(rate)`` when it is within :data:`FRAME_RATE_RANGE`, else :class:`~posehmm.errors.InvalidValueError`
    (for a rate a caller gives: a reader's ``frame_rate``, ``posehmm data info --fps``)."""
    if not frame_rate_in_range(rate):
        raise InvalidValueError(f"the frame rate given (--fps, frame_rate) must be a number of frames per second "
                                f"from {FRAME_RATE_RANGE[0]:g} to {FRAME_RATE_RANGE[1]:g}, got {rate}")
    return float(rate)


def first_out_of_bound(channels: np.ndarray) -> tuple[int, int] | None:
    """``(frame, channel)`` 0-based indices of the first value of ``(T, C)`` channels (frame by
    frame, in channel order) whose magnitude exceeds :data:`MAX_ABS_VALUE`; None when all are within."""
    x = np.asarray(channels)
    if x.size == 0:
        return None
    with np.errstate(invalid="ignore"):
        big = np.abs(x) > MAX_ABS_VALUE      # NaN is not this check's business (nor does it hide a big value)
    if not big.any():
        return None
    t, c = np.argwhere(big)[0]
    return int(t), int(c)


def describe_out_of_bound(name: str, where: str, value: float) -> str:
    """The error text ``"channel <name>, <where>: value <v> is outside ±1e6; ..."``."""
    return f"channel {name}, {where}: value {value:.6g} is outside ±{bound_text()}; not a motion-capture value"


def check_channel_bound(channels: np.ndarray, channel_names, source: str,
                        locate: Callable[[int], tuple[str, int | None]]) -> None:
    """Raise :class:`~posehmm.errors.DataFormatError` when a value of a file's ``(T, C)`` channels
    exceeds :data:`MAX_ABS_VALUE` in magnitude.

    Args:
        channels: the values read, one row per frame of the file.
        channel_names: ``C`` names.
        source: the file (the message starts with it).
        locate: ``locate(row, column)`` -> ``(what, line)``: the frame as the file counts it
            (``"frame 12"``) and its 1-based line in the file, or None when unknown.
    """
    bad = first_out_of_bound(channels)
    if bad is None:
        return
    t, c = bad
    what, line = locate(t, c)
    where = source if line is None else f"{source}:{line}"
    raise DataFormatError(f"{where}: {describe_out_of_bound(channel_names[c], what, float(channels[t, c]))}")


def bound_text() -> str:
    """:data:`MAX_ABS_VALUE` as ``"1e6"``."""
    return f"{MAX_ABS_VALUE:.0e}".replace("e+0", "e").replace("e+", "e")


@dataclass(frozen=True)
class Motion:
    """A motion clip as channels over time.

    Attributes:
        channels: ``(T, C)`` float64 values, one column per degree of freedom (degrees for
            Euler angles, radians for exponential maps, file units for translations, mm for
            markers).
        channel_names: ``C`` names ``"<joint>_<dof>"``, e.g. ``"root_tx"``, ``"lfemur_rx"``,
            ``"marker07_y"``.
        frame_rate: frames per second.
        skeleton: the skeleton (``posehmm.data.skeleton``) when the format has one, else None.
        source: path the clip was read from (None for generated motion).
        meta: free-form extra information (format, units, labels, ...).
    """

    channels: np.ndarray
    channel_names: tuple[str, ...]
    frame_rate: float
    skeleton: Any = None
    source: str | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        ch = np.asarray(self.channels, dtype=np.float64)
        if ch.ndim != 2:
            raise ValueError(f"Motion.channels must be 2-D (T, C), got shape {ch.shape}")
        if ch.shape[1] != len(self.channel_names):
            raise ValueError(f"Motion has {ch.shape[1]} channel columns but {len(self.channel_names)} channel names")
        object.__setattr__(self, "channels", ch)
        object.__setattr__(self, "channel_names", tuple(self.channel_names))

    @property
    def num_frames(self) -> int:
        return self.channels.shape[0]

    @property
    def num_channels(self) -> int:
        return self.channels.shape[1]

    @property
    def duration(self) -> float:
        """Seconds covered by the clip."""
        return self.num_frames / self.frame_rate

    def channel_index(self, name: str) -> int:
        try:
            return self.channel_names.index(name)
        except ValueError:
            raise KeyError(f"no channel {name!r} in motion from {self.source}") from None

    def with_channels(self, channels: np.ndarray, channel_names=None, **changes) -> "Motion":
        """A copy with new channel values (and optionally names or other fields)."""
        return replace(self, channels=channels,
                       channel_names=self.channel_names if channel_names is None else channel_names, **changes)

    def resampled(self, frame_rate: float) -> "Motion":
        """The clip at another frame rate, linearly interpolated in time over the same duration
        (``round(T * frame_rate / self.frame_rate)`` frames; the last value held past the end).

        Interpolate continuous channels: unwrapped angles, not angles wrapped into [-180, 180).
        """
        if not float(frame_rate) > 0:
            raise ValueError(f"frame_rate must be > 0, got {frame_rate}")
        n = max(1, int(round(self.num_frames * float(frame_rate) / self.frame_rate)))
        t_old = np.arange(self.num_frames) / self.frame_rate
        t_new = np.arange(n) / float(frame_rate)
        x = np.stack([np.interp(t_new, t_old, self.channels[:, c]) for c in range(self.num_channels)], axis=1)
        return self.with_channels(x.reshape(n, self.num_channels), frame_rate=float(frame_rate))
