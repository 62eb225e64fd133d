"""Gap filling (posehmm.fill, ``posehmm fill``): interpolation against closed forms, the model path
against the model's own imputation, observed entries exact, bad input as one error line."""

from __future__ import annotations

import json
import os

import jax
import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from posehmm.data.motion import Motion
from posehmm.errors import InvalidValueError, ShapeError
from posehmm.fill import Gap, fill, gap_channels, gap_frames, gap_runs, interpolate, missing_mask, parse_gap

from cli_helpers import one_error_line, run

jax.config.update("jax_enable_x64", True)


# ---- gaps ---------------------------------------------------------------------------------------

def test_parse_gap_and_its_errors():
    assert parse_gap("left_leg:1:1.5") == Gap("left_leg", 1.0, 1.5)
    assert parse_gap(" all:0:0.25 ") == Gap("all", 0.0, 0.25)
    for bad, words in (("left_leg:1", "PART:START:END"), ("left_leg:a:2", "numbers"), ("x:2:1", "after START"),
                       ("x:-1:1", "before the take"), ("x:0:inf", "finite")):
        with pytest.raises(InvalidValueError, match=words):
            parse_gap(bad)


def test_gap_frames_touch_the_ends_and_refuse_outside():
    assert gap_frames(Gap("all", 0.0, 0.1), 120, 120.0) == slice(0, 12)
    assert gap_frames(Gap("all", 0.5, 1.0), 120, 120.0) == slice(60, 120)          # touches the end
    assert gap_frames(Gap("all", 0.001, 0.002), 120, 120.0) == slice(1, 2)         # at least one frame
    with pytest.raises(InvalidValueError, match="starts at or after the end"):
        gap_frames(Gap("all", 1.0, 2.0), 120, 120.0, "take.amc")
    with pytest.raises(InvalidValueError, match="take.amc: gap all:0.5:1.5 ends after the take"):
        gap_frames(Gap("all", 0.5, 1.5), 120, 120.0, "take.amc")
    with pytest.raises(InvalidValueError, match="starts after the last frame"):
        gap_frames(Gap("all", 0.996, 1.0), 120, 120.0)                     # between the last frame and the end


def test_gap_channels_parts_joints_all_and_unknown():
    names = ["root_tx", "root_rx", "lfemur_rx", "lfemur_rz", "ltibia_rx", "rhumerus_rx", "head_rx"]
    assert gap_channels(names, "left_leg") == [2, 3, 4]
    assert gap_channels(names, "lfemur") == [2, 3]
    assert gap_channels(names, "all") == list(range(7))
    with pytest.raises(InvalidValueError, match="no left_arm channels"):
        gap_channels(names, "left_arm")
    with pytest.raises(InvalidValueError, match="no joint or body part 'knee'"):
        gap_channels(names, "knee")


def test_gap_runs_and_missing_mask_with_nan_and_overlaps():
    assert gap_runs(np.array([1, 1, 0, 0, 1, 0, 1], bool)) == [(0, 2), (4, 5), (6, 7)]
    x = np.zeros((10, 3))
    x[7, 2] = np.nan
    m = Motion(x, ("lfemur_rx", "ltibia_rx", "head_rx"), 10.0)
    miss = missing_mask(m, [Gap("lfemur", 0.2, 0.5), Gap("left_leg", 0.4, 0.6)])
    assert miss[:, 0].tolist() == [False] * 2 + [True] * 4 + [False] * 4
    assert miss[:, 1].tolist() == [False] * 4 + [True] * 2 + [False] * 4
    assert miss[:, 2].tolist() == [False] * 7 + [True] + [False] * 2


# ---- interpolation ------------------------------------------------------------------------------

def test_interpolation_matches_its_closed_forms():
    t = np.arange(60, dtype=float)
    cubic = 0.001 * t ** 3 - 0.05 * t ** 2 + t                           # a spline reproduces a cubic exactly
    x = np.stack([cubic, np.sin(t / 5)], axis=1)
    miss = np.zeros_like(x, bool)
    miss[20:35] = True
    lin = interpolate(x, miss, "linear")
    assert np.allclose(lin[20:35, 0], np.interp(t[20:35], t[~miss[:, 0]], x[~miss[:, 0], 0]))
    spl = interpolate(x, miss, "spline")
    assert np.allclose(spl[20:35, 0], cubic[20:35], atol=1e-9)
    obs = ~miss[:, 1]
    assert np.allclose(spl[20:35, 1], CubicSpline(t[obs], x[obs, 1])(t[20:35]))
    assert np.array_equal(spl[~miss], x[~miss]) and np.array_equal(lin[~miss], x[~miss])


