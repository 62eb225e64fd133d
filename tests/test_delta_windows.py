"""User-given dynamic regression windows (``delta_windows``, ``fit --delta-windows``) for the HMM family
(HHMM-A's: tests/test_adversarial_dynamic.py)."""

import numpy as np
import pytest

from posehmm.configs.hmm import EBConfig, HMMConfig, parse_windows
from posehmm.errors import InvalidValueError
from posehmm.models import HHMM, GaussianHMM, dynamic

from cli_helpers import run


def walks(n=4, t=30, seed=0):
    rng = np.random.default_rng(seed)
    return [np.sin(np.arange(t) / 3 + i)[:, None] * np.array([1.0, 0.5]) + 0.1 * rng.normal(size=(t, 2))
            for i in range(n)]


def test_features_of_custom_windows_are_the_hand_computed_regressions():
    """Each dynamic column is sum_k w_k c_{t + k - h}, on the frames where every window fits."""
    x = np.random.default_rng(1).normal(size=(12, 2))
    windows = parse_windows("-0.2,-0.1,0,0.1,0.2;1,-2,1")
    f = dynamic.training_features([x], windows)[0]
    h = 2
    assert f.shape == (12 - 2 * h, 6)
    for t in range(h, 12 - h):
        want_d = sum(w * x[t + k - 2] for k, w in enumerate(windows[0]))
        want_dd = x[t - 1] - 2 * x[t] + x[t + 1]
        np.testing.assert_allclose(f[t - h], np.concatenate([x[t], want_d, want_dd]), rtol=1e-12, atol=1e-15)


def test_htss_windows_are_the_default_order():
    from posehmm.configs.hmm import dynamic_order
    from posehmm.hmm import trajectory as tr

    assert dynamic_order(HMMConfig(deltas=2, delta_windows="-0.5,0,0.5;1,-2,1")) == 2
    assert dynamic_order(HMMConfig(deltas=1, delta_windows="-0.5, 0, 0.5")) == 1
    wide = dynamic_order(HMMConfig(deltas=1, delta_windows="-0.2,-0.1,0,0.1,0.2"))
    assert tr.delta_windows(wide) == ((1.0,), (-0.2, -0.1, 0.0, 0.1, 0.2))
    assert tr.delta_windows(2) == ((1.0,),) + tuple(tuple(w) for w in tr.DELTA_WINDOWS[1:])


@pytest.mark.parametrize("cls", [GaussianHMM, HHMM])
def test_htss_windows_given_explicitly_are_the_default_and_others_change_the_model(cls, tmp_path):
    seqs = walks()
    obs = np.ones((30, 2), bool)
    obs[:15, 0] = False
    hts = cls(num_states=2, deltas=2, max_iter=3).fit(seqs)
    same = cls(num_states=2, deltas=2, max_iter=3, delta_windows="-0.5,0,0.5;1,-2,1").fit(seqs)
    np.testing.assert_array_equal(same.reconstruct(seqs[0], obs), hts.reconstruct(seqs[0], obs))
    np.testing.assert_array_equal(same.sample(0, 2, 12).x, hts.sample(0, 2, 12).x)
    hts1 = cls(num_states=2, deltas=1, max_iter=3).fit(seqs)
    wide = cls(num_states=2, deltas=1, max_iter=3, delta_windows="-0.2,-0.1,0,0.1,0.2").fit(seqs)
    rec = wide.reconstruct(seqs[0], obs)
    np.testing.assert_array_equal(rec[obs], seqs[0][obs])
    # the windows reach the model: the same deltas with HTS's window give another model
    assert np.all(np.isfinite(rec)) and not np.allclose(rec, hts1.reconstruct(seqs[0], obs))
    assert not np.allclose(wide.sample(0, 2, 12).x, hts1.sample(0, 2, 12).x)
    wide.save(tmp_path / "w.npz")
    back = cls.load(tmp_path / "w.npz")
    assert back.config.delta_windows == "-0.2,-0.1,0,0.1,0.2"
    np.testing.assert_array_equal(back.reconstruct(seqs[0], obs), rec)


@pytest.mark.parametrize("text, deltas, why", [
    ("-0.5,0.5", 1, "odd number"), ("a,b,c", 1, "not comma-separated"), ("0,0,0", 1, "not all zero"),
    (",".join(["0.1"] * 17), 1, "at most 15"), ("-0.5,0,0.5", 2, "one window per delta"),
    ("-0.5,0,inf", 1, "finite"), ("0.25,0.5,0.25", 1, "sum to 0")])
def test_bad_windows_are_refused_with_the_reason(text, deltas, why):
    for config in (EBConfig, HMMConfig):
        with pytest.raises(InvalidValueError, match=why):
            config(deltas=deltas, delta_windows=text)


@pytest.mark.slow
def test_fit_flag_sets_one_delta_per_window(tmp_path, capsys):
    from posehmm.models import load

    out = tmp_path / "m.npz"
    rc, _, err = run(capsys, "fit", "demo", "--method", "hmm", "--states", "2", "--quiet",
                     "--delta-windows=-0.25,-0.25,0,0.25,0.25", "--out", out)
    assert rc == 0, err
    config = load(out).config
    assert config.deltas == 1 and config.delta_windows == "-0.25,-0.25,0,0.25,0.25"
    rc, _, err = run(capsys, "fit", "demo", "--method", "hmm", "--deltas", "2", "--delta-windows=-0.5,0,0.5",
                     "--out", tmp_path / "a.npz")
    assert rc == 2 and "one window per delta" in err
