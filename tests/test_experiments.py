"""Experiment protocols and ``posehmm reproduce`` / ``posehmm evaluate``.

Compilation dominates these tests, so the protocol tests use a synthetic model with the shapes of
the real CMU walking model that conftest.py's ``walking_fit`` fits and test_cli_fit.py and the
evaluate tests below use (Q = 5, D = 48; one sequence padded to 96 frames, a batch of 10 padded to
128, 16 generated frames): with the real data present, their MAP-EM, imputation and sampler are
already compiled. The commands run in-process (``main([...])``) for the same reason
(test_cli_basics.py checks exit codes and messages of a real ``posehmm`` process).
"""

from __future__ import annotations

import json
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from posehmm.experiments.protocol import evaluate_likelihood, evaluate_reconstruction, evaluate_synthesis, json_safe
from posehmm.models.hhmm import HHMM
from posehmm.params import HHMMHyper

Q, D = 5, 48                # the walking model's states and features
T_REC = 96                  # 35_09 at 30 fps: the evaluate tests' single-sequence MAP-EM and imputation
N_LIK, T_LIK = 10, 120      # 35_01-35_10: the fit's batch (padded to 128 frames)
T_GEN = 16                  # test_cli_fit.py's sample --frames 16


def _true_model(q=Q, d=D, seed=0):
    rng = np.random.default_rng(seed)
    means = 2.0 * rng.standard_normal((q, d))
    eta = np.full((q, q), 1.0) + 30.0 * np.eye(q)
    hyper = HHMMHyper(jnp.full(q, 1.0 / q), jnp.full((q, d), np.log(0.3)), jnp.asarray(eta),
                      jnp.asarray(means), jnp.full((q, d), np.log(0.2)))
    return HHMM.from_hyper(hyper)


def _draw(model, seed, n, t):
    """``n`` sequences of ``t`` frames from the HHMM, drawn in NumPy (theta_n ~ prior, states, frames)."""
    h = jax.tree_util.tree_map(np.asarray, model.hyper)
    rng = np.random.default_rng(seed)
    q = h.prior_means.shape[0]
    out = []
    for _ in range(n):
        a = np.stack([rng.dirichlet(row) for row in h.concentration])
        mu = h.prior_means + np.exp(h.prior_log_scale) * rng.standard_normal(h.prior_means.shape)
        z = [rng.choice(q, p=h.initial_probs)]
        for _ in range(t - 1):
            z.append(rng.choice(q, p=a[z[-1]]))
        out.append(mu[z] + np.exp(h.log_sigma[z]) * rng.standard_normal((t, mu.shape[1])))
    return out


@pytest.mark.slow
def test_reconstruction_protocol_on_data_from_the_model():
    model = _true_model()
    seqs = _draw(model, 1, 12, T_REC)
    half = T_REC // 2
    res = evaluate_reconstruction(model, seqs, [0, 1], frames="first-half")
    # The channel-mean baseline: predict each hidden channel by its mean over the test set.
    allx = np.concatenate(seqs)
    base = np.mean([((s[:half, :2] - allx[:, :2].mean(0)) ** 2).mean() for s in seqs])
    assert res["pcc"] > 0.5
    assert res["mse"] < 0.3 * base
    assert len(res["per_sequence"]) == 12
    # Imputation leaves the observed entries untouched.
    obs = np.ones_like(seqs[0], dtype=bool)
    obs[:half, :2] = False
    rec = model.reconstruct(np.where(obs, seqs[0], 0.0), obs)
    np.testing.assert_array_equal(rec[obs], seqs[0][obs])


@pytest.mark.slow
def test_likelihood_and_synthesis_protocols():
    model = _true_model()
    seqs = _draw(model, 2, N_LIK, T_LIK)
    lk = evaluate_likelihood(model, seqs)
    score = model.score(seqs)
    np.testing.assert_allclose(lk["per_frame_log_likelihood"], np.mean(np.asarray(score.log_likelihood) / T_LIK))
    syn, gen = evaluate_synthesis(model, 8, T_GEN, seqs, seed=3)
    assert len(gen) == 8 and gen[0].shape == (T_GEN, D)
    for key in ("ssim_vs_generated", "ssim_vs_reference", "ssim_training", "mmd"):
        assert key in syn
    syn2, gen2 = evaluate_synthesis(model, 8, T_GEN, seqs, seed=3)
    np.testing.assert_array_equal(gen[0], gen2[0])


