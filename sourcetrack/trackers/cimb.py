"""CIMB (Ojeda et al. 2021) as its authors implement it (docs/method.md §5): the same kernel
update as the proposed method, information gain from the sum of per-cell Bernoulli KL divergences

    D(p ‖ q) = Σ_i [p_i log(p_i/q_i) + (1 − p_i) log((1 − p_i)/(1 − q_i))]

on the same normalised belief.

Cheapest exact form. With p_i = s·q_i on a region of constant kernel value (s = v/Z), the first
sum is the categorical KL Σ_R s_R M_R log s_R. Writing u = q(s − 1)/(1 − q), the second term of
one cell is (1 − q)(1 − u)log(1 − u) = (1 − q)φ(u) − (p − q), φ(u) = (1 − u)log(1 − u) + u =
Σ_{n≥2} uⁿ/(n(n − 1)) ≥ 0. The first sum is likewise Σ_R M_R φ(1 − s_R) + (Σp − Σq), and the
two (Σp − Σq) terms cancel exactly, leaving a sum of non-negative terms (no cancellation):

    D = Σ_R M_R φ(1 − s_R) + Σ_i (1 − q_i) φ(u_i).

For the many "light" cells the second sum is a short power series in (s_R − 1) whose
coefficients are region sums T_n(R) = Σ q^n/(1 − q)^{n−1}, each O(1) from a binned rotated
prefix table (``region_sums``). With σ = max |s_R − 1| over all candidates, outcomes and regions,
|u| ≤ q·σ/(1 − q) for every cell, so each cell knows the order it needs for a truncation error
below 1e-15 of its leading term (a bound, not an estimate; ``U_MAX``). Per call the order N is
the one minimising (N − 1 power tables) + (cells needing more than N, done exactly per candidate,
"heavy") by a simple cost model; the 9 window cells are always exact. Edge-band candidates
(authors' rule) add their labels' power sums from the same tables (each label is a union of
closed-form regions around the window's centre, ``candidate_regions``).

``next_waypoint`` needs only the winner: ``first_look`` bounds every candidate's second term
from both sides through one table of q²/(1 − q) built with the masses (``phi_factor``,
``phi_factor_below``) and ends the decision when the bounds settle it; otherwise the exact
pass computes candidates in decreasing order of their upper bounds while one can still win
(docs/performance.md §3, sixth and seventh passes).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sourcetrack.trackers.base import register
from sourcetrack.trackers.candidate_regions import RegionJob
from sourcetrack.trackers.candidate_selection import TIE_RTOL
from sourcetrack.trackers.categorical_kl import (
    CategoricalKL,
    categorical_kl_regions,
    direct_parts,
    phi,
)
from sourcetrack.trackers.kernel_regions import (
    N_REGIONS,
    N_WINDOW,
    region_label,
)
from sourcetrack.trackers.kernel_tracker import KernelTracker
from sourcetrack.trackers.region_sums import (
    SQUARE_FLOOR_TERM,
    outer_bounds,
    row_bin_runs,
    table_shape,
)

N_MAX = 12  # highest power of the series (series_orders spells out its 11 thresholds)
TOL = 1e-15  # relative truncation bound of the series
BOUND_RTOL = 1e-9  # margin on the pruning bounds, far above their rounding


def _u_max_table() -> np.ndarray:
    """u_max[N]: largest |u| with 2|u|^(N−1) / (N(N+1)(1 − |u|)) ≤ TOL (bisection)."""
    out = np.zeros(N_MAX + 1)
    for n in range(2, N_MAX + 1):
        lo, hi = 0.0, 0.5
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            bound = 2.0 * mid ** (n - 1) / (n * (n + 1) * (1.0 - mid))
            lo, hi = (mid, hi) if bound <= TOL else (lo, mid)
        out[n] = lo
    return out


U_MAX = _u_max_table()
assert N_MAX == 12 and np.all(np.diff(U_MAX[2:]) > 0)  # what series_orders relies on
COEF = np.array([0.0, 0.0] + [1.0 / (n * (n - 1)) for n in range(2, N_MAX + 1)])


@njit(cache=True)
def cell_term(q: float, s: float) -> float:
    """(1 − q)·φ(u), u = q(s − 1)/(1 − q): one cell's (1 − p)log((1 − p)/(1 − q)) + (p − q)."""
    if q <= 0.0 or q >= 1.0:
        return 0.0  # q = 1: all mass in this cell, the posterior equals the prior
    return (1.0 - q) * phi(q * (s - 1.0) / (1.0 - q))


@njit(cache=True)
def bernoulli_direct(q: np.ndarray, kernel: np.ndarray) -> float:
    """Σ_i [p log(p/q) + (1 − p) log((1 − p)/(1 − q))], p = q·K/Z, cell by cell.

    = Σ q·φ(1 − s) + Σ (1 − q)·φ(u): the (Σp − Σq) terms of the two halves cancel exactly.
    """
    ny, nx = q.shape
    z = 0.0
    for r in range(ny):
        for c in range(nx):
            z += q[r, c] * kernel[r, c]
    acc, _ = direct_parts(q, kernel)
    for r in range(ny):
        for c in range(nx):
            acc += cell_term(q[r, c], kernel[r, c] / z)
    return acc


