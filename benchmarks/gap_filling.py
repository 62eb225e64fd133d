"""Gap filling on people absent from training: the model against the interpolation every mocap tool ships.

The in-betweening protocol (Harvey et al. 2020, LaFAN1) on our data, leave one subject out: for every
fold of an action, the preprocessing and the default models (``hmm`` and ``hhmm-m`` as ``posehmm fit``
builds them: deltas 2, standardising, HHMM-M with EB from expectations) are fitted on the other subjects'
windows (``posehmm reproduce --protocol loso``'s folds, through ``benchmarks/_loso.py``), and every take
of the held-out subject gets gaps, one at a time, filled by :func:`posehmm.fill.fill` from the raw file
channels (120 fps):

* interior gaps of 0.1, 0.25, 0.5 and 1 s, placed through each take (starting 0.5 s in, then every
  gap length + 1 s while the gap ends 0.5 s before the take does), for each single body part and for
  ``all`` (every channel: in-betweening);
* gaps of 0.5 s at the start and at the end of each take (single parts).

Scores over the gap's frames and channels: RMSE of the joint angles in degrees (the gap's Euler channels,
root translations left out; differences wrapped to ±180), L2P (mean Euclidean distance of the part's joints in cm, by forward kinematics of the file's
skeleton, root included), PCC (mean over channels that vary over the gap; "–" where a fill is constant, as interpolation holding an
end value) and the seam-velocity ratio (``posehmm.cli.fill.seam_ratio``: the one-frame velocity at the
seam over the mean of the three observed before it, the larger of the two seams; the truth's own, about
1.3-1.5 as velocity varies frame to frame, for scale). Means over gaps, parts, takes and folds.

    python benchmarks/gap_filling.py [--actions walking] [--seeds 0] [--states 10] [--lengths 0.1 0.25 0.5 1]

The data used here was obtained from mocap.cs.cmu.edu. The database was created with funding from
NSF EIA-0196217.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from _loso import Rows, loso_arguments, loso_data

PARTS = ("left_leg", "right_leg", "left_arm", "right_arm", "torso", "head")


def gap_starts(duration: float, length: float) -> list[float]:
    starts, t = [], 0.5
    while t + length <= duration - 0.5 + 1e-9:
        starts.append(round(t, 6))
        t += length + 1.0
    return starts


def scores(true, filled, miss_rows: slice, cols, skeleton, truth_pos, fill_pos, joints, euler):
    """``(RMSE of the gap's joint angles (its Euler channels; degrees, wrapped), L2P (cm), PCC)``."""
    x, y = true[miss_rows][:, cols], filled[miss_rows][:, cols]
    angles = np.asarray(euler, bool)[cols]
    d = ((y - x + 180.0) % 360.0 - 180.0)[:, angles]
    rmse = float(np.sqrt(np.mean(d ** 2)))
    cm = 2.54 / skeleton.length_unit
    l2p = float(np.mean(np.linalg.norm(fill_pos[miss_rows][:, joints] - truth_pos[miss_rows][:, joints], axis=-1))) * cm
    pccs = []
    for j in range(x.shape[1]):
        if x[:, j].std() > 1e-6 and y[:, j].std() > 1e-6:
            pccs.append(np.corrcoef(x[:, j], y[:, j])[0, 1])
    return rmse, l2p, float(np.mean(pccs)) if pccs else np.nan


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    loso_arguments(ap)
    ap.add_argument("--lengths", nargs="+", type=float, default=[0.1, 0.25, 0.5, 1.0])
    ap.add_argument("--methods", nargs="+", default=["linear", "spline", "hmm", "hhmm-m"])
    ap.add_argument("--blend", type=float, default=None, help="fill's blend (default: its default)")
    ap.add_argument("--max-takes", type=int, default=0, help="at most this many held-out takes per fold (0: all)")
    args = ap.parse_args()

    from posehmm.runtime import enable_x64

    enable_x64()
    from posehmm.cli.fill import seam_ratio
    from posehmm.data.stages import euler_mask
    from posehmm.datasets import resolve_root
    from posehmm.errors import InvalidValueError
    from posehmm.fill import Gap, fill, gap_channels, gap_frames, missing_mask
    from posehmm.models import HHMM, GaussianHMM
    from posehmm.registry import RECOMMENDED, RECOMMENDED_HMM

    root = resolve_root(args.data_dir)
    for action in args.actions:
        rows = Rows()
        t_start = time.perf_counter()
        for fold, pipeline, train, groups, tests, motions in loso_data(root, action):
            held = [m for m in motions if m.meta["trial"] in fold.cross_subject]
            if args.max_takes:
                held = held[: args.max_takes]
            for seed in args.seeds:
                models = {}
                for name in args.methods:
                    if name == "hmm":
                        models[name] = GaussianHMM(args.states, seed=seed, **RECOMMENDED_HMM).fit(train)
                    elif name == "hhmm-m":
                        models[name] = HHMM(args.states, seed=seed, **RECOMMENDED).fit(train)
                for take in held:
                    sk = take.skeleton
                    euler = euler_mask(take.channel_names)
                    truth_pos = np.asarray(sk.forward_kinematics(take), np.float64)
                    joint_index = {j: i for i, j in enumerate(sk.joint_names)}
                    cases = [(L, "interior", s) for L in args.lengths for s in gap_starts(take.duration, L)]
                    if take.duration >= 1.5:
                        cases += [(0.5, "start", 0.0), (0.5, "end", take.duration - 0.5)]
                    for length, where, start in cases:
                        parts = PARTS + (("all",) if where == "interior" else ())
                        for part in parts:
                            gap = Gap(part, start, min(start + length, take.duration))
                            try:
                                cols = gap_channels(take.channel_names, part)
                            except InvalidValueError:        # a part this skeleton lacks
                                continue
                            miss = missing_mask(take, [gap])
                            rows_ = gap_frames(gap, take.num_frames, take.frame_rate)
                            joints = sorted({joint_index[n.rsplit("_", 1)[0]] for n in
                                             (take.channel_names[c] for c in cols)
                                             if n.rsplit("_", 1)[0] in joint_index})
                            masked = take.with_channels(np.where(miss, np.nan, take.channels))
                            group = f"{where} {length:g}s" if part != "all" else f"all {length:g}s"
                            for name in args.methods:
                                if name in ("linear", "spline"):
                                    res = fill(masked, miss, method=name)
                                else:
                                    res = fill(masked, miss, model=models[name], pipeline=pipeline, std=False,
                                               blend=args.blend)
                                out = res.motion.channels
                                pos = np.asarray(sk.forward_kinematics(res.motion), np.float64)
                                r, l2p, pcc = scores(take.channels, out, rows_, cols, sk, truth_pos, pos, joints, euler)
                                rows.add(name, f"{group} rmse", r)
                                rows.add(name, f"{group} l2p", l2p)
                                rows.add(name, f"{group} pcc", pcc)
                                seam = seam_ratio(out, rows_, cols, euler)
                                if seam is not None:
                                    rows.add(name, f"{group} seam", seam)
                            seam = seam_ratio(take.channels, rows_, cols, euler)
                            if seam is not None:
                                rows.add("truth", f"{group} seam", seam)
                print(f"[{action}] -{fold.held_out} seed {seed}: {len(held)} takes, "
                      f"{time.perf_counter() - t_start:.0f} s", flush=True)

        groups_ = list(dict.fromkeys(k.rsplit(" ", 1)[0] for vals in rows.values() for k in vals))
        print(f"\n{action}: leave one subject out, Q={args.states}, seeds {args.seeds}; means over gaps, parts, "
              f"takes and folds")
        for metric, what in (("rmse", "RMSE (deg)"), ("l2p", "L2P (cm)"), ("pcc", "PCC"), ("seam", "seam velocity ratio")):
            print(f"\n{what}\n")
            print("| method | " + " | ".join(groups_) + " |")
            print("|---" * (len(groups_) + 1) + "|")
            for name, vals in rows.items():
                cells = [f"{np.nanmean(vals[f'{g} {metric}']):.3f}"
                         if np.isfinite(vals.get(f"{g} {metric}", [np.nan])).any() else "–" for g in groups_]
                print(f"| {name} | " + " | ".join(cells) + " |")
        print("\nmodel RMSE / the better of linear and spline\n")
        print("| method | " + " | ".join(groups_) + " |")
        print("|---" * (len(groups_) + 1) + "|")
        for name in (n for n in rows if n not in ("linear", "spline", "truth")):
            cells = []
            for g in groups_:
                k = f"{g} rmse"
                best = min(np.mean(rows[m][k]) for m in ("linear", "spline") if m in rows and k in rows[m])
                cells.append(f"{np.mean(rows[name][k]) / best:.3f}")
            print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
