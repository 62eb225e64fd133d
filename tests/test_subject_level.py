"""The subject level of the hierarchy (``subject_offset``): one offset per take with a learned Gaussian
prior, estimated inside MAP-EM and drawn for samples; and empirical Bayes from posterior expectations.

Oracles: brute-force enumeration of every state path of tiny HMMs (posteriors and log-likelihoods),
hand-written loops for Step 4, central finite differences of the MAP objective, and sample moments.
One small shape per kind of test (N = 4, T = 6, Q = 2, D = 2) keeps compilation down.
"""

import itertools

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import digamma, logsumexp

from posehmm.errors import InvalidValueError, ModelFileError
from posehmm.learn import map_em as map_em_mod
from posehmm.learn.em import SufficientStats
from posehmm.learn.empirical_bayes import EBConfig, hyper_update, offset_prior_update
from posehmm.learn.map_em import MapEMResult
from posehmm.models import HHMM, HHMMHyper, SequenceParams
from posehmm.transform import SequenceTransform

N, T, Q, D = 4, 6, 2, 2


def tiny_problem(seed=0):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(N, T, D)) + np.array([[0.0, 0.0], [1.5, -1.0], [-0.7, 0.4], [0.3, 2.0]])[:, None, :]
    hyper = HHMMHyper(jnp.array([0.6, 0.4]), jnp.asarray(np.log([[0.8, 1.1], [0.9, 0.7]])),
                      jnp.array([[3.0, 1.0], [1.5, 2.5]]), jnp.array([[-0.5, 0.3], [0.8, -0.2]]),
                      jnp.asarray(np.log([[0.6, 0.5], [0.7, 0.4]])))
    a = rng.dirichlet(np.ones(Q), size=(N, Q))
    mu = np.asarray(hyper.prior_means) + 0.3 * rng.normal(size=(N, Q, D))
    cov = np.array([[1.2, 0.5], [0.5, 0.9]])
    return x, hyper, a, mu, cov


def path_posteriors(x, pi, a, mu, sigma):
    """``(log P(x), gamma (T, Q))`` of one sequence by enumerating all ``Q^T`` state paths."""
    t = x.shape[0]
    logs, paths = [], list(itertools.product(range(Q), repeat=t))
    for z in paths:
        lp = np.log(pi[z[0]]) + sum(np.log(a[z[k - 1], z[k]]) for k in range(1, t))
        lp += sum(-0.5 * np.sum(((x[k] - mu[z[k]]) / sigma[z[k]]) ** 2 + 2 * np.log(sigma[z[k]]) + np.log(2 * np.pi))
                  for k in range(t))
        logs.append(lp)
    logs = np.array(logs)
    total = logsumexp(logs)
    w = np.exp(logs - total)
    gamma = np.zeros((t, Q))
    for p, z in zip(w, paths):
        gamma[np.arange(t), list(z)] += p
    return total, gamma


def run_map_em(x, hyper, a, mu, cov, *, iters, group=None, offset0=None, tol=0.0):
    theta0 = SequenceParams(jnp.asarray(a), jnp.asarray(mu))
    xj = jnp.asarray(x)
    mask = jnp.ones((N, T), bool)
    return map_em_mod.map_em(hyper, theta0, xj, mask, jnp.ones(x.shape, bool), jnp.asarray(x.reshape(-1, D).mean(0)),
                             tol, num_iters=iters, offset_prec=jnp.asarray(np.linalg.inv(cov)),
                             group=None if group is None else jnp.asarray(group),
                             offset0=None if offset0 is None else jnp.asarray(offset0))