@njit(cache=True, error_model="numpy")
def series_orders(
    q: np.ndarray, sigma: float, need: np.ndarray, ratio: np.ndarray, above: np.ndarray
) -> None:
    """need[r, c] = the series order cell (r, c) needs: the smallest N ≥ 2 with
    |u| ≤ q·σ/(1 − q) ≤ u_max(N) (N_MAX + 1: more than the series has; 0: an empty cell, or
    one holding all the mass, whose term is 0); ``ratio`` = q/(1 − q) (read only where
    need > 0); ``above[m]`` = the number of cells that need more than m (m = 2..N_MAX).

    U_MAX increases with N, so the order is 2 plus the number of thresholds u exceeds (a
    NaN exceeds none: order 2). Written without branches, with one counter per threshold, so
    that the pass over the grid runs in SIMD lanes (numpy's error model: the division of an
    empty or full cell gives a value that is never read instead of raising).
    """
    n = q.size
    qf = q.reshape(-1)
    nf = need.reshape(-1)
    rf = ratio.reshape(-1)
    l2, l3, l4, l5, l6, l7 = U_MAX[2], U_MAX[3], U_MAX[4], U_MAX[5], U_MAX[6], U_MAX[7]
    l8, l9, l10, l11, l12 = U_MAX[8], U_MAX[9], U_MAX[10], U_MAX[11], U_MAX[12]
    c2 = c3 = c4 = c5 = c6 = c7 = c8 = c9 = c10 = c11 = c12 = 0
    for i in range(n):
        v = qf[i]
        rt = v / (1.0 - v)
        u = rt * sigma
        ok = not (v <= 0.0 or v >= 1.0)
        b2 = ok and u > l2
        b3 = ok and u > l3
        b4 = ok and u > l4
        b5 = ok and u > l5
        b6 = ok and u > l6
        b7 = ok and u > l7
        b8 = ok and u > l8
        b9 = ok and u > l9
        b10 = ok and u > l10
        b11 = ok and u > l11
        b12 = ok and u > l12
        c2 += b2
        c3 += b3
        c4 += b4
        c5 += b5
        c6 += b6
        c7 += b7
        c8 += b8
        c9 += b9
        c10 += b10
        c11 += b11
        c12 += b12
        rf[i] = rt
        nf[i] = (2 + b2 + b3 + b4 + b5 + b6 + b7 + b8 + b9 + b10 + b11 + b12) if ok else 0
    above[0] = above[1] = 0
    above[2], above[3], above[4], above[5], above[6], above[7] = c2, c3, c4, c5, c6, c7
    above[8], above[9], above[10], above[11], above[12] = c8, c9, c10, c11, c12


@njit(cache=True)
def binned_powers(
    q: np.ndarray,
    need: np.ndarray,
    ratio: np.ndarray,
    order: int,
    a_lo: int,
    b_lo: int,
    T: np.ndarray,
) -> None:
    """T[:, :, n − 2] = binned rotated prefix sums of q^n/(1 − q)^(n−1) over light cells.

    ``need[r, c]`` is the series order a cell needs (0: nothing to add; > ``order``: heavy,
    done exactly elsewhere) and ``ratio`` = q/(1 − q), so the many tiny cells of a concentrated
    belief cost one or two terms. Powers are the last axis so that one region query reads all
    of them contiguously.
    """
    ny, nx = q.shape
    nb = T.shape[0] - 1
    m = order - 1
    T[:, :, :m] = 0.0
    tf = T.reshape(((nb + 1) * (nb + 1), T.shape[2]))
    runs = np.empty((6, 3), dtype=np.int64)
    for r in range(ny):
        # Each (bin, power) sum adds its cells in row-major order, as with rotated_bin cell by
        # cell; along a run of one open bin the first power's sum stays in a register.
        n_runs = row_bin_runs(r, nx, a_lo, b_lo, nb, runs)
        for s in range(n_runs):
            flat = runs[s, 1]
            step = runs[s, 2]
            s0 = tf[flat, 0]
            for c in range(runs[s, 0], runs[s + 1, 0]):
                nd = need[r, c]
                if nd != 0 and nd <= order:
                    rt = ratio[r, c]
                    t = q[r, c] * rt
                    if step == 0:
                        s0 += t
                    else:
                        tf[flat, 0] += t
                    for p in range(1, nd - 1):
                        t *= rt
                        tf[flat, p] += t
                flat += step
            if step == 0:
                tf[flat, 0] = s0
    for a in range(1, nb + 1):
        for b in range(2, nb + 1):
            for p in range(m):
                T[a, b, p] += T[a, b - 1, p]
    for a in range(2, nb + 1):
        for b in range(1, nb + 1):
            for p in range(m):
                T[a, b, p] += T[a - 1, b, p]