def test_json_safe_is_strict_json():
    obj = {"a": float("nan"), "b": [np.float64(1.5), np.inf], "c": np.arange(3), "d": np.bool_(True)}
    text = json.dumps(json_safe(obj), allow_nan=False)
    assert json.loads(text) == {"a": None, "b": [1.5, None], "c": [0, 1, 2], "d": True}


def _cli(capsys, *args):
    """``posehmm ARGS`` in-process: its exit code (argparse's ``SystemExit`` included), stdout and stderr."""
    from posehmm.cli.main import main

    capsys.readouterr()
    try:
        rc = main([str(a) for a in args])
    except SystemExit as exc:
        rc = exc.code
    out = capsys.readouterr()
    return SimpleNamespace(returncode=rc, stdout=out.out, stderr=out.err)


# Slow: ~7 s, nearly all compiling the HMM programs at the real running shapes, which no other test
# uses. The same reproduce() pipeline (tables.md beside results.json, the paper's columns) runs in the
# default suite in test_reproduce_extra.py (CRBM rows); the slow reproduce tests there and
# tests/test_adversarial.py run the HMM-family rows end to end on the real data.
@pytest.mark.slow
def test_reproduce_tiny_run_tables_match_json(data_root, tmp_path):
    from posehmm.experiments.reproduce import ReproduceConfig, reproduce

    cfg = ReproduceConfig(states=(3,), table_states=3, seeds=(0,), methods=("hmm",), sweep_methods=("hmm",),
                          actions=("running",), num_generated=4, animate=False)
    res = reproduce(data_root, tmp_path, cfg, log=lambda s: None)
    for name in ("results.json", "tables.md", "table1_pcc.csv", "table1_mse.csv", "table3_ssim.csv",
                 "fig1_running.png"):
        assert (tmp_path / name).is_file(), name
    saved = json.loads((tmp_path / "results.json").read_text())
    entry = saved["actions"]["running"]["table"]["hmm"]
    md = (tmp_path / "tables.md").read_text()
    assert f"{entry['pcc'][0]:.4f}" in md and f"{entry['mse'][0]:.4f}" in md
    assert f"{entry['ssim_vs_generated'][0]:.4f}" in md
    assert "0.4291" in md  # the paper's HMM running PCC beside ours
    assert res["actions"]["running"]["num_test"] >= 2
    assert "mocap.cs.cmu.edu" in md
    rec = saved["actions"]["running"]["table"]["hmm+recommended"]       # the recommended model beside the paper's
    assert f"{rec['pcc'][0]:.4f}" in md and "HMM (deltas 2, standardising)" in md
    assert {r["method"] for r in saved["actions"]["running"]["runs"]} == {"hmm", "hmm+recommended"}


@pytest.fixture(scope="module")
def fitted_model_file(walking_fit):
    """An HHMM-M fitted by ``posehmm fit`` on CMU walking 35_01-35_10 with its preprocessing pipeline
    (the session fixture of conftest.py, whose fit and compiled programs test_cli_fit.py shares)."""
    rc, _, err, path, _ = walking_fit
    assert rc == 0, err
    return path


@pytest.mark.slow
def test_evaluate_cli_on_real_files(fitted_model_file, data_root, tmp_path, capsys):
    amc = data_root / "cmu_mocap" / "asf_amc"
    out = tmp_path / "rec.json"
    r = _cli(capsys, "evaluate", "reconstruction", "--model", str(fitted_model_file), str(amc / "35_09.amc"),
             "--hide", "left_leg", "--json", str(out))
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    for key in ("pcc", "mse", "pcc_std", "mse_std", "per_sequence"):
        assert key in res
    assert np.isfinite(res["pcc"]) and res["mse"] > 0
    assert all(c.startswith(("lfemur", "ltibia", "lfoot", "ltoes", "lhipjoint")) for c in res["hidden_channels"])
    out2 = tmp_path / "ll.json"
    r = _cli(capsys, "evaluate", "likelihood", "--model", str(fitted_model_file), str(amc / "35_09.amc"), "--json",
             str(out2))
    assert r.returncode == 0, r.stderr
    assert np.isfinite(json.loads(out2.read_text())["per_frame_log_likelihood"])


