"""A BlueBoat-class survey USV under ArduPilot guided mode: a kinematic stand-in for Gazebo.

The boat steers towards its latest waypoint with a cruise speed, acceleration and turn-rate
limits, slows down on the approach (as ArduPilot's guided mode does) and holds station once
inside the acceptance radius. The water moves it too: a fraction of the surface flow plus a
small random (Ornstein–Uhlenbeck) wave motion. Guided mode compensates drift by steering for
the ground track, so the commanded water-relative velocity is the desired ground velocity minus
the estimated drift (the mean part; the random part is not known to the autopilot).

On a site with land or a current that varies (``Surroundings``), the drift is the local current
at the boat, sampled every sub-step, and the boat never enters land: a sub-step that would end
on land slides along the shore (keeps the move along the one axis that stays in water) or, if
neither does, stops where it is; either way the boat loses its forward speed, as it would
against a quay. A boat placed on land (never, after config validation) may leave it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from sourcetrack.config import VehicleSettings as VehicleConfig
from sourcetrack.errors import InputError
from sourcetrack.registry import Registry
from sourcetrack.sim.vehicle_kernels import advance_open_water, drift_open_water

_NO_NORMALS = np.empty(0)
_NO_NORMALS.flags.writeable = False  # as the blocks of normals are: one compiled type
#: wave-motion normals drawn ahead at a time (``BlueBoat._normals_array``): 64 intervals of
#: 10 sub-steps
NORMALS_BLOCK = 1280


@dataclass
class VehicleState:
    x_m: float
    y_m: float
    heading_rad: float
    speed_m_s: float  # water-relative forward speed


FlowAt = Callable[[float, float, float], tuple[float, float]]  # (t_s, x_m, y_m) -> (u, v) m/s
IsLand = Callable[[float, float], bool]  # (x_m, y_m) -> on land


@dataclass(frozen=True)
class Surroundings:
    """The physical site around the boat: the local current and the land (None: uniform flow,
    open water, the original model exactly)."""

    flow_at: FlowAt | None = None  # at plume time t_s; None: the constant ``flow_velocity``
    is_land: IsLand | None = None
    t0_s: float = 0.0  # plume time when the boat is placed


class VehicleModel(Protocol):
    """What the survey environment needs of a boat model; ``vehicle.model`` names one."""

    arrived: bool  # inside the acceptance radius of the commanded waypoint

    def place(self, x_m: float, y_m: float) -> None:
        """Put the boat at rest at a position (its heading is the model's choice)."""

    def drift(self, duration_s: float, fraction: float) -> None:
        """Unpowered: move with ``fraction`` of the flow (and the model's wave motion)."""

    def advance(self, waypoint: tuple[float, float] | None, duration_s: float,
                acceptance_radius_m: float,
                trace: list[tuple[float, float]] | None = None) -> None:
        """Drive towards ``waypoint`` (None: hold position) for ``duration_s``.

        ``trace``: when given, the position after each of the model's equal sub-steps is
        appended to it (the last is the final position); the motion is the same either way.
        The sonde uses it to read along the path between probes."""

    @property
    def position(self) -> tuple[float, float]: ...


_VEHICLES = Registry("vehicle model", "vehicle models", field="vehicle.model")
register_vehicle = _VEHICLES.register


def vehicle_models() -> list[str]:
    return _VEHICLES.names()


def make_vehicle(config: VehicleConfig, flow_velocity: tuple[float, float],
                 half_size_m: tuple[float, float], rng: np.random.Generator,
                 surroundings: Surroundings | None = None) -> VehicleModel:
    """The ``vehicle.model`` boat; ``surroundings`` (a site's current and land) is passed as
    the keyword ``surroundings`` only when there is one, so a model for open water only keeps
    working there."""
    cls = _VEHICLES.lookup(config.model)
    if surroundings is None:
        return cls(config, flow_velocity, half_size_m, rng)
    try:
        return cls(config, flow_velocity, half_size_m, rng, surroundings=surroundings)
    except TypeError as e:
        if "surroundings" not in str(e):
            raise
        raise InputError(f"{config.model!r} cannot move in a site with land or a varying "
                         "current (it takes no 'surroundings')", field="vehicle.model") from None


@register_vehicle
class BlueBoat:
    """Integrates the boat with a fixed step; ``advance`` runs one decision interval."""

    name = "blueboat"

    def __init__(
        self,
        config: VehicleConfig,
        flow_velocity: tuple[float, float],
        half_size_m: tuple[float, float],
        rng: np.random.Generator,
        surroundings: Surroundings | None = None,
    ) -> None:
        self.cfg = config
        self.flow = flow_velocity
        self.half = half_size_m
        self.rng = rng
        site = surroundings if surroundings is not None else Surroundings()
        self.flow_at = site.flow_at
        self.is_land = site.is_land
        self.t0_s = float(site.t0_s)
        self.t_s = 0.0  # since place()
        self.state = VehicleState(0.0, 0.0, 0.0, 0.0)
        self._noise = [0.0, 0.0]
        self.arrived = False
        self.groundings = 0  # sub-steps stopped or deflected by land
        self._settings: dict[float, np.ndarray] = {}  # compiled path's constants, by sub-step
        self._traces: dict[int, np.ndarray] = {}  # compiled path's sub-step positions, by count
        self._z_block = _NO_NORMALS  # wave-motion normals drawn ahead, from _z_pos on
        self._z_pos = 0

    def place(self, x_m: float, y_m: float) -> None:
        fx, fy = self.flow
        if self.flow_at is not None:
            fx, fy = self.flow_at(self.t0_s, x_m, y_m)
        heading = math.atan2(-fy, -fx)  # a moored boat faces the flow
        self.state = VehicleState(float(x_m), float(y_m), heading, 0.0)  # floats: one compiled type
        self._noise = [0.0, 0.0]
        self.arrived = False
        self.t_s = 0.0
        self.groundings = 0

    def local_flow(self, x_m: float, y_m: float) -> tuple[float, float]:
        """The current at the boat now (m/s)."""
        if self.flow_at is None:
            return self.flow
        return self.flow_at(self.t0_s + self.t_s, x_m, y_m)

    def _ashore(self, x0: float, y0: float, x1: float, y1: float) -> tuple[float, float, bool]:
        """Where a sub-step x0,y0 → x1,y1 ends with land in the way: the whole move, else the
        move along one axis (sliding along the shore), else none. Also whether land stopped it."""
        is_land = self.is_land
        if not is_land(x1, y1) or is_land(x0, y0):
            return x1, y1, False
        self.groundings += 1
        if not is_land(x1, y0):
            return x1, y0, True
        if not is_land(x0, y1):
            return x0, y1, True
        return x0, y0, True

    @property
    def position(self) -> tuple[float, float]:
        return (self.state.x_m, self.state.y_m)

    def _ou_coefficients(self, dt: float) -> tuple[float, float]:
        """(a, b) of the Ornstein–Uhlenbeck step n ← a·n + b·z, stationary std ``drift_noise``."""
        a = math.exp(-dt / self.cfg.drift_correlation_time)
        return a, self.cfg.drift_noise * math.sqrt(1.0 - a * a)

    def _normals_array(self, n_steps: int) -> np.ndarray | None:
        """All wave-motion draws of ``n_steps`` substeps at once (None without noise).

        One ``standard_normal(2n)`` call yields the same stream as n calls of
        ``standard_normal(2)`` on the same Generator, so results do not depend on batching:
        the draws come from a block of ``NORMALS_BLOCK`` or more drawn ahead (a Generator
        call costs ≈ 1 µs, about as much as the compiled sub-steps of an interval), the
        next 2n of the stream each time, as a read-only view. Only this method draws from
        ``rng``, so the stream is the same.
        """
        if self.cfg.drift_noise == 0.0:
            return None
        need = 2 * n_steps
        block, pos = self._z_block, self._z_pos
        if pos + need > len(block):
            block = np.concatenate((block[pos:], self.rng.standard_normal(
                max(NORMALS_BLOCK, need - (len(block) - pos)))))
            block.flags.writeable = False
            self._z_block, pos = block, 0
        self._z_pos = pos + need
        return block[pos:pos + need]

    def _normals(self, n_steps: int) -> list[float] | None:
        """``_normals_array`` as a list (the Python loops read it item by item)."""
        z = self._normals_array(n_steps)
        return None if z is None else z.tolist()

    def _clamp(self) -> None:
        hx, hy = self.half
        s = self.state
        s.x_m = min(max(s.x_m, -hx), hx)
        s.y_m = min(max(s.y_m, -hy), hy)

    def drift(self, duration_s: float, fraction: float) -> None:
        """Unpowered drift (while arming): ``fraction`` of the flow plus wave motion."""
        dt = self.cfg.time_step
        n = max(1, int(round(duration_s / dt)))
        dt = duration_s / n
        s = self.state
        if self.flow_at is None and self.is_land is None:  # the loop below, compiled
            z = self._normals_array(n)
            a, b = self._ou_coefficients(dt)
            noise = self._noise
            state = np.array((s.x_m, s.y_m, 0.0, 0.0, noise[0], noise[1]), dtype=np.float64)
            self.t_s = drift_open_water(
                state, fraction * self.flow[0], fraction * self.flow[1], self.half[0],
                self.half[1], n, dt, a, b, _NO_NORMALS if z is None else z, z is not None,
                self.t_s)
            s.x_m, s.y_m, _, _, noise_x, noise_y = state.tolist()
            if z is not None:
                self._noise = [noise_x, noise_y]
            return
        z = self._normals(n)
        a, b = self._ou_coefficients(dt)
        for k in range(n):
            nx, ny = 0.0, 0.0
            if z is not None:
                self._noise[0] = a * self._noise[0] + b * z[2 * k]
                self._noise[1] = a * self._noise[1] + b * z[2 * k + 1]
                nx, ny = self._noise
            fx, fy = self.local_flow(s.x_m, s.y_m)  # a site: open water returned above
            x0, y0 = s.x_m, s.y_m
            s.x_m += (fraction * fx + nx) * dt
            s.y_m += (fraction * fy + ny) * dt
            self._clamp()
            if self.is_land is not None:
                s.x_m, s.y_m, _ = self._ashore(x0, y0, s.x_m, s.y_m)
            self.t_s += dt

    def advance(
        self, waypoint: tuple[float, float] | None, duration_s: float, acceptance_radius_m: float,
        trace: list[tuple[float, float]] | None = None,
    ) -> None:
        """Drive towards ``waypoint`` for ``duration_s``; ``arrived`` is set inside its radius.

        ``trace``: append the position after each of the n = round(duration / time_step)
        equal sub-steps (the protocol's contract; the motion does not depend on it).

        Runs every sonde interval (10 substeps), so the loop works on local variables and
        spells Python's ``min``/``max`` as conditional expressions (same results, including
        which operand is returned on ties); the state is written back at the end.
        """
        cfg = self.cfg
        n = max(1, int(round(duration_s / cfg.time_step)))
        dt = duration_s / n
        if self.flow_at is None and self.is_land is None:
            self._advance_compiled(waypoint, n, dt, duration_s, acceptance_radius_m, trace)
            return
        s = self.state
        x, y, heading, speed = s.x_m, s.y_m, s.heading_rad, s.speed_m_s
        hx, hy = self.half
        neg_hx, neg_hy = -hx, -hy
        mean_x = cfg.drift_fraction * self.flow[0]
        mean_y = cfg.drift_fraction * self.flow[1]
        flow_at, is_land = self.flow_at, self.is_land
        fraction = cfg.drift_fraction
        t_now = self.t0_s + self.t_s
        z = self._normals(n)
        a, b = self._ou_coefficients(dt)
        noise_x, noise_y = self._noise
        cruise = cfg.cruise_speed
        two_acc = 2.0 * cfg.max_acceleration
        max_turn = cfg.max_turn_rate * dt
        neg_max_turn = -max_turn
        max_dv = cfg.max_acceleration * dt
        neg_max_dv = -max_dv
        pi, two_pi, half_pi = math.pi, 2.0 * math.pi, math.pi / 2
        hypot, sqrt, atan2, cos, sin = math.hypot, math.sqrt, math.atan2, math.cos, math.sin
        arrived = self.arrived
        if waypoint is not None:
            wx, wy = waypoint
        for k in range(n):
            if flow_at is not None:  # the local current, where the boat is now
                fx, fy = flow_at(t_now + k * dt, x, y)
                mean_x = fraction * fx
                mean_y = fraction * fy
            if z is not None:
                noise_x = a * noise_x + b * z[2 * k]
                noise_y = a * noise_y + b * z[2 * k + 1]
                drift_x = mean_x + noise_x
                drift_y = mean_y + noise_y
            else:
                drift_x = mean_x + 0.0
                drift_y = mean_y + 0.0
            if waypoint is None:
                want_x, want_y = 0.0, 0.0
            else:
                dx = wx - x
                dy = wy - y
                dist = hypot(dx, dy)
                if dist <= acceptance_radius_m:
                    arrived = True
                if arrived or dist < 1e-9:
                    want_x, want_y = 0.0, 0.0  # hold station: only cancel the mean drift
                else:
                    # Guided-mode approach: slow down so the boat can stop at the waypoint.
                    brake = sqrt(two_acc * dist)
                    ground_speed = brake if brake < cruise else cruise
                    want_x, want_y = dx / dist * ground_speed, dy / dist * ground_speed
            # Water-relative command: compensate the mean drift the autopilot can observe.
            cmd_x = want_x - mean_x
            cmd_y = want_y - mean_y
            cmd_speed = hypot(cmd_x, cmd_y)
            if cruise < cmd_speed:
                cmd_speed = cruise
            if cmd_speed > 1e-6:
                err = atan2(cmd_y, cmd_x) - heading
                err = (err + pi) % two_pi - pi
                turn = neg_max_turn if neg_max_turn > err else err
                heading += max_turn if max_turn < turn else turn
                # A boat far off its heading slows while it turns.
                off = abs(err)
                c = cos(half_pi if half_pi < off else off)
                cmd_speed *= c if c > 0.0 else 0.0
            dv = cmd_speed - speed
            dv = neg_max_dv if neg_max_dv > dv else dv
            speed += max_dv if max_dv < dv else dv
            x_was, y_was = x, y
            x += (speed * cos(heading) + drift_x) * dt
            y += (speed * sin(heading) + drift_y) * dt
            x = neg_hx if neg_hx > x else x
            x = hx if hx < x else x
            y = neg_hy if neg_hy > y else y
            y = hy if hy < y else y
            if is_land is not None:
                x, y, grounded = self._ashore(x_was, y_was, x, y)
                if grounded:
                    speed = 0.0
            if trace is not None:
                trace.append((x, y))
        s.x_m, s.y_m, s.heading_rad, s.speed_m_s = x, y, heading, speed
        self.t_s += duration_s
        if z is not None:
            self._noise = [noise_x, noise_y]
        self.arrived = arrived

    def _advance_compiled(self, waypoint: tuple[float, float] | None, n: int, dt: float,
                          duration_s: float, acceptance_radius_m: float,
                          trace: list[tuple[float, float]] | None) -> None:
        """``advance`` in open water with the uniform flow: the same sub-steps, compiled
        (``vehicle_kernels.advance_open_water``, bit for bit the loop above)."""
        s = self.state
        z = self._normals_array(n)
        settings = self._settings.get(dt)
        if settings is None:
            cfg = self.cfg
            a, b = self._ou_coefficients(dt)
            settings = self._settings[dt] = np.array((
                cfg.cruise_speed, cfg.max_acceleration, cfg.max_turn_rate,
                cfg.drift_fraction * self.flow[0], cfg.drift_fraction * self.flow[1],
                self.half[0], self.half[1], a, b), dtype=np.float64)
        noise_x, noise_y = self._noise
        if waypoint is None:
            wx = wy = 0.0
        else:
            wx, wy = float(waypoint[0]), float(waypoint[1])
        path = self._traces.get(n)
        if path is None:
            if len(self._traces) >= 8:  # a few interval lengths per trial; bounded anyway
                self._traces.clear()
            path = self._traces[n] = np.empty((n, 2))
        s.x_m, s.y_m, s.heading_rad, s.speed_m_s, noise_x, noise_y, self.arrived = (
            advance_open_water(
                s.x_m, s.y_m, s.heading_rad, s.speed_m_s, noise_x, noise_y, settings, wx, wy,
                waypoint is not None, n, dt, float(acceptance_radius_m), bool(self.arrived),
                _NO_NORMALS if z is None else z, z is not None, path))
        self.t_s += duration_s
        if z is not None:
            self._noise = [noise_x, noise_y]
        if trace is not None:
            trace.extend(map(tuple, path.tolist()))
