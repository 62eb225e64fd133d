"""The HMM inference engine against oracles: brute-force enumeration, hmmlearn, closed forms."""

from __future__ import annotations

import bisect
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats
from scipy.special import logsumexp

from posehmm import hmm
from posehmm.errors import InvalidValueError, PosehmmError, ProbabilityError, ShapeError


# Compilation dominates this file's run time (each engine function compiles once per (Q, D, T)), so
# the tests share shapes where they can: Q = 3, D = 2 with T in {1, 6, 17} (brute force, padded batch,
# no-recompilation, missing channels), Q = 1, D = 3, T = 6 (brute force, single state), Q = 2, D = 1,
# T = 5 (brute force, impossible frame), and test data are drawn in NumPy (the engine's sampler is
# tested on its own below and costs a compile per shape).


def _params(seed, q, d, dtype=jnp.float64, **kw):
    return hmm.random_params(jax.random.PRNGKey(seed), q, d, dtype=dtype, **kw)


def _np_sample(seed, params, t):
    """Ancestral sampling in NumPy: ``(states (T,), x (T, D))`` (an independent sampler, no compile)."""
    p = jax.tree_util.tree_map(np.asarray, params)
    rng = np.random.default_rng(seed + 1000)
    q, d = p.means.shape
    u = rng.random(t).tolist()
    rows = np.cumsum(p.transition_matrix, axis=1).tolist()
    z = [min(bisect.bisect_right(np.cumsum(p.initial_probs).tolist(), u[0]), q - 1)]
    for s in range(1, t):
        z.append(min(bisect.bisect_right(rows[z[-1]], u[s]), q - 1))
    z = np.asarray(z)
    return z, p.means[z] + np.exp(p.log_sigma[z]) * rng.standard_normal((t, d))


def _data(seed, params, t):
    return _np_sample(seed, params, t)[1]


def _enumerate(params, x):
    """Log joint of every state path (brute force), with the paths."""
    p = jax.tree_util.tree_map(np.asarray, params)
    t, _ = x.shape
    q = p.means.shape[0]
    ll = np.asarray(hmm.emission_log_likelihoods(params, x))
    # Oracle emission densities from scipy, independent of the engine's matmul form.
    sd = np.exp(p.log_sigma)
    ll_ref = np.stack([stats.norm.logpdf(np.asarray(x)[:, None, :], p.means[None], sd[None]).sum(-1)])[0]
    np.testing.assert_allclose(ll, ll_ref, rtol=1e-10, atol=1e-10)
    paths = np.array(list(itertools.product(range(q), repeat=t)))
    lp = np.log(p.initial_probs)[paths[:, 0]] + ll_ref[0, paths[:, 0]]
    for s in range(1, t):
        lp = lp + np.log(p.transition_matrix)[paths[:, s - 1], paths[:, s]] + ll_ref[s, paths[:, s]]
    return paths, lp


@pytest.mark.parametrize("q,t,d,seed", [(3, 1, 2, 0), (2, 5, 1, 1), (3, 6, 2, 2), (3, 4, 3, 3), (1, 6, 3, 4)])
def test_brute_force_oracle(q, t, d, seed):
    params = _params(seed, q, d)
    x = _data(seed, params, t)
    paths, lp = _enumerate(params, x)
    total = logsumexp(lp)
    w = np.exp(lp - total)
    gamma = np.zeros((t, q))
    xi = np.zeros((q, q))
    for path, wi in zip(paths, w):
        gamma[np.arange(t), path] += wi
        for s in range(1, t):
            xi[path[s - 1], path[s]] += wi

    np.testing.assert_allclose(float(hmm.log_likelihood(params, x)), total, rtol=1e-12)
    post = hmm.posteriors(params, x)
    np.testing.assert_allclose(float(post.log_likelihood), total, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(post.smoothed_probs), gamma, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.asarray(post.transition_counts), xi, rtol=1e-9, atol=1e-12)
    filt = hmm.forward_filter(params, x)
    np.testing.assert_allclose(np.asarray(filt.log_normalizers).sum(), total, rtol=1e-12)
    # Filtered at the last frame equals smoothed at the last frame.
    np.testing.assert_allclose(np.asarray(filt.filtered_probs)[-1], gamma[-1], rtol=1e-9, atol=1e-12)

    path, logp = hmm.viterbi(params, x)
    best = int(np.argmax(lp))
    np.testing.assert_array_equal(np.asarray(path), paths[best])
    np.testing.assert_allclose(float(logp), lp[best], rtol=1e-12)


def _hmmlearn_model(params):
    from hmmlearn.hmm import GaussianHMM

    p = jax.tree_util.tree_map(np.asarray, params)
    q, d = p.means.shape
    m = GaussianHMM(n_components=q, covariance_type="diag", init_params="", params="")
    m.n_features = d
    m.startprob_ = p.initial_probs
    m.transmat_ = p.transition_matrix
    m.means_ = p.means
    m.covars_ = np.exp(2 * p.log_sigma)
    return m


