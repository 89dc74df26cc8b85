"""Local angular kernel of the categorical belief update (docs/method.md §4) and its exact
closed-form propagation to the whole grid: 25 regions of constant value.

The kernel
----------
On the 3 × 3 window around the vehicle's cell every neighbour gets the Gaussian density
N(wrap(ideal − bearing); σ) of the angle between the ideal direction and the bearing from the
vehicle to the neighbour's centre; the vehicle's own cell gets N(0; σ_hit) on a hit and
N(π; σ_miss) on a miss. The authors then flood-fill the rest of the grid breadth first, ring by
ring, a cell reached from several cells of the previous ring taking the maximum.

Closed form of the flood fill (what this module computes, proved here)
----------------------------------------------------------------------
Let W be the window clipped to the grid (the in-grid 3 × 3 neighbourhood of the vehicle cell),
d(P) the Chebyshev distance from cell P to W, and ‖·‖ the Chebyshev norm. The BFS puts P in ring
d(P) (the window's non-centre cells are ring 0; the centre is closed from the start and never
spreads, and no cell outside W touches it because all its in-grid neighbours are in W).
Claim: for P outside W,

    value(P) = max{ w(Q) : Q ∈ W, ‖P − Q‖ = d(P) }.

Induction on d: ring 1 takes the max over its 8-neighbours in W, which is the claim. For d ≥ 2,
value(P) = max over 8-neighbours N of P with d(N) = d − 1 of value(N), i.e. the max over the Q ∈ W
reachable from P by a path of d unit steps that lowers the ring by exactly one each step. Such a
path forces ‖P − Q‖ ≤ d; conversely for any Q ∈ W with ‖P − Q‖ = d a Chebyshev geodesic from P to
Q has ring d − k after k steps (it is ≤ d − k by its distance to Q and ≥ d − k because rings
change by at most one per step), and clamping it to the grid keeps it valid, so the grid edge
removes no path. ∎

Consequences. (1) Place a *virtual* full 3 × 3 window on the vehicle cell with off-grid cells of
value 0: the rings and the sets above are unchanged for every in-grid cell, so clipped windows at
edges and corners need no special case. (2) With Δr, Δc the offsets from the vehicle cell and the
rotated offsets δa = Δr − Δc, δb = Δr + Δc, the grid splits into 25 regions of constant value:
the 9 window cells; four quadrant cones (|δa| ≥ 2 and |δb| ≥ 2: N, S, E, W, each the max of one
window edge); and twelve one-cell-wide diagonal rays (|δa| ≤ 1 with |δb| ≥ 3, or |δb| ≤ 1 with
|δa| ≥ 3: the two diagonals' corners and, beside each, the max of a corner and its edge
neighbour). (3) Every region is a rectangle in (δa, δb), so its sum of any per-cell quantity is
O(1) from one prefix table in rotated coordinates (``region_sums``).

Edge rules
----------
The authors clip every 3 × 3 neighbourhood with ``start = max(k − 1, 0), size = min(n − start,
3)`` in grid_map's index order, and grid_map's index 0 is the *east* column / *north* row. Taken
literally that is not a symmetric clip: at the east and north edges the window is shifted
inward (it keeps 3 cells: the probe's cell and two inward), and in the flood fill a cell of the
east column / north row also reaches the cells two columns / rows inward. ``authors=True``
reproduces this exactly; ``authors=False`` clips symmetrically (the in-grid neighbourhood). The
closed form above is exact for the symmetric rule everywhere and for the authors' rule wherever
the probe is at least two cells from the north and east edges (``is_regular``): there the
window is unshifted, and an edge cell's extra reach (P to Q two cells inward, Q one ring further
out) only offers Q window cells it already sees, as W ∩ Ball(P, d) ⊂ Ball(Q, d + 1) for d ≥ 1.
An exhaustive sweep in the tests checks this cell for cell. In the 2-cell band the exact flood
fill (``flood_fill``) is used.

Array convention: grids are indexed [iy, ix] (rows south → north, columns west → east); the
3 × 3 window array is w[Δr + 1, Δc + 1].
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

N_REGIONS = 25  # 9 window cells, 4 cones, 12 rays
N_WINDOW = 9
CENTRE = 4  # label of the vehicle's own cell
_SQRT_2PI = math.sqrt(2.0 * math.pi)

# Region labels beyond the window (labels 0..8 are (Δr + 1) * 3 + (Δc + 1)).
CONE_N, CONE_S, CONE_E, CONE_W = 9, 10, 11, 12
RAYS_NE, RAYS_SW, RAYS_NW, RAYS_SE = 14, 17, 20, 23  # centre ray of each band (±1 beside it)


@njit(cache=True)
def gaussian_density(d: float, sigma: float) -> float:
    """N(d; σ) = exp(−d²/2σ²)/(σ√2π): the authors use a density, not a normalised weight."""
    z = d / sigma
    return math.exp(-0.5 * z * z) / (sigma * _SQRT_2PI)


@njit(cache=True)
def wrap_angle(a: float) -> float:
    """Angle folded into [−π, π] (atan2 of its sine and cosine, as the authors do)."""
    return math.atan2(math.sin(a), math.cos(a))


@njit(cache=True)
def axis_range(i: int, n: int, half: int, authors: bool) -> tuple[int, int]:
    """Inclusive index range [lo, hi] of the window of half-width ``half`` around ``i``.

    ``authors``: the authors' rule ``start = max(k − half, 0), size = min(n − start, 2·half + 1)``
    applied in grid_map's index order k = n − 1 − i (grid_map counts from the east / north
    edge), so at the east and north edges the window is *shifted* inward (it keeps its full
    size), at the west and south edges it is clipped. Otherwise: symmetric clipping.
    """
    if authors:
        k = n - 1 - i
        start = k - half if k - half > 0 else 0
        size = n - start if n - start < 2 * half + 1 else 2 * half + 1
        return n - start - size, n - 1 - start
    lo = i - half if i - half > 0 else 0
    hi = i + half if i + half < n - 1 else n - 1
    return lo, hi


@njit(cache=True)
def window_centre(i: int, n: int, authors: bool) -> int:
    """Middle index of the probe's window along one axis (``axis_range``, half-width 1). For a
    probe in the authors' edge band this is the cell its shifted window is centred on, around
    which the exact fill's regions are the closed form's (``flood_fill``)."""
    lo, hi = axis_range(i, n, 1, authors)
    return (lo + hi) // 2


@njit(cache=True)
def is_regular(iy: int, ix: int, ny: int, nx: int, authors: bool) -> bool:
    """True where the closed form (25 regions) is exact; False in the authors' edge band.

    Under the authors' rule a probe in the two rows / columns next to the north or east edge
    has a shifted window and edge cells that reach two cells inward, so the closed form does
    not hold there; those probes use the exact flood fill (``flood_fill``).
    """
    if not authors:
        return True
    return iy <= ny - 3 and ix <= nx - 3


@njit(cache=True)
def window_values(
    x: float,
    y: float,
    iy: int,
    ix: int,
    r_lo: int,
    r_hi: int,
    c_lo: int,
    c_hi: int,
    ny: int,
    nx: int,
    x0: float,
    y0: float,
    cell: float,
    hit: bool,
    ideal: float,
    sigma: float,
    out: np.ndarray,
) -> None:
    """Fill ``out`` (3, 3) with the local kernel of a probe at (x, y) in cell (iy, ix).

    out[a, b] belongs to cell (r_lo + a, c_lo + b). Neighbours: N(wrap(ideal − bearing to
    their centre); σ); own cell N(0; σ) on a hit and N(π; σ) on a miss (pass σ_hit or σ_miss);
    cells beyond (r_hi, c_hi) or off the grid get 0 (ignored by the maxima).
    """
    for a in range(3):
        r = r_lo + a
        for b in range(3):
            c = c_lo + b
            if r > r_hi or c > c_hi or r < 0 or r >= ny or c < 0 or c >= nx:
                out[a, b] = 0.0
            elif r == iy and c == ix:
                out[a, b] = gaussian_density(0.0 if hit else math.pi, sigma)
            else:
                cx = x0 + (c + 0.5) * cell
                cy = y0 + (r + 0.5) * cell
                bearing = math.atan2(cy - y, cx - x)
                out[a, b] = gaussian_density(wrap_angle(ideal - bearing), sigma)


@njit(cache=True)
def _max2(a: float, b: float) -> float:
    return a if a >= b else b


@njit(cache=True)
def _max3(a: float, b: float, c: float) -> float:
    return _max2(_max2(a, b), c)


@njit(cache=True)
def region_values(w: np.ndarray, out: np.ndarray) -> None:
    """Kernel value of each of the 25 regions from the 3 × 3 window ``w`` (see module doc)."""
    for k in range(3):
        for m in range(3):
            out[k * 3 + m] = w[k, m]
    out[CONE_N] = _max3(w[2, 0], w[2, 1], w[2, 2])
    out[CONE_S] = _max3(w[0, 0], w[0, 1], w[0, 2])
    out[CONE_E] = _max3(w[0, 2], w[1, 2], w[2, 2])
    out[CONE_W] = _max3(w[0, 0], w[1, 0], w[2, 0])
    # NE band (δa = −1, 0, +1): east-sector upper ray, NE corner, north-sector right ray.
    out[RAYS_NE - 1] = _max2(w[1, 2], w[2, 2])
    out[RAYS_NE] = w[2, 2]
    out[RAYS_NE + 1] = _max2(w[2, 1], w[2, 2])
    # SW band (δa = −1, 0, +1): south-sector left ray, SW corner, west-sector lower ray.
    out[RAYS_SW - 1] = _max2(w[0, 0], w[0, 1])
    out[RAYS_SW] = w[0, 0]
    out[RAYS_SW + 1] = _max2(w[0, 0], w[1, 0])
    # NW band (δb = −1, 0, +1): west-sector upper ray, NW corner, north-sector left ray.
    out[RAYS_NW - 1] = _max2(w[1, 0], w[2, 0])
    out[RAYS_NW] = w[2, 0]
    out[RAYS_NW + 1] = _max2(w[2, 0], w[2, 1])
    # SE band (δb = −1, 0, +1): south-sector right ray, SE corner, east-sector lower ray.
    out[RAYS_SE - 1] = _max2(w[0, 1], w[0, 2])
    out[RAYS_SE] = w[0, 2]
    out[RAYS_SE + 1] = _max2(w[0, 2], w[1, 2])


@njit(cache=True)
def region_label(dr: int, dc: int) -> int:
    """Region (0..24) of the cell at offset (Δr, Δc) from the vehicle cell."""
    if -1 <= dr <= 1 and -1 <= dc <= 1:
        return (dr + 1) * 3 + (dc + 1)
    da = dr - dc
    db = dr + dc
    if (da >= 2 or da <= -2) and (db >= 2 or db <= -2):
        if da >= 2:
            return CONE_N if db >= 2 else CONE_W
        return CONE_E if db >= 2 else CONE_S
    if -1 <= da <= 1:
        return RAYS_NE + da if db > 0 else RAYS_SW + da
    return RAYS_NW + db if da > 0 else RAYS_SE + db


@njit(cache=True)
def propagate(w: np.ndarray, iy: int, ix: int, vals: np.ndarray, out: np.ndarray) -> None:
    """Whole-grid kernel (unnormalised) from the window ``w`` centred on cell (iy, ix)."""
    region_values(w, vals)
    ny, nx = out.shape
    for r in range(ny):
        for c in range(nx):
            out[r, c] = vals[region_label(r - iy, c - ix)]


@njit(cache=True)
def multiply_normalise(
    belief: np.ndarray, w: np.ndarray, iy: int, ix: int, vals: np.ndarray
) -> float:
    """belief ← belief · K / Σ(belief · K) in place, K the propagated kernel of ``w``.

    The kernel's own normalisation (docs/method.md §4: normalise the kernel, multiply,
    normalise) cancels exactly in the posterior, so it is skipped. Returns the evidence
    Σ belief · K (unnormalised K).
    """
    region_values(w, vals)
    ny, nx = belief.shape
    total = 0.0
    for r in range(ny):
        for c in range(nx):
            v = belief[r, c] * vals[region_label(r - iy, c - ix)]
            belief[r, c] = v
            total += v
    inv = 1.0 / total
    for r in range(ny):
        for c in range(nx):
            belief[r, c] *= inv
    return total


@njit(cache=True)
def offset_labels(ny: int, nx: int) -> np.ndarray:
    """region_label of every offset a grid allows: out[Δr + ny − 1, Δc + nx − 1] (int8), so
    that a row's labels are one contiguous slice for any vehicle cell."""
    out = np.empty((2 * ny - 1, 2 * nx - 1), dtype=np.int8)
    for i in range(2 * ny - 1):
        for j in range(2 * nx - 1):
            out[i, j] = region_label(i - (ny - 1), j - (nx - 1))
    return out


