"""The search session with a scripted tracker: hits, guidance, stop order; and its isolation."""

from __future__ import annotations

import numpy as np

from sourcetrack.observation import Observation
from sourcetrack.session import MaxTime, SciClosed, SearchSession
from sourcetrack.session.guidance import OnArrival
from sourcetrack.trackers.base import SCI


class Script:
    """A tracker whose SCI width follows a list; records what it is told."""

    name = "script"

    def __init__(self, widths):
        self.widths = list(widths)
        self.updates, self.resets, self.asked = [], [], 0

    def reset(self, xy):
        self.resets.append(xy)

    def update(self, xy, c, flow_velocity=None):
        self.updates.append((xy, c))

    def next_waypoint(self):
        self.asked += 1
        return (float(self.asked), 0.0)

    def estimate(self):
        return (0.0, 0.0)

    def sci(self):
        w = self.widths[min(len(self.updates), len(self.widths)) - 1]
        return SCI(0.0, w, 0.0, 0.0)

    @property
    def belief(self):
        return np.ones((2, 2)) / 4


def o(t, c=0.0, new=True, arrived=False):
    return Observation(t, (t, 0.0), c, t, new, (1.0, 0.0), arrived)


def test_hits_count_new_probes_only_and_stop_when_sci_closes():
    tr = Script([100, 100, 100, 5])
    s = SearchSession(tr, OnArrival(60.0), [SciClosed(10.0, min_hits=1), MaxTime(100.0, 1.0)],
                      threshold=0.1)
    s.start((7.0, 8.0))
    assert tr.resets == [(7.0, 8.0)]
    d = s.observe(o(0.0, c=0.5))
    assert d.waypoint == (1.0, 0.0) and d.stop is None and s.hits == 1
    d = s.observe(o(1.0, c=0.5, new=False))  # the same probe again: not a second hit
    assert s.hits == 1 and d.waypoint is None  # on arrival: keep the waypoint
    d = s.observe(o(2.0, arrived=True))
    assert d.waypoint == (2.0, 0.0)
    d = s.observe(o(3.0))
    assert d.stop is not None and d.stop.success and d.waypoint is None
    assert s.updates == 4 and len(tr.updates) == 4


def test_max_time_stops_without_a_waypoint():
    s = SearchSession(Script([100]), OnArrival(60.0), [SciClosed(10.0), MaxTime(2.0, 1.0)], 0.1)
    s.start((0.0, 0.0))
    assert s.observe(o(0.0)).stop is None
    assert s.observe(o(1.0)).stop is None
    d = s.observe(o(2.0))
    assert d.stop is not None and not d.stop.success and d.waypoint is None


class Summarising(Script):
    """A scripted tracker that also offers ``sci_and_estimate()`` (counted), with a moving
    estimate."""

    def __init__(self, widths):
        super().__init__(widths)
        self.summaries = 0

    def estimate(self):
        return (float(len(self.updates)), 1.0)

    def sci_and_estimate(self):
        self.summaries += 1
        return self.sci(), self.estimate()


def test_the_estimate_after_each_update_is_kept_only_when_asked_for():
    for tracker, summaries in ((Script([100]), None), (Summarising([100]), 3)):
        s = SearchSession(tracker, OnArrival(60.0), [MaxTime(10.0, 1.0)], 0.1,
                          report_estimate=True)
        s.start((0.0, 0.0))
        assert s.estimate_after_update is None
        for t in range(3):
            s.observe(o(float(t)))
            assert s.estimate_after_update == tracker.estimate()
        assert getattr(tracker, "summaries", None) == summaries  # one call for both
        s.start((0.0, 0.0))
        assert s.estimate_after_update is None
    quiet = Summarising([100])
    s = SearchSession(quiet, OnArrival(60.0), [MaxTime(10.0, 1.0)], 0.1)
    s.start((0.0, 0.0))
    s.observe(o(0.0))
    assert s.estimate_after_update is None and quiet.summaries == 0