@njit(cache=True)
def regular_term(
    k: int,
    q: np.ndarray,
    a_lo: int,
    b_lo: int,
    cand_iy: np.ndarray,
    cand_ix: np.ndarray,
    S: np.ndarray,
    T: np.ndarray,
    m: int,
    heavy: np.ndarray,
    nh: int,
    part_or: np.ndarray,
    out: np.ndarray,
) -> None:
    """out[k, o] += the second term of closed-form candidate k, both outcomes.

    The 16 outer regions' series region by region: the region's power sums read from the
    tables as the series needs them, the two outcomes' sums side by side in registers, each
    adding its terms in power order from 0.0 (an empty region adds cf·dⁿ·0.0); then the 9
    window cells and the heavy cells exactly. ``part_or`` (2, N_REGIONS): work array.
    """
    ny, nx = q.shape
    last = T.shape[0] - 2  # the tables' upper open bin
    iy = cand_iy[k]
    ix = cand_ix[k]
    ia = iy - ix + nx - 1 - a_lo + 1
    ib = iy + ix - b_lo + 1
    for r in range(N_WINDOW, N_REGIONS):
        ia0, ia1, ib0, ib1 = outer_bounds(r, ia, ib, last)
        empty = ia0 > ia1 or ib0 > ib1
        d0 = S[k, 0, r] - 1.0
        d1 = S[k, 1, r] - 1.0
        dn0 = d0 * d0
        dn1 = d1 * d1
        part0 = 0.0
        part1 = 0.0
        for p in range(m):
            t = 0.0 if empty else ((T[ia1 + 1, ib1 + 1, p] - T[ia0, ib1 + 1, p])
                                   - (T[ia1 + 1, ib0, p] - T[ia0, ib0, p]))
            cf = COEF[p + 2]
            part0 += cf * dn0 * t
            dn0 *= d0
            part1 += cf * dn1 * t
            dn1 *= d1
        part_or[0, r] = part0
        part_or[1, r] = part1
    for o in range(2):
        acc = 0.0
        for r in range(N_WINDOW, N_REGIONS):
            acc += part_or[o, r]
        for dr in range(-1, 2):
            rr = iy + dr
            if rr < 0 or rr >= ny:
                continue
            for dc in range(-1, 2):
                cc = ix + dc
                if cc < 0 or cc >= nx:
                    continue
                acc += cell_term(q[rr, cc], S[k, o, (dr + 1) * 3 + (dc + 1)])
        for h in range(nh):
            hr = heavy[h] // nx
            hc = heavy[h] % nx
            dr = hr - iy
            dc = hc - ix
            if -1 <= dr <= 1 and -1 <= dc <= 1:
                continue  # window cells are done above
            acc += cell_term(q[hr, hc], S[k, o, region_label(dr, dc)])
        out[k, o] += acc


@njit(cache=True)
def band_term(
    k: int,
    q: np.ndarray,
    S: np.ndarray,
    band_slot: np.ndarray,
    band_labels: np.ndarray,
    band_centre: np.ndarray,
    band_region_label: np.ndarray,
    T: np.ndarray,
    need: np.ndarray,
    ratio: np.ndarray,
    order: int,
    a_lo: int,
    b_lo: int,
    heavy: np.ndarray,
    nh: int,
    band_T: np.ndarray,
    out: np.ndarray,
) -> None:
    """out[k, o] += the second term of edge-band candidate k, both outcomes.

    Its labels are unions of the closed-form regions around its window's centre, so a
    label's power sums are those regions' (the tables for the outer ones, the centre's window
    cells directly), added in region order; every label goes through the series, the heavy
    cells exactly.
    """
    ny, nx = q.shape
    last = T.shape[0] - 2
    m = order - 1
    j = band_slot[k]
    cy = band_centre[j, 0]
    cx = band_centre[j, 1]
    ia = cy - cx + nx - 1 - a_lo + 1
    ib = cy + cx - b_lo + 1
    band_T[:, :m] = 0.0
    for r in range(N_REGIONS):
        lab = band_region_label[j, r]
        if lab < 0:
            continue
        if r < N_WINDOW:
            rr = cy + r // 3 - 1
            cc = cx + r % 3 - 1
            nd = need[rr, cc]
            if nd != 0 and nd <= order:
                rt = ratio[rr, cc]
                t = q[rr, cc] * rt
                for p in range(nd - 1):
                    band_T[lab, p] += t
                    t *= rt
            continue
        ia0, ia1, ib0, ib1 = outer_bounds(r, ia, ib, last)
        if ia0 > ia1 or ib0 > ib1:
            continue
        for p in range(m):
            band_T[lab, p] += ((T[ia1 + 1, ib1 + 1, p] - T[ia0, ib1 + 1, p])
                               - (T[ia1 + 1, ib0, p] - T[ia0, ib0, p]))
    labels = band_labels[j]
    for o in range(2):
        acc = 0.0
        for r in range(N_REGIONS):
            d = S[k, o, r] - 1.0
            dn = d * d
            part = 0.0
            for p in range(m):
                part += COEF[p + 2] * dn * band_T[r, p]
                dn *= d
            acc += part
        for h in range(nh):
            hr = heavy[h] // nx
            hc = heavy[h] % nx
            acc += cell_term(q[hr, hc], S[k, o, labels[hr, hc]])
        out[k, o] += acc


