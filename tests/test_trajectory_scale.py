"""The maximum-likelihood trajectory covariance scale (posehmm.models.trajectory_scale): against a
brute-force Viterbi path and a dense solve (float64), its effect on samples (the mean is unchanged,
the deviation scales by sqrt(lambda)), and the model file."""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from posehmm.errors import ModelFileError
from posehmm.hmm import trajectory as tr
from posehmm.models import GaussianHMM, HHMM, dynamic, load, save
from posehmm.models.trajectory_scale import (GV_FACTOR_RANGE, fit_trajectory_scale, global_variance_postfilter,
                                            scaled_log_sigma, training_global_variance)


def _problem(seed=0, q=2, d=2, deltas=2, lengths=(6, 5)):
    rng = np.random.default_rng(seed)
    k = deltas + 1
    pi = rng.dirichlet(np.ones(q))
    a = rng.dirichlet(np.ones(q) * 2, size=q)
    means = rng.normal(size=(q, k * d))
    log_sigma = rng.normal(scale=0.3, size=(q, k * d))
    seqs = [rng.normal(size=(t, d)) for t in lengths]
    return pi, a, means, log_sigma, seqs


def _windows_matrix(w, t_len):
    h = len(w) // 2
    m = np.zeros((t_len, t_len))
    ok = np.ones(t_len, bool)
    for t in range(t_len):
        for i, coef in enumerate(w):
            u = t + i - h
            if coef == 0.0:
                continue
            if 0 <= u < t_len:
                m[t, u] = coef
            else:
                ok[t] = False
    return m, ok


def _brute_scale(pi, a, means, log_sigma, seqs, deltas):
    """lambda_d by enumerating state paths (Viterbi on the valid features) and dense algebra."""
    windows = tr.delta_windows(deltas)
    k, d = len(windows), seqs[0].shape[1]
    var = np.exp(2 * log_sigma)
    total, frames = np.zeros(d), 0
    for x in seqs:
        t_len = x.shape[0]
        mats = [_windows_matrix(w, t_len) for w in windows]
        feats = np.concatenate([m @ x for m, _ in mats], axis=1)                  # (T, K D)
        valid = np.concatenate([np.repeat(ok[:, None], d, 1) for _, ok in mats], axis=1)
        best, best_lp = None, -np.inf
        for path in itertools.product(range(len(pi)), repeat=t_len):
            lp = np.log(pi[path[0]]) + sum(np.log(a[path[i - 1], path[i]]) for i in range(1, t_len))
            for t, s in enumerate(path):
                o = valid[t]
                lp += -0.5 * np.sum((np.log(2 * np.pi * var[s]) + (feats[t] - means[s]) ** 2 / var[s])[o])
            if lp > best_lp:
                best, best_lp = path, lp
        inv = np.exp(-2 * log_sigma)[list(best)] * valid                           # (T, K D)
        mu = means[list(best)]
        for c in range(d):
            a_mat, b = np.zeros((t_len, t_len)), np.zeros(t_len)
            for j, (m, _) in enumerate(mats):
                p = np.diag(inv[:, j * d + c])
                a_mat += m.T @ p @ m
                b += m.T @ p @ mu[:, j * d + c]
            r = x[:, c] - np.linalg.solve(a_mat, b)
            total[c] += r @ a_mat @ r
        frames += t_len
    return total / frames


@pytest.mark.parametrize("deltas", [1, 2])
def test_scale_is_the_trajectory_likelihood_maximiser_on_the_viterbi_path(deltas):
    pi, a, means, log_sigma, seqs = _problem(deltas=deltas)
    got = fit_trajectory_scale(jnp.asarray(pi), jnp.asarray(a), jnp.asarray(means), jnp.asarray(log_sigma), seqs,
                               deltas)
    np.testing.assert_allclose(got, _brute_scale(pi, a, means, log_sigma, seqs, deltas), rtol=1e-9)


def test_a_scaled_sample_keeps_its_mean_and_scales_its_deviation():
    pi, a, means, log_sigma, _ = _problem(d=3)
    scale = np.array([0.25, 1.0, 4.0])
    states = jnp.asarray([[0, 0, 1, 1, 0, 1, 1, 0]])
    mu = jnp.asarray(means)[None]
    key = jax.random.PRNGKey(3)
    mean = dynamic.path_trajectory(key, states[0], mu[0], jnp.asarray(log_sigma), 8, 2, noise=False)

    def draw(ls):
        return dynamic.sample_trajectories(key, states, mu, ls, 0, order=2, num_timesteps=8)[0]

    plain = draw(jnp.asarray(log_sigma))
    scaled = draw(scaled_log_sigma(jnp.asarray(log_sigma), scale, 2))
    scaled_mean = dynamic.path_trajectory(key, states[0], mu[0], scaled_log_sigma(jnp.asarray(log_sigma), scale, 2),
                                          8, 2, noise=False)
    np.testing.assert_allclose(scaled_mean, mean, atol=1e-12)
    np.testing.assert_allclose(np.asarray(scaled - mean), np.sqrt(scale) * np.asarray(plain - mean), atol=1e-10)


