"""HHMM-M (Algorithm 1) and the plain-HMM baseline on data sampled from known HHMMs.

Most tests share one data shape (N = 40 sequences of T = 200 frames, Q = 3, D = 2) so the jitted
MAP-EM compiles once for the whole file.
"""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from posehmm.errors import ConvergenceWarning, InvalidValueError, ShapeError
from posehmm.hmm import log_likelihood, posteriors
from posehmm.learn import map_em as map_em_mod
from posehmm.learn.empirical_bayes import EBConfig, _check_monotone, initial_hyper, prepare_batch
from posehmm.models import HHMM, GaussianHMM, HHMMHyper, SequenceParams
from posehmm.learn.generator import sample_theta

Q, D, N, T = 3, 2, 40, 200


def make_truth(variation: bool) -> HHMMHyper:
    """A 3-state HHMM; with ``variation`` the sequences' A_n and mu_n vary (s0 = 0.7 > sigma = 0.5)."""
    base = np.full((Q, Q), 1.0) + 7.0 * np.eye(Q)                       # precision 10, diagonal mean 0.8
    eta = base if variation else base * 1000.0
    s0 = 0.7 if variation else 1e-3
    return HHMMHyper(jnp.array([0.5, 0.3, 0.2]), jnp.log(jnp.full((Q, D), 0.5)), jnp.asarray(eta),
                     jnp.array([[-3.0, 0.0], [0.0, 3.0], [3.0, 0.0]]), jnp.log(jnp.full((Q, D), s0)))


def draw(hyper, seed, n=N, t=T):
    """``n`` sequences from the HHMM, in NumPy (an independent oracle of ``HHMM.sample``, and no compile)."""
    rng = np.random.default_rng(seed)
    eta, mu0 = np.asarray(hyper.concentration), np.asarray(hyper.prior_means)
    s0, sig, pi = np.exp(np.asarray(hyper.prior_log_scale)), np.exp(np.asarray(hyper.log_sigma)), np.asarray(hyper.initial_probs)
    q, d = mu0.shape
    a = np.stack([np.stack([rng.dirichlet(eta[i]) for i in range(q)]) for _ in range(n)])      # (n, Q, Q)
    mu = mu0 + s0 * rng.normal(size=(n, q, d))
    z = np.empty((n, t), dtype=np.int64)
    rows = np.arange(n)
    z[:, 0] = np.minimum((rng.random(n)[:, None] > np.cumsum(pi)[None]).sum(1), q - 1)
    for k in range(1, t):
        cdf = np.cumsum(a[rows, z[:, k - 1]], axis=1)
        z[:, k] = np.minimum((rng.random(n)[:, None] > cdf).sum(1), q - 1)
    x = mu[rows[:, None], z] + sig[z] * rng.normal(size=(n, t, d))
    return list(x)


@pytest.fixture(scope="module")
def var_data():
    truth = make_truth(True)
    return truth, draw(truth, 1), draw(truth, 2)


@pytest.fixture(scope="module")
def novar_data():
    truth = make_truth(False)
    return truth, draw(truth, 3), draw(truth, 4)


@pytest.fixture(scope="module")
def fitted(var_data):
    _, train, _ = var_data
    return HHMM(num_states=Q, seed=0).fit(train)


def match(truth: HHMMHyper, hyper: HHMMHyper) -> np.ndarray:
    """perm with fitted state perm[i] ~ true state i (Hungarian on the prior means)."""
    cost = ((np.asarray(truth.prior_means)[:, None] - np.asarray(hyper.prior_means)[None]) ** 2).sum(-1)
    return linear_sum_assignment(cost)[1]


