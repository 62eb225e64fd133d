"""The command line never destroys a user's file, never crashes, and speaks one dialect.

Quick checks (the output policy, flags checked by the parser before JAX loads, the --json
dialect, atomic folders) are in the default suite; the matrix of model kinds x commands, Ctrl-C
in real runs and the AMC frame-rate round trip train models and are marked slow.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cli_helpers import CLI, one_error_line, run


def _mocap_copy(tmp_path) -> list[Path]:
    files = [tmp_path / "35_09.amc", tmp_path / "35_10.amc"]
    for f in files:
        f.write_text("#!OML:ASF\n:FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\n")
    return files


# ---------------------------------------------------------------------------------------- output policy

def test_no_command_writes_over_its_inputs(tmp_path, capsys):
    """The measured data loss: --json and --out naming an input are refused, and the input survives."""
    files = _mocap_copy(tmp_path)
    before = [f.read_bytes() for f in files]
    model = tmp_path / "walk.npz"
    model.write_bytes(b"model bytes")
    cases = [
        (["evaluate", "likelihood", "--model", model, "--json", *files], ".json"),           # --json ate 35_09.amc
        (["fit", files[0], "--out", files[0]], ".npz"),                                       # --out = the training file
        (["score", "--model", model, files[0], "--json", model], ".json"),
        (["animate", files[0], "--out", files[0]], ".gif"),
        (["sample", "--model", model, "--out", tmp_path, "--force"], "holds the input"),      # folder holding an input
    ]
    for argv, expected in cases:
        rc, out, err = run(capsys, *argv)
        assert rc == 2 and expected in one_error_line(err), (argv, err)
    assert [f.read_bytes() for f in files] == before and model.read_bytes() == b"model bytes"
    walk_json = tmp_path / "walk.json"
    walk_json.write_text("{}")
    rc, out, err = run(capsys, "evaluate", "likelihood", "--model", model, walk_json, "--json", walk_json)
    assert rc == 2 and "is one of the inputs" in one_error_line(err) and walk_json.read_text() == "{}"


def test_existing_outputs_need_force(tmp_path, capsys):
    model = tmp_path / "m.npz"
    model.write_bytes(b"keep me")
    rc, out, err = run(capsys, "fit", "demo", "--out", model)
    assert rc == 2 and "exists" in one_error_line(err) and "--force" in err and model.read_bytes() == b"keep me"
    gif = tmp_path / "a.gif"
    gif.write_bytes(b"old")
    rc, out, err = run(capsys, "demo", "--out", gif)
    assert rc == 2 and "--force" in one_error_line(err) and gif.read_bytes() == b"old"
    full = tmp_path / "full"
    full.mkdir()
    (full / "x.txt").write_text("x")
    rc, out, err = run(capsys, "sample", "--model", model, "--out", full)
    assert rc == 2 and "not an empty directory" in one_error_line(err) and (full / "x.txt").exists()


def test_transform_flags_need_a_kind_that_has_them(tmp_path, capsys):
    for off in (("--paper",), ("--no-centre",)):
        rc, out, err = run(capsys, "fit", "demo", *off, "--scale-floor", "1", "--out", tmp_path / "m.npz")
        assert rc == 2 and "--scale-floor: only with the per-sequence transform" in one_error_line(err)
    rc, out, err = run(capsys, "fit", "demo", "--subject-offset", "--centre", "--out", tmp_path / "m.npz")
    assert rc == 2 and "subject_offset replaces centre" in one_error_line(err)
    rc, out, err = run(capsys, "fit", "demo", "--method", "hhmm-a", "--subject-offset", "--out", tmp_path / "m.npz")
    assert rc == 2 and "HHMM-A does not learn the subject level" in one_error_line(err)
    rc, out, err = run(capsys, "fit", "demo", "--method", "crbm", "--centre", "--out", tmp_path / "m.npz")
    assert rc == 2 and "--centre: only for hmm, hhmm-m, hhmm-a, not crbm" in one_error_line(err)
    rc, out, err = run(capsys, "fit", "demo", "--method", "gpdm", "--centre", "--out", tmp_path / "m.npz")
    assert rc == 2 and "--centre: only for hmm, hhmm-m, hhmm-a, not gpdm" in one_error_line(err)
    from posehmm.errors import InvalidValueError
    from posehmm.models import HHMM, AdversarialHHMM

    start = HHMM(num_states=2, max_iter=2).fit([np.random.default_rng(0).normal(size=(20, 2)) for _ in range(3)])
    with pytest.raises(InvalidValueError, match="the start must see the same transform"):
        AdversarialHHMM(num_states=2, centre=True, epochs=1).fit(
            [np.random.default_rng(0).normal(size=(20, 2)) for _ in range(3)], init=start)


def test_resume_without_a_checkpoint_is_an_error(tmp_path, capsys):
    rc, out, err = run(capsys, "fit", "demo", "--method", "adversarial", "--resume", "--out", tmp_path / "a.npz")
    assert rc == 2 and "no checkpoint" in one_error_line(err)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_help_states_the_policy():
    from posehmm.cli.main import build_parser

    parser = build_parser()
    sub = parser._subparsers._group_actions[0].choices
    for command in ("fit", "sample", "demo", "animate", "reproduce"):
        assert "--force" in sub[command].format_help() and "never one of the inputs" in " ".join(
            sub[command].format_help().split()), command


def test_atomic_folder_appears_whole_or_not_at_all(tmp_path):
    from posehmm._files import atomic_dir

    out = tmp_path / "gen"
    with pytest.raises(KeyboardInterrupt):
        with atomic_dir(out) as tmp:
            (tmp / "sample_000.amc").write_text("partial")
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []
    out.mkdir()
    (out / "old.txt").write_text("old")
    with atomic_dir(out) as tmp:
        (tmp / "new.txt").write_text("new")
        assert (out / "old.txt").exists() and not (out / "new.txt").exists()
    assert sorted(p.name for p in out.iterdir()) == ["new.txt"] and len(list(tmp_path.iterdir())) == 1


def test_an_interrupt_removes_the_outputs_being_written(tmp_path):
    """What the CLI's SIGINT handler runs before it exits: every temporary output goes."""
    from posehmm import _files

    with pytest.raises(FileNotFoundError):
        with _files.atomic_dir(tmp_path / "gen") as d:
            (d / "sample_000.amc").write_text("x")
            with _files.atomic_path(d / "samples.gif") as gif:
                gif.write_bytes(b"GIF89a")
                _files.remove_partial_outputs()
                assert not d.exists()
    assert list(tmp_path.iterdir()) == [] and not _files._PARTIAL