# The first case is long (the shapes of test_long_sequence_finite_and_chunked, so their programs are shared);
# the second has Q >= 24 states, so its Viterbi is the recomputed-back-pointer form (hmm.kernels).
@pytest.mark.parametrize("q,d,t,seed", [(4, 3, 100_000, 0), (25, 5, 150, 1)])
def test_hmmlearn_oracle(q, d, t, seed):
    params = _params(seed, q, d)
    x = np.asarray(_data(seed, params, t))
    m = _hmmlearn_model(params)
    ref_ll = m.score(x)
    ref_post = m.predict_proba(x)
    ref_lp, ref_path = m.decode(x, algorithm="viterbi")
    np.testing.assert_allclose(float(hmm.log_likelihood(params, x)), ref_ll, rtol=1e-8)
    np.testing.assert_allclose(np.asarray(hmm.posteriors(params, x).smoothed_probs), ref_post, rtol=1e-8, atol=1e-10)
    path, lp = hmm.viterbi(params, x)
    np.testing.assert_array_equal(np.asarray(path), ref_path)
    np.testing.assert_allclose(float(lp), ref_lp, rtol=1e-8)
    if q >= 24:
        # ...and its batch rule, on a ragged batch of the sequence and its first 100 frames.
        short = x[:100]
        ref_lp2, ref_path2 = m.decode(short, algorithm="viterbi")
        xb, mb = hmm.pad_batch([x, short])
        paths, lps = jax.vmap(hmm.viterbi, in_axes=(None, 0, 0))(params, xb, mb)
        np.testing.assert_array_equal(np.asarray(paths[0]), ref_path)
        np.testing.assert_array_equal(np.asarray(paths[1, :100]), ref_path2)
        assert np.all(np.asarray(paths[1, 100:]) == -1)
        np.testing.assert_allclose(np.asarray(lps), [ref_lp, ref_lp2], rtol=1e-8)


def _log_joint(params, x, path):
    """``log P(x, z)`` of one state path, in NumPy with SciPy's densities (independent of the engine)."""
    p = jax.tree_util.tree_map(np.asarray, params)
    ll = stats.norm.logpdf(x[:, None, :], p.means[None], np.exp(p.log_sigma)[None]).sum(-1)
    lp = np.log(p.initial_probs[path[0]]) + ll[0, path[0]]
    return lp + sum(np.log(p.transition_matrix[path[s - 1], path[s]]) + ll[s, path[s]] for s in range(1, len(path)))


@pytest.mark.parametrize("batched", [False, True])
def test_viterbi_with_many_states_on_weak_emissions_is_hmmlearns_path(batched):
    """Q >= 24 takes the recomputed-back-pointer traceback. With weak emissions and no stickiness the
    best path is far from the frame-wise argmax (93 of 150 frames differ; 4 in test_hmmlearn_oracle's
    strong-emission case, where a traceback that reads rows of A for columns still passes): the path
    is hmmlearn's, and the log joint of the returned path is the returned score. Shapes of
    test_hmmlearn_oracle's Q = 25 case (its compiled programs)."""
    params = _params(1, 25, 5, spread=0.3, self_transition=0.0)
    x = np.asarray(_data(1, params, 150))
    ref_lp, ref_path = _hmmlearn_model(params).decode(x, algorithm="viterbi")
    if batched:
        xb, mb = hmm.pad_batch([x, x[:100]])
        paths, lps = jax.vmap(hmm.viterbi, in_axes=(None, 0, 0))(params, xb, mb)
        path, lp = np.asarray(paths[0]), float(lps[0])
        _, ref_path2 = _hmmlearn_model(params).decode(x[:100], algorithm="viterbi")
        np.testing.assert_array_equal(np.asarray(paths[1, :100]), ref_path2)
        np.testing.assert_allclose(float(lps[1]), _log_joint(params, x[:100], ref_path2), rtol=1e-10)
    else:
        path, lp = (np.asarray(v) for v in hmm.viterbi(params, x))
    np.testing.assert_array_equal(path, ref_path)
    np.testing.assert_allclose(float(lp), ref_lp, rtol=1e-10)
    np.testing.assert_allclose(float(lp), _log_joint(params, x, path), rtol=1e-10)
    frame_argmax = np.argmax(np.asarray(hmm.emission_log_likelihoods(params, x)), axis=1)
    assert np.sum(path != frame_argmax) > 50             # the case is one where the traceback matters


def test_padded_batch_equals_per_sequence():
    params = _params(5, 3, 2)
    # Full length, a middle length and a single frame (lengths whose single-sequence programs other
    # tests compile too), one repeated with other data.
    seqs = [np.asarray(_data(s, params, t)) for s, t in [(1, 17), (2, 6), (3, 17), (4, 1)]]
    x, mask = hmm.pad_batch(seqs)
    assert x.shape == (4, 17, 2) and mask.sum() == 17 + 6 + 17 + 1
    assert np.all(x[~mask] == 0.0)
    lls = np.asarray(jax.vmap(hmm.log_likelihood, in_axes=(None, 0, 0))(params, x, mask))
    posts = jax.tree_util.tree_map(np.asarray, jax.vmap(hmm.posteriors, in_axes=(None, 0, 0))(params, x, mask))
    paths, lps = (np.asarray(a) for a in jax.vmap(hmm.viterbi, in_axes=(None, 0, 0))(params, x, mask))
    for n, s in enumerate(seqs):
        t = s.shape[0]
        np.testing.assert_allclose(float(lls[n]), float(hmm.log_likelihood(params, s)), rtol=1e-12)
        single = hmm.posteriors(params, s)
        np.testing.assert_allclose(np.asarray(posts.smoothed_probs[n, :t]), np.asarray(single.smoothed_probs), atol=1e-12)
        assert np.all(np.asarray(posts.smoothed_probs[n, t:]) == 0.0)
        np.testing.assert_allclose(np.asarray(posts.transition_counts[n]), np.asarray(single.transition_counts), atol=1e-12)
        sp, slp = hmm.viterbi(params, s)
        np.testing.assert_array_equal(np.asarray(paths[n, :t]), np.asarray(sp))
        assert np.all(np.asarray(paths[n, t:]) == -1)
        np.testing.assert_allclose(float(lps[n]), float(slp), rtol=1e-12)


def test_single_state_closed_form():
    params = _params(6, 1, 3)
    x = np.asarray(_data(6, params, 6))
    p = jax.tree_util.tree_map(np.asarray, params)
    ref = stats.norm.logpdf(x, p.means[0], np.exp(p.log_sigma[0])).sum()
    np.testing.assert_allclose(float(hmm.log_likelihood(params, x)), ref, rtol=1e-12)
    post = hmm.posteriors(params, x)
    np.testing.assert_allclose(np.asarray(post.smoothed_probs), 1.0)
    np.testing.assert_allclose(np.asarray(post.transition_counts)[0, 0], 5.0)


