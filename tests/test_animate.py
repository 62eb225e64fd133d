"""Stick-figure animations: GIF frames read back with PIL, PNG strips, errors, the CLI on real files."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from PIL import Image, ImageSequence

from posehmm.cli.main import main
from posehmm.data.motion import Motion
from posehmm.data.synthetic import synthetic_gait
from posehmm.errors import InvalidValueError, ShapeError
from posehmm.viz.animate import animate_motions, animate_positions, motion_positions


def _pendulum(num_frames=8):
    """Root at the origin, a unit arm swinging through 180 degrees, a second link hanging off it."""
    ang = np.linspace(0, np.pi, num_frames)
    elbow = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=1)
    hand = elbow + np.array([0.0, -0.5, 0.0])
    pos = np.stack([np.zeros_like(elbow), elbow, hand], axis=1)
    return pos, np.array([-1, 0, 1])


def _frames(path):
    with Image.open(path) as im:
        return [np.asarray(f.convert("RGB"), dtype=np.int16) for f in ImageSequence.Iterator(im)]


def test_gif_has_distinct_frames(tmp_path):
    pos, parents = _pendulum(8)
    out = animate_positions(pos, parents, tmp_path / "p.gif", fps=10, dpi=30)
    frames = _frames(out)
    assert len(frames) == 8
    diffs = [np.abs(frames[0] - f).sum() for f in frames[1:]]
    assert min(diffs) > 0  # every frame differs from the first
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.gif"]  # no temporary file left


def test_max_frames_subsamples_and_side_by_side(tmp_path):
    pos, parents = _pendulum(20)
    one = animate_positions(pos, parents, tmp_path / "one.gif", max_frames=5, dpi=30)
    two = animate_positions([pos, pos[::-1]], [parents, parents], tmp_path / "two.gif", max_frames=5, dpi=30,
                            titles=["a", "b"])
    f1, f2 = _frames(one), _frames(two)
    assert len(f1) == 5 and len(f2) == 5
    assert f2[0].shape[1] > 1.8 * f1[0].shape[1] and f2[0].shape[0] == f1[0].shape[0]


def test_png_strip_one_row_per_sequence(tmp_path):
    pos, parents = _pendulum(12)
    a = animate_positions(pos, parents, tmp_path / "a.png", key_frames=4, dpi=30)
    b = animate_positions([pos, pos], parents, tmp_path / "b.png", key_frames=4, dpi=30)
    with Image.open(a) as ia, Image.open(b) as ib:
        assert ib.size[0] == ia.size[0] and abs(ib.size[1] - 2 * ia.size[1]) <= 2
        img = np.asarray(ia.convert("L"), dtype=np.int16)
    quarters = np.array_split(img, 4, axis=1)
    assert all(np.any(q < 200) for q in quarters)  # something drawn in every key frame
    assert np.abs(quarters[0][:, : quarters[3].shape[1]] - quarters[3][:, : quarters[0].shape[1]]).sum() > 0


def test_synthetic_motion_and_markers(tmp_path):
    m = synthetic_gait("running", subject=1, seconds=0.5)
    out = animate_motions([m], tmp_path / "run.gif", fps=30, dpi=30)
    assert len(_frames(out)) == 15  # 60 frames at 120 fps -> every 4th
    followed = _frames(animate_motions([m], tmp_path / "follow.gif", fps=30, dpi=30, follow=True))
    assert len(followed) == 15 and followed[0].shape[1] < _frames(out)[0].shape[1]  # no travel: narrower
    x = np.arange(2 * 6, dtype=np.float64).reshape(2, 6)
    markers = Motion(x, ("m0_x", "m0_y", "m0_z", "m1_x", "m1_y", "m1_z"), 480.0,
                     meta={"occluded": np.array([[False, True], [False, False]])})
    pos, parents = motion_positions(markers)
    assert parents is None and pos.shape == (2, 2, 3)
    assert np.isnan(pos[0, 1]).all() and np.array_equal(pos[1, 1], [9.0, 10.0, 11.0])
    with pytest.raises(InvalidValueError, match="no skeleton"):
        motion_positions(Motion(x, ("a_rx", "b_rx", "c_rx", "d_rx", "e_rx", "f_rx"), 30.0))


def test_errors(tmp_path):
    pos, parents = _pendulum(4)
    with pytest.raises(InvalidValueError, match="unsupported extension"):
        animate_positions(pos, parents, tmp_path / "x.jpg")
    with pytest.raises(ShapeError):
        animate_positions(pos[..., :2], parents, tmp_path / "x.gif")
    with pytest.raises(ShapeError):
        animate_positions(pos, parents[:2], tmp_path / "x.gif")
    if shutil.which("ffmpeg") is None:
        with pytest.raises(InvalidValueError, match="ffmpeg"):
            animate_positions(pos, parents, tmp_path / "x.mp4")
        assert list(tmp_path.iterdir()) == []
    else:
        assert animate_positions(pos, parents, tmp_path / "x.mp4", dpi=30).stat().st_size > 0


def test_cli_bad_extension_is_one_line_exit_2(tmp_path, capsys):
    rc = main(["animate", str(tmp_path / "none.amc"), "--out", str(tmp_path / "o.avi")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ") and len(err.strip().splitlines()) == 1 and ".avi" in err
    rc = main(["animate", str(tmp_path / "none.amc"), "--out", str(tmp_path / "o.gif")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ") and len(err.strip().splitlines()) == 1


def test_cli_on_real_files(data_root, tmp_path, capsys):
    amc = data_root / "cmu_mocap" / "asf_amc"
    out = tmp_path / "walks.gif"
    rc = main(["animate", str(amc / "35_01.amc"), str(amc / "02_02.amc"), "--out", str(out), "--max-frames", "6",
               "--dpi", "30"])
    assert rc == 0 and capsys.readouterr().out.strip() == str(out)
    frames = _frames(out)
    assert len(frames) >= 5
    distinct = {f.tobytes() for f in frames}
    assert len(distinct) >= 5
    png = tmp_path / "strip.png"
    assert main(["animate", str(amc / "35_17.amc"), "--asf", str(amc / "35.asf"), "--out", str(png),
                 "--key-frames", "3", "--dpi", "30"]) == 0
    with Image.open(png) as im:
        assert im.size[0] > im.size[1]


def test_failed_write_leaves_nothing_and_keeps_an_old_file(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from posehmm._files import default_file_mode

    pos, parents = _pendulum(4)
    out = animate_positions(pos, parents, tmp_path / "p.png", key_frames=2, dpi=20)
    assert (out.stat().st_mode & 0o777) == default_file_mode()
    before = out.read_bytes()

    def boom(self, *args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(Figure, "savefig", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        animate_positions(pos, parents, out, key_frames=2, dpi=20)
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.png"]  # no temporary file left


def _orange(img) -> int:
    """Pixels close to matplotlib's C1 orange (255, 127, 14)."""
    return int((np.abs(img - np.array([255, 127, 14])).sum(axis=-1) < 60).sum())


