"""Bounded reading of one ``.npz`` archive from an untrusted file (no pickle, no decompression bombs).

:class:`NpzArchive` opens the zip with :mod:`zipfile` and reads one ``.npy`` member at a time. A
member's ``.npy`` header (magic, version, ``{'descr', 'fortran_order', 'shape'}``) is parsed first
through a stream capped at :data:`HEADER_LIMIT` bytes (NumPy's own reader would read a declared
4 GiB header before checking its length); then the member's declared size (header + ``prod(shape)
* itemsize``) is checked against the zip directory and the archive's budgets *before* any data is
decompressed, and the data are read in :data:`CHUNK`-byte pieces into an array of exactly that
size, refusing a member that decompresses to more. Budgets:

* stored (uncompressed) members, as ``np.savez`` writes them, must physically lie in the file: the
  sum of their sizes in the zip directory may not exceed the file's size (so overlapping entries
  cannot multiply one block of data);
* deflated members (``np.savez_compressed``) may together expand to ``max_inflated_bytes``;
* no other compression method (bzip2 and LZMA decompress a whole read request at once, so a few
  KiB could expand to GiB before a counter sees it) and no encrypted member are accepted.

Every refusal raises :class:`ArchiveError` with a one-line message that does not name the file
(the caller adds it): ``corrupt or truncated model file (...)`` (:func:`corrupt`), ``model file
refused (...)`` for a safety cap (:func:`refused`), or ``not a posehmm model file (...)``. Lower-level failures (``zipfile.BadZipFile``, ``zlib.error``, ``EOFError``,
``ValueError`` from NumPy's header parser, ...) propagate for the caller to translate.
"""

from __future__ import annotations

import math
import os
import warnings
import zipfile
from dataclasses import dataclass

import numpy as np
from numpy.lib import format as npy_format

__all__ = ["ArchiveError", "corrupt", "refused", "ArrayHeader", "NpzArchive", "CHUNK", "HEADER_LIMIT",
           "NUMERIC_KINDS", "format_bytes"]

CHUNK = 1 << 20
"""Bytes decompressed per read while filling an array."""
HEADER_LIMIT = 6 + 2 + 4 + 10_000
"""Most bytes of a member's ``.npy`` magic, version, length field and header dict (NumPy's default
``max_header_size`` is 10 000 characters)."""
NUMERIC_KINDS = "biuf"
"""``dtype.kind`` letters an array member may have: bool, signed and unsigned int, float."""
_ZIP_MAGIC = b"PK"
_METHODS = (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED)


class ArchiveError(ValueError):
    """The archive, or one of its members, is not something a model file may hold (the message
    describes why and does not name the file)."""


def corrupt(detail: str) -> ArchiveError:
    """An :class:`ArchiveError` for a damaged or foreign file: ``corrupt or truncated model file (detail)``."""
    return ArchiveError(f"corrupt or truncated model file ({detail})")


def refused(detail: str) -> ArchiveError:
    """An :class:`ArchiveError` for a file over a safety cap: ``model file refused (detail)``."""
    return ArchiveError(f"model file refused ({detail})")


def format_bytes(n: int) -> str:
    """``n`` bytes as a short size in binary units (``'1 GiB'``, ``'3.5 MiB'``, ``'12 bytes'``)."""
    for unit, size in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size:
            value = n / size
            return f"{value:.0f} {unit}" if value == int(value) else f"{value:.1f} {unit}"
    return f"{n} bytes"


@dataclass(frozen=True)
class ArrayHeader:
    """A member's parsed ``.npy`` header: ``shape`` (a tuple of ints >= 0), ``dtype``,
    ``fortran_order`` and ``header_bytes`` (bytes before the data: magic, version, length, dict)."""

    shape: tuple[int, ...]
    dtype: np.dtype
    fortran_order: bool
    header_bytes: int

    @property
    def data_bytes(self) -> int:
        """Declared bytes of the array data: ``prod(shape) * itemsize`` (an exact Python int)."""
        return math.prod(self.shape) * self.dtype.itemsize

    @property
    def member_bytes(self) -> int:
        """Declared bytes of the whole decompressed member (header + data)."""
        return self.header_bytes + self.data_bytes


class _CappedStream:
    """A read-only view of a member stream that refuses to read past ``limit`` bytes in total
    (the check runs before the request is passed on, so an oversized request decompresses nothing)."""

    def __init__(self, raw, limit: int, what: str):
        self.raw, self.limit, self.what, self.count = raw, limit, what, 0

    def read(self, n: int = -1) -> bytes:
        if n is None or n < 0 or self.count + n > self.limit:
            raise refused(f"member {self.what!r} has a .npy header longer than {self.limit} bytes")
        data = self.raw.read(n)
        self.count += len(data)
        return data


