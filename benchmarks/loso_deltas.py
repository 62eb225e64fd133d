"""Dynamic features on people absent from training: leave-one-subject-out walking (and optionally
running, boxing), HHMM-M and the plain HMM with and without ``deltas``, Q = 10.

Prints, per method, the cross- and same-subject PCC and RMSE (degrees) of the reconstruction of the
left leg and right arm (mean over the two, over folds and seeds), and the velocity energy of samples
relative to the real training windows (mean squared frame-to-frame change, both in the model's
coordinates). Real data: ``--data-dir`` (default ../shared/data).

    python benchmarks/loso_deltas.py --data-dir ../shared/data --actions walking --seeds 0

The data used here was obtained from mocap.cs.cmu.edu. The database was created with funding from
NSF EIA-0196217.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-dir", default="../shared/data")
    ap.add_argument("--actions", nargs="+", default=["walking"])
    ap.add_argument("--methods", nargs="+", default=["hhmm-m"])
    ap.add_argument("--transforms", nargs="+", default=["standardise"])
    ap.add_argument("--deltas", nargs="+", type=int, default=[0, 2])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0])
    ap.add_argument("--states", type=int, default=10)
    args = ap.parse_args()

    from posehmm.runtime import enable_x64

    enable_x64()
    from posehmm.experiments.loso import LosoConfig, run_loso

    parts = ("left_leg", "right_arm")
    for deltas in args.deltas:
        cfg = LosoConfig(actions=tuple(args.actions), methods=tuple(args.methods), num_states=args.states,
                         seeds=tuple(args.seeds), transforms=tuple(args.transforms), num_generated=60,
                         model_options={m: {"deltas": deltas} for m in args.methods if m != "hhmm-a"})
        t0 = time.perf_counter()
        res = run_loso(args.data_dir, cfg, log=lambda s: print(s, flush=True))
        for action, methods in res["summary"].items():
            for method, groups in methods.items():
                row = []
                for group in ("cross_subject", "same_subject"):
                    g = groups.get(group, {})
                    pcc = np.mean([g[p]["pcc"] for p in parts if p in g])
                    rmse = np.mean([g[p]["rmse_deg"] for p in parts if p in g])
                    row.append(f"{group.split('_')[0]} PCC {pcc:.3f} RMSE {rmse:.2f} deg")
                syn = [r.get("synthesis", {}).get("window_mmd") for r in res["runs"]
                       if r["action"] == action and r["method"] == method]
                print(f"RESULT {action} {method:28s} " + "; ".join(row)
                      + f"; window MMD {np.mean([v for v in syn if v is not None]):.4f} ({time.perf_counter() - t0:.0f} s)",
                      flush=True)


if __name__ == "__main__":
    main()
