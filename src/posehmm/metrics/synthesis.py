"""Quality and diversity of generated motion: average largest SSIM, RBF MMD, pairwise distance.

Pure NumPy/SciPy; no JAX import. A sequence is a 2-D array, ``(T, D)`` (frames by channels,
the library's layout, ``layout="TD"``) or ``(D, T)`` (``layout="DT"``); every function takes
a list of them (or one ``(N, T, D)`` / ``(N, D, T)`` array). Values are assumed z-scored.

**Average largest SSIM** (method.md §5.4): each sequence is a D x T image; for every generated
sequence take the largest SSIM against a comparison set, then average. Lower means more
diverse (less mode collapse / memorisation). SSIM is that of
``skimage.metrics.structural_similarity`` with its defaults (uniform 7 x 7 window, K1 = 0.01,
K2 = 0.03, sample covariance, mean over the windows lying inside the image); it is computed
here in a batched form that the tests check against scikit-image (rtol 1e-10). Conventions:

* ``data_range`` defaults to the global max - min over every sequence involved;
  :func:`synthesis_scores` uses the reference set's range for all its SSIM numbers, so the
  Training row and each method's rows share one set of SSIM constants.
* Sequences of different lengths are compared over their common length: the first
  ``min(T_a, T_b)`` frames of both.
* An image side shorter than 7 shrinks the window to the largest odd size that fits
  (5 or 3); a side shorter than 3 is an error.
* Self-comparison is excluded by position, never by value: two identical generated sequences
  score 1 against each other.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Literal

import numpy as np

from ..errors import InvalidValueError, ShapeError
from .checks import as_float_array, check_finite

__all__ = [
    "largest_ssim",
    "average_largest_ssim",
    "ssim_training",
    "median_bandwidth",
    "mmd_rbf",
    "stack_frames",
    "cut_windows",
    "diversity",
    "synthesis_scores",
]

Layout = Literal["TD", "DT"]

_K1, _K2 = 0.01, 0.03
_MIN_WIN = 3


# --------------------------------------------------------------------------- input handling


def _sequences(name: str, seqs, layout: Layout, min_count: int = 1) -> list[np.ndarray]:
    """Validated list of ``(T, D)`` float64 arrays with one common D."""
    if layout not in ("TD", "DT"):
        raise InvalidValueError(f"layout must be 'TD' or 'DT', got {layout!r}")
    if isinstance(seqs, np.ndarray):
        if seqs.ndim != 3:
            raise ShapeError(f"{name} must be a list of 2-D sequences or one 3-D array, got shape {seqs.shape}")
        seqs = list(seqs)
    try:
        items = list(seqs)
    except TypeError:
        raise InvalidValueError(f"{name} must be a list of 2-D sequences, got {type(seqs).__name__}") from None
    if len(items) < min_count:
        raise InvalidValueError(f"{name} must hold at least {min_count} sequence(s), got {len(items)}")
    out = []
    for i, s in enumerate(items):
        a = as_float_array(f"{name}[{i}]", s, 2)
        check_finite(f"{name}[{i}]", a)
        out.append(a if layout == "TD" else a.T)
    dims = {a.shape[1] for a in out}
    if len(dims) > 1:
        d0 = out[0].shape[1]
        j = next(i for i, a in enumerate(out) if a.shape[1] != d0)
        raise ShapeError(f"{name}[{j}] has {out[j].shape[1]} channels but {name}[0] has {d0} (layout {layout!r})")
    return out


def _common_dim(a: list[np.ndarray], b: list[np.ndarray], name_a: str, name_b: str) -> None:
    if a[0].shape[1] != b[0].shape[1]:
        raise ShapeError(f"{name_b} has {b[0].shape[1]} channels but {name_a} has {a[0].shape[1]}")


def _global_range(*groups: list[np.ndarray]) -> float:
    lo = min(float(s.min()) for g in groups for s in g)
    hi = max(float(s.max()) for g in groups for s in g)
    return hi - lo


def _check_range(data_range) -> float:
    r = float(data_range)
    if not np.isfinite(r) or r <= 0:
        raise InvalidValueError(
            f"data_range must be a positive finite number, got {data_range!r}"
            + ("; every value is equal, pass data_range explicitly" if r == 0 else ""))
    return r


def _pairwise(a: list[np.ndarray], b: list[np.ndarray] | None,
              fn: Callable[[int, np.ndarray, int], np.ndarray]) -> np.ndarray:
    """``(len(a), len(b))`` matrix of a symmetric pair score over each pair's common length.

    ``fn(i, js, L) -> (len(js),)`` scores ``a[i][:L]`` against each ``b[j][:L]``. With
    ``b=None`` pairs are taken within ``a``: only ``j > i`` are computed, the matrix is
    mirrored and its diagonal left NaN (self excluded).
    """
    within = b is None
    bb = a if within else b
    out = np.full((len(a), len(bb)), np.nan)
    blen = np.array([s.shape[0] for s in bb])
    for i, x in enumerate(a):
        js = np.arange(i + 1, len(bb)) if within else np.arange(len(bb))
        if js.size == 0:
            continue
        common = np.minimum(blen[js], x.shape[0])
        for length in np.unique(common):
            sel = js[common == length]
            out[i, sel] = fn(i, sel, int(length))
    if within:
        iu = np.triu_indices(len(a), k=1)
        out[iu[1], iu[0]] = out[iu]
    return out


# --------------------------------------------------------------------------- SSIM


def _window(height: int, width: int, win_size: int) -> int:
    side = min(height, width)
    win = min(win_size, side if side % 2 == 1 else side - 1)
    if win < _MIN_WIN:
        raise InvalidValueError(
            f"SSIM needs images of at least {_MIN_WIN} x {_MIN_WIN}; got a {height} x {width} (D x T) image")
    return win


@functools.lru_cache(maxsize=64)
def _band(n: int, win: int) -> np.ndarray:
    """``(n - win + 1, n)`` 0/1 matrix whose row i sums entries ``i .. i + win - 1``."""
    i = np.arange(n - win + 1)[:, None]
    j = np.arange(n)[None, :]
    band = ((j >= i) & (j < i + win)).astype(np.float64)
    band.setflags(write=False)
    return band


def _box_mean(img: np.ndarray, win: int) -> np.ndarray:
    """Mean over every ``win x win`` window lying inside the image (last two axes of ``img``).

    The same numbers as ``scipy.ndimage.uniform_filter`` followed by cropping ``(win-1)//2``
    on each side, which is what scikit-image averages; two band-matrix products (exact sums
    of ``win`` terms, no running-sum cancellation).
    """
    h, w = img.shape[-2:]
    cols = img @ _band(w, win).T                  # (..., h, w - win + 1)
    return (_band(h, win) @ cols) / (win * win)   # (..., h - win + 1, w - win + 1)


class _SSIMStats:
    """Per-image window means and sample variances, computed once per (sequence, length)."""

    def __init__(self, seqs: list[np.ndarray], win_size: int):
        self.seqs, self.win_size, self._cache = seqs, win_size, {}

    def get(self, length: int):
        """``(images (n, D, L), means, variances, win, index)`` for sequences with T >= L;
        ``index[j]`` is sequence ``j``'s row (-1 when shorter)."""
        if length not in self._cache:
            keep = [j for j, s in enumerate(self.seqs) if s.shape[0] >= length]
            imgs = np.stack([self.seqs[j][:length].T for j in keep])        # D x T images
            win = _window(imgs.shape[1], imgs.shape[2], self.win_size)
            cov_norm = win * win / (win * win - 1.0)                         # skimage: sample covariance
            mu = _box_mean(imgs, win)
            var = cov_norm * (_box_mean(imgs * imgs, win) - mu * mu)
            index = np.full(len(self.seqs), -1)
            index[keep] = np.arange(len(keep))
            self._cache[length] = (imgs, mu, var, win, index)
        return self._cache[length]


