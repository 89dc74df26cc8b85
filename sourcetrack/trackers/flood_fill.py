"""The authors' breadth-first flood fill of the kernel, exact under either edge rule.

The closed form (``kernel_regions``) is exact everywhere under the symmetric edge rule, but
not for probes in the two rows / columns next to the north and east edges under the authors'
rule (``kernel_regions.is_regular``). For those probes the kernel comes from this ring-by-ring
fill, which records for every cell the set of window slots whose maximum it takes (one pass
serves the hit and the miss kernel) and compresses the sets to at most 25 region labels.

The labels of such a fill are a union of the closed form's 25 regions around the centre of the
probe's (shifted or clipped) window, ``kernel_regions.window_centre``: only the values differ
(a region may take other window slots than the closed form would give it, and two regions may
share a label). ``closed_form_labels`` finds which label each region carries and checks the
property; it holds for every band cell of every grid the tests sweep (up to 16 × 16 cells and
several larger ones) and is checked again for every map a tracker caches. So the region sums of
a band candidate are those of closed-form regions, O(1) each from the prefix tables of
``region_sums`` (``candidate_regions.prepare_band``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from sourcetrack.trackers.kernel_regions import N_REGIONS, axis_range


@njit(cache=True)
def bfs_masks(
    iy: int,
    ix: int,
    authors: bool,
    masks: np.ndarray,
    state: np.ndarray,
    cur: np.ndarray,
    nxt: np.ndarray,
) -> tuple[int, int]:
    """The authors' ring-by-ring flood fill, recording sets instead of values.

    masks[r, c] gets the 9-bit set of window slots (a·3 + b, slot (a, b) = cell
    (r_lo + a, c_lo + b)) whose maximum the cell takes, so one pass serves every kernel with
    the same geometry (hit and miss). Neighbourhoods use ``axis_range`` (the authors' edge rule
    or symmetric clipping). Returns the window anchor (r_lo, c_lo). O(cells), no allocation.
    """
    ny, nx = masks.shape
    r_lo, r_hi = axis_range(iy, ny, 1, authors)
    c_lo, c_hi = axis_range(ix, nx, 1, authors)
    masks[:, :] = 0
    state[:, :] = 0  # 0 unseen, 1 open (next ring), 2 closed
    n = 0
    for r in range(r_lo, r_hi + 1):
        for c in range(c_lo, c_hi + 1):
            masks[r, c] = 1 << ((r - r_lo) * 3 + (c - c_lo))
            if r == iy and c == ix:
                state[r, c] = 2  # the vehicle's own cell never spreads
            else:
                state[r, c] = 1
                cur[n] = r * nx + c
                n += 1
    a, b = cur, nxt
    while n > 0:
        for k in range(n):
            state[a[k] // nx, a[k] % nx] = 2
        m = 0
        for k in range(n):
            r = a[k] // nx
            c = a[k] % nx
            src = masks[r, c]
            rl, rh = axis_range(r, ny, 1, authors)
            cl, ch = axis_range(c, nx, 1, authors)
            for rr in range(rl, rh + 1):
                for cc in range(cl, ch + 1):
                    s = state[rr, cc]
                    if s == 2:
                        continue
                    if s == 0:
                        masks[rr, cc] = src
                        state[rr, cc] = 1
                        b[m] = rr * nx + cc
                        m += 1
                    else:
                        masks[rr, cc] |= src
        a, b = b, a
        n = m
    return r_lo, c_lo


@njit(cache=True)
def mask_max(w: np.ndarray, m: int) -> float:
    """Max of the window slots in the 9-bit set m (0 for the empty set)."""
    best = 0.0
    for bit in range(9):
        if m & (1 << bit):
            v = w[bit // 3, bit % 3]
            if v > best:
                best = v
    return best


@njit(cache=True)
def mask_max_table(w: np.ndarray, table: np.ndarray) -> None:
    """table[m] = max of the window slots in the 9-bit set m, for every m."""
    for m in range(512):
        table[m] = mask_max(w, m)


@njit(cache=True)
def fill_from_masks(masks: np.ndarray, table: np.ndarray, out: np.ndarray) -> None:
    ny, nx = masks.shape
    for r in range(ny):
        for c in range(nx):
            out[r, c] = table[masks[r, c]]


@njit(cache=True)
def band_label_map(
    iy: int,
    ix: int,
    authors: bool,
    masks: np.ndarray,
    state: np.ndarray,
    cur: np.ndarray,
    nxt: np.ndarray,
    labels: np.ndarray,
    region_mask: np.ndarray,
) -> int:
    """Exact flood fill of a probe at (iy, ix), compressed to region labels 0..R−1.

    labels[r, c] is the region of each cell, region_mask[R] its 9-bit set of window slots
    (see ``bfs_masks``). Returns R (≤ 25: at most 16 occur in the authors' edge band).
    """
    bfs_masks(iy, ix, authors, masks, state, cur, nxt)
    ids = np.full(512, -1, dtype=np.int64)
    n_reg = 0
    ny, nx = masks.shape
    for r in range(ny):
        for c in range(nx):
            m = masks[r, c]
            if ids[m] < 0:
                if n_reg == N_REGIONS:
                    raise ValueError("more than 25 kernel regions")
                ids[m] = n_reg
                region_mask[n_reg] = m
                n_reg += 1
            labels[r, c] = ids[m]
    return n_reg


@njit(cache=True)
def mask_region_values(w: np.ndarray, region_mask: np.ndarray, n_reg: int, out: np.ndarray):
    """out[R] = max of the window slots of region R (``band_label_map``), R < n_reg."""
    for rg in range(n_reg):
        out[rg] = mask_max(w, region_mask[rg])


@njit(cache=True)
def multiply_normalise_labels(belief: np.ndarray, labels: np.ndarray, vals: np.ndarray) -> None:
    """belief ← belief · vals[labels] / Σ(...) in place."""
    ny, nx = belief.shape
    total = 0.0
    for r in range(ny):
        for c in range(nx):
            v = belief[r, c] * vals[labels[r, c]]
            belief[r, c] = v
            total += v
    inv = 1.0 / total
    for r in range(ny):
        for c in range(nx):
            belief[r, c] *= inv


@njit(cache=True)
def closed_form_labels(
    labels: np.ndarray, ay: int, ax: int, offset_table: np.ndarray, out: np.ndarray
) -> bool:
    """out[R] = the label that ``labels`` (one flood fill's map, ``band_label_map``) gives the
    cells of closed-form region R around cell (ay, ax) (−1: R has no cell on the grid).

    ``offset_table``: ``kernel_regions.offset_labels`` of the grid. Returns False if some
    region R holds two labels, i.e. the map is not a union of the closed form's regions
    around (ay, ax).
    """
    ny, nx = labels.shape
    out[:] = -1
    for r in range(ny):
        row = r - ay + ny - 1
        off = nx - 1 - ax
        for c in range(nx):
            rg = offset_table[row, c + off]
            lab = labels[r, c]
            if out[rg] < 0:
                out[rg] = lab
            elif out[rg] != lab:
                return False
    return True
