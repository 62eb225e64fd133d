"""Extreme but finite values in motion files, nearly equal frame rates, and the viewer's title.

A value such as 1e308 is a float, so the readers' finite-number checks pass it, and downstream it
overflows to inf or NaN (NumPy RuntimeWarnings, a ValueError in the renderer, a message about
Python arguments). The readers refuse any channel magnitude above ``MAX_ABS_VALUE`` with one
error naming the file, line, channel and frame; the CLI turns it into one ``error:`` line, exit 2,
with no warning before it. Files are real CMU / MHAD files copied to ``tmp_path`` with one value
changed.
"""

from __future__ import annotations

import html
import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from posehmm.data import read_motion
from posehmm.data.motion import FRAME_RATE_RANGE, MAX_ABS_VALUE, Motion
from posehmm.data.preprocess import Pipeline, PreprocessConfig
from posehmm.data.stages import FRAME_RATE_RTOL, format_rates, same_frame_rate
from posehmm.errors import DataFormatError, InvalidValueError, ModelFileError
from posehmm.viz.viewer import Panel, viewer_html

BVH_RATE = 1.0 / 0.00833333          # the Frame Time of the CMU BVH export: 120.000048 fps


# --------------------------------------------------------------------------- helpers


def _lines(path: Path) -> list[str]:
    return path.read_bytes().decode().split("\n")


def _write(path: Path, lines: list[str]) -> Path:
    path.write_bytes("\n".join(lines).encode())
    return path


def _plant(src: Path, dst: Path, lineno: int, column: int, value: str, sep: str | None = None) -> Path:
    """Copy ``src`` to ``dst`` with whitespace- (or ``sep``-) separated token ``column`` of 1-based
    line ``lineno`` replaced by ``value`` (line ends, CRLF included, kept)."""
    lines = _lines(src)
    line = lines[lineno - 1]
    end = "\r" if line.endswith("\r") else ""
    tokens = line.rstrip("\r").split(sep)
    tokens[column] = value
    lines[lineno - 1] = (sep or " ").join(tokens) + end
    return _write(dst, lines)


def _amc_line(path: Path, frame: int, bone: str) -> int:
    """1-based line of ``bone`` in ``frame`` of an AMC file."""
    lines = [ln.strip() for ln in _lines(path)]
    start = lines.index(str(frame))
    for k in range(start + 1, len(lines)):
        if lines[k].split()[:1] == [bone]:
            return k + 1
    raise AssertionError(f"no {bone} in frame {frame}")


@pytest.fixture
def amc_dir(data_root, tmp_path):
    """A folder with the CMU subject 35 skeleton, for AMC copies."""
    (tmp_path / "35.asf").write_bytes((data_root / "cmu_mocap" / "asf_amc" / "35.asf").read_bytes())
    return tmp_path


@pytest.fixture
def amc(data_root):
    return data_root / "cmu_mocap" / "asf_amc" / "35_01.amc"


@pytest.fixture
def bvh(data_root):
    return data_root / "cmu_mocap" / "bvh" / "16_15.bvh"


def _bvh_frame_line(path: Path, frame: int) -> int:
    """1-based line of ``frame`` (1-based) of a BVH whose frames follow ``Frame Time`` directly."""
    lines = _lines(path)
    time_line = next(i for i, ln in enumerate(lines, start=1) if ln.strip().lower().startswith("frame time"))
    return time_line + frame


def _root_tx_1e308(amc, amc_dir) -> Path:
    return _plant(amc, amc_dir / "35_01.amc", 5, 1, "1e308")        # line 5: "root tx ty tz rx ry rz" of frame 1


def _check(exc: Exception, path: Path, line: int, channel: str, frame: str, value: str) -> None:
    msg = str(exc)
    assert msg.startswith(f"{path}:{line}: "), msg
    assert f"channel {channel}, {frame}: value {value} is outside ±1e6" in msg, msg
    assert "\n" not in msg


# --------------------------------------------------------------------------- the bound


def test_bound_leaves_a_wide_margin_over_real_data(data_root):
    """The largest magnitudes of the real data (a long AMC, the MHAD markers in mm, the BVH) are
    more than 100x below the bound."""
    files = [data_root / "cmu_mocap" / "asf_amc" / "13_17.amc", data_root / "cmu_mocap" / "bvh" / "16_15.bvh",
             data_root / "berkeley_mhad" / "mocap" / "moc_s01_a01_r01.txt"]
    peak = max(float(np.abs(read_motion(f).channels).max()) for f in files if f.exists())
    assert 100 * peak < MAX_ABS_VALUE
    assert MAX_ABS_VALUE == 1e6 and FRAME_RATE_RANGE == (1e-2, 1e6)


# --------------------------------------------------------------------------- readers


