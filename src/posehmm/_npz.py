"""Bounded reading of one ``.npz`` archive from an untrusted file (no pickle, no decompression bombs).

Used by the model-file reader (:func:`posehmm.models.io.read_model_file`) and the HHMM-A resume
checkpoint (:func:`posehmm.learn.adversarial.checkpoint.load_checkpoint`); it imports only NumPy
and the standard library, so every layer may use it.

:class:`NpzArchive` first reads the zip's end-of-central-directory record itself
(:func:`read_directory_end`, the last 22 bytes to 64 KiB of the file) and walks the central
directory's fixed-size entry headers, so an archive listing more than ``max_members`` entries, or
whose directory is over :data:`MAX_DIRECTORY_BYTES` or larger than the file, is refused before
:class:`zipfile.ZipFile` parses the directory (it builds a Python object per entry: a million
entries took 648 MB and 10 s). It then reads one ``.npy`` member at a time. A member's ``.npy``
header (magic, version, ``{'descr', 'fortran_order', 'shape'}``) is parsed first through a stream
capped at :data:`HEADER_LIMIT` bytes (NumPy's own reader would read a declared 4 GiB header before
checking its length); the declared shape and dtype are compared with what the caller expects, and
the member's declared size (header + ``prod(shape) * itemsize``) is checked against the zip
directory and the archive's budgets *before* any data is decompressed; the data are then read in
:data:`CHUNK`-byte pieces into an array of exactly that size, refusing a member that decompresses
to more. Budgets:

* stored (uncompressed) members, as ``np.savez`` writes them, must physically lie in the file: the
  sum of their sizes in the zip directory may not exceed the file's size (so overlapping entries
  cannot multiply one block of data);
* deflated members (``np.savez_compressed``) may together expand to ``max_inflated_bytes``;
* no other compression method (bzip2 and LZMA decompress a whole read request at once, so a few
  KiB could expand to GiB before a counter sees it) and no encrypted member are accepted.

Every refusal raises :class:`ArchiveError`, whose message does not name the file (the caller adds
it) and names the archive by the ``noun`` the caller gave (``"model file"`` by default):
``corrupt or truncated model file (...)`` (:func:`corrupt`), ``model file refused (...)`` for a
safety cap (:func:`refused`), or ``not a posehmm model file (...)`` (:func:`foreign`);
:meth:`ArchiveError.describe` renders it for another noun. Lower-level failures
(``zipfile.BadZipFile``, ``zlib.error``, ``EOFError``, ``ValueError`` from NumPy's header parser,
...: :data:`READ_FAILURES`) propagate for the caller to translate.
"""

from __future__ import annotations

import math
import os
import struct
import warnings
import zipfile
import zlib
from dataclasses import dataclass

import numpy as np
from numpy.lib import format as npy_format

__all__ = ["ArchiveError", "corrupt", "refused", "foreign", "ArrayHeader", "DirectoryEnd", "NpzArchive",
           "read_directory_end", "CHUNK", "HEADER_LIMIT", "MAX_DIRECTORY_BYTES", "NUMERIC_KINDS", "READ_FAILURES",
           "format_bytes"]

CHUNK = 1 << 20
"""Bytes decompressed per read while filling an array."""
HEADER_LIMIT = 6 + 2 + 4 + 10_000
"""Most bytes of a member's ``.npy`` magic, version, length field and header dict (NumPy's default
``max_header_size`` is 10 000 characters)."""
MAX_DIRECTORY_BYTES = 64 << 20
"""Most bytes the zip's central directory may declare (posehmm's archives list at most a few
thousand short names: well under 1 MiB)."""
NUMERIC_KINDS = "biuf"
"""``dtype.kind`` letters an array member may have: bool, signed and unsigned int, float."""
READ_FAILURES = (zipfile.BadZipFile, zlib.error, EOFError, ValueError, KeyError, IndexError, struct.error,
                 NotImplementedError, RuntimeError, OverflowError, MemoryError, RecursionError, OSError)
