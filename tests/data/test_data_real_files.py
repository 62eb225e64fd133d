"""Every known real mocap file under ../shared/data: frame counts, kinematics, round trips.

The data set may grow: files not listed here are allowed, but every listed one must be present.
"""

from pathlib import Path

import numpy as np
import pytest

from posehmm.data import (asf_to_bvh, parse_amc, parse_asf, parse_bvh, read_amc, read_asf, read_expmap,
                          read_mhad_markers, read_motion)
from posehmm.data.writers import format_amc, format_asf, format_bvh

# Frame counts from shared/data/README.md.
AMC_FRAMES = {"35_01": 358, "35_02": 406, "35_03": 427, "35_04": 433, "35_05": 427, "35_06": 438, "35_07": 360,
              "35_08": 455, "35_09": 384, "35_10": 432, "35_17": 167, "35_18": 175, "35_20": 163, "09_07": 138,
              "02_02": 298, "13_17": 4840, "02_01": 343, "02_03": 173, "02_05": 1854, "16_15": 471}
ASF_SUBJECTS = ("02", "09", "13", "16", "35")
# (frames, channels) of the BVH files in cmu_mocap/bvh/.
BVH_FRAMES = {"16_15": (471, 90)}
MOCAP6_FRAMES = {"13_29": 4592, "13_30": 2465, "14_14": 4653}
EXPMAP_FRAMES = {"train/walking/walking_1.txt": 343, "train/walking/walking_2.txt": 598,
                 "train/walking/walking_3.txt": 494, "train/walking/walking_4.txt": 316,
                 "train/walking/walking_5.txt": 329, "test/walking/walking_1.txt": 358,
                 "train/running/running_1.txt": 167, "train/running/running_2.txt": 189,
                 "train/running/running_4.txt": 165, "train/running/running_5.txt": 150,
                 "test/running/running_1.txt": 162, "train/jumping/jumping_1.txt": 415,
                 "train/jumping/jumping_2.txt": 1504, "train/jumping/jumping_3.txt": 426,
                 "train/jumping/jumping_4.txt": 336, "train/jumping/jumping_5.txt": 351}


@pytest.fixture(scope="module")
def amc_motions(data_root):
    """Every CMU AMC: asf_amc/ with its own subject's ASF, mocap6/ with 35.asf."""
    d = data_root / "cmu_mocap" / "asf_amc"
    missing = sorted(set(AMC_FRAMES) - {p.stem for p in d.glob("*.amc")})
    assert not missing, f"AMC files missing from {d}: {missing}"
    skeletons = {s: read_asf(d / f"{s}.asf") for s in ASF_SUBJECTS}
    out = {stem: read_amc(d / f"{stem}.amc", skeletons[stem.split("_")[0]]) for stem in AMC_FRAMES}
    m6 = data_root / "cmu_mocap" / "mocap6" / "amc"
    out.update({stem: read_amc(m6 / f"{stem}.amc", skeletons["35"]) for stem in MOCAP6_FRAMES})
    return out


def test_every_amc_reads_with_the_readme_frame_count(amc_motions):
    for stem, m in amc_motions.items():
        expected = AMC_FRAMES.get(stem, MOCAP6_FRAMES.get(stem))
        assert m.num_frames == expected, stem
        assert m.num_channels == 62 and m.frame_rate == 120.0
        assert m.channel_names[:6] == ("root_tx", "root_ty", "root_tz", "root_rx", "root_ry", "root_rz")
        assert m.channel_names[-1] == "ltoes_rx"
        assert m.meta["angle_unit"] == "deg" and m.meta["first_frame"] == 1
        assert np.isfinite(m.channels).all()
    first = amc_motions["35_01"].channels[0]
    # Values of the first frame as printed in 35_01.amc.
    np.testing.assert_array_equal(first[:6], [4.40047, 17.8934, -21.0986, -0.943965, -8.37963, -7.42612])
    assert amc_motions["35_01"].channels[0, -1] == 1.09177