def check_recovery(truth, hyper, *, mu_tol, s0_rtol, sigma_rtol, pi_tol, mean_tol, precision_rtol):
    p = match(truth, hyper)
    np.testing.assert_allclose(np.asarray(hyper.prior_means)[p], truth.prior_means, atol=mu_tol)
    np.testing.assert_allclose(np.exp(np.asarray(hyper.prior_log_scale))[p], np.exp(truth.prior_log_scale),
                               rtol=s0_rtol)
    np.testing.assert_allclose(np.exp(np.asarray(hyper.log_sigma))[p], np.exp(truth.log_sigma), rtol=sigma_rtol)
    np.testing.assert_allclose(np.asarray(hyper.initial_probs)[p], truth.initial_probs, atol=pi_tol)
    eta = np.asarray(hyper.concentration)[np.ix_(p, p)]
    eta_t = np.asarray(truth.concentration)
    np.testing.assert_allclose(eta / eta.sum(1, keepdims=True), eta_t / eta_t.sum(1, keepdims=True), atol=mean_tol)
    np.testing.assert_allclose(eta.sum(1), eta_t.sum(1), rtol=precision_rtol)


@pytest.mark.slow
def test_recovers_hyperparameters_fast(var_data, fitted):
    # N=40, T=200: ~67 transitions per row. The joint-mode estimator (Minka on shrunk A*_n)
    # over-concentrates eta when rows have few transitions (measured: precision 10 -> 14..24
    # here, -> ~12.5 at 200 x 600), so the fast test bounds the precision only loosely; the slow
    # test below uses 200 sequences x 600 frames and tighter bounds.
    truth, _, _ = var_data
    assert fitted.info.converged
    check_recovery(truth, fitted.hyper, mu_tol=0.35, s0_rtol=0.35, sigma_rtol=0.05, pi_tol=0.25,
                   mean_tol=0.08, precision_rtol=1.5)


@pytest.mark.slow
def test_recovers_hyperparameters_200_sequences():
    truth = make_truth(True)
    train = draw(truth, 11, n=200, t=600)
    model = HHMM(num_states=Q, seed=0).fit(train)
    # stated tolerances: ~3 standard errors for N = 200 (mu0: 0.7/sqrt(200) = 0.05; s0: 5%),
    # plus the joint-mode bias of the precision (measured +15..25% at 200 transitions per row).
    check_recovery(truth, model.hyper, mu_tol=0.15, s0_rtol=0.2, sigma_rtol=0.02, pi_tol=0.1,
                   mean_tol=0.03, precision_rtol=0.35)


@pytest.mark.slow
def test_map_em_objective_is_monotone(var_data, fitted):
    _, train, _ = var_data
    # every Step 3 of the fit
    for trace in fitted.info.details.map_em_traces:
        assert np.all(np.diff(trace) >= -1e-9 * np.abs(trace[1:]))
    # a long MAP-EM run from the initial hyperparameters (tol=0: all 10 iterations), both M-steps
    x, mask, _ = prepare_batch(train, jnp.float64)
    observed = jnp.ones(x.shape, bool)
    centre = jnp.mean(x[mask], axis=0)
    for update in ("mean", "mode"):
        cfg = EBConfig(num_states=Q, transition_update=update)
        hyper, _ = initial_hyper(train, cfg, jnp.float64)
        pm = HHMM.from_hyper(hyper).prior_theta()
        theta0 = SequenceParams(jnp.broadcast_to(pm.transition_matrix, (N, Q, Q)), jnp.broadcast_to(pm.means, (N, Q, D)))
        res = map_em_mod.map_em(hyper, theta0, x, mask, observed, centre, 0.0, num_iters=10,
                                transition_update=update)
        trace = np.asarray(res.trace)
        assert int(res.num_iterations) == 10
        assert np.all(np.diff(trace) >= -1e-9 * np.abs(trace[1:])), (update, trace)
        assert trace[-1] > trace[0] + 1.0                              # it did climb


def test_objective_decrease_warns():
    with pytest.warns(ConvergenceWarning, match="decreased"):
        _check_monotone(np.array([-10.0, -9.0, -9.5]), 2, np.float64, "test")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _check_monotone(np.array([-10.0, -9.0, -9.0 - 1e-13]), 2, np.float64, "test")   # rounding is fine


