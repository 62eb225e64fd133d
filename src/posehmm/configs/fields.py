"""Bounded configuration fields: every setting of a model kind declares its bounds once, here.

A field made by :func:`option` carries its :class:`Bounds` (and, when the command line exposes it,
its flag) in the dataclass field's metadata. :func:`check` coerces a config's values to plain
Python types and refuses any value outside its bounds, naming the field; the model classes, the
model-file reader, ``reproduce --baseline-option`` and ``posehmm fit``'s flag parser all take the
bounds from there. Plain Python: nothing here imports JAX or NumPy.

Examples:
    >>> import dataclasses
    >>> from posehmm.configs.fields import check, option
    >>> @dataclasses.dataclass(frozen=True)
    ... class Demo:
    ...     steps: int = option(10, low=1, high=1000)
    ...     def __post_init__(self):
    ...         check(self)
    >>> Demo(steps=5).steps
    5
    >>> Demo(steps=0)
    Traceback (most recent call last):
    ...
    posehmm.errors.InvalidValueError: steps must be an int in [1, 1000], got 0
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import operator
from typing import Any, NamedTuple

from ..errors import InvalidValueError

__all__ = ["Bounds", "Flag", "option", "bounds", "flag", "check", "check_values", "describe"]

_KEY = "posehmm"


class Bounds(NamedTuple):
    """What a field accepts.

    Attributes:
        kind: ``"bool"``, ``"int"``, ``"float"``, ``"str"`` or ``"strs"`` (a tuple of strings).
        low, high: inclusive limits of a number (None: unbounded); ``low_open`` / ``high_open`` make
            them exclusive.
        choices: the accepted strings (of a ``"str"``, or of every element of a ``"strs"``).
        odd: an int that must be odd.
        optional: None is accepted too.
        empty: a list (``"ints"``, ``"strs"``) may be empty.
    """

    kind: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple[str, ...] | None = None
    odd: bool = False
    optional: bool = False
    empty: bool = False
    high_open: bool = False


class Flag(NamedTuple):
    """How ``posehmm fit`` exposes a field: ``--name`` (with ``metavar`` and ``help``); ``bounds``,
    when given, replace the field's own for the flag (a flag may be stricter than the API)."""

    name: str
    help: str = ""
    metavar: str | None = None
    bounds: Bounds | None = None


def _kind_of(default, choices) -> str:
    if isinstance(default, bool):
        return "bool"
    if isinstance(default, int):
        return "int"
    if isinstance(default, float):
        return "float"
    if isinstance(default, str):
        return "str"
    if isinstance(default, tuple):
        return "strs" if choices is not None or all(isinstance(v, str) for v in default) else "ints"
    raise TypeError(f"option(): no bounds kind for a default of type {type(default).__name__}")


def option(default, *, low=None, high=None, low_open: bool = False, high_open: bool = False, choices=None,
           odd: bool = False, empty: bool = False, kind: str | None = None, why: str = "", flag: str | None = None,
           help: str = "", metavar: str | None = None, flag_bounds: dict | None = None):
    """A dataclass field with bounds (and optionally a ``posehmm fit`` flag).

    ``kind`` is inferred from ``default`` (give it when the default is None: the field then also
    accepts None). ``why`` is appended to the message of a value out of bounds. ``flag_bounds``
    (keyword arguments of :class:`Bounds` beyond ``kind``) make the flag stricter than the field.
    """
    optional = default is None
    kind = kind or _kind_of(default, choices)
    b = Bounds(kind, low, high, bool(low_open), None if choices is None else tuple(choices), bool(odd), optional,
               bool(empty), bool(high_open))
    meta = {"bounds": b, "why": why}
    if flag is not None:
        fb = None if flag_bounds is None else b._replace(**flag_bounds)
        meta["flag"] = Flag(flag, help, metavar, fb)
    return dataclasses.field(default=default, metadata={_KEY: meta})


def bounds(field: dataclasses.Field) -> Bounds | None:
    """The :class:`Bounds` of a dataclass field made by :func:`option` (None for any other field)."""
    return field.metadata.get(_KEY, {}).get("bounds")


def why(field: dataclasses.Field) -> str:
    """The reason a field's bounds give, appended to its error message ("" when none)."""
    return field.metadata.get(_KEY, {}).get("why", "")


def flag(field: dataclasses.Field) -> Flag | None:
    """The :class:`Flag` of a field (None when the command line does not expose it)."""
    return field.metadata.get(_KEY, {}).get("flag")


