"""Time ``reconstruct`` and ``sample`` with dynamic features (``deltas``) against frame-wise (today's)
on the benchmark shape: 64 windows x 60 frames x 62 channels, Q = 10, float64, warm (compiled).

    python benchmarks/bench_trajectory.py [--repeats 5]

Prints the seconds per call of each and the ratio deltas / frame-wise.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def model(deltas: int, q: int, d: int, seed: int = 0):
    import jax.numpy as jnp

    from posehmm.models import GaussianHMM
    from posehmm.params import HMMParams

    rng = np.random.default_rng(seed)
    k = deltas + 1
    params = HMMParams(jnp.asarray(rng.dirichlet(np.ones(q))), jnp.asarray(rng.dirichlet(np.ones(q) * 5, size=q)),
                       jnp.asarray(rng.normal(size=(q, k * d))), jnp.asarray(rng.normal(scale=0.2, size=(q, k * d))))
    return GaussianHMM.from_params(params, deltas=deltas)


def best(f, repeats: int) -> float:
    f()                                   # compile
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--windows", type=int, default=64)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--channels", type=int, default=62)
    ap.add_argument("--states", type=int, default=10)
    args = ap.parse_args()
    from posehmm.runtime import enable_x64

    enable_x64()
    rng = np.random.default_rng(1)
    n, t, d = args.windows, args.frames, args.channels
    xs = [rng.normal(size=(t, d)) for _ in range(n)]
    obs = [np.ones((t, d), bool) for _ in range(n)]
    for o in obs:
        o[: t // 2, : d // 6] = False                         # a hidden part over the first half
    rows = {}
    for deltas in (0, 2):
        m = model(deltas, args.states, d)
        rows[deltas] = (best(lambda: m.reconstruct(xs, obs), args.repeats),
                        best(lambda: m.sample(0, n, t), args.repeats))
    print(f"shape {n} x {t} x {d}, Q={args.states}, float64, best of {args.repeats}")
    for name, i in (("reconstruct", 0), ("sample", 1)):
        base, new = rows[0][i], rows[2][i]
        print(f"{name:12s} frame-wise {base * 1e3:8.1f} ms   deltas=2 {new * 1e3:8.1f} ms   ratio {new / base:5.2f}x")


if __name__ == "__main__":
    main()