@pytest.mark.slow
def test_evaluate_cli_bad_input(fitted_model_file, data_root, tmp_path, capsys):
    amc = data_root / "cmu_mocap" / "asf_amc"
    out = str(tmp_path / "x.json")
    # A model trained on another skeleton / preprocessing: exp-map channels are not the model's.
    expmap = data_root / "cmu_mocap" / "expmap_convseq2seq" / "test" / "walking" / "walking_1.txt"
    cases = [
        ("evaluate", "reconstruction", "--model", str(fitted_model_file), str(expmap), "--hide", "left_leg", "--json", out),
        ("evaluate", "reconstruction", "--model", str(fitted_model_file), "--hide", "left_leg", "--json", out),
        ("evaluate", "reconstruction", "--model", str(fitted_model_file), str(amc / "35_09.amc"), "--hide", "tail",
         "--json", out),
        ("evaluate", "likelihood", "--model", str(tmp_path / "missing.npz"), str(amc / "35_09.amc"), "--json", out),
    ]
    for args in cases:
        r = _cli(capsys, *args)
        assert r.returncode == 2, (args, r.stderr)
        assert r.stderr.startswith("error: "), r.stderr
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert "Traceback" not in r.stderr


def test_baseline_model_files_load_through_models_io(tmp_path):
    """CRBM/ERD/GPDM files share the model-file format: posehmm.models.io.load opens them and the
    protocols accept them (no likelihood: they have no score)."""
    from posehmm.baselines import CRBM
    from posehmm.models.io import load

    # The data and CRBM settings of test_baselines.py (periodic_motion(4, seed=0), SMALL["crbm"]): the
    # CRBM's training and reconstruction programs compile once for both files.
    rng = np.random.default_rng(0)
    seqs = []
    for _ in range(4):
        phase, period = rng.uniform(0, 2 * np.pi), rng.uniform(18, 22)
        t = np.arange(60)[:, None]
        x = np.sqrt(2) * np.sin(2 * np.pi * t / period + phase + 2 * np.pi * np.arange(6) / 6)
        seqs.append(x + 0.05 * rng.standard_normal(x.shape))
    model = CRBM(num_hidden=16, order=3, learning_rate=1e-2, num_epochs=100, batch_size=32, seed=0).fit(
        seqs, progress=False)
    model.save(tmp_path / "crbm.npz")
    loaded = load(tmp_path / "crbm.npz")
    assert type(loaded) is CRBM
    a = evaluate_reconstruction(model, seqs[:2], [0])
    b = evaluate_reconstruction(loaded, seqs[:2], [0])
    assert a["pcc"] == b["pcc"] and a["mse"] == b["mse"]
    assert a["pcc"] > 0.8


@pytest.mark.slow
def test_fit_cli_baseline_method_round_trip(tmp_path, capsys):
    """``posehmm fit --method crbm`` writes a model file that ``posehmm evaluate`` reads."""
    model = tmp_path / "crbm.npz"
    # --fps 10: a third of the demo frames at 30 fps, so the CRBM's default 200 epochs take well under a second.
    r = _cli(capsys, "fit", "demo", "--method", "crbm", "--fps", "10", "--out", str(model), "--json", "--quiet")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["kind"] == "crbm" and summary["iterations"] > 0 and np.isfinite(summary["objective"])
    from posehmm.models.io import load

    loaded = load(model)
    assert type(loaded).__name__ == "CRBM" and loaded.preprocessing is not None


@pytest.mark.slow
def test_outputs_are_not_private_and_json_dir_is_rejected(fitted_model_file, data_root, tmp_path, capsys):
    """Atomic writers give files the umask's default mode (not mkstemp's 0600); ``--json DIR`` is
    refused without leaving a temporary file."""
    import os

    from posehmm._files import default_file_mode

    assert (os.stat(fitted_model_file).st_mode & 0o777) == default_file_mode()
    d = tmp_path / "jd"
    d.mkdir()
    r = _cli(capsys, "evaluate", "likelihood", "--model", str(fitted_model_file),
             str(data_root / "cmu_mocap" / "asf_amc" / "35_09.amc"), "--json", str(d))
    assert r.returncode == 2 and "is a directory" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["jd"]


def test_reproduce_rejects_bad_settings_before_reading_data(tmp_path, capsys):
    out = tmp_path / "never"
    for args in (["--methods", "hmm", "nosuch"], ["--states", "0"], ["--epochs", "0"], ["--table-states", "0"]):
        r = _cli(capsys, "reproduce", "--data-dir", str(tmp_path), "--out", str(out), *args)
        assert r.returncode == 2 and r.stderr.startswith("error: "), (args, r.stderr)
    assert not out.exists()