def test_one_m_step_gives_the_brute_force_map_offset_after_the_means():
    """One MAP-EM step from (theta0, b0): posteriors by path enumeration of x - b0, the conjugate means,
    then b = (S^-1 + sum_q g_q / sigma_q^2)^-1 sum_q sum_t gamma (x - mu_q) / sigma_q^2 per channel."""
    x, hyper, a, mu, cov = tiny_problem()
    b0 = np.array([[0.1, -0.2], [1.0, -0.5], [-0.3, 0.2], [0.0, 1.0]])
    res = run_map_em(x, hyper, a, mu, cov, iters=1, offset0=b0)
    pi, sig = np.asarray(hyper.initial_probs), np.exp(np.asarray(hyper.log_sigma))
    mu0, s0 = np.asarray(hyper.prior_means), np.exp(np.asarray(hyper.prior_log_scale))
    prec = np.linalg.inv(cov)
    for n in range(N):
        _, g = path_posteriors(x[n] - b0[n], pi, a[n], mu[n], sig)
        occ = g.sum(0)[:, None]                                                 # (Q, 1)
        mu_new = (mu0 / s0 ** 2 + (g.T @ (x[n] - b0[n])) / sig ** 2) / (1 / s0 ** 2 + occ / sig ** 2)
        h = sum((g[:, q:q + 1] * (x[n] - mu_new[q])).sum(0) / sig[q] ** 2 for q in range(Q))
        p = sum(g[:, q].sum() / sig[q] ** 2 for q in range(Q))
        want = np.linalg.solve(prec + np.diag(p), h)
        np.testing.assert_allclose(np.asarray(res.theta.means[n]), mu_new, rtol=1e-10)
        np.testing.assert_allclose(np.asarray(res.offset[n]), want, rtol=1e-9, atol=1e-12)


def test_map_em_with_offsets_climbs_to_a_stationary_point_of_the_brute_force_objective():
    """The MAP-EM trace (with the offsets' prior) never decreases, and at its end the gradient of
    J(b) = sum_n log P(x_n - b_n | theta_n) + log N(b_n; 0, S), by enumeration and central differences, is ~0."""
    x, hyper, a, mu, cov = tiny_problem(1)
    res = run_map_em(x, hyper, a, mu, cov, iters=400)
    trace = np.asarray(res.trace)
    assert np.all(np.diff(trace) >= -1e-9 * np.abs(trace[1:]))
    assert trace[-1] > trace[0]
    pi, sig = np.asarray(hyper.initial_probs), np.exp(np.asarray(hyper.log_sigma))
    at = np.asarray(res.theta.transition_matrix)
    am = np.asarray(res.theta.means)
    prec = np.linalg.inv(cov)

    def objective(n, b):
        return path_posteriors(x[n] - b, pi, at[n], am[n], sig)[0] - 0.5 * b @ prec @ b

    eps = 1e-5
    for n in range(N):
        b = np.asarray(res.offset[n], np.float64)
        grad = [(objective(n, b + eps * e) - objective(n, b - eps * e)) / (2 * eps) for e in np.eye(D)]
        np.testing.assert_allclose(grad, 0.0, atol=2e-4)
        ll = path_posteriors(x[n] - b, pi, at[n], am[n], sig)[0]
        np.testing.assert_allclose(float(res.log_likelihood[n]), ll, rtol=1e-10)


def test_sequences_of_one_group_share_the_offset_of_their_pooled_statistics():
    """Sequences 0 and 2 form one take: they get one offset, solving the normal equations of both."""
    x, hyper, a, mu, cov = tiny_problem(2)
    group = np.array([0, 1, 0, 3])
    b0 = np.zeros((N, D))
    res = run_map_em(x, hyper, a, mu, cov, iters=1, group=group, offset0=b0)
    off = np.asarray(res.offset)
    np.testing.assert_array_equal(off[0], off[2])
    alone = np.asarray(run_map_em(x, hyper, a, mu, cov, iters=1, offset0=b0).offset)
    assert not np.allclose(off[0], alone[0])
    np.testing.assert_allclose(off[[1, 3]], alone[[1, 3]], rtol=1e-12)
    pi, sig = np.asarray(hyper.initial_probs), np.exp(np.asarray(hyper.log_sigma))
    mu_new = np.asarray(res.theta.means)
    h, p = np.zeros(D), np.zeros(D)
    for n in (0, 2):
        _, g = path_posteriors(x[n], pi, a[n], mu[n], sig)
        h += sum((g[:, q:q + 1] * (x[n] - mu_new[n, q])).sum(0) / sig[q] ** 2 for q in range(Q))
        p += sum(g[:, q].sum() / sig[q] ** 2 for q in range(Q))
    np.testing.assert_allclose(off[0], np.linalg.solve(np.linalg.inv(cov) + np.diag(p), h), rtol=1e-9)


