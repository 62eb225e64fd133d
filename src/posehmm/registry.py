"""Model kinds: one table from a kind's name to everything about it, shared by the CLI, ``reproduce``
and model files.

A kind is the name a model file stores (``"hhmm-m"``) and the name ``posehmm fit --method`` and
``posehmm reproduce --methods`` take. Its entry (:class:`KindInfo`) says all a caller needs to know
about it: the class, the constructor argument that sizes it, its preferred dtype, and its
configuration dataclasses (:mod:`posehmm.configs`), whose fields carry their bounds and the flags
``posehmm fit`` builds from them. The table sits at the bottom of the package and imports no
model: built-in kinds are declared here by dotted paths, imported on first use (the configs are
JAX-free, so ``--help`` and flag checks stay fast); the class itself registers with
:func:`register_kind` when its module is imported, and a third-party model kind does the same
(then imports its module before use).

Examples:
    >>> from posehmm import registry
    >>> registry.canonical("ml")
    'hhmm-m'
    >>> registry.info("hhmm-a").label
    'HHMM-A'
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field

from .errors import InvalidValueError

__all__ = ["KindInfo", "declare", "register_kind", "canonical", "kinds", "info", "model_class", "config_classes",
           "takes", "check_options", "create", "spellings"]


@dataclass(frozen=True)
class KindInfo:
    """One model kind.

    Attributes:
        name: the canonical name (stored in model files).
        target: ``"module:Class"`` of the class, imported on first use.
        label: the name tables and plots print (``"HHMM-M"``).
        aliases: other accepted spellings (``"ml"``).
        size: the constructor argument that sizes the model (``"num_states"`` for the HMM family,
            set by ``--states``; ``"num_hidden"`` or ``"latent_dim"`` for a baseline, set by ``--size``).
        dtype: the float dtype the experiments train it in (``"float64"``, or ``"float32"`` for the
            neural-network baselines): ``reproduce`` and ``loso`` cast their windows to it;
            ``posehmm fit`` trains every kind on float64 data.
        configs: ``"module:Class"`` of each configuration dataclass whose fields the constructor
            takes (:mod:`posehmm.configs`; JAX-free).
        checkpoints: the kind writes a per-epoch checkpoint (``fit --resume``) and a training log
            (``fit --log-dir``).
        starts_from: the kind whose fitted model a fit of this one starts from (``fit(..., init=model)``;
            HHMM-A starts from HHMM-M), or None.
        description: one line for ``--help``.
        recommended: the constructor options ``posehmm fit`` (and ``demo``) use unless ``--paper``:
            what works best on people absent from training (measured in ``benchmarks/``; the
            classes' own defaults are the paper's model).
    """

    name: str
    target: str
    label: str
    aliases: tuple[str, ...] = ()
    size: str = "num_states"
    dtype: str = "float64"
    configs: tuple[str, ...] = ()
    checkpoints: bool = False
    starts_from: str | None = None
    description: str = ""
    recommended: dict = field(default_factory=dict, compare=False, hash=False)

    @property
    def uses_states(self) -> bool:
        """Sized by ``num_states`` (``--states``): the HMM family."""
        return self.size == "num_states"


_KINDS: dict[str, KindInfo] = {}
_ALIASES: dict[str, str] = {}
_CLASSES: dict[str, type] = {}


def declare(name: str, target: str, *, label: str | None = None, aliases=(), size: str = "num_states",
            dtype: str = "float64", configs=(), checkpoints: bool = False, starts_from: str | None = None,
            description: str = "", recommended: dict | None = None) -> KindInfo:
    """Add (or replace) a kind in the table; ``target`` and each of ``configs`` are ``"module:Class"``."""
    entry = KindInfo(name, target, label or name, tuple(aliases), str(size), str(dtype), tuple(configs),
                     bool(checkpoints), starts_from, description, dict(recommended or {}))
    _KINDS[name] = entry
    for alias in entry.aliases:
        _ALIASES[alias] = name
    return entry


def register_kind(name: str, **declaration):
    """Class decorator: ``cls.kind = name`` and ``cls`` serves that kind (declared here if new)."""
    def wrap(cls):
        if name not in _KINDS or declaration:
            declare(name, f"{cls.__module__}:{cls.__qualname__}", **declaration)
        cls.kind = name
        _CLASSES[name] = cls
        return cls

    return wrap


def kinds() -> list[str]:
    """Canonical names of every known kind, in declaration order."""
    return list(_KINDS)


def spellings() -> list[str]:
    """Every accepted name: the canonical ones, then the aliases."""
    return list(_KINDS) + list(_ALIASES)


def canonical(name: str) -> str:
    """The canonical kind for ``name`` (a kind or an alias), else :class:`InvalidValueError`."""
    if name in _KINDS:
        return name
    if name in _ALIASES:
        return _ALIASES[name]
    raise InvalidValueError(f"unknown model kind {name!r}; choose one of {', '.join(kinds())} "
                            f"(aliases: {', '.join(f'{a}={k}' for a, k in _ALIASES.items())})")


def info(name: str) -> KindInfo:
    """The :class:`KindInfo` of a kind or alias."""
    return _KINDS[canonical(name)]


def _resolve(target: str):
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


def model_class(name: str) -> type:
    """The class serving a kind (or alias), importing its module on first use."""
    kind = canonical(name)
    if kind not in _CLASSES:
        _CLASSES.setdefault(kind, _resolve(_KINDS[kind].target))
    return _CLASSES[kind]


def config_classes(name: str) -> tuple[type, ...]:
    """The configuration dataclasses of a kind (:mod:`posehmm.configs`; importing them loads no JAX)."""
    return tuple(_resolve(t) for t in info(name).configs)


def takes(name: str, option: str) -> bool:
    """Whether a kind's constructor takes config field ``option`` (e.g. ``"centre"``)."""
    return any(option in cls.__dataclass_fields__ for cls in config_classes(name))