def _ssim_matrix(a: list[np.ndarray], b: list[np.ndarray] | None, data_range: float, win_size: int) -> np.ndarray:
    """SSIM (scikit-image's defaults) of every pair, NaN on the diagonal when ``b`` is None."""
    sa = _SSIMStats(a, win_size)
    sb = sa if b is None else _SSIMStats(b, win_size)
    c1 = (_K1 * data_range) ** 2
    c2 = (_K2 * data_range) ** 2

    def fn(i, js, length):
        xi, xm, xv, win, ia = sa.get(length)
        yi, ym, yv, _, ib = sb.get(length)
        k = ia[i]
        rows = ib[js]
        if rows[-1] - rows[0] + 1 == rows.size and np.all(np.diff(rows) == 1):
            rows = slice(int(rows[0]), int(rows[-1]) + 1)            # a view, no copy
        x, ux, vx = xi[k], xm[k], xv[k]
        ys, uy, vy = yi[rows], ym[rows], yv[rows]
        cov_norm = win * win / (win * win - 1.0)
        # SSIM map of Wang et al. (2004), eq. 13, on the windows inside the image
        num = _box_mean(x[None] * ys, win)
        num -= ux * uy
        num *= 2.0 * cov_norm
        num += c2
        num *= 2.0 * ux * uy + c1
        den = ux * ux + uy * uy + c1
        den *= vx + vy + c2
        num /= den
        return num.mean(axis=(1, 2))

    return _pairwise(a, b, fn)