def _read_header(stream: _CappedStream) -> ArrayHeader:
    """Parse the ``.npy`` magic and header dict from ``stream`` (format versions 1.0 and 2.0)."""
    version = npy_format.read_magic(stream)
    with warnings.catch_warnings():
        # NumPy warns (UserWarning) when it has to rewrite a Python 2 header; model files never hold
        # one, and under an "error" warnings filter the warning would escape as a foreign exception.
        warnings.simplefilter("error", UserWarning)
        try:
            if version == (1, 0):
                shape, fortran, dtype = npy_format.read_array_header_1_0(stream)
            elif version == (2, 0):
                shape, fortran, dtype = npy_format.read_array_header_2_0(stream)
            else:
                raise corrupt(f"member {stream.what!r} uses .npy format version {version[0]}.{version[1]}, "
                              "which model files never hold")
        except UserWarning as exc:
            raise corrupt(f"member {stream.what!r} has a legacy (Python 2) .npy header") from exc
    if any(n < 0 for n in shape):
        raise corrupt(f"member {stream.what!r} declares a negative shape {shape}")
    return ArrayHeader(tuple(shape), dtype, bool(fortran), stream.count)


def _refuse_objects(key: str, dtype: np.dtype) -> None:
    """Refuse a dtype holding Python objects (a pickle: never unpickled)."""
    if dtype.hasobject:
        raise corrupt(f"member {key!r} holds Python objects, which posehmm never writes and does not unpickle")


def _check_dtype(key: str, dtype: np.dtype, kinds: str) -> None:
    """Refuse object, structured, sub-array, empty, big-endian or non-``kinds`` dtypes."""
    _refuse_objects(key, dtype)
    if dtype.fields is not None or dtype.subdtype is not None or dtype.kind not in kinds:
        raise corrupt(f"member {key!r} has dtype {dtype}; expected "
                      f"{'a unicode string' if kinds == 'U' else 'a numeric (bool/int/uint/float) array'}")
    if dtype.itemsize == 0:
        raise corrupt(f"member {key!r} has the empty dtype {dtype.str}")
    if dtype.byteorder == ">" and not dtype.isnative:
        raise corrupt(f"member {key!r} has big-endian dtype {dtype.str}; model files are little-endian")


