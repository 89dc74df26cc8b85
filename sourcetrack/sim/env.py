"""The survey environment: the simulator side of a trial, behind a gymnasium-like interface.

``SurveyEnv`` owns everything physical: the concentration field, the plume clock (the boat is
launched on a plume ``vehicle.launch_plume_age`` old and drifts while its firmware arms), the
vehicle and the sonde. ``reset(seed)`` returns the first observation; ``step(waypoint)`` commands
a new waypoint (or None: keep the last), advances one decision interval and returns the next.
Probes are taken every ``sonde.interval`` at the boat's position at their own time; the
observation carries the newest (repeated, ``new_probe`` False, when none arrived since).
A sonde with a lag or path averaging is also given the boat's positions at the vehicle's
sub-steps since its previous probe (the vehicle model's ``trace``), so it integrates the
concentration along the path the boat really took.

On a site (``workspace.land``, or a ``flow`` other than one constant ``velocity``) the boat
drifts in the local current at its position and plume time and never enters land (the land
exact test of the site's land, consulted only near the shore of a raster a quarter of a tracker
cell fine), and each observation
carries the current at the probe's position and time, as a boat's current meter would.

It never sees a tracker, and a tracker never sees it: they meet in ``sourcetrack.trial``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sourcetrack.config import Scenario
from sourcetrack.observation import Observation
from sourcetrack.sim.backends import ConcentrationField
from sourcetrack.sim.sonde import SondeReader
from sourcetrack.sim.vehicle import Surroundings, VehicleModel, make_vehicle


@dataclass(frozen=True)
class LaunchInfo:
    """How this episode began (for the trial log)."""

    arming_s: float
    plume_t0_s: float  # plume age when tracking started


class SurveyEnv:
    def __init__(self, scenario: Scenario, field: ConcentrationField, step_s: float) -> None:
        self.scenario = scenario
        self.field = field
        self.step_s = float(step_s)
        self.probe_interval_s = scenario.sonde.interval
        self.acceptance_radius_m = scenario.guidance.acceptance_radius
        self.site = SiteSampler.for_scenario(scenario)
        if self.site is None:
            self.flow_velocity = (float(scenario.flow.velocity[0]),
                                  float(scenario.flow.velocity[1]))
        else:
            self.flow_velocity = self.site.flow_at(scenario.vehicle.launch_plume_age,
                                                   *scenario.start(1))
        self.vehicle: VehicleModel | None = None
        self.launch: LaunchInfo | None = None

    def reset(self, seed: int, start_xy: tuple[float, float]) -> Observation:
        """Place the boat at ``start_xy``, let it drift while arming, take the first probe."""
        sc = self.scenario
        vehicle_rng, sonde_rng = (np.random.default_rng(s)
                                  for s in np.random.SeedSequence(seed).spawn(2))
        surroundings = None
        if self.site is not None:
            surroundings = Surroundings(flow_at=self.site.flow_at if self.site.varies else None,
                                        is_land=(self.site.is_land if self.site.land is not None
                                                 else None),
                                        t0_s=sc.vehicle.launch_plume_age)
        self.vehicle = make_vehicle(sc.vehicle, self.flow_velocity, sc.workspace.half,
                                    vehicle_rng, surroundings)
        self.vehicle.place(*start_xy)
        self.sonde = SondeReader(sc.sonde, self.field, sonde_rng)
        lo, hi = sc.vehicle.arming_delay
        arming_s = float(vehicle_rng.uniform(lo, hi)) if hi > lo else lo
        self.vehicle.drift(arming_s, sc.vehicle.arming_drift_fraction)
        self.launch = LaunchInfo(arming_s, sc.vehicle.launch_plume_age + arming_s)
        self._steps = 0
        self._probes = 0
        self._vehicle_t = 0.0
        self._waypoint: tuple[float, float] | None = None
        # (plume time, x, y) at the vehicle's sub-steps since the last probe, when the
        # sonde reads along the path; None otherwise (then nothing is recorded).
        self._path: list[tuple[float, float, float]] | None = (
            [] if self.sonde.needs_path else None)
        return self._observe(0.0)

    def step(self, waypoint: tuple[float, float] | None) -> Observation:
        """Command ``waypoint`` (None: keep the last one) and run one decision interval."""
        assert self.vehicle is not None, "reset() first"
        if waypoint is not None:
            self._waypoint = waypoint
            self.vehicle.arrived = False
        self._steps += 1
        return self._observe(self._steps * self.step_s)

    def _advance_to(self, t_s: float) -> None:
        if t_s > self._vehicle_t:
            duration = t_s - self._vehicle_t
            if self._path is None:
                self.vehicle.advance(self._waypoint, duration, self.acceptance_radius_m)
            else:
                trace: list[tuple[float, float]] = []
                self.vehicle.advance(self._waypoint, duration, self.acceptance_radius_m, trace)
                trace = trace or [self.vehicle.position]  # a model that records no sub-steps
                # plume time of each sub-step (the reader's clock)
                t0 = self.launch.plume_t0_s + self._vehicle_t
                dt = duration / len(trace)
                self._path.extend((t0 + (k + 1) * dt, x, y) for k, (x, y) in enumerate(trace))
            self._vehicle_t = t_s

    def _read(self, probe_t: float, x: float, y: float) -> float:
        """The sonde's reading at this probe (with the path since the last one, if it needs it)."""
        t0 = self.launch.plume_t0_s
        if self._path is None:
            return self.sonde.read(t0 + probe_t, x, y)
        # The boat was just advanced to the probe (never past it): the last sub-step is the
        # probe's own position, which the reader samples itself.
        t_probe = t0 + probe_t
        path = [p for p in self._path if p[0] < t_probe - 1e-9]
        self._path.clear()
        return self.sonde.read(t_probe, x, y, path)

    def _observe(self, t_s: float) -> Observation:
        new = False
        while self._probes * self.probe_interval_s <= t_s + 1e-9:
            probe_t = self._probes * self.probe_interval_s
            self._advance_to(probe_t)
            x, y = self.vehicle.position
            flow = self.flow_velocity
            if self.site is not None and self.site.varies:
                flow = self.site.flow_at(self.launch.plume_t0_s + probe_t, x, y)
            self._probe = (probe_t, (x, y), self._read(probe_t, x, y), flow)
            self._probes += 1
            new = True
        self._advance_to(t_s)
        probe_t, xy, c, flow = self._probe
        return Observation(t_s=t_s, position_xy=xy, concentration=c, probe_t_s=probe_t,
                           new_probe=new, flow_velocity=flow, arrived=self.vehicle.arrived)


