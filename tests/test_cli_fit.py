"""``posehmm fit`` / ``score`` / ``sample``: round trips on the demo data and on real CMU walking.

The commands run in-process (``main([...])``) so compiled code is shared with the other tests; the fit
on real walking is the session fixture ``walking_fit`` (conftest.py), also evaluated by test_experiments.py.
"""

import json

import numpy as np
import pytest

from posehmm.cli.main import build_parser, main

WALK = [f"35_{i:02d}" for i in range(1, 11)]


def run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def walking_files(data_root):
    d = data_root / "cmu_mocap" / "asf_amc"
    return [d / f"{t}.amc" for t in WALK]


@pytest.mark.slow
def test_fit_score_sample_on_real_walking(tmp_path, capsys, data_root, walking_fit):
    rc, out, err, model, files = walking_fit         # fit 35_01-35_10 --states 5 --seed 1 --json
    assert files == walking_files(data_root)
    assert rc == 0, err
    summary = json.loads(out)
    assert summary["method"] == "hhmm-m" and summary["states"] == 5 and summary["num_sequences"] == 10
    assert np.isfinite(summary["objective"]) and summary["iterations"] >= 1 and summary["seconds"] > 0
    assert "fit hhmm-m Q=5" in err                                              # progress on stderr

    # (scoring the training files reuses the compiled MAP-EM of the fit: same batch shape)
    rc, out, err = run(capsys, "score", "--model", model, *files, "--json")
    assert rc == 0, err
    score = json.loads(out)
    per = [r["per_frame_log_likelihood"] for r in score["per_sequence"]]
    assert len(per) == 10 and np.all(np.isfinite(per))
    assert score["per_frame_log_likelihood"] == pytest.approx(np.mean(per))
    assert score["per_sequence"][8]["source"].endswith("35_09.amc")

    rc, out, err = run(capsys, "sample", "--model", model, "--num", 2, "--frames", 16, "--out", tmp_path / "gen",
                       "--seed", 0)
    assert rc == 0, err
    gen = tmp_path / "gen"
    with np.load(gen / "samples.npz", allow_pickle=False) as z:
        assert z["x"].shape == (2, 16, summary["emission_dim"]) and z["channels"].shape[:2] == (2, 16)
        assert np.all(np.isfinite(z["channels"]))
    from posehmm.data.io import read_motion

    back = read_motion(gen / "sample_001.amc", asf=gen / "skeleton.asf")
    # AMC has no rate field and is read at 120 fps: the 16 frames at 30 fps are written as 64 at 120.
    assert back.num_frames == 64 and back.frame_rate == 120 and back.num_channels == 62
    with np.load(gen / "samples.npz", allow_pickle=False) as z:
        names = list(z["channel_names"])
        np.testing.assert_allclose(back.channels[::4], z["channels"][1][:, [names.index(n) for n in back.channel_names]],
                                   atol=1e-6)
    # A second run into the same folder refuses instead of overwriting the first run's files.
    before = (gen / "samples.npz").read_bytes()
    rc, out, err = run(capsys, "sample", "--model", model, "--num", 1, "--frames", 8, "--out", gen)
    assert rc == 2 and "not an empty directory" in err
    assert (gen / "samples.npz").read_bytes() == before


@pytest.mark.slow
@pytest.mark.parametrize("states", [10, 20])
def test_fit_real_walking_more_states(tmp_path, capsys, data_root, states):
    rc, out, err = run(capsys, "fit", *walking_files(data_root), "--states", states, "--out", tmp_path / "m.npz",
                       "--json", "--quiet")
    assert rc == 0, err
    assert np.isfinite(json.loads(out)["objective"])
    rc, out, err = run(capsys, "score", "--model", tmp_path / "m.npz", walking_files(data_root)[0], "--json")
    assert rc == 0 and np.isfinite(json.loads(out)["per_frame_log_likelihood"])


@pytest.mark.slow
def test_demo_data_round_trip_both_methods(tmp_path, capsys):
    for method in ("ml", "hmm"):
        model = tmp_path / f"{method}.npz"
        rc, out, err = run(capsys, "fit", "demo", "--method", method, "--states", 4, "--out", model, "--json", "--quiet")
        assert rc == 0, err
        assert json.loads(out)["kind"] == ("hhmm-m" if method == "ml" else "hmm")
        rc, out, err = run(capsys, "score", "--model", model, "demo", "--json")
        assert rc == 0 and np.isfinite(json.loads(out)["per_frame_log_likelihood"])


