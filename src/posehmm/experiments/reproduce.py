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

import csv
import io
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .. import registry
from ..errors import InvalidValueError
from ..runtime import require_x64
from .protocol import evaluate_likelihood, evaluate_reconstruction, evaluate_synthesis, json_safe, reconstruct_hidden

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

# Supplement Tables 1 and 3 (CMU), verbatim.
PAPER = {
    "pcc": {"walking": {"hmm": 0.5108, "gpdm": 0.7018, "erd": 0.5988, "tsbn": 0.7991, "hhmm-m": 0.7327, "hhmm-a": 0.8520},
            "running": {"hmm": 0.4291, "gpdm": 0.6811, "erd": 0.5716, "tsbn": 0.6735, "hhmm-m": 0.6472, "hhmm-a": 0.7576},
            "boxing": {"hmm": 0.2948, "gpdm": 0.7089, "erd": 0.8343, "tsbn": 0.8675, "hhmm-m": 0.6912, "hhmm-a": 0.8413}},
    "mse": {"walking": {"hmm": 0.9233, "gpdm": 0.1470, "erd": 0.6050, "tsbn": 0.1846, "hhmm-m": 0.1690, "hhmm-a": 0.1037},
            "running": {"hmm": 1.2206, "gpdm": 0.3723, "erd": 0.8448, "tsbn": 0.5181, "hhmm-m": 0.5061, "hhmm-a": 0.3153},
            "boxing": {"hmm": 1.0714, "gpdm": 0.2071, "erd": 0.2474, "tsbn": 0.1259, "hhmm-m": 0.2719, "hhmm-a": 0.1476}},
    "ssim": {"running": {"crbm": 0.8295, "erd": 0.3959, "tsbn": 0.3390, "hhmm-m": 0.4367, "hhmm-a": 0.2326, "training": 0.0931},
             "walking": {"crbm": 0.8276, "erd": 0.1921, "tsbn": 0.1342, "hhmm-m": 0.3516, "hhmm-a": 0.2114, "training": 0.0778},
             "boxing": {"crbm": 0.4735, "erd": 0.1301, "tsbn": 0.1804, "hhmm-m": 0.2562, "hhmm-a": 0.1087, "training": 0.0657}},
}

# Labels of the rows only the paper has; every model kind's label comes from the registry.
PAPER_LABELS = {"tsbn": "TSBN", "training": "Training"}
HIDE_PARTS = ("left_leg", "right_arm")


def label(method: str) -> str:
    """The table label of a model kind (the registry's), of a paper-only row, or of a kind with
    per-sequence centring (``"hhmm-m+centre"``)."""
    if method.endswith("+centre"):
        return label(method[: -len("+centre")]) + " + centring"
    if method.endswith("+standardise"):
        return label(method[: -len("+standardise")]) + " + standardising"
    return PAPER_LABELS.get(method) or registry.info(method).label


def baseline_kinds() -> tuple[str, ...]:
    """The registered kinds without a number of states (the comparison baselines)."""
    return tuple(k for k in registry.kinds() if not registry.info(k).uses_states)
# Column order of the tables: ours first, then every method the paper reports for that metric.
PAPER_ORDER = ("hmm", "gpdm", "erd", "tsbn", "crbm", "hhmm-m", "hhmm-a", "training")


@dataclass
class ReproduceConfig:
    """Settings of :func:`reproduce` (all recorded in the results JSON)."""

    states: tuple[int, ...] = (3, 5, 8, 10, 12, 15, 20)
    table_states: int = 10
    seeds: tuple[int, ...] = (0, 1, 2)
    methods: tuple[str, ...] = ("hmm", "hhmm-m", "hhmm-a", "crbm", "erd", "gpdm", "tsbn")
    sweep_methods: tuple[str, ...] = ("hmm", "hhmm-m", "hhmm-a")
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
            import inspect

            allowed = set(inspect.signature(registry.model_class(m)).parameters) - {"seed"}
            unknown = sorted(set(opts) - allowed)
            if unknown:
                raise InvalidValueError(f"baseline_options[{m!r}]: unknown argument(s) {', '.join(unknown)}; "
                                        f"{m} takes {', '.join(sorted(allowed))}")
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


# Baselines trained in float32 (neural networks, CD learning); GPDM's GP algebra stays float64.
_FLOAT32_BASELINES = ("crbm", "erd", "tsbn")