@pytest.mark.filterwarnings("error")
def test_amc_root_translation_1e308_names_file_line_channel_frame(amc, amc_dir):
    path = _root_tx_1e308(amc, amc_dir)
    with pytest.raises(DataFormatError) as info:
        read_motion(path)
    _check(info.value, path, 5, "root_tx", "frame 1", "1e+308")


@pytest.mark.filterwarnings("error")
def test_amc_later_frame_and_line(amc, amc_dir):
    line = _amc_line(amc, 12, "lfemur")
    path = _plant(amc, amc_dir / "35_01.amc", line, 2, "-3.5e9")      # lfemur rx ry rz: ry
    with pytest.raises(DataFormatError) as info:
        read_motion(path)
    _check(info.value, path, line, "lfemur_ry", "frame 12", "-3.5e+09")


@pytest.mark.filterwarnings("error")
def test_amc_line_by_line_parser_locates_too(amc, amc_dir):
    """A blank line between frames takes the line-by-line parser; the line is still found."""
    lines = _lines(amc)
    number_line = _amc_line(amc, 3, "root") - 1        # 1-based line of the frame number "3"
    lines.insert(number_line - 1, "\r")                 # a blank line between frames 2 and 3
    path = _write(amc_dir / "35_01.amc", lines)
    line = _amc_line(path, 20, "rtibia")
    _plant(path, path, line, 1, "2e6")
    with pytest.raises(DataFormatError) as info:
        read_motion(path)
    _check(info.value, path, line, "rtibia_rx", "frame 20", "2e+06")


def test_values_at_the_bound_are_read(amc, amc_dir):
    path = _plant(amc, amc_dir / "35_01.amc", 5, 2, "-1e6")
    m = read_motion(path)
    assert m.channels[0, m.channel_index("root_ty")] == -1e6


@pytest.mark.filterwarnings("error")
def test_bvh_channel_value(bvh, tmp_path):
    line = _bvh_frame_line(bvh, 123)
    path = _plant(bvh, tmp_path / "x.bvh", line, 3, "-1e308")    # Xposition Yposition Zposition Zrotation
    with pytest.raises(DataFormatError) as info:
        read_motion(path)
    _check(info.value, path, line, "root_rz", "frame 123", "-1e+308")


@pytest.mark.filterwarnings("error")
def test_bvh_frame_time_and_offset(bvh, tmp_path):
    lines = _lines(bvh)
    k = next(i for i, ln in enumerate(lines) if ln.strip().lower().startswith("frame time"))
    lines[k] = "Frame Time: 1e-300"
    path = _write(tmp_path / "t.bvh", lines)
    with pytest.raises(DataFormatError, match=rf"^{re.escape(str(path))}:{k + 1}: frame time 1e-300 s is 1e\+300 fps"):
        read_motion(path)
    lines = _lines(bvh)
    k = next(i for i, ln in enumerate(lines) if "OFFSET" in ln)
    lines[k] = "  OFFSET 1e308 0 0"
    path = _write(tmp_path / "o.bvh", lines)
    with pytest.raises(DataFormatError, match=rf"^{re.escape(str(path))}:{k + 1}: expected an OFFSET number within ±1e6"):
        read_motion(path)


@pytest.mark.filterwarnings("error")
def test_asf_bone_length(amc, amc_dir):
    asf = amc_dir / "35.asf"
    lines = _lines(asf)
    k = next(i for i, ln in enumerate(lines) if ln.strip().startswith("length") and i > 10)
    lines[k] = "     length 1e308\r"
    _write(asf, lines)
    (amc_dir / "35_01.amc").write_bytes(amc.read_bytes())
    with pytest.raises(DataFormatError, match=rf"^{re.escape(str(asf))}:{k + 1}: bone lhipjoint: expected a length "
                                              r"within ±1e6, got 1e\+308$"):
        read_motion(amc_dir / "35_01.amc")


@pytest.mark.filterwarnings("error")
def test_expmap_frame_and_t_pose_row(data_root, tmp_path):
    src = sorted((data_root / "cmu_mocap" / "expmap_convseq2seq").rglob("*.txt"))
    if not src:
        pytest.skip("no exp-map files")
    path = _plant(src[0], tmp_path / "e.txt", 7, 2, "-5e7", sep=",")
    with pytest.raises(DataFormatError) as info:
        read_motion(path)
    _check(info.value, path, 7, "root_tz", "frame 6", "-5e+07")         # row 1 is the dropped T-pose
    path = _plant(src[0], tmp_path / "t.txt", 1, 0, "1e308", sep=",")
    with pytest.raises(DataFormatError) as info:
        read_motion(path)
    _check(info.value, path, 1, "root_tx", "row 1 (the T-pose)", "1e+308")


