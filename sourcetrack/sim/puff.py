"""``plume.solver: puff``: an intermittent, meandering plume of Gaussian puffs, one per trial.

After Farrell, Murlis, Long, Li & Cardé (2002, Environ. Fluid Mech. 2:143–169), in physical
units and 2-D in a mixed layer of ``depth`` m (docs/puff.md):

- puffs leave the source every 1/``puff_rate`` s, each carrying ``source.rate``/``puff_rate`` kg
  (puff j at t_j = (j + ½)/puff_rate, the middle of the interval it stands for);
- each centre moves with the mean current, a meandering current and a random walk of
  diffusivity ``relative_diffusivity`` (relative dispersion: puffs part from each other);
- each puff is a 2-D Gaussian whose variance grows as σ² = σ0² + γ·age;
- c(t, x, y) = Σ m / (2π σ² depth) · exp(−|x − X|² / (2σ²)), summed on demand where asked.

The meandering current replaces Farrell's noise-driven wind grid with an equivalent that needs
no grid and no boundaries: a sum of ``meander_modes`` random Fourier modes, each a plane wave of
a stream function (so the current is divergence-free and cannot pile puffs up), wave vectors
drawn from N(0, I/ℓ²) with equal velocity variance per mode (so the velocity correlation is
exp(−r²/2ℓ²), ℓ = ``meander_length``), amplitudes Ornstein–Uhlenbeck in time (correlation
time ``meander_time``), the pattern carried by the mean current (frozen turbulence, as
Farrell's field is advected by the mean wind). Its rms speed per component is
``meander_speed``. A puff is gone (its mass "left") from the first step at which its centre
is outside the workspace.

Centres are integrated on steps of ``time_step`` s (the random walk and the OU amplitudes
exactly, the advection by Euler) from plume age 0 to ``duration`` and stored; a sample
interpolates the centres linearly in time, so the field is continuous in t, and past
``duration`` the last state holds (like the frames of a stored plume).
"""

from __future__ import annotations

import math
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from numba import njit
from pydantic import Field

from sourcetrack.config import (
    FieldError,
    NonNegFloat,
    NotBool,
    PlumeSettings,
    PositiveFloat,
    Scenario,
    limit_text,
    over_limit,
)
from sourcetrack.sim.backends import _base_config, register_backend
from sourcetrack.sim.plume import PlumeField

#: Bump when a change of the model changes the realisations it produces.
PUFF_REVISION = 1
#: Most stored puff centres (puffs × steps; 16 bytes each for the centres, 8 more for the
#: random-walk noise while a realisation is built): about 120 MB at the limit.
MAX_PUFF_STATES = 5_000_000
MAX_MEANDER_MODES = 256
#: A puff is skipped where its Gaussian is below exp(−_CUTOFF/2) of its peak.
_CUTOFF = 50.0


