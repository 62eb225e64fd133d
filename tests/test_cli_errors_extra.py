"""User errors of `posehmm score` on models without a prior, and model files holding Python objects."""

from __future__ import annotations

import numpy as np
import pytest

from posehmm.cli.main import main


@pytest.fixture(scope="module")
def hmm_file(tmp_path_factory):
    from posehmm.models.gaussian_hmm import GaussianHMM

    rng = np.random.default_rng(0)
    seqs = [rng.standard_normal((30, 3)) + (t % 2) for t in range(4)]
    path = tmp_path_factory.mktemp("m") / "hmm.npz"
    GaussianHMM(num_states=2, seed=0, max_iter=3).fit(seqs).save(path)
    return path


@pytest.mark.parametrize("flags, name", [(["--mc", "3"], "--mc"),
                                         pytest.param(["--no-adapt"], "--no-adapt", marks=pytest.mark.slow)])
def test_score_refuses_prior_flags_on_a_plain_hmm(hmm_file, capsys, flags, name):
    rc = main(["score", "--model", str(hmm_file), *flags, "demo"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1
    assert err[0].startswith(f"error: {name}: only for hierarchical models") and "hmm model" in err[0]


def test_model_file_with_python_objects_is_refused_without_pickle_jargon(tmp_path, capsys):
    path = tmp_path / "evil.npz"
    np.savez(path, __metadata__=np.array(["{}"]), x=np.array([{"a": 1}], dtype=object))
    rc = main(["score", "--model", str(path), "demo"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert "corrupt or truncated model file" in err and "Python objects" in err and "allow_pickle" not in err


def test_fit_warns_when_files_are_shorter_than_the_window(tmp_path, capsys, data_root):
    amc = data_root / "cmu_mocap" / "asf_amc" / "35_17.amc"  # 167 frames at 120 fps: 42 at 30 fps
    rc = main(["fit", "--method", "hmm", "--states", "2", "--window", "60", "--quiet",
               "--out", str(tmp_path / "m.npz"), str(amc)])
    err = capsys.readouterr().err
    assert rc == 0
    assert "warning: 1 of 1 file(s) have fewer than --window 60 frames at 30 fps" in err and "35_17.amc" in err