def test_missing_channels_equal_deleted_channels():
    params = _params(7, 3, 4)
    x = np.asarray(_data(7, params, 17))
    keep = np.array([True, False, True, False])
    observed = np.broadcast_to(keep, x.shape)
    reduced = params._replace(means=jnp.asarray(np.asarray(params.means)[:, keep]),
                              log_sigma=jnp.asarray(np.asarray(params.log_sigma)[:, keep]))
    np.testing.assert_allclose(float(hmm.log_likelihood(params, x, observed=observed)),
                               float(hmm.log_likelihood(reduced, x[:, keep])), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(hmm.posteriors(params, x, observed=observed).smoothed_probs),
                               np.asarray(hmm.posteriors(reduced, x[:, keep]).smoothed_probs), atol=1e-12)
    # A frame with nothing observed contributes likelihood 1 (log 0).
    obs = np.ones_like(x, dtype=bool)
    obs[10] = False
    ll = np.asarray(hmm.emission_log_likelihoods(params, x, obs))
    assert np.all(ll[10] == 0.0)
    # ...and leaves the filter to predict through it: equals the likelihood with that frame removed from the
    # emissions only (two-step transition).
    filt = hmm.forward_filter(params, x, observed=obs)
    assert np.asarray(filt.log_normalizers)[10] == pytest.approx(0.0, abs=1e-12)


def test_long_sequence_finite_and_chunked():
    params = _params(8, 4, 3)
    x = np.asarray(_data(8, params, 100_000))
    total = float(hmm.log_likelihood(params, x))
    assert np.isfinite(total)
    # Chunked filtering, every chunk started from the previous one's phi_{T+1} (the first from pi:
    # one compiled program for the four chunks).
    carry = params.initial_probs
    acc = 0.0
    for chunk in np.split(x, 4):
        f = hmm.forward_filter(params, chunk, initial_predicted=carry)
        acc += float(f.log_likelihood)
        carry = f.next_predicted
    np.testing.assert_allclose(acc, total, rtol=1e-10)
    post = hmm.posteriors(params, x)
    assert np.all(np.isfinite(np.asarray(post.smoothed_probs)))
    np.testing.assert_allclose(np.asarray(post.smoothed_probs).sum(1), 1.0, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(post.transition_counts).sum(), 99_999.0, rtol=1e-9)


def test_float32_with_large_offset():
    params = hmm.HMMParams(*(np.asarray(v) for v in _params(9, 5, 62, spread=3.0)))
    x = np.asarray(_data(9, params, 256))
    off = 1000.0
    p64 = params._replace(means=params.means + off)
    x64 = x + off
    ref = float(hmm.log_likelihood(p64, x64))
    p32 = p64.astype(jnp.float32)
    got = hmm.log_likelihood(p32, x64.astype(np.float32))
    assert got.dtype == jnp.float32
    assert abs(float(got) - ref) / abs(ref) <= 1e-6


def test_mixed_dtype_model_computes_in_the_dtype_of_the_means():
    """float64 pi and A with float32 means and log-sigma (under JAX's default "standard" promotion):
    the engine computes in float32, as documented, and agrees with the same model in float64. The
    entry points are those whose recursions carry pi or A (the batch smoother and Viterbi cast them
    on their own); shapes are shared with the tests above, so the float64 references compile once."""
    from posehmm.hmm.gradients import loglik_grad
    from posehmm.learn.em import em_step

    p64 = _params(3, 3, 2)
    p32 = p64.astype(jnp.float32)
    mixed = p32._replace(initial_probs=p64.initial_probs, transition_matrix=p64.transition_matrix)
    x = np.asarray(_data(3, p64, 6))
    xb, mask = np.stack([x, x]), np.array([[True] * 6, [True] * 4 + [False] * 2])
    calls = {
        "log_likelihood": lambda p, dt: hmm.log_likelihood(p, x.astype(dt)),
        "posteriors": lambda p, dt: hmm.posteriors(p, x.astype(dt)),
        "forward-mode gradient": lambda p, dt: loglik_grad(p, x.astype(dt), method="forward"),
        "em_step": lambda p, dt: em_step(p, xb.astype(dt), mask, np.zeros(2, dt), dt(1e-3)),
    }
    with jax.numpy_dtype_promotion("standard"):
        for name, call in calls.items():
            want = jax.tree_util.tree_leaves(call(p64, np.float64))
            got = jax.tree_util.tree_leaves(call(mixed, np.float32))
            for w, g in zip(want, got, strict=True):
                assert g.dtype == jnp.float32, name
                np.testing.assert_allclose(np.asarray(g, np.float64), np.asarray(w), rtol=1e-4,
                                           atol=1e-5 * (1.0 + float(np.max(np.abs(w)))), err_msg=name)


def test_sampler_path_frequencies():
    """Chi-square test of sampled state paths against enumerated probabilities.

    Declared failure rate: the test fails by chance with probability 1e-4 (fixed key: deterministic).
    """
    params = _params(10, 2, 1)
    t = 4
    keys = jax.random.split(jax.random.PRNGKey(123), 20_000)
    states, _ = jax.vmap(lambda k: hmm.sample(k, params, t))(keys)
    codes = np.asarray(states) @ (2 ** np.arange(t)[::-1])
    counts = np.bincount(codes, minlength=2**t)
    p = jax.tree_util.tree_map(np.asarray, params)
    probs = np.array([p.initial_probs[path[0]] * np.prod([p.transition_matrix[path[s - 1], path[s]] for s in range(1, t)])
                      for path in itertools.product(range(2), repeat=t)])
    expected = probs * len(keys)
    chi2 = ((counts - expected) ** 2 / expected).sum()
    assert chi2 < stats.chi2.ppf(1 - 1e-4, df=2**t - 1)
    # Emissions: standardised residuals are N(0, 1).
    zs, xs = hmm.sample(jax.random.PRNGKey(5), params, 20_000)
    r = (np.asarray(xs)[:, 0] - p.means[np.asarray(zs), 0]) / np.exp(p.log_sigma[np.asarray(zs), 0])
    assert stats.kstest(r, "norm").pvalue > 1e-4


