"""HHMM-A: generator sampling and scores, unbiasedness of the generator-gradient estimators against an
exact oracle, and the training loop (resume, non-finite samples, synthetic truth, real data)."""

from __future__ import annotations

import itertools
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.scipy.special import gammaln
from scipy.optimize import linear_sum_assignment
from scipy.special import digamma

from posehmm.errors import InvalidValueError, ShapeError
from posehmm.learn import adversarial as adv
from posehmm.learn import generator as G
from posehmm.params import HHMMHyper

# Two-sided z-test threshold for Monte Carlo checks: P(|z| > 5.5) = 3.8e-8 per component, ~1e-6
# over every component tested in this file.
Z_MAX = 5.5
T_TINY = 4                      # frames of the tiny model (Q = 2, D = 1)
R_MC, B_MC = 512, 64            # Monte Carlo: R batches of B generated sequences
N_MANY = R_MC * B_MC            # draws for moment checks (the one compiled sampler shape)
PHASE = jnp.array([0.3, -0.5, 1.1, 0.2])


def _tiny_hyper(dtype=jnp.float64) -> HHMMHyper:
    """Q = 2, D = 1 HHMM with well-separated, asymmetric hyperparameters."""
    return HHMMHyper(
        initial_probs=jnp.array([0.35, 0.65], dtype),
        log_sigma=jnp.log(jnp.array([[0.6], [0.9]], dtype)),
        concentration=jnp.array([[3.0, 1.5], [2.0, 4.0]], dtype),
        prior_means=jnp.array([[-0.7], [0.9]], dtype),
        prior_log_scale=jnp.log(jnp.array([[0.5], [0.3]], dtype)),
    )


# ---------------------------------------------------------------------------------------------
# Sampler and closed-form scores


@pytest.mark.slow
def test_sampler_moments_match_the_prior():
    hyper = _tiny_hyper()._replace(concentration=jnp.array([[0.4, 1.5], [2.0, 30.0]]))
    gen = G.to_unconstrained(hyper)
    n = N_MANY
    out = G.sample_batch(jax.random.PRNGKey(3), gen, n, T_TINY)
    eta = np.asarray(hyper.concentration)
    log_a = np.asarray(out.log_transition)
    a = np.exp(log_a)
    assert np.all(np.isfinite(log_a)) and np.allclose(a.sum(-1), 1.0, atol=1e-12)
    # E[A] = eta / sum(eta), Var[A_qj] = m(1 - m) / (s + 1), E[log A] = psi(eta) - psi(sum eta).
    s = eta.sum(-1, keepdims=True)
    m = eta / s
    se = np.sqrt(m * (1 - m) / (s + 1) / n)
    assert np.all(np.abs(a.mean(0) - m) < Z_MAX * se)
    e_log = digamma(eta) - digamma(s)
    se_log = log_a.std(0) / np.sqrt(n)
    assert np.all(np.abs(log_a.mean(0) - e_log) < Z_MAX * se_log)
    mu = np.asarray(out.means)
    s0 = np.exp(np.asarray(hyper.prior_log_scale))
    assert np.all(np.abs(mu.mean(0) - np.asarray(hyper.prior_means)) < Z_MAX * s0 / np.sqrt(n))
    np.testing.assert_allclose(mu, np.asarray(hyper.prior_means) + s0 * np.asarray(out.mean_noise), rtol=1e-12)
    # First state ~ pi; second state | first ~ row of A (integrated over the Dirichlet: its mean).
    z = np.asarray(out.states)
    pi = np.asarray(hyper.initial_probs)
    assert abs(np.mean(z[:, 0] == 1) - pi[1]) < Z_MAX * np.sqrt(pi[0] * pi[1] / n)
    for q in range(2):
        rows = z[:, 0] == q
        p = m[q, 1]
        assert abs(np.mean(z[rows, 1] == 1) - p) < Z_MAX * np.sqrt(p * (1 - p) / rows.sum())
    # Frames: x - mu_z is N(0, sigma_z^2).
    resid = np.asarray(out.x)[..., 0] - np.take_along_axis(mu[..., 0], z, axis=1)
    sig = np.exp(np.asarray(hyper.log_sigma))[z, 0]
    std = resid / sig
    assert abs(std.mean()) < Z_MAX / np.sqrt(std.size) and abs(std.var() - 1) < Z_MAX * np.sqrt(2 / std.size)


