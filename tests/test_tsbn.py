"""TSBN baseline: the bound against brute force over hidden paths, the estimator against the exact
gradient (and that against finite differences), learning a periodic motion, and file round trips."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from posehmm.baselines import tsbn as T
from posehmm.errors import InvalidValueError


def _tiny(seed=0, h=2, d=2, t=3):
    key = jax.random.PRNGKey(seed)
    p = T.init_params(key, h, d, scale=0.7, dtype=jnp.float64)
    rng = np.random.default_rng(seed)
    p = p._replace(b=jnp.asarray(rng.normal(size=h)), c=jnp.asarray(rng.normal(size=d)),
                   d=jnp.asarray(rng.normal(size=h)), log_var=jnp.asarray(rng.normal(size=d) * 0.3))
    x = jnp.asarray(rng.normal(size=(t, d)))
    return p, x


def test_recognition_is_a_distribution_and_the_bounds_are_ordered():
    p, x = _tiny()
    lp, lq = T._exact_terms(p, x)
    np.testing.assert_allclose(float(jnp.sum(jnp.exp(lq))), 1.0, rtol=1e-12)   # q sums to one over 2^(HT) paths
    exact_ll, bound = float(T.exact_log_likelihood(p, x)), float(T.exact_bound(p, x))
    assert bound < exact_ll
    # Monte Carlo paths from the sampler: their mean is the exact bound, and the importance-weighted
    # bound with many paths approaches log p(x) (Burda et al.), from below.
    mask = jnp.ones(x.shape[0], bool)
    u = jax.random.uniform(jax.random.PRNGKey(1), (40000, x.shape[0], 2), jnp.float64)
    lps, lqs = T.log_weights(p, x, mask, u)
    w = np.asarray(lps - lqs)
    assert abs(w.mean() - bound) < 4 * w.std() / np.sqrt(w.size)
    iw = float(jax.scipy.special.logsumexp(lps - lqs) - np.log(w.size))
    assert bound < iw <= exact_ll + 1e-3 and abs(iw - exact_ll) < 0.02
    # a padded frame contributes nothing
    xp = jnp.concatenate([x, jnp.full((2, 2), 7.0)])
    up = jnp.concatenate([u[:5], jnp.zeros((5, 2, 2))], axis=1)
    lpp, lqp = T.log_weights(p, xp, jnp.arange(5) < 3, up)
    np.testing.assert_allclose(np.asarray(lpp), np.asarray(lps[:5]), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(lqp), np.asarray(lqs[:5]), rtol=1e-12)


def test_exact_bound_gradient_matches_finite_differences():
    p, x = _tiny(1)
    g = jax.grad(T.exact_bound)(p, x)
    eps = 1e-6
    for name, idx in (("W1", (0, 1)), ("W3", (1, 0)), ("W2", (1, 1)), ("W4", (0, 1)), ("log_var", (0,)),
                      ("U1", (1, 0)), ("U2", (0, 1)), ("U3", (1, 1)), ("d", (0,)), ("b", (1,)), ("c", (0,))):
        a = np.asarray(getattr(p, name))
        hi, lo = a.copy(), a.copy()
        hi[idx] += eps
        lo[idx] -= eps
        fd = (float(T.exact_bound(p._replace(**{name: jnp.asarray(hi)}), x))
              - float(T.exact_bound(p._replace(**{name: jnp.asarray(lo)}), x))) / (2 * eps)
        np.testing.assert_allclose(float(np.asarray(getattr(g, name))[idx]), fd, rtol=1e-5, atol=1e-8, err_msg=name)


def test_estimator_expectation_over_every_pair_of_paths_is_the_exact_gradient():
    """The same unbiasedness with no Monte Carlo: with K = 2 paths, the estimator's expectation is a
    finite sum over the 64 x 64 pairs of hidden paths weighted by q(h1 | x) q(h2 | x). Uniforms of 0
    and 1 force each path (``h = u < sigmoid(logit)``). A baseline that uses a path's own signal
    (biased) moves the recognition gradients off the exact ones by a large margin."""
    p, x = _tiny(2)
    exact = jax.grad(T.exact_bound)(p, x)
    paths = T._paths(2, x.shape[0])                                    # (64, T, H)
    _, lq = T._exact_terms(p, x)
    q = np.exp(np.asarray(lq))
    i, j = np.meshgrid(np.arange(len(paths)), np.arange(len(paths)), indexing="ij")
    u = jnp.asarray(np.stack([1.0 - paths[i.ravel()], 1.0 - paths[j.ravel()]], axis=1))   # (4096, 2, T, H)
    weight = jnp.asarray(q[i.ravel()] * q[j.ravel()])
    mask = jnp.ones(x.shape[0], bool)
    grad = jax.jit(jax.vmap(jax.grad(lambda pp, uu: T._surrogate(pp, x, mask, uu)[0]), in_axes=(None, 0)))(p, u)
    for name in T.TSBNParams._fields:
        mean = np.tensordot(np.asarray(weight), np.asarray(getattr(grad, name)), axes=1)
        np.testing.assert_allclose(mean, np.asarray(getattr(exact, name)), rtol=1e-9, atol=1e-11, err_msg=name)


@pytest.mark.slow
def test_estimator_is_unbiased_for_the_exact_gradient():
    """The training surrogate's gradient (generative parts pathwise, recognition parts by the
    leave-one-out score function) averages to the gradient of the exact bound."""
    p, x = _tiny(2)
    exact = jax.grad(T.exact_bound)(p, x)
    mask = jnp.ones(x.shape[0], bool)
    reps, k = 20000, 4
    u = jax.random.uniform(jax.random.PRNGKey(3), (reps, k, x.shape[0], 2), jnp.float64)
    grads = jax.vmap(jax.grad(lambda pp, uu: T._surrogate(pp, x, mask, uu)[0]), in_axes=(None, 0))(p, u)
    for name in T.TSBNParams._fields:
        g = np.asarray(getattr(grads, name))
        mean, se = g.mean(axis=0), g.std(axis=0) / np.sqrt(reps)
        err = np.abs(mean - np.asarray(getattr(exact, name)))
        assert np.all(err <= 5 * se + 1e-9), (name, float(err.max()), float(se.max()))


def _periodic(n=6, t=48, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        phase = rng.uniform(0, 2 * np.pi)
        s = np.arange(t) * 2 * np.pi / 16 + phase
        out.append(np.stack([np.sin(s), np.cos(s), np.sin(2 * s)], axis=1) + 0.05 * rng.normal(size=(t, 3)))
    return [a.astype(np.float32) for a in out]


@pytest.fixture(scope="module")
def periodic_model():
    return T.TSBN(num_hidden=16, num_epochs=150, batch_size=6, learning_rate=1e-2, seed=0).fit(_periodic(),
                                                                                           progress=False)


@pytest.mark.slow
def test_learns_a_periodic_motion(periodic_model):
    m = periodic_model
    bound = -m.info.objective
    assert bound[-1] > bound[0] + 2.0                        # per frame (D = 3): the bound rises well above its start
    x = _periodic(2, seed=5)[0]
    for ch, least in ((0, 0.8), (1, 0.9)):                  # sin or cos hidden for half the window
        obs = np.ones(x.shape, bool)
        obs[:24, ch] = False
        filled = m.reconstruct(np.where(obs, x, np.nan), obs)
        assert np.array_equal(filled[obs], x[obs])
        r = np.corrcoef(filled[:24, ch], x[:24, ch])[0, 1]
        assert r > least, (ch, r)
    sample = m.sample(0, 2, 64).x
    assert sample.shape == (2, 64, 3) and np.all(np.isfinite(sample))
    assert np.allclose(sample, m.sample(0, 2, 64).x) and not np.allclose(sample, m.sample(1, 2, 64).x)
    s = sample[0, 16:, 0] - sample[0, 16:, 0].mean()
    lag = np.correlate(s, s, "full")[s.size - 1:]
    assert lag[16] / lag[0] > 0.3                            # generated motion keeps the 16-frame period
    held = m.score(_periodic(2, seed=6))
    assert np.isfinite(held.per_frame_log_likelihood) and held.per_frame_log_likelihood > -3.0


@pytest.mark.slow
def test_save_load_round_trip(periodic_model, tmp_path):
    from posehmm.models.io import load

    m = periodic_model
    m.save(tmp_path / "t.npz")
    again = load(tmp_path / "t.npz")
    assert type(again) is T.TSBN and again.kind == "tsbn" and again.num_hidden == 16
    for a, b in zip(m.params, again.params):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    x = _periodic(1, seed=7)[0]
    obs = np.ones(x.shape, bool)
    obs[:20, 0] = False
    np.testing.assert_array_equal(m.reconstruct(x, obs), again.reconstruct(x, obs))
    np.testing.assert_array_equal(m.sample(3, 2, 10).x, again.sample(3, 2, 10).x)
    assert m.score([x]).per_frame_log_likelihood == again.score([x]).per_frame_log_likelihood


def test_bad_arguments_are_named():
    with pytest.raises(InvalidValueError, match="num_samples must be an int >= 2"):
        T.TSBN(num_samples=1)
    with pytest.raises(InvalidValueError, match="num_hidden"):
        T.TSBN(num_hidden=0)
    with pytest.raises(InvalidValueError, match="learning_rate"):
        T.TSBN(learning_rate=-1.0)
    with pytest.raises(InvalidValueError, match="needs a fitted model"):
        T.TSBN().sample(0, 1, 5)
