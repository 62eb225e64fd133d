"""Dynamic features in the HMM family (``deltas``): the imputation is the maximum-likelihood
trajectory under the state posteriors, checked against brute-force enumeration of the state paths
and a dense solve (float64); samples, files and the frame-wise limit."""

from __future__ import annotations

import itertools

import jax.numpy as jnp
import numpy as np
import pytest

from posehmm.models import HHMM, GaussianHMM
from posehmm.models import dynamic
from posehmm.params import HMMParams


def tiny_model(deltas=2, q=2, d=2, seed=0):
    rng = np.random.default_rng(seed)
    k = deltas + 1
    pi = rng.dirichlet(np.ones(q))
    a = rng.dirichlet(np.ones(q) * 2, size=q)
    means = rng.normal(size=(q, k * d))
    log_sigma = rng.normal(scale=0.3, size=(q, k * d))
    params = HMMParams(jnp.asarray(pi), jnp.asarray(a), jnp.asarray(means), jnp.asarray(log_sigma))
    return GaussianHMM.from_params(params, deltas=deltas), (pi, a, means, log_sigma)


def brute_posteriors(pi, a, means, log_sigma, f, fo):
    """``gamma (T, Q)`` by enumerating every state path; features ``f (T, F)`` observed where ``fo``."""
    t_len, q = f.shape[0], pi.shape[0]
    var = np.exp(2 * log_sigma)
    loglik = np.zeros((t_len, q))
    for t in range(t_len):
        for s in range(q):
            o = fo[t]
            loglik[t, s] = -0.5 * np.sum((np.log(2 * np.pi * var[s]) + (f[t] - means[s]) ** 2 / var[s])[o])
    gamma = np.zeros((t_len, q))
    for path in itertools.product(range(q), repeat=t_len):
        lp = np.log(pi[path[0]]) + sum(np.log(a[path[i - 1], path[i]]) for i in range(1, t_len))
        lp += sum(loglik[t, s] for t, s in enumerate(path))
        w = np.exp(lp)
        for t, s in enumerate(path):
            gamma[t, s] += w
    return gamma / gamma.sum(axis=1, keepdims=True)


def dense_trajectory(gamma, means, log_sigma, x, observed, windows, *, std=False):
    """The imputation (or with ``std`` its posterior standard deviation, 0 where observed) by dense
    solves of each channel's conditioned normal equations."""
    t_len, d = x.shape
    k = len(windows)
    inv = np.exp(-2 * log_sigma)
    p = (gamma @ inv).reshape(t_len, k, d)
    m = ((gamma @ (means * inv)).reshape(t_len, k, d)) / p
    out = x.copy()
    for c in range(d):
        a_mat = np.zeros((t_len, t_len))
        b = np.zeros(t_len)
        for j, w in enumerate(windows):
            h = len(w) // 2
            wm = np.zeros((t_len, t_len))
            ok = np.zeros(t_len, bool)
            for u in range(t_len):
                ok[u] = all(0 <= u + i - h < t_len for i, cf in enumerate(w) if cf != 0)
                for i, cf in enumerate(w):
                    if 0 <= u + i - h < t_len:
                        wm[u, u + i - h] = cf
            pj = p[:, j, c] * ok
            a_mat += wm.T @ np.diag(pj) @ wm
            b += wm.T @ (pj * m[:, j, c])
        hid, obs = ~observed[:, c], observed[:, c]
        if std:
            out[:, c] = 0.0
            out[hid, c] = np.sqrt(np.diag(np.linalg.inv(a_mat[np.ix_(hid, hid)])))
        else:
            out[hid, c] = np.linalg.solve(a_mat[np.ix_(hid, hid)], b[hid] - a_mat[np.ix_(hid, obs)] @ x[obs, c])
    return out


