"""HHMM-A on trajectories (``deltas > 0``): the generator's static trajectories against
``posehmm.models.dynamic`` and a dense oracle, the pathwise gradient through the banded solve against
finite differences, the estimators refused, and a short fit that saves, loads, samples and resumes."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from posehmm.configs.adversarial import AdversarialConfig
from posehmm.errors import InvalidValueError, ShapeError
from posehmm.hmm import trajectory as tr
from posehmm.learn import adversarial as adv
from posehmm.learn import generator as G
from posehmm.models import dynamic
from posehmm.params import HHMMHyper

Q, D, ORDER, T = 2, 2, 2, 9
K = ORDER + 1
LENGTHS = (9, 9, 7, 4)


def _hyper(dtype=jnp.float64) -> HHMMHyper:
    """Q = 2 states over (ORDER + 1) D = 6 features, asymmetric everywhere."""
    rng = np.random.default_rng(7)
    return HHMMHyper(
        initial_probs=jnp.array([0.35, 0.65], dtype),
        log_sigma=jnp.asarray(rng.normal(size=(Q, K * D)) * 0.3 - 0.4, dtype),
        concentration=jnp.array([[3.0, 1.5], [2.0, 4.0]], dtype),
        prior_means=jnp.asarray(rng.normal(size=(Q, K * D)), dtype),
        prior_log_scale=jnp.asarray(rng.normal(size=(Q, K * D)) * 0.2 - 1.0, dtype),
    )


def _draw(gen, noise=True, key=0):
    return G.sample_batch(jax.random.PRNGKey(key), gen, len(LENGTHS), T, deltas=ORDER,
                          lengths=jnp.asarray(LENGTHS, jnp.int32), noise=noise)


def _mask():
    return jnp.arange(T)[None, :] < jnp.asarray(LENGTHS)[:, None]


path_trajectory = jax.jit(dynamic.path_trajectory, static_argnames=("order", "noise"))
path_frames = jax.jit(G.path_frames, static_argnames="order")


def _dense_trajectory(states, means, log_sigma, z, length):
    """The oracle: ``A = W^T P W``, ``c = A^{-1} W^T P m + chol(A)^{-T} z`` with dense NumPy
    matrices over the ``length`` frames (a window reaching past an end drops that feature)."""
    windows = tr.delta_windows(ORDER)
    t = int(length)
    states = np.asarray(states)[:t]
    prec = np.exp(-2.0 * np.asarray(log_sigma))[states].reshape(t, K, D)
    mu = np.asarray(means)[states].reshape(t, K, D)
    out = np.zeros((T, D))
    for j in range(D):
        rows, p, m = [], [], []
        for k, w in enumerate(windows):
            h = len(w) // 2
            for s in range(h, t - h):           # the feature exists where the whole window is inside
                row = np.zeros(t)
                row[s - h: s + h + 1] = w
                rows.append(row)
                p.append(prec[s, k, j])
                m.append(mu[s, k, j])
        w_mat, p, m = np.array(rows), np.array(p), np.array(m)
        a = w_mat.T @ (p[:, None] * w_mat)
        mean = np.linalg.solve(a, w_mat.T @ (p * m))
        chol = np.linalg.cholesky(a)
        out[:t, j] = mean + np.linalg.solve(chol.T, np.asarray(z)[:t, j])
    return out


# ---------------------------------------------------------------------------------------------
# The generator's trajectories


def test_generated_frames_are_the_trajectories_along_the_paths():
    gen = G.to_unconstrained(_hyper())
    out = _draw(gen)
    assert out.x.shape == (len(LENGTHS), T, D) and out.means.shape == (len(LENGTHS), Q, K * D)
    assert out.trajectory_noise.shape == (len(LENGTHS), T, D)
    np.testing.assert_allclose(np.asarray(out.means), np.asarray(gen.prior_means + jnp.exp(gen.prior_log_scale)
                                                                 * out.mean_noise), rtol=1e-13)
    zero = jnp.zeros((T, D))
    for n, length in enumerate(LENGTHS):
        # the whole draw, noise included, against dense linear algebra
        dense = _dense_trajectory(out.states[n], out.means[n], gen.log_sigma, out.trajectory_noise[n], length)
        np.testing.assert_allclose(np.asarray(out.x[n]), dense, rtol=1e-9, atol=1e-9)
        assert not np.any(np.asarray(out.x[n, length:]))                    # padding is zeros
        assert not np.any(np.asarray(out.trajectory_noise[n, length:]))
        # one path at a time: the batch is the vmap of path_frames
        one = path_frames(out.states[n], out.means[n], gen.log_sigma, out.trajectory_noise[n], length, order=ORDER)
        np.testing.assert_allclose(np.asarray(one), np.asarray(out.x[n]), rtol=1e-13, atol=1e-13)
        # without noise, posehmm.models.dynamic's sampler on the same theta_n and state path
        ref = path_trajectory(jax.random.PRNGKey(n), out.states[n], out.means[n], gen.log_sigma, length,
                              order=ORDER, noise=False)
        mean = path_frames(out.states[n], out.means[n], gen.log_sigma, zero, length, order=ORDER)
        np.testing.assert_allclose(np.asarray(mean), np.asarray(ref), rtol=1e-12, atol=1e-12)
    # what the discriminator is shown: the same draw, with the real lengths taken from the mask
    drawn = adv.draw_generated(jax.random.PRNGKey(0), gen, _mask(), deltas=ORDER)
    np.testing.assert_array_equal(np.asarray(drawn.x), np.asarray(out.x))


def test_noise_free_draws_are_the_maximum_likelihood_trajectories():
    """``noise=False`` (``compare="mean_path"`` with deltas): the same theta and state paths, zero
    noise, and frames equal to ``dynamic.path_trajectory(..., noise=False)``."""
    gen = G.to_unconstrained(_hyper())
    smooth = adv.draw_generated(jax.random.PRNGKey(0), gen, _mask(), deltas=ORDER, noise=False)
    out = _draw(gen, noise=False)
    np.testing.assert_array_equal(np.asarray(smooth.x), np.asarray(out.x))
    assert not np.any(np.asarray(out.trajectory_noise))
    for n, length in enumerate(LENGTHS):
        ref = path_trajectory(jax.random.PRNGKey(n), out.states[n], out.means[n], gen.log_sigma, length,
                              order=ORDER, noise=False)
        np.testing.assert_allclose(np.asarray(out.x[n]), np.asarray(ref), rtol=1e-12, atol=1e-12)


def test_frame_wise_draws_are_unchanged_without_deltas():
    """deltas=0 keeps the frame-wise sampler (and its draws) and has no trajectory noise."""
    hyper = _hyper()
    gen = G.to_unconstrained(hyper._replace(log_sigma=hyper.log_sigma[:, :D], prior_means=hyper.prior_means[:, :D],
                                            prior_log_scale=hyper.prior_log_scale[:, :D]))
    out = G.sample_batch(jax.random.PRNGKey(0), gen, 4, T)
    assert out.trajectory_noise is None
    resid = np.asarray(out.x) - np.take_along_axis(np.asarray(out.means), np.asarray(out.states)[..., None], axis=1)
    scale = np.exp(np.asarray(gen.log_sigma))[np.asarray(out.states)]
    assert np.all(np.isfinite(resid / scale))


# ---------------------------------------------------------------------------------------------
# The pathwise gradient through the banded solve


def _mean_loss(x, w):
    """A smooth, nonlinear per-sequence loss of the frames, ``sum(w x) + 0.5 sum(x^2) / T``, and its
    gradient."""
    per = jnp.sum(w * x, axis=(1, 2)) + 0.5 * jnp.sum(x ** 2, axis=(1, 2)) / T
    return per, w + x / T


trajectory_frames = jax.jit(G.trajectory_frames, static_argnames="order")
pathwise = jax.jit(lambda gen, batch, mask, losses, gx: adv.generator_gradient(
    gen, batch, mask, losses, gx, estimator="pathwise", deltas=ORDER))


def test_pathwise_gradient_matches_central_differences():
    """The draws (log A_n, eps_n, paths, z_n) fixed, the frames are a smooth function of mu0, log s0
    and log sigma: c_n = traj(mu0 + s0 eps_n, sigma; z_n). The estimator's pathwise gradient of the
    batch-mean loss equals its central differences."""
    gen = G.to_unconstrained(_hyper())
    rng = np.random.default_rng(3)
    n = len(LENGTHS)
    lengths = jnp.asarray(LENGTHS, jnp.int32)
    mask = _mask()
    states = jnp.asarray(rng.integers(0, Q, size=(n, T)), jnp.int32)
    eps = jnp.asarray(rng.normal(size=(n, Q, K * D)))
    z = jnp.where(mask[..., None], jnp.asarray(rng.normal(size=(n, T, D))), 0.0)
    log_a = jnp.log(jnp.asarray(rng.dirichlet([2.0, 3.0], size=(n, Q))))
    w = jnp.asarray(rng.normal(size=(n, T, D)))

    def frames(prior_means, prior_log_scale, log_sigma):
        return trajectory_frames(states, prior_means + jnp.exp(prior_log_scale) * eps, log_sigma, z, lengths,
                                 order=ORDER)

    def objective(*args):
        return float(jnp.mean(_mean_loss(frames(*args), w)[0]))

    base = tuple(np.asarray(a) for a in (gen.prior_means, gen.prior_log_scale, gen.log_sigma))
    x = frames(*base)
    batch = G.GeneratedBatch(log_a, gen.prior_means + jnp.exp(gen.prior_log_scale) * eps, eps, states, x, z)
    losses, gx = _mean_loss(x, w)
    grad, valid = pathwise(gen, batch, mask, losses, gx)
    assert bool(np.all(np.asarray(valid)))
    h = 1e-5
    for i, field in enumerate(("prior_means", "prior_log_scale", "log_sigma")):
        fd = np.zeros(base[i].shape)
        for idx in np.ndindex(*base[i].shape):
            plus, minus = list(base), list(base)
            plus[i], minus[i] = base[i].copy(), base[i].copy()
            plus[i][idx] += h
            minus[i][idx] -= h
            fd[idx] = (objective(*plus) - objective(*minus)) / (2 * h)
        np.testing.assert_allclose(np.asarray(getattr(grad, field)), fd, rtol=1e-6, atol=1e-8, err_msg=field)
        assert np.max(np.abs(fd)) > 1e-3, field            # the check is not vacuous
    # pi and eta: the score of the path's law only (the trajectory given the path involves neither),
    # weighted by the leave-one-out centred losses.
    loss = np.asarray(losses)
    centred = loss - (loss.sum() - loss) / (n - 1)
    pi = np.asarray(jax.nn.softmax(gen.initial_logits))
    score_pi = np.eye(Q)[np.asarray(states)[:, 0]] - pi
    np.testing.assert_allclose(np.asarray(grad.initial_logits), np.mean(centred[:, None] * score_pi, axis=0),
                               rtol=1e-12, atol=1e-14)
    score_eta = jax.vmap(G.prior_score, in_axes=(None, 0, 0))(gen, log_a, batch.means).log_concentration
    np.testing.assert_allclose(np.asarray(grad.log_concentration),
                               np.mean(centred[:, None, None] * np.asarray(score_eta), axis=0), rtol=1e-12, atol=1e-14)


def test_estimators_that_need_the_frame_wise_emission_score_are_refused():
    for estimator in ("score", "reparam"):
        with pytest.raises(InvalidValueError, match=f"estimator='{estimator}' is not available with deltas=2"):
            AdversarialConfig(deltas=2, estimator=estimator)
        with pytest.raises(InvalidValueError, match="use estimator='pathwise'"):
            adv.fit_adversarial([np.zeros((5, 2))], seed=0, num_states=2, deltas=1, estimator=estimator)
    from posehmm.models import AdversarialHHMM

    with pytest.raises(InvalidValueError, match="estimator='score' is not available with deltas=2"):
        AdversarialHHMM(num_states=2, deltas=2, estimator="score")
    gen = G.to_unconstrained(_hyper())
    n = len(LENGTHS)
    fake = G.GeneratedBatch(jnp.zeros((n, Q, Q)), jnp.zeros((n, Q, K * D)), jnp.zeros((n, Q, K * D)),
                            jnp.zeros((n, T), jnp.int32), jnp.zeros((n, T, D)), jnp.zeros((n, T, D)))
    with pytest.raises(InvalidValueError, match="estimator='score' is not available"):
        adv.generator_gradients(gen, fake, _mask(), jnp.zeros(n), fake.x, estimators=("score",), deltas=ORDER)
    # deltas is part of the resume key: a checkpoint of another order is not resumed.
    assert AdversarialConfig(deltas=2).resume_key()["deltas"] == 2
    assert AdversarialConfig().resume_key() != AdversarialConfig(deltas=1).resume_key()
    assert AdversarialHHMM(num_states=2, deltas=2).config.deltas == 2


# ---------------------------------------------------------------------------------------------
# Training: a short fit, the model file, samples and resume


def _walk(n: int = 8, t: int = 24, d: int = 3, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    s = np.arange(t)
    return [np.stack([np.sin(0.35 * s + i), np.cos(0.25 * s + 0.5 * i), 0.3 * np.sin(0.1 * s)], axis=1)[:, :d]
            + 0.05 * rng.normal(size=(t, d)) for i in range(n)]


FAST = dict(batch_size=4, discriminator_states=2, em_iters=3)


@pytest.fixture(scope="module")
def start_d2():
    from posehmm.models import HHMM

    seqs = _walk()
    return seqs, HHMM(num_states=3, deltas=2, max_iter=3, seed=0).fit(seqs)


@pytest.mark.slow
def test_short_fit_with_deltas_runs_saves_loads_and_samples(start_d2, tmp_path):
    from posehmm.models import AdversarialHHMM, HHMM
    from posehmm.models import io

    seqs, start = start_d2
    model = AdversarialHHMM(num_states=3, deltas=2, epochs=2, max_iter=3, seed=0, **FAST).fit(seqs, init=start)
    assert model.kind == "hhmm-a" and model.config.deltas == 2
    assert model.hyper.emission_dim == 9 and model.emission_dim == 3
    assert all(np.all(np.isfinite(np.asarray(v))) for v in model.hyper)
    info = model.info.details
    assert info.config.deltas == 2 and info.num_epochs == 2
    assert np.all(np.isfinite(info.d_loss)) and np.all(np.isfinite(info.g_loss))
    assert np.all(np.isfinite(info.diagnostics["sample_velocity_log_ratio"]))
    assert info.g_skipped.sum() == 0
    # the adversarial phase moved the start
    assert not np.allclose(np.asarray(model.hyper.prior_means), np.asarray(start.hyper.prior_means))
    path = tmp_path / "a.npz"
    io.save(model, path)
    back = io.load(path)
    assert type(back) is AdversarialHHMM and back.kind == "hhmm-a" and back.config.deltas == 2
    for a, b in zip(back.hyper, model.hyper):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the samples' calibrations (docs/trajectories.md), fitted under the learned prior's mean and saved
    assert model.trajectory_scale.shape == (3,) and np.all(model.trajectory_scale > 0)
    np.testing.assert_array_equal(back.trajectory_scale, model.trajectory_scale)
    np.testing.assert_array_equal(back.trajectory_gv, model.trajectory_gv)
    s1, s2 = model.sample(3, 4, 15), back.sample(3, 4, 15)
    assert s1.x.shape == (4, 15, 3) and np.all(np.isfinite(s1.x))      # static (T, D) frames
    np.testing.assert_array_equal(s1.x, s2.x)
    obs = np.ones((24, 3), bool)
    obs[:, 1] = False
    rec = back.reconstruct(seqs[0], obs)
    assert rec.shape == (24, 3) and np.all(np.isfinite(rec))
    np.testing.assert_array_equal(rec[:, [0, 2]], seqs[0][:, [0, 2]])
    # a start of another order is refused
    flat = HHMM(num_states=3, max_iter=2, seed=0).fit(seqs)
    with pytest.raises(InvalidValueError, match="init has deltas=0"):
        AdversarialHHMM(num_states=3, deltas=2, epochs=1, **FAST).fit(seqs, init=flat)
    with pytest.raises(ShapeError, match="deltas=0 model"):
        adv.fit_adversarial(seqs, flat.hyper, seed=0, epochs=1, deltas=2, **FAST)


def test_the_learner_trains_its_own_start_on_the_features_hhmm_m_uses():
    from posehmm.learn.adversarial.loop import _training_features

    seqs = _walk(n=3, t=11)
    for order in (1, 2):
        for a, b in zip(_training_features(seqs, order), dynamic.training_features(seqs, order)):
            assert a.shape == (9, (order + 1) * 3)
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)


@pytest.mark.slow
def test_resume_with_deltas_equals_uninterrupted_run(start_d2, tmp_path):
    seqs, start = start_d2
    full, info_full = adv.fit_adversarial(seqs, start.hyper, seed=2, epochs=2, deltas=2, **FAST)
    part, _ = adv.fit_adversarial(seqs, start.hyper, seed=2, epochs=1, deltas=2, checkpoint_dir=tmp_path, **FAST)
    resumed, info_res = adv.fit_adversarial(seqs, start.hyper, seed=2, epochs=2, deltas=2, checkpoint_dir=tmp_path,
                                            resume=True, **FAST)
    assert info_res.resumed_from == 1 and info_res.num_epochs == 2
    for a, b in zip(resumed, full):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(info_res.g_loss, info_full.g_loss)
    # without a start, the learner fits HHMM-M on the dynamic features itself
    own, _ = adv.fit_adversarial(seqs, None, seed=2, epochs=1, deltas=2, num_states=3, **FAST)
    assert np.shape(own.prior_means) == (3, 9) and all(np.all(np.isfinite(np.asarray(v))) for v in own)
    # resuming with another deltas is refused by the resume key (before any array is read)
    with pytest.raises(InvalidValueError, match="cannot resume: the checkpoint's config"):
        adv.fit_adversarial(seqs, None, seed=2, epochs=2, deltas=1, num_states=3, checkpoint_dir=tmp_path,
                            resume=True, **FAST)


@pytest.mark.slow
def test_hhmm_a_with_user_windows_equals_htss_when_given_htss_and_saves_others(start_d2, tmp_path):
    """``delta_windows`` reaches the generator: HTS's windows given explicitly give exactly the default
    run; a 5-frame delta trains, and its windows come back from the model file."""
    from posehmm.models import AdversarialHHMM, HHMM, io

    seqs, start = start_d2
    hts = "-0.5,0,0.5;1,-2,1"
    explicit_start = HHMM(num_states=3, deltas=2, max_iter=3, seed=0, delta_windows=hts).fit(seqs)
    a = AdversarialHHMM(num_states=3, deltas=2, epochs=1, max_iter=3, seed=0, **FAST).fit(seqs, init=start)
    b = AdversarialHHMM(num_states=3, deltas=2, epochs=1, max_iter=3, seed=0, delta_windows=hts,
                        **FAST).fit(seqs, init=explicit_start)
    for u, v in zip(a.hyper, b.hyper):
        np.testing.assert_array_equal(np.asarray(u), np.asarray(v))
    with pytest.raises(InvalidValueError, match="the start must model the same features"):
        AdversarialHHMM(num_states=3, deltas=2, epochs=1, delta_windows="-0.25,-0.25,0,0.25,0.25;1,-2,1",
                        **FAST).fit(seqs, init=start)
    wide = "-0.25,-0.25,0,0.25,0.25;1,-2,1"
    c = AdversarialHHMM(num_states=3, deltas=2, epochs=1, max_iter=3, seed=0, delta_windows=wide, **FAST).fit(seqs)
    own = AdversarialHHMM(num_states=3, deltas=2, epochs=1, max_iter=3, seed=0, **FAST).fit(seqs)
    assert c.info.details.config.delta_windows == wide
    assert not np.allclose(np.asarray(c.hyper.prior_means), np.asarray(own.hyper.prior_means))
    # the generator itself draws with the windows: the same hyperparameters, other windows, other frames
    gen = G.to_unconstrained(own.hyper)
    lengths = jnp.full((3,), 12, jnp.int32)
    x_hts = G.sample_batch(jax.random.PRNGKey(0), gen, 3, 12, deltas=2, lengths=lengths).x
    x_wide = G.sample_batch(jax.random.PRNGKey(0), gen, 3, 12, deltas=dynamic.windows_of(
        ((-0.25, -0.25, 0.0, 0.25, 0.25), (1.0, -2.0, 1.0)))[1:], lengths=lengths).x
    assert np.all(np.isfinite(np.asarray(x_wide))) and not np.allclose(np.asarray(x_hts), np.asarray(x_wide))
    io.save(c, tmp_path / "c.npz")
    back = io.load(tmp_path / "c.npz")
    assert back.config.delta_windows == wide
    np.testing.assert_array_equal(back.sample(2, 3, 12).x, c.sample(2, 3, 12).x)