def test_interpolation_holds_past_the_ends_and_refuses_an_empty_channel():
    x = np.arange(10.0)[:, None] * np.ones((1, 2))
    miss = np.zeros_like(x, bool)
    miss[:3, 0] = miss[7:, 0] = True
    for method in ("linear", "spline"):
        out = interpolate(x, miss, method)
        assert out[:3, 0].tolist() == [3.0] * 3 and out[7:, 0].tolist() == [6.0] * 3
    miss[:, 1] = True
    with pytest.raises(InvalidValueError, match="channel b_rx is missing in every frame"):
        interpolate(x, miss, "spline", channel_names=["a_rx", "b_rx"])
    assert interpolate(x, miss, "linear", default=np.array([0.0, 5.0]))[:, 1].tolist() == [5.0] * 10


def test_euler_channels_are_filled_unwrapped_on_the_turn_of_the_frame_before():
    t = np.arange(40, dtype=float)
    true = 150.0 + 4.0 * t                                     # crosses 180 at t = 7.5, again past 540
    wrapped = (true + 180.0) % 360.0 - 180.0
    x = wrapped[:, None]
    miss = np.zeros_like(x, bool)
    miss[5:12] = True                                          # the wrap happens inside the gap
    out = interpolate(x, miss, "linear", euler=np.array([True]))
    assert np.allclose(out[5:12, 0], true[5:12] - 0.0)         # continues from frame 4's turn (150..)
    assert np.array_equal(out[~miss[:, 0], 0], wrapped[~miss[:, 0]])


# ---- the model path -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def walk():
    """A small HMM with deltas on the embedded synthetic walking data, its pipeline, and a held-out take."""
    from posehmm.data.preprocess import Pipeline
    from posehmm.datasets import demo_dataset
    from posehmm.models import GaussianHMM

    motions = demo_dataset()
    train, test = motions[:6], motions[7]
    pipeline = Pipeline.fit(train)
    model = GaussianHMM(4, deltas=2, max_iter=8, seed=0).fit(pipeline.transform_many(train))
    return model, pipeline, test


def test_model_fill_keeps_observed_entries_and_equals_the_models_imputation(walk):
    model, pipeline, take = walk
    miss = missing_mask(take, [Gap("left_leg", 1.0, 1.6)])
    res = fill(take, miss, model=model, pipeline=pipeline)
    out = res.motion.channels
    assert np.array_equal(out[~miss], take.channels[~miss])             # bit for bit
    assert np.isfinite(out).all() and not np.allclose(out[miss], take.channels[miss])
    # At the model's frames (every 4th at 120 -> 30 fps) the fill is the model's own imputation, mapped back,
    # plus a linear ramp across the gap (the residual of the observed file frames at its two ends).
    z = pipeline.transform(take)
    rows = np.arange(0, take.num_frames, 4)
    obs_z = ~miss[rows][:, [take.channel_names.index(n) for n in pipeline.kept_channel_names]]
    rec = model.reconstruct(np.where(obs_z, z, 0.0), obs_z) * pipeline.scale + pipeline.mean
    for d, name in enumerate(pipeline.kept_channel_names):
        c = take.channel_names.index(name)
        hid = ~obs_z[:, d]
        if hid.any():
            diff = (out[rows[hid], c] - rec[hid, d] + 180.0) % 360.0 - 180.0
            line = np.polyval(np.polyfit(rows[hid], diff, 1), rows[hid])
            assert np.allclose(diff, line, atol=1e-6), name
            assert np.abs(diff).max() < 0.5 * take.channels[:, c].std() + 1e-6, name
    assert res.std is not None and (res.std[miss] >= 0).all() and (res.std[~miss] == 0).all()
    assert res.std[miss].max() > 0
    assert res.model_rate == pipeline.frame_rate


