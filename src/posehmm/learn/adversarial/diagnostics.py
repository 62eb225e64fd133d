"""Per-epoch diagnostics of HHMM-A: how far the generator has moved and how its samples compare
with the real data (:func:`epoch_diagnostics`), with the velocity spectrum they use
(:func:`velocity_log_spectrum`)."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from ..generator import GeneratorParams
from .view import draw_generated, standardise_batch
from ..._jit import jit

__all__ = ["epoch_diagnostics", "velocity_log_spectrum"]


def velocity_log_spectrum(x, mask):
    """``(F,)`` mean over sequences and channels of the log power spectrum of the velocities
    :math:`x_{t+1} - x_t` of a padded batch ``x (N, T, D)``, ``mask (N, T)`` (invalid frames and
    their differences are zero, so sequences shorter than ``T`` are zero-padded),
    ``F = (T - 1) // 2 + 1`` (the real FFT of ``T - 1`` velocities)."""
    m = mask[:, 1:] & mask[:, :-1]
    v = jnp.where(m[..., None], x[:, 1:] - x[:, :-1], 0.0)
    count = jnp.maximum(jnp.sum(m, axis=1), 1).astype(x.dtype)
    power = jnp.abs(jnp.fft.rfft(v, axis=1)) ** 2 / count[:, None, None]
    return jnp.log(jnp.mean(power, axis=(0, 2)) + jnp.finfo(x.dtype).tiny)


def _moments(x, mask):
    w = mask[..., None].astype(x.dtype)
    count = jnp.maximum(jnp.sum(w, axis=(0, 1)), 1.0)
    mean = jnp.sum(x * w, axis=(0, 1)) / count
    var = jnp.sum(((x - mean) * w) ** 2, axis=(0, 1)) / count
    mv = (mask[:, 1:] & mask[:, :-1])[..., None].astype(x.dtype)
    vel = jnp.sum(((x[:, 1:] - x[:, :-1]) * mv) ** 2, axis=(0, 1)) / jnp.maximum(jnp.sum(mv, axis=(0, 1)), 1.0)
    return mean, var, vel


@partial(jit, static_argnames=("centre", "scale_floor", "deltas"))
def epoch_diagnostics(gen: GeneratorParams, start: GeneratorParams, key, x_real, m_real, *,
                      centre: bool = False, scale_floor: float = 0.0, deltas: int = 0) -> tuple[dict, jax.Array]:
    """How far the generator has moved and how its samples compare with the real data.

    Draws one generated sequence per real one (same lengths, sampled frames, with the per-sequence
    transform applied but not the discriminator's ``smoothing`` or ``mean_path`` view: these
    describe the generator's output; with ``deltas`` the static trajectories) and returns
    ``(stats, spectrum)``:

    * ``shift_prior_means``: RMS of :math:`(\\mu_0 - \\mu_0^{start}) / s_0^{start}`;
    * ``shift_prior_log_scale``, ``shift_log_concentration``, ``shift_log_sigma``: RMS change of
      :math:`\\log s_0`, :math:`\\log\\eta`, :math:`\\log\\sigma`; ``shift_initial``: total
      variation between :math:`\\pi` and its start;
    * ``prior_scale_mean``, ``sigma_mean``: mean :math:`s_0` and :math:`\\sigma` (is the prior
      tight enough to matter against the emission noise?);
    * ``sample_mean_error``: RMS over channels of the pooled mean difference, in real standard
      deviations (0 by construction under ``centre``, which removes every sequence's mean);
    * ``sample_log_var_ratio``: RMS over channels of :math:`\\log(\\mathrm{var}_G/\\mathrm{var}_{data})`;
    * ``sample_velocity_log_ratio``: mean over channels of :math:`\\log(E|\\Delta x_G|^2/E|\\Delta x_{data}|^2)`
      (positive: generated motion is rougher than real motion);
    * ``velocity_spectrum_distance``: RMS over frequencies of the difference of the
      :func:`velocity_log_spectrum` of generated and real data;

    and ``spectrum``, the generated sequences' ``(F,)`` velocity log spectrum.
    """
    fake = standardise_batch(draw_generated(key, gen, m_real, deltas=deltas).x, m_real, centre, scale_floor)
    s0 = jnp.exp(start.prior_log_scale)
    rms = lambda a: jnp.sqrt(jnp.mean(a ** 2))  # noqa: E731
    mr, vr, velr = _moments(x_real, m_real)
    mf, vf, velf = _moments(fake, m_real)
    tiny = jnp.finfo(x_real.dtype).tiny
    sr = velocity_log_spectrum(x_real, m_real)
    sf = velocity_log_spectrum(fake, m_real)
    stats = {
        "shift_prior_means": rms((gen.prior_means - start.prior_means) / s0),
        "shift_prior_log_scale": rms(gen.prior_log_scale - start.prior_log_scale),
        "shift_log_concentration": rms(gen.log_concentration - start.log_concentration),
        "shift_log_sigma": rms(gen.log_sigma - start.log_sigma),
        "shift_initial": 0.5 * jnp.sum(jnp.abs(jax.nn.softmax(gen.initial_logits)
                                               - jax.nn.softmax(start.initial_logits))),
        "prior_scale_mean": jnp.mean(jnp.exp(gen.prior_log_scale)),
        "sigma_mean": jnp.mean(jnp.exp(gen.log_sigma)),
        "sample_mean_error": rms((mf - mr) / jnp.sqrt(vr + tiny)),
        "sample_log_var_ratio": rms(jnp.log((vf + tiny) / (vr + tiny))),
        "sample_velocity_log_ratio": jnp.mean(jnp.log((velf + tiny) / (velr + tiny))),
        "velocity_spectrum_distance": rms(sf - sr),
    }
    return stats, sf
