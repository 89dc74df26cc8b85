"""The harbour (scenarios/site/harbour.yaml): in trials of every method from every start, the
boat is never on land, at any vehicle sub-step; and the session plans around the breakwater.

The plume is solved at the tracker's 5 m (instead of the scenario's 2.5 m) and searches are cut
to 300 s, to keep the test short; neither changes what is checked."""

from __future__ import annotations

import numpy as np
import pytest

from sourcetrack.config import load_scenario, with_overrides
from sourcetrack.session.factory import build_session
from sourcetrack.sim import vehicle as vehicle_module
from sourcetrack.sim.env import SurveyEnv
from sourcetrack.sim.store import ensure_plume, load_plume
from sourcetrack.site import load_site
from sourcetrack.trackers.base import available_methods
from tests.conftest import SCENARIOS

HARBOUR = SCENARIOS / "site" / "harbour.yaml"


@pytest.fixture(scope="module")
def harbour(tmp_path_factory):
    sc = with_overrides(load_scenario(HARBOUR),
                        {"plume.resolution": 5.0, "tracker.max_time": 300.0}, path=str(HARBOUR))
    plume = load_plume(ensure_plume(sc, tmp_path_factory.mktemp("plumes")))
    return sc, plume


def _search(sc, plume, start: int, method: str, seed: int, monkeypatch):
    """One trial's loop (as sourcetrack.trial.run_trial), recording every vehicle sub-step."""
    positions: list[tuple[float, float]] = []
    advance = vehicle_module.BlueBoat.advance

    def recording(self, waypoint, duration_s, acceptance_radius_m, trace=None):
        steps: list[tuple[float, float]] = []
        advance(self, waypoint, duration_s, acceptance_radius_m, steps)
        positions.extend(steps)
        if trace is not None:
            trace.extend(steps)

    monkeypatch.setattr(vehicle_module.BlueBoat, "advance", recording)
    env = SurveyEnv(sc, plume, sc.update_interval_s)
    start_xy = sc.start(start)
    session = build_session(sc, start_xy, method)
    obs = env.reset(seed, start_xy)
    positions.append(env.vehicle.position)  # after the arming drift
    session.start(start_xy)
    refusals = []
    while True:
        decision = session.observe(obs)
        if decision.refused:
            refusals.append(decision.refused)
        if decision.stop is not None:
            break
        obs = env.step(decision.waypoint)
    return np.array(positions), env.vehicle.groundings, refusals


@pytest.mark.parametrize("method", available_methods())
def test_the_boat_never_enters_land(method, harbour, monkeypatch):
    sc, plume = harbour
    land = load_site(sc).land
    for start in range(1, len(sc.starts) + 1):
        xy, _, refusals = _search(sc, plume, start, method, seed=start, monkeypatch=monkeypatch)
        on_land = land.contains(xy[:, 0], xy[:, 1])
        assert len(xy) > 100
        assert not on_land.any(), f"start {start}: {int(on_land.sum())} sub-steps on land"
        assert refusals == []  # every built-in keeps its goals off land


def test_the_session_plans_around_the_breakwater(harbour):
    """A goal across the breakwater from the basin is reached by legs that go around it."""
    sc, _ = harbour
    session = build_session(sc, sc.start(3), "proposed")
    nav = session.navigator
    assert nav is not None
    legs = nav.route((10.0, -25.0), (10.0, 25.0))  # straight north through the breakwater
    assert legs is not None and len(legs) >= 2 and legs[-1] == (10.0, 25.0)
    land = load_site(sc).land
    here = (10.0, -25.0)
    for p in legs:
        f = np.linspace(0.0, 1.0, 500)
        x, y = here[0] + f * (p[0] - here[0]), here[1] + f * (p[1] - here[1])
        assert not land.contains(x, y).any()
        here = p


def test_commanded_through_the_breakwater_the_boat_stops_at_its_shore(harbour, monkeypatch):
    """No session: the environment is told to go straight through the breakwater. The physics
    alone keep the boat off land (it ends against the breakwater's south face)."""
    sc, plume = harbour
    land = load_site(sc).land
    positions: list[tuple[float, float]] = []
    advance = vehicle_module.BlueBoat.advance

    def recording(self, waypoint, duration_s, acceptance_radius_m, trace=None):
        steps: list[tuple[float, float]] = []
        advance(self, waypoint, duration_s, acceptance_radius_m, steps)
        positions.extend(steps)

    monkeypatch.setattr(vehicle_module.BlueBoat, "advance", recording)
    env = SurveyEnv(sc, plume, sc.update_interval_s)
    env.reset(0, sc.start(3))
    for _ in range(60):
        env.step((10.0, 25.0))
    xy = np.array(positions)
    assert not land.contains(xy[:, 0], xy[:, 1]).any()
    assert env.vehicle.groundings > 0
    assert -10.0 < env.vehicle.position[1] < -5.0  # at the breakwater's south face (y = -5)
