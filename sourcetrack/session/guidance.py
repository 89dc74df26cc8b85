"""Guidance policies: when the search session asks its tracker for a new waypoint.

Each policy is found by name (``guidance.policy`` in a scenario). Adding one is one class here
(or anywhere, with ``@register_guidance``) and nothing else changes.
"""

from __future__ import annotations

from typing import Protocol

from sourcetrack.errors import InputError
from sourcetrack.observation import Observation


class GuidancePolicy(Protocol):
    name: str

    def wants_waypoint(self, obs: Observation, waypoint_age_s: float | None) -> bool:
        """Ask for a new waypoint now? ``waypoint_age_s`` is None before the first one."""


_GUIDANCE: dict[str, type] = {}


def register_guidance(cls: type) -> type:
    if cls.name in _GUIDANCE:
        raise ValueError(f"guidance policy {cls.name!r} is already registered")
    _GUIDANCE[cls.name] = cls
    return cls


@register_guidance
class EveryUpdate:
    """Re-plan after every tracker update: the authors' execute loop (docs/method.md §5)."""

    name = "every_update"

    def __init__(self, timeout_s: float = 60.0) -> None:
        self.timeout_s = timeout_s

    def wants_waypoint(self, obs: Observation, waypoint_age_s: float | None) -> bool:
        return True


@register_guidance
class OnArrival:
    """Keep a waypoint until the autopilot reports it reached, or until ``timeout_s``."""

    name = "on_arrival"

    def __init__(self, timeout_s: float = 60.0) -> None:
        self.timeout_s = timeout_s

    def wants_waypoint(self, obs: Observation, waypoint_age_s: float | None) -> bool:
        return waypoint_age_s is None or obs.arrived or waypoint_age_s >= self.timeout_s


def guidance_policies() -> list[str]:
    from sourcetrack.plugins import load_plugins

    load_plugins()
    return sorted(_GUIDANCE)


def make_guidance(name: str, *, timeout_s: float) -> GuidancePolicy:
    if name not in guidance_policies():
        raise InputError(f"unknown guidance policy {name!r}; valid: "
                         f"{', '.join(guidance_policies())}", field="guidance.policy")
    return _GUIDANCE[name](timeout_s=timeout_s)