class PuffPlume(PlumeSettings):
    """``plume:`` with ``solver: puff`` (docs/puff.md has the defaults' sources)."""

    solver: Literal["puff"] = "puff"
    depth: PositiveFloat = Field(1.0, description="m, mixed layer; concentration in kg/m³ "
                                 "(as the fv plume of the shipped scenarios, docs/calibration.md)")
    puff_rate: PositiveFloat = Field(
        1.0, description="puffs/s released; 1/s spaces puffs 1.7 m apart at the scenarios' "
        "1.73 m/s, under 2.5 σ0, so the plume is smooth along its axis to 7 % at the source "
        "and better downstream (docs/puff.md)")
    initial_radius: PositiveFloat = Field(
        0.72, description="m, σ0 of a new puff: 2.5 m/√12, the spread of a uniform source over "
        "the fv solver's 2.5 m source cell")
    growth_rate: NonNegFloat = Field(
        0.1, description="m²/s, γ in σ² = σ0² + γ·age (= 2 × the diffusivity of the eddies "
        "smaller than a puff); rule: γ/2 is 10 % of the fv plume's 0.5 m²/s (docs/puff.md)")
    relative_diffusivity: NonNegFloat = Field(
        0.05, description="m²/s, of each puff centre's random walk (relative dispersion); "
        "rule: 10 % of the fv plume's 0.5 m²/s (docs/puff.md)")
    meander_speed: NonNegFloat = Field(
        0.18, description="m/s, rms per component of the meandering current (0: none); "
        "measured: the ensemble mean then has the fv plume's crosswind spread 50 and 150 m "
        "downstream (bench/calibrate_puff.py, docs/puff.md)")
    meander_length: PositiveFloat = Field(
        25.0, description="m, ℓ of the meander's spatial correlation exp(−r²/2ℓ²); at least "
        "workspace.cell; assumed (5 tracker cells: eddies the tracker grid resolves), "
        "docs/puff.md")
    meander_time: PositiveFloat = Field(
        20.0, description="s, correlation time of the meander's amplitudes (Ornstein–Uhlenbeck); "
        "assumed (about the time the current takes to cross 1.4 ℓ), docs/puff.md")
    meander_modes: Annotated[int, NotBool, Field(ge=1, le=MAX_MEANDER_MODES)] = Field(
        16, description="random Fourier modes of the meander (more: closer to Gaussian)")
    time_step: PositiveFloat = Field(
        1.0, description="s, step of the puff centres (stored, interpolated between)")

    def check(self, scenario: Scenario, trusted: bool) -> None:
        super().check(scenario, trusted)
        workspace = scenario.workspace
        if self.meander_length < workspace.cell:
            raise FieldError("plume.meander_length", f"is {self.meander_length:g} m, below "
                             f"workspace.cell ({workspace.cell:g} m): the tracker could not "
                             "see the meander")
        if self.time_step > self.duration:
            raise FieldError("plume.time_step", "is longer than plume.duration")
        if self.time_step > 0.5 * self.meander_time:
            raise FieldError("plume.time_step", "must be at most half plume.meander_time")
        puffs, steps = n_puffs(self), n_steps(self)
        if over_limit(puffs * steps, MAX_PUFF_STATES):
            raise FieldError("plume.puff_rate", f"with plume.duration and plume.time_step "
                             f"stores {puffs:,} puffs × {steps:,} steps "
                             f"({limit_text(f'{MAX_PUFF_STATES:,}')}): release fewer puffs or "
                             "take longer steps")


def n_puffs(p: PuffPlume) -> int:
    """Puffs released at t_j = (j + ½)/rate ≤ duration."""
    return max(math.floor(p.duration * p.puff_rate + 0.5 + 1e-9), 1)


def n_steps(p: PuffPlume) -> int:
    """Stored steps: 0 .. n − 1 at k·time_step, the last one past ``duration``."""
    return math.floor(p.duration / p.time_step + 1e-9) + 2


@njit(cache=True, error_model="numpy")
def ou_amplitudes(amps: np.ndarray, kicks: np.ndarray, rho: float) -> None:
    """amps[:, k] = rho·amps[:, k − 1] + kicks[:, k − 1] for k ≥ 1: the meander modes'
    Ornstein–Uhlenbeck amplitudes, step by step (compiled: a numpy row per step took 2.8 ms
    of a 26 ms realisation; the same operations, so the same bits)."""
    for c in range(amps.shape[0]):
        for k in range(1, amps.shape[1]):
            for m in range(amps.shape[2]):
                amps[c, k, m] = rho * amps[c, k - 1, m] + kicks[c, k - 1, m]


@njit(cache=True, error_model="numpy")
def _integrate(pos, exit_step, release_t, n_released, src_x, src_y, vel_x, vel_y, dt,
               half_x, half_y, kx, ky, phase, dir_x, dir_y, amp_a, amp_b, mode_speed,
               walk_scale, noise):  # pragma: no cover - compiled
    """Step every released, present puff from t_k to t_{k+1} (those released within the step
    from their release time); a centre that leaves the workspace freezes there."""
    n_st = pos.shape[0]
    n_modes = kx.shape[0]
    off = 0
    for k in range(n_st - 1):
        t_k = k * dt
        shift_x = vel_x * t_k
        shift_y = vel_y * t_k
        for j in range(n_released[k]):
            if exit_step[j] <= k:
                pos[k + 1, j, 0] = pos[k, j, 0]
                pos[k + 1, j, 1] = pos[k, j, 1]
                continue
            if release_t[j] > t_k:
                h = (k + 1) * dt - release_t[j]
                x0 = src_x
                y0 = src_y
            else:
                h = dt
                x0 = pos[k, j, 0]
                y0 = pos[k, j, 1]
            ux = vel_x
            uy = vel_y
            for m in range(n_modes):
                th = kx[m] * (x0 - shift_x) + ky[m] * (y0 - shift_y) + phase[m]
                s = mode_speed * (amp_b[k, m] * math.cos(th) - amp_a[k, m] * math.sin(th))
                ux += s * dir_x[m]
                uy += s * dir_y[m]
            w = walk_scale * math.sqrt(h)
            x1 = x0 + ux * h + w * noise[off + j, 0]
            y1 = y0 + uy * h + w * noise[off + j, 1]
            pos[k + 1, j, 0] = x1
            pos[k + 1, j, 1] = y1
            if x1 < -half_x or x1 > half_x or y1 < -half_y or y1 > half_y:
                exit_step[j] = k + 1
        off += n_released[k]


