"""The comparison baselines (CRBM, ERD, GPDM): gradients against oracles, learning a periodic
motion well enough to fill in hidden channels, save/load round trips and input errors."""

from __future__ import annotations

import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import multivariate_normal

from posehmm import registry
from posehmm.baselines import CRBM, ERD, GPDM, Baseline, load
from posehmm.baselines import crbm as crbm_mod
from posehmm.baselines import erd as erd_mod
from posehmm.baselines import gpdm as gpdm_mod
from posehmm.errors import InvalidValueError, ModelFileError, ShapeError

T, D = 60, 6
HIDDEN = [1, 4]


def periodic_motion(num_sequences: int, seed: int, noise: float = 0.05) -> list[np.ndarray]:
    """``D`` phase-shifted unit-variance sinusoids (period 18-22 frames, random phase) plus noise."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(num_sequences):
        phase, period = rng.uniform(0, 2 * np.pi), rng.uniform(18, 22)
        t = np.arange(T)[:, None]
        x = np.sqrt(2) * np.sin(2 * np.pi * t / period + phase + 2 * np.pi * np.arange(D) / D)
        out.append(x + noise * rng.standard_normal(x.shape))
    return out


def hide_first_half(x: np.ndarray, channels=HIDDEN) -> np.ndarray:
    observed = np.ones(x.shape, bool)
    observed[: x.shape[0] // 2, channels] = False
    return observed


def pcc_hidden(x, filled, observed) -> float:
    """Mean over hidden channels of Pearson's r over the hidden frames."""
    rs = []
    for d in np.flatnonzero((~observed).any(axis=0)):
        rows = ~observed[:, d]
        rs.append(np.corrcoef(x[rows, d], filled[rows, d])[0, 1])
    return float(np.mean(rs))


SMALL = {
    "crbm": lambda: CRBM(num_hidden=16, order=3, learning_rate=1e-2, num_epochs=100, batch_size=32, seed=0),
    "erd": lambda: ERD(num_hidden=32, encoder_sizes=(16,), decoder_sizes=(16,), window=20, batch_size=8,
                       num_steps=200, learning_rate=1e-2, seed_length=5, seed=0),
    "gpdm": lambda: GPDM(num_iters=60, recon_iters=40, seed=0),
}
# The learning tests compile each model's training and inference programs (seconds each on 2 CPU
# cores), so they run with the slow tests (`-m slow`, which CI runs too).
LEARN = [pytest.param(n, marks=pytest.mark.slow) for n in ("crbm", "erd", "gpdm")]


@pytest.fixture(scope="module")
def train_data():
    return periodic_motion(4, seed=0)


@pytest.fixture(scope="module")
def test_data():
    return periodic_motion(2, seed=1)


_FITTED: dict = {}


def fitted(name: str, train):
    if name not in _FITTED:
        _FITTED[name] = SMALL[name]().fit(train, progress=False)
    return _FITTED[name]


# --------------------------------------------------------------------------- CRBM oracles


def _tiny_crbm(rng, d=3, h=4, order=2, dtype=np.float64):
    return crbm_mod.CRBMParams(
        weights=jnp.asarray(rng.standard_normal((d, h)), dtype),
        visible_bias=jnp.asarray(rng.standard_normal(d), dtype),
        hidden_bias=jnp.asarray(rng.standard_normal(h), dtype),
        past_visible=jnp.asarray(0.3 * rng.standard_normal((order * d, d)), dtype),
        past_hidden=jnp.asarray(0.3 * rng.standard_normal((order * d, h)), dtype))


def _crbm_cd_objective(prm, v, past, v_neg):
    return jnp.mean(crbm_mod.free_energy(prm, v, past)) - jnp.mean(crbm_mod.free_energy(prm, v_neg, past))


@jax.jit
def _crbm_oracle(prm, v, past, v_neg):
    """One compiled program for both CRBM oracle tests: F per frame, jax.grad of the CD objective, CD step."""
    return (crbm_mod.free_energy(prm, v, past), jax.grad(_crbm_cd_objective)(prm, v, past, v_neg),
            crbm_mod.cd_gradients(prm, v, past, v_neg))


