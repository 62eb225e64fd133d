"""``posehmm sample``: bounded requests (refused at parse time, before JAX), chunked drawing that
gives the numbers of one ``model.sample`` call, and the streaming ``samples.npz`` writer."""

from __future__ import annotations

import subprocess
import sys
import zipfile

import numpy as np
import pytest

from posehmm.cli import sample as sample_cli
from posehmm.cli._npz_writer import NpzStreamWriter

from posehmm.configs.hmm import MAX_SEED
from cli_helpers import one_error_line, run


T = 4
"""Frames of the small requests below: one length, so the compiled samplers are shared."""


# ------------------------------------------------------------------------------ refused before JAX

@pytest.mark.parametrize("argv, message", [
    (["--num", "100001"], "--num must be <= 100000, got 100001"),
    (["--num", "0"], "--num must be >= 1, got 0"),
    (["--frames", "100001"], "--frames must be <= 100000, got 100001"),
    (["--frames", "10000000"], "--frames must be <= 100000"),
    (["--frames", "1e5"], "--frames expected an integer, got '1e5'"),
    (["--num", "1000", "--frames", "100000"], "--num x --frames must be <= 12000000 frames in all"),
    (["--num", "100000", "--frames", "121"], "got 100000 x 121 = 12100000"),
    (["--num", "1001", "--frames", "1000", "--format", "amc"], "must be <= 1000000 frames in all when AMC files"),
    (["--num", "1001", "--frames", "1000", "--format", "bvh"], "when BVH files are written"),
    (["--seed", str(2 ** 64)], f"--seed must be between 0 and {MAX_SEED}"),
    (["--seed", str(MAX_SEED + 1)], "--seed must be between 0 and"),
    (["--seed", "-1"], "--seed must be between 0 and"),
])
def test_requests_past_the_bounds_are_refused_before_jax_loads(argv, message, tmp_path):
    code = ("import sys; from posehmm.cli.main import main; rc = main(sys.argv[1:]); "
            "print('jax' in sys.modules); sys.exit(rc)")
    r = subprocess.run([sys.executable, "-c", code, "sample", "--model", "m.npz", "--out", "s", *argv],
                       cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stdout.strip() == "False", (r.stdout, r.stderr)
    line = one_error_line(r.stderr)
    assert message in line and line.startswith(f"error: {argv[0]}"), line
    assert list(tmp_path.iterdir()) == []


def test_bounds_are_in_the_help(capsys):
    rc, out, _ = run(capsys, "sample", "--help")
    text = " ".join(out.split())
    assert rc == 0
    for words in ("--num <= 100000", "--frames <= 100000", "<= 12000000 frames in all",
                  "<= 1000000 when AMC or BVH files are written", "<= 200000 for a baseline",
                  f"random seed, 0 to {MAX_SEED}", "at most 600 frames"):
        assert words in text, words


def test_the_largest_requests_pass_the_check():
    sample_cli.check_request(sample_cli.MAX_NUM, 120, "none")               # --num at its cap, default frames
    sample_cli.check_request(1, sample_cli.MAX_FRAMES, "amc")
    sample_cli.check_request(1000, 1000, "bvh")
    sample_cli.check_request(200, 1000, "auto", held=True)


def test_a_baseline_request_is_bounded_more_tightly():
    from posehmm.errors import InvalidValueError

    with pytest.raises(InvalidValueError, match=r"^--num x --frames must be <= 200000 frames in all for a baseline"):
        sample_cli.check_request(201, 1000, "none", held=True)


# ------------------------------------------------------------------------------------ the models

@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """Two small fitted models (hmm, hhmm-m) on demo walking, saved as 'posehmm fit' saves them:
    ``{kind: (path, model, pipeline)}``."""
    from posehmm.data.io import skeleton_record
    from posehmm.data.preprocess import Pipeline, PreprocessConfig
    from posehmm.datasets import demo_dataset
    from posehmm.models import HHMM, GaussianHMM
    from posehmm.runtime import enable_x64

    enable_x64()
    folder = tmp_path_factory.mktemp("tiny")
    motions = demo_dataset(subjects=(1,), trials=2, seconds=2.0)
    pipeline = Pipeline.fit(motions, PreprocessConfig())
    seqs = pipeline.transform_many(motions)
    out = {}
    for kind, model in (("hmm", GaussianHMM(num_states=2, seed=0, max_iter=1)),
                        ("hhmm-m", HHMM(num_states=2, seed=0, max_iter=1))):
        model.fit(seqs)
        model.data_info = {"files": ["demo"], "num_sequences": len(seqs), "skeleton": skeleton_record(motions[0])}
        path = folder / f"{kind}.npz"
        model.save(path, preprocessing=pipeline.to_dict())
        out[kind] = (path, model, pipeline)
    return out


def _reference_files(model, pipeline, seed, num, frames, fmt, folder):
    """What the one-call command wrote: ``model.sample`` of everything, then each sequence's file
    from the whole motion (format_amc / write_bvh)."""
    from posehmm.data.asf_amc import CMU_FRAME_RATE
    from posehmm.data.io import skeleton_from_record
    from posehmm.data.writers import format_amc, write_bvh

    skeleton = skeleton_from_record(model.data_info["skeleton"])
    samples = model.sample(seed, num, frames)
    motions = [pipeline.inverse(np.asarray(x), skeleton=skeleton, source=f"sample_{i:03d}", wrap=False)
               for i, x in enumerate(samples.x)]
    arrays = {"x": np.asarray(samples.x),
              "channels": np.stack([pipeline.wrap_angles(m.channels) for m in motions]),
              "channel_names": np.array(motions[0].channel_names), "feature_names": np.array(pipeline.feature_names),
              "frame_rate": np.array(pipeline.frame_rate), "seed": np.array(seed),
              "states": np.asarray(samples.states),
              "transition_matrices": np.asarray(samples.theta.transition_matrix),
              "means": np.asarray(samples.theta.means)}
    folder.mkdir()
    np.savez(folder / "samples.npz", **arrays)
    for i, m in enumerate(motions):
        if fmt == "amc":
            at_120 = m.resampled(CMU_FRAME_RATE)
            at_120 = at_120.with_channels(pipeline.wrap_angles(at_120.channels))
            (folder / f"sample_{i:03d}.amc").write_text(format_amc(at_120, skeleton, asf_name="skeleton.asf"))
        else:
            write_bvh(folder / f"sample_{i:03d}.bvh", m.with_channels(pipeline.wrap_angles(m.channels)), skeleton)
    return arrays


@pytest.mark.parametrize("kind, fmt", [("hmm", "amc"), ("hhmm-m", "bvh")])
def test_chunked_output_is_the_one_call_output(kind, fmt, tiny, tmp_path, capsys, monkeypatch):
    """N = 20 spans two chunks (16 + a bucket of 4); frames are formatted in blocks of 5 (AMC: 16 frames
    at 120 fps) / 3 (BVH) here so block joins are crossed too: every array and file is what one call gives."""
    path, model, pipeline = tiny[kind]
    monkeypatch.setattr(sample_cli, "_BLOCK_FRAMES", 5 if fmt == "amc" else 3)
    rc, out, err = run(capsys, "sample", "--model", path, "--num", 20, "--frames", T, "--seed", 11,
                       "--format", fmt, "--out", tmp_path / "gen", "--quiet")
    assert rc == 0 and err == "", err
    gen = tmp_path / "gen"
    names = [f"sample_{i:03d}.{fmt}" for i in range(20)]
    assert out.splitlines() == [str(gen / n) for n in ["samples.npz"] + (["skeleton.asf"] if fmt == "amc" else [])
                                + names]
    ref = _reference_files(model, pipeline, 11, 20, T, fmt, tmp_path / "ref")
    with np.load(gen / "samples.npz", allow_pickle=False) as z:
        assert z.files == list(ref)                                   # np.savez's members, in its order
        for name, a in ref.items():
            assert z[name].dtype == a.dtype and z[name].shape == a.shape, name
            np.testing.assert_array_equal(z[name], a, err_msg=name)
    with zipfile.ZipFile(gen / "samples.npz") as mine, zipfile.ZipFile(tmp_path / "ref" / "samples.npz") as theirs:
        for name in theirs.namelist():                                # the .npy bytes too (headers included)
            assert mine.read(name) == theirs.read(name), name
    for n in names:
        assert (gen / n).read_bytes() == (tmp_path / "ref" / n).read_bytes(), n


def test_one_sequence_draws_a_batch_of_one(tiny, tmp_path, capsys, monkeypatch):
    """``--num 1`` compiles and draws one sequence, not a chunk of 16; ``--num 20`` draws 16 + 4."""
    import posehmm.learn.generator as G

    seen = {"hhmm-m": [], "hmm": []}
    real_batch, real_paths = G.sample_batch, G._sample_paths

    def batch(key, gen, num_sequences, num_timesteps):
        seen["hhmm-m"].append(num_sequences)
        return real_batch(key, gen, num_sequences, num_timesteps)

    def paths(key, initial_probs, log_transition, means, log_sigma, *, num_timesteps):
        seen["hmm"].append(means.shape[0])
        return real_paths(key, initial_probs, log_transition, means, log_sigma, num_timesteps=num_timesteps)

    monkeypatch.setattr(G, "sample_batch", batch)
    monkeypatch.setattr(G, "_sample_paths", paths)
    for kind, num, sizes in (("hhmm-m", 1, [1]), ("hhmm-m", 20, [16, 4]), ("hmm", 1, [1]), ("hmm", 3, [4])):
        seen[kind].clear()
        rc, _, err = run(capsys, "sample", "--model", tiny[kind][0], "--num", num, "--frames", T,
                         "--format", "none", "--out", tmp_path / f"{kind}-{num}", "--quiet")
        assert rc == 0 and seen[kind] == sizes, (kind, num, seen[kind], err)


def test_progress_over_chunks_and_quiet(tiny, tmp_path, capsys):
    rc, _, err = run(capsys, "sample", "--model", tiny["hmm"][0], "--num", 40, "--frames", T, "--format", "none",
                     "--out", tmp_path / "a")
    lines = err.strip().splitlines()
    assert rc == 0 and any(ln.startswith("sample sequences: 40/40 seq in ") for ln in lines), err
    rc, _, err = run(capsys, "sample", "--model", tiny["hmm"][0], "--num", 40, "--frames", T, "--format", "none",
                     "--out", tmp_path / "b", "--quiet")
    assert rc == 0 and err == ""


def test_the_gif_is_bounded(tiny, tmp_path, capsys, monkeypatch):
    import posehmm.viz.animate as animate

    calls = []

    def fake(motions, out, **kw):
        calls.append((len(motions), kw))
        out.write_bytes(b"GIF89a")
        return out

    monkeypatch.setattr(animate, "animate_motions", fake)
    rc, out, err = run(capsys, "sample", "--model", tiny["hhmm-m"][0], "--num", 20, "--frames", T, "--gif",
                       "--format", "none", "--out", tmp_path / "g", "--quiet")
    assert rc == 0, err
    assert calls == [(4, {"fps": tiny["hhmm-m"][2].frame_rate, "max_frames": sample_cli.GIF_MAX_FRAMES})]
    assert out.splitlines()[-1] == str(tmp_path / "g" / "samples.gif")


# ----------------------------------------------------------------------------- chunks of the models

@pytest.mark.parametrize("kind", ["hmm", "hhmm-m"])
def test_model_sample_of_a_slice_is_those_rows_of_the_whole(kind, tiny):
    from posehmm.errors import InvalidValueError
    from posehmm.learn.generator import sample_chunks

    model = tiny[kind][1]
    whole = model.sample(5, 37, T)
    assert sample_chunks(37) == [(0, 16), (16, 32), (32, 37)] and sample_chunks(1) == [(0, 1)]
    for sl in (slice(0, 16), slice(16, 32), slice(32, 37), slice(3, 30), slice(36, 37), slice(None)):
        part = model.sample(5, 37, T, sequences=sl)
        for a, b in ((whole.x, part.x), (whole.states, part.states),
                     (whole.theta.transition_matrix, part.theta.transition_matrix),
                     (whole.theta.means, part.theta.means)):
            a, b = np.asarray(a)[sl], np.asarray(b)
            assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), (kind, sl)
        assert part.x.flags.writeable
    for bad in (slice(5, 5), slice(0, 10, 2), 3):
        with pytest.raises(InvalidValueError, match="sequences must be"):
            model.sample(5, 37, T, sequences=bad)


