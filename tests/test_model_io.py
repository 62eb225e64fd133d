"""Model files: save -> load gives identical predictions; bad files give ModelFileError."""

import json
import zipfile

import jax
import numpy as np
import pytest

from posehmm import __version__
from posehmm.errors import ModelFileError
from posehmm.models import HHMM, GaussianHMM, load
from posehmm.models.io import FORMAT_VERSION, read_model_file, write_model_file

Q, D, N, T = 3, 2, 40, 200      # the shapes of test_hhmm.py, so compiled code is shared


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(7)
    centres = np.array([[-3.0, 0.0], [0.0, 3.0], [3.0, 0.0]])
    seqs = []
    for n in range(N):
        z = np.repeat(rng.integers(0, Q, size=T // 20), 20)
        seqs.append(centres[z] + 0.3 * n / N + 0.5 * rng.normal(size=(T, D)))
    return seqs


@pytest.fixture(scope="module")
def models(data):
    hhmm = HHMM(num_states=Q, seed=3, max_iter=2).fit(data)
    tied = HHMM(num_states=Q, seed=3, max_iter=2, tie_means=True).fit(data)
    hmm = GaussianHMM(num_states=Q, seed=3, max_iter=5).fit(data)
    return {"hhmm": hhmm, "tied": tied, "hmm": hmm}


@pytest.mark.slow
@pytest.mark.parametrize("name", ["hhmm", "tied", "hmm"])
def test_save_load_identical_predictions(tmp_path, data, models, name):
    model = models[name]
    path = tmp_path / "model.npz"
    prep = {"format": "posehmm.preprocess", "kept": [1, 2], "note": "opaque"}
    model.save(path, preprocessing=prep)
    back = load(path)
    assert type(back) is type(model) and back.kind == model.kind
    assert back.preprocessing == prep
    assert back.config == model.config
    np.testing.assert_array_equal(back.score(data).log_likelihood, model.score(data).log_likelihood)
    obs = [np.ones((T, D), bool) for _ in data]
    for o in obs:
        o[:50, 0] = False
    for a, b in zip(back.reconstruct(data, obs), model.reconstruct(data, obs)):
        np.testing.assert_array_equal(a, b)
    if name != "hmm":
        for a, b in zip(back.hyper, model.hyper):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
            assert np.asarray(a).dtype == np.asarray(b).dtype
        if name == "tied":
            np.testing.assert_array_equal(np.asarray(back.tied_means), np.asarray(model.tied_means))
    else:
        for a, b in zip(back.params, model.params):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert back.info.num_iterations == model.info.num_iterations
    np.testing.assert_allclose(back.info.objective, model.info.objective, rtol=0)


@pytest.mark.slow
def test_metadata_and_no_pickle(tmp_path, models):
    path = tmp_path / "m.npz"
    models["hhmm"].save(path)
    kind, arrays, meta = read_model_file(path)
    assert kind == "hhmm-m"
    assert meta["format_version"] == FORMAT_VERSION and meta["posehmm_version"] == __version__
    assert meta["num_states"] == Q and meta["emission_dim"] == D and meta["seed"] == 3
    assert meta["config"]["num_states"] == Q and meta["preprocessing"] is None
    assert meta["training"]["iterations"] == models["hhmm"].info.num_iterations
    assert set(arrays) == {"initial_probs", "log_sigma", "concentration", "prior_means", "prior_log_scale"}
    with np.load(path, allow_pickle=False) as z:                     # readable without pickle
        assert json.loads(str(z["__metadata__"][()]))["kind"] == "hhmm-m"
    # atomic write: no temporary files left behind, an existing file is replaced
    models["hmm"].save(path)
    assert load(path).kind == "hmm"
    assert [p.name for p in tmp_path.iterdir()] == ["m.npz"]


@pytest.mark.slow
def test_adversarial_kind_shares_the_format(tmp_path, models, data):
    """An HHMM-A learner saves the same HHMMHyper arrays under kind 'hhmm-a' (plus extras)."""
    m = HHMM.from_hyper(models["hhmm"].hyper, kind="hhmm-a", extra={"discriminator_w": np.arange(6.0)},
                        seed=11)
    path = tmp_path / "adv.npz"
    m.save(path)
    back = load(path)
    assert isinstance(back, HHMM) and back.kind == "hhmm-a" and back.config.seed == 11
    np.testing.assert_array_equal(back.extra["discriminator_w"], np.arange(6.0))
    np.testing.assert_array_equal(back.score(data).log_likelihood, models["hhmm"].score(data).log_likelihood)
    with pytest.raises(Exception, match="not a GaussianHMM"):
        GaussianHMM.load(path)


def _rewrite_meta(src, dst, **changes):
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: np.array(z[k]) for k in z.files}
    meta = json.loads(str(arrays.pop("__metadata__")[()]))
    meta.update(changes)
    np.savez(dst, __metadata__=np.array(json.dumps(meta)), **arrays)


@pytest.mark.slow
def test_bad_files(tmp_path, models):
    good = tmp_path / "good.npz"
    models["hhmm"].save(good)
    newer = tmp_path / "newer.npz"
    _rewrite_meta(good, newer, format_version=FORMAT_VERSION + 1)
    with pytest.raises(ModelFileError, match="unknown model format version 2.*newer posehmm"):
        load(newer)
    kind = tmp_path / "kind.npz"
    _rewrite_meta(good, kind, kind="hhmm-z")
    with pytest.raises(ModelFileError, match="unknown model kind 'hhmm-z'"):
        load(kind)
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(ModelFileError, match="corrupt or truncated"):
        load(truncated)
    garbage = tmp_path / "garbage.npz"
    garbage.write_text("hello")
    with pytest.raises(ModelFileError, match=str(garbage)):
        load(garbage)
    plain = tmp_path / "plain.npz"
    np.savez(plain, a=np.zeros(3))
    with pytest.raises(ModelFileError, match="not a posehmm model file"):
        load(plain)
    shape = tmp_path / "shape.npz"
    with np.load(good, allow_pickle=False) as z:
        arrays = {k: np.array(z[k]) for k in z.files}
    arrays["concentration"] = np.ones((2, 2))
    np.savez(shape, **arrays)
    with pytest.raises(ModelFileError, match="'concentration' has shape"):
        load(shape)
    arrays["concentration"] = np.full((Q, Q), np.nan)
    np.savez(shape, **arrays)
    with pytest.raises(ModelFileError, match="finite"):
        load(shape)
    with pytest.raises(FileNotFoundError):
        load(tmp_path / "missing.npz")
    with zipfile.ZipFile(tmp_path / "z.npz", "w") as zf:
        zf.writestr("__metadata__.npy", b"not an npy")
    with pytest.raises(ModelFileError):
        load(tmp_path / "z.npz")


def test_unfitted_and_unserialisable(tmp_path):
    with pytest.raises(Exception, match="not fitted"):
        HHMM(num_states=2).save(tmp_path / "x.npz")
    with pytest.raises(ModelFileError, match="JSON"):
        write_model_file(tmp_path / "y.npz", "hmm", {"a": np.zeros(2)}, {"bad": object()})
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
def test_sample_identical_after_load(tmp_path, models):
    path = tmp_path / "s.npz"
    models["hhmm"].save(path)
    a = models["hhmm"].sample(jax.random.PRNGKey(4), 20, 16)
    b = load(path).sample(jax.random.PRNGKey(4), 20, 16)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.states, b.states)