def _crbm_case(seed):
    rng = np.random.default_rng(seed)
    p = _tiny_crbm(rng)
    v, v_neg = rng.standard_normal((5, 3)), rng.standard_normal((5, 3))
    past = rng.standard_normal((5, 6))
    return p, v, past, v_neg


def test_crbm_free_energy_equals_brute_force_marginal():
    """F(v|p) = -log sum_h exp(-E(v, h|p)) over all 2^H hidden vectors, per frame."""
    p, v, past, v_neg = _crbm_case(0)
    got = np.asarray(_crbm_oracle(p, jnp.asarray(v), jnp.asarray(past), jnp.asarray(v_neg))[0])
    w = np.asarray(p.weights)
    for i in range(v.shape[0]):
        a_dyn = np.asarray(p.visible_bias) + past[i] @ np.asarray(p.past_visible)
        b_dyn = np.asarray(p.hidden_bias) + past[i] @ np.asarray(p.past_hidden)
        energies = [0.5 * np.sum((v[i] - a_dyn) ** 2) - np.dot(h, b_dyn) - v[i] @ w @ np.asarray(h)
                    for h in itertools.product([0.0, 1.0], repeat=w.shape[1])]
        expected = -np.log(np.sum(np.exp(-np.asarray(energies))))
        np.testing.assert_allclose(got[i], expected, rtol=1e-12)


def test_crbm_cd_update_is_free_energy_gradient_difference():
    """cd_gradients = -(d mean F(data)/dθ - d mean F(reconstruction)/dθ), checked with jax.grad."""
    p, v, past, v_neg = _crbm_case(1)
    _, auto, cd = _crbm_oracle(p, jnp.asarray(v), jnp.asarray(past), jnp.asarray(v_neg))
    for name in crbm_mod.CRBMParams._fields:
        np.testing.assert_allclose(np.asarray(getattr(cd, name)), -np.asarray(getattr(auto, name)),
                                   rtol=1e-10, atol=1e-12, err_msg=name)


def test_crbm_past_windows_order_newest_first():
    x = np.arange(12.0).reshape(6, 2)
    cur, past = crbm_mod.past_windows(x, 2)
    np.testing.assert_array_equal(cur, x[2:])
    np.testing.assert_array_equal(past[0], np.concatenate([x[1], x[0]]))
    np.testing.assert_array_equal(past[-1], np.concatenate([x[4], x[3]]))


# --------------------------------------------------------------------------- ERD oracle


@pytest.mark.slow
def test_erd_loss_gradient_matches_finite_differences():
    rng = np.random.default_rng(2)
    net = erd_mod.init_erd_net(rng, 2, (3,), 3, 2, (3,), np.float64)
    windows = jnp.asarray(rng.standard_normal((2, 5, 2)))
    noise = jnp.asarray(0.1 * rng.standard_normal((2, 4, 2)))
    leaves, treedef = jax.tree_util.tree_flatten(net)
    value_and_grad = jax.jit(jax.value_and_grad(erd_mod.batch_loss))
    grads = jax.tree_util.tree_leaves(value_and_grad(net, windows, noise)[1])
    direction = [rng.standard_normal(np.shape(g)) for g in grads]
    analytic = sum(float(np.sum(np.asarray(g) * u)) for g, u in zip(grads, direction))

    def loss_at(eps):
        moved = [np.asarray(leaf) + eps * u for leaf, u in zip(leaves, direction)]   # NumPy: no eager compiles
        return float(value_and_grad(jax.tree_util.tree_unflatten(treedef, moved), windows, noise)[0])

    h = 1e-5
    numeric = (loss_at(h) - loss_at(-h)) / (2 * h)
    np.testing.assert_allclose(analytic, numeric, rtol=1e-6)


# --------------------------------------------------------------------------- GPDM oracles


# One compiled program serves both GPDM oracle tests (same tiny shapes).
_gpdm_value_and_grad = jax.jit(jax.value_and_grad(gpdm_mod.neg_log_posterior))


