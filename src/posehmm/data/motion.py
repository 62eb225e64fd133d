"""The one value every mocap reader returns."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np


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
