"""Where the time of ``posehmm reproduce`` goes: seconds per phase (loading, each method's fits and
evaluations, figures), from a run made here or from the ``results.json`` of earlier runs.

    python benchmarks/bench_reproduce.py --data-dir ../shared/data --quick          # run, then report
    python benchmarks/bench_reproduce.py --data-dir ../shared/data --jobs 2         # the full tables
    python benchmarks/bench_reproduce.py --results before/results.json after/results.json   # compare

With several result files the table has one column per file (before, after) and their ratio.
Seconds are summed over actions; with ``--jobs N`` the actions overlap, so the phases add up to
more than the wall time, which is printed separately. Phases of runs made before the per-phase
timings were recorded show only their fits.

The data used in this project was obtained from mocap.cs.cmu.edu. The database was created with
funding from NSF EIA-0196217.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections import defaultdict
from pathlib import Path


def phases(results: dict) -> dict[str, float]:
    """Seconds per phase, summed over actions: ``load``, ``figures`` and ``<method> <phase>``."""
    out: dict[str, float] = defaultdict(float)
    for act in results["actions"].values():
        for k, v in act.get("seconds", {}).items():
            out[k] += v
        for run in act["runs"]:
            per = run.get("seconds") or {"fit": run.get("fit_seconds", 0.0)}
            for k, v in per.items():
                out[f"{run['method']} {k}"] += v
    return dict(out)


def report(files: list[Path]) -> None:
    runs = [json.loads(Path(f).read_text()) for f in files]
    tabs = [phases(r) for r in runs]
    keys = sorted({k for t in tabs for k in t}, key=lambda k: -max(t.get(k, 0.0) for t in tabs))
    head = "".join(f"{Path(f).parent.name[:14]:>16s}" for f in files)
    print(f"{'phase':36s}{head}" + ("       ratio" if len(files) == 2 else ""))
    for k in keys:
        vals = [t.get(k, float("nan")) for t in tabs]
        ratio = f"{vals[0] / vals[1]:11.2f}x" if len(vals) == 2 and vals[1] > 0 else ""
        print(f"{k:36s}" + "".join(f"{v:16.1f}" for v in vals) + ratio)
    print(f"{'sum of phases':36s}" + "".join(f"{sum(t.values()):16.1f}" for t in tabs))
    print(f"{'wall (results.json seconds)':36s}" + "".join(f"{r.get('seconds', float('nan')):16.1f}" for r in runs))
    for f, r in zip(files, runs):
        c = r["config"]
        print(f"{f}: actions {', '.join(r['actions'])}; methods {', '.join(c['methods'])}; Q {c['states']}; "
              f"seeds {c['seeds']}; jobs {c.get('jobs', 1)}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", nargs="+", type=Path, help="report these results.json files instead of running")
    ap.add_argument("--data-dir", type=Path, default=Path("../shared/data"))
    ap.add_argument("--quick", action="store_true", help="the quick configuration")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--actions", nargs="+")
    ap.add_argument("--out", type=Path, help="output folder of the run (default: a temporary one)")
    args = ap.parse_args(argv)
    if args.results:
        report(args.results)
        return 0
    from posehmm.experiments.reproduce import ReproduceConfig, reproduce
    from posehmm.runtime import enable_x64

    enable_x64()
    cfg = ReproduceConfig.quick() if args.quick else ReproduceConfig()
    cfg.jobs, cfg.actions = args.jobs, tuple(args.actions) if args.actions else None
    out = args.out or Path(tempfile.mkdtemp(prefix="bench_reproduce_"))
    reproduce(args.data_dir, out, cfg, log=lambda s: print(s, file=sys.stderr, flush=True))
    report([out / "results.json"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