@pytest.mark.filterwarnings("error")
def test_mhad_marker_and_timestamp(data_root, tmp_path):
    src = data_root / "berkeley_mhad" / "mocap" / "moc_s01_a01_r01.txt"
    if not src.exists():
        pytest.skip("no MHAD file")
    path = _plant(src, tmp_path / "m.txt", 10, 4, "2e6")                # marker01_y
    with pytest.raises(DataFormatError) as info:
        read_motion(path)
    number = _lines(src)[9].split()[-2]                                 # the file's own 0-based frame index
    assert number == "9"
    _check(info.value, path, 10, "marker01_y", f"frame {number}", "2e+06")
    path = _plant(src, tmp_path / "m.txt", 301, 0, "-1e308")           # marker00_x, frame index 300
    with pytest.raises(DataFormatError) as info:
        read_motion(path)
    assert _lines(src)[300].split()[-2] == "300"
    _check(info.value, path, 301, "marker00_x", "frame 300", "-1e+308")
    n = len([ln for ln in _lines(src) if ln.strip()])
    path = _plant(src, tmp_path / "s.txt", n, -1, "1e308")               # the last timestamp
    with pytest.raises(DataFormatError, match=rf"^{re.escape(str(path))}:{n}: the timestamps .* fps; expected "
                                              r"0.01 to 1e\+06 fps"):
        read_motion(path)


def test_frame_rate_given_out_of_range(amc):
    with pytest.raises(InvalidValueError, match=r"--fps, frame_rate\) must be .* from 0.01 to 1e\+06, got 1e\+300"):
        read_motion(amc, frame_rate=1e300)


# --------------------------------------------------------------------------- model space


def _toy(x, names, fps=120.0, source=None):
    return Motion(np.asarray(x, float), names, fps, source=source)


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("cfg", [PreprocessConfig(), PreprocessConfig(window=16, stride=8, velocity=True),
                                 PreprocessConfig(heading=False, unwrap=False, std_floor=0.0, target_fps=None)])
def test_pipeline_at_the_bound_emits_no_warning(amc, data_root, cfg):
    """Values of ±MAX_ABS_VALUE in translations and angles go through fit, transform and inverse
    without a RuntimeWarning (overflow, invalid value)."""
    base = read_motion(amc)
    x = base.channels.copy()
    x[0, :] = MAX_ABS_VALUE
    x[7, ::2] = -MAX_ABS_VALUE
    big = base.with_channels(x)
    other = read_motion(data_root / "cmu_mocap" / "asf_amc" / "35_02.amc")
    for train in ([other], [other, big]):
        p = Pipeline.fit(train, cfg)
        feats = p.transform_many([big, other])
        assert all(np.isfinite(f).all() for f in feats)
        back = p.inverse(feats[0])
        assert np.isfinite(back.channels).all()


@pytest.mark.filterwarnings("error")
def test_pipeline_refuses_values_beyond_the_bound():
    names = ("a_rx", "b_tx")
    x = np.zeros((40, 2))
    x[:, 0] = np.arange(40.0)
    x[:, 1] = np.sin(np.arange(40.0))
    p = Pipeline.fit(_toy(x, names), heading=False)
    bad = x.copy()
    bad[6, 1] = 1e308
    for call in (lambda: p.transform(_toy(bad, names, source="clip.bvh")),
                 lambda: Pipeline.fit([_toy(x, names), _toy(bad, names, source="clip.bvh")], heading=False)):
        with pytest.raises(InvalidValueError, match=r"^clip.bvh: channel b_tx, frame 7: value 1e\+308 is outside ±1e6"):
            call()
    bad[6, 1] = np.nan
    with pytest.raises(InvalidValueError, match="non-finite value at frame 7, channel b_tx"):
        p.transform(_toy(bad, names))


# --------------------------------------------------------------------------- frame rates


def test_nearly_equal_frame_rates_fit_together():
    """A BVH at 1/0.00833333 = 120.000048 fps beside an AMC at 120 fps: one rate (the first motion's)."""
    rng = np.random.default_rng(0)
    names = ("a_rx", "b_ry")
    xa, xb = rng.normal(size=(120, 2)) * 10, rng.normal(size=(96, 2)) * 10
    amc, bvh = _toy(xa, names, 120.0, "a.amc"), _toy(xb, names, BVH_RATE, "b.bvh")
    assert same_frame_rate(120.0, BVH_RATE) and not same_frame_rate(120.0, 120.0 * (1 + 2 * FRAME_RATE_RTOL))
    p = Pipeline.fit([amc, bvh], heading=False)
    assert p.source_fps == 120.0 and p.frame_rate == 30.0
    assert [f.shape for f in p.transform_many([amc, bvh])] == [(30, 2), (24, 2)]
    q = Pipeline.fit([bvh, amc], heading=False)                 # the first motion's rate, downsampled by 4
    assert q.source_fps == BVH_RATE and q.frame_rate == BVH_RATE / 4
    np.testing.assert_allclose(q.transform(amc), p.transform(amc), rtol=1e-12, atol=1e-12)