def test_model_fill_is_smooth_at_the_seams(walk):
    from posehmm.cli.fill import seam_ratio

    model, pipeline, take = walk
    gap = Gap("left_leg", 1.0, 1.5)
    miss = missing_mask(take, [gap])
    res = fill(take, miss, model=model, pipeline=pipeline)
    rows = gap_frames(gap, take.num_frames, take.frame_rate)
    cols = gap_channels(take.channel_names, gap.part)
    assert seam_ratio(res.motion.channels, rows, cols) < 2.0
    assert seam_ratio(res.motion.channels, rows, cols, np.ones(take.num_channels, bool)) < 2.0
    assert seam_ratio(take.channels, rows, cols) < 2.0          # the truth, for scale


def test_model_fill_of_root_gaps_nan_values_and_draws(walk):
    model, pipeline, take = walk
    x = take.channels.copy()
    x[200:210, take.channel_names.index("lhumerus_rx")] = np.nan
    nan_take = take.with_channels(x)
    miss = missing_mask(nan_take, [Gap("torso", 0.0, 0.3)])           # root at the start: heading by spline
    res = fill(nan_take, miss, model=model, pipeline=pipeline, draws=2, key=3)
    assert miss[200:210, take.channel_names.index("lhumerus_rx")].all()
    assert np.isfinite(res.motion.channels).all()
    assert "root_tx" in res.interpolated and "heading (root yaw)" in res.interpolated
    assert len(res.draws) == 2
    for d in res.draws:
        assert np.array_equal(d.channels[~miss], x[~miss])
        assert not np.allclose(d.channels[miss], res.motion.channels[miss])
    again = fill(nan_take, miss, model=model, pipeline=pipeline, draws=2, key=3)
    assert np.array_equal(again.draws[1].channels, res.draws[1].channels)      # same seed, same draws


def test_root_rotations_stay_on_the_takes_euler_branch(walk):
    """A take holding its root rotation as the equal triple (rx + 180, 180 - ry, rz + 180) (|ry| past 90, as
    boxing's spins): the filled root stays on that branch, not 180 degrees away on restore_heading's."""
    from posehmm.data.heading import euler_asf_to_matrix

    model, pipeline, take = walk
    x = take.channels.copy()
    ix, iy, iz = (take.channel_names.index(f"root_r{a}") for a in "xyz")
    x[:, ix], x[:, iy], x[:, iz] = x[:, ix] + 180.0, 180.0 - x[:, iy], x[:, iz] + 180.0
    assert np.allclose(euler_asf_to_matrix(x[:, ix], x[:, iy], x[:, iz]),
                       euler_asf_to_matrix(*(take.channels[:, i] for i in (ix, iy, iz))), atol=1e-9)
    other = take.with_channels(x)
    miss = missing_mask(other, [Gap("torso", 1.0, 1.3)])
    out = fill(other, miss, model=model, pipeline=pipeline).motion.channels
    rows = slice(120, 156)
    for i in (ix, iy, iz):
        assert np.abs(out[rows, i] - x[rows, i]).max() < 20.0


def test_blend_keeps_the_spline_for_short_gaps(walk):
    model, pipeline, take = walk
    miss = missing_mask(take, [Gap("left_arm", 1.0, 1.1), Gap("right_leg", 2.0, 3.0)])
    spline = fill(take, miss, method="spline").motion.channels
    blended = fill(take, miss, model=model, pipeline=pipeline, blend=0.2).motion.channels
    plain = fill(take, miss, model=model, pipeline=pipeline).motion.channels
    short = missing_mask(take, [Gap("left_arm", 1.0, 1.1)])
    assert np.allclose(blended[short], spline[short], atol=1e-9)
    long = miss & ~short
    assert np.array_equal(blended[long], plain[long]) and not np.allclose(plain[long], spline[long])


def test_unmarked_nan_is_missing_and_a_gap_between_model_frames_has_zero_std(walk):
    model, pipeline, take = walk
    x = take.channels.copy()
    c = take.channel_names.index("lhumerus_rx")
    x[201:203, c] = np.nan                                   # frames 201-202: between model frames 200 and 204
    nan_take = take.with_channels(x)
    for method in ("linear", "spline", "model"):
        res = fill(nan_take, np.zeros(x.shape, bool), method=method, model=model, pipeline=pipeline)
        assert np.isfinite(res.motion.channels).all() and res.missing[201:203, c].all()
    assert res.std is not None and (res.std == 0).all()
    assert np.array_equal(res.motion.channels[~res.missing], x[~res.missing])


