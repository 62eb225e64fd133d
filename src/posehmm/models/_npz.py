"""The bounded ``.npz`` reader of model files: a re-export of :mod:`posehmm._npz` (which the lower
layers -- the HHMM-A resume checkpoint -- share), kept so ``posehmm.models._npz`` still imports."""

from __future__ import annotations

from .._npz import (CHUNK, HEADER_LIMIT, MAX_DIRECTORY_BYTES, NUMERIC_KINDS, READ_FAILURES, ArchiveError, ArrayHeader,
                    DirectoryEnd, NpzArchive, corrupt, foreign, format_bytes, read_directory_end, refused)

__all__ = ["ArchiveError", "corrupt", "refused", "foreign", "ArrayHeader", "DirectoryEnd", "NpzArchive",
           "read_directory_end", "CHUNK", "HEADER_LIMIT", "MAX_DIRECTORY_BYTES", "NUMERIC_KINDS", "READ_FAILURES",
           "format_bytes"]
