"""A BlueBoat-class survey USV under ArduPilot guided mode: a kinematic stand-in for Gazebo.

The boat steers towards its latest waypoint with a cruise speed, acceleration and turn-rate
limits, slows down on the approach (as ArduPilot's guided mode does) and holds station once
inside the acceptance radius. The water moves it too: a fraction of the surface flow plus a
small random (Ornstein–Uhlenbeck) wave motion. Guided mode compensates drift by steering for
the ground track, so the commanded water-relative velocity is the desired ground velocity minus
the estimated drift (the mean part; the random part is not known to the autopilot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sourcetrack.config import Vehicle as VehicleConfig


@dataclass
class VehicleState:
    x_m: float
    y_m: float
    heading_rad: float
    speed_m_s: float  # water-relative forward speed


class Vehicle:
    """Integrates the boat with a fixed step; ``advance`` runs one sonde interval."""

    def __init__(
        self,
        config: VehicleConfig,
        flow_velocity: tuple[float, float],
        half_size_m: tuple[float, float],
        rng: np.random.Generator,
    ) -> None:
        self.cfg = config
        self.flow = flow_velocity
        self.half = half_size_m
        self.rng = rng
        self.state = VehicleState(0.0, 0.0, 0.0, 0.0)
        self._noise = [0.0, 0.0]
        self.arrived = False

    def place(self, x_m: float, y_m: float) -> None:
        heading = math.atan2(-self.flow[1], -self.flow[0])  # a moored boat faces the flow
        self.state = VehicleState(x_m, y_m, heading, 0.0)
        self._noise = [0.0, 0.0]
        self.arrived = False

    @property
    def position(self) -> tuple[float, float]:
        return (self.state.x_m, self.state.y_m)

    def _step_noise(self, dt: float) -> tuple[float, float]:
        """Ornstein–Uhlenbeck wave motion with stationary std ``drift_noise``."""
        tau = self.cfg.drift_correlation_time
        sigma = self.cfg.drift_noise
        if sigma == 0.0:
            return (0.0, 0.0)
        a = math.exp(-dt / tau)
        b = sigma * math.sqrt(1.0 - a * a)
        z = self.rng.standard_normal(2)
        self._noise[0] = a * self._noise[0] + b * float(z[0])
        self._noise[1] = a * self._noise[1] + b * float(z[1])
        return (self._noise[0], self._noise[1])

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
        for _ in range(n):
            nx, ny = self._step_noise(dt)
            s.x_m += (fraction * self.flow[0] + nx) * dt
            s.y_m += (fraction * self.flow[1] + ny) * dt
            self._clamp()

    def advance(
        self, waypoint: tuple[float, float] | None, duration_s: float, acceptance_radius_m: float
    ) -> None:
        """Drive towards ``waypoint`` for ``duration_s``; ``arrived`` is set inside its radius."""
        cfg = self.cfg
        n = max(1, int(round(duration_s / cfg.time_step)))
        dt = duration_s / n
        s = self.state
        mean_drift = (cfg.drift_fraction * self.flow[0], cfg.drift_fraction * self.flow[1])
        for _ in range(n):
            nx, ny = self._step_noise(dt)
            drift_x = mean_drift[0] + nx
            drift_y = mean_drift[1] + ny
            if waypoint is None:
                want_x, want_y = 0.0, 0.0
            else:
                dx = waypoint[0] - s.x_m
                dy = waypoint[1] - s.y_m
                dist = math.hypot(dx, dy)
                if dist <= acceptance_radius_m:
                    self.arrived = True
                if self.arrived or dist < 1e-9:
                    want_x, want_y = 0.0, 0.0  # hold station: only cancel the mean drift
                else:
                    # Guided-mode approach: slow down so the boat can stop at the waypoint.
                    ground_speed = min(
                        cfg.cruise_speed, math.sqrt(2.0 * cfg.max_acceleration * dist)
                    )
                    want_x, want_y = dx / dist * ground_speed, dy / dist * ground_speed
            # Water-relative command: compensate the mean drift the autopilot can observe.
            cmd_x = want_x - mean_drift[0]
            cmd_y = want_y - mean_drift[1]
            cmd_speed = min(math.hypot(cmd_x, cmd_y), cfg.cruise_speed)
            if cmd_speed > 1e-6:
                err = math.atan2(cmd_y, cmd_x) - s.heading_rad
                err = (err + math.pi) % (2.0 * math.pi) - math.pi
                max_turn = cfg.max_turn_rate * dt
                s.heading_rad += min(max(err, -max_turn), max_turn)
                # A boat far off its heading slows while it turns.
                cmd_speed *= max(0.0, math.cos(min(abs(err), math.pi / 2)))
            dv = cmd_speed - s.speed_m_s
            max_dv = cfg.max_acceleration * dt
            s.speed_m_s += min(max(dv, -max_dv), max_dv)
            s.x_m += (s.speed_m_s * math.cos(s.heading_rad) + drift_x) * dt
            s.y_m += (s.speed_m_s * math.sin(s.heading_rad) + drift_y) * dt
            self._clamp()