@pytest.mark.parametrize("deltas", [pytest.param(1, marks=pytest.mark.slow), 2])
def test_reconstruct_is_the_ml_trajectory_under_brute_force_posteriors(deltas):
    model, (pi, a, means, log_sigma) = tiny_model(deltas)
    rng = np.random.default_rng(1)
    x = rng.normal(size=(8, 2))
    observed = rng.random((8, 2)) > 0.4
    got = model.reconstruct(x, observed)
    assert np.array_equal(got[observed], x[observed])
    windows = dynamic.windows_of(deltas)
    f, fo = dynamic.features_with_mask(jnp.asarray(x)[None], jnp.asarray(observed)[None], [8], deltas)
    gamma = brute_posteriors(pi, a, means, log_sigma, np.asarray(f[0]), np.asarray(fo[0]))
    want = dense_trajectory(gamma, means, log_sigma, x, observed, windows)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-10)


@pytest.mark.parametrize("deltas", [1, 2])
def test_an_em_update_solves_under_the_posteriors_of_the_completed_trajectory(deltas):
    """Tokuda et al.'s EM-based generation: each update takes the state posteriors of every feature
    of the current completed trajectory (brute force here) and solves again, observed statics fixed."""
    model, (pi, a, means, log_sigma) = tiny_model(deltas, seed=2)
    rng = np.random.default_rng(3)
    x = rng.normal(size=(7, 2))
    observed = rng.random((7, 2)) > 0.4
    windows = dynamic.windows_of(deltas)
    current = model.reconstruct(x, observed)
    for iters in (1, 2):
        f, fo = dynamic.features_with_mask(jnp.asarray(current)[None], jnp.ones((1, 7, 2), bool), [7], deltas)
        gamma = brute_posteriors(pi, a, means, log_sigma, np.asarray(f[0]), np.asarray(fo[0]))
        current = dense_trajectory(gamma, means, log_sigma, x, observed, windows)
        got = model.reconstruct(x, observed, em_iters=iters)
        np.testing.assert_allclose(got, current, rtol=1e-9, atol=1e-10)
        assert np.array_equal(got[observed], x[observed])


def test_only_the_channels_with_hidden_entries_are_solved_and_the_rest_come_back_as_given():
    """A batch where few channels miss anything takes the path that solves only those (checked to be
    taken); every sequence still equals its brute-force, dense-solve oracle."""
    model, (pi, a, means, log_sigma) = tiny_model(2, q=2, d=3, seed=4)
    rng = np.random.default_rng(5)
    xs = [rng.normal(size=(t, 3)) for t in (7, 6, 7, 5)]
    obs = [np.ones(x.shape, bool) for x in xs]
    obs[0][1:4, 0] = False
    obs[2][4:, 2] = False
    b = model._batch(xs, obs, features=False)
    assert dynamic._hidden_columns(b.observed, b.lengths) is not None
    got = model.reconstruct(xs, obs)
    windows = dynamic.windows_of(2)
    for x, o, g in zip(xs, obs, got):
        f, fo = dynamic.features_with_mask(jnp.asarray(x)[None], jnp.asarray(o)[None], [x.shape[0]], 2)
        gamma = brute_posteriors(pi, a, means, log_sigma, np.asarray(f[0]), np.asarray(fo[0]))
        np.testing.assert_allclose(g, dense_trajectory(gamma, means, log_sigma, x, o, windows), rtol=1e-9, atol=1e-10)
        assert np.array_equal(g[o], x[o])


def test_reconstruct_std_with_deltas_is_the_trajectory_posterior_std():
    model, (pi, a, means, log_sigma) = tiny_model(2, seed=6)
    rng = np.random.default_rng(7)
    x = rng.normal(size=(8, 2))
    observed = rng.random((8, 2)) > 0.4
    got = model.reconstruct_std(x, observed)
    f, fo = dynamic.features_with_mask(jnp.asarray(x)[None], jnp.asarray(observed)[None], [8], 2)
    gamma = brute_posteriors(pi, a, means, log_sigma, np.asarray(f[0]), np.asarray(fo[0]))
    want = dense_trajectory(gamma, means, log_sigma, x, observed, dynamic.windows_of(2), std=True)
    assert got.shape == (8, 2) and np.all(got[observed] == 0) and np.all(got[~observed] > 0)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


