"""The training loop of HHMM-A, :func:`fit_adversarial`: data checks, the start (HHMM-M unless
given), the discriminator's initialisation, epochs of :func:`~posehmm.learn.adversarial.algorithm.step`
over shuffled minibatches, the per-epoch diagnostics and checkpoint, and resuming."""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..._progress import progress_bar
from ..._validate import check_batch_mask, check_hyper, check_sequences
from ...configs.adversarial import AdversarialConfig
from ...errors import InvalidValueError, ShapeError
from ...hmm.batch import pad_batch
from ...params import HHMMHyper
from ..generator import to_hyper, to_unconstrained
from .algorithm import init_discriminator, trainer
from .checkpoint import (CHECKPOINT_FORMAT, CHECKPOINT_NAME, CHECKPOINT_VERSION, checkpoint_meta, data_fingerprint,
                         load_checkpoint, save_checkpoint, template_state)
from .diagnostics import epoch_diagnostics, velocity_log_spectrum
from .state import DIAGNOSTIC_FIELDS, HISTORY_FIELDS, AdversarialInfo, Batch, StepInfo
from .view import discriminator_view, standardise_batch
from ..._jit import jit

__all__ = ["fit_adversarial"]


def _as_batch(sequences, mask, dtype):
    if isinstance(sequences, (list, tuple)):
        if mask is not None:
            raise InvalidValueError("fit_adversarial: pass mask only with a padded (N, T, D) array")
        x, m = pad_batch(check_sequences(sequences), dtype=dtype)
    else:
        x = np.asarray(sequences)
        if x.ndim != 3:
            raise ShapeError(f"sequences must be a list of (T, D) arrays or a padded (N, T, D) array, "
                             f"got shape {x.shape}")
        m = np.ones(x.shape[:2], bool) if mask is None else np.asarray(mask)
        if m.shape != x.shape[:2]:
            raise ShapeError(f"mask must have shape {x.shape[:2]} (N, T), got {m.shape}")
        m = check_batch_mask("mask", m)
        bad = ~np.all(np.isfinite(x) | ~m[..., None], axis=(1, 2))
        if bad.any():
            raise InvalidValueError(f"sequences[{int(np.argmax(bad))}] has non-finite values on valid frames")
        x = np.where(m[..., None], x, 0.0).astype(dtype)
    return np.ascontiguousarray(x, dtype=dtype), m


