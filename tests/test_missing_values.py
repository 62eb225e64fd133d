"""Missing values (``nan`` tokens) in AMC and BVH files: refused by default, read as NaN with allow_missing."""

import numpy as np
import pytest

from posehmm.data import parse_amc, parse_asf, parse_bvh, read_motion
from posehmm.data.asf_amc import _parse_body_fast
from posehmm.errors import DataFormatError

ASF = """\
:version 1.10
:name two
:units
  angle deg
:root
   order TX TY TZ RX RY RZ
   axis XYZ
:bonedata
  begin
     name upper
     direction 1 0 0
     length 2
     dof rx ry rz
  end
  begin
     name lower
     direction 1 0 0
     length 1
     dof rx
  end
:hierarchy
  begin
    root upper
    upper lower
  end
"""
SK = parse_asf(ASF, "t.asf")

# The token "@" (frame 2, root_tz, line 8) is replaced by each test.
AMC = """\
:FULLY-SPECIFIED
:DEGREES
1
root 0 0.5 1 2 3 4
upper 5 6 7
lower 8
2
root 1.5 -2 @ 10 20 30
upper 0 0 90
lower 45
3
root 1.5 -2 0.25 10 20 30
upper 12.5 -7 3
lower -30
"""
AMC_VALUES = np.array([[0, 0.5, 1, 2, 3, 4, 5, 6, 7, 8],
                       [1.5, -2, np.nan, 10, 20, 30, 0, 0, 90, 45],
                       [1.5, -2, 0.25, 10, 20, 30, 12.5, -7, 3, -30]])

# The token "@" (frame 2, hips_tz, line 20) is replaced by each test.
BVH = """\
HIERARCHY
ROOT hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT knee
\t{
\t\tOFFSET 1 0 0
\t\tCHANNELS 1 Xrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 -1 0
\t\t}
\t}
}
MOTION
Frames: 3
Frame Time: 0.01
0 1 2 3 4 5 6
7 8 @ 10 11 12 13
14 15 16 17 18 19 20
"""
BVH_VALUES = np.array([[0, 1, 2, 3, 4, 5, 6], [7, 8, np.nan, 10, 11, 12, 13], [14, 15, 16, 17, 18, 19, 20]])

NANS = ["nan", "NaN", "-nan", "+nan", "NAN"]


def amc_variants(token):
    """The AMC with ``token``: as the fast path reads it, and two layouts only the line parser reads."""
    text = AMC.replace("@", token)
    reordered = text.replace("upper 0 0 90\nlower 45\n", "lower 45\nupper 0 0 90\n")
    blank = text.replace("\n3\n", "\n\n3\n")
    assert reordered != text and blank != text
    return text, reordered, blank


def test_amc_variants_take_the_paths_they_are_meant_to():
    text, reordered, blank = amc_variants("nan")
    start = text.index("\n1\n") + 1
    assert _parse_body_fast(text, start, SK.dof_layout(), allow_nan=True) is not None
    assert _parse_body_fast(text, start, SK.dof_layout()) is None
    for slow in (reordered, blank):
        assert _parse_body_fast(slow, start, SK.dof_layout(), allow_nan=True) is None


@pytest.mark.parametrize("token", NANS)
def test_amc_nan_refused_by_default_on_both_paths(token):
    for text in amc_variants(token):
        with pytest.raises(DataFormatError) as err:
            parse_amc(text, SK, "t.amc")
        assert str(err.value) == f"t.amc:8: expected a number for root (finite), got '{token}'"


@pytest.mark.parametrize("token", NANS)
def test_amc_allow_missing_reads_nan_at_that_entry_on_both_paths(token):
    for text in amc_variants(token):
        m = parse_amc(text, SK, "t.amc", allow_missing=True)
        np.testing.assert_array_equal(m.channels, AMC_VALUES)   # NaN only at (1, root_tz), as equal_nan
        assert np.argwhere(np.isnan(m.channels)).tolist() == [[1, 2]]
        assert m.meta["missing"] == 1 and type(m.meta["missing"]) is int


@pytest.mark.parametrize("token,match", [
    ("inf", r"^t\.amc:8: expected a number for root \(finite\), got 'inf'$"),
    ("-Infinity", r"^t\.amc:8: expected a number for root \(finite\), got '-Infinity'$"),
    ("na", r"^t\.amc:8: expected a number for root, got 'na'$"),
    ("x1", r"^t\.amc:8: expected a number for root, got 'x1'$"),
])
def test_amc_allow_missing_still_refuses_inf_and_garbage(token, match):
    for text in amc_variants(token):
        for allow in (False, True):
            with pytest.raises(DataFormatError, match=match):
                parse_amc(text, SK, "t.amc", allow_missing=allow)