def _check_win(win_size) -> int:
    if isinstance(win_size, bool) or not isinstance(win_size, (int, np.integer)) or win_size < _MIN_WIN \
            or win_size % 2 == 0:
        raise InvalidValueError(f"win_size must be an odd integer >= {_MIN_WIN}, got {win_size!r}")
    return int(win_size)


def _largest(gen: list[np.ndarray], ref: list[np.ndarray] | None, data_range, win_size: int) -> np.ndarray:
    groups = [gen] if ref is None else [gen, ref]
    r = _check_range(_global_range(*groups) if data_range is None else data_range)
    m = _ssim_matrix(gen, ref, r, win_size)
    return np.max(np.where(np.isnan(m), -np.inf, m), axis=1)   # NaN marks self (excluded)


def largest_ssim(generated, reference=None, data_range: float | None = None, *,
                 layout: Layout = "TD", win_size: int = 7) -> np.ndarray:
    """Per generated sequence, its largest SSIM against the comparison set.

    Args:
        generated: N sequences (see the module docstring for layouts).
        reference: the comparison set; None compares each generated sequence with the other
            generated ones (N >= 2 then).
        data_range: SSIM's dynamic range; default the global max - min of ``generated`` and
            ``reference`` together.
        layout: ``"TD"`` or ``"DT"``.
        win_size: odd window side (scikit-image's default 7), shrunk for small images.

    Returns:
        ``(N,)`` float64 maxima.

    Raises:
        ShapeError, InvalidValueError: too few sequences, channel counts that differ, NaN/inf,
            images smaller than 3 x 3, a non-positive ``data_range``.
    """
    win = _check_win(win_size)
    gen = _sequences("generated", generated, layout, min_count=1 if reference is not None else 2)
    ref = None
    if reference is not None:
        ref = _sequences("reference", reference, layout)
        _common_dim(gen, ref, "generated", "reference")
    return _largest(gen, ref, data_range, win)


def average_largest_ssim(generated, reference=None, data_range: float | None = None, *,
                         layout: Layout = "TD", win_size: int = 7) -> float:
    """Mean over generated sequences of their largest SSIM (method.md §5.4); lower = more diverse.

    Same arguments as :func:`largest_ssim`. With ``reference=None`` this is reading (i) of the
    paper's metric (against the other generated sequences); with the training set as
    ``reference`` it is reading (ii) (nearest-neighbour memorisation).

    Examples:
        >>> import numpy as np
        >>> x = np.sin(np.linspace(0, 6, 40))[:, None] * np.linspace(1, 2, 8)   # (T, D) = (40, 8)
        >>> average_largest_ssim([x, x.copy()])   # two identical samples: total collapse
        1.0
    """
    return float(largest_ssim(generated, reference, data_range, layout=layout, win_size=win_size).mean())


def ssim_training(reference, data_range: float | None = None, *, layout: Layout = "TD",
                  win_size: int = 7) -> float:
    """The "Training" row: average largest SSIM among the reference sequences, excluding self.

    ``data_range`` defaults to the reference set's max - min.
    """
    win = _check_win(win_size)
    ref = _sequences("reference", reference, layout, min_count=2)
    return float(_largest(ref, None, data_range, win).mean())


# --------------------------------------------------------------------------- MMD


def _points(name: str, a) -> np.ndarray:
    arr = as_float_array(name, a, 2)
    check_finite(name, arr)
    if arr.shape[0] < 2:
        raise InvalidValueError(f"{name} needs at least 2 points for the unbiased MMD, got {arr.shape[0]}")
    return arr


def median_bandwidth(a, b) -> float:
    """Median heuristic: the median Euclidean distance between distinct points of ``a`` and ``b`` pooled.

    Zero distances (duplicated points) are ignored; if every point is identical the
    bandwidth is 1.0 (the MMD is then 0 whatever the bandwidth).
    """
    from scipy.spatial.distance import pdist  # lazy: keeps `import posehmm.metrics` light

    x, y = as_float_array("a", a, 2), as_float_array("b", b, 2)
    if x.shape[1] != y.shape[1]:
        raise ShapeError(f"b has {y.shape[1]} features but a has {x.shape[1]}")
    pooled = np.concatenate([x, y])
    d = pdist(pooled)
    d = d[d > 0]
    return float(np.median(d)) if d.size else 1.0


