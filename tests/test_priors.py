"""Dirichlet and Gaussian priors: densities vs SciPy, closed-form updates vs direct maximisation,
Minka's fixed point vs numerical maximisation of the Dirichlet likelihood, safeguards."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import optimize, special, stats

from posehmm.errors import InvalidValueError, ShapeError
from posehmm.priors import dirichlet, gaussian

# The JAX densities and updates, jitted: one compile per function and shape instead of one per eager
# operation (they run inside jit in the library too).
_dir_log_density = jax.jit(dirichlet.log_density)
_dir_posterior_mean = jax.jit(dirichlet.posterior_mean)
_dir_posterior_mode = jax.jit(dirichlet.posterior_mode)
_gauss_log_density = jax.jit(gaussian.log_density)
_gauss_conjugate_update = jax.jit(gaussian.conjugate_update)


def test_dirichlet_log_density_matches_scipy():
    rng = np.random.default_rng(0)
    eta = np.array([0.5, 2.0, 7.0])
    p = rng.dirichlet(eta, size=5)
    got = np.asarray(_dir_log_density(jnp.asarray(p), jnp.asarray(eta)))
    want = [stats.dirichlet.logpdf(pi, eta) for pi in p]
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)
    # batched concentrations broadcast row-wise (one Dirichlet per state)
    eta2 = np.array([[1.0, 2.0, 3.0], [4.0, 0.7, 1.0]])
    p2 = rng.dirichlet([1, 1, 1], size=2)
    got2 = np.asarray(_dir_log_density(jnp.asarray(p2), jnp.asarray(eta2)))
    np.testing.assert_allclose(got2, [stats.dirichlet.logpdf(p2[i], eta2[i]) for i in range(2)], rtol=1e-10)


def test_dirichlet_log_density_boundary():
    # eta = 1 on a zero entry is a uniform factor (finite); eta > 1 there has density 0.
    v = _dir_log_density(jnp.array([0.0, 0.4, 0.6]), jnp.array([1.0, 2.0, 3.0]))
    np.testing.assert_allclose(float(v), stats.dirichlet.logpdf([1e-300, 0.4, 0.6 - 1e-300], [1.0, 2.0, 3.0]),
                               rtol=1e-10)
    assert float(_dir_log_density(jnp.array([0.0, 0.4, 0.6]), jnp.array([2.0, 2.0, 3.0]))) == -np.inf


def test_posterior_mean_and_mode_are_the_maximisers():
    counts = np.array([3.0, 0.0, 7.5])
    eta = np.array([2.0, 1.5, 3.0])
    mean = np.asarray(_dir_posterior_mean(jnp.asarray(counts), jnp.asarray(eta)))
    mode = np.asarray(_dir_posterior_mode(jnp.asarray(counts), jnp.asarray(eta)))
    np.testing.assert_allclose(mean, (counts + eta) / (counts + eta).sum(), rtol=1e-12)

    def argmax(weights):  # maximise sum_j w_j log p_j on the simplex numerically (softmax parameters)
        f = lambda z: -np.dot(weights, z - special.logsumexp(z))
        z = optimize.minimize(f, np.zeros(3), method="BFGS", options={"gtol": 1e-12}).x
        return np.exp(z - special.logsumexp(z))

    # mode maximises counts.log p + log Dir(p; eta); the mean does so for Dir(eta + 1)
    np.testing.assert_allclose(mode, argmax(counts + eta - 1), atol=1e-6)
    np.testing.assert_allclose(mean, argmax(counts + eta), atol=1e-6)


def test_posterior_mode_clips_below_one():
    mode = np.asarray(_dir_posterior_mode(jnp.array([0.0, 4.0, 1.0]), jnp.array([0.5, 1.0, 1.0])))
    np.testing.assert_allclose(mode, [0.0, 0.8, 0.2], rtol=1e-12)


def test_inverse_digamma_round_trip():
    x = np.array([1e-4, 1e-2, 0.3, 1.0, 2.5, 30.0, 1e4, 1e7])
    np.testing.assert_allclose(dirichlet.inverse_digamma(special.digamma(x)), x, rtol=1e-10)


@pytest.mark.parametrize("eta_true", [[5.0, 1.0, 0.5, 2.0], [40.0, 3.0, 3.0]])
def test_minka_agrees_with_numerical_maximisation(eta_true):
    rng = np.random.default_rng(1)
    p = rng.dirichlet(eta_true, size=300)
    tight = dirichlet.fit_dirichlet(p, max_iter=2000, tol=1e-12)
    assert tight.converged and not tight.skipped
    nll = lambda log_eta: -dirichlet.log_likelihood_np(p, np.exp(log_eta))
    direct = optimize.minimize(nll, np.zeros(len(eta_true)), method="BFGS", options={"gtol": 1e-9})
    np.testing.assert_allclose(tight.concentration, np.exp(direct.x), rtol=1e-5)
    # Default settings (relative change < 1e-3, <= 30 iterations): likelihood within 1e-4 relative of the optimum.
    default = dirichlet.fit_dirichlet(p)
    assert default.num_iterations <= 30
    assert abs(nll(np.log(default.concentration)) - direct.fun) <= 1e-4 * abs(direct.fun)
    # ...and the fixed point must beat its own moment-matching start.
    assert -nll(np.log(default.concentration)) >= dirichlet.log_likelihood_np(p, dirichlet.moment_match(p)) - 1e-9


def test_moment_match_recovers_large_sample():
    rng = np.random.default_rng(2)
    eta = np.array([6.0, 2.0, 2.0])
    got = dirichlet.moment_match(rng.dirichlet(eta, size=20000))
    np.testing.assert_allclose(got, eta, rtol=0.05)


def test_fit_dirichlet_safeguards():
    # zeros are replaced by eps (mass from the largest entry): finite result, no warnings
    rng = np.random.default_rng(3)
    p = rng.dirichlet([3.0, 1.0, 1.0], size=50)
    p[:5, 1] = 0.0
    p /= p.sum(axis=1, keepdims=True)
    fit = dirichlet.fit_dirichlet(p)
    assert np.all(np.isfinite(fit.concentration)) and np.all(fit.concentration > 0)
    # identical rows: skipped, precision kept from `previous`, mean moved to the rows
    same = np.tile([0.7, 0.2, 0.1], (10, 1))
    fit = dirichlet.fit_dirichlet(same, previous=np.array([5.0, 3.0, 2.0]))
    assert fit.skipped and fit.num_iterations == 0
    np.testing.assert_allclose(fit.concentration, 10.0 * np.array([0.7, 0.2, 0.1]), rtol=1e-9)
    # a single vector carries no spread information either
    assert dirichlet.fit_dirichlet(same[:1]).skipped
    # precision cap
    nearly = rng.dirichlet([1e5, 1e5, 1e5], size=20)
    assert dirichlet.fit_dirichlet(nearly, min_std=0.0, max_precision=1e3).concentration.sum() <= 1e3 * (1 + 1e-12)


def test_fit_dirichlet_bad_input():
    with pytest.raises(ShapeError):
        dirichlet.fit_dirichlet(np.ones(3) / 3)
    with pytest.raises(InvalidValueError, match="sum to 1"):
        dirichlet.fit_dirichlet(np.ones((4, 3)))
    with pytest.raises(InvalidValueError, match="finite"):
        dirichlet.fit_dirichlet(np.array([[np.nan, 0.5, 0.5]] * 3))


def test_gaussian_log_density_matches_scipy():
    rng = np.random.default_rng(4)
    mu0, log_s = rng.normal(size=(3, 2)), rng.normal(size=(3, 2)) * 0.3
    means = rng.normal(size=(5, 3, 2))
    got = np.asarray(_gauss_log_density(jnp.asarray(means), jnp.asarray(mu0), jnp.asarray(log_s)))
    want = stats.norm.logpdf(means, mu0, np.exp(log_s)).sum(axis=(1, 2))
    np.testing.assert_allclose(got, want, rtol=1e-10)


def test_conjugate_update_is_the_posterior_maximiser():
    rng = np.random.default_rng(5)
    q, d, t = 2, 3, 30
    x = rng.normal(size=(t, d)) * 2 + 100.0                    # a large offset: centring must not matter
    gamma = rng.dirichlet([1.0, 1.0], size=t)                  # (T, Q) responsibilities
    o = rng.random((t, d)) > 0.3                               # missing entries
    mu0, log_s0, log_sig = rng.normal(size=(q, d)) + 100, rng.normal(size=(q, d)) * 0.2, rng.normal(size=(q, d)) * 0.2
    centre = x.mean(axis=0)
    occ = gamma.T @ o
    sx = gamma.T @ ((x - centre) * o)
    got = np.asarray(_gauss_conjugate_update(occ, sx, mu0, log_s0, log_sig, centre))
    got0 = np.asarray(_gauss_conjugate_update(gamma.T @ o, gamma.T @ (x * o), mu0, log_s0, log_sig))
    np.testing.assert_allclose(got, got0, rtol=1e-12)

    def neg_post(flat):  # -(E[log p(X | Z, mu)] + log N(mu; mu0, s0^2)) with the responsibilities fixed
        mu = flat.reshape(q, d)
        ll = sum((gamma[:, k:k + 1] * o * stats.norm.logpdf(x, mu[k], np.exp(log_sig[k]))).sum() for k in range(q))
        return -(ll + stats.norm.logpdf(mu, mu0, np.exp(log_s0)).sum())

    direct = optimize.minimize(neg_post, mu0.ravel(), method="BFGS", options={"gtol": 1e-10}).x
    np.testing.assert_allclose(got, direct.reshape(q, d), atol=1e-5)


def test_gaussian_moment_match():
    rng = np.random.default_rng(6)
    means = rng.normal(size=(7, 3, 2))
    mu0, var = gaussian.moment_match(means, min_variance=1e-3)
    np.testing.assert_allclose(mu0, means.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(var, means.var(axis=0) + 1e-3, rtol=1e-12)
    # one sequence: zero spread, the floor keeps it positive
    _, var1 = gaussian.moment_match(means[:1], min_variance=1e-4)
    np.testing.assert_allclose(var1, 1e-4)
    tmu, tvar = gaussian.moment_match_tied(means[0], min_variance=0.0 + 1e-9)
    np.testing.assert_allclose(tmu, np.tile(means[0].mean(axis=0), (3, 1)), rtol=1e-12)
    np.testing.assert_allclose(tvar, np.tile(means[0].var(axis=0) + 1e-9, (3, 1)), rtol=1e-12)
    with pytest.raises(ShapeError):
        gaussian.moment_match(means[0])
    with pytest.raises(InvalidValueError):
        gaussian.moment_match(np.full((2, 1, 1), np.inf))