@njit(cache=True, inline="always")
def phi_factor(d: float, r_top: float) -> float:
    """c with (1 − q)φ(u) ≤ c·d²·q²/(1 − q) for every cell of a region whose posterior
    ratio is s = 1 + d and whose cells have q/(1 − q) ≤ ``r_top``, u = q·d/(1 − q).

    φ(0) = φ'(0) = 0 and φ''(u) = 1/(1 − u): for d ≤ 0 (u ≤ 0) φ'' ≤ 1, so φ(u) ≤ u²/2; for
    d > 0, 0 < u ≤ U = r_top·d, so φ(u) ≤ u²/(2(1 − U)) ≤ u²(1 + U + 2U²)/2 while U ≤ ½
    ((1 + U + 2U²)(1 − U) = 1 + U²(1 − 2U)); and always φ(u) ≤ u² (u ≤ 1 since p = s·q ≤ 1,
    and the series' coefficients 1/(n(n − 1)) add up to 1). No division: this runs 25 × 2
    times per candidate."""
    big_u = r_top * d
    c = 0.5 + big_u * (0.5 + big_u)
    return 0.5 if d <= 0.0 else (c if c < 1.0 else 1.0)


@njit(cache=True, inline="always")
def phi_factor_below(d: float, r_top: float) -> float:
    """c with (1 − q)φ(u) ≥ c·d²·q²/(1 − q) for every such cell (see ``phi_factor``): for
    d ≥ 0, 0 ≤ u < 1 and φ'' ≥ 1, so φ(u) ≥ u²/2; for d < 0, u ≥ −r_top·|d| and
    φ'' ≥ 1/(1 + r_top·|d|) ≥ 1 − r_top·|d|, so φ(u) ≥ u²(1 − r_top·|d|)/2 (0 if that is
    negative)."""
    c = 0.5 + 0.5 * r_top * d
    return 0.5 if d >= 0.0 else (c if c > 0.0 else 0.0)


@njit(cache=True, inline="always")
def second_term_bounds(
    k: int,
    cy: int,
    cx: int,
    labels: np.ndarray,
    ny: int,
    nx: int,
    a_lo: int,
    b_lo: int,
    S: np.ndarray,
    squares: np.ndarray,
    slack: float,
    slack_below: float,
    r_top: float,
    patch_c2: np.ndarray,
    patch_r: np.ndarray,
    py0: int,
    px0: int,
    t: np.ndarray,
    t_below: np.ndarray,
    top: np.ndarray,
    want_lower: bool,
) -> tuple[float, float, float, float]:
    """Upper and lower bounds of candidate k's second term, both outcomes: (upper hit,
    upper miss, lower hit, lower miss; the lower ones 0, which also bounds the term, unless
    ``want_lower``).

    A cell's term (1 − q)φ(u) is at most c·(s − 1)²·q²/(1 − q) (``phi_factor``), so region
    R's is at most c·(s_R − 1)² times its squares' sum: for an outer region from ``squares``
    (plus ``slack``: the table's rounding and what it leaves out, ``SQUARE_FLOOR``; its cells'
    q/(1 − q) ≤ ``r_top``), for a window cell its own q²/(1 − q) and q/(1 − q)
    (``patch_c2``, ``patch_r``: the candidates' windows from (py0, px0)). The regions are the
    closed form's around (cy, cx): the candidate's cell, or for one in the edge band its
    window's centre, whose closed-form regions make up its labels (``labels[R]``: the label
    of R, −1 none; 0..24 in order for a closed-form candidate). The lower bounds use
    ``phi_factor_below`` and the table's sums less their rounding (``slack_below``; the cells
    it leaves out add ≥ 0). ``t``, ``t_below``, ``top``: work arrays of N_REGIONS.
    """
    last = squares.shape[0] - 2
    ia = cy - cx + nx - 1 - a_lo + 1
    ib = cy + cx - b_lo + 1
    for r in range(N_WINDOW):
        rr = cy + r // 3 - 1
        cc = cx + r % 3 - 1
        inside = 0 <= rr < ny and 0 <= cc < nx and labels[r] >= 0
        t[r] = patch_c2[rr - py0, cc - px0] if inside else 0.0
        t_below[r] = t[r]
        top[r] = patch_r[rr - py0, cc - px0] if inside else 0.0
    for r in range(N_WINDOW, N_REGIONS):
        ia0, ia1, ib0, ib1 = outer_bounds(r, ia, ib, last)
        if ia0 > ia1 or ib0 > ib1 or labels[r] < 0:
            t[r] = 0.0
            t_below[r] = 0.0
        else:
            v = ((squares[ia1 + 1, ib1 + 1, 0] - squares[ia0, ib1 + 1, 0])
                 - (squares[ia1 + 1, ib0, 0] - squares[ia0, ib0, 0]))  # fmt: skip
            t[r] = (v if v > 0.0 else 0.0) + slack
            v -= slack_below
            t_below[r] = v if v > 0.0 else 0.0
        top[r] = r_top
    b0 = 0.0
    b1 = 0.0
    l0 = 0.0
    l1 = 0.0
    for r in range(N_REGIONS):
        lab = labels[r]
        lab = lab if lab >= 0 else 0  # t[r] = 0 then
        d0 = S[k, 0, lab] - 1.0
        d1 = S[k, 1, lab] - 1.0
        e0 = d0 * d0
        e1 = d1 * d1
        b0 += phi_factor(d0, top[r]) * e0 * t[r]
        b1 += phi_factor(d1, top[r]) * e1 * t[r]
        if want_lower:
            l0 += phi_factor_below(d0, top[r]) * e0 * t_below[r]
            l1 += phi_factor_below(d1, top[r]) * e1 * t_below[r]
    return b0, b1, l0, l1


