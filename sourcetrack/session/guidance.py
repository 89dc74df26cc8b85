"""Guidance policies: when the search session asks its tracker for a new waypoint.

Each policy is found by name (``guidance.policy`` in a scenario). Adding one is one class here
(or anywhere, with ``@register_guidance``) and nothing else changes.
"""

from __future__ import annotations

from typing import Protocol

from sourcetrack.observation import Observation
from sourcetrack.registry import Registry


class GuidancePolicy(Protocol):
    name: str

    def wants_waypoint(self, obs: Observation, waypoint_age_s: float | None) -> bool:
        """Ask for a new waypoint now? ``waypoint_age_s`` is None before the first one."""


_GUIDANCE = Registry("guidance policy", "guidance policies", field="guidance.policy")
register_guidance = _GUIDANCE.register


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
    return _GUIDANCE.names()


def make_guidance(name: str, *, timeout_s: float) -> GuidancePolicy:
    return _GUIDANCE.lookup(name)(timeout_s=timeout_s)