def fake_result(seed=3):
    """Hand-built per-sequence statistics, soft posteriors, channels missing at some frames."""
    rng = np.random.default_rng(seed)
    n, t, q, d = N, 7, Q, D
    x = rng.normal(1.0, 1.5, (n, t, d))
    o = (rng.random((n, t, d)) > 0.3).astype(float)
    gamma = rng.dirichlet(np.ones(q), size=(n, t))
    c = rng.normal(size=d)
    mu = rng.normal(1.0, 1.0, (n, q, d))
    w = gamma[..., None] * o[:, :, None, :]
    counts = rng.gamma(2.0, 1.0, (n, q, q))
    stats = SufficientStats(np.zeros(n), gamma[:, 0], counts, w.sum(1), (w * (x - c)[:, :, None, :]).sum(1),
                            (w * ((x - c) ** 2)[:, :, None, :]).sum(1))
    a = rng.dirichlet(np.ones(q), size=(n, q))
    off = rng.normal(size=(n, d))
    return x, o, gamma, c, mu, a, counts, off, SufficientStats(*stats)


def test_offset_prior_update_is_the_posterior_second_moment_shrunk_to_its_diagonal():
    """S = shrink(mean_g (E[b_g] E[b_g]^T + (S_old^-1 + diag p_g)^-1)), p_g = sum over the take's frames
    and states of gamma o / sigma^2, with groups {0, 1} and {2} and {3}."""
    x, o, gamma, c, mu, a, counts, off, stats = fake_result()
    group = np.array([0, 0, 2, 3])
    off[1] = off[0]
    hyper = HHMMHyper(jnp.full(Q, 0.5), jnp.asarray(np.log([[0.8, 1.2], [1.1, 0.6]])), jnp.full((Q, Q), 2.0),
                      jnp.zeros((Q, D)), jnp.zeros((Q, D)))
    result = MapEMResult(SequenceParams(jnp.asarray(a), jnp.asarray(mu)), stats, None, None, None, None,
                         jnp.asarray(off))
    old = np.array([[1.0, 0.3], [0.3, 0.8]])
    sig2 = np.exp(2 * np.asarray(hyper.log_sigma))
    for w in (0.0, 0.4, 1.0):
        cfg = EBConfig(num_states=Q, subject_offset=True, offset_shrinkage=w, min_offset_variance=1e-3)
        got = offset_prior_update(hyper, result, jnp.asarray(c), group, np.linalg.inv(old), cfg)
        acc = np.zeros((D, D))
        for members in ([0, 1], [2], [3]):
            p = np.array([sum(gamma[i, s, k] * o[i, s, j] / sig2[k, j] for i in members for s in range(7)
                              for k in range(Q)) for j in range(D)])
            acc += np.outer(off[members[0]], off[members[0]]) + np.linalg.inv(np.linalg.inv(old) + np.diag(p))
        acc /= 3
        want = (1 - w) * acc + w * np.diag(np.diag(acc)) + 1e-3 * np.eye(D)
        np.testing.assert_allclose(got, want, rtol=1e-10)


def test_step4_from_expectations_uses_expected_log_probabilities_and_posterior_variances():
    """eb_expectations: s0^2 gains the mean posterior variance 1 / (1/s0^2 + g / sigma^2) of every
    mean, and each row of eta is Minka's fixed point on E[log a] under Dir(eta + expected counts)."""
    from posehmm.priors import dirichlet

    x, o, gamma, c, mu, a, counts, off, stats = fake_result(4)
    hyper = HHMMHyper(jnp.full(Q, 0.5), jnp.asarray(np.log([[0.8, 1.2], [1.1, 0.6]])),
                      jnp.array([[3.0, 1.0], [2.0, 4.0]]), jnp.zeros((Q, D)),
                      jnp.asarray(np.log([[0.5, 0.7], [0.9, 0.4]])))
    result = MapEMResult(SequenceParams(jnp.asarray(a), jnp.asarray(mu)), stats, None, None, None, None)
    plain = EBConfig(num_states=Q, prior_variance_floor=0.0, dirichlet_min_std=0.0)
    expect = EBConfig(num_states=Q, prior_variance_floor=0.0, dirichlet_min_std=0.0, eb_expectations=True)
    new_plain, _ = hyper_update(hyper, result, jnp.asarray(c), plain)
    new_exp, _ = hyper_update(hyper, result, jnp.asarray(c), expect)
    s0 = np.exp(2 * np.asarray(hyper.prior_log_scale))
    sig2 = np.exp(2 * np.asarray(hyper.log_sigma))
    occ = np.asarray(stats.occupancy)
    post_var = np.mean([1.0 / (1.0 / s0 + occ[i] / sig2) for i in range(N)], axis=0)
    np.testing.assert_allclose(np.exp(2 * np.asarray(new_exp.prior_log_scale)),
                               np.exp(2 * np.asarray(new_plain.prior_log_scale)) + post_var, rtol=1e-10)
    eta = np.asarray(hyper.concentration)
    for row in range(Q):
        post = eta[row] + counts[:, row, :]
        mean_log = np.mean(digamma(post) - digamma(post.sum(axis=1, keepdims=True)), axis=0)
        want = dirichlet.fit_dirichlet(a[:, row, :], previous=eta[row], mean_log=mean_log).concentration
        np.testing.assert_allclose(np.asarray(new_exp.concentration[row]), want, rtol=1e-10)
        # and the fixed point holds: psi(eta_j) - psi(sum eta) = E[log a_j]
        got = np.asarray(new_exp.concentration[row])
        np.testing.assert_allclose(digamma(got) - digamma(got.sum()), mean_log, atol=5e-3)
    assert not np.allclose(np.asarray(new_exp.concentration), np.asarray(new_plain.concentration))


