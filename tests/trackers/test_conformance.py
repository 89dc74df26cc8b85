"""Every registered method through the tracker protocol on every shipped scenario.

In the spirit of gymnasium's ``env_checker``: a method added from one file (the surge-cast
plug-in of tests/plugins is loaded here too) must keep the protocol's promises, whatever it does
inside: the declared attributes, a belief of the grid's shape that sums to 1, finite estimates and
credible intervals, waypoints inside the workspace, and the same answers for the same inputs.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sourcetrack.config import load_scenario
from sourcetrack.session.factory import tracker_context
from sourcetrack.trackers.base import available_methods, make_tracker, tracker_class
from tests.conftest import SCENARIOS

PLUGIN = Path(__file__).resolve().parents[1] / "plugins" / "surge_cast.py"


METHODS = [*available_methods(), "surge"]  # the built-ins and the plug-in


@pytest.fixture(autouse=True, scope="module")
def surge_plugin():
    """Register the plug-in for this module only (the registry is restored afterwards)."""
    from sourcetrack.plugins import _load_file
    from sourcetrack.trackers import base

    before = dict(base._REGISTRY)
    _load_file(PLUGIN)
    if "surge" not in base._REGISTRY:  # the module was imported earlier in this process
        import sys

        mod = next(m for n, m in sys.modules.items() if n.startswith("sourcetrack_plugin_")
                   and hasattr(m, "SurgeCast"))
        base._REGISTRY["surge"] = mod.SurgeCast
    yield
    base._REGISTRY.clear()
    base._REGISTRY.update(before)


#: Every shipped scenario but the paper's frames (they need ../shared): laminar, turbulent, hard.
SHIPPED = sorted(str(p.relative_to(SCENARIOS)) for p in SCENARIOS.rglob("*.yaml")
                 if p.parent.name != "paper")


def _probes(scenario, n: int = 25) -> list[tuple[tuple[float, float], float]]:
    """A walk from the start towards the source: misses, then hits near the source."""
    sx, sy = scenario.starts[0]
    qx, qy = scenario.source.position
    out = []
    for k in range(n):
        f = k / (n - 1)
        xy = (sx + f * (qx - sx), sy + f * (qy - sy))
        out.append((xy, 1.0 if f > 0.6 else 0.0))
    return out


def _run(method: str, scenario) -> list:
    start = scenario.start(1)
    tracker = make_tracker(method, tracker_context(scenario, start),
                           scenario.tracker.params_for(method))
    tracker.reset(start)
    trace = []
    for xy, c in _probes(scenario):
        tracker.update(xy, c)
        trace.append((tracker.next_waypoint(), tracker.estimate(), tracker.sci(),
                      np.array(tracker.belief)))
    return trace


def test_the_surge_plug_in_is_registered():
    assert {"proposed", "cimb", "bessel", "surge"} <= set(available_methods())


@pytest.mark.parametrize("method", METHODS)
def test_declares_name_label_and_parameters(method):
    cls = tracker_class(method)
    assert cls.name == method and isinstance(cls.label, str) and cls.label
    params = getattr(cls, "Params", None)
    if params is not None:
        params()  # every parameter has a default


@pytest.mark.parametrize("scenario_file", SHIPPED)
@pytest.mark.parametrize("method", METHODS)
def test_protocol_promises(method, scenario_file):
    sc = load_scenario(SCENARIOS / scenario_file)
    hx, hy = sc.workspace.half
    shape = (round(sc.workspace.size[1] / sc.workspace.cell),
             round(sc.workspace.size[0] / sc.workspace.cell))
    trace = _run(method, sc)
    for waypoint, estimate, sci, belief in trace:
        assert belief.shape == shape
        assert np.all(np.isfinite(belief)) and belief.min() >= 0.0
        assert belief.sum() == pytest.approx(1.0, abs=1e-9)
        assert all(math.isfinite(v) for v in (*waypoint, *estimate))
        assert -hx <= waypoint[0] <= hx and -hy <= waypoint[1] <= hy
        assert -hx <= estimate[0] <= hx and -hy <= estimate[1] <= hy
        assert sci.width_x_m >= 0 and sci.width_y_m >= 0 and math.isfinite(sci.width_m)
    again = _run(method, sc)
    for (w1, e1, s1, b1), (w2, e2, s2, b2) in zip(trace, again, strict=True):
        assert w1 == w2 and e1 == e2 and s1 == s2
        np.testing.assert_array_equal(b1, b2)


@pytest.mark.parametrize("scenario_file", ["a.yaml", "hard/b.yaml"])
@pytest.mark.parametrize("method", METHODS)
def test_summary_and_decision_leave_the_reports_as_they_are(method, scenario_file):
    """``sci_and_estimate()``, where a method has it, is ``(sci(), estimate())`` to the bit; and
    choosing a waypoint changes neither (the protocol's promise: a session reads them after the
    update, a caller may read them after the decision, and both must see the same values)."""
    sc = load_scenario(SCENARIOS / scenario_file)
    start = sc.start(1)
    tracker = make_tracker(method, tracker_context(sc, start), sc.tracker.params_for(method))
    tracker.reset(start)
    for xy, c in _probes(sc):
        tracker.update(xy, c)
        sci, estimate = tracker.sci(), tracker.estimate()
        if hasattr(tracker, "sci_and_estimate"):
            assert tracker.sci_and_estimate() == (sci, estimate)
        tracker.next_waypoint()
        assert tracker.sci() == sci and tracker.estimate() == estimate


@pytest.mark.parametrize("method", METHODS)
def test_reset_forgets(method):
    sc = load_scenario(SCENARIOS / "a.yaml")
    start = sc.start(1)
    tracker = make_tracker(method, tracker_context(sc, start), sc.tracker.params_for(method))
    fresh = np.array(tracker.belief)
    for xy, c in _probes(sc):
        tracker.update(xy, c)
    tracker.reset(start)
    np.testing.assert_array_equal(np.array(tracker.belief), fresh)


def _coast(scenario) -> np.ndarray:
    """Land on scenario a's grid: a coast along the south edge, a headland in the north-west
    and a breakwater from the east; the walk from start 1 to the source stays on water."""
    ny = round(scenario.workspace.size[1] / scenario.workspace.cell)
    nx = round(scenario.workspace.size[0] / scenario.workspace.cell)
    land = np.zeros((ny, nx), dtype=bool)
    land[:6, :] = True  # south coast (y < -95 m)
    land[35:, :30] = True  # north-west headland
    land[28:31, 60:] = True  # breakwater east of x = 50 m
    return land


@pytest.mark.parametrize("site", ["coast", "harbour"])
@pytest.mark.parametrize("method", METHODS)
def test_no_belief_and_no_waypoint_on_land(method, site):
    """On a site with land (TrackerContext.land), every method keeps its belief and its
    waypoints on water, whatever the probes say; it is handed the measured flow too. Sites: a
    coast drawn on scenario a's grid, and the shipped harbour (its chart from the scenario)."""
    from dataclasses import replace

    if site == "coast":
        sc = load_scenario(SCENARIOS / "a.yaml")
        start = sc.start(1)
        context = replace(tracker_context(sc, start), land=_coast(sc))
    else:
        sc = load_scenario(SCENARIOS / "site" / "harbour.yaml")
        start = sc.start(1)
        context = tracker_context(sc, start)
    land = context.land
    assert land is not None and land.any()
    tracker = make_tracker(method, context, sc.tracker.params_for(method))
    grid = context.grid
    tracker.reset(start)
    assert tracker.belief[land].max() == 0.0
    flow = context.flow_velocity
    for k, (xy, c) in enumerate(_probes(sc)):
        assert not land[grid.cell_of(*xy)]
        tracker.update(xy, c, flow_velocity=(flow[0], flow[1] * (1.0 + 0.1 * (k % 3))))
        waypoint = tracker.next_waypoint()
        belief = np.array(tracker.belief)
        assert belief[land].max() == 0.0, "belief on land"
        assert belief.sum() == pytest.approx(1.0, abs=1e-9)
        assert not land[grid.cell_of(*waypoint)], f"waypoint {waypoint} on land"
    # a boat hugging the breakwater: its candidate window is mostly land
    for xy in ((200.0, 22.5), (240.0, 27.5), (-240.0, 70.0), (10.0, -7.5), (-115.0, -60.0),
               (0.0, 7.5)):
        if land[grid.cell_of(*xy)]:
            continue
        tracker.update(xy, 0.0)
        waypoint = tracker.next_waypoint()
        assert not land[grid.cell_of(*waypoint)], f"waypoint {waypoint} on land"
        assert np.array(tracker.belief)[land].max() == 0.0
