"""Test configuration: float64 by default, strict dtype promotion, the real-data root."""

from __future__ import annotations

import os
from pathlib import Path

# Persistent XLA compilation cache shared by the test process, its CLI subprocesses and later runs:
# most of the suite's time is compilation of the same kernels. Every program is cached, the small
# ones too (measured from a cold cache, default suite then slow set: 269 s + 533 s with a 0.1 s
# threshold, 223 s + 461 s with none; 39 MB of cache).
_CACHE = Path(__file__).resolve().parents[1] / ".jax_cache"
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(_CACHE))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs",
                  float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")

_DATA = Path(os.environ.get("POSEHMM_DATA", Path(__file__).resolve().parents[1] / ".." / "shared" / "data")).resolve()


@pytest.fixture(scope="session")
def data_root() -> Path:
    """Root of the shared real motion-capture data; skips the test when it is absent."""
    if not (_DATA / "cmu_mocap").is_dir():
        pytest.skip(f"real mocap data not found at {_DATA}")
    return _DATA


WALK_TRIALS = [f"35_{i:02d}" for i in range(1, 11)]


@pytest.fixture(scope="session")
def walking_fit(data_root, tmp_path_factory):
    """``posehmm fit`` (HHMM-M, Q = 5, whole sequences) of CMU walking 35_01-35_10, run once in-process.

    test_cli_fit.py checks this run and scores / samples its model; test_experiments.py evaluates
    it from the command line (one fit, one set of compiled programs, for both).
    Returns ``(rc, stdout, stderr, model_path, files)``.
    """
    import contextlib
    import io

    from posehmm.cli.main import main

    files = [data_root / "cmu_mocap" / "asf_amc" / f"{t}.amc" for t in WALK_TRIALS]
    model = tmp_path_factory.mktemp("walking") / "walk.npz"
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["fit", *(str(f) for f in files), "--states", "5", "--out", str(model), "--seed", "1", "--json"])
    return rc, out.getvalue(), err.getvalue(), model, files


@pytest.hookimpl(tryfirst=True)        # before pytest-xdist's own, which turns "no" into "load"
def pytest_cmdline_main(config):
    """``pytest -n N`` without ``--dist`` distributes with ``--dist loadgroup``, which honours the groups
    set in :func:`pytest_collection_modifyitems` (an explicit ``--dist`` is kept)."""
    if getattr(config.option, "numprocesses", None) and getattr(config.option, "dist", "no") == "no":
        config.option.dist = "loadgroup"


FAST_COMPILE = "--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false"
"""XLA flags of the default suite (``-m 'not slow'``, pyproject's addopts): its programs are small and
run once, and most of its cold time is compilation, which these cut by about 30 % (measured: 164 s ->
115-118 s). The slow set keeps XLA's default optimisation: at level 0 HHMM-A's generator does not
move in ``test_synthetic_truth_is_approached`` (tests/test_adversarial.py), and with the fusion emitters
on, level 0 miscompiles ``jit(grad(log_likelihood))`` with respect to the frames
(tests/test_jit.py; benchmarks/README.md). Set before the backend starts (the
first computation comes at collection), inherited by the ``posehmm`` subprocesses; a user's own
``XLA_FLAGS`` is kept."""


def pytest_configure(config):
    if (config.getoption("markexpr", "") or "").strip() == "not slow" and "XLA_FLAGS" not in os.environ:
        os.environ["XLA_FLAGS"] = FAST_COMPILE
    # The marker is pytest-xdist's; registered here too so --strict-markers accepts it without xdist.
    config.addinivalue_line("markers", "xdist_group(name): run in the same pytest-xdist worker as the group")
    if hasattr(config, "workerinput"):
        # An xdist worker reads --dist from the original command line, not from the hook above, and
        # reports group names only under loadgroup; other schedulers ignore the names.
        config.option.loadgroup = True


def _shared_fixture_group(item) -> str | None:
    """The group of a test that uses a module- or session-scoped fixture defined in this test suite:
    the fixture's name for a session fixture (shared across modules), else the test's module."""
    defs = getattr(getattr(item, "_fixtureinfo", None), "name2fixturedefs", {})
    ours = [d[-1] for d in defs.values() if d[-1].baseid and d[-1].argname != "data_root"]
    for fd in ours:
        if fd.scope == "session":
            return fd.argname
    if any(fd.scope == "module" for fd in ours):
        return getattr(getattr(item, "module", None), "__name__", None)
    return None


def pytest_collection_modifyitems(config, items):
    """Under ``pytest -n`` the tests that use one of this suite's module- or session-scoped fixtures
    run in one worker, so that fixture (a model fit, its compiled programs) is built once rather than
    once per worker. Other tests are spread one by one."""
    for item in items:
        group = _shared_fixture_group(item)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))
