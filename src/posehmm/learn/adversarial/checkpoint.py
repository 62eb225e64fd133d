"""The resume checkpoint of :func:`~posehmm.learn.adversarial.fit_adversarial`.

One ``.npz`` file (written atomically, no pickles): ``leaf_0000`` ... the leaves of the
:class:`~posehmm.learn.adversarial.state.State` in ``jax.tree_util.tree_leaves`` order,
``history_<field>`` the per-epoch history, ``start_<field>`` the generator the run started from
(the anchor's target and the diagnostics' reference) and ``meta``, a JSON string: format, version,
the configuration (:meth:`~posehmm.configs.adversarial.AdversarialConfig.resume_key`, ``deltas``
included; a file written before that option had none and counts as ``deltas=0``), seed, a
fingerprint of the data, dtype, sizes and the number of epochs done. A file is restored into a
template state of the run's configuration (:func:`template_state`), leaf by leaf, checking every
shape and dtype.

A checkpoint is untrusted input (a file on disk, like a model file): it is read by the bounded
reader :class:`posehmm._npz.NpzArchive`, never by ``np.load`` over everything, and only the members
the template implies are decompressed, each after its declared ``.npy`` header was checked (see
:func:`load_checkpoint`).
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..._files import atomic_savez
from ..._npz import HEADER_LIMIT, READ_FAILURES, ArchiveError, NpzArchive
from ...configs.adversarial import AdversarialConfig
from ...configs.hmm import MAX_STATES
from ...errors import InvalidValueError, ModelFileError
from ..generator import GeneratorParams
from .algorithm import init
from .discriminators import get_discriminator
from .state import HISTORY_FIELDS, State

__all__ = ["CHECKPOINT_NAME", "CHECKPOINT_FORMAT", "CHECKPOINT_VERSION", "RESUME_KEYS", "MAX_META_BYTES",
           "MAX_HISTORY_BYTES", "MAX_CHECKPOINT_MEMBERS", "data_fingerprint", "save_checkpoint", "load_checkpoint",
           "checkpoint_meta", "template_state"]

CHECKPOINT_NAME = "adversarial_checkpoint.npz"
CHECKPOINT_FORMAT = "posehmm.adversarial-checkpoint"
CHECKPOINT_VERSION = 2
RESUME_KEYS = ("config", "seed", "data", "dtype", "num_states", "emission_dim")
"""The ``meta`` entries a resumed run must share with its checkpoint."""
MAX_META_BYTES = 1 << 20
"""Most decompressed bytes of the ``meta`` member (a 0-d UTF-32 array: 4 bytes a character; the
records :func:`save_checkpoint` writes are a few kB)."""
MAX_HISTORY_BYTES = 256 << 20
"""Most bytes deflated ``history_*`` members may expand to beyond the template's own size (posehmm
writes checkpoints uncompressed; stored members are bounded by the file's size instead)."""
MAX_CHECKPOINT_MEMBERS = 10_000
"""Most entries a checkpoint's zip directory may list."""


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
    """The ``meta`` of the checkpoint at ``path``, or None if it cannot be read or is not a
    well-formed record of this format and version (:func:`load_checkpoint` then says why). Only the
    ``meta`` member is read, within :data:`MAX_META_BYTES`; a record whose ``num_states`` is not an
    integer in ``[1, MAX_STATES]`` or whose ``dtype`` is not a floating-point type name counts as
    unreadable (a caller sizes its placeholder arrays from them)."""
    try:
        with open(path, "rb") as f, _archive(f) as archive:
            saved = _read_meta(archive)
    except Exception:  # noqa: BLE001 - reported properly by load_checkpoint
        return None
    if saved is None or saved.get("format") != CHECKPOINT_FORMAT or saved.get("version") != CHECKPOINT_VERSION:
        return None
    q, dtype = saved.get("num_states"), saved.get("dtype")
    if isinstance(q, bool) or not isinstance(q, int) or not 1 <= q <= MAX_STATES or not _float_dtype_name(dtype):
        return None
    return saved