def fit_method(method: str, num_states: int, train: Sequence[np.ndarray], seed: int, *,
               adversarial_epochs: int = 30, init_model=None, baseline_options: dict | None = None,
               centre: bool = False, scale_floor: float = 0.0, adversarial_options: dict | None = None):
    """Train one model kind (:mod:`posehmm.registry`) on model-space windows; returns the fitted model.

    ``num_states`` is ignored by the baselines; ``baseline_options`` are keyword arguments of the
    baseline's constructor (e.g. ``{"num_steps": 500}`` for ERD); ``init_model`` is the fitted
    HHMM-M an HHMM-A run starts from (else it fits its own); ``centre`` and ``scale_floor`` are the
    HMM family's per-sequence transform options; ``adversarial_options`` are extra
    :class:`~posehmm.learn.adversarial.AdversarialConfig` fields for HHMM-A.
    """
    kind = registry.canonical(method)
    options = {"centre": True, "scale_floor": float(scale_floor)} if centre else {}
    if centre and not registry.model_class(kind).per_sequence_transform:
        raise InvalidValueError(f"centre: not supported by {kind}")
    if kind == "hhmm-a":
        model = registry.create(kind, num_states=num_states, seed=seed, epochs=adversarial_epochs, **options,
                                **(adversarial_options or {}))
        return model.fit(list(train), init=init_model)
    if registry.info(kind).uses_states:
        return registry.create(kind, num_states=num_states, seed=seed, **options).fit(train)
    model = registry.create(kind, num_states=num_states, seed=seed, **(baseline_options or {}))
    dtype = np.float32 if kind in _FLOAT32_BASELINES else np.float64
    return model.fit([np.asarray(w, dtype) for w in train], progress=False)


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


# ------------------------------------------------------------------------------------------- tables


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and population std of the finite values (std NaN when fewer than two: no spread to show)."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return float("nan"), float("nan")
    return float(v.mean()), (float(v.std()) if v.size > 1 else float("nan"))


def _fmt(m: float, s: float | None = None) -> str:
    if not np.isfinite(m):
        return "–"
    return f"{m:.4f}" if s is None or not np.isfinite(s) else f"{m:.4f} ± {s:.4f}"


def _paper_methods(metric: str, actions: Sequence[str]) -> list[str]:
    """Methods the paper reports for ``metric`` on any of ``actions``, in :data:`PAPER_ORDER`."""
    have = {m for a in actions for m in PAPER[metric].get(a, {})}
    return [m for m in PAPER_ORDER if m in have]


def _paper_cell(metric: str, action: str, method: str) -> str:
    p = PAPER[metric].get(action, {}).get(method)
    return f"{p:.4f}" if p is not None else "–"


def build_tables(results: dict) -> dict[str, list[list[str]]]:
    """Tables 1 (PCC, MSE), 1b (same- vs cross-subject) and 3 (SSIM) as rows of strings: ours as
    mean ± std over seeds with the paper's number in brackets, then the paper's numbers for the
    methods that did not run."""
    tables: dict[str, list[list[str]]] = {}
    actions = list(results["actions"])
    methods = list(results["config"]["methods"])

    def ours(metric, a, m, key):
        res = results["actions"][a]["table"]
        if m not in res:
            return "–"
        cell = _fmt(*res[m][key])
        p = PAPER[metric].get(a, {}).get(m)
        return cell if p is None else f"{cell} [{p:.4f}]"

    for metric in ("pcc", "mse"):
        paper = [m for m in _paper_methods(metric, actions) if m not in methods]
        head = ["action"] + [f"{label(m)} (ours [paper])" for m in methods] + \
               [f"{label(m)} (paper)" for m in paper]
        rows = [head]
        for a in actions:
            row = [a] + [ours(metric, a, m, metric) for m in methods]
            rows.append(row + [_paper_cell(metric, a, m) for m in paper])
        tables[f"table1_{metric}"] = rows
    head = ["action", "test windows"] + [f"{label(m)} PCC / MSE" for m in methods]
    rows = [head]
    for a in actions:
        act = results["actions"][a]
        for name, n in (("same_subject", act["num_test"] - act["num_cross_subject"]),
                        ("cross_subject", act["num_cross_subject"])):
            if not n or not any(f"{name}_pcc" in act["table"].get(m, {}) for m in methods):
                continue
            row = [f"{a} ({name.replace('_', '-')})", str(n)]
            for m in methods:
                e = act["table"].get(m, {})
                row.append(f"{_fmt(e[f'{name}_pcc'][0])} / {_fmt(e[f'{name}_mse'][0])}" if f"{name}_pcc" in e else "–")
            rows.append(row)
    if len(rows) > 1:
        tables["table1_subjects"] = rows
    paper = [m for m in _paper_methods("ssim", actions) if m not in methods]
    head = ["action"] + [f"{label(m)} (ours [paper])" for m in methods] + ["Training (ours)"] + \
           [f"{label(m)} (paper)" for m in paper if m != "training"] + ["Training (paper)"]
    rows = [head]
    for a in actions:
        row = [a] + [ours("ssim", a, m, "ssim_vs_generated") for m in methods]
        row.append(_fmt(results["actions"][a]["ssim_training"]))
        row += [_paper_cell("ssim", a, m) for m in paper if m != "training"]
        row.append(_paper_cell("ssim", a, "training"))
        rows.append(row)
    tables["table3_ssim"] = rows
    return tables


