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
same directory, then ``os.replace``); members are stored uncompressed (``np.savez``), and every
array is numeric (bool/int/uint/float) and little-endian.

Model files are untrusted input. :func:`read_model_file` opens the zip itself
(:class:`~posehmm._npz.NpzArchive`, never ``np.load`` over everything, never unpickling)
and reads within these caps, checking each member's ``.npy`` header *before* decompressing it
(every member's header is parsed first, at most 10 kB each, and a member holding Python objects
refuses the file):

* :data:`MAX_METADATA_BYTES` (16 MiB) for the decompressed metadata member, read first, and
  :data:`MAX_JSON_DEPTH` (64) for its JSON nesting, checked by a bracket scan before parsing (the
  files posehmm writes are a few levels deep and a few kB, plus the preprocessing pipeline's
  per-channel lists);
* only the members the kind uses are read: for the HMM family its named arrays, whose declared
  shapes must be ``(Q,)``, ``(Q, Q)`` or ``(Q, D)`` with ``1 <= Q <= MAX_STATES`` (1000, the
  configs' bound) and ``1 <= D <= MAX_EMISSION_DIM`` (100 000, the configs' cap on units and 500
  times the channels of any mocap skeleton), plus the ``extra.*`` arrays; for other kinds every
  array member;
* array dtypes are numeric and not big-endian; object, structured and string dtypes are refused;
* stored (uncompressed) members must physically lie in the file: their sizes in the zip directory
  may not add up to more than the file's size. This is the bound on what ``posehmm fit`` writes, so
  no legitimate file is refused whatever its size: a fixed cap could not be, since the baselines'
  configs allow layers of up to 100 000 units (one ERD LSTM layer of that width is about 640 GB
  of float64 weights);
* deflated members (a file re-saved with ``np.savez_compressed``; posehmm never writes them) may
  declare at most :data:`MAX_INFLATED_BYTES` (1 GiB) in total, checked before anything is
  decompressed. That holds any HMM-family model up to ``Q * D = 2.5e7`` (an HHMM with tied means
  is ``40 Q D + 8 Q^2`` bytes: Q = 1000 with D = 25 000); a larger compressed file must be re-saved
  uncompressed (``np.savez``). Other compression methods (bzip2, LZMA: they expand a whole read
  request at once) and encrypted members are refused;
* every member is decompressed against a byte counter and refused if it yields more (or fewer)
  bytes than its header declares; at most :data:`MAX_MEMBERS` (10 000) zip entries.

