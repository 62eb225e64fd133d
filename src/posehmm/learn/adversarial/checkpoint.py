"""The resume checkpoint of :func:`~posehmm.learn.adversarial.fit_adversarial`.

One ``.npz`` file (written atomically, no pickles): ``leaf_0000`` ... the leaves of the
:class:`~posehmm.learn.adversarial.state.State` in ``jax.tree_util.tree_leaves`` order,
``history_<field>`` the per-epoch history, ``start_<field>`` the generator the run started from
(the anchor's target and the diagnostics' reference) and ``meta``, a JSON string: format, version,
the configuration (:meth:`~posehmm.configs.adversarial.AdversarialConfig.resume_key`), seed, a
fingerprint of the data, dtype, sizes and the number of epochs done. A file is restored into a
template state of the run's configuration (:func:`template_state`), leaf by leaf, checking every
shape and dtype.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..._files import atomic_savez
from ...configs.adversarial import AdversarialConfig
from ...errors import InvalidValueError, ModelFileError
from ..generator import GeneratorParams
from .algorithm import init
from .discriminators import get_discriminator
from .state import HISTORY_FIELDS, State

__all__ = ["CHECKPOINT_NAME", "CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "RESUME_KEYS", "data_fingerprint",
           "save_checkpoint", "load_checkpoint", "checkpoint_meta", "template_state"]

CHECKPOINT_NAME = "adversarial_checkpoint.npz"
CHECKPOINT_FORMAT = "posehmm.adversarial-checkpoint"
CHECKPOINT_VERSION = 2
RESUME_KEYS = ("config", "seed", "data", "dtype", "num_states", "emission_dim")
"""The ``meta`` entries a resumed run must share with its checkpoint."""


def data_fingerprint(x, m) -> str:
    """SHA-256 of a padded batch ``x``, its mask ``m`` and its shape (``meta["data"]``)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(x).tobytes())
    h.update(np.ascontiguousarray(m).tobytes())
    h.update(str(x.shape).encode())
    return h.hexdigest()


def save_checkpoint(path: Path, state: State, history: dict, meta: dict, start: GeneratorParams) -> None:
    """Write ``state``, ``history`` (``{field: list}``), the run's ``start`` and ``meta`` to ``path``
    (atomically, creating its folder)."""
    leaves = jax.tree_util.tree_leaves(state)
    arrays = {f"leaf_{i:04d}": np.asarray(a) for i, a in enumerate(leaves)}
    for k, v in history.items():
        arrays[f"history_{k}"] = np.asarray(v)
    for k in GeneratorParams._fields:
        arrays[f"start_{k}"] = np.asarray(getattr(start, k))
    arrays["meta"] = np.array(json.dumps(meta, sort_keys=True))
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_savez(path, arrays)


def checkpoint_meta(path: Path) -> dict | None:
    """The ``meta`` of the checkpoint at ``path``, or None if it cannot be read (:func:`load_checkpoint`
    then says why)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return json.loads(str(z["meta"]))
    except Exception:  # noqa: BLE001 - reported properly by load_checkpoint
        return None


def load_checkpoint(path: Path, template: State, meta: dict) -> tuple[State, dict, int, GeneratorParams]:
    """Restore the checkpoint at ``path`` into the structure of ``template`` (:func:`template_state`).

    Returns:
        ``(state, history, epochs_done, start)``.

    Raises:
        ModelFileError: unreadable, another format or version, or arrays of the wrong number,
            shape or dtype.
        InvalidValueError: written by a run whose :data:`RESUME_KEYS` differ from ``meta``'s.
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            files = dict(z.items())
    except Exception as exc:  # noqa: BLE001 - any unreadable file is a corrupt checkpoint
        raise ModelFileError(f"{path}: cannot read the adversarial checkpoint ({exc})") from None
    try:
        saved = json.loads(str(files["meta"]))
    except (KeyError, ValueError):
        raise ModelFileError(f"{path}: checkpoint has no readable metadata") from None
    if saved.get("format") != CHECKPOINT_FORMAT or saved.get("version") != CHECKPOINT_VERSION:
        raise ModelFileError(f"{path}: not a {CHECKPOINT_FORMAT} v{CHECKPOINT_VERSION} file "
                             f"(format {saved.get('format')!r}, version {saved.get('version')!r})")
    for k in RESUME_KEYS:
        if saved.get(k) != meta[k]:
            raise InvalidValueError(f"{path}: cannot resume: the checkpoint's {k} ({saved.get(k)!r}) differs "
                                    f"from this run's ({meta[k]!r})")
    leaves, treedef = jax.tree_util.tree_flatten(template)
    restored = []
    for i, ref in enumerate(leaves):
        a = files.get(f"leaf_{i:04d}")
        if a is None or a.shape != np.shape(ref) or a.dtype != np.asarray(ref).dtype:
            raise ModelFileError(f"{path}: checkpoint array {i} is missing or has the wrong shape/dtype")
        restored.append(jnp.asarray(a))
    if f"leaf_{len(leaves):04d}" in files:
        raise ModelFileError(f"{path}: checkpoint holds more arrays than this configuration expects")
    try:
        history = {k: list(files[f"history_{k}"]) for k in (*HISTORY_FIELDS, "spectrum_generated")}
        start = GeneratorParams(*(jnp.asarray(files[f"start_{k}"]) for k in GeneratorParams._fields))
        for k, ref in zip(GeneratorParams._fields, template.generator):
            a = getattr(start, k)
            if a.shape != np.shape(ref) or a.dtype != np.asarray(ref).dtype:
                raise ModelFileError(f"{path}: checkpoint array start_{k} has the wrong shape or dtype")
    except KeyError as exc:
        raise ModelFileError(f"{path}: checkpoint lacks {exc.args[0]}") from None
    return jax.tree_util.tree_unflatten(treedef, restored), history, int(saved["epoch"]), start


def template_state(cfg: AdversarialConfig, gen: GeneratorParams, emission_dim: int, steps_per_epoch: int) -> State:
    """A :class:`~posehmm.learn.adversarial.state.State` with the structure, shapes and dtypes a run of
    ``cfg`` on ``emission_dim`` channels has (the discriminator's
    :attr:`~posehmm.learn.discriminator.Discriminator.template`); its values do not matter."""
    dtype = jnp.result_type(gen.prior_means)
    disc = get_discriminator(cfg.discriminator).template(emission_dim, cfg, dtype)
    return init(gen, disc, cfg=cfg, steps_per_epoch=steps_per_epoch)