def _training_features(seqs, order: int) -> list[np.ndarray]:
    """``(T_n - 2H, (order + 1) D)`` dynamic features ``[static | delta | delta-delta]`` of fully
    observed sequences, where every window fits (as ``HHMM(deltas=order).fit`` trains on)."""
    from ...hmm import trajectory as tr

    windows = tr.delta_windows(order)
    h = max(len(w) // 2 for w in windows)
    out = []
    for s in seqs:
        feats = np.asarray(jax.vmap(lambda c: tr.dynamic_features(c, windows), in_axes=1, out_axes=2)(
            jnp.asarray(s)))                                           # (K, T, D)
        out.append(np.concatenate(list(feats), axis=1)[h: s.shape[0] - h])
    return out


def _init_from_hhmm_m(x, m, num_states, seed, dtype, deltas: int = 0, delta_windows: str | None = None):
    """HHMM-M (Algorithm 1, :mod:`posehmm.learn.empirical_bayes`) with its defaults: the §3.2 start
    (on the already transformed sequences, when the transform is on; on their dynamic features
    with ``deltas``)."""
    from ..empirical_bayes import EBConfig, fit_empirical_bayes

    seqs = [x[n][m[n]] for n in range(x.shape[0])]
    config = EBConfig(num_states=num_states, seed=int(seed), deltas=int(deltas), delta_windows=delta_windows)
    if deltas:
        from ...configs.hmm import dynamic_order

        seqs = _training_features(seqs, dynamic_order(config))
    (hyper, _), _ = fit_empirical_bayes(seqs, config, dtype=dtype)
    return hyper


def _placeholder_hyper(q: int, d: int, dtype) -> HHMMHyper:
    """Shapes-only hyperparameters (a resumed run takes every value from its checkpoint)."""
    return HHMMHyper(jnp.full((q,), 1.0 / q, dtype), jnp.zeros((q, d), dtype), jnp.ones((q, q), dtype),
                     jnp.zeros((q, d), dtype), jnp.zeros((q, d), dtype))


@jit
def _minibatch(x, mask, idx) -> Batch:
    # One compiled gather per step (two eager indexing operations cost more than the step's dispatch).
    return Batch(x[idx], mask[idx])


def _epoch_row(infos: list[StepInfo]) -> dict:
    """The epoch's losses, accuracies and gradient norms (means over its steps) and skip counts (sums)."""
    infos = jax.device_get(infos)
    mean = lambda k: float(np.mean([getattr(a, k) for a in infos]))  # noqa: E731
    total = lambda k: int(np.sum([getattr(a, k) for a in infos]))  # noqa: E731
    return {"d_loss": mean("d_loss"), "g_loss": mean("g_loss"), "d_accuracy_real": mean("d_accuracy_real"),
            "d_accuracy_fake": mean("d_accuracy_fake"), "d_skipped": total("d_skipped"),
            "g_skipped": total("g_skipped"), "g_grad_norm": mean("g_grad_norm"), "d_grad_norm": mean("d_grad_norm")}


def fit_adversarial(sequences, init_hyper: HHMMHyper | None = None, *, seed: int, mask=None,
                    num_states: int | None = None, discriminator: str = "hmm", epochs: int = 120,
                    batch_size: int = 8, checkpoint_dir: str | os.PathLike | None = None,
                    resume: bool = False, callback: Callable[[int, dict], Any] | None = None,
                    progress: bool = False, **config) -> tuple[HHMMHyper, AdversarialInfo]:
    """Learn HHMM hyperparameters adversarially (HHMM-A, method.md §3.2).

    Args:
        sequences: list of ``(T_n, D)`` arrays, or a padded ``(N, T, D)`` array with ``mask``.
        init_hyper: starting :class:`~posehmm.params.HHMMHyper` (e.g. the HHMM-M solution);
            ``None`` runs HHMM-M (:mod:`posehmm.learn.empirical_bayes`) with ``num_states`` (not
            needed when resuming from a checkpoint, which holds every value). With ``deltas`` its
            emissions have ``(deltas + 1) D`` features (an ``HHMM(deltas=...)`` fit).
        seed: seeds every random draw (sampling, minibatch order, initialisation).
        mask: ``(N, T)`` bool for a padded array (right-padded).
        num_states: ``Q`` when ``init_hyper`` is None.
        discriminator: ``"hmm"`` (HMM pair) or ``"cnn"``.
        epochs: total epochs (a resumed run continues up to this number).
        batch_size: real sequences per minibatch (capped at ``N``).
        checkpoint_dir: if given, ``adversarial_checkpoint.npz`` is (atomically) rewritten there
            after every epoch.
        resume: continue from the checkpoint in ``checkpoint_dir`` if one exists; the result equals
            an uninterrupted run bit-for-bit.
        callback: ``callback(epoch, metrics)`` after every epoch (1-based epoch; metrics as in
            :meth:`AdversarialInfo.history`).
        progress: show a progress bar (:func:`posehmm._progress.progress_bar`) with D/G losses and D accuracies.
        **config: any other :class:`~posehmm.configs.adversarial.AdversarialConfig` field
            (``estimator``, ``learning_rate``, ``deltas``, ...). With ``deltas`` the sequences stay
            static ``(T, D)``: the generator draws static trajectories and the discriminator
            compares them with the real motion.

    Returns:
        ``(hyper, info)``: the learned :class:`~posehmm.params.HHMMHyper` and
        :class:`~posehmm.learn.adversarial.state.AdversarialInfo`.

    Raises:
        InvalidValueError, ShapeError: bad data, hyperparameters or configuration.
        ModelFileError: an unreadable or mismatched checkpoint when resuming.
    """
    unknown = set(config) - {f.name for f in dataclasses.fields(AdversarialConfig)}
    if unknown:
        raise InvalidValueError(f"fit_adversarial: unknown option(s) {sorted(unknown)}")
    cfg = AdversarialConfig(discriminator=discriminator, epochs=int(epochs), batch_size=int(batch_size),
                            **config)                   # checks every field
    if resume and checkpoint_dir is None:
        raise InvalidValueError("fit_adversarial: resume=True needs checkpoint_dir")
    ckpt = Path(checkpoint_dir) / CHECKPOINT_NAME if checkpoint_dir is not None else None
    saved = checkpoint_meta(ckpt) if resume and ckpt.exists() else None
    if init_hyper is not None:
        dtype = jnp.result_type(jnp.asarray(init_hyper.prior_means))
    elif saved is not None and "dtype" in saved:
        dtype = np.dtype(saved["dtype"])
    else:
        dtype = jnp.result_type(float)
    x, m = _as_batch(sequences, mask, np.dtype(dtype))
    x = np.asarray(standardise_batch(jnp.asarray(x), jnp.asarray(m), cfg.centre, cfg.scale_floor))
    n, t_max, d = x.shape
    if cfg.deltas:
        from ...hmm.trajectory import delta_windows

        need = 2 * max(len(w) // 2 for w in delta_windows(cfg.order)) + 1
        if np.any(m.sum(axis=1) < need):
            raise InvalidValueError(f"fit_adversarial: with deltas every sequence needs at least {need} frames "
                                    "(its longest window)")
    d_feat = d * (cfg.deltas + 1)        # the generator's emission features ([static | delta ...] with deltas)
    if saved is not None and num_states is not None and isinstance(saved.get("num_states"), int) \
            and int(num_states) != saved["num_states"]:
        raise InvalidValueError(f"{ckpt}: the checkpoint has Q={saved['num_states']} states but num_states="
                                f"{num_states} was asked for; resume with the same number of states")
    if init_hyper is None:
        if saved is not None and isinstance(saved.get("num_states"), int):
            init_hyper = _placeholder_hyper(saved["num_states"], d_feat, dtype)   # values come from the checkpoint
        elif num_states is None or int(num_states) < 1:
            raise InvalidValueError("fit_adversarial: give init_hyper or num_states >= 1")
        else:
            init_hyper = _init_from_hhmm_m(x, m, int(num_states), seed, dtype, cfg.deltas, cfg.delta_windows)
    hyper_dim = int(np.shape(init_hyper.prior_means)[-1])
    if hyper_dim != d_feat and hyper_dim % d == 0 and hyper_dim // d - 1 in (0, 1, 2):
        raise ShapeError(f"init_hyper has {hyper_dim} emission features: a deltas={hyper_dim // d - 1} model of the "
                         f"{d} channels, but this run has deltas={cfg.deltas} ({d_feat} features); fit the start with "
                         f"the same deltas")
    check_hyper("init_hyper", init_hyper, d_feat)
    gen = to_unconstrained(jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), init_hyper))

    b = min(cfg.batch_size, n)
    steps = -(-n // b)
    root = jax.random.PRNGKey(int(seed))
    k_init, k_perm, k_train = jax.random.split(root, 3)
    meta = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "config": cfg.resume_key(),
            "seed": int(seed), "data": data_fingerprint(x, m), "dtype": str(np.dtype(dtype)),
            "num_states": int(gen.prior_means.shape[0]), "emission_dim": int(d)}
    history: dict = {k: [] for k in (*HISTORY_FIELDS, "spectrum_generated")}
    start = 0
    gen_start = gen
    x_view = np.asarray(discriminator_view(jnp.asarray(x), jnp.asarray(m), smoothing=cfg.smoothing, transformed=True))
    step_cfg = dataclasses.replace(cfg, epochs=1)  # the step does not depend on the epoch count: one compile
    if resume and ckpt.exists():
        state, history, start, gen_start = load_checkpoint(ckpt, template_state(cfg, gen, d, steps), meta)
        if start > cfg.epochs:
            raise InvalidValueError(f"{ckpt}: cannot resume: the checkpoint has {start} epochs done, more than the "
                                    f"{cfg.epochs} asked for (--epochs / epochs); ask for at least {start} epochs")
    algo = trainer(step_cfg, steps_per_epoch=steps, start=gen_start)
    if not (resume and ckpt.exists()):
        state = algo.init(gen, init_discriminator(k_init, gen, x_view, m, cfg, seed=int(seed)))
    x_dev, m_dev, x_view_dev = jnp.asarray(x), jnp.asarray(m), jnp.asarray(x_view)
    k_diag = jax.random.fold_in(root, 0x5EED)      # the same draws every epoch: smooth curves
    spectrum_real = np.asarray(velocity_log_spectrum(x_dev, m_dev))

    bar = progress_bar(total=cfg.epochs, initial=min(start, cfg.epochs), desc=f"HHMM-A ({cfg.discriminator})",
                       unit="epoch", disable=not progress)
    t0 = time.perf_counter()
    try:
        for epoch in range(start, cfg.epochs):
            perm = jax.random.permutation(jax.random.fold_in(k_perm, epoch), n)
            perm = jnp.concatenate([perm, perm[: steps * b - n]])
            k_epoch = jax.random.fold_in(k_train, epoch)
            infos = []
            for s in range(steps):
                idx = perm[s * b:(s + 1) * b]
                state, info = algo.step(jax.random.fold_in(k_epoch, s), state, _minibatch(x_view_dev, m_dev, idx))
                infos.append(info)
            row = _epoch_row(infos)
            stats, spectrum = epoch_diagnostics(state.generator, gen_start, k_diag, x_dev, m_dev, centre=cfg.centre,
                                                scale_floor=float(cfg.scale_floor), deltas=cfg.order)
            row.update({k: float(v) for k, v in jax.device_get(stats).items()})
            for k in HISTORY_FIELDS:
                history[k].append(row[k])
            history["spectrum_generated"].append(np.asarray(spectrum))
            if ckpt is not None:
                save_checkpoint(ckpt, state, history, {**meta, "epoch": epoch + 1}, gen_start)
            bar.set_postfix(D=f"{row['d_loss']:.3f}", G=f"{row['g_loss']:.3f}",
                            acc_real=f"{row['d_accuracy_real']:.2f}", acc_fake=f"{row['d_accuracy_fake']:.2f}")
            bar.update(1)
            if callback is not None:
                callback(epoch + 1, {"epoch": epoch + 1, **row})
    finally:
        bar.close()
    seconds = time.perf_counter() - t0
    num_epochs = len(history["d_loss"])
    info = AdversarialInfo(
        d_loss=np.asarray(history["d_loss"], float), g_loss=np.asarray(history["g_loss"], float),
        d_accuracy_real=np.asarray(history["d_accuracy_real"], float),
        d_accuracy_fake=np.asarray(history["d_accuracy_fake"], float),
        d_skipped=np.asarray(history["d_skipped"], np.int64), g_skipped=np.asarray(history["g_skipped"], np.int64),
        num_epochs=num_epochs, resumed_from=start, seconds=seconds, discriminator=state.discriminator, config=cfg,
        diagnostics={k: np.asarray(history[k], float) for k in DIAGNOSTIC_FIELDS}, spectrum_real=spectrum_real,
        spectrum_generated=np.asarray(history["spectrum_generated"], float).reshape(num_epochs, -1))
    return to_hyper(state.generator), info
