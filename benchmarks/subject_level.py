"""Issue #30's targets on the leave-one-subject-out protocol: the subject level in the hierarchy
(``subject_offset``: one offset per take with a learned Gaussian prior) against the per-sequence
transforms (``centre``, ``scale_floor``), for HHMM-M and the plain HMM.

For every fold (one subject held out) and seed, with the left leg and the right arm hidden:

* ``half``: the first half of each test window hidden (the protocol of ``reproduce --protocol loso``),
  on the held-out subject (``cross``) and on held-back walks of the training subjects (``same``);
* ``whole``: the left leg hidden in every frame of every cross-subject test window (a limb occluded
  for the whole take, ``evaluate reconstruction --hide-frames all``);
* ``spread``: the standard deviation across samples of each sample's mean posture, over channels, in
  the data's (z-scored) coordinates, relative to the same spread of real windows of every subject.

Training windows carry their take (file) as their group, so the windows of one take share one offset.

    python benchmarks/subject_level.py --data-dir ../shared/data --actions walking --seeds 0 1 2

The data used here was obtained from mocap.cs.cmu.edu. The database was created with funding from
NSF EIA-0196217.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _loso import Rows, loso_arguments, loso_data

PARTS = ("left_leg", "right_arm")

MODELS = {
    "hhmm-m, the paper's (--paper)": ("hhmm-m", {}),
    "hhmm-m d2 standardise (default before)": ("hhmm-m", dict(deltas=2, centre=True, scale_floor=1.0)),
    "hhmm-m d2 centre": ("hhmm-m", dict(deltas=2, centre=True)),
    "hhmm-m d2 subject": ("hhmm-m", dict(deltas=2, subject_offset=True)),
    "hhmm-m d2 subject + eb-expectations": ("hhmm-m", dict(deltas=2, subject_offset=True, eb_expectations=True)),
    "hhmm-m d2 subject shrink 0.5": ("hhmm-m", dict(deltas=2, subject_offset=True, offset_shrinkage=0.5)),
    "hhmm-m d2 subject + scale": ("hhmm-m", dict(deltas=2, subject_offset=True, scale_floor=1.0)),
    "hhmm-m d2 subject + scale + eb-expectations": ("hhmm-m", dict(deltas=2, subject_offset=True, scale_floor=1.0,
                                                                 eb_expectations=True)),
}

INFLATE = {}
for k in (10.0, 100.0):
    INFLATE[f"hhmm-m d2 subject + scale, S x{k:g} at test"] = k
    MODELS[f"hhmm-m d2 subject + scale, S x{k:g} at test"] = MODELS["hhmm-m d2 subject + scale"]

MODELS["hhmm-m d2 subject + scale, window groups"] = MODELS["hhmm-m d2 subject + scale"]
_SE = dict(deltas=2, subject_offset=True, eb_expectations=True)
MODELS["hhmm-m d2 subject + eb-exp, shrink 0.5"] = ("hhmm-m", {**_SE, "offset_shrinkage": 0.5})
MODELS["hhmm-m d2 subject + eb-exp, shrink 0.9"] = ("hhmm-m", {**_SE, "offset_shrinkage": 0.9})
MODELS["hhmm-m d2 subject + eb-exp, S x10 at test"] = ("hhmm-m", _SE)
INFLATE["hhmm-m d2 subject + eb-exp, S x10 at test"] = 10.0
MODELS["hhmm-m d2 subject + eb-exp, 30 map-em iters"] = ("hhmm-m", {**_SE, "map_em_iters": 30})
MODELS["hmm d2 standardise"] = ("hmm", dict(deltas=2, centre=True, scale_floor=1.0))
MODELS["hmm d2 subject"] = ("hmm", dict(deltas=2, subject_offset=True))
MODELS["hhmm-m d2 standardise + eb-exp"] = ("hhmm-m", dict(deltas=2, centre=True, scale_floor=1.0,
                                                          eb_expectations=True))
MODELS["hhmm-m d2 subject, window groups, eb-expectations"] = ("hhmm-m", dict(deltas=2, subject_offset=True,
                                                                            eb_expectations=True))
MODELS["hhmm-m d2 subject + scale, window groups, S x100 at test"] = MODELS["hhmm-m d2 subject + scale"]
INFLATE["hhmm-m d2 subject + scale, window groups, S x100 at test"] = 100.0
MODELS["hhmm-m d2 subject, window groups"] = MODELS["hhmm-m d2 subject"]

DEFAULT_SET = ("hhmm-m, the paper's (--paper)", "hhmm-m d2 centre", "hhmm-m d2 standardise (default before)",
               "hhmm-m d2 standardise + eb-exp", "hhmm-m d2 subject + eb-expectations", "hmm d2 standardise",
               "hmm d2 subject")
"""What the docs' table shows: the paper's model, the per-sequence transforms, the subject level
(``posehmm fit``'s default for HHMM-M: deltas 2, subject level, EB from expectations), and the plain HMM."""


def posture_spread(xs) -> float:
    """Mean over channels of the std across sequences of each sequence's mean frame."""
    means = np.stack([np.asarray(x).mean(axis=0) for x in xs])
    return float(means.std(axis=0).mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    loso_arguments(ap)
    ap.add_argument("--models", nargs="+", default=list(DEFAULT_SET), help="names of MODELS to run")
    ap.add_argument("--num-generated", type=int, default=60)
    args = ap.parse_args()

    from posehmm.runtime import enable_x64

    enable_x64()
    from posehmm.datasets import resolve_root
    from posehmm.experiments.loso import _windows
    from posehmm.experiments.protocol import reconstruct_hidden
    from posehmm.metrics.reconstruction import reconstruction_scores
    from posehmm.models import HHMM, GaussianHMM

    classes = {"hhmm-m": HHMM, "hmm": GaussianHMM}
    root = resolve_root(args.data_dir)
    for action in args.actions:
        rows = Rows()
        add = rows.add
        for fold, pipeline, train, groups, tests, motions in loso_data(root, action):
            real_all = _windows(pipeline, motions, 30)
            chan, deg = pipeline.channel_groups(), pipeline.degrees_per_unit()
            for seed in args.seeds:
                for name in args.models:
                    kind, opts = MODELS[name]
                    t0 = time.perf_counter()
                    model = classes[kind](num_states=args.states, seed=seed, **opts)
                    if opts.get("subject_offset") and "window groups" in name:
                        model.fit(train)
                    elif opts.get("subject_offset"):
                        model.fit(train, groups=groups)
                    else:
                        model.fit(train)
                    if name in INFLATE:
                        model.offset_cov = model.offset_cov * INFLATE[name]
                    for g, seqs in tests.items():
                        for p in PARTS:
                            if seqs and chan.get(p):
                                r = reconstruction_scores(reconstruct_hidden(model, seqs, chan[p]), degrees_per_unit=deg)
                                add(name, f"{g}_pcc", r["pcc"])
                                add(name, f"{g}_rmse", r["rmse_deg"])
                                add(name, f"{g}_flat", r["num_constant_prediction_channels"])
                                add(name, f"{g}_mse", r["mse"])
                    if tests["cross"]:
                        r = reconstruction_scores(reconstruct_hidden(model, tests["cross"], chan["left_leg"],
                                                                     frames="all"), degrees_per_unit=deg)
                        add(name, "whole_rmse", r["rmse_deg"])
                        add(name, "whole_pcc", r["pcc"])
                    # samples in the data's coordinates, as the real windows
                    gen = [np.asarray(x) for x in model.sample(1000 + seed, args.num_generated, 60).x]
                    add(name, "spread", posture_spread(gen) / posture_spread(real_all))
                    print(f"[{action}] -{fold.held_out} seed {seed} {name}: {time.perf_counter() - t0:.0f} s",
                          flush=True)

        print(f"\n{action}: Q={args.states}, seeds {args.seeds}, mean of {' and '.join(PARTS)} over folds and seeds "
              "(whole: left leg hidden in every frame, cross-subject)")
        keys = ("cross_pcc", "cross_mse", "cross_rmse", "cross_flat", "same_pcc", "same_rmse", "whole_rmse", "whole_pcc", "spread")
        print("| model | " + " | ".join(keys) + " |")
        print("|---" * (len(keys) + 1) + "|")
        for name, vals in rows.items():
            cells = [(f"{np.sum(vals[k]):.0f}" if k.endswith("flat") else f"{np.mean(vals[k]):.4f}")
                     if k in vals else "–" for k in keys]
            print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
