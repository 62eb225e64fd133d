"""Model files: one ``.npz`` with the parameter arrays and a JSON metadata record; no pickle.

Layout (format version 1): the archive holds one array per parameter (names per kind below), any
``extra.<name>`` arrays a learner adds, and ``__metadata__``, a 0-d unicode array with a JSON
object::

    {"format": "posehmm.model", "format_version": 1, "posehmm_version": "...",
     "kind": "hhmm-m" | "hhmm-a" | "hmm" | "crbm" | ..., "num_states": Q, "emission_dim": D,
     "dtype": "float64", "arrays": [...], "config": {...}, "seed": 0, "preprocessing": {...} | null,
      "training": {...} | null, "data": {...} | null}

The file's ``kind`` picks the class through :mod:`posehmm.registry`; each kind owns its arrays
through the :class:`~posehmm.models.base.MotionModel` hooks ``to_file``/``from_file``. Kinds
``"hhmm-m"`` and ``"hhmm-a"`` store the :class:`~posehmm.params.HHMMHyper` arrays
(:data:`HYPER_ARRAYS`, optionally ``tied_means``); ``"hmm"`` stores :class:`~posehmm.params.HMMParams`
arrays (:data:`HMM_ARRAYS`); the baselines store their own. Writes are atomic (temporary file in the
same directory, then ``os.replace``). Reading an unknown format version, an unknown kind or a
corrupt or truncated file raises :class:`~posehmm.errors.ModelFileError` naming the file.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from .. import registry
from .._files import atomic_write
from .._version import __version__
from ..errors import InvalidValueError, ModelFileError, PosehmmError

__all__ = ["FORMAT", "FORMAT_VERSION", "HYPER_ARRAYS", "HMM_ARRAYS", "save", "load", "write_model_file",
           "read_model_file"]

FORMAT = "posehmm.model"
FORMAT_VERSION = 1
HYPER_ARRAYS = ("initial_probs", "log_sigma", "concentration", "prior_means", "prior_log_scale")
HMM_ARRAYS = ("initial_probs", "transition_matrix", "means", "log_sigma")
_META_KEY = "__metadata__"


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def write_model_file(path, kind: str, arrays: dict, metadata: dict) -> None:
    """Low-level atomic writer: ``arrays`` (name -> array) plus a JSON ``metadata`` dict.

    The format fields (``format``, ``format_version``, ``posehmm_version``, ``kind``, ``arrays``)
    are filled in here. The exact ``path`` is used (no suffix is appended).
    """
    path = Path(path)
    meta = dict(metadata)
    meta.update(format=FORMAT, format_version=FORMAT_VERSION, posehmm_version=__version__, kind=str(kind),
                arrays=sorted(arrays))
    try:
        text = json.dumps(meta, default=_json_default, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f"model metadata for {path} is not JSON serialisable: {exc}") from None
    payload = {name: np.asarray(a) for name, a in arrays.items()}
    for name, a in payload.items():
        if a.dtype == object:
            raise ModelFileError(f"array {name!r} has dtype object; model files hold numeric arrays only")
    payload[_META_KEY] = np.array(text)
    atomic_write(path, lambda f: np.savez(f, **payload))


def read_model_file(path) -> tuple[str, dict, dict]:
    """Low-level reader: ``(kind, arrays, metadata)``, with the format fields checked.

    Raises:
        ModelFileError: not a posehmm model file, corrupt/truncated, or an unknown format version.
        OSError: the file cannot be opened (e.g. missing).
    """
    path = Path(path)
    with open(path, "rb") as f:  # missing/unreadable -> OSError with the file name
        try:
            with np.load(f, allow_pickle=False) as z:
                names = list(z.files)
                if _META_KEY not in names:
                    raise ModelFileError(f"{path}: not a posehmm model file (no {_META_KEY} record)")
                arrays = {name: z[name] for name in names}
        except ModelFileError:
            raise
        except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError, AttributeError) as exc:
            why = ("it holds Python objects, which posehmm never writes and does not unpickle"
                   if "pickle" in str(exc) else f"{type(exc).__name__}: {exc}")
            raise ModelFileError(f"{path}: corrupt or truncated model file ({why})") from None
    for name, a in arrays.items():
        if not isinstance(a, np.ndarray):
            raise ModelFileError(f"{path}: corrupt model file (member {name!r} is not an array)")
    record = arrays.pop(_META_KEY)
    if record.shape != () or record.dtype.kind != "U":
        raise ModelFileError(f"{path}: corrupt metadata record (expected a JSON string)")
    text = str(record[()])
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"{path}: corrupt metadata record ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ModelFileError(f"{path}: not a posehmm model file (format {meta.get('format') if isinstance(meta, dict) else None!r}, "
                             f"expected {FORMAT!r})")
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        newer = isinstance(version, int) and version > FORMAT_VERSION
        hint = " (written by a newer posehmm; upgrade to read it)" if newer else ""
        raise ModelFileError(f"{path}: unknown model format version {version!r}; this posehmm "
                             f"{__version__} reads version {FORMAT_VERSION}{hint}")
    kind = meta.get("kind")
    if not isinstance(kind, str):
        raise ModelFileError(f"{path}: metadata has no model kind")
    return kind, arrays, meta


def require_arrays(path, arrays: dict, names, q: int, d: int) -> None:
    """Check that ``arrays`` holds ``names`` with the HMM family's shapes for ``Q = q``, ``D = d``, finite."""
    shapes = {"initial_probs": (q,), "transition_matrix": (q, q), "concentration": (q, q), "means": (q, d),
              "log_sigma": (q, d), "prior_means": (q, d), "prior_log_scale": (q, d), "tied_means": (q, d)}
    for name in names:
        if name not in arrays:
            raise ModelFileError(f"{path}: missing array {name!r}")
        a = arrays[name]
        if a.shape != shapes[name]:
            raise ModelFileError(f"{path}: array {name!r} has shape {a.shape}, expected {shapes[name]}")
        if a.dtype.kind != "f" or not np.all(np.isfinite(a)):
            raise ModelFileError(f"{path}: array {name!r} must be finite floating point")