"""What the zip / ``.npy`` layers may raise on a hostile or damaged file (after it was opened)."""
_ZIP_MAGIC = b"PK"
_METHODS = (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED)
_EOCD = struct.Struct("<4s4H2LH")             # end of central directory: 22 bytes
_EOCD64_LOCATOR = struct.Struct("<4sLQL")      # 20 bytes, just before the EOCD
_EOCD64 = struct.Struct("<4sQ2H2L4Q")          # 56 bytes, just before the locator
_CENTRAL = struct.Struct("<4s4B4HL2L5H2L")     # one central-directory entry's fixed part: 46 bytes
_EOCD_SIG, _EOCD64_LOCATOR_SIG, _EOCD64_SIG, _CENTRAL_SIG = b"PK\x05\x06", b"PK\x06\x07", b"PK\x06\x06", b"PK\x01\x02"


class ArchiveError(ValueError):
    """The archive, or one of its members, is not something it may hold. ``detail`` says why (it
    does not name the file); ``category`` is ``"corrupt"``, ``"refused"``, ``"foreign"`` or None
    (``str(error)`` is then ``detail`` alone)."""

    def __init__(self, detail: str, category: str | None = None, noun: str = "model file"):
        self.detail, self.category = detail, category
        super().__init__(self.describe(noun))

    def describe(self, noun: str = "model file") -> str:
        """The one-line message for an archive called ``noun`` (``"model file"``, ``"checkpoint"``, ...)."""
        if self.category == "corrupt":
            return f"corrupt or truncated {noun} ({self.detail})"
        if self.category == "refused":
            return f"{noun} refused ({self.detail})"
        if self.category == "foreign":
            return f"not a posehmm {noun} ({self.detail})"
        return self.detail


def corrupt(detail: str) -> ArchiveError:
    """An :class:`ArchiveError` for a damaged or foreign file: ``corrupt or truncated model file (detail)``."""
    return ArchiveError(detail, "corrupt")


def refused(detail: str) -> ArchiveError:
    """An :class:`ArchiveError` for a file over a safety cap: ``model file refused (detail)``."""
    return ArchiveError(detail, "refused")


def foreign(detail: str) -> ArchiveError:
    """An :class:`ArchiveError` for a file of another kind: ``not a posehmm model file (detail)``."""
    return ArchiveError(detail, "foreign")


def format_bytes(n: int) -> str:
    """``n`` bytes as a short size in binary units (``'1 GiB'``, ``'3.5 MiB'``, ``'12 bytes'``)."""
    for unit, size in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size:
            value = n / size
            return f"{value:.0f} {unit}" if value == int(value) else f"{value:.1f} {unit}"
    return f"{n} bytes"


# --------------------------------------------------------------------------- the zip directory


@dataclass(frozen=True)
class DirectoryEnd:
    """What a zip's end-of-central-directory record declares, as :mod:`zipfile` will read it:
    ``entries`` (the total count), ``size`` (bytes of the central directory) and ``start`` (where
    the directory begins: the record's own position less ``size``, as :mod:`zipfile` computes it,
    whatever offset the record claims); ``zip64`` when a ZIP64 record supplied them."""

    entries: int
    size: int
    start: int
    zip64: bool


def read_directory_end(fileobj, file_size: int) -> DirectoryEnd | None:
    """The end-of-central-directory record of the zip in ``fileobj`` (``file_size`` bytes), found
    the way :mod:`zipfile` finds it (the last 22 bytes, else the last signature within the final
    22 + 65 535 bytes), with the ZIP64 record's counts when its locator precedes it; None when
    there is no complete record (:mod:`zipfile` then says the file is not a zip)."""
    if file_size < _EOCD.size:
        return None
    fileobj.seek(file_size - _EOCD.size)
    data = fileobj.read(_EOCD.size)
    if data[:4] == _EOCD_SIG and data[-2:] == b"\x00\x00":
        where = file_size - _EOCD.size
    else:
        tail_start = max(file_size - (1 << 16) - _EOCD.size, 0)
        fileobj.seek(tail_start)
        tail = fileobj.read(file_size - tail_start)
        i = tail.rfind(_EOCD_SIG)
        if i < 0 or len(tail) - i < _EOCD.size:
            return None
        data, where = tail[i:i + _EOCD.size], tail_start + i
    _, _, _, _, entries, size, _, _ = _EOCD.unpack(data)
    if where >= _EOCD64_LOCATOR.size + _EOCD64.size:
        fileobj.seek(where - _EOCD64_LOCATOR.size - _EOCD64.size)
        block = fileobj.read(_EOCD64.size + _EOCD64_LOCATOR.size)
        if block[_EOCD64.size:_EOCD64.size + 4] == _EOCD64_LOCATOR_SIG and block[:4] == _EOCD64_SIG:
            fields = _EOCD64.unpack(block[:_EOCD64.size])
            return DirectoryEnd(fields[7], fields[8], where - _EOCD64_LOCATOR.size - _EOCD64.size - fields[8], True)
    return DirectoryEnd(entries, size, where - size, False)