def test_short_takes_and_bad_draws(walk):
    model, pipeline, take = walk
    tiny = take.with_channels(take.channels[:6])                # 6 frames at 120 fps: two model frames
    res = fill(tiny, missing_mask(tiny, [Gap("left_leg", 0.0, 0.02)]), model=model, pipeline=pipeline)
    assert np.isfinite(res.motion.channels).all()
    with pytest.raises(InvalidValueError, match="draws must be a whole number"):
        fill(take, missing_mask(take, [Gap("head", 0, 1)]), model=model, pipeline=pipeline, draws=-1)
    rad = take.with_channels(take.channels, meta={**take.meta, "angle_unit": "rad"})
    with pytest.raises(InvalidValueError, match="angles in degrees"):
        fill(rad, missing_mask(rad, [Gap("head", 0, 1)]), method="linear")


def test_model_fill_refuses_bad_input(walk):
    model, pipeline, take = walk
    fewer = Motion(take.channels[:, 1:], take.channel_names[1:], take.frame_rate)
    with pytest.raises(ShapeError, match="trained on a skeleton with other channels; the file lacks root_tx"):
        fill(fewer, np.zeros(fewer.channels.shape, bool), model=model, pipeline=pipeline)
    with pytest.raises(InvalidValueError, match="every frame is missing"):
        fill(take, np.ones(take.channels.shape, bool), model=model, pipeline=pipeline)
    slow = take.with_channels(take.channels, frame_rate=45.0)
    with pytest.raises(InvalidValueError, match="not a whole multiple of the model's 30 fps"):
        fill(slow, missing_mask(slow, [Gap("head", 0, 1)]), model=model, pipeline=pipeline)
    with pytest.raises(InvalidValueError, match="needs a model"):
        fill(take, missing_mask(take, [Gap("head", 0, 1)]))


# ---- the command --------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def files(walk, tmp_path_factory):
    from posehmm.data.writers import write_amc

    model, pipeline, take = walk
    d = tmp_path_factory.mktemp("fill")
    model.save(d / "walk.npz", preprocessing=pipeline.to_dict())
    write_amc(d / "01_08.amc", take, asf_path=d / "01.asf")
    return d


def test_cli_fill_writes_the_repaired_take_and_its_figures(files, capsys, tmp_path):
    from posehmm.data.io import read_motion

    out = tmp_path / "fixed.amc"
    rc, stdout, err = run(capsys, "fill", files / "01_08.amc", "--model", files / "walk.npz", "--gap",
                          "left_leg:1:1.5", "--gap", "head:3.5:4", "--out", out, "--json", tmp_path / "f.json",
                          "--draws", "1", "--quiet")
    assert rc == 0, err
    assert "filled" in stdout
    src = read_motion(files / "01_08.amc")
    got = read_motion(out, asf=files / "01.asf")
    assert got.channel_names == src.channel_names and got.num_frames == src.num_frames
    miss = missing_mask(src, [Gap("left_leg", 1, 1.5), Gap("head", 3.5, 4.0)])
    assert np.array_equal(got.channels[~miss], src.channels[~miss])         # as read, to the printed digits
    assert out.read_text().startswith("#!OML:ASF 01.asf\n")
    assert (tmp_path / "fixed.draw1.amc").is_file()
    rep = json.loads((tmp_path / "f.json").read_text())
    assert [g["gap"] for g in rep["gaps"]] == ["left_leg:1:1.5", "head:3.5:4"]
    g = rep["gaps"][0]
    assert g["first_frame"] == 120 and g["last_frame"] == 179 and len(g["posterior_std"]) == 60
    assert rep["method"] == "model" and rep["model_rate"] == 30.0


def test_cli_fill_by_interpolation_needs_no_model(files, capsys, tmp_path):
    from posehmm.data.io import read_motion

    out = tmp_path / "lin.amc"
    rc, _, err = run(capsys, "fill", files / "01_08.amc", "--method", "linear", "--gap", "all:0.5:0.6", "--out",
                     out, "--quiet")
    assert rc == 0, err
    src = read_motion(files / "01_08.amc")
    got = read_motion(out, asf=files / "01.asf")
    miss = missing_mask(src, [Gap("all", 0.5, 0.6)])
    from posehmm.data.stages import euler_mask

    want = interpolate(src.channels, miss, "linear", euler=euler_mask(src.channel_names))
    assert np.allclose(got.channels, want, atol=1e-9)
    assert np.array_equal(got.channels[~miss], src.channels[~miss])


