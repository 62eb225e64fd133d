"""The command line's one dialect: flag types checked at parse time, ``--json [OUT]``, ``--quiet``,
``--force``, and the output policy every command follows.

Output policy (stated in every command's ``--help`` and the README):

* a command never writes to one of its input files, whatever the flags;
* an output path must have the extension of what is written there (``.npz`` model, ``.json``,
  ``.gif``/``.mp4``/``.png`` animation; a folder for ``sample`` and ``reproduce``);
* an existing output is replaced only with ``--force`` (``fit --resume`` continues, and so
  replaces, the model it names);
* every output is written to a temporary name beside it and all of a command's outputs are renamed
  into place together when it succeeds (folders included), so an error, Ctrl-C, SIGTERM or SIGHUP
  leaves none of them; a folder being replaced is never missing;
* an output is claimed for the whole run: a second command writing it is refused at once;
* an output that is a symbolic link stays one: what it points to is replaced.

Everything here is plain Python: it runs before JAX is imported.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

POLICY = ("Outputs: never one of the inputs; the extension must match what is written; an existing output is "
          "replaced only with --force; written to temporary names and renamed into place together when the "
          "command succeeds; one command at a time per output.")


def _number(kind, text: str, flag_check, what: str):
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, got {text!r}") from None
    if not flag_check(value):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text}")
    return value


def int_at_least(low: int):
    """argparse type: an int ``>= low``."""
    def parse(text: str) -> int:
        return _number(int, text, lambda v: v >= low, f">= {low}")

    parse.__name__ = f"int >= {low}"
    return parse


def int_between(low: int, high: int):
    """argparse type: an int in ``[low, high]``."""
    def parse(text: str) -> int:
        return _number(int, text, lambda v: low <= v <= high, f"between {low} and {high}")

    parse.__name__ = f"int in [{low}, {high}]"
    return parse


from ..configs.hmm import MAX_SEED  # noqa: E402 - the generator's range: a signed 64-bit integer


def seed_type(text: str) -> int:
    """argparse type: a seed, an int in ``[0, 2**63 - 1]``."""
    return _number(int, text, lambda v: 0 <= v <= MAX_SEED, f"between 0 and {MAX_SEED} (2**63 - 1)")


seed_type.__name__ = "seed"


def positive_float(text: str) -> float:
    """argparse type: a finite number ``> 0``."""
    return _number(float, text, lambda v: 0 < v < float("inf"), "> 0")


def _limits(low, high, low_open: bool) -> str:
    parts = [] if low is None else [f"{'>' if low_open else '>='} {low:g}" if isinstance(low, float) else
                                    f"{'>' if low_open else '>='} {low}"]
    if high is not None:
        parts.append(f"<= {high:g}" if isinstance(high, float) else f"<= {high}")
    return " and ".join(parts)


def bounded_type(bounds):
    """argparse ``type`` (and ``choices``) for a config field's :class:`~posehmm.configs.fields.Bounds`:
    ``{"type": ...}`` or ``{"choices": ...}`` or ``{"action": BooleanOptionalAction}`` (``--x`` and
    ``--no-x``; None when neither is given), messages in the
    dialect of the types above (``"must be >= 1"``)."""
    kind = bounds.kind
    if kind == "bool":
        return {"action": argparse.BooleanOptionalAction}
    if kind == "str":
        return {"choices": bounds.choices} if bounds.choices else {"type": str}
    if kind == "strs":
        allowed = bounds.choices or ()

        def parse_list(text: str) -> tuple[str, ...]:
            names = tuple(t.strip() for t in text.split(",") if t.strip())
            if not names or (allowed and any(n not in allowed for n in names)):
                raise argparse.ArgumentTypeError(f"expected a comma-separated list of {', '.join(allowed)}, got {text!r}")
            return names

        parse_list.__name__ = "comma-separated list"
        return {"type": parse_list}
    number = int if kind == "int" else float
    limits = _limits(bounds.low, bounds.high, bounds.low_open)
    low_text = _limits(bounds.low, None, bounds.low_open) if bounds.low is not None else ""
    high_text = _limits(None, bounds.high, False) if bounds.high is not None else ""

    def parse(text: str):
        try:
            v = number(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'an integer' if number is int else 'a number'}, "
                                             f"got {text!r}") from None
        if number is float and not (v == v and abs(v) < float("inf")):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
        if bounds.low is not None and (v <= bounds.low if bounds.low_open else v < bounds.low):
            what = ("a finite number " if number is float and bounds.low == 0 and not bounds.low_open else "")
            raise argparse.ArgumentTypeError(f"must be {'an odd integer ' if bounds.odd else ''}{what}{low_text}, "
                                             f"got {text}")
        if bounds.high is not None and v > bounds.high:
            raise argparse.ArgumentTypeError(f"must be {high_text}, got {text}")
        if bounds.odd and v % 2 == 0:
            raise argparse.ArgumentTypeError(f"must be an odd integer, got {text}")
        return v

    parse.__name__ = f"{number.__name__} {limits}".strip()
    return {"type": parse}


def add_json(parser, what: str = "the result") -> None:
    """``--json [OUT]``: bare or ``-`` prints JSON on stdout, a ``.json`` path writes a file."""
    parser.add_argument("--json", nargs="?", const="-", default=None, metavar="OUT",
                        help=f"{what} as JSON: on stdout (bare --json or '-') or written to OUT.json")


def add_quiet(parser, help: str = "no progress bars on stderr") -> None:
    """``--quiet`` (alias ``--no-progress``): no progress bars on stderr."""
    parser.add_argument("--quiet", "--no-progress", dest="quiet", action="store_true", help=help)


def add_force(parser) -> None:
    parser.add_argument("--force", action="store_true", help="replace outputs that already exist")


def _same_file(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` are one file, however spelled (links, ``..``, absolute or not)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def _entry(path) -> str:
    """The real path of the directory entry ``path`` names (its folder resolved, not a final link)."""
    p = os.path.abspath(path)
    return os.path.join(os.path.realpath(os.path.dirname(p)), os.path.basename(p))


def _inside(path, folder) -> bool:
    """Whether ``path`` (the entry itself, or what it points to) lies inside ``folder``."""
    root = os.path.realpath(folder)
    for p in {_entry(path), os.path.realpath(path)}:
        if p == root or p.startswith(root.rstrip(os.sep) + os.sep):
            return True
    return False


def check_output(flag: str, path, *, suffixes: tuple[str, ...] | None, inputs=(), force: bool = False,
                 folder: bool = False, hint: str = "") -> Path:
    """Check an output path against the policy above and claim it for this command (see
    :func:`posehmm._files.claim`: a second process writing it is refused); returns it as a
    :class:`~pathlib.Path`.

    Inputs are compared as files, not spellings (links, hard links, ``..``, absolute paths); an
    input entry inside an output folder (a link there included) counts as inside it. An output
    that is a symbolic link stays one: what it points to is checked and replaced.

    Args:
        flag: the option that named it (for the message).
        suffixes: accepted extensions (``None``: a folder).
        inputs: paths the command reads; the output may be none of them.
        force: an existing output may be replaced.
        folder: the output is a folder (it may exist empty without ``--force``).
        hint: appended to the message of a wrong extension.
    """
    from .._files import OutputClaimedError, claim, output_target
    from ..errors import InvalidValueError

    p = Path(path)
    if not folder and str(path).endswith(("/", os.sep)):
        raise InvalidValueError(f"{flag} {path} ends with '/', which names a folder; give a file name")
    target = output_target(p)
    link = " (a symbolic link to it)" if target != p else ""
    if target.is_dir() and not folder:
        raise InvalidValueError(f"{flag} {p} is a directory{link}; give a file name")
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise InvalidValueError(f"{flag} {p}: expected a {' or '.join(suffixes)} file name "
                                f"(got {p.suffix or 'no extension'!r}){hint}")
    for src in inputs:
        if src is None or str(src) == "-":
            continue
        if os.path.lexists(p) and (_same_file(p, Path(src)) or _entry(p) == _entry(src)):
            raise InvalidValueError(f"{flag} {p} is one of the inputs; posehmm never writes over its inputs")
        if folder and os.path.isdir(target) and _inside(src, target):
            raise InvalidValueError(f"{flag} {p} holds the input {src}; posehmm never writes over its inputs")
    _check_absent(flag, p, target, folder, force)
    parent = target.parent if str(target.parent) else Path(".")
    if not parent.is_dir():
        raise InvalidValueError(f"{flag} {p}: the folder {parent} does not exist")
    try:
        claim(p, flag)
    except OutputClaimedError as exc:
        raise InvalidValueError(str(exc)) from None
    _check_absent(flag, p, target, folder, force)     # again: a writer may have finished before the claim
    return p


def _check_absent(flag: str, p: Path, target: Path, folder: bool, force: bool) -> None:
    """Refuse an existing output (``lexists``: a dangling link counts) unless ``force``."""
    from ..errors import InvalidValueError

    if folder:
        if os.path.lexists(target) and not target.is_dir():
            raise InvalidValueError(f"{flag} {p} exists and is not a folder")
        if target.is_dir() and any(target.iterdir()) and not force:
            raise InvalidValueError(f"{flag} {p} exists and is not an empty directory; choose a new one or pass --force")
        if os.path.islink(p) and not target.exists() and not force:
            raise InvalidValueError(f"{flag} {p} exists (a dangling symbolic link); choose a new name or pass --force")
    elif os.path.lexists(p) and not force:
        what = " (a dangling symbolic link)" if not p.exists() else ""
        raise InvalidValueError(f"{flag} {p} exists{what}; choose a new name or pass --force to replace it")


def check_json_output(args, inputs=()) -> None:
    """Apply :func:`check_output` to ``args.json`` when it names a file (not stdout)."""
    if args.json not in (None, "-"):
        check_output("--json", args.json, suffixes=(".json",), inputs=inputs, force=getattr(args, "force", False),
                     hint="; put the input files before --json, or use --json - for stdout")