@njit(cache=True, error_model="numpy")
def _step_in_site(k, pos, exit_step, release_t, n_rel, src_x, src_y, mean_u, mean_v, shift_x,
                  shift_y, dt, half_x, half_y, kx, ky, phase, dir_x, dir_y, amp_a, amp_b,
                  mode_speed, walk_scale, noise, off, land, x0g, y0g, cell
                  ):  # pragma: no cover - compiled
    """One step of ``_integrate`` in a site's current: puff j moves with the mean current
    ``mean_u[j], mean_v[j]`` at its centre (evaluated by the caller), and a move that ends on
    land (a True cell of ``land``, a grid of ``cell`` m from (x0g, y0g)) is reflected."""
    n_modes = kx.shape[0]
    for j in range(n_rel):
        if exit_step[j] <= k:
            pos[k + 1, j, 0] = pos[k, j, 0]
            pos[k + 1, j, 1] = pos[k, j, 1]
            continue
        t_k = k * dt
        if release_t[j] > t_k:
            h = (k + 1) * dt - release_t[j]
            x0 = src_x
            y0 = src_y
        else:
            h = dt
            x0 = pos[k, j, 0]
            y0 = pos[k, j, 1]
        ux = mean_u[j]
        uy = mean_v[j]
        for m in range(n_modes):
            th = kx[m] * (x0 - shift_x) + ky[m] * (y0 - shift_y) + phase[m]
            s = mode_speed * (amp_b[k, m] * math.cos(th) - amp_a[k, m] * math.sin(th))
            ux += s * dir_x[m]
            uy += s * dir_y[m]
        w = walk_scale * math.sqrt(h)
        x1 = x0 + ux * h + w * noise[off + j, 0]
        y1 = y0 + uy * h + w * noise[off + j, 1]
        if _on_land(x1, y1, land, x0g, y0g, cell):
            x1, y1 = _reflect(x0, y0, x1, y1, land, x0g, y0g, cell)
        pos[k + 1, j, 0] = x1
        pos[k + 1, j, 1] = y1
        if x1 < -half_x or x1 > half_x or y1 < -half_y or y1 > half_y:
            exit_step[j] = k + 1


@njit(cache=True, error_model="numpy", inline="always")
def _on_land(x, y, land, x0g, y0g, cell):  # pragma: no cover - compiled
    ix = int(math.floor((x - x0g) / cell))
    iy = int(math.floor((y - y0g) / cell))
    if ix < 0 or iy < 0 or iy >= land.shape[0] or ix >= land.shape[1]:
        return False  # outside the workspace: the puff leaves
    return land[iy, ix]


@njit(cache=True, error_model="numpy")
def _reflect(x0, y0, x1, y1, land, x0g, y0g, cell):  # pragma: no cover - compiled
    """A move (x0, y0) -> (x1, y1) ending on land, reflected: mirror the x part of the move
    (a coast across x), else the y part, else both; if every mirror is land too, stay."""
    dx = x1 - x0
    dy = y1 - y0
    if not _on_land(x0 - dx, y1, land, x0g, y0g, cell):
        return x0 - dx, y1
    if not _on_land(x1, y0 - dy, land, x0g, y0g, cell):
        return x1, y0 - dy
    if not _on_land(x0 - dx, y0 - dy, land, x0g, y0g, cell):
        return x0 - dx, y0 - dy
    return x0, y0


@njit(cache=True, error_model="numpy", inline="always")
def _centre(j, k, t, pos, release_t, dt, src_x, src_y):  # pragma: no cover - compiled
    """Centre of puff j at time t in step k (linear between stored steps; from the source for
    a puff released within the step)."""
    t_k = k * dt
    if release_t[j] > t_k:
        h = (k + 1) * dt - release_t[j]
        w = (t - release_t[j]) / h
        x0 = src_x
        y0 = src_y
    else:
        w = (t - t_k) / dt
        x0 = pos[k, j, 0]
        y0 = pos[k, j, 1]
    return x0 + w * (pos[k + 1, j, 0] - x0), y0 + w * (pos[k + 1, j, 1] - y0)