# ------------------------------------------------------------------------------ the .npz writer

def test_npz_writer_matches_savez_with_interleaved_chunks(tmp_path):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(23, 5, 3))
    s = rng.integers(0, 4, size=(23, 5)).astype(np.int32)
    names = np.array(["a", "bb", "ccc"])
    with NpzStreamWriter(tmp_path / "w.npz") as npz:
        for lo in range(0, 23, 4):
            npz.append("x", x[lo:lo + 4])
            if lo == 0:
                npz.add("names", names)
                npz.add("rate", np.array(30.0))
            npz.append("s", s[lo:lo + 4])
    np.savez(tmp_path / "ref.npz", x=x, names=names, rate=np.array(30.0), s=s)
    with np.load(tmp_path / "w.npz", allow_pickle=False) as z:
        assert z.files == ["x", "names", "rate", "s"]
        for k, a in (("x", x), ("names", names), ("rate", np.array(30.0)), ("s", s)):
            assert z[k].dtype == a.dtype and np.array_equal(z[k], a), k
    with zipfile.ZipFile(tmp_path / "w.npz") as a, zipfile.ZipFile(tmp_path / "ref.npz") as b:
        assert [i.compress_type for i in a.infolist()] == [zipfile.ZIP_STORED] * 4
        for name in b.namelist():
            assert a.read(name) == b.read(name), name
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ref.npz", "w.npz"]          # no spool left


