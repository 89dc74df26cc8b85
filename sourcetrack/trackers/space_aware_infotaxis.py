"""``space_aware_infotaxis``: Loisy & Eloy, "Searching for a source without gradients: how good
is infotaxis and how to beat it", Proc. R. Soc. A 478: 20220118 (2022), on the Bessel model.

Same plume model, Bayes update and move set as ``bessel`` (Vergassola's infotaxis, imported
from ``bessel.py``); only the move criterion differs. Infotaxis minimises the expected entropy
after the move; space-aware infotaxis (SAI) minimises the expected value of

    J(s) = log2( D(s) + 2^(H(s) − 1) − 1/2 ),      J(found) = 0,

where H(s) is the belief's Shannon entropy in bits and D(s) the belief's mean Manhattan
distance from the searcher, in cells. 2^(H−1) − 1/2 is the mean distance of a belief spread
uniformly over 2^H cells packed around the searcher, so J blends "how far" with "how unsure"
in one unit (cells) and the log keeps the two scales comparable (Loisy & Eloy, §3c; OTTO's
``policy = 1``). For a candidate c the outcomes are: found (probability p(c), J = 0), miss and
hit, each with its posterior q·L_z / A_z, q = p without c's cell (as ``bessel``'s ΔS):

    J̄(c) = A_miss · J(post_miss) + A_hit · J(post_hit),    A_z = Σ q · P(z | c, r0).
"""

from __future__ import annotations

import math
from typing import ClassVar, Literal

import numpy as np
from numba import njit

from sourcetrack.config import Section
from sourcetrack.trackers.base import register
from sourcetrack.trackers.bessel import (
    BesselParams,
    BesselTracker,
    OffsetTables,
    choose_candidate,
)

_FAST = {"reassoc", "contract", "nsz", "arcp"}
_LN2 = math.log(2.0)


class SpaceAwareParams(BesselParams):
    """``tracker.space_aware_infotaxis``: the Bessel model's parameters (docs/bessel.md).

    Only the exact binary outcome mixture is offered: J is defined on the explicit posteriors.
    """

    outcome_model: Literal["exact"] = "exact"


@njit(cache=True, fastmath=_FAST, inline="always")
def _segment(pr, lr, hr, hlr, mlr, n, d0, step):
    """The five sums over one contiguous run; the distance is d0 + step·i along the run."""
    ah = 0.0
    bh = 0.0
    ch = 0.0
    cm = 0.0
    dh = 0.0
    for i in range(n):
        pv = pr[i]
        lh = hr[i]
        w = pv * lh
        ah += w
        bh += lr[i] * lh
        ch += pv * hlr[i]
        cm += pv * mlr[i]
        dh += w * (d0 + step * i)
    return ah, bh, ch, cm, dh


@njit(cache=True, fastmath=_FAST)
def _hit_moments(p, plogp, ph, hlh, mlm, lo, hi, p_lo, p_hi, cand_y, cand_x, out):
    """Per candidate c, over q = p without c's cell and the rows' support of the hit table:
    out[k] = (Σ q L_h, Σ q log q · L_h, Σ q L_h log L_h, Σ q L_m log L_m, Σ q d L_h),
    d = |iy − cy| + |ix − cx| (cells). Offsets outside the support have L_h < 1e-18
    (bessel.SUPPORT_MU), so they only change the hit sums by < 1e-18 per unit of mass.
    Columns outside a belief row's nonzero hull [p_lo, p_hi) add exactly 0 and are skipped.
    Each row is split at the candidate's column (west: d falls, east: d grows; the own cell
    left out), so the inner loops are branch-free runs that vectorise."""
    ny, nx = p.shape
    for k in range(cand_y.shape[0]):
        cy = cand_y[k]
        cx = cand_x[k]
        oy = ny - 1 - cy
        ox = nx - 1 - cx
        acc = np.zeros(5)
        for iy in range(ny):
            ky = oy + iy
            a = max(lo[ky] - ox, p_lo[iy])
            b = min(hi[ky] - ox, p_hi[iy])
            if a >= b:
                continue
            dy = abs(iy - cy)
            w_end = min(cx, b)  # west run [a, w_end): d = dy + cx − ix
            if w_end > a:
                t = _segment(p[iy, a:], plogp[iy, a:], ph[ky, ox + a:], hlh[ky, ox + a:],
                             mlm[ky, ox + a:], w_end - a, float(dy + cx - a), -1.0)
                for m in range(5):
                    acc[m] += t[m]
            e0 = max(cx + 1 if iy == cy else cx, a)  # east run [e0, b): d = dy + ix − cx
            if b > e0:
                t = _segment(p[iy, e0:], plogp[iy, e0:], ph[ky, ox + e0:], hlh[ky, ox + e0:],
                             mlm[ky, ox + e0:], b - e0, float(dy + e0 - cx), 1.0)
                for m in range(5):
                    acc[m] += t[m]
        for m in range(5):
            out[k, m] = acc[m]


FLUSH_BELOW = 1e-150  # belief cells below this count as 0 in the criterion (not in the belief)


