"""Guidance policies on scripted observations."""

from __future__ import annotations

import pytest

from sourcetrack.errors import InputError
from sourcetrack.observation import Observation
from sourcetrack.session.guidance import EveryUpdate, OnArrival, make_guidance


def obs(t: float = 5.0, arrived: bool = False) -> Observation:
    return Observation(t, (0.0, 0.0), 0.0, t, True, (1.0, 0.0), arrived)


def test_every_update_always_replans():
    g = EveryUpdate()
    assert g.wants_waypoint(obs(), None) and g.wants_waypoint(obs(), 0.0)
    assert g.wants_waypoint(obs(arrived=False), 3.0)


def test_on_arrival_waits_for_arrival_or_timeout():
    g = OnArrival(timeout_s=60.0)
    assert g.wants_waypoint(obs(), None)  # no waypoint yet
    assert not g.wants_waypoint(obs(arrived=False), 59.9)
    assert g.wants_waypoint(obs(arrived=True), 1.0)
    assert g.wants_waypoint(obs(arrived=False), 60.0)


def test_make_guidance_by_name_and_unknown_names_the_field():
    assert isinstance(make_guidance("on_arrival", timeout_s=5.0), OnArrival)
    with pytest.raises(InputError, match="guidance.policy"):
        make_guidance("zigzag", timeout_s=5.0)