def _check_directory(fileobj, file_size: int, max_members: int, max_directory_bytes: int, noun: str) -> None:
    """Refuse, before :class:`zipfile.ZipFile` parses it, a central directory over ``max_directory_bytes``
    or larger than the file, or one listing (by its count, or by walking its entries' fixed-size
    headers the way :mod:`zipfile` will) more than ``max_members`` entries."""
    end = read_directory_end(fileobj, file_size)
    if end is None:
        return                                          # zipfile reports the missing record
    if end.entries > max_members:
        raise refused(f"the archive lists {end.entries} entries; a {noun} holds at most {max_members}")
    if end.size > file_size or end.start < 0:
        raise corrupt(f"the zip directory declares {end.size} bytes; the file holds {file_size}")
    if end.size > max_directory_bytes:
        raise refused(f"the zip directory declares {format_bytes(end.size)}, over the "
                      f"{format_bytes(max_directory_bytes)} an archive's directory may hold")
    pos, stop, count = end.start, end.start + end.size, 0
    while pos < stop:                                   # as zipfile's loop: one entry per fixed header
        fileobj.seek(pos)
        head = fileobj.read(_CENTRAL.size)
        if len(head) != _CENTRAL.size or head[:4] != _CENTRAL_SIG:
            return                                      # zipfile reports the damage
        count += 1
        if count > max_members:
            raise refused(f"the archive lists more than {max_members} entries; a {noun} holds at most "
                          f"{max_members}")
        name, extra, comment = struct.unpack_from("<3H", head, 28)
        pos += _CENTRAL.size + name + extra + comment


# --------------------------------------------------------------------------- members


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
        # NumPy warns (UserWarning) when it has to rewrite a Python 2 header; posehmm never writes
        # one, and under an "error" warnings filter the warning would escape as a foreign exception.
        warnings.simplefilter("error", UserWarning)
        try:
            if version == (1, 0):
                shape, fortran, dtype = npy_format.read_array_header_1_0(stream)
            elif version == (2, 0):
                shape, fortran, dtype = npy_format.read_array_header_2_0(stream)
            else:
                raise corrupt(f"member {stream.what!r} uses .npy format version {version[0]}.{version[1]}, "
                              "which posehmm never writes")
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
        raise corrupt(f"member {key!r} has big-endian dtype {dtype.str}; posehmm's files are little-endian")


