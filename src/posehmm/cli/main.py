"""``posehmm`` command: argparse front end.

Each subcommand is one thin module beside this one, exposing ``register(subparsers)``; it
imports JAX and the heavy parts of the library only inside its handler, so ``--help`` stays
fast. Commands that compute set ``x64=True`` in their defaults and :func:`main` switches float64
on for them (:func:`posehmm.runtime.enable_x64`, the one place).
A user error (:class:`posehmm.errors.PosehmmError`, missing file, bad flag) prints one
``error: ...`` line to stderr and exits 2; ``--debug`` shows the traceback instead. Ctrl-C
exits 130 with one line and no partial output. Outputs follow one policy
(:mod:`posehmm.cli._options`).
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import signal
import sys

from .._version import __version__
from ._options import POLICY

# Subcommand modules, in the order their commands appear in --help.
COMMAND_MODULES = [
    "posehmm.cli.demo",
    "posehmm.cli.fit",
    "posehmm.cli.score",
    "posehmm.cli.sample",
    "posehmm.cli.data",
    "posehmm.cli.animate",
    "posehmm.cli.view",
    "posehmm.cli.evaluate",
    "posehmm.cli.reproduce",
]

CMU_ACKNOWLEDGEMENT = (
    "The data used in this project was obtained from mocap.cs.cmu.edu. "
    "The database was created with funding from NSF EIA-0196217."
)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2 (argparse's own convention)
        # "argument --fps/--frame-rate: must be > 0, got 0" -> "--fps/--frame-rate must be > 0, got 0"
        message = re.sub(r"^argument (\S+): (must be|expected) ", r"\1 \2 ", message)
        self.exit(2, f"error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="posehmm",
        description="Hierarchical Bayesian and adversarial HMMs for human motion capture.",
        epilog=f"{POLICY} Ctrl-C exits 130 and leaves no partial output. {CMU_ACKNOWLEDGEMENT}",
    )
    parser.add_argument("--version", action="version", version=f"posehmm {__version__}")
    parser.add_argument("--debug", action="store_true", help="show full tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``posehmm ARGV``; returns the exit status (0 success, 2 user error, 1 internal error).

    Ctrl-C ends the process at once with status 130 and the line ``error: interrupted``, after
    removing the temporary outputs being written. It is handled by a SIGINT handler, not a
    ``KeyboardInterrupt``: raised inside a garbage-collector callback of JAX's the exception is
    ignored and the command ran on (measured); and letting the interpreter tear down while XLA's
    threads still run crashed it (SIGSEGV) on most interrupts.
    """
    previous = signal.signal(signal.SIGINT, _interrupted) if _main_thread() else None
    try:
        return _run(argv)
    except KeyboardInterrupt:           # raised by other code: the same exit
        _interrupted()
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _interrupted(*_):
    from .._files import remove_partial_outputs

    remove_partial_outputs()
    if sys.stderr.isatty():
        sys.stderr.write("\r\x1b[K")            # over a live progress bar
    print("error: interrupted", file=sys.stderr)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(130)


def _run(argv) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:          # --help, --version (0) and flag errors (2): the code, not an exception
        return int(exc.code or 0)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from ..runtime import enable_x64, tune_malloc

    tune_malloc()
    try:
        if getattr(args, "x64", False):    # commands that compute run in float64
            enable_x64()
        return int(args.func(args) or 0)
    except Exception as exc:  # noqa: BLE001 - the CLI boundary
        from ..errors import PosehmmError

        user_error = isinstance(exc, (PosehmmError, OSError))
        if args.debug or os.environ.get("POSEHMM_DEBUG") or not user_error:
            if not user_error and not args.debug:
                print(f"error: internal error: {type(exc).__name__}: {exc} (rerun with --debug)", file=sys.stderr)
                return 1
            raise
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if isinstance(exc, OSError) and exc.filename:
            msg = f"{exc.strerror or msg}: {exc.filename}"
        print(f"error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
