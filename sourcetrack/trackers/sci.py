"""Posterior summaries shared by every method: mean estimate and smallest credible intervals.

The SCI runs once per update, so ``credible_intervals`` is compiled (numba). Its results are
bit-identical to the plain numpy formulation kept in ``shortest_run_numpy`` (and used for any
input the fast path does not cover): the marginals are summed in numpy's order (columns row
after row, rows by numpy's pairwise summation), the cumulative sum is sequential like
``np.cumsum``, and the per-start binary search is a monotone scan (the cumulative sum of
non-negative masses is sorted, so both find the same first index).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sourcetrack.grid import Grid
from sourcetrack.trackers.base import SCI

_PW_BLOCK = 128  # numpy's pairwise-summation block size (PW_BLOCKSIZE)


@njit(cache=True)
def _pairwise_leaf(a: np.ndarray, lo: int, n: int) -> float:
    """numpy's pairwise_sum for n <= 128: eight interleaved accumulators, then the tail."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    stop = n - n % 8
    while i < stop:
        j = lo + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[lo + i]
        i += 1
    return res


@njit(cache=True)
def _pairwise_sum(a: np.ndarray, lo: int, n: int) -> float:
    """Σ a[lo:lo+n] in exactly numpy's order (``np.add.reduce`` on a contiguous float64 run).

    numpy halves runs longer than 128 (the first half a multiple of 8) and adds the two
    halves' sums. Done here with an explicit stack: numba's cache cannot reload a
    recursive function safely.
    """
    if n <= _PW_BLOCK:
        return _pairwise_leaf(a, lo, n)
    s_lo = np.empty(64, dtype=np.int64)
    s_n = np.empty(64, dtype=np.int64)
    s_phase = np.zeros(64, dtype=np.int64)  # 0: new, 1: left half pending, 2: right pending
    s_left = np.empty(64)
    top = 0
    s_lo[0] = lo
    s_n[0] = n
    ret = 0.0
    while top >= 0:
        m = s_n[top]
        if m <= _PW_BLOCK:
            ret = _pairwise_leaf(a, s_lo[top], m)
            top -= 1
            continue
        n2 = m // 2
        n2 -= n2 % 8
        ph = s_phase[top]
        if ph == 2:
            ret = s_left[top] + ret
            top -= 1
            continue
        if ph == 0:
            child_lo, child_n = s_lo[top], n2
        else:
            s_left[top] = ret
            child_lo, child_n = s_lo[top] + n2, m - n2
        s_phase[top] = ph + 1
        top += 1
        s_lo[top] = child_lo
        s_n[top] = child_n
        s_phase[top] = 0
    return ret


@njit(cache=True)
def _shortest_run_fast(mass: np.ndarray, gamma: float, csum: np.ndarray) -> tuple[int, int]:
    """``shortest_run_numpy`` for a contiguous float64 ``mass`` without negative entries.

    ``csum`` is a work array of length n + 1. Returns (-1, -1) when a mass is negative or
    NaN (the caller then takes the numpy path).
    """
    n = mass.size
    for i in range(n):
        if not mass[i] >= 0.0:
            return -1, -1
    total = 0.0 + _pairwise_sum(mass, 0, n)
    g = gamma * total
    need = (total if total < g else g) * (1.0 - 1e-12)  # Python's min(g, total)
    csum[0] = 0.0
    acc = 0.0
    for i in range(n):
        acc = mass[i] if i == 0 else acc + mass[i]
        csum[i + 1] = acc
    best_len = np.iinfo(np.int64).max
    lo = 0
    lo_end = -1
    j = 0
    for i in range(n):
        target = csum[i] + need
        while j <= n and csum[j] < target:  # first j with csum[j] >= target (side="left")
            j += 1
        if i == 0:
            lo_end = j  # argmin over all-invalid lengths picks start 0
        if j <= n and j - i < best_len:
            best_len = j - i
            lo = i
            lo_end = j
    hi = lo_end - 1
    return lo, hi if hi > lo else lo