def flushed(belief: np.ndarray) -> np.ndarray:
    """A copy of the belief with cells below ``FLUSH_BELOW`` set to 0, for the criterion only.

    Products of such cells with the tables underflow to subnormals, which are ~5× slower on
    x86; together they change any of the criterion's sums by < 5000 · 1e-150 · 255, far
    below the 1e-12 tie tolerance."""
    p = np.array(belief, dtype=np.float64, order="C")
    p[p < FLUSH_BELOW] = 0.0
    return p


def nonzero_hull(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row of ``p``: first column with p > 0 and one past the last (lo = hi = 0: none).
    After a few misses most of the belief is exactly 0; skipping it is exact and avoids
    slow subnormal products."""
    nz = p > 0.0
    any_row = nz.any(axis=1)
    lo = np.where(any_row, np.argmax(nz, axis=1), 0).astype(np.int64)
    hi = np.where(any_row, nz.shape[1] - np.argmax(nz[:, ::-1], axis=1), 0).astype(np.int64)
    return lo, hi


def _j_value(mean_dist_cells: np.ndarray, entropy_bits: np.ndarray) -> np.ndarray:
    """Loisy & Eloy's J = log2(D + 2^(H−1) − 1/2)."""
    return np.log2(mean_dist_cells + np.exp2(entropy_bits - 1.0) - 0.5)


def expected_j(
    belief: np.ndarray, tables: OffsetTables, cand_y: np.ndarray, cand_x: np.ndarray
) -> np.ndarray:
    """J̄(c) for each candidate (cand_y[k], cand_x[k]); lower is better.

    The miss sums follow from L_miss = 1 − L_hit (totals minus the hit sums); the total
    distance Σ q d comes from the marginals (the own cell has d = 0, so nothing to remove).
    """
    p = flushed(belief)
    cy = np.asarray(cand_y, dtype=np.int64)
    cx = np.asarray(cand_x, dtype=np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        plogp = np.where(p > 0.0, p * np.log(p), 0.0)
    mom = np.empty((len(cy), 5))
    p_lo, p_hi = nonzero_hull(p)
    _hit_moments(p, plogp, tables.p_hit, tables.hit_log_hit, tables.miss_log_miss,
                 tables.support_lo, tables.support_hi, p_lo, p_hi, cy, cx, mom)
    ny, nx = p.shape
    mx = p.sum(axis=0)
    my = p.sum(axis=1)
    dist_tot = (np.abs(np.arange(nx)[None, :] - cx[:, None]) @ mx
                + np.abs(np.arange(ny)[None, :] - cy[:, None]) @ my)
    p_c = p[cy, cx]
    q_tot = p.sum() - p_c
    q_logq = plogp.sum() - plogp[cy, cx]
    a_h, b_h, c_h, c_m, d_h = mom.T
    a_m = q_tot - a_h
    branches = ((a_m, q_logq - b_h, c_m, dist_tot - d_h), (a_h, b_h, c_h, d_h))
    # Bounds that hold exactly for any posterior without the searcher's own cell: every cell is
    # ≥ 1 cell away (D ≥ 1) and 0 ≤ H ≤ log2(cells), so 0 ≤ J ≤ log2(nx + ny + cells/2).
    # They only bite where an outcome's mass A_k is round-off (a branch the belief has all but
    # ruled out, its sums differences of nearly equal totals); its weight A_k is then ~1e-16.
    h_max = math.log2(p.size)
    total = np.zeros(len(cy))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for a_k, b_k, c_k, d_k in branches:
            ok = a_k > 0.0
            safe = np.where(ok, a_k, 1.0)
            s_bits = np.nan_to_num((np.log(safe) - (b_k + c_k) / safe) / _LN2, nan=0.0)
            d_mean = np.nan_to_num(d_k / safe, nan=1.0)
            j = _j_value(np.clip(d_mean, 1.0, nx + ny), np.clip(s_bits, 0.0, h_max))
            total += np.where(ok, a_k * j, 0.0)
    return total


@register
class SpaceAwareInfotaxis(BesselTracker):
    """Space-aware infotaxis on the Bessel model: Bessel's belief, J̄ as the move criterion."""

    name: ClassVar[str] = "space_aware_infotaxis"
    label: ClassVar[str] = "Space-aware infotaxis"
    Params: ClassVar[type[Section]] = SpaceAwareParams

    def __init__(self, context, params: SpaceAwareParams | None = None, **kw) -> None:
        super().__init__(context, params if params is not None else SpaceAwareParams(), **kw)
        self.last_j: np.ndarray | None = None

    def reset(self, start_xy: tuple[float, float]) -> None:
        super().reset(start_xy)
        self.last_j = None

    def next_waypoint(self) -> tuple[float, float]:
        """Centre of the candidate cell with the lowest expected J (ties: ``bessel``'s rule)."""
        cy, cx = self._candidates()
        j = expected_j(self._belief, self.tables, cy, cx)
        xy = np.column_stack((self._centres_x[cx], self._centres_y[cy]))
        k = choose_candidate(j, xy, self._position, tie_break=self.tie_break, rng=self._rng)
        self.last_j = j
        return float(xy[k, 0]), float(xy[k, 1])

