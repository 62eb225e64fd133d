"""Compilation of the HMM family's programs: :data:`posehmm._jit.FAST_COMPILE` against XLA's defaults.

    python benchmarks/bench_compile.py --data-dir ../shared/data          # real walking windows
    python benchmarks/bench_compile.py                                    # the embedded demo data

Each configuration runs in fresh processes (nothing compiled yet, no persistent compilation cache),
alternating, ``--repeats`` times: ``POSEHMM_DEFAULT_XLA=1`` (XLA's defaults) and the library's default
(``FAST_COMPILE``). A process fits HMM, HHMM-M and HHMM-A (``--epochs``) at ``--states``, twice on the
same data: the first fit is cold (compilation plus run), the second runs the compiled programs. It
prints per kind the cold and warm fit seconds and XLA's own compile seconds (JAX's monitoring
events), the best of the repeats, their ratio, and the largest difference between the two
configurations' fitted parameters.

The data used in this project was obtained from mocap.cs.cmu.edu. The database was created with
funding from NSF EIA-0196217.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

CHILD = r"""
import json, sys, time
import jax.monitoring
compile_s = [0.0]
def listen(event, duration, **kw):
    if event.endswith("backend_compile_duration"):
        compile_s[0] += duration
jax.monitoring.register_event_duration_secs_listener(listen)
import numpy as np
from posehmm.runtime import enable_x64
enable_x64()
from posehmm.experiments.reproduce import SPLITS, fit_method, kind_options, load_action
data_dir, q, epochs = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
if data_dir:
    from posehmm.datasets import resolve_root
    train = load_action(SPLITS["walking"], resolve_root(data_dir), 60, 10, 30)[1]
else:
    from posehmm.data.preprocess import Pipeline
    from posehmm.datasets import demo_dataset
    motions = demo_dataset()
    train = Pipeline.fit(motions, window=60, stride=10).transform_many(motions)
out, models = {}, {}
for kind in ("hmm", "hhmm-m", "hhmm-a"):
    for rep in ("cold", "warm"):
        compile_s[0] = 0.0
        t0 = time.perf_counter()
        opts = kind_options(kind, adversarial_epochs=epochs) if kind == "hhmm-a" else {}
        init = models.get("hhmm-m") if kind == "hhmm-a" else None
        m = fit_method(kind, q, train, 0, init_model=init, options=opts)
        out[f"{kind} {rep}"] = [time.perf_counter() - t0, compile_s[0]]
    models[kind] = m
leaves = {}
for kind, m in models.items():
    state = m.hyper if hasattr(m, "hyper") and m.hyper is not None else m.params
    leaves[kind] = [np.asarray(v, np.float64).tolist() for v in jax.tree_util.tree_leaves(state)]
print(json.dumps({"seconds": out, "leaves": leaves}))
"""


def run(data_dir: str, q: int, epochs: int, default_xla: bool) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", "XLA_FLAGS")}
    env["POSEHMM_DEFAULT_XLA"] = "1" if default_xla else "0"
    r = subprocess.run([sys.executable, "-c", CHILD, data_dir, str(q), str(epochs)], capture_output=True, text=True,
                       env=env, timeout=1800)
    if r.returncode != 0:
        sys.exit(f"benchmark process failed:\n{r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data-dir", default="", help="motion-capture root (default: the embedded demo data)")
    p.add_argument("--states", type=int, default=10)
    p.add_argument("--epochs", type=int, default=30, help="HHMM-A epochs (reproduce's default)")
    p.add_argument("--repeats", type=int, default=2)
    args = p.parse_args(argv)
    runs = {False: [], True: []}
    for _ in range(args.repeats):
        for default_xla in (True, False):
            runs[default_xla].append(run(args.data_dir, args.states, args.epochs, default_xla))
    keys = list(runs[False][0]["seconds"])

    def best(default_xla, key, i):
        return min(r["seconds"][key][i] for r in runs[default_xla])

    print(f"data: {args.data_dir or 'demo'}; Q={args.states}; HHMM-A {args.epochs} epochs; best of {args.repeats} "
          "fresh processes each")
    print(f"{'fit':16s}{'XLA defaults':>14s}{'FAST_COMPILE':>14s}{'ratio':>8s}   "
          f"{'compile: defaults':>18s}{'FAST_COMPILE':>14s}{'ratio':>8s}")
    for k in keys:
        a, b = best(True, k, 0), best(False, k, 0)
        ca, cb = best(True, k, 1), best(False, k, 1)
        cr = f"{ca / cb:7.2f}x" if cb > 0 else "       -"
        print(f"{k:16s}{a:13.2f}s{b:13.2f}s{a / b:7.2f}x   {ca:17.2f}s{cb:13.2f}s{cr}")
    import numpy as np

    diff = 0.0
    for kind, la in runs[True][0]["leaves"].items():
        for x, y in zip(la, runs[False][0]["leaves"][kind]):
            x, y = np.asarray(x), np.asarray(y)
            diff = max(diff, float(np.max(np.abs(x - y) / np.maximum(1.0, np.abs(x)))))
    print(f"largest relative difference of the fitted parameters between the two: {diff:.1e}")


if __name__ == "__main__":
    main()