So reading a file takes at most about its own size plus 1 GiB of memory (plus the parsed metadata,
a few times its 16 MiB at worst). A kind's ``from_file`` then sees only arrays that passed these
checks; :func:`load` reports anything it raises on hostile values (``MemoryError`` and
``RecursionError`` included) as a :class:`~posehmm.errors.ModelFileError`. Reading an unknown
format version, an unknown kind, a file over a cap or a corrupt, truncated or non-zip file raises
:class:`~posehmm.errors.ModelFileError` with one line naming the file; a missing file raises
:class:`OSError`.
"""

from __future__ import annotations

import json
import re
import struct
import zipfile
import zlib
from pathlib import Path

import numpy as np

from .. import registry
from .._files import atomic_write
from .._version import __version__
from ..configs.hmm import MAX_STATES
from ..errors import InvalidValueError, ModelFileError, PosehmmError
from .._npz import NUMERIC_KINDS, ArchiveError, NpzArchive

__all__ = ["FORMAT", "FORMAT_VERSION", "HYPER_ARRAYS", "HMM_ARRAYS", "MAX_METADATA_BYTES", "MAX_JSON_DEPTH",
           "MAX_EMISSION_DIM", "MAX_INFLATED_BYTES", "MAX_MEMBERS", "save", "load", "write_model_file",
           "read_model_file", "json_depth"]

FORMAT = "posehmm.model"
FORMAT_VERSION = 1
HYPER_ARRAYS = ("initial_probs", "log_sigma", "concentration", "prior_means", "prior_log_scale")
HMM_ARRAYS = ("initial_probs", "transition_matrix", "means", "log_sigma")
TRAJECTORY_ARRAYS = ("trajectory_scale", "trajectory_gv")
"""Per-channel ``(D,)`` arrays of a model with dynamic features (:mod:`posehmm.models.trajectory_scale`)."""
MAX_METADATA_BYTES = 16 << 20
"""Most decompressed bytes of the ``__metadata__`` member (a 0-d UTF-32 array: 4 bytes a character)."""
MAX_JSON_DEPTH = 64
"""Deepest nesting of ``[``/``{`` the metadata JSON may have."""
OFFSET_VAR_RANGE = (1e-12, 1e12)
"""Bounds of the eigenvalues of a subject level's ``offset_cov`` (fitting floors them at ``min_offset_variance``)."""
TRANSFORM_PRIOR_LIMITS = (1e12, 50.0, 25.0)
"""Largest size of a ``transform_prior``'s means and their variances, of its log scales, and of their
variances (a draw's scale then stays far from overflow)."""
MAX_EMISSION_DIM = 100_000
"""Largest ``emission_dim`` (``D``) an HMM-family file may declare."""
MAX_INFLATED_BYTES = 1 << 30
"""Most bytes all deflated members together may declare (stored members are bounded by the file size)."""
MAX_MEMBERS = 10_000
"""Most entries a model file's zip directory may list."""
_META_KEY = "__metadata__"
_PEOPLE_ARRAYS = ("offset_cov", "transform_prior")
_KIND_ARRAYS = {"hhmm-m": HYPER_ARRAYS + ("tied_means",) + _PEOPLE_ARRAYS + TRAJECTORY_ARRAYS,
                "hhmm-a": HYPER_ARRAYS + ("tied_means",) + _PEOPLE_ARRAYS + TRAJECTORY_ARRAYS,
                "hmm": HMM_ARRAYS + _PEOPLE_ARRAYS + TRAJECTORY_ARRAYS}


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
        if a.dtype.kind not in NUMERIC_KINDS or a.dtype.fields is not None:
            raise ModelFileError(f"array {name!r} has dtype {a.dtype}; model files hold numeric "
                                 "(bool/int/uint/float) arrays only")
        if a.dtype.byteorder == ">" or (a.dtype.byteorder == "=" and not np.little_endian):
            payload[name] = a.astype(a.dtype.newbyteorder("<"))     # the same values, little-endian
    payload[_META_KEY] = np.array(text)
    atomic_write(path, lambda f: np.savez(f, **payload))


def _line(exc: BaseException) -> str:
    """The message of ``exc`` on one line, at most ~200 characters."""
    text = " ".join(str(exc).split())
    return text if len(text) <= 200 else text[:197] + "..."


def _why(exc: BaseException) -> str:
    """``Type: message`` of a low-level exception, on one line (see :func:`_line`)."""
    return f"{type(exc).__name__}: {_line(exc)}" if _line(exc) else type(exc).__name__


# What the zip / .npy / JSON layers raise on a hostile or damaged file (after the file was opened).
_FAILURES = (zipfile.BadZipFile, zlib.error, EOFError, ValueError, KeyError, IndexError, struct.error,
             NotImplementedError, RuntimeError, OverflowError, MemoryError, RecursionError, OSError)


def read_model_file(path) -> tuple[str, dict, dict]:
    """Low-level reader: ``(kind, arrays, metadata)``, with the format fields checked.

    The archive is read within the caps of the module docstring: every member's header (a member
    holding Python objects refuses the file), the metadata record, then only the arrays the kind
    uses (for ``"hmm"``, ``"hhmm-m"``, ``"hhmm-a"``: their named arrays, with the shapes that
    ``num_states``/``emission_dim`` imply; other kinds: every ``.npy`` member) and the
    ``extra.*`` arrays, each checked from its ``.npy`` header before it is decompressed.
    ``arrays`` maps member names (``"initial_probs"``, ``"extra.d_loss"``, ...) to new arrays
    (``Q``/``D`` shaped as in :func:`require_arrays`; dtypes as stored).

    Raises:
        ModelFileError: not a posehmm model file, corrupt/truncated, over a cap, or an unknown
            format version (one line, naming the file).
        OSError: the file cannot be opened (e.g. missing).
    """
    path = Path(path)
    with open(path, "rb") as f:  # missing/unreadable -> OSError with the file name
        try:
            with NpzArchive(f, max_inflated_bytes=MAX_INFLATED_BYTES, max_members=MAX_MEMBERS) as archive:
                archive.refuse_objects()                  # headers only: a pickle anywhere is refused
                if _META_KEY not in archive:
                    raise ModelFileError(f"{path}: not a posehmm model file (no {_META_KEY} record)")
                meta = _parse_metadata(path, archive.read_text(_META_KEY, max_bytes=MAX_METADATA_BYTES))
                kind = meta["kind"]
                arrays = _read_arrays(path, archive, kind, meta)
        except ModelFileError:
            raise
        except ArchiveError as exc:
            raise ModelFileError(f"{path}: {exc}") from None
        except _FAILURES as exc:
            raise ModelFileError(f"{path}: corrupt or truncated model file ({_why(exc)})") from None
    return kind, arrays, meta


# A JSON string, possibly unterminated (then it runs to the end: such text is invalid JSON anyway);
# possessive quantifiers keep the match linear in the text's length.
_JSON_STRING = re.compile(r'"[^"\\]*+(?:\\.[^"\\]*+)*+"?', re.S)
_NOT_BRACKETS = re.compile(r"[^\[\]{}]+")


def json_depth(text: str) -> int:
    """Deepest ``[``/``{`` nesting of JSON ``text``, counted without recursion (strings skipped).

    Exact for valid JSON; for invalid text it is at least the depth a parser reaches before it fails.
    """
    brackets = _NOT_BRACKETS.sub("", _JSON_STRING.sub("", text))
    if not brackets:
        return 0
    codes = np.frombuffer(brackets.encode("ascii"), np.uint8)
    steps = np.where((codes == ord("[")) | (codes == ord("{")), 1, -1).astype(np.int32)
    return int(np.cumsum(steps, dtype=np.int64).max(initial=0))


def _parse_metadata(path: Path, text: str) -> dict:
    """The metadata record's JSON object, with its nesting and format fields checked."""
    depth = json_depth(text)
    if depth > MAX_JSON_DEPTH:
        raise ModelFileError(f"{path}: corrupt metadata record (JSON nested {depth} deep; a model file's "
                             f"metadata is at most {MAX_JSON_DEPTH} deep)")
    try:
        meta = json.loads(text)
    except (ValueError, RecursionError) as exc:       # JSONDecodeError is a ValueError
        raise ModelFileError(f"{path}: corrupt metadata record ({_why(exc)})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else None
        raise ModelFileError(f"{path}: not a posehmm model file (format {_short(found)}, expected {FORMAT!r})")
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        newer = isinstance(version, int) and version > FORMAT_VERSION
        hint = " (written by a newer posehmm; upgrade to read it)" if newer else ""
        raise ModelFileError(f"{path}: unknown model format version {_short(version)}; this posehmm "
                             f"{__version__} reads version {FORMAT_VERSION}{hint}")
    if not isinstance(meta.get("kind"), str):
        raise ModelFileError(f"{path}: metadata has no model kind")
    return meta


def _short(value) -> str:
    """``repr(value)`` cut to 60 characters (values from a file can be huge)."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _read_arrays(path: Path, archive: NpzArchive, kind: str, meta: dict) -> dict:
    """The members kind ``kind`` uses plus the ``extra.*`` members, read within the caps."""
    names = _KIND_ARRAYS.get(kind)
    if names is None:                                   # baselines and other kinds: every array
        keys, shapes = [k for k in archive.keys() if k != _META_KEY], {}
    else:                                               # the HMM family: known names and shapes
        q, d = _dims(path, meta)
        shapes = _family_shapes(q, d)
        if "offset_cov" in archive or "transform_prior" in archive:
            s = d // _file_windows(path, meta)
            shapes["offset_cov"], shapes["transform_prior"] = (s, s), (4, s)
        keys = [k for k in names if k in archive] + [k for k in archive.keys() if k.startswith("extra.")]
    return {key: archive.read_array(key, shape=shapes.get(key)) for key in keys}


def _file_windows(path, meta: dict) -> int:
    """``deltas + 1`` of an HMM-family file's config (1 when absent), checked to be 1, 2 or 3."""
    config = meta.get("config") or {}
    deltas = config.get("deltas", 0) if isinstance(config, dict) else 0
    if isinstance(deltas, bool) or not isinstance(deltas, int) or not 0 <= deltas <= 2:
        raise ModelFileError(f"{path}: config deltas must be 0, 1 or 2, got {_short(deltas)}")
    return deltas + 1


def offset_cov_of(path, arrays: dict, s: int) -> np.ndarray:
    """The subject level's ``(S, S)`` prior covariance of a model file, checked: present, floating
    point, finite, symmetric and positive definite."""
    a = arrays.get("offset_cov")
    if a is None:
        raise ModelFileError(f"{path}: missing array 'offset_cov' (the config has subject_offset)")
    if a.shape != (s, s):
        raise ModelFileError(f"{path}: array 'offset_cov' has shape {a.shape}, expected {(s, s)}")
    a = np.asarray(a, np.float64) if a.dtype.kind == "f" else None
    if a is None or not np.all(np.isfinite(a)) or not np.allclose(a, a.T, rtol=1e-10, atol=0.0):
        raise ModelFileError(f"{path}: array 'offset_cov' must be a finite symmetric floating-point matrix")
    w = np.linalg.eigvalsh(a)
    if not (w[0] >= OFFSET_VAR_RANGE[0] and w[-1] <= OFFSET_VAR_RANGE[1]):
        raise ModelFileError(f"{path}: array 'offset_cov' must be positive definite with eigenvalues in "
                             f"[{OFFSET_VAR_RANGE[0]:g}, {OFFSET_VAR_RANGE[1]:g}], got {w[0]:.3g} .. {w[-1]:.3g}")
    return a


def transform_prior_of(path, arrays: dict, config, s: int):
    """The :class:`~posehmm.transform.TransformPrior` of a model file (None when absent: a file written
    before it existed, or a model without ``centre``), checked: ``(4, S)`` finite floating point with
    non-negative variances, only with ``centre``."""
    from ..transform import TransformPrior

    a = arrays.get("transform_prior")
    if a is None:
        return None
    if not config.centre:
        raise ModelFileError(f"{path}: array 'transform_prior' is only for models with centre")
    if a.shape != (4, s):
        raise ModelFileError(f"{path}: array 'transform_prior' has shape {a.shape}, expected {(4, s)}")
    if a.dtype.kind != "f" or not np.all(np.isfinite(a)) or np.any(a[1] < 0) or np.any(a[3] < 0):
        raise ModelFileError(f"{path}: array 'transform_prior' must be finite floating point with variances >= 0")
    lim = TRANSFORM_PRIOR_LIMITS
    if (np.any(np.abs(a[0]) > lim[0]) or np.any(a[1] > lim[0]) or np.any(np.abs(a[2]) > lim[1])
            or np.any(a[3] > lim[2])):
        raise ModelFileError(f"{path}: array 'transform_prior' is out of range (means and their variances up to "
                             f"{lim[0]:g}, log scales up to {lim[1]:g} in size, their variances up to {lim[2]:g})")
    return TransformPrior.from_array(a)


def _family_shapes(q: int, d: int) -> dict[str, tuple[int, ...]]:
    """The shape of every HMM-family array for ``Q = q`` states and ``D = d`` channels."""
    return {"initial_probs": (q,), "transition_matrix": (q, q), "concentration": (q, q), "means": (q, d),
            "log_sigma": (q, d), "prior_means": (q, d), "prior_log_scale": (q, d), "tied_means": (q, d)}


def _dims(path, meta: dict) -> tuple[int, int]:
    """``(Q, D)``: the metadata's ``num_states`` in ``[1, MAX_STATES]`` and ``emission_dim`` in
    ``[1, MAX_EMISSION_DIM]`` (JSON integers)."""
    if "num_states" not in meta or "emission_dim" not in meta:
        raise ModelFileError(f"{path}: metadata lacks num_states/emission_dim")
    out = []
    for name, high in (("num_states", MAX_STATES), ("emission_dim", MAX_EMISSION_DIM)):
        v = meta[name]
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= high:
            raise ModelFileError(f"{path}: metadata {name} must be an integer in [1, {high}], got {_short(v)}")
        out.append(v)
    return out[0], out[1]


def require_arrays(path, arrays: dict, names, q: int, d: int) -> None:
    """Check that ``arrays`` holds ``names`` with the HMM family's shapes for ``Q = q``, ``D = d``, finite."""
    shapes = _family_shapes(q, d)
    for name in names:
        if name not in arrays:
            raise ModelFileError(f"{path}: missing array {name!r}")
        a = arrays[name]
        if a.shape != shapes[name]:
            raise ModelFileError(f"{path}: array {name!r} has shape {a.shape}, expected {shapes[name]}")
        if a.dtype.kind != "f" or not np.all(np.isfinite(a)):
            raise ModelFileError(f"{path}: array {name!r} must be finite floating point")


def trajectory_arrays_of(path, arrays: dict, config) -> dict:
    """``{"trajectory_scale": (D,), "trajectory_gv": (D,) or None}`` of a model with dynamic features
    (both None without deltas; a scale of ones and no global variance for a file written before they
    existed), checked: floating point, one per static channel, within their bounds
    (:mod:`posehmm.models.trajectory_scale`)."""
    from .trajectory_scale import GV_MAX, SCALE_RANGE

    deltas = int(config.get("deltas", 0) or 0)
    if not deltas:
        for name in TRAJECTORY_ARRAYS:
            if name in arrays:
                raise ModelFileError(f"{path}: array {name!r} is only for models with deltas")
        return dict.fromkeys(TRAJECTORY_ARRAYS)
    k = deltas + 1
    d = arrays["log_sigma"].shape[1]
    if d % k:
        raise ModelFileError(f"{path}: {d} features are not a multiple of the {k} windows of deltas={deltas}")
    out = {"trajectory_scale": np.ones(d // k), "trajectory_gv": None}
    for name, (low, high) in (("trajectory_scale", SCALE_RANGE), ("trajectory_gv", (0.0, GV_MAX))):
        a = arrays.get(name)
        if a is None:
            continue
        if a.shape != (d // k,):
            raise ModelFileError(f"{path}: array {name!r} has shape {a.shape}, expected {(d // k,)}")
        if a.dtype.kind != "f" or not np.all((a >= low) & (a <= high)):
            raise ModelFileError(f"{path}: array {name!r} must be floating point in [{low:g}, {high:g}]")
        out[name] = np.asarray(a, np.float64)
    return out


def file_config(path, meta: dict, config_class) -> tuple[int, int, dict]:
    """``(Q, D, config)`` of an HMM-family file: the stored config restricted to ``config_class``'s fields."""
    q, d = _dims(path, meta)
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
        ModelFileError: corrupt file, over a cap of the module docstring, unknown format version or
            kind, or inconsistent arrays or config values (also when they make the kind's
            ``from_file`` run out of memory or recursion).
        OSError: the file cannot be opened (e.g. missing).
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
    except (PosehmmError, TypeError, ValueError, KeyError, IndexError, OverflowError, MemoryError,
            RecursionError) as exc:                     # hostile values reaching a kind's constructor
        detail = _line(exc) if isinstance(exc, (PosehmmError, TypeError, ValueError)) else _why(exc)
        raise ModelFileError(f"{path}: invalid model ({detail})") from None
    prep = meta.get("preprocessing")
    model.preprocessing = prep if isinstance(prep, dict) else None
    if extra:
        model.extra = extra
    data = meta.get("data")
    model.data_info = data if isinstance(data, dict) else None
    return model
