"""The leave-one-subject-out data the target benchmarks share (``subject_level.py``,
``trajectory_targets.py``): per fold, the pipeline fitted on the training subjects, their windows (2 s
at 30 fps, stride 10) with each window's take, and the same- and cross-subject test windows (stride 30),
as ``posehmm reproduce --protocol loso`` cuts them.

The data used here was obtained from mocap.cs.cmu.edu. The database was created with funding from
NSF EIA-0196217.
"""

from __future__ import annotations

from typing import NamedTuple


class FoldData(NamedTuple):
    fold: object
    pipeline: object
    train: list
    groups: list
    tests: dict
    motions: list


def loso_data(root, action: str):
    """Yield a :class:`FoldData` for every fold of ``action`` (under the data ``root``) that has training
    subjects; ``groups[i]`` is the index of the training take ``train[i]`` was cut from."""
    from posehmm.data.preprocess import Pipeline
    from posehmm.datasets import load_cmu
    from posehmm.experiments.loso import _windows, loso_folds

    motions = load_cmu(action, root=root, strict=False)
    by_trial: dict[str, list] = {}
    for m in motions:
        by_trial.setdefault(m.meta["trial"], []).append(m)
    for fold in loso_folds(action, list(by_trial)):
        if not fold.train:
            continue
        train_m = [m for t in fold.train for m in by_trial[t]]
        pipeline = Pipeline.fit(train_m, window=60, stride=30)
        train, groups = [], []
        for i, m in enumerate(train_m):
            ws = _windows(pipeline, [m], 10)
            train += ws
            groups += [i] * len(ws)
        tests = {g: _windows(pipeline, [m for t in trials for m in by_trial[t]], 30)
                 for g, trials in (("same", fold.same_subject), ("cross", fold.cross_subject))}
        yield FoldData(fold, pipeline, train, groups, tests, motions)


class Rows(dict):
    """``rows[model][metric]`` lists of values; :meth:`add` appends one."""

    def add(self, name: str, key: str, value) -> None:
        self.setdefault(name, {}).setdefault(key, []).append(value)


def loso_arguments(ap) -> None:
    """The options every target benchmark takes: ``--data-dir``, ``--actions``, ``--seeds``, ``--states``."""
    ap.add_argument("--data-dir", default="../shared/data")
    ap.add_argument("--actions", nargs="+", default=["walking"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    ap.add_argument("--states", type=int, default=10)