@njit(cache=True, inline="always")
def quick_upper_bounds(
    k: int,
    iy: int,
    ix: int,
    nx: int,
    a_lo: int,
    b_lo: int,
    S: np.ndarray,
    squares: np.ndarray,
    slack: float,
    patch_c2: np.ndarray,
    py0: int,
    px0: int,
    ny: int,
) -> tuple[float, float]:
    """Upper bounds of closed-form candidate k's second term (hit, miss), looser than
    ``second_term_bounds``' and cheaper: φ's factor is at most 1 (``phi_factor``), the window
    cells and the four cones take their own squares, and the twelve rays, which fill the rest
    of the grid, share what the table's total leaves (``total − cones − window``) at their
    largest (s − 1)². Each cone's and the total's rounding is far below the ``slack`` added per
    region (``slack`` also covers the cells the table leaves out)."""
    last = squares.shape[0] - 2
    nb = squares.shape[0] - 1
    ia = iy - ix + nx - 1 - a_lo + 1
    ib = iy + ix - b_lo + 1
    b0 = 0.0
    b1 = 0.0
    rest = squares[nb, nb, 0]
    for r in range(N_WINDOW):
        rr = iy + r // 3 - 1
        cc = ix + r % 3 - 1
        if 0 <= rr < ny and 0 <= cc < nx:
            t = patch_c2[rr - py0, cc - px0]
            d0 = S[k, 0, r] - 1.0
            d1 = S[k, 1, r] - 1.0
            b0 += d0 * d0 * t
            b1 += d1 * d1 * t
            rest -= t
    for r in range(N_WINDOW, N_WINDOW + 4):  # the cones
        ia0, ia1, ib0, ib1 = outer_bounds(r, ia, ib, last)
        if ia0 > ia1 or ib0 > ib1:
            continue
        v = ((squares[ia1 + 1, ib1 + 1, 0] - squares[ia0, ib1 + 1, 0])
             - (squares[ia1 + 1, ib0, 0] - squares[ia0, ib0, 0]))  # fmt: skip
        t = (v if v > 0.0 else 0.0) + slack
        d0 = S[k, 0, r] - 1.0
        d1 = S[k, 1, r] - 1.0
        b0 += d0 * d0 * t
        b1 += d1 * d1 * t
        rest -= v
    rays = (rest if rest > 0.0 else 0.0) + 40.0 * slack
    e0 = 0.0
    e1 = 0.0
    for r in range(N_WINDOW + 4, N_REGIONS):
        d0 = S[k, 0, r] - 1.0
        d1 = S[k, 1, r] - 1.0
        e0 = max(e0, d0 * d0)
        e1 = max(e1, d1 * d1)
    return b0 + e0 * rays, b1 + e1 * rays


