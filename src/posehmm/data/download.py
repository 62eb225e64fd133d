"""Download CMU mocap ASF/AMC files from the official site (or a mirror): resumable, size-checked.

Files are fetched with :mod:`urllib` (no extra dependency) in the CMU site layout
``<base-url>/NN/NN.asf`` and ``<base-url>/NN/NN_MM.amc`` (``NN`` the zero-padded subject,
``MM`` the trial) and written to ``<dest>/NN/``, which :mod:`posehmm.datasets` searches.

Each file is streamed to ``<name>.part`` and renamed into place (``os.replace``) only when its
size matches the server's ``Content-Length``; an interrupted download leaves the ``.part`` file
and the next run resumes it with an HTTP ``Range`` request. An existing final file is skipped.
"""

from __future__ import annotations

import http.client
import os
import re
import sys
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path
from typing import Iterable


from .._files import fsync_file
from .._progress import progress_bar
from ..errors import InvalidValueError, PosehmmError
from .cmu import CMU_ACTIONS

__all__ = ["CMU_BASE_URL", "DownloadError", "cmu_files", "download_file", "download_cmu"]

CMU_BASE_URL = "http://mocap.cs.cmu.edu/subjects"
_CHUNK = 1 << 16
_LOOPBACK = {"127.0.0.1", "localhost", "::1"}


class DownloadError(PosehmmError, OSError):
    """A download failed (HTTP error, unreachable host, size mismatch)."""


def cmu_files(subject, trials: Iterable | None = None) -> list[str]:
    """Relative paths ``NN/NN.asf`` and ``NN/NN_MM.amc`` for a subject.

    ``trials`` default to the trials of that subject in :data:`posehmm.data.cmu.CMU_ACTIONS`.
    """
    try:
        s = int(subject)
    except (TypeError, ValueError):
        raise InvalidValueError(f"CMU subject must be a number, got {subject!r}") from None
    if not 1 <= s <= 999:
        raise InvalidValueError(f"CMU subject numbers are 1..999, got {s}")
    nn = f"{s:02d}"
    if trials is None:
        known = sorted({t for ids in CMU_ACTIONS.values() for t in ids if t.split("_")[0] == nn})
        if not known:
            raise InvalidValueError(f"no built-in trial list for CMU subject {nn}; pass the trials (--trials 1 2 ...)")
        nums = [int(t.split("_")[1]) for t in known]
    else:
        nums = []
        for t in trials:
            try:
                k = int(t)
            except (TypeError, ValueError):
                raise InvalidValueError(f"CMU trial must be a number, got {t!r}") from None
            if not 1 <= k <= 999:
                raise InvalidValueError(f"CMU trial numbers are 1..999, got {k}")
            nums.append(k)
    return [f"{nn}/{nn}.asf"] + [f"{nn}/{nn}_{k:02d}.amc" for k in dict.fromkeys(nums)]


def _opener(url: str) -> urllib.request.OpenerDirector:
    host = urllib.parse.urlsplit(url).hostname or ""
    if host in _LOOPBACK:  # never send local requests through a proxy
        return urllib.request.build_opener(urllib.request.ProxyHandler({}))
    return urllib.request.build_opener()


def _total_from_content_range(value: str | None) -> tuple[int | None, int | None]:
    """``(start, total)`` from ``bytes START-END/TOTAL`` or ``bytes */TOTAL``."""
    if not value:
        return None, None
    m = re.fullmatch(r"\s*bytes\s+(?:(\d+)-\d+|\*)/(\d+|\*)\s*", value)
    if not m:
        return None, None
    start = int(m.group(1)) if m.group(1) is not None else None
    total = int(m.group(2)) if m.group(2) != "*" else None
    return start, total


