"""Leave-one-subject-out (LOSO) evaluation: does a model carry over to a person it has never seen?

For each action, every subject in turn is held out. The models train on the other subjects'
trials, except the last trial of each training subject that has several, which is kept back as
a **same-subject** test. The held-out subject's trials are the **cross-subject** test. The
preprocessing pipeline is fitted on the training trials only.

Every test window hides one body part (left leg, right arm) for the first half of its frames; the
imputation is scored by PCC, MSE (z-units), ``rmse_deg`` (the hidden joint angles' RMSE in
degrees, after undoing the z-scoring, so it does not depend on the scaling) and the number of
hidden channel tracks predicted as a constant (a collapsed posterior). Tables report same- and
cross-subject results apart, per body part and averaged over parts, folds and seeds.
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
from .protocol import evaluate_reconstruction

__all__ = ["Fold", "LosoConfig", "loso_folds", "run_loso", "loso_tables", "PARTS"]

PARTS = ("left_leg", "right_arm")
TRANSFORMS = ("none", "centre", "standardise")
METRICS = ("pcc", "mse", "rmse_deg", "num_constant_prediction_channels")


def subject_of(trial: str) -> str:
    """The CMU subject of a trial id (``"35_01"`` -> ``"35"``)."""
    return str(trial).split("_")[0]


@dataclass(frozen=True)
class Fold:
    """One LOSO fold: train on ``train``, test on ``same_subject`` and ``cross_subject`` trials."""

    action: str
    held_out: str
    train: tuple[str, ...]
    same_subject: tuple[str, ...]
    cross_subject: tuple[str, ...]


def loso_folds(action: str, trials: Sequence[str]) -> list[Fold]:
    """The folds of one action over the given trial ids (none with fewer than two subjects)."""
    by_subject: dict[str, list[str]] = {}
    for t in sorted(set(trials)):
        by_subject.setdefault(subject_of(t), []).append(t)
    if len(by_subject) < 2:
        return []
    folds = []
    for held in by_subject:
        others = {s: ts for s, ts in by_subject.items() if s != held}
        same = tuple(ts[-1] for ts in others.values() if len(ts) > 1)
        train = tuple(t for ts in others.values() for t in ts if t not in same)
        folds.append(Fold(action, held, train, same, tuple(by_subject[held])))
    return folds


@dataclass
class LosoConfig:
    """Settings of :func:`run_loso` (recorded in its results)."""

    actions: tuple[str, ...] = ("walking", "running", "boxing")
    methods: tuple[str, ...] = ("hmm", "hhmm-m", "hhmm-a")
    num_states: int = 10
    seeds: tuple[int, ...] = (0,)
    window: int = 60
    train_stride: int = 10
    test_stride: int = 30
    adversarial_epochs: int = 30
    transforms: tuple[str, ...] = ("none", "centre", "standardise")
    """Per-sequence transforms each HMM-family method runs with: ``none`` (Algorithm 1 as the paper
    states it), ``centre`` (``centre=True``) and ``standardise`` (``centre=True, scale_floor``)."""
    scale_floor: float = 1.0
    num_generated: int = 60
    """Sequences (of ``window`` frames) each model with a likelihood generates per fold and seed
    for the synthesis scores (0: no synthesis or likelihood scores)."""
    adversarial_options: dict = field(default_factory=dict)
    """Extra :class:`~posehmm.learn.adversarial.AdversarialConfig` fields for HHMM-A."""
    model_options: dict = field(default_factory=dict)
    """Extra constructor options per method, e.g. ``{"hhmm-m": {"deltas": 2}}`` (a ``deltas`` option
    shows in the method's name as ``+d2``)."""
    recommended: tuple[str, ...] = ("hmm", "hhmm-m")
    """Methods that also run with their recommended options (what ``posehmm fit`` uses without
    ``--paper``; :attr:`~posehmm.registry.KindInfo.recommended`), as ``"<method>+recommended"``."""

    def validate(self) -> None:
        self.methods = tuple(registry.canonical(m) for m in self.methods)
        self.recommended = tuple(registry.canonical(m) for m in self.recommended)
        if any(not registry.info(m).recommended for m in self.recommended):
            raise InvalidValueError(f"recommended: some of {list(self.recommended)} have no recommended options")
        bad = [t for t in self.transforms if t not in TRANSFORMS]
        if bad or not self.transforms:
            raise InvalidValueError(f"transforms must be some of {', '.join(TRANSFORMS)}, got {list(self.transforms)}")
        if "standardise" in self.transforms and not float(self.scale_floor) > 0:
            raise InvalidValueError(f"the standardise transform needs scale_floor > 0, got {self.scale_floor}")
        if int(self.num_states) < 2 or not self.seeds or int(self.adversarial_epochs) < 1:
            raise InvalidValueError("LOSO needs num_states >= 2, at least one seed and adversarial_epochs >= 1")
        if int(self.num_generated) == 1 or int(self.num_generated) < 0:
            raise InvalidValueError(f"num_generated must be 0 or >= 2, got {self.num_generated}")
        if self.window < 7 or self.train_stride < 1 or self.test_stride < 1:
            raise InvalidValueError(f"window must be >= 7 and strides >= 1, got {self.window}, "
                                    f"{self.train_stride}, {self.test_stride}")


def _windows(pipeline, motions, stride: int) -> list[np.ndarray]:
    from dataclasses import replace

    pipe = replace(pipeline, config=replace(pipeline.config, stride=stride))
    return [w for m in motions for w in pipe.transform_many([m])]


def run_loso(data_dir, config: LosoConfig | None = None, *, log: Callable[[str], None] | None = None) -> dict:
    """Run the LOSO protocol on the CMU actions under ``data_dir``; returns a JSON-ready dict.

    ``results["runs"]`` holds one record per (action, fold, method, seed) with, per body part and
    per test group (``same_subject``, ``cross_subject``, and ``whole_take``: the cross-subject windows with the part hidden in every frame), the scores of
    :func:`~posehmm.experiments.protocol.evaluate_reconstruction` (``pcc``, ``mse``,
    ``rmse_deg``, ``num_constant_prediction_channels``, ``num_sequences``);
    ``results["summary"]`` their means (see :func:`loso_tables`).
    """
    from ..data.preprocess import Pipeline
    from ..datasets import load_cmu, resolve_root
    from .reproduce import fit_method, kind_options

    require_x64("run_loso")
    cfg = config or LosoConfig()
    cfg.validate()
    log = log or (lambda s: None)
    root = resolve_root(data_dir)
    t_start = time.perf_counter()
    runs, folds_out = [], []
    for action in cfg.actions:
        motions = load_cmu(action, root=root, strict=False)
        by_trial: dict[str, list] = {}
        for m in motions:                             # labelled segments share their trial's id
            by_trial.setdefault(m.meta["trial"], []).append(m)
        folds = loso_folds(action, list(by_trial))
        if not folds:
            log(f"[{action}] fewer than two subjects found: no LOSO fold")
            continue
        for fold in folds:
            if not fold.train:
                continue
            train_m = [m for t in fold.train for m in by_trial[t]]
            pipeline = Pipeline.fit(train_m, window=cfg.window, stride=cfg.test_stride)
            train = _windows(pipeline, train_m, cfg.train_stride)
            tests = {group: _windows(pipeline, [m for t in trials for m in by_trial[t]], cfg.test_stride)
                     for group, trials in (("same_subject", fold.same_subject), ("cross_subject", fold.cross_subject))}
            groups = pipeline.channel_groups()
            deg = pipeline.degrees_per_unit()
            folds_out.append({**asdict(fold), "num_train_windows": len(train),
                              **{f"num_{k}_windows": len(v) for k, v in tests.items()}})
            log(f"[{action}] hold out subject {fold.held_out}: train {', '.join(fold.train)} ({len(train)} windows); "
                f"same-subject {', '.join(fold.same_subject) or '-'} ({len(tests['same_subject'])}), "
                f"cross-subject {', '.join(fold.cross_subject)} ({len(tests['cross_subject'])})")
            variants = [(m, t) for m in cfg.methods for t in cfg.transforms
                        if t == "none" or registry.takes(m, "centre")]
            variants += [(m, "recommended") for m in cfg.recommended if m in cfg.methods]
            for method, transform in variants:
                for seed in cfg.seeds:
                    t0 = time.perf_counter()
                    options = kind_options(method, adversarial_epochs=cfg.adversarial_epochs,
                                           adversarial_options=cfg.adversarial_options)
                    options.update(cfg.model_options.get(method, {}))
                    if transform == "recommended":
                        options.update(registry.info(method).recommended)
                        model = fit_method(method, cfg.num_states, train, seed, options=options)
                    else:
                        model = fit_method(method, cfg.num_states, train, seed, options=options,
                                           centre=transform != "none",
                                           scale_floor=cfg.scale_floor if transform == "standardise" else 0.0)
                    name = method if transform == "none" else f"{method}+{transform}"
                    if options.get("deltas") and transform != "recommended":
                        name += f"+d{options['deltas']}"
                    rec = {"action": action, "held_out": fold.held_out, "method": name, "seed": seed,
                           "fit_seconds": time.perf_counter() - t0, "parts": {}}
                    for part in PARTS:
                        idx = groups.get(part, [])
                        if not idx:
                            continue
                        rec["parts"][part] = {}
                        for group, seqs in tests.items():
                            if seqs:
                                r = evaluate_reconstruction(model, seqs, idx, degrees_per_unit=deg)
                                rec["parts"][part][group] = {k: r[k] for k in (*METRICS, "num_sequences")}
                        if tests["cross_subject"]:        # the part hidden in every frame (an occluded limb)
                            r = evaluate_reconstruction(model, tests["cross_subject"], idx, frames="all",
                                                        degrees_per_unit=deg)
                            rec["parts"][part]["whole_take"] = {k: r[k] for k in (*METRICS, "num_sequences")}
                    if cfg.num_generated and getattr(model, "has_likelihood", False):
                        rec.update(_synthesis_and_likelihood(model, tests, cfg, seed))
                    runs.append(rec)
                    cross = [v["cross_subject"]["pcc"] for v in rec["parts"].values() if "cross_subject" in v]
                    same = [v["same_subject"]["pcc"] for v in rec["parts"].values() if "same_subject" in v]
                    log(f"[{action}] -{fold.held_out} {name:14s} seed={seed}: PCC same "
                        f"{np.mean(same) if same else float('nan'):.3f}, cross "
                        f"{np.mean(cross) if cross else float('nan'):.3f} ({rec['fit_seconds']:.1f} s)")
    results = {"config": asdict(cfg), "folds": folds_out, "runs": runs, "seconds": time.perf_counter() - t_start}
    results["summary"] = summarise(runs)
    results["seed_summary"] = seed_summary(runs)
    return results


def _model_view(model, seqs: list[np.ndarray]) -> list[np.ndarray]:
    """``seqs`` in the coordinates a model's samples live in: the data's, unless the model transforms
    each sequence and has no prior over the transform to draw its samples' people from (then in the
    transformed coordinates)."""
    transform = getattr(model, "transform", None)
    if transform is None or transform.identity or getattr(model, "transform_prior", None) is not None:
        return seqs
    return [transform.forward(s)[0] for s in seqs]


def _synthesis_and_likelihood(model, tests: dict, cfg: LosoConfig, seed: int) -> dict:
    """Held-out per-frame log-likelihood per test group, and synthesis scores of ``num_generated``
    samples against all held-out windows (same- and cross-subject) in the model's coordinates."""
    from ..metrics.synthesis import synthesis_scores
    from .protocol import evaluate_likelihood, sample_arrays

    out: dict = {"likelihood": {g: evaluate_likelihood(model, seqs)["per_frame_log_likelihood"]
                                for g, seqs in tests.items() if seqs}}
    ref = _model_view(model, [s for seqs in tests.values() for s in seqs])
    if len(ref) >= 2:
        gen = sample_arrays(model, 1000 + int(seed), int(cfg.num_generated), int(cfg.window))
        sc = synthesis_scores(gen, ref)
        out["synthesis"] = {"ssim_vs_generated": sc["ssim_vs_generated"], "window_mmd": sc["mmd"]["windows"],
                            "frame_mmd": sc["mmd"]["frames"]}
    return out


SEED_METRICS = ("pcc_same", "pcc_cross", "ll_same", "ll_cross", "ssim_vs_generated", "window_mmd")


def seed_summary(runs: list[dict]) -> dict:
    """``out[action][method][metric] = (mean, std, num_seeds)`` over seeds of each seed's mean over
    folds (and body parts): same- and cross-subject PCC, held-out per-frame log-likelihood, the
    average largest SSIM among generated sequences and the window MMD to held-out real windows."""
    per: dict = {}
    for r in runs:
        cell = per.setdefault(r["action"], {}).setdefault(r["method"], {}).setdefault(r["seed"], {})
        for group, key in (("same_subject", "pcc_same"), ("cross_subject", "pcc_cross")):
            vals = [g[group]["pcc"] for g in r["parts"].values() if group in g]
            if vals:
                cell.setdefault(key, []).append(float(np.mean(vals)))
        for group, key in (("same_subject", "ll_same"), ("cross_subject", "ll_cross")):
            if group in r.get("likelihood", {}):
                cell.setdefault(key, []).append(r["likelihood"][group])
        for key in ("ssim_vs_generated", "window_mmd"):
            if key in r.get("synthesis", {}):
                cell.setdefault(key, []).append(r["synthesis"][key])
    out: dict = {}
    for action, methods in per.items():
        for method, seeds in methods.items():
            row = {}
            for key in SEED_METRICS:
                vals = [float(np.mean(c[key])) for c in seeds.values() if key in c]
                if vals:
                    row[key] = (float(np.mean(vals)), float(np.std(vals)), len(vals))
            out.setdefault(action, {})[method] = row
    return out


def summarise(runs: list[dict]) -> dict:
    """``summary[action][method][group][part]`` = mean of each metric over folds and seeds (the
    constant-track count summed), with ``part = "mean"`` the mean over parts."""
    acc: dict = {}
    for r in runs:
        for part, groups in r["parts"].items():
            for group, scores in groups.items():
                cell = acc.setdefault(r["action"], {}).setdefault(r["method"], {}).setdefault(group, {})
                cell.setdefault(part, []).append(scores)
    out: dict = {}
    for action, methods in acc.items():
        for method, groups in methods.items():
            for group, parts in groups.items():
                row = {}
                for part, items in parts.items():
                    row[part] = {k: float(np.sum([s[k] for s in items])) if k == "num_constant_prediction_channels"
                                 else float(np.nanmean([s[k] for s in items])) for k in METRICS}
                row["mean"] = {k: float(np.sum([row[p][k] for p in parts])) if k == "num_constant_prediction_channels"
                               else float(np.mean([row[p][k] for p in parts])) for k in METRICS}
                out.setdefault(action, {}).setdefault(method, {})[group] = row
    return out


GROUPS = {"same_subject": "same-subject", "cross_subject": "cross-subject", "whole_take": "cross, whole take"}
"""The test conditions of a run, in table order, with their table names."""


def loso_tables(results: dict) -> str:
    """Markdown: per action, one row per method and test group, PCC / MSE / rmse_deg / constant
    tracks for each body part and their mean."""
    from .tables import label

    lines = ["# posehmm leave-one-subject-out", "",
             "Train on all subjects but one; test on the held-out subject (cross-subject) and on held-out "
             "trials of the training subjects (same-subject). First half of each test window hidden; in the "
             "whole-take rows, the part is hidden in every frame of the cross-subject windows. "
             "Cells: PCC / MSE (z-units) / RMSE (degrees), means over folds and seeds, / hidden tracks predicted "
             "as a constant, the total over folds, seeds (and parts, in the mean column) "
             f"({results['config']['num_states']} states, seeds {results['config']['seeds']}). Same-subject "
             "rows cover the folds that have a same-subject test.", ""]
    for action, methods in results["summary"].items():
        folds = [f for f in results["folds"] if f["action"] == action]
        lines += [f"## {action}", "",
                  "Folds: " + "; ".join(f"-{f['held_out']}: train {f['num_train_windows']}, same "
                                        f"{f['num_same_subject_windows']}, cross {f['num_cross_subject_windows']} "
                                        "windows" for f in folds), ""]
        head = ["method", "test"] + [*PARTS, "mean"]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for method, groups in methods.items():
            for group in GROUPS:
                if group not in groups:
                    continue
                row = groups[group]
                cells = [f"{row[p]['pcc']:.3f} / {row[p]['mse']:.3f} / {row[p]['rmse_deg']:.2f} / "
                         f"{int(row[p]['num_constant_prediction_channels'])}" if p in row else "–"
                         for p in (*PARTS, "mean")]
                lines.append("| " + " | ".join([label(method), GROUPS[group], *cells]) + " |")
        lines.append("")
        seeds = results.get("seed_summary", {}).get(action, {})
        if seeds:
            names = {"pcc_same": "PCC same", "pcc_cross": "PCC cross", "ll_same": "LL same", "ll_cross": "LL cross",
                     "ssim_vs_generated": "SSIM among generated (lower: more diverse)",
                     "window_mmd": "window MMD to held-out (lower: closer)"}
            lines += ["Mean ± std over seeds (each seed averaged over folds and parts). LL: held-out per-frame "
                      "log-likelihood (a transformed model's is conditional on each sequence's own mean and scale: "
                      "compare it only within one transform). SSIM and MMD: "
                      f"{results['config'].get('num_generated', 0)} generated sequences against all held-out "
                      "windows, in the model's coordinates.", "",
                      "| method | " + " | ".join(names.values()) + " |", "|" + "---|" * (len(names) + 1)]
            for method, row in seeds.items():
                cells = [f"{row[k][0]:.3f} ± {row[k][1]:.3f}" if k in row else "–" for k in names]
                lines.append("| " + " | ".join([label(method), *cells]) + " |")
            lines.append("")
    return "\n".join(lines)


def write_loso(out: Path, results: dict) -> None:
    """``tables_loso.md`` and ``loso.json`` in the folder ``out`` (atomically each)."""
    import json

    from .._files import atomic_write_text
    from .protocol import json_safe

    atomic_write_text(Path(out) / "tables_loso.md", loso_tables(results))
    atomic_write_text(Path(out) / "loso.json", json.dumps(json_safe(results), indent=1, allow_nan=False) + "\n")


def collapse_diagnostics(model, sequences, channel_idx, *, frames: str = "first-half") -> dict:
    """Why an imputation goes flat: how the hidden-part posterior of an HHMM behaves on ``sequences``.

    For every sequence the part ``channel_idx`` is hidden as in the protocol, ``theta_n`` is
    MAP-adapted to the rest, and the posterior over states on the hidden frames is measured.
    With ``model.config.centre`` the data are centred as the model sees them.

    Returns means over sequences of:

    * ``states_used``: states holding more than 5 % of the hidden frames' posterior mass;
    * ``max_posterior``: the mean over hidden frames of :math:`\\max_q \\gamma_t(q)`;
    * ``nearest_state_z``: over observed frames, the RMS over observed channels of
      :math:`(x_{td} - \\mu_{0,qd}) / \\sigma_{qd}` for the nearest prior state mean (how far the
      data sit from every state before adaptation);
    * ``adaptation_shift``: the RMS of :math:`(\\mu_{n,qd} - \\mu_{0,qd}) / s_{0,qd}` over the
      states and observed channels (how far MAP-EM moves the means from their start).
    """
    import jax.numpy as jnp

    from ..hmm import posteriors
    from ..metrics.reconstruction import hide_mask
    from ..transform import centre_on_observed

    rows = []
    hyper = model.hyper
    mu0, s0 = np.asarray(hyper.prior_means), np.exp(np.asarray(hyper.prior_log_scale))
    sigma = np.exp(np.asarray(hyper.log_sigma))
    for x in sequences:
        x = np.asarray(x, np.float64)
        hidden = hide_mask(x.shape[0], x.shape[1], list(channel_idx), frames=frames)
        obs = ~hidden
        xc = centre_on_observed(x, obs, model.config.scale_floor)[0] if model.config.centre else np.where(obs, x, 0.0)
        theta = model.adapt(np.where(obs, x, 0.0), obs)
        post = posteriors(model.hmm_params(theta), jnp.asarray(xc), observed=jnp.asarray(obs))
        gamma = np.asarray(post.smoothed_probs)
        rows_h = hidden.any(axis=1)
        mass = gamma[rows_h].sum(axis=0) / max(rows_h.sum(), 1)
        cols = obs.all(axis=0)
        full = obs[:, cols].all(axis=1) if cols.any() else np.zeros(obs.shape[0], bool)
        z = (xc[full][:, None, cols] - mu0[None, :, cols]) / sigma[None, :, cols]       # (T, Q, D_obs)
        nearest = np.sqrt((z ** 2).mean(axis=2)).min(axis=1)
        shift = (np.asarray(theta.means)[:, cols] - mu0[:, cols]) / s0[:, cols]
        rows.append({"states_used": int((mass > 0.05).sum()), "max_posterior": float(gamma[rows_h].max(axis=1).mean()),
                     "nearest_state_z": float(nearest.mean()), "adaptation_shift": float(np.sqrt((shift ** 2).mean()))})
    return {k: float(np.mean([r[k] for r in rows])) for k in rows[0]} | {"num_sequences": len(rows)}
