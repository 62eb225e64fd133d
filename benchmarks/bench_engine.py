"""Benchmark of the posehmm inference engine against hmmlearn and (when importable) dynamax.

A script, never a test. One synthetic data set per configuration (a random diagonal-Gaussian HMM,
fixed seed), timed after warm-up; compile time (first call minus the median) is reported apart.

hmmlearn is timed in both documented ``implementation`` settings of ``GaussianHMM``, ``"log"`` (its
default) and ``"scaling"`` (documented as generally faster), as the peers ``hl-log`` and
``hl-scaling``; each task also prints posehmm's ratio against the faster of the two.

Tasks: log-likelihood, posteriors, one EM step (closed-form M-step), gradient of the batch's total
log-likelihood (posehmm ``batch_loglik_grad`` "fisher"; dynamax ``jax.grad``; hmmlearn has none) and
Viterbi. Configurations ``(N, T, D, Q)``:
A (64, 256, 62, 10), B (64, 256, 62, 40), C (8, 2048, 62, 20), D (1024, 128, 62, 10).
Each dtype runs in its own child process (float32 with ``jax_enable_x64`` off, float64 with it on),
so the peers run in that dtype too (hmmlearn always computes in float64).

The distance from the compute bound is ``time * peak / useful_flops``, with the useful FLOPs of each
kernel counted below and the peak GFLOP/s measured in the same process with a large matmul.

Usage::

    python benchmarks/bench_engine.py                        # everything (several minutes)
    python benchmarks/bench_engine.py --configs A,B --dtypes float64 --repeats 3
    python benchmarks/bench_engine.py --quick                # config A, float32, few repeats
    python benchmarks/bench_engine.py --configs D --hugepages  # malloc with transparent huge pages

Large configurations (D: one (N, T, D) float64 array is 65 MB) are dominated on glibc by first-touch
page faults: XLA allocates a program's temporaries as one block, above malloc's mmap threshold
(32 MiB) that block is a fresh mapping on every call, and every 4 KiB page of it faults. The header
prints the ``GLIBC_TUNABLES`` in effect.

Smaller temporaries fault too with glibc's defaults: the freed top of the heap is trimmed after
each call and faulted in again on the next (a Viterbi pass on A: 2324 faults and 4.8 ms per call).
The timing processes therefore call :func:`posehmm.tune_malloc` first (as the ``posehmm`` command
does), which keeps freed memory in the heap for every library in the process; ``--default-malloc``
leaves glibc's defaults.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from functools import partial

CONFIGS = {
    "A": (64, 256, 62, 10),
    "B": (64, 256, 62, 40),
    "C": (8, 2048, 62, 20),
    "D": (1024, 128, 62, 10),
}
TASKS = ("loglik", "posteriors", "em_step", "gradient", "viterbi")
GRAD_QS = (5, 10, 20, 40)
GRAD_N = 8          # sequences in the forward-vs-fisher comparison (both methods vmapped over them)


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--configs", default="A,B,C,D", help="comma-separated subset of A,B,C,D")
    p.add_argument("--dtypes", default="float32,float64", help="comma-separated subset of float32,float64")
    p.add_argument("--repeats", type=int, default=5,
                   help="minimum timed calls per task after warm-up (fast tasks get more, filling 0.5 s; median reported)")
    p.add_argument("--quick", action="store_true", help="config A, float32, >= 2 timed calls, gradient Q in {5, 10}")
    p.add_argument("--no-peers", action="store_true", help="time posehmm only")
    p.add_argument("--no-grad-compare", action="store_true", help="skip the forward-vs-fisher gradient table")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--hugepages", action="store_true",
                   help="run with GLIBC_TUNABLES=glibc.malloc.hugetlb=1 (transparent huge pages for malloc's large "
                        "mappings: far fewer first-touch page faults on big temporaries, for every library timed)")
    p.add_argument("--default-malloc", action="store_true",
                   help="leave glibc's malloc defaults (by default the timing processes call posehmm.tune_malloc(), "
                        "which applies to every library timed in them)")
    args = p.parse_args(argv)
    if args.quick:
        args.configs, args.dtypes, args.repeats = "A", "float32", 2
    args.configs = [c.strip().upper() for c in args.configs.split(",") if c.strip()]
    args.dtypes = [d.strip() for d in args.dtypes.split(",") if d.strip()]
    for c in args.configs:
        if c not in CONFIGS:
            p.error(f"unknown config {c!r}; choose from {','.join(CONFIGS)}")
    for d in args.dtypes:
        if d not in ("float32", "float64"):
            p.error(f"unknown dtype {d!r}; choose float32 or float64")
    return args


# --------------------------------------------------------------------------- data and FLOP counts

def make_data(cfg: str, seed: int):
    """A random diagonal-Gaussian HMM and N sequences of length T sampled from it (numpy float64)."""
    import numpy as np

    n, t, d, q = CONFIGS[cfg]
    rng = np.random.default_rng([seed, ord(cfg)])
    pi = rng.dirichlet(np.full(q, 5.0))
    a = 0.8 * np.eye(q) + 0.2 * rng.dirichlet(np.ones(q), size=q)
    a /= a.sum(axis=1, keepdims=True)
    means = 3.0 * rng.standard_normal((q, d))
    sigma = rng.uniform(0.5, 1.5, (q, d))
    cum_pi, cum_a = np.cumsum(pi), np.cumsum(a, axis=1)
    z = np.empty((n, t), dtype=np.int64)
    z[:, 0] = np.minimum((rng.random(n)[:, None] > cum_pi[None]).sum(1), q - 1)
    for s in range(1, t):
        z[:, s] = np.minimum((rng.random(n)[:, None] > cum_a[z[:, s - 1]]).sum(1), q - 1)
    x = means[z] + sigma[z] * rng.standard_normal((n, t, d))
    return (pi, a, means, sigma), x


def useful_flops(task: str, n: int, t: int, d: int, q: int) -> float:
    """Multiply-adds counted as 2 FLOPs; transcendental and elementwise O(TQ) work ignored.

    emission matrix product ``(T, 2D) @ (2D, Q)``: 4TQD; one forward pass (``alpha @ A``): 2TQ^2;
    backward pass 2TQ^2; transition counts ``alpha^T @ w``: 2TQ^2; sufficient statistics or the
    emission gradient (``gamma^T x``, ``gamma^T x^2``): 4TQD; Viterbi max-plus: 2TQ^2.
    """
    emis, fwd, stats = 4 * t * q * d, 2 * t * q * q, 4 * t * q * d
    per_seq = {
        "loglik": emis + fwd,
        "posteriors": emis + 3 * fwd,
        "em_step": emis + 3 * fwd + stats,
        "gradient": emis + 3 * fwd + stats,
        "viterbi": emis + fwd,
    }[task]
    return float(n * per_seq)


# --------------------------------------------------------------------------- timing helpers

# Warm-up: the first calls of a compiled program are slower than the steady state (the allocator's
# heap grows and pages fault in on the first few calls; measured on config A, float32, log-likelihood:
# 3.4, 6.0, 2.4, 2.1 ms, then 1.6-2.1 ms from the fifth call on). Every library is warmed up alike:
# calls until WARMUP_S has passed (at least one, at most MAX_WARMUP_CALLS).
WARMUP_S = 0.25
MAX_WARMUP_CALLS = 50
# Timed calls: at least ``repeats`` and, for fast calls, enough to fill MIN_TIMED_S (at most
# MAX_TIMED_CALLS), so the median of a millisecond kernel is not one of five samples from a noisy VM.
MIN_TIMED_S = 0.5
MAX_TIMED_CALLS = 500


def time_call(fn, repeats: int):
    """``(first_call_s, median_wall_s, median_cpu_s, n_timed)`` of ``fn()`` (``fn`` blocks until its
    result is ready). The first call (compilation included) is timed apart; warm-up calls follow
    until ``WARMUP_S`` has passed (at least one, at most ``MAX_WARMUP_CALLS``); then at least
    ``repeats`` timed calls, more (up to ``MAX_TIMED_CALLS``) while they total under ``MIN_TIMED_S``. The CPU time is
    this process's, all threads: on a loaded machine it shows what the wall clock loses to other
    processes."""
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    w0, n_warm = time.perf_counter(), 0
    while n_warm == 0 or (n_warm < MAX_WARMUP_CALLS and time.perf_counter() - w0 < WARMUP_S):
        fn()
        n_warm += 1
    walls, cpus = [], []
    while len(walls) < repeats or (sum(walls) < MIN_TIMED_S and len(walls) < MAX_TIMED_CALLS):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return first, statistics.median(walls), statistics.median(cpus), len(walls)


def measure_peak_gflops(dtype, size: int = 2048, repeats: int = 5) -> float:
    import jax
    import jax.numpy as jnp

    key = jax.random.PRNGKey(0)
    a = jax.random.normal(key, (size, size), dtype)
    b = jax.random.normal(jax.random.PRNGKey(1), (size, size), dtype)
    mm = jax.jit(jnp.matmul)
    _, med, _, _ = time_call(lambda: mm(a, b).block_until_ready(), repeats)
    return 2.0 * size**3 / med / 1e9


# --------------------------------------------------------------------------- the three libraries

def bench_posehmm(true_params, x_np, dtype, repeats):
    import jax
    import jax.numpy as jnp
    import numpy as np

    from posehmm.hmm.gradients import batch_loglik_grad
    from posehmm.hmm import HMMParams, log_likelihood, posteriors, viterbi
    from posehmm.learn.em import em_step

    pi, a, means, sigma = true_params
    params = HMMParams(*(jnp.asarray(v, dtype) for v in (pi, a, means, np.log(sigma))))
    x = jnp.asarray(x_np, dtype)
    mask = jnp.ones(x.shape[:2], bool)
    centre = jnp.mean(x, axis=(0, 1))
    mv = jnp.asarray(1e-3, dtype)

    ll_b = jax.jit(jax.vmap(log_likelihood, in_axes=(None, 0, 0)))
    post_b = jax.jit(jax.vmap(posteriors, in_axes=(None, 0, 0)))
    vit_b = jax.jit(jax.vmap(viterbi, in_axes=(None, 0, 0)))

    def grad_b(p, xx, mm):     # the summed gradient of a batch under one shared model (input checks included)
        return batch_loglik_grad(p, xx, mm, method="fisher")

    fns = {
        "loglik": lambda: ll_b(params, x, mask).block_until_ready(),
        "posteriors": lambda: post_b(params, x, mask).smoothed_probs.block_until_ready(),
        "em_step": lambda: jax.block_until_ready(em_step(params, x, mask, centre, mv)),
        "gradient": lambda: jax.block_until_ready(grad_b(params, x, mask)),
        "viterbi": lambda: vit_b(params, x, mask)[0].block_until_ready(),
    }
    res = {k: time_call(f, repeats) for k, f in fns.items()}
    ll = float(jnp.sum(ll_b(params, x, mask).astype(jnp.float64 if dtype == "float64" else jnp.float32)))
    states = np.asarray(vit_b(params, x, mask)[0])
    return res, ll, states


HMMLEARN_IMPLS = ("log", "scaling")   # GaussianHMM(implementation=...): both documented settings


def bench_hmmlearn(true_params, x_np, repeats, implementation="log"):
    import numpy as np
    from hmmlearn.hmm import GaussianHMM

    pi, a, means, sigma = true_params
    n, t, d = x_np.shape
    q = len(pi)
    flat = x_np.reshape(n * t, d)
    lengths = [t] * n

    def model(n_iter=1):
        m = GaussianHMM(n_components=q, covariance_type="diag", n_iter=n_iter, init_params="", params="stmc",
                        tol=0.0, implementation=implementation)
        m.startprob_, m.transmat_, m.means_, m.covars_ = pi, a, means, sigma**2
        m.n_features = d
        return m

    m = model()
    fns = {
        "loglik": lambda: m.score(flat, lengths),
        "posteriors": lambda: m.predict_proba(flat, lengths),
        "em_step": lambda: model().fit(flat, lengths),
        "viterbi": lambda: m.decode(flat, lengths),
    }
    res = {k: time_call(f, repeats) for k, f in fns.items()}
    _, states = m.decode(flat, lengths)
    return res, float(m.score(flat, lengths)), np.asarray(states).reshape(n, t)


def bench_dynamax(true_params, x_np, dtype, repeats):
    import jax
    import jax.numpy as jnp
    from dynamax.hidden_markov_model import DiagonalGaussianHMM

    pi, a, means, sigma = true_params
    q, d = means.shape
    hmm = DiagonalGaussianHMM(q, d)
    params, props = hmm.initialize(jax.random.PRNGKey(0), initial_probs=jnp.asarray(pi, dtype),
                                   transition_matrix=jnp.asarray(a, dtype),
                                   emission_means=jnp.asarray(means, dtype),
                                   emission_scale_diags=jnp.asarray(sigma, dtype))
    x = jnp.asarray(x_np, dtype)
    ll_b = jax.jit(jax.vmap(hmm.marginal_log_prob, in_axes=(None, 0)))
    post_b = jax.jit(jax.vmap(hmm.smoother, in_axes=(None, 0)))
    vit_b = jax.jit(jax.vmap(hmm.most_likely_states, in_axes=(None, 0)))

    @jax.jit
    def em_b(p, xx):
        stats, lls = jax.vmap(partial(hmm.e_step, p))(xx)
        new, _ = hmm.m_step(p, props, stats, hmm.initialize_m_step_state(p, props))
        return new, jnp.sum(lls)

    grad_b = jax.jit(jax.grad(lambda p, xx: jnp.sum(jax.vmap(hmm.marginal_log_prob, in_axes=(None, 0))(p, xx))))

    fns = {
        "loglik": lambda: ll_b(params, x).block_until_ready(),
        "posteriors": lambda: post_b(params, x).smoothed_probs.block_until_ready(),
        "em_step": lambda: jax.block_until_ready(em_b(params, x)),
        "gradient": lambda: jax.block_until_ready(grad_b(params, x)),
        "viterbi": lambda: vit_b(params, x).block_until_ready(),
    }
    res = {k: time_call(f, repeats) for k, f in fns.items()}
    return res, float(jnp.sum(ll_b(params, x)))


def bench_grad_methods(dtype, repeats, qs, seed, n: int = GRAD_N):
    """Median seconds of loglik_grad "forward" vs "fisher", vmapped over ``n`` sequences, T=256, D=62."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from posehmm.hmm.gradients import loglik_grad
    from posehmm.hmm import HMMParams

    rows = []
    for q in qs:
        rng = np.random.default_rng([seed, q])
        t, d = 256, 62
        pi = rng.dirichlet(np.full(q, 5.0))
        a = 0.8 * np.eye(q) + 0.2 * rng.dirichlet(np.ones(q), size=q)
        means = 3.0 * rng.standard_normal((q, d))
        sigma = rng.uniform(0.5, 1.5, (q, d))
        z = rng.integers(0, q, (n, t))
        xs = means[z] + sigma[z] * rng.standard_normal((n, t, d))
        params = HMMParams(*(jnp.asarray(v, dtype) for v in (pi, a, means, np.log(sigma))))
        x = jnp.asarray(xs, dtype)
        out, grads = {}, {}
        for method in ("fisher", "forward"):
            f = jax.jit(jax.vmap(partial(loglik_grad, method=method), in_axes=(None, 0)))
            reps = repeats if (method == "fisher" or q <= 10) else max(1, min(repeats, 2))
            out[method] = time_call(lambda: jax.block_until_ready(f(params, x)), reps)
            grads[method] = f(params, x)
        num = sum(float(jnp.sum((u - v) ** 2)) for u, v in zip(grads["forward"], grads["fisher"]))
        den = sum(float(jnp.sum(v**2)) for v in grads["fisher"])
        rows.append((q, out["forward"], out["fisher"], (num / den) ** 0.5))
    return rows