def _kernel_sum(x: np.ndarray, y: np.ndarray, gamma: float, chunk: int = 1024) -> float:
    from scipy.spatial.distance import cdist

    total = 0.0
    for s in range(0, x.shape[0], chunk):
        total += float(np.exp(-gamma * cdist(x[s:s + chunk], y, "sqeuclidean")).sum())
    return total


def mmd_rbf(a, b, bandwidth: float | None = None) -> float:
    r"""Unbiased squared MMD between samples ``a (n, d)`` and ``b (m, d)`` with an RBF kernel.

    $k(x, y) = \exp(-\lVert x - y\rVert^2 / (2\sigma^2))$ and

    $\widehat{\mathrm{MMD}}^2 = \frac{1}{n(n-1)}\sum_{i\ne j} k(a_i, a_j)
    + \frac{1}{m(m-1)}\sum_{i\ne j} k(b_i, b_j) - \frac{2}{nm}\sum_{i,j} k(a_i, b_j)$

    (Gretton et al. 2012, eq. 3). Its expectation is 0 when both samples come from one
    distribution, so a value may be slightly negative. Cost O((n + m)^2 d); thin large samples
    first (as :func:`synthesis_scores` does).

    Args:
        a: ``(n, d)`` points, n >= 2.
        b: ``(m, d)`` points, m >= 2.
        bandwidth: sigma; default :func:`median_bandwidth` of the pooled sample.

    Examples:
        >>> import numpy as np
        >>> rng = np.random.default_rng(0)
        >>> a, b = rng.normal(size=(300, 2)), rng.normal(size=(300, 2))
        >>> bool(abs(mmd_rbf(a, b)) < 0.02), bool(mmd_rbf(a, b + 1.0) > 0.1)
        (True, True)
    """
    x, y = _points("a", a), _points("b", b)
    if x.shape[1] != y.shape[1]:
        raise ShapeError(f"b has {y.shape[1]} features but a has {x.shape[1]}")
    sigma = median_bandwidth(x, y) if bandwidth is None else float(bandwidth)
    if not np.isfinite(sigma) or sigma <= 0:
        raise InvalidValueError(f"bandwidth must be a positive finite number, got {bandwidth!r}")
    gamma = 1.0 / (2.0 * sigma * sigma)
    n, m = x.shape[0], y.shape[0]
    kxx = (_kernel_sum(x, x, gamma) - n) / (n * (n - 1))     # the diagonal holds k(x, x) = 1
    kyy = (_kernel_sum(y, y, gamma) - m) / (m * (m - 1))
    kxy = _kernel_sum(x, y, gamma) / (n * m)
    return kxx + kyy - 2.0 * kxy


def stack_frames(sequences, *, layout: Layout = "TD") -> np.ndarray:
    """All frames of all sequences as rows: ``(sum_n T_n, D)``."""
    return np.concatenate(_sequences("sequences", sequences, layout))