def test_real_bvh_beside_amc_rate(bvh):
    m = read_motion(bvh)
    assert m.frame_rate != 120.0 and same_frame_rate(m.frame_rate, 120.0)
    as_amc = m.with_channels(m.channels[:200], frame_rate=120.0, source="other.amc")
    p = Pipeline.fit([as_amc, m], heading=False)
    assert p.transform(m).shape[0] == -(-m.num_frames // 4)


def test_different_frame_rates_are_printed_apart():
    names = ("a_rx", "b_ry")
    x = np.random.default_rng(1).normal(size=(60, 2))
    other = 120.0 * (1 + 3 * FRAME_RATE_RTOL)                  # 120.036
    with pytest.raises(InvalidValueError) as info:
        Pipeline.fit([_toy(x, names, 120.0, "a.amc"), _toy(x, names, other, "b.bvh")], heading=False)
    msg = str(info.value)
    assert "120 fps in a.amc, 120.036 fps in b.bvh" in msg and "Pipeline" not in msg
    p = Pipeline.fit(_toy(x, names, 120.0), heading=False)
    with pytest.raises(InvalidValueError, match=r"frame rate 120.036 fps, but the preprocessing was fitted at 120 fps"):
        p.transform(_toy(x, names, other))
    a, b = format_rates(120.0, BVH_RATE)
    assert a == "120" and b.startswith("120.0000") and len(b) > 3
    assert format_rates(120.0, 120.0) == ["120", "120"]
    a, b = format_rates(1.0, 1.0 + 1e-12)
    assert a != b and float(a) == 1.0


# --------------------------------------------------------------------------- viewer title


def test_view_title_cannot_create_or_copy_the_payload():
    pos = np.zeros((3, 2, 3))
    pos[:, 1, 1] = 1.0
    title = 'walk __POSEHMM_DATA__ </title><script>alert("x")</script> __POSEHMM_TITLE__ & more'
    page = viewer_html([Panel("p __POSEHMM_DATA__", pos, np.array([-1, 0]), 30.0)], title=title)
    head = re.findall(r"<title>(.*?)</title>", page, re.S)
    assert head == [html.escape(title)]
    assert page.count('<script id="posehmm-data"') == 1 and page.count("</script>") == 2
    assert page.count("<script") == 2
    payload = re.search(r'<script id="posehmm-data" type="application/json">(.*?)</script>', page, re.S).group(1)
    data = json.loads(payload)
    assert data["title"] == title and data["panels"][0]["title"] == "p __POSEHMM_DATA__"
    assert page.count(payload) == 1                          # the payload is in the page once, not in <title>


# --------------------------------------------------------------------------- the command line


@pytest.fixture(scope="module")
def small_model(data_root, tmp_path_factory):
    """A plain HMM (Q = 2) fitted on one short CMU run, in-process."""
    import contextlib
    import io

    from posehmm.cli.main import main

    out = tmp_path_factory.mktemp("model") / "m.npz"
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        rc = main(["fit", str(data_root / "cmu_mocap" / "asf_amc" / "35_17.amc"), "--method", "hmm", "--states", "2",
                   "--out", str(out), "--quiet"])
    assert rc == 0
    return out


def _cli(capsys, args) -> tuple[int, str]:
    from posehmm.cli.main import main

    capsys.readouterr()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rc = main([str(a) for a in args])
    err = capsys.readouterr().err
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)], [str(w.message) for w in caught]
    return rc, err


COMMANDS = {
    "data info": lambda f, out, model: ["data", "info", f],
    "animate": lambda f, out, model: ["animate", f, "--out", out / "a.gif"],
    "view": lambda f, out, model: ["view", f, "--out", out / "v.html"],
    "fit": lambda f, out, model: ["fit", f, "--method", "hmm", "--states", "2", "--out", out / "m.npz"],
}
MODEL_COMMANDS = {
    "score": lambda f, out, model: ["score", "--model", model, f],
    "evaluate likelihood": lambda f, out, model: ["evaluate", "likelihood", "--model", model, f],
}


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("command", list(COMMANDS))
def test_cli_one_error_line_no_warning(command, amc, amc_dir, capsys):
    path = _root_tx_1e308(amc, amc_dir)
    out = amc_dir / "out"
    out.mkdir()
    rc, err = _cli(capsys, COMMANDS[command](path, out, None))
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith(f"error: {path}:5: channel root_tx, frame 1: value 1e+308 "), err
    assert not any(out.iterdir())


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("command", list(MODEL_COMMANDS))
def test_cli_model_commands_one_error_line(command, small_model, data_root, tmp_path, capsys):
    """score / evaluate on a planted AMC angle (the report's overflow warnings came from here)."""
    src = data_root / "cmu_mocap" / "asf_amc"
    (tmp_path / "35.asf").write_bytes((src / "35.asf").read_bytes())
    line = _amc_line(src / "35_18.amc", 3, "lowerback")
    path = _plant(src / "35_18.amc", tmp_path / "35_18.amc", line, 1, "1e308")
    rc, err = _cli(capsys, MODEL_COMMANDS[command](path, tmp_path, small_model))
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith(f"error: {path}:{line}: channel lowerback_rx, frame 3: "), err