def file_config(path, meta: dict, config_class) -> tuple[int, int, dict]:
    """``(Q, D, config)`` of an HMM-family file: the stored config restricted to ``config_class``'s fields."""
    try:
        q, d = int(meta["num_states"]), int(meta["emission_dim"])
    except (KeyError, TypeError, ValueError):
        raise ModelFileError(f"{path}: metadata lacks num_states/emission_dim") from None
    config = meta.get("config") or {}
    if not isinstance(config, dict):
        raise ModelFileError(f"{path}: config must be a JSON object")
    from ..configs.fields import check_values

    known = set(config_class.__dataclass_fields__)
    try:
        return q, d, check_values(config_class, {k: v for k, v in config.items() if k in known})
    except InvalidValueError as exc:
        raise ModelFileError(f"{path}: stored config: {exc}") from None


def file_fit_info(meta: dict):
    """The :class:`~posehmm.models.base.FitInfo` stored in a file's ``training`` record (or None)."""
    from .base import FitInfo

    training = meta.get("training")
    if not isinstance(training, dict):
        return None
    return FitInfo(str(training.get("method", meta.get("kind"))),
                   np.asarray(training.get("objective_trace", []), np.float64), int(training.get("iterations", 0)),
                   bool(training.get("converged", False)), float(training.get("seconds", 0.0)), None)


def save(model, path, *, preprocessing: dict | None = None) -> None:
    """Write a fitted model of any registered kind (its ``to_file`` arrays and metadata).

    ``preprocessing`` (a JSON-ready dict, e.g. ``Pipeline.to_dict()``) overrides ``model.preprocessing``.
    """
    if not getattr(model, "is_fitted", False):
        raise InvalidValueError(f"this {type(model).__name__} is not fitted yet; call fit() or load() first")
    arrays, meta = model.to_file()
    arrays = {**arrays, **{f"extra.{k}": np.asarray(v) for k, v in getattr(model, "extra", {}).items()}}
    first = np.asarray(arrays.get("initial_probs", next(iter(arrays.values()))))
    info = getattr(model, "info", None)
    meta = {"dtype": str(first.dtype), "training": None if info is None else info.summary(), **meta,
            "preprocessing": model.preprocessing if preprocessing is None else preprocessing,
            "data": getattr(model, "data_info", None)}
    write_model_file(path, model.kind, arrays, meta)


def load(path):
    """Read a model file of any registered kind (:mod:`posehmm.registry` maps the file's kind to its class).

    Raises:
        ModelFileError: corrupt file, unknown format version or kind, or inconsistent arrays.
    """
    kind, arrays, meta = read_model_file(path)
    if kind not in registry.kinds():       # files store canonical kinds; aliases are for people
        raise ModelFileError(f"{path}: unknown model kind {kind!r} (known: {', '.join(registry.kinds())})")
    cls = registry.model_class(kind)
    extra = {k[len("extra."):]: v for k, v in arrays.items() if k.startswith("extra.")}
    arrays = {k: v for k, v in arrays.items() if not k.startswith("extra.")}
    try:
        model = cls.from_file(path, arrays, meta)
    except ModelFileError:
        raise
    except (PosehmmError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{path}: invalid model ({exc})") from None
    prep = meta.get("preprocessing")
    model.preprocessing = prep if isinstance(prep, dict) else None
    if extra:
        model.extra = extra
    data = meta.get("data")
    model.data_info = data if isinstance(data, dict) else None
    return model
