"""The search session: the decision side of a survey, as a boat would run it.

``SearchSession`` turns observations into decisions with three plug-in parts: a tracker (the
belief and its information criterion), a guidance policy (when to ask for a new waypoint) and stop
rules (when the search is over). It knows nothing of the simulator: a ROS node or a MAVLink bridge
calls it exactly as ``run_trial`` does::

    session.start(configured_start_xy)
    while True:
        decision = session.observe(observation)     # from the boat's sensors
        if decision.stop is not None: break
        if decision.waypoint is not None: send it to the autopilot

On a site with land (a ``Navigator`` from the chart) the session plans: the goal the tracker or
a behaviour chooses is reached by legs around land (``session.navigation``), commanded one at a
time; the next leg follows when the autopilot reports the last one reached. A goal on land, or
one no water route reaches, is refused: the boat keeps its last waypoint and the decision says
why (``Decision.refused``). Without land nothing of this runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sourcetrack.observation import Observation
from sourcetrack.session.guidance import GuidancePolicy
from sourcetrack.session.navigation import Navigator
from sourcetrack.session.stopping import Progress, Stop, StopRule
from sourcetrack.session.switching import TRACK, BehaviourSwitch
from sourcetrack.trackers.base import SCI, Tracker, is_hit


def takes_measured_flow(tracker: Tracker) -> bool:
    """Whether ``tracker.update`` takes the ``flow_velocity`` keyword (every built-in does; a
    plug-in written before it existed does not, and is called as it was)."""
    import inspect

    try:
        params = inspect.signature(tracker.update).parameters.values()
    except (TypeError, ValueError):
        return False
    return any(p.name == "flow_velocity" or p.kind is inspect.Parameter.VAR_KEYWORD
               for p in params)


@dataclass(frozen=True)
class Decision:
    waypoint: tuple[float, float] | None  # a new waypoint to command, or None: keep the last
    stop: Stop | None  # the search is over
    sci: SCI  # after this update
    refused: str | None = None  # why the goal chosen now was not commanded (on land, unreachable)


class SearchSession:
    def __init__(
        self,
        tracker: Tracker,
        guidance: GuidancePolicy,
        stop_rules: list[StopRule],
        threshold: float,
        behaviours: BehaviourSwitch | None = None,
        navigator: Navigator | None = None,
        report_estimate: bool = False,
    ) -> None:
        """``behaviours``: exploration and re-acquisition around the tracker (None: the
        paper's search, the tracker steers throughout); ``navigator``: routes around land
        (None: open water, every goal is commanded as it is); ``report_estimate``: keep the
        tracker's estimate after each update in ``estimate_after_update`` (for a log or a
        display), read with the SCI in one call when the tracker offers ``sci_and_estimate()``."""
        self.report_estimate = report_estimate
        self.estimate_after_update: tuple[float, float] | None = None
        self.navigator = navigator
        self._tell_flow = takes_measured_flow(tracker)
        self.tracker = tracker
        self._sci_and_estimate = getattr(tracker, "sci_and_estimate", None)  # optional, one call
        self.behaviours = behaviours
        self.guidance = guidance
        self.stop_rules = list(stop_rules)
        self.threshold = float(threshold)
        self.updates = 0
        self.hits = 0
        self.first_hit_s: float | None = None  # probe time of the first hit (None: none yet)
        self.waypoint: tuple[float, float] | None = None  # commanded: the goal or a leg to it
        self.goal: tuple[float, float] | None = None  # what the tracker or a behaviour chose
        self._legs: list[tuple[float, float]] = []  # the route's legs after the commanded one
        self.refusals = 0
        self._waypoint_set_s = 0.0

    def start(self, start_xy: tuple[float, float]) -> None:
        """Begin a search; the last hit starts at the *configured* start (docs/method.md §4)."""
        self.tracker.reset((float(start_xy[0]), float(start_xy[1])))
        self.updates = self.hits = 0
        self.estimate_after_update = None
        self.first_hit_s = None
        self.waypoint = None
        self.goal = None
        self._legs = []
        self.refusals = 0
        self._waypoint_set_s = 0.0
        if self.behaviours is not None:
            self.behaviours.start((float(start_xy[0]), float(start_xy[1])))

    @property
    def behaviour(self) -> str:
        """The behaviour steering the boat: track, reacquire, or an exploration's name."""
        return TRACK if self.behaviours is None else self.behaviours.label

    def is_hit(self, concentration: float) -> bool:
        return is_hit(concentration, self.threshold)

    def observe(self, obs: Observation) -> Decision:
        """Fold in the newest probe, then decide: stop, a new waypoint, or keep going."""
        if self._tell_flow:
            self.tracker.update(obs.position_xy, obs.concentration,
                                flow_velocity=obs.flow_velocity)
        else:  # a method written before the argument: it keeps its context's flow
            self.tracker.update(obs.position_xy, obs.concentration)
        self.updates += 1
        hit = obs.new_probe and is_hit(obs.concentration, self.threshold)
        if hit:
            self.hits += 1
            if self.first_hit_s is None:
                self.first_hit_s = float(obs.probe_t_s)
        handover = False
        if self.behaviours is not None:
            handover = self.behaviours.after(obs, hit)
        if not self.report_estimate:
            sci = self.tracker.sci()
        elif self._sci_and_estimate is not None:
            sci, self.estimate_after_update = self._sci_and_estimate()
        else:
            sci, self.estimate_after_update = self.tracker.sci(), self.tracker.estimate()
        progress = Progress(self.updates, self.hits, obs.t_s, sci)
        for rule in self.stop_rules:
            stop = rule.check(progress)
            if stop is not None:
                return Decision(None, stop, sci)
        if self.behaviours is not None and self.behaviours.plan is not None:
            goal = self.behaviours.waypoint(obs, self.goal)
            return self._command(goal, obs, sci)
        if self._legs and obs.arrived:  # a leg of the route reached: on to the next
            self.waypoint = self._legs.pop(0)
            return Decision(self.waypoint, None, sci)
        age = None if self.goal is None or handover else obs.t_s - self._waypoint_set_s
        if not self.guidance.wants_waypoint(obs, age):
            return Decision(None, None, sci)
        return self._command(self.tracker.next_waypoint(), obs, sci)

    def _command(self, goal: tuple[float, float], obs: Observation, sci: SCI) -> Decision:
        """Command ``goal`` (open water), or the first leg of a route to it around land."""
        if self.navigator is None:
            self.goal = self.waypoint = goal
            self._waypoint_set_s = obs.t_s
            return Decision(goal, None, sci)
        gx, gy = float(goal[0]), float(goal[1])
        if self.navigator.on_land((gx, gy)):
            return self._refuse(f"waypoint ({gx:.1f}, {gy:.1f}) m is on land", sci)
        legs = self.navigator.route(obs.position_xy, (gx, gy))
        if legs is None:
            return self._refuse(f"no water route reaches waypoint ({gx:.1f}, {gy:.1f}) m", sci)
        self.goal = (gx, gy)
        self.waypoint, self._legs = legs[0], legs[1:]
        self._waypoint_set_s = obs.t_s
        return Decision(self.waypoint, None, sci)

    def _refuse(self, reason: str, sci: SCI) -> Decision:
        self.refusals += 1
        return Decision(None, None, sci, refused=f"{reason}: refused, keeping the last waypoint")

    def estimate(self) -> tuple[float, float]:
        return self.tracker.estimate()

    @property
    def belief(self) -> np.ndarray:
        return self.tracker.belief
