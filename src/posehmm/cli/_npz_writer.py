"""A ``.npz`` written piece by piece, for arrays too large to hold at once (``posehmm sample``).

:class:`NpzStreamWriter` takes each array either whole (:meth:`~NpzStreamWriter.add`) or as
chunks along its first axis (:meth:`~NpzStreamWriter.append`, in order), and writes the same
archive :func:`numpy.savez` writes for the concatenated arrays: one stored (uncompressed)
``NAME.npy`` member per array, in the order the names first appear, each with the ``.npy``
header :func:`numpy.save` gives it (format 1.0, or 2.0 when the header needs it), so
``np.load(path, allow_pickle=False)`` reads it and every array is equal, value for value, to what
``np.savez`` of the whole arrays stores.

A zip archive holds one member after another and a member cannot be added to once the next one
has started, while the chunks of several arrays arrive interleaved (a chunk of ``x``, then of
``channels``, ...). So each appended array is spooled to a raw file beside ``path`` (a hidden
``.NAME.*.spool``, removed as soon as it is copied in) and the archive is assembled from the
spools by :meth:`~NpzStreamWriter.close`, a block at a time: memory stays at one chunk plus a
copy buffer, the disk briefly holds the appended data twice. Small arrays given whole are kept in
memory until then. Members use ZIP64 (``allowZip64``, ``force_zip64``), so a member may pass
4 GiB.

The writer writes ``path`` in place: it is meant for a path inside a temporary folder or file
that the caller renames into place when complete (:func:`posehmm._files.atomic_dir`). The file is
flushed and ``fsync``-ed before it is closed. On an error (or :meth:`~NpzStreamWriter.abort`, or
leaving a ``with`` block by an exception) the spools and the partial ``path`` are removed.

Plain NumPy and the standard library: no JAX.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import zipfile
from pathlib import Path

import numpy as np

__all__ = ["NpzStreamWriter"]

_COPY_BLOCK = 16 * 2 ** 20
"""Bytes copied from a spool into the archive at a time."""


class _Spool:
    """One appended array: a raw C-order file of its chunks, their dtype and trailing shape."""

    def __init__(self, folder: Path, name: str, dtype: np.dtype, tail: tuple[int, ...]):
        fd, path = tempfile.mkstemp(prefix=f".{name}.", suffix=".spool", dir=folder)
        self.file = os.fdopen(fd, "wb")
        self.path = Path(path)
        self.dtype, self.tail, self.rows = dtype, tail, 0

    def write(self, chunk: np.ndarray) -> None:
        self.file.write(memoryview(np.ascontiguousarray(chunk)).cast("B"))
        self.rows += chunk.shape[0]

    def discard(self) -> None:
        if not self.file.closed:
            self.file.close()
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass


class NpzStreamWriter:
    """Write ``path`` as a ``.npz`` of arrays given whole or in chunks along their first axis.

    Example::

        with NpzStreamWriter(tmp / "samples.npz") as npz:
            for chunk in chunks:
                npz.append("x", chunk)               # (k, T, D) pieces, in order
            npz.add("frame_rate", np.array(30.0))
        # closed: written, flushed, fsync-ed

    Args:
        path: the file to write (created or truncated; its folder must exist).
    """

    def __init__(self, path):
        self.path = Path(path)
        self._order: list[str] = []               # member names, first appearance first
        self._whole: dict[str, np.ndarray] = {}
        self._spools: dict[str, _Spool] = {}
        self._closed = False
        self._file = open(self.path, "wb")

    # -- filling --------------------------------------------------------------------------------

    def add(self, name: str, array) -> None:
        """Array ``name`` whole (kept in memory until :meth:`close`: meant for small arrays)."""
        self._new_name(name)
        self._whole[name] = np.asanyarray(array)
        self._order.append(name)

    def append(self, name: str, chunk) -> None:
        """The next rows of array ``name`` (``chunk`` ``(k, ...)``: the rows after those appended so
        far; dtype and trailing shape as the first chunk's)."""
        chunk = np.asarray(chunk)
        if chunk.ndim < 1:
            raise ValueError(f"append({name!r}): a chunk needs a leading axis, got a 0-d array")
        spool = self._spools.get(name)
        if spool is None:
            self._new_name(name)
            if chunk.dtype.hasobject:
                raise ValueError(f"append({name!r}): object arrays cannot be written without pickle")
            spool = self._spools[name] = _Spool(self.path.parent, name, chunk.dtype, chunk.shape[1:])
            self._order.append(name)
        elif chunk.dtype != spool.dtype or chunk.shape[1:] != spool.tail:
            raise ValueError(f"append({name!r}): chunk of dtype {chunk.dtype} and shape {chunk.shape} after "
                             f"chunks of dtype {spool.dtype} and shape (k, {', '.join(map(str, spool.tail))})")
        spool.write(chunk)

    def _new_name(self, name: str) -> None:
        if self._closed:
            raise ValueError(f"{self.path} is already closed")
        if not isinstance(name, str) or not name or "/" in name:
            raise ValueError(f"array names must be non-empty strings without '/', got {name!r}")
        if name in self._whole or name in self._spools:
            raise ValueError(f"array {name!r} was already given")

    # -- finishing ------------------------------------------------------------------------------

    def close(self) -> Path:
        """Assemble the archive from what was given, flush and ``fsync`` it; returns ``path``.
        On an error everything written is removed (see :meth:`abort`)."""
        if self._closed:
            return self.path
        try:
            for spool in self._spools.values():
                spool.file.close()
            with zipfile.ZipFile(self._file, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
                for name in self._order:
                    if name in self._whole:
                        self._write_whole(zf, name, self._whole.pop(name))
                    else:
                        self._write_spool(zf, name, self._spools.pop(name))
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
            self._closed = True
        except BaseException:
            self.abort()
            raise
        return self.path

    def abort(self) -> None:
        """Remove the spools and the partial file (nothing stays of an unfinished archive)."""
        self._closed = True
        for spool in self._spools.values():
            spool.discard()
        self._spools.clear()
        self._whole.clear()
        if not self._file.closed:
            self._file.close()
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass

    def __enter__(self) -> "NpzStreamWriter":
        return self

    def __exit__(self, kind, value, tb) -> bool:
        if kind is None:
            self.close()
        else:
            self.abort()
        return False

    # -- members --------------------------------------------------------------------------------

    @staticmethod
    def _write_whole(zf: zipfile.ZipFile, name: str, array: np.ndarray) -> None:
        with zf.open(name + ".npy", "w", force_zip64=True) as member:
            np.lib.format.write_array(member, array, allow_pickle=False)

    @staticmethod
    def _write_spool(zf: zipfile.ZipFile, name: str, spool: _Spool) -> None:
        header = {"descr": np.lib.format.dtype_to_descr(spool.dtype), "fortran_order": False,
                  "shape": (spool.rows,) + tuple(spool.tail)}
        try:
            with zf.open(name + ".npy", "w", force_zip64=True) as member:
                _write_header(member, header)
                with open(spool.path, "rb") as raw:
                    shutil.copyfileobj(raw, member, _COPY_BLOCK)
        finally:
            spool.discard()


def _write_header(fp, header: dict) -> None:
    """The ``.npy`` header :func:`numpy.save` writes: format 1.0, or 2.0 when 1.0 cannot hold it."""
    try:
        np.lib.format.write_array_header_1_0(fp, header)
    except ValueError:
        np.lib.format.write_array_header_2_0(fp, header)
