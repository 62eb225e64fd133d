"""Dynamic features on people absent from training: leave-one-subject-out walking (and optionally
running, boxing), HHMM-M, HHMM-A and the plain HMM with and without ``deltas``, Q = 10.

Prints, per method, the cross- and same-subject PCC and RMSE (degrees) of the reconstruction of the
left leg and right arm (mean over the two, over folds and seeds), the window MMD of 60 samples to
the held-out windows, and the velocity energy of samples relative to the real training windows
(``velocity log ratio``: mean over channels of log(E|dx_gen|^2 / E|dx_real|^2), both in the
model's coordinates; 0 = as rough as real motion, negative = smoother). For HHMM-A it also prints
the adversarial diagnostics of the last epoch (mean over folds and seeds): the discriminator's
accuracy on real and generated windows, the generator's own velocity log ratio
(``sample_velocity_log_ratio``) and how far mu0 (in starting s0) and log sigma moved.
Real data: ``--data-dir`` (default ../shared/data).

    python benchmarks/loso_deltas.py --data-dir ../shared/data --actions walking --seeds 0
    python benchmarks/loso_deltas.py --methods hhmm-m hhmm-a --deltas 2 --seeds 0 1 2 --out /tmp/loso_d2.json

The data used here was obtained from mocap.cs.cmu.edu. The database was created with funding from
NSF EIA-0196217.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

PARTS = ("left_leg", "right_arm")
ADVERSARIAL_KEYS = ("d_accuracy_real", "d_accuracy_fake", "sample_velocity_log_ratio", "shift_prior_means",
                    "shift_log_sigma", "shift_log_concentration", "velocity_spectrum_distance")


def _velocity_log_ratio(model, train, seed: int, num: int = 60, length: int = 60) -> float:
    """Mean over channels of log(E|dx|^2 of samples / E|dx|^2 of the training windows), in the
    model's coordinates."""
    from posehmm.experiments.loso import _model_view

    real = _model_view(model, [np.asarray(w, np.float64) for w in train])
    vr = np.mean(np.concatenate([np.diff(w, axis=0) ** 2 for w in real]), axis=0)
    x = np.asarray(model.sample(1000 + int(seed), num, length).x)
    vg = np.mean(np.diff(x, axis=1) ** 2, axis=(0, 1))
    tiny = np.finfo(np.float64).tiny
    return float(np.mean(np.log((vg + tiny) / (vr + tiny))))


def _instrument(extra: list[dict]):
    """Wrap ``posehmm.experiments.reproduce.fit_method`` (what ``run_loso`` fits with) to record,
    per fitted model, the velocity log ratio of its samples and, for HHMM-A, its last epoch's
    adversarial diagnostics."""
    from posehmm.experiments import reproduce

    original = reproduce.fit_method

    def fit_method(method, num_states, train, seed, **kw):
        model = original(method, num_states, train, seed, **kw)
        rec = {"method": method, "deltas": int(getattr(getattr(model, "config", None), "deltas", 0) or 0),
               "seed": int(seed)}
        if hasattr(model, "sample"):
            rec["velocity_log_ratio"] = _velocity_log_ratio(model, train, seed)
        details = getattr(getattr(model, "info", None), "details", None)
        if details is not None and hasattr(details, "history"):
            hist = details.history()
            if hist:
                rec["adversarial_first"] = {k: hist[0][k] for k in ADVERSARIAL_KEYS if k in hist[0]}
                rec["adversarial_last"] = {k: hist[-1][k] for k in ADVERSARIAL_KEYS if k in hist[-1]}
                rec["adversarial_seconds"] = float(details.seconds)
        extra.append(rec)
        return model

    reproduce.fit_method = fit_method
    return lambda: setattr(reproduce, "fit_method", original)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-dir", default="../shared/data")
    ap.add_argument("--actions", nargs="+", default=["walking"])
    ap.add_argument("--methods", nargs="+", default=["hhmm-m"])
    ap.add_argument("--transforms", nargs="+", default=["standardise"])
    ap.add_argument("--deltas", nargs="+", type=int, default=[0, 2])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    ap.add_argument("--states", type=int, default=10)
    ap.add_argument("--epochs", type=int, default=None,
                    help="HHMM-A adversarial epochs (default: LosoConfig's, 30)")
    ap.add_argument("--adversarial-option", action="append", default=[], metavar="KEY=JSON",
                    help="an AdversarialConfig field for HHMM-A, e.g. anchor=1 (repeatable)")
    ap.add_argument("--out", default=None, help="write every result (runs, summaries, diagnostics) to this JSON file")
    args = ap.parse_args()

    from posehmm.runtime import enable_x64

    enable_x64()
    from posehmm.experiments.loso import LosoConfig, run_loso

    adversarial_options = {}
    for item in args.adversarial_option:
        key, _, value = item.partition("=")
        adversarial_options[key] = json.loads(value)
    extra_cfg = {} if args.epochs is None else {"adversarial_epochs": int(args.epochs)}
    everything = []
    for deltas in args.deltas:
        diagnostics: list[dict] = []
        restore = _instrument(diagnostics)
        cfg = LosoConfig(actions=tuple(args.actions), methods=tuple(args.methods), num_states=args.states,
                         seeds=tuple(args.seeds), transforms=tuple(args.transforms), num_generated=60,
                         adversarial_options=adversarial_options,
                         model_options={m: {"deltas": deltas} for m in args.methods}, **extra_cfg)
        t0 = time.perf_counter()
        try:
            res = run_loso(args.data_dir, cfg, log=lambda s: print(s, flush=True))
        finally:
            restore()
        res["diagnostics"] = diagnostics
        everything.append(res)
        for action, methods in res["summary"].items():
            for method, groups in methods.items():
                row = []
                for group in ("cross_subject", "same_subject"):
                    g = groups.get(group, {})
                    pcc = np.mean([g[p]["pcc"] for p in PARTS if p in g])
                    rmse = np.mean([g[p]["rmse_deg"] for p in PARTS if p in g])
                    row.append(f"{group.split('_')[0]} PCC {pcc:.3f} RMSE {rmse:.2f} deg")
                syn = [r.get("synthesis", {}).get("window_mmd") for r in res["runs"]
                       if r["action"] == action and r["method"] == method]
                kind = method.split("+")[0]
                diag = [d for d in diagnostics if d["method"] == kind]
                vel = [d["velocity_log_ratio"] for d in diag if "velocity_log_ratio" in d]
                print(f"RESULT {action} {method:28s} " + "; ".join(row)
                      + f"; window MMD {np.mean([v for v in syn if v is not None]):.4f}"
                      + (f"; velocity log ratio {np.mean(vel):+.3f}" if vel else "")
                      + f" ({time.perf_counter() - t0:.0f} s)", flush=True)
                last = [d["adversarial_last"] for d in diag if "adversarial_last" in d]
                if last:
                    first = [d["adversarial_first"] for d in diag if "adversarial_first" in d]
                    print(f"ADVERSARIAL {action} {method:28s} "
                          + ", ".join(f"{k} {np.mean([f[k] for f in first]):.3f} -> {np.mean([x[k] for x in last]):.3f}"
                                      for k in ADVERSARIAL_KEYS if k in last[0]), flush=True)
            for method, rows in res["seed_summary"].get(action, {}).items():
                print(f"SEEDS {action} {method:28s} " + ", ".join(
                    f"{k} {v[0]:.3f} +- {v[1]:.3f}" for k, v in rows.items() if isinstance(v, (list, tuple))),
                    flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(everything, f, indent=1, default=float)


if __name__ == "__main__":
    main()