def test_amc_missing_count_and_bound_check():
    clean = parse_amc(AMC.replace("@", "0.25"), SK, "t.amc", allow_missing=True)
    assert clean.meta["missing"] == 0
    assert "missing" not in parse_amc(AMC.replace("@", "0.25"), SK, "t.amc").meta
    many = AMC.replace("@", "nan").replace("upper 12.5 -7 3", "upper nan nan 3")
    for text in (many, many.replace("\n3\n", "\n\n3\n")):
        assert parse_amc(text, SK, "t.amc", allow_missing=True).meta["missing"] == 3
    # A NaN does not hide a huge value from the bound check.
    huge = AMC.replace("@", "nan").replace("lower -30", "lower 1e308")
    with pytest.raises(DataFormatError, match=r"^t\.amc:14: channel lower_rx, frame 3: value 1e\+308 is outside"):
        parse_amc(huge, SK, "t.amc", allow_missing=True)


@pytest.mark.parametrize("token", NANS)
def test_bvh_nan_refused_by_default_read_with_allow_missing(token):
    text = BVH.replace("@", token)
    with pytest.raises(DataFormatError) as err:
        parse_bvh(text, "b.bvh")
    assert str(err.value) == f"b.bvh:20: expected a number for channel hips_tz (finite), got '{token}'"
    m = parse_bvh(text, "b.bvh", allow_missing=True)
    np.testing.assert_array_equal(m.channels, BVH_VALUES)
    assert np.argwhere(np.isnan(m.channels)).tolist() == [[1, 2]]
    assert m.meta["missing"] == 1
    assert parse_bvh(BVH.replace("@", "9"), "b.bvh", allow_missing=True).meta["missing"] == 0
    assert "missing" not in parse_bvh(BVH.replace("@", "9"), "b.bvh").meta


@pytest.mark.parametrize("token,match", [
    ("inf", r"^b\.bvh:20: expected a number for channel hips_tz \(finite\), got 'inf'$"),
    ("x1", r"^b\.bvh:20: expected a number for channel hips_tz, got 'x1'$"),
])
def test_bvh_allow_missing_still_refuses_inf_and_garbage(token, match):
    with pytest.raises(DataFormatError, match=match):
        parse_bvh(BVH.replace("@", token), "b.bvh", allow_missing=True)


def test_read_motion_allow_missing(tmp_path):
    (tmp_path / "t.asf").write_text(ASF)
    amc, bvh = tmp_path / "t_01.amc", tmp_path / "b.bvh"
    amc.write_text(AMC.replace("@", "nan"))
    bvh.write_text(BVH.replace("@", "nan"))
    with pytest.raises(DataFormatError, match=rf"^{amc}:8: expected a number for root \(finite\)"):
        read_motion(amc)
    with pytest.raises(DataFormatError, match=rf"^{bvh}:20: expected a number for channel hips_tz \(finite\)"):
        read_motion(bvh)
    np.testing.assert_array_equal(read_motion(amc, allow_missing=True).channels, AMC_VALUES)
    np.testing.assert_array_equal(read_motion(bvh, allow_missing=True).channels, BVH_VALUES)
    expmap, mhad = tmp_path / "e.txt", tmp_path / "m.txt"
    expmap.write_text("0,0,0,0,0,0\n1,2,3,0.1,0.2,0.3\n")
    mhad.write_text("1 2 3 nan 0 0.0\n")
    for path in (expmap, mhad):
        with pytest.raises(DataFormatError, match=rf"^{path}: missing values are only read from AMC and BVH files$"):
            read_motion(path, allow_missing=True)


def test_real_files_read_the_same_with_allow_missing(data_root):
    amc = data_root / "cmu_mocap" / "asf_amc" / "09_07.amc"
    bvh = data_root / "cmu_mocap" / "bvh" / "16_15.bvh"
    if not (amc.is_file() and amc.with_name("09.asf").is_file() and bvh.is_file()):
        pytest.skip("09_07.amc, 09.asf or 16_15.bvh not in the real data")
    for path in (amc, bvh):
        plain, missing = read_motion(path), read_motion(path, allow_missing=True)
        np.testing.assert_array_equal(missing.channels, plain.channels)
        assert missing.channel_names == plain.channel_names and missing.meta["missing"] == 0