@njit(cache=True)
def all_second_term_bounds(
    q: np.ndarray,
    a_lo: int,
    b_lo: int,
    cand_iy: np.ndarray,
    cand_ix: np.ndarray,
    n: int,
    regular: np.ndarray,
    S: np.ndarray,
    band_slot: np.ndarray,
    band_centre: np.ndarray,
    band_region_label: np.ndarray,
    squares: np.ndarray,
    q_top: float,
    p_hit: np.ndarray,
    first: np.ndarray,
    lower_for_all: bool,
    bounds: np.ndarray,
) -> None:
    """bounds[k] = ``second_term_bounds`` of every candidate, closed-form and edge-band:
    (upper hit, upper miss, lower hit, lower miss); ``q_top``: the largest q < 1 of the grid.

    The lower bounds are computed for every candidate when ``lower_for_all``; otherwise only
    for the two likeliest to hold the best lower bound of a gain p·D_hit + (1 − p)·D_miss
    (``p_hit``: p; ``first``: the first terms): the best first term's and the best upper
    bound's; the others keep 0 (the term is ≥ 0), which costs a decision nothing but time.
    """
    r_top = q_top / (1.0 - q_top)
    ny, nx = q.shape
    nb = squares.shape[0] - 1
    slack_below = (ny * nx + nb * nb) * 2.3e-16 * abs(squares[nb, nb, 0])  # the rounding
    slack = slack_below + ny * nx * SQUARE_FLOOR_TERM
    # Every window cell's q²/(1 − q) and q/(1 − q), once: the candidates' windows (band
    # windows' centres lie among the candidates) fit the candidates' box grown by one cell.
    py0 = px0 = 1 << 30
    py1 = px1 = -(1 << 30)
    for k in range(n):
        py0 = min(py0, cand_iy[k] - 1)
        py1 = max(py1, cand_iy[k] + 1)
        px0 = min(px0, cand_ix[k] - 1)
        px1 = max(px1, cand_ix[k] + 1)
    patch_c2 = np.zeros((py1 - py0 + 1, px1 - px0 + 1))
    patch_r = np.zeros((py1 - py0 + 1, px1 - px0 + 1))
    for rr in range(max(py0, 0), min(py1, ny - 1) + 1):
        for cc in range(max(px0, 0), min(px1, nx - 1) + 1):
            v = q[rr, cc]
            if 0.0 < v < 1.0:  # else the exact term is 0
                rv = v / (1.0 - v)
                patch_r[rr - py0, cc - px0] = rv
                patch_c2[rr - py0, cc - px0] = v * rv
    identity = np.arange(N_REGIONS)
    t = np.empty(N_REGIONS)
    t_below = np.empty(N_REGIONS)
    top_r = np.empty(N_REGIONS)
    # Without every lower bound (the first look), a closed-form candidate whose gain cannot
    # reach the best first term's tie band even with ``quick_upper_bounds`` keeps those: it
    # can then neither win, nor tie, nor set the bound that settles a decision or orders the
    # exact pass (first_look's tests use the same margins against a best that is ≥ this one).
    # About two thirds of the candidates, each for about half the cost of its close bounds.
    floor = np.inf
    if not lower_for_all:
        low0 = -np.inf
        for k in range(n):
            v = p_hit[k] * first[k, 0] + (1.0 - p_hit[k]) * first[k, 1]
            if v > low0:
                low0 = v
        if low0 > -np.inf:
            floor = low0 * (1.0 - BOUND_RTOL) - TIE_RTOL * max(abs(low0), 1e-300)
    for k in range(n):
        if regular[k]:
            if floor < np.inf:
                u0, u1 = quick_upper_bounds(k, cand_iy[k], cand_ix[k], nx, a_lo, b_lo, S,
                                            squares, slack, patch_c2, py0, px0, ny)
                v = p_hit[k] * (first[k, 0] + u0) + (1.0 - p_hit[k]) * (first[k, 1] + u1)
                if v * (1.0 + BOUND_RTOL) < floor:
                    bounds[k, 0] = u0
                    bounds[k, 1] = u1
                    bounds[k, 2] = 0.0
                    bounds[k, 3] = 0.0
                    continue
            cy, cx, labels = cand_iy[k], cand_ix[k], identity
        else:
            j = band_slot[k]
            cy, cx, labels = band_centre[j, 0], band_centre[j, 1], band_region_label[j]
        b0, b1, l0, l1 = second_term_bounds(k, cy, cx, labels, ny, nx, a_lo, b_lo, S, squares,
                                            slack, slack_below, r_top, patch_c2, patch_r, py0,
                                            px0, t, t_below, top_r, lower_for_all)  # fmt: skip
        bounds[k, 0] = b0
        bounds[k, 1] = b1
        bounds[k, 2] = l0
        bounds[k, 3] = l1
    if lower_for_all or n == 0:
        return
    best_first = best_upper = 0
    top_first = top_upper = -np.inf
    for k in range(n):
        v = p_hit[k] * first[k, 0] + (1.0 - p_hit[k]) * first[k, 1]
        if v > top_first:
            top_first = v
            best_first = k
        v += p_hit[k] * bounds[k, 0] + (1.0 - p_hit[k]) * bounds[k, 1]
        if v > top_upper:
            top_upper = v
            best_upper = k
    for k in (best_first, best_upper):
        if regular[k]:
            cy, cx, labels = cand_iy[k], cand_ix[k], identity
        else:
            j = band_slot[k]
            cy, cx, labels = band_centre[j, 0], band_centre[j, 1], band_region_label[j]
        b0, b1, l0, l1 = second_term_bounds(k, cy, cx, labels, ny, nx, a_lo, b_lo, S, squares,
                                            slack, slack_below, r_top, patch_c2, patch_r, py0,
                                            px0, t, t_below, top_r, True)  # fmt: skip
        bounds[k, 2] = l0
        bounds[k, 3] = l1