def test_sampler_never_draws_zero_probability_states(monkeypatch):
    """States and transitions of probability zero (in the middle and at the end of a row) are never
    drawn, the others at their probabilities (chi-square per row, failure rate 1e-4 each); and a
    uniform of 1 - ulp, where the cumulative sum may round up to the row's total, lands on the row's
    last state of positive probability, not on its zero-probability tail."""
    pi = np.array([0.5, 0.0, 0.5, 0.0])
    a = np.array([[0.2, 0.0, 0.8, 0.0], [0.25, 0.25, 0.25, 0.25], [0.6, 0.0, 0.4, 0.0], [0.0, 0.0, 0.0, 1.0]])
    params = hmm.HMMParams(jnp.asarray(pi), jnp.asarray(a), jnp.zeros((4, 1)), jnp.zeros((4, 1)))
    z = np.asarray(hmm.sample(jax.random.PRNGKey(3), params, 20_000)[0])
    assert z.dtype == np.int32 and set(np.unique(z)) == {0, 2}
    for i in (0, 2):
        nxt = z[1:][z[:-1] == i]
        counts = np.array([np.sum(nxt == 0), np.sum(nxt == 2)])
        expected = a[i, [0, 2]] * nxt.size
        assert ((counts - expected) ** 2 / expected).sum() < stats.chi2.ppf(1 - 1e-4, df=1)
    top = jnp.nextafter(jnp.asarray(1.0), jnp.asarray(0.0))
    monkeypatch.setattr(jax.random, "uniform", lambda key, shape, dtype, *a, **k: jnp.full(shape, top, dtype))
    z = np.asarray(hmm.sample(jax.random.PRNGKey(0), params, 3)[0])    # a new length: traced with the patch
    np.testing.assert_array_equal(z, [2, 2, 2])


def test_sampling_is_deterministic_under_key():
    params = _params(11, 2, 1)          # the shapes of test_sampler_path_frequencies: no new compile
    a = hmm.sample(jax.random.PRNGKey(7), params, 20_000)
    b = hmm.sample(jax.random.PRNGKey(7), params, 20_000)
    np.testing.assert_array_equal(np.asarray(a[1]), np.asarray(b[1]))


def test_bad_input_errors():
    params = _params(12, 3, 2)
    x = np.asarray(_data(12, params, 10))
    with pytest.raises(ShapeError, match=r"x has 3 channels but the model expects emission_dim=2"):
        hmm.log_likelihood(params, np.zeros((10, 3)))
    with pytest.raises(ShapeError, match=r"x must be a 2-D array"):
        hmm.log_likelihood(params, np.zeros(10))
    with pytest.raises(InvalidValueError, match=r"x is empty"):
        hmm.posteriors(params, np.zeros((0, 2)))
    bad = x.copy()
    bad[4, 1] = np.nan
    with pytest.raises(InvalidValueError, match=r"non-finite values .* first at frame 4"):
        hmm.log_likelihood(params, bad)
    bad[4, 1] = np.inf
    with pytest.raises(InvalidValueError, match=r"non-finite"):
        hmm.viterbi(params, bad)
    with pytest.raises(ProbabilityError, match=r"transition_matrix rows must sum to 1"):
        hmm.log_likelihood(params._replace(transition_matrix=np.asarray(params.transition_matrix) * 2), x)
    with pytest.raises(ProbabilityError, match=r"initial_probs must be non-negative"):
        hmm.log_likelihood(params._replace(initial_probs=np.array([1.5, -0.5, 0.0])), x)
    with pytest.raises(ProbabilityError, match=r"initial_probs must be finite"):
        hmm.log_likelihood(params._replace(initial_probs=np.array([np.nan, 0.5, 0.5])), x)
    with pytest.raises(ShapeError, match=r"transition_matrix must have shape \(3, 3\), got \(2, 2\)"):
        hmm.log_likelihood(params._replace(transition_matrix=np.eye(2)), x)
    with pytest.raises(InvalidValueError, match=r"right-padded"):
        hmm.log_likelihood(params, x, mask=np.array([1, 1, 0, 1, 1, 1, 1, 1, 1, 1], bool))
    with pytest.raises(ShapeError, match=r"mask must have shape \(10,\)"):
        hmm.log_likelihood(params, x, mask=np.ones(9, bool))
    with pytest.raises(ShapeError, match=r"observed must have the shape of x"):
        hmm.posteriors(params, x, observed=np.ones((10, 3), bool))
    with pytest.raises(InvalidValueError, match=r"num_timesteps must be >= 1"):
        hmm.sample(jax.random.PRNGKey(0), params, 0)
    with pytest.raises(InvalidValueError, match=r"at least one sequence"):
        hmm.pad_batch([])
    with pytest.raises(ShapeError, match=r"sequences\[1\] has 3 channels"):
        hmm.pad_batch([np.zeros((3, 2)), np.zeros((3, 3))])
    # Every one of them is catchable as the package's base error.
    assert issubclass(ShapeError, PosehmmError) and issubclass(ProbabilityError, PosehmmError)