@pytest.mark.slow
def test_outer_objective_trace_and_info(fitted):
    info = fitted.info
    assert info.method == "hhmm-m" and info.seconds > 0
    assert len(info.objective) == info.num_iterations + 1
    assert np.all(np.isfinite(info.objective))
    assert info.objective[-1] > info.objective[0]
    summary = info.summary()
    assert summary["iterations"] == info.num_iterations and summary["objective"] == info.objective[-1]


@pytest.mark.slow
def test_deterministic_under_seed_and_no_recompile(var_data, fitted):
    _, train, _ = var_data
    before = map_em_mod._map_em_jit._cache_size()
    again = HHMM(num_states=Q, seed=0).fit(train)
    assert map_em_mod._map_em_jit._cache_size() == before                   # the second fit compiles nothing new
    for a, b in zip(fitted.hyper, again.hyper):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.slow
def test_hhmm_beats_hmm_with_per_sequence_variation(var_data, fitted):
    _, train, test = var_data
    hmm = GaussianHMM(num_states=Q, seed=0).fit(train)
    h, b = fitted.score(test).per_frame_log_likelihood, hmm.score(test).per_frame_log_likelihood
    assert h > b + 0.2, (h, b)


@pytest.mark.slow
def test_hhmm_not_worse_without_variation(novar_data):
    _, train, test = novar_data
    model = HHMM(num_states=Q, seed=0).fit(train)
    hmm = GaussianHMM(num_states=Q, seed=0).fit(train)
    h, b = model.score(test).per_frame_log_likelihood, hmm.score(test).per_frame_log_likelihood
    assert h >= b - 0.01, (h, b)
    assert abs(model.score(test, adapt=False).per_frame_log_likelihood - b) < 0.02


@pytest.mark.slow
def test_score_is_per_frame_and_adapt_zero_is_prior_mean(var_data, fitted):
    _, _, test = var_data
    s = fitted.score(test)
    np.testing.assert_allclose(s.per_sequence, s.log_likelihood / T, rtol=1e-12)
    assert s.per_frame_log_likelihood == pytest.approx(float(np.mean(s.per_sequence)))
    theta = fitted.adapt_batch(test, num_iters=0)
    pm = fitted.prior_theta()
    np.testing.assert_allclose(theta.transition_matrix[3], pm.transition_matrix, rtol=1e-12)
    np.testing.assert_allclose(theta.means[3], pm.means, rtol=1e-12)
    # adapt=False scores at the prior mean; the engine's log_likelihood is the oracle
    want = float(log_likelihood(fitted.hmm_params(), jnp.asarray(test[3])))
    assert fitted.score(test, adapt=False).log_likelihood[3] == pytest.approx(want, rel=1e-10)
    # adapting can only raise the likelihood-plus-prior; on these data it raises the likelihood a lot
    assert s.per_frame_log_likelihood > fitted.score(test, adapt=False).per_frame_log_likelihood + 0.2


@pytest.mark.slow
def test_monte_carlo_score_matches_point_prior(var_data):
    _, _, test = var_data
    sharp = make_truth(False)._replace(prior_log_scale=jnp.log(jnp.full((Q, D), 1e-6)),
                                       concentration=make_truth(False).concentration * 1e6)
    model = HHMM.from_hyper(sharp)
    mc = model.score(test, num_samples=3, key=jax.random.PRNGKey(0))
    point = model.score(test, adapt=False)
    np.testing.assert_allclose(mc.log_likelihood, point.log_likelihood, rtol=1e-4)
    with pytest.raises(InvalidValueError, match="key"):
        model.score(test, num_samples=3)


def test_sample_draws_theta_from_the_prior():
    truth = make_truth(True)
    theta = sample_theta(jax.random.PRNGKey(5), truth, 4000)
    eta = np.asarray(truth.concentration)
    # 4000 draws: standard errors ~0.002 (A) and ~0.011 (mu); tolerances ~5 standard errors
    np.testing.assert_allclose(theta.transition_matrix.mean(0), eta / eta.sum(1, keepdims=True), atol=0.01)
    np.testing.assert_allclose(theta.means.mean(0), truth.prior_means, atol=0.05)
    np.testing.assert_allclose(theta.means.std(0), np.exp(truth.prior_log_scale), rtol=0.05)
    # Dirichlet variance m(1 - m)/(S + 1) of the diagonal entries
    np.testing.assert_allclose(theta.transition_matrix[:, 0, 0].var(), 0.8 * 0.2 / 11, rtol=0.1)


