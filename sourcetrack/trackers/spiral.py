"""Spiral and surge-spiral, as in MAPIR's GasSourceLocalization (``Spiral``, ``SurgeSpiral``).

``spiral`` (Ferri, Caselli, Mattoli, Mazzolai, Spinelli & Dario 2009, Robot. Auton. Syst. 57:
393, "SPIRAL: a novel biologically-inspired algorithm for gas/odor source localization in an
indoor environment with no strong airflow"): the boat runs a square spiral; at the end of every
leg a proximity index PI = K_μ·mean(c) + K_p·Σ(interval maxima)·interval of the last
``measure_s`` of readings is compared with the best so far: a higher PI starts a new spiral
there, otherwise the spiral goes on, and after more than ``patience`` legs without improvement
the best PI is halved (so an old peak stops pinning the search). It uses readings only, not
the flow.

``surge_spiral``: surge upstream on hits as ``surge_cast``; when the plume is lost, a square
spiral from the boat replaces the cast (MAPIR's ``SurgeSpiral``).

Spiral geometry (MAPIR's ``nextGoalSpiral``), heading h, leg length s: a new ``spiral`` opens
with a diagonal, s forward and s to the left (heading turns to h + π/4); every further leg turns
right, goal = previous + s·(sin h, −cos h), h ← h − π/2, and s grows by ``step_increment_m``
before every even leg, so the legs run s, s + Δ, s + Δ, s + 2Δ, … and successive passes on a
side are Δ apart. ``surge_spiral`` has no diagonal (its legs start s, s + Δ, …). Our choices,
said in docs/methods.md: vertices chain from the previous vertex (MAPIR: from the robot's
pose, the same within the arrival radius), a new spiral starts at the boat; the first
heading is upstream (the boat's yaw is not in the tracker protocol, and during a surge it is
upstream anyway); MAPIR's ROS 2 ``SurgeSpiral`` never marks its recovery phase, so it would
restart the spiral every leg; ours keeps it growing until a hit.

Both keep the Proposed kernel belief (``KernelTracker.update``) for the SCI stop rule, as
``surge_cast`` does. Estimates: ``spiral`` the position of its highest hit reading,
``surge_spiral`` the upstream-most hit (the belief's posterior mean before any hit).
"""

from __future__ import annotations

import math
from collections import deque
from typing import ClassVar

from pydantic import Field

from sourcetrack.config import PositiveFloat, Section
from sourcetrack.trackers.base import register
from sourcetrack.trackers.kernel_tracker import KernelParams
from sourcetrack.trackers.surge_cast import CAST, SURGE, PlumeFollower

SPIRAL = "spiral"

_LEG_DOC = "s, a leg ends after this long"


class SquareSpiral:
    """The vertex sequence of MAPIR's square spiral (module doc); pure geometry."""

    def __init__(self, initial_m: float, increment_m: float, diagonal: bool) -> None:
        self.initial_m = float(initial_m)
        self.increment_m = float(increment_m)
        self.diagonal = diagonal
        self.restart(0.0)

    def restart(self, heading: float) -> None:
        self.step = self.initial_m
        self.iter = -1 if self.diagonal else 1
        self.heading = float(heading)

    def next(self, xy: tuple[float, float]) -> tuple[float, float]:
        """The vertex after ``xy``; advances the heading and the leg length."""
        h, s = self.heading, self.step
        if self.iter == -1:
            self.iter = 1
            self.heading = h + math.pi / 4.0
            c, d = math.cos(h), math.sin(h)
            return (xy[0] + s * (c - d), xy[1] + s * (d + c))
        if self.iter % 2 == 0:
            self.step = s = s + self.increment_m
        self.iter += 1
        self.heading = h - math.pi / 2.0
        return (xy[0] + s * math.sin(h), xy[1] - s * math.cos(h))


class SpiralParams(KernelParams):
    """``tracker.spiral``. MAPIR/Ferri et al.: K_μ = 0.5, K_p = 1, 0.5 s intervals, a 2 s
    stop-and-measure window, > 3 legs before the best PI is halved. The spiral's pass spacing
    Δ = 10 m is kept below the plume's width (2·√(2·D·x/U) ≈ 13 m at 75 m downstream for
    D = 0.5 m²/s, U = 1.7 m/s) so a loop cannot step over it; the first leg is 2Δ, MAPIR's
    ratio (0.6 m / 0.3 m)."""

    initial_step_m: PositiveFloat = Field(20.0, description="m, first leg length")
    step_increment_m: PositiveFloat = Field(10.0, description="m, growth every second leg")
    k_mu: float = Field(0.5, ge=0.0, description="weight of the mean reading in PI")
    k_p: float = Field(1.0, ge=0.0, description="weight of the summed interval maxima in PI")
    measure_s: PositiveFloat = Field(2.0, description="s, readings before a leg's end in PI")
    interval_s: PositiveFloat = Field(0.5, description="s, PI's interval length")
    patience: int = Field(3, ge=0, description="legs without a better PI before it is halved")
    arrival_m: PositiveFloat = Field(2.0, description="m, a leg ends within this of its goal")
    leg_timeout_s: PositiveFloat = Field(60.0, description=_LEG_DOC)