def test_engine_has_two_tiers_and_no_private_imports():
    """The engine is array kernels plus checked entry points, nothing in between: the entry points'
    checks run on concrete values and are skipped on traced ones (so jitted callers use them), and
    no module of the package imports a private name from another of its modules."""
    import ast
    from pathlib import Path

    import posehmm
    from posehmm.hmm import emissions, inference, kernels, sample, viterbi

    for mod in (emissions, inference, sample, viterbi):
        assert not [n for n in vars(mod) if n.endswith("_kernel") and not n.startswith("_")
                    and getattr(kernels, n, None) is not vars(mod)[n]], mod.__name__
    params = _params(12, 3, 2)
    x = np.asarray(_data(12, params, 10))
    bad = params._replace(transition_matrix=np.asarray(params.transition_matrix) * 2)
    with pytest.raises(ProbabilityError):
        hmm.log_likelihood(bad, x)
    assert np.isfinite(float(jax.jit(hmm.log_likelihood)(bad, x)))        # traced: unchecked
    src = Path(posehmm.__file__).parent
    private = []
    for path in src.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").startswith("posehmm")):
                private += [f"{path.relative_to(src)}:{node.lineno} {a.name}" for a in node.names
                            if a.name.startswith("_") and not a.name.startswith("__")]
    assert not private, private


def test_no_recompilation_on_second_call():
    from posehmm.hmm import inference

    params = _params(13, 3, 2)
    x1 = np.asarray(_data(13, params, 17))
    x2 = np.asarray(_data(14, params, 17))
    hmm.posteriors(params, x1)
    before = inference._posteriors_jit._cache_size()
    hmm.posteriors(params, x2)
    hmm.posteriors(params._replace(means=jnp.asarray(np.asarray(params.means) + 1.0)), x2)
    assert inference._posteriors_jit._cache_size() == before


def test_em_increases_likelihood_and_recovers_parameters():
    from posehmm.learn.em import fit_em
    from posehmm.learn.init import kmeans_init

    truth = _params(15, 3, 2, spread=4.0)
    # 40 sequences of 208 frames: the batch shape of the Baum-Welch fits in test_hhmm.py (T = 200 padded
    # to 208), so the compiled EM step is shared.
    xs = np.stack([_data(100 + n, truth, 208) for n in range(40)])
    init, _ = kmeans_init(list(xs), 3, seed=0)
    fitted, info = fit_em(init, xs, np.ones(xs.shape[:2], bool), num_iters=60, tol=1e-9)
    assert np.all(np.diff(info.log_likelihoods) >= -1e-8 * np.abs(info.log_likelihoods[:-1]))
    order = np.argsort(np.asarray(fitted.means)[:, 0])
    ref = np.argsort(np.asarray(truth.means)[:, 0])
    np.testing.assert_allclose(np.asarray(fitted.means)[order], np.asarray(truth.means)[ref], atol=0.15)
    np.testing.assert_allclose(np.asarray(fitted.transition_matrix)[np.ix_(order, order)],
                               np.asarray(truth.transition_matrix)[np.ix_(ref, ref)], atol=0.05)


@jax.jit
def _summed_em_reference(params, x, mask, centre, min_variance):
    """``(summed statistics, M-step)`` of the per-sequence E-steps of a batch: the oracle for the
    batch EM step (one compiled program per shape)."""
    from posehmm.learn import em

    stats = jax.tree_util.tree_map(lambda v: jnp.sum(v, axis=0), em.batch_e_step(params, x, mask, None, centre))
    return stats, em.m_step(stats, centre, min_variance, params)


@pytest.mark.parametrize("dtype, rtol", [(jnp.float64, 1e-9), pytest.param(jnp.float32, 2e-6, marks=pytest.mark.slow)])
def test_em_step_equals_m_step_of_summed_per_sequence_statistics(dtype, rtol):
    """The batch EM step (flat moment products over N*T frames) equals the M-step of the summed
    per-sequence E-step statistics, on a ragged batch with an offset of 100 (float32 included; the
    float64 moments are about 0, so the two summation orders differ by ~offset^2 * eps in the variances)."""
    from posehmm.learn import em

    rng = np.random.default_rng(3)
    q, d, n, t = 3, 2, 5, 16
    params = hmm.HMMParams(*(jnp.asarray(v, dtype) for v in (
        rng.dirichlet(np.ones(q)), rng.dirichlet(np.ones(q), q), rng.standard_normal((q, d)) + 100.0,
        0.3 * rng.standard_normal((q, d)))))
    mask = np.arange(t)[None] < np.array([16, 3, 9, 1, 12])[:, None]
    x = jnp.asarray(np.where(mask[..., None], rng.standard_normal((n, t, d)) + 100.0, 0.0), dtype)
    centre, mv = jnp.asarray(np.asarray(x)[mask].mean(0), dtype), jnp.asarray(1e-3, dtype)
    new, ll = em.em_step(params, x, jnp.asarray(mask), centre, mv)
    total, ref = _summed_em_reference(params, x, jnp.asarray(mask), centre, mv)
    np.testing.assert_allclose(float(ll), float(total.log_likelihood), rtol=rtol)
    for a, b in zip(new, ref):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=rtol, atol=rtol)


def _ragged_smoother_batch(n):
    """``(params, x, mask, ll)``: a ragged batch of ``n`` sequences (T <= 12, Q = 3, D = 2) and its
    emission log-likelihoods."""
    from posehmm.hmm.emissions import emission_log_likelihoods

    rng = np.random.default_rng(11)
    params = _params(5, 3, 2)
    t = 12
    lengths = rng.integers(1, t + 1, n)
    mask = jnp.asarray(np.arange(t)[None] < lengths[:, None])
    x = jnp.asarray(np.where(np.asarray(mask)[..., None], rng.standard_normal((n, t, 2)), 0.0))
    return params, x, mask, jax.vmap(emission_log_likelihoods, in_axes=(None, 0))(params, x)