@pytest.mark.slow
def test_unconstrained_round_trip_and_sample_hhmm_shapes():
    hyper = _tiny_hyper()
    back = G.to_hyper(G.to_unconstrained(hyper))
    for a, b in zip(hyper, back):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-12)
    theta, states, x = G.sample_hhmm(jax.random.PRNGKey(0), hyper, N_MANY, T_TINY)
    assert theta.transition_matrix.shape == (N_MANY, 2, 2) and theta.means.shape == (N_MANY, 2, 1)
    assert states.shape == (N_MANY, T_TINY) and states.dtype == jnp.int32 and x.shape == (N_MANY, T_TINY, 1)
    with pytest.raises(InvalidValueError, match="num_timesteps"):
        G.sample_hhmm(jax.random.PRNGKey(0), hyper, 3, 0)


def test_prior_scores_match_autodiff():
    gen = G.to_unconstrained(_tiny_hyper())
    out = G.sample_batch(jax.random.PRNGKey(1), gen, N_MANY, T_TINY)
    want = jax.jit(jax.vmap(jax.grad(G.log_prior), in_axes=(None, 0, 0)))(gen, out.log_transition, out.means)
    got = jax.jit(jax.vmap(G.prior_score, in_axes=(None, 0, 0)))(gen, out.log_transition, out.means)
    for w, g in zip(want, got):
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=1e-10, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# Exact oracle: E[L] by enumeration over state paths and quadrature over theta



def _loss(x):
    """A nonlinear loss of one sequence ``(T, 1)`` whose conditional mean given (z, mu) is closed-form."""
    v = x[:, 0]
    return jnp.sum(jnp.sin(v + PHASE)) + 2.0 * jnp.prod(jnp.cos(v))


@partial(jax.jit, static_argnames="num_nodes")
def _expected_loss(gen: G.GeneratorParams, num_nodes: int = 40) -> jax.Array:
    """E[L(X)] exactly: sum over the 2^T state paths of
    pi_{z1} E_Dir[prod A_{z_t z_t+1}] E_mu[E[L | z, mu]], with the Dirichlet moments in closed form,
    the Gaussian expectations of sin/cos in closed form and Gauss-Hermite quadrature over mu."""
    pi = jax.nn.softmax(gen.initial_logits)
    eta = jnp.exp(gen.log_concentration)
    sig2 = jnp.exp(2.0 * gen.log_sigma[:, 0])
    damp = jnp.exp(-0.5 * sig2)                                   # E[cos(s eps)] = exp(-s^2/2)
    nodes, weights = np.polynomial.hermite_e.hermegauss(num_nodes)
    weights = weights / weights.sum()
    e1, e2 = np.meshgrid(nodes, nodes, indexing="ij")
    w = jnp.asarray((weights[:, None] * weights[None, :]).ravel())
    eps = jnp.asarray(np.stack([e1.ravel(), e2.ravel()], axis=1))   # (K^2, Q)
    mu = gen.prior_means[:, 0] + jnp.exp(gen.prior_log_scale[:, 0]) * eps
    paths = np.array(list(itertools.product(range(2), repeat=T_TINY)))          # (2^T, T)
    counts = np.zeros((len(paths), 2, 2))
    for p, z in enumerate(paths):
        np.add.at(counts[p], (z[:-1], z[1:]), 1.0)
    c = jnp.asarray(counts)
    row = eta.sum(-1)
    log_moment = jnp.sum(gammaln(row) - gammaln(row + c.sum(-1)), axis=-1) \
        + jnp.sum(gammaln(eta + c) - gammaln(eta), axis=(-2, -1))                  # E_Dir[prod A]
    weight = pi[paths[:, 0]] * jnp.exp(log_moment)                                  # (2^T,)
    m_t = mu[:, paths]                                                              # (K^2, 2^T, T)
    d_t = damp[paths]                                                               # (2^T, T)
    h = jnp.sum(jnp.sin(m_t + PHASE) * d_t, axis=-1) + 2.0 * jnp.prod(jnp.cos(m_t) * d_t, axis=-1)
    return jnp.sum(weight * (w @ h))