def test_loso_folds_hold_out_each_subject_and_keep_back_one_trial_per_training_subject():
    from posehmm.experiments.loso import loso_folds

    folds = loso_folds("walking", ["35_01", "35_02", "35_03", "02_01", "02_02", "16_15"])
    assert [f.held_out for f in folds] == ["02", "16", "35"]
    f02, f16, f35 = folds
    assert f02.cross_subject == ("02_01", "02_02") and f02.same_subject == ("35_03",)
    assert f02.train == ("16_15", "35_01", "35_02")
    assert f16.same_subject == ("02_02", "35_03") and f16.train == ("02_01", "35_01", "35_02")
    assert f35.cross_subject == ("35_01", "35_02", "35_03") and f35.train == ("02_01", "16_15")
    for f in folds:                                     # disjoint, and no held-out subject in training
        assert not set(f.train) & set(f.same_subject) and all(t.split("_")[0] != f.held_out for t in f.train)
    assert loso_folds("boxing", ["13_17"]) == []


@pytest.mark.slow
def test_loso_runs_and_reports_same_and_cross_subject(data_root):
    from posehmm.experiments.loso import LosoConfig, loso_tables, run_loso

    cfg = LosoConfig(actions=("running",), methods=("hmm",), num_states=3, seeds=(0, 1), num_generated=6)
    res = run_loso(data_root, cfg)
    assert [f["held_out"] for f in res["folds"]] == ["02", "09", "35"]
    summary = res["summary"]["running"]
    assert set(summary) == {"hmm", "hmm+centre", "hmm+standardise", "hmm+recommended"}
    for variant in summary.values():
        cross = variant["cross_subject"]["mean"]
        assert -1 <= cross["pcc"] <= 1 and cross["mse"] > 0 and cross["rmse_deg"] > 0
        whole = variant["whole_take"]["mean"]         # the part hidden in every frame: harder than half of it
        assert whole["rmse_deg"] > 0 and whole["num_constant_prediction_channels"] >= 0
    text = loso_tables(res)
    assert "| HMM + centring | cross-subject |" in text and "| HMM + standardising | same-subject |" in text
    assert "| HMM (deltas 2, standardising) | cross-subject |" in text
    assert "| HMM (deltas 2, standardising) | cross, whole take |" in text
    # mean ± std over seeds of each seed's fold mean, recomputed from the runs
    seeds = res["seed_summary"]["running"]["hmm+standardise"]
    runs = [r for r in res["runs"] if r["method"] == "hmm+standardise"]
    per_seed = [np.mean([np.mean([p["cross_subject"]["pcc"] for p in r["parts"].values()])
                         for r in runs if r["seed"] == s]) for s in (0, 1)]
    np.testing.assert_allclose(seeds["pcc_cross"][:2], [np.mean(per_seed), np.std(per_seed)], rtol=1e-12)
    assert seeds["pcc_cross"][2] == 2 and seeds["ll_cross"][0] < 0
    assert all(0 < r["synthesis"]["ssim_vs_generated"] <= 1 for r in runs)
    assert "Mean ± std over seeds" in text and "± " in text


@pytest.mark.slow
def test_collapse_diagnostics_see_a_constant_offset_and_centring_removes_it():
    from posehmm.experiments.loso import collapse_diagnostics
    from posehmm.models import HHMM

    rng = np.random.default_rng(5)
    t = np.arange(40)
    seqs = [np.stack([np.sin(t / 3 + k), np.cos(t / 3 + k), np.sin(t / 5)], axis=1) + 0.05 * rng.normal(size=(40, 3))
            for k in range(6)]
    offset = np.array([0.0, 6.0, 6.0])
    out = {}
    for centre in (False, True):
        model = HHMM(num_states=3, seed=0, max_iter=5, centre=centre).fit(seqs)
        out[centre] = [collapse_diagnostics(model, [s + c for s in seqs[:2]], [0]) for c in (0.0, offset)]
    plain, centred = out[False], out[True]
    assert plain[1]["nearest_state_z"] > 5 * plain[0]["nearest_state_z"]           # the offset is seen ...
    assert centred[1]["nearest_state_z"] == pytest.approx(centred[0]["nearest_state_z"], rel=1e-6)   # ... and removed
    assert 1 <= plain[0]["states_used"] <= 3 and plain[0]["num_sequences"] == 2
