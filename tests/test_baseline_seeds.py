"""Same seed, same numbers: a baseline's fit is a function of its data and seed alone.

Each seeded baseline (CRBM, ERD, GPDM, TSBN) fitted twice with one seed gives bit-identical fitted
arrays, training losses, reconstructions and samples; another seed gives other arrays (the
GPDM's seed perturbs its PCA start). And the GPDM, whose sums over its training frames once ran
in a thread-count-dependent order (YNNPACK reductions and Eigen dots split across XLA's intra-op
pool, which has one thread per core the process may use), fits the same bits with one core as
with two.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from posehmm.baselines import CRBM, ERD, GPDM, TSBN

# The smallest settings that still run every step of each fit (a few steps, two minibatches,
# seed windows, the mean-field / L-BFGS loops of reconstruct).
MAKERS = {
    "crbm": (lambda seed: CRBM(num_hidden=4, order=2, num_epochs=2, batch_size=8, num_meanfield=2, num_gibbs=2,
                               num_seed_windows=4, seed=seed), np.float32),
    "erd": (lambda seed: ERD(num_hidden=4, num_layers=1, encoder_sizes=(4,), decoder_sizes=(4,), window=6,
                             batch_size=2, num_steps=3, seed_length=3, num_seed_windows=4, seed=seed), np.float32),
    "gpdm": (lambda seed: GPDM(latent_dim=2, num_iters=6, recon_iters=3, seed=seed), np.float64),
    "tsbn": (lambda seed: TSBN(num_hidden=4, num_epochs=2, batch_size=2, num_samples=2, num_meanfield=2,
                               num_bound_samples=2, seed=seed), np.float32),
}


def _motion(num_sequences: int, num_frames: int, dim: int, dtype, seed: int = 0) -> list[np.ndarray]:
    """Phase-shifted sinusoids plus noise: ``num_sequences`` arrays ``(num_frames, dim)``."""
    rng = np.random.default_rng(seed)
    t = np.arange(num_frames)[:, None]
    return [(np.sin(0.4 * t + rng.uniform(0, 2 * np.pi) + np.arange(dim))
             + 0.1 * rng.standard_normal((num_frames, dim))).astype(dtype) for _ in range(num_sequences)]


def _outputs(model, test: np.ndarray) -> dict[str, np.ndarray]:
    """Everything a fit determines: fitted arrays and losses, one reconstruction, one sample."""
    arrays, _ = model.to_arrays()
    observed = np.ones(test.shape, bool)
    observed[: test.shape[0] // 2, :2] = False
    return {**arrays, "reconstruction": np.asarray(model.reconstruct(test, observed)),
            "sample": np.asarray(model.sample(7, 2, 5).x)}


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.ascontiguousarray(a), np.ascontiguousarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("name", sorted(MAKERS))
def test_same_seed_same_bits_other_seed_other_model(name):
    make, dtype = MAKERS[name]
    train = _motion(4, 12, 3, dtype)
    test = _motion(1, 12, 3, dtype, seed=1)[0]
    first, again, other = (_outputs(make(seed).fit(train, progress=False), test) for seed in (3, 3, 4))
    assert first.keys() == again.keys()
    differ = [k for k in first if not _same_bits(first[k], again[k])]
    assert not differ, f"{name}: refitting with the same seed changed {differ}"
    fitted = [k for k in first if k not in ("fit_loss", "reconstruction", "sample")]
    assert any(not _same_bits(first[k], other[k]) for k in fitted), f"{name}: seeds 3 and 4 fitted the same model"


_CHILD = textwrap.dedent("""
    import hashlib, json, os, sys
    os.sched_setaffinity(0, set(json.loads(sys.argv[1])))   # before JAX sizes its thread pool
    import numpy as np
    import jax
    jax.config.update("jax_enable_x64", True)
    from posehmm.baselines import GPDM
    rng = np.random.default_rng(0)
    t = np.arange(40)[:, None]
    train = [np.sin(0.3 * t + rng.uniform(0, 6.3) + np.arange(6)) + 0.1 * rng.standard_normal((40, 6))
             for _ in range(4)]
    model = GPDM(latent_dim=2, num_iters=4, recon_iters=2, seed=1).fit(train, progress=False)
    observed = np.ones((40, 6), bool)
    observed[:20, :2] = False
    h = hashlib.sha256()
    for name, a in sorted(model.to_arrays()[0].items()):
        h.update(name.encode() + np.ascontiguousarray(a).tobytes())
    h.update(np.ascontiguousarray(model.reconstruct(train[0], observed)).tobytes())
    print(json.dumps({"threads": len(os.sched_getaffinity(0)), "digest": h.hexdigest()}))
""")


@pytest.mark.slow                 # two fresh processes that import JAX and compile the GPDM: ~15 s
@pytest.mark.skipif(not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2,
                    reason="needs Linux CPU affinity and at least two usable cores")
def test_gpdm_fit_does_not_depend_on_the_number_of_cores():
    """Two processes, one pinned to one core (XLA: 1 intra-op thread; OpenBLAS: 1 thread), one on
    two (2 each): the same seed fits the same bits. N = 160 training frames: the size from which
    the GPDM's former gradient (autodiff of the Cholesky, YNNPACK reductions) rounded differently
    on one core and on two."""
    cpus = sorted(os.sched_getaffinity(0))[:2]
    src = str(Path(__file__).resolve().parents[1] / "src")
    procs = []
    for use, blas in ((cpus[:1], "1"), (cpus, "2")):
        env = {**os.environ, "OPENBLAS_NUM_THREADS": blas, "OMP_NUM_THREADS": blas,
               "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}
        procs.append(subprocess.Popen([sys.executable, "-c", _CHILD, json.dumps(use)], env=env,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    results = []
    for p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err[-2000:]
        results.append(json.loads(out.strip().splitlines()[-1]))
    assert [r["threads"] for r in results] == [1, 2]
    assert results[0]["digest"] == results[1]["digest"]
