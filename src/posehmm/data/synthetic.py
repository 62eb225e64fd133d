"""Synthetic walking and running on a CMU-like skeleton: embedded demo data, no download.

Everything here is **synthetic**, made by this module's own code: procedural gait cycles
(smooth periodic joint-angle curves per gait phase) on a 31-bone skeleton with CMU bone names,
CMU's Acclaim conventions (Y up, the rest pose facing +Z, degrees, ASF length units of
0.45 in / 0.05644 m) and CMU's 62-channel AMC layout. It is meant for ``posehmm demo``, the
README and tests, not as a substitute for recorded motion.

Each "subject" (an integer) has its own body scale, cadence, stride amplitude and posture
offsets (trunk lean, neck, arm carriage, hip abduction); each trial adds a small variation,
a random heading, start position and phase, and low-frequency noise. Everything is
deterministic given ``seed``, ``subject`` and ``trial``.

The curves are loosely calibrated on the ranges of CMU subject 35's walks and runs (hip flexion
about -30..+10° walking and -45..+15° running, knee 5..75° and 10..115°, ...).
"""

from __future__ import annotations

import numpy as np

from ..errors import InvalidValueError
from .motion import Motion
from .skeleton import make_asf_skeleton

__all__ = [
    "ACTIONS",
    "AMC_CHANNELS",
    "BONES",
    "synthetic_gait",
    "synthetic_dataset",
    "cmu_like_skeleton",
    "subject_params",
]

ACTIONS = ("walking", "running")

# Bone table: name, parent, rest direction (unit after normalising, global frame), length (ASF
# units), ASF axis (deg, XYZ) and DOFs. Left is +X. Values are round, CMU-like numbers.
_L, _R = 1.0, -1.0


def _side(s, name, parent, d, length, axis, dofs):
    return (name, parent, (s * d[0], d[1], d[2]), length, (axis[0], s * axis[1], s * axis[2]), dofs)


def _limbs(s: float, p: str):
    return [
        _side(s, f"{p}hipjoint", "root", (0.65, -0.73, 0.19), 2.55, (0, 0, 0), ()),
        _side(s, f"{p}femur", f"{p}hipjoint", (0.342, -0.94, 0.0), 7.5, (0, 0, 20), ("rx", "ry", "rz")),
        _side(s, f"{p}tibia", f"{p}femur", (0.342, -0.94, 0.0), 7.9, (0, 0, 20), ("rx",)),
        _side(s, f"{p}foot", f"{p}tibia", (0.09, -0.26, 0.96), 2.3, (-90, 0, 20), ("rx", "rz")),
        _side(s, f"{p}toes", f"{p}foot", (0.0, 0.0, 1.0), 1.15, (-90, 0, 20), ("rx",)),
    ], [
        _side(s, f"{p}clavicle", "thorax", (0.95, 0.25, -0.15), 3.6, (0, 0, 0), ("ry", "rz")),
        _side(s, f"{p}humerus", f"{p}clavicle", (1.0, 0.0, 0.0), 5.2, (180, -30, -90), ("rx", "ry", "rz")),
        _side(s, f"{p}radius", f"{p}humerus", (1.0, 0.0, 0.0), 3.6, (180, -30, -90), ("rx",)),
        _side(s, f"{p}wrist", f"{p}radius", (1.0, 0.0, 0.0), 1.8, (0, 90, 90), ("ry",)),
        _side(s, f"{p}hand", f"{p}wrist", (1.0, 0.0, 0.0), 0.55, (0, 90, 90), ("rx", "rz")),
        _side(s, f"{p}fingers", f"{p}hand", (1.0, 0.0, 0.0), 0.45, (0, 90, 90), ("rx",)),
        _side(s, f"{p}thumb", f"{p}wrist", (0.707107, 0.0, 0.707107), 0.65, (-90, 45, 0), ("rx", "rz")),
    ]