@njit(cache=True)
def first_look(
    q: np.ndarray,
    a_lo: int,
    b_lo: int,
    cand_iy: np.ndarray,
    cand_ix: np.ndarray,
    n: int,
    regular: np.ndarray,
    S: np.ndarray,
    band_slot: np.ndarray,
    band_centre: np.ndarray,
    band_region_label: np.ndarray,
    squares: np.ndarray,
    q_top: float,
    p_hit: np.ndarray,
    bound: np.ndarray,
    out: np.ndarray,
) -> tuple[bool, float]:
    """(whether the winner is settled before any series, the best lower bound of a gain):
    with the first term (``out`` on entry), ``second_term_bounds``
    (``all_second_term_bounds``) bound each gain from above and below, through ``squares``
    (the table of q²/(1 − q) over every cell, built with the masses).
    If the best lower bound clears every other candidate's upper bound and the tie band
    (TIE_RTOL, with a BOUND_RTOL margin each side), that candidate wins whatever the series
    give: the others get −inf and it keeps its lower bound (``out`` += the second term's
    lower bounds). Otherwise ``bound`` holds every candidate's upper bound for the exact
    pass."""
    second = np.empty((n, 4))
    all_second_term_bounds(q, a_lo, b_lo, cand_iy, cand_ix, n, regular, S, band_slot,
                           band_centre, band_region_label, squares, q_top, p_hit, out, False,
                           second)  # fmt: skip
    top = -1
    low = -np.inf
    for k in range(n):
        v = p_hit[k] * (out[k, 0] + second[k, 2]) + (1.0 - p_hit[k]) * (out[k, 1] + second[k, 3])
        if v > low:
            low = v
            top = k
    if top < 0:  # no finite lower bound: the exact pass computes every candidate
        bound[:n] = np.inf
        return False, low
    high = -np.inf
    for k in range(n):
        v = p_hit[k] * (out[k, 0] + second[k, 0]) + (1.0 - p_hit[k]) * (out[k, 1] + second[k, 1])
        if k != top and v > high:
            high = v
        bound[k] = v
    settled = low * (1.0 - BOUND_RTOL) - TIE_RTOL * max(abs(low), 1e-300) > high * (
        1.0 + BOUND_RTOL)
    if settled:
        for k in range(n):
            if k != top:
                out[k, 0] = -np.inf
                out[k, 1] = -np.inf
        out[top, 0] += second[top, 2]  # its lower bound
        out[top, 1] += second[top, 3]
    return settled, low