def test_npz_writer_refuses_a_chunk_of_another_shape_and_leaves_nothing(tmp_path):
    with pytest.raises(ValueError, match="chunk of dtype float64 and shape"):
        with NpzStreamWriter(tmp_path / "w.npz") as npz:
            npz.append("x", np.zeros((2, 3)))
            npz.append("x", np.zeros((2, 4)))
    with pytest.raises(ValueError, match="already given"):
        with NpzStreamWriter(tmp_path / "w.npz") as npz:
            npz.add("x", np.zeros(2))
            npz.append("x", np.zeros((2, 4)))
    assert list(tmp_path.iterdir()) == []


def test_npz_writer_writes_a_2_0_header_when_1_0_cannot_hold_it(tmp_path):
    dtype = np.dtype([(f"field_{i:05d}", "<f8") for i in range(3000)])      # a header past 64 KiB
    a = np.zeros((3,), dtype)
    with NpzStreamWriter(tmp_path / "w.npz") as npz:
        npz.append("a", a[:1])
        npz.append("a", a[1:])
    with zipfile.ZipFile(tmp_path / "w.npz") as z, z.open("a.npy") as f:
        assert np.lib.format.read_magic(f) == (2, 0)
    with np.load(tmp_path / "w.npz", allow_pickle=False, max_header_size=10 ** 6) as z:
        assert z["a"].dtype == dtype and z["a"].shape == (3,)


# ------------------------------------------------------------------------------------- measured

@pytest.mark.slow
def test_a_long_sequence_stays_small_in_memory(tiny, tmp_path):
    """``--num 1 --frames 100000`` (the --frames cap) with AMC output: the file is written a block
    at a time (the one-string writer took 4.4 GB). The child's own peak, measured on 2 cores: 2.70 GB
    warm and 2.76 GB with a cold compilation cache."""
    # The child reports its own peak (RUSAGE_CHILDREN would be the largest of every subprocess this
    # worker has run, other tests' included).
    code = ("import resource, sys\nfrom posehmm.cli.main import main\nrc = main(sys.argv[1:])\n"
            "print('peak_kb', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)\nsys.exit(rc)")
    r = subprocess.run([sys.executable, "-c", code, "sample", "--model", str(tiny["hmm"][0]), "--num", "1",
                        "--frames", "100000", "--out", "gen", "--quiet"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    peak_mb = int(r.stderr.strip().splitlines()[-1].split()[1]) / 1024
    assert peak_mb < 3500, peak_mb
    assert (tmp_path / "gen" / "sample_000.amc").stat().st_size > 100e6