_SPINE = [
    ("lowerback", "root", (0.0, 0.994, -0.11), 2.05, (0, 0, 0), ("rx", "ry", "rz")),
    ("upperback", "lowerback", (0.0, 1.0, 0.0), 2.05, (0, 0, 0), ("rx", "ry", "rz")),
    ("thorax", "upperback", (0.0, 0.998, 0.055), 2.05, (0, 0, 0), ("rx", "ry", "rz")),
    ("lowerneck", "thorax", (0.0, 0.993, 0.12), 1.7, (0, 0, 0), ("rx", "ry", "rz")),
    ("upperneck", "lowerneck", (0.0, 0.992, -0.125), 1.7, (0, 0, 0), ("rx", "ry", "rz")),
    ("head", "upperneck", (0.0, 0.998, -0.055), 1.75, (0, 0, 0), ("rx", "ry", "rz")),
]

_LL, _LA = _limbs(_L, "l")
_RL, _RA = _limbs(_R, "r")
BONES = tuple(_LL + _RL + _SPINE + _LA + _RA)

# CMU AMC line order: root, spine, right arm, left arm, right leg, left leg.
_AMC_ORDER = (["root"] + [b[0] for b in _SPINE] + [b[0] for b in _RA] + [b[0] for b in _LA]
              + [b[0] for b in _RL] + [b[0] for b in _LL])
_DOFS = {b[0]: b[5] for b in BONES}
_DOFS["root"] = ("tx", "ty", "tz", "rx", "ry", "rz")
AMC_CHANNELS = tuple(f"{bone}_{dof}" for bone in _AMC_ORDER for dof in _DOFS[bone])
assert len(AMC_CHANNELS) == 62

# Hip height of the unscaled skeleton above the ground plane (ASF units), rest pose.
_HIP_HEIGHT = 17.9


def cmu_like_skeleton(scale: float = 1.0):
    """The synthetic skeleton (:class:`~posehmm.data.skeleton.AsfSkeleton`), bone lengths times ``scale``."""
    children: dict[str, list[str]] = {}
    for bone, parent, *_ in BONES:
        children.setdefault(parent, []).append(bone)
    bones = []
    for bone, _parent, d, length, axis, dofs in BONES:
        v = np.asarray(d, dtype=np.float64)
        bones.append(dict(name=bone, direction=tuple(v / np.linalg.norm(v)), length=length * scale, axis=axis,
                          dofs=dofs))
    return make_asf_skeleton(bones, children, name="posehmm-synthetic",
                             units=(("mass", "1.0"), ("length", "0.45"), ("angle", "deg")),
                             documentation="synthetic CMU-like skeleton made by posehmm.data.synthetic")


# ----------------------------------------------------------------------------------------------
# Gait model. Phase phi in [0, 2 pi) is the right leg's gait cycle, heel strike at phi = 0; the
# left leg runs half a cycle later.

# Per-action base values (degrees, ASF units, Hz, units/s).
_BASE = {
    "walking": dict(cadence=0.93, speed=26.0, hip_mean=-10.0, hip_amp=20.0, knee_min=7.0, knee_stance=14.0,
                    knee_swing=58.0, ankle_mean=-6.0, ankle_amp=11.0, arm_mean=-30.0, arm_amp=9.0,
                    elbow=26.0, elbow_amp=6.0, lean=10.0, bounce=0.3, pelvis_yaw=4.0),
    "running": dict(cadence=1.42, speed=56.0, hip_mean=-14.0, hip_amp=29.0, knee_min=10.0, knee_stance=32.0,
                    knee_swing=95.0, ankle_mean=-3.0, ankle_amp=16.0, arm_mean=-33.0, arm_amp=20.0,
                    elbow=80.0, elbow_amp=10.0, lean=14.0, bounce=0.8, pelvis_yaw=6.0),
}

