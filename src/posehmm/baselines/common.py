"""Shared plumbing of the baselines: input checks, fit records, seeds, save/load.

Every baseline stores its state as a dict of NumPy arrays plus a JSON-able config dict
(``to_arrays()`` / ``from_arrays()``); ``save``/``load`` put them in the project's model file
(:mod:`posehmm.models.io`: one ``.npz`` plus a JSON metadata record, no pickle) with ``kind``
``"crbm"``, ``"erd"`` or ``"gpdm"``.
"""

from __future__ import annotations

import contextlib
import time
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from .. import registry
from .._jit import accepted_options
from .._jit import jit as _jit
from .._random import as_key, host_rng
from .._validate import check_missing
from .._validate import check_sample_args as check_sample_args
from .._validate import check_sequences as _check_sequences
from ..errors import InvalidValueError, ModelFileError, ShapeError
from ..models.base import FitInfo, MotionModel, Samples

__all__ = [
    "FitInfo",
    "Baseline",
    "as_key",
    "check_sequences",
    "check_reconstruct_inputs",
    "check_sample_args",
    "float_dtype",
    "blas_single_thread",
    "jit",
    "xla_options",
    "host_rng",
    "choose_seed_windows",
    "pick_seed_windows",
]


def blas_single_thread():
    """Context limiting OpenBLAS/LAPACK to one thread (via ``threadpoolctl`` when installed).

    JAX's CPU Cholesky and triangular solves call SciPy's OpenBLAS. On a small, busy machine its
    worker threads spin against other processes and a 240x240 Cholesky measured 0.24 s with 2
    threads against 1 ms with 1 (2 cores, load 8). Without ``threadpoolctl`` this does nothing.

    With one thread every BLAS/LAPACK call also sums in the same order whatever the number of
    cores (a threaded OpenBLAS Cholesky of the GPDM's 320x320 kernel rounded differently with 2
    threads than with 1). ``threadpoolctl`` limits only the libraries loaded when the context is
    entered, and JAX loads SciPy's OpenBLAS lazily at its first linear-algebra call, so
    ``scipy.linalg`` is imported first.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - optional dependency
        return contextlib.nullcontext()
    import scipy.linalg  # noqa: F401 - loads the OpenBLAS that JAX's CPU LAPACK kernels call
    return threadpool_limits(limits=1, user_api="blas")


_FIXED_ORDER_XLA = {"xla_cpu_experimental_ynn_fusion_type": "", "xla_cpu_experimental_xnn_fusion_type": ""}
"""XLA CPU options of every baseline program: no YNNPACK / XNNPACK library fusions.