def test_rescaling_transform_keeps_the_mean_and_inverts():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(20, 3)) * np.array([0.2, 3.0, 1.0]) + np.array([5.0, -2.0, 0.0])
    t = SequenceTransform(centre=False, scale_floor=1.0)
    xt, off = t.forward(x)
    np.testing.assert_allclose(xt.mean(0), x.mean(0), atol=1e-12)                 # the offset stays
    np.testing.assert_allclose(xt.std(0), x.std(0) / np.maximum(x.std(0), 1.0), rtol=1e-12)
    np.testing.assert_allclose(t.inverse(xt, off), x, rtol=1e-12)
    assert not t.identity and SequenceTransform().identity


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(5)
    base = np.sin(np.arange(30) / 3.0)[:, None] * np.array([1.0, -0.5, 0.8])
    people = rng.normal(0.0, 1.0, size=(4, 3))
    seqs = [base + people[i % 4] + 0.2 * rng.normal(size=(30, 3)) for i in range(8)]
    model = HHMM(num_states=2, max_iter=4, subject_offset=True).fit(seqs, groups=[i % 4 for i in range(8)])
    return model, seqs, people


def test_fit_learns_one_offset_per_take_and_reconstructs_observed_entries_exactly(fitted):
    model, seqs, people = fitted
    off = model.train_offsets
    for i in range(4):
        np.testing.assert_array_equal(off[i], off[i + 4])                           # one take, one offset
    # the takes' offsets follow the people's (up to the shared mean the states carry)
    centred = people - people.mean(0)
    assert np.corrcoef(off[:4].ravel(), centred.ravel())[0, 1] > 0.95
    assert model.offset_cov.shape == (3, 3) and np.all(np.linalg.eigvalsh(model.offset_cov) > 0)
    obs = np.ones((30, 3), bool)
    obs[:15, 1] = False
    x = seqs[1].copy()
    x[~obs] = np.nan
    rec = model.reconstruct(x, obs)
    np.testing.assert_array_equal(rec[obs], seqs[1][obs])
    assert np.all(np.isfinite(rec))
    # the hidden channel follows the person: closer to the truth than the model without its offset
    err = np.sqrt(np.mean((rec[~obs] - seqs[1][~obs]) ** 2))
    plain = model.offset_cov
    try:
        model.offset_cov = 1e-10 * np.eye(3)           # an offset prior that allows no offset
        without = np.sqrt(np.mean((model.reconstruct(x, obs)[~obs] - seqs[1][~obs]) ** 2))
    finally:
        model.offset_cov = plain
    assert err < 0.5 * without


def test_samples_draw_each_person_from_the_offset_prior(fitted):
    model, _, _ = fitted
    s = model.sample(3, 6, 20)
    again = model.sample(3, 6, 20)
    np.testing.assert_array_equal(s.x, again.x)
    part = model.sample(3, 6, 20, sequences=slice(2, 5))
    np.testing.assert_allclose(part.x, s.x[2:5], rtol=1e-12)
    key = np.asarray(model._draw_offsets(__import__("jax").random.PRNGKey(0), 4000, None))
    np.testing.assert_allclose(np.cov(key.T), model.offset_cov, atol=0.15 * np.abs(model.offset_cov).max())