def _markdown(rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(rows[0]) + " |", "|" + "---|" * len(rows[0])]
    out += ["| " + " | ".join(r) + " |" for r in rows[1:]]
    return "\n".join(out)


def _atomic_write(path: Path, data: bytes) -> None:
    from .._files import atomic_write

    atomic_write(path, lambda f: f.write(data))


# ------------------------------------------------------------------------------------------- driver


def _worker_init() -> None:
    """A ``reproduce --jobs`` worker: float64, as in the parent."""
    from ..runtime import enable_x64

    enable_x64()


def _run_action(a: str, cfg: "ReproduceConfig", root: Path, out: Path, log) -> tuple[str, dict | None, str | None]:
    """One action of :func:`reproduce`: ``(action, results or None, reason it was skipped or None)``.
    Writes the action's figures and animations into ``out``."""
    if log is None:                               # in a worker process: progress lines to stderr
        import sys

        def log(s):
            print(s, file=sys.stderr, flush=True)
    table_q = cfg.table_states
    split = SPLITS[a]
    try:
        pipeline, train, test, cross, skeleton, reference = load_action(split, root, cfg.window, cfg.train_stride, cfg.test_stride)
    except Exception as exc:  # noqa: BLE001 - an absent action is reported, not fatal
        from ..errors import PosehmmError

        if not isinstance(exc, PosehmmError):
            raise
        reason = str(exc).splitlines()[0]
        log(f"[{a}] skipped: {reason}")
        return a, None, reason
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
    animated = next((m for m in ("hhmm-a", "hhmm-m", "hmm") if m in cfg.methods), cfg.methods[-1])
    for method in cfg.methods:
        is_baseline = method in baseline_kinds()
        qs = q_values if method in cfg.sweep_methods and not is_baseline else [table_q]
        table_seeds = cfg.seeds[:cfg.baseline_seeds] if is_baseline else cfg.seeds
        for q in qs:
            # The sweep runs the first seed; the table's Q runs every seed (baselines, which have
            # no Q, run the first baseline_seeds seeds).
            for seed in (table_seeds if q == table_q else cfg.seeds[:1]):
                t0 = time.perf_counter()
                init = None
                if method == "hhmm-a":
                    prev = [r for r in act["runs"] if r["method"] == "hhmm-m" and r["states"] == q and r["seed"] == seed]
                    init = prev[0].get("_model") if prev else None
                model = fit_method(method, q, train, seed, adversarial_epochs=cfg.adversarial_epochs,
                                   init_model=init, baseline_options=cfg.baseline_options.get(method))
                fit_s = time.perf_counter() - t0
                rec = _strip(_recon(model, test, groups, subsets))
                subs = rec.pop("subsets", {})
                run = {"method": method, "states": q, "seed": seed, "fit_seconds": fit_s,
                       "reconstruction": rec}
                for name, r in subs.items():
                    run[f"reconstruction_{name}"] = r
                if model.has_likelihood:
                    run["likelihood"] = {k: v for k, v in evaluate_likelihood(model, test).items()
                                         if k != "per_sequence"}
                if q == table_q:
                    syn, gen = evaluate_synthesis(model, cfg.num_generated, cfg.window, reference, seed=seed)
                    run["synthesis"] = syn
                    if cfg.animate and seed == cfg.seeds[0] and method == animated:
                        act["_animation"] = (method, gen[:3])
                if method == "hhmm-m":
                    run["_model"] = model
                act["runs"].append(run)
                log(f"[{a}] {method:7s} Q={q:2d} seed={seed}: PCC {rec['mean']['pcc']:.4f} "
                    f"MSE {rec['mean']['mse']:.4f}" +
                    (f" LL/frame {run['likelihood']['per_frame_log_likelihood']:.2f}" if "likelihood" in run else "") +
                    f" ({fit_s:.1f} s)")
    _summarise(act, cfg)
    _figure(out / f"fig1_{a}.{cfg.figure_format}", a, act, table_q)
    act["figure"] = f"fig1_{a}.{cfg.figure_format}"
    anim = act.pop("_animation", None)
    if anim is not None:
        try:
            _animate(out / f"generated_{a}.gif", pipeline, anim[1], skeleton,
                     [f"{a}: {label(anim[0])} sample {i + 1}" for i in range(len(anim[1]))])
            act["animation"] = f"generated_{a}.gif"
        except Exception as exc:  # noqa: BLE001 - an animation failure must not lose the numbers
            act["animation_error"] = f"{type(exc).__name__}: {exc}"
    best = [r for r in act["runs"] if r.get("_model") is not None and r["states"] == table_q]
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
    return a, act, None

