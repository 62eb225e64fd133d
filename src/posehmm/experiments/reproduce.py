"""``posehmm reproduce``: the paper's experiments end to end on a motion-capture directory.

For every action found under the data directory it fits the preprocessing pipeline on a
documented, trial-disjoint training split, trains HMM, HHMM-M and HHMM-A for a sweep over the
number of states Q and several seeds, and the baselines CRBM, ERD, GPDM and TSBN (which have no Q)
on the first ``baseline_seeds`` seeds, and evaluates

* missing-body-part reconstruction (left leg and right arm hidden for the first half of each
  test window; PCC and MSE in z-units; Tables 1-2 and Fig. 1a),
* per-frame held-out log-likelihood (Fig. 1c),
* synthesis: average largest SSIM against the other generated sequences and against the
  training windows, plus the Training row (Tables 3-4).

Splits (see :data:`SPLITS`): walking trains on 35_01-35_08 and tests on 35_09, 35_10 (same
subject) and 02_02 (another subject); running trains on 35_17, 35_18 and tests on 35_20 and 09_07
(another subject); boxing has one long trial (13_17): the first 70 % of its windows train and
the rest test (time-disjoint); jumping jacks train on the labelled segments of 13_29 and 13_30
and test on those of 14_14 (another subject). Table 1b reports the same- and cross-subject
windows apart, scored from the same imputations.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .. import registry
from ..errors import InvalidValueError
from ..runtime import require_x64
from .figures import FIGURE_FORMATS, animate_samples, fig1
from .protocol import evaluate_likelihood, evaluate_reconstruction, evaluate_synthesis, json_safe, reconstruct_hidden
from .tables import (HIDE_PARTS, PAPER, RECOMMENDED_SUFFIX, baseline_kinds, build_tables, kind_of, label, mean_std,
                     method_keys, write_outputs)

__all__ = ["SPLITS", "PAPER", "ReproduceConfig", "reproduce", "fit_method"]


@dataclass(frozen=True)
class Split:
    """A trial-disjoint split of one CMU action (``time_split``: fraction of windows for training
    when a single trial must serve both)."""

    action: str
    train: tuple[str, ...]
    test: tuple[str, ...]
    cross_subject: tuple[str, ...] = ()
    time_split: float | None = None


SPLITS: dict[str, Split] = {
    "walking": Split("walking", tuple(f"35_{i:02d}" for i in range(1, 9)), ("35_09", "35_10", "02_02"),
                     cross_subject=("02_02",)),
    "running": Split("running", ("35_17", "35_18"), ("35_20", "09_07"), cross_subject=("09_07",)),
    "boxing": Split("boxing", ("13_17",), ("13_17",), time_split=0.7),
    "jumping_jacks": Split("jumping_jacks", ("13_29", "13_30"), ("14_14",), cross_subject=("14_14",)),
}

FIGURE_METHOD = "hhmm-m"
"""The method whose reconstructions the figures show (the paper's maximum-likelihood HHMM)."""
ANIMATION_PREFERENCE = ("hhmm-a", "hhmm-m", "hmm")
"""The method whose samples are animated: the first of these that ran."""


@dataclass
class ReproduceConfig:
    """Settings of :func:`reproduce` (all recorded in the results JSON)."""

    states: tuple[int, ...] = (3, 5, 8, 10, 12, 15, 20)
    table_states: int = 10
    seeds: tuple[int, ...] = (0, 1, 2)
    methods: tuple[str, ...] = ("hmm", "hhmm-m", "hhmm-a", "crbm", "erd", "gpdm", "tsbn")
    sweep_methods: tuple[str, ...] = ("hmm", "hhmm-m", "hhmm-a")
    recommended: tuple[str, ...] = ("hmm", "hhmm-m")
    """Kinds of ``methods`` that also run with their recommended options (what ``posehmm fit`` uses
    without ``--paper``; :attr:`~posehmm.registry.KindInfo.recommended`), at the table's Q, as rows
    ``"<kind>+recommended"`` beside the paper's model."""
    actions: tuple[str, ...] | None = None
    window: int = 60
    train_stride: int = 10
    test_stride: int = 30
    adversarial_epochs: int = 30
    baseline_seeds: int = 3
    baseline_options: dict = field(default_factory=dict)
    num_generated: int = 100
    animate: bool = True
    figure_format: str = "png"
    jobs: int = 1
    """Actions run in parallel worker processes (the numbers do not depend on it)."""

    def validate(self) -> None:
        """Reject bad settings before any data is read or any model is fitted."""
        # one vocabulary: aliases (ml, adversarial) become the canonical kinds; unknown names raise
        self.methods = tuple(registry.canonical(m) for m in self.methods)
        self.recommended = tuple(registry.canonical(m) for m in self.recommended)
        bad = [m for m in self.recommended if not registry.info(m).recommended]
        if bad:
            raise InvalidValueError(f"recommended: {', '.join(bad)} has no recommended options")
        self.sweep_methods = tuple(registry.canonical(m) for m in self.sweep_methods)
        if not self.methods:
            raise InvalidValueError("no methods to run")
        for q in (*self.states, self.table_states):
            if int(q) < 1:
                raise InvalidValueError(f"numbers of states must be >= 1, got {q}")
        if not self.seeds:
            raise InvalidValueError("at least one seed is needed")
        if self.baseline_seeds < 1:
            raise InvalidValueError(f"baseline_seeds must be >= 1, got {self.baseline_seeds}")
        for m, opts in self.baseline_options.items():
            if m not in baseline_kinds():
                raise InvalidValueError(f"baseline_options: unknown baseline {m!r}; choose from {', '.join(baseline_kinds())}")
            if not isinstance(opts, dict):
                raise InvalidValueError(f"baseline_options[{m!r}] must be a dict of constructor arguments")
            registry.check_options(m, opts, what="argument")
        if self.adversarial_epochs < 1:
            raise InvalidValueError(f"adversarial epochs must be >= 1, got {self.adversarial_epochs}")
        if self.window < 7 or self.train_stride < 1 or self.test_stride < 1:
            raise InvalidValueError(f"window must be >= 7 frames (SSIM) and strides >= 1, got window={self.window}, "
                                    f"strides {self.train_stride}/{self.test_stride}")
        if isinstance(self.jobs, bool) or not isinstance(self.jobs, int) or self.jobs < 1:
            raise InvalidValueError(f"jobs must be an int >= 1, got {self.jobs!r}")
        if self.figure_format not in FIGURE_FORMATS:
            raise InvalidValueError(f"figure_format must be one of {', '.join(FIGURE_FORMATS)}, got {self.figure_format!r}")
        if self.num_generated < 2:
            raise InvalidValueError(f"num_generated must be >= 2, got {self.num_generated}")
        for a in self.actions or ():
            if a not in SPLITS:
                raise InvalidValueError(f"unknown action {a!r}; known: {', '.join(SPLITS)}")

    @classmethod
    def quick(cls) -> "ReproduceConfig":
        return cls(states=(5, 10), table_states=10, seeds=(0,), methods=("hmm", "hhmm-m", "hhmm-a"),
                   sweep_methods=("hmm", "hhmm-m"), adversarial_epochs=3, num_generated=20)


# --------------------------------------------------------------------------------------------- data


def _windows_by_trial(pipeline, motions, stride: int) -> dict[str, list[np.ndarray]]:
    from dataclasses import replace

    pipe = replace(pipeline, config=replace(pipeline.config, stride=stride))
    out: dict[str, list[np.ndarray]] = {}
    for m in motions:
        trial = m.meta.get("trial", m.source)
        out.setdefault(trial, []).extend(pipe.transform_many([m]))
    return out


def load_action(split: Split, root: Path, window: int, train_stride: int, test_stride: int):
    """Load, split and preprocess one action.

    Returns ``(pipeline, train_windows, test_windows, cross_subject, skeleton, reference)``:
    ``cross_subject`` are the indices into ``test_windows`` of the windows from another subject;
    ``reference`` are non-overlapping training windows (the synthesis reference and Training row;
    overlapping windows would make every training window its own near-duplicate).
    """
    from ..data.preprocess import Pipeline
    from ..datasets import load_cmu

    trials = sorted(set(split.train) | set(split.test))
    motions = load_cmu(split.action, root=root, trials=None, strict=False)
    motions = [m for m in motions if m.meta.get("trial") in trials]
    if not motions:
        raise InvalidValueError(f"no {split.action} trials of the split found under {root}")
    if split.time_split is not None:
        cut_motions = []
        for m in motions:
            k = int(round(m.num_frames * split.time_split))
            cut_motions.append((m.with_channels(m.channels[:k], meta={**m.meta, "part": "train"}),
                                m.with_channels(m.channels[k:], meta={**m.meta, "part": "test"})))
        train_m = [a for a, _ in cut_motions]
        test_m = [b for _, b in cut_motions]
    else:
        train_m = [m for m in motions if m.meta.get("trial") in split.train]
        test_m = [m for m in motions if m.meta.get("trial") in split.test]
    if not train_m or not test_m:
        raise InvalidValueError(f"{split.action}: the split needs training and test trials, found "
                                f"train={[m.meta.get('trial') for m in train_m]}, test={[m.meta.get('trial') for m in test_m]}")
    pipeline = Pipeline.fit(train_m, window=window, stride=test_stride)
    train = [w for ws in _windows_by_trial(pipeline, train_m, train_stride).values() for w in ws]
    test_by = _windows_by_trial(pipeline, test_m, test_stride)
    test, cross = [], []
    for t, ws in test_by.items():
        if t in split.cross_subject:
            cross.extend(range(len(test), len(test) + len(ws)))
        test.extend(ws)
    reference = [w for ws in _windows_by_trial(pipeline, train_m, window).values() for w in ws]
    return pipeline, train, test, cross, train_m[0].skeleton, reference


# ------------------------------------------------------------------------------------------ methods


def kind_options(method: str, *, baseline_options: dict | None = None, adversarial_epochs: int | None = None,
                 adversarial_options: dict | None = None) -> dict:
    """The constructor options a protocol passes to a kind: ``baseline_options[kind]``, and, for a
    kind with an adversarial stage (an :class:`~posehmm.configs.adversarial.AdversarialConfig`
    among its configs), ``epochs`` and ``adversarial_options``."""
    from ..configs.adversarial import AdversarialConfig

    kind = registry.canonical(method)
    options = dict((baseline_options or {}).get(kind, {}))
    if AdversarialConfig in registry.config_classes(kind):
        if adversarial_epochs is not None:
            options["epochs"] = int(adversarial_epochs)
        options.update(adversarial_options or {})
    return options


def fit_method(method: str, num_states: int, train: Sequence[np.ndarray], seed: int, *, init_model=None,
               options: dict | None = None, centre: bool = False, scale_floor: float = 0.0):
    """Train one model kind (:mod:`posehmm.registry`) on model-space windows; returns the fitted model.

    The windows are cast to the kind's dtype (:attr:`~posehmm.registry.KindInfo.dtype`);
    ``num_states`` sizes the HMM family (the baselines keep their size unless ``options`` sets it);
    ``options`` are constructor arguments of the kind (checked against its config's bounds; see
    :func:`kind_options`); ``init_model`` is the fitted model of the kind this one starts from
    (:attr:`~posehmm.registry.KindInfo.starts_from`; else it fits its own); ``centre`` and
    ``scale_floor`` are the per-sequence transform options of the kinds that take them.
    """
    kind = registry.canonical(method)
    entry = registry.info(kind)
    options = dict(options or {})
    if centre:
        if not registry.takes(kind, "centre"):
            raise InvalidValueError(f"centre: not supported by {kind}")
        options.update(centre=True, scale_floor=float(scale_floor))
    model = registry.create(kind, num_states=num_states, seed=seed, **registry.check_options(kind, options))
    data = [np.asarray(w, np.dtype(entry.dtype)) for w in train]
    start = {"init": init_model} if entry.starts_from is not None else {}
    return model.fit(data, progress=False, **start)


def _recon(model, test, groups, subsets: dict[str, list[int]] | None = None) -> dict:
    """Reconstruction scores per hidden body part and their mean over parts; with ``subsets``
    (named window indices) also ``out["subsets"][name]`` in the same layout, from the same imputations."""
    out, sub_out = {}, {name: {} for name, idx in (subsets or {}).items() if idx}
    for part in HIDE_PARTS:
        idx = groups.get(part, [])
        if idx:
            res = evaluate_reconstruction(model, test, idx, subsets=subsets)
            for name, r in res.pop("subsets", {}).items():
                sub_out[name][part] = r
            out[part] = res

    def mean_over_parts(d: dict) -> dict:
        pcc = [v["pcc"] for v in d.values()]
        mse = [v["mse"] for v in d.values()]
        return {"pcc": float(np.mean(pcc)) if pcc else float("nan"),
                "mse": float(np.mean(mse)) if mse else float("nan")}

    out["mean"] = mean_over_parts(out)
    for name, d in sub_out.items():
        d["mean"] = mean_over_parts(d)
    if sub_out:
        out["subsets"] = sub_out
    return out


def _strip(rec: dict) -> dict:
    """Reconstruction results without the per-sequence detail (kept small in the JSON)."""
    return {k: (_strip(v) if k == "subsets" else
                {kk: vv for kk, vv in v.items() if kk != "per_sequence"} if isinstance(v, dict) else v)
            for k, v in rec.items()}


# ------------------------------------------------------------------------------------------- driver


def _worker_init() -> None:
    """A ``reproduce --jobs`` worker: float64, as in the parent."""
    from ..runtime import enable_x64

    enable_x64()


def _run_action(a: str, cfg: "ReproduceConfig", root: Path, out: Path, log) -> tuple[str, dict | None, str | None]:
    """One action of :func:`reproduce`: ``(action, results or None, reason it was skipped or None)``.
    Writes the action's figures and animations into ``out``."""
    if log == "stderr":                           # in a worker process: progress lines to stderr
        import sys

        def log(s):
            print(s, file=sys.stderr, flush=True)
    elif log is None:
        def log(s):
            pass
    table_q = cfg.table_states
    split = SPLITS[a]
    t_load = time.perf_counter()
    try:
        pipeline, train, test, cross, skeleton, reference = load_action(split, root, cfg.window, cfg.train_stride, cfg.test_stride)
    except Exception as exc:  # noqa: BLE001 - an absent action is reported, not fatal
        from ..errors import PosehmmError

        if not isinstance(exc, PosehmmError):
            raise
        reason = str(exc).splitlines()[0]
        log(f"[{a}] skipped: {reason}")
        return a, None, reason
    load_s = time.perf_counter() - t_load
    groups = pipeline.channel_groups()
    same = [i for i in range(len(test)) if i not in set(cross)]
    subsets = {"cross_subject": cross, "same_subject": same} if cross else None
    log(f"[{a}] {len(train)} training windows, {len(test)} test windows ({len(cross)} cross-subject), "
        f"D={pipeline.feature_dim}")
    act = {"num_train": len(train), "num_test": len(test), "num_cross_subject": len(cross),
           "feature_dim": pipeline.feature_dim, "runs": [], "sweep": {}, "table": {}}
    from ..metrics.synthesis import ssim_training

    act["ssim_training"] = float(ssim_training(reference))
    q_values = sorted(set(cfg.states) | {table_q})
    animated = next((m for m in ANIMATION_PREFERENCE if m in cfg.methods), cfg.methods[-1])
    for method in method_keys(asdict(cfg)):
        kind = kind_of(method)
        is_baseline = kind in baseline_kinds()
        qs = q_values if method in cfg.sweep_methods and not is_baseline else [table_q]
        table_seeds = cfg.seeds[:cfg.baseline_seeds] if is_baseline else cfg.seeds
        for q in qs:
            # The sweep runs the first seed; the table's Q runs every seed (baselines, which have
            # no Q, run the first baseline_seeds seeds).
            for seed in (table_seeds if q == table_q else cfg.seeds[:1]):
                t0 = time.perf_counter()
                init, start = None, registry.info(kind).starts_from
                if start is not None:
                    prev = [r for r in act["runs"] if r["method"] == start and r["states"] == q and r["seed"] == seed]
                    init = prev[0].get("_model") if prev else None
                options = kind_options(kind, baseline_options=cfg.baseline_options,
                                       adversarial_epochs=cfg.adversarial_epochs)
                if method.endswith(RECOMMENDED_SUFFIX):
                    options.update(registry.info(kind).recommended)
                model = fit_method(kind, q, train, seed, init_model=init, options=options)
                fit_s = time.perf_counter() - t0
                phase = {"fit": fit_s}
                t0 = time.perf_counter()
                rec = _strip(_recon(model, test, groups, subsets))
                phase["reconstruction"] = time.perf_counter() - t0
                subs = rec.pop("subsets", {})
                run = {"method": method, "states": q, "seed": seed, "fit_seconds": fit_s,
                       "seconds": phase, "reconstruction": rec}
                for name, r in subs.items():
                    run[f"reconstruction_{name}"] = r
                if model.has_likelihood:
                    t0 = time.perf_counter()
                    run["likelihood"] = {k: v for k, v in evaluate_likelihood(model, test).items()
                                         if k != "per_sequence"}
                    phase["likelihood"] = time.perf_counter() - t0
                if q == table_q:
                    t0 = time.perf_counter()
                    syn, gen = evaluate_synthesis(model, cfg.num_generated, cfg.window, reference, seed=seed)
                    phase["synthesis"] = time.perf_counter() - t0
                    run["synthesis"] = syn
                    if cfg.animate and seed == cfg.seeds[0] and method == animated:
                        act["_animation"] = (method, gen[:3])
                if method == FIGURE_METHOD or any(registry.info(m).starts_from == method for m in cfg.methods):
                    run["_model"] = model
                act["runs"].append(run)
                log(f"[{a}] {method:7s} Q={q:2d} seed={seed}: PCC {rec['mean']['pcc']:.4f} "
                    f"MSE {rec['mean']['mse']:.4f}" +
                    (f" LL/frame {run['likelihood']['per_frame_log_likelihood']:.2f}" if "likelihood" in run else "") +
                    f" ({fit_s:.1f} s)")
    _summarise(act, cfg)
    t_fig = time.perf_counter()
    fig1(out / f"fig1_{a}.{cfg.figure_format}", a, act, table_q)
    act["figure"] = f"fig1_{a}.{cfg.figure_format}"
    anim = act.pop("_animation", None)
    if anim is not None:
        try:
            animate_samples(out / f"generated_{a}.gif", pipeline, anim[1], skeleton,
                     [f"{a}: {label(anim[0])} sample {i + 1}" for i in range(len(anim[1]))])
            act["animation"] = f"generated_{a}.gif"
        except Exception as exc:  # noqa: BLE001 - an animation failure must not lose the numbers
            act["animation_error"] = f"{type(exc).__name__}: {exc}"
    best = [r for r in act["runs"] if r["method"] == FIGURE_METHOD and r["states"] == table_q]
    if best and groups.get("left_leg"):
        try:
            from ..viz.reconstruction import plot_reconstruction

            idx = groups["left_leg"]
            cross_set = set((subsets or {}).get("cross_subject", []))
            order = sorted(range(len(test)), key=lambda i: i not in cross_set)[:4]   # cross-subject first
            triplets = reconstruct_hidden(best[0]["_model"], [test[i] for i in order], idx)
            plot_reconstruction(triplets, out / f"reconstruction_{a}.{cfg.figure_format}",
                                channel_names=pipeline.feature_names,
                                frame_rate=pipeline.frame_rate,
                                titles=[("cross-subject " if i in cross_set else "") + f"window {i}" for i in order])
            act["reconstruction_figure"] = f"reconstruction_{a}.{cfg.figure_format}"
            if cfg.animate and skeleton is not None:
                from ..viz.reconstruction import animate_reconstruction

                animate_reconstruction(pipeline, triplets[0][0], triplets[0][1], idx, skeleton,
                                       out / f"reconstruction_{a}.gif", part="left leg")
                act["reconstruction_animation"] = f"reconstruction_{a}.gif"
        except Exception as exc:  # noqa: BLE001 - a figure failure must not lose the numbers
            act["reconstruction_figure_error"] = f"{type(exc).__name__}: {exc}"
    for r in act["runs"]:
        r.pop("_model", None)
    act["seconds"] = {"load": load_s, "figures": time.perf_counter() - t_fig}
    return a, act, None

def reproduce(data_dir, out_dir, config: ReproduceConfig | None = None, *,
              log: Callable[[str], None] | None = print) -> dict:
    """Run every experiment on the actions found in ``data_dir`` and write the results to ``out_dir``.
    ``log`` receives the progress lines (None: silent).

    Writes ``results.json`` (every number and the configuration), ``tables.md``, one CSV per table,
    ``fig1_<action>.png`` (reconstruction and log-likelihood versus Q) and, with ``animate``,
    ``generated_<action>.gif``. Returns the results dict.
    """
    from ..datasets import resolve_root

    require_x64("reproduce")

    cfg = config or ReproduceConfig()
    cfg.validate()
    root = resolve_root(data_dir)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    names = cfg.actions or tuple(SPLITS)
    results: dict = {"config": json_safe(asdict(cfg)), "data_dir": str(root), "actions": {},
                     "splits": {a: json_safe(asdict(SPLITS[a])) for a in names if a in SPLITS}, "skipped": {}}
    for a in names:
        if a not in SPLITS:
            raise InvalidValueError(f"unknown action {a!r}; known: {', '.join(SPLITS)}")
    jobs = min(int(cfg.jobs), len(names))
    if jobs > 1:
        from concurrent.futures import ProcessPoolExecutor
        from multiprocessing import get_context

        with ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"),
                                 initializer=_worker_init) as pool:
            outcomes = list(pool.map(_run_action, names, [cfg] * len(names), [root] * len(names),
                                     [out] * len(names), [None if log is None else "stderr"] * len(names)))
    else:
        outcomes = [_run_action(a, cfg, root, out, log) for a in names]
    for a, act, reason in outcomes:
        if act is None:
            results["skipped"][a] = reason
        else:
            results["actions"][a] = act
    if not results["actions"]:
        raise InvalidValueError(f"no action of {', '.join(names)} could be loaded from {root}: "
                                + "; ".join(f"{k}: {v}" for k, v in results["skipped"].items()))
    results["seconds"] = time.perf_counter() - start
    results["tables"] = build_tables(results)
    write_outputs(out, results)
    return results