def load_checkpoint(path: Path, template: State, meta: dict) -> tuple[State, dict, int, GeneratorParams]:
    """Restore the checkpoint at ``path`` into the structure of ``template`` (:func:`template_state`).

    The file is untrusted: it is read by :class:`posehmm._npz.NpzArchive` (no pickle, nothing
    decompressed before its ``.npy`` header is checked). ``meta`` is read first, within
    :data:`MAX_META_BYTES`; then the declared header of every member used -- ``leaf_0000`` ... and
    ``start_<field>`` with exactly the template's shapes and dtypes, ``history_<field>`` numeric
    with ``meta["epoch"]`` rows -- is checked before any of their data is decompressed. Stored
    members (what :func:`save_checkpoint` writes) must lie in the file; deflated members may expand
    to the template's size plus :data:`MAX_HISTORY_BYTES`.

    Returns:
        ``(state, history, epochs_done, start)``.

    Raises:
        ModelFileError: unreadable, over a cap, another format or version, or arrays of the wrong
            number, shape or dtype (one line naming the file; ``MemoryError`` and
            ``RecursionError`` included).
        InvalidValueError: written by a run whose :data:`RESUME_KEYS` differ from ``meta``'s.
    """
    path = Path(path)
    leaves, treedef = jax.tree_util.tree_flatten(template)
    expected = {f"leaf_{i:04d}": _spec(ref) for i, ref in enumerate(leaves)}
    expected.update({f"start_{k}": _spec(ref) for k, ref in zip(GeneratorParams._fields, template.generator)})
    budget = sum(math.prod(shape) * dtype.itemsize + HEADER_LIMIT for shape, dtype in expected.values())
    try:
        with open(path, "rb") as f, _archive(f, budget + MAX_HISTORY_BYTES) as archive:
            saved = _read_meta(archive)
            if saved is None:
                raise ModelFileError(f"{path}: checkpoint has no readable metadata")
            if saved.get("format") != CHECKPOINT_FORMAT or saved.get("version") != CHECKPOINT_VERSION:
                raise ModelFileError(f"{path}: not a {CHECKPOINT_FORMAT} v{CHECKPOINT_VERSION} file "
                                     f"(format {_short(saved.get('format'))}, version {_short(saved.get('version'))})")
            config = saved.get("config")
            if isinstance(config, dict) and "deltas" not in config:
                saved["config"] = config = {**config, "deltas": 0}   # written before the deltas option: frame-wise
            if isinstance(config, dict) and "delta_windows" not in config:
                saved["config"] = {**config, "delta_windows": None}  # written before custom windows: HTS's
            for k in RESUME_KEYS:
                if saved.get(k) != meta[k]:
                    raise InvalidValueError(f"{path}: cannot resume: the checkpoint's {k} ({_short(saved.get(k))}) "
                                            f"differs from this run's ({_short(meta[k])})")
            epoch = saved.get("epoch")
            if isinstance(epoch, bool) or not isinstance(epoch, int) or epoch < 0:
                raise ModelFileError(f"{path}: checkpoint metadata epoch must be an integer >= 0, got {_short(epoch)}")
            archive.refuse_objects()                     # headers only: a pickle anywhere is refused
            for key in expected:
                if key not in archive:
                    what = f"array {int(key[5:])}" if key.startswith("leaf_") else f"array {key}"
                    raise ModelFileError(f"{path}: checkpoint {what} is missing or has the wrong shape/dtype")
            if f"leaf_{len(leaves):04d}" in archive:
                raise ModelFileError(f"{path}: checkpoint holds more arrays than this configuration expects")
            history_keys = [f"history_{k}" for k in (*HISTORY_FIELDS, "spectrum_generated")]
            for key in history_keys:
                if key not in archive:
                    raise ModelFileError(f"{path}: checkpoint lacks {key}")
            # every declared header first: a wrong shape or dtype is refused before anything is decompressed
            for key, (shape, dtype) in expected.items():
                archive.header(key, shape=shape, dtype=dtype)
            for key in history_keys:
                _check_history(path, archive.header(key), key, epoch)
            restored = [jnp.asarray(archive.read_array(f"leaf_{i:04d}", shape=shape, dtype=dtype))
                        for i, (shape, dtype) in enumerate(list(expected.values())[:len(leaves)])]
            start = GeneratorParams(*(jnp.asarray(archive.read_array(f"start_{k}", shape=expected[f"start_{k}"][0],
                                                                     dtype=expected[f"start_{k}"][1]))
                                      for k in GeneratorParams._fields))
            history = {key[len("history_"):]: list(archive.read_array(key)) for key in history_keys}
    except (ModelFileError, InvalidValueError):
        raise
    except ArchiveError as exc:
        raise ModelFileError(f"{path}: {_line(exc.describe('adversarial checkpoint'))}") from None
    except READ_FAILURES as exc:
        raise ModelFileError(f"{path}: cannot read the adversarial checkpoint ({_why(exc)})") from None
    return jax.tree_util.tree_unflatten(treedef, restored), history, epoch, start


