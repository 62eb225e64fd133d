"""The package's layers point one way, and every model kind honours the common protocol.

Layers, bottom to top (docs/architecture.md): foundation -> params -> engine (hmm) -> priors ->
learn -> models -> baselines -> data -> datasets -> metrics -> viz -> experiments -> cli. A module
may import its own layer or any below it, module-level and function-level imports alike.

The one dependency by name is the model registry's table of built-in kinds (``"module:Class"``
strings imported on first use, the plugin mechanism that keeps the registry at the bottom); the
test checks that every such target exists and serves its kind.
"""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import pytest

import posehmm
from posehmm import registry

SRC = Path(posehmm.__file__).parent

LAYERS = [
    {"__init__", "_version", "errors", "_validate", "_files", "_npz", "_progress", "_random", "_deprecation", "_jit", "runtime",
     "configs", "registry"},
    {"params", "transform"},
    {"hmm", "gradients"},
    {"priors"},
    {"learn"},
    {"models"},
    {"baselines"},
    {"data"},
    {"datasets"},
    {"metrics", "fill"},
    {"viz"},
    {"experiments"},
    {"cli"},
]
RANK = {name: i for i, names in enumerate(LAYERS) for name in names}


def _unit(module: str) -> str:
    """The layer unit of a dotted ``posehmm.X...`` name: the subpackage or top-level module X."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    return ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)


def _package(path: Path, module: str) -> list[str]:
    return module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]


def _from_module(node: ast.ImportFrom, package: list[str]) -> str:
    """The absolute module a ``from X import ...`` statement imports from (relative levels resolved)."""
    if node.level:
        base = package[: len(package) - node.level + 1]
        return ".".join(base + ([node.module] if node.module else []))
    return node.module or ""


def _imports(path: Path, module: str | None = None) -> list[tuple[int, str]]:
    """``(line, posehmm.module)`` for every import of the package in ``path``, at any depth."""
    package = _package(path, module or _module_name(path))
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "posehmm"]
        elif isinstance(node, ast.ImportFrom):
            mod = _from_module(node, package)
            if mod.split(".")[0] != "posehmm":
                continue
            if node.module is None or mod == "posehmm":    # from .. import registry / from posehmm import cli
                out += [(node.lineno, f"{mod}.{a.name}") for a in node.names]
            else:
                out.append((node.lineno, mod))
    return out


MODULES = sorted(p for p in SRC.rglob("*.py"))


def test_every_unit_has_a_layer():
    units = {_unit(".".join(p.relative_to(SRC.parent).with_suffix("").parts)) for p in MODULES}
    assert units <= set(RANK), f"modules without a layer: {sorted(units - set(RANK))}"


def test_imports_point_down():
    bad = []
    for path in MODULES:
        src = _unit(".".join(path.relative_to(SRC.parent).with_suffix("").parts))
        for line, target in _imports(path):
            dst = _unit(target)
            if RANK[dst] > RANK[src]:
                bad.append(f"{path.relative_to(SRC)}:{line} ({src}, layer {RANK[src]}) imports {target} "
                           f"(layer {RANK[dst]})")
    assert not bad, "imports that point up:\n" + "\n".join(bad)


def test_no_import_cycle_between_units():
    edges: dict[str, set[str]] = {}
    for path in MODULES:
        src = _unit(_module_name(path))
        for _, target in _imports(path):
            if _unit(target) != src:
                edges.setdefault(src, set()).add(_unit(target))

    def reach(start: str) -> set[str]:
        seen, todo = set(), [start]
        while todo:
            for nxt in edges.get(todo.pop(), ()):
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        return seen

    cycles = sorted(u for u in edges if u in reach(u))
    assert not cycles, f"units on an import cycle: {cycles}"


def test_the_layer_check_sees_function_level_and_relative_imports(tmp_path):
    """The checker itself finds relative, nested and package-level imports."""
    f = tmp_path / "fake.py"
    f.write_text("from ..params import HMMParams\n\ndef g():\n    from ..models import hhmm\n    from .. import cli\n"
                 "    from posehmm import viz\n    import posehmm.experiments\n")
    found = sorted(t for _, t in _imports(f, "posehmm.learn.fake"))
    assert found == ["posehmm.cli", "posehmm.experiments", "posehmm.models", "posehmm.params", "posehmm.viz"]
    assert [RANK[_unit(t)] > RANK["learn"] for t in found] == [True, True, True, False, True]


@pytest.mark.parametrize("kind", registry.kinds())
def test_every_kind_implements_the_protocol(kind):
    from posehmm.models.base import MotionModel

    cls = registry.model_class(kind)
    assert issubclass(cls, MotionModel) and cls.kind == kind
    for name in ("fit", "score", "sample", "reconstruct", "save", "load", "to_file", "from_file"):
        assert callable(getattr(cls, name)), name
    for name in ("fit", "sample", "reconstruct", "to_file", "from_file"):
        assert getattr(cls, name) is not getattr(MotionModel, name), f"{kind} does not implement {name}"
    assert "callback" in inspect.signature(cls.fit).parameters and "progress" in inspect.signature(cls.fit).parameters
    if cls.has_likelihood:
        assert cls.score is not MotionModel.score


def test_aliases_resolve_and_unknown_kinds_are_named():
    from posehmm.errors import InvalidValueError

    assert registry.canonical("ml") == "hhmm-m" and registry.canonical("adversarial") == "hhmm-a"
    assert [registry.info(k).label for k in ("hmm", "hhmm-m", "hhmm-a")] == ["HMM", "HHMM-M", "HHMM-A"]
    with pytest.raises(InvalidValueError, match="unknown model kind 'nope'.*hhmm-m"):
        registry.canonical("nope")


NAMED_TUPLE_API = {"_replace", "_fields", "_asdict", "_make", "_field_defaults"}


def _private_uses(path: Path, module: str | None = None) -> list[str]:
    """``line: name`` for every private (single-underscore) name of another posehmm module that
    ``path`` imports (``from x import _y``) or reaches through an imported module (``mod._y``).
    Private modules themselves (``posehmm._validate``) are fine; so is NamedTuple API."""
    module = module or _module_name(path)
    package = _package(path, module)
    tree = ast.parse(path.read_text(), str(path))
    aliases: dict[str, str] = {}
    out = []

    def private(name: str) -> bool:
        return name.startswith("_") and not name.startswith("__") and name not in NAMED_TUPLE_API

    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            mod = _from_module(node, package)
            if mod.split(".")[0] != "posehmm":
                continue
            for a in node.names:
                target = f"{mod}.{a.name}"
                if (SRC.parent / Path(*target.split("."))).with_suffix(".py").exists() or \
                        (SRC.parent / Path(*target.split("."))).is_dir():
                    aliases[a.asname or a.name] = target          # a module
                elif private(a.name) and mod != module:
                    out.append(f"{node.lineno}: from {mod} import {a.name}")
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "posehmm" and a.asname:
                    aliases[a.asname] = a.name
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases \
                and private(node.attr):
            out.append(f"{node.lineno}: {aliases[node.value.id]}.{node.attr}")
    return out


def test_no_private_name_crosses_a_module_boundary():
    """A helper several modules need is a documented public function of the module that owns it."""
    bad = [f"{p.relative_to(SRC)}:{use}" for p in MODULES for use in _private_uses(p)]
    assert not bad, "private names used from another module:\n" + "\n".join(bad)


def test_the_private_name_check_sees_both_spellings(tmp_path):
    f = tmp_path / "fake.py"
    f.write_text("from ..models.base import _hidden, Score\nfrom . import discriminator as _d\n"
                 "from .. import _validate\n\ndef g(p):\n    _validate.is_concrete(p)\n    p._replace(a=1)\n"
                 "    return _d._loglik_grad(p)\n")
    assert _private_uses(f, "posehmm.learn.fake") == ["1: from posehmm.models.base import _hidden",
                                                      "8: posehmm.learn.discriminator._loglik_grad"]


MAX_MODULE_LINES = 600


def test_no_module_is_over_600_lines():
    long = {str(p.relative_to(SRC)): n for p in MODULES if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES}
    assert not long, f"modules over {MAX_MODULE_LINES} lines (split them by responsibility): {long}"


def test_every_kind_declares_its_size_dtype_and_bounded_configs():
    """Everything a kind needs to say is in its registry entry; its configs import no JAX."""
    import dataclasses
    import subprocess
    import sys

    from posehmm.configs import fields

    for kind in registry.kinds():
        entry = registry.info(kind)
        classes = registry.config_classes(kind)
        assert classes and entry.dtype in ("float32", "float64"), kind
        names = {f.name for c in classes for f in dataclasses.fields(c)}
        assert entry.size in names, (kind, entry.size)
        unbounded = [f.name for c in classes for f in dataclasses.fields(c) if fields.bounds(f) is None]
        assert not unbounded, (kind, unbounded)
        assert entry.starts_from is None or entry.starts_from in registry.kinds()
    code = ("import sys; from posehmm import registry\n"
            "[registry.config_classes(k) for k in registry.kinds()]\n"
            "print('jax' in sys.modules or 'numpy' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == "False", r.stderr


@pytest.mark.slow
def test_the_states_walk_from_fit_to_the_forward_recursion_is_short(tmp_path):
    """``posehmm fit --method hhmm-m``: at most 8 Python calls from ``run_fit`` to the forward
    recursion (``jit``, ``vmap``, the library's ``_jit.Jit`` and the batch-rule wrappers of
    ``hmm.kernels`` not counted)."""
    import sys
    import traceback

    from posehmm.cli.main import main

    wrappers = {"kernel", "_rule"}                          # kernels.vmap_specialised: custom_jvp / custom_vmap
    chains = []

    def counted(f) -> bool:
        return "/posehmm/" in f.filename and not f.filename.endswith("/posehmm/_jit.py")

    def prof(frame, event, arg):
        if event == "call" and frame.f_code.co_name in ("_forward_scan_t", "_forward_plain") \
                and "posehmm" in frame.f_code.co_filename:
            chains.append([f for f in traceback.extract_stack(frame) if counted(f)])

    sys.setprofile(prof)
    try:
        assert main(["fit", "demo", "--method", "hhmm-m", "--states", "2", "--out", str(tmp_path / "m.npz"),
                     "--quiet"]) == 0
    finally:
        sys.setprofile(None)
    walks = []
    for chain in chains:
        names = [f.name for f in chain]
        if "run_fit" in names:
            walks.append([n for n in names[names.index("run_fit") + 1:] if n not in wrappers])
    assert walks, "the fit never reached the forward recursion"
    longest = max(walks, key=len)
    assert len(longest) <= 8, longest