@pytest.mark.parametrize("args, words", [
    (["--gap", "left_leg:9:10"], "starts at or after the end of the take"),
    (["--gap", "left_leg:1:99"], "ends after the take"),
    (["--gap", "tail:1:2"], "no joint or body part 'tail'"),
    (["--gap", "all:0:99", "--method", "spline"], "ends after the take"),
    (["--gap", "all:0:4"], "every frame is missing"),
    (["--gap", "head:1:2", "--method", "spline", "--draws", "2"], "--draws needs --method model"),
    (["--gap", "head:1:2", "--no-model"], "--method model needs --model"),
    (["--method", "linear"], "nothing is missing"),
    (["--gap", "head:1:2", "--method", "linear", "--blend", "0.1"], "--blend blends the model"),
    (["--gap", "all:3.999:4"], "starts after the last frame"),
])
def test_cli_fill_errors_are_one_line(files, capsys, tmp_path, args, words):
    model = [] if "--no-model" in args or "--method" in args else ["--model", str(files / "walk.npz")]
    args = [a for a in args if a != "--no-model"]
    rc, _, err = run(capsys, "fill", files / "01_08.amc", *model, *args, "--out", tmp_path / "o.amc", "--quiet")
    assert rc == 2
    assert words in one_error_line(err)
    assert not (tmp_path / "o.amc").exists()


def test_cli_fill_out_must_have_the_inputs_format(files, capsys, tmp_path):
    rc, _, err = run(capsys, "fill", files / "01_08.amc", "--method", "linear", "--gap", "head:1:2", "--out",
                     tmp_path / "o.bvh")
    assert rc == 2 and "expected a .amc file name" in one_error_line(err)


# ---- posterior draws ----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def small():
    from posehmm.models import GaussianHMM, HHMM

    rng = np.random.default_rng(0)
    t = np.linspace(0, 12, 120)
    seqs = [np.stack([np.sin(t + p), np.cos(2 * t + p), 0.5 * np.sin(t + p)], 1) + 0.05 * rng.normal(size=(120, 3))
            for p in rng.uniform(0, 6, 6)]
    return seqs, [GaussianHMM(4, deltas=2, seed=0).fit(seqs), HHMM(4, deltas=2).fit(seqs)]


def test_posterior_draws_have_the_imputations_mean_and_std(small):
    """Monte Carlo: 400 draws' mean and std match reconstruct and reconstruct_std (a few standard errors)."""
    seqs, models = small
    x = seqs[0]
    obs = np.ones_like(x, bool)
    obs[40:60, 0] = False
    for m in models:
        mean, std = m.reconstruct(x, obs), m.reconstruct_std(x, obs)
        d = np.stack(m.reconstruct_draws(0, x, obs, 400))
        assert np.array_equal(d[:, obs], np.broadcast_to(x[obs], d[:, obs].shape))
        se = std[~obs].max() / np.sqrt(400)
        assert np.abs(d.mean(0) - mean).max() < 4 * se
        assert np.abs(d.std(0) - std).max() < 4 * se / np.sqrt(2) + 1e-3
        # neighbouring frames of a draw are correlated (a smooth trajectory, not white noise)
        dev = d[:, 41:59, 0] - mean[41:59, 0]
        assert np.corrcoef(dev[:, :-1].ravel(), dev[:, 1:].ravel())[0, 1] > 0.5


def test_reconstruct_posterior_equals_the_three_separate_calls(small):
    seqs, models = small
    x = seqs[1]
    obs = np.ones_like(x, bool)
    obs[10:30, 1] = obs[70:75] = False
    for m in models:
        mean, std, draws = m.reconstruct_posterior(x, obs, num_draws=3, key=5)
        assert np.allclose(mean, m.reconstruct(x, obs), atol=1e-12)
        assert np.allclose(std, m.reconstruct_std(x, obs), atol=1e-12)
        for a, b in zip(draws, m.reconstruct_draws(5, x, obs, 3)):
            assert np.allclose(a, b, atol=1e-12)