@pytest.mark.parametrize("n", [5, 40])      # row updates, and the (Q, Q) @ (Q, N) product (N >= 32)
def test_batch_smoother_summed_equals_per_sequence_posteriors(n):
    """The batch E-step's smoother (transition counts summed over the batch) gives each sequence's
    log normalisers and smoothed probabilities and the sum of the per-sequence transition counts, on
    a ragged batch."""
    from posehmm.hmm.kernels import batch_smoother_summed

    params, x, mask, ll = _ragged_smoother_batch(n)
    log_c, gamma, r1, counts = batch_smoother_summed(params.transition_matrix, params.initial_probs, ll, mask)
    post = jax.vmap(hmm.posteriors, in_axes=(None, 0, 0))(params, x, mask)
    np.testing.assert_allclose(np.asarray(log_c), np.asarray(post.log_normalizers), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(gamma), np.asarray(post.smoothed_probs), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.asarray(params.transition_matrix * counts),
                               np.asarray(jnp.sum(post.transition_counts, axis=0)), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(np.asarray(r1 * params.initial_probs), np.asarray(gamma[:, 0]), rtol=1e-10, atol=1e-12)


def test_batch_smoother_summed_derivative_is_the_per_sequence_codes():
    """The derivative of the batch smoother's summed counts equals that of the per-sequence posteriors
    (its tangent is the per-sequence code's whatever the batch size, so one size is checked)."""
    from posehmm.hmm.kernels import batch_smoother_summed

    params, x, mask, ll = _ragged_smoother_batch(5)

    def total(a):
        return jnp.sum(batch_smoother_summed(a, params.initial_probs, ll, mask)[3] * a)

    def total_ref(a):
        return jnp.sum(jax.vmap(hmm.posteriors, in_axes=(None, 0, 0))(
            params._replace(transition_matrix=a), x, mask).transition_counts)

    np.testing.assert_allclose(np.asarray(jax.grad(total)(params.transition_matrix)),
                               np.asarray(jax.grad(total_ref)(params.transition_matrix)), rtol=1e-9, atol=1e-12)


def test_impossible_frame_stays_finite():
    """A frame whose only likely state is unreachable (zero transition) gives finite posteriors."""
    params = hmm.HMMParams(jnp.array([1.0, 0.0]), jnp.array([[1.0, 0.0], [0.5, 0.5]]),
                           jnp.array([[0.0], [100.0]]), jnp.zeros((2, 1)))
    x = np.array([[0.0], [100.0], [0.0], [0.0], [0.0]])      # 5 frames, like `long` below: one compile
    post = hmm.posteriors(params, x)
    # Several such frames in a row: unnormalised backward messages of the unreachable state would
    # grow by e^700 per frame and overflow.
    long = hmm.posteriors(params, np.array([[0.0], [100.0], [100.0], [100.0], [0.0]]))
    assert np.all(np.isfinite(np.asarray(long.smoothed_probs)))
    np.testing.assert_allclose(np.asarray(long.smoothed_probs)[:, 0], 1.0)
    np.testing.assert_allclose(np.asarray(long.transition_counts), [[4.0, 0.0], [0.0, 0.0]], atol=1e-12)
    assert np.isfinite(float(post.log_likelihood))
    assert np.all(np.isfinite(np.asarray(post.smoothed_probs)))
    np.testing.assert_allclose(np.asarray(post.smoothed_probs).sum(1), 1.0, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(post.smoothed_probs)[:, 0], 1.0)
    # The floor is the only approximation: the frame costs about 700 nats (float64), not -inf.
    assert -800 < float(post.log_likelihood) < -600


@pytest.mark.slow
def test_em_step_and_gradient_hold_no_second_copy_of_the_data():
    """The E-step statistics and the Fisher gradient reuse the emission's data and squares (float64:
    no centring). XLA still duplicates the cheap square into its two consumers (the emission's and
    the statistics' matrix products), so two (N, T, D) temporaries; a separately centred copy for
    the statistics made it three. (N, T, Q) messages are small here: Q = 2 << D = 64."""
    from functools import partial

    from posehmm.hmm.gradients import loglik_grad
    from posehmm.learn.em import em_step

    dtype = jnp.float64
    n, t, d, q = 2, 64, 64, 2
    params = hmm.HMMParams(jnp.full(q, 0.5, dtype), jnp.full((q, q), 0.5, dtype), jnp.zeros((q, d), dtype),
                           jnp.zeros((q, d), dtype))
    x, mask = jnp.zeros((n, t, d), dtype), jnp.ones((n, t), bool)
    grad = jax.jit(jax.vmap(partial(loglik_grad, method="fisher"), in_axes=(None, 0, 0)))
    x_bytes = x.size * x.dtype.itemsize
    for compiled in (em_step.lower(params, x, mask, jnp.zeros(d, dtype), jnp.asarray(1e-3, dtype)).compile(),
                     grad.lower(params, x, mask).compile()):
        temp = compiled.memory_analysis().temp_size_in_bytes
        assert temp <= 2.5 * x_bytes, temp / x_bytes


def _ragged_batch(n, per_sequence_params, q=3, d=2, t=17):
    """A ragged batch of n sequences with a forbidden transition 0 -> 2: ``(params, x, mask)``, params
    stacked per sequence (leading axis n) when ``per_sequence_params``."""
    each = [hmm.random_params(jax.random.PRNGKey(11 + i), q, d, dtype=jnp.float64)
            for i in range(n if per_sequence_params else 1)]
    ps = jax.tree_util.tree_map(lambda *v: jnp.stack(v), *each)
    a = ps.transition_matrix.at[:, 0, 2].set(0.0)
    ps = ps._replace(transition_matrix=a / jnp.sum(a, axis=-1, keepdims=True))
    params = ps if per_sequence_params else jax.tree_util.tree_map(lambda v: v[0], ps)
    rng = np.random.default_rng(n)
    lengths = rng.integers(1, t + 1, n)
    lengths[0] = t
    p0 = jax.tree_util.tree_map(lambda v: v[0], ps)
    x, mask = hmm.pad_batch([_data(int(s), p0, int(ln)) for s, ln in enumerate(lengths)])
    return params, x, mask


@pytest.mark.parametrize("n, per_sequence_params", [pytest.param(5, False, marks=pytest.mark.slow), (40, False),
                                                     pytest.param(6, True, marks=pytest.mark.slow)])
def test_batch_rules_equal_per_sequence_scans(n, per_sequence_params):
    """Under ``jax.vmap`` the scans run in their batch layout (``hmm.kernels``): row updates below
    the matrix-product batch size, a (Q, Q) @ (Q, N) product above it, Q multiply-adds of rows for
    per-sequence matrices. Each must equal the per-sequence scans, run one sequence at a time, on a
    ragged batch with a forbidden transition."""
    from posehmm.hmm.kernels import _MATMUL_MIN_BATCH

    assert (n >= _MATMUL_MIN_BATCH) == (n == 40)
    params, x, mask = _ragged_batch(n, per_sequence_params)
    pax = 0 if per_sequence_params else None

    def both(fn):
        """``fn(params, x, mask)`` vmapped (batch rules) and called one sequence at a time (the
        per-sequence program, one compile for all three batches), stacked."""
        batched = jax.jit(jax.vmap(fn, in_axes=(pax, 0, 0)))(params, x, mask)
        p_i = ((lambda i: jax.tree_util.tree_map(lambda v: v[i], params)) if per_sequence_params
               else (lambda i: params))
        single = jax.tree_util.tree_map(lambda *v: np.stack(v), *[fn(p_i(i), x[i], mask[i]) for i in range(n)])
        return batched, single

    # (the Fisher gradient is the smoother plus the moments kernel: tests/test_gradients.py)
    checks = {
        "forward_filter": both(hmm.forward_filter),
        "posteriors": both(hmm.posteriors),
        "viterbi": both(hmm.viterbi),
    }
    for name, (got, want) in checks.items():
        for g, w in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want)):
            if jnp.issubdtype(g.dtype, jnp.integer):
                np.testing.assert_array_equal(np.asarray(g), np.asarray(w), err_msg=name)
            else:
                np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=1e-11, atol=1e-12, err_msg=name)
    assert np.all(np.asarray(checks["viterbi"][0][0])[~mask] == -1)


