"""Discriminators of HHMM-A: the HMM pair (exact gradients vs jax.grad, logits vs the engine,
non-finite samples skipped) and the temporal CNN (gradients, padding invariance, skipping)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from posehmm.hmm import HMMParams, log_likelihood
from posehmm.learn import cnn_discriminator as C
from posehmm.learn import discriminator as Dm

N, T, D, QD = 4, 7, 2, 3


def _numpy_hmm(rng, q, d) -> HMMParams:
    a = rng.dirichlet(np.ones(q), size=q) * 0.5 + 0.5 * np.eye(q)
    return HMMParams(jnp.asarray(rng.dirichlet(np.ones(q) * 3)), jnp.asarray(a),
                     jnp.asarray(rng.normal(0, 1.5, (q, d))), jnp.asarray(rng.uniform(-0.5, 0.3, (q, d))))


@pytest.fixture(scope="module")
def batch():
    """A random HMM pair and ragged real / generated batches (built in NumPy: nothing to compile)."""
    rng = np.random.default_rng(0)
    pair = Dm.HMMPairParams(Dm.hmm_to_logits(_numpy_hmm(rng, QD, D)), Dm.hmm_to_logits(_numpy_hmm(rng, QD, D)))
    lengths_r, lengths_f = np.array([7, 5, 7, 3]), np.array([6, 7, 2, 7])
    mr = np.arange(T)[None] < lengths_r[:, None]
    mf = np.arange(T)[None] < lengths_f[:, None]
    xr = np.where(mr[..., None], rng.normal(size=(N, T, D)), 0.0)
    xf = np.where(mf[..., None], 1.5 * rng.normal(size=(N, T, D)) + 0.3, 0.0)
    return pair, jnp.asarray(xr), jnp.asarray(mr), jnp.asarray(xf), jnp.asarray(mf)


_loss_and_grad = jax.jit(Dm.hmm_pair_loss_and_grad)


def _weighted_loss(pair, xr, mr, xf, mf, weights_fake):
    """-V with the generated half averaged with weights (0 = left out): the jax.grad oracle."""
    logits = jax.vmap(Dm.hmm_pair_logit, in_axes=(None, 0, 0))(pair, jnp.concatenate([xr, xf]),
                                                                 jnp.concatenate([mr, mf]))
    a, b, _, _ = Dm.bce_terms(logits[:N], logits[N:])
    return jnp.mean(a) + jnp.sum(weights_fake * b) / jnp.sum(weights_fake)


_oracle = jax.jit(jax.value_and_grad(_weighted_loss))
_logits = jax.jit(jax.vmap(Dm.hmm_pair_logit, in_axes=(None, 0, 0)))
_per_sample = jax.jit(jax.vmap(Dm.hmm_pair_logit_and_grad, in_axes=(None, 0, 0)))


# The coordinate maps, jitted: one compile each instead of one per eager operation.
_to_hmm = jax.jit(Dm.logits_to_hmm)
_to_logits = jax.jit(Dm.hmm_to_logits)


def test_logit_is_scaled_log_likelihood_ratio(batch):
    pair, xr, mr, _, _ = batch
    pos, neg = _to_hmm(pair.positive), _to_hmm(pair.negative)
    got = np.asarray(_logits(pair, xr, mr))
    xr_np, mr_np = np.asarray(xr), np.asarray(mr)
    for n in range(N):
        t = int(mr_np[n].sum())
        want = (float(log_likelihood(pos, xr_np[n], mr_np[n])) - float(log_likelihood(neg, xr_np[n], mr_np[n]))) / t
        np.testing.assert_allclose(got[n], want, rtol=1e-10, atol=1e-12)
    # Softmax coordinates keep pi and A on the simplex for any logits.
    p = _to_hmm(jax.tree_util.tree_map(lambda a: jnp.asarray(np.asarray(a) * 7.0 - 3.0), pair.positive))
    np.testing.assert_allclose(np.asarray(p.transition_matrix).sum(-1), 1.0, rtol=1e-12)
    assert np.all(np.asarray(p.transition_matrix) > 0)
    back = _to_logits(pos)
    for a, b in zip(_to_hmm(back), pos):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12)


def _np_loss(pair, xr, mr, xf, mf):
    """-V from the logits (the jitted :func:`_logits` on the fixture's shapes) with NumPy's BCE."""
    lr, lf = np.asarray(_logits(pair, xr, mr)), np.asarray(_logits(pair, xf, mf))
    return float(np.mean(np.logaddexp(0.0, -lr)) + np.mean(np.logaddexp(0.0, lf)))


def test_hmm_pair_gradient_matches_central_differences_of_the_loss(batch):
    """The exact gradient of -V (engine Fisher gradients through the sigmoid) against central differences
    of the loss, on entries of phi- and phi+ alike: a wrong sign on either half fails here, in the
    default suite (the autodiff comparison below is slow)."""
    pair, xr, mr, xf, mf = batch
    grads, stats = _loss_and_grad(pair, xr, mr, xf, mf)
    np.testing.assert_allclose(float(stats.loss), _np_loss(pair, xr, mr, xf, mf), rtol=1e-12)
    h = 1e-5
    for side in ("negative", "positive"):
        for field, idx in [("means", (1, 0)), ("log_sigma", (0, 1)), ("transition_logits", (2, 1)),
                           ("initial_logits", (0,))]:
            def bumped(delta, side=side, field=field, idx=idx):
                u = getattr(pair, side)
                u = u._replace(**{field: jnp.asarray(np.asarray(getattr(u, field))).at[idx].add(delta)})
                return _np_loss(pair._replace(**{side: u}), xr, mr, xf, mf)

            fd = (bumped(h) - bumped(-h)) / (2 * h)
            got = float(np.asarray(getattr(getattr(grads, side), field))[idx])
            assert abs(fd) > 1e-4, (side, field)            # a coordinate the loss depends on
            np.testing.assert_allclose(got, fd, rtol=1e-6, atol=1e-9, err_msg=f"{side}.{field}{idx}")


@pytest.mark.slow
def test_hmm_pair_gradient_matches_autodiff(batch):
    pair, xr, mr, xf, mf = batch
    grads, stats = _loss_and_grad(pair, xr, mr, xf, mf)
    loss, want = _oracle(pair, xr, mr, xf, mf, jnp.ones((N,)))
    np.testing.assert_allclose(float(stats.loss), float(loss), rtol=1e-12)
    np.testing.assert_allclose(float(jax.jit(Dm.hmm_pair_loss)(pair, xr, mr, xf, mf)), float(loss), rtol=1e-12)
    for g, w in zip(jax.tree_util.tree_leaves(grads), jax.tree_util.tree_leaves(want)):
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=1e-9, atol=1e-11)
    assert int(stats.num_skipped) == 0
    # Accuracy: fraction of real sequences with logit > 0, of generated with logit < 0.
    lr, lf = _logits(pair, xr, mr), _logits(pair, xf, mf)
    np.testing.assert_allclose(float(stats.accuracy_real), float(np.mean(np.asarray(lr) > 0)))
    np.testing.assert_allclose(float(stats.accuracy_fake), float(np.mean(np.asarray(lf) < 0)))


@pytest.mark.slow
def test_single_sequence_gradient_matches_finite_differences(batch):
    pair, xr, mr, _, _ = batch
    lr, g = _per_sample(pair, xr, mr)
    g = jax.tree_util.tree_map(lambda a: a[1], g)
    logit = jax.jit(Dm.hmm_pair_logit)
    np.testing.assert_allclose(float(logit(pair, xr[1], mr[1])), float(lr[1]), rtol=1e-12)
    h = 1e-6
    for path in [("positive", "means", (1, 0)), ("negative", "transition_logits", (2, 1)),
                 ("positive", "initial_logits", (0,)), ("negative", "log_sigma", (0, 1))]:
        side, field, idx = path

        def bumped(delta):
            u = getattr(pair, side)
            u = u._replace(**{field: getattr(u, field).at[idx].add(delta)})
            return float(logit(pair._replace(**{side: u}), xr[1], mr[1]))

        fd = (bumped(h) - bumped(-h)) / (2 * h)
        got = float(getattr(getattr(g, side), field)[idx])
        np.testing.assert_allclose(got, fd, rtol=1e-6, atol=1e-8)


@pytest.mark.slow
def test_hmm_pair_nonfinite_sample_is_skipped(batch):
    pair, xr, mr, xf, mf = batch
    bad = np.array(xf)
    bad[2, 0, 1] = np.nan
    grads, stats = _loss_and_grad(pair, xr, mr, bad, mf)
    # Want: the loss with the NaN sequence left out of the generated mean (clean data there).
    _, want = _oracle(pair, xr, mr, xf, mf, np.array([1.0, 1.0, 0.0, 1.0]))
    assert int(stats.num_skipped) == 1
    for g, w in zip(jax.tree_util.tree_leaves(grads), jax.tree_util.tree_leaves(want)):
        assert np.all(np.isfinite(np.asarray(g)))
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=1e-10, atol=1e-12)


@pytest.mark.slow
def test_init_hmm_pair_fits_real_data():
    rng = np.random.default_rng(0)
    # (24, 16, 1) with 2 states: the shapes of the synthetic training tests (one EM compile).
    x = np.concatenate([rng.normal(-2, 0.3, (24, 8, 1)), rng.normal(2, 0.3, (24, 8, 1))], axis=1)
    m = np.ones((24, 16), bool)
    pair = Dm.init_hmm_pair((x, m), (x + 1.0, m), 2, seed=0, em_iters=5)
    mu = np.sort(np.asarray(pair.positive.means)[:, 0])
    np.testing.assert_allclose(mu, [-2.0, 2.0], atol=0.1)
    mu_neg = np.sort(np.asarray(pair.negative.means)[:, 0])
    np.testing.assert_allclose(mu_neg, [-1.0, 3.0], atol=0.1)
    copy = Dm.init_hmm_pair((x, m), (x, m), 2, seed=0, em_iters=5, negative="copy")
    for a, b in zip(copy.positive, copy.negative):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


# ---------------------------------------------------------------------------------------------
# CNN


@pytest.fixture(scope="module")
def cnn():
    """A small CNN with NumPy-drawn weights (shapes from ``eqx.filter_eval_shape``: nothing to compile)."""
    import equinox as eqx

    rng = np.random.default_rng(3)
    shapes = eqx.filter_eval_shape(lambda k: C.TemporalCNN(D, key=k, hidden=8, kernel_size=3, dtype=jnp.float64),
                                   jax.random.PRNGKey(0))
    return jax.tree_util.tree_map(lambda s: jnp.asarray(0.4 * rng.normal(size=s.shape)), shapes)


_cnn_loss_and_grad = jax.jit(C.cnn_loss_and_grad)


def _cnn_weighted_loss(model, xr, mr, xf, mf, weights_fake):
    lr = jax.vmap(model)(xr, mr)
    lf = jax.vmap(model)(xf, mf)
    return jnp.mean(jax.nn.softplus(-lr)) + jnp.sum(weights_fake * jax.nn.softplus(lf)) / jnp.sum(weights_fake)


_cnn_oracle = jax.jit(jax.value_and_grad(_cnn_weighted_loss))


@pytest.mark.slow
def test_cnn_gradient_matches_autodiff_and_skips_nonfinite(batch, cnn):
    _, xr, mr, xf, mf = batch
    grads, stats = _cnn_loss_and_grad(cnn, xr, mr, xf, mf)
    loss, want = _cnn_oracle(cnn, xr, mr, xf, mf, jnp.ones((N,)))
    np.testing.assert_allclose(float(stats.loss), float(loss), rtol=1e-12)
    np.testing.assert_allclose(float(C.cnn_loss(cnn, xr, mr, xf, mf)), float(loss), rtol=1e-12)
    for g, w in zip(jax.tree_util.tree_leaves(grads), jax.tree_util.tree_leaves(want)):
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=1e-10, atol=1e-12)
    # A NaN frame in one generated sequence: same as the loss over the other sequences only.
    bad = np.array(xf)
    bad[1, 3, 0] = np.nan
    grads, stats = _cnn_loss_and_grad(cnn, xr, mr, bad, mf)
    _, want = _cnn_oracle(cnn, xr, mr, xf, mf, np.array([1.0, 0.0, 1.0, 1.0]))
    assert int(stats.num_skipped) == 1
    for g, w in zip(jax.tree_util.tree_leaves(grads), jax.tree_util.tree_leaves(want)):
        assert np.all(np.isfinite(np.asarray(g)))
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=1e-10, atol=1e-12)


def test_cnn_logit_ignores_padding(batch, cnn):
    _, xr, mr, _, _ = batch
    # Junk in the padded frames changes nothing; padding equals the implicit zero border.
    junk = np.where(np.asarray(mr)[..., None], np.asarray(xr), 5.0)
    cnn_logits = jax.jit(jax.vmap(cnn))                       # one compiled program for both calls
    logits = np.asarray(cnn_logits(np.concatenate([xr, junk]), np.concatenate([mr, mr])))
    np.testing.assert_allclose(logits[N:], logits[:N], rtol=1e-12)
    full = np.ones((N, T), bool)
    assert not np.allclose(np.asarray(cnn_logits(np.concatenate([xr, junk]), np.concatenate([full, full])))[N:],
                           logits[:N])