def test_model_file_round_trip_and_a_hostile_offset_covariance(fitted, tmp_path):
    model, seqs, _ = fitted
    path = tmp_path / "m.npz"
    model.save(path)
    back = HHMM.load(path)
    np.testing.assert_array_equal(back.offset_cov, model.offset_cov)
    obs = np.ones((30, 3), bool)
    obs[5:20, 0] = False
    np.testing.assert_allclose(back.reconstruct(seqs[0], obs), model.reconstruct(seqs[0], obs), rtol=1e-12)
    arrays, meta = model.to_file()
    from posehmm.models.io import write_model_file

    for bad, why in ((-np.eye(3), "positive definite"), (np.eye(4), "shape"),
                     (np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]]), "symmetric")):
        write_model_file(tmp_path / "bad.npz", "hhmm-m", {**arrays, "offset_cov": bad}, meta)
        with pytest.raises(ModelFileError, match="offset_cov"):
            HHMM.load(tmp_path / "bad.npz")


def test_the_offset_shifts_only_the_static_columns_of_dynamic_features():
    from posehmm.learn.map_em import shifted

    x = jnp.asarray(np.random.default_rng(0).normal(size=(2, 5, 6)))
    off = jnp.asarray([[1.0, -2.0], [0.5, 3.0]])
    out = np.asarray(shifted(x, off))
    np.testing.assert_array_equal(out[..., 2:], np.asarray(x)[..., 2:])
    np.testing.assert_allclose(out[..., :2], np.asarray(x)[..., :2] - np.asarray(off)[:, None, :], rtol=1e-15)


def test_with_deltas_the_offset_is_the_statics_and_the_features_of_a_shifted_take_are_unchanged():
    """A take shifted by a constant: its deltas are the same (the windows sum to 0), so a subject-level
    model with deltas explains the shift by the offset alone and imputes the shifted take shifted."""
    rng = np.random.default_rng(8)
    base = np.sin(np.arange(30) / 3.0)[:, None] * np.array([1.0, -0.5])
    seqs = [base + rng.normal(0, 0.7, 2) + 0.1 * rng.normal(size=(30, 2)) for _ in range(6)]
    model = HHMM(num_states=2, max_iter=3, subject_offset=True, deltas=2).fit(seqs)
    model.offset_cov = 1e6 * np.eye(2)                 # a flat prior: the offset is free
    obs = np.ones((30, 2), bool)
    obs[:12, 1] = False
    a = model.reconstruct(seqs[0], obs)
    b = model.reconstruct(seqs[0] + np.array([2.0, -1.5]), obs)
    np.testing.assert_allclose(b, a + np.array([2.0, -1.5]), atol=1e-4)


def test_plain_hmm_with_the_subject_level_shares_offsets_per_take_and_is_consistent(tmp_path):
    from posehmm.models import GaussianHMM

    rng = np.random.default_rng(9)
    base = np.sin(np.arange(30) / 3.0)[:, None] * np.array([1.0, -0.5, 0.8])
    people = rng.normal(0.0, 1.0, size=(3, 3))
    seqs = [base + people[i % 3] + 0.2 * rng.normal(size=(30, 3)) for i in range(6)]
    model = GaussianHMM(num_states=2, max_iter=15, subject_offset=True).fit(seqs, groups=[i % 3 for i in range(6)])
    off = model.train_offsets
    np.testing.assert_array_equal(off[:3], off[3:])
    assert np.corrcoef(off[:3].ravel(), (people - people.mean(0)).ravel())[0, 1] > 0.95
    trace = model.info.objective
    assert np.all(np.isfinite(trace)) and trace[-1] > trace[0]
    obs = np.ones((30, 3), bool)
    obs[:15, 2] = False
    rec = model.reconstruct(seqs[1], obs)
    np.testing.assert_array_equal(rec[obs], seqs[1][obs])
    sc = model.score(seqs[:2])
    assert np.all(np.isfinite(sc.log_likelihood))
    np.testing.assert_allclose(model.sample(2, 4, 10, sequences=slice(1, 3)).x, model.sample(2, 4, 10).x[1:3],
                               rtol=1e-12)
    model.save(tmp_path / "h.npz")
    np.testing.assert_array_equal(GaussianHMM.load(tmp_path / "h.npz").reconstruct(seqs[1], obs), rec)