@pytest.mark.slow
def test_derivatives_through_batch_rules():
    """Reverse mode, forward mode and second order through the vmapped scans (batch rule in the
    primal, per-sequence code in the tangent): autodiff = Fisher gradient = finite differences,
    jvp = <grad, v>, a symmetric Hessian whose column matches differences of the gradient."""
    from functools import partial

    from posehmm.hmm.gradients import loglik_grad

    params, x, mask = _ragged_batch(5, False)
    q, d = params.means.shape

    @jax.jit
    def total(p, xx):
        return jnp.sum(jax.vmap(hmm.log_likelihood, in_axes=(None, 0, 0))(p, xx, mask))

    def total_of_means(mu):
        return total(params._replace(means=mu), x)

    grads = jax.jit(lambda p: [jax.vmap(partial(loglik_grad, method=m), in_axes=(None, 0, 0))(p, x, mask).means
                               for m in ("autodiff", "fisher")])(params)
    np.testing.assert_allclose(np.asarray(grads[0]), np.asarray(grads[1]), rtol=1e-8, atol=1e-10)
    gp, gx = jax.jit(jax.grad(total, argnums=(0, 1)))(params, jnp.asarray(x))
    v = jnp.asarray(np.random.default_rng(0).standard_normal(params.means.shape))
    jv = jax.jit(lambda mu, v: jax.jvp(total_of_means, (mu,), (v,))[1])(params.means, v)
    np.testing.assert_allclose(float(jv), float(jnp.sum(gp.means * v)), rtol=1e-10)
    h = jax.jit(jax.hessian(total_of_means))(params.means).reshape(q * d, q * d)
    np.testing.assert_allclose(np.asarray(h), np.asarray(h).T, rtol=1e-9, atol=1e-9)
    e = np.zeros(params.means.shape)
    e.flat[1] = 1e-5
    grad_means = jax.jit(jax.grad(total_of_means))
    col = (grad_means(params.means + e) - grad_means(params.means - e)) / 2e-5
    np.testing.assert_allclose(np.asarray(h[:, 1]), np.asarray(col).ravel(), rtol=1e-5, atol=1e-5)
    eps = 1e-6
    for leaf_idx, (name, leaf) in enumerate(zip(hmm.HMMParams._fields, params)):
        if name in ("initial_probs", "transition_matrix"):
            continue
        bump = np.zeros(leaf.shape)
        bump.flat[1] = eps
        fd = (total(params._replace(**{name: leaf + bump}), x)
              - total(params._replace(**{name: leaf - bump}), x)) / (2 * eps)
        np.testing.assert_allclose(float(np.asarray(gp[leaf_idx]).flat[1]), float(fd), rtol=1e-6, atol=1e-6)
    assert np.all(np.asarray(gx)[~mask] == 0.0)