def _summarise(act: dict, cfg: ReproduceConfig) -> None:
    """Mean ± std over seeds at the table Q, and sweep curves (mean over seeds) per method."""
    for method in method_keys(asdict(cfg)):
        runs = [r for r in act["runs"] if r["method"] == method]
        table = [r for r in runs if r["states"] == cfg.table_states]
        if not table:
            continue
        entry = {
            "pcc": mean_std([r["reconstruction"]["mean"]["pcc"] for r in table]),
            "mse": mean_std([r["reconstruction"]["mean"]["mse"] for r in table]),
            "ssim_vs_generated": mean_std([r["synthesis"]["ssim_vs_generated"] for r in table if "synthesis" in r]),
            "ssim_vs_reference": mean_std([r["synthesis"]["ssim_vs_reference"] for r in table if "synthesis" in r]),
        }
        for part in HIDE_PARTS:
            vals = [r["reconstruction"].get(part) for r in table]
            if all(v is not None for v in vals):
                entry[f"{part}_pcc"] = mean_std([v["pcc"] for v in vals])
                entry[f"{part}_mse"] = mean_std([v["mse"] for v in vals])
        for name in ("cross_subject", "same_subject"):
            sub = [r[f"reconstruction_{name}"]["mean"] for r in table if f"reconstruction_{name}" in r]
            if sub:
                entry[f"{name}_pcc"] = mean_std([c["pcc"] for c in sub])
                entry[f"{name}_mse"] = mean_std([c["mse"] for c in sub])
        if all("likelihood" in r for r in table):
            entry["log_likelihood"] = mean_std([r["likelihood"]["per_frame_log_likelihood"] for r in table])
        act["table"][method] = entry
        curves = {}
        for q in sorted({r["states"] for r in runs}):
            rq = [r for r in runs if r["states"] == q]
            pcc = mean_std([r["reconstruction"]["mean"]["pcc"] for r in rq])
            mse = mean_std([r["reconstruction"]["mean"]["mse"] for r in rq])
            ll = mean_std([r["likelihood"]["per_frame_log_likelihood"] for r in rq if "likelihood" in r])
            curves[str(q)] = {"pcc": pcc[0], "mse": mse[0], "log_likelihood": ll[0], "pcc_std": pcc[1],
                              "mse_std": mse[1], "log_likelihood_std": ll[1], "num_seeds": len(rq)}
        act["sweep"][method] = curves


