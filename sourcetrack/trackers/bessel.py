"""The ``bessel`` baseline: Vergassola, Villermaux & Shraiman's infotaxis (Nature 445, 2007).

The searcher's model of the plume is the steady advection-diffusion field of a source with
effective diffusivity D, particle lifetime τ and flow v (speed V): a sensor of radius ``a`` at r,
with the source at r0 and d = r − r0, meets particles at the rate (docs/method.md §6)

    λ = sqrt(D τ / (1 + V² τ / (4 D))),
    R(r | r0) = R · exp(v·d / (2 D)) K0(|d| / λ) / (exp(V a / (2 D)) K0(a / λ))   for |d| ≥ a,
    R(r | r0) = R                                                              for |d| < a.

The shape in d is Vergassola's; two deliberate choices fix its scale (docs/bessel.md):

* Normalisation. Vergassola's prefactor 1/ln(λ/a) assumes a ≪ λ. The shipped scenarios are
  strongly advective: λ ≈ 2D/V ≈ 0.6 m < a = 2.5 m, where ln(λ/a) < 0 would make every rate
  negative. Here the rate is scaled by its own value one sensor radius downstream of the source
  (the largest value on that circle), so it is positive for every λ and R has a plain meaning:
  the encounter rate of a sensor at the source. In Vergassola's regime (a ≪ λ, V a ≪ D) the
  two agree up to K0(a/λ)/ln(λ/a) = 1 + (ln 2 − γ)/ln(λ/a) + ….
* The source cell. K0 is singular at d = 0; a sensor within one radius of the source gets R,
  the maximum of the model, instead of infinity.

The sonde is binary per sonde interval Δt: P(hit | r0) = 1 − exp(−R(r | r0) Δt). The belief is
updated by Bayes' rule; the next waypoint minimises Vergassola's expected entropy change over
the same candidate window as the other methods. The rate depends only on r − r0, so every
table is computed once per tracker on a double-size grid of offsets and sliced (views) per
position and candidate.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass, replace
from typing import ClassVar, Literal

import numpy as np
from numba import njit
from pydantic import Field

from sourcetrack.config import PositiveFloat, Section
from sourcetrack.errors import InputError
from sourcetrack.grid import Grid
from sourcetrack.trackers.base import TrackerContext, is_hit, register
from sourcetrack.trackers.belief import GridBelief
from sourcetrack.trackers.land import (
    land_mask,
    nearest_water_cell,
    uniform_over_water,
    water_candidates,
)

# --- calibration -----------------------------------------------------------------------------
# Emission rate used when ``BesselParams.emission_rate`` is null. It is the result of ONE rule,
# applied once and then fixed for every scenario (never re-fitted per scenario or per result):
# the model's expected number of hit cells, Σ_r P(hit | r, r0) over the 100 × 50 tracker grid
# with r0 the source cell of scenario a, equals the number of cells the sonde reads as hits in
# the paper's steady plume of scenario a (mean hit indicator over frames 300–599 of the
# OpenFOAM export, 272.0 cells). Model settings of that fit: D = 0.5 m²/s (the scenarios'
# eddy diffusivity), τ = 600 s, v = (1.2247, 1.2247) m/s, a = 2.5 m, Δt = 1 s.
# Reproduce with ``bench/bench_bessel.py --calibrate`` (which calls ``calibrate_emission_rate``).
CALIBRATED_EMISSION_RATE_PER_S = 255.2
CALIBRATION_SETTINGS = {
    "diffusivity_m2_s": 0.5,
    "lifetime_s": 600.0,
    "flow_velocity_m_s": (1.2247, 1.2247),
    "sensor_radius_m": 2.5,
    "sonde_interval_s": 1.0,
    "reference": "paper OpenFOAM frames, scenario a, frames 300-599, threshold 0.1",
}

_TIE_TOL_NATS = 1e-12  # expected entropy changes closer than this count as equal
TIE_SEED = 2007  # default seed of the tracker's tie-break generator (reset re-seeds it)
_LOG_TINY = -30.0  # below this log-rate, log(1 − e^−μ) = log μ to double precision
# Offsets whose expected encounter count μ is below this are left out of the entropy sums: there
# e^−μ is 1 to double precision and the hit branch gets < 1e-18 per unit of belief, so all left-out
# terms together change ΔS by < 1e-15 nats (far below the 1e-12 tie tolerance).
SUPPORT_MU = 1e-18
# A measured flow that is not the context's is rounded to this (a current meter's resolution)
# before the model's tables are built for it; at most FLOW_TABLES such tables are kept.
FLOW_RESOLUTION_M_S = 0.01
FLOW_TABLES = 64
# Belief values below this are read as 0 by the entropy sums. Their products with the tables
# (≥ SUPPORT_MU within the support) would fall below 1e-298, near or into subnormal numbers,
# whose arithmetic is 10–100× slower; and they cannot change any sum at double precision once it
# holds one value above ~1e-264. The belief itself keeps them (the updates are untouched).
FLUSH_BELIEF = 1e-280


# --- the encounter-rate model ----------------------------------------------------------------
def correlation_length_m(diffusivity_m2_s: float, lifetime_s: float, speed_m_s: float) -> float:
    """Vergassola's λ = sqrt(Dτ / (1 + V²τ/(4D))): the plume's crosswind decay length."""
    d, tau = diffusivity_m2_s, lifetime_s
    return math.sqrt(d * tau / (1.0 + speed_m_s**2 * tau / (4.0 * d)))


@dataclass(frozen=True)
class BesselModel:
    """The searcher's plume model (all SI units)."""

    diffusivity_m2_s: float
    lifetime_s: float
    flow_velocity_m_s: tuple[float, float]
    emission_rate_per_s: float
    sensor_radius_m: float

    def __post_init__(self) -> None:
        for name in ("diffusivity_m2_s", "lifetime_s", "emission_rate_per_s", "sensor_radius_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"must be a positive finite number, got {value!r}", field=name)

    @property
    def speed_m_s(self) -> float:
        return math.hypot(*self.flow_velocity_m_s)

    @property
    def correlation_length_m(self) -> float:
        return correlation_length_m(self.diffusivity_m2_s, self.lifetime_s, self.speed_m_s)

    def log_rate(self, dx_m: np.ndarray, dy_m: np.ndarray) -> np.ndarray:
        """log R(r | r0) for offsets d = r − r0 (searcher minus source), overflow-free.

        exp(v·d/(2D)) · K0(|d|/λ) is evaluated as exp(v·d/(2D) − |d|/λ) · k0e(|d|/λ), relative to
        the same product one sensor radius downstream (|d| = a, v·d = V a); the exponent
        (v·d − V a)/(2D) − (|d| − a)/λ is ≤ 0 for |d| ≥ a because V/(2D) < 1/λ, so nothing
        overflows. Inside the sensor radius (the source cell) the rate is R.
        """
        from scipy.special import k0e  # here: importing scipy.special takes 0.15-0.2 s

        dx = np.asarray(dx_m, dtype=np.float64)
        dy = np.asarray(dy_m, dtype=np.float64)
        lam = self.correlation_length_m
        a = self.sensor_radius_m
        two_d = 2.0 * self.diffusivity_m2_s
        vx, vy = self.flow_velocity_m_s
        dist = np.hypot(dx, dy)
        rho = np.maximum(dist, a)
        log_shape = (
            (vx * dx + vy * dy - self.speed_m_s * a) / two_d
            - (rho - a) / lam
            + np.log(k0e(rho / lam))
            - math.log(float(k0e(a / lam)))
        )
        return math.log(self.emission_rate_per_s) + np.where(dist < a, 0.0, log_shape)

    def rate(self, dx_m: np.ndarray, dy_m: np.ndarray) -> np.ndarray:
        """Encounter rate R(r | r0) (1/s) for offsets d = r − r0; larger downstream."""
        return np.exp(self.log_rate(dx_m, dy_m))


def log_hit_probability(log_mu: np.ndarray) -> np.ndarray:
    """log(1 − e^−μ) from log μ without underflow (μ = expected encounters per interval)."""
    log_mu = np.asarray(log_mu, dtype=np.float64)
    out = log_mu.copy()
    big = log_mu > _LOG_TINY
    out[big] = np.log(-np.expm1(-np.exp(log_mu[big])))
    return out


@dataclass(frozen=True)
class OffsetTables:
    """Per-interval likelihood tables on the double grid of offsets e = r0 − r.

    Entry ``[j, i]`` is for a source ``(i − (nx − 1), j − (ny − 1))`` cells from the searcher, so
    ``table[ny−1−sy : 2ny−1−sy, nx−1−sx : 2nx−1−sx]`` is the ``(ny, nx)`` map over source cells for
    a searcher in cell ``(sy, sx)`` — a view (see :meth:`window`).
    """

    ny: int
    nx: int
    mu: np.ndarray  # expected encounters R(r|r0)·Δt
    p_miss: np.ndarray  # e^−μ
    p_hit: np.ndarray  # 1 − e^−μ
    log_p_miss: np.ndarray  # −μ
    log_p_hit: np.ndarray  # log(1 − e^−μ), finite
    miss_log_miss: np.ndarray  # e^−μ · (−μ)
    hit_log_hit: np.ndarray  # (1 − e^−μ) log(1 − e^−μ), 0 where p_hit underflows
    support_lo: np.ndarray  # per table row: first column with μ ≥ SUPPORT_MU (int64)
    support_hi: np.ndarray  # per table row: one past the last such column (lo = hi: none)
    #: e^log_p_miss and e^log_p_hit by the compiled update's own exp: the likelihood factors of
    #: the Bayes update whenever its max shift is 0 (almost always), so it needs no exp per cell
    lik_miss: np.ndarray
    lik_hit: np.ndarray
    #: first table row with any support and one past the last (the rows the entropy sums read)
    support_rows: tuple[int, int]
    #: per searcher cell (iy, ix): the largest log_p_miss / log_p_hit over its window, and the
    #: (row, column) in the window of one cell that holds it (``window_maxima``)
    miss_window_max: np.ndarray
    hit_window_max: np.ndarray

    def origin(self, iy: int, ix: int) -> tuple[int, int]:
        return self.ny - 1 - iy, self.nx - 1 - ix

    def window(self, table: np.ndarray, iy: int, ix: int) -> np.ndarray:
        """``(ny, nx)`` view of a table for a searcher in cell ``(iy, ix)``."""
        oy, ox = self.origin(iy, ix)
        return table[oy : oy + self.ny, ox : ox + self.nx]

    def source_map(self, table: np.ndarray, iy: int, ix: int) -> np.ndarray:
        """``(ny, nx)`` map over *searcher* cells for a source in cell ``(iy, ix)`` (a view).

        Searcher cell (ry, rx) has offset e = (ix − rx, iy − ry): row ``ny − 1 + iy − ry``.
        """
        return table[iy : iy + self.ny, ix : ix + self.nx][::-1, ::-1]


def offset_tables(grid: Grid, model: BesselModel, interval_s: float) -> OffsetTables:
    """All likelihood tables for one grid, model and sonde interval (computed once)."""
    ny, nx = grid.ny, grid.nx
    ex = (np.arange(2 * nx - 1) - (nx - 1)) * grid.cell_m
    ey = (np.arange(2 * ny - 1) - (ny - 1)) * grid.cell_m
    eyy, exx = np.meshgrid(ey, ex, indexing="ij")
    # The model's offset is d = r − r0 = −e.
    log_mu = model.log_rate(-exx, -eyy) + math.log(interval_s)
    mu = np.exp(log_mu)
    p_miss = np.exp(-mu)
    p_hit = -np.expm1(-mu)
    log_p_hit = log_hit_probability(log_mu)
    hit_log_hit = np.where(p_hit > 0.0, p_hit * log_p_hit, 0.0)
    inside = mu >= SUPPORT_MU
    any_row = inside.any(axis=1)
    lo = np.where(any_row, np.argmax(inside, axis=1), 0).astype(np.int64)
    hi = np.where(any_row, inside.shape[1] - np.argmax(inside[:, ::-1], axis=1), 0).astype(np.int64)
    log_p_miss = -mu
    rows = np.flatnonzero(any_row)
    tables = OffsetTables(
        ny=ny,
        nx=nx,
        mu=mu,
        p_miss=p_miss,
        p_hit=p_hit,
        log_p_miss=log_p_miss,
        log_p_hit=log_p_hit,
        miss_log_miss=p_miss * -mu,
        hit_log_hit=hit_log_hit,
        support_lo=lo,
        support_hi=hi,
        lik_miss=_exp_table(log_p_miss),
        lik_hit=_exp_table(log_p_hit),
        support_rows=(int(rows[0]), int(rows[-1]) + 1) if len(rows) else (0, 0),
        miss_window_max=window_maxima(log_p_miss, ny, nx),
        hit_window_max=window_maxima(log_p_hit, ny, nx),
    )
    for arr in (
        tables.mu,
        tables.p_miss,
        tables.p_hit,
        tables.log_p_miss,
        tables.log_p_hit,
        tables.miss_log_miss,
        tables.hit_log_hit,
        tables.support_lo,
        tables.support_hi,
        tables.lik_miss,
        tables.lik_hit,
        tables.miss_window_max,
        tables.hit_window_max,
    ):
        arr.flags.writeable = False
    return tables


#: Tables per process, by what they depend on (grid shape and cell, model, interval): every
#: trial of a scenario builds the same ones (2 ms at 100 × 50 cells, ~40 ms at 400 × 200).
#: A few are kept (about 1.4 MB each at 100 × 50 cells, 23 MB at 400 × 200).
_TABLE_CACHE: OrderedDict[tuple, OffsetTables] = OrderedDict()
TABLE_CACHE_SIZE = 4


def shared_offset_tables(grid: Grid, model: BesselModel, interval_s: float) -> OffsetTables:
    """``offset_tables`` computed once per process for each (grid, model, interval); the
    tables are read-only, so trackers share them."""
    key = (grid.ny, grid.nx, float(grid.cell_m), model, float(interval_s))
    tables = _TABLE_CACHE.get(key)
    if tables is None:
        tables = _TABLE_CACHE[key] = offset_tables(grid, model, interval_s)
        while len(_TABLE_CACHE) > TABLE_CACHE_SIZE:
            _TABLE_CACHE.popitem(last=False)
    else:
        _TABLE_CACHE.move_to_end(key)
    return tables


# --- hot loops -------------------------------------------------------------------------------
_FAST = {"reassoc", "contract", "nsz", "arcp"}  # reassociation lets the reductions vectorise


@njit(cache=True, fastmath=_FAST, inline="always")
def _hit_sums(pr, lr, hr, hlr, mlr, n):
    """Σ p·L_hit, Σ p log p·L_hit, Σ p·L_hit log L_hit, Σ p·L_miss log L_miss over a segment."""
    ah = 0.0
    bh = 0.0
    ch = 0.0
    cm = 0.0
    for i in range(n):
        pv = pr[i]
        lh = hr[i]
        ah += pv * lh
        bh += lr[i] * lh
        ch += pv * hlr[i]
        cm += pv * mlr[i]
    return ah, bh, ch, cm


@njit(cache=True, fastmath=_FAST, inline="always")
def _dot(a, b, n):
    s = 0.0
    for i in range(n):
        s += a[i] * b[i]
    return s


@njit(cache=True, fastmath=_FAST)
def _entropy_changes(p, ph, hlh, mlm, mu, lo, hi, sup_rows_lo, sup_rows_hi, cand_y, cand_x,
                     poisson_mean, plogp, pf, plogpf, row_lo, row_hi, out):
    """Expected entropy change ΔS(c) for every candidate cell c (Vergassola's eq., binary z).

    q = p with the candidate's own cell removed (the source is not there, else it is "found").
    Per outcome k: A_k = Σ q L_k, S_k = log A_k − (Σ q log q · L_k + Σ q L_k log L_k) / A_k.
    Exact:   ΔS = −p_c S + A_miss (S_miss − S) + A_hit (S_hit − S)   (ρ_k = A_k / (1 − p_c)).
    Poisson: ΔS = −p_c S + (1 − p_c) [e^−h̄ (S_miss − S) + (1 − e^−h̄)(S_hit − S)], h̄ = Σ q μ / Σ q.
    Only the hit sums are accumulated (over the rows' support); the miss ones follow from
    L_miss = 1 − L_hit: A_miss = Σ q − A_hit, Σ q log q · L_miss = Σ q log q − Σ q log q · L_hit.

    The candidate sums read ``pf``/``plogpf``: the belief with values below ``FLUSH_BELIEF``
    set to 0 (their products with the likelihoods would be subnormal, 10–100× slower, and
    they change no sum at double precision), and each row is read only between its first
    and last non-zero column (``row_lo``/``row_hi``): a segment outside that range is all
    zeros and adds exactly 0. After hits the belief is concentrated, so a decision costs
    less than on the uniform prior. S, Σ p and p_c come from ``p`` itself.
    Rows outside the table's support rows (``sup_rows_lo``/``sup_rows_hi``, shifted by the
    candidate's offset) or outside the belief's non-zero rows are not visited: each of them
    would be skipped by the tests above. A value equal to the one before it in row-major order
    (common: equal beliefs stay equal under equal likelihoods) reuses its p log p.
    Returns the current entropy S.
    """
    ny, nx = p.shape
    s_now = 0.0
    tot_p = 0.0
    rows_first = ny
    rows_last = -1
    v_prev = -1.0
    pl_prev = 0.0
    for iy in range(ny):
        first = nx
        last = -1
        for ix in range(nx):
            v = p[iy, ix]
            if v != v_prev:
                v_prev = v
                pl_prev = v * math.log(v) if v > 0.0 else 0.0
            pl = pl_prev
            plogp[iy, ix] = pl
            s_now -= pl
            tot_p += v
            if v >= FLUSH_BELIEF:
                pf[iy, ix] = v
                plogpf[iy, ix] = pl
                if first == nx:
                    first = ix
                last = ix
            else:
                pf[iy, ix] = 0.0
                plogpf[iy, ix] = 0.0
        row_lo[iy] = first
        row_hi[iy] = last + 1
        if last >= 0:
            if rows_first == ny:
                rows_first = iy
            rows_last = iy
    for k in range(cand_y.shape[0]):
        cy = cand_y[k]
        cx = cand_x[k]
        oy = ny - 1 - cy
        ox = nx - 1 - cx
        ah = 0.0
        bh = 0.0
        ch = 0.0
        cm = 0.0
        hm = 0.0
        iy_lo = max(sup_rows_lo - oy, rows_first)
        iy_hi = min(sup_rows_hi - oy, rows_last + 1)
        for iy in range(iy_lo, iy_hi):
            ky = oy + iy
            a = max(lo[ky] - ox, 0)
            b = min(hi[ky] - ox, nx)
            if a >= b or b <= row_lo[iy] or a >= row_hi[iy]:
                continue  # no support, or only zeros of pf there
            if iy == cy:  # the candidate's own cell is the "found" branch: leave it out
                segs = ((a, min(cx, b)), (max(cx + 1, a), b))
            else:
                segs = ((a, b), (b, b))
            for seg in segs:
                s0 = seg[0]
                n = seg[1] - s0
                if n <= 0:
                    continue
                k0 = ox + s0
                t = _hit_sums(
                    pf[iy, s0:], plogpf[iy, s0:], ph[ky, k0:], hlh[ky, k0:], mlm[ky, k0:], n
                )
                ah += t[0]
                bh += t[1]
                ch += t[2]
                cm += t[3]
                if poisson_mean:
                    hm += _dot(pf[iy, s0:], mu[ky, k0:], n)
        p_c = p[cy, cx]
        q_tot = tot_p - p_c
        q_logq = -s_now - plogp[cy, cx]
        am = q_tot - ah
        bm = q_logq - bh
        dm = 0.0  # S_miss − S (0 when the outcome is impossible: its weight is 0 too)
        dh = 0.0  # S_hit − S
        if am > 0.0:
            dm = math.log(am) - (bm + cm) / am - s_now
        else:
            am = 0.0
        if ah > 0.0:
            dh = math.log(ah) - (bh + ch) / ah - s_now
        if poisson_mean:
            dsum = 0.0
            if q_tot > 0.0:
                h_mean = hm / q_tot
                dsum = q_tot * (math.exp(-h_mean) * dm - math.expm1(-h_mean) * dh)
        else:
            dsum = am * dm + ah * dh
        out[k] = -p_c * s_now + dsum
    return s_now


@njit(cache=True)
def _exp_table(log_table):
    """e^x of every entry, by the same compiled ``math.exp`` as ``_bayes_update``."""
    out = np.empty_like(log_table)
    ny, nx = log_table.shape
    for iy in range(ny):
        for ix in range(nx):
            out[iy, ix] = math.exp(log_table[iy, ix])
    return out


@njit(cache=True)
def window_maxima(table, ny, nx):
    """For every searcher cell (iy, ix): the maximum of ``table`` over its ``(ny, nx)`` window
    (``OffsetTables.window``) and the window (row, column) of one entry that holds it, as
    ``out[iy, ix] = (max, row, column)``.

    Every window of a table row contains its middle column nx − 1, and every window of rows
    its middle row ny − 1, so each window's maximum is the larger of a scan outwards to the
    left and one to the right of the middle (then the same for rows): O(table size)."""
    n_rows = table.shape[0]
    row_max = np.empty((n_rows, nx))  # row r, window starting at column s
    row_arg = np.empty((n_rows, nx), dtype=np.int64)
    left = np.empty(nx)
    left_arg = np.empty(nx, dtype=np.int64)
    for r in range(n_rows):
        best = table[r, nx - 1]
        arg = nx - 1
        for c in range(nx - 1, -1, -1):  # max of table[r, c : nx]
            if table[r, c] > best:
                best = table[r, c]
                arg = c
            left[c] = best
            left_arg[c] = arg
        best = table[r, nx - 1]
        arg = nx - 1
        for s in range(nx):  # window [s, s + nx − 1]: left[s] and max of table[r, nx−1 : s+nx]
            c = s + nx - 1
            if table[r, c] > best:
                best = table[r, c]
                arg = c
            if left[s] >= best:
                row_max[r, s] = left[s]
                row_arg[r, s] = left_arg[s]
            else:
                row_max[r, s] = best
                row_arg[r, s] = arg
    out = np.empty((ny, nx, 3))
    up = np.empty(ny)
    up_arg = np.empty(ny, dtype=np.int64)
    for s in range(nx):
        best = row_max[ny - 1, s]
        arg = ny - 1
        for r in range(ny - 1, -1, -1):
            if row_max[r, s] > best:
                best = row_max[r, s]
                arg = r
            up[r] = best
            up_arg[r] = arg
        best = row_max[ny - 1, s]
        arg = ny - 1
        for o in range(ny):  # window rows [o, o + ny − 1]
            r = o + ny - 1
            if row_max[r, s] > best:
                best = row_max[r, s]
                arg = r
            if up[o] >= best:
                m, ar = up[o], up_arg[o]
            else:
                m, ar = best, arg
            # window origin (o, s) belongs to the searcher cell (ny − 1 − o, nx − 1 − s)
            cell = out[ny - 1 - o, nx - 1 - s]
            cell[0] = m
            cell[1] = ar - o
            cell[2] = row_arg[ar, s] - s
    return out


@njit(cache=True)
def _bayes_update(p, log_lik, lik, cy, cx, zero_cell, window_max):
    """p ← p·L / Σ p·L using a max shift m of log L over the support (no underflow to all-zero).

    ``lik`` is e^log_lik (``OffsetTables.lik_miss``/``lik_hit``, by the same ``math.exp``).
    Where log L − m == log L (everywhere but the few cells whose log L is as small as m itself:
    m is 0 or a tiny negative number), e^(log L − m) is that table entry to the bit, so no exp
    is taken there. ``window_max`` is (max of log L over the window, row, column of one cell
    holding it): when that cell is in the support, m is that max and needs no scan. Else the
    scan for m stops at the first 0 in the support (a log likelihood is never above 0, so no
    later value can exceed it, and a tie does not replace it); m's sign of zero is immaterial
    (x − (±0) == x and e^±0 = 1).
    With ``zero_cell`` the cell (cy, cx) is then set to 0 unless it held all the mass.
    Returns the normaliser (> 0).
    """
    ny, nx = p.shape
    m = -np.inf
    if p[int(window_max[1]), int(window_max[2])] > 0.0:
        m = window_max[0]
    else:
        for iy in range(ny):
            for ix in range(nx):
                if p[iy, ix] > 0.0 and log_lik[iy, ix] > m:
                    m = log_lik[iy, ix]
                    if m == 0.0:
                        break
            if m == 0.0:
                break
    total = 0.0
    for iy in range(ny):
        for ix in range(nx):
            v = p[iy, ix]
            if v > 0.0:
                shifted = log_lik[iy, ix] - m
                if shifted == log_lik[iy, ix]:
                    v *= lik[iy, ix]
                else:
                    v *= math.exp(shifted)
                p[iy, ix] = v
                total += v
    if zero_cell:
        own = p[cy, cx]
        if total - own > 0.0:
            p[cy, cx] = 0.0
            total -= own
    inv = 1.0 / total
    s = 0.0
    for iy in range(ny):
        for ix in range(nx):
            p[iy, ix] *= inv
            s += p[iy, ix]
    # One more pass makes Σ p = 1 to the last bit when round-off drifted.
    if s != 1.0:
        inv = 1.0 / s
        for iy in range(ny):
            for ix in range(nx):
                p[iy, ix] *= inv
    return total


# --- public helpers (used by the tracker, the tests and the bench) ---------------------------
def candidate_cells(grid: Grid, iy: int, ix: int, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Row-major (south→north, west→east) cells of the window × window block around (iy, ix)."""
    return _window_cells(int(iy), int(ix), int(window) // 2, grid.ny, grid.nx)


@njit(cache=True)
def _window_cells(iy, ix, h, ny, nx):
    """``candidate_cells`` (compiled: it runs at every decision of several methods)."""
    y0 = max(iy - h, 0)
    x0 = max(ix - h, 0)
    n_y = max(min(iy + h, ny - 1) + 1 - y0, 0)
    n_x = max(min(ix + h, nx - 1) + 1 - x0, 0)
    cy = np.empty(n_y * n_x, dtype=np.int64)
    cx = np.empty(n_y * n_x, dtype=np.int64)
    k = 0
    for j in range(n_y):
        for i in range(n_x):
            cy[k] = y0 + j
            cx[k] = x0 + i
            k += 1
    return cy, cx


#: Vergassola's moves (row, column offsets): the 4 axis neighbours, then the 4 diagonals.
NEIGHBOUR_OFFSETS = ((-1, 0), (0, -1), (0, 1), (1, 0), (-1, -1), (-1, 1), (1, -1), (1, 1))


def neighbour_cells(grid: Grid, iy: int, ix: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``n`` (4 or 8) cells adjacent to (iy, ix) that lie on the grid; never (iy, ix)."""
    cells = [(iy + dy, ix + dx) for dy, dx in NEIGHBOUR_OFFSETS[:n]
             if 0 <= iy + dy < grid.ny and 0 <= ix + dx < grid.nx]
    cy, cx = zip(*cells, strict=True)
    return np.asarray(cy, dtype=np.int64), np.asarray(cx, dtype=np.int64)


@dataclass(frozen=True)
class EntropyScratch:
    """Buffers of ``_entropy_changes``: the flushed belief, its p log p, each row's non-zero
    column range."""

    belief: np.ndarray
    plogp: np.ndarray
    row_lo: np.ndarray
    row_hi: np.ndarray

    @classmethod
    def for_shape(cls, shape: tuple[int, int]) -> EntropyScratch:
        return cls(np.empty(shape), np.empty(shape), np.empty(shape[0], dtype=np.int64),
                   np.empty(shape[0], dtype=np.int64))


def expected_entropy_change(
    belief: np.ndarray,
    tables: OffsetTables,
    cand_y: np.ndarray,
    cand_x: np.ndarray,
    *,
    outcome_model: str = "exact",
    work: np.ndarray | None = None,
    out: np.ndarray | None = None,
    scratch: EntropyScratch | None = None,
) -> np.ndarray:
    """ΔS(c) (nats) for each candidate (cand_y[k], cand_x[k]); lower is better.

    ``work`` and ``scratch`` are buffers of the belief's shape (allocated when omitted)."""
    if outcome_model not in ("exact", "poisson_mean"):
        raise ValueError(f"unknown outcome_model {outcome_model!r}")
    p = np.ascontiguousarray(belief, dtype=np.float64)
    if work is None:
        work = np.empty_like(p)
    if scratch is None:
        scratch = EntropyScratch.for_shape(p.shape)
    if out is None:
        out = np.empty(len(cand_y), dtype=np.float64)
    _entropy_changes(
        p,
        tables.p_hit,
        tables.hit_log_hit,
        tables.miss_log_miss,
        tables.mu,
        tables.support_lo,
        tables.support_hi,
        tables.support_rows[0],
        tables.support_rows[1],
        np.asarray(cand_y, dtype=np.int64),
        np.asarray(cand_x, dtype=np.int64),
        outcome_model == "poisson_mean",
        work,
        scratch.belief,
        scratch.plogp,
        scratch.row_lo,
        scratch.row_hi,
        out[: len(cand_y)],
    )
    return out[: len(cand_y)]


def outcome_probabilities(
    belief: np.ndarray,
    tables: OffsetTables,
    iy: int,
    ix: int,
    *,
    outcome_model: str = "exact",
    exclude_own_cell: bool = True,
) -> tuple[float, float]:
    """Predictive (P(miss), P(hit)) of a probe in cell (iy, ix) under the belief.

    Exact: the mixture Σ q(r0) P(z | r0) / Σ q. Poisson of the mean: P(miss) = exp(−h̄),
    h̄ = Σ q μ / Σ q. ``q`` is the belief without the probe's own cell (the conditioning of
    Vergassola's "not found" branch) unless ``exclude_own_cell`` is false.
    """
    q = np.array(belief, dtype=np.float64)
    if exclude_own_cell:
        q[iy, ix] = 0.0
    total = float(q.sum())
    if total <= 0.0:
        raise ValueError("the belief has no mass outside the probe's cell")
    if outcome_model == "exact":
        p_hit = float((q * tables.window(tables.p_hit, iy, ix)).sum()) / total
        p_miss = float((q * tables.window(tables.p_miss, iy, ix)).sum()) / total
        return p_miss, p_hit
    if outcome_model == "poisson_mean":
        h_mean = float((q * tables.window(tables.mu, iy, ix)).sum()) / total
        return math.exp(-h_mean), -math.expm1(-h_mean)
    raise ValueError(f"unknown outcome_model {outcome_model!r}")


def choose_candidate(
    delta_s: np.ndarray,
    cand_xy_m: np.ndarray,
    position_xy: tuple[float, float],
    *,
    tie_break: str = "nearest",
    rng: np.random.Generator | None = None,
) -> int:
    """Index of the best candidate: the lowest ΔS; candidates within 1e-12 nats of it tie.

    ``"nearest"`` (default): the tie nearest ``position_xy``, then the first in row-major order.
    ``"random"``: a uniform draw among the ties from ``rng`` (the tracker seeds its own, so a
    run is still reproducible). Ties occur where the model promises no information at all (all
    ΔS ≈ 0, e.g. a corner whose upstream wedge is empty): "nearest" then keeps the boat on its
    cell, "random" lets it wander; on the paper's plumes both gave the same outcomes.
    """
    if (isinstance(delta_s, np.ndarray) and delta_s.dtype == np.float64 and delta_s.ndim == 1
            and isinstance(cand_xy_m, np.ndarray) and cand_xy_m.dtype == np.float64
            and cand_xy_m.ndim == 2 and len(delta_s) > 0):
        k, n_tied = _lowest_nearest(delta_s, cand_xy_m[:, 0], cand_xy_m[:, 1],
                                    float(position_xy[0]), float(position_xy[1]), _TIE_TOL_NATS)
        if n_tied == 1 or (n_tied > 1 and tie_break == "nearest"):
            return int(k)
    best = float(np.min(delta_s))
    tied = np.flatnonzero(delta_s <= best + _TIE_TOL_NATS)
    if len(tied) == 1:
        return int(tied[0])
    if tie_break == "random":
        if rng is None:
            raise ValueError("tie_break='random' needs an rng")
        return int(tied[int(rng.integers(len(tied)))])
    if tie_break != "nearest":
        raise ValueError(f"unknown tie_break {tie_break!r}")
    d2 = (cand_xy_m[tied, 0] - position_xy[0]) ** 2 + (cand_xy_m[tied, 1] - position_xy[1]) ** 2
    return int(tied[int(np.argmin(d2))])  # argmin returns the first of equal distances


@njit(cache=True)
def _lowest_nearest(delta_s, x_m, y_m, px, py, tol):
    """``choose_candidate``'s "nearest" rule, compiled: (index, number of ties).

    The same comparisons as its numpy form: ties are ΔS ≤ min + tol, the nearest by the
    squared distance (x − px)² + (y − py)², the first of equal distances. A NaN anywhere
    returns (−1, 0) (the numpy form then decides, as before)."""
    best = delta_s[0]
    for i in range(delta_s.shape[0]):
        v = delta_s[i]
        if v != v:
            return -1, 0
        if v < best:
            best = v
    limit = best + tol
    n_tied = 0
    k = -1
    k_d2 = 0.0
    for i in range(delta_s.shape[0]):
        if delta_s[i] <= limit:
            n_tied += 1
            dx = x_m[i] - px
            dy = y_m[i] - py
            d2 = dx * dx + dy * dy
            if k < 0 or d2 < k_d2:
                k = i
                k_d2 = d2
    return k, n_tied


@njit(cache=True)
def _lowest_nearest_cell(delta_s, cand_y, cand_x, xs, ys, px, py, tol):
    """``_lowest_nearest`` for candidates given as cells (centres ``xs[cx]``, ``ys[cy]``)."""
    n = delta_s.shape[0]
    x_m = np.empty(n)
    y_m = np.empty(n)
    for i in range(n):
        x_m[i] = xs[cand_x[i]]
        y_m[i] = ys[cand_y[i]]
    return _lowest_nearest(delta_s, x_m, y_m, px, py, tol)


def expected_hit_cells(
    grid: Grid, source_xy: tuple[float, float], model: BesselModel, interval_s: float
) -> float:
    """Σ_r P(hit | r, r0) over the grid's cells for a source at ``source_xy`` (model footprint)."""
    sy, sx = grid.cell_of(*source_xy)
    tables = offset_tables(grid, model, interval_s)
    return float(tables.source_map(tables.p_hit, sy, sx).sum())


def calibrate_emission_rate(
    hit_cells: float,
    grid: Grid,
    source_xy: tuple[float, float],
    model: BesselModel,
    interval_s: float,
) -> float:
    """The emission rate R (1/s) for which the model's expected number of hit cells equals
    ``hit_cells`` (the calibration rule; ``model.emission_rate_per_s`` is ignored)."""
    ncells = grid.nx * grid.ny
    if not 0.0 < hit_cells < ncells:
        raise ValueError(f"hit_cells must be in (0, {ncells}), got {hit_cells}")

    def footprint(log_r: float) -> float:
        m = BesselModel(
            model.diffusivity_m2_s,
            model.lifetime_s,
            model.flow_velocity_m_s,
            math.exp(log_r),
            model.sensor_radius_m,
        )
        return expected_hit_cells(grid, source_xy, m, interval_s)

    lo, hi = -60.0, 60.0
    if not footprint(lo) < hit_cells < footprint(hi):
        raise ValueError("hit_cells is outside what this model can produce on this grid")
    for _ in range(200):  # bisection in log R; the footprint grows monotonically with R
        mid = 0.5 * (lo + hi)
        if footprint(mid) < hit_cells:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-12:
            break
    return math.exp(0.5 * (lo + hi))


# --- the tracker -----------------------------------------------------------------------------
class BesselParams(Section):
    """``tracker.bessel``: Vergassola's model (docs/method.md §6); null: from the scenario."""

    diffusivity: PositiveFloat | None = Field(None, description="m²/s; null: plume diffusivity")
    lifetime: PositiveFloat = Field(600.0, description="s, particle lifetime τ")
    emission_rate: PositiveFloat | None = Field(None, description="1/s; null: calibrated")
    sensor_radius: PositiveFloat | None = Field(None, description="m; null: half a cell")
    outcome_model: Literal["exact", "poisson_mean"] = "exact"
    zero_visited: bool = True
    move_set: Literal["window", "neighbours4", "neighbours8"] = Field(
        "window",
        description="window = the paper's candidate window (same as the other methods); "
        "neighbours4/8 = Vergassola's moves: the 4 or 8 adjacent cells, no stay, the visited "
        "cell zeroed after every probe (as OTTO's _move)",
    )


@register
class BesselTracker(GridBelief):
    """Infotaxis with the K0 plume model, binary sonde, and the shared SCI stop.

    Parameters that the scenario leaves null are resolved once, in a documented way:
    ``diffusivity`` from ``diffusivity_m2_s`` if given, else from the context's
    ``plume_diffusivity_m2_s`` (a survey team's estimate of the site's eddy diffusivity; the
    scenario's plume diffusivity); ``emission_rate`` from ``CALIBRATED_EMISSION_RATE_PER_S``;
    ``sensor_radius`` half a cell.
    """

    label: ClassVar[str] = "Bessel"
    Params: ClassVar[type[Section]] = BesselParams

    name: ClassVar[str] = "bessel"

    def __init__(
        self,
        context: TrackerContext,
        params: BesselParams | None = None,
        *,
        diffusivity_m2_s: float | None = None,
        tie_break: str = "nearest",
        seed: int = TIE_SEED,
    ) -> None:
        params = params if params is not None else BesselParams()
        self.context = context
        self.params = params
        grid = context.grid
        self.grid = grid
        diff = params.diffusivity
        if diff is None:
            diff = diffusivity_m2_s
        if diff is None:
            diff = context.plume_diffusivity_m2_s
        if diff is None:
            raise InputError(
                "the bessel model needs an effective diffusivity: set tracker.bessel.diffusivity "
                "or build the tracker with the plume's diffusivity",
                field="tracker.bessel.diffusivity",
            )
        rate = params.emission_rate
        if rate is None:
            rate = CALIBRATED_EMISSION_RATE_PER_S
        radius = params.sensor_radius if params.sensor_radius is not None else grid.cell_m / 2.0
        self.model = BesselModel(
            diffusivity_m2_s=float(diff),
            lifetime_s=float(params.lifetime),
            flow_velocity_m_s=(float(context.flow_velocity[0]), float(context.flow_velocity[1])),
            emission_rate_per_s=float(rate),
            sensor_radius_m=float(radius),
        )
        if tie_break not in ("random", "nearest"):
            raise InputError(
                f"unknown tie_break {tie_break!r} (random, nearest)", field="tie_break"
            )
        self.tie_break = tie_break
        self.seed = int(seed)
        self.outcome_model = params.outcome_model
        self.zero_visited = params.zero_visited
        self.move_set = params.move_set
        self.tables = shared_offset_tables(grid, self.model, context.sonde_interval_s)
        self._context_flow = self.model.flow_velocity_m_s
        self._context_tables = self.tables
        self._flow_tables: dict[tuple[float, float], OffsetTables] = {}
        self.flow_velocity = self._context_flow
        self.land = land_mask(context.land, grid)
        self._belief = np.empty(grid.shape, dtype=np.float64)
        self._work = np.empty(grid.shape, dtype=np.float64)
        self._scratch = EntropyScratch.for_shape(grid.shape)
        w = context.candidate_window
        self._dS = np.empty(max(w * w, len(NEIGHBOUR_OFFSETS)), dtype=np.float64)
        self._centres_x = grid.x
        self._centres_y = grid.y
        self.last_delta_s: np.ndarray | None = None  # ΔS of the last selection (diagnostics)
        self.reset(context.start_xy)

    # -- protocol --------------------------------------------------------------------------
    def reset(self, start_xy: tuple[float, float]) -> None:
        """Uniform prior over water; the boat is at ``start_xy``; no hit seen yet; the model's
        flow is the context's again."""
        uniform_over_water(self._belief, self.land)
        self.orient(self._context_flow)
        self._rng = np.random.default_rng(self.seed)
        self._position = (float(start_xy[0]), float(start_xy[1]))
        self.last_hit_xy = self._position
        self.n_updates = 0
        self.n_hits = 0
        self.last_delta_s = None

    def orient(self, flow_velocity: tuple[float, float]) -> None:
        """Use Vergassola's model with the flow the boat measured (the model assumes one uniform
        flow: the local one stands for it, probe by probe). The context's flow gives its own
        tables; another is rounded to ``FLOW_RESOLUTION_M_S`` and its tables cached."""
        flow = (float(flow_velocity[0]), float(flow_velocity[1]))
        if flow == self.flow_velocity:
            return
        self.flow_velocity = flow
        if flow == self._context_flow:
            self.tables = self._context_tables
            return
        r = FLOW_RESOLUTION_M_S
        key = (round(flow[0] / r) * r, round(flow[1] / r) * r)
        tables = self._flow_tables.get(key)
        if tables is None:
            if len(self._flow_tables) >= FLOW_TABLES:
                self._flow_tables.pop(next(iter(self._flow_tables)))
            model = replace(self.model, flow_velocity_m_s=key)
            tables = self._flow_tables[key] = offset_tables(self.grid, model,
                                                            self.context.sonde_interval_s)
        self.tables = tables

    def update(self, position_xy: tuple[float, float], concentration: float,
               flow_velocity: tuple[float, float] | None = None) -> None:
        """Bayes update with the binary likelihood of the cell the probe was taken in, under
        the flow measured there (``flow_velocity``; None: the last one).

        With ``zero_visited`` a *miss* also sets the probe's cell to zero (the source would
        have been found there: the plume reads far above threshold at its source); a hit
        leaves the cell to the likelihood, since the boat may well be at the source. With a
        ``neighbours`` move set the visited cell is zeroed after every probe, hit or not, as in
        Vergassola's grid search (OTTO's ``_move``), where reaching the source ends the search.
        """
        if flow_velocity is not None and (type(flow_velocity) is not tuple
                                          or flow_velocity != self.flow_velocity):
            self.orient(flow_velocity)
        x, y = float(position_xy[0]), float(position_xy[1])
        iy, ix = self.grid.cell_of(x, y)
        hit = is_hit(concentration, self.context.threshold)
        t = self.tables
        oy, ox = t.ny - 1 - iy, t.nx - 1 - ix  # t.window's origin
        rows, cols = slice(oy, oy + t.ny), slice(ox, ox + t.nx)
        if hit:
            log_lik, lik, window_max = t.log_p_hit, t.lik_hit, t.hit_window_max
        else:
            log_lik, lik, window_max = t.log_p_miss, t.lik_miss, t.miss_window_max
        zero = (self.zero_visited and not hit) or self.move_set != "window"
        _bayes_update(self._belief, log_lik[rows, cols], lik[rows, cols], iy, ix, zero,
                      window_max[iy, ix])
        self._position = (x, y)
        self.n_updates += 1
        if hit:
            self.n_hits += 1
            self.last_hit_xy = (x, y)

    def _candidates(self) -> tuple[np.ndarray, np.ndarray]:
        """The move set's cells around the boat, water only (if none is water: the water cell
        nearest the boat's)."""
        iy, ix = self.grid.cell_of(*self._position)
        if self.move_set == "window":  # candidate_cells
            g = self.grid
            cy, cx = _window_cells(iy, ix, self.context.candidate_window // 2, g.ny, g.nx)
        else:
            cy, cx = neighbour_cells(self.grid, iy, ix, 4 if self.move_set == "neighbours4" else 8)
        if self.land is None:
            return cy, cx
        cy, cx = water_candidates(cy, cx, self.land)
        if len(cy) == 0:
            wy, wx = nearest_water_cell(self.land, iy, ix)
            cy, cx = np.array([wy], dtype=np.int64), np.array([wx], dtype=np.int64)
        return cy, cx

    def next_waypoint(self) -> tuple[float, float]:
        """Centre of the candidate cell with the lowest expected entropy change."""
        cy, cx = self._candidates()
        t, scratch = self.tables, self._scratch
        ds = self._dS[: len(cy)]
        _entropy_changes(  # expected_entropy_change, its arguments already checked
            self._belief, t.p_hit, t.hit_log_hit, t.miss_log_miss, t.mu, t.support_lo,
            t.support_hi, t.support_rows[0], t.support_rows[1], cy, cx,
            self.outcome_model == "poisson_mean", self._work, scratch.belief, scratch.plogp,
            scratch.row_lo, scratch.row_hi, ds)
        k, n_tied = _lowest_nearest_cell(ds, cy, cx, self._centres_x, self._centres_y,
                                         self._position[0], self._position[1], _TIE_TOL_NATS)
        if not (n_tied == 1 or (n_tied > 1 and self.tie_break == "nearest")):
            xy = np.column_stack((self._centres_x[cx], self._centres_y[cy]))
            k = choose_candidate(ds, xy, self._position, tie_break=self.tie_break, rng=self._rng)
        self.last_delta_s = ds.copy()
        return float(self._centres_x[cx[k]]), float(self._centres_y[cy[k]])

    def entropy(self) -> float:
        """Shannon entropy of the belief (nats)."""
        p = self._belief[self._belief > 0]
        return float(-(p * np.log(p)).sum())