class SiteSampler:
    """A site's current and land as the boat meets them: scalar look-ups, fast enough for every
    vehicle sub-step. Land: a raster (``site.point_grid``) says "water" or "land" away from the
    shore; in the raster cells at the shore (a land cell with a water neighbour, or the reverse)
    the site's exact test (``Land.contains``: the polygons, or a current file's NaN nodes)
    decides."""

    def __init__(self, scenario: Scenario) -> None:
        from sourcetrack.site import load_site, point_grid

        site = load_site(scenario)
        self._flow = site.flow
        self.varies = not (site.flow.uniform and site.flow.steady)
        self._uniform = None if self.varies else site.flow.uniform_velocity_m_s(0.0)
        self._lookup = _PotentialLookup.for_site(site, scenario)
        self.grid = point_grid(scenario)
        self._land = site.land
        self.land = None
        if not site.land.empty:
            raster = np.asarray(site.land.mask(self.grid))
            grown = np.pad(raster, 1, mode="edge")
            any_land = np.zeros_like(raster)
            all_land = np.ones_like(raster)
            ny, nx = raster.shape
            for dy in range(3):
                for dx in range(3):
                    window = grown[dy:dy + ny, dx:dx + nx]
                    any_land |= window
                    all_land &= window
            # 0 water, 1 land, 2 shore (ask the exact test)
            self.land = np.where(all_land, 1, np.where(any_land, 2, 0)).astype(np.int8)

    @classmethod
    def for_scenario(cls, scenario: Scenario) -> SiteSampler | None:
        """None for open water with one constant current (the original model, bit for bit)."""
        if scenario.workspace.land is None and scenario.flow.kind == "uniform":
            return None
        return cls(scenario)

    def flow_at(self, t_s: float, x_m: float, y_m: float) -> tuple[float, float]:
        """The current (m/s) at plume time ``t_s`` and a point."""
        if self._uniform is not None:
            return (float(self._uniform[0]), float(self._uniform[1]))
        if self._lookup is not None:
            return self._lookup(t_s, x_m, y_m)
        u, v = self._flow.velocity_m_s(t_s, x_m, y_m)
        return (float(u), float(v))

    def is_land(self, x_m: float, y_m: float) -> bool:
        """On land (the raster's cell containing the point is land); outside the grid: no."""
        land = self.land
        if land is None:
            return False
        g = self.grid
        ix = int((x_m - g.x0) // g.cell_m)
        iy = int((y_m - g.y0) // g.cell_m)
        if not (0 <= iy < g.ny and 0 <= ix < g.nx):
            return False
        kind = land[iy, ix]
        if kind == 2:
            return bool(self._land.contains(x_m, y_m))
        return bool(kind)


class _PotentialLookup:
    """``PotentialFlow.velocity_m_s`` for one point, in plain floats: the same bilinear
    interpolation of the unit-far-field solutions and the same far field, operation for
    operation (so the same numbers; tests/sim/test_env_site.py), without numpy's per-call cost
    at every vehicle sub-step."""

    def __init__(self, flow, far) -> None:
        from sourcetrack.site.flow import PotentialFlow

        assert isinstance(flow, PotentialFlow)
        sol = flow.unit_solution(flow.point_grid)
        g = sol.grid
        self.x0, self.y0, self.cell = g.x0, g.y0, g.cell_m
        self.nx, self.ny = g.nx, g.ny
        self.fields = sol.centre_lists()  # u_x, v_x, u_y, v_y (read only)
        self.far = far

    @classmethod
    def for_site(cls, site, scenario: Scenario) -> _PotentialLookup | None:
        from sourcetrack.site.flow import PotentialFlow

        if not isinstance(site.flow, PotentialFlow):
            return None
        flow = scenario.flow
        if flow.tidal is not None:
            far = flow.tidal.velocity_at
        else:
            velocity = flow.velocity

            def far(t_s: float, v=velocity):
                return v
        return cls(site.flow, far)

    def __call__(self, t_s: float, x_m: float, y_m: float) -> tuple[float, float]:
        gx = (float(x_m) - self.x0) / self.cell - 0.5
        gy = (float(y_m) - self.y0) / self.cell - 0.5
        hi_x, hi_y = self.nx - 1.0, self.ny - 1.0
        gx = 0.0 if gx < 0.0 else (hi_x if gx > hi_x else gx)
        gy = 0.0 if gy < 0.0 else (hi_y if gy > hi_y else gy)
        ix = min(int(gx), self.nx - 2)
        iy = min(int(gy), self.ny - 2)
        wx, wy = gx - ix, gy - iy
        r0, r1 = iy, iy + 1
        out = []
        for a in self.fields:
            out.append((1 - wy) * ((1 - wx) * a[r0][ix] + wx * a[r0][ix + 1])
                       + wy * ((1 - wx) * a[r1][ix] + wx * a[r1][ix + 1]))
        u_x, v_x, u_y, v_y = out
        u, v = self.far(float(t_s))
        return (float(u * u_x + v * u_y), float(u * v_x + v * v_y))
