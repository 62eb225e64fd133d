"""``posehmm`` command: argparse front end.

Each subcommand is one thin module beside this one, exposing ``register(subparsers)``; it
imports JAX and the heavy parts of the library only inside its handler, so ``--help`` stays
fast. Commands that compute set ``x64=True`` in their defaults and :func:`main` switches float64
on for them (:func:`posehmm.runtime.enable_x64`, the one place).
A user error (:class:`posehmm.errors.PosehmmError`, missing file, bad flag) prints one
``error: ...`` line to stderr and exits 2; ``--debug`` shows the traceback instead. Ctrl-C,
SIGTERM and SIGHUP exit 130, 143 and 129 with one line and no partial output. Outputs follow one policy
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
    "posehmm.cli.fill",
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
        epilog=f"{POLICY} Ctrl-C (exit 130), SIGTERM (143) and SIGHUP (129) leave no partial output. {CMU_ACKNOWLEDGEMENT}",
    )
    parser.add_argument("--version", action="version", version=f"posehmm {__version__}")
    parser.add_argument("--debug", action="store_true", help="show full tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


EXIT_CODES = {"SIGINT": (130, "interrupted"), "SIGTERM": (143, "terminated"), "SIGHUP": (129, "terminated")}
"""Exit status and message per signal: 128 + the signal number, as a shell reports it."""

_RESULT: int | None = None
"""The status of a command whose outputs are committed: a signal from then on ends the process with it."""


def main(argv: list[str] | None = None) -> int:
    """Run ``posehmm ARGV``; returns the exit status (0 success, 2 user error, 1 internal error).

    SIGINT (Ctrl-C), SIGTERM and SIGHUP end the process at once with status 130, 143 and 129 and
    the line ``error: interrupted`` / ``error: terminated``, after removing the temporary outputs
    being written: a command's outputs are one transaction (:func:`posehmm._files.transaction`),
    put in place together when it succeeds. A signal that arrives once they are being put in place
    lets that finish and ends the process with the command's own status. Signals are handled by a
    handler, not a ``KeyboardInterrupt``: raised inside a garbage-collector callback of JAX's the
    exception is ignored and the command ran on (measured); and letting the interpreter tear down
    while XLA's threads still run crashed it (SIGSEGV) on most interrupts.
    """
    global _RESULT
    _RESULT = None
    previous = _install_handlers() if _main_thread() else {}
    try:
        return _run(argv)
    except KeyboardInterrupt:           # raised by other code: the same exit
        _signalled(signal.SIGINT, None)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)


def entry() -> None:
    """The ``posehmm`` console script: :func:`main`, then exit without the interpreter's teardown,
    so neither XLA's threads nor a late signal can turn a finished command into a failure."""
    global _RESULT
    if _main_thread():
        _install_handlers()              # kept to the end: a signal after the run exits with its status
    try:
        rc = _run(None)
    except KeyboardInterrupt:
        _signalled(signal.SIGINT, None)
    _RESULT = rc
    _exit(rc)


def _install_handlers() -> dict:
    return {getattr(signal, name): signal.signal(getattr(signal, name), _signalled)
            for name in EXIT_CODES if hasattr(signal, name)}


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _exit(code: int):
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


def _signalled(signum, _frame):
    from .._files import active_transaction, remove_partial_outputs

    outputs = active_transaction()
    if _RESULT is not None and (outputs is None or outputs.committed):   # the command succeeded
        _exit(_RESULT)
    remove_partial_outputs()
    mp = sys.modules.get("multiprocessing")
    if mp is not None:                   # reproduce --jobs: the workers go too
        for child in mp.active_children():
            child.terminate()
    code, what = EXIT_CODES.get(signal.Signals(signum).name, (128 + int(signum), "terminated"))
    try:
        if sys.stderr.isatty():
            sys.stderr.write("\r\x1b[K")            # over a live progress bar
        print(f"error: {what}", file=sys.stderr)
    except (OSError, ValueError):       # a closed terminal (SIGHUP)
        pass
    _exit(code)


def _run(argv) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:          # --help, --version (0) and flag errors (2): the code, not an exception
        return int(exc.code or 0)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from ..runtime import enable_x64, tune_malloc, use_compilation_cache

    tune_malloc()
    global _RESULT
    from .._files import transaction

    try:
        if getattr(args, "x64", False):    # commands that compute run in float64, their programs cached
            use_compilation_cache()
            enable_x64()
        with transaction() as outputs:
            rc = int(args.func(args) or 0)
            if rc != 0:
                outputs.abort()
            _RESULT = rc                   # read by the signal handler once the commit has begun
        return rc
    except Exception as exc:  # noqa: BLE001 - the CLI boundary
        from ..errors import PosehmmError

        user_error = isinstance(exc, (PosehmmError, OSError))
        if args.debug or os.environ.get("POSEHMM_DEBUG") or not user_error:
            _RESULT = None
            if not user_error and not args.debug:
                print(f"error: internal error: {type(exc).__name__}: {exc} (rerun with --debug)", file=sys.stderr)
                return 1
            raise
        _RESULT = None
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if isinstance(exc, OSError) and exc.filename:
            msg = f"{exc.strerror or msg}: {exc.filename}"
        print(f"error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    entry()
