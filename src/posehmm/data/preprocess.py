"""One invertible preprocessing pipeline from mocap channels to model space (NumPy only).

The steps follow method.md §5.2 and the real-data pitfalls of §5.6, in this order:

1. reorder the input channels by name into the layout seen at fit time;
2. heading normalisation (ASF/CMU convention): remove the root yaw and the horizontal root
   translation, so every frame faces the same way at the origin (Taylor's body-centred frame;
   C20 sets the root translation to 0);
3. unwrap Euler-angle channels over time (no jumps across ±180°) and shift each sequence by a
   multiple of 360° so that its mean lies within 180° of the training centre of that channel;
4. downsample by an integer factor to ``target_fps`` (default 120 → 30 fps);
5. drop near-constant channels (training std ``<= drop_std``; degrees for rotation channels,
   converted for radian data, file units for translations and markers) and channels
   named in ``drop``;
6. z-score with the training mean and ``max(std, std_floor)``: the floor keeps channels with a
   tiny training spread (hands, neck: 1–2°) from producing z-scores of 10–30 on another subject;
7. optional windows of ``window`` frames with a ``stride`` (shorter sequences are linearly
   resampled to ``window`` frames, as in C20);
8. optional velocity features: the first differences of the z-scored frames are appended, so
   ``D`` doubles and a window of ``T`` frames gives ``T - 1`` rows.

:meth:`Pipeline.inverse` maps a model-space array back to a :class:`~posehmm.data.motion.Motion`
in the original channel layout (dropped channels at their training mean; heading and horizontal
translation at zero unless the removed heading track is passed back in). The fitted pipeline is
plain JSON (:meth:`Pipeline.to_json`), stored with every model.

Steps 1-4 are functions of arrays in :mod:`posehmm.data.stages`, the heading of step 2 is
:mod:`posehmm.data.heading`; the names of both that users need are importable from here too.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from fnmatch import fnmatchcase
from typing import Sequence

import numpy as np

from ..errors import InvalidValueError, ModelFileError, ShapeError
from .body_parts import BODY_PARTS, channel_body_parts
from .heading import euler_asf_to_matrix, has_asf_root, matrix_to_euler_asf, remove_heading, restore_heading
from .motion import FRAME_RATE_RANGE, MAX_ABS_VALUE, Motion, bound_text, frame_rate_in_range
from .pipeline_record import MAX_WINDOW, RecordChecker, checked_record, show
from .stages import (FRAME_RATE_RTOL, centre_and_downsample, circular_centre, downsample_factor, euler_mask,
                     format_rates, is_euler_channel, is_rotation_channel, prepare_frames, resample, same_frame_rate)

__all__ = [
    "PreprocessConfig",
    "Pipeline",
    "BODY_PARTS",
    "channel_body_parts",
    "is_euler_channel",
    "remove_heading",
    "restore_heading",
    "euler_asf_to_matrix",
    "matrix_to_euler_asf",
]

FORMAT = "posehmm.preprocess"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class PreprocessConfig:
    """Settings of a :class:`Pipeline` (all JSON-serialisable).

    Attributes:
        target_fps: output frame rate, within ``FRAME_RATE_RANGE`` (:mod:`posehmm.data.motion`); the
            input is downsampled by the integer factor ``round(fps / target_fps)`` (an error when
            the ratio is not an integer). None keeps the input rate; an input already at or below
            the target is kept as is.
        heading: ``"auto"`` (remove heading when all six ``root_*`` channels are present and the
            root rotation channels come in ASF order rx, ry, rz), True (required) or False.
        unwrap: unwrap Euler-angle channels (see :func:`is_euler_channel`) over time.
        drop_std: channels whose pooled training std is ``<= drop_std`` are dropped; method.md
            §5.2 uses 0.5 (degrees). For rotation channels (Euler ``*_rx``... or exp-map
            ``*_ex``...) the value is in degrees and is converted to radians when the motion's
            ``meta["angle_unit"]`` is ``"rad"``; other channels use file units.
        std_floor: z-scores divide by ``max(std, std_floor)`` (same units as ``drop_std``),
            method.md §5.6.
        drop: extra channels to drop, as names or shell patterns (``"root_*"``).
        window: window length ``T`` in output frames (2 to ``MAX_WINDOW`` = 100000), or None for
            whole sequences.
        stride: window stride, 1 to ``MAX_WINDOW`` (default ``window``: non-overlapping).
        short: what to do with a sequence shorter than ``window``: ``"resample"`` (linear, to
            ``window`` frames, as C20) or ``"drop"``.
        velocity: append first differences of the z-scored frames.
    """

    target_fps: float | None = 30.0
    heading: bool | str = "auto"
    unwrap: bool = True
    drop_std: float = 0.5
    std_floor: float = 2.0
    drop: tuple[str, ...] = ()
    window: int | None = None
    stride: int | None = None
    short: str = "resample"
    velocity: bool = False

    def __post_init__(self):
        object.__setattr__(self, "drop", tuple(self.drop))
        if self.target_fps is not None and not frame_rate_in_range(self.target_fps):
            raise InvalidValueError(f"target_fps must be None or a number of frames per second from "
                                    f"{FRAME_RATE_RANGE[0]:g} to {FRAME_RATE_RANGE[1]:g}, got {self.target_fps}")
        if self.heading not in (True, False, "auto"):
            raise InvalidValueError(f"heading must be True, False or 'auto', got {self.heading!r}")
        for name in ("drop_std", "std_floor"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 <= v <= MAX_ABS_VALUE):
                raise InvalidValueError(f"{name} must be a number from 0 to {bound_text()}, got {v}")
        if self.window is not None and not 2 <= int(self.window) <= MAX_WINDOW:
            raise InvalidValueError(f"window must be None or 2 to {MAX_WINDOW} frames, got {self.window}")
        if self.stride is not None and (self.window is None or not 1 <= int(self.stride) <= MAX_WINDOW):
            raise InvalidValueError(f"stride must be 1 to {MAX_WINDOW} and needs a window, got stride={self.stride}, "
                                    f"window={self.window}")
        if self.short not in ("resample", "drop"):
            raise InvalidValueError(f"short must be 'resample' or 'drop', got {self.short!r}")


@dataclass
class Pipeline:
    """A fitted preprocessing pipeline; build it with :meth:`fit`.

    Attributes:
        config: the :class:`PreprocessConfig`.
        channel_names: ``C`` input channel names (the layout :meth:`inverse` returns).
        source_fps: input frame rate seen at fit time.
        frame_rate: model-space frame rate (after downsampling).
        heading: whether heading normalisation is applied.
        kept: ``D`` indices into ``channel_names`` of the model-space columns.
        mean, scale: ``(D,)`` z-score statistics (``scale = max(std, std_floor)``).
        fill: ``(C,)`` training mean of every prepared channel (used for dropped channels).
        std: ``(C,)`` pooled training std of every prepared channel.
        angle_center: ``(C,)`` circular training mean (degrees) of each Euler channel, NaN for others.
    """

    config: PreprocessConfig
    channel_names: tuple[str, ...]
    source_fps: float
    frame_rate: float
    heading: bool
    kept: np.ndarray
    mean: np.ndarray
    scale: np.ndarray
    fill: np.ndarray
    std: np.ndarray
    angle_center: np.ndarray
    num_training_frames: int = 0
    _euler: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        self.channel_names = tuple(self.channel_names)
        self.kept = np.asarray(self.kept, dtype=np.int64)
        for name in ("mean", "scale", "fill", "std", "angle_center"):
            setattr(self, name, np.asarray(getattr(self, name), dtype=np.float64))
        self._euler = euler_mask(self.channel_names)

    # ---- fitting -------------------------------------------------------------------------

    @classmethod
    def fit(cls, motions: Motion | Sequence[Motion], config: PreprocessConfig | None = None, **overrides) -> "Pipeline":
        """Fit the pipeline's statistics on training motions.

        Args:
            motions: one or more :class:`Motion` with the same channel names (any order) and frame rate
                (rates within a relative :data:`~posehmm.data.stages.FRAME_RATE_RTOL` = 1e-4 count as
                the same; the first motion's rate is used for all, without resampling).
            config: a :class:`PreprocessConfig`; keyword ``overrides`` replace its fields.

        Raises:
            InvalidValueError: no motions, non-finite values, mixed frame rates, all channels dropped.
            ShapeError: channel names differ between motions.
        """
        if isinstance(motions, Motion):
            motions = [motions]
        motions = list(motions)
        if not motions:
            raise InvalidValueError("Pipeline.fit needs at least one Motion, got none")
        cfg = config or PreprocessConfig()
        if overrides:
            cfg = PreprocessConfig(**{**asdict(cfg), **overrides})
        names = tuple(motions[0].channel_names)
        fps = float(motions[0].frame_rate)
        for m in motions:
            if not same_frame_rate(m.frame_rate, fps):
                first, other = format_rates(fps, m.frame_rate)
                raise InvalidValueError(f"the training motions have different frame rates: {first} fps in "
                                        f"{motions[0].source or 'motion 1'}, {other} fps in {m.source or 'another'} "
                                        f"(rates within a relative {FRAME_RATE_RTOL:g} count as one)")
        units = {m.meta.get("angle_unit", "deg") for m in motions}
        if len(units) > 1:
            by_unit = {m.meta.get("angle_unit", "deg"): m.source for m in motions}
            raise InvalidValueError("the training motions mix angle units: "
                                    + ", ".join(f"{u} in {by_unit[u] or 'a motion'}" for u in sorted(units)))
        heading = bool(has_asf_root(names) if cfg.heading == "auto" else cfg.heading)
        k = downsample_factor(fps, cfg.target_fps, motions[0].source)
        # Pass 1: heading + unwrap, to find the circular centre of each Euler channel.
        frames = [prepare_frames(m, names, fps, heading=heading, unwrap=cfg.unwrap)[0] for m in motions]
        centred = euler_mask(names) if cfg.unwrap else np.zeros(len(names), dtype=bool)
        angle_center = np.full(len(names), np.nan)
        if centred.any():
            angle_center[centred] = circular_centre(np.concatenate([x[:, centred] for x in frames]))
        pooled = np.concatenate([centre_and_downsample(x, centred, angle_center, k) for x in frames])
        fill = pooled.mean(axis=0)
        std = pooled.std(axis=0)
        unit = np.where(np.array([is_rotation_channel(n) for n in names]) &
                        (motions[0].meta.get("angle_unit", "deg") == "rad"), np.pi / 180.0, 1.0)
        dropped = std <= cfg.drop_std * unit
        for i, n in enumerate(names):
            if any(fnmatchcase(n, pat) for pat in cfg.drop):
                dropped[i] = True
        kept = np.flatnonzero(~dropped)
        if kept.size == 0:
            excluded = f" (channels matching {', '.join(cfg.drop)} excluded)" if cfg.drop else ""
            raise InvalidValueError(f"every channel was dropped: none varies by more than a std of {cfg.drop_std:g} "
                                    f"over the training motions{excluded}")
        return cls(config=cfg, channel_names=names, source_fps=fps, frame_rate=fps / k, heading=heading, kept=kept,
                   mean=fill[kept], scale=np.maximum(std[kept], cfg.std_floor * unit[kept]), fill=fill, std=std,
                   angle_center=angle_center, num_training_frames=int(pooled.shape[0]))

    # ---- forward -------------------------------------------------------------------------

    def _stage1(self, motion: Motion) -> tuple[np.ndarray, np.ndarray | None]:
        """Reorder, heading, unwrap (full rate)."""
        return prepare_frames(motion, self.channel_names, self.source_fps, heading=self.heading,
                              unwrap=self.config.unwrap)

    def _stage2(self, x: np.ndarray) -> np.ndarray:
        """Shift Euler channels towards their training centre, then downsample."""
        mask = self._euler if self.config.unwrap else np.zeros_like(self._euler)
        return centre_and_downsample(x, mask, self.angle_center, int(round(self.source_fps / self.frame_rate)))

    def prepare(self, motion: Motion) -> tuple[Motion, np.ndarray | None]:
        """Steps 1–4 (reorder, heading, unwrap, downsample), in channel units.

        Returns:
            ``(prepared Motion at frame_rate with all C channels, heading)`` where ``heading`` is
            the removed ``(T', 3)`` track ``[yaw_deg, root_tx, root_tz]`` or None.
        """
        x, heading = self._stage1(motion)
        x = self._stage2(x)
        if heading is not None:
            k = int(round(self.source_fps / self.frame_rate))
            heading = heading[::k]
        out = Motion(x, self.channel_names, self.frame_rate, skeleton=motion.skeleton, source=motion.source,
                     meta={**motion.meta, "preprocessed": "prepare"})
        return out, heading

    def scale_frames(self, x: np.ndarray) -> np.ndarray:
        """Steps 5–6: ``(T, C)`` prepared channels -> ``(T, D)`` z-scores of the kept channels."""
        return (x[:, self.kept] - self.mean) / self.scale

    def _features(self, z: np.ndarray) -> np.ndarray:
        if self.config.velocity:
            return np.concatenate([z[1:], np.diff(z, axis=0)], axis=1)
        return z

    def _windows(self, z: np.ndarray) -> list[np.ndarray]:
        w = self.config.window
        if w is None:
            return [z]
        if z.shape[0] < w:
            if self.config.short == "drop" or z.shape[0] < 2:
                return []
            return [resample(z, w)]
        s = self.config.stride or w
        return [z[i:i + w] for i in range(0, z.shape[0] - w + 1, s)]

    def transform(self, motion: Motion) -> np.ndarray:
        """Model-space features of one motion.

        Returns:
            ``(T', D')`` when ``window`` is None, else ``(W, T, D')`` windows (``W`` may be 0 with
            ``short="drop"``); ``D' = 2D`` and one frame fewer with velocity features.
        """
        x, _ = self._stage1(motion)
        z = self.scale_frames(self._stage2(x))
        wins = [self._features(w) for w in self._windows(z)]
        if self.config.window is None:
            if wins[0].shape[0] == 0:
                raise InvalidValueError(f"{motion.source or 'motion'}: one frame is too short for velocity features")
            return wins[0]
        t = self.config.window - (1 if self.config.velocity else 0)
        return np.stack(wins) if wins else np.zeros((0, t, self.feature_dim))

    def transform_many(self, motions: Sequence[Motion]) -> list[np.ndarray]:
        """:meth:`transform` over motions, windows flattened: a list of ``(T, D')`` sequences."""
        out: list[np.ndarray] = []
        for m in motions:
            f = self.transform(m)
            out.extend(list(f) if self.config.window is not None else [f])
        return out

    # ---- inverse -------------------------------------------------------------------------

    def inverse(self, features: np.ndarray, heading: np.ndarray | None = None, skeleton=None,
                wrap: bool = True, source: str | None = None) -> Motion:
        """Map model-space features back to channels in the original layout.

        Args:
            features: ``(T, D)`` or, with velocity features, ``(T, 2D)`` (only the first ``D``
                columns, the positions, are used).
            heading: optional ``(T, 3)`` track from :meth:`prepare` to restore yaw and
                ``root_tx/tz``; without it the motion faces +Z at the origin.
            skeleton: attached to the returned Motion (e.g. for animation).
            wrap: wrap Euler channels into [-180, 180).

        Returns:
            A :class:`Motion` at :attr:`frame_rate` with all ``C`` channels; dropped channels
            hold their training mean.
        """
        f = np.asarray(features, dtype=np.float64)
        d = self.dim
        if f.ndim != 2 or f.shape[1] not in (d, self.feature_dim):
            raise ShapeError(f"features must have shape (T, {self.feature_dim})"
                             f"{f' or (T, {d})' if self.feature_dim != d else ''}, got {f.shape}")
        x = np.tile(self.fill, (f.shape[0], 1))
        x[:, self.kept] = f[:, :d] * self.scale + self.mean
        if heading is not None:
            x = restore_heading(x, self.channel_names, heading)
        if wrap:
            x = self.wrap_angles(x)
        return Motion(x, self.channel_names, self.frame_rate, skeleton=skeleton, source=source,
                      meta={"preprocessed": "inverse"})

    def degrees_per_unit(self) -> np.ndarray:
        """``(feature_dim,)``: degrees per model-space unit of each Euler-angle feature (its z-score
        scale), NaN for the other features (translations, velocities). Turns a model-space error
        into degrees, whatever the scaling (``rmse_deg``)."""
        out = np.full(self.feature_dim, np.nan)
        angle = self._euler[self.kept]
        out[: self.dim][angle] = self.scale[angle]
        return out

    def wrap_angles(self, channels: np.ndarray) -> np.ndarray:
        """``(T, C)`` channels with the Euler-angle ones wrapped into [-180, 180) (a copy)."""
        x = np.array(channels, dtype=np.float64)
        if self._euler.any():
            e = self._euler
            x[:, e] = (x[:, e] + 180.0) % 360.0 - 180.0
        return x

    # ---- description ---------------------------------------------------------------------

    @property
    def dim(self) -> int:
        """``D``: number of kept (z-scored) channels."""
        return int(self.kept.size)

    @property
    def feature_dim(self) -> int:
        """Columns of a model-space array: ``D``, or ``2D`` with velocity features."""
        return self.dim * (2 if self.config.velocity else 1)

    @property
    def kept_channel_names(self) -> tuple[str, ...]:
        """Names of the ``D`` kept channels (model-space position columns)."""
        return tuple(self.channel_names[i] for i in self.kept)

    @property
    def dropped_channel_names(self) -> tuple[str, ...]:
        keep = set(self.kept.tolist())
        return tuple(n for i, n in enumerate(self.channel_names) if i not in keep)

    @property
    def feature_names(self) -> tuple[str, ...]:
        """Names of all model-space columns (velocity columns end in ``"_vel"``)."""
        names = self.kept_channel_names
        return names + tuple(f"{n}_vel" for n in names) if self.config.velocity else names

    def channel_groups(self) -> dict[str, list[int]]:
        """Body part -> model-space column indices (velocity columns of a part included)."""
        groups = channel_body_parts(self.kept_channel_names)
        if self.config.velocity:
            d = self.dim
            groups = {p: idx + [i + d for i in idx] for p, idx in groups.items()}
        return groups

    # ---- JSON ----------------------------------------------------------------------------

    def to_dict(self) -> dict:
        """A JSON-ready dict (floats round-trip exactly)."""
        return {
            "format": FORMAT,
            "version": FORMAT_VERSION,
            "config": asdict(self.config),
            "channel_names": list(self.channel_names),
            "source_fps": self.source_fps,
            "frame_rate": self.frame_rate,
            "heading": self.heading,
            "kept": self.kept.tolist(),
            "mean": self.mean.tolist(),
            "scale": self.scale.tolist(),
            "fill": self.fill.tolist(),
            "std": self.std.tolist(),
            "angle_center": [None if math.isnan(v) else v for v in self.angle_center.tolist()],
            "num_training_frames": self.num_training_frames,
        }

    def to_json(self, indent: int | None = None) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    @classmethod
    def from_dict(cls, obj: dict, where: str = "pipeline") -> "Pipeline":
        """Inverse of :meth:`to_dict`, for a record read from a file (``where`` names it).

        Every field :meth:`to_dict` writes is checked before use, so that a hand-edited or corrupt
        record fails here, not as an overflow downstream: no unknown or missing field; numbers of
        the right type (``bool`` is not a number); ``source_fps``, ``frame_rate`` and
        ``config.target_fps`` within :data:`~posehmm.data.motion.FRAME_RATE_RANGE`, ``frame_rate``
        an integer fraction of ``source_fps`` (the one ``target_fps`` gives); ``window`` and
        ``stride`` within 2 (1) to ``MAX_WINDOW``; ``channel_names`` distinct strings; ``kept``
        increasing indices into them; ``mean``, ``scale``, ``fill``, ``std`` finite within
        ``±MAX_ABS_VALUE``, of lengths ``D`` (``kept``) or ``C`` (channels), ``std >= 0`` and
        ``scale >= max(std, MIN_SCALE)`` (:mod:`posehmm.data.pipeline_record`); ``angle_center``
        null or within ±180 degrees, a number for each Euler channel when ``config.unwrap``.

        Raises:
            ModelFileError: ``"<where>: preprocessing field <name>: ..."``, one line.
        """
        if not isinstance(obj, dict) or obj.get("format") != FORMAT:
            raise ModelFileError(f"{where}: not a posehmm preprocessing pipeline (format != {FORMAT!r})")
        if obj.get("version") != FORMAT_VERSION or isinstance(obj.get("version"), bool):
            raise ModelFileError(f"{where}: unsupported pipeline version {show(obj.get('version'))}, "
                                 f"expected {FORMAT_VERSION}")
        return cls(**checked_record(obj, RecordChecker(where), PreprocessConfig))

    @classmethod
    def from_json(cls, text: str, where: str = "pipeline") -> "Pipeline":
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ModelFileError(f"{where}: invalid JSON at line {exc.lineno}: {exc.msg}") from None
        return cls.from_dict(obj, where)

    def describe(self) -> str:
        """A short human-readable summary."""
        return (f"Pipeline: {len(self.channel_names)} channels at {self.source_fps:g} fps -> {self.dim} kept at "
                f"{self.frame_rate:g} fps (heading {'removed' if self.heading else 'kept'}, "
                f"window={self.config.window}, velocity={self.config.velocity})")

