"""Small file-system helpers shared by every writer."""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


def default_file_mode() -> int:
    """The mode a plainly created file would get (``0o666`` less the umask).

    ``tempfile.mkstemp`` creates ``0o600`` files; writers that ``os.replace`` a temporary file
    into place ``chmod`` it to this first, so outputs are not private by accident.
    """
    return 0o666 & ~_umask()


_PARTIAL: set[str] = set()
"""Temporary outputs being written now (removed by :func:`remove_partial_outputs` on an interrupt)."""


def _remove_quietly(path) -> None:
    try:
        if os.path.isdir(path) and not os.path.islink(path):
            import shutil

            shutil.rmtree(path, ignore_errors=True)
        else:
            os.unlink(path)
    except OSError:
        pass
    _PARTIAL.discard(str(path))


def remove_partial_outputs() -> None:
    """Remove every temporary output still being written (for a process that must exit at once,
    e.g. the command line on Ctrl-C); finished outputs and the targets are untouched."""
    for path in list(_PARTIAL):
        _remove_quietly(path)


def atomic_write(path, write, mode: str = "wb", *, encoding: str | None = None, newline: str | None = None):
    """Write a file atomically: ``write(f)`` fills a temporary file in the same folder, which is
    flushed, ``fsync``-ed and then replaces ``path`` (``os.replace``). On any error the temporary
    file is removed and ``path`` is untouched. ``encoding`` and ``newline`` are passed to
    :func:`open` (text modes). Returns ``path`` as a :class:`~pathlib.Path`."""
    p = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent if str(p.parent) else ".")
    _PARTIAL.add(tmp)
    try:
        os.chmod(tmp, default_file_mode())
        with os.fdopen(fd, mode, encoding=encoding, newline=newline) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
        _PARTIAL.discard(tmp)
    except BaseException:
        _remove_quietly(tmp)
        raise
    return p


def atomic_write_text(path, text: str, newline: str = "\n") -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (see :func:`atomic_write`), creating missing
    parent folders. ``newline`` translates each ``"\\n"`` written (as :func:`open`)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(p, lambda f: f.write(text), "w", encoding="utf-8", newline=newline)


@contextmanager
def atomic_path(path):
    """Context manager for writers that need a file name rather than a file object.

    Yields a temporary :class:`~pathlib.Path` in the folder of ``path`` (created if missing) with
    the same suffix (so tools that pick the format from the extension work) and mode
    :func:`default_file_mode`. When the block ends without error the temporary file replaces
    ``path`` (``os.replace``); on any error it is removed and ``path`` is untouched.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.stem}.", suffix=p.suffix, dir=p.parent)
    os.close(fd)
    _PARTIAL.add(tmp)
    try:
        os.chmod(tmp, default_file_mode())
        yield Path(tmp)
        os.replace(tmp, p)
        _PARTIAL.discard(tmp)
    except BaseException:
        _remove_quietly(tmp)
        raise


def atomic_savez(path, arrays: dict):
    """``numpy.savez`` of ``arrays`` to ``path``, atomically (see :func:`atomic_write`)."""
    import numpy as np

    return atomic_write(path, lambda f: np.savez(f, **arrays))


@contextmanager
def atomic_dir(path):
    """Context manager that yields a fresh temporary folder beside ``path``; on success it becomes
    ``path`` (an existing ``path`` is replaced only after the new folder is complete), on any error
    or interrupt it is removed and ``path`` is untouched."""
    import shutil

    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    tmp = Path(tempfile.mkdtemp(prefix=f".{p.name}.", suffix=".tmp", dir=parent))
    _PARTIAL.add(str(tmp))
    try:
        os.chmod(tmp, 0o777 & ~_umask())      # mkdtemp makes 0o700 folders
        yield tmp
        old = None
        if p.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{p.name}.", suffix=".old", dir=parent))
            os.rmdir(old)
            os.replace(p, old)
        os.replace(tmp, p)
        _PARTIAL.discard(str(tmp))
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        _remove_quietly(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
