"""``entrotaxis``: Hutchinson, Oh & Chen, "Entrotaxis as a strategy for autonomous search and
source reconstruction in turbulent conditions", Information Fusion 42 (2018) 179–189.

Maximum-entropy sampling: the searcher goes where it is least sure what it will measure, i.e.
to the candidate c that maximises the entropy of the predictive distribution of the next
measurement,

    H(c) = −Σ_z P(z | c) log P(z | c),     P(z | c) = Σ_r0 p(r0) · P(z | c, r0).

Infotaxis scores the expected entropy of the *source* belief; entrotaxis scores the entropy of
the *measurement*, which needs no posterior per outcome (one mixture per candidate). Here the
measurement is the sonde's binary hit/miss (docs/method.md §3), so H(c) is the binary entropy
of the predictive hit probability (Hutchinson et al. use Poisson counts of the same Vergassola
rate; with a thresholded sonde the count is not observed). The plume model, belief and update
are ``bessel``'s (imported); the predictive mixture runs over the whole belief, own cell
included: it is the distribution of the reading the sonde will actually give there.
"""

from __future__ import annotations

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
from sourcetrack.trackers.space_aware_infotaxis import flushed, nonzero_hull

_FAST = {"reassoc", "contract", "nsz", "arcp"}


class EntrotaxisParams(BesselParams):
    """``tracker.entrotaxis``: the Bessel model's parameters (docs/bessel.md); the predictive
    hit probability is always the exact mixture."""

    outcome_model: Literal["exact"] = "exact"


@njit(cache=True, fastmath=_FAST)
def _predictive_hit(p, ph, lo, hi, p_lo, p_hi, cand_y, cand_x, out):
    """out[k] = Σ_r0 p(r0) P(hit | c_k, r0) over the rows' support of the hit table (outside
    it P(hit) < 1e-18, bessel.SUPPORT_MU) and the belief rows' nonzero hulls (exact)."""
    ny, nx = p.shape
    for k in range(cand_y.shape[0]):
        oy = ny - 1 - cand_y[k]
        ox = nx - 1 - cand_x[k]
        s = 0.0
        for iy in range(ny):
            ky = oy + iy
            a = max(lo[ky] - ox, p_lo[iy])
            b = min(hi[ky] - ox, p_hi[iy])
            for ix in range(a, b):
                s += p[iy, ix] * ph[ky, ox + ix]
        out[k] = s


def predictive_hit_probability(
    belief: np.ndarray, tables: OffsetTables, cand_y: np.ndarray, cand_x: np.ndarray
) -> np.ndarray:
    """P(hit | c) for each candidate, clipped to [0, 1] against round-off."""
    out = np.empty(len(cand_y))
    p = flushed(belief)
    p_lo, p_hi = nonzero_hull(p)
    _predictive_hit(p, tables.p_hit, tables.support_lo, tables.support_hi, p_lo, p_hi,
                    np.asarray(cand_y, dtype=np.int64),
                    np.asarray(cand_x, dtype=np.int64), out)
    return np.clip(out, 0.0, 1.0)


def binary_entropy(p_hit: np.ndarray) -> np.ndarray:
    """−P log P − (1 − P) log(1 − P) in nats (0 at P = 0 or 1)."""
    p = np.asarray(p_hit, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = -(np.where(p > 0, p * np.log(p), 0.0) + np.where(p < 1, (1 - p) * np.log1p(-p), 0.0))
    return h


def predictive_entropy(
    belief: np.ndarray, tables: OffsetTables, cand_y: np.ndarray, cand_x: np.ndarray
) -> np.ndarray:
    """H(c) (nats) of the next sonde reading at each candidate; higher is better."""
    return binary_entropy(predictive_hit_probability(belief, tables, cand_y, cand_x))


@register
class Entrotaxis(BesselTracker):
    """Entrotaxis on the Bessel model: Bessel's belief, the predictive entropy as criterion."""

    name: ClassVar[str] = "entrotaxis"
    label: ClassVar[str] = "Entrotaxis"
    Params: ClassVar[type[Section]] = EntrotaxisParams

    def __init__(self, context, params: EntrotaxisParams | None = None, **kw) -> None:
        super().__init__(context, params if params is not None else EntrotaxisParams(), **kw)
        self.last_entropy: np.ndarray | None = None

    def reset(self, start_xy: tuple[float, float]) -> None:
        super().reset(start_xy)
        self.last_entropy = None

    def next_waypoint(self) -> tuple[float, float]:
        """Centre of the candidate with the largest predictive entropy; candidates within
        1e-12 nats tie and are broken as in ``bessel`` (nearest the boat by default)."""
        cy, cx = self._candidates()
        h = predictive_entropy(self._belief, self.tables, cy, cx)
        xy = np.column_stack((self._centres_x[cx], self._centres_y[cy]))
        k = choose_candidate(-h, xy, self._position, tie_break=self.tie_break, rng=self._rng)
        self.last_entropy = h
        return float(xy[k, 0]), float(xy[k, 1])

