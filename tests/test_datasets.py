"""posehmm.datasets: action tables, file lookup, missing-file errors, mocap6 segments, demo data."""

from __future__ import annotations

import numpy as np
import pytest

from posehmm import datasets
from posehmm.datasets import cmu_trials, demo_dataset, label_segments, load_cmu
from posehmm.errors import DataFormatError, InvalidValueError


def test_cmu_action_table():
    walk = cmu_trials("walking")
    assert [t for t in walk if t.startswith("35_")] == [f"35_{i:02d}" for i in [*range(1, 17), *range(28, 35)]]
    assert walk[-3:] == ["02_01", "02_02", "16_15"] and "35_17" not in walk    # three subjects (LOSO)
    assert cmu_trials("run") == [f"35_{i:02d}" for i in range(17, 27)] + ["09_07", "02_03"]
    assert cmu_trials("boxing") == ["13_17", "02_05"]
    assert cmu_trials("walking", subjects=[2]) == ["02_01", "02_02"]
    assert cmu_trials("running", subjects=[35], trials=[17, 18, 40]) == ["35_17", "35_18"]
    assert cmu_trials("jumping_jacks") == ["13_29", "13_30", "14_14"]
    with pytest.raises(InvalidValueError, match="unknown CMU action"):
        cmu_trials("dancing")


def test_label_segments_closed_form():
    labels = np.array([1, 1, 2, 2, 2, 1, 3, 1, 1])
    assert label_segments(labels, 1, 12, 106) == [(0, 24), (60, 72), (84, 106)]
    assert label_segments(labels, 1, 12, 106, min_frames=20) == [(0, 24), (84, 106)]
    assert label_segments(labels, 2, 12, 106) == [(24, 60)]
    assert label_segments(labels, 9, 12, 106) == []


def test_load_cmu_by_action_real(data_root):
    walks = load_cmu("walking", root=data_root)
    assert [m.meta["trial"] for m in walks] == [f"35_{i:02d}" for i in range(1, 11)] + ["02_01", "02_02", "16_15"]
    assert {m.num_channels for m in walks} == {62} and walks[0].num_frames == 358
    assert all(m.meta["action"] == "walking" and m.frame_rate == 120.0 for m in walks)
    assert walks[-2].meta["asf"].endswith("02.asf") and walks[0].meta["asf"].endswith("35.asf")
    assert walks[-1].meta["asf"].endswith("16.asf") and walks[-1].num_frames == 471
    runs = load_cmu("run", root=data_root, subjects=[9])
    assert [(m.meta["trial"], m.num_frames) for m in runs] == [("09_07", 138)]


def test_missing_files_are_listed(data_root, tmp_path):
    with pytest.raises(DataFormatError, match=r"35_11\.amc \(looked in .*asf_amc"):
        load_cmu("walking", root=data_root, trials=[1, 11])
    with pytest.raises(DataFormatError, match=r"missing CMU boxing trials: 13_17\.amc"):
        load_cmu("boxing", root=tmp_path)
    with pytest.raises(DataFormatError, match="nothing.amc"):
        load_cmu(files=[tmp_path / "nothing.amc"])
    with pytest.raises(DataFormatError, match="not a folder"):
        load_cmu("walking", root=tmp_path / "absent")


def test_root_from_env_and_site_layout_with_fallback_asf(data_root, tmp_path, monkeypatch):
    """CMU site layout (subjects/NN/), an AMC without its ASF falls back to 35.asf."""
    src = data_root / "cmu_mocap" / "asf_amc"
    (tmp_path / "subjects" / "35").mkdir(parents=True)
    (tmp_path / "subjects" / "09").mkdir(parents=True)
    for name in ("35.asf", "35_17.amc"):
        (tmp_path / "subjects" / "35" / name).symlink_to(src / name)
    (tmp_path / "subjects" / "09" / "09_07.amc").symlink_to(src / "09_07.amc")
    monkeypatch.setenv("POSEHMM_DATA", str(tmp_path))
    runs = load_cmu("running")
    assert [m.meta["trial"] for m in runs] == ["35_17", "09_07"]
    assert runs[1].meta["asf_fallback"] is True and runs[1].meta["asf"].endswith("35.asf")
    assert runs[0].meta["asf_fallback"] is False
    direct = load_cmu(files=[src / "35_17.amc"])
    np.testing.assert_array_equal(direct[0].channels, runs[0].channels)
    assert direct[0].meta["action"] == "running"


def test_mocap6_segments_real(data_root):
    jj = load_cmu("jumping_jacks", root=data_root, trials=[30])
    assert [(m.meta["trial"], m.meta["frames"]) for m in jj] == [("13_30", (0, 216))]
    assert jj[0].meta["label"] == "JumpJack" and jj[0].meta["action"] == "jumping_jacks"
    full = load_cmu(files=[data_root / "cmu_mocap" / "mocap6" / "amc" / "13_30.amc"])[0]
    np.testing.assert_array_equal(jj[0].channels, full.channels[:216])
    jog = load_cmu("jogging", root=data_root, subjects=[14])  # 14_14 has no ASF of its own
    assert [(m.meta["trial"], m.meta["frames"]) for m in jog] == [("14_14", (456, 1044))]
    assert jog[0].meta["asf_fallback"] is True and jog[0].meta["asf"].endswith("35.asf")


def test_load_expmap_real(data_root):
    pytest.importorskip("posehmm.data.expmap")
    test_walk = datasets.load_expmap("walking", root=data_root, split="test")
    assert len(test_walk) == 1 and test_walk[0].num_frames == 358
    train_jump = datasets.load_expmap("jumping", root=data_root, split="train")
    assert [m.num_frames for m in train_jump] == [415, 1504, 426, 336, 351]
    with pytest.raises(DataFormatError, match="missing exp-map boxing"):
        datasets.load_expmap("boxing", root=data_root)


def test_load_mhad_real(data_root):
    pytest.importorskip("posehmm.data.mhad")
    ms = datasets.load_mhad("jumping", root=data_root)
    assert len(ms) == 1 and ms[0].num_frames == 2799 and ms[0].num_channels == 129
    assert ms[0].meta["subject"] == 1 and ms[0].meta["rep"] == 1
    with pytest.raises(DataFormatError, match=r"moc_s01_a02_r01\.txt"):
        datasets.load_mhad("jumping_jacks", root=data_root)
    with pytest.raises(DataFormatError, match=r"moc_s01_a01_r02\.txt"):
        datasets.load_mhad(1, root=data_root, subjects=[1], reps=[1, 2])


def test_demo_dataset_is_synthetic_and_deterministic():
    a = demo_dataset("walk", subjects=(1, 2), trials=1, seconds=1.0)
    b = demo_dataset("walking", subjects=(1, 2), trials=1, seconds=1.0)
    assert len(a) == 2 and all(m.meta["synthetic"] for m in a)
    np.testing.assert_array_equal(a[1].channels, b[1].channels)
    with pytest.raises(InvalidValueError):
        demo_dataset("boxing")
