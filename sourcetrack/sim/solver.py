"""2-D advection–diffusion of a point source: a flux-limited finite-volume solver.

Solves ∂c/∂t − D∇²c + ∇·(v c) = f on the workspace (cell-centred grid, centred on the origin)
for a point source of ``rate_kg_s`` mixed over a layer of ``depth_m`` metres, switched on at
t = 0, in a spatially uniform flow that may vary in time.

Scheme (why: second order where the field is smooth, no new extrema, exact mass bookkeeping):

- Dimension split, Strang: each step is X(h/2) · S(h/2) · Y(h) · S(h/2) · X(h/2); consecutive
  X half steps inside one output interval are merged into one X(h) sweep, so a step costs two
  sweeps and every output time closes a full Strang step.
- Each 1-D sweep is one conservative flux pass that does advection and diffusion together:
  flux-limited Lax–Wendroff advection (Sweby form, van Leer limiter; ``limiter="upwind"`` drops
  the correction and gives first-order upwind) plus a centred explicit diffusive flux.
- Time step: per direction, with Courant number C = |u|h/dx and d = D h/dx², a step keeps
  C + 2d ≤ ``_SAFETY`` (0.9), and the van Leer slope is additionally capped at α·(upwind
  difference), α = min(2, 2(1 − 2d − C)/(C(1 − C))). Then every 1-D update is a convex
  combination of old values (Sweby's coefficient argument with the diffusive terms added):
  no negative values, no new extrema. The cap only binds when C(2 − C) + 2d > 1. Each output
  interval is split into a whole number of equal substeps, so output times are hit exactly;
  a time-varying flow is sampled at each substep's midpoint.
- Boundaries per sweep: a face whose normal velocity points into the domain is inflow (ghost
  c = 0, so diffusion can carry mass out there); otherwise outflow (zero gradient: only the
  advective flux of the edge cell leaves). The mass that leaves is accumulated.
- Source: the point source is spread by bilinear (cloud-in-cell) weights over the four nearest
  cell centres (clamped at the edges); the weights sum to one, so the rate is conserved exactly.
- Values below 1e-30 of the source's per-step concentration increment are flushed to zero:
  keeps subnormal floats (very slow on x86) out of the far field, and clips rounding-level
  negatives; the mass so removed is < 1e-20 of the release.

Accuracy (bench/bench_plume.py): a few per cent against the K0 and Hantush oracles at 1 m.
In diagonal flow at 2.5 m the plume is under-resolved near the source (crosswind σ < 2 cells
within ~50 m): the limiter clips the crest in both sweeps and the error is 8–16 %.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit

from sourcetrack.grid import Grid
from sourcetrack.sim.plume import PlumeField

Velocity = tuple[float, float] | Callable[[float], tuple[float, float]]

LIMITERS = ("van_leer", "upwind")
_NG = 2  # ghost cells per side (the limiter reads two cells upwind of a face)
_SAFETY = 0.9  # a step keeps C + 2d ≤ _SAFETY in each direction (positivity needs < 1)
_FLUSH = 1e-30  # relative floor, see module docstring
_VEL_SAMPLES = 17  # velocity samples per output interval when the flow varies in time


@dataclass(frozen=True)
class MassBudget:
    """Mass bookkeeping per output frame (kg): released, in the domain, and gone out."""

    released_kg: np.ndarray
    in_domain_kg: np.ndarray
    outflow_kg: np.ndarray

    @property
    def imbalance_rel(self) -> float:
        """Largest |released − in_domain − outflow| relative to the final release."""
        total = float(self.released_kg[-1]) or 1.0
        return float(np.max(np.abs(self.released_kg - self.in_domain_kg - self.outflow_kg)) / total)


# --------------------------------------------------------------------------- numba kernels


@njit(cache=True, error_model="numpy", inline="always")
def _limited(a: float, b: float, alpha: float) -> float:
    """van Leer slope (harmonic mean of same-sign differences, else 0), |slope| ≤ alpha·|a|.

    ``a`` is the upwind difference, ``b`` the difference across the face. The alpha cap keeps
    the update a convex combination when advection and diffusion share one step (see
    ``_alpha``); it only binds for large steps, where van Leer alone could undershoot.
    """
    s = (a * abs(b) + abs(a) * b) / (abs(a) + abs(b) + 1e-300)
    cap = alpha * abs(a)
    return max(min(s, cap), -cap)


@njit(cache=True, error_model="numpy")
def _alpha(ca: float, dnum: float) -> float:
    """Largest φ(r)/r with K + 2d ≤ 1, K = C[1 + ½(1 − C)(φᵢ/rᵢ − φᵢ₋₁)] (Sweby form)."""
    if ca <= 0.0 or ca >= 1.0:
        return 2.0
    return min(2.0, max(0.0, 2.0 * (1.0 - 2.0 * dnum - ca) / (ca * (1.0 - ca))))


@njit(cache=True, error_model="numpy")
def _flux_pos(g, rm, r0, r1, cour, hc, dnum, alpha):  # pragma: no cover - compiled
    """Face fluxes (× h/dx) for u ≥ 0: upwind cell r0, its upwind neighbour rm, downwind r1.

    Arguments are views starting at the first face's cells, so the loop indexes plainly by i
    (an offset argument would make numba emit negative-index fix-ups that block SIMD).
    """
    for i in range(g.shape[0]):
        b = r1[i] - r0[i]
        g[i] = cour * r0[i] + hc * _limited(r0[i] - rm[i], b, alpha) - dnum * b


@njit(cache=True, error_model="numpy")
def _flux_neg(g, r0, r1, r2, cour, hc, dnum, alpha):  # pragma: no cover - compiled
    """Face fluxes (× h/dx) for u < 0: upwind cell r1 (right of the face), then r2."""
    for i in range(g.shape[0]):
        b = r1[i] - r0[i]
        g[i] = cour * r1[i] + hc * _limited(r2[i] - r1[i], b, alpha) - dnum * b


@njit(cache=True, error_model="numpy")
def _apply(row, gbelow, gabove, tiny):  # pragma: no cover - compiled
    """row[i] −= net outflux; values below ``tiny`` (and rounding negatives) become 0."""
    for i in range(gbelow.shape[0]):
        v = row[i] - (gabove[i] - gbelow[i])
        row[i] = v if v > tiny else 0.0


@njit(cache=True, error_model="numpy")
def _ghosts(a, lo, hi, cour):  # pragma: no cover - compiled
    """Fill the two ghosts at each end of a line whose interior is a[lo..hi].

    c = 0 beyond a face the flow enters through; a copy of the edge cell (zero gradient)
    beyond outflow faces and faces the flow runs along (cour = 0: closed to diffusion).
    """
    if cour > 0.0:
        a[lo - 1] = 0.0
        a[lo - 2] = 0.0
    else:
        a[lo - 1] = a[lo]
        a[lo - 2] = a[lo]
    if cour < 0.0:
        a[hi + 1] = 0.0
        a[hi + 2] = 0.0
    else:
        a[hi + 1] = a[hi]
        a[hi + 2] = a[hi]


@njit(cache=True, error_model="numpy")
def _sweep_x(c, g, cour, dnum, corr, tiny):  # pragma: no cover - compiled
    """One x sweep of advection + diffusion over every interior row; returns outflow (conc.)."""
    ny = c.shape[0] - 2 * _NG
    nx = c.shape[1] - 2 * _NG
    lo = _NG
    hi = _NG + nx - 1
    hc = 0.5 * abs(cour) * (1.0 - abs(cour)) * corr
    alpha = _alpha(abs(cour), dnum)
    out = 0.0
    gb = g[:nx]
    ga = g[1:]
    for j in range(_NG, _NG + ny):
        row = c[j]
        _ghosts(row, lo, hi, cour)
        # face k (k = 0..nx) lies between padded cells lo+k-1 and lo+k
        if cour >= 0.0:
            _flux_pos(g, row[lo - 2 :], row[lo - 1 :], row[lo:], cour, hc, dnum, alpha)
        else:
            _flux_neg(g, row[lo - 1 :], row[lo:], row[lo + 1 :], cour, hc, dnum, alpha)
        _apply(row[lo:], gb, ga, tiny)
        out += g[nx] - g[0]
    return out


@njit(cache=True, error_model="numpy")
def _sweep_y(c, g3, cour, dnum, corr, tiny):  # pragma: no cover - compiled
    """One y sweep; face fluxes for whole rows, kept in a 3-row ring so rows update in place."""
    ny = c.shape[0] - 2 * _NG
    nx = c.shape[1] - 2 * _NG
    lo = _NG
    hi = _NG + ny - 1
    c0 = _NG
    hc = 0.5 * abs(cour) * (1.0 - abs(cour)) * corr
    alpha = _alpha(abs(cour), dnum)
    for i in range(c0, c0 + nx):
        col = c[:, i]
        _ghosts(col, lo, hi, cour)
    out = 0.0
    # face k lies between interior rows k-1 and k (padded rows lo+k-1 and lo+k), k = 0..ny.
    # Once face k is known, interior row k-2 (between faces k-2 and k-1) is no longer read by
    # any later face, so it is updated in place; three flux rows in a ring suffice.
    for k in range(ny + 1):
        gk = g3[k % 3]
        if cour >= 0.0:
            _flux_pos(
                gk, c[lo + k - 2, c0:], c[lo + k - 1, c0:], c[lo + k, c0:], cour, hc, dnum, alpha
            )
        else:
            _flux_neg(
                gk, c[lo + k - 1, c0:], c[lo + k, c0:], c[lo + k + 1, c0:], cour, hc, dnum, alpha
            )
        if k == 0:
            out -= gk.sum()
        elif k == ny:
            out += gk.sum()
        if k >= 2:
            _apply(c[lo + k - 2, c0:], g3[(k - 2) % 3], g3[(k - 1) % 3], tiny)
    _apply(c[lo + ny - 1, c0:], g3[(ny - 1) % 3], g3[ny % 3], tiny)
    return out


@njit(cache=True, error_model="numpy")
def _run(
    c,
    frames,
    out_conc,
    mass_conc,
    nsub,
    hstep,
    vx,
    vy,
    dx,
    dy,
    diff,
    corr,
    src_iy,
    src_ix,
    src_w,
    src_conc_rate,
    tiny,
    gx,
    g3,
):  # pragma: no cover - compiled
    """March all output intervals; frames[m] gets the interior field at output time m."""
    ny = frames.shape[1]
    nx = frames.shape[2]
    step = 0
    outflow = 0.0
    for m in range(nsub.shape[0]):
        n = nsub[m]
        h = hstep[m]
        ux_prev = 0.0
        for k in range(n):
            ux = vx[step]
            uy = vy[step]
            if k == 0:
                outflow += _sweep_x(
                    c, gx, ux * 0.5 * h / dx, diff * 0.5 * h / (dx * dx), corr, tiny
                )
            else:
                ux_m = 0.5 * (ux_prev + ux)
                outflow += _sweep_x(c, gx, ux_m * h / dx, diff * h / (dx * dx), corr, tiny)
            for s in range(src_w.shape[0]):
                c[src_iy[s], src_ix[s]] += src_w[s] * src_conc_rate * 0.5 * h
            outflow += _sweep_y(c, g3, uy * h / dy, diff * h / (dy * dy), corr, tiny)
            for s in range(src_w.shape[0]):
                c[src_iy[s], src_ix[s]] += src_w[s] * src_conc_rate * 0.5 * h
            ux_prev = ux
            step += 1
        outflow += _sweep_x(c, gx, ux_prev * 0.5 * h / dx, diff * 0.5 * h / (dx * dx), corr, tiny)
        fr = frames[m + 1]
        total = 0.0
        for j in range(ny):
            crow = c[_NG + j]
            frow = fr[j]
            for i in range(nx):
                frow[i] = crow[_NG + i]
            for i in range(nx):
                total += crow[_NG + i]
        out_conc[m + 1] = outflow
        mass_conc[m + 1] = total


# --------------------------------------------------------------------------- python side


def source_weights(
    grid: Grid, source_xy: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cloud-in-cell weights of a point source on the cell centres: (iy, ix, w), Σw = 1.

    Bilinear in the position between the four surrounding centres; a source within half a
    cell of an edge is clamped onto the edge centres (so nothing is lost outside).
    """
    gx = (source_xy[0] - grid.x0) / grid.cell_m - 0.5
    gy = (source_xy[1] - grid.y0) / grid.cell_m - 0.5
    gx = min(max(gx, 0.0), grid.nx - 1.0)
    gy = min(max(gy, 0.0), grid.ny - 1.0)
    ix = min(int(math.floor(gx)), grid.nx - 2)
    iy = min(int(math.floor(gy)), grid.ny - 2)
    wx = gx - ix
    wy = gy - iy
    iys = np.array([iy, iy, iy + 1, iy + 1], dtype=np.int64)
    ixs = np.array([ix, ix + 1, ix, ix + 1], dtype=np.int64)
    w = np.array([(1 - wx) * (1 - wy), wx * (1 - wy), (1 - wx) * wy, wx * wy])
    keep = w > 0.0
    return iys[keep], ixs[keep], w[keep] / w[keep].sum()


