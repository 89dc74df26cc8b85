"""``particle_filter``: source term estimation — position *and* release rate — with a particle
filter over the advection–diffusion likelihood, after Ristic, Gunatilaka & Gailis,
"Localisation of a source of hazardous substance dispersion using binary measurements",
Atmospheric Environment 142 (2016), and the information-driven searches of Ristic and
co-authors.

State θ = (x0, y0, Q): source position (m) and release rate Q (the Bessel model's encounter
rate at the source, 1/s). Measurement: the sonde's binary hit/miss per interval Δt, with
P(hit | θ) = 1 − exp(−Q · s(r − r0) · Δt), s the Bessel/K0 plume shape of ``bessel.py`` with
unit rate (Vergassola's advection–diffusion encounter model, docs/bessel.md); the shape is
tabulated once from ``BesselModel.log_rate`` on the double grid of cell offsets (the layout of
``bessel.OffsetTables``), so the likelihood of a particle is that of its cell and the probe's
cell, the discretisation every grid method here uses.

* Prior: x0, y0 uniform over the workspace; log Q uniform over [log(Q̂/k), log(Q̂·k)], Q̂ the
  calibrated Bessel rate (docs/bessel.md) and k = ``rate_range`` (a decade: the boat knows the
  order of magnitude of a spill, not its rate). Log-uniform: scale-free, as a rate should be.
* Update: w ← w · P(z | θ); when the effective sample size falls below ``resample_threshold``·N,
  systematic resampling, then ``moves`` Metropolis–Hastings steps per particle (a
  resample-move step, Gilks & Berzuini 2001, the usual cure for impoverishment):
  Gaussian random walk with the regularisation bandwidth of Musso, Oudjane & Le Gland (2001),
  h = (4 / (N (d + 2)))^(1/(d+4)) times the particles' standard deviations, accepted on the
  likelihood of the *whole* history (the misses as one map over source cells, the hits as
  counts per probe cell); proposals outside the prior's box are rejected. The move leaves the
  posterior invariant.
* Move: the candidate c maximising the expected information gain of the next reading,
  I(c) = H_b(Σ w_i P_i(c)) − Σ w_i H_b(P_i(c)) (the mutual information between z and θ, i.e. the
  expected KL divergence from prior to posterior; Ristic and co-authors reward the Rényi
  divergence, whose α → 1 limit this is). Evaluated on ``planning_particles`` particles
  drawn by systematic resampling (deterministic given the weights).
* Estimate: the weighted particle mean of (x0, y0); belief and SCI: the weights binned on the
  tracker grid, with the SCI every grid method uses (``belief.GridBelief``, ``sci.py``).
"""

from __future__ import annotations

import math
from typing import Annotated, ClassVar

import numpy as np
from numba import njit
from pydantic import Field

from sourcetrack.config import NotBool, PositiveFloat, Section
from sourcetrack.errors import InputError
from sourcetrack.trackers.base import TrackerContext, register
from sourcetrack.trackers.belief import GridBelief
from sourcetrack.trackers.bessel import (
    CALIBRATED_EMISSION_RATE_PER_S,
    BesselModel,
    candidate_cells,
    choose_candidate,
)
from sourcetrack.trackers.land import land_mask, nearest_water_cell, water_candidates

_FAST = {"reassoc", "contract", "nsz", "arcp"}
_LOG_TINY = -30.0  # below this log μ, log(1 − e^−μ) = log μ to double precision (bessel.py)
PF_SEED = 2016


