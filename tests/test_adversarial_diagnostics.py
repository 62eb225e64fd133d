"""HHMM-A's per-sequence transform, discriminator view, anchor/freeze options and training diagnostics."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from posehmm.errors import InvalidValueError
from posehmm.learn import adversarial as adv
from posehmm.learn import discriminator as Dm
from posehmm.learn import generator as G
from posehmm.transform import centre_on_observed
from posehmm.params import HHMMHyper


def _ragged(seed=0, n=5, t=12, d=3):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, t, d)) * np.array([0.2, 1.0, 3.0]) + np.array([4.0, -1.0, 0.5])
    lengths = [t - (i % 4) for i in range(n)]
    mask = np.arange(t)[None, :] < np.array(lengths)[:, None]
    return np.where(mask[..., None], x, 0.0), mask, lengths


@pytest.mark.parametrize("floor", [0.0, 0.5])
def test_standardise_batch_matches_the_model_transform(floor):
    """The batched, differentiable transform equals :func:`centre_on_observed` on each sequence."""
    x, mask, lengths = _ragged()
    out = np.asarray(adv.standardise_batch(jnp.asarray(x), jnp.asarray(mask), True, floor))
    for n, t in enumerate(lengths):
        ref = centre_on_observed(x[n, :t], None, floor)[0]
        np.testing.assert_allclose(out[n, :t], ref, rtol=1e-12, atol=1e-12)
        assert np.all(out[n, t:] == 0)
    np.testing.assert_array_equal(np.asarray(adv.standardise_batch(jnp.asarray(x), jnp.asarray(mask), False, 0.0)), x)


def test_moving_average_matches_brute_force():
    x, mask, lengths = _ragged(1)
    out = np.asarray(adv.moving_average(jnp.asarray(x), jnp.asarray(mask), 5))
    for n, t in enumerate(lengths):
        for s in range(t):
            lo, hi = max(0, s - 2), min(t, s + 3)
            np.testing.assert_allclose(out[n, s], x[n, lo:hi].mean(axis=0), rtol=1e-12)
        assert np.all(out[n, t:] == 0)
    np.testing.assert_array_equal(np.asarray(adv.moving_average(jnp.asarray(x), jnp.asarray(mask), 1)), x)


def test_pathwise_loss_gradient_flows_through_the_transform():
    """dL/dx of the transformed view against central finite differences (float64)."""
    x, mask, _ = _ragged(2, n=2, t=10)
    rng = np.random.default_rng(3)
    q, d = 2, 3
    u = Dm.HMMLogits(jnp.zeros(q), jnp.asarray(rng.normal(size=(q, q))), jnp.asarray(rng.normal(size=(q, d))),
                     jnp.asarray(rng.normal(size=(q, d)) * 0.2))
    v = u._replace(means=u.means + 0.5)
    disc = Dm.HMMPairParams(u, v)
    opts = dict(centre=True, scale_floor=0.3, smoothing=3)
    losses, gx = adv.generator_losses("hmm", disc, jnp.asarray(x), jnp.asarray(mask), with_grad=True, **opts)
    eps = 1e-6
    for (n, t, k) in [(0, 0, 0), (0, 4, 2), (1, 7, 1)]:
        xp, xm = x.copy(), x.copy()
        xp[n, t, k] += eps
        xm[n, t, k] -= eps
        lp = adv.generator_losses("hmm", disc, jnp.asarray(xp), jnp.asarray(mask), **opts)[0][n]
        lm = adv.generator_losses("hmm", disc, jnp.asarray(xm), jnp.asarray(mask), **opts)[0][n]
        np.testing.assert_allclose(float(gx[n, t, k]), float((lp - lm) / (2 * eps)), rtol=1e-5, atol=1e-9)
    # A constant offset per sequence does not change what the discriminator sees.
    shifted = adv.generator_losses("hmm", disc, jnp.asarray(np.where(mask[..., None], x + 7.0, 0.0)),
                                   jnp.asarray(mask), **opts)[0]
    np.testing.assert_allclose(np.asarray(shifted), np.asarray(losses), rtol=1e-10)


def _data(seed=0, n=10, t=20):
    truth = HHMMHyper(jnp.array([0.5, 0.5]), jnp.log(jnp.full((2, 2), 0.4)), jnp.array([[8.0, 2.0], [2.0, 8.0]]),
                      jnp.array([[-1.5, 0.5], [1.5, -0.5]]), jnp.log(jnp.full((2, 2), 0.3)))
    _, _, x = G.sample_hhmm(jax.random.PRNGKey(seed), truth, n, t)
    return truth, [np.asarray(s) for s in x]


FAST = dict(batch_size=5, discriminator_states=2, em_iters=3)


@pytest.mark.slow
def test_transformed_training_ignores_per_sequence_offsets():
    """With ``centre`` the learner sees every sequence minus its own mean: adding a different
    constant posture offset to every training sequence changes nothing it learns."""
    truth, seqs = _data()
    offsets = [np.array([3.0 * i, -2.0 * i]) for i in range(len(seqs))]
    a, info_a = adv.fit_adversarial(seqs, truth, seed=1, epochs=2, centre=True, **FAST)
    b, _ = adv.fit_adversarial([s + c for s, c in zip(seqs, offsets)], truth, seed=1, epochs=2, centre=True, **FAST)
    for x, y in zip(a, b):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-7, atol=1e-9)
    plain, _ = adv.fit_adversarial([s + c for s, c in zip(seqs, offsets)], truth, seed=1, epochs=2, **FAST)
    assert not np.allclose(np.asarray(plain.prior_means), np.asarray(a.prior_means), atol=1e-3)


@pytest.mark.slow
def test_learn_freezes_and_anchor_pulls_back():
    truth, seqs = _data(1)
    start = truth._replace(prior_means=truth.prior_means + 0.3)
    frozen, _ = adv.fit_adversarial(seqs, start, seed=0, epochs=2, learn=("eta",), **FAST)
    for name in ("initial_probs", "log_sigma", "prior_means", "prior_log_scale"):
        np.testing.assert_array_equal(np.asarray(getattr(frozen, name)), np.asarray(getattr(start, name)))
    assert not np.allclose(np.asarray(frozen.concentration), np.asarray(start.concentration))
    free, info_free = adv.fit_adversarial(seqs, start, seed=0, epochs=3, **FAST)
    held, info_held = adv.fit_adversarial(seqs, start, seed=0, epochs=3, anchor=50.0, **FAST)
    assert info_held.diagnostics["shift_prior_means"][-1] < info_free.diagnostics["shift_prior_means"][-1]
    with pytest.raises(InvalidValueError, match="learn must name"):
        adv.fit_adversarial(seqs, start, seed=0, epochs=1, learn=("mu",), **FAST)
    with pytest.raises(InvalidValueError, match="anchor"):
        adv.fit_adversarial(seqs, start, seed=0, epochs=1, anchor=-1.0, **FAST)
    with pytest.raises(InvalidValueError, match="smoothing"):
        adv.fit_adversarial(seqs, start, seed=0, epochs=1, smoothing=2, **FAST)
    with pytest.raises(InvalidValueError, match="needs centre"):
        adv.fit_adversarial(seqs, start, seed=0, epochs=1, scale_floor=1.0, **FAST)


def test_epoch_diagnostics_at_the_start_and_against_numpy():
    truth, seqs = _data(2, n=6, t=16)
    gen = G.to_unconstrained(truth)
    x = jnp.asarray(np.stack(seqs))
    m = jnp.ones(x.shape[:2], bool)
    stats, spectrum = adv.epoch_diagnostics(gen, gen, jax.random.PRNGKey(0), x, m)
    for k in ("shift_prior_means", "shift_prior_log_scale", "shift_log_concentration", "shift_log_sigma",
              "shift_initial"):
        assert float(stats[k]) == 0.0
    assert set(stats) == set(adv.DIAGNOSTIC_FIELDS) - {"g_grad_norm", "d_grad_norm"}
    np.testing.assert_allclose(float(stats["sigma_mean"]), 0.4, rtol=1e-12)
    # velocity log spectrum against numpy's FFT
    v = np.diff(np.stack(seqs), axis=1)
    ref = np.log((np.abs(np.fft.rfft(v, axis=1)) ** 2 / v.shape[1]).mean(axis=(0, 2)))
    np.testing.assert_allclose(np.asarray(adv.velocity_log_spectrum(x, m)), ref, rtol=1e-10)
    # samples of the true model are close to its own data; a noisier generator is rougher
    assert float(stats["sample_mean_error"]) < 0.5 and abs(float(stats["sample_velocity_log_ratio"])) < 0.5
    noisy = gen._replace(log_sigma=gen.log_sigma + 1.0)
    stats2, _ = adv.epoch_diagnostics(noisy, gen, jax.random.PRNGKey(0), x, m)
    assert float(stats2["sample_velocity_log_ratio"]) > 1.0
    np.testing.assert_allclose(float(stats2["shift_log_sigma"]), 1.0, rtol=1e-12)


@pytest.mark.slow
def test_log_json_png_and_resume_keep_the_diagnostics(tmp_path):
    """A resumed run takes its start (for the anchor and the shift diagnostics) from the checkpoint,
    not from its arguments: resuming with no start at all equals the uninterrupted run bit for bit,
    with every new option on."""
    from posehmm.viz.training import plot_adversarial_log

    truth, seqs = _data(3)
    opts = dict(FAST, anchor=2.0, learn=["eta", "mu0", "s0"], compare="mean_path", smoothing=3, centre=True,
                scale_floor=0.5)
    full, info_full = adv.fit_adversarial(seqs, truth, seed=2, epochs=3, **opts)
    adv.fit_adversarial(seqs, truth, seed=2, epochs=2, checkpoint_dir=tmp_path, **opts)
    resumed, info_res = adv.fit_adversarial(seqs, None, num_states=2, seed=2, epochs=3, checkpoint_dir=tmp_path,
                                            resume=True, **opts)
    for a, b in zip(resumed, full):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert info_res.history() == info_full.history()
    np.testing.assert_array_equal(info_res.spectrum_generated, info_full.spectrum_generated)
    np.testing.assert_array_equal(np.asarray(resumed.log_sigma), np.asarray(truth.log_sigma))   # frozen
    log = json.loads(json.dumps(info_full.log()))
    assert [h["epoch"] for h in log["history"]] == [1, 2, 3]
    assert set(adv.HISTORY_FIELDS) <= set(log["history"][0])
    assert len(log["spectrum_generated"]) == 3 and len(log["spectrum_real"]) == len(log["spectrum_generated"][0])
    png = plot_adversarial_log(log, tmp_path / "curves.png")
    assert png.stat().st_size > 10_000
    svg = plot_adversarial_log(log, tmp_path / "curves.svg")
    assert svg.read_text().lstrip().startswith("<?xml")
    with pytest.raises(InvalidValueError, match="no epochs"):
        plot_adversarial_log({"history": []}, tmp_path / "x.png")


@pytest.mark.slow
def test_cli_log_dir_and_transform(tmp_path, capsys):
    from posehmm.cli.main import main
    from posehmm.models.io import load

    out, logs = tmp_path / "a.npz", tmp_path / "logs"
    args = ["fit", "demo", "--method", "adversarial", "--states", "3", "--epochs", "2", "--centre", "--scale-floor",
            "1", "--anchor", "1", "--learn", "eta,mu0,s0", "--log-dir", str(logs), "--out", str(out), "--quiet",
            "--json"]
    assert main(args) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["log_dir"] == str(logs)
    assert sorted(p.name for p in logs.iterdir()) == ["adversarial_log.json", "adversarial_log.png"]
    log = json.loads((logs / "adversarial_log.json").read_text())
    assert log["config"]["centre"] is True and log["config"]["anchor"] == 1.0
    assert log["config"]["learn"] == ["eta", "mu0", "s0"]
    model = load(out)
    assert model.kind == "hhmm-a" and model.config.centre and model.config.scale_floor == 1.0
    assert "adversarial_sample_velocity_log_ratio" in model.extra
    # a non-empty log folder is refused without --force; the flags belong to hhmm-a only
    assert main(args[:-4] + ["--out", str(tmp_path / "b.npz"), "--quiet"]) == 2
    assert "not an empty directory" in capsys.readouterr().err
    assert main(["fit", "demo", "--log-dir", str(tmp_path / "l2"), "--out", str(tmp_path / "c.npz")]) == 2
    assert "only for --method adversarial" in capsys.readouterr().err
    assert main(["fit", "demo", "--method", "adversarial", "--learn", "mu", "--out", str(tmp_path / "d.npz")]) == 2
    capsys.readouterr()
    # the log may not take the place of the checkpoint --resume needs
    e = tmp_path / "e.npz"
    assert main(["fit", "demo", "--method", "adversarial", "--out", str(e), "--log-dir", str(tmp_path / "e.npz.checkpoint"),
                 "--quiet"]) == 2
    assert "overlaps the checkpoint folder" in capsys.readouterr().err and not e.exists()
    # the mean-path view through the command line
    assert main(["fit", "demo", "--method", "adversarial", "--states", "3", "--epochs", "1", "--compare", "mean_path",
                 "--smoothing", "3", "--log-dir", str(tmp_path / "mp"), "--out", str(e), "--quiet"]) == 0
    config = json.loads((tmp_path / "mp" / "adversarial_log.json").read_text())["config"]
    assert config["compare"] == "mean_path" and config["smoothing"] == 3 and load(e).kind == "hhmm-a"


def test_cli_names_the_learnable_parameters_the_learner_has():
    """``posehmm fit --learn`` is the flag of ``AdversarialConfig.learn``, whose choices are the
    learner's parameters, one per generator field (the command builds its flags from the configs)."""
    import dataclasses

    from posehmm.configs import fields

    learn = next(f for f in dataclasses.fields(adv.AdversarialConfig) if f.name == "learn")
    assert fields.flag(learn).name == "--learn" and fields.bounds(learn).choices == adv.LEARNABLE
    assert len(adv.LEARNABLE) == len(G.GeneratorParams._fields)