# ------------------------------------------------------------------------------------------ flag checks

BAD_FLAGS = [
    (["fit", "demo", "--states", "1", "--out", "m.npz"], "--states must be >= 2, got 1"),
    (["fit", "demo", "--fps", "0", "--out", "m.npz"], "--fps must be > 0, got 0"),
    (["fit", "demo", "--window", "1", "--out", "m.npz"], "--window must be >= 2, got 1"),
    (["fit", "demo", "--method", "adversarial", "--epochs", "0", "--out", "m.npz"], "--epochs must be >= 1"),
    (["animate", "x.amc", "--out", "a.gif", "--dpi", "0"], "--dpi must be between 20 and 1200, got 0"),
    (["animate", "x.amc", "--out", "a.gif", "--dpi", "-5"], "--dpi must be between 20 and 1200"),
    (["animate", "x.amc", "--out", "a.gif", "--dpi", "1"], "--dpi must be between 20 and 1200, got 1"),
    (["animate", "x.amc", "--out", "a.gif", "--fps", "0"], "--fps must be > 0"),
    (["sample", "--model", "m.npz", "--out", "d", "--num", "0"], "--num must be >= 1"),
    (["evaluate", "synthesis", "--model", "m.npz", "--frames", "3"], "--frames must be between 7 and 10000, got 3"),
    (["score", "--model", "m.npz", "demo", "--mc", "-1"], "--mc must be between 0 and 1000, got -1"),
    (["data", "info", "x.amc", "--fps", "nan"], "--fps/--frame-rate must be > 0"),
    (["reproduce", "--data-dir", ".", "--out", "r", "--seeds", "-1"], "--seeds must be between 0 and 9223372036854775807 (2**63 - 1), got -1"),
    (["fit", "demo", "--centre", "--scale-floor", "0", "--out", "m.npz"], "--scale-floor must be > 0"),
]