def test_user_errors_are_one_line(tmp_path, capsys):
    rc, out, err = run(capsys, "fit", "demo", "--states", 0, "--out", tmp_path / "m.npz")
    assert rc == 2 and err.startswith("error: ") and len(err.strip().splitlines()) == 1
    rc, out, err = run(capsys, "fit", tmp_path / "missing.amc", "--out", tmp_path / "m.npz")
    assert rc == 2 and err.startswith("error: ") and "missing.amc" in err
    rc, out, err = run(capsys, "fit", "demo", "--out", tmp_path / "no" / "such" / "m.npz")
    assert rc == 2 and err.startswith("error: ")
    bad = tmp_path / "bad.npz"
    bad.write_text("not a model")
    rc, out, err = run(capsys, "score", "--model", bad, "demo", "--json")
    assert rc == 2 and err.startswith("error: ") and "bad.npz" in err
    rc, out, err = run(capsys, "sample", "--model", bad, "--out", tmp_path / "gen")
    assert rc == 2 and err.startswith("error: ")
    assert main(["fit", "demo", "--method", "nope", "--out", str(tmp_path / "m.npz")]) == 2


def test_method_dispatch_is_extensible(monkeypatch):
    """A kind registered with the registry is a --method choice and is built by registry.create."""
    from posehmm import registry
    from posehmm.models.gaussian_hmm import GaussianHMM

    monkeypatch.setattr(registry, "_KINDS", dict(registry._KINDS))
    monkeypatch.setattr(registry, "_ALIASES", dict(registry._ALIASES))
    monkeypatch.setattr(registry, "_CLASSES", dict(registry._CLASSES))
    registry.declare("my-hmm", "posehmm.models.gaussian_hmm:GaussianHMM", label="Mine", aliases=("mine",))
    assert registry.model_class("mine") is GaussianHMM and registry.canonical("mine") == "my-hmm"
    assert isinstance(registry.create("my-hmm", num_states=3, seed=0), GaussianHMM)
    parser = build_parser()
    args = parser.parse_args(["fit", "demo", "--method", "mine", "--out", "m.npz"])
    assert args.method == "mine"
    args = parser.parse_args(["fit", "demo", "--method", "adversarial", "--out", "m.npz"])
    assert args.method == "adversarial" and registry.canonical(args.method) == "hhmm-a"
    help_text = parser.format_help()
    assert "fit" in help_text and "score" in help_text and "sample" in help_text

def test_fit_starts_from_the_recommended_settings_and_paper_gives_the_papers(tmp_path, capsys):
    """Without flags ``fit`` uses the kind's recommended options (registry); ``--paper`` the paper's
    model; any flag given overrides either; ``--subject-offset`` asks for the subject level instead of
    the recommended per-sequence transform; ``--scale-floor`` needs one of them."""
    from posehmm import registry
    from posehmm.models import load

    rec = registry.info("hmm").recommended
    assert rec == {"deltas": 2, "centre": True, "scale_floor": 1.0}
    assert registry.info("hhmm-m").recommended == {**rec, "eb_expectations": True}
    off = {"centre": False, "scale_floor": 0.0}
    cases = [((), {**rec, "subject_offset": False}),
             (("--paper",), {"deltas": 0, "subject_offset": False, **off}),
             (("--paper", "--deltas", "1"), {"deltas": 1, "subject_offset": False, **off}),
             (("--no-centre",), {"deltas": 2, "subject_offset": False, **off}),
             (("--subject-offset",), {"deltas": 2, "subject_offset": True, **off}),
             (("--no-centre", "--subject-offset"), {"deltas": 2, "subject_offset": True, **off}),
             (("--subject-offset", "--scale-floor", "1"), {"deltas": 2, "subject_offset": True, "centre": False,
                                                           "scale_floor": 1.0}),
             (("--deltas", "0", "--scale-floor", "2"), {"deltas": 0, "centre": True, "scale_floor": 2.0})]
    for i, (flags, want) in enumerate(cases):
        out = tmp_path / f"m{i}.npz"
        rc, _, err = run(capsys, "fit", "demo", "--method", "hmm", "--states", "2", "--quiet", *flags, "--out", out)
        assert rc == 0, err
        config = load(out).config
        assert {k: getattr(config, k) for k in want} == want, flags