class SurgeSpiralParams(KernelParams):
    """``tracker.surge_spiral``: surge as ``surge_cast``; the spiral's Δ = 10 m as ``spiral``,
    its first leg 2.5Δ (MAPIR's SurgeSpiral: 1 m then 0.4 m)."""

    surge_m: PositiveFloat = Field(10.0, description="m, upstream goal distance after a hit")
    lost_after: int = Field(1, ge=1, description="consecutive misses that end a surge")
    initial_step_m: PositiveFloat = Field(25.0, description="m, first leg length")
    step_increment_m: PositiveFloat = Field(10.0, description="m, growth every second leg")
    arrival_m: PositiveFloat = Field(2.0, description="m, a leg ends within this of its goal")
    leg_timeout_s: PositiveFloat = Field(60.0, description=_LEG_DOC)


def proximity_index(readings: list[float], group: int, k_mu: float, k_p: float,
                    interval_s: float) -> float:
    """K_μ·mean + K_p·Σ(max of each interval)·interval_s (Ferri et al. 2009, MAPIR)."""
    if not readings:
        return 0.0
    peaks = sum(max(readings[i:i + group]) for i in range(0, len(readings), group))
    return k_mu * sum(readings) / len(readings) + k_p * peaks * interval_s


@register
class Spiral(PlumeFollower):
    """Square spiral restarted wherever the proximity index improves."""

    name = "spiral"
    label = "Spiral"
    Params: ClassVar[type[Section]] = SpiralParams

    def _begin(self) -> None:
        p = self.params
        dt = self.context.sonde_interval_s
        self._window = deque(maxlen=max(1, round(p.measure_s / dt)))
        self._group = max(1, round(p.interval_s / dt))  # readings per PI interval
        self.spiral = SquareSpiral(p.initial_step_m, p.step_increment_m, diagonal=True)
        self.spiral.restart(math.atan2(self.upstream[1], self.upstream[0]))
        self.best_pi = 0.0
        self.stale = 0
        self.centre = self.start
        self.peak = -math.inf
        self.peak_xy: tuple[float, float] | None = None
        self.set_goal(self.spiral.next(self.start))

    def update(self, position_xy: tuple[float, float], concentration: float,
               flow_velocity: tuple[float, float] | None = None) -> None:
        c = float(concentration)
        self._window.append(max(c, 0.0))
        if self.is_hit(c) and c > self.peak:
            self.peak = c
            self.peak_xy = (float(position_xy[0]), float(position_xy[1]))
        super().update(position_xy, concentration, flow_velocity)

    def _advance(self, hit: bool) -> None:
        if not self.leg_done():
            return
        p = self.params
        pi = proximity_index(list(self._window), self._group, p.k_mu, p.k_p, p.interval_s)
        origin = self.vertex
        if pi > self.best_pi:
            self.best_pi = pi
            self.stale = 0
            self.spiral.restart(self.spiral.heading)
            origin = self.centre = self.position_xy
        elif self.stale > p.patience:
            self.best_pi /= 2.0
            self.stale = 0
        else:
            self.stale += 1
        self._window.clear()
        self.set_goal(self.spiral.next(origin))

    def estimate(self) -> tuple[float, float]:
        """Where the highest hit reading was taken; the posterior mean before any hit."""
        if self.peak_xy is None:
            return super().estimate()
        return self.peak_xy


@register
class SurgeSpiral(PlumeFollower):
    """Surge upstream on hits; a growing square spiral from the boat when they stop."""

    name = "surge_spiral"
    label = "Surge-spiral"
    Params: ClassVar[type[Section]] = SurgeSpiralParams

    def _begin(self) -> None:
        p = self.params
        self.spiral = SquareSpiral(p.initial_step_m, p.step_increment_m, diagonal=False)
        self.misses = 0
        self._start_spiral(self.start)

    def _start_spiral(self, xy: tuple[float, float]) -> None:
        self.state = SPIRAL
        self.spiral.restart(math.atan2(self.upstream[1], self.upstream[0]))
        self.set_goal(self.spiral.next(xy))

    def _advance(self, hit: bool) -> None:
        if hit:
            self.state = SURGE
            self.misses = 0
            self.set_goal(self.offset(self.position_xy, self.params.surge_m, 0.0))
            return
        self.misses += 1
        if self.state == SURGE:
            if self.misses >= self.params.lost_after:
                self._start_spiral(self.position_xy)
            return
        if self.leg_done():
            self.set_goal(self.spiral.next(self.vertex))


__all__ = ["CAST", "SPIRAL", "SURGE", "SquareSpiral", "Spiral", "SurgeSpiral"]