_all_gradients = jax.jit(partial(adv.generator_gradients, estimators=adv.ESTIMATORS))
_losses = jax.jit(jax.vmap(jax.value_and_grad(_loss)))


def _mc_gradients(key, gen):
    """Batch-mean gradients of all three estimators on the same ``R_MC`` batches of ``B_MC`` sequences
    (one draw of ``N_MANY`` sequences; one compiled gradient function, called per batch)."""
    batch = G.sample_batch(key, gen, N_MANY, T_TINY)
    losses, gx = _losses(batch.x)
    # Sliced and stacked in NumPy: JAX would compile a slice per leaf shape and a 512-operand stack.
    batch, losses, gx = jax.tree_util.tree_map(np.asarray, (batch, losses, gx))
    mask = jnp.ones((B_MC, T_TINY), bool)
    valid = jnp.ones((B_MC,), bool)
    out = {e: [] for e in adv.ESTIMATORS}
    for r in range(R_MC):
        sl = slice(r * B_MC, (r + 1) * B_MC)
        res = _all_gradients(gen, jax.tree_util.tree_map(lambda a: a[sl], batch), mask, losses[sl], gx[sl],
                             valid=valid)
        for e in adv.ESTIMATORS:
            out[e].append(jax.device_get(res[e][0]))
    return {e: jax.tree_util.tree_map(lambda *a: np.stack(a), *out[e]) for e in adv.ESTIMATORS}


@pytest.fixture(scope="module")
def mc_gradients():
    gen = G.to_unconstrained(_tiny_hyper())
    value, exact = jax.jit(jax.value_and_grad(_expected_loss))(gen)
    return gen, (value, exact), _mc_gradients(jax.random.PRNGKey(7), gen)


@pytest.mark.slow
def test_oracle_matches_finite_differences_and_brute_force_mc(mc_gradients):
    gen, (value, exact), _ = mc_gradients
    # The quadrature has converged (24 vs 40 nodes) and agrees with plain Monte Carlo of L.
    value24 = partial(_expected_loss, num_nodes=24)
    assert abs(float(value24(gen) - value)) < 1e-12
    batch = G.sample_batch(jax.random.PRNGKey(11), gen, N_MANY, T_TINY)
    vals = np.asarray(_losses(batch.x)[0])
    assert abs(vals.mean() - float(value)) < Z_MAX * vals.std() / np.sqrt(vals.size)
    # jax.grad of the oracle equals central differences.
    h = 1e-5
    for field, idx in (("prior_means", (0, 0)), ("log_concentration", (1, 0)), ("log_sigma", (1, 0)),
                       ("initial_logits", (0,)), ("prior_log_scale", (0, 0))):
        def at(delta):
            moved = np.array(getattr(gen, field))
            moved[idx] += delta
            return float(value24(gen._replace(**{field: moved})))

        fd = (at(h) - at(-h)) / (2 * h)
        np.testing.assert_allclose(float(getattr(exact, field)[idx]), fd, rtol=1e-6, atol=1e-9)


@pytest.mark.slow
@pytest.mark.parametrize("estimator", adv.ESTIMATORS)
def test_generator_gradient_is_unbiased(mc_gradients, estimator):
    gen, (_, exact), grads = mc_gradients
    g = grads[estimator]
    powered = 0
    for name in G.GeneratorParams._fields:
        draws = np.asarray(getattr(g, name))                     # (R, ...) batch means
        mean = draws.mean(0)
        se = draws.std(0, ddof=1) / np.sqrt(draws.shape[0])
        want = np.asarray(getattr(exact, name))
        z = (mean - want) / se
        assert np.all(np.abs(z) < Z_MAX), f"{estimator}/{name}: mean {mean} vs exact {want} (z = {z})"
        powered += int(np.sum(np.abs(want) > 10 * se))
    # The test has power: most gradient entries are far from 0 relative to the Monte Carlo error.
    assert powered >= 8