def _tiny_gpdm(rng, lengths=(3, 4), d_obs=2, d=2):
    n = sum(lengths)
    params = gpdm_mod.GPDMParams(latents=jnp.asarray(rng.standard_normal((n, d))),
                                 log_obs=jnp.asarray(rng.normal(0, 0.3, 3)),
                                 log_dyn=jnp.asarray(rng.normal(0, 0.3, 4)))
    ins, outs, firsts = gpdm_mod.sequence_pairs(np.asarray(lengths))
    y = jnp.asarray(rng.standard_normal((n, d_obs)))
    return params, y, jnp.asarray(ins), jnp.asarray(outs), jnp.asarray(firsts)


@pytest.mark.slow
def test_gpdm_objective_equals_gaussian_log_densities():
    """L = -sum log N(y_col | 0, K_Y) - λ sum log N(x_out col | 0, K_X) + ½|x_1|² + priors, up to constants."""
    rng = np.random.default_rng(3)
    params, y, ins, outs, firsts = _tiny_gpdm(rng)
    lam, jitter = 1.7, 1e-6
    got = float(_gpdm_value_and_grad(params, y, ins, outs, firsts, jnp.asarray(lam), jnp.asarray(jitter))[0])
    x = np.asarray(params.latents)
    b = np.exp(np.asarray(params.log_obs))
    a = np.exp(np.asarray(params.log_dyn))

    def sq(u, w):
        return ((u[:, None, :] - w[None, :, :]) ** 2).sum(-1)

    k_y = b[0] * np.exp(-0.5 * b[1] * sq(x, x)) + (1 / b[2] + jitter) * np.eye(len(x))
    xi, xo = x[np.asarray(ins)], x[np.asarray(outs)]
    k_x = a[0] * np.exp(-0.5 * a[1] * sq(xi, xi)) + a[2] * xi @ xi.T + (1 / a[3] + jitter) * np.eye(len(xi))
    y_np = np.asarray(y)
    obs = -sum(multivariate_normal(np.zeros(len(x)), k_y).logpdf(y_np[:, j]) for j in range(y_np.shape[1]))
    dyn = -sum(multivariate_normal(np.zeros(len(xi)), k_x).logpdf(xo[:, j]) for j in range(xo.shape[1]))
    const = 0.5 * math.log(2 * math.pi) * (y_np.size + lam * xo.size)
    expected = (obs + lam * dyn - const + 0.5 * np.sum(x[np.asarray(firsts)] ** 2)
                + np.sum(np.asarray(params.log_obs)) + np.sum(np.asarray(params.log_dyn)))
    np.testing.assert_allclose(got, expected, rtol=1e-10)


@pytest.mark.slow
def test_gpdm_objective_gradient_matches_finite_differences():
    rng = np.random.default_rng(4)
    params, y, ins, outs, firsts = _tiny_gpdm(rng)
    args = (y, ins, outs, firsts, jnp.asarray(2.0), jnp.asarray(1e-6))
    grad = _gpdm_value_and_grad(params, *args)[1]
    direction = gpdm_mod.GPDMParams(*(jnp.asarray(rng.standard_normal(np.shape(p))) for p in params))
    analytic = sum(float(np.sum(np.asarray(g) * np.asarray(u))) for g, u in zip(grad, direction))

    def at(eps):   # moved in NumPy: no eager compiles
        moved = gpdm_mod.GPDMParams(*(np.asarray(p) + eps * np.asarray(u) for p, u in zip(params, direction)))
        return float(_gpdm_value_and_grad(moved, *args)[0])

    h = 1e-5
    np.testing.assert_allclose(analytic, (at(h) - at(-h)) / (2 * h), rtol=1e-6)


def test_gpdm_sequence_pairs_stay_within_sequences():
    ins, outs, firsts = gpdm_mod.sequence_pairs(np.array([3, 2, 4]))
    np.testing.assert_array_equal(ins, [0, 1, 3, 5, 6, 7])
    np.testing.assert_array_equal(outs, [1, 2, 4, 6, 7, 8])
    np.testing.assert_array_equal(firsts, [0, 3, 5])


