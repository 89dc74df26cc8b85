"""What the information gain needs of every candidate: its region masses and posterior ratios.

A posterior after a kernel K is q·K/Z, and K is constant on 25 regions (9 window cells, 4
cones, 12 diagonal rays; see ``kernel_regions``). With M_R the prior mass of region R and
s_R = v_R/Z, Z = Σ_R v_R·M_R, a divergence of the posterior from the prior is a sum over the
regions, and every M_R is O(1) from one binned rotated prefix table built once per call
(``region_sums``): 121 candidates × 2 outcomes never touch the 5000 cells. Candidates in the
authors' edge band (see ``kernel_regions.is_regular``) have no closed form; their exact flood
fill is computed once per band cell and cached as a map of ≤ 25 region labels
(``kernel_work``). Those labels are unions of the closed-form regions around the centre of the
candidate's shifted window (``flood_fill``), so their masses come from the same table, and the
same divergence code serves them.

``prepare_regions`` and ``prepare_band`` fill these data into a ``RegionJob``; a
``Divergence`` turns the job into D(post ‖ prior) per candidate and outcome, the one piece in
which the kernel methods differ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numba import njit

from sourcetrack.trackers.kernel_regions import (
    N_REGIONS,
    axis_range,
    is_regular,
    region_values,
    wrap_angle,
)
from sourcetrack.trackers.kernel_work import BandSet
from sourcetrack.trackers.region_sums import outer_region_sums, window_sums

HIT, MISS = 0, 1  # the outcome axis o of RegionJob.S and of the divergences


@dataclass
class RegionJob:
    """Per-call data handed to a ``Divergence``.

    ``M[k, R]``: prior mass of region R for candidate k; ``S[k, o, R]`` = v_R/Z: posterior/prior
    ratio on region R after outcome o (0 hit, 1 miss); ``LS`` = log S. For ``regular[k]`` the
    regions are the closed form's 25 (``kernel_regions.region_label``); otherwise (edge band)
    they are the labels ``band_labels[band_slot[k]]`` of the cached flood fill (``band``:
    the whole cached set).
    """

    q: np.ndarray
    cand_iy: np.ndarray
    cand_ix: np.ndarray
    n: int
    regular: np.ndarray
    M: np.ndarray
    S: np.ndarray
    LS: np.ndarray
    band_slot: np.ndarray
    band_labels: np.ndarray
    defect: float = 0.0  # 1 − Σq, from the compensated mass table
    a_lo: int = 0  # binned-table origin in rotated coordinates (region_sums.rotated_span)
    b_lo: int = 0
    band: BandSet | None = None  # the edge-band candidates' cached fills (when there are any)
    # Only the winner is needed (``next_waypoint``): a divergence may leave out[k] = −inf for
    # a candidate it proves can neither win nor tie, from the hit probabilities ``p_hit``.
    prune: bool = False
    p_hit: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # Binned prefix sums of q²/(1 − q) (``region_sums.binned_prefix_dd``), filled in the mass
    # table's pass when the divergence asks for them (``Divergence.squares``); else size 0.
    squares: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 1)))
    q_top: float = 0.0  # the largest q < 1, filled with ``squares``


class Divergence:
    """D(posterior ‖ prior) for the information gain; subclasses define the method."""

    name: ClassVar[str] = "abstract"
    #: Whether ``regions`` reads ``RegionJob.squares`` (one more table in the mass pass).
    squares: ClassVar[bool] = False

    def setup(self, grid_shape: tuple[int, int], n_candidates: int, half: int = 5) -> None:
        """Allocate work arrays once per tracker (``half``: candidate window half-width)."""

    def regions(self, job: RegionJob, out: np.ndarray) -> None:
        """Fill out[k, o] = D(post ‖ prior) for every candidate from the region data."""
        raise NotImplementedError


@njit(cache=True)
def _wrap_half_turn(d: float) -> float:
    # d is a difference of two atan2 outputs, so one correction suffices.
    if d > math.pi:
        return d - 2.0 * math.pi
    if d < -math.pi:
        return d + 2.0 * math.pi
    return d


@njit(cache=True)
def prepare_regions(
    q: np.ndarray,
    p_hi: np.ndarray,
    p_lo: np.ndarray,
    a_lo: int,
    b_lo: int,
    cand_iy: np.ndarray,
    cand_ix: np.ndarray,
    n: int,
    x0: float,
    y0: float,
    cell: float,
    last_hit_x: float,
    last_hit_y: float,
    bearing: np.ndarray,
    w_hit: np.ndarray,
    lw_hit: np.ndarray,
    sigma_miss: float,
    authors: bool,
    regular: np.ndarray,
    M: np.ndarray,
    S: np.ndarray,
    LS: np.ndarray,
    pc: np.ndarray,
    w: np.ndarray,
    lw: np.ndarray,
    vals: np.ndarray,
    lvals: np.ndarray,
) -> None:
    """Region masses and posterior ratios of every candidate (vehicle at the cell centre).

    At a cell centre the neighbour bearings are the fixed ``bearing[a, b]``, so the hit
    window is the same for every candidate (``lw_hit``, log-densities) up to off-grid cells:
    its region values are computed once (``vals[0]``, ``lvals[0]``) and serve every
    candidate whose window lies inside the grid; ``vals[1]``, ``lvals[1]`` are scratch. The
    miss window needs one bearing to the last hit. Logs of the kernel values come from the
    Gaussian's exponent (log is monotone, so the region maxima carry over).
    """
    ny, nx = q.shape
    log_norm_miss = math.log(sigma_miss * math.sqrt(2.0 * math.pi))
    lw_own_miss = -0.5 * (math.pi / sigma_miss) ** 2 - log_norm_miss
    w_own_miss = math.exp(lw_own_miss)
    hit_vals = vals[0]
    hit_lvals = lvals[0]
    region_values(w_hit, hit_vals)
    region_values(lw_hit, hit_lvals)
    cur_vals = vals[1]
    cur_lvals = lvals[1]
    for k in range(n):
        iy = cand_iy[k]
        ix = cand_ix[k]
        pc[k] = q[iy, ix]
        reg = is_regular(iy, ix, ny, nx, authors)
        regular[k] = reg
        if not reg:
            continue
        inside = 1 <= iy <= ny - 2 and 1 <= ix <= nx - 2
        m = M[k]
        outer_region_sums(p_hi, p_lo, a_lo, b_lo, iy, ix, nx, m)
        window_sums(q, iy, ix, m)
        cx = x0 + (ix + 0.5) * cell
        cy = y0 + (iy + 0.5) * cell
        ideal_miss = math.atan2(last_hit_y - cy, last_hit_x - cx)
        for o in range(2):
            if o == HIT and inside:
                v_o = hit_vals
                lv_o = hit_lvals
            else:
                for a in range(3):
                    r = iy + a - 1
                    for b in range(3):
                        c = ix + b - 1
                        if r < 0 or r >= ny or c < 0 or c >= nx:
                            lw[a, b] = -np.inf
                            w[a, b] = 0.0
                        elif o == HIT:
                            lw[a, b] = lw_hit[a, b]
                            w[a, b] = w_hit[a, b]
                        elif a == 1 and b == 1:
                            lw[a, b] = lw_own_miss
                            w[a, b] = w_own_miss
                        else:
                            d = _wrap_half_turn(ideal_miss - bearing[a, b]) / sigma_miss
                            x = -0.5 * d * d - log_norm_miss
                            lw[a, b] = x
                            w[a, b] = math.exp(x)
                region_values(w, cur_vals)
                region_values(lw, cur_lvals)
                v_o = cur_vals
                lv_o = cur_lvals
            z = 0.0
            for r in range(N_REGIONS):
                if v_o[r] == 0.0 or m[r] < 0.0:
                    # Value 0: the region lies off the grid (its mass is double-double noise);
                    # negative: round-off on an empty region.
                    m[r] = 0.0
                z += v_o[r] * m[r]
            lz = math.log(z)
            inv = 1.0 / z
            for r in range(N_REGIONS):
                S[k, o, r] = v_o[r] * inv
                LS[k, o, r] = lv_o[r] - lz


@njit(cache=True)
def prepare_band(
    q: np.ndarray,
    p_hi: np.ndarray,
    p_lo: np.ndarray,
    a_lo: int,
    b_lo: int,
    band_k: np.ndarray,
    n_band: int,
    cand_iy: np.ndarray,
    cand_ix: np.ndarray,
    band_centre: np.ndarray,
    band_region_label: np.ndarray,
    sums: np.ndarray,
    band_M: np.ndarray,
    band_masks: np.ndarray,
    band_nreg: np.ndarray,
    cell: float,
    x0: float,
    y0: float,
    last_hit_x: float,
    last_hit_y: float,
    ideal_hit: float,
    sigma_hit: float,
    sigma_miss: float,
    authors: bool,
    M: np.ndarray,
    S: np.ndarray,
    LS: np.ndarray,
    w: np.ndarray,
    lw: np.ndarray,
) -> None:
    """Region masses and posterior ratios of the edge-band candidates (cached flood fills).

    A band candidate's labels are unions of the closed-form regions around its window's
    centre (``BandSet.centre``, ``BandSet.region_label``), so its masses are those regions'
    sums from the mass table ``p_hi``/``p_lo`` (built for a span that includes the centres,
    ``region_sums.rotated_span``), added per label in region order; ``sums``: work array
    (25). Like the closed-form candidates' sums, each is exact to rounding of its own size
    (plus ≈ ε² of the total mass, the double-double table's resolution).
    """
    ny, nx = q.shape
    for j in range(n_band):
        cy = band_centre[j, 0]
        cx = band_centre[j, 1]
        outer_region_sums(p_hi, p_lo, a_lo, b_lo, cy, cx, nx, sums)
        window_sums(q, cy, cx, sums)
        band_M[j, :] = 0.0
        for rg in range(N_REGIONS):
            lab = band_region_label[j, rg]
            if lab >= 0 and sums[rg] > 0.0:  # < 0: round-off on an empty region
                band_M[j, lab] += sums[rg]
    # A shifted window reaches 2 cells from the candidate: the bearings of those offsets,
    # and the hit kernel's (log-)values there, are the same for every band candidate.
    log_norm_hit = math.log(sigma_hit * math.sqrt(2.0 * math.pi))
    log_norm_miss = math.log(sigma_miss * math.sqrt(2.0 * math.pi))
    bearing = np.empty((5, 5))
    lw_hit = np.empty((5, 5))
    w_hit = np.empty((5, 5))
    for dr in range(-2, 3):
        for dc in range(-2, 3):
            if dr == 0 and dc == 0:
                d = 0.0 / sigma_hit
            else:
                bearing[dr + 2, dc + 2] = math.atan2(dr * cell, dc * cell)
                d = wrap_angle(ideal_hit - bearing[dr + 2, dc + 2]) / sigma_hit
            lw_hit[dr + 2, dc + 2] = -0.5 * d * d - log_norm_hit
            w_hit[dr + 2, dc + 2] = math.exp(lw_hit[dr + 2, dc + 2])
    d = math.pi / sigma_miss
    lw_own_miss = -0.5 * d * d - log_norm_miss
    w_own_miss = math.exp(lw_own_miss)
    for j in range(n_band):
        k = band_k[j]
        M[k, :] = band_M[j, :]
        iy = cand_iy[k]
        ix = cand_ix[k]
        n_reg = band_nreg[j]
        m = M[k]
        r_lo, r_hi = axis_range(iy, ny, 1, authors)
        c_lo, c_hi = axis_range(ix, nx, 1, authors)
        cx = x0 + (ix + 0.5) * cell
        cy = y0 + (iy + 0.5) * cell
        ideal_miss = math.atan2(last_hit_y - cy, last_hit_x - cx)
        for o in range(2):
            hit = o == HIT
            for a in range(3):
                for b in range(3):
                    r = r_lo + a
                    c = c_lo + b
                    if r > r_hi or c > c_hi:
                        lw[a, b] = -np.inf
                        w[a, b] = 0.0
                        continue
                    dr = r - iy + 2
                    dc = c - ix + 2
                    if hit:
                        lw[a, b] = lw_hit[dr, dc]
                        w[a, b] = w_hit[dr, dc]
                    elif r == iy and c == ix:
                        lw[a, b] = lw_own_miss
                        w[a, b] = w_own_miss
                    else:
                        d = wrap_angle(ideal_miss - bearing[dr, dc]) / sigma_miss
                        lw[a, b] = -0.5 * d * d - log_norm_miss
                        w[a, b] = math.exp(lw[a, b])
            z = 0.0
            for rg in range(N_REGIONS):
                if rg >= n_reg:
                    S[k, o, rg] = 1.0
                    LS[k, o, rg] = 0.0
                    continue
                mask = band_masks[j, rg]
                v = 0.0
                lv = -np.inf
                for bit in range(9):
                    if mask & (1 << bit):
                        if w[bit // 3, bit % 3] > v:
                            v = w[bit // 3, bit % 3]
                        if lw[bit // 3, bit % 3] > lv:
                            lv = lw[bit // 3, bit % 3]
                S[k, o, rg] = v
                LS[k, o, rg] = lv
                z += v * m[rg]
            lz = math.log(z)
            for rg in range(n_reg):
                S[k, o, rg] = S[k, o, rg] / z
                LS[k, o, rg] = LS[k, o, rg] - lz