def test_bad_flags_are_refused_by_the_parser_before_jax_loads(tmp_path):
    """Every bad value names its flag, exits 2 with one line, and costs no JAX import."""
    script = ("import json, sys\nfrom posehmm.cli.main import main\nout = []\n"
              f"for argv, _ in {BAD_FLAGS!r}:\n"
              "    out.append((main(argv), 'jax' in sys.modules))\n"
              "print(json.dumps(out))\n")
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert r.returncode == 0, r.stderr
    results = json.loads(r.stdout)
    errors = r.stderr.strip().splitlines()
    assert len(errors) == len(BAD_FLAGS)
    for (argv, expected), (rc, jax_loaded), line in zip(BAD_FLAGS, results, errors):
        assert rc == 2 and not jax_loaded and line.startswith("error: ") and expected in line, (argv, line)


def test_one_dialect_aliases(tmp_path):
    from posehmm.cli.main import build_parser

    p = build_parser()
    a = p.parse_args(["data", "info", "x.amc", "--frame-rate", "60", "--json"])
    assert a.fps == 60.0 and a.json == "-"
    a = p.parse_args(["evaluate", "reconstruction", "--model", "m.npz", "x.amc", "--hide", "left_leg", "--frames", "all"])
    assert a.hide_frames == "all" and a.json is None
    a = p.parse_args(["data", "download", "cmu", "--subjects", "35", "--dest", "d", "--no-progress"])
    assert a.quiet
    for argv in (["fit", "demo", "--out", "m.npz"], ["score", "--model", "m.npz", "demo"],
                 ["evaluate", "likelihood", "--model", "m.npz", "x.amc"], ["sample", "--model", "m.npz", "--out", "d"]):
        a = p.parse_args(argv + ["--quiet"])
        assert a.quiet, argv
        assert p.parse_args(argv + ["--json", "r.json"] if argv[0] != "sample" else argv).__dict__.get("json") in (
            "r.json", None)


def test_progress_in_a_log_is_one_plain_line(capsys):
    """Redirected stderr: no carriage returns or escape codes, one summary line at a clean end, none on error."""
    from posehmm._progress import progress_bar

    with progress_bar(desc="fit hmm Q=3", unit="iter") as bar:
        for it in range(4):
            bar.n = it + 1
            bar.set_postfix(objective=f"{-10.0 * it:.3g}")
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "\r" not in err and "\x1b" not in err
    assert err.startswith("fit hmm Q=3: 4 iter in ") and "objective=-30" in err
    with pytest.raises(KeyboardInterrupt):
        bar = progress_bar(desc="x", total=3)
        try:
            raise KeyboardInterrupt
        finally:
            bar.close()
    assert capsys.readouterr().err == ""


# ------------------------------------------------------------------------- every kind in every command

def _train(kind, seqs):
    from posehmm.baselines import CRBM, ERD, GPDM
    from posehmm.models import AdversarialHHMM, GaussianHMM, HHMM

    if kind == "hmm":
        return GaussianHMM(num_states=3, seed=0, max_iter=3).fit(seqs)
    if kind == "hhmm-m":
        return HHMM(num_states=3, seed=0, max_iter=2).fit(seqs)
    if kind == "hhmm-a":
        return AdversarialHHMM(num_states=3, seed=0, max_iter=2, epochs=1).fit(seqs)
    if kind == "crbm":
        return CRBM(num_hidden=8, num_epochs=2, seed=0).fit(seqs, progress=False)
    if kind == "erd":
        return ERD(num_hidden=8, num_layers=1, encoder_sizes=(8,), decoder_sizes=(8,), window=10, num_steps=4,
                   seed=0).fit(seqs, progress=False)
    if kind == "tsbn":
        from posehmm.baselines import TSBN

        return TSBN(num_hidden=8, num_epochs=2, seed=0).fit(seqs, progress=False)
    assert kind == "gpdm", kind
    return GPDM(num_iters=3, recon_iters=3, seed=0).fit(seqs, progress=False)