# --------------------------------------------------------------------------- learning


@pytest.mark.parametrize("name", LEARN)
def test_reconstructs_hidden_channels_of_periodic_motion(name, train_data, test_data):
    model = fitted(name, train_data)
    assert np.all(np.isfinite(model.info.objective)) and model.info.seconds > 0
    for x in test_data:
        observed = hide_first_half(x)
        filled = model.reconstruct(np.where(observed, x, np.nan), observed)
        np.testing.assert_array_equal(filled[observed], x[observed])
        r = pcc_hidden(x, filled, observed)
        print(f"{name}: hidden-channel PCC {r:.4f}")
        assert r > 0.8, f"{name}: PCC {r:.3f} on hidden channels"
        # far better than predicting the channel mean (MSE ~ 1 in these units)
        assert np.mean((filled - x)[~observed] ** 2) < 0.3


@pytest.mark.parametrize("name", LEARN)
def test_save_load_gives_identical_predictions(name, train_data, test_data, tmp_path):
    model = fitted(name, train_data)
    path = tmp_path / f"{name}.npz"
    model.save(path, preprocessing={"fps": 30})
    again = load(path)
    assert again.preprocessing == {"fps": 30}
    assert type(again) is type(model) and again.info.num_iterations == model.info.num_iterations
    x = test_data[0]
    observed = hide_first_half(x)
    np.testing.assert_array_equal(again.reconstruct(x, observed), model.reconstruct(x, observed))
    np.testing.assert_array_equal(again.sample(3, 3, 20).x, model.sample(3, 3, 20).x)
    arrays, config = model.to_arrays()
    rebuilt = registry.model_class(name).from_arrays(arrays, config)
    np.testing.assert_array_equal(rebuilt.reconstruct(x, observed), model.reconstruct(x, observed))


@pytest.mark.parametrize("name", LEARN)
def test_sample_shapes_seeds_and_determinism(name, train_data):
    model = fitted(name, train_data)
    a = model.sample(7, 3, 20).x
    assert len(a) == 3 and all(s.shape == (20, D) and np.all(np.isfinite(s)) for s in a)
    np.testing.assert_array_equal(a, model.sample(7, 3, 20).x)
    assert not np.array_equal(a, model.sample(8, 3, 20).x)
    # the generated motion keeps moving (does not collapse to a constant pose)
    assert np.mean([s.std(axis=0).mean() for s in a]) > 0.3


@pytest.mark.parametrize("name", LEARN)
def test_fit_is_deterministic_under_seed(name, train_data):
    model = fitted(name, train_data)
    again = SMALL[name]().fit(train_data, progress=False)
    arrays_a, _ = model.to_arrays()
    arrays_b, _ = again.to_arrays()
    for k in arrays_a:
        np.testing.assert_array_equal(arrays_a[k], arrays_b[k], err_msg=k)


# --------------------------------------------------------------------------- interface and errors


def test_registry_and_common_interface():
    from posehmm.baselines import TSBN

    baselines = {k: registry.model_class(k) for k in registry.kinds() if registry.info(k).size != "num_states"}
    assert baselines == {"crbm": CRBM, "erd": ERD, "gpdm": GPDM, "tsbn": TSBN}
    for cls in baselines.values():
        model = cls(seed=0)
        for attr in ("fit", "reconstruct", "sample", "to_arrays", "from_arrays", "save", "load"):
            assert callable(getattr(model, attr))