def test_reconstruct_std_without_deltas_is_the_mixture_std():
    model, (pi, a, means, log_sigma) = tiny_model(0, q=3, d=3, seed=8)
    rng = np.random.default_rng(9)
    xs = [rng.normal(size=(6, 3)), rng.normal(size=(4, 3))]
    obs = [rng.random((6, 3)) > 0.5, rng.random((4, 3)) > 0.5]
    got = model.reconstruct_std(xs, obs)
    for x, o, g in zip(xs, obs, got):
        gamma = brute_posteriors(pi, a, means, log_sigma, x, o)
        second = gamma @ (np.exp(2 * log_sigma) + means ** 2)
        want = np.where(o, 0.0, np.sqrt(second - (gamma @ means) ** 2))
        assert g.shape == x.shape
        np.testing.assert_allclose(g, want, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("deltas", [0, 2])
def test_reconstruct_std_is_in_the_data_coordinates(deltas):
    """With ``centre`` and ``scale_floor`` the std is the model's times each sequence's scale: scaling the
    data scales it (the transform undoes the scale), shifting it changes nothing."""
    _, (pi, a, means, log_sigma) = tiny_model(deltas, q=2, d=2, seed=10)
    params = HMMParams(*(jnp.asarray(v) for v in (pi, a, means, log_sigma)))
    model = GaussianHMM.from_params(params, deltas=deltas, centre=True, scale_floor=1e-3)
    rng = np.random.default_rng(11)
    x = rng.normal(size=(9, 2))
    observed = np.ones((9, 2), bool)
    observed[2:6, 1] = False
    std = model.reconstruct_std(x, observed)
    np.testing.assert_allclose(model.reconstruct_std(7.0 * x + 3.0, observed), 7.0 * std, rtol=1e-9)
    # and it is the model-space std times the observed channels' std (the transform's scale)
    plain = GaussianHMM.from_params(params, deltas=deltas)
    scale = np.array([x[observed[:, c], c].std() for c in range(2)])
    xt = np.where(observed, (x - np.array([x[observed[:, c], c].mean() for c in range(2)])) / scale, 0.0)
    np.testing.assert_allclose(std, plain.reconstruct_std(xt, observed) * scale, rtol=1e-9)


def test_hhmm_reconstruct_std_at_the_prior_mean_is_that_hmm_s():
    from posehmm.params import HHMMHyper

    _, (pi, a, means, log_sigma) = tiny_model(2, q=2, d=2, seed=12)
    hyper = HHMMHyper(jnp.asarray(pi), jnp.asarray(log_sigma), jnp.asarray(a * 20.0), jnp.asarray(means),
                      jnp.full(means.shape, -1.0))
    hhmm = HHMM.from_hyper(hyper, deltas=2)
    theta = hhmm.prior_theta()
    hmm = GaussianHMM.from_params(HMMParams(jnp.asarray(pi), theta.transition_matrix, theta.means,
                                            jnp.asarray(log_sigma)), deltas=2)
    rng = np.random.default_rng(13)
    x = rng.normal(size=(7, 2))
    observed = rng.random((7, 2)) > 0.3
    np.testing.assert_allclose(hhmm.reconstruct_std(x, observed, adapt=False), hmm.reconstruct_std(x, observed),
                               rtol=1e-10, atol=1e-12)
    adapted = hhmm.reconstruct_std([x, x[:5]], [observed, observed[:5]])
    assert [s.shape for s in adapted] == [(7, 2), (5, 2)] and np.all(adapted[0][observed] == 0)


def test_without_deltas_the_imputation_is_the_posterior_mean_as_before():
    model, (pi, a, means, log_sigma) = tiny_model(0, q=3, d=3)
    rng = np.random.default_rng(2)
    x = rng.normal(size=(6, 3))
    observed = rng.random((6, 3)) > 0.5
    gamma = brute_posteriors(pi, a, means, log_sigma, x, observed)
    want = np.where(observed, x, gamma @ means)
    np.testing.assert_allclose(model.reconstruct(x, observed), want, rtol=1e-9, atol=1e-10)


def test_training_features_are_the_windows_where_they_fit():
    x = np.arange(12.0).reshape(6, 2) ** 2
    f = dynamic.training_features([x], 2)[0]
    assert f.shape == (4, 6)
    np.testing.assert_allclose(f[:, :2], x[1:-1])
    np.testing.assert_allclose(f[:, 2:4], (x[2:] - x[:-2]) / 2)
    np.testing.assert_allclose(f[:, 4:], x[2:] - 2 * x[1:-1] + x[:-2])


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(3)
    t = np.arange(80)[:, None]
    seqs = [np.sin(0.2 * t + ph) * np.array([1.0, 0.5, -0.7]) + 0.05 * rng.normal(size=(80, 3))
            for ph in rng.uniform(0, 6, 6)]
    return seqs, GaussianHMM(num_states=4, deltas=2, max_iter=20).fit(seqs), \
        HHMM(num_states=4, deltas=2, max_iter=3).fit(seqs)


@pytest.mark.slow
def test_models_with_deltas_fit_sample_and_round_trip(fitted, tmp_path):
    seqs, hmm, hhmm = fitted
    for model in (hmm, hhmm):
        assert model.emission_dim == 3 and model.config.deltas == 2
        s = model.sample(0, 20, 50)
        assert s.x.shape == (20, 50, 3) and np.all(np.isfinite(s.x))
        part = model.sample(0, 20, 50, sequences=slice(16, 20))
        np.testing.assert_allclose(part.x, s.x[16:], rtol=1e-12, atol=1e-12)
        # smooth: the samples' frame-to-frame change is that of the data, not white noise around state means
        vel = np.mean(np.diff(s.x, axis=1) ** 2) / np.mean([np.mean(np.diff(x, axis=0) ** 2) for x in seqs])
        assert 0.2 < vel < 5, vel
        path = tmp_path / f"{model.kind}.npz"
        model.save(path)
        back = type(model).load(path)
        assert back.config.deltas == 2 and back.emission_dim == 3
        obs = np.ones((80, 3), bool)
        obs[10:40, 1] = False
        np.testing.assert_array_equal(back.reconstruct(seqs[0], obs), model.reconstruct(seqs[0], obs))
        assert np.isfinite(model.score(seqs).per_frame_log_likelihood)


def test_reconstruction_plot_draws_the_posterior_band_when_the_model_gives_a_std(tmp_path):
    """``evaluate reconstruction --plot``'s drawing: a model with ``reconstruct_std`` gets the
    ``pred ± 2 std`` band (a fill_between PolyCollection in the SVG), a model without one (the
    baselines) the plain traces."""
    from types import SimpleNamespace

    from posehmm.cli.evaluate import _draw

    model, _ = tiny_model(2, q=2, d=3, seed=14)
    rng = np.random.default_rng(15)
    true = rng.normal(size=(12, 3))
    hidden = np.zeros((12, 3), bool)
    hidden[:6, 1] = True
    pred = model.reconstruct(np.where(hidden, 0.0, true), ~hidden)
    pipeline = SimpleNamespace(feature_names=["a", "b", "c"], frame_rate=30.0)
    with_band, without = tmp_path / "band.svg", tmp_path / "plain.svg"
    _draw(SimpleNamespace(plot=str(with_band), animate=None), model, pipeline, [(true, pred, hidden)], [1])
    baseline = SimpleNamespace(reconstruct=model.reconstruct)              # no reconstruct_std
    _draw(SimpleNamespace(plot=str(without), animate=None), baseline, pipeline, [(true, pred, hidden)], [1])
    assert "PolyCollection" in with_band.read_text() and "PolyCollection" not in without.read_text()
    std = model.reconstruct_std(np.where(hidden, 0.0, true), ~hidden)
    assert np.all(std[hidden] > 0) and np.all(std[~hidden] == 0)