@njit(cache=True, error_model="numpy")
def _sample(t, x, y, pos, exit_step, release_t, first, n_live, k, dt, src_x, src_y, s0sq,
            gamma):  # pragma: no cover - compiled
    """Σ exp(−d²/2σ²)/σ² over the present puffs (the caller multiplies by m/(2π depth))."""
    total = 0.0
    for j in range(first, n_live):
        if exit_step[j] <= k:
            continue
        cx, cy = _centre(j, k, t, pos, release_t, dt, src_x, src_y)
        s2 = s0sq + gamma * (t - release_t[j])
        d2 = (x - cx) * (x - cx) + (y - cy) * (y - cy)
        if d2 < _CUTOFF * s2:
            total += math.exp(-0.5 * d2 / s2) / s2
    return total


@njit(cache=True, error_model="numpy")
def _frame(t, xs, ys, pos, exit_step, release_t, first, n_live, k, dt, src_x, src_y, s0sq,
           gamma, out):  # pragma: no cover - compiled
    """``out[iy, ix]`` += each present puff's Gaussian at the grid points within its cutoff."""
    nx = xs.shape[0]
    ny = ys.shape[0]
    x0 = xs[0]
    y0 = ys[0]
    ddx = xs[1] - xs[0] if nx > 1 else 1.0
    ddy = ys[1] - ys[0] if ny > 1 else 1.0
    for j in range(first, n_live):
        if exit_step[j] <= k:
            continue
        cx, cy = _centre(j, k, t, pos, release_t, dt, src_x, src_y)
        s2 = s0sq + gamma * (t - release_t[j])
        reach = math.sqrt(_CUTOFF * s2)
        i0 = max(int(math.floor((cx - reach - x0) / ddx)), 0)
        i1 = min(int(math.ceil((cx + reach - x0) / ddx)), nx - 1)
        j0 = max(int(math.floor((cy - reach - y0) / ddy)), 0)
        j1 = min(int(math.ceil((cy + reach - y0) / ddy)), ny - 1)
        for iy in range(j0, j1 + 1):
            dy = ys[iy] - cy
            for ix in range(i0, i1 + 1):
                dx = xs[ix] - cx
                d2 = dx * dx + dy * dy
                if d2 < _CUTOFF * s2:
                    out[iy, ix] += math.exp(-0.5 * d2 / s2) / s2