def download_file(url: str, dest, *, progress: bool = True, timeout: float = 60.0) -> Path:
    """Fetch ``url`` to ``dest`` (resuming ``dest.part``); returns ``dest``.

    Raises:
        DownloadError: HTTP error, unreachable host, or a body whose size differs from
            ``Content-Length`` (a short body keeps ``.part`` for resuming; a long or
            inconsistent one deletes it).
    """
    dest = Path(dest)
    if dest.is_file():
        return dest
    dest.parent.mkdir(parents=True, exist_ok=True)
    part = dest.with_name(dest.name + ".part")
    have = part.stat().st_size if part.is_file() else 0
    req = urllib.request.Request(url, headers={"User-Agent": "posehmm-download"})
    if have:
        req.add_header("Range", f"bytes={have}-")
    try:
        resp = _opener(url).open(req, timeout=timeout)
    except urllib.error.HTTPError as exc:
        if exc.code == 416 and have:
            _, total = _total_from_content_range(exc.headers.get("Content-Range"))
            if total == have:  # the partial file is already complete
                fsync_file(part)
                os.replace(part, dest)
                return dest
            part.unlink(missing_ok=True)
            raise DownloadError(f"{url}: the server rejected resuming at byte {have} (HTTP 416); "
                                f"removed {part}, rerun to start over") from None
        raise DownloadError(f"{url}: HTTP {exc.code} {exc.reason}") from None
    except (urllib.error.URLError, TimeoutError, OSError) as exc:
        reason = getattr(exc, "reason", exc)
        raise DownloadError(f"{url}: cannot download ({reason})") from None
    with resp:
        status = getattr(resp, "status", 200)
        length = resp.headers.get("Content-Length")
        length = int(length) if length and length.isdigit() else None
        if status == 206:
            start, total = _total_from_content_range(resp.headers.get("Content-Range"))
            if start != have:
                part.unlink(missing_ok=True)
                raise DownloadError(f"{url}: asked to resume at byte {have}, the server answered "
                                    f"{resp.headers.get('Content-Range')!r}; removed {part}, rerun to start over")
            if total is None and length is not None:
                total = have + length
            elif total is not None and length is not None and have + length != total:
                part.unlink(missing_ok=True)
                raise DownloadError(f"{url}: size mismatch: resuming at byte {have} with {length} more bytes, but "
                                    f"the file has {total}; removed {part}, rerun to start over")
            mode = "ab"
        else:  # 200: the server sends the whole file (it ignored or did not get a Range)
            have, total, mode = 0, length, "wb"
        if total is None:
            raise DownloadError(f"{url}: the server sent no Content-Length, so the size cannot be checked")
        got = have
        bar = progress_bar(total=total, initial=have, unit="B", unit_scale=True, desc=dest.name,
                           disable=not progress)
        try:
            with open(part, mode) as f:
                while True:
                    try:
                        chunk = resp.read(_CHUNK)
                    except (OSError, ValueError, http.client.HTTPException) as exc:  # connection dropped
                        raise DownloadError(f"{url}: connection lost after {got} of {total} bytes ({exc}); "
                                            f"rerun to resume from {part}") from None
                    if not chunk:
                        f.flush()
                        os.fsync(f.fileno())         # on the disk before it is renamed into place
                        break
                    got += len(chunk)
                    if got > total:
                        break
                    f.write(chunk)
                    bar.update(len(chunk))
        finally:
            bar.close()
    if got > total:
        part.unlink(missing_ok=True)
        raise DownloadError(f"{url}: size mismatch: the server announced {total} bytes but sent more; "
                            f"removed {part}")
    if got < total:
        raise DownloadError(f"{url}: incomplete download: got {got} of {total} bytes; rerun to resume from {part}")
    os.replace(part, dest)
    return dest


def download_cmu(subjects: Iterable, trials: Iterable | None = None, dest=".", *, base_url: str = CMU_BASE_URL,
                 progress: bool = True, timeout: float = 60.0) -> list[Path]:
    """Download ASF and AMC files of CMU subjects into ``dest/NN/``.

    Args:
        subjects: subject numbers (``35``).
        trials: trial numbers for every subject (default: the trials of the built-in action
            table for that subject).
        dest: destination folder.
        base_url: site root holding ``NN/NN.asf`` (default :data:`CMU_BASE_URL`).

    Returns:
        The local paths, in download order.
    """
    dest = Path(dest)
    base = base_url.rstrip("/")
    scheme = urllib.parse.urlsplit(base).scheme
    if scheme not in ("http", "https"):
        raise InvalidValueError(f"--base-url must be an http(s) URL, got {base_url!r}")
    subjects = list(subjects)
    if not subjects:
        raise InvalidValueError("give at least one CMU subject (--subjects 35)")
    jobs = [rel for s in subjects for rel in cmu_files(s, None if trials is None else list(trials))]
    out = []
    for k, rel in enumerate(jobs, start=1):
        if progress:
            print(f"[{k}/{len(jobs)}] {base}/{rel}", file=sys.stderr)
        out.append(download_file(f"{base}/{rel}", dest / rel, progress=progress, timeout=timeout))
    return out
