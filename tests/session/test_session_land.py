"""The session on a site with land: goals on land are refused (one reason, no crash), goals
behind land are reached leg by leg, the measured flow reaches the tracker."""

from __future__ import annotations

import numpy as np

from sourcetrack.grid import Grid
from sourcetrack.observation import Observation
from sourcetrack.session import MaxTime, SearchSession
from sourcetrack.session.guidance import EveryUpdate, OnArrival
from sourcetrack.session.navigation import Navigator
from sourcetrack.trackers.base import SCI

GRID = Grid(40, 30, 1.0)  # x in [-20, 20], y in [-15, 15]


def _wall() -> np.ndarray:
    land = np.zeros(GRID.shape, dtype=bool)
    land[:22, 20] = True  # x in [0, 1], from the south edge up to y = 7
    return land


class Goals:
    """A tracker that proposes the goals it is given, in turn; records the flows it is told."""

    name = "goals"

    def __init__(self, goals):
        self.goals = list(goals)
        self.flows = []

    def reset(self, xy):
        pass

    def update(self, xy, c, flow_velocity=None):
        self.flows.append(flow_velocity)

    def next_waypoint(self):
        return self.goals.pop(0) if len(self.goals) > 1 else self.goals[0]

    def estimate(self):
        return (0.0, 0.0)

    def sci(self):
        return SCI(0.0, 100.0, 0.0, 0.0)

    @property
    def belief(self):
        return np.ones(GRID.shape) / GRID.nx / GRID.ny


def _obs(t, xy=(-10.0, -5.0), arrived=False, flow=(0.3, -0.1)):
    return Observation(t, xy, 0.0, t, True, flow, arrived)


def _session(tracker, guidance=None):
    return SearchSession(tracker, guidance or EveryUpdate(), [MaxTime(100.0, 1.0)],
                         threshold=0.1, navigator=Navigator(GRID, _wall()))


def test_a_goal_on_land_is_refused_with_one_reason():
    tr = Goals([(0.5, -5.0), (-5.0, -5.0)])  # the first is inside the wall
    s = _session(tr)
    s.start((-10.0, -5.0))
    d = s.observe(_obs(0.0))
    assert d.waypoint is None and d.stop is None
    assert d.refused is not None and "on land" in d.refused and "\n" not in d.refused
    assert s.refusals == 1 and s.waypoint is None
    d = s.observe(_obs(1.0))  # the next goal is on water: commanded
    assert d.waypoint == (-5.0, -5.0) and d.refused is None


def test_an_enclosed_goal_is_refused():
    land = np.zeros(GRID.shape, dtype=bool)
    land[5:12, 5] = land[5:12, 11] = land[5, 5:12] = land[11, 5:12] = True
    tr = Goals([GRID.centre(8, 8)])
    s = SearchSession(tr, EveryUpdate(), [MaxTime(100.0, 1.0)], threshold=0.1,
                      navigator=Navigator(GRID, land))
    s.start((-18.0, -13.0))
    d = s.observe(_obs(0.0, xy=(-18.0, -13.0)))
    assert d.waypoint is None and "no water route" in d.refused


def test_a_goal_behind_the_wall_is_reached_leg_by_leg():
    goal = (10.0, -5.0)
    tr = Goals([goal])
    s = _session(tr, OnArrival(60.0))
    s.start((-10.0, -5.0))
    d = s.observe(_obs(0.0))
    first = d.waypoint
    assert first is not None and first != goal and first[1] > 7.0  # over the wall's top
    assert s.goal == goal
    d = s.observe(_obs(1.0, xy=first))  # not yet reported arrived: keep it
    assert d.waypoint is None
    seen = [first]
    for t in range(2, 10):
        d = s.observe(_obs(float(t), xy=seen[-1], arrived=True))
        if d.waypoint is None:
            break
        seen.append(d.waypoint)
        if d.waypoint == goal:
            break
    assert seen[-1] == goal and len(seen) >= 2


def test_the_tracker_is_told_the_measured_flow():
    tr = Goals([(-5.0, -5.0)])
    s = _session(tr)
    s.start((-10.0, -5.0))
    s.observe(_obs(0.0, flow=(0.25, 0.5)))
    s.observe(_obs(1.0, flow=(-0.1, 0.0)))
    assert tr.flows == [(0.25, 0.5), (-0.1, 0.0)]


def test_open_water_sessions_command_the_goal_itself():
    tr = Goals([(0.5, -5.0)])
    s = SearchSession(tr, EveryUpdate(), [MaxTime(100.0, 1.0)], threshold=0.1)
    s.start((-10.0, -5.0))
    assert s.observe(_obs(0.0)).waypoint == (0.5, -5.0)


def test_a_method_without_the_flow_argument_is_called_as_before():
    class Old(Goals):
        def update(self, xy, c):
            self.flows.append("old")

    tr = Old([(-5.0, -5.0)])
    s = _session(tr)
    s.start((-10.0, -5.0))
    s.observe(_obs(0.0))
    assert tr.flows == ["old"]
