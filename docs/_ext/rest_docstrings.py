"""Griffe extension for the API reference: turn the reST bits of posehmm's docstrings into Markdown.

The docstrings are Google style (parsed by griffe) with reST inline markup. Before griffe parses
a docstring, this extension rewrites, in the loaded text only (the sources are not touched):

* ``:class:`~posehmm.a.B``` and the other Python roles -> inline code, linked to the object's
  page when the name resolves to a posehmm object that the reference renders (an *optional*
  mkdocs-autorefs reference: no warning, and plain code, when it is not rendered). A name without
  a dot is looked up in the enclosing class and module; ``~`` keeps only its last component.
* ``:math:`x``` -> inline code (LaTeX source; no MathJax, so the site needs no network), and a
  ``.. math::`` paragraph -> a code block.
* ``text::`` before an indented literal block -> ``text:`` (the block is already Markdown code).
* ``>>>`` lines outside an ``Examples:`` section -> a ``pycon`` code block (doctest flags trimmed).
* the reST escape ``\\ `` after a code span (```x``\\ s``) -> nothing.

Loaded by mkdocstrings (``extensions:`` in mkdocs.yml); runs once per build, on static data.
"""

from __future__ import annotations

import re

import griffe

_ROLE = re.compile(r":(?P<role>math|class|func|meth|mod|data|attr|exc|obj|const|ref):`(?P<body>[^`]+)`")
_MATH_DIRECTIVE = re.compile(r"^(?P<indent>\s*)\.\. math::\s*(?P<first>.*)$")
_DOCTEST_FLAG = re.compile(r"\s*#\s*doctest:.*$")
_SECTION = re.compile(r"^\s*[A-Z][A-Za-z ]*:\s*$")
_ESCAPED_SPACE = re.compile(r"(?<=`)\\ ")


class RestDocstrings(griffe.Extension):
    """Rewrite reST roles, math and literal blocks in every docstring of a loaded package."""

    def on_package(self, *, pkg: griffe.Module, **kwargs) -> None:
        self._pkg = pkg
        for obj in _walk(pkg):
            if obj.docstring is not None:
                obj.docstring.value = self._convert(obj.docstring.value, obj)

    # -- roles -------------------------------------------------------------------------------

    def _resolve(self, name: str, obj: griffe.Object) -> str | None:
        """The canonical path of ``name`` as seen from ``obj``, when it is a posehmm object."""
        candidates = [name] if "." in name else []
        scope = obj if obj.is_class or obj.is_module else obj.parent
        while scope is not None:
            candidates.append(f"{scope.path}.{name}")
            scope = scope.parent
        for path in candidates:
            if not path.startswith(self._pkg.path + ".") and path != self._pkg.path:
                continue
            try:
                target = self._pkg.modules_collection[path]
                return target.final_target.path if target.is_alias else target.path
            except Exception:  # unknown name or an alias that does not resolve
                continue
        return None

    def _role(self, m: re.Match, obj: griffe.Object) -> str:
        body = m["body"]
        if m["role"] == "math":
            return f"`{body}`"
        tilde = body.startswith("~")
        name = body.lstrip("~").strip()
        bare = name[:-2] if name.endswith("()") else name
        title = (bare.rsplit(".", 1)[-1] if tilde else bare) + ("()" if name.endswith("()") else "")
        path = self._resolve(bare, obj) if re.fullmatch(r"[\w.]+", bare) else None
        if path is None:
            return f"`{title}`"
        return f'<autoref identifier="{path}" optional><code>{title}</code></autoref>'

    # -- blocks ------------------------------------------------------------------------------

    def _convert(self, text: str, obj: griffe.Object) -> str:
        lines = text.split("\n")
        out: list[str] = []
        in_examples = False
        i = 0
        while i < len(lines):
            line = lines[i]
            if _SECTION.match(line):
                in_examples = line.strip() in ("Examples:", "Example:")
            math = _MATH_DIRECTIVE.match(line)
            if math:
                indent, body = math["indent"], [math["first"]] if math["first"].strip() else []
                i += 1
                while i < len(lines) and lines[i].strip() and (len(lines[i]) - len(lines[i].lstrip()) > len(indent)):
                    body.append(lines[i].strip())
                    i += 1
                out += [f"{indent}```tex", *(f"{indent}{b}" for b in body), f"{indent}```"]
                continue
            if line.lstrip().startswith(">>>") and not in_examples:
                indent = line[: len(line) - len(line.lstrip())]
                block = []
                while i < len(lines) and lines[i].strip():
                    block.append(_DOCTEST_FLAG.sub("", lines[i][len(indent):]))
                    i += 1
                out += [f"{indent}```pycon", *(f"{indent}{b}" for b in block), f"{indent}```"]
                continue
            if line.rstrip().endswith("::") and i + 2 < len(lines) and not lines[i + 1].strip():
                line = line.rstrip()[:-1]
            out.append(line)
            i += 1
        text = "\n".join(out)
        text = _ESCAPED_SPACE.sub("", text)
        return _ROLE.sub(lambda m: self._role(m, obj), text)


def _walk(obj: griffe.Object):
    yield obj
    for member in obj.members.values():
        if not member.is_alias and (member.is_module or member.is_class or member.docstring is not None):
            yield from _walk(member)