def test_cli_fill_bvh_and_a_model_of_other_channels(files, walk, capsys, tmp_path):
    from posehmm.data.io import read_motion
    from posehmm.data.writers import write_bvh

    _, _, take = walk
    bvh = tmp_path / "take.bvh"
    write_bvh(bvh, take)
    rc, _, err = run(capsys, "fill", bvh, "--method", "spline", "--gap", "all:1:1.2", "--out", tmp_path / "o.bvh",
                     "--quiet")
    assert rc == 0, err
    src, got = read_motion(bvh), read_motion(tmp_path / "o.bvh")
    miss = missing_mask(src, [Gap("all", 1.0, 1.2)])
    assert got.frame_rate == pytest.approx(src.frame_rate) and got.channel_names == src.channel_names
    assert np.array_equal(got.channels[~miss], src.channels[~miss])
    assert np.isfinite(got.channels).all()
    rc, _, err = run(capsys, "fill", bvh, "--model", files / "walk.npz", "--gap", "all:1:1.2", "--out",
                     tmp_path / "m.bvh", "--quiet")
    assert rc == 2 and "trained on a skeleton with other channels" in one_error_line(err)


def test_cli_fill_nan_values_plot_and_view(files, walk, capsys, tmp_path):
    from posehmm.data.writers import format_amc

    _, _, take = walk
    x = take.channels.copy()
    x[100:130, take.channel_names.index("rtibia_rx")] = 12345.5          # written as NaN below
    text = format_amc(take.with_channels(x), take.skeleton, asf_name="01.asf").replace("12345.5", "NaN")
    (tmp_path / "01_09.amc").write_text(text)
    (tmp_path / "01.asf").write_text((files / "01.asf").read_text())
    rc, out, err = run(capsys, "fill", tmp_path / "01_09.amc", "--model", files / "walk.npz", "--out",
                       tmp_path / "o.amc", "--plot", tmp_path / "o.png", "--view", tmp_path / "o.html", "--quiet")
    assert rc == 0, err
    assert "30 NaN" in out
    assert (tmp_path / "o.png").stat().st_size > 1000 and (tmp_path / "o.html").stat().st_size > 1000
    rc, _, err = run(capsys, "evaluate", "likelihood", "--model", files / "walk.npz", tmp_path / "01_09.amc")
    assert rc == 2 and "expected" in one_error_line(err)          # every other command still refuses NaN


def test_frame_wise_models_draw_around_the_posterior_mean(small):
    """deltas=0: reconstruct_posterior is the three calls; the draws are mean + std * white noise."""
    from posehmm.models import HHMM

    seqs, _ = small
    m = HHMM(3).fit(seqs)
    x = seqs[2]
    obs = np.ones_like(x, bool)
    obs[20:40, 2] = False
    mean, std, draws = m.reconstruct_posterior(x, obs, num_draws=300, key=1)
    assert np.allclose(mean, m.reconstruct(x, obs)) and np.allclose(std, m.reconstruct_std(x, obs))
    d = np.stack(draws)
    assert np.array_equal(d[:, obs], np.broadcast_to(x[obs], d[:, obs].shape))
    assert np.abs(d.mean(0) - mean).max() < 4 * std.max() / np.sqrt(300)
    assert np.abs(d.std(0)[~obs] / std[~obs] - 1).max() < 0.25


@pytest.mark.slow
def test_the_command_keeps_compiled_programs(files, tmp_path):
    """``posehmm`` turns on JAX's persistent compilation cache in $XDG_CACHE_HOME/posehmm/jax (a real process,
    without the tests' own cache)."""
    import os
    import subprocess

    from cli_helpers import CLI

    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_PERSISTENT") and k != "JAX_COMPILATION_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")
    r = subprocess.run([*CLI, "fill", str(files / "01_08.amc"), "--model", str(files / "walk.npz"), "--gap",
                        "head:1:1.5", "--out", str(tmp_path / "o.amc"), "--quiet"], env=env, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert len(list((tmp_path / "cache" / "posehmm" / "jax").glob("*"))) > 5


def test_compilation_cache_respects_the_users_choice(monkeypatch, tmp_path):
    from posehmm import runtime

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", "/somewhere/else")
    assert runtime.use_compilation_cache() == "/somewhere/else"              # the user's folder stands
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR")
    monkeypatch.setenv("POSEHMM_NO_COMPILATION_CACHE", "1")
    assert runtime.use_compilation_cache() is None and "JAX_COMPILATION_CACHE_DIR" not in os.environ
    assert not (tmp_path / "posehmm").exists()
    assert runtime.compilation_cache_dir() == tmp_path / "posehmm" / "jax"
