"""2-D advection–diffusion of a point source: a flux-limited finite-volume solver.

Solves ∂c/∂t − D∇²c + ∇·(v c) = f on the workspace (cell-centred grid, centred on the origin)
for a point source of ``rate_kg_s`` mixed over a layer of ``depth_m`` metres, switched on at
t = 0, in a spatially uniform flow that may vary in time. Output values are cell means at
``resolution_m``.

Default scheme, "alternating" (why: the original Strang scheme is 8–16 % off the oracles
in the paper's diagonal flows at 2.5 m; this one is 2–4 %, bench/bench_plume.py); its compiled
kernels are ``sourcetrack.sim.solver_kernels``, this module drives them:

- Internal refinement: the solver runs on cells of resolution/r (r = ``refinement``, default
  the fewest making them ≤ 1.25 m: r = 2 at 2.5 m, 1 at 1 m) and every output frame is the
  r × r block mean, accumulated in the kernel. At 2.5 m the plume near the source is narrower
  than two cells, and no limiter or higher-order reconstruction fixes that (measured: van
  Leer 13–16 %, MC 12 %, superbee 10 %, unlimited Lax–Wendroff 11 %, ULTIMATE 12 %).
- Dimension split with alternating order: step k is X then Y for even k, Y then X for odd k,
  so two steps form a symmetric, second-order composition, with every sweep at its full
  Courant number (the Strang X half steps ran at C/2: more numerical diffusion, and a 3–5 %
  off-axis asymmetry). Source: half its release before and half after each step.
- Each sweep is advection then diffusion (diffusion then advection in odd steps), as
  separate conservative flux passes: flux-limited Lax–Wendroff advection (Sweby form;
  ``limiter`` superbee (default), MC, van Leer, or "upwind" for first order) at C ≤ 1, then
  ``nd`` centred explicit diffusion passes with d = D h/(nd dx²) ≤ 0.45. Each pass is a
  convex combination of old values (TVD region φ ≤ min(2r, 2); 1 − 2d ≥ 0): no negatives, no
  new extrema. Keeping diffusion out of the advective update is what lets C reach 1 (the
  combined update needs C(2 − C) + 2d ≤ 1, or a limiter cap, which costs accuracy).
- Superbee because it stays under 5 % at every Courant number tried (3.6 % at C = 0.49,
  4.1 % at 0.24, D = 0.5), where MC (5.0 %, 5.7 %) and van Leer (5.7 %, 6.7 %) do not; at the
  paper's C = 0.98 all three agree (3.8–3.9 %).
- Time step: the fewest equal substeps of an output interval with C = |u|h/dx ≤ 1 in both
  directions, so output times are hit exactly; a time-varying flow is sampled at each
  substep's midpoint.

Legacy scheme, "strang" (``scheme="strang"``): frozen, kept bit-for-bit only so that earlier
comparisons can be reproduced; it lives, with its own kernels and step rule, in
``sourcetrack.sim.solver_strang_legacy``. This module validates, schedules and keeps the budget
for both schemes; strang takes van Leer or upwind and refinement 1 by default.

Both schemes:

- Boundaries per sweep: a face whose normal velocity points into the domain is inflow (ghost
  c = 0, so diffusion can carry mass out there); otherwise outflow (zero gradient: only the
  advective flux of the edge cell leaves). The mass that leaves is accumulated.
- Source: the point source is spread by bilinear (cloud-in-cell) weights over the four nearest
  internal cell centres (clamped at the edges); the weights sum to one, so the rate is
  conserved exactly.
- Values below 1e-30 of the source's per-step concentration increment are flushed to zero:
  keeps subnormal floats (very slow on x86) out of the far field, and clips rounding-level
  negatives; the mass so removed is < 1e-20 of the release.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sourcetrack.grid import Grid
from sourcetrack.interrupts import held_interrupts
from sourcetrack.sim import solver_field_kernels
from sourcetrack.sim.plume import PlumeField
from sourcetrack.sim.solver_kernels import LIM_CODE, NG, march
from sourcetrack.sim.solver_strang_legacy import STRANG_LIMITERS, march_strang, steps_per_interval

if TYPE_CHECKING:
    from sourcetrack.site.flow import FlowField

Velocity = tuple[float, float] | Callable[[float], tuple[float, float]]

SCHEMES = ("alternating", "strang")
#: Output intervals marched per compiled call: one, so a Ctrl-C is seen within one interval's
#: compute (the call costs microseconds against milliseconds of marching).
SOLVE_CHUNK_FRAMES = 1
#: Told the fraction of the solve done (0..1) after each chunk, when set (``reporting_progress``).
_PROGRESS: ContextVar[Callable[[float], None] | None] = ContextVar("solver_progress",
                                                                  default=None)


@contextmanager
def reporting_progress(callback: Callable[[float], None]) -> Iterator[None]:
    """Solves in this context tell ``callback`` how far they are (a progress bar's hook)."""
    token = _PROGRESS.set(callback)
    try:
        yield
    finally:
        _PROGRESS.reset(token)
LIMITERS = ("superbee", "mc", "van_leer", "upwind")
_CMAX = 1.0  # alternating scheme: Courant number per sweep (TVD limiters need ≤ 1)
_DMAX = 0.45  # alternating scheme: d per diffusion pass (positivity needs ≤ 0.5)
_TARGET_CELL_M = 1.25  # default internal cell: largest divisor of the resolution ≤ this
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


def _steps_for(
    ux: float, uy: float, interval_s: float, diffusivity: float, cell_m: float, scheme: str
) -> int:
    """Fewest equal substeps of an output interval that respect the step rule for (ux, uy).

    "alternating": C ≤ _CMAX per direction (diffusion is sub-cycled separately);
    "strang": the legacy scheme's own rule (``solver_strang_legacy.steps_per_interval``).
    """
    if scheme == "strang":
        return steps_per_interval(ux, uy, interval_s, diffusivity, cell_m)
    courant_per_interval = max(abs(ux), abs(uy)) * interval_s / cell_m
    return max(1, math.ceil(courant_per_interval / _CMAX))


def _schedule(
    velocity_m_s: Velocity,
    n_out: int,
    interval_s: float,
    diffusivity: float,
    cell_m: float,
    scheme: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Substeps per output interval, their length, and the velocity at each substep's middle."""
    if not callable(velocity_m_s):
        ux, uy = (float(velocity_m_s[0]), float(velocity_m_s[1]))
        n = _steps_for(ux, uy, interval_s, diffusivity, cell_m, scheme)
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
            n = _steps_for(*np.abs(probe).max(axis=0), interval_s, diffusivity, cell_m, scheme)
            while True:  # the midpoint velocities actually used must satisfy the rule too
                mids = np.array(
                    [velocity_m_s(t0 + (k + 0.5) * interval_s / n) for k in range(n)], dtype=float
                ).reshape(-1, 2)
                need = _steps_for(
                    *np.abs(mids).max(axis=0), interval_s, diffusivity, cell_m, scheme
                )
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


def effective_refinement(resolution_m: float, refinement: int | None, scheme: str) -> int:
    """Internal cells per output cell: as given, else automatic (the legacy strang scheme: 1)."""
    if refinement is not None:
        return refinement
    return default_refinement(resolution_m) if scheme == "alternating" else 1


def cell_updates(size_m: tuple[float, float], cell_m: float, speed_m_s: float,
                 diffusivity_m2_s: float, duration_s: float) -> tuple[float, float, float]:
    """About how many cell updates a solve on internal cells of ``cell_m`` makes, and the
    advection and diffusion rates (1/s) behind it: what its time is proportional to, known
    before anything is allocated."""
    cells = (size_m[0] / cell_m) * (size_m[1] / cell_m)
    advection = speed_m_s / (_CMAX * cell_m)
    diffusion = diffusivity_m2_s / (_DMAX * cell_m * cell_m)
    return duration_s * max(advection + diffusion, 1.0 / duration_s) * cells, advection, diffusion


def default_refinement(resolution_m: float) -> int:
    """Internal cells per output cell (each way): the fewest that make them ≤ 1.25 m.

    Why: at 2.5 m a diagonal plume is under-resolved near the source (crosswind σ < 2 cells
    within ~20 m), and no limiter fixes that (bench/bench_plume.py); 1.25 m internal cells
    meet the 5 % oracle criterion for D ≥ 0.5 m²/s. Output stays cell means at the resolution.
    """
    return max(1, math.ceil(resolution_m / _TARGET_CELL_M - 1e-9))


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
    limiter: str | None = None,
    scheme: str = "alternating",
    refinement: int | None = None,
    flow: FlowField | None = None,
) -> tuple[PlumeField, MassBudget]:
    """``solve_plume`` plus the per-frame mass budget (for tests and diagnostics)."""
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {SCHEMES}, not {scheme!r}")
    allowed = LIMITERS if scheme == "alternating" else STRANG_LIMITERS
    if limiter is None:
        limiter = "superbee" if scheme == "alternating" else "van_leer"
    if limiter not in allowed:
        raise ValueError(f"limiter must be one of {allowed} for scheme {scheme!r}, not {limiter!r}")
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
    fac = effective_refinement(resolution_m, refinement, scheme)
    if isinstance(fac, bool) or not isinstance(fac, int | np.integer) or fac < 1:
        raise ValueError(f"refinement must be a positive integer, got {refinement!r}")
    fac = int(fac)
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

    cell_m = resolution_m / fac  # internal (solver) cell
    fine = Grid(grid.nx * fac, grid.ny * fac, cell_m)
    if flow is not None:
        if scheme != "alternating":
            raise ValueError("a site's current needs the alternating scheme")
        return _solve_in_field(flow, grid, fine, fac, source_xy, rate_kg_s, depth_m,
                               diffusivity_m2_s, n_out, output_interval_s, limiter)
    nsub, hstep, vx, vy = _schedule(
        velocity_m_s, n_out, output_interval_s, diffusivity_m2_s, cell_m, scheme
    )
    iys, ixs, w = source_weights(fine, source_xy)
    cell_volume_m3 = cell_m * cell_m * depth_m
    src_conc_rate = rate_kg_s / cell_volume_m3  # kg/m³/s into a cell of weight 1
    tiny = _FLUSH * src_conc_rate * float(hstep.min()) if rate_kg_s > 0 else 0.0

    frames = np.empty((n_out + 1, grid.ny, grid.nx), dtype=np.float32)
    frames[0] = 0.0
    out_conc = np.zeros(n_out + 1)
    mass_conc = np.zeros(n_out + 1)
    corr = 0.0 if limiter == "upwind" else 1.0
    attrs: dict = {"solver": "fv", "scheme": scheme, "limiter": limiter, "refinement": fac}
    if scheme == "alternating":
        c = np.zeros((fine.ny + 2 * NG, fine.nx + 2 * NG))
        gx = np.empty(fine.nx + 1)
        g3 = np.empty((3, fine.nx))
        ndiff = np.ceil(diffusivity_m2_s * hstep / (cell_m * cell_m) / _DMAX - 1e-12)
        ndiff = np.maximum(ndiff, 1 if diffusivity_m2_s > 0 else 0).astype(np.int64)
        args = (c, frames, out_conc, mass_conc, nsub, hstep, ndiff, vx, vy, float(cell_m),
                float(diffusivity_m2_s), LIM_CODE[limiter], corr, iys + NG, ixs + NG, w,
                src_conc_rate, tiny, fac, gx, g3, np.empty(grid.nx))
        step, outflow = 0, 0.0
        progress = _PROGRESS.get()
        with held_interrupts() as interrupts:  # the first chunk may compile (docs: interrupts)
            for m0 in range(0, n_out, SOLVE_CHUNK_FRAMES):  # a Ctrl-C lands between chunks
                m1 = min(m0 + SOLVE_CHUNK_FRAMES, n_out)
                step, outflow = march(*args, m0, m1, step, outflow)
                interrupts.check()
                if progress is not None:
                    progress(m1 / n_out)
        attrs["diffusion_passes_per_step"] = int(ndiff.max())
    else:  # the frozen legacy scheme allocates its own work arrays
        march_strang(frames, out_conc, mass_conc, nsub, hstep, vx, vy, float(cell_m),
                     float(diffusivity_m2_s), corr, iys, ixs, w, src_conc_rate, tiny, fac)
    t = np.arange(n_out + 1) * float(output_interval_s)
    budget = MassBudget(
        released_kg=rate_kg_s * t,
        in_domain_kg=mass_conc * cell_volume_m3,
        outflow_kg=out_conc * cell_volume_m3,
    )
    attrs["substeps_per_output"] = int(nsub.max())
    attrs["max_step_s"] = float(hstep.max())
    field = PlumeField(concentration=frames, t=t, x=grid.x, y=grid.y, attrs=attrs)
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
    limiter: str | None = None,
    scheme: str = "alternating",
    refinement: int | None = None,
    flow: FlowField | None = None,
) -> PlumeField:
    """Concentration (kg/m³) of a point source switched on at t = 0, frames every interval.

    ``velocity_m_s`` is a uniform flow (where the water goes to), constant or a function of
    time t (s). Frame 0 is the zero field at t = 0; x, y are the workspace's cell centres at
    ``resolution_m``, and each value is the mean over its cell.

    ``scheme``: "alternating" (default) or "strang" (the original combined-step scheme).
    ``limiter``: "superbee" (default for alternating), "mc", "van_leer" or "upwind"; strang
    takes "van_leer" (its default) or "upwind". ``refinement``: internal cells per output
    cell each way (default ``default_refinement(resolution_m)`` for alternating, 1 for strang,
    which then reproduces the original solver exactly).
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
        scheme=scheme,
        refinement=refinement,
        flow=flow,
    )
    return field


def water_source_weights(grid: Grid, source_xy: tuple[float, float], land: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``source_weights`` without the land cells among the four (the rest renormalised, so the
    whole release goes into the water); ValueError when all four are land."""
    iys, ixs, w = source_weights(grid, source_xy)
    keep = ~land[iys, ixs]
    if not keep.any():
        raise ValueError(f"the source at {list(source_xy)} has only land cells around it on "
                         f"the {grid.cell_m:g} m solver grid")
    return iys[keep], ixs[keep], w[keep] / w[keep].sum()


