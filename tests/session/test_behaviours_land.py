"""Exploration plans on a site: leg ends on land are skipped; in open water nothing changes."""

from __future__ import annotations

import pytest

from sourcetrack.session.behaviours import Area, behaviour_names, make_behaviour

HALF = (250.0, 125.0)


def _quay(xy) -> bool:
    """Land south of y = -40 m."""
    return xy[1] < -40.0


@pytest.mark.parametrize("name", behaviour_names())
def test_no_leg_ends_on_land(name):
    plan = make_behaviour(name, Area(HALF, (-0.5, 0.0), margin=5.0, on_land=_quay))
    legs = plan.plan((0.0, 0.0), (0.0, 0.0), 40)
    assert not any(_quay(p) for p in legs)
    open_water = make_behaviour(name, Area(HALF, (-0.5, 0.0), margin=5.0))
    assert any(_quay(p) for p in open_water.plan((0.0, 0.0), (0.0, 0.0), 40))  # it would


@pytest.mark.parametrize("name", behaviour_names())
def test_a_chart_without_land_changes_nothing(name):
    a = make_behaviour(name, Area(HALF, (1.2, 0.7), margin=5.0))
    b = make_behaviour(name, Area(HALF, (1.2, 0.7), margin=5.0, on_land=lambda xy: False))
    assert a.plan((10.0, 5.0), (10.0, 5.0), 30) == b.plan((10.0, 5.0), (10.0, 5.0), 30)