# Posture offsets that differ between subjects (std in degrees).
_POSTURE_STD = {
    "lowerback_rx": 3.0, "thorax_rx": 2.0, "lowerneck_rx": 4.0, "upperneck_rx": 4.0, "head_rx": 3.0,
    "lowerneck_ry": 1.5, "head_rz": 1.5, "rhumerus_rz": 5.0, "lhumerus_rz": 5.0, "rhumerus_ry": 6.0,
    "lhumerus_ry": 6.0, "rfemur_rz": 3.0, "lfemur_rz": 3.0, "rfemur_ry": 2.0, "lfemur_ry": 2.0,
    "rradius_rx": 6.0, "lradius_rx": 6.0, "rhand_rz": 5.0, "lhand_rz": 5.0,
}

# Constant channel values (CMU-like) for bones the gait does not move.
_CONST = {
    "upperback_rx": 0.3, "upperback_ry": 0.6, "upperback_rz": 1.5, "thorax_rx": -6.0, "thorax_ry": 0.4,
    "thorax_rz": 1.0, "lowerneck_rx": -16.0, "lowerneck_ry": -3.0, "lowerneck_rz": -2.0,
    "upperneck_rx": 19.0, "upperneck_ry": -4.0, "upperneck_rz": 1.0, "head_rx": 8.5, "head_ry": -2.0,
    "head_rz": 0.3, "rclavicle_ry": 0.0, "rclavicle_rz": 0.0, "lclavicle_ry": 0.0, "lclavicle_rz": 0.0,
    "rhumerus_ry": -12.0, "rhumerus_rz": -80.0, "lhumerus_ry": 0.0, "lhumerus_rz": 82.0,
    "rwrist_ry": 0.0, "lwrist_ry": 8.0, "rhand_rx": -18.0, "rhand_rz": 25.0, "lhand_rx": -27.0,
    "lhand_rz": 18.0, "rfingers_rx": 7.125, "lfingers_rx": 7.125, "rthumb_rx": 8.0, "rthumb_rz": -3.0,
    "lthumb_rx": -1.0, "lthumb_rz": 45.0, "rfemur_ry": 3.5, "rfemur_rz": 26.0, "lfemur_ry": -1.0,
    "lfemur_rz": -20.0, "rfoot_rz": -6.0, "lfoot_rz": -5.0, "rtoes_rx": 3.0, "ltoes_rx": -5.0,
}


def _rng(*keys: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(k) & 0xFFFFFFFF for k in keys]))


def subject_params(subject: int, seed: int = 0) -> dict:
    """The per-subject variation (same for every action and trial of that subject).

    Returns a dict with ``scale`` (body size), ``cadence`` and ``amplitude`` multipliers and
    ``posture`` (channel name -> offset in degrees).
    """
    g = _rng(seed, 7919, subject)
    return {
        "scale": float(np.clip(1.0 + 0.05 * g.standard_normal(), 0.85, 1.15)),
        "cadence": float(np.clip(1.0 + 0.07 * g.standard_normal(), 0.8, 1.2)),
        "amplitude": float(np.clip(1.0 + 0.1 * g.standard_normal(), 0.75, 1.25)),
        "posture": {k: float(s * g.standard_normal()) for k, s in sorted(_POSTURE_STD.items())},
    }


def _bump(phi: np.ndarray, center: float, kappa: float) -> np.ndarray:
    """Smooth periodic bump in [0, 1] peaking at ``center`` (a von Mises shape)."""
    return np.exp(kappa * (np.cos(phi - center) - 1.0))


def _smooth_noise(g: np.random.Generator, t: np.ndarray, std: float, num: int = 4) -> np.ndarray:
    """Low-frequency noise: a few random sinusoids of 0.1–1.5 Hz with total std ``std``."""
    f = g.uniform(0.1, 1.5, num)
    ph = g.uniform(0, 2 * np.pi, num)
    a = g.standard_normal(num)
    a *= std * np.sqrt(2.0) / max(float(np.sqrt((a ** 2).sum())), 1e-12)
    return (a[None, :] * np.sin(2 * np.pi * f[None, :] * t[:, None] + ph[None, :])).sum(axis=1)