def reproduce(data_dir, out_dir, config: ReproduceConfig | None = None, *,
              log: Callable[[str], None] = print) -> dict:
    """Run every experiment on the actions found in ``data_dir`` and write the results to ``out_dir``.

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
                                     [out] * len(names), [None] * len(names)))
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
    _write_outputs(out, results)
    return results


def _summarise(act: dict, cfg: ReproduceConfig) -> None:
    """Mean ± std over seeds at the table Q, and sweep curves (mean over seeds) per method."""
    for method in cfg.methods:
        runs = [r for r in act["runs"] if r["method"] == method]
        table = [r for r in runs if r["states"] == cfg.table_states]
        if not table:
            continue
        entry = {
            "pcc": _mean_std([r["reconstruction"]["mean"]["pcc"] for r in table]),
            "mse": _mean_std([r["reconstruction"]["mean"]["mse"] for r in table]),
            "ssim_vs_generated": _mean_std([r["synthesis"]["ssim_vs_generated"] for r in table if "synthesis" in r]),
            "ssim_vs_reference": _mean_std([r["synthesis"]["ssim_vs_reference"] for r in table if "synthesis" in r]),
        }
        for part in HIDE_PARTS:
            vals = [r["reconstruction"].get(part) for r in table]
            if all(v is not None for v in vals):
                entry[f"{part}_pcc"] = _mean_std([v["pcc"] for v in vals])
                entry[f"{part}_mse"] = _mean_std([v["mse"] for v in vals])
        for name in ("cross_subject", "same_subject"):
            sub = [r[f"reconstruction_{name}"]["mean"] for r in table if f"reconstruction_{name}" in r]
            if sub:
                entry[f"{name}_pcc"] = _mean_std([c["pcc"] for c in sub])
                entry[f"{name}_mse"] = _mean_std([c["mse"] for c in sub])
        if all("likelihood" in r for r in table):
            entry["log_likelihood"] = _mean_std([r["likelihood"]["per_frame_log_likelihood"] for r in table])
        act["table"][method] = entry
        curves = {}
        for q in sorted({r["states"] for r in runs}):
            rq = [r for r in runs if r["states"] == q]
            pcc = _mean_std([r["reconstruction"]["mean"]["pcc"] for r in rq])
            mse = _mean_std([r["reconstruction"]["mean"]["mse"] for r in rq])
            ll = _mean_std([r["likelihood"]["per_frame_log_likelihood"] for r in rq if "likelihood" in r])
            curves[str(q)] = {"pcc": pcc[0], "mse": mse[0], "log_likelihood": ll[0], "pcc_std": pcc[1],
                              "mse_std": mse[1], "log_likelihood_std": ll[1], "num_seeds": len(rq)}
        act["sweep"][method] = curves


FIGURE_FORMATS = ("png", "pdf", "svg")


def _figure(path: Path, action: str, act: dict, table_q: int) -> None:
    """Fig. 1 for one action: PCC, MSE and per-frame log-likelihood against Q for the swept
    methods (error bars: std over seeds where several ran), each other method at the table's Q
    (a point with its error bar), and the baselines, which have no Q, as a line with a ± std band.
    The format follows ``path``'s suffix (``.png``, ``.pdf`` or ``.svg``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = (("pcc", "reconstruction PCC"), ("mse", "reconstruction MSE (z-units)"),
            ("log_likelihood", "test log-likelihood / frame"))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    baselines = set(baseline_kinds())
    for k, method in enumerate(act["table"]):
        lab, color = label(method), f"C{k % 10}"
        curve = act["sweep"].get(method, {})
        qs = [int(q) for q in curve]
        for ax, (key, _) in zip(axes, keys):
            if len(qs) >= 2:
                mean = [curve[q][key] for q in curve]
                std = [curve[q].get(key + "_std", float("nan")) for q in curve]
                if not all(np.isfinite(mean)):
                    continue
                ax.errorbar(qs, mean, yerr=np.nan_to_num(std), marker="o", capsize=3, color=color, label=lab)
                continue
            cell = act["table"][method].get(key)
            if not cell or not np.isfinite(cell[0]):
                continue
            m, sd = cell[0], (cell[1] if np.isfinite(cell[1]) else 0.0)
            if method in baselines:
                bound = key == "log_likelihood" and getattr(registry.model_class(method), "likelihood_is_bound", False)
                ax.axhline(m, color=color, ls="--", lw=1.2, label=f"{lab} (no Q{', lower bound' if bound else ''})")
                if sd > 0:
                    ax.axhspan(m - sd, m + sd, color=color, alpha=0.12, lw=0)
            else:
                ax.errorbar([table_q], [m], yerr=[sd], marker="s", ms=7, capsize=4, ls="none", color=color,
                            label=f"{lab} (Q = {table_q})")
    for ax, (_, title) in zip(axes, keys):
        ax.set_xlabel("number of hidden states Q")
        ax.set_title(f"{action}: {title}", fontsize=11)
        ax.grid(alpha=0.3)
    bounds = [(h, lab) for h, lab in zip(*axes[2].get_legend_handles_labels()) if "lower bound" in lab]
    if bounds:                                      # a bound is not a likelihood: say so where it is drawn
        axes[2].legend(*zip(*bounds), fontsize=8, loc="best")
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 7), fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, 0.1 if handles else 0, 1, 1))
    buf = io.BytesIO()
    fmt = path.suffix.lstrip(".").lower()
    fig.savefig(buf, format=fmt, dpi=150)
    plt.close(fig)
    _atomic_write(path, buf.getvalue())


