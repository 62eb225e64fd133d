"""posehmm.hmm.gradients: the three gradient methods against each other, finite differences and the
literal (truncated) eq. 7 of the supplement. float64, tiny models, shapes reused to keep compiles few."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from posehmm.errors import InvalidValueError, PosehmmError, ShapeError
from posehmm.hmm.gradients import METHODS, logit_grads, loglik_grad, softmax_logit_grad
from posehmm.hmm import HMMParams, pad_batch
from posehmm.hmm.inference import log_likelihood

Q, D, T = 3, 2, 12
_ll_jit = jax.jit(log_likelihood)   # checks skipped on traced values: lets finite differences leave the simplex


@pytest.fixture(scope="module")
def model():
    """A random Q=3, D=2 HMM and a T=12 sequence sampled from it (numpy, fixed seed)."""
    rng = np.random.default_rng(0)
    pi = rng.dirichlet(np.full(Q, 5.0))
    a = 0.6 * np.eye(Q) + 0.4 * rng.dirichlet(np.ones(Q), size=Q)
    means = 1.5 * rng.standard_normal((Q, D))
    log_sigma = np.log(rng.uniform(0.5, 1.5, (Q, D)))
    z = [rng.choice(Q, p=pi)]
    for _ in range(T - 1):
        z.append(rng.choice(Q, p=a[z[-1]]))
    x = means[z] + np.exp(log_sigma[z]) * rng.standard_normal((T, D))
    params = HMMParams(*(jnp.asarray(v) for v in (pi, a, means, log_sigma)))
    return params, x


@pytest.fixture(scope="module")
def grads(model):
    params, x = model
    return {m: loglik_grad(params, x, method=m) for m in METHODS}


def _rel(a, b) -> float:
    a, b = np.asarray(a), np.asarray(b)
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


def _central_fd(params: HMMParams, x, eps: float = 1e-5) -> HMMParams:
    """Central differences of log P(X) w.r.t. every scalar, pi and A entries as free variables."""
    out = []
    for k, leaf in enumerate(params):
        leaf = np.asarray(leaf)
        g = np.zeros_like(leaf)
        for idx in np.ndindex(leaf.shape):
            vals = []
            for sgn in (1.0, -1.0):
                pert = leaf.copy()
                pert[idx] += sgn * eps
                p = list(params)
                p[k] = jnp.asarray(pert)
                vals.append(float(_ll_jit(HMMParams(*p), x, None, None)))
            g[idx] = (vals[0] - vals[1]) / (2 * eps)
        out.append(g)
    return HMMParams(*out)


def _brute_force(params: HMMParams, x, observed=None) -> tuple[float, HMMParams]:
    """log P(X) and its gradient by enumerating all Q^T state paths (numpy), via
    grad log P(X) = sum_z P(z | X) grad log P(X, z)."""
    pi, a, mu, ls = (np.asarray(v) for v in params)
    t, d = x.shape
    o = np.ones((t, d)) if observed is None else np.asarray(observed, float)
    var = np.exp(2 * ls)
    diff = x[:, None, :] - mu[None]                                          # (T, Q, D)
    logf = -0.5 * np.sum(o[:, None] * (diff**2 / var + 2 * ls + np.log(2 * np.pi)), axis=2)
    paths = np.array(np.meshgrid(*[np.arange(Q)] * t, indexing="ij")).reshape(t, -1).T   # (Q^T, T)
    frames = np.arange(t)
    logj = np.log(pi[paths[:, 0]]) + np.log(a[paths[:, :-1], paths[:, 1:]]).sum(1) + logf[frames, paths].sum(1)
    top = logj.max()
    w = np.exp(logj - top)
    logp = top + np.log(w.sum())
    w /= w.sum()
    g_pi = np.bincount(paths[:, 0], weights=w, minlength=Q) / pi
    counts = np.zeros((Q, Q))
    np.add.at(counts, (paths[:, :-1].ravel(), paths[:, 1:].ravel()), np.repeat(w, t - 1))
    gamma = np.stack([np.bincount(paths[:, s], weights=w, minlength=Q) for s in range(t)])   # (T, Q)
    g_mu = np.einsum("tq,tqd->qd", gamma, o[:, None] * diff / var)
    g_ls = np.einsum("tq,tqd->qd", gamma, o[:, None] * (diff**2 / var - 1))
    return float(logp), HMMParams(g_pi, counts / a, g_mu, g_ls)


def test_three_methods_agree(grads, model):
    params, _ = model
    ref = grads["fisher"]
    for method in ("forward", "autodiff"):
        for name, got, want, shape in zip(HMMParams._fields, grads[method], ref, params):
            assert np.shape(got) == np.shape(shape), (method, name)
            assert _rel(got, want) <= 1e-8, (method, name, _rel(got, want))


def test_matches_central_finite_differences(grads, model):
    params, x = model
    fd = _central_fd(params, x)
    for name, got, want in zip(HMMParams._fields, grads["fisher"], fd):
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6, err_msg=name)
    # The pi gradient is not trivially small here (so the check above has teeth).
    assert np.max(np.abs(fd.initial_probs)) > 0.1


def test_literal_eq7_truncated_pi_gradient_is_wrong(grads, model):
    """Eq. (7) as printed keeps only t = 1: f_i(x_1) / c_1 (= filtered alpha_1 / pi). The exact
    gradient propagates pi through every c_t and equals smoothed gamma_1 / pi (method.md §4.3.2)."""
    params, x = model
    truncated = _closed_form_t1(params, x[0]).initial_probs      # f_i(x_1) / c_1
    exact = np.asarray(grads["forward"].initial_probs)
    fd = _central_fd(params, x).initial_probs
    np.testing.assert_allclose(exact, fd, rtol=1e-6, atol=1e-6)
    assert np.max(np.abs(truncated - fd)) > 1e-2, "the literal eq. 7 should visibly differ on this model"


def test_zero_entries_in_pi_and_a_stay_finite(model):
    params, x = model
    # Zero the state of middling likelihood at frame 1 (keeps d/dpi and its curvature moderate).
    logf1 = np.log(_closed_form_t1(params, x[0]).initial_probs)
    pi = np.full(Q, 0.5)
    pi[np.argsort(logf1)[1]] = 0.0
    a = np.asarray(params.transition_matrix).copy()
    a[0, 2] = 0.0
    a[2, 1] = 0.0
    a /= a.sum(axis=1, keepdims=True)
    p0 = params._replace(initial_probs=jnp.asarray(pi), transition_matrix=jnp.asarray(a))
    got = {m: loglik_grad(p0, x, method=m) for m in METHODS}
    for leaf in jax.tree_util.tree_leaves(got):
        assert np.all(np.isfinite(np.asarray(leaf)))
    for method in ("forward", "autodiff"):
        for name, g, want in zip(HMMParams._fields, got[method], got["fisher"]):
            assert _rel(g, want) <= 1e-8, (method, name)
    fd = _central_fd(p0, x)
    for name, g, want in zip(HMMParams._fields, got["fisher"], fd):
        np.testing.assert_allclose(g, want, rtol=1e-6, atol=1e-6, err_msg=name)


@pytest.mark.parametrize("method", METHODS)
def test_padded_batch_equals_per_sequence(model, method, grads):
    params, x = model
    seqs = [x, x[:7] + 0.3, x[:1] - 0.5]
    xb, mb = pad_batch(seqs, dtype=np.float64)
    batch = jax.vmap(lambda xx, mm: loglik_grad(params, xx, mm, method=method))(xb, mb)
    singles = [grads[method], _brute_force(params, seqs[1])[1], _closed_form_t1(params, seqs[2][0])]
    for n, single in enumerate(singles):
        for name, got, want in zip(HMMParams._fields, batch, single):
            assert _rel(np.asarray(got)[n], want) <= 1e-8, (method, n, name)


def _closed_form_t1(params: HMMParams, x1) -> HMMParams:
    """T = 1: log P = log sum_i pi_i f_i(x_1), so d/dpi_i = f_i / c, d/dA = 0, and the emission
    partials are the posterior-weighted Gaussian scores."""
    pi, _, mu, ls = (np.asarray(v) for v in params)
    var = np.exp(2 * ls)
    logf = -0.5 * np.sum((x1 - mu) ** 2 / var + 2 * ls + np.log(2 * np.pi), axis=1)
    f = np.exp(logf)
    c = float(pi @ f)
    gamma = pi * f / c
    return HMMParams(f / c, np.zeros((Q, Q)), gamma[:, None] * (x1 - mu) / var,
                     gamma[:, None] * ((x1 - mu) ** 2 / var - 1))


@pytest.fixture(scope="module")
def missing(model):
    """Channel 1 hidden everywhere and frame 3 entirely, with the enumerated gradient of the model with
    that channel deleted (3^12 paths: computed once for both methods)."""
    params, x = model
    obs = np.ones_like(x, dtype=bool)
    obs[:, 1] = False
    obs[3, 0] = False
    small = HMMParams(params.initial_probs, params.transition_matrix, params.means[:, :1], params.log_sigma[:, :1])
    return obs, _brute_force(small, x[:, :1], observed=obs[:, :1])[1]


@pytest.mark.parametrize("method", ["fisher", "forward"])
def test_missing_channels_equal_deleted_channels(model, missing, method):
    """Channel 1 marginalised out everywhere (and frame 3 entirely) gets zero gradient; the rest
    equals the enumerated gradient of the model with that channel deleted."""
    params, x = model
    obs, want = missing
    got = loglik_grad(params, x, method=method, observed=obs)
    assert np.all(np.asarray(got.means)[:, 1] == 0) and np.all(np.asarray(got.log_sigma)[:, 1] == 0)
    for name, g, w in zip(HMMParams._fields, got, want):
        g = np.asarray(g)[..., :1] if name in ("means", "log_sigma") else g
        assert _rel(g, w) <= 1e-8, name


def test_softmax_logit_chain_rule(model, grads):
    """p * (g - <p, g>) equals central differences through a softmax parameterisation (rows for A)."""
    params, _ = model
    g = grads["fisher"]

    def softmax(u):
        e = np.exp(u - u.max(axis=-1, keepdims=True))
        return e / e.sum(axis=-1, keepdims=True)

    def fd_logits(u, gp, eps=1e-6):
        # h(u) = <g, softmax(u)> has unconstrained partials g at p = softmax(u).
        out = np.zeros_like(u)
        for idx in np.ndindex(u.shape):
            up, um = u.copy(), u.copy()
            up[idx] += eps
            um[idx] -= eps
            out[idx] = (np.sum(gp * softmax(up)) - np.sum(gp * softmax(um))) / (2 * eps)
        return out

    u_pi = np.log(np.asarray(params.initial_probs)) + 0.7
    u_a = np.log(np.asarray(params.transition_matrix)) - 0.2
    conv = logit_grads(params, g)
    np.testing.assert_allclose(conv.initial_probs, fd_logits(u_pi, np.asarray(g.initial_probs)), rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(conv.transition_matrix, fd_logits(u_a, np.asarray(g.transition_matrix)),
                               rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(softmax_logit_grad(params.initial_probs, g.initial_probs), conv.initial_probs,
                               rtol=1e-14)
    assert conv.means is g.means and conv.log_sigma is g.log_sigma


def test_unknown_method_and_bad_input_raise(model):
    params, x = model
    with pytest.raises(InvalidValueError, match=r"method must be one of 'fisher', 'forward', 'autodiff', got 'bfgs'"):
        loglik_grad(params, x, method="bfgs")
    with pytest.raises(ShapeError, match="x has 3 channels but the model expects emission_dim=2"):
        loglik_grad(params, np.zeros((T, 3)))
    bad = x.copy()
    bad[4, 1] = np.nan
    with pytest.raises(PosehmmError, match="non-finite"):
        loglik_grad(params, bad, method="forward")


def test_posehmm_gradients_is_a_deprecated_alias():
    """``posehmm.hmm.gradients`` is the one public path; the old alias still serves the same functions,
    with a DeprecationWarning for every name read from it."""
    import importlib

    from posehmm.hmm import gradients

    alias = importlib.import_module("posehmm.gradients")
    for name in ("METHODS", "loglik_grad", "batch_loglik_grad", "softmax_logit_grad", "logit_grads"):
        with pytest.warns(DeprecationWarning, match=f"import {name} from posehmm.hmm.gradients"):
            assert getattr(alias, name) is getattr(gradients, name)
    with pytest.warns(DeprecationWarning):
        from posehmm.gradients import loglik_grad as old
    assert old is loglik_grad
    with pytest.raises(AttributeError):
        alias.nope


@pytest.mark.parametrize("blocks", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_batch_loglik_grad_equals_summed_per_sequence(blocks, monkeypatch):
    """The batch gradient (one forward-backward; flat moments in blocks of sequences when large)
    equals the sum of the per-sequence gradients, for every method; bad batches raise errors that
    name the sequence."""
    from posehmm.errors import InvalidValueError, ShapeError
    from posehmm.hmm.gradients import batch_loglik_grad
    from posehmm.hmm import kernels, random_params

    q, d, t, n = 3, 4, 13, 5
    params = random_params(jax.random.PRNGKey(5), q, d, dtype=jnp.float64)
    rng = np.random.default_rng(5)
    seqs = [rng.standard_normal((int(ln), d)) + 100.0 for ln in [t, 1, 7, t, 4]]
    if blocks:   # ~2 sequences a block; a padded length of its own, so no program cached without blocks is reused
        monkeypatch.setattr(kernels, "_BLOCK_BYTES", 2 * t * d * 8)
    xb, mb = pad_batch(seqs, max_len=t + 2 if blocks else t, dtype=np.float64)
    t = xb.shape[1]
    # per-sequence references on the padded rows: one program for all rows (that padding changes
    # nothing is test_padded_batch_equals_per_sequence's)
    per = [loglik_grad(params, xb[i], mb[i], method="fisher") for i in range(n)]
    want = [sum(np.asarray(g[k]) for g in per) for k in range(4)]
    for method in ("fisher",) if blocks else METHODS:       # only "fisher" has a batch path of its own
        got = batch_loglik_grad(params, xb, mb, method=method)
        for name, g, w in zip(HMMParams._fields, got, want):
            assert _rel(np.asarray(g), w) <= 1e-9, (method, name)
    with pytest.raises(ShapeError, match=r"\(N, T, D\)"):
        batch_loglik_grad(params, xb[0], mb[0])
    holed = mb.copy()
    holed[2, 0] = False
    with pytest.raises(InvalidValueError, match=r"mask\[2\]"):
        batch_loglik_grad(params, xb, holed)
    bad = xb.copy()
    bad[3, 2, 1] = np.nan
    with pytest.raises(InvalidValueError, match=r"x\[3\] contains NaN"):
        batch_loglik_grad(params, bad, mb)