def test_subject_offset_and_centre_are_exclusive():
    with pytest.raises(InvalidValueError, match="subject_offset replaces centre"):
        EBConfig(subject_offset=True, centre=True)


@pytest.fixture(scope="module")
def centred():
    rng = np.random.default_rng(6)
    base = np.sin(np.arange(30) / 3.0)[:, None] * np.array([1.0, -0.5, 0.8])
    seqs = [base * (1 + 0.5 * i % 3) + rng.normal(0, 1, 3) + 0.2 * rng.normal(size=(30, 3)) for i in range(6)]
    return HHMM(num_states=2, max_iter=3, centre=True, scale_floor=0.5).fit(seqs), seqs


def test_the_transform_prior_is_the_maximum_likelihood_gaussian_of_the_training_transforms(centred):
    model, seqs = centred
    prior = model.transform_prior
    means = np.stack([s.mean(0) for s in seqs])
    scales = np.stack([np.maximum(s.std(0), 0.5) for s in seqs])
    np.testing.assert_allclose(prior.mean_mean, means.mean(0), rtol=1e-12)
    np.testing.assert_allclose(prior.mean_var, means.var(0), rtol=1e-10)
    np.testing.assert_allclose(prior.log_scale_mean, np.log(scales).mean(0), rtol=1e-10)
    np.testing.assert_allclose(prior.log_scale_var, np.log(scales).var(0), rtol=1e-10, atol=1e-15)


def test_samples_of_a_transformed_model_are_people_in_the_data_coordinates(centred):
    """x = x' * scale + mean, the person's (mean, scale) drawn from the transform prior; without a prior
    (a file written before it existed) the samples stay in the transformed coordinates."""
    from posehmm.transform import TransformPrior

    model, _ = centred
    learned = model.transform_prior
    try:
        model.transform_prior = None
        base = np.asarray(model.sample(4, 3, 25).x)
        d = base.shape[-1]
        mm = np.array([1.0, -2.0, 0.5])
        model.transform_prior = TransformPrior(mm, np.zeros(d), np.full(d, np.log(2.0)), np.zeros(d))
        np.testing.assert_allclose(model.sample(4, 3, 25).x, 2.0 * base + mm, rtol=1e-12)
        model.transform_prior = TransformPrior(mm, np.full(d, 0.3), np.zeros(d), np.zeros(d))
        rows = 3000
        people = np.asarray(model.sample(5, rows, 4).x)
        model.transform_prior = None
        shift = (people - np.asarray(model.sample(5, rows, 4).x))[:, 0, :]      # scale 1 (the floor 0.5 < 1)
        np.testing.assert_allclose(shift.mean(0), mm, atol=4 * np.sqrt(0.3 / rows))
        np.testing.assert_allclose(shift.var(0), 0.3, rtol=0.1)
        model.transform_prior = learned
        np.testing.assert_allclose(model.sample(7, 4, 10, sequences=slice(1, 3)).x, model.sample(7, 4, 10).x[1:3],
                                   rtol=1e-12)
    finally:
        model.transform_prior = learned


def test_transform_prior_round_trips_and_a_hostile_one_is_refused(centred, tmp_path):
    from posehmm.models.io import write_model_file

    model, _ = centred
    model.save(tmp_path / "c.npz")
    back = HHMM.load(tmp_path / "c.npz")
    np.testing.assert_array_equal(back.transform_prior.to_array(), model.transform_prior.to_array())
    np.testing.assert_allclose(back.sample(1, 2, 12).x, model.sample(1, 2, 12).x, rtol=1e-12)
    arrays, meta = model.to_file()
    bad = model.transform_prior.to_array()
    bad[1, 0] = -1.0
    for arr, m, why in ((bad, meta, "variances >= 0"), (bad[:, :2], meta, "shape"),
                        (model.transform_prior.to_array(), {**meta, "config": {**meta["config"], "centre": False,
                                                                               "scale_floor": 0.0}}, "only for")):
        write_model_file(tmp_path / "bad.npz", "hhmm-m", {**arrays, "transform_prior": arr}, m)
        with pytest.raises(ModelFileError, match=why):
            HHMM.load(tmp_path / "bad.npz")