def test_cli_view_title_with_markers(amc, tmp_path, capsys):
    title = "__POSEHMM_DATA__</title><script>x</script>"
    out = tmp_path / "v.html"
    rc, err = _cli(capsys, ["view", amc, "--out", out, "--title", title, "--quiet"])
    assert rc == 0, err
    page = out.read_text(encoding="utf-8")
    assert re.findall(r"<title>(.*?)</title>", page, re.S) == [html.escape(title)]
    assert page.count('<script id="posehmm-data"') == 1 and page.count("</script>") == 2


# --------------------------------------------------------------------------- skeleton headers


def _asf_bone_line(asf: Path, bone: str, field: str, skip: int = 0) -> int:
    """1-based line of ``field`` (``direction``, ``axis``, ``limits``; ``skip`` lines further for a
    continued ``limits`` list) in the block of ``bone``."""
    lines = [ln.strip() for ln in _lines(asf)]
    start = lines.index(f"name {bone}")
    for k in range(start + 1, len(lines)):
        if lines[k].split()[:1] == [field]:
            return k + 1 + skip
        if lines[k] == "end":
            break
    raise AssertionError(f"no {field} for {bone}")


def _asf_with(amc_dir: Path, amc: Path, line: int, text: str) -> Path:
    """``amc_dir/35.asf`` with 1-based ``line`` replaced by ``text`` (CRLF kept), beside a copy of ``amc``."""
    asf = amc_dir / "35.asf"
    lines = _lines(asf)
    lines[line - 1] = text + ("\r" if lines[line - 1].endswith("\r") else "")
    _write(asf, lines)
    (amc_dir / "35_01.amc").write_bytes(amc.read_bytes())
    return asf


ASF_PLANTS = {   # field -> (line finder args, new text, message after "bone lfemur: ")
    "direction": (("direction",), "     direction 1e308 0 0",
                  r"expected a direction component within ±1e6, got 1e\+308"),
    "direction -": (("direction",), "     direction 0.3 -2e6 0",
                    r"expected a direction component within ±1e6, got -2e\+06"),
    "axis": (("axis",), "     axis 1e308 0 0  XYZ", r"expected an axis angle within ±1e6, got 1e\+308"),
    "limits": (("limits",), "    limits (-1e308 20.0)",
               r"expected a limit within ±1e6 \(or -inf / inf\), got -1e\+308"),
    "limits, continued": (("limits", 2), "           (-60.0 7e6)",
                          r"expected a limit within ±1e6 \(or -inf / inf\), got 7e\+06"),
}


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("field", list(ASF_PLANTS))
def test_asf_bone_fields_beyond_the_bound(field, amc, amc_dir):
    finder, text, message = ASF_PLANTS[field]
    line = _asf_bone_line(amc_dir / "35.asf", "lfemur", *finder)
    asf = _asf_with(amc_dir, amc, line, text)
    with pytest.raises(DataFormatError, match=rf"^{re.escape(str(asf))}:{line}: bone lfemur: {message}$"):
        read_motion(amc_dir / "35_01.amc")


@pytest.mark.filterwarnings("error")
def test_asf_infinite_limits_zero_direction_and_the_bound_are_read(amc, amc_dir):
    """``limits (-inf inf)`` is an unlimited dof (the ASF spec; no CMU file has one); a zero
    direction is a zero-length bone (directions are not normalised); ±1e6 itself is accepted."""
    from posehmm.data.asf_amc import read_asf

    src = amc_dir / "35.asf"
    assert not any("inf" in ln.lower() for ln in _lines(src) if ln.strip().startswith(("limits", "(")))
    lines = _lines(src)
    for bone, field, text in [("lfemur", "limits", "    limits (-inf inf)"),
                              ("ltibia", "direction", "     direction 0 0 0"),
                              ("lfoot", "axis", "     axis -1e6 0 1e6 XYZ"),
                              ("rfemur", "direction", "     direction 1e6 -1e6 0")]:
        line = _asf_bone_line(src, bone, field)
        lines[line - 1] = text + "\r"
    path = _write(amc_dir / "edited.asf", lines)
    sk = read_asf(path)
    assert sk.bone("lfemur").limits[0] == (-np.inf, np.inf) and sk.bone("ltibia").direction == (0.0, 0.0, 0.0)
    m = read_motion(amc, path)
    pos = sk.forward_kinematics(m.channels[:5], m.channel_names)
    assert np.isfinite(pos).all()
    ltibia = sk.joint_names.index("ltibia")
    np.testing.assert_array_equal(pos[:, ltibia], pos[:, sk.joint_names.index("lfemur")])


