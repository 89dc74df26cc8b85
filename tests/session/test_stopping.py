"""Stop rules against hand-made progress."""

from __future__ import annotations

from sourcetrack.session.stopping import MaxTime, Progress, SciClosed
from sourcetrack.trackers.base import SCI

CLOSED = SCI(0.0, 5.0, 0.0, 10.0)  # widths 5 and 10 m
OPEN = SCI(0.0, 15.0, 0.0, 5.0)


def test_sci_closed_is_the_paper_rule():
    rule = SciClosed(tau_m=10.0)
    assert rule.check(Progress(3, 0, 2.0, CLOSED)).success
    assert rule.check(Progress(3, 0, 2.0, OPEN)) is None


def test_min_hits_holds_a_closed_sci_until_enough_hits():
    rule = SciClosed(tau_m=10.0, min_hits=2)
    assert rule.check(Progress(3, 1, 2.0, CLOSED)) is None
    assert rule.check(Progress(3, 2, 2.0, CLOSED)).success


def test_max_time_counts_updates_from_t0():
    # 600 s at 1 s: updates at t = 0..600, 601 of them; at 0.7 s the last fits at 599.9 s.
    assert MaxTime(600.0, 1.0).max_updates == 601
    assert MaxTime(600.0, 0.2).max_updates == 3001
    assert MaxTime(600.0, 0.7).max_updates == 858
    rule = MaxTime(10.0, 1.0)
    assert rule.check(Progress(10, 0, 9.0, OPEN)) is None
    stop = rule.check(Progress(11, 0, 10.0, OPEN))
    assert stop is not None and not stop.success and stop.reason == "max_time"
