"""Issue #29's targets on the leave-one-subject-out protocol: frame-wise HHMM-M, its imputation
blurred after the fact by the best Gaussian, and HHMM-M with dynamic features (``deltas``).

For every fold (one subject held out) and seed, on the left leg and the right arm hidden for the
first half of each test window: PCC and RMSE (degrees) on the held-out subject (``cross``) and on
held-back walks of the training subjects (``same``); for each model the velocity energy of its
samples (mean squared frame-to-frame change) relative to the training windows, both in the model's
coordinates, and the window MMD of its samples to the held-out windows (the LOSO protocol's).
The blur's sigma is chosen per fold and seed on the cross-subject windows themselves (an upper
bound on what smoothing after the fact can do).

    python benchmarks/trajectory_targets.py --data-dir ../shared/data --actions walking --seeds 0 1 2

The data used here was obtained from mocap.cs.cmu.edu. The database was created with funding from
NSF EIA-0196217.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _loso import Rows, loso_arguments, loso_data

PARTS = ("left_leg", "right_arm")
SIGMAS = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0)


def blurred(triplets, sigma: float):
    """The imputations of ``triplets`` smoothed along time by a Gaussian of ``sigma`` frames, observed
    entries kept as given."""
    from scipy.ndimage import gaussian_filter1d

    out = []
    for true, imputed, hidden in triplets:
        smooth = gaussian_filter1d(imputed, sigma, axis=0, mode="nearest")
        out.append((true, np.where(hidden, smooth, imputed), hidden))
    return out


def velocity_energy(xs) -> float:
    return float(np.mean([np.mean(np.diff(np.asarray(x), axis=0) ** 2) for x in xs]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    loso_arguments(ap)
    ap.add_argument("--deltas", type=int, default=2)
    ap.add_argument("--num-generated", type=int, default=60)
    ap.add_argument("--transform", choices=("default", "standardise", "subject"), default="default",
                    help="default: posehmm fit's (the per-sequence standardisation and EB from expectations); "
                         "standardise: the transform alone; subject: the subject level with EB from expectations. "
                         "Samples (people drawn from the model's prior) and real windows are compared in the data's "
                         "coordinates")
    ap.add_argument("--em-iters", type=int, default=0,
                    help="also score the deltas model's imputation after this many EM updates (Tokuda et al.)")
    args = ap.parse_args()

    from posehmm.runtime import enable_x64

    enable_x64()
    from posehmm.datasets import resolve_root
    from posehmm.experiments.loso import _model_view
    from posehmm.experiments.protocol import reconstruct_hidden
    from posehmm.metrics.reconstruction import reconstruction_scores
    from posehmm.metrics.synthesis import synthesis_scores
    from posehmm.models import HHMM

    root = resolve_root(args.data_dir)
    for action in args.actions:
        rows = Rows()
        add = rows.add
        for fold, pipeline, train, _, tests, _ in loso_data(root, action):
            groups, deg = pipeline.channel_groups(), pipeline.degrees_per_unit()
            held = [s for seqs in tests.values() for s in seqs]
            for seed in args.seeds:
                t0 = time.perf_counter()
                opts = {"default": dict(centre=True, scale_floor=1.0, eb_expectations=True),
                        "standardise": dict(centre=True, scale_floor=1.0),
                        "subject": dict(subject_offset=True, eb_expectations=True)}[args.transform]
                models = {d: HHMM(num_states=args.states, deltas=d, seed=seed, **opts).fit(train)
                          for d in (0, args.deltas)}
                trip = {(d, g, p): reconstruct_hidden(models[d], seqs, groups[p])
                        for d in models for g, seqs in tests.items() if seqs for p in PARTS if groups.get(p)}

                def score(triplets):
                    r = reconstruction_scores(triplets, degrees_per_unit=deg)
                    return r["pcc"], r["rmse_deg"]

                for (d, g, p), t in trip.items():
                    pcc, rmse = score(t)
                    add(f"deltas={d}", f"{g}_pcc", pcc)
                    add(f"deltas={d}", f"{g}_rmse", rmse)
                if args.em_iters:
                    class EM:                           # the deltas model, reconstructing with EM updates
                        def reconstruct(self, x, observed):
                            return models[args.deltas].reconstruct(x, observed, em_iters=args.em_iters)

                    for g, seqs in tests.items():
                        for p in PARTS:
                            if seqs and groups.get(p):
                                pcc, rmse = score(reconstruct_hidden(EM(), seqs, groups[p]))
                                add(f"deltas={args.deltas}, {args.em_iters} EM updates", f"{g}_pcc", pcc)
                                add(f"deltas={args.deltas}, {args.em_iters} EM updates", f"{g}_rmse", rmse)
                # the best blur of the frame-wise imputation, chosen on the cross-subject windows
                best = max(SIGMAS, key=lambda s: np.mean([score(blurred(trip[(0, "cross", p)], s))[0] for p in PARTS
                                                          if (0, "cross", p) in trip]))
                add("deltas=0 blurred", "sigma", best)
                for (d, g, p), t in trip.items():
                    if d == 0:
                        pcc, rmse = score(blurred(t, best))
                        add("deltas=0 blurred", f"{g}_pcc", pcc)
                        add("deltas=0 blurred", f"{g}_rmse", rmse)
                for d, m in models.items():
                    real = _model_view(m, train)
                    gen = [np.asarray(x) for x in m.sample(1000 + seed, args.num_generated, 60).x]
                    add(f"deltas={d}", "velocity_ratio", velocity_energy(gen) / velocity_energy(real))
                    ref = _model_view(m, held)
                    add(f"deltas={d}", "window_mmd", synthesis_scores(gen, ref)["mmd"]["windows"])
                print(f"[{action}] -{fold.held_out} seed {seed}: {time.perf_counter() - t0:.0f} s", flush=True)

        print(f"\n{action}: HHMM-M {args.transform}, Q={args.states}, seeds {args.seeds}, mean of {' and '.join(PARTS)}, "
              "over folds and seeds")
        keys = ("cross_pcc", "cross_rmse", "same_pcc", "same_rmse", "velocity_ratio", "window_mmd", "sigma")
        print("| model | " + " | ".join(keys) + " |")
        print("|---" * (len(keys) + 1) + "|")
        for name, vals in rows.items():
            cells = [f"{np.mean(vals[k]):.4f}" if k in vals else "–" for k in keys]
            print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