def check_options(name: str, options: dict, *, what: str = "option") -> dict:
    """``options`` (constructor keyword arguments of a kind, e.g. from ``--baseline-option`` or a
    model file) checked against the bounds of the kind's config fields; unknown names and values
    out of bounds are :class:`InvalidValueError`. Returns them coerced to plain types."""
    from .configs.fields import check_values

    try:
        return check_values(config_classes(name), dict(options), what=what)
    except InvalidValueError as exc:
        raise InvalidValueError(f"{info(name).name}: {exc}") from None


def create(name: str, *, seed: int, size: int | None = None, num_states: int | None = None, **options):
    """A new, unfitted model of a kind: ``cls(**{entry.size: size}, seed=seed, **options)``.

    ``size`` sets the kind's size argument (:attr:`KindInfo.size`; its default when None);
    ``num_states`` is the HMM family's size by its own name, ignored by the other kinds.
    """
    entry = info(name)
    cls = model_class(entry.name)
    if size is None and entry.uses_states:
        size = num_states
    if size is not None:
        options[entry.size] = int(size)
    return cls(seed=int(seed), **options)


_HMM_CONFIG = "posehmm.configs.hmm:HMMConfig"
_EB_CONFIG = "posehmm.configs.hmm:EBConfig"
_ADV_CONFIG = "posehmm.configs.adversarial:AdversarialConfig"

RECOMMENDED_HMM = {"deltas": 2, "centre": True, "scale_floor": 1.0}
"""The plain HMM's recommended options: dynamic features with maximum-likelihood trajectories
(docs/trajectories.md) and the per-sequence standardisation (docs/cross_subject.md)."""
RECOMMENDED = {**RECOMMENDED_HMM, "eb_expectations": True}
"""HHMM-M's recommended options: the plain HMM's plus empirical Bayes from posterior expectations
(benchmarks/subject_level.py, leave one subject out, Q = 10, 3 seeds, cross-subject PCC with
standardising alone -> with EB from expectations: walking 0.767 -> 0.778, running 0.696 -> 0.721,
boxing 0.383 -> 0.404; docs/cross_subject.md). The subject level (``subject_offset``) wins on
walking's MSE and RMSE but loses on running and boxing, so it is an option."""

declare("hmm", "posehmm.models.gaussian_hmm:GaussianHMM", label="HMM", configs=(_HMM_CONFIG,),
        description="plain Gaussian HMM by Baum-Welch", recommended=RECOMMENDED_HMM)
declare("hhmm-m", "posehmm.models.hhmm:HHMM", label="HHMM-M", aliases=("ml",), configs=(_EB_CONFIG,),
        description="hierarchical HMM by maximum likelihood (Algorithm 1: MAP-EM + empirical Bayes)",
        recommended=RECOMMENDED)
declare("hhmm-a", "posehmm.models.hhmm:AdversarialHHMM", label="HHMM-A", aliases=("adversarial",),
        configs=(_EB_CONFIG, _ADV_CONFIG), checkpoints=True, starts_from="hhmm-m",
        description="hierarchical HMM learned adversarially, started from HHMM-M")
declare("crbm", "posehmm.baselines.crbm:CRBM", label="CRBM", size="num_hidden", dtype="float32",
        configs=("posehmm.configs.baselines:CRBMConfig",), description="conditional RBM (Taylor, Hinton & Roweis 2006)")
declare("erd", "posehmm.baselines.erd:ERD", label="ERD", size="num_hidden", dtype="float32",
        configs=("posehmm.configs.baselines:ERDConfig",),
        description="encoder-recurrent-decoder (Fragkiadaki et al. 2015)")
declare("tsbn", "posehmm.baselines.tsbn:TSBN", label="TSBN", size="num_hidden", dtype="float32",
        configs=("posehmm.configs.baselines:TSBNConfig",),
        description="temporal sigmoid belief network (Gan et al. 2015)")
declare("gpdm", "posehmm.baselines.gpdm:GPDM", label="GPDM", size="latent_dim",
        configs=("posehmm.configs.baselines:GPDMConfig",),
        description="Gaussian process dynamical model (Wang, Fleet & Hertzmann 2008)")