@pytest.fixture(scope="module")
def kind_files(tmp_path_factory):
    """One small model file of every registered kind, trained on the demo data, with its pipeline
    and training skeleton stored as ``posehmm fit`` stores them; plus demo motion as AMC files."""
    from posehmm import registry
    from posehmm.data.io import skeleton_record
    from posehmm.data.preprocess import Pipeline, PreprocessConfig
    from posehmm.data.writers import write_amc
    from posehmm.datasets import demo_dataset

    d = tmp_path_factory.mktemp("kinds")
    motions = demo_dataset(subjects=(1, 2), trials=1, seconds=2.0)
    pipeline = Pipeline.fit(motions, PreprocessConfig(target_fps=30.0, window=24))
    seqs = [np.asarray(s) for s in pipeline.transform_many(motions)]
    files = {}
    for kind in registry.kinds():
        model = _train(kind, seqs)
        model.data_info = {"files": ["demo"], "skeleton": skeleton_record(motions[0])}
        model.save(d / f"{kind}.npz", preprocessing=pipeline.to_dict())
        files[kind] = d / f"{kind}.npz"
    amc = d / "walk_01.amc"
    write_amc(amc, motions[0], asf_path=d / "walk.asf")
    return files, amc, d / "walk.asf"


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["hmm", "hhmm-m", "hhmm-a", "crbm", "erd", "gpdm", "tsbn"])
def test_every_kind_in_every_command(kind, kind_files, tmp_path, capsys):
    files, amc, asf = kind_files
    model = files[kind]
    from posehmm import registry

    has_likelihood = registry.model_class(kind).has_likelihood
    rc, out, err = run(capsys, "score", "--model", model, amc, "--asf", asf, "--json", "--quiet")
    if has_likelihood:
        assert rc == 0 and np.isfinite(json.loads(out)["per_frame_log_likelihood"]), err
    else:
        assert rc == 2 and "has no likelihood to score" in one_error_line(err) and "hhmm-m" in err
    rc, out, err = run(capsys, "evaluate", "likelihood", "--model", model, amc, "--asf", asf, "--quiet")
    assert (rc == 0) == has_likelihood, err
    if not has_likelihood:
        assert "defines no likelihood" in one_error_line(err)
    rec = tmp_path / "rec.json"
    rc, out, err = run(capsys, "evaluate", "reconstruction", "--model", model, amc, "--asf", asf, "--hide",
                       "left_leg", "--json", rec, "--quiet")
    scores = json.loads(rec.read_text())
    assert rc == 0 and np.isfinite(scores["mse"]) and scores["rmse_deg"] > 0, err
    assert all(s["rmse_deg"] > 0 for s in scores["per_sequence"])
    rc, out, err = run(capsys, "evaluate", "synthesis", "--model", model, "--num", 3, "--frames", 10, "--json",
                       "--quiet")
    assert rc == 0 and 0 < json.loads(out)["ssim_vs_generated"] <= 1, err
    if kind == "hhmm-m":                                       # the pictures of a reconstruction
        rc, out, err = run(capsys, "evaluate", "reconstruction", "--model", model, amc, "--asf", asf, "--hide",
                           "right_arm", "--plot", tmp_path / "rec.svg", "--animate", tmp_path / "rec.gif", "--quiet")
        assert rc == 0 and (tmp_path / "rec.svg").stat().st_size > 0 and (tmp_path / "rec.gif").stat().st_size > 0, err
    gen = tmp_path / "gen"
    rc, out, err = run(capsys, "sample", "--model", model, "--num", 2, "--frames", 8, "--out", gen, "--quiet")
    assert rc == 0, err
    assert sorted(p.name for p in gen.iterdir()) == ["sample_000.amc", "sample_001.amc", "samples.npz", "skeleton.asf"]
    with np.load(gen / "samples.npz") as z:
        assert z["x"].shape[:2] == (2, 8) and ("states" in z.files) == registry.info(kind).uses_states


