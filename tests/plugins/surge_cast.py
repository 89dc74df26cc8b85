"""A search method in one file, loaded as a plug-in (SOURCETRACK_PLUGINS=this file).

Surge-cast, the moth's strategy: after a hit, surge upstream ``surge_m``; after a miss, cast
crosswind, alternating sides, ``cast_m`` from the last hit. Its belief is a Gaussian of width
``spread_m`` around the mean hit position (uniform before the first hit), so the shared SCI stop
applies. It owns its parameters (``tracker.surge.*``) and nothing central knows it. It surges
against the flow the boat measures, and keeps off land with the shared helpers
(``sourcetrack.trackers.land``).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import Field

from sourcetrack.config import PositiveFloat, Section
from sourcetrack.trackers.base import TrackerContext, register
from sourcetrack.trackers.belief import GridBelief
from sourcetrack.trackers.land import land_mask, off_land, uniform_over_water


class SurgeParams(Section):
    surge_m: PositiveFloat = Field(10.0, description="m, upstream step after a hit")
    cast_m: PositiveFloat = Field(20.0, description="m, crosswind offset after a miss")
    spread_m: PositiveFloat = Field(3.0, description="m, belief width around the hits")


@register
class SurgeCast(GridBelief):
    name: ClassVar[str] = "surge"
    label: ClassVar[str] = "Surge-cast"
    Params: ClassVar[type[Section]] = SurgeParams

    def __init__(self, context: TrackerContext, params: SurgeParams | None = None) -> None:
        self.context = context
        self.grid = context.grid
        self.params = params or SurgeParams()
        g = context.grid
        self._xx, self._yy = np.meshgrid(g.x, g.y)
        u = np.asarray(context.flow_velocity, dtype=float)
        self._upstream = -u / np.hypot(*u)
        self._half = (g.nx * g.cell_m / 2.0, g.ny * g.cell_m / 2.0)
        self._land = land_mask(context.land, g)
        self.reset(context.start_xy)

    def reset(self, start_xy: tuple[float, float]) -> None:
        g = self.context.grid
        self._belief = np.empty(g.shape)
        uniform_over_water(self._belief, self._land)
        u = np.asarray(self.context.flow_velocity, dtype=float)
        self._upstream = -u / np.hypot(*u)
        self._hits: list[tuple[float, float]] = []
        self._last_hit = (float(start_xy[0]), float(start_xy[1]))
        self._position = self._last_hit
        self._hit_now = False
        self._casts = 0

    def update(self, position_xy: tuple[float, float], concentration: float,
               flow_velocity: tuple[float, float] | None = None) -> None:
        if flow_velocity is not None and np.hypot(*flow_velocity) > 0:
            u = np.asarray(flow_velocity, dtype=float)
            self._upstream = -u / np.hypot(*u)
        self._position = (float(position_xy[0]), float(position_xy[1]))
        self._hit_now = self.is_hit(concentration)
        if self._hit_now:
            self._hits.append(self._position)
            self._last_hit = self._position
            mx, my = np.mean(self._hits, axis=0)
            s = self.params.spread_m
            p = np.exp(-((self._xx - mx) ** 2 + (self._yy - my) ** 2) / (2 * s * s))
            if self._land is not None:
                p[self._land] = 0.0
            if p.sum() > 0:
                self._belief = p / p.sum()

    def next_waypoint(self) -> tuple[float, float]:
        if self._hit_now:
            step = self._upstream * self.params.surge_m
            x, y = self._position[0] + step[0], self._position[1] + step[1]
        else:
            self._casts += 1
            side = 1.0 if self._casts % 2 else -1.0
            cross = np.array([-self._upstream[1], self._upstream[0]]) * side * self.params.cast_m
            x, y = self._last_hit[0] + cross[0], self._last_hit[1] + cross[1]
        hx, hy = self._half
        xy = (float(min(max(x, -hx), hx)), float(min(max(y, -hy), hy)))
        return off_land(self.context.grid, self._land, xy)