@njit(cache=True)
def _marginals(belief: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(belief.sum(axis=0), belief.sum(axis=1)), each summed in numpy's order."""
    ny, nx = belief.shape
    mx = np.empty(nx)
    my = np.empty(ny)
    flat = belief.ravel()
    if nx == 1:  # one contiguous column: numpy sums it pairwise
        mx[0] = 0.0 + _pairwise_sum(flat, 0, ny)
    else:
        for c in range(nx):  # belief.sum(axis=0): rows added one after another, from 0.0
            mx[c] = 0.0 + belief[0, c]
        for r in range(1, ny):
            for c in range(nx):
                mx[c] += belief[r, c]
    for r in range(ny):  # belief.sum(axis=1): pairwise within each row
        my[r] = 0.0 + _pairwise_sum(flat, r * nx, nx)
    return mx, my


@njit(cache=True)
def _mean_sums(belief: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(belief.sum(), belief.sum(axis=0), belief.sum(axis=1)) in numpy's order: one compiled
    call instead of three reductions (the posterior mean is logged at every update)."""
    mx, my = _marginals(belief)
    flat = belief.ravel()
    return 0.0 + _pairwise_sum(flat, 0, flat.size), mx, my


@njit(cache=True)
def _bins_of(mx: np.ndarray, my: np.ndarray, gamma: float) -> tuple[int, int, int, int]:
    """(x_lo, x_hi, y_lo, y_hi) bin indices of the γ-SCI of the marginals; -1 entries ask for
    the numpy path."""
    csum = np.empty(max(mx.size, my.size) + 1)
    xl, xh = _shortest_run_fast(mx, gamma, csum)
    yl, yh = _shortest_run_fast(my, gamma, csum)
    return xl, xh, yl, yh


@njit(cache=True)
def _sci_bins(belief: np.ndarray, gamma: float) -> tuple[int, int, int, int]:
    """(x_lo, x_hi, y_lo, y_hi) bin indices of the γ-SCI; -1 entries ask for the numpy path."""
    mx, my = _marginals(belief)
    return _bins_of(mx, my, gamma)


@njit(cache=True)
def _summary_sums(
    belief: np.ndarray, gamma: float
) -> tuple[int, int, int, int, float, np.ndarray, np.ndarray]:
    """``_sci_bins`` and ``_mean_sums`` from one computation of the marginals."""
    total, mx, my = _mean_sums(belief)
    xl, xh, yl, yh = _bins_of(mx, my, gamma)
    return xl, xh, yl, yh, total, mx, my


def shortest_run_numpy(mass: np.ndarray, gamma: float) -> tuple[int, int]:
    """Shortest run ``[lo, hi]`` (inclusive bin indices) of consecutive bins with mass >= γ.

    Ties go to the run that starts first. O(n log n): for every start the smallest end comes
    from a binary search in the cumulative sum. The reference the compiled path must equal.
    """
    total = float(mass.sum())
    # Guard against round-off: a normalised belief must always admit the full range.
    need = min(gamma * total, total) * (1.0 - 1e-12)
    csum = np.concatenate(([0.0], np.cumsum(mass, dtype=np.float64)))
    # Run [i, j] has mass csum[j+1] - csum[i]; smallest j+1 with csum[j+1] >= csum[i] + need.
    ends = np.searchsorted(csum, csum[:-1] + need, side="left")
    valid = ends <= len(mass)
    lengths = np.where(valid, ends - np.arange(len(mass)), np.iinfo(np.int64).max)
    lo = int(np.argmin(lengths))
    hi = int(ends[lo]) - 1
    return lo, max(hi, lo)


def _fast_ok(a: np.ndarray, ndim: int) -> bool:
    return a.dtype == np.float64 and a.ndim == ndim and a.size > 0 and a.flags.c_contiguous


def shortest_run(mass: np.ndarray, gamma: float) -> tuple[int, int]:
    """Shortest run ``[lo, hi]`` (inclusive bin indices) of consecutive bins with mass >= γ.

    Ties go to the run that starts first. Same result as ``shortest_run_numpy``, compiled for
    contiguous float64 input.
    """
    if isinstance(mass, np.ndarray) and _fast_ok(mass, 1):
        lo, hi = _shortest_run_fast(mass, float(gamma), np.empty(mass.size + 1))
        if lo >= 0:
            return int(lo), int(hi)
    return shortest_run_numpy(mass, gamma)


def _compiled_ok(belief: object) -> bool:
    """Whether the compiled summaries take ``belief`` (else numpy's formulation does)."""
    return isinstance(belief, np.ndarray) and _fast_ok(belief, 2)


def credible_intervals(belief: np.ndarray, grid: Grid, gamma: float) -> SCI:
    """γ-SCI of the x and y marginals; widths are distances between the end bin centres."""
    xs, ys = grid.x, grid.y
    if _compiled_ok(belief):
        xl, xh, yl, yh = _sci_bins(belief, float(gamma))
        if xl >= 0 and yl >= 0:
            return SCI(xs.item(xl), xs.item(xh), ys.item(yl), ys.item(yh))
    mx = belief.sum(axis=0)
    my = belief.sum(axis=1)
    xl, xh = shortest_run_numpy(mx, gamma)
    yl, yh = shortest_run_numpy(my, gamma)
    return SCI(float(xs[xl]), float(xs[xh]), float(ys[yl]), float(ys[yh]))


def posterior_mean(belief: np.ndarray, grid: Grid) -> tuple[float, float]:
    """Σ belief·centre / Σ belief per axis, from the marginals (the same sums, in the same
    order, compiled or not; the dot products are numpy's BLAS call, as ``@`` makes it)."""
    if _compiled_ok(belief):
        total, mx, my = _mean_sums(belief)
    else:
        total, mx, my = float(belief.sum()), belief.sum(axis=0), belief.sum(axis=1)
    return float(mx.dot(grid.x)) / total, float(my.dot(grid.y)) / total


def sci_and_mean(
    belief: np.ndarray, grid: Grid, gamma: float
) -> tuple[SCI, tuple[float, float]]:
    """``(credible_intervals(...), posterior_mean(...))``, the same values, with the marginals
    summed once for both (a logged trial needs both after every update)."""
    if _compiled_ok(belief):
        xl, xh, yl, yh, total, mx, my = _summary_sums(belief, float(gamma))
        if xl >= 0 and yl >= 0:
            xs, ys = grid.x, grid.y
            sci = SCI(xs.item(xl), xs.item(xh), ys.item(yl), ys.item(yh))
            return sci, (float(mx.dot(xs)) / total, float(my.dot(ys)) / total)
    return credible_intervals(belief, grid, gamma), posterior_mean(belief, grid)
