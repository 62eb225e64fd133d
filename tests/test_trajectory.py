"""Maximum-likelihood trajectories against dense linear algebra (float64)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from posehmm.hmm import trajectory as tr


def dense_w(w, t_len):
    h = len(w) // 2
    m = np.zeros((t_len, t_len))
    for u in range(t_len):
        for i, coef in enumerate(w):
            s = u + i - h
            if 0 <= s < t_len:
                m[u, s] = coef
    return m


def dense_system(p, m, windows):
    t_len = p.shape[1]
    a = np.zeros((t_len, t_len))
    b = np.zeros(t_len)
    for j, w in enumerate(windows):
        wj = dense_w(w, t_len)
        a += wj.T @ np.diag(p[j]) @ wj
        b += wj.T @ (p[j] * m[j])
    return a, b


def problem(seed, t_len, windows, missing=0.0):
    rng = np.random.default_rng(seed)
    observed = rng.random(t_len) >= missing
    valid = np.asarray(tr.window_valid(np.ones(t_len, bool), windows))
    p = rng.uniform(0.5, 2.0, (len(windows), t_len)) * valid
    m = rng.normal(size=(len(windows), t_len))
    return p, m, observed, rng.normal(size=t_len)


@pytest.mark.parametrize("windows", [tr.delta_windows(0), tr.delta_windows(1), tr.delta_windows(2),
                                     ((1.0,), (-1.0, 1.0, 0.0), (0.25, -0.5, 0.0, 0.5, -0.25))])
def test_band_system_and_solve_match_a_dense_solve(windows):
    p, m, _, _ = problem(0, 17, windows)
    a, b = dense_system(p, m, windows)
    band, bb = tr.band_system(jnp.asarray(p), jnp.asarray(m), windows)
    nb = tr.bandwidth(windows)
    for k in range(nb + 1):
        np.testing.assert_allclose(np.asarray(band[k:, k]), np.diag(a, -k), atol=1e-12)
    np.testing.assert_allclose(np.asarray(bb), b, atol=1e-12)
    assert np.allclose(np.tril(a, -nb - 1), 0)
    traj = tr.ml_trajectory(jnp.asarray(p), jnp.asarray(m), windows)
    np.testing.assert_allclose(np.asarray(traj.mean), np.linalg.solve(a, b), rtol=1e-10, atol=1e-10)
    lower = np.zeros_like(a)
    for k in range(nb + 1):
        lower[np.arange(k, 17), np.arange(0, 17 - k)] = np.asarray(traj.chol[k:, k])
    np.testing.assert_allclose(lower @ lower.T, a, atol=1e-10)


def test_observed_entries_come_back_exactly_and_the_rest_solve_the_restricted_system():
    windows = tr.delta_windows(2)
    p, m, observed, y = problem(1, 23, windows, missing=0.5)
    a, b = dense_system(p, m, windows)
    h, o = ~observed, observed
    want = y.copy()
    want[h] = np.linalg.solve(a[np.ix_(h, h)], b[h] - a[np.ix_(h, o)] @ y[o])
    traj = tr.ml_trajectory(jnp.asarray(p), jnp.asarray(m), windows, jnp.asarray(observed), jnp.asarray(y))
    got = np.asarray(traj.mean)
    assert np.array_equal(got[o], y[o])
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10)


def test_zero_dynamic_weights_give_the_static_means():
    windows = tr.delta_windows(2)
    p, m, _, _ = problem(2, 15, windows)
    p[1:] = 0.0
    traj = tr.ml_trajectory(jnp.asarray(p), jnp.asarray(m), windows)
    np.testing.assert_allclose(np.asarray(traj.mean), m[0], rtol=1e-12)


def test_samples_have_the_trajectory_covariance():
    windows = tr.delta_windows(1)
    p, m, observed, y = problem(3, 6, windows, missing=0.3)
    a, _ = dense_system(p, m, windows)
    traj = tr.ml_trajectory(jnp.asarray(p), jnp.asarray(m), windows, jnp.asarray(observed), jnp.asarray(y))
    keys = jax.random.split(jax.random.PRNGKey(0), 40_000)
    draws = np.asarray(jax.vmap(lambda k: tr.sample_trajectory(k, traj, jnp.asarray(observed)))(keys))
    h = ~observed
    assert np.array_equal(draws[:, observed], np.broadcast_to(y[observed], draws[:, observed].shape))
    cov = np.cov(draws[:, h].T)
    want = np.linalg.inv(a[np.ix_(h, h)])
    np.testing.assert_allclose(cov, want, atol=0.03 * np.abs(want).max())


def test_window_validity_and_dynamic_features():
    windows = tr.delta_windows(2)
    observed = np.array([True, True, False, True, True, True])
    valid = np.asarray(tr.window_valid(observed, windows))
    np.testing.assert_array_equal(valid[0], observed)
    # the delta at frame 2 reads frames 1 and 3 only (its centre coefficient is zero)
    np.testing.assert_array_equal(valid[1], [False, False, True, False, True, False])
    np.testing.assert_array_equal(valid[2], [False, False, False, False, True, False])
    c = np.arange(6.0) ** 2
    f = np.asarray(tr.dynamic_features(jnp.asarray(c), windows))
    np.testing.assert_allclose(f[1, 1:-1], (c[2:] - c[:-2]) / 2)
    np.testing.assert_allclose(f[2, 1:-1], 2.0)


def test_gradients_flow_through_the_banded_solve():
    windows = tr.delta_windows(2)
    p, m, _, _ = problem(4, 9, windows)

    @jax.jit
    def loss(mm):
        return jnp.sum(tr.ml_trajectory(jnp.asarray(p), mm, windows).mean ** 2)

    g = np.asarray(jax.grad(loss)(jnp.asarray(m)))
    eps = 1e-6
    fd = np.zeros_like(m)
    for idx in np.ndindex(*m.shape):
        e = np.zeros_like(m)
        e[idx] = eps
        fd[idx] = (loss(jnp.asarray(m + e)) - loss(jnp.asarray(m - e))) / (2 * eps)
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("windows", [tr.delta_windows(0), tr.delta_windows(1), tr.delta_windows(2),
                                     ((1.0,), (-1.0, 1.0, 0.0), (0.25, -0.5, 0.0, 0.5, -0.25))])
def test_inverse_diagonal_is_the_diagonal_of_the_dense_inverse(windows):
    p, m, observed, y = problem(5, 19, windows, missing=0.4)
    a, _ = dense_system(p, m, windows)
    traj = tr.ml_trajectory(jnp.asarray(p), jnp.asarray(m), windows)
    np.testing.assert_allclose(np.asarray(tr.inverse_diagonal(traj.chol)), np.diag(np.linalg.inv(a)), rtol=1e-10)
    # conditioned: the hidden entries' variances are those of the restricted system, the fixed ones' 1
    traj = tr.ml_trajectory(jnp.asarray(p), jnp.asarray(m), windows, jnp.asarray(observed), jnp.asarray(y))
    var = np.asarray(tr.inverse_diagonal(traj.chol))
    h = ~observed
    np.testing.assert_allclose(var[h], np.diag(np.linalg.inv(a[np.ix_(h, h)])), rtol=1e-10)
    np.testing.assert_allclose(var[observed], 1.0, rtol=1e-12)


def test_batched_channels_match_one_channel_at_a_time():
    """Trailing axes are independent channels: (T, 3, 2) at once equals each (T,) channel alone, for the
    fused factorisation, the band route, both triangular solves and the inverse diagonal."""
    windows = tr.delta_windows(2)
    probs = [problem(10 + i, 13, windows, missing=0.3) for i in range(6)]
    p = np.stack([q[0] for q in probs], -1).reshape(3, 13, 3, 2)
    m = np.stack([q[1] for q in probs], -1).reshape(3, 13, 3, 2)
    obs = np.stack([q[2] for q in probs], -1).reshape(13, 3, 2)
    y = np.stack([q[3] for q in probs], -1).reshape(13, 3, 2)
    traj = tr.ml_trajectory(jnp.asarray(p), jnp.asarray(m), windows, jnp.asarray(obs), jnp.asarray(y))
    band, b = tr.condition_on_observed(*tr.band_system(jnp.asarray(p), jnp.asarray(m), windows), jnp.asarray(obs),
                                       jnp.asarray(y))
    chol, z = tr.cholesky_solve_lower(band, b)
    np.testing.assert_allclose(np.asarray(chol), np.asarray(traj.chol), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(tr.solve_lower(chol, b)), np.asarray(z), rtol=1e-12, atol=1e-12)
    var = np.asarray(tr.inverse_diagonal(traj.chol))
    for i, j in np.ndindex(3, 2):
        one = tr.ml_trajectory(jnp.asarray(p[:, :, i, j]), jnp.asarray(m[:, :, i, j]), windows,
                               jnp.asarray(obs[:, i, j]), jnp.asarray(y[:, i, j]))
        np.testing.assert_allclose(np.asarray(traj.mean[:, i, j]), np.asarray(one.mean), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(var[:, i, j], np.asarray(tr.inverse_diagonal(one.chol)), rtol=1e-12)
        a, bb = dense_system(p[:, :, i, j], m[:, :, i, j], windows)
        h, o = ~obs[:, i, j], obs[:, i, j]
        want = y[:, i, j].copy()
        want[h] = np.linalg.solve(a[np.ix_(h, h)], bb[h] - a[np.ix_(h, o)] @ y[o, i, j])
        np.testing.assert_allclose(np.asarray(traj.mean[:, i, j]), want, rtol=1e-10, atol=1e-10)
