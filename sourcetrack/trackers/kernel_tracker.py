"""The tracker of the kernel-update methods (``proposed``, ``cimb``): docs/method.md §4-7.

Belief: one probability per tracker cell, uniform at reset. Each probe multiplies it by the
propagated angular kernel (``kernel_regions``) and renormalises. The next waypoint is the
candidate cell (the 11 × 11 cells around the vehicle's cell) that maximises

    IG(c) = p(c) · D(post_hit(c) ‖ prior) + (1 − p(c)) · D(post_miss(c) ‖ prior),

where post_hit/miss(c) is the belief after a predicted hit/miss with the vehicle at c's centre
and p(c) is the current belief mass of cell c used as the hit probability — an approximation
inherited from the CIMB authors (who call it a hack), kept for fidelity. The methods differ only
in the divergence D, supplied by a ``Divergence`` object (the one overridable piece).

``KernelTracker`` holds the work arrays and runs the steps: the update (``kernel_work``), the
candidates' region data (``candidate_regions``, over the prefix table of ``region_sums``), the
divergence, and the winner (``candidate_selection``).
"""

from __future__ import annotations

import hashlib
import math
from typing import ClassVar, Literal

import numpy as np
from numba import njit
from pydantic import Field

from sourcetrack.config import PositiveFloat, Section
from sourcetrack.trackers.base import TrackerContext
from sourcetrack.trackers.belief import GridBelief
from sourcetrack.trackers.candidate_regions import (
    HIT,
    MISS,
    Divergence,
    RegionJob,
    prepare_band,
    prepare_regions,
)
from sourcetrack.trackers.candidate_selection import (
    CandidateScores,
    combine_and_select,
    fill_candidates,
)
from sourcetrack.trackers.categorical_kl import CategoricalKL
from sourcetrack.trackers.kernel_regions import N_REGIONS, wrap_angle
from sourcetrack.trackers.kernel_work import KernelWork
from sourcetrack.trackers.land import land_mask, nearest_water_cell, uniform_over_water
from sourcetrack.trackers.region_sums import binned_prefix_dd, rotated_span, table_shape

EDGE_RULES = ("authors", "symmetric")
DEFAULT_EDGE_RULE = "authors"


@njit(cache=True)
def prepare_decision(
    q: np.ndarray,
    iy0: int,
    ix0: int,
    n: int,
    half: int,
    authors: bool,
    cand_iy: np.ndarray,
    cand_ix: np.ndarray,
    p_hi: np.ndarray,
    p_lo: np.ndarray,
    x0: float,
    y0: float,
    cell: float,
    last_hit_x: float,
    last_hit_y: float,
    bearing: np.ndarray,
    w_hit: np.ndarray,
    lw_hit: np.ndarray,
    sigma_miss: float,
    regular: np.ndarray,
    M: np.ndarray,
    S: np.ndarray,
    LS: np.ndarray,
    pc: np.ndarray,
    w: np.ndarray,
    lw: np.ndarray,
    vals: np.ndarray,
    lvals: np.ndarray,
    band_slot: np.ndarray,
    squares: np.ndarray,
) -> tuple[int, int, int, float, int, float]:
    """One compiled call for a decision's shared steps: the candidates around (iy0, ix0)
    (unless given: ``n`` ≥ 0), the mass table (and the squares' table when ``squares`` is not
    empty: ``Divergence.squares``), the closed-form candidates' region data
    (``prepare_regions``) and the band slots cleared. Returns (n, a_lo, b_lo, 1 − Σq, number
    of edge-band candidates, the largest q < 1 when ``squares`` is filled)."""
    ny, nx = q.shape
    if n < 0:
        n = fill_candidates(iy0, ix0, ny, nx, half, authors, cand_iy, cand_ix)
    a_lo, b_lo = rotated_span(cand_iy, cand_ix, n, ny, nx, authors)
    q_top = binned_prefix_dd(q, a_lo, b_lo, p_hi, p_lo, squares)
    last = p_hi.shape[0] - 1
    defect = (1.0 - p_hi[last, last]) - p_lo[last, last]
    prepare_regions(
        q, p_hi, p_lo, a_lo, b_lo, cand_iy, cand_ix, n, x0, y0, cell, last_hit_x, last_hit_y,
        bearing, w_hit, lw_hit, sigma_miss, authors, regular, M, S, LS, pc, w, lw, vals, lvals,
    )  # fmt: skip
    n_band = 0
    for k in range(n):
        band_slot[k] = -1
        if not regular[k]:
            n_band += 1
    return n, a_lo, b_lo, defect, n_band, q_top


