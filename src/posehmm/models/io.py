"""Model files: one ``.npz`` with the parameter arrays and a JSON metadata record; no pickle.

Layout (format version 1): the archive holds one array per parameter (names per kind below), any
``extra.<name>`` arrays a learner adds, and ``__metadata__``, a 0-d unicode array with a JSON
object::

    {"format": "posehmm.model", "format_version": 1, "posehmm_version": "...",
     "kind": "hhmm-m" | "hhmm-a" | "hmm", "num_states": Q, "emission_dim": D, "dtype": "float64",
     "arrays": [...], "config": {...}, "seed": 0, "preprocessing": {...} | null,
      "training": {...} | null, "data": {...} | null}

Kinds ``"hhmm-m"`` (maximum likelihood, Algorithm 1) and ``"hhmm-a"`` (adversarial) store the
same :class:`~posehmm.models.hyper.HHMMHyper` arrays (``initial_probs``, ``log_sigma``,
``concentration``, ``prior_means``, ``prior_log_scale``, optionally ``tied_means``) and load as
:class:`~posehmm.models.hhmm.HHMM`; ``"hmm"`` stores :class:`~posehmm.hmm.HMMParams` arrays and loads
as :class:`~posehmm.models.gaussian_hmm.GaussianHMM`. Writes are atomic (temporary file in the same
directory, then ``os.replace``). Reading an unknown format version, an unknown kind or a corrupt
or truncated file raises :class:`~posehmm.errors.ModelFileError` naming the file.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from .._files import default_file_mode
from .._version import __version__
from ..errors import ModelFileError

__all__ = ["FORMAT", "FORMAT_VERSION", "HHMM_KINDS", "save", "load", "write_model_file", "read_model_file"]

FORMAT = "posehmm.model"
FORMAT_VERSION = 1
HHMM_KINDS = ("hhmm-m", "hhmm-a")
_HYPER_ARRAYS = ("initial_probs", "log_sigma", "concentration", "prior_means", "prior_log_scale")
_HMM_ARRAYS = ("initial_probs", "transition_matrix", "means", "log_sigma")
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
    directory = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    os.chmod(tmp, default_file_mode())
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **payload)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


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


def _require(path, arrays: dict, names, q: int, d: int) -> None:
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


def _training_summary(info) -> dict | None:
    if info is None:
        return None
    return info.summary()


def save(model, path, *, preprocessing: dict | None = None) -> None:
    """Write a fitted :class:`~posehmm.models.hhmm.HHMM` or :class:`~posehmm.models.gaussian_hmm.GaussianHMM`.

    ``preprocessing`` (a JSON-ready dict, e.g. ``Pipeline.to_json()``) overrides ``model.preprocessing``.
    """
    from .gaussian_hmm import GaussianHMM
    from .hhmm import HHMM

    model._require_fitted()
    prep = model.preprocessing if preprocessing is None else preprocessing
    extra = {f"extra.{k}": np.asarray(v) for k, v in model.extra.items()}
    if isinstance(model, HHMM):
        arrays = {name: np.asarray(getattr(model.hyper, name)) for name in _HYPER_ARRAYS}
        if model.tied_means is not None:
            arrays["tied_means"] = np.asarray(model.tied_means)
        q, d = model.hyper.num_states, model.hyper.emission_dim
    elif isinstance(model, GaussianHMM):
        arrays = {name: np.asarray(getattr(model.params, name)) for name in _HMM_ARRAYS}
        q, d = model.params.num_states, model.params.emission_dim
    else:
        raise ModelFileError(f"cannot save a {type(model).__name__}")
    arrays.update(extra)
    meta = {"num_states": q, "emission_dim": d, "dtype": str(arrays["initial_probs"].dtype),
            "config": model.config.to_dict(), "seed": model.config.seed, "preprocessing": prep,
            "training": _training_summary(model.info), "data": getattr(model, "data_info", None)}
    write_model_file(path, model.kind, arrays, meta)


def load(path):
    """Read a model file written by :func:`save` (or by another learner in the same format).

    Returns:
        :class:`~posehmm.models.hhmm.HHMM` for kinds ``hhmm-m``/``hhmm-a``,
        :class:`~posehmm.models.gaussian_hmm.GaussianHMM` for ``hmm``, and the
        :mod:`posehmm.baselines` class for ``crbm``/``erd``/``gpdm``.

    Raises:
        ModelFileError: corrupt file, unknown format version or kind, or inconsistent arrays.
    """
    kind, arrays, meta = read_model_file(path)
    from ..baselines import METHODS as BASELINES

    if kind in BASELINES:  # CRBM / ERD / GPDM files share this format
        model = BASELINES[kind].load(path)
    else:
        model = _build(path, kind, arrays, meta)
    data = meta.get("data")
    model.data_info = data if isinstance(data, dict) else None
    return model


def _build(path, kind: str, arrays: dict, meta: dict):
    import jax.numpy as jnp

    from ..errors import PosehmmError
    from ..hmm.params import HMMParams
    from ..learn.empirical_bayes import EBConfig
    from .gaussian_hmm import GaussianHMM, HMMConfig
    from .hhmm import HHMM, FitInfo
    from .hyper import HHMMHyper

    try:
        q, d = int(meta["num_states"]), int(meta["emission_dim"])
    except (KeyError, TypeError, ValueError):
        raise ModelFileError(f"{path}: metadata lacks num_states/emission_dim") from None
    extra = {k[len("extra."):]: v for k, v in arrays.items() if k.startswith("extra.")}
    training = meta.get("training")
    info = None
    if isinstance(training, dict):
        info = FitInfo(str(training.get("method", kind)), np.asarray(training.get("objective_trace", []), np.float64),
                       int(training.get("iterations", 0)), bool(training.get("converged", False)),
                       float(training.get("seconds", 0.0)), None)
    config = meta.get("config") or {}
    if not isinstance(config, dict):
        raise ModelFileError(f"{path}: config must be a JSON object")
    try:
        if kind in HHMM_KINDS:
            known = set(EBConfig.__dataclass_fields__)
            cfg = {k: v for k, v in config.items() if k in known}
            tied = "tied_means" in arrays
            cfg["tie_means"] = tied
            _require(path, arrays, _HYPER_ARRAYS + (("tied_means",) if tied else ()), q, d)
            hyper = HHMMHyper(*(jnp.asarray(arrays[name]) for name in _HYPER_ARRAYS))
            return HHMM.from_hyper(hyper, kind=kind, tied_means=arrays.get("tied_means"), info=info,
                                   preprocessing=meta.get("preprocessing"), extra=extra, **cfg)
        if kind == "hmm":
            known = set(HMMConfig.__dataclass_fields__)
            cfg = {k: v for k, v in config.items() if k in known}
            _require(path, arrays, _HMM_ARRAYS, q, d)
            params = HMMParams(*(jnp.asarray(arrays[name]) for name in _HMM_ARRAYS))
            return GaussianHMM.from_params(params, info=info, preprocessing=meta.get("preprocessing"), extra=extra, **cfg)
    except ModelFileError:
        raise
    except (PosehmmError, TypeError) as exc:
        raise ModelFileError(f"{path}: invalid model ({exc})") from None
    raise ModelFileError(f"{path}: unknown model kind {kind!r} (known: {', '.join(HHMM_KINDS + ('hmm', 'crbm', 'erd', 'gpdm'))})")