def _smooth_data(n=6, t=40, d=3, seed=0):
    rng = np.random.default_rng(seed)
    tt = np.arange(t)[:, None]
    return [np.sin(0.3 * tt + rng.uniform(0, 6, size=d)) + 0.05 * rng.normal(size=(t, d)) for _ in range(n)]


@pytest.mark.parametrize("cls", [GaussianHMM, HHMM])
def test_models_fit_store_and_use_the_scale(cls, tmp_path):
    data = _smooth_data()
    m = cls(num_states=3, deltas=2, max_iter=5, seed=0, **({"map_em_iters": 3} if cls is HHMM else {}))
    m.fit(data)
    assert m.trajectory_scale.shape == (3,) and np.all(m.trajectory_scale > 0)
    save(m, tmp_path / "m.npz")
    back = load(tmp_path / "m.npz")
    np.testing.assert_array_equal(back.trajectory_scale, m.trajectory_scale)
    np.testing.assert_array_equal(back.trajectory_gv, training_global_variance(
        [m.transform.forward(x)[0] for x in data] if m.config.centre else data))
    np.testing.assert_array_equal(back.sample(1, 2, 30).x, m.sample(1, 2, 30).x)
    raw = cls(num_states=3, deltas=2, max_iter=5, seed=0, global_variance=False,
              **({"map_em_iters": 3} if cls is HHMM else {})).fit(data).sample(1, 2, 30).x
    np.testing.assert_allclose(global_variance_postfilter(raw, m.trajectory_gv), m.sample(1, 2, 30).x, atol=1e-10)
    m.trajectory_scale = np.ones(3)
    assert not np.allclose(back.sample(1, 2, 30).x, m.sample(1, 2, 30).x)
    frame_wise = cls(num_states=3, max_iter=2, **({"map_em_iters": 2} if cls is HHMM else {})).fit(data)
    assert frame_wise.trajectory_scale is None and frame_wise.trajectory_gv is None


def test_a_file_with_a_bad_scale_is_refused(tmp_path):
    from posehmm._npz import NpzArchive  # noqa: F401  (the reader the loader uses)

    m = GaussianHMM(num_states=2, deltas=1, max_iter=2).fit(_smooth_data(n=3))
    save(m, tmp_path / "m.npz")
    with np.load(tmp_path / "m.npz") as z:
        members = {k: z[k] for k in z.files}
    for name, bad in (("trajectory_scale", np.full(3, 1e9)), ("trajectory_scale", np.full(3, np.nan)),
                      ("trajectory_scale", np.ones(4)), ("trajectory_gv", np.full(3, -1.0)),
                      ("trajectory_gv", np.full(3, np.inf))):
        np.savez(tmp_path / "bad.npz", **{**members, name: bad})
        with pytest.raises(ModelFileError, match=name):
            load(tmp_path / "bad.npz")
    frame_wise = GaussianHMM(num_states=2, max_iter=1).fit(_smooth_data(n=3))
    save(frame_wise, tmp_path / "f.npz")
    with np.load(tmp_path / "f.npz") as z:
        np.savez(tmp_path / "bad.npz", **{k: z[k] for k in z.files}, trajectory_gv=np.ones(3))
    with pytest.raises(ModelFileError, match="only for models with deltas"):
        load(tmp_path / "bad.npz")


def test_the_postfilter_sets_each_channel_variance_about_its_mean():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(4, 50, 3)) * np.array([0.5, 1.0, 2.0]) + np.array([1.0, -2.0, 0.0])
    gv = np.array([1.0, 1.0, 1.0])
    y = global_variance_postfilter(x, gv)
    np.testing.assert_allclose(y.mean(axis=1), x.mean(axis=1), atol=1e-12)
    np.testing.assert_allclose(y.var(axis=1), np.ones((4, 3)), rtol=1e-10)
    far = global_variance_postfilter(x, np.array([1e4, 1.0, 1e-6]))          # factors clipped
    factor = (far - far.mean(axis=1, keepdims=True)) / (x - x.mean(axis=1, keepdims=True))
    np.testing.assert_allclose(factor[:, :, 0], GV_FACTOR_RANGE[1])
    np.testing.assert_allclose(factor[:, :, 2], GV_FACTOR_RANGE[0])
    flat = np.ones((2, 5, 3))
    np.testing.assert_array_equal(global_variance_postfilter(flat, gv), flat)
    np.testing.assert_array_equal(global_variance_postfilter(x[:, :1], gv), x[:, :1])


def test_the_posterior_std_of_a_model_with_deltas_scales_with_the_trajectory_scale():
    m = GaussianHMM(num_states=2, deltas=2, max_iter=3, seed=0).fit(_smooth_data(n=3))
    x = _smooth_data(n=1, seed=1)[0]
    observed = np.ones(x.shape, bool)
    observed[5:15, 1] = False
    m.trajectory_scale = np.ones(3)
    base = m.reconstruct_std(x, observed)
    m.trajectory_scale = np.array([4.0, 9.0, 0.25])
    np.testing.assert_allclose(m.reconstruct_std(x, observed), base * np.array([2.0, 3.0, 0.5]), rtol=1e-12)
    assert np.all(base[observed] == 0) and np.all(base[~observed] > 0)