class KernelParams(Section):
    """``tracker.proposed`` / ``tracker.cimb``: the local angular kernel (docs/method.md §4)."""

    sigma_hit: PositiveFloat = Field(1.0, description="rad")
    sigma_miss: PositiveFloat = Field(2.0, description="rad")
    edge_rule: Literal["authors", "symmetric"] = Field(
        "authors",
        description="3x3 window and candidates at a map edge: authors = their grid_map clip "
        "(shifts inward at the east and north edges), symmetric = clipped on every side",
    )


class KernelTracker(GridBelief):
    """Tracker protocol for the kernel-update methods; subclasses pick the ``divergence``.

    Built from public information only (``TrackerContext``): never the true source. Usable step
    by step: ``reset`` → (``update`` → ``sci``/``estimate`` → ``next_waypoint``)*.
    """

    name: ClassVar[str] = "kernel"
    label: ClassVar[str] = "Kernel"
    Params: ClassVar[type[Section]] = KernelParams
    divergence_cls: ClassVar[type[Divergence]] = CategoricalKL

    def __init__(self, context: TrackerContext, params: KernelParams | None = None) -> None:
        self.context = context
        self.params = params if params is not None else KernelParams()
        rule = getattr(self.params, "edge_rule", DEFAULT_EDGE_RULE)
        if rule not in EDGE_RULES:
            raise ValueError(f"edge_rule must be one of {EDGE_RULES}, got {rule!r}")
        self.edge_rule = rule
        self._authors = rule == "authors"
        g = context.grid
        self.grid = g
        self.land = land_mask(context.land, g)
        self.sigma_hit = float(self.params.sigma_hit)
        self.sigma_miss = float(self.params.sigma_miss)
        self.threshold = float(context.threshold)
        self.half = int(context.candidate_window) // 2
        nc = (2 * self.half + 1) ** 2
        # Work arrays, allocated once.
        self._work = KernelWork(g, self._authors)
        self._belief = np.empty(g.shape)
        shape = table_shape(self.half)
        self._p_hi = np.empty(shape)
        self._p_lo = np.empty(shape)
        self._cand_iy = np.empty(nc, dtype=np.int64)
        self._cand_ix = np.empty(nc, dtype=np.int64)
        self._regular = np.empty(nc, dtype=np.bool_)
        self._M = np.zeros((nc, N_REGIONS))
        self._S = np.ones((nc, 2, N_REGIONS))
        self._LS = np.zeros((nc, 2, N_REGIONS))
        self._pc = np.empty(nc)
        self._kl = np.zeros((nc, 2))
        self._ig = np.zeros(nc)
        self._w = np.empty((3, 3))
        self._lw = np.empty((3, 3))
        self._vals = np.empty((2, N_REGIONS))  # the inner hit window's, and scratch
        self._lvals = np.empty((2, N_REGIONS))
        # At a cell centre the bearings to the 8 neighbours are fixed, so the hit window of
        # every candidate is the same (as log-densities; off-grid cells are masked per call).
        self._bearing = np.zeros((3, 3))
        self._lw_hit = np.zeros((3, 3))
        self._w_hit = np.zeros((3, 3))
        for a in range(3):
            for b in range(3):
                if not (a == 1 and b == 1):
                    self._bearing[a, b] = math.atan2((a - 1) * g.cell_m, (b - 1) * g.cell_m)
        self.flow_velocity: tuple[float, float] = (math.nan, math.nan)
        self.orient(context.flow_velocity)
        self._band_slot = np.full(nc, -1, dtype=np.int64)
        self._slots = np.arange(nc, dtype=np.int64)
        self._band_sums = np.zeros(N_REGIONS)
        self._band_M = np.zeros((nc, N_REGIONS))
        # What determines the candidates of a boat cell besides the cell (see _evaluate).
        land_token = None if self.land is None else hashlib.sha1(self.land.tobytes()).digest()
        self._band_key = (g.ny, g.nx, self._authors, self.half, land_token)
        # No band candidates: no labels (read-only like the cached ones, so that the compiled
        # divergences see one array type).
        self._no_band_labels = np.zeros((0, g.ny, g.nx), dtype=np.int8)
        self._no_band_labels.flags.writeable = False
        self._job = RegionJob(
            self._belief, self._cand_iy, self._cand_ix, 0, self._regular, self._M, self._S,
            self._LS, self._band_slot, self._no_band_labels, p_hit=self._pc,
        )  # fmt: skip
        if self.divergence_cls.squares:
            self._job.squares = np.zeros((*shape, 1))
        self.divergence = self.divergence_cls()
        self.divergence.setup(g.shape, nc, self.half)
        self.reset(context.start_xy)

    def orient(self, flow_velocity: tuple[float, float]) -> None:
        """Point the hit kernel upstream of ``flow_velocity`` (only its direction is used): the
        context's flow at construction, then the flow the boat measures at each probe (the
        same vector leaves everything as it was)."""
        vx, vy = float(flow_velocity[0]), float(flow_velocity[1])
        if (vx, vy) == self.flow_velocity:
            return
        if vx == 0.0 and vy == 0.0:
            if math.isnan(self.flow_velocity[0]):
                raise ValueError("the kernel methods need a non-zero flow direction")
            return  # slack water: keep the last direction measured
        self.flow_velocity = (vx, vy)
        self.flow_direction_rad = math.atan2(vy, vx)
        self.ideal_hit_rad = self.flow_direction_rad + math.pi  # upstream
        log_norm = math.log(self.sigma_hit * math.sqrt(2.0 * math.pi))
        for a in range(3):
            for b in range(3):
                if a == 1 and b == 1:
                    self._lw_hit[a, b] = -log_norm  # N(0; σ_hit)
                    continue
                d = wrap_angle(self.ideal_hit_rad - self._bearing[a, b]) / self.sigma_hit
                self._lw_hit[a, b] = -0.5 * d * d - log_norm
        np.exp(self._lw_hit, out=self._w_hit)

    # -- protocol ---------------------------------------------------------------------------

    def reset(self, start_xy: tuple[float, float]) -> None:
        """Uniform belief over water; last hit and vehicle position at ``start_xy``; the
        kernel oriented by the context's flow again."""
        uniform_over_water(self._belief, self.land)
        self.orient(self.context.flow_velocity)
        self.last_hit_xy = (float(start_xy[0]), float(start_xy[1]))
        self.position_xy = self.last_hit_xy
        self.updates = 0
        self.hits = 0

    def update(self, position_xy: tuple[float, float], concentration: float,
               flow_velocity: tuple[float, float] | None = None) -> None:
        """Fold in one probe: hit when concentration ≥ threshold (docs/method.md §4); a hit's
        kernel points upstream of the flow measured at the probe (``flow_velocity``; None: the
        last one), and so do the predicted hits of the next waypoint's choice."""
        if flow_velocity is not None:
            self.orient(flow_velocity)
        x, y = float(position_xy[0]), float(position_xy[1])
        self.position_xy = (x, y)
        hit = self.is_hit(concentration)
        if hit:
            self.last_hit_xy = (x, y)
            ideal, sigma = self.ideal_hit_rad, self.sigma_hit
            self.hits += 1
        else:
            ideal = math.atan2(self.last_hit_xy[1] - y, self.last_hit_xy[0] - x)
            sigma = self.sigma_miss
        iy, ix = self.grid.cell_of(x, y)
        self._work.update(self._belief, x, y, iy, ix, hit, ideal, sigma)
        self.updates += 1

    def next_waypoint(self) -> tuple[float, float]:
        """Centre (x, y) in metres of the candidate cell with the largest information gain."""
        k = self._evaluate(prune=True)
        if k < 0:
            raise RuntimeError("information gain is not finite for any candidate")
        return self.grid.centre(int(self._cand_iy[k]), int(self._cand_ix[k]))

    def set_state(
        self,
        belief: np.ndarray,
        last_hit_xy: tuple[float, float],
        position_xy: tuple[float, float],
    ) -> None:
        """Restore a belief (normalised here), last-hit and vehicle position, e.g. after a
        restart on the boat, or to score a chosen situation in tests."""
        b = np.asarray(belief, dtype=np.float64)
        if b.shape != self._belief.shape or not np.all(np.isfinite(b)) or (b < 0).any():
            raise ValueError(f"belief must be finite, non-negative, shape {self._belief.shape}")
        total = float(b.sum())
        if total <= 0.0:
            raise ValueError("belief must have positive mass")
        self._belief[:] = b / total
        self.last_hit_xy = (float(last_hit_xy[0]), float(last_hit_xy[1]))
        self.position_xy = (float(position_xy[0]), float(position_xy[1]))

    # -- information gain -------------------------------------------------------------------

    def candidates(self) -> tuple[np.ndarray, np.ndarray]:
        """Candidate cells (iy, ix), row-major, around the vehicle's current cell."""
        n = self._fill_candidates()
        return self._cand_iy[:n].copy(), self._cand_ix[:n].copy()

    def information_gain(self) -> CandidateScores:
        """IG of every candidate, with its two divergences and hit probability (copies)."""
        self._evaluate()
        n = self._job.n
        return CandidateScores(
            self._cand_iy[:n].copy(), self._cand_ix[:n].copy(), self._ig[:n].copy(),
            self._kl[:n, HIT].copy(), self._kl[:n, MISS].copy(), self._pc[:n].copy(),
        )  # fmt: skip

    def _fill_candidates(self) -> int:
        g = self.grid
        iy0, ix0 = g.cell_of(*self.position_xy)
        n = fill_candidates(
            iy0, ix0, g.ny, g.nx, self.half, self._authors, self._cand_iy, self._cand_ix
        )
        return self._drop_land(n, iy0, ix0)

    def _drop_land(self, n: int, iy0: int, ix0: int) -> int:
        """Keep the water candidates, in order, at the front of the arrays; if the whole window
        is land, the water cell nearest the boat's."""
        land = self.land
        if land is None:
            return n
        keep = np.flatnonzero(~land[self._cand_iy[:n], self._cand_ix[:n]])
        if len(keep) == 0:
            wy, wx = nearest_water_cell(land, iy0, ix0)
            self._cand_iy[0], self._cand_ix[0] = wy, wx
            return 1
        m = len(keep)
        self._cand_iy[:m] = self._cand_iy[keep]
        self._cand_ix[:m] = self._cand_ix[keep]
        return m

    def _evaluate(self, prune: bool = False) -> int:
        """Score every candidate into the work arrays; return the winner's index. ``prune``:
        only the winner is needed, so the divergence may skip candidates it proves cannot win
        or tie (their gains are then −inf here; ``information_gain`` scores all)."""
        g = self.grid
        iy0, ix0 = g.cell_of(*self.position_xy)
        # Without land the candidates are filled in the compiled call (-1); with land here.
        n = -1 if self.land is None else self._fill_candidates()
        q = self._belief
        lx, ly = self.last_hit_xy
        n, a_lo, b_lo, defect, n_band, q_top = prepare_decision(
            q, iy0, ix0, n, self.half, self._authors, self._cand_iy, self._cand_ix, self._p_hi,
            self._p_lo, g.x0, g.y0, g.cell_m, lx, ly, self._bearing, self._w_hit,
            self._lw_hit, self.sigma_miss, self._regular, self._M, self._S, self._LS, self._pc,
            self._w, self._lw, self._vals, self._lvals, self._band_slot, self._job.squares,
        )  # fmt: skip
        job = self._job
        job.n, job.a_lo, job.b_lo, job.defect, job.prune = n, a_lo, b_lo, defect, prune
        job.q_top = q_top
        job.band_labels = self._no_band_labels
        job.band = None
        if n_band:
            # Authors' edge band: the cached exact flood fills of this boat cell's band
            # candidates (the candidates depend only on the cell, given _band_key).
            band = self._work.band_set(
                (*self._band_key, iy0, ix0), self._cand_iy, self._cand_ix, self._regular[:n]
            )
            nb = len(band.cand)
            self._band_slot[band.cand] = self._slots[:nb]
            job.band_labels = band.labels
            job.band = band
            prepare_band(
                q, self._p_hi, self._p_lo, a_lo, b_lo, band.cand, nb, self._cand_iy,
                self._cand_ix, band.centre, band.region_label, self._band_sums, self._band_M,
                band.masks, band.n_reg, g.cell_m, g.x0, g.y0, lx, ly, self.ideal_hit_rad,
                self.sigma_hit, self.sigma_miss, self._authors, self._M, self._S, self._LS,
                self._w, self._lw,
            )  # fmt: skip
        kl = self._kl
        self.divergence.regions(job, kl)
        return combine_and_select(self._pc, kl, n, self._cand_iy, self._cand_ix, iy0, ix0, self._ig)