@njit(cache=True)
def bernoulli_second_term(
    q: np.ndarray,
    a_lo: int,
    b_lo: int,
    cand_iy: np.ndarray,
    cand_ix: np.ndarray,
    n: int,
    regular: np.ndarray,
    M: np.ndarray,
    S: np.ndarray,
    band_slot: np.ndarray,
    band_labels: np.ndarray,
    band_centre: np.ndarray,
    band_region_label: np.ndarray,
    T: np.ndarray,
    need: np.ndarray,
    ratio: np.ndarray,
    heavy: np.ndarray,
    band_T: np.ndarray,
    squares: np.ndarray,
    q_top: float,
    prune: bool,
    p_hit: np.ndarray,
    bound: np.ndarray,
    out: np.ndarray,
) -> tuple[int, int, int]:
    """out[k, o] += Σ_i (1 − q_i)φ(u_i) for every candidate (closed-form and edge-band);
    ``out`` holds the first term (``categorical_kl_regions`` without offset) on entry.

    ``band_centre``, ``band_region_label``: the band candidates' closed-form regions
    (``kernel_work.BandSet``); ``band_T`` (N_REGIONS, N_MAX − 1): work array for one band
    candidate's power sums per label; ``squares``, ``q_top``: ``RegionJob``'s. ``prune``: only the
    winner of the gain p·D_hit + (1 − p)·D_miss (``p_hit``: p) is needed; a candidate whose
    upper bound (``first_look``; ``bound``: work array ≥ n) cannot reach the tie band of the
    best exact gain is left out, its out[k] −inf. The gains computed are the same to the bit
    either way.

    Returns (series order N, number of heavy cells, candidates computed exactly).
    """
    ny, nx = q.shape
    if n == 0:
        return 0, 0, 0
    # First look whether the bounds settle the winner; if not, bound[] holds the first look's
    # bounds for the exact pass.
    low = -np.inf  # the best lower bound of a gain (the first look's)
    if prune:
        settled, low = first_look(q, a_lo, b_lo, cand_iy, cand_ix, n, regular, S, band_slot,
                                  band_centre, band_region_label, squares, q_top, p_hit,
                                  bound, out)  # fmt: skip
        if settled:
            return 0, 0, 0
    sigma = 0.0  # max |s_R − 1| over the regions the series serves: bounds every cell's |u|
    for k in range(n):
        first = N_WINDOW if regular[k] else 0  # band: every region goes through the series
        for o in range(2):
            for r in range(first, N_REGIONS):
                if M[k, r] > 0.0:
                    d = abs(S[k, o, r] - 1.0)
                    if d > sigma:
                        sigma = d
    # Series order each cell needs (and how many cells need more than each order).
    above = np.zeros(N_MAX + 1, dtype=np.int64)
    series_orders(q, sigma, need, ratio, above)
    # Order N minimising (N − 1) power tables + heavy cells (need > N) × candidates × 2.
    nb = T.shape[0] - 1
    table_cost = ny * nx + nb * nb + n * 16.0 * 6.0
    heavy_cost = n * 2.0 * 40.0
    order = 2
    best = np.inf
    for m in range(2, N_MAX + 1):
        cost = (m - 1) * table_cost + above[m] * heavy_cost
        if cost < best:
            best = cost
            order = m
    # The heavy cells (need > N), done exactly per candidate: flat indices, row-major.
    nh = 0
    need_flat = need.reshape(-1)
    for i in range(ny * nx):
        if need_flat[i] > order:
            heavy[nh] = i
            nh += 1
    binned_powers(q, need, ratio, order, a_lo, b_lo, T)
    m = order - 1
    part_or = np.empty((2, N_REGIONS))
    if not prune:
        for k in range(n):
            if regular[k]:
                regular_term(k, q, a_lo, b_lo, cand_iy, cand_ix, S, T, m, heavy, nh, part_or, out)
            else:
                band_term(k, q, S, band_slot, band_labels, band_centre, band_region_label, T,
                          need, ratio, order, a_lo, b_lo, heavy, nh, band_T, out)  # fmt: skip
        return order, nh, n
    # Only the winner is needed: the candidates in decreasing order of the first look's upper
    # bound of their gain, exactly until no bound can reach the best gain's tie band; the
    # rest get −inf (they can neither win nor tie). The best gain is at least the best lower
    # bound, whose candidate has an upper bound above it, so is computed before the stop.
    best = low
    n_exact = 0
    while True:
        top = -1
        top_bound = -np.inf
        for k in range(n):
            if bound[k] > top_bound:
                top_bound = bound[k]
                top = k
        if top < 0:
            break
        if top_bound * (1.0 + BOUND_RTOL) < best - TIE_RTOL * max(abs(best), 1e-300):
            break  # every bound left is ≤ this one
        bound[top] = -np.inf
        if regular[top]:
            regular_term(top, q, a_lo, b_lo, cand_iy, cand_ix, S, T, m, heavy, nh, part_or, out)
        else:
            band_term(top, q, S, band_slot, band_labels, band_centre, band_region_label, T,
                      need, ratio, order, a_lo, b_lo, heavy, nh, band_T, out)  # fmt: skip
        n_exact += 1
        v = p_hit[top] * out[top, 0] + (1.0 - p_hit[top]) * out[top, 1]
        if v > best:
            best = v
    for k in range(n):
        if bound[k] > -np.inf:  # pruned
            out[k, 0] = -np.inf
            out[k, 1] = -np.inf
    return order, nh, n_exact


class BernoulliKL(CategoricalKL):
    """Sum of per-cell Bernoulli KL divergences (the CIMB information gain)."""

    name = "bernoulli"
    squares = True  # the first look's bounds

    def setup(self, grid_shape: tuple[int, int], n_candidates: int, half: int = 5) -> None:
        ny, nx = grid_shape
        shape = table_shape(half)
        self._T = np.zeros((*shape, N_MAX - 1))
        self._heavy = np.zeros(ny * nx, dtype=np.int64)
        self._need = np.zeros(grid_shape, dtype=np.int8)
        self._ratio = np.zeros(grid_shape)
        self._band_T = np.zeros((N_REGIONS, N_MAX - 1))
        # The band's closed-form regions when there is no band (read-only, as the cached are).
        self._no_band = (np.zeros((0, 2), dtype=np.int64), np.zeros((0, N_REGIONS), dtype=np.int64))
        for a in self._no_band:
            a.flags.writeable = False
        self._bound = np.empty(n_candidates)
        self.last_order = 0  # series order, heavy cells, candidates computed exactly (last call)
        self.last_heavy = 0
        self.last_exact = 0

    def regions(self, job: RegionJob, out: np.ndarray) -> None:
        # Σ_R M φ(1 − s) without the (Σp − Σq) offset: it cancels against the second term's.
        categorical_kl_regions(job.regular, job.M, job.S, job.LS, job.n, 0.0, out)
        band = job.band
        centre, region_label = self._no_band if band is None else (band.centre, band.region_label)
        self.last_order, self.last_heavy, self.last_exact = bernoulli_second_term(
            job.q, job.a_lo, job.b_lo, job.cand_iy, job.cand_ix, job.n, job.regular, job.M,
            job.S, job.band_slot, job.band_labels, centre, region_label, self._T, self._need,
            self._ratio, self._heavy, self._band_T, job.squares, job.q_top, job.prune,
            job.p_hit, self._bound, out,
        )  # fmt: skip


@register
class CIMB(KernelTracker):
    """Kernel update as the proposed method; IG from the summed per-cell Bernoulli KL."""

    name = "cimb"
    label = "CIMB"
    divergence_cls = BernoulliKL