By default XLA:CPU hands reductions and many dots to YNNPACK, which splits a long reduction
across the intra-op thread pool (one thread per schedulable core) and picks its kernels by the
CPU at run time: the same program then sums in another order on a machine with another number
of cores (measured: ``jnp.sum(w, axis=0)`` of a 640x640 float64 array, and the GPDM's gradient,
differ between ``taskset -c 0`` and two cores). Without them, reductions are XLA's own loops (a
fixed order per output element) and dots Eigen's (a fixed order while the contraction is short;
see :func:`posehmm.baselines.gpdm._matmul` for long ones). Measured on 2 cores, no slower: a
TSBN training step 27 ms (31 with YNNPACK), an ERD step 26 ms (27), the GPDM objective and
gradient at N = 600 the same within noise (100-150 ms)."""


def xla_options() -> dict:
    """The entries of :data:`_FIXED_ORDER_XLA` that this jaxlib accepts (probed once, by compiling a
    one-op program; older jaxlibs lack the flags, and their programs have no such fusions)."""
    return accepted_options(_FIXED_ORDER_XLA)


def jit(fun=None, *, filter: bool = False, **jit_kwargs):
    """``jax.jit`` (``filter=True``: ``eqx.filter_jit``) for baseline programs: compiled with
    :func:`xla_options`, so that their sums run in an order that does not depend on the number of
    cores (:func:`posehmm._jit.jit` with these options instead of the HMM family's). Use as ``@jit``
    or ``@jit(static_argnames=...)``."""
    return _jit(fun, options=_FIXED_ORDER_XLA, filter=filter, **jit_kwargs)


def float_dtype(x) -> np.dtype:
    """The JAX float dtype that ``x`` maps to (float64 inputs stay float64 only under x64)."""
    a = np.asarray(x)
    if not np.issubdtype(a.dtype, np.floating):
        a = a.astype(np.float64)
    return jnp.zeros((), dtype=jax.dtypes.canonicalize_dtype(a.dtype)).dtype


def check_sequences(sequences, *, min_frames: int = 2, emission_dim: int | None = None,
                    name: str = "sequences") -> list[np.ndarray]:
    """:func:`posehmm._validate.check_sequences` for a baseline (a list, ``T_n >= min_frames``); float arrays."""
    seqs = _check_sequences(sequences, name=name, emission_dim=emission_dim, min_frames=min_frames,
                            allow_single=False)
    return [a if np.issubdtype(a.dtype, np.floating) else a.astype(np.float64) for a in seqs]


def check_reconstruct_inputs(x, observed, emission_dim: int) -> tuple[np.ndarray, np.ndarray]:
    """Validate ``x (T, D)`` (finite where observed) and ``observed (T, D)`` bool for ``reconstruct``
    (:func:`posehmm._validate.check_missing`, the one check every model kind uses)."""
    return check_missing("x", x, observed, emission_dim=emission_dim)


def choose_seed_windows(sequences: list[np.ndarray], length: int, max_windows: int,
                        rng: np.random.Generator) -> np.ndarray:
    """``(M, length, D)`` training windows for seeding free-running generation, drawn with ``rng``.

    Candidate windows start at every frame of every sequence long enough to hold them; at most
    ``max_windows`` are kept, chosen without replacement.
    """
    starts = [(i, s) for i, x in enumerate(sequences) for s in range(x.shape[0] - length + 1)]
    if not starts:
        raise InvalidValueError(f"no training sequence has the {length} frames a seed window needs")
    m = min(max_windows, len(starts))
    pick = rng.choice(len(starts), size=m, replace=False)
    return np.stack([sequences[starts[j][0]][starts[j][1]:starts[j][1] + length] for j in np.sort(pick)])


def pick_seed_windows(rng: np.random.Generator, num_windows: int, num_sequences: int) -> np.ndarray:
    """Indices of seed windows for ``num_sequences`` samples: all distinct while there are enough
    (a random permutation, repeated as needed)."""
    reps = -(-num_sequences // num_windows)
    return np.concatenate([rng.permutation(num_windows) for _ in range(reps)])[:num_sequences]


# --------------------------------------------------------------------------- model files


class Baseline(MotionModel):
    """The parts every baseline shares: fitted-state checks, sampling records, the model-file hooks.

    Subclasses set :attr:`method` (the registry name, also ``kind``), implement ``_config()``
    (constructor keyword arguments, JSON-able), ``_state_arrays()`` (fitted arrays),
    ``_set_state(arrays)`` and ``_sample_list(key, n, T)``. None has a likelihood comparable
    with the HMMs' (``has_likelihood = False``), so ``score`` raises.
    """

    method: ClassVar[str] = ""
    has_likelihood: ClassVar[bool] = False
    config: Any = None
    info: FitInfo | None = None
    preprocessing: dict | None = None  # JSON-ready description of the data pipeline, kept in the file

    def _use_config(self, config) -> None:
        """Keep the kind's validated config (:mod:`posehmm.configs.baselines`) and each field as an attribute."""
        self.config = config
        for name in type(config).__dataclass_fields__:
            setattr(self, name, getattr(config, name))

    def _config(self) -> dict[str, Any]:
        """The constructor arguments, JSON-ready (the config's fields)."""
        return self.config.to_dict()

    def _fit_info(self, losses, num_iterations: int, seconds: float, *, details: dict | None = None) -> FitInfo:
        """The :class:`~posehmm.models.base.FitInfo` of a baseline fit: ``objective`` the training
        loss per epoch / step (minimised), ``details`` the model's own notes."""
        return FitInfo(self.kind, np.asarray(losses), int(num_iterations), True, float(seconds), details or {})

    def _reconstruct_one(self, x: np.ndarray, observed: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def reconstruct(self, x, observed):
        """Impute the hidden entries (``observed`` False) of ``x (T, D)``; observed entries are kept.

        ``x`` and ``observed`` may also be lists of such arrays (then a list is returned). Hidden
        entries of ``x`` may hold anything, NaN included.
        """
        self._require_fitted("reconstruct")
        if isinstance(x, (list, tuple)):
            if not isinstance(observed, (list, tuple)) or len(observed) != len(x):
                raise ShapeError(f"observed must be a list of {len(x)} masks like x, got "
                                 f"{type(observed).__name__}")
            return [self.reconstruct(xi, oi) for xi, oi in zip(x, observed)]
        xa, obs = check_reconstruct_inputs(x, observed, self.emission_dim)
        out = self._reconstruct_one(np.where(obs, xa, 0.0), obs)
        return np.where(obs, xa, out)

    def sample(self, seed_or_key, num_sequences: int, num_timesteps: int, **options) -> Samples:
        """Generate ``num_sequences`` sequences of ``num_timesteps`` frames: :class:`~posehmm.models.base.Samples`
        with ``x (N, T, D)`` (no hidden states or per-sequence parameters). ``seed_or_key``: int or PRNG key."""
        return Samples(np.stack(self._sample_list(seed_or_key, num_sequences, num_timesteps, **options)), None, None)

    def _sample_list(self, seed_or_key, num_sequences: int, num_timesteps: int) -> list:  # pragma: no cover
        raise NotImplementedError

    def _state_arrays(self) -> dict[str, np.ndarray]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _set_state(self, arrays: dict[str, np.ndarray], state: dict[str, Any]) -> None:  # pragma: no cover
        raise NotImplementedError

    def _state_config(self) -> dict[str, Any]:
        return {}

    @property
    def is_fitted(self) -> bool:
        return getattr(self, "_fitted", False)

    def _require_fitted(self, what: str) -> None:
        if not self.is_fitted:
            raise InvalidValueError(f"{type(self).__name__}.{what} needs a fitted model; call fit() or load() first")

    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """``(arrays, config)``: the fitted state as NumPy arrays and a JSON-able config dict."""
        self._require_fitted("to_arrays")
        config = {"method": self.method, "class": type(self).__name__, "params": self._config(),
                  "state": self._state_config()}
        if self.info is not None:
            config["fit"] = {"seconds": float(self.info.seconds), "num_iters": int(self.info.num_iterations)}
            arrays = {**self._state_arrays(), "fit_loss": np.asarray(self.info.objective)}
        else:
            arrays = self._state_arrays()
        return {k: np.asarray(v) for k, v in arrays.items()}, config

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], config: dict[str, Any]):
        """Rebuild a fitted model from :meth:`to_arrays` output."""
        if config.get("method") != cls.method:
            raise ModelFileError(f"model config is for method {config.get('method')!r}, not {cls.method!r}")
        model = cls(**config["params"])
        arrays = dict(arrays)
        loss = arrays.pop("fit_loss", None)
        for name, a in arrays.items():
            if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
                raise ModelFileError(f"{cls.__name__} model array {name!r} has non-finite values")
        try:
            model._set_state(arrays, config.get("state", {}))
        except KeyError as exc:
            raise ModelFileError(f"{cls.__name__} model arrays lack {exc}") from None
        fit = config.get("fit")
        model.info = None if fit is None else model._fit_info(np.asarray(loss if loss is not None else []),
                                                              fit["num_iters"], fit["seconds"])
        model._fitted = True
        return model

    def to_file(self) -> tuple[dict, dict]:
        """:meth:`to_arrays` and the model-file metadata (see :mod:`posehmm.models.io`)."""
        arrays, config = self.to_arrays()
        first = next(iter(arrays.values()))
        return arrays, {"emission_dim": int(self.emission_dim), "dtype": str(first.dtype), "config": config,
                        "seed": int(getattr(self, "seed", 0)), "training": config.get("fit")}

    @classmethod
    def from_file(cls, path, arrays: dict, meta: dict):
        """Rebuild from a model file (the file's kind has picked the class)."""
        config = meta.get("config")
        if not isinstance(config, dict) or not isinstance(config.get("params"), dict):
            raise ModelFileError(f"{path}: metadata lacks the model config")
        try:
            return cls.from_arrays(arrays, config)
        except ModelFileError as exc:
            raise ModelFileError(f"{path}: {exc}") from None
        except InvalidValueError as exc:                  # a stored config value out of its bounds
            raise ModelFileError(f"{path}: stored config: {exc}") from None

    @classmethod
    def load(cls, path):
        """Read a model written by :meth:`save`; on :class:`Baseline` itself, the file picks the class.

        Raises:
            ModelFileError: not a baseline model file, another method's file, or inconsistent arrays.
        """
        from ..models.io import load, read_model_file

        kind, _, _ = read_model_file(path)
        cls_of_kind = registry.model_class(kind) if kind in registry.kinds() else None
        if cls_of_kind is None or not issubclass(cls_of_kind, Baseline):
            raise ModelFileError(f"{path}: model kind {kind!r} is not a baseline (expected one of "
                                 f"{', '.join(k for k in registry.kinds() if not registry.info(k).uses_states)})")
        if cls is not Baseline and kind != cls.method:
            raise ModelFileError(f"{path}: holds a {kind!r} model, not {cls.method!r}")
        return load(path)


def timer() -> float:
    return time.perf_counter()
