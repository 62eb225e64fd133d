"""File-system helpers shared by every writer: atomic files and folders, and a command's outputs
as one transaction.

Every writer goes through :func:`atomic_write`, :func:`atomic_path` or :func:`atomic_dir`: the
content is written under a temporary name beside the target, flushed and ``fsync``-ed, and only
then renamed into place. An output path that is a symbolic link stays a link: the file or folder it
points to is what gets replaced.

Inside :func:`transaction` (the command line runs every command in one) the final renames of the
*claimed* outputs (:func:`claim`) are deferred: they happen together in :func:`commit`, with
SIGINT, SIGTERM and SIGHUP held back, so an interrupted or failed command leaves none of its
outputs, and a folder being replaced is never missing (an exchange rename where the kernel has
one). A claim is an exclusive lock on a hidden file beside the output (``.NAME.posehmm-claim``,
holding the writer's process id) kept for the whole run: a second process writing the same output
is refused at once, and the lock of a process that died goes with it.
"""

from __future__ import annotations

import os
import shutil
import signal
import tempfile
from contextlib import contextmanager
from pathlib import Path

CLAIM_SUFFIX = ".posehmm-claim"
HELD_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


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
            shutil.rmtree(path, ignore_errors=True)
        else:
            os.unlink(path)
    except OSError:
        pass
    _PARTIAL.discard(str(path))


def remove_partial_outputs() -> None:
    """Remove every temporary output still being written, deferred ones included, and release the
    claims (for a process that must exit at once, e.g. the command line on a signal); finished
    outputs and the targets are untouched."""
    for path in list(_PARTIAL):
        _remove_quietly(path)
    if _ACTIVE is not None:
        _ACTIVE.release()


def output_target(path) -> Path:
    """Where writing ``path`` lands: ``path`` itself, or for a symbolic link (dangling or not) the
    file or folder it points to, so the link stays a link."""
    p = Path(path)
    return Path(os.path.realpath(p)) if os.path.islink(p) else p


def _fsync_dir(folder) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _parent(p: Path) -> Path:
    return p.parent if str(p.parent) else Path(".")


def atomic_write(path, write, mode: str = "wb", *, encoding: str | None = None, newline: str | None = None):
    """Write a file atomically: ``write(f)`` fills a temporary file in the same folder, which is
    flushed, ``fsync``-ed and then replaces ``path`` (``os.replace``; deferred to :func:`commit`
    for a claimed output). On any error the temporary file is removed and ``path`` is untouched.
    ``encoding`` and ``newline`` are passed to :func:`open` (text modes). Returns ``path`` as a
    :class:`~pathlib.Path`."""
    p = Path(path)
    target = output_target(p)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=_parent(target))
    _PARTIAL.add(tmp)
    try:
        os.chmod(tmp, default_file_mode())
        with os.fdopen(fd, mode, encoding=encoding, newline=newline) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        _put_in_place(tmp, target, folder=False)
    except BaseException:
        _remove_quietly(tmp)
        raise
    return p


def atomic_write_text(path, text: str, newline: str = "\n") -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (see :func:`atomic_write`), creating missing
    parent folders. ``newline`` translates each ``"\\n"`` written (as :func:`open`)."""
    p = Path(path)
    output_target(p).parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(p, lambda f: f.write(text), "w", encoding="utf-8", newline=newline)


@contextmanager
def atomic_path(path):
    """Context manager for writers that need a file name rather than a file object.

    Yields a temporary :class:`~pathlib.Path` in the folder of ``path`` (created if missing) with
    the same suffix (so tools that pick the format from the extension work) and mode
    :func:`default_file_mode`. When the block ends without error the temporary file is
    ``fsync``-ed and replaces ``path`` (deferred to :func:`commit` for a claimed output); on any
    error it is removed and ``path`` is untouched.
    """
    target = output_target(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=target.suffix, dir=target.parent)
    os.close(fd)
    _PARTIAL.add(tmp)
    try:
        os.chmod(tmp, default_file_mode())
        yield Path(tmp)
        fsync_file(tmp)
        _put_in_place(tmp, target, folder=False)
    except BaseException:
        _remove_quietly(tmp)
        raise


def fsync_file(path) -> None:
    """Flush the data of the file at ``path`` to the disk (``fsync``), before it is renamed into place."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_savez(path, arrays: dict):
    """``numpy.savez`` of ``arrays`` to ``path``, atomically (see :func:`atomic_write`)."""
    import numpy as np

    return atomic_write(path, lambda f: np.savez(f, **arrays))


@contextmanager
def atomic_dir(path):
    """Context manager that yields a fresh temporary folder beside ``path``; on success it becomes
    ``path`` (an existing folder is exchanged for it in one step, :func:`replace_folder`; deferred to
    :func:`commit` for a claimed output), on any error or interrupt it is removed and ``path`` is
    untouched. The files written into the folder are ``fsync``-ed before it is renamed."""
    target = output_target(path)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=_parent(target)))
    _PARTIAL.add(str(tmp))
    try:
        os.chmod(tmp, 0o777 & ~_umask())      # mkdtemp makes 0o700 folders
        yield tmp
        _fsync_tree(tmp)
        _put_in_place(str(tmp), target, folder=True)
    except BaseException:
        _remove_quietly(tmp)
        raise