def _animate(path: Path, pipeline, sequences, skeleton, titles: list[str]) -> None:
    from ..viz.animate import animate_motions

    motions = [pipeline.inverse(s, skeleton=skeleton) for s in sequences]
    animate_motions(motions, path, titles=titles)


def _mhad_note(root: Path) -> str:
    """Why Tables 2 and 4 are empty: what the data directory holds of Berkeley MHAD."""
    folder = root / "berkeley_mhad"
    files = sorted(p.name for p in folder.rglob("*") if p.is_file()) if folder.is_dir() else []
    have = f"`{folder}` holds {len(files)} file(s)" + (f" ({', '.join(files[:4])})" if files else "")
    return (f"{have}. The paper's MHAD experiments train and test on jumping in place, jumping jacks and boxing "
            "from several subjects; the data directory has at most one recording of one subject and none of the "
            "other two actions, so there is no train/test split to run. The MHAD readers (optical-mocap text and "
            "BVH) stay tested, the BVH one on the real CMU file `cmu_mocap/bvh/16_15.bvh`.")


def _write_outputs(out: Path, results: dict) -> None:
    md = ["# posehmm reproduce", "",
          f"Data: `{results['data_dir']}`; {results['seconds']:.0f} s; configuration in `results.json`.",
          "Ours: mean ± std over seeds at Q = " + str(results["config"]["table_states"]) +
          " (the baselines CRBM, ERD, GPDM and TSBN have no Q; they run the first " + str(results["config"]["baseline_seeds"]) +
          " seed(s)); PCC/MSE averaged over the left-leg and right-arm conditions (first half of each test window hidden).",
          "Cells: ours, mean ± std over seeds, with the paper's number in [brackets]; methods that did not run "
          "have the paper's column only.",
          "SSIM: average largest SSIM against the other generated sequences (lower = more diverse).", ""]
    titles = {"table1_pcc": "Table 1: reconstruction PCC (CMU, higher is better)",
              "table1_mse": "Table 1: reconstruction MSE (CMU, z-units, lower is better)",
              "table1_subjects": "Table 1b: reconstruction PCC / MSE on same-subject and cross-subject test windows (mean over seeds)",
              "table3_ssim": "Table 3: average largest SSIM (CMU, lower is better)"}
    for key, rows in results["tables"].items():
        md += [f"## {titles[key]}", "", _markdown(rows), ""]
        buf = io.StringIO()
        csv.writer(buf).writerows(rows)
        _atomic_write(out / f"{key}.csv", buf.getvalue().encode())
    if results["skipped"]:
        md += ["## Skipped actions", ""] + [f"- {k}: {v}" for k, v in results["skipped"].items()] + [""]
    md += ["## Tables 2 and 4 (Berkeley MHAD): no data", "", _mhad_note(Path(results["data_dir"])), ""]
    md += ["The data used in this project was obtained from mocap.cs.cmu.edu. The database was created with "
           "funding from NSF EIA-0196217.", ""]
    _atomic_write(out / "tables.md", "\n".join(md).encode())
    _atomic_write(out / "results.json", json.dumps(json_safe(results), indent=1, allow_nan=False).encode())
