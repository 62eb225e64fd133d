"""Loading labelled motion by action: CMU ASF/AMC, CMU exp-map, Berkeley MHAD, synthetic demo data.

The data root comes from the ``root`` argument, else the ``POSEHMM_DATA`` environment variable,
else ``../shared/data`` relative to the current directory when it exists. Files are looked up in
the layouts this project meets (see :func:`cmu_search_dirs`): the shared data folder
(``cmu_mocap/asf_amc``, ``cmu_mocap/mocap6``, ``cmu_mocap/expmap_convseq2seq``,
``berkeley_mhad/mocap``), the CMU site layout written by ``posehmm data download``
(``subjects/NN/NN_MM.amc``) and flat folders.

Action labels of CMU trials come from the CMU motion index (subject 35: 01–16 walk, 17–26
run/jog, 28–34 walk; 02_02 walk; 09_07 run; 13_17 boxing) and, for the mocap6 exercise
sequences (Fox et al. 2014), from their per-block ``truelabels`` (one label per 12 raw frames;
1 JumpJack, 2 Jog, ...), which :func:`load_cmu` cuts into labelled segments.

Everything here is NumPy only; readers are in :mod:`posehmm.data`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from .data.cmu import CMU_ACTIONS
from .data.motion import Motion
from .errors import DataFormatError, InvalidValueError

__all__ = [
    "CMU_ACTIONS",
    "MOCAP6_LABELS",
    "MHAD_ACTIONS",
    "resolve_root",
    "cmu_trials",
    "cmu_search_dirs",
    "load_cmu",
    "load_expmap",
    "load_mhad",
    "demo_dataset",
]

# mocap6 (Fox, Hughes, Sudderth & Jordan 2014): label values of its truelabels files.
MOCAP6_LABELS = {1: "JumpJack", 2: "Jog", 3: "Squat", 4: "KneeRaise", 5: "ArmCircle", 6: "Twist",
                 7: "SideReach", 8: "Box", 9: "UpDown", 10: "ToeTouchOneHand", 11: "SideBend",
                 12: "ToeTouchTwoHands"}
MOCAP6_TRIALS = ("13_29", "13_30", "14_14")
_MOCAP6_ACTIONS = {"jumping_jacks": 1, "jogging": 2}
MOCAP6_BLOCK = 12  # raw frames per label (10 fps labels on 120 fps motion)

# Berkeley MHAD action numbers (moc_sSS_aAA_rRR.txt, skl_sSS_aAA_rRR.bvh).
MHAD_ACTIONS = {"jumping": 1, "jumping_jacks": 2, "bending": 3, "boxing": 4, "waving_two_hands": 5,
                "waving_one_hand": 6, "clapping": 7, "throwing": 8, "sit_down_stand_up": 9, "sit_down": 10,
                "stand_up": 11}

_ALIASES = {"walk": "walking", "run": "running", "box": "boxing", "punching": "boxing", "jump": "jumping",
            "jumping_jack": "jumping_jacks", "jumpjack": "jumping_jacks", "jack": "jumping_jacks",
            "jog": "jogging"}

# Subject whose ASF stands in for AMC files without their own (all CMU ASF files share the
# 62-channel layout; bone lengths then are only approximate).
FALLBACK_ASF_SUBJECT = "35"


def _action(name: str) -> str:
    a = str(name).strip().lower().replace("-", "_").replace(" ", "_")
    return _ALIASES.get(a, a)


def resolve_root(root=None) -> Path:
    """The data root: ``root``, else ``$POSEHMM_DATA``, else ``./../shared/data`` when present.

    Raises:
        DataFormatError: none given and no default folder exists, or the folder is missing.
    """
    if root is None:
        env = os.environ.get("POSEHMM_DATA")
        if env:
            root = env
        else:
            default = Path.cwd() / ".." / "shared" / "data"
            if default.is_dir():
                return default.resolve()
            raise DataFormatError("no data root: pass root=DIR, set POSEHMM_DATA, or run from a folder with "
                                  f"../shared/data (looked for {default.resolve()})")
    p = Path(root).expanduser()
    if not p.is_dir():
        raise DataFormatError(f"data root {p} is not a folder")
    return p


def cmu_search_dirs(root: Path, subject: str) -> list[Path]:
    """Folders searched, in order, for ``NN_MM.amc`` and ``NN.asf`` of CMU subject ``subject``."""
    return [root / "cmu_mocap" / "asf_amc", root / "subjects" / subject, root / subject,
            root / "cmu_mocap" / "mocap6" / "amc", root / "mocap6" / "amc", root / "asf_amc", root]


def cmu_trials(action: str, subjects: Iterable | None = None, trials: Iterable | None = None) -> list[str]:
    """CMU trial ids (``"35_01"``) labelled ``action``, optionally filtered by subject and trial number."""
    a = _action(action)
    if a in _MOCAP6_ACTIONS:
        ids = list(MOCAP6_TRIALS)
    elif a in CMU_ACTIONS:
        ids = list(CMU_ACTIONS[a])
    else:
        raise InvalidValueError(f"unknown CMU action {action!r}; known: "
                                f"{', '.join([*CMU_ACTIONS, *_MOCAP6_ACTIONS])}")
    if subjects is not None:
        subs = {f"{int(s):02d}" for s in subjects}
        ids = [t for t in ids if t.split("_")[0] in subs]
    if trials is not None:
        nums = {int(t) for t in trials}
        ids = [t for t in ids if int(t.split("_")[1]) in nums]
    return ids


def _find(root: Path, subject: str, filename: str) -> Path | None:
    for d in cmu_search_dirs(root, subject):
        p = d / filename
        if p.is_file():
            return p
    return None


def _asf_for(root: Path, amc: Path, subject: str, asf) -> tuple[Path, bool]:
    """``(asf path, is_fallback)`` for an AMC file."""
    if asf is not None:
        return Path(asf), False
    own = amc.with_name(f"{subject}.asf")
    if own.is_file():
        return own, False
    found = _find(root, subject, f"{subject}.asf")
    if found is not None:
        return found, False
    fallback = amc.with_name(f"{FALLBACK_ASF_SUBJECT}.asf")
    if not fallback.is_file():
        fallback = _find(root, FALLBACK_ASF_SUBJECT, f"{FALLBACK_ASF_SUBJECT}.asf")
    if fallback is None:
        raise DataFormatError(f"{amc}: no ASF for subject {subject} (looked for {subject}.asf in "
                              f"{', '.join(str(d) for d in cmu_search_dirs(root, subject))}) and no fallback "
                              f"{FALLBACK_ASF_SUBJECT}.asf; pass asf=PATH")
    return fallback, True


def _missing_error(what: str, expected: Sequence[tuple[str, Sequence[Path]]]) -> DataFormatError:
    lines = [f"{name} (looked in {', '.join(str(d) for d in dirs)})" for name, dirs in expected[:6]]
    more = f"; and {len(expected) - 6} more" if len(expected) > 6 else ""
    return DataFormatError(f"missing {what}: {'; '.join(lines)}{more}")


def _read_labels(path: Path) -> np.ndarray:
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise DataFormatError(f"{path}: cannot read labels ({exc.strerror})") from None
    tokens = text.split()
    try:
        labels = np.array([int(t) for t in tokens], dtype=np.int64)
    except ValueError:
        bad = next(t for t in tokens if not t.lstrip("-").isdigit())
        raise DataFormatError(f"{path}:1: expected integer labels, got {bad[:20]!r}") from None
    if labels.size == 0:
        raise DataFormatError(f"{path}:1: expected integer labels, got an empty file")
    return labels


def label_segments(labels: np.ndarray, value: int, block: int, num_frames: int,
                   min_frames: int = 1) -> list[tuple[int, int]]:
    """``[(start, stop)]`` raw-frame ranges where the per-block ``labels`` equal ``value``."""
    hit = np.concatenate([[False], labels == value, [False]])
    edges = np.flatnonzero(np.diff(hit.astype(np.int8)))
    out = []
    for a, b in zip(edges[::2], edges[1::2]):
        start, stop = int(a) * block, min(int(b) * block, num_frames)
        if stop - start >= min_frames:
            out.append((start, stop))
    return out


def load_cmu(action: str | None = None, root=None, subjects=None, trials=None, files=None, asf=None,
             strict: bool | None = None, min_segment_frames: int = 120) -> list[Motion]:
    """CMU ASF/AMC motion by action label, or from an explicit file list.

    Args:
        action: ``walking``, ``running``, ``boxing`` (CMU index labels), ``jumping_jacks`` or
            ``jogging`` (labelled segments of the mocap6 sequences 13_29, 13_30, 14_14).
            Aliases such as ``walk``/``run``/``jog`` work.
        root: data root (see :func:`resolve_root`).
        subjects, trials: keep only these subject / trial numbers.
        files: explicit AMC paths instead of an action (relative paths are taken from the
            current directory, then from ``root``).
        asf: ASF path used for every file (default: the subject's ``NN.asf`` where it is found,
            else subject 35's, recorded as ``meta["asf_fallback"]``).
        strict: raise when any expected file is missing (default: True for explicit
            ``trials``/``files``, False for an action alone, which loads the trials present and
            raises only when none is).
        min_segment_frames: shortest mocap6 segment kept (raw 120 fps frames).

    Returns:
        One :class:`Motion` per trial (or per labelled segment), ``meta`` holding ``action``,
        ``trial``, ``subject``, ``asf`` and, for segments, ``segment`` and ``frames``.

    Raises:
        DataFormatError: missing files (listing what was expected where) or malformed files.
    """
    from .data.asf_amc import read_amc, read_asf

    if (action is None) == (files is None):
        raise InvalidValueError("load_cmu needs exactly one of action= or files=")
    strict = (trials is not None or files is not None) if strict is None else strict
    skeletons: dict[Path, object] = {}

    def skeleton(path: Path):
        if path not in skeletons:
            skeletons[path] = read_asf(path)
        return skeletons[path]

    if files is not None:
        base = None
        jobs = []
        for f in files:
            p = Path(f)
            if not p.is_file() and not p.is_absolute():
                base = base or _root_or_none(root)
                if base is not None and (base / p).is_file():
                    p = base / p
            jobs.append((p, p.stem, None))
        missing = [(str(p), [p.parent]) for p, _, _ in jobs if not p.is_file()]
        if missing:
            raise _missing_error("AMC files", missing)
        r = _root_or_none(root) or Path.cwd()
    else:
        a = _action(action)
        ids = cmu_trials(a, subjects, trials)
        if not ids:
            raise InvalidValueError(f"no CMU {a} trials match subjects={subjects} trials={trials}")
        r = resolve_root(root)
        jobs, missing = [], []
        for t in ids:
            subject = t.split("_")[0]
            p = _find(r, subject, f"{t}.amc")
            if p is None:
                missing.append((f"{t}.amc", cmu_search_dirs(r, subject)))
            else:
                jobs.append((p, t, a))
        if missing and (strict or not jobs):
            raise _missing_error(f"CMU {a} trials", missing)

    out: list[Motion] = []
    for path, trial, act in jobs:
        subject = trial.split("_")[0]
        asf_path, fallback = _asf_for(r, path, subject, asf)
        m = read_amc(path, skeleton(asf_path))
        meta = {**m.meta, "trial": trial, "subject": subject, "asf": str(asf_path), "asf_fallback": fallback}
        if act in _MOCAP6_ACTIONS:
            out.extend(_mocap6_segments(m, meta, act, path, min_segment_frames))
            continue
        if act is None:
            label = next((k for k, v in CMU_ACTIONS.items() if trial in v), None)
        else:
            label = act
        out.append(m.with_channels(m.channels, meta={**meta, "action": label}))
    return out


def _root_or_none(root) -> Path | None:
    try:
        return resolve_root(root)
    except DataFormatError:
        return None


def _mocap6_segments(m: Motion, meta: dict, action: str, path: Path, min_frames: int) -> list[Motion]:
    label_path = path.parent.parent / "truelabels" / f"{path.stem}.txt"
    if not label_path.is_file():
        raise _missing_error("mocap6 labels", [(f"{path.stem}.txt", [label_path.parent])])
    labels = _read_labels(label_path)
    expected = -(-m.num_frames // MOCAP6_BLOCK)
    if abs(labels.size - expected) > 1:
        raise DataFormatError(f"{label_path}:1: expected about {expected} labels (one per {MOCAP6_BLOCK} frames of "
                              f"{path}, {m.num_frames} frames), got {labels.size}")
    value = _MOCAP6_ACTIONS[action]
    out = []
    for k, (a, b) in enumerate(label_segments(labels, value, MOCAP6_BLOCK, m.num_frames, min_frames)):
        out.append(Motion(m.channels[a:b], m.channel_names, m.frame_rate, skeleton=m.skeleton,
                          source=f"{m.source}[{a}:{b}]",
                          meta={**meta, "action": action, "label": MOCAP6_LABELS[value], "segment": k,
                                "frames": (a, b), "labels": str(label_path)}))
    return out


def load_expmap(action: str, root=None, split: str | None = None, files=None) -> list[Motion]:
    """CMU exponential-map text files (Li et al. 2018 release) by action.

    Args:
        action: a folder name of the release (``walking``, ``running``, ``jumping``, ...).
        split: ``"train"``, ``"test"`` or None for both.
        files: explicit paths instead.

    Returns:
        One :class:`Motion` per file (T-pose row dropped by the reader), ``meta`` with
        ``action`` and ``split``.
    """
    from .data.expmap import read_expmap

    if files is not None:
        paths = [Path(f) for f in files]
        missing = [(str(p), [p.parent]) for p in paths if not p.is_file()]
        if missing:
            raise _missing_error("exp-map files", missing)
        return [read_expmap(p) for p in paths]
    a = _action(action)
    r = resolve_root(root)
    splits = ("train", "test") if split is None else (split,)
    if any(s not in ("train", "test") for s in splits):
        raise InvalidValueError(f"split must be 'train', 'test' or None, got {split!r}")
    bases = [r / "cmu_mocap" / "expmap_convseq2seq", r / "expmap_convseq2seq", r]
    out, looked = [], []
    for s in splits:
        dirs = [b / s / a for b in bases]
        looked.extend(dirs)
        d = next((d for d in dirs if d.is_dir()), None)
        if d is None:
            continue
        for p in sorted(d.glob("*.txt"), key=_natural_key):
            m = read_expmap(p)
            out.append(m.with_channels(m.channels, meta={**m.meta, "action": a, "split": s}))
    if not out:
        raise _missing_error(f"exp-map {a} files", [(f"{a}_*.txt", looked)])
    return out


def _natural_key(p: Path):
    import re

    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)]


def load_mhad(action: str, root=None, subjects=None, reps=None, kind: str = "markers", strict: bool | None = None
              ) -> list[Motion]:
    """Berkeley MHAD optical markers (``moc_sSS_aAA_rRR.txt``) or skeleton BVH (``skl_...bvh``).

    Args:
        action: an MHAD action name (:data:`MHAD_ACTIONS`: ``jumping``, ``jumping_jacks``,
            ``boxing``, ...) or number.
        subjects, reps: subject (1–12) and repetition (1–5) numbers; default all.
        kind: ``"markers"`` or ``"bvh"``.
        strict: raise when any requested file is missing (default: True when subjects and reps
            are both given, else load what is present and raise only when nothing is).
    """
    if kind not in ("markers", "bvh"):
        raise InvalidValueError(f"kind must be 'markers' or 'bvh', got {kind!r}")
    if isinstance(action, int) or str(action).isdigit():
        num = int(action)
        name = next((k for k, v in MHAD_ACTIONS.items() if v == num), None)
        if name is None:
            raise InvalidValueError(f"MHAD action numbers are 1..11, got {action}")
    else:
        name = _action(action)
        if name not in MHAD_ACTIONS:
            raise InvalidValueError(f"unknown MHAD action {action!r}; known: {', '.join(MHAD_ACTIONS)}")
        num = MHAD_ACTIONS[name]
    strict = (subjects is not None and reps is not None) if strict is None else strict
    subs = range(1, 13) if subjects is None else [int(s) for s in subjects]
    rs = range(1, 6) if reps is None else [int(x) for x in reps]
    r = resolve_root(root)
    prefix, ext = ("moc", "txt") if kind == "markers" else ("skl", "bvh")
    dirs = [r / "berkeley_mhad" / ("mocap" if kind == "markers" else "skeleton"), r / "berkeley_mhad",
            r / "mocap", r / "skeleton", r]
    if kind == "markers":
        from .data.mhad import read_mhad_markers as read
    else:
        from .data.bvh import read_bvh as read
    out, missing = [], []
    for s in subs:
        for k in rs:
            fname = f"{prefix}_s{s:02d}_a{num:02d}_r{k:02d}.{ext}"
            p = next((d / fname for d in dirs if (d / fname).is_file()), None)
            if p is None:
                missing.append((fname, dirs))
                continue
            m = read(p)
            out.append(m.with_channels(m.channels, meta={**m.meta, "action": name, "subject": s, "rep": k}))
    if missing and (strict or not out):
        raise _missing_error(f"MHAD {name} {kind} files", missing)
    return out


def demo_dataset(action: str = "walking", subjects: Sequence[int] = (1, 2, 3, 4), trials: int = 2,
                 seconds: float = 4.0, seed: int = 0, noise: float = 1.0) -> list[Motion]:
    """Embedded **synthetic** walking or running (no download): :mod:`posehmm.data.synthetic`.

    Returns ``len(subjects) * trials`` clips at 120 fps in the CMU 62-channel layout.
    """
    from .data.synthetic import ACTIONS, synthetic_gait

    a = _action(action)
    if a not in ACTIONS:
        raise InvalidValueError(f"the demo data has actions {list(ACTIONS)}, got {action!r}")
    return [synthetic_gait(a, s, k, seconds=seconds, seed=seed, noise=noise) for s in subjects for k in range(trials)]
