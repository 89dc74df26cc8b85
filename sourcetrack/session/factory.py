"""A search session from a scenario: the method's context and parameters, the guidance policy
and the stop rules, as a boat's software would set them up from its survey file."""

from __future__ import annotations

import numpy as np

from sourcetrack.config import NO_EXPLORATION, Scenario
from sourcetrack.grid import Grid
from sourcetrack.session.behaviours.base import Area, make_behaviour
from sourcetrack.session.guidance import make_guidance
from sourcetrack.session.navigation import Navigator
from sourcetrack.session.session import SearchSession
from sourcetrack.session.stopping import MaxTime, SciClosed
from sourcetrack.session.switching import BehaviourSwitch
from sourcetrack.trackers import TrackerContext, make_tracker


def site_chart(scenario: Scenario, start_xy: tuple[float, float]
               ) -> tuple[tuple[float, float], np.ndarray | None]:
    """What a survey team knows of a site before launch: the current measured at the start
    when the boat is launched, and the nautical chart's land on the tracker grid (cell centres
    on land; None for open water). Open water with one constant current: that current."""
    if scenario.workspace.land is None and scenario.flow.kind == "uniform":
        return tuple(scenario.flow.velocity), None
    from sourcetrack.site import load_site, tracker_grid

    site = load_site(scenario)
    u, v = site.flow.velocity_m_s(scenario.vehicle.launch_plume_age, *start_xy)
    land = None if site.land.empty else np.asarray(site.land_mask(tracker_grid(scenario)))
    return (float(u), float(v)), land


def tracker_context(scenario: Scenario, start_xy: tuple[float, float]) -> TrackerContext:
    """The public information a tracker is built from (never the true source)."""
    t = scenario.tracker
    flow, land = site_chart(scenario, start_xy)
    return TrackerContext(
        grid=Grid.for_workspace(scenario.workspace.size, scenario.workspace.cell),
        flow_velocity=flow,
        start_xy=(float(start_xy[0]), float(start_xy[1])),
        threshold=scenario.sonde.threshold,
        sonde_interval_s=scenario.sonde.interval,
        candidate_window=t.candidate_window,
        sci_mass=t.sci_mass,
        sci_threshold_m=t.sci_threshold,
        plume_diffusivity_m2_s=scenario.plume.diffusivity,
        land=land,
    )


def build_session(scenario: Scenario, start_xy: tuple[float, float], method: str
                  ) -> SearchSession:
    """The decision side of a trial: tracker, guidance policy and stop rules from a scenario."""
    cfg = scenario.tracker
    context = tracker_context(scenario, start_xy)
    tracker = make_tracker(method, context, scenario.tracker.params_for(method))
    guidance = make_guidance(scenario.guidance.policy, timeout_s=scenario.guidance.timeout)
    behaviours = build_behaviours(scenario, start_xy)
    min_hits = cfg.min_hits
    if scenario.search.active:
        # a search with behaviours stops on the SCI only once it has seen the plume: a belief
        # shaped by misses alone can close far from the source (docs/exploration.md)
        min_hits = max(min_hits, 1)
    stops = [SciClosed(cfg.sci_threshold, min_hits),
             MaxTime(cfg.max_time, scenario.update_interval_s)]
    navigator = None
    if context.land is not None and context.land.any():
        navigator = Navigator(context.grid, context.land, margin_cells=1)
    return SearchSession(tracker, guidance, stops, threshold=scenario.sonde.threshold,
                         behaviours=behaviours, navigator=navigator)


def search_area(scenario: Scenario, start_xy: tuple[float, float] | None = None) -> Area:
    """What the behaviours may know: the workspace bounds and the measured flow (on a site:
    at the start, ``start_xy``, default the first); legs end a tracker cell inside the edge."""
    flow = tuple(scenario.flow.velocity) if scenario.flow.velocity is not None else None
    on_land = None
    if scenario.flow.kind != "uniform" or scenario.workspace.land is not None:
        flow, land = site_chart(scenario, start_xy if start_xy is not None else scenario.start(1))
        if land is not None:
            grid = Grid.for_workspace(scenario.workspace.size, scenario.workspace.cell)

            def on_land(xy: tuple[float, float]) -> bool:
                return bool(land[grid.cell_of(*xy)])
    return Area(half=scenario.workspace.half, flow_velocity=flow,
                margin=scenario.workspace.cell, on_land=on_land)


def build_behaviours(scenario: Scenario, start_xy: tuple[float, float] | None = None
                     ) -> BehaviourSwitch | None:
    """The ``search:`` section's behaviours around the tracker; None for the paper's search."""
    search = scenario.search
    if not search.active:
        return None
    area = search_area(scenario, start_xy)
    explore = None
    if search.explore != NO_EXPLORATION:
        explore = make_behaviour(search.explore, area, search.params_for(search.explore))
    reacquire = None
    if search.reacquire_after is not None:
        reacquire = make_behaviour("cast", area, search.params_for("cast"))
    return BehaviourSwitch(explore, reacquire, search.reacquire_after,
                           arrive_m=scenario.guidance.acceptance_radius)

