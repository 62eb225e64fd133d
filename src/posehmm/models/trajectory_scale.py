"""The trajectory covariance scale of a model with dynamic features, by maximum likelihood.

An HMM trained on ``o = W c`` frame by frame is, as a model of the static trajectory ``c`` along a
state path, the Gaussian ``N(c; c_bar, A^{-1})`` with ``A = W^T Sigma^{-1} W`` (:mod:`posehmm.hmm.trajectory`).
Its per-feature variances are those of the features, but the product of the static and dynamic
Gaussians is much narrower than either: samples drawn from ``A^{-1}`` are too smooth (measured on
CMU walking: 0.45x the velocity energy of real walking). The trajectory HMM (Zen, Tokuda & Kitamura
2007) fixes this by training the variances under the trajectory likelihood; here that is done for one
scale per channel: ``c ~ N(c_bar, lambda_d A^{-1})``. Along each training sequence's Viterbi path,
the maximum-likelihood ``lambda_d`` is closed form:

    lambda_d = sum_n r_nd^T A_nd r_nd / sum_n T_n,    r_nd = c_nd - c_bar_nd,

and ``r^T A r = sum_j sum_t p_j[t] (W_j r)_t^2`` (``p_j`` the path's precisions of window ``j``).
Scaling every window's variance of channel ``d`` by ``lambda_d`` leaves ``c_bar`` unchanged and
multiplies the covariance by ``lambda_d``, so samples use ``log_sigma + log(lambda_d) / 2`` on all
of channel ``d``'s features (:func:`scaled_log_sigma`); imputations (the mean) are unchanged.

The scale gives samples the data's roughness (velocity energy) but not its spread: the residual of
real motion about ``c_bar`` is mostly slow, and ``A^{-1}`` mostly fast, so each sample's variance
about its own mean stays below the data's (0.48-0.66x on walking). HMM-based speech synthesis met
the same over-smoothing with the global variance (GV; Toda & Tokuda 2007), here in its postfilter
form (variance scaling; Silen et al. 2012): :func:`global_variance_postfilter` scales each sampled
channel about its mean so that its variance over the sequence is the training sequences' mean
variance (:func:`training_global_variance`), by a factor within :data:`GV_FACTOR_RANGE`.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..hmm import trajectory as tr
from . import dynamic
from .._jit import jit

__all__ = ["TrajectoryCalibration", "fit_trajectory_scale", "scaled_log_sigma", "training_global_variance", "global_variance_postfilter",
           "SCALE_RANGE", "GV_FACTOR_RANGE", "GV_MAX"]

SCALE_RANGE = (1e-3, 1e3)
"""Bounds of every ``lambda_d`` (as fitted, and as accepted from a model file)."""
GV_FACTOR_RANGE = (0.25, 4.0)
"""Bounds of the postfilter's factor on a sampled channel's deviation from its mean."""
GV_MAX = 1e12
"""The largest global variance a model file may hold."""


@partial(jit, static_argnames="order")
def _quadratic_forms(initial_probs, transition, means, log_sigma, x, lengths, *, order: int):
    """``(N, D)`` ``r^T A r`` of every channel of every sequence along its Viterbi path, ``x (N, T, D)``
    padded statics, per-sequence ``transition (N, Q, Q)`` and ``means (N, Q, K D)``."""
    from ..hmm.emissions import emission_log_likelihoods
    from ..hmm.kernels import viterbi_kernel
    from ..params import HMMParams

    windows = dynamic.windows_of(order)
    t_max = x.shape[1]
    inside = jnp.arange(t_max)[None, :] < lengths[:, None]
    f, fo = dynamic.features_with_mask(x, jnp.broadcast_to(inside[..., None], x.shape), lengths, order)

    def one(a, mu, xn, fn, fon, m, length):
        params = HMMParams(initial_probs, a, mu, log_sigma)
        ll = emission_log_likelihoods(params, fn, fon)
        path, _ = viterbi_kernel(jnp.log(a), jnp.log(initial_probs), ll, m)
        path = jnp.where(m, path, 0)
        c_bar = dynamic.path_trajectory(jax.random.PRNGKey(0), path, mu, log_sigma, length, order, noise=False)
        r = jnp.where(m[:, None], xn - c_bar, 0.0)                                  # (T, D)
        wr, valid = dynamic.features_with_mask(r[None], jnp.broadcast_to(m[:, None], r.shape)[None],
                                               length[None], order)
        prec = jnp.where(valid[0], jnp.exp(-2.0 * log_sigma)[path], 0.0)                         # (T, K D)
        q = jnp.sum(prec * wr[0] ** 2, axis=0)                                       # (K D,)
        return q.reshape(len(windows), -1).sum(axis=0)                               # (D,)

    return jax.vmap(one)(transition, means, x, f, fo, inside, lengths)


def fit_trajectory_scale(initial_probs, transition, means, log_sigma, sequences, order: int) -> np.ndarray:
    """``(D,)`` maximum-likelihood ``lambda_d`` on static training ``sequences`` (list of ``(T_n, D)``,
    in the model's coordinates) under ``initial_probs (Q,)``, ``log_sigma (Q, K D)`` and the
    transitions and means of each sequence (``(N, Q, Q)``, ``(N, Q, K D)``, or unbatched to share),
    clipped to :data:`SCALE_RANGE`."""
    from ..hmm.batch import prepare_batch

    dtype = jnp.result_type(means)
    x, mask, lengths = prepare_batch(sequences, dtype)
    lengths = jnp.asarray(lengths)
    n = x.shape[0]
    transition = jnp.broadcast_to(transition, (n,) + transition.shape[-2:])
    means = jnp.broadcast_to(means, (n,) + means.shape[-2:])
    q = np.asarray(_quadratic_forms(initial_probs, transition, means, log_sigma, x, lengths, order=order))
    lam = q.sum(axis=0) / float(np.sum(np.asarray(lengths)))
    return np.clip(lam, *SCALE_RANGE).astype(np.float64)


def scaled_log_sigma(log_sigma, scale, order: int):
    """``log_sigma (Q, K D)`` with ``log(scale_d) / 2`` added to every window's column of channel ``d``."""
    k = dynamic.num_windows(order)
    add = 0.5 * jnp.log(jnp.tile(jnp.asarray(scale, jnp.result_type(log_sigma)), k))
    return log_sigma + add[None, :]


def training_global_variance(sequences) -> np.ndarray:
    """``(D,)`` the mean over ``sequences`` (list of ``(T_n, D)``, model coordinates) of each channel's
    variance over the sequence (the global variance of HMM-based speech synthesis)."""
    return np.mean([np.var(np.asarray(s, np.float64), axis=0) for s in sequences], axis=0)


def global_variance_postfilter(x, gv) -> np.ndarray:
    """``x (N, T, D)`` with every sequence's channel ``d`` scaled about its mean to variance ``gv[d]``
    (factor clipped to :data:`GV_FACTOR_RANGE`; a channel with no variance, or ``T < 2``, is kept)."""
    x = np.asarray(x, np.float64)
    if x.shape[1] < 2:
        return x
    mean = x.mean(axis=1, keepdims=True)
    var = x.var(axis=1, keepdims=True)
    ok = var > 1e-12 * (1.0 + np.asarray(gv)[None, None, :])
    factor = np.clip(np.sqrt(np.asarray(gv)[None, None, :] / np.where(ok, var, 1.0)), *GV_FACTOR_RANGE)
    return mean + np.where(ok, factor, 1.0) * (x - mean)


class TrajectoryCalibration:
    """The HMM family's use of the two calibrations (a mixin): needs ``trajectory_scale`` and
    ``trajectory_gv`` (``(D,)`` or None), ``config.global_variance`` and ``emission_dim``."""

    @property
    def _order(self):
        """The dynamic windows the model's features use (``config.deltas``, or its ``delta_windows``)."""
        from ..configs.hmm import dynamic_order

        return dynamic_order(self.config)

    def _postfilter(self, x) -> np.ndarray:
        """Samples ``x (N, T, D)`` through the global-variance postfilter when the model has one."""
        if self.config.global_variance and self.trajectory_gv is not None:
            return global_variance_postfilter(x, self.trajectory_gv)
        return np.asarray(x)

    def _scale(self) -> np.ndarray:
        """The ``(D,)`` trajectory scale of samples (ones when not fitted with it)."""
        s = self.trajectory_scale
        return np.ones(self.emission_dim) if s is None else np.asarray(s)

    def reconstruct_draws(self, key, x, observed, num_draws: int, *, adapt: bool = True):
        """``num_draws`` posterior draws of ``reconstruct``'s missing entries: a list of ``(T, D)`` NumPy
        arrays (a list of such lists for list input), observed entries as given; with deltas smooth draws
        from the trajectory's Gaussian (:func:`posehmm.models.dynamic.imputation_draws`, covariance times
        :attr:`trajectory_scale`), under the same per-sequence parameters and subject offsets (``adapt`` as
        in ``reconstruct``). ``key``: a PRNG key or int seed."""
        from .batch import as_lists, require_mask

        require_mask(observed)
        xs, obs, single = as_lists(x, observed)
        b = self._batch(xs, obs, features=False)
        theta, off, params = self._posterior_parts(b, adapt)
        return dynamic.restored_draws(key, b, theta, off, xs, obs, single, params.initial_probs, params.log_sigma,
                                      order=self._order, num_draws=num_draws, transform=self.transform,
                                      scale=self._scale() if self.config.deltas else None)

    def reconstruct_posterior(self, x, observed, *, num_draws: int = 0, key=0, adapt: bool = True):
        """``(mean, std, draws)`` of one ``(T, D)`` sequence's missing entries: :meth:`reconstruct`,
        :meth:`reconstruct_std` and ``num_draws`` of :meth:`reconstruct_draws` (a list). With deltas they come
        from one adaptation and one program (one set of state posteriors, one factorisation); frame-wise
        (``deltas=0``) from the three calls."""
        from .batch import require_mask, restore

        require_mask(observed)
        if not self.config.deltas:
            draws = self.reconstruct_draws(key, x, observed, num_draws, adapt=adapt) if num_draws else []
            return self.reconstruct(x, observed, adapt=adapt), self.reconstruct_std(x, observed, adapt=adapt), draws
        from .._random import as_key

        xs, obs = [np.asarray(x)], [np.asarray(observed, bool)]
        b = self._batch(xs, obs, features=False)
        theta, off, params = self._posterior_parts(b, adapt)
        xb = b.x - jnp.asarray(off[:, None, :], b.x.dtype)
        mean, std, draws = dynamic.trajectory_posterior(
            as_key(key), params.initial_probs, params.log_sigma, theta.transition_matrix, theta.means, xb, b.mask,
            b.observed, b.lengths, order=self._order, num_draws=num_draws, scale=self._scale())
        rec = restore(mean + off[:, None, :], b, self.transform, xs, obs)[0]
        sd = dynamic.restore_std(std, b)[0]
        return rec, sd, [restore(d + off[:, None, :], b, self.transform, xs, obs)[0] for d in draws]
