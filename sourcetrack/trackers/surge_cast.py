"""Surge-cast, the moth-inspired plume tracker (Kennedy & Marsh 1974, Science 184: 999;
for robots Li, Farrell & Cardé 2001, Environ. Fluid Mech. 1: 143; the behaviour as in MAPIR's
GasSourceLocalization ``PlumeTracking``/``SurgeCast``): surge upstream while hits arrive, cast
crosswind when they stop.

State machine, one step per tracker update (docs/methods.md, "surge_cast"):

- a hit: SURGE, goal = the boat's position + ``surge_m`` upstream (re-set on every hit, so the
  boat keeps moving upstream as long as hits arrive);
- ``lost_after`` consecutive misses while surging: CAST around the last hit (the anchor): the
  k-th cast goal is the anchor + (−1)^(k+1)·k·``cast_m`` crosswind (+1, −2, +3, … casts of
  widening amplitude: MAPIR casts one step to one side, then two to the other);
- a cast leg ends when the boat is within ``arrival_m`` of its goal or after ``leg_timeout_s``;
  after ``max_casts`` legs without a hit the plume is lost and the zigzag restarts one
  ``cast_m`` further downstream, where the plume is wider (MAPIR explores at random instead;
  a deterministic re-anchor keeps trials reproducible from their seed alone);
- before the first hit the boat casts around its configured start (the last hit's convention
  of docs/method.md §4).

The state advances in ``update`` (where the position is known); ``next_waypoint`` only reads
the goal, so any guidance policy (every update, on arrival) sees the same plan.

Estimate and stop rule: the estimate is the upstream-most hit (the largest projection on the
upstream direction; the belief's posterior mean before any hit). The belief is updated exactly
as Proposed's (``KernelTracker.update``: the same angular kernel on every probe, same σ
parameters), so the SCI and therefore the shared stop rule (docs/method.md §7) mean the same
thing for both methods; only the path differs.
"""

from __future__ import annotations

import math
from typing import ClassVar

from pydantic import Field

from sourcetrack.config import PositiveFloat, Section
from sourcetrack.trackers.base import TrackerContext, register
from sourcetrack.trackers.kernel_tracker import KernelParams, KernelTracker
from sourcetrack.trackers.land import off_land

SURGE, CAST = "surge", "cast"


class SurgeCastParams(KernelParams):
    """``tracker.surge_cast``: the kernel belief's σ (as Proposed) and the path's geometry.

    Defaults from physical reasoning (MAPIR's 1 m steps are for a 0.3 m/s indoor robot): a
    surge of two tracker cells keeps a 2 m/s boat moving between 1 s probes; a cast step of
    the same length (MAPIR: cast step = surge step) is about the plume's half-width 100 m
    downstream, √(2·D·x/U) ≈ 8 m for D = 0.5 m²/s, U = 1.7 m/s; ArduPilot's default waypoint
    radius (2 m) and the guidance timeout (60 s) end a leg.
    """

    surge_m: PositiveFloat = Field(10.0, description="m, upstream goal distance after a hit")
    cast_m: PositiveFloat = Field(10.0, description="m, cast amplitude step (k-th cast: k·cast_m)")
    max_casts: int = Field(4, ge=1, description="cast legs before the zigzag is re-anchored")
    lost_after: int = Field(1, ge=1, description="consecutive misses that end a surge")
    arrival_m: PositiveFloat = Field(2.0, description="m, a leg ends within this of its goal")
    leg_timeout_s: PositiveFloat = Field(60.0, description="s, a leg ends after this long")