def test_bone_lengths_constant_over_every_frame_of_every_file(amc_motions):
    for stem, m in amc_motions.items():
        sk = m.skeleton
        pos = sk.forward_kinematics(m)
        assert pos.shape == (m.num_frames, 31, 3)
        par = sk.parents
        lengths = np.linalg.norm(pos[:, 1:] - pos[:, par[1:]], axis=-1)
        np.testing.assert_allclose(lengths, np.broadcast_to(sk.bone_lengths()[1:], lengths.shape),
                                   rtol=1e-10, atol=1e-10, err_msg=stem)
        # The root follows the AMC root translation exactly.
        np.testing.assert_allclose(pos[:, 0], m.channels[:, :3], rtol=0, atol=1e-12)


def test_rest_pose_matches_skeleton_offsets(data_root):
    found = sorted((data_root / "cmu_mocap" / "asf_amc").glob("*.asf"))
    assert {f"{s}.asf" for s in ASF_SUBJECTS} <= {p.name for p in found}
    for asf in found:
        sk = read_asf(asf)
        assert len(sk.channel_names) == 62 and sk.num_joints == 31
        rest = sk.rest_positions()
        np.testing.assert_allclose(rest[1:] - rest[sk.parents[1:]], sk.offsets[1:], atol=1e-12)
        b = sk.bone("lfemur")
        np.testing.assert_allclose(sk.offsets[sk.joint_names.index("lfemur")], np.array(b.direction) * b.length)
        assert b.dofs == ("rx", "ry", "rz") and b.limits[0] == (-160.0, 20.0)
        assert sk.length_unit == 0.45


def test_asf_and_amc_write_read_exact_on_real_files(amc_motions):
    for stem in ("35_01", "02_02", "09_07"):
        m = amc_motions[stem]
        sk2 = parse_asf(format_asf(m.skeleton), "rt.asf")
        assert sk2 == m.skeleton
        m2 = parse_amc(format_amc(m), sk2, "rt.amc")
        assert m2.channel_names == m.channel_names
        np.testing.assert_array_equal(m2.channels, m.channels)


def test_amc_write_read_with_files_on_disk(amc_motions, tmp_path):
    from posehmm.data import write_amc

    m = amc_motions["35_17"]
    amc, asf = write_amc(tmp_path / "out" / "35_17.amc", m)
    assert asf == tmp_path / "out" / "35_17.asf" and asf.is_file()
    m2 = read_motion(amc)  # finds 35_17.asf beside it
    np.testing.assert_array_equal(m2.channels, m.channels)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["35_17.amc", "35_17.asf"]  # no temp left


def test_bvh_export_of_real_amc_keeps_positions_and_round_trips(amc_motions):
    m = amc_motions["35_01"]
    b = asf_to_bvh(m)
    asf_pos = m.skeleton.forward_kinematics(m)
    bvh_pos = b.skeleton.forward_kinematics(b)
    names = b.skeleton.joint_names
    parents = b.skeleton.parents
    for j, name in enumerate(m.skeleton.joint_names):
        if name == "root":
            k = names.index("root")
        else:  # end of ASF bone j = start of its BVH children (or its End Site)
            k = int(np.flatnonzero(parents == names.index(name))[0])
        np.testing.assert_allclose(bvh_pos[:, k], asf_pos[:, j], atol=1e-9, err_msg=name)
    b2 = parse_bvh(format_bvh(b), "rt.bvh")
    assert b2.skeleton == b.skeleton and b2.channel_names == b.channel_names
    np.testing.assert_array_equal(b2.channels, b.channels)
    assert b2.frame_rate == pytest.approx(120.0, rel=1e-12)


def test_every_expmap_file(data_root):
    d = data_root / "cmu_mocap" / "expmap_convseq2seq"
    found = {p.relative_to(d).as_posix() for p in d.glob("*/*/*.txt")}
    assert set(EXPMAP_FRAMES) <= found, sorted(set(EXPMAP_FRAMES) - found)
    for rel, frames in EXPMAP_FRAMES.items():
        m = read_expmap(d / rel)
        assert m.num_frames == frames, rel
        assert m.num_channels == 117 and m.frame_rate == 120.0 and m.skeleton is None
        assert m.channel_names[:4] == ("root_tx", "root_ty", "root_tz", "joint0_ex")
        assert m.channel_names[-1] == "joint37_ez"
        # The dropped row 0 is the T-pose: zero root rotation, 21 degree (0.3665 rad) constants.
        t_pose = m.meta["t_pose"]
        assert np.all(t_pose[3:6] == 0) and np.isclose(np.abs(t_pose[3:]).max(), 0.366519143)