def max_stable_step_s(speed_m_s: float, diffusivity_m2_s: float, cell_m: float) -> float:
    """Largest step h (s) with C + 2d ≤ _SAFETY in one direction (C = |u|h/dx, d = Dh/dx²).

    C + 2d < 1 is what a non-negative update needs once the limiter respects ``_alpha``.
    """
    rate = abs(speed_m_s) / cell_m + 2.0 * diffusivity_m2_s / cell_m**2
    return _SAFETY / rate if rate > 0 else math.inf


def _steps_for(ux: float, uy: float, interval_s: float, diffusivity: float, cell_m: float) -> int:
    """Fewest equal substeps of an output interval that respect the step rule for (ux, uy)."""
    hmax = min(
        max_stable_step_s(ux, diffusivity, cell_m), max_stable_step_s(uy, diffusivity, cell_m)
    )
    return max(1, math.ceil(interval_s / hmax - 1e-9))


def _schedule(
    velocity_m_s: Velocity, n_out: int, interval_s: float, diffusivity: float, cell_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Substeps per output interval, their length, and the velocity at each substep's middle."""
    if not callable(velocity_m_s):
        ux, uy = (float(velocity_m_s[0]), float(velocity_m_s[1]))
        n = _steps_for(ux, uy, interval_s, diffusivity, cell_m)
        nsub = np.full(n_out, n, dtype=np.int64)
        vx = np.full(n * n_out, ux)
        vy = np.full(n * n_out, uy)
    else:
        nsub = np.empty(n_out, dtype=np.int64)
        vxs: list[np.ndarray] = []
        vys: list[np.ndarray] = []
        for m in range(n_out):
            t0 = m * interval_s
            probe = np.array(
                [velocity_m_s(t0 + interval_s * f) for f in np.linspace(0, 1, _VEL_SAMPLES)],
                dtype=float,
            ).reshape(-1, 2)
            if not np.all(np.isfinite(probe)):
                raise ValueError(f"velocity must be finite (got {probe[0]} near t={t0} s)")
            n = _steps_for(*np.abs(probe).max(axis=0), interval_s, diffusivity, cell_m)
            while True:  # the midpoint velocities actually used must satisfy the rule too
                mids = np.array(
                    [velocity_m_s(t0 + (k + 0.5) * interval_s / n) for k in range(n)], dtype=float
                ).reshape(-1, 2)
                need = _steps_for(*np.abs(mids).max(axis=0), interval_s, diffusivity, cell_m)
                if need <= n:
                    break
                n = need
            nsub[m] = n
            vxs.append(mids[:, 0])
            vys.append(mids[:, 1])
        vx = np.concatenate(vxs)
        vy = np.concatenate(vys)
    if not (np.all(np.isfinite(vx)) and np.all(np.isfinite(vy))):
        raise ValueError("velocity must be finite")
    return nsub, interval_s / nsub, vx, vy


def solve_plume_with_budget(
    *,
    size_m: tuple[float, float],
    resolution_m: float,
    source_xy: tuple[float, float],
    rate_kg_s: float,
    depth_m: float,
    diffusivity_m2_s: float,
    velocity_m_s: Velocity,
    duration_s: float,
    output_interval_s: float,
    limiter: str = "van_leer",
) -> tuple[PlumeField, MassBudget]:
    """``solve_plume`` plus the per-frame mass budget (for tests and diagnostics)."""
    if limiter not in LIMITERS:
        raise ValueError(f"limiter must be one of {LIMITERS}, not {limiter!r}")
    for name, val in (
        ("resolution_m", resolution_m),
        ("depth_m", depth_m),
        ("duration_s", duration_s),
        ("output_interval_s", output_interval_s),
    ):
        if not (math.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be positive and finite, got {val}")
    if not (math.isfinite(diffusivity_m2_s) and diffusivity_m2_s >= 0):
        raise ValueError(f"diffusivity_m2_s must be >= 0 and finite, got {diffusivity_m2_s}")
    if not (math.isfinite(rate_kg_s) and rate_kg_s >= 0):
        raise ValueError(f"rate_kg_s must be non-negative and finite, got {rate_kg_s}")
    grid = Grid.for_workspace(size_m, resolution_m)
    for axis, (length, n) in enumerate(zip(size_m, (grid.nx, grid.ny), strict=True)):
        if abs(n * resolution_m - length) > 1e-9 * max(length, 1.0) or n < 3:
            raise ValueError(
                f"size_m[{axis}]={length} is not a whole number (>= 3) of {resolution_m} m cells"
            )
    hx, hy = size_m[0] / 2.0, size_m[1] / 2.0
    if not (-hx <= source_xy[0] <= hx and -hy <= source_xy[1] <= hy):
        raise ValueError(f"source_xy={source_xy} lies outside the workspace")
    n_out_f = duration_s / output_interval_s
    n_out = int(round(n_out_f))
    if n_out < 1 or abs(n_out - n_out_f) > 1e-9 * max(n_out_f, 1.0):
        raise ValueError("duration_s must be a whole number of output intervals")

    nsub, hstep, vx, vy = _schedule(
        velocity_m_s, n_out, output_interval_s, diffusivity_m2_s, resolution_m
    )
    iys, ixs, w = source_weights(grid, source_xy)
    cell_volume_m3 = resolution_m * resolution_m * depth_m
    src_conc_rate = rate_kg_s / cell_volume_m3  # kg/m³/s into a cell of weight 1
    tiny = _FLUSH * src_conc_rate * float(hstep.min()) if rate_kg_s > 0 else 0.0

    c = np.zeros((grid.ny + 2 * _NG, grid.nx + 2 * _NG))
    frames = np.empty((n_out + 1, grid.ny, grid.nx), dtype=np.float32)
    frames[0] = 0.0
    out_conc = np.zeros(n_out + 1)
    mass_conc = np.zeros(n_out + 1)
    gx = np.empty(grid.nx + 1)
    g3 = np.empty((3, grid.nx))
    _run(
        c,
        frames,
        out_conc,
        mass_conc,
        nsub,
        hstep,
        vx,
        vy,
        float(resolution_m),
        float(resolution_m),
        float(diffusivity_m2_s),
        1.0 if limiter == "van_leer" else 0.0,
        iys + _NG,
        ixs + _NG,
        w,
        src_conc_rate,
        tiny,
        gx,
        g3,
    )
    t = np.arange(n_out + 1) * float(output_interval_s)
    budget = MassBudget(
        released_kg=rate_kg_s * t,
        in_domain_kg=mass_conc * cell_volume_m3,
        outflow_kg=out_conc * cell_volume_m3,
    )
    field = PlumeField(
        concentration=frames,
        t=t,
        x=grid.x,
        y=grid.y,
        attrs={
            "solver": "fv",
            "limiter": limiter,
            "substeps_per_output": int(nsub.max()),
            "max_step_s": float(hstep.max()),
        },
    )
    return field, budget


def solve_plume(
    *,
    size_m: tuple[float, float],
    resolution_m: float,
    source_xy: tuple[float, float],
    rate_kg_s: float,
    depth_m: float,
    diffusivity_m2_s: float,
    velocity_m_s: Velocity,
    duration_s: float,
    output_interval_s: float,
    limiter: str = "van_leer",
) -> PlumeField:
    """Concentration (kg/m³) of a point source switched on at t = 0, frames every interval.

    ``velocity_m_s`` is a uniform flow (where the water goes to), constant or a function of
    time t (s). Frame 0 is the zero field at t = 0; x, y are the workspace's cell centres.
    """
    field, _ = solve_plume_with_budget(
        size_m=size_m,
        resolution_m=resolution_m,
        source_xy=source_xy,
        rate_kg_s=rate_kg_s,
        depth_m=depth_m,
        diffusivity_m2_s=diffusivity_m2_s,
        velocity_m_s=velocity_m_s,
        duration_s=duration_s,
        output_interval_s=output_interval_s,
        limiter=limiter,
    )
    return field