@pytest.mark.filterwarnings("error")
def test_asf_root_preset_names_the_field(amc, amc_dir):
    lines = [ln.strip() for ln in _lines(amc_dir / "35.asf")]
    line = next(i for i, ln in enumerate(lines, start=1) if ln.startswith("position"))
    asf = _asf_with(amc_dir, amc, line, "   position 0 1e308 0")
    with pytest.raises(DataFormatError, match=rf"^{re.escape(str(asf))}:{line}: expected a number for root position "
                                              r"within ±1e6, got '1e308'$"):
        read_motion(amc_dir / "35_01.amc")


def test_skeletons_built_in_code_are_bounded_too():
    from posehmm.data.skeleton import AsfBone, BvhJoint, make_asf_skeleton

    for kw in (dict(direction=(1e308, 0, 0)), dict(axis=(0, 2e6, 0)), dict(length=1e7),
               dict(dofs=("rx",), limits=((-1e308, 0.0),)), dict(dofs=("rx",), limits=((np.nan, 0.0),))):
        with pytest.raises(InvalidValueError, match="within ±1e6|from 0 to 1e6"):
            AsfBone(**{"name": "b", "direction": (0, 1, 0), "length": 1.0, **kw})
    assert AsfBone("b", (0, 1, 0), 1.0, dofs=("rx",), limits=((-np.inf, np.inf),)).limits == ((-np.inf, np.inf),)
    with pytest.raises(InvalidValueError, match="root position must be 3 numbers within ±1e6"):
        make_asf_skeleton([dict(name="b", direction=(0, 1, 0), length=1.0)], {"root": ["b"]},
                          root_position=(0, 0, 1e308))
    with pytest.raises(InvalidValueError, match="joint j offset must be 3 numbers within ±1e6"):
        BvhJoint("j", -1, (0, -1e308, 0))


@pytest.mark.filterwarnings("error")
def test_bvh_channels_count_is_checked(bvh, tmp_path):
    """``CHANNELS`` holds a count and names only: a huge count fails as a count mismatch."""
    lines = _lines(bvh)
    k = next(i for i, ln in enumerate(lines) if "CHANNELS" in ln)
    lines[k] = "  CHANNELS 99999999999999999999 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
    path = _write(tmp_path / "c.bvh", lines)
    with pytest.raises(DataFormatError, match=rf"^{re.escape(str(path))}:{k + 1}: CHANNELS says 99999999999999999999 "
                                              r"but lists 6 names$"):
        read_motion(path)


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_cli_animate_refuses_an_absurd_asf_direction(amc, amc_dir, capsys):
    """The report: ``direction 1e308 0 0`` gave 'invalid value encountered in matmul' and a GIF of NaNs."""
    line = _asf_bone_line(amc_dir / "35.asf", "lhipjoint", "direction")
    asf = _asf_with(amc_dir, amc, line, "     direction 1e308 0 0")
    bad = amc_dir / "bad.asf"
    asf.rename(bad)
    out = amc_dir / "out"
    out.mkdir()
    rc, err = _cli(capsys, ["animate", amc_dir / "35_01.amc", "--asf", bad, "--out", out / "a.gif"])
    assert rc == 2
    assert err == (f"error: {bad}:{line}: bone lhipjoint: expected a direction component within ±1e6, "
                   f"got 1e+308\n"), err
    assert not any(out.iterdir())


# --------------------------------------------------------------------------- stored preprocessing


@pytest.fixture(scope="module")
def demo_model(tmp_path_factory):
    """``posehmm fit demo --method hmm --states 2`` (in-process): a model file with a preprocessing record."""
    import contextlib
    import io

    from posehmm.cli.main import main

    out = tmp_path_factory.mktemp("demo") / "m.npz"
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        rc = main(["fit", "demo", "--method", "hmm", "--states", "2", "--out", str(out), "--quiet"])
    assert rc == 0
    return out


def _record(model: Path) -> dict:
    return json.loads(str(np.load(model)["__metadata__"][()]))["preprocessing"]


def _with_record(model: Path, dst: Path, edit) -> Path:
    """A copy of ``model`` (plain npz, 0-d unicode ``__metadata__``) whose preprocessing record is ``edit(record)``."""
    with np.load(model) as z:
        members = {k: z[k] for k in z.files}
    meta = json.loads(str(members["__metadata__"][()]))
    edit(meta["preprocessing"])
    members["__metadata__"] = np.array(json.dumps(meta))
    np.savez(dst, **members)
    return dst


