"""A search session from a scenario: the method's context and parameters, the guidance policy
and the stop rules, as a boat's software would set them up from its survey file."""

from __future__ import annotations

from sourcetrack.config import Scenario
from sourcetrack.grid import Grid
from sourcetrack.session.guidance import make_guidance
from sourcetrack.session.session import SearchSession
from sourcetrack.session.stopping import MaxTime, SciClosed
from sourcetrack.trackers import TrackerContext, make_tracker


def tracker_context(scenario: Scenario, start_xy: tuple[float, float]) -> TrackerContext:
    """The public information a tracker is built from (never the true source)."""
    t = scenario.tracker
    return TrackerContext(
        grid=Grid.for_workspace(scenario.workspace.size, scenario.workspace.cell),
        flow_velocity=tuple(scenario.flow.velocity),
        start_xy=(float(start_xy[0]), float(start_xy[1])),
        threshold=scenario.sonde.threshold,
        sonde_interval_s=scenario.sonde.interval,
        candidate_window=t.candidate_window,
        sci_mass=t.sci_mass,
        sci_threshold_m=t.sci_threshold,
        plume_diffusivity_m2_s=scenario.plume.diffusivity,
    )


def build_session(scenario: Scenario, start_xy: tuple[float, float], method: str
                  ) -> SearchSession:
    """The decision side of a trial: tracker, guidance policy and stop rules from a scenario."""
    cfg = scenario.tracker
    tracker = make_tracker(method, tracker_context(scenario, start_xy),
                           scenario.tracker.params_for(method))
    guidance = make_guidance(scenario.guidance.policy, timeout_s=scenario.guidance.timeout)
    stops = [SciClosed(cfg.sci_threshold, cfg.min_hits),
             MaxTime(cfg.max_time, scenario.update_interval_s)]
    return SearchSession(tracker, guidance, stops, threshold=scenario.sonde.threshold)