@njit(cache=True)
def multiply_normalise_offsets(
    belief: np.ndarray, w: np.ndarray, iy: int, ix: int, vals: np.ndarray, labels: np.ndarray
) -> float:
    """``multiply_normalise`` with the region labels read from ``offset_labels`` (the same
    products, sum and scaling in the same order, without the per-cell label arithmetic)."""
    region_values(w, vals)
    ny, nx = belief.shape
    total = 0.0
    for r in range(ny):
        row = r - iy + ny - 1
        off = nx - 1 - ix
        for c in range(nx):
            v = belief[r, c] * vals[labels[row, c + off]]
            belief[r, c] = v
            total += v
    inv = 1.0 / total
    for r in range(ny):
        for c in range(nx):
            belief[r, c] *= inv
    return total


@njit(cache=True)
def update_closed_form(
    belief: np.ndarray,
    x: float,
    y: float,
    iy: int,
    ix: int,
    hit: bool,
    ideal: float,
    sigma: float,
    authors: bool,
    x0: float,
    y0: float,
    cell: float,
    w: np.ndarray,
    vals: np.ndarray,
    labels: np.ndarray,
) -> bool:
    """One probe's update in one compiled call where the closed form holds (``is_regular``):
    the window (``window_values``) and ``multiply_normalise_offsets``. Returns False, and
    changes nothing, in the authors' edge band."""
    ny, nx = belief.shape
    if not is_regular(iy, ix, ny, nx, authors):
        return False
    window_values(x, y, iy, ix, iy - 1, iy + 1, ix - 1, ix + 1, ny, nx, x0, y0, cell, hit,
                  ideal, sigma, w)  # fmt: skip
    multiply_normalise_offsets(belief, w, iy, ix, vals, labels)
    return True