class ParticleFilterParams(Section):
    """``tracker.particle_filter``: the Bessel plume model (null: as ``tracker.bessel``), the
    release-rate prior and the filter's sizes."""

    diffusivity: PositiveFloat | None = Field(None, description="m²/s; null: plume diffusivity")
    lifetime: PositiveFloat = Field(600.0, description="s, particle lifetime τ")
    sensor_radius: PositiveFloat | None = Field(None, description="m; null: half a cell")
    rate_prior_centre: PositiveFloat | None = Field(
        None, description="1/s, Q̂ of the log-uniform rate prior; null: the calibrated Bessel rate")
    rate_range: Annotated[float, NotBool, Field(gt=1, allow_inf_nan=False)] = Field(
        10.0, description="the prior covers Q̂/k … Q̂·k")
    particles: Annotated[int, NotBool, Field(ge=10)] = 2000
    planning_particles: Annotated[int, NotBool, Field(ge=1)] = Field(
        64, description="particles (systematic draw) the information gain is evaluated on")
    resample_threshold: Annotated[float, NotBool, Field(gt=0, le=1)] = Field(
        0.5, description="resample when the effective sample size < this · particles")
    moves: Annotated[int, NotBool, Field(ge=0)] = Field(
        1, description="Metropolis-Hastings steps per particle after each resampling")
    seed: Annotated[int, NotBool, Field(ge=0)] = PF_SEED


# --- likelihood kernels (table lookups; the table is bessel's, unit rate) -------------------
_LOG_SURE = 4.0  # above this log μ (μ > 54), 1 − e^−μ = 1 and log(1 − e^−μ) = 0 within 2e-24


@njit(cache=True, inline="always")
def _log_p_hit(log_mu):
    """log(1 − e^−μ) from log μ without underflow (and without transcendentals at both ends)."""
    if log_mu <= _LOG_TINY:
        return log_mu
    if log_mu >= _LOG_SURE:
        return 0.0
    return math.log(-math.expm1(-math.exp(log_mu)))


@njit(cache=True)
def _obs_loglik(sy, sx, logq, log_mu1, iy, ix, hit, out):
    """out[i] = log P(z | particle i) for a probe in cell (iy, ix); z = hit or miss."""
    ny = (log_mu1.shape[0] + 1) // 2
    nx = (log_mu1.shape[1] + 1) // 2
    for i in range(sy.shape[0]):
        lm = logq[i] + log_mu1[ny - 1 + sy[i] - iy, nx - 1 + sx[i] - ix]
        out[i] = _log_p_hit(lm) if hit else -math.exp(lm)


@njit(cache=True)
def _history_loglik(sy, sx, logq, miss_map, hy, hx, n_hit, log_mu1, out):
    """out[i] = log-likelihood of the whole history for particle i.

    The misses add −Σ_j n_j μ_ij = −Q_i · M[cell_i] with M[cell] = Σ_j n_j s(cell − probe_j) Δt,
    one map over source cells kept up to date by the tracker (so misses cost one lookup); the
    hits add Σ_j n_hit,j log P(hit)_ij over the (few) cells with hits."""
    ny = (log_mu1.shape[0] + 1) // 2
    nx = (log_mu1.shape[1] + 1) // 2
    for i in range(sy.shape[0]):
        lq = logq[i]
        s = -math.exp(lq) * miss_map[sy[i], sx[i]]
        ry = ny - 1 + sy[i]
        rx = nx - 1 + sx[i]
        for j in range(hy.shape[0]):
            s += n_hit[j] * _log_p_hit(lq + log_mu1[ry - hy[j], rx - hx[j]])
        out[i] = s


@njit(cache=True, fastmath=_FAST)
def _information_gain(sy, sx, logq, w, log_mu1, cand_y, cand_x, out):
    """out[k] = H_b(Σ w_i P_i) − Σ w_i H_b(P_i), P_i = P(hit | particle i, probe at c_k), nats.

    H_b(P) = −P log P − (1 − P) log(1 − P) with log(1 − P) = −μ exactly; below log μ = −30
    P = μ and log P = log μ to double precision (one exp); below −745 both terms are 0; above
    ``_LOG_SURE`` P = 1 and H_b(P) = e^−μ (1 + μ) < 1e-22."""
    ny = (log_mu1.shape[0] + 1) // 2
    nx = (log_mu1.shape[1] + 1) // 2
    for k in range(cand_y.shape[0]):
        ry = ny - 1 - cand_y[k]
        rx = nx - 1 - cand_x[k]
        pbar = 0.0
        cond = 0.0
        for i in range(sy.shape[0]):
            lm = logq[i] + log_mu1[ry + sy[i], rx + sx[i]]
            if lm < -745.0:
                continue
            if lm >= _LOG_SURE:  # a certain hit: P = 1, H_b(P) < 1e-22
                pbar += w[i]
                continue
            mu = math.exp(lm)
            if lm <= _LOG_TINY:
                p = mu
                lp = lm
            else:
                p = -math.expm1(-mu)
                lp = math.log(p)
            pbar += w[i] * p
            cond += w[i] * (-p * lp + (1.0 - p) * mu)
        h = 0.0
        if 0.0 < pbar < 1.0:
            h = -pbar * math.log(pbar) - (1.0 - pbar) * math.log1p(-pbar)
        out[k] = h - cond