def test_expmap_of_35_01_matches_the_amc_root(data_root, amc_motions):
    e = read_expmap(data_root / "cmu_mocap" / "expmap_convseq2seq" / "test" / "walking" / "walking_1.txt")
    a = amc_motions["35_01"]
    np.testing.assert_allclose(e.channels[:, :3], a.channels[:, :3], atol=2e-3)


def test_mhad_marker_file(data_root):
    m = read_mhad_markers(data_root / "berkeley_mhad" / "mocap" / "moc_s01_a01_r01.txt")
    assert m.num_frames == 2799 and m.num_channels == 129
    assert m.channel_names[0] == "marker00_x" and m.channel_names[-1] == "marker42_z"
    np.testing.assert_array_equal(m.meta["frame_index"], np.arange(2799))
    assert m.frame_rate == pytest.approx(2798 / (1309539269.934492 - 1309539264.105615), rel=1e-9)
    assert 470 < m.frame_rate < 490
    np.testing.assert_allclose(m.channels[0, :3], [535.633972, 1596.885742, 182.630203])
    assert m.meta["occluded"].shape == (2799, 43)


def test_read_motion_dispatches_on_real_files(data_root):
    d = data_root / "cmu_mocap"
    assert read_motion(d / "asf_amc" / "09_07.amc").skeleton.name == "VICON"  # finds 09.asf
    assert read_motion(d / "expmap_convseq2seq" / "train" / "running" / "running_1.txt").meta["format"] == "expmap"
    mhad = data_root / "berkeley_mhad" / "mocap" / "moc_s01_a01_r01.txt"
    m = read_motion(mhad)
    assert m.meta["format"] == "mhad" and Path(m.source) == mhad


def test_new_amc_files_read_with_read_motion(data_root, amc_motions):
    """02_01, 02_03, 02_05 (subject 02's ASF) and 16_15 (16.asf), found beside them by read_motion."""
    d = data_root / "cmu_mocap" / "asf_amc"
    for stem in ("02_01", "02_03", "02_05", "16_15"):
        m = read_motion(d / f"{stem}.amc")
        assert m.num_frames == AMC_FRAMES[stem] and m.num_channels == 62, stem
        assert m.meta["format"] == "amc" and Path(m.meta["asf"]).name == f"{stem.split('_')[0]}.asf"
        np.testing.assert_array_equal(m.channels, amc_motions[stem].channels)
    # Values of the first frame as printed in 16_15.amc.
    np.testing.assert_array_equal(amc_motions["16_15"].channels[0, :6],
                                  [1.22935, 17.2598, -26.9208, 0.489518, -4.81374, -3.87663])


def test_every_bvh_file(data_root):
    d = data_root / "cmu_mocap" / "bvh"
    missing = sorted(set(BVH_FRAMES) - {p.stem for p in d.glob("*.bvh")})
    assert not missing, f"BVH files missing from {d}: {missing}"
    for stem, (frames, channels) in BVH_FRAMES.items():
        m = read_motion(d / f"{stem}.bvh")
        assert m.meta["format"] == "bvh" and (m.num_frames, m.num_channels) == (frames, channels), stem
        assert m.frame_rate == pytest.approx(120.0, rel=1e-6)  # Frame Time 0.00833333
        assert m.channel_names[:6] == ("root_tx", "root_ty", "root_tz", "root_rz", "root_rx", "root_ry")
        assert np.isfinite(m.channels).all()
        sk = m.skeleton
        pos = sk.forward_kinematics(m)
        assert pos.shape == (frames, sk.num_joints, 3) and np.isfinite(pos).all()
        lengths = np.linalg.norm(pos[:, 1:] - pos[:, sk.parents[1:]], axis=-1)
        np.testing.assert_allclose(lengths, np.broadcast_to(lengths[0], lengths.shape), atol=1e-9, err_msg=stem)


def test_bvh_16_15_is_the_amc_in_centimetres(data_root, amc_motions):
    """The MotionBuilder export's root translation is the AMC's, ASF units -> cm (x 2.54 / 0.45)."""
    b = read_motion(data_root / "cmu_mocap" / "bvh" / "16_15.bvh")
    a = amc_motions["16_15"]
    np.testing.assert_allclose(b.channels[:, :3], a.channels[:, :3] * 2.54 / 0.45, rtol=0, atol=5e-3)