def test_highlighted_bones_are_drawn_in_another_colour(tmp_path):
    pos, parents = _pendulum()
    plain = animate_positions([pos, pos], [parents, parents], tmp_path / "a.png", key_frames=2)
    marked = animate_positions([pos, pos], [parents, parents], tmp_path / "b.png", key_frames=2,
                               highlight=[None, [2]])              # the bone ending at joint 2, second figure only
    a = np.asarray(Image.open(plain).convert("RGB"), dtype=np.int16)
    b = np.asarray(Image.open(marked).convert("RGB"), dtype=np.int16)
    assert _orange(a) == 0 and _orange(b) > 20
    top, bottom = b[: b.shape[0] // 2], b[b.shape[0] // 2:]      # one row per sequence in a strip
    assert _orange(top) == 0 and _orange(bottom) > 20


def test_reconstruction_figure(tmp_path):
    from posehmm.viz.reconstruction import plot_reconstruction

    rng = np.random.default_rng(0)
    true = rng.normal(size=(40, 4))
    hidden = np.zeros((40, 4), bool)
    hidden[:20, 1:3] = True
    pred = np.where(hidden, 0.0, true)
    out = plot_reconstruction([(true, pred, hidden)] * 2, tmp_path / "rec.png", channel_names=list("abcd"),
                              frame_rate=30.0, titles=["w0", "w1"])
    with Image.open(out) as im:
        w, h = im.size
    assert w >= 1.2 * h > 0                                    # two columns (hidden channels), two rows
    svg = plot_reconstruction([(true, pred, hidden)], tmp_path / "rec.svg", max_channels=1)
    assert svg.read_text().startswith("<?xml") and "<svg" in svg.read_text()
    with pytest.raises(InvalidValueError, match="use one of"):
        plot_reconstruction([(true, pred, hidden)], tmp_path / "rec.jpg")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.png", "rec.svg"]