class NpzArchive:
    """An open ``.npz`` archive with bounded reads of its ``.npy`` members.

    Args:
        fileobj: a seekable binary file, opened by the caller (and closed by the caller).
        max_inflated_bytes: most decompressed bytes all deflated members read may declare together.
        max_members: most entries the zip directory may list.

    Raises:
        ArchiveError: not a zip file (the message says so), too many entries, duplicate names.
        zipfile.BadZipFile, OSError, ...: a zip file whose directory is corrupt or truncated.
    """

    def __init__(self, fileobj, *, max_inflated_bytes: int, max_members: int):
        fileobj.seek(0, os.SEEK_END)
        self.file_size = fileobj.tell()
        fileobj.seek(0)
        head = fileobj.read(len(_ZIP_MAGIC))
        fileobj.seek(0)
        if head != _ZIP_MAGIC:
            raise ArchiveError("not a posehmm model file (not a zip archive / .npz)")
        self._zip = zipfile.ZipFile(fileobj)          # BadZipFile here: a zip, but corrupt or truncated
        infos = self._zip.infolist()
        if len(infos) > max_members:
            raise refused(f"the archive lists {len(infos)} entries; a model file holds at most {max_members}")
        self._members: dict[str, zipfile.ZipInfo] = {}
        for info in infos:
            if info.filename.endswith(".npy"):
                key = info.filename[: -len(".npy")]
                if key in self._members:
                    raise corrupt(f"the archive holds member {key!r} twice")
                self._members[key] = info
        self.max_inflated_bytes = max_inflated_bytes
        self.inflated = 0      # declared bytes of the deflated members read so far
        self.physical = 0      # zip-directory (compressed) bytes of the members read so far

    def close(self) -> None:
        self._zip.close()

    def __enter__(self) -> "NpzArchive":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def keys(self) -> list[str]:
        """The ``.npy`` members' names without the suffix, in archive order (other entries are ignored)."""
        return list(self._members)

    def __contains__(self, key: str) -> bool:
        return key in self._members

    def read_array(self, key: str, *, shape: tuple[int, ...] | None = None, kinds: str = NUMERIC_KINDS,
                   max_bytes: int | None = None) -> np.ndarray:
        """Member ``key`` as a new writable array (memory of its own, in the stored C/Fortran order).

        Args:
            shape: if given, the declared shape must equal it (checked before any data are read).
            kinds: allowed ``dtype.kind`` letters (numeric by default).
            max_bytes: if given, the most decompressed bytes (header + data) the member may declare.

        Raises:
            ArchiveError: bad dtype or shape, over a budget, or a member that decompresses to more
                or fewer bytes than its header and the zip directory declare.
        """
        with self._open(key) as raw:
            header = _read_header(_CappedStream(raw, HEADER_LIMIT, key))
            _check_dtype(key, header.dtype, kinds)
            if shape is not None and header.shape != tuple(shape):
                raise ArchiveError(f"array {key!r} has shape {header.shape}, expected {tuple(shape)}")
            self._charge(key, self._members[key], header, max_bytes)
            return _read_data(raw, key, header)

    def refuse_objects(self) -> None:
        """Parse every member's ``.npy`` header (at most :data:`HEADER_LIMIT` bytes each, no data)
        and refuse the archive if any holds Python objects -- a pickle is refused whoever reads it."""
        for key in self._members:
            with self._open(key) as raw:
                _refuse_objects(key, _read_header(_CappedStream(raw, HEADER_LIMIT, key)).dtype)

    def _open(self, key: str):
        """The decompressing stream of member ``key``, after checking its method and encryption flag."""
        info = self._members[key]
        if info.flag_bits & 0x1:
            raise corrupt(f"member {key!r} is encrypted")
        if info.compress_type not in _METHODS:
            raise corrupt(f"member {key!r} uses zip compression method {info.compress_type}; "
                          "model files are stored or deflated")
        return self._zip.open(info)

    def read_text(self, key: str, *, max_bytes: int) -> str:
        """Member ``key``, a 0-d unicode array of at most ``max_bytes`` decompressed bytes, as a str."""
        a = self.read_array(key, shape=(), kinds="U", max_bytes=max_bytes)
        return str(a[()])

    def _charge(self, key: str, info: zipfile.ZipInfo, header: ArrayHeader, max_bytes: int | None) -> None:
        """Check a member's declared size against the zip directory and the budgets, then count it."""
        declared = header.member_bytes
        if max_bytes is not None and declared > max_bytes:
            raise refused(f"member {key!r} declares {format_bytes(declared)}, over the "
                          f"{format_bytes(max_bytes)} it may hold")
        if declared != info.file_size:
            raise corrupt(f"member {key!r} declares {declared} bytes in its .npy header but "
                          f"{info.file_size} in the zip directory")
        self.physical += info.compress_size
        if info.compress_size > self.file_size or self.physical > self.file_size:
            raise corrupt(f"member {key!r}: the members claim more bytes ({self.physical}) than the file "
                          f"holds ({self.file_size}); overlapping or lying zip entries")
        if info.compress_type == zipfile.ZIP_STORED:
            if declared > info.compress_size:
                raise corrupt(f"member {key!r} declares {declared} bytes but stores {info.compress_size}")
        else:
            self.inflated += declared
            if self.inflated > self.max_inflated_bytes:
                raise refused(f"member {key!r} declares {format_bytes(declared)}: compressed members would "
                              f"expand to {format_bytes(self.inflated)}, more than the "
                              f"{format_bytes(self.max_inflated_bytes)} a compressed model file may hold; "
                              "re-save it uncompressed with numpy.savez to load more")


def _read_data(raw, key: str, header: ArrayHeader) -> np.ndarray:
    """Read exactly ``header.data_bytes`` from ``raw`` into a new array and check nothing follows."""
    flat = np.empty(math.prod(header.shape), header.dtype)
    buf = flat.view(np.uint8)
    pos, total = 0, header.data_bytes
    while pos < total:
        chunk = raw.read(min(CHUNK, total - pos))
        if not chunk:
            raise corrupt(f"member {key!r} is truncated ({pos} of {total} data bytes)")
        buf[pos:pos + len(chunk)] = np.frombuffer(chunk, np.uint8)
        pos += len(chunk)
    if raw.read(1):                   # also makes zipfile verify the member's CRC-32 at its end
        raise corrupt(f"member {key!r} decompresses to more than its .npy header declares")
    return flat.reshape(header.shape, order="F" if header.fortran_order else "C")