def test_unfitted_model_and_bad_inputs_raise(train_data):
    with pytest.raises(InvalidValueError, match="fitted"):
        CRBM().reconstruct(np.zeros((5, D)), np.ones((5, D), bool))
    with pytest.raises(InvalidValueError, match="num_hidden"):
        CRBM(num_hidden=0)
    with pytest.raises(InvalidValueError, match="learning_rate"):
        ERD(learning_rate=float("nan"))
    bad = [train_data[0], train_data[1].copy()]
    bad[1][3, 2] = np.nan
    with pytest.raises(InvalidValueError, match=r"sequences\[1\].*frame 3"):
        CRBM(num_epochs=1).fit(bad, progress=False)
    with pytest.raises(ShapeError, match=r"sequences\[1\] has 5 channels"):
        GPDM().fit([train_data[0], train_data[1][:, :5]], progress=False)
    with pytest.raises(ShapeError, match="list of"):
        ERD().fit(train_data[0], progress=False)
    with pytest.raises(InvalidValueError, match="at least 4"):
        CRBM(order=3).fit([train_data[0][:3]], progress=False)


def test_reconstruct_input_errors(train_data):
    model = fitted("crbm", train_data)
    x = train_data[0]
    with pytest.raises(ShapeError, match="emission_dim=6"):
        model.reconstruct(x[:, :5], np.ones((T, 5), bool))
    with pytest.raises(ShapeError, match="observed must have the shape"):
        model.reconstruct(x, np.ones((T, 5), bool))
    nan_obs = x.copy()
    nan_obs[0, 0] = np.nan
    with pytest.raises(InvalidValueError, match="observed entries"):
        model.reconstruct(nan_obs, np.ones(x.shape, bool))
    with pytest.raises(InvalidValueError, match="num_sequences"):
        model.sample(0, 0, 10)


def test_model_file_errors(train_data, tmp_path):
    model = fitted("crbm", train_data)
    path = tmp_path / "m.npz"
    model.save(path)
    with pytest.raises(ModelFileError, match="not 'erd'"):
        ERD.load(path)
    arrays, config = model.to_arrays()
    del arrays["param_weights"]
    with pytest.raises(ModelFileError, match="param_weights"):
        CRBM.from_arrays(arrays, config)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file")
    with pytest.raises(ModelFileError, match="junk.npz"):
        Baseline.load(junk)
    np.savez(tmp_path / "plain.npz", a=np.zeros(2))
    with pytest.raises(ModelFileError, match="plain.npz"):
        load(tmp_path / "plain.npz")
    arrays, config = model.to_arrays()
    arrays["param_hidden_bias"] = arrays["param_hidden_bias"][:3]
    with pytest.raises(ModelFileError, match="param_hidden_bias"):
        CRBM.from_arrays(arrays, config)


# --------------------------------------------------------------------------- real data


def _cmu_walking(data_root, trials):
    io = pytest.importorskip("posehmm.data.io", reason="posehmm.data.io (the AMC reader) has not landed")
    seqs = []
    for trial in trials:
        motion = io.read_motion(data_root / "cmu_mocap" / "asf_amc" / f"{trial}.amc")
        keep = [i for i, n in enumerate(motion.channel_names) if not n.startswith("root_t")]
        seqs.append(motion.channels[::4, keep])  # 120 -> 30 fps
    allf = np.concatenate(seqs)
    std = allf.std(axis=0)
    cols = std > 0.5
    mean = allf.mean(axis=0)
    return [(s[:, cols] - mean[cols]) / std[cols] for s in seqs]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["crbm", "erd", "gpdm"])
def test_short_fit_on_cmu_walking_is_finite(name, data_root):
    seqs = _cmu_walking(data_root, ["35_01", "35_02", "35_03"])
    short = {
        "crbm": CRBM(num_hidden=32, num_epochs=20, seed=0),
        "erd": ERD(num_hidden=32, encoder_sizes=(32,), decoder_sizes=(32,), window=30, num_steps=50, seed=0),
        "gpdm": GPDM(num_iters=20, recon_iters=10, max_frames=150, seed=0),
    }[name]
    model = short.fit(seqs[:2], progress=False)
    assert np.all(np.isfinite(model.info.objective))
    x = seqs[2][:60]
    observed = np.ones(x.shape, bool)
    observed[:30, :6] = False
    filled = model.reconstruct(x, observed)
    assert filled.shape == x.shape and np.all(np.isfinite(filled))
    assert all(np.all(np.isfinite(s)) for s in model.sample(0, 2, 30).x)
