"""posehmm._jit: per-program XLA options, dropped where unknown, and nested calls that inline."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from posehmm._jit import FAST_COMPILE, accepted_options, jit


def _f(x, *, power: int = 2):
    return jnp.sum(jnp.sin(x) ** power)


def test_unknown_options_are_dropped_and_known_ones_kept():
    assert accepted_options({"xla_posehmm_no_such_option": True}) == {}
    both = accepted_options({**FAST_COMPILE, "xla_posehmm_no_such_option": True})
    assert "xla_posehmm_no_such_option" not in both
    assert set(both) <= set(FAST_COMPILE)


def test_top_level_and_nested_calls_give_the_plain_jits_values():
    f = jit(_f, static_argnames="power")
    x = jnp.linspace(0.0, 1.0, 7)
    want = float(jax.jit(_f, static_argnames="power")(x, power=3))
    assert float(f(x, power=3)) == pytest.approx(want, rel=1e-12, abs=0)
    # under jit, vmap and grad (tracer arguments): the plain jit, which the outer program inlines
    assert float(jax.jit(lambda y: f(y, power=3))(x)) == pytest.approx(want, rel=1e-12, abs=0)
    np.testing.assert_allclose(np.asarray(jax.vmap(lambda y: f(y, power=3))(x[:, None])), np.sin(np.asarray(x)) ** 3,
                               rtol=1e-12)
    np.testing.assert_allclose(np.asarray(jax.grad(lambda y: f(y, power=2))(x)),
                               np.sin(2 * np.asarray(x)), rtol=1e-12)
    # under a trace that no argument shows (a constant captured by the outer program)
    const = np.linspace(0.0, 1.0, 7)
    assert float(jax.jit(lambda y: y * f(const, power=3))(jnp.float64(2.0))) == pytest.approx(2 * want, rel=1e-12)


def test_decorator_forms_and_the_compiled_programs_cache():
    @jit
    def g(x):
        return x * 2.0

    @partial(jit, static_argnames="n")
    def h(x, n):
        return x ** n

    assert float(g(jnp.float64(1.5))) == 3.0
    assert float(h(jnp.float64(2.0), n=3)) == 8.0
    assert g.__name__ == "g" and g.__wrapped__ is not None
    before = h._cache_size()
    h(jnp.float64(3.0), n=3)
    assert h._cache_size() == before              # same shapes and static values: nothing new compiled
    h(jnp.float64(3.0), n=4)
    assert h._cache_size() == before + 1


def test_the_gradient_of_the_likelihood_with_respect_to_the_frames_compiles_right():
    """A program XLA:CPU has miscompiled: at ``--xla_backend_optimization_level=0`` with its fusion
    emitters on, ``jit(grad(log_likelihood))`` with respect to the frames of this 2-state 1-D HMM gave
    NaN or wrong values at some frames on 18 of 20 draws (jaxlib 0.10.2). With the library's
    options (and the default suite's XLA_FLAGS) it must equal the uncompiled gradient."""
    from posehmm.hmm.inference import log_likelihood
    from posehmm.hmm.params import HMMParams

    p = HMMParams(jnp.array([0.3335, 0.6665]), jnp.array([[0.78695228, 0.21304772], [0.1746848, 0.8253152]]),
                  jnp.array([[2.1023793], [-2.04703176]]), jnp.array([[-0.56202382], [-0.52139735]]))
    grad = jax.grad(lambda x: log_likelihood(p, x))
    compiled = jit(grad)
    for seed in range(5):
        x = jnp.asarray(np.random.default_rng(seed).normal(0.0, 2.0, (16, 1)))
        with jax.disable_jit():
            want = np.asarray(grad(x))
        got = np.asarray(compiled(x))
        assert np.all(np.isfinite(got)), seed
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


def test_an_eager_vmap_runs_the_program_with_its_options_and_a_staged_call_inlines():
    """An eager ``vmap`` (TSBN's sampling vmaps its jitted sampler) runs the top-level program, with its
    options; a call staged into another program, also through a vmap or grad, uses the plain jit."""
    f = jit(_f, static_argnames="power")
    xs = jnp.linspace(0.0, 1.0, 12).reshape(3, 4)
    want = np.array([float(jax.jit(_f)(x)) for x in xs])
    np.testing.assert_allclose(np.asarray(jax.vmap(f)(xs)), want, rtol=1e-12)
    assert f._top is not None and f._nested is None
    np.testing.assert_allclose(np.asarray(jax.jit(jax.vmap(f))(xs)), want, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(jax.jit(jax.grad(lambda y: f(y)))(xs[0])),
                               np.sin(2 * np.asarray(xs[0])), rtol=1e-12)
    assert f._nested is not None