@pytest.mark.slow
def test_amc_samples_play_at_the_right_speed(kind_files, tmp_path, capsys):
    """AMC has no rate field (read as 120 fps): sample writes 120 fps frames; data info agrees."""
    files, _, _ = kind_files
    gen = tmp_path / "gen"
    rc, out, err = run(capsys, "sample", "--model", files["hmm"], "--num", 1, "--frames", 30, "--out", gen, "--quiet")
    assert rc == 0, err
    rc, out, err = run(capsys, "data", "info", gen / "sample_000.amc", "--json")
    info = json.loads(out)
    assert rc == 0 and info["frame_rate"] == 120.0 and info["num_frames"] == 120
    assert info["duration"] == pytest.approx(30 / 30.0)
    with np.load(gen / "samples.npz") as z:                      # the model-rate channels, as sampled
        model_rate = z["channels"][0]
    from posehmm.data.io import read_motion

    m = read_motion(gen / "sample_000.amc")
    j = m.channel_names.index("lfemur_rx")
    np.testing.assert_allclose(m.channels[::4, j], model_rate[:, j], atol=1e-6)   # every 4th frame: the sample


def _interrupt(argv, cwd, after: float):
    """Run the real command, send SIGINT after ``after`` seconds; returns the finished process."""
    p = subprocess.Popen(CLI + argv, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(after)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    return p.returncode, out, err


@pytest.mark.slow
@pytest.mark.parametrize("method, after", [("hhmm-m", 3.0), ("adversarial", 9.0)])
def test_ctrl_c_exits_130_with_one_line_and_no_output(method, after, tmp_path, data_root):
    """The measured crash: Ctrl-C during a fit died of SIGSEGV (exit 139) after its error line."""
    walks = [str(data_root / "cmu_mocap" / "asf_amc" / f"35_0{i}.amc") for i in range(1, 9)]
    argv = ["fit", *walks, "--method", method, "--states", "10", "--out", "m.npz", "--quiet"]
    if method == "adversarial":
        argv += ["--epochs", "500"]
    rc, out, err = _interrupt(argv, tmp_path, after)
    assert rc == 130, (rc, err)
    assert err.strip().splitlines() == ["error: interrupted"], err
    names = sorted(p.name for p in tmp_path.iterdir())
    assert "m.npz" not in names and not [n for n in names if n.endswith(".tmp")], names
    if method == "adversarial" and names:                      # the checkpoint is kept for --resume
        assert names == ["m.npz.checkpoint"]
        assert (tmp_path / "m.npz.checkpoint" / "adversarial_checkpoint.npz").exists()


@pytest.mark.slow
def test_ctrl_c_during_sample_gif_leaves_no_folder(kind_files, tmp_path):
    """The measured half-written output: Ctrl-C while the GIF was written left a partial folder."""
    files, _, _ = kind_files
    argv = ["sample", "--model", str(files["hmm"]), "--num", "4", "--frames", "3000", "--gif", "--out", "gen"]
    rc, out, err = _interrupt(argv, tmp_path, 6.0)
    assert rc == 130 and err.strip().splitlines()[-1] == "error: interrupted", (rc, err)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_progress_of_a_real_fit_in_a_log(tmp_path):
    r = subprocess.run(CLI + ["fit", "demo", "--method", "hmm", "--states", "3", "--out", "m.npz"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "\r" not in r.stderr and "\x1b" not in r.stderr
    line = [ln for ln in r.stderr.splitlines() if ln.startswith("fit hmm Q=3: ")]
    summary = r.stdout.strip().splitlines()[-1]
    iterations = int(summary.split(" iterations")[0].rsplit(" ", 1)[1])
    assert len(line) == 1 and line[0].startswith(f"fit hmm Q=3: {iterations} iter"), (r.stderr, summary)
    assert os.path.exists(tmp_path / "m.npz")