@pytest.mark.slow
def test_sample_sequences():
    # (slow only for the sampler's compilation; the CLI round trip on real data also samples)
    truth = make_truth(True)
    model = HHMM.from_hyper(truth)
    s = model.sample(jax.random.PRNGKey(0), 20, 16)                  # 20 > one chunk of 16
    assert s.x.shape == (20, 16, D) and s.states.shape == (20, 16) and s.theta.means.shape == (20, Q, D)
    s2 = model.sample(jax.random.PRNGKey(0), 20, 16)
    np.testing.assert_array_equal(s.x, s2.x)
    assert not np.array_equal(s.x, model.sample(jax.random.PRNGKey(1), 20, 16).x)
    # frames are state means of each sequence's own theta plus noise of scale sigma
    resid = s.x - s.theta.means[np.arange(20)[:, None], s.states]
    assert 0.4 < resid.std() < 0.6


@pytest.mark.slow
def test_reconstruct_is_posterior_mean_imputation(var_data, fitted):
    _, _, test = var_data
    obs = [np.ones_like(x, dtype=bool) for x in test]
    for o in obs:
        o[: T // 2, 1] = False                                        # hide channel 1 for the first half
    x_in = [np.where(o, x, np.nan) for x, o in zip(test, obs)]        # missing values may be NaN
    rec = fitted.reconstruct(x_in, obs)
    theta = fitted.adapt_batch(x_in, obs)
    i = 5
    th = SequenceParams(theta.transition_matrix[i], theta.means[i])
    post = posteriors(fitted.hmm_params(th), jnp.asarray(np.where(obs[i], test[i], 0.0)), observed=jnp.asarray(obs[i]))
    want = np.asarray(post.smoothed_probs @ th.means)
    np.testing.assert_allclose(rec[i][~obs[i]], want[~obs[i]], rtol=1e-10)
    np.testing.assert_array_equal(rec[i][obs[i]], test[i][obs[i]])
    hidden = np.concatenate([r[~o] for r, o in zip(rec, obs)])
    truth = np.concatenate([x[~o] for x, o in zip(test, obs)])
    assert np.all(np.isfinite(hidden))
    assert np.mean((hidden - truth) ** 2) < 0.5 * np.var(truth)       # far better than the channel mean


def test_tied_means(var_data):
    _, train, test = var_data
    model = HHMM(num_states=Q, tie_means=True, seed=0, max_iter=5).fit(train)
    assert model.tied_means.shape == (Q, D)
    for trace in model.info.details.map_em_traces:
        assert np.all(np.diff(trace) >= -1e-9 * np.abs(trace[1:]))
    np.testing.assert_array_equal(np.asarray(model.train_theta.means[7]), np.asarray(model.tied_means))
    theta = model.adapt_batch(test)
    np.testing.assert_array_equal(np.asarray(theta.means[2]), np.asarray(model.tied_means))   # only A adapts
    assert np.isfinite(model.score(test).per_frame_log_likelihood)


def test_edge_cases_exact_handling(var_data):
    """A 1-frame sequence (no transitions) and a constant channel: finite, and handled exactly."""
    _, train, _ = var_data
    seqs = [s.copy() for s in train]
    seqs[0] = seqs[0][:1]
    for s in seqs:
        s[:, 1] = 3.0
    model = HHMM(num_states=Q, seed=0, max_iter=3).fit(seqs)
    for leaf in model.hyper:
        assert np.all(np.isfinite(np.asarray(leaf)))
    assert np.all(np.isfinite(model.info.objective))
    # the 1-frame sequence has no transition counts: its A_n is exactly the prior mean
    np.testing.assert_allclose(model.train_theta.transition_matrix[0], model.prior_theta().transition_matrix,
                               rtol=1e-12)
    # the constant channel sits at the variance floor, its mean at the constant
    np.testing.assert_allclose(np.exp(2 * np.asarray(model.hyper.log_sigma))[:, 1], 1e-3, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(model.hyper.prior_means)[:, 1], 3.0, atol=1e-9)
    assert np.all(np.isfinite(model.score(seqs).per_sequence))


def test_bad_input_errors():
    rng = np.random.default_rng(0)
    with pytest.raises(ShapeError, match=r"sequences\[1\] has 3 channels"):
        HHMM(num_states=2).fit([rng.normal(size=(10, 2)), rng.normal(size=(10, 3))])
    with pytest.raises(InvalidValueError, match=r"sequences\[0\] is empty"):
        HHMM(num_states=2).fit([np.zeros((0, 2))])
    with pytest.raises(InvalidValueError, match="exceeds the number of training frames"):
        HHMM(num_states=5).fit([rng.normal(size=(2, 2)), rng.normal(size=(2, 2))])
    bad = rng.normal(size=(10, 2))
    bad[3, 1] = np.nan
    with pytest.raises(InvalidValueError, match="non-finite"):
        HHMM(num_states=2).fit([bad])
    with pytest.raises(ShapeError, match="2-D"):
        HHMM(num_states=2).fit([np.zeros(5)])
    with pytest.raises(InvalidValueError, match="num_states"):
        HHMM(num_states=0)
    with pytest.raises(InvalidValueError, match="transition_update"):
        HHMM(num_states=2, transition_update="median")
    with pytest.raises(InvalidValueError, match="not fitted"):
        HHMM(num_states=2).score([bad])
    with pytest.raises(InvalidValueError, match="not fitted"):
        GaussianHMM(num_states=2).sample(jax.random.PRNGKey(0), 1, 5)


@pytest.mark.slow
def test_score_rejects_wrong_dimension(fitted):
    with pytest.raises(ShapeError, match="emission_dim=2"):
        fitted.score([np.zeros((10, 3))])


@pytest.mark.parametrize("cls", ["HHMM", "GaussianHMM"])
def test_centred_models_are_equivariant_to_constant_offsets(cls):
    """With centre=True a constant per-channel offset c (a subject's posture) moves the imputation
    by c and leaves the score unchanged: exactly, whatever the model learned."""
    from posehmm import models
    from posehmm.transform import centre_on_observed

    rng = np.random.default_rng(4)
    seqs = [rng.normal(size=(30, 3)) + np.array([0.0, 2.0, -1.0]) * (i % 2) for i in range(6)]
    model = getattr(models, cls)(num_states=2, max_iter=3, seed=0, centre=True).fit(seqs)
    x = seqs[1]
    obs = np.ones(x.shape, bool)
    obs[:15, 0] = False
    c = np.array([5.0, -3.0, 0.5])
    np.testing.assert_allclose(model.reconstruct(x + c, obs), model.reconstruct(x, obs) + c, atol=1e-9)
    assert np.array_equal(model.reconstruct(x, obs)[obs], x[obs])       # observed entries exactly as given
    np.testing.assert_allclose(model.score([x + c]).log_likelihood, model.score([x]).log_likelihood, rtol=1e-10)
    hidden_all = np.ones(x.shape, bool)
    hidden_all[:, 0] = False                                   # a channel with no observed entry keeps scale 1
    assert centre_on_observed(x, hidden_all, scale_floor=0.3)[1].scale[0] == 1.0
    xc, off = centre_on_observed(x, obs)
    np.testing.assert_allclose(off.mean, [x[15:, 0].mean(), x[:, 1].mean(), x[:, 2].mean()], rtol=1e-12)
    assert np.all(off.scale == 1) and np.all(xc[:15, 0] == 0)
    np.testing.assert_allclose(xc[obs], (x - off.mean)[obs], rtol=1e-12)
    plain = getattr(models, cls)(num_states=2, max_iter=3, seed=0).fit(seqs)
    assert not np.allclose(plain.reconstruct(x + c, obs), plain.reconstruct(x, obs) + c, atol=1e-3)
    # With a scale floor also equivariant to a gain a (every channel's std stays above the floor),
    # and the score is the density of the data as given: it moves by -T sum_d log a_d.
    scaled = getattr(models, cls)(num_states=2, max_iter=3, seed=0, centre=True, scale_floor=0.1).fit(seqs)
    a = np.array([2.0, 3.0, 1.5])
    np.testing.assert_allclose(scaled.reconstruct(a * x + c, obs), a * scaled.reconstruct(x, obs) + c, atol=1e-9)
    np.testing.assert_allclose(scaled.score([a * x + c]).log_likelihood,
                               scaled.score([x]).log_likelihood - 30 * np.log(a).sum(), rtol=1e-10)


@pytest.mark.parametrize("tie_means", [False, True])
def test_step4_emission_variance_and_initial_probs_are_the_hand_computed_update(tie_means):
    """Step 4's eq. (21) from per-sequence statistics built by hand (soft posteriors, channels missing
    at some frames): sigma^2_qd = sum_n sum_t gamma o (x - mu_nqd)^2 / sum_n sum_t gamma o + floor, and
    pi = sum_n gamma_n1 / N; the prior variance gets ``prior_variance_floor * sigma^2`` (untied)."""
    from posehmm.learn.em import SufficientStats
    from posehmm.learn.empirical_bayes import hyper_update
    from posehmm.learn.map_em import MapEMResult

    rng = np.random.default_rng(11)
    n, t, q, d = 3, 7, 2, 3
    x = rng.normal(2.0, 1.5, (n, t, d))
    o = (rng.random((n, t, d)) > 0.3).astype(float)                      # observed indicators
    gamma = rng.dirichlet(np.ones(q), size=(n, t))                        # (N, T, Q)
    c = rng.normal(size=d)
    mu = rng.normal(2.0, 1.0, (n, q, d))
    if tie_means:
        mu = np.broadcast_to(mu[:1], mu.shape).copy()
    w = gamma[..., None] * o[:, :, None, :]                               # (N, T, Q, D)
    stats = SufficientStats(np.zeros(n), gamma[:, 0], np.full((n, q, q), 0.5 * t / q), w.sum(1),
                            (w * (x - c)[:, :, None, :]).sum(1), (w * ((x - c) ** 2)[:, :, None, :]).sum(1))
    a = rng.dirichlet(np.ones(q), size=(n, q))
    result = MapEMResult(SequenceParams(jnp.asarray(a), jnp.asarray(mu)), stats, None, None, None, None)
    cfg = EBConfig(num_states=q, tie_means=tie_means, min_variance=1e-3, prior_variance_floor=0.25)
    hyper = HHMMHyper(jnp.full(q, 1.0 / q), jnp.zeros((q, d)), jnp.full((q, q), 2.0), jnp.zeros((q, d)),
                      jnp.zeros((q, d)))
    new, _ = hyper_update(hyper, result, jnp.asarray(c), cfg)

    want_var = np.empty((q, d))
    for k in range(q):
        for j in range(d):
            num = sum(gamma[i, s, k] * o[i, s, j] * (x[i, s, j] - mu[i, k, j]) ** 2 for i in range(n) for s in range(t))
            den = sum(gamma[i, s, k] * o[i, s, j] for i in range(n) for s in range(t))
            want_var[k, j] = num / den + 1e-3
    np.testing.assert_allclose(np.exp(2 * np.asarray(new.log_sigma)), want_var, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(new.initial_probs), gamma[:, 0].sum(0) / n, rtol=1e-12)
    if not tie_means:
        want_s0 = mu.var(axis=0) + cfg.min_prior_variance + 0.25 * want_var
        np.testing.assert_allclose(np.exp(2 * np.asarray(new.prior_log_scale)), want_s0, rtol=1e-10)