class PuffField:
    """One realisation of the puff plume: stored centres, concentration on demand.

    ``sample`` is what the sonde calls (a point value; ``mode`` is accepted for the field
    protocol and ignored: the field is continuous); ``frame`` evaluates a grid for pictures.
    ``x``, ``y`` are the tracker grid's cell centres and ``t`` the output frame times, so
    ``to_plume_field`` gives the usual frames.
    """

    def __init__(self, *, pos: np.ndarray, exit_step: np.ndarray, release_t: np.ndarray,
                 dt: float, source_xy: tuple[float, float], puff_mass_kg: float,
                 depth_m: float, initial_radius_m: float, growth_rate_m2_s: float,
                 puff_rate_per_s: float, x: np.ndarray, y: np.ndarray, t: np.ndarray,
                 attrs: dict[str, Any] | None = None) -> None:
        self.pos = pos
        self.exit_step = exit_step
        self.release_t = release_t
        self.dt = float(dt)
        self.source_xy = (float(source_xy[0]), float(source_xy[1]))
        self.puff_mass_kg = float(puff_mass_kg)
        self.depth_m = float(depth_m)
        self.s0sq = float(initial_radius_m) ** 2
        self.gamma = float(growth_rate_m2_s)
        self.puff_rate = float(puff_rate_per_s)
        self.x, self.y, self.t = x, y, t
        self.attrs = dict(attrs or {})
        self._scale = self.puff_mass_kg / (2.0 * math.pi * self.depth_m)
        self._t_end = (pos.shape[0] - 2) * self.dt  # plume.duration rounded down to a step
        # first puff present in step k: puffs leave roughly oldest first, so a sample skips
        # the many gone before it (the smallest j with exit_step[j] > k)
        steps = np.arange(pos.shape[0])
        self._first = np.searchsorted(np.maximum.accumulate(exit_step), steps, side="right")

    def _clock(self, time_s: float) -> tuple[float, int, int]:
        """(time clamped to [0, end], its step, puffs released by then)."""
        t = min(max(float(time_s), 0.0), self._t_end)
        k = min(math.floor(t / self.dt + 1e-12), self.pos.shape[0] - 2)
        n = min(math.floor(t * self.puff_rate + 0.5 + 1e-9), len(self.release_t))
        return t, k, n

    def _first_present(self, k: int, n: int) -> int:
        return min(int(self._first[k]), n)

    def sample(self, time_s: float, x_m: float, y_m: float, mode: str = "nearest") -> float:
        """Concentration (kg/m³) at a point; both sonde modes read the point value."""
        if mode != "nearest" and mode != "bilinear":
            raise ValueError(f"unknown sampling mode {mode!r}")
        t, k, n = self._clock(time_s)
        if n == 0:
            return 0.0
        sx, sy = self.source_xy
        return self._scale * _sample(t, float(x_m), float(y_m), self.pos, self.exit_step,
                                     self.release_t, self._first_present(k, n), n, k, self.dt,
                                     sx, sy, self.s0sq, self.gamma)

    def frame(self, time_s: float, x: np.ndarray | None = None,
              y: np.ndarray | None = None) -> np.ndarray:
        """Concentration (kg/m³) on the grid of centres ``x``, ``y`` (default: the field's)."""
        xs = np.ascontiguousarray(self.x if x is None else x, dtype=float)
        ys = np.ascontiguousarray(self.y if y is None else y, dtype=float)
        out = np.zeros((len(ys), len(xs)))
        t, k, n = self._clock(time_s)
        if n:
            sx, sy = self.source_xy
            _frame(t, xs, ys, self.pos, self.exit_step, self.release_t,
                   self._first_present(k, n), n, k, self.dt, sx, sy, self.s0sq, self.gamma, out)
        return out * self._scale

    def to_plume_field(self, times: np.ndarray | None = None) -> PlumeField:
        """Frames of this realisation at ``times`` (default ``t``) in the stored-plume form."""
        times = self.t if times is None else np.asarray(times, dtype=float)
        c = np.stack([self.frame(float(s)) for s in times]).astype(np.float32)
        return PlumeField(c, np.asarray(times, dtype=float), self.x, self.y, dict(self.attrs))

    # --- bookkeeping (mass budget, pictures, tests) ----------------------------------------
    def centres(self, time_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Centres of the puffs released by ``time_s`` (n, 2) and whether each is present."""
        t, k, n = self._clock(time_s)
        sx, sy = self.source_xy
        xy = np.array([_centre(j, k, t, self.pos, self.release_t, self.dt, sx, sy)
                       for j in range(n)], dtype=float).reshape(n, 2)
        return xy, self.exit_step[:n] > k

    def released_mass(self, time_s: float) -> float:
        return self._clock(time_s)[2] * self.puff_mass_kg

    def mass_in_domain(self, time_s: float) -> float:
        _, k, n = self._clock(time_s)
        return int(np.count_nonzero(self.exit_step[:n] > k)) * self.puff_mass_kg

    def live_puffs(self, time_s: float) -> int:
        _, k, n = self._clock(time_s)
        return int(np.count_nonzero(self.exit_step[:n] > k))


def realise_puffs(scenario: Scenario, rng: np.random.Generator) -> PuffField:
    """One realisation of ``scenario``'s puff plume, every random number drawn from ``rng``."""
    p = scenario.plume
    assert isinstance(p, PuffPlume)
    n_p, n_st = n_puffs(p), n_steps(p)
    dt = p.time_step
    release_t = (np.arange(n_p) + 0.5) / p.puff_rate
    # puffs released before the end of each step (they move in it)
    n_released = np.minimum(
        np.searchsorted(release_t, (np.arange(n_st - 1) + 1) * dt, side="left"), n_p
    ).astype(np.int64)
    m = p.meander_modes
    kvec = rng.standard_normal((m, 2)) / p.meander_length
    kvec[np.hypot(kvec[:, 0], kvec[:, 1]) < 1e-12] = (1.0 / p.meander_length, 0.0)
    knorm = np.hypot(kvec[:, 0], kvec[:, 1])
    phase = rng.uniform(0.0, 2.0 * math.pi, m)
    rho = math.exp(-dt / p.meander_time)
    amps = np.empty((2, n_st, m))
    amps[:, 0] = rng.standard_normal((2, m))
    kicks = rng.standard_normal((2, n_st - 1, m)) * math.sqrt(1.0 - rho * rho)
    ou_amplitudes(amps, kicks, rho)
    noise = rng.standard_normal((int(n_released.sum()), 2), dtype=np.float32)
    pos = np.empty((n_st, n_p, 2), dtype=np.float64)
    pos[:] = scenario.source.position
    exit_step = np.full(n_p, n_st + 1, dtype=np.int64)
    hx, hy = scenario.workspace.half
    modes = (kvec[:, 0].copy(), kvec[:, 1].copy(), phase, kvec[:, 1] / knorm,
             -kvec[:, 0] / knorm, amps[0], amps[1], p.meander_speed * math.sqrt(2.0 / m),
             math.sqrt(2.0 * p.relative_diffusivity), noise)
    sx, sy = (float(v) for v in scenario.source.position)
    attrs: dict[str, Any] = {"solver": "puff"}
    if scenario.flow.is_uniform_constant and scenario.workspace.land is None:
        vx, vy = (float(v) for v in scenario.flow.velocity)
        _integrate(pos, exit_step, release_t, n_released, sx, sy, vx, vy, dt, hx, hy, *modes)
    else:
        _integrate_in_site(scenario, pos, exit_step, release_t, n_released, sx, sy, dt, modes)
        attrs["land"] = "reflecting"
    cell = scenario.workspace.cell
    xs = np.arange(-hx + cell / 2, hx, cell)
    ys = np.arange(-hy + cell / 2, hy, cell)
    frames_t = np.arange(math.floor(p.duration / p.output_interval + 1e-9) + 1) * p.output_interval
    return PuffField(pos=pos, exit_step=exit_step, release_t=release_t,
                     dt=dt, source_xy=scenario.source.position,
                     puff_mass_kg=scenario.source.rate / p.puff_rate, depth_m=p.depth,
                     initial_radius_m=p.initial_radius, growth_rate_m2_s=p.growth_rate,
                     puff_rate_per_s=p.puff_rate, x=xs, y=ys, t=frames_t,
                     attrs=attrs)


def _integrate_in_site(scenario: Scenario, pos: np.ndarray, exit_step: np.ndarray,
                       release_t: np.ndarray, n_released: np.ndarray, sx: float, sy: float,
                       dt: float, modes: tuple) -> None:
    """``_integrate`` in the site's current (``sourcetrack.site``): step by step, the mean
    current at each present puff's centre, moves onto land reflected (docs/site.md). The
    meander pattern is carried by the current at the source (integrated over time)."""
    from sourcetrack.site import load_site, point_grid

    site = load_site(scenario)
    grid = point_grid(scenario)
    land = np.ascontiguousarray(site.land.mask(grid))
    hx, hy = scenario.workspace.half
    shift_x = shift_y = 0.0
    off = 0
    for k in range(pos.shape[0] - 1):
        t_k = k * dt
        n_rel = int(n_released[k])
        start = np.where((release_t[:n_rel] > t_k)[:, None], (sx, sy), pos[k, :n_rel])
        mean_u, mean_v = site.flow.velocity_m_s(t_k, start[:, 0], start[:, 1])
        _step_in_site(k, pos, exit_step, release_t, n_rel, sx, sy,
                      np.ascontiguousarray(mean_u, dtype=float),
                      np.ascontiguousarray(mean_v, dtype=float), shift_x, shift_y, dt, hx, hy,
                      *modes, off, land, grid.x0, grid.y0, grid.cell_m)
        off += n_rel
        su, sv = site.flow.velocity_m_s(t_k, sx, sy)
        shift_x += float(su) * dt
        shift_y += float(sv) * dt


@register_backend
class PuffBackend:
    """The puff plume, realised per trial from the trial's seed stream (``backends.realise``)."""

    name: ClassVar[str] = "puff"
    stochastic: ClassVar[bool] = True
    #: a ``PuffField`` is the stored centres and constants: sampling never changes it
    reusable_realisation: ClassVar[bool] = True
    Settings: ClassVar[type[PlumeSettings]] = PuffPlume

    def key_config(self, scenario: Scenario) -> dict[str, Any]:
        cfg = _base_config(scenario)
        cfg["puff_revision"] = PUFF_REVISION
        return cfg

    def build(self, scenario: Scenario, rng: np.random.Generator | None) -> PuffField:
        if rng is None:
            raise ValueError("the puff plume is realised from a trial's random stream")
        return realise_puffs(scenario, rng)
