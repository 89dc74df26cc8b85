"""The tracker protocol: what every search method offers, and what it may know.

A tracker is built from public information only (``TrackerContext``: the grid, the flow
vector a boat would measure, its start, the sonde threshold and interval, the search limits,
the land chart) and never sees the true source. It is driven step by step, so a ROS node on a
real boat can call it exactly as the trial loop does::

    tracker.reset(start_xy)
    for each probe:  tracker.update(position_xy, concentration, flow_velocity=measured)
                     if done(tracker.sci()): stop
                     waypoint = tracker.next_waypoint()   # when the guidance policy asks
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from sourcetrack.grid import Grid
from sourcetrack.registry import Registry, package_preloader


@dataclass(frozen=True)
class TrackerContext:
    """Everything a tracker may know: what a real boat would have before it starts."""

    grid: Grid
    flow_velocity: tuple[float, float]  # m/s, measured on site; most methods use the direction
    start_xy: tuple[float, float]
    threshold: float  # sonde hit threshold (concentration units)
    sonde_interval_s: float
    candidate_window: int = 11
    sci_mass: float = 0.99
    sci_threshold_m: float = 10.0
    plume_diffusivity_m2_s: float | None = None  # the site's eddy diffusivity, if estimated
    #: True on land cells, shape ``grid.shape`` (the nautical chart); None: open water. No
    #: method puts belief on land or proposes a waypoint there (trackers/land.py).
    land: np.ndarray | None = field(default=None, compare=False, repr=False)


def is_hit(concentration: float, threshold: float) -> bool:
    """The sonde threshold rule (docs/method.md §3): a hit at or above the threshold."""
    return bool(concentration >= threshold)


@dataclass(frozen=True)
class SCI:
    """Smallest credible intervals of the x and y marginals (bin-centre coordinates, m)."""

    x_lo: float
    x_hi: float
    y_lo: float
    y_hi: float

    @property
    def width_x_m(self) -> float:
        return self.x_hi - self.x_lo

    @property
    def width_y_m(self) -> float:
        return self.y_hi - self.y_lo

    @property
    def width_m(self) -> float:
        """The stopping statistic: the wider of the two intervals (``width_x_m``,
        ``width_y_m``; spelled out, it is read after every update)."""
        return max(self.x_hi - self.x_lo, self.y_hi - self.y_lo)


@runtime_checkable
class Tracker(Protocol):
    name: ClassVar[str]  # registry name, ``tracker.<name>`` in a scenario
    label: ClassVar[str]  # display name in reports
    Params: ClassVar[type | None]  # pydantic model of ``tracker.<name>``, or None

    def reset(self, start_xy: tuple[float, float]) -> None:
        """Forget everything: uniform belief, last hit at ``start_xy``."""

    def update(self, position_xy: tuple[float, float], concentration: float,
               flow_velocity: tuple[float, float] | None = None) -> None:
        """Fold in one probe taken at ``position_xy``; ``flow_velocity`` is the current the boat
        measured there (None: the context's). With the context's flow every method gives what
        it gave before the argument existed."""

    def next_waypoint(self) -> tuple[float, float]:
        """The candidate cell centre that maximises this method's information criterion."""

    def estimate(self) -> tuple[float, float]:
        """Posterior-mean source position (m)."""

    def sci(self) -> SCI:
        """Smallest credible intervals of the current belief."""

    # Optional: ``sci_and_estimate() -> (SCI, estimate)``, the same as ``(sci(), estimate())``
    # in one call; a logged trial reads both after every update (``GridBelief`` has it).
    # ``next_waypoint`` changes neither (the conformance test checks every method).

    @property
    def belief(self) -> np.ndarray:
        """Current belief over the grid, shape ``(ny, nx)``, sums to 1 (read-only view)."""


#: Imports the built-in methods once (their ``@register`` decorators run).
_import_builtin = package_preloader("sourcetrack.trackers", ("base", "belief"))
_REGISTRY = Registry("method", "methods", field="method", preload=_import_builtin)


def register(cls: type) -> type:
    """Class decorator: make a tracker available under ``cls.name``; a name is taken once."""
    if not cls.__module__.startswith("sourcetrack.trackers."):
        _import_builtin()  # a plug-in cannot take a built-in's name by registering first
    if not isinstance(getattr(cls, "label", None), str):
        raise TypeError(f"tracker class {cls.__name__} needs a class attribute 'label'")
    return _REGISTRY.register(cls)


def available_methods() -> list[str]:
    return _REGISTRY.names()


def tracker_class(method: str) -> type:
    return _REGISTRY.lookup(method)


def parameter_models() -> dict[str, type]:
    """``tracker.<name>`` section models of the registered methods that have parameters."""
    _REGISTRY.load()
    return {n: c.Params for n, c in _REGISTRY.items() if getattr(c, "Params", None) is not None}


def method_label(method: str) -> str:
    """Display label of a registered method (its name when unknown)."""
    _REGISTRY.load()
    cls = _REGISTRY.get(method)
    return cls.label if cls is not None else method


def make_tracker(method: str, context: TrackerContext, params: Any = None) -> Tracker:
    """Build the tracker registered as ``method``; ``params``: its parameter model instance, a
    mapping validated by that model, or None for the defaults."""
    cls = tracker_class(method)
    model = getattr(cls, "Params", None)
    if model is not None and not isinstance(params, model):
        params = model.model_validate(params or {})
    return cls(context, params)
