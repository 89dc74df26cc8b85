"""O(1) sums of a per-cell quantity over the kernel's regions, from one small prefix table.

The information gain needs the prior mass of every region of every candidate's kernel (121
candidates × 25 regions per call), and the CIMB series needs power sums over the same regions.
Every outer region (``kernel_regions``) is a rectangle in rotated coordinates
(a, b) = (r − c + nx − 1, r + c) whose finite bounds lie within 3 of the candidate's own
(a0, b0). So for a set of candidates only the a-values in [min a0 − 3, max a0 + 3] need their
own bin (likewise b); everything below/above goes to one open bin each side. One pass over the
cells fills this small binned table (≈ 29 × 29 for 11 × 11 candidates), prefix sums over it
answer every region in O(1). The table is kept in double-double so that every region sum is
exact to rounding of its own size, plus ≈ ε² of the total (``binned_prefix_dd``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sourcetrack.trackers.kernel_regions import (
    CONE_E,
    CONE_N,
    CONE_S,
    CONE_W,
    RAYS_NE,
    RAYS_NW,
    RAYS_SE,
    RAYS_SW,
    is_regular,
    window_centre,
)

PAD = 3  # region bounds reach 3 beyond the candidate in rotated coordinates
#: Cells below this leave the squares' table (``binned_prefix_dd``): v² would be subnormal,
#: and subnormal arithmetic is ~100× slower (up to 79 % of a CIMB trial's cells are below it).
#: What they leave out, < 2·v² < SQUARE_FLOOR_TERM each, is added back as a slack by the users.
SQUARE_FLOOR = 2.0**-511
SQUARE_FLOOR_TERM = 2.0**-1021


def table_shape(half: int) -> tuple[int, int]:
    """Shape of the binned tables for candidate windows of half-width ``half``."""
    n = 4 * half + 1 + 2 * PAD + 2 + 1  # span of a0 + padding + two open bins + leading zero
    return (n, n)


@njit(cache=True)
def rotated_span(
    cand_iy: np.ndarray, cand_ix: np.ndarray, n: int, ny: int, nx: int, authors: bool
) -> tuple[int, int]:
    """Lowest exactly-binned rotated coordinates (a_lo, b_lo) for these candidates: around each
    candidate's own cell, or for one in the authors' edge band around its window's centre
    (whose closed-form regions its sums are, ``candidate_regions.prepare_band``). Those
    centres lie in the candidates' square (a one-cell window has one point either way), so
    the span fits ``table_shape``."""
    a_min = b_min = 1 << 30
    for k in range(n):
        iy = cand_iy[k]
        ix = cand_ix[k]
        if not is_regular(iy, ix, ny, nx, authors):
            iy = window_centre(iy, ny, authors)
            ix = window_centre(ix, nx, authors)
        a = iy - ix + nx - 1
        b = iy + ix
        if a < a_min:
            a_min = a
        if b < b_min:
            b_min = b
    return a_min - PAD, b_min - PAD


@njit(cache=True)
def two_sum(a: float, b: float) -> tuple[float, float]:
    """s + e = a + b exactly (Knuth's TwoSum)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


@njit(cache=True)
def rotated_bin(v: int, lo: int, nbins: int) -> int:
    """Bin of rotated coordinate ``v`` when the exact bins start at ``lo`` (bins 0 and
    ``nbins`` − 1 are the open ones below and above)."""
    i = v - lo + 1
    if i < 0:
        return 0
    if i > nbins - 1:
        return nbins - 1
    return i


@njit(cache=True)
def row_bin_runs(r: int, nx: int, a_lo: int, b_lo: int, nb: int, out: np.ndarray) -> int:
    """Split row ``r`` of the grid into runs of cells whose binned-table slot moves by a fixed
    step: out[s] = (first column, flat index into the (nb + 1)² table, step per column).

    Along a row a falls and b rises by one per cell; each is either clamped to an open bin
    (step 0) or exact (step −(nb + 1) for a, +1 for b), changing state at most twice, so a row
    has at most 5 runs (``out`` holds 6 rows; out[n, 0] = nx closes the last). Same slots as
    ``rotated_bin`` cell by cell, without its per-cell arithmetic.
    """
    top = nb - 1
    a_top = r + nx - a_lo  # rotated_bin's i for a at column c is a_top − c
    b_top = r - b_lo + 1  # ... and for b it is b_top + c
    cut1 = a_top - top + 1  # a leaves the upper open bin
    cut2 = a_top  # a enters the lower open bin
    cut3 = 1 - b_top  # b leaves the lower open bin
    cut4 = top - b_top  # b enters the upper open bin
    n = 0
    c0 = 0
    while c0 < nx:
        nxt = nx
        if c0 < cut1 < nxt:
            nxt = cut1
        if c0 < cut2 < nxt:
            nxt = cut2
        if c0 < cut3 < nxt:
            nxt = cut3
        if c0 < cut4 < nxt:
            nxt = cut4
        ia = a_top - c0
        ib = b_top + c0
        step = 0
        if ia <= 0:
            ia = 0
        elif ia >= top:
            ia = top
        else:
            step -= nb + 1
        if ib <= 0:
            ib = 0
        elif ib >= top:
            ib = top
        else:
            step += 1
        out[n, 0] = c0
        out[n, 1] = (ia + 1) * (nb + 1) + ib + 1
        out[n, 2] = step
        n += 1
        c0 = nxt
    out[n, 0] = nx
    return n


@njit(cache=True, error_model="numpy")
def binned_prefix_dd(
    values: np.ndarray, a_lo: int, b_lo: int, hi: np.ndarray, lo: np.ndarray,
    squares: np.ndarray,
) -> float:
    """Binned rotated prefix sums of ``values`` in double-double (hi + lo).

    Region sums are differences of prefix sums of order 1; in plain floating point they would
    carry ~n·ε of the *total*, a small region would lose its digits, and the masses would not
    add up to Σq to the last bit (the divergences use 1 − Σ_R M_R, see ``categorical_kl``). So the
    bins and the prefix are compensated: every region sum is exact to rounding of its own size
    (down to ≈ ε² of the total, the resolution of a double-double).

    ``squares`` (shape (nb + 1, nb + 1, 1), or size 0 for none): also the plain binned prefix
    sums of v²/(1 − v) over the cells with ``SQUARE_FLOOR`` ≤ v < 1, in the same pass (CIMB's
    first-look bounds; ``cimb.second_term_bounds``). Each bin adds its cells in row-major order
    and the prefix runs along b, then a. A row's terms are computed first, in SIMD lanes
    (an excluded cell gives +0.0, which leaves a sum's bits as they are; numpy's error model:
    a full cell's division by 0 gives a value that is never used). Returns the largest
    v < 1 (0.0 without ``squares``), which bounds every term's u (``cimb.phi_factor``).
    """
    ny, nx = values.shape
    nb = hi.shape[0] - 1  # bins per axis; row/col 0 of the table is the leading zero
    want = squares.size > 0
    hi[:, :] = 0.0
    lo[:, :] = 0.0
    hf = hi.reshape(-1)
    lf = lo.reshape(-1)
    sf = squares.reshape(-1)
    if want:
        sf[:] = 0.0
    sq_row = np.zeros(nx if want else 0)
    top = 0.0
    runs = np.empty((6, 3), dtype=np.int64)
    for r in range(ny):
        if want:
            for c in range(nx):
                v = values[r, c]
                t = v * (v / (1.0 - v))
                sq_row[c] = t if SQUARE_FLOOR <= v < 1.0 else 0.0
            for c in range(nx):
                v = values[r, c]
                top = max(top, v if v < 1.0 else 0.0)
        # Per bin, the cells' TwoSums in row-major order, as cell by cell with rotated_bin; a
        # run in one open bin (most cells) keeps its sum in registers.
        n_runs = row_bin_runs(r, nx, a_lo, b_lo, nb, runs)
        for s in range(n_runs):
            flat = runs[s, 1]
            step = runs[s, 2]
            if step == 0:
                s_hi = hf[flat]
                s_lo = lf[flat]
                s_sq = sf[flat] if want else 0.0
                for c in range(runs[s, 0], runs[s + 1, 0]):
                    v = values[r, c]
                    if v != 0.0:
                        s_hi, e = two_sum(s_hi, v)
                        s_lo += e
                        if want:
                            s_sq += sq_row[c]
                hf[flat] = s_hi
                lf[flat] = s_lo
                if want:
                    sf[flat] = s_sq
                continue
            for c in range(runs[s, 0], runs[s + 1, 0]):
                v = values[r, c]
                if v != 0.0:
                    t, e = two_sum(hf[flat], v)
                    hf[flat] = t
                    lf[flat] += e
                    if want:
                        sf[flat] += sq_row[c]
                flat += step
    for a in range(1, nb + 1):
        s = 0.0
        comp = 0.0
        for b in range(1, nb + 1):
            s, e = two_sum(s, hi[a, b])
            comp += e + lo[a, b]
            hi[a, b] = s
            lo[a, b] = comp
    for a in range(1, nb + 1):
        for b in range(1, nb + 1):
            t, e = two_sum(hi[a, b], hi[a - 1, b])
            hi[a, b] = t
            lo[a, b] += lo[a - 1, b] + e
    if want:
        for a in range(1, nb + 1):
            for b in range(2, nb + 1):
                squares[a, b, 0] += squares[a, b - 1, 0]
        for a in range(2, nb + 1):
            for b in range(1, nb + 1):
                squares[a, b, 0] += squares[a - 1, b, 0]
    return top


@njit(cache=True, inline="always")
def outer_bounds(r: int, ia: int, ib: int, last: int) -> tuple[int, int, int, int]:
    """Bin rectangle [ia0, ia1] × [ib0, ib1] of outer region ``r`` (9..24) for a candidate
    in bins (ia, ib); ``last``: the upper open bin (empty if reversed)."""
    if r == CONE_N:
        return ia + 2, last, ib + 2, last
    if r == CONE_S:
        return 0, ia - 2, 0, ib - 2
    if r == CONE_E:
        return 0, ia - 2, ib + 2, last
    if r == CONE_W:
        return ia + 2, last, 0, ib - 2
    if r <= RAYS_NE + 1:
        k = r - RAYS_NE
        return ia + k, ia + k, ib + 3, last
    if r <= RAYS_SW + 1:
        k = r - RAYS_SW
        return ia + k, ia + k, 0, ib - 3
    if r <= RAYS_NW + 1:
        k = r - RAYS_NW
        return ia + 3, last, ib + k, ib + k
    k = r - RAYS_SE
    return 0, ia - 3, ib + k, ib + k


@njit(cache=True, inline="always")
def rectangle_sum_dd(hi: np.ndarray, lo: np.ndarray, ia0: int, ia1: int, ib0: int,
                     ib1: int) -> float:
    """Sum over bins [ia0, ia1] × [ib0, ib1] (0.0 if reversed) from the double-double prefix
    table ``hi``/``lo``: exact to rounding of its own size."""
    if ia0 > ia1 or ib0 > ib1:
        return 0.0
    s, e1 = two_sum(hi[ia1 + 1, ib1 + 1], -hi[ia0, ib1 + 1])
    s, e2 = two_sum(s, -hi[ia1 + 1, ib0])
    s, e3 = two_sum(s, hi[ia0, ib0])
    tail = lo[ia1 + 1, ib1 + 1] - lo[ia0, ib1 + 1] - lo[ia1 + 1, ib0] + lo[ia0, ib0]
    return s + (e1 + e2 + e3 + tail)


@njit(cache=True)
def outer_region_sums(
    hi: np.ndarray,
    lo: np.ndarray,
    a_lo: int,
    b_lo: int,
    iy: int,
    ix: int,
    nx: int,
    out: np.ndarray,
) -> None:
    """Sums over the 16 regions outside the window (labels 9..24) for a vehicle at (iy, ix).

    ``hi``/``lo`` from ``binned_prefix_dd`` (or a plain table with ``lo`` = 0) built for a
    span that includes this candidate; out[9..24] is written. The regions' queries are
    written out one by one (``outer_bounds``' rectangles with the region fixed: no branch on
    the region and no call per region, which with array arguments costs more than a query).
    """
    last = hi.shape[0] - 2  # the upper open bin
    ia = iy - ix + nx - 1 - a_lo + 1  # bin of the candidate's own a (exact bins near it)
    ib = iy + ix - b_lo + 1
    out[CONE_N] = rectangle_sum_dd(hi, lo, ia + 2, last, ib + 2, last)
    out[CONE_S] = rectangle_sum_dd(hi, lo, 0, ia - 2, 0, ib - 2)
    out[CONE_E] = rectangle_sum_dd(hi, lo, 0, ia - 2, ib + 2, last)
    out[CONE_W] = rectangle_sum_dd(hi, lo, ia + 2, last, 0, ib - 2)
    for k in range(-1, 2):
        out[RAYS_NE + k] = rectangle_sum_dd(hi, lo, ia + k, ia + k, ib + 3, last)
        out[RAYS_SW + k] = rectangle_sum_dd(hi, lo, ia + k, ia + k, 0, ib - 3)
        out[RAYS_NW + k] = rectangle_sum_dd(hi, lo, ia + 3, last, ib + k, ib + k)
        out[RAYS_SE + k] = rectangle_sum_dd(hi, lo, 0, ia - 3, ib + k, ib + k)


@njit(cache=True)
def window_sums(values: np.ndarray, iy: int, ix: int, out: np.ndarray) -> None:
    """out[0..8] = the quantity on the 9 window cells (0 off the grid)."""
    ny, nx = values.shape
    for dr in range(-1, 2):
        r = iy + dr
        for dc in range(-1, 2):
            c = ix + dc
            k = (dr + 1) * 3 + (dc + 1)
            out[k] = values[r, c] if (0 <= r < ny and 0 <= c < nx) else 0.0