def _fsync_tree(folder: Path) -> None:
    for root, dirs, files in os.walk(folder):
        for name in files:
            try:
                fsync_file(os.path.join(root, name))
            except OSError:
                pass
        _fsync_dir(root)


@contextmanager
def signals_held():
    """Hold back SIGINT, SIGTERM and SIGHUP for the block (main thread only): a signal arriving
    inside is delivered, to whatever handler was installed, when the block ends."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    previous = {s: signal.signal(s, lambda signum, _frame: got.append(signum)) for s in HELD_SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, signal.SIG_DFL if handler is None else handler)
        if got:
            signal.raise_signal(got[0])


def _exchange(a: str, b: str) -> bool:
    """Swap the paths ``a`` and ``b`` in one step (Linux ``renameat2(RENAME_EXCHANGE)``); False where
    the kernel, C library or file system has no such call."""
    import sys

    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        renameat2 = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_fdcwd, rename_exchange = -100, 2
    if renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0:
        return True
    err = ctypes.get_errno()
    import errno

    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), b)


def replace_folder(new, target) -> None:
    """Make the folder ``new`` be ``target``; an existing ``target`` folder is exchanged with it in one
    step (or, without an exchange call, moved aside and replaced with the signals held back), then
    removed. At no point is ``target`` missing or a mix of old and new files."""
    new, target = str(new), str(target)
    with signals_held():
        if not os.path.isdir(target) or os.path.islink(target):
            os.replace(new, target)
            _PARTIAL.discard(new)
            return
        if _exchange(new, target):
            old = new                         # the old folder now sits at the temporary name
        else:
            old = tempfile.mkdtemp(prefix=f".{os.path.basename(target)}.", suffix=".old", dir=os.path.dirname(target))
            os.rmdir(old)
            os.replace(target, old)
            os.replace(new, target)
            _PARTIAL.discard(new)
        _PARTIAL.add(old)
        _fsync_dir(os.path.dirname(target) or ".")
        _remove_quietly(old)


def _put_in_place(tmp: str, target: Path, *, folder: bool) -> None:
    if _ACTIVE is not None and _ACTIVE.defers(target):
        _ACTIVE.defer(tmp, target, folder)
        return
    if folder:
        replace_folder(tmp, target)
    else:
        os.replace(tmp, target)
        _PARTIAL.discard(tmp)
        _fsync_dir(_parent(target))


# ------------------------------------------------------------------ a command's outputs, one transaction

class OutputClaimedError(OSError):
    """Another live process is writing the same output (its claim is held)."""


class Transaction:
    """The outputs of one command: claimed at the start (:meth:`claim`), written under temporary
    names, and put in place together by :meth:`commit` (:meth:`abort` removes them instead)."""

    def __init__(self):
        self.claims: dict[str, int] = {}          # real target path -> fd of its claim file
        self.claim_files: dict[str, str] = {}
        self.flags: dict[str, str] = {}           # real target path -> the option that named it
        self.deferred: set[str] = set()           # the claimed targets whose writes wait for the commit
        self.pending: dict[str, tuple[str, bool]] = {}   # real target path -> (temporary path, folder)
        self.committed = False

    @staticmethod
    def _key(target) -> str:
        return os.path.realpath(target)

    def defers(self, target) -> bool:
        return not self.committed and self._key(target) in self.deferred

    def defer(self, tmp: str, target, folder: bool) -> None:
        key = self._key(target)
        previous = self.pending.get(key)
        if previous is not None and previous[0] != tmp:
            _remove_quietly(previous[0])
        self.pending[key] = (tmp, folder)

    def staged(self, path) -> Path:
        """Where the content of output ``path`` is now: its temporary name until :meth:`commit`."""
        hit = self.pending.get(self._key(output_target(path)))
        return Path(hit[0]) if hit else Path(path)

    def claim(self, path, flag: str = "output", *, defer: bool = True) -> Path:
        """Claim output ``path`` (its target, for a link) for this process until :meth:`commit` or
        :meth:`release`; with ``defer``, writes to it wait for :meth:`commit`. Raises
        :class:`OutputClaimedError` naming the process that holds it (or an output of its folders or
        inside it), or when this command already names the same output, or one inside the other."""
        target = output_target(path)
        key = self._key(target)
        if key in self.claims and self.flags.get(key) == flag:
            return target
        for other, other_flag in self.flags.items():
            if other == key:
                raise OutputClaimedError(f"{flag} {path} names the same output as {other_flag}; give each its own path")
            if key.startswith(other.rstrip(os.sep) + os.sep) or other.startswith(key.rstrip(os.sep) + os.sep):
                raise OutputClaimedError(f"{flag} {path} and {other_flag} {other} lie one inside the other; "
                                         "give outputs that do not overlap")
        try:
            import fcntl
        except ImportError:                  # no advisory locks (Windows): no claims
            return target
        _check_foreign_claims(key, flag, path)
        claim_file = _claim_file(key)
        while True:
            try:
                fd = os.open(claim_file, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise OSError(exc.errno, f"{flag} {path}: cannot write beside it ({exc.strerror})",
                              os.path.dirname(key)) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                owner = os.read(fd, 64).decode("ascii", "replace").strip() or "unknown"
                os.close(fd)
                raise OutputClaimedError(f"{flag} {path} is being written by another posehmm process (pid {owner}); "
                                         "wait for it to finish or choose another name") from None
            except OSError:
                os.close(fd)
                raise
            try:
                same = os.stat(claim_file).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)                     # the previous owner removed it meanwhile: try again
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self.claims[key] = fd
        self.claim_files[key] = claim_file
        self.flags[key] = flag
        if defer:
            self.deferred.add(key)
        return target

    def commit(self) -> None:
        """Put every deferred output in place, with the signals held back, then release the claims."""
        with signals_held():
            for key, (_, folder) in self.pending.items():      # nothing is renamed unless all can be
                if folder and os.path.lexists(key) and not os.path.isdir(key):
                    raise OSError(20, "the output folder is now a file; nothing was written", key)
                if not folder and os.path.isdir(key):
                    raise OSError(21, "the output is now a folder; nothing was written", key)
            for key, (tmp, folder) in list(self.pending.items()):
                try:
                    if folder:
                        replace_folder(tmp, key)
                    else:
                        os.replace(tmp, key)
                        _PARTIAL.discard(tmp)
                except OSError as exc:
                    raise OSError(exc.errno, exc.strerror, key) from None
                del self.pending[key]
            for folder in {os.path.dirname(k) for k in self.claims}:
                _fsync_dir(folder)
            self.committed = True
            self.release()

    def abort(self) -> None:
        """Remove every deferred output and release the claims."""
        for tmp, _ in self.pending.values():
            _remove_quietly(tmp)
        self.pending.clear()
        self.release()

    def release(self) -> None:
        for key, fd in list(self.claims.items()):
            try:
                os.unlink(self.claim_files[key])
            except OSError:
                pass
            try:
                os.close(fd)
            except OSError:
                pass
        self.claims.clear()
        self.claim_files.clear()
        self.flags.clear()
        self.deferred.clear()


def _claim_file(key: str) -> str:
    return os.path.join(os.path.dirname(key), f".{os.path.basename(key)}{CLAIM_SUFFIX}")


def _holder(claim_file: str) -> str | None:
    """The pid in ``claim_file`` if a live process holds its lock, else None."""
    import fcntl

    try:
        fd = os.open(claim_file, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return os.read(fd, 64).decode("ascii", "replace").strip() or "unknown"
    except OSError:
        return None
    finally:
        os.close(fd)                         # closing drops a lock we got
    return None


def _check_foreign_claims(key: str, flag: str, path) -> None:
    """Refuse an output inside a folder another process is writing, or a folder holding one of its outputs."""
    folder = os.path.dirname(key)
    while folder and folder != os.path.dirname(folder):
        pid = _holder(_claim_file(folder))
        if pid is not None:
            raise OutputClaimedError(f"{flag} {path} is inside {folder}, which another posehmm process (pid {pid}) "
                                     "is writing; wait for it to finish or choose another place")
        folder = os.path.dirname(folder)
    if os.path.isdir(key) and not os.path.islink(key):
        for root, _, names in os.walk(key):
            for name in names:
                if name.endswith(CLAIM_SUFFIX):
                    pid = _holder(os.path.join(root, name))
                    if pid is not None:
                        raise OutputClaimedError(f"{flag} {path} holds an output another posehmm process (pid {pid}) "
                                                 "is writing; wait for it to finish or choose another place")


_ACTIVE: Transaction | None = None


@contextmanager
def transaction():
    """Run a block as one transaction (see the module docstring): yields the :class:`Transaction`;
    on success its outputs are committed, on any error or interrupt removed. Not reentrant."""
    global _ACTIVE
    if _ACTIVE is not None:
        raise RuntimeError("a file transaction is already active")
    t = Transaction()
    _ACTIVE = t
    try:
        yield t
        t.commit()
    except BaseException:
        t.abort()
        raise
    finally:
        _ACTIVE = None


def active_transaction() -> Transaction | None:
    """The :class:`Transaction` of the running command, or None (plain library use)."""
    return _ACTIVE


def claim(path, flag: str = "output", *, defer: bool = True) -> Path:
    """Claim output ``path`` in the active transaction (a no-op outside one); returns its target.
    ``defer=False`` only locks it (a folder written as the command runs, e.g. a resume checkpoint)."""
    return _ACTIVE.claim(path, flag, defer=defer) if _ACTIVE is not None else output_target(path)


def commit_outputs() -> None:
    """Commit the active transaction now (e.g. before opening an output in a browser); a no-op outside one."""
    if _ACTIVE is not None:
        _ACTIVE.commit()


def staged(path) -> Path:
    """Where output ``path``'s content is now (its temporary name until the transaction commits)."""
    return _ACTIVE.staged(path) if _ACTIVE is not None else Path(path)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