class PlumeFollower(KernelTracker):
    """Shared part of the geometric trackers: the Proposed kernel belief, the upstream and
    crosswind unit vectors, hits, leg bookkeeping and clipping to the workspace.

    Subclasses implement ``_advance(hit)`` (called once per update after the belief update) and
    set ``self.goal``.
    """

    Params: ClassVar[type[Section]] = SurgeCastParams

    def __init__(self, context: TrackerContext, params: Section | None = None) -> None:
        p = params if params is not None else self.Params()
        if math.hypot(*context.flow_velocity) == 0.0:
            raise ValueError("a plume follower needs a non-zero flow direction")
        g = context.grid
        self._xlim = (g.x0, g.x0 + g.nx * g.cell_m)
        self._ylim = (g.y0, g.y0 + g.ny * g.cell_m)
        self._leg_updates = max(1, math.ceil(p.leg_timeout_s / context.sonde_interval_s))
        super().__init__(context, p)

    def orient(self, flow_velocity: tuple[float, float]) -> None:
        """The kernel's orientation (``KernelTracker.orient``, called at construction, reset
        and every measured flow), and the upstream and crosswind unit vectors of that flow
        (slack water keeps the last ones)."""
        super().orient(flow_velocity)
        vx, vy = float(flow_velocity[0]), float(flow_velocity[1])
        speed = math.hypot(vx, vy)
        if speed == 0.0:
            return
        self.upstream = (-vx / speed, -vy / speed)
        self.crosswind = (-self.upstream[1], self.upstream[0])  # upstream turned left

    def reset(self, start_xy: tuple[float, float]) -> None:
        super().reset(start_xy)
        self.start = (float(start_xy[0]), float(start_xy[1]))
        self.best_hit: tuple[float, float] | None = None
        self._best_proj = -math.inf
        self.leg_age = 0  # updates since the current goal was set
        self.set_goal(self.start)
        self._begin()

    def _begin(self) -> None:
        """Set the first plan (called at reset, after the common state)."""

    def update(self, position_xy: tuple[float, float], concentration: float,
               flow_velocity: tuple[float, float] | None = None) -> None:
        """The kernel belief's update; surges and casts then follow the flow measured here."""
        super().update(position_xy, concentration, flow_velocity)
        hit = self.is_hit(concentration)
        if hit:
            x, y = self.position_xy
            proj = x * self.upstream[0] + y * self.upstream[1]
            if proj > self._best_proj:
                self._best_proj = proj
                self.best_hit = (x, y)
        self.leg_age += 1
        self._advance(hit)

    def _advance(self, hit: bool) -> None:
        raise NotImplementedError

    def next_waypoint(self) -> tuple[float, float]:
        return self.goal

    def estimate(self) -> tuple[float, float]:
        """The upstream-most hit; the belief's posterior mean before the first hit."""
        if self.best_hit is None:
            return super().estimate()
        return self.best_hit

    # -- helpers ----------------------------------------------------------------------------

    def clip(self, xy: tuple[float, float]) -> tuple[float, float]:
        x = min(max(float(xy[0]), self._xlim[0]), self._xlim[1])
        y = min(max(float(xy[1]), self._ylim[0]), self._ylim[1])
        return (x, y)

    def set_goal(self, xy: tuple[float, float]) -> None:
        """Aim at ``xy`` clipped to the workspace (and moved off land, to the nearest water
        cell's centre); ``vertex`` keeps it unclipped (a pattern's geometry chains from it)."""
        self.vertex = (float(xy[0]), float(xy[1]))
        self.goal = off_land(self.grid, self.land, self.clip(xy))
        self.leg_age = 0

    def leg_done(self) -> bool:
        """The boat reached the goal (within ``arrival_m``) or the leg timed out."""
        dx = self.position_xy[0] - self.goal[0]
        dy = self.position_xy[1] - self.goal[1]
        return math.hypot(dx, dy) <= self.params.arrival_m or self.leg_age >= self._leg_updates

    def offset(self, xy: tuple[float, float], up: float, cross: float) -> tuple[float, float]:
        """``xy`` moved ``up`` m upstream and ``cross`` m crosswind (left of upstream)."""
        u, c = self.upstream, self.crosswind
        return (xy[0] + up * u[0] + cross * c[0], xy[1] + up * u[1] + cross * c[1])


@register
class SurgeCast(PlumeFollower):
    """Surge upstream on hits, cast crosswind with widening amplitude when they stop."""

    name = "surge_cast"
    label = "Surge-cast"
    Params: ClassVar[type[Section]] = SurgeCastParams

    def _begin(self) -> None:
        self.state = CAST
        self.misses = 0
        self._start_casting(self.start)

    def _start_casting(self, anchor: tuple[float, float]) -> None:
        self.state = CAST
        self.anchor = anchor
        self.cast_k = 1
        self.set_goal(self.cast_goal(anchor, 1))

    def cast_goal(self, anchor: tuple[float, float], k: int) -> tuple[float, float]:
        """k-th cast goal: k·cast_m crosswind of the anchor, odd k to the left of upstream."""
        side = 1.0 if k % 2 else -1.0
        return self.offset(anchor, 0.0, side * k * self.params.cast_m)

    def _advance(self, hit: bool) -> None:
        p = self.params
        if hit:
            self.state = SURGE
            self.misses = 0
            self.set_goal(self.offset(self.position_xy, p.surge_m, 0.0))
            return
        self.misses += 1
        if self.state == SURGE:
            if self.misses >= p.lost_after:
                self._start_casting(self.last_hit_xy)
            return
        if not self.leg_done():
            return
        if self.cast_k >= p.max_casts:  # lost: restart the zigzag further downstream
            self._start_casting(self.offset(self.anchor, -p.cast_m, 0.0))
            return
        self.cast_k += 1
        self.set_goal(self.cast_goal(self.anchor, self.cast_k))