def cut_windows(sequences, width: int, *, stride: int | None = None, layout: Layout = "TD") -> np.ndarray:
    """Windows of ``width`` consecutive frames, each flattened frame by frame: ``(K, width * D)``.

    Row ``k`` is ``x[s:s + width].reshape(-1)`` = ``[x_s, x_{s+1}, ...]`` for a start ``s``
    every ``stride`` frames (default ``width``: non-overlapping); a trailing part shorter than
    ``width`` is dropped, and so is a sequence shorter than ``width``.

    Raises:
        InvalidValueError: bad width/stride, or no sequence as long as ``width``.
    """
    for name, v in (("width", width), ("stride", width if stride is None else stride)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise InvalidValueError(f"{name} must be a positive integer, got {v!r}")
    step = width if stride is None else int(stride)
    seqs = _sequences("sequences", sequences, layout)
    rows = [s[i:i + width].reshape(-1) for s in seqs for i in range(0, s.shape[0] - width + 1, step)]
    if not rows:
        longest = max(s.shape[0] for s in seqs)
        raise InvalidValueError(f"width={width} exceeds every sequence (longest has {longest} frames); no window")
    return np.stack(rows)


# --------------------------------------------------------------------------- diversity


def diversity(generated, *, layout: Layout = "TD") -> float:
    r"""Mean pairwise RMS distance between sequences, in the units of the data (z-units).

    For a pair, $\sqrt{\frac{1}{LD}\sum_{t<L,d}(x_{td} - y_{td})^2}$ over the common length
    $L = \min(T_x, T_y)$; averaged over all unordered pairs. 0 means every sequence is the same;
    two independent standard-normal sequences give about $\sqrt 2$. Needs N >= 2.
    """
    gen = _sequences("generated", generated, layout, min_count=2)
    def rms(i, js, length):
        ys = np.stack([gen[j][:length] for j in js])
        return np.sqrt(np.mean((ys - gen[i][None, :length]) ** 2, axis=(1, 2)))

    m = _pairwise(gen, None, rms)
    return float(m[np.triu_indices(len(gen), k=1)].mean())


# --------------------------------------------------------------------------- all at once


def _thin(x: np.ndarray, max_points: int) -> np.ndarray:
    """At most ``max_points`` rows, evenly spaced (deterministic, no seed needed)."""
    if x.shape[0] <= max_points:
        return x
    return x[np.unique(np.linspace(0, x.shape[0] - 1, max_points).round().astype(int))]


def synthesis_scores(generated, reference, *, layout: Layout = "TD", data_range: float | None = None,
                     window: int = 10, max_points: int = 1000, win_size: int = 7) -> dict:
    """Every synthesis metric of generated motion against a reference (training) set.

    Args:
        generated: N >= 2 generated sequences.
        reference: M >= 2 reference (training) sequences with the same D.
        layout: ``"TD"`` or ``"DT"``.
        data_range: SSIM range for all three SSIM numbers; default the reference set's
            max - min (so the Training row does not depend on the generator).
        window: frames per window for the window MMD (non-overlapping).
        max_points: frames / windows per set kept for the MMD (evenly spaced thinning).
        win_size: SSIM window side.

    Returns:
        A JSON-ready dict: ``ssim_vs_generated`` (reading (i)), ``ssim_vs_reference``
        (reading (ii)), ``ssim_training`` (the Training row), ``data_range``; ``mmd`` with
        ``frames``, ``windows``, ``bandwidth_frames``, ``bandwidth_windows`` (median
        heuristic), ``window``, ``num_points_frames`` / ``num_points_windows`` (generated,
        reference) after thinning; ``diversity`` and ``diversity_training`` (mean pairwise RMS
        distance of the generated and of the reference set); ``num_generated``,
        ``num_reference``.
    """
    if isinstance(max_points, bool) or not isinstance(max_points, (int, np.integer)) or max_points < 2:
        raise InvalidValueError(f"max_points must be an integer >= 2, got {max_points!r}")
    gen = _sequences("generated", generated, layout, min_count=2)
    ref = _sequences("reference", reference, layout, min_count=2)
    _common_dim(gen, ref, "generated", "reference")
    r = _check_range(_global_range(ref) if data_range is None else data_range)
    win = _check_win(win_size)
    fa, fb = _thin(np.concatenate(gen), max_points), _thin(np.concatenate(ref), max_points)
    try:
        wa = _thin(cut_windows(gen, window), max_points)
    except InvalidValueError as exc:
        raise InvalidValueError(f"generated: {exc}") from None
    try:
        wb = _thin(cut_windows(ref, window), max_points)
    except InvalidValueError as exc:
        raise InvalidValueError(f"reference: {exc}") from None
    for name, w in (("generated", wa), ("reference", wb)):
        if w.shape[0] < 2:
            raise InvalidValueError(f"{name} yields {w.shape[0]} window(s) of {window} frames; the MMD needs 2")
    bw_f, bw_w = median_bandwidth(fa, fb), median_bandwidth(wa, wb)
    return {
        "ssim_vs_generated": float(_largest(gen, None, r, win).mean()),
        "ssim_vs_reference": float(_largest(gen, ref, r, win).mean()),
        "ssim_training": float(_largest(ref, None, r, win).mean()),
        "data_range": r,
        "mmd": {
            "frames": mmd_rbf(fa, fb, bw_f),
            "windows": mmd_rbf(wa, wb, bw_w),
            "bandwidth_frames": bw_f,
            "bandwidth_windows": bw_w,
            "window": int(window),
            "num_points_frames": [int(fa.shape[0]), int(fb.shape[0])],
            "num_points_windows": [int(wa.shape[0]), int(wb.shape[0])],
        },
        "diversity": diversity(gen),
        "diversity_training": diversity(ref),
        "num_generated": len(gen),
        "num_reference": len(ref),
    }
