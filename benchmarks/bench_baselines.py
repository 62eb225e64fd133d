"""Training time of the comparison baselines (CRBM, ERD, GPDM) on CMU walking.

Data: CMU walking 35_01-35_10 from ``../shared/data`` (ASF/AMC, 120 fps), downsampled to 30 fps
(every 4th frame), root translations removed, channels with std <= 0.5 (degrees) dropped and the
rest z-scored with the statistics of the training frames. Each method is fitted with its default
settings (``--quick``: about a tenth of the iterations) and the wall time of ``fit`` is printed,
compilation included, plus the steady-state time per iteration.

``--eval`` trains on 35_01-35_08 instead and also scores the missing-body-part reconstruction of
35_09 and 35_10 (hide one body part for the first half of the frames; PCC per hidden channel over
the hidden frames, averaged; MSE in z-units), the protocol of method.md §5.3. The plain HMM's
numbers on this split are in method.md §5.6 (left leg 0.822 / 0.304, right arm 0.691 / 0.683).

Usage::

    . .venv/bin/activate
    python benchmarks/bench_baselines.py                      # all three, float64
    python benchmarks/bench_baselines.py --methods crbm,erd --quick
    python benchmarks/bench_baselines.py --eval --part left_leg
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TRIALS = [f"35_{i:02d}" for i in range(1, 11)]

QUICK = {
    "crbm": {"num_epochs": 20},
    "erd": {"num_steps": 200},
    "gpdm": {"num_iters": 30, "recon_iters": 30},
}


def load_walking(data_dir: Path, trials: list[str]):
    from posehmm.data.io import read_motion

    out = []
    for t in trials:
        m = read_motion(data_dir / "cmu_mocap" / "asf_amc" / f"{t}.amc")
        keep = [i for i, n in enumerate(m.channel_names) if not n.startswith("root_t")]
        out.append((m.channels[::4, keep], [m.channel_names[i] for i in keep]))
    return out


def zscore(train, others):
    allf = np.concatenate(train)
    std = allf.std(axis=0)
    cols = std > 0.5
    mean = allf.mean(axis=0)
    f = lambda s: (s[:, cols] - mean[cols]) / std[cols]  # noqa: E731
    return [f(s) for s in train], [f(s) for s in others], cols


def pcc_mse(x, filled, observed):
    hidden = ~observed
    rs = []
    for d in np.flatnonzero(hidden.any(axis=0)):
        rows = hidden[:, d]
        a, b = x[rows, d], filled[rows, d]
        rs.append(np.corrcoef(a, b)[0, 1] if a.std() > 0 and b.std() > 0 else 0.0)
    return float(np.mean(rs)), float(np.mean((filled - x)[hidden] ** 2))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data-dir", type=Path, default=ROOT / ".." / "shared" / "data")
    ap.add_argument("--methods", default="crbm,erd,gpdm")
    ap.add_argument("--dtype", choices=["float32", "float64"], default="float64")
    ap.add_argument("--quick", action="store_true", help="about a tenth of the default iterations")
    ap.add_argument("--eval", action="store_true", help="train on 35_01-08, score reconstruction of 35_09-10")
    ap.add_argument("--part", default="left_leg", help="body part hidden in --eval (left_leg, right_arm, ...)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="also write the numbers here")
    args = ap.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", args.dtype == "float64")
    from posehmm import registry

    METHODS = {k: registry.model_class(k) for k in registry.kinds() if registry.info(k).size != "num_states"}
    from posehmm.data.preprocess import channel_body_parts

    data = load_walking(args.data_dir.resolve(), TRIALS)
    names = data[0][1]
    split = 8 if args.eval else 10
    train, test, cols = zscore([d[0] for d in data[:split]], [d[0] for d in data[split:]])
    kept = [n for n, c in zip(names, cols) if c]
    print(f"CMU walking {TRIALS[0]}..{TRIALS[split - 1]}: {len(train)} sequences, "
          f"{sum(len(s) for s in train)} frames at 30 fps, D = {train[0].shape[1]} channels; {args.dtype}; "
          f"jax {jax.__version__} on {jax.devices()[0].platform}", flush=True)
    hidden_cols = channel_body_parts(kept).get(args.part, [])
    if args.eval and not hidden_cols:
        print(f"error: no channels of body part {args.part!r} among the kept channels", file=sys.stderr)
        return 2

    results = {}
    for name in [m.strip() for m in args.methods.split(",") if m.strip()]:
        if name not in METHODS:
            print(f"error: unknown method {name!r}; expected {', '.join(METHODS)}", file=sys.stderr)
            return 2
        kwargs = dict(QUICK[name]) if args.quick else {}
        model = METHODS[name](seed=args.seed, **kwargs)
        t0 = time.perf_counter()
        model.fit(train, progress=True)
        seconds = time.perf_counter() - t0
        info = model.info
        row = {"fit_seconds": seconds, "iterations": info.num_iters, "final_loss": float(info.loss[-1]),
               "config": model._config(), **{k: v for k, v in info.extra.items() if k != "message"}}
        # steady-state cost per iteration: refit for a few iterations (compiled programs cached)
        few = {"crbm": {"num_epochs": 5}, "erd": {"num_steps": 50}, "gpdm": {"num_iters": 5}}[name]
        t0 = time.perf_counter()
        METHODS[name](seed=args.seed, **{**kwargs, **few}).fit(train, progress=False)
        per_iter = (time.perf_counter() - t0) / next(iter(few.values()))
        row["seconds_per_iteration_warm"] = per_iter
        line = (f"{name:5s} fit {seconds:8.1f} s  ({info.num_iters} {'epochs' if name == 'crbm' else 'steps'}"
                f" ; {per_iter * 1e3:.1f} ms/iter warm)  final loss {row['final_loss']:.4g}")
        if args.eval:
            scores = []
            t0 = time.perf_counter()
            for x in test:
                observed = np.ones(x.shape, bool)
                observed[: x.shape[0] // 2, hidden_cols] = False
                filled = model.reconstruct(np.where(observed, x, np.nan), observed)
                scores.append(pcc_mse(x, filled, observed))
            row["reconstruct_seconds"] = time.perf_counter() - t0
            row["pcc"], row["mse"] = (float(np.mean([s[i] for s in scores])) for i in (0, 1))
            line += f"  | {args.part} PCC {row['pcc']:.3f} MSE {row['mse']:.3f} ({row['reconstruct_seconds']:.1f} s)"
        t0 = time.perf_counter()
        gen = model.sample(args.seed, 16, 60).x
        row["sample_16x60_seconds"] = time.perf_counter() - t0
        row["sample_finite"] = bool(all(np.all(np.isfinite(g)) for g in gen))
        print(line + f"  | sample 16x60 {row['sample_16x60_seconds']:.1f} s", flush=True)
        results[name] = row
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
