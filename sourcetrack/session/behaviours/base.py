"""Exploration behaviours: waypoint plans a search session follows while it has no plume.

The paper leaves finding the plume out of scope ("incorporating an exploration module would be
beneficial to ensure initial, above-threshold measurements can be reliably obtained",
docs/exploration.md). A behaviour is a plan of leg end points in workspace coordinates, built
from public information only (the workspace bounds and the measured flow, ``Area``), never the
true source. Each is a class registered by ``name`` with a pydantic ``Params`` model: its
``search.<name>`` section is then validated and defaulted, and ``search.explore: <name>``
selects it. Adding one is one file in this package (or a plug-in with ``@register_behaviour``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, ClassVar

from sourcetrack.registry import Registry, package_preloader

XY = tuple[float, float]


@dataclass(frozen=True)
class Area:
    """What a behaviour may know: the workspace (centred on the origin) and the flow."""

    half: XY  # m, half width and half height of the workspace
    flow_velocity: XY  # m/s, measured on site
    margin: float = 5.0  # m, legs end at least this far inside the workspace edge
    #: the chart: True where a point is on land (None: open water); leg ends on land are
    #: skipped (docs/harbour.md)
    on_land: Callable[[XY], bool] | None = field(default=None, compare=False, repr=False)

    @property
    def upstream(self) -> XY:
        """Unit vector against the flow: towards where the water comes from."""
        u, v = self.flow_velocity
        n = math.hypot(u, v)
        return (-u / n, -v / n)

    @property
    def crosswind(self) -> XY:
        """Unit vector 90° anticlockwise of upstream."""
        ux, uy = self.upstream
        return (-uy, ux)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x_lo, x_hi, y_lo, y_hi) of the region legs may reach (the workspace less margin)."""
        hx, hy = self.half
        mx, my = min(self.margin, hx), min(self.margin, hy)
        return (-hx + mx, hx - mx, -hy + my, hy - my)

    def clip(self, xy: XY) -> XY:
        x_lo, x_hi, y_lo, y_hi = self.bounds
        return (min(max(xy[0], x_lo), x_hi), min(max(xy[1], y_lo), y_hi))

    def inside(self, xy: XY, tol: float = 1e-9) -> bool:
        x_lo, x_hi, y_lo, y_hi = self.bounds
        return x_lo - tol <= xy[0] <= x_hi + tol and y_lo - tol <= xy[1] <= y_hi + tol

    def point(self, origin: XY, along: float, across: float) -> XY:
        """``origin`` moved ``along`` m upstream and ``across`` m crosswind."""
        (ux, uy), (cx, cy) = self.upstream, self.crosswind
        return (origin[0] + along * ux + across * cx, origin[1] + along * uy + across * cy)

    def chord(self, origin: XY, direction: XY) -> tuple[float, float] | None:
        """Parameters (t_lo, t_hi) where ``origin + t·direction`` is inside ``bounds``, or None
        when the line misses it (slab intersection)."""
        lo, hi = -math.inf, math.inf
        x_lo, x_hi, y_lo, y_hi = self.bounds
        for o, d, a, b in ((origin[0], direction[0], x_lo, x_hi),
                           (origin[1], direction[1], y_lo, y_hi)):
            if abs(d) < 1e-12:
                if not a <= o <= b:
                    return None
                continue
            t0, t1 = sorted(((a - o) / d, (b - o) / d))
            lo, hi = max(lo, t0), min(hi, t1)
        return (lo, hi) if lo <= hi else None


class LegPlan:
    """A behaviour as a sequence of leg end points, followed one after another.

    Subclasses define ``legs(anchor, position)``: an endless generator of end points (before
    clipping). ``begin`` starts the plan; ``waypoint`` returns the current end point, moving on
    once the boat is within ``arrive_m`` of it. End points are clipped into the workspace and
    repeated points skipped, so every commanded waypoint lies inside it; on a site, end points on
    land are skipped too.
    """

    name: ClassVar[str]
    Params: ClassVar[type]

    #: how many repeated (clipped onto one another) end points may be skipped in a row
    MAX_SKIP = 1000

    def __init__(self, area: Area, params: Any = None) -> None:
        self.area = area
        self.params = params if params is not None else self.Params()
        self._legs: Iterator[XY] | None = None
        self.target: XY | None = None
        self.legs_done = 0

    def legs(self, anchor: XY, position: XY) -> Iterator[XY]:
        raise NotImplementedError

    def begin(self, anchor: XY, position: XY) -> None:
        """Start the plan around ``anchor`` (the start, or the last hit) from ``position``."""
        self._legs = self.legs(self.area.clip(anchor), position)
        self.target = None
        self.legs_done = 0
        self._advance(position)

    def _advance(self, position: XY) -> None:
        assert self._legs is not None, "begin() first"
        last = self.target if self.target is not None else position
        on_land = self.area.on_land
        for _ in range(self.MAX_SKIP):
            nxt = self.area.clip(next(self._legs))
            if on_land is not None and on_land(nxt):
                continue  # a leg end on land: on to the next one
            if math.hypot(nxt[0] - last[0], nxt[1] - last[1]) > 1e-6:
                break
        self.target = nxt

    def waypoint(self, position: XY, arrive_m: float, arrived: bool = False) -> XY:
        """The leg end to steer to, the next one once ``position`` is within ``arrive_m`` (or
        ``arrived``: the autopilot reports the current end reached)."""
        assert self.target is not None, "begin() first"
        near = math.hypot(position[0] - self.target[0], position[1] - self.target[1])
        if arrived or near <= arrive_m:
            self.legs_done += 1
            self._advance(position)
        return self.target

    def plan(self, anchor: XY, position: XY, n: int) -> list[XY]:
        """The first ``n`` (clipped) leg ends, as the boat would be sent to them: for tests
        and plots."""
        self.begin(anchor, position)
        out = [self.target]
        while len(out) < n:
            out.append(self.waypoint(out[-1], 0.0))
        self.begin(anchor, position)
        return out  # type: ignore[return-value]


_BEHAVIOURS = Registry("exploration behaviour", "exploration behaviours",
                       field="search.explore",
                       preload=package_preloader("sourcetrack.session.behaviours", ("base",)))


def register_behaviour(cls: type) -> type:
    """Class decorator: make a behaviour available as ``search.explore: <cls.name>``."""
    if getattr(cls, "Params", None) is None:
        raise TypeError(f"behaviour class {cls.__name__} needs a pydantic 'Params' model")
    return _BEHAVIOURS.register(cls)


def behaviour_names() -> list[str]:
    return _BEHAVIOURS.names()


def behaviour_models() -> dict[str, type]:
    """``search.<name>`` section models of the registered behaviours."""
    _BEHAVIOURS.load()
    return {n: c.Params for n, c in _BEHAVIOURS.items()}


def make_behaviour(name: str, area: Area, params: Any = None) -> LegPlan:
    cls = _BEHAVIOURS.lookup(name)
    if not isinstance(params, cls.Params):
        params = cls.Params.model_validate(params or {})
    return cls(area, params)