def _set(path: str, value):
    """``edit(record)`` that sets ``record[a][b]...`` (``"config.window"``, ``"mean.0"``) to ``value``."""
    *head, last = [int(k) if k.isdigit() else k for k in path.split(".")]

    def edit(rec):
        for k in head:
            rec = rec[k]
        rec[last] = value
    return edit


def _delete(key: str):
    return lambda rec: rec.pop(key)


def _first_euler(rec) -> int:
    return next(i for i, n in enumerate(rec["channel_names"]) if n.endswith("_rx"))


RECORD_EDITS = {   # case -> (edit, field named in the message, message text after it)
    "frame_rate tiny": (_set("frame_rate", 1e-300), "frame_rate", "expected a frame rate from 0.01 to 1e+06 fps"),
    "frame_rate huge": (_set("frame_rate", 1e300), "frame_rate", "expected a frame rate from 0.01 to 1e+06 fps"),
    "frame_rate not a whole fraction": (_set("frame_rate", 50.0), "frame_rate", "is not source_fps 120 fps divided"),
    "frame_rate against target_fps": (_set("frame_rate", 60.0), "frame_rate", "is not what config.target_fps 30.0"),
    "frame_rate bool": (_set("frame_rate", True), "frame_rate", "expected a frame rate"),
    "source_fps huge": (_set("source_fps", 1e7), "source_fps", "expected a frame rate"),
    "source_fps text": (_set("source_fps", "120"), "source_fps", "expected a frame rate"),
    "target_fps": (_set("config.target_fps", 1e-300), "config.target_fps", "expected a frame rate"),
    "window huge": (_set("config.window", 10**12), "config.window", "expected a whole number from 2 to 100000"),
    "window float": (_set("config.window", 2.5), "config.window", "expected a whole number"),
    "window bool": (_set("config.window", True), "config.window", "expected a whole number"),
    "stride zero": (_set("config.stride", 0), "config.stride", "expected a whole number from 1 to 100000"),
    "stride without window": (_set("config.stride", 4), "config", "stride must be 1 to 100000 and needs a window"),
    "heading text": (_set("config.heading", "yes"), "config.heading", 'expected true, false or "auto"'),
    "unwrap int": (_set("config.unwrap", 1), "config.unwrap", "expected true or false"),
    "velocity text": (_set("config.velocity", "no"), "config.velocity", "expected true or false"),
    "drop_std negative": (_set("config.drop_std", -1), "config.drop_std", "expected a number from 0 to 1e+06"),
    "std_floor huge": (_set("config.std_floor", 1e308), "config.std_floor", "expected a number from 0 to 1e+06"),
    "drop not names": (_set("config.drop", [3]), "config.drop[0]", "expected a channel name or pattern"),
    "short": (_set("config.short", "pad"), "config.short", 'expected "resample" or "drop"'),
    "config mistyped key": (_set("config.windw", 8), "config", "unknown keys windw"),
    "config not a dict": (_set("config", [1]), "config", "expected an object"),
    "heading int": (_set("heading", 1), "heading", "expected true or false"),
    "heading without root": (lambda rec: rec["channel_names"].__setitem__(3, "pelvis_rx"), "heading",
                             "needs the six root_* channels"),
    "channel name not text": (_set("channel_names.0", 7), "channel_names[0]", "expected a channel name"),
    "channel twice": (lambda rec: rec["channel_names"].__setitem__(1, rec["channel_names"][0]), "channel_names",
                      "channel 'root_tx' is listed twice"),
    "channel missing": (lambda rec: rec["channel_names"].pop(), "kept[52]", "expected a channel index from 0 to 60"),
    "fill short": (lambda rec: rec["fill"].pop(), "fill", "expected 62 values, one per channel name, got 61"),
    "angle_center long": (lambda rec: rec["angle_center"].append(None), "angle_center", "got 63 values (inconsistent)"),
    "kept out of range": (lambda rec: rec["kept"].__setitem__(-1, 62), "kept[52]", "expected a channel index from 0"),
    "kept float": (_set("kept.0", 0.0), "kept[0]", "expected a channel index"),
    "kept unsorted": (lambda rec: rec["kept"].reverse(), "kept", "expected increasing channel indices"),
    "kept empty": (_set("kept", []), "kept", "expected at least one kept channel"),
    "mean huge": (_set("mean.0", 1e308), "mean[0]", "expected a number from -1e+06 to 1e+06, got 1e+308"),
    "mean huge int": (_set("mean.0", 10**400), "mean[0]", "expected a number from -1e+06 to 1e+06"),
    "mean short": (lambda rec: rec["mean"].pop(), "mean", "expected 53 values, one per kept channel, got 52 values "
                                                          "(inconsistent)"),
    "mean not a list": (_set("mean", 3.0), "mean", "expected 53 values"),
    "mean null": (_set("mean.4", None), "mean[4]", "expected a number"),
    "scale zero": (_set("scale.0", 0.0), "scale[0]", "expected a number from 1e-100 to 1e+06"),
    "scale tiny": (_set("scale.0", 1e-300), "scale[0]", "expected a number from 1e-100"),
    "scale below std": (lambda rec: rec["std"].__setitem__(rec["kept"][0], 2 * rec["scale"][0]), "scale[0]",
                        "is below the std"),
    "std negative": (_set("std.0", -1.0), "std[0]", "expected a number from 0 to 1e+06"),
    "std huge": (_set("std.1", 1e300), "std[1]", "expected a number from 0 to 1e+06"),
    "fill huge": (_set("fill.0", -1e308), "fill[0]", "expected a number from -1e+06 to 1e+06"),
    "angle_center null on an Euler channel": (lambda rec: rec["angle_center"].__setitem__(_first_euler(rec), None),
                                              "angle_center[3]", "expected the centre in degrees"),
    "angle_center beyond 180": (lambda rec: rec["angle_center"].__setitem__(_first_euler(rec), 400.0),
                                "angle_center[3]", "expected an angle in degrees from -180 to 180"),
    "num_training_frames": (_set("num_training_frames", -1), "num_training_frames", "expected a whole number"),
}


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("case", list(RECORD_EDITS))
def test_stored_preprocessing_is_validated(case, demo_model):
    edit, field, text = RECORD_EDITS[case]
    rec = _record(demo_model)
    assert rec["source_fps"] == 120.0 and rec["frame_rate"] == 30.0 and len(rec["kept"]) == 53
    assert rec["channel_names"][3] == "root_rx" and _first_euler(rec) == 3
    edit(rec)
    with pytest.raises(ModelFileError) as info:
        Pipeline.from_dict(rec, where="m.npz")
    msg = str(info.value)
    assert msg.startswith(f"m.npz: preprocessing field {field}: ") and text in msg and "\n" not in msg, msg