class NpzArchive:
    """An open ``.npz`` archive with bounded reads of its ``.npy`` members.

    Args:
        fileobj: a seekable binary file, opened by the caller (and closed by the caller).
        max_inflated_bytes: most decompressed bytes all deflated members read may declare together.
        max_members: most entries the zip directory may list (checked from the directory's end
            record and fixed-size entry headers before :mod:`zipfile` parses it).
        max_directory_bytes: most bytes the central directory may declare.
        noun: what the archive is called inside messages (``"model file"``, ``"checkpoint"``).

    Raises:
        ArchiveError: not a zip file (the message says so), too many entries, a directory over its
            cap or larger than the file, duplicate names.
        zipfile.BadZipFile, OSError, ...: a zip file whose directory is corrupt or truncated.
    """

    def __init__(self, fileobj, *, max_inflated_bytes: int, max_members: int,
                 max_directory_bytes: int = MAX_DIRECTORY_BYTES, noun: str = "model file"):
        fileobj.seek(0, os.SEEK_END)
        self.file_size = fileobj.tell()
        fileobj.seek(0)
        head = fileobj.read(len(_ZIP_MAGIC))
        if head != _ZIP_MAGIC:
            raise foreign("not a zip archive / .npz")
        self.noun = noun
        _check_directory(fileobj, self.file_size, max_members, max_directory_bytes, noun)
        fileobj.seek(0)
        self._zip = zipfile.ZipFile(fileobj)          # BadZipFile here: a zip, but corrupt or truncated
        infos = self._zip.infolist()
        if len(infos) > max_members:
            self._zip.close()
            raise refused(f"the archive lists {len(infos)} entries; a {noun} holds at most {max_members}")
        self._members: dict[str, zipfile.ZipInfo] = {}
        for info in infos:
            if info.filename.endswith(".npy"):
                key = info.filename[: -len(".npy")]
                if key in self._members:
                    self._zip.close()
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

    def header(self, key: str, *, shape: tuple[int, ...] | None = None, dtype=None, kinds: str = NUMERIC_KINDS,
               max_bytes: int | None = None) -> ArrayHeader:
        """Member ``key``'s parsed ``.npy`` header (at most :data:`HEADER_LIMIT` bytes decompressed, no
        data), checked as :meth:`read_array` checks it (nothing is charged to the budgets)."""
        with self._open(key) as raw:
            return self._checked_header(raw, key, shape, dtype, kinds, max_bytes)

    def read_array(self, key: str, *, shape: tuple[int, ...] | None = None, dtype=None,
                   kinds: str = NUMERIC_KINDS, max_bytes: int | None = None) -> np.ndarray:
        """Member ``key`` as a new writable array (memory of its own, in the stored C/Fortran order).

        Args:
            shape: if given, the declared shape must equal it (checked before any data are read).
            dtype: if given, the declared dtype must equal it exactly (checked before any data are read).
            kinds: allowed ``dtype.kind`` letters (numeric by default).
            max_bytes: if given, the most decompressed bytes (header + data) the member may declare.

        Raises:
            ArchiveError: bad dtype or shape, over a budget, or a member that decompresses to more
                or fewer bytes than its header and the zip directory declare.
        """
        with self._open(key) as raw:
            header = self._checked_header(raw, key, shape, dtype, kinds, max_bytes)
            self._charge(key, self._members[key], header)
            return _read_data(raw, key, header)

    def read_text(self, key: str, *, max_bytes: int) -> str:
        """Member ``key``, a 0-d unicode array of at most ``max_bytes`` decompressed bytes, as a str."""
        a = self.read_array(key, shape=(), kinds="U", max_bytes=max_bytes)
        return str(a[()])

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
                          "posehmm's files are stored or deflated")
        return self._zip.open(info)

    def _checked_header(self, raw, key: str, shape, dtype, kinds: str, max_bytes: int | None) -> ArrayHeader:
        """Parse member ``key``'s header from ``raw`` and check dtype, shape, size and the zip directory."""
        header = _read_header(_CappedStream(raw, HEADER_LIMIT, key))
        _check_dtype(key, header.dtype, kinds)
        if dtype is not None and header.dtype != np.dtype(dtype):
            raise ArchiveError(f"array {key!r} has dtype {header.dtype}, expected {np.dtype(dtype)}")
        if shape is not None and header.shape != tuple(shape):
            raise ArchiveError(f"array {key!r} has shape {header.shape}, expected {tuple(shape)}")
        declared = header.member_bytes
        if max_bytes is not None and declared > max_bytes:
            raise refused(f"member {key!r} declares {format_bytes(declared)}, over the "
                          f"{format_bytes(max_bytes)} it may hold")
        info = self._members[key]
        if declared != info.file_size:
            raise corrupt(f"member {key!r} declares {declared} bytes in its .npy header but "
                          f"{info.file_size} in the zip directory")
        if info.compress_type == zipfile.ZIP_STORED and declared > info.compress_size:
            raise corrupt(f"member {key!r} declares {declared} bytes but stores {info.compress_size}")
        return header

    def _charge(self, key: str, info: zipfile.ZipInfo, header: ArrayHeader) -> None:
        """Count a checked member against the file's size and the inflation budget."""
        self.physical += info.compress_size
        if info.compress_size > self.file_size or self.physical > self.file_size:
            raise corrupt(f"member {key!r}: the members claim more bytes ({self.physical}) than the file "
                          f"holds ({self.file_size}); overlapping or lying zip entries")
        if info.compress_type != zipfile.ZIP_STORED:
            self.inflated += header.member_bytes
            if self.inflated > self.max_inflated_bytes:
                raise refused(f"member {key!r} declares {format_bytes(header.member_bytes)}: compressed members "
                              f"would expand to {format_bytes(self.inflated)}, more than the "
                              f"{format_bytes(self.max_inflated_bytes)} a compressed {self.noun} may hold; "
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