def _faces_at(flow: FlowField, fine: Grid, t_s: float) -> tuple[np.ndarray, np.ndarray]:
    ux, uy = flow.face_velocities_m_s(fine, t_s)
    if not (np.all(np.isfinite(ux)) and np.all(np.isfinite(uy))):
        raise ValueError(f"the current is not finite at t = {t_s:g} s")
    return ux, uy


def _max_speed(faces: tuple[np.ndarray, np.ndarray]) -> float:
    return max(float(np.max(np.abs(faces[0]))), float(np.max(np.abs(faces[1]))))


def _interval_faces(flow: FlowField, fine: Grid, t0: float, interval_s: float
                    ) -> list[tuple[np.ndarray, np.ndarray]]:
    """Face velocities at the midpoints of the fewest equal substeps of an output interval
    with every face's |C| ≤ 1 at each of them (their count is the substep count)."""
    def steps_for(speed: float) -> int:
        return max(1, math.ceil(speed * interval_s / fine.cell_m / _CMAX))

    n = steps_for(max(_max_speed(_faces_at(flow, fine, t0 + interval_s * f)) for f in (0, 1)))
    while True:  # the midpoint fields actually used must satisfy the rule
        mids = [_faces_at(flow, fine, t0 + (k + 0.5) * interval_s / n) for k in range(n)]
        need = steps_for(max(_max_speed(f) for f in mids))
        if need <= n:
            return mids
        n = need