# --------------------------------------------------------------------------- reporting

def fmt_ms(s):
    return "n/a" if s is None else (f"{s * 1e3:9.2f}" if s < 100 else f"{s:8.1f}s")


def run_dtype(args, dtype: str) -> None:
    import posehmm

    tuned = False if args.default_malloc else posehmm.tune_malloc()
    import jax

    jax.config.update("jax_enable_x64", dtype == "float64")
    import numpy as np

    try:
        import dynamax  # noqa: F401
        have_dynamax = not args.no_peers
        dyn_note = "dynamax " + getattr(dynamax, "__version__", "?")
    except Exception as exc:  # ImportError, or a broken tfp/jax combination
        have_dynamax = False
        dyn_note = f"dynamax not importable ({type(exc).__name__}: {exc}); skipped"
    import hmmlearn

    peak = measure_peak_gflops(dtype)
    malloc_note = "glibc defaults" if args.default_malloc else f"posehmm.tune_malloc() applied: {tuned}"
    print(f"\n=== {dtype} | jax {jax.__version__} on {jax.devices()[0].platform} ({os.cpu_count()} cores) | "
          f"hmmlearn {hmmlearn.__version__} | {dyn_note} | GLIBC_TUNABLES={os.environ.get('GLIBC_TUNABLES', '')!r} | "
          f"malloc: {malloc_note}")
    print(f"peak (jnp.matmul 2048^2, {dtype}): {peak:.1f} GFLOP/s")
    for cfg in args.configs:
        n, t, d, q = CONFIGS[cfg]
        true_params, x = make_data(cfg, args.seed)
        ph, ll_p, st_p = bench_posehmm(true_params, x, dtype, args.repeats)
        hl, dy = {}, None
        if not args.no_peers:   # both hmmlearn settings: the same model and the same data
            hl = {impl: bench_hmmlearn(true_params, x, args.repeats, impl) for impl in HMMLEARN_IMPLS}
        if have_dynamax:
            dy, ll_d = bench_dynamax(true_params, x, dtype, args.repeats)
        print(f"\n[{cfg}] N={n} T={t} D={d} Q={q} {dtype}: median ms over >= {args.repeats} calls "
              f"after warm-up (n = posehmm's timed calls: >= {MIN_TIMED_S} s of them, at most {MAX_TIMED_CALLS}); "
              "(cmp) = compile s (first call minus median); "
              "(cpu) = process CPU time; x = peer/posehmm; x best = faster hmmlearn setting/posehmm "
              "(which in parentheses); bound = time*peak/FLOPs")
        print(f"{'task':<11}{'posehmm':>10}{'(cpu)':>9}{'(cmp)':>7}{'n':>5}{'hl-log':>10}{'x':>7}{'hl-scaling':>11}{'x':>7}"
              f"{'x best':>9} {'(which hl)':<10}{'dynamax':>10}{'(cmp)':>7}{'x':>7}{'GFLOP':>8}{'GFLOP/s':>9}{'bound':>7}")
        for task in TASKS:
            first, med, cpu, n_timed = ph[task]
            hs = {impl: r[0].get(task) for impl, r in hl.items()}
            dd = dy.get(task) if dy else None
            fl = useful_flops(task, n, t, d, q)
            line = f"{task:<11}{fmt_ms(med):>10}{fmt_ms(cpu):>9}{max(first - med, 0):7.2f}{n_timed:5d}"
            for impl, width in zip(HMMLEARN_IMPLS, (10, 11)):
                h = hs.get(impl)
                line += f"{fmt_ms(h[1] if h else None):>{width}}{(h[1] / med if h else float('nan')):7.1f}"
            timed = {impl: h[1] for impl, h in hs.items() if h}
            best = min(timed, key=timed.get) if timed else None
            line += f"{timed[best] / med:9.1f} {'(' + best + ')':<10}" if best else f"{'nan':>9}{'':11}"
            line += f"{fmt_ms(dd[1] if dd else None):>10}"
            line += f"{(max(dd[0] - dd[1], 0) if dd else float('nan')):7.2f}{(dd[1] / med if dd else float('nan')):7.1f}"
            line += f"{fl / 1e9:8.3f}{fl / med / 1e9:9.1f}{med * peak * 1e9 / fl:7.1f}"
            print(line.replace("nan", "  -"))
        agree = []
        for impl, (_, ll_h, st_h) in hl.items():
            agree.append(f"|ll_posehmm - ll_hmmlearn-{impl}|/|ll| = {abs(ll_p - ll_h) / abs(ll_h):.2e}")
            agree.append(f"viterbi paths equal hmmlearn-{impl} on {np.mean(st_p == st_h) * 100:.2f}% of frames")
        if dy:
            agree.append(f"|ll_posehmm - ll_dynamax|/|ll| = {abs(ll_p - ll_d) / abs(ll_d):.2e}")
        print(f"log-likelihood {ll_p:.6e}; " + "; ".join(agree))
    if not args.no_grad_compare:
        qs = (5, 10) if args.quick else GRAD_QS
        print(f"\nloglik_grad forward vs fisher, vmapped over N={GRAD_N} sequences, T=256 D=62 {dtype} (median ms):")
        print(f"{'Q':>4}{'forward':>12}{'(cmp s)':>9}{'fisher':>10}{'(cmp s)':>9}{'speed-up':>10}{'rel diff':>10}")
        for q, fw, fi, rel in bench_grad_methods(dtype, args.repeats, qs, args.seed):
            print(f"{q:>4}{fmt_ms(fw[1]):>12}{max(fw[0] - fw[1], 0):9.2f}{fmt_ms(fi[1]):>10}"
                  f"{max(fi[0] - fi[1], 0):9.2f}{fw[1] / fi[1]:10.1f}{rel:10.1e}")
    sys.stdout.flush()


def main(argv=None) -> int:
    args = parse_args(argv)
    env = None
    if args.hugepages and "glibc.malloc.hugetlb" not in os.environ.get("GLIBC_TUNABLES", ""):
        # glibc reads its tunables at start-up: the timing runs in child processes that have them.
        env = dict(os.environ)
        env["GLIBC_TUNABLES"] = ":".join(filter(None, [env.get("GLIBC_TUNABLES"), "glibc.malloc.hugetlb=1"]))
    if len(args.dtypes) == 1 and env is None:
        for dt in args.dtypes:
            run_dtype(args, dt)
        return 0
    # One child process per dtype: jax_enable_x64 is process-wide and must be set before any array exists.
    rc = 0
    for dt in args.dtypes:
        cmd = [sys.executable, os.path.abspath(__file__), "--configs", ",".join(args.configs), "--dtypes", dt,
               "--repeats", str(args.repeats), "--seed", str(args.seed)]
        cmd += ["--no-peers"] * args.no_peers + ["--no-grad-compare"] * args.no_grad_compare
        cmd += ["--default-malloc"] * args.default_malloc
        rc |= subprocess.call(cmd, env=env)
    return rc


if __name__ == "__main__":
    sys.exit(main())