@pytest.mark.filterwarnings("error")
def test_stored_preprocessing_unknown_and_missing_fields(demo_model):
    rec = _record(demo_model)
    assert json.loads(Pipeline.from_dict(rec, where="m.npz").to_json()) == rec     # the record as written loads
    for edit, text in [(_set("means", [0.0]), "m.npz: preprocessing record has unknown fields means"),
                       (_delete("std"), "m.npz: preprocessing record has no field std"),
                       (_set("version", True), "m.npz: unsupported pipeline version True")]:
        bad = _record(demo_model)
        edit(bad)
        with pytest.raises(ModelFileError, match=f"^{re.escape(text)}"):
            Pipeline.from_dict(bad, where="m.npz")
    old = _record(demo_model)
    del old["num_training_frames"], old["config"]["velocity"]               # optional: defaults
    p = Pipeline.from_dict(old)
    assert p.num_training_frames == 0 and p.config.velocity is False


def test_config_bounds():
    for kw in (dict(target_fps=1e-300), dict(target_fps=2e6), dict(window=10**9), dict(window=8, stride=10**6),
               dict(drop_std=1e308), dict(std_floor=float("inf"))):
        with pytest.raises(InvalidValueError):
            PreprocessConfig(**kw)
    PreprocessConfig(target_fps=FRAME_RATE_RANGE[0], window=100_000, stride=100_000)


CLI_RECORD_EDITS = {   # the report's three cases
    "sample, frame_rate 1e-300": (_set("frame_rate", 1e-300), "sample", "frame_rate", "got 1e-300"),
    "score, frame_rate 1e300": (_set("frame_rate", 1e300), "score", "frame_rate", "got 1e+300"),
    "score, mean 1e308": (lambda rec: rec["mean"].__setitem__(slice(None), [1e308] * len(rec["mean"])), "score",
                          "mean[0]", "got 1e+308"),
}


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("case", list(CLI_RECORD_EDITS))
def test_cli_hand_edited_preprocessing_one_error_line(case, demo_model, amc, tmp_path, capsys):
    edit, command, field, got = CLI_RECORD_EDITS[case]
    model = _with_record(demo_model, tmp_path / "edited.npz", edit)
    out = tmp_path / "out"
    args = (["sample", "--model", model, "--num", "2", "--frames", "10", "--out", out, "--format", "none"]
            if command == "sample" else ["score", "--model", model, amc])
    rc, err = _cli(capsys, args)
    assert rc == 2, err
    assert err.count("\n") == 1 and err.startswith(f"error: {model}: preprocessing field {field}: ") and got in err, err
    assert not out.exists()
