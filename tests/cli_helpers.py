"""What the command-line tests share: the ``posehmm`` command as a subprocess, an in-process run
with its output captured, and the one-line error check."""

from __future__ import annotations

import sys

from posehmm.cli.main import main

CLI = [sys.executable, "-m", "posehmm.cli.main"]


def run(capsys, *args):
    """``(rc, stdout, stderr)`` of ``posehmm ARGS`` run in this process."""
    capsys.readouterr()
    rc = main([str(a) for a in args])
    out = capsys.readouterr()
    return rc, out.out, out.err


def one_error_line(err: str) -> str:
    """The one line of ``err``, which must start with ``error: ``."""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]