def systematic_indices(weights: np.ndarray, n: int, u: float) -> np.ndarray:
    """Systematic resampling (Kitagawa 1996): indices of n draws at (u + j)/n, u ∈ [0, 1)."""
    cdf = np.cumsum(weights)
    cdf /= cdf[-1]
    pos = (u + np.arange(n)) / n
    return np.minimum(np.searchsorted(cdf, pos, side="right"), len(weights) - 1)


@register
class ParticleFilter(GridBelief):
    """Particle filter over (x0, y0, Q) with the Bessel likelihood; moves by information gain."""

    name: ClassVar[str] = "particle_filter"
    label: ClassVar[str] = "Particle filter"
    Params: ClassVar[type[Section]] = ParticleFilterParams

    def __init__(self, context: TrackerContext, params: ParticleFilterParams | None = None,
                 *, diffusivity_m2_s: float | None = None) -> None:
        params = params if params is not None else ParticleFilterParams()
        self.context = context
        self.params = params
        grid = context.grid
        self.grid = grid
        diff = params.diffusivity if params.diffusivity is not None else diffusivity_m2_s
        if diff is None:
            diff = context.plume_diffusivity_m2_s
        if diff is None:
            raise InputError(
                "the particle filter's plume model needs an effective diffusivity: set "
                "tracker.particle_filter.diffusivity", field="tracker.particle_filter.diffusivity")
        radius = params.sensor_radius if params.sensor_radius is not None else grid.cell_m / 2.0
        self.model = BesselModel(
            diffusivity_m2_s=float(diff),
            lifetime_s=float(params.lifetime),
            flow_velocity_m_s=(float(context.flow_velocity[0]), float(context.flow_velocity[1])),
            emission_rate_per_s=1.0,  # the rate is a particle's own Q
            sensor_radius_m=float(radius),
        )
        centre = params.rate_prior_centre
        if centre is None:
            centre = CALIBRATED_EMISSION_RATE_PER_S
        half = math.log(params.rate_range)
        self.log_q_bounds = (math.log(centre) - half, math.log(centre) + half)
        self.log_mu1 = unit_rate_log_table(grid, self.model, context.sonde_interval_s)
        self.mu1 = np.exp(self.log_mu1)  # underflows to 0 far upstream: e^−Q·0 = 1 is exact
        self.land = land_mask(context.land, grid)
        self._belief = np.empty(grid.shape)
        self.reset(context.start_xy)

    # -- particles ------------------------------------------------------------------------
    def _cells(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        g = self.grid
        ix = np.clip(np.floor((x - g.x0) / g.cell_m).astype(np.int64), 0, g.nx - 1)
        iy = np.clip(np.floor((y - g.y0) / g.cell_m).astype(np.int64), 0, g.ny - 1)
        return iy, ix

    def _set_particles(self, x: np.ndarray, y: np.ndarray, logq: np.ndarray,
                       log_w: np.ndarray) -> None:
        self.x, self.y, self.logq = x, y, logq
        self.sy, self.sx = self._cells(x, y)
        self.log_w = log_w
        self._normalise()

    def _normalise(self) -> None:
        m = float(self.log_w.max())
        w = np.exp(self.log_w - m)
        total = float(w.sum())
        self.w = w / total
        self.log_w = self.log_w - (m + math.log(total))  # log of the normalised weights
        g = self.grid
        b = np.bincount(self.sy * g.nx + self.sx, weights=self.w, minlength=g.nx * g.ny)
        self._belief[...] = (b / b.sum()).reshape(g.shape)

    def reset(self, start_xy: tuple[float, float]) -> None:
        """Particles from the prior (same draw after every reset), empty history."""
        self._rng = np.random.default_rng(self.params.seed)
        g = self.grid
        n = self.params.particles
        x = g.x0 + self._rng.random(n) * g.nx * g.cell_m
        y = g.y0 + self._rng.random(n) * g.ny * g.cell_m
        lo, hi = self.log_q_bounds
        logq = lo + self._rng.random(n) * (hi - lo)
        if self.land is not None:  # redraw the particles that fell on land
            ashore = self.land[self._cells(x, y)]
            while ashore.any():
                k = int(ashore.sum())
                x[ashore] = g.x0 + self._rng.random(k) * g.nx * g.cell_m
                y[ashore] = g.y0 + self._rng.random(k) * g.ny * g.cell_m
                ashore = self.land[self._cells(x, y)]
        self._set_particles(x, y, logq, np.zeros(n))
        self._position = (float(start_xy[0]), float(start_xy[1]))
        self._hits: dict[tuple[int, int], int] = {}  # hit counts per probe cell
        self._miss_map = np.zeros(g.shape)  # M[cell] = Σ_misses s(cell − probe) Δt
        self._scratch = np.empty(n)
        self.n_updates = 0
        self.n_hits = 0
        self.n_resamples = 0
        self.accept_rate = float("nan")
        self.last_hit_xy = self._position
        self.last_gain: np.ndarray | None = None

    def update(self, position_xy: tuple[float, float], concentration: float,
               flow_velocity: tuple[float, float] | None = None) -> None:
        """Weight by the probe's likelihood; resample-move when the ESS is low.

        The model keeps the context's flow whatever the boat measures (``flow_velocity`` is
        not used): every resample-move re-weighs the whole probe history with one unit-rate
        table, which assumes one uniform, steady flow (docs/harbour.md)."""
        x, y = float(position_xy[0]), float(position_xy[1])
        iy, ix = self.grid.cell_of(x, y)
        hit = self.is_hit(concentration)
        _obs_loglik(self.sy, self.sx, self.logq, self.log_mu1, iy, ix, hit, self._scratch)
        self.log_w = self.log_w + self._scratch
        if hit:
            self._hits[(iy, ix)] = self._hits.get((iy, ix), 0) + 1
        else:
            g = self.grid
            self._miss_map += self.mu1[g.ny - 1 - iy : 2 * g.ny - 1 - iy,
                                       g.nx - 1 - ix : 2 * g.nx - 1 - ix]
        self._normalise()
        self._position = (x, y)
        self.n_updates += 1
        if hit:
            self.n_hits += 1
            self.last_hit_xy = (x, y)
        n = len(self.w)
        if 1.0 / float(np.sum(self.w**2)) < self.params.resample_threshold * n:
            self._resample_move()

    def _history_loglik(self, sy, sx, logq, out) -> np.ndarray:
        cells = np.array(list(self._hits.keys()), dtype=np.int64).reshape(-1, 2)
        counts = np.array(list(self._hits.values()), dtype=np.int64)
        _history_loglik(sy, sx, logq, self._miss_map, cells[:, 0].copy(), cells[:, 1].copy(),
                        counts, self.log_mu1, out)
        return out

    def _resample_move(self) -> None:
        n = len(self.w)
        w = self.w
        # Bandwidths before resampling (the weighted spread), Musso et al.'s h for d = 3.
        h = (4.0 / (n * 5.0)) ** (1.0 / 7.0)
        spread = []
        for v in (self.x, self.y, self.logq):
            mean = float(w @ v)
            spread.append(h * math.sqrt(max(float(w @ (v - mean) ** 2), 0.0)))
        # Floors: a fifth of a cell and 1 % in rate keep a collapsed cloud moving.
        sd = (max(spread[0], 0.2 * self.grid.cell_m), max(spread[1], 0.2 * self.grid.cell_m),
              max(spread[2], 0.01))
        idx = systematic_indices(w, n, float(self._rng.random()))
        x, y, logq = self.x[idx], self.y[idx], self.logq[idx]
        ll = self._history_loglik(self.sy[idx], self.sx[idx], logq, np.empty(n))
        g = self.grid
        lo, hi = self.log_q_bounds
        accepted = 0
        new_ll = np.empty(n)
        for _ in range(self.params.moves):
            px = x + sd[0] * self._rng.standard_normal(n)
            py = y + sd[1] * self._rng.standard_normal(n)
            pq = logq + sd[2] * self._rng.standard_normal(n)
            inside = ((px >= g.x0) & (px < g.x0 + g.nx * g.cell_m) & (py >= g.y0)
                      & (py < g.y0 + g.ny * g.cell_m) & (pq >= lo) & (pq <= hi))
            psy, psx = self._cells(px, py)
            if self.land is not None:
                inside &= ~self.land[psy, psx]  # a move onto land is refused
            self._history_loglik(psy, psx, pq, new_ll)
            u = self._rng.random(n)
            with np.errstate(over="ignore"):
                ok = inside & (np.log(np.maximum(u, 1e-300)) < new_ll - ll)
            x = np.where(ok, px, x)
            y = np.where(ok, py, y)
            logq = np.where(ok, pq, logq)
            ll = np.where(ok, new_ll, ll)  # (new_ll is refilled next move)
            accepted += int(ok.sum())
        self._set_particles(x, y, logq, np.zeros(n))
        self.n_resamples += 1
        self.accept_rate = accepted / max(n * self.params.moves, 1)

    def next_waypoint(self) -> tuple[float, float]:
        """Centre of the candidate cell with the largest expected information gain."""
        iy, ix = self.grid.cell_of(*self._position)
        cy, cx = candidate_cells(self.grid, iy, ix, self.context.candidate_window)
        if self.land is not None:
            cy, cx = water_candidates(cy, cx, self.land)
            if len(cy) == 0:
                wy, wx = nearest_water_cell(self.land, iy, ix)
                cy, cx = np.array([wy], dtype=np.int64), np.array([wx], dtype=np.int64)
        m = min(self.params.planning_particles, len(self.w))
        idx = systematic_indices(self.w, m, 0.5)  # deterministic given the weights
        idx, count = np.unique(idx, return_counts=True)  # copies of one particle: one term
        gain = np.empty(len(cy))
        _information_gain(self.sy[idx], self.sx[idx], self.logq[idx], count / m,
                          self.log_mu1, cy, cx, gain)
        xy = np.column_stack((self.grid.x[cx], self.grid.y[cy]))
        k = choose_candidate(-gain, xy, self._position)
        self.last_gain = gain
        return float(xy[k, 0]), float(xy[k, 1])

    # -- read side --------------------------------------------------------------------------
    def estimate(self) -> tuple[float, float]:
        """Weighted particle mean of the source position (m)."""
        return float(self.w @ self.x), float(self.w @ self.y)

    def rate_estimate(self) -> float:
        """Weighted particle mean of the release rate Q (1/s)."""
        return float(self.w @ np.exp(self.logq))


def unit_rate_log_table(grid, model: BesselModel, interval_s: float) -> np.ndarray:
    """log(s(d) Δt) on the double grid of offsets e = r0 − r (``bessel.OffsetTables`` layout:
    entry [j, i] is a source (i − (nx−1), j − (ny−1)) cells from the searcher), from
    ``BesselModel.log_rate`` with unit rate, so a particle's log μ is log Q + this."""
    ny, nx = grid.ny, grid.nx
    ex = (np.arange(2 * nx - 1) - (nx - 1)) * grid.cell_m
    ey = (np.arange(2 * ny - 1) - (ny - 1)) * grid.cell_m
    eyy, exx = np.meshgrid(ey, ex, indexing="ij")
    table = model.log_rate(-exx, -eyy) + math.log(interval_s)
    table.flags.writeable = False
    return table