@pytest.mark.slow
def test_large_batches_in_blocks_equal_per_sequence(monkeypatch):
    """Large batches run the emission and the moments a block of sequences at a time (no (N, T, D)
    temporary). With the block size shrunk to ~3 sequences, 7 sequences take 3 blocks, the last one
    shifted back over the second: every vmapped kernel and the batch EM step must still equal the
    per-sequence computation. (Shapes unique to this test, so no cached program skips the blocks.)"""
    from posehmm.hmm.gradients import loglik_grad
    from posehmm.hmm import kernels
    from posehmm.learn.em import em_step

    q, d, t, n = 3, 5, 19, 7
    params = _params(21, q, d)
    rng = np.random.default_rng(21)
    lengths = rng.integers(1, t + 1, n)
    lengths[0] = t
    x, mask = hmm.pad_batch([_data(30 + i, params, int(ln)) for i, ln in enumerate(lengths)])
    x = jnp.asarray(x)
    per_seq = t * d * 8
    monkeypatch.setattr(kernels, "_BLOCK_BYTES", 3 * per_seq)
    fns = {   # the emission's blocks (every kernel shares them) and the moments' blocks
        "posteriors": hmm.posteriors,
        "fisher": lambda p, xx, mm: loglik_grad(p, xx, mm, method="fisher"),
    }
    for name, fn in fns.items():
        vm = jax.vmap(fn, in_axes=(None, 0, 0))
        assert "dynamic_update_slice" in str(jax.make_jaxpr(vm)(params, x, mask)), name   # blocks taken
        got = jax.jit(vm)(params, x, mask)
        want = jax.tree_util.tree_map(lambda *v: np.stack(v), *[fn(params, x[i], mask[i]) for i in range(n)])
        for g, w in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want)):
            np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=1e-12, atol=1e-12, err_msg=name)
    centre = jnp.mean(x, axis=(0, 1))
    new, ll = em_step(params, x, mask, centre, jnp.asarray(1e-3))
    stats, want = _summed_em_reference(params, x, mask, centre, jnp.asarray(1e-3))
    np.testing.assert_allclose(float(ll), float(stats.log_likelihood), rtol=1e-12)
    for name, g, w in zip(hmm.HMMParams._fields, new, want):
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=1e-10, atol=1e-12, err_msg=name)


@pytest.mark.slow
@pytest.mark.parametrize("per_sequence_params", [False, True])
def test_viterbi_recomputed_back_pointers_equal_stored_ones(per_sequence_params):
    """Viterbi for Q >= 24 keeps the messages and recomputes each back-pointer in the traceback; it
    must return the stored-back-pointer path exactly, ties included (quantised log-likelihoods and
    equal transition entries make many), on a ragged batch with forbidden transitions, and per
    sequence under ``lax.map`` too."""
    from posehmm.hmm import kernels as B

    n, t, q = 6, 23, 5
    rng = np.random.default_rng(3)
    ll = jnp.asarray(np.round(rng.standard_normal((n, t, q)) * 2) / 2)
    a = np.where(rng.random((n if per_sequence_params else 1, q, q)) < 0.2, 0.0, 1.0)
    a = a / a.sum(-1, keepdims=True)
    with np.errstate(divide="ignore"):
        log_a = jnp.asarray(np.log(a if per_sequence_params else a[0]))
    log_pi = jnp.asarray(np.log(np.full((n, q) if per_sequence_params else (q,), 1.0 / q)))
    lengths = rng.integers(1, t + 1, n)
    mask = jnp.asarray(np.arange(t)[None, :] < lengths[:, None])
    flags = [per_sequence_params, per_sequence_params, True, True]
    got, want = jax.jit(lambda *a: (B._viterbi_recompute_batched(n, flags, *a),
                                    B._viterbi_backs_batched(n, flags, *a)))(log_a, log_pi, ll, mask)
    np.testing.assert_array_equal(np.asarray(got[0]), np.asarray(want[0]))
    np.testing.assert_array_equal(np.asarray(got[1]), np.asarray(want[1]))
    one = hmm.random_params(jax.random.PRNGKey(4), B._VITERBI_RECOMPUTE_MIN_STATES, 2, dtype=jnp.float64)
    x1 = jnp.asarray(rng.standard_normal((3, 1, 2)))          # T = 1 under the batch rule (no traceback steps)
    got1 = jax.jit(jax.vmap(hmm.viterbi, in_axes=(None, 0)))(one, x1)
    for i in range(3):
        want1 = hmm.viterbi(one, x1[i])
        assert int(got1[0][i, 0]) == int(want1[0][0]) and float(got1[1][i]) == float(want1[1])
    pax = 0 if per_sequence_params else None
    for fn in (B._viterbi_recompute_plain, B._viterbi_backs_plain):
        single = jax.jit(jax.vmap(
            lambda la, d0, l, mm, f=fn: jax.lax.map(lambda z: f(*z), (la[None], d0[None], l[None], mm[None])),
            in_axes=(pax, pax, 0, 0)))(log_a, log_pi, ll, mask)
        np.testing.assert_array_equal(np.asarray(single[0])[:, 0], np.asarray(want[0]))
        np.testing.assert_array_equal(np.asarray(single[1])[:, 0], np.asarray(want[1]))


def test_tune_malloc_applies_on_glibc_and_can_be_declined(monkeypatch):
    import ctypes
    import sys

    import posehmm

    monkeypatch.setenv("POSEHMM_DEFAULT_MALLOC", "1")
    assert posehmm.tune_malloc() is False
    monkeypatch.delenv("POSEHMM_DEFAULT_MALLOC")
    try:
        glibc = sys.platform.startswith("linux") and bool(ctypes.CDLL(None).gnu_get_libc_version())
    except (OSError, AttributeError):
        glibc = False
    assert posehmm.tune_malloc() is glibc


@pytest.mark.parametrize("q", [1, 3, 5, 7, 25, 40])
def test_tree_first_argmax_equals_argmax_on_ties(q):
    """The pairwise-tree max and first argmax of the Viterbi steps equal ``max`` and ``argmax`` over
    rows, with many exact ties (integer values and -inf, whole columns of -inf included)."""
    from posehmm.hmm.kernels import _first_argmax_rows, _max_rows

    rng = np.random.default_rng(q)
    v = rng.choice(np.array([0.0, 1.0, 2.0, -np.inf]), size=(q, 64))
    v[:, :3] = -np.inf
    v[:, 3:6] = 1.0
    best, arg = _first_argmax_rows(jnp.asarray(v))
    np.testing.assert_array_equal(np.asarray(arg), np.argmax(v, axis=0))
    np.testing.assert_array_equal(np.asarray(best), np.max(v, axis=0))
    np.testing.assert_array_equal(np.asarray(_max_rows(jnp.asarray(v), jnp.zeros((q, 1)))), np.max(v, axis=0))