def describe(b: Bounds) -> str:
    """What ``b`` accepts, as the predicate of "NAME must ...": ``"be an int in [1, 1000]"``,
    ``"be one of 'hmm', 'cnn'"``, ``"name some of 'pi', 'eta'"``."""
    if b.kind == "bool":
        text = "be true or false"
    elif b.kind in ("str", "strs"):
        opts = ", ".join(map(repr, b.choices or ()))
        if b.kind == "str":
            text = f"be one of {opts}" if b.choices else "be a string"
        else:
            text = f"name some of {opts}" if b.choices else "be a non-empty list of strings"
    else:
        what = {"int": "be an odd int" if b.odd else "be an int", "float": "be a finite number",
                "ints": "be a non-empty list of ints"}[b.kind]
        if b.low is not None and b.high is not None:
            text = f"{what} in {'(' if b.low_open else '['}{_num(b.low)}, {_num(b.high)}{')' if b.high_open else ']'}"
        elif b.low is not None:
            text = f"{what} {'>' if b.low_open else '>='} {_num(b.low)}"
        elif b.high is not None:
            text = f"{what} {'<' if b.high_open else '<='} {_num(b.high)}"
        else:
            text = what
    return text + (" (or None)" if b.optional else "")


def _num(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _in_range(v, b: Bounds) -> bool:
    if b.low is not None and (v <= b.low if b.low_open else v < b.low):
        return False
    return b.high is None or (v < b.high if b.high_open else v <= b.high)


def _is_bool(value) -> bool:
    """A Python or NumPy bool (NumPy is not imported here: its bools are recognised by their dtype)."""
    return isinstance(value, bool) or (type(value).__module__ == "numpy" and getattr(value, "dtype", None) is not None
                                       and value.dtype.kind == "b" and getattr(value, "ndim", 1) == 0)


def _as_int(value):
    """An integral value (Python or NumPy int, or a float with no fraction, as JSON may give) as an
    exact Python int; None for anything else."""
    if isinstance(value, numbers.Integral):
        return operator.index(value)
    if isinstance(value, numbers.Real):
        v = float(value)
        return int(v) if math.isfinite(v) and v.is_integer() else None
    return None


def coerce(name: str, value, b: Bounds, why: str = ""):
    """``value`` as the plain Python type of ``b`` if it is within ``b``, else :class:`InvalidValueError`
    naming ``name`` (with ``why`` appended)."""
    if value is None and b.optional:
        return None
    bad = InvalidValueError(f"{name} must {describe(b)}{f' ({why})' if why else ''}, got {value!r}")
    try:
        if b.kind == "bool":
            if _is_bool(value):
                return bool(value)
            raise bad
        if b.kind in ("int", "float"):
            if _is_bool(value) or isinstance(value, (str, bytes)) or not isinstance(value, numbers.Real):
                raise bad
            if b.kind == "int":
                v = _as_int(value)
                if v is None or (b.odd and v % 2 == 0):
                    raise bad
            else:
                v = float(value)
                if not math.isfinite(v):
                    raise bad
            if not _in_range(v, b):
                raise bad
            return v
        if b.kind == "str":
            if not isinstance(value, str) or (b.choices is not None and value not in b.choices):
                raise bad
            return value
        items = (value,) if isinstance(value, (str, numbers.Integral)) else tuple(value)
        if not items and not b.empty:
            raise bad
        if b.kind == "ints":
            return tuple(coerce(name, v, Bounds("int", b.low, b.high)) for v in items)
        if not all(isinstance(v, str) and (b.choices is None or v in b.choices) for v in items):
            raise bad
        return items
    except (TypeError, ValueError, OverflowError) as exc:
        if isinstance(exc, InvalidValueError):
            raise
        raise bad from None


def check(config, prefix: str = "") -> None:
    """Coerce every bounded field of a (frozen) config dataclass in place and check its bounds;
    :class:`InvalidValueError` names the first bad field (``prefix`` + its name)."""
    for f in dataclasses.fields(config):
        b = bounds(f)
        if b is not None:
            object.__setattr__(config, f.name, coerce(prefix + f.name, getattr(config, f.name), b, why(f)))


def check_values(config_classes, values: dict, *, what: str = "option") -> dict:
    """``values`` (a dict of field names, as from a model file or ``--baseline-option``) checked
    against the fields of ``config_classes`` (one class or a tuple): unknown names and values out
    of bounds are :class:`InvalidValueError`; returns the coerced dict."""
    classes = config_classes if isinstance(config_classes, tuple) else (config_classes,)
    known: dict[str, Any] = {}
    for cls in classes:
        for f in dataclasses.fields(cls):
            known.setdefault(f.name, f)
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise InvalidValueError(f"unknown {what}(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    return {k: (v if bounds(known[k]) is None else coerce(k, v, bounds(known[k]), why(known[k])))
            for k, v in values.items()}