def divergence_rel(flow: FlowField, fine: Grid, land: np.ndarray) -> float:
    """Largest |net face outflow| of a water cell over the largest face flow, at t = 0: 0 for a
    divergence-free field, about 1 where the flow runs into a wall (docs/site.md)."""
    ux, uy = flow.face_velocities_m_s(fine, 0.0)
    top = max(float(np.max(np.abs(ux))), float(np.max(np.abs(uy))))
    if top <= 0.0:
        return 0.0
    net = (ux[:, 1:] - ux[:, :-1]) + (uy[1:] - uy[:-1])
    return float(np.max(np.abs(net[~land]), initial=0.0) / top)


def _solve_in_field(flow: FlowField, grid: Grid, fine: Grid, fac: int,
                    source_xy: tuple[float, float], rate_kg_s: float, depth_m: float,
                    diffusivity_m2_s: float, n_out: int, interval_s: float, limiter: str
                    ) -> tuple[PlumeField, MassBudget]:
    """The alternating scheme with per-face velocities and land faces closed
    (``solver_field_kernels``); the same step rules, source and frames as the uniform path."""
    k = solver_field_kernels
    cell_m = fine.cell_m
    land = flow.land.mask(fine)
    ox, oy = (np.ascontiguousarray(a, dtype=float) for a in flow.open_faces(fine))
    iys, ixs, w = water_source_weights(fine, source_xy, land)
    cell_volume_m3 = cell_m * cell_m * depth_m
    src_conc_rate = rate_kg_s / cell_volume_m3
    corr = 0.0 if limiter == "upwind" else 1.0
    lim = LIM_CODE[limiter]
    frames = np.empty((n_out + 1, grid.ny, grid.nx), dtype=np.float32)
    frames[0] = 0.0
    out_conc = np.zeros(n_out + 1)
    mass_conc = np.zeros(n_out + 1)
    c = np.zeros((fine.ny + 2 * NG, fine.nx + 2 * NG))
    gx = np.empty(fine.nx + 1)
    gy = np.empty((fine.ny + 1, fine.nx))
    rowbuf = np.empty(grid.nx)
    frame = np.empty((grid.ny, grid.nx))
    steady_c: tuple[np.ndarray, np.ndarray] | None = None
    if flow.steady:
        faces = _faces_at(flow, fine, 0.0)
        steady_n = max(1, math.ceil(_max_speed(faces) * interval_s / cell_m / _CMAX))
        h = interval_s / steady_n
        steady_c = (faces[0][None] * (h / cell_m), faces[1][None] * (h / cell_m))
    step, outflow = 0, 0.0
    max_n, max_nd, max_h = 0, 0, 0.0
    progress = _PROGRESS.get()
    with held_interrupts() as interrupts:
        for m in range(n_out):
            t0 = m * interval_s
            if steady_c is not None:
                n = steady_n
                cxs, cys = steady_c
                which = np.zeros(n, dtype=np.int64)
            else:
                mids = _interval_faces(flow, fine, t0, interval_s)
                n = len(mids)
                scale = interval_s / n / cell_m
                cxs = np.stack([f[0] for f in mids]) * scale
                cys = np.stack([f[1] for f in mids]) * scale
                which = np.arange(n, dtype=np.int64)
            h = interval_s / n
            nd = math.ceil(diffusivity_m2_s * h / (cell_m * cell_m) / _DMAX - 1e-12)
            nd = max(nd, 1 if diffusivity_m2_s > 0 else 0)
            dnum = diffusivity_m2_s * h / (cell_m * cell_m) / nd if nd > 0 else 0.0
            tiny = _FLUSH * src_conc_rate * h if rate_kg_s > 0 else 0.0
            step, out_m, total = k.march_interval(
                c, frame, n, h, nd, cxs, cys, which, ox, oy, dnum, lim, corr, iys + NG,
                ixs + NG, w, src_conc_rate, tiny, fac, gx, gy, rowbuf, step)
            outflow += out_m
            frames[m + 1] = frame
            out_conc[m + 1] = outflow
            mass_conc[m + 1] = total
            max_n, max_nd = max(max_n, n), max(max_nd, nd)
            max_h = max(max_h, h)
            interrupts.check()
            if progress is not None:
                progress((m + 1) / n_out)
    t = np.arange(n_out + 1) * float(interval_s)
    budget = MassBudget(released_kg=rate_kg_s * t, in_domain_kg=mass_conc * cell_volume_m3,
                        outflow_kg=out_conc * cell_volume_m3)
    attrs: dict = {"solver": "fv", "scheme": "alternating", "limiter": limiter,
                   "refinement": fac, "flow": "field", "land_cells": int(land.sum()),
                   "divergence_rel": divergence_rel(flow, fine, land),
                   "diffusion_passes_per_step": int(max_nd), "substeps_per_output": int(max_n),
                   "max_step_s": float(max_h)}
    field = PlumeField(concentration=frames, t=t, x=grid.x, y=grid.y, attrs=attrs)
    return field, budget
