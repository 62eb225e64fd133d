"""Time ``reconstruct`` and ``sample`` with dynamic features (``deltas``) against frame-wise (today's)
on the benchmark shape: 64 windows x 60 frames x 62 channels, Q = 10, float64, warm (compiled).

    python benchmarks/bench_trajectory.py [--repeats 10] [--default-malloc]

Rows: ``reconstruct`` with the first sixth of the channels hidden over the first half of every window
(a body part: only those channels are solved for), ``reconstruct (all)`` with every other channel
hidden over the whole window (every channel solved for), and ``sample``. The calls of every row run
round-robin, ``--repeats`` rounds, and each time is the best round: on a shared machine the rows then
see the same load. The process keeps freed memory as the ``posehmm`` command does
(:func:`posehmm.runtime.tune_malloc`; ``--default-malloc`` leaves glibc's defaults). Prints the
milliseconds per call and the ratio deltas / frame-wise.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def model(deltas: int, q: int, d: int, seed: int = 0, subject: bool = False):
    import jax.numpy as jnp

    from posehmm.models import GaussianHMM
    from posehmm.params import HMMParams

    rng = np.random.default_rng(seed)
    k = deltas + 1
    params = HMMParams(jnp.asarray(rng.dirichlet(np.ones(q))), jnp.asarray(rng.dirichlet(np.ones(q) * 5, size=q)),
                       jnp.asarray(rng.normal(size=(q, k * d))), jnp.asarray(rng.normal(scale=0.2, size=(q, k * d))))
    m = GaussianHMM.from_params(params, deltas=deltas, subject_offset=subject)
    if subject:                                 # the subject level: a take's offset, prior N(0, 0.5 I)
        m.offset_cov = 0.5 * np.eye(d)
    return m


def best_of(calls: dict, repeats: int) -> dict:
    """The best time of each of ``calls`` (name: function) over ``repeats`` round-robin rounds, after a
    compiling call of each."""
    for f in calls.values():
        f()
    best = {name: float("inf") for name in calls}
    for _ in range(repeats):
        for name, f in calls.items():
            t0 = time.perf_counter()
            f()
            best[name] = min(best[name], time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--windows", type=int, default=64)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--channels", type=int, default=62)
    ap.add_argument("--states", type=int, default=10)
    ap.add_argument("--default-malloc", action="store_true", help="leave glibc's malloc settings")
    ap.add_argument("--subject", action="store_true",
                    help="give the deltas=2 model the subject level (posehmm fit's default): each window's offset "
                         "is then MAP-estimated (up to 10 E-steps) before the imputation")
    args = ap.parse_args()
    from posehmm.runtime import enable_x64, tune_malloc

    enable_x64()
    tuned = False if args.default_malloc else tune_malloc()
    rng = np.random.default_rng(1)
    n, t, d = args.windows, args.frames, args.channels
    xs = [rng.normal(size=(t, d)) for _ in range(n)]
    part = [np.ones((t, d), bool) for _ in range(n)]
    for o in part:
        o[: t // 2, : d // 6] = False                         # a hidden part over the first half
    every = [np.ones((t, d), bool) for _ in range(n)]
    for o in every:
        o[:, 1::2] = False                                    # every other channel, all frames
    models = {deltas: model(deltas, args.states, d, subject=args.subject and deltas == 2) for deltas in (0, 2)}
    rows = (("reconstruct", lambda m: m.reconstruct(xs, part)), ("reconstruct (all)", lambda m: m.reconstruct(xs, every)),
            ("sample", lambda m: m.sample(0, n, t)))
    calls = {(name, deltas): (lambda f=f, m=m: f(m)) for name, f in rows for deltas, m in models.items()}
    times = best_of(calls, args.repeats)
    print(f"shape {n} x {t} x {d}, Q={args.states}, float64, best of {args.repeats} round-robin rounds, "
          f"malloc {'tuned' if tuned else 'default'}")
    for name, _ in rows:
        base, new = times[(name, 0)], times[(name, 2)]
        print(f"{name:18s} frame-wise {base * 1e3:8.1f} ms   deltas=2{' + subject' if args.subject else ''} "
              f"{new * 1e3:8.1f} ms   ratio {new / base:5.2f}x")


if __name__ == "__main__":
    main()