def _archive(f, max_inflated_bytes: int = 0) -> NpzArchive:
    """The bounded reader over an open checkpoint file (deflated members may expand to ``max_inflated_bytes``)."""
    return NpzArchive(f, max_inflated_bytes=max_inflated_bytes + MAX_META_BYTES + HEADER_LIMIT,
                      max_members=MAX_CHECKPOINT_MEMBERS, noun="adversarial checkpoint")


def _read_meta(archive: NpzArchive) -> dict | None:
    """The ``meta`` member's JSON object (at most :data:`MAX_META_BYTES`), or None when it is
    missing, not JSON, nested too deep for the parser or not an object; other refusals raise."""
    if "meta" not in archive:
        return None
    text = archive.read_text("meta", max_bytes=MAX_META_BYTES)
    try:
        saved = json.loads(text)
    except (ValueError, RecursionError):               # JSONDecodeError is a ValueError
        return None
    return saved if isinstance(saved, dict) else None


def _spec(ref) -> tuple[tuple[int, ...], np.dtype]:
    """``(shape, dtype)`` of a template leaf."""
    return tuple(int(n) for n in np.shape(ref)), np.dtype(ref.dtype)


def _check_history(path: Path, header, key: str, epoch: int) -> None:
    """A history member holds ``epoch`` rows: ``(epoch,)`` per scalar field, ``(epoch, F)`` for the spectrum."""
    ok = header.shape == (epoch,) if key != "history_spectrum_generated" else \
        (len(header.shape) == 2 and header.shape[0] == epoch) or (epoch == 0 and header.shape == (0,))
    if not ok or header.dtype.kind not in "biuf":
        raise ModelFileError(f"{path}: checkpoint array {key} has shape {header.shape} and dtype {header.dtype}; "
                             f"{epoch} epochs imply {'(epochs, F)' if key.endswith('generated') else '(epochs,)'} "
                             "numeric")


def _float_dtype_name(name) -> bool:
    """Whether ``name`` is a short string NumPy reads as a floating-point dtype."""
    if not isinstance(name, str) or len(name) > 32:
        return False
    try:
        return np.dtype(name).kind == "f"
    except (TypeError, ValueError):
        return False


def _short(value) -> str:
    """``repr(value)`` cut to 200 characters (values from a file can be huge)."""
    text = repr(value)
    return text if len(text) <= 200 else text[:197] + "..."


def _line(text: str) -> str:
    """``text`` on one line, at most ~200 characters."""
    text = " ".join(str(text).split())
    return text if len(text) <= 200 else text[:197] + "..."


def _why(exc: BaseException) -> str:
    """``Type: message`` of a low-level exception, on one line."""
    return f"{type(exc).__name__}: {_line(exc)}" if _line(exc) else type(exc).__name__


def template_state(cfg: AdversarialConfig, gen: GeneratorParams, emission_dim: int, steps_per_epoch: int) -> State:
    """A :class:`~posehmm.learn.adversarial.state.State` with the structure, shapes and dtypes a run of
    ``cfg`` on ``emission_dim`` channels has (the discriminator's
    :attr:`~posehmm.learn.discriminator.Discriminator.template`); its values do not matter."""
    dtype = jnp.result_type(gen.prior_means)
    disc = get_discriminator(cfg.discriminator).template(emission_dim, cfg, dtype)
    return init(gen, disc, cfg=cfg, steps_per_epoch=steps_per_epoch)