@pytest.mark.slow
def test_reparameterised_estimators_have_lower_variance(mc_gradients):
    # On this model (s0 comparable to sigma); not a general law: with a tight prior (small s0) the
    # prior score beats the likelihood score and "reparam" is the noisier one (bench_adversarial.py).
    _, _, grads = mc_gradients
    var = {e: {n: float(np.mean(np.var(np.asarray(getattr(grads[e], n)), axis=0))) for n in ("prior_means",
                                                                                         "prior_log_scale")}
           for e in adv.ESTIMATORS}
    for name in ("prior_means", "prior_log_scale"):
        assert var["reparam"][name] < var["score"][name]
        assert var["pathwise"][name] < var["reparam"][name]


def _set(a, *updates):
    """A NumPy copy of ``a`` with ``a[idx] = value`` for every ``(idx, value)`` (no eager scatter compiles)."""
    a = np.array(a)
    for idx, value in updates:
        a[idx] = value
    return a


@pytest.mark.slow
def test_nonfinite_sample_is_skipped_not_poisoning():
    gen = G.to_unconstrained(_tiny_hyper())
    full = G.sample_batch(jax.random.PRNGKey(5), gen, N_MANY, T_TINY)
    batch = jax.tree_util.tree_map(lambda a: np.asarray(a)[:B_MC], full)      # the compiled Monte Carlo shapes
    mask = jnp.ones((B_MC, T_TINY), bool)
    losses, gx = (np.asarray(a)[:B_MC] for a in _losses(full.x))
    # A NaN loss in sample 3 (every estimator) and an infinite frame gradient in sample 2 (pathwise).
    everything = jnp.ones((B_MC,), bool)
    bad = _all_gradients(gen, batch, mask, _set(losses, (3, np.nan)), _set(gx, ((2, 1, 0), np.inf)), valid=everything)
    # The same batch told explicitly which samples to use, with garbage in the unused ones: the
    # left-out samples have no influence at all (not on the mean, not on the others' baselines).
    junk_losses, junk_gx = _set(losses, (3, 1e3), (2, -7.0)), _set(gx, (2, 5.0), (3, -3.0))
    use_3 = _set(np.ones((B_MC,), bool), (3, False))
    use_23 = _set(use_3, (2, False))
    for estimator, use in (("score", use_3), ("reparam", use_3), ("pathwise", use_23)):
        got, valid = bad[estimator]
        assert np.asarray(valid).tolist() == np.asarray(use).tolist()
        if estimator != "pathwise":
            junk_losses_e, junk_gx_e = _set(losses, (3, 1e3)), gx
        else:
            junk_losses_e, junk_gx_e = junk_losses, junk_gx
        want, _ = _all_gradients(gen, batch, mask, junk_losses_e, junk_gx_e, valid=use)[estimator]
        clean, _ = _all_gradients(gen, batch, mask, losses, gx, valid=use)[estimator]
        for a, b, c in zip(got, want, clean):
            assert np.all(np.isfinite(np.asarray(a)))
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(np.asarray(a), np.asarray(c), rtol=1e-12, atol=1e-14)
    # The mean is over the used samples only: with dL/dx = 1 the pathwise mu0 gradient is the
    # average number of frames spent in each state over the used sequences.
    ones = np.ones_like(gx)
    got, _ = _all_gradients(gen, batch, mask, losses, ones, valid=use_23)["pathwise"]
    z = np.asarray(batch.states)[np.asarray(use_23)]
    want = np.stack([(z == q).sum(1) for q in range(2)], 1).mean(0)
    np.testing.assert_allclose(np.asarray(got.prior_means)[:, 0], want, rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# Training loop

N_SYN, T_SYN = 24, 16


@pytest.fixture(scope="module")
def synthetic():
    truth = HHMMHyper(jnp.array([0.5, 0.5]), jnp.log(jnp.full((2, 1), 0.5)), jnp.array([[8.0, 2.0], [2.0, 8.0]]),
                      jnp.array([[-2.0], [2.0]]), jnp.log(jnp.full((2, 1), 0.3)))
    _, _, x = G.sample_hhmm(jax.random.PRNGKey(1), truth, N_SYN, T_SYN)
    # Ragged lengths: the last few sequences are shorter.
    x = np.asarray(x)
    seqs = [x[n][: T_SYN - (n % 3)] for n in range(N_SYN)]
    start = truth._replace(prior_means=jnp.array([[-1.0], [3.0]]))
    return truth, seqs, start


def _distance(hyper, truth) -> float:
    a, b = np.asarray(hyper.prior_means)[:, 0], np.asarray(truth.prior_means)[:, 0]
    cost = (a[:, None] - b[None]) ** 2
    r, c = linear_sum_assignment(cost)
    return float(np.sqrt(cost[r, c].sum()))


FAST = dict(batch_size=8, discriminator_states=2, em_iters=5)


@pytest.mark.slow
def test_resume_equals_uninterrupted_run(synthetic, tmp_path):
    _, seqs, start = synthetic
    full, info_full = adv.fit_adversarial(seqs, start, seed=4, epochs=4, **FAST)
    cache = adv.step._cache_size()
    part, info_part = adv.fit_adversarial(seqs, start, seed=4, epochs=2, checkpoint_dir=tmp_path, **FAST)
    assert adv.step._cache_size() == cache      # the same shapes compile nothing new
    assert info_part.num_epochs == 2
    resumed, info_res = adv.fit_adversarial(seqs, start, seed=4, epochs=4, checkpoint_dir=tmp_path, resume=True,
                                            **FAST)
    assert info_res.resumed_from == 2 and info_res.num_epochs == 4
    for a, b in zip(resumed, full):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for name in ("d_loss", "g_loss", "d_accuracy_real", "d_accuracy_fake", "d_skipped", "g_skipped"):
        np.testing.assert_array_equal(getattr(info_res, name), getattr(info_full, name))
    for a, b in zip(jax.tree_util.tree_leaves(info_res.discriminator), jax.tree_util.tree_leaves(info_full.discriminator)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # Same seed, same run; another seed, another run.
    other, _ = adv.fit_adversarial(seqs, start, seed=5, epochs=1, **FAST)
    assert not np.array_equal(np.asarray(other.prior_means), np.asarray(full.prior_means))
    # A checkpoint from another configuration is refused.
    with pytest.raises(InvalidValueError, match="cannot resume"):
        adv.fit_adversarial(seqs, start, seed=4, epochs=4, checkpoint_dir=tmp_path, resume=True,
                            **{**FAST, "learning_rate": 0.01})


def _train_and_check(synthetic, epochs, min_gain):
    truth, seqs, start = synthetic
    history = []
    hyper, info = adv.fit_adversarial(seqs, start, seed=0, epochs=epochs, callback=lambda e, r: history.append(r),
                                      **FAST)
    assert [r["epoch"] for r in history] == list(range(1, epochs + 1))
    d0, d1 = _distance(start, truth), _distance(hyper, truth)
    assert d1 < d0 - min_gain, (d0, d1)
    acc = (info.d_accuracy_real + info.d_accuracy_fake) / 2
    # D separates the perturbed generator at first and is near chance at the end.
    assert acc[:2].mean() > 0.75
    assert abs(acc[-3:].mean() - 0.5) < 0.15, acc
    assert info.d_skipped.sum() == 0 and info.g_skipped.sum() == 0
    return hyper, info


@pytest.mark.slow
def test_synthetic_truth_is_approached(synthetic):
    # 60 epochs of 3 steps: fast once the step is compiled (shared with the resume test).
    hyper, _ = _train_and_check(synthetic, epochs=60, min_gain=1.0)
    assert _distance(hyper, synthetic[0]) < 0.4


@pytest.mark.slow
def test_cnn_discriminator_short_run(synthetic):
    _, seqs, start = synthetic
    hyper, info = adv.fit_adversarial(seqs, start, seed=0, epochs=2, discriminator="cnn", **FAST)
    assert info.num_epochs == 2 and np.all(np.isfinite(info.d_loss)) and np.all(np.isfinite(info.g_loss))
    assert all(np.all(np.isfinite(np.asarray(a))) for a in hyper)
    _, _, x = G.sample_hhmm(jax.random.PRNGKey(0), hyper, 4, 10)
    assert np.all(np.isfinite(np.asarray(x)))


def test_bad_inputs_raise_named_errors(synthetic):
    _, seqs, start = synthetic
    bad = [s.copy() for s in seqs]
    bad[3][2, 0] = np.nan
    with pytest.raises(InvalidValueError, match=r"sequences\[3\]"):
        adv.fit_adversarial(bad, start, seed=0, epochs=1)
    with pytest.raises(ShapeError, match="emission_dim"):
        adv.fit_adversarial([np.zeros((5, 2))], start, seed=0, epochs=1)
    with pytest.raises(InvalidValueError, match="estimator"):
        adv.fit_adversarial(seqs, start, seed=0, epochs=1, estimator="magic")
    with pytest.raises(InvalidValueError, match="unknown option"):
        adv.fit_adversarial(seqs, start, seed=0, epochs=1, learning_rat=0.1)
    with pytest.raises(InvalidValueError, match="concentration"):
        adv.fit_adversarial(seqs, start._replace(concentration=-start.concentration), seed=0, epochs=1)
    with pytest.raises(InvalidValueError, match="checkpoint_dir"):
        adv.fit_adversarial(seqs, start, seed=0, epochs=1, resume=True)



# ---------------------------------------------------------------------------------------------
# The discriminator protocol and the optimisers


def test_every_configurable_discriminator_has_one_protocol_instance():
    from posehmm.configs.adversarial import DISCRIMINATORS
    from posehmm.learn import cnn_discriminator as C
    from posehmm.learn import discriminator as Dm

    assert tuple(adv.DISCRIMINATORS_BY_NAME) == DISCRIMINATORS
    assert adv.get_discriminator("hmm") is Dm.HMM_PAIR and adv.get_discriminator("cnn") is C.TEMPORAL_CNN
    for d in adv.DISCRIMINATORS_BY_NAME.values():
        assert isinstance(d, adv.Discriminator) and all(callable(f) for f in d)
        hash(d)                                   # usable as a static jit argument
    assert adv.get_discriminator(Dm.HMM_PAIR) is Dm.HMM_PAIR
    with pytest.raises(InvalidValueError, match="discriminator must be one of"):
        adv.get_discriminator("gan")


@pytest.mark.parametrize("kind", ["hmm", "cnn"])
def test_discriminator_template_has_the_leaves_of_init(kind):
    """What a checkpoint is restored into (``template``) has the structure, shapes and dtypes of a
    fresh ``init``, and so has the discriminator's optimiser state."""
    rng = np.random.default_rng(0)
    mask = np.arange(6)[None] < np.array([6, 5, 6, 4])[:, None]
    x = np.where(mask[..., None], rng.normal(size=(4, 6, 2)), 0.0)
    drawn = []

    def sample_fake(key):
        drawn.append(key)
        return np.where(mask[..., None], x + 0.5, 0.0), mask

    cfg = adv.AdversarialConfig(discriminator=kind, discriminator_states=2, em_iters=1, cnn_hidden=4, cnn_kernel=3)
    disc = adv.get_discriminator(kind)
    params = disc.init(jax.random.PRNGKey(0), (x, mask), sample_fake, cfg, seed=0)
    assert len(drawn) == (kind == "hmm")         # only the pair's phi^- is fitted to generated sequences
    template = disc.template(2, cfg, x.dtype)
    assert jax.tree_util.tree_structure(params) == jax.tree_util.tree_structure(template)
    for a, b in zip(jax.tree_util.tree_leaves(params), jax.tree_util.tree_leaves(template)):
        assert np.shape(a) == np.shape(b) and np.asarray(a).dtype == np.asarray(b).dtype
    opt = disc.optimizer(cfg, 3)
    assert jax.tree_util.tree_structure(opt.init(params)) == jax.tree_util.tree_structure(opt.init(template))


def test_momentum_sgd_scales_the_log_scale_leaves_and_keeps_the_checkpoint_layout():
    """The generator's optax chain: clip, momentum, decayed rate, log-scale leaves at ``log_scale_factor``;
    its state's leaves are the momentum (the parameters' shapes) and the step count, nothing else
    (the leaf layout of a resume checkpoint)."""
    from posehmm.learn.adversarial import optim
    from posehmm.learn import discriminator as Dm

    cfg = adv.AdversarialConfig(learning_rate=0.05, clip=1.0, momentum=0.1, log_scale_factor=0.1)
    gen = G.to_unconstrained(_tiny_hyper())
    grads = jax.tree_util.tree_map(lambda a: jnp.linspace(-2.0, 2.0, a.size).reshape(a.shape), gen)
    opt = optim.generator_optimizer(cfg, steps_per_epoch=3)
    state = opt.init(gen)
    leaves = jax.tree_util.tree_leaves(state)
    assert [np.shape(a) for a in leaves] == [np.shape(a) for a in jax.tree_util.tree_leaves(gen)] + [()]
    with jax.numpy_dtype_promotion("standard"):
        upd, state = opt.update(grads, state, gen)
        upd2, _ = opt.update(grads, state, gen)
    lr = float(optim.schedule(0.05, cfg, 3)(jnp.zeros((), jnp.int32)))    # at optax's int32 step count
    for name in G.GeneratorParams._fields:
        factor = 0.1 if name in optim.GENERATOR_LOG_SCALE_FIELDS else 1.0
        clipped = np.clip(np.asarray(getattr(grads, name)), -1.0, 1.0)
        np.testing.assert_allclose(np.asarray(getattr(upd, name)), -lr * factor * clipped, rtol=1e-14)
        np.testing.assert_allclose(np.asarray(getattr(upd2, name)), -lr * factor * 1.1 * clipped, rtol=1e-14)
    u = Dm.HMMLogits(jnp.zeros(2), jnp.zeros((2, 2)), jnp.zeros((2, 1)), jnp.zeros((2, 1)))
    mask = optim.field_mask(("log_sigma",))(Dm.HMMPairParams(u, u))
    assert mask == Dm.HMMPairParams(*[Dm.HMMLogits(False, False, False, True)] * 2)

@pytest.mark.slow
def test_real_cmu_walking_short_run(data_root):
    """A short HHMM-M -> HHMM-A run on CMU walking 35_01-35_04 (30 fps) completes with finite samples."""
    from posehmm.data.preprocess import Pipeline, PreprocessConfig
    from posehmm.datasets import load_cmu
    from posehmm.models.hhmm import HHMM

    motions = load_cmu("walking", root=data_root, subjects=[35], trials=range(1, 5))
    seqs = Pipeline.fit(motions, PreprocessConfig(target_fps=30)).transform_many(motions)
    init = HHMM(num_states=3, seed=0, max_iter=3).fit(seqs).hyper
    hyper, info = adv.fit_adversarial(seqs, init, seed=0, epochs=2, batch_size=4)
    assert info.num_epochs == 2 and np.all(np.isfinite(info.d_loss)) and np.all(np.isfinite(info.g_loss))
    _, _, x = G.sample_hhmm(jax.random.PRNGKey(0), hyper, 3, 60)
    assert x.shape == (3, 60, seqs[0].shape[1]) and np.all(np.isfinite(np.asarray(x)))


@pytest.mark.slow
def test_cli_fit_adversarial_json_resume_and_model_file(tmp_path, capsys):
    import json

    from posehmm.cli.main import main
    from posehmm.models.io import load

    out = tmp_path / "a.npz"
    base = ["fit", "demo", "--method", "adversarial", "--states", "3", "--out", str(out), "--seed", "2",
            "--json", "--quiet"]
    assert main(base + ["--epochs", "2"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert first["kind"] == "hhmm-a" and [h["epoch"] for h in first["history"]] == [1, 2]
    assert {"d_loss", "g_loss", "d_accuracy_real", "d_accuracy_fake"} <= set(first["history"][0])
    assert main(base + ["--epochs", "3", "--resume"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["history"][:2] == first["history"] and len(again["history"]) == 3
    model = load(out)
    assert model.kind == "hhmm-a" and model.num_states == 3
    np.testing.assert_allclose(model.extra["adversarial_d_loss"], [h["d_loss"] for h in again["history"]])
    x = model.sample(jax.random.PRNGKey(0), 2, 20).x
    assert np.all(np.isfinite(np.asarray(x)))
    assert main(["fit", "demo", "--method", "ml", "--epochs", "3", "--out", str(tmp_path / "b.npz")]) == 2
    assert "only for --method adversarial" in capsys.readouterr().err