def synthetic_gait(action: str = "walking", subject: int = 0, trial: int = 0, seconds: float = 4.0,
                   frame_rate: float = 120.0, seed: int = 0, noise: float = 1.0, skeleton: bool = True) -> Motion:
    """A synthetic walking or running clip in CMU's 62-channel AMC layout.

    Args:
        action: ``"walking"`` or ``"running"``.
        subject: "subject" id; fixes body scale, cadence, stride amplitude and posture.
        trial: trial id; adds a small variation, a random heading, start position and phase.
        seconds: duration; the clip has ``round(seconds * frame_rate)`` frames.
        frame_rate: frames per second (CMU: 120).
        seed: base seed; the output is a deterministic function of all arguments.
        noise: multiplier of the low-frequency angle noise (0 gives an exactly periodic gait,
            apart from the forward translation).
        skeleton: attach the subject's skeleton (from :func:`cmu_like_skeleton`) when available.

    Returns:
        A :class:`Motion` with ``channels`` ``(T, 62)`` (degrees; root translation in ASF
        units), ``channel_names`` :data:`AMC_CHANNELS` and ``meta`` holding ``synthetic=True``,
        the action, subject, trial, seed, ``cadence_hz`` (strides per second) and ``scale``.
    """
    if action not in _BASE:
        raise InvalidValueError(f"synthetic action must be one of {list(_BASE)}, got {action!r}")
    if not (seconds > 0 and frame_rate > 0):
        raise InvalidValueError(f"seconds and frame_rate must be > 0, got {seconds}, {frame_rate}")
    num_frames = int(round(seconds * frame_rate))
    if num_frames < 2:
        raise InvalidValueError(f"seconds * frame_rate must give at least 2 frames, got {num_frames}")
    b = _BASE[action]
    sp = subject_params(subject, seed)
    g = _rng(seed, 104729, subject, ACTIONS.index(action), trial)
    cadence = b["cadence"] * sp["cadence"] * (1.0 + 0.02 * g.standard_normal())
    amp = sp["amplitude"] * (1.0 + 0.03 * g.standard_normal())
    phase0 = g.uniform(0, 2 * np.pi)
    heading0 = g.uniform(-180.0, 180.0)
    turn = 3.0 * g.standard_normal()  # degrees per second of slow turning
    start = g.uniform(-40.0, 40.0, 2)
    scale = sp["scale"]

    t = np.arange(num_frames) / frame_rate
    phi = 2 * np.pi * cadence * t + phase0
    ch: dict[str, np.ndarray] = {n: np.full(num_frames, _CONST.get(n, 0.0)) for n in AMC_CHANNELS}
    for name, off in sp["posture"].items():
        ch[name] = ch[name] + off

    # Legs: right at phi, left half a cycle later.
    for side, ph in (("r", phi), ("l", phi + np.pi)):
        ch[f"{side}femur_rx"] = (b["hip_mean"] - amp * b["hip_amp"] * np.cos(ph)
                                 + 2.0 * amp * np.sin(2 * ph) + sp["posture"].get(f"{side}femur_rx", 0.0))
        ch[f"{side}femur_rz"] = ch[f"{side}femur_rz"] + (1 if side == "r" else -1) * 3.0 * np.sin(ph)
        ch[f"{side}femur_ry"] = ch[f"{side}femur_ry"] + 3.0 * np.sin(ph + 0.5)
        ch[f"{side}tibia_rx"] = (b["knee_min"] + amp * b["knee_stance"] * _bump(ph, 0.95, 6.0)
                                 + amp * b["knee_swing"] * _bump(ph, 4.45, 4.0))
        ch[f"{side}foot_rx"] = (b["ankle_mean"] + amp * b["ankle_amp"] * np.sin(ph - 0.6)
                                - 0.5 * amp * b["ankle_amp"] * _bump(ph, 3.6, 8.0))
        ch[f"{side}toes_rx"] = ch[f"{side}toes_rx"] + 8.0 * amp * _bump(ph, 3.5, 8.0) - 4.0 * amp * _bump(ph, 0.3, 4.0)
        # The arm swings with the opposite leg: forward (more negative rx) when that leg is forward.
        ch[f"{side}humerus_rx"] = b["arm_mean"] + amp * b["arm_amp"] * np.cos(ph)
        ch[f"{side}radius_rx"] = (b["elbow"] + sp["posture"][f"{side}radius_rx"]
                                  + amp * b["elbow_amp"] * np.cos(ph + 0.4))
        ch[f"{side}humerus_rz"] = ch[f"{side}humerus_rz"] + 2.0 * np.sin(2 * ph)

    # Trunk and pelvis: pelvic rotation at the stride frequency, counter-rotation of the back,
    # a double-frequency vertical bounce.
    ch["lowerback_rx"] = ch["lowerback_rx"] + b["lean"] + 1.5 * np.cos(2 * phi)
    ch["lowerback_ry"] = ch["lowerback_ry"] - 0.6 * b["pelvis_yaw"] * np.sin(phi)
    ch["lowerback_rz"] = ch["lowerback_rz"] + 3.0 * np.sin(phi + 0.3)
    ch["thorax_rz"] = ch["thorax_rz"] + 2.0 * np.sin(phi + 0.8)
    ch["root_rx"] = -2.0 + 1.5 * np.cos(2 * phi + 0.4)
    ch["root_rz"] = -2.0 + 3.5 * np.sin(phi)
    yaw = heading0 + turn * t
    ch["root_ry"] = yaw + b["pelvis_yaw"] * amp * np.sin(phi + 0.2)
    ch["root_ty"] = (_HIP_HEIGHT + (0.55 if action == "walking" else 1.3)) * scale + b["bounce"] * np.cos(2 * phi)

    if noise:
        for name in AMC_CHANNELS:
            if name in ("root_tx", "root_ty", "root_tz") or name.endswith("fingers_rx") or "clavicle" in name:
                continue
            ch[name] = ch[name] + noise * _smooth_noise(g, t, 0.6 if name.startswith("root") else 1.0)
        ch["root_ty"] = ch["root_ty"] + noise * _smooth_noise(g, t, 0.05)

    # Forward translation along the heading, stride length from amplitude and body size.
    speed = b["speed"] * scale * amp * cadence / b["cadence"]
    speed_t = speed * (1.0 + 0.04 * np.cos(2 * phi))
    yr = np.deg2rad(yaw)
    dt = 1.0 / frame_rate
    ch["root_tx"] = start[0] + np.concatenate([[0.0], np.cumsum((speed_t * np.sin(yr))[:-1] * dt)])
    ch["root_tz"] = start[1] + np.concatenate([[0.0], np.cumsum((speed_t * np.cos(yr))[:-1] * dt)])

    x = np.stack([ch[n] for n in AMC_CHANNELS], axis=1)
    # Keep every Euler angle in [-180, 180) as AMC files do.
    rot = np.array([not n.startswith("root_t") for n in AMC_CHANNELS])
    x[:, rot] = (x[:, rot] + 180.0) % 360.0 - 180.0
    meta = {"format": "synthetic", "synthetic": True, "action": action, "subject": int(subject),
            "trial": int(trial), "seed": int(seed), "cadence_hz": float(cadence), "scale": float(scale),
            "speed": float(speed), "units": "degrees; root translation in ASF units (0.05644 m)"}
    return Motion(x, AMC_CHANNELS, float(frame_rate), skeleton=cmu_like_skeleton(scale) if skeleton else None,
                  source=f"synthetic:{action}/subject{subject:02d}_trial{trial:02d}", meta=meta)


def synthetic_dataset(actions=ACTIONS, subjects=(1, 2, 3, 4), trials: int = 2, seconds: float = 4.0,
                      frame_rate: float = 120.0, seed: int = 0, noise: float = 1.0) -> dict[str, list[Motion]]:
    """Synthetic clips for each action: ``{action: [Motion per (subject, trial)]}``."""
    out: dict[str, list[Motion]] = {}
    for a in actions:
        out[a] = [synthetic_gait(a, s, k, seconds=seconds, frame_rate=frame_rate, seed=seed, noise=noise)
                  for s in subjects for k in range(trials)]
    return out
