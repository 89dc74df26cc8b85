"""Trackers orient by the current the boat measures at each probe.

Worked case: a probe with a hit under a measured flow F updates a tracker built for another
flow G exactly as a tracker built for F would; and a sequence of probes under different flows is
the composition of the single-flow updates. The context's flow, measured, changes nothing."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sourcetrack.grid import Grid
from sourcetrack.trackers.base import TrackerContext, make_tracker

GRID = Grid(40, 30, 5.0)
EAST, NORTH = (1.0, 0.0), (0.0, 0.5)
ORIENTING = ["proposed", "cimb", "proposed_predictive", "bessel", "space_aware_infotaxis",
             "entrotaxis", "surge_cast", "surge_spiral", "spiral"]


def _context(flow) -> TrackerContext:
    return TrackerContext(grid=GRID, flow_velocity=flow, start_xy=(10.0, 10.0), threshold=0.1,
                          sonde_interval_s=1.0, plume_diffusivity_m2_s=0.5)


PROBES = [((12.5, 12.5), 1.0), ((17.5, 12.5), 0.0), ((22.5, 17.5), 1.0), ((27.5, 22.5), 0.0)]


@pytest.mark.parametrize("method", ORIENTING)
def test_a_measured_flow_is_the_flow_the_tracker_uses(method):
    built_for_north = make_tracker(method, _context(NORTH))
    built_for_east = make_tracker(method, _context(EAST))
    for xy, c in PROBES:
        built_for_north.update(xy, c)
        built_for_east.update(xy, c, flow_velocity=NORTH)
    np.testing.assert_array_equal(np.array(built_for_north.belief),
                                  np.array(built_for_east.belief))
    if method != "spiral":  # its square spiral was laid out at reset, from the context's flow
        assert built_for_north.next_waypoint() == built_for_east.next_waypoint()


@pytest.mark.parametrize("method", ORIENTING + ["particle_filter"])
def test_measuring_the_contexts_flow_changes_nothing(method):
    a = make_tracker(method, _context(EAST))
    b = make_tracker(method, _context(EAST))
    for xy, c in PROBES:
        a.update(xy, c)
        b.update(xy, c, flow_velocity=EAST)
        assert a.next_waypoint() == b.next_waypoint()
    np.testing.assert_array_equal(np.array(a.belief), np.array(b.belief))


def test_a_hit_raises_the_belief_upstream_of_the_measured_flow():
    """Proposed, one hit at the centre cell: the cell upstream of the measured flow gains most,
    for a flow east (upstream: west) and for a flow north (upstream: south)."""
    for flow, upstream, downstream in ((EAST, (0, -1), (0, 1)), (NORTH, (-1, 0), (1, 0))):
        tr = make_tracker("proposed", _context(EAST))
        iy, ix = GRID.cell_of(2.5, 2.5)
        tr.update((2.5, 2.5), 1.0, flow_velocity=flow)
        b = np.array(tr.belief)
        up = b[iy + upstream[0], ix + upstream[1]]
        down = b[iy + downstream[0], ix + downstream[1]]
        assert up > 10 * down


def test_probes_under_changing_flows_compose():
    """Proposed: hit under F, then hit under G == a tracker for F's first update, restored into
    a tracker for G for the second (set_state), bit for bit."""
    moving = make_tracker("proposed", _context(EAST))
    moving.update(PROBES[0][0], 1.0, flow_velocity=NORTH)
    moving.update(PROBES[2][0], 1.0, flow_velocity=EAST)
    first = make_tracker("proposed", _context(NORTH))
    first.update(PROBES[0][0], 1.0)
    second = make_tracker("proposed", _context(EAST))
    second.set_state(np.array(first.belief), first.last_hit_xy, first.position_xy)
    second.update(PROBES[2][0], 1.0)
    np.testing.assert_allclose(np.array(moving.belief), np.array(second.belief), rtol=1e-12,
                               atol=0)


def test_slack_water_keeps_the_last_direction():
    a = make_tracker("proposed", _context(EAST))
    b = make_tracker("proposed", _context(EAST))
    a.update((12.5, 12.5), 1.0, flow_velocity=(0.0, 0.0))
    b.update((12.5, 12.5), 1.0)
    np.testing.assert_array_equal(np.array(a.belief), np.array(b.belief))


def test_reset_restores_the_contexts_flow():
    tr = make_tracker("proposed", _context(EAST))
    fresh = make_tracker("proposed", _context(EAST))
    tr.update((12.5, 12.5), 1.0, flow_velocity=NORTH)
    tr.reset((10.0, 10.0))
    for t in (tr, fresh):
        t.update((12.5, 12.5), 1.0)
    np.testing.assert_array_equal(np.array(tr.belief), np.array(fresh.belief))


def test_bessel_rounds_an_off_grid_flow_to_the_meter_resolution():
    exact = make_tracker("bessel", _context((0.5, 0.25)))
    measured = make_tracker("bessel", _context(EAST))
    measured.update((12.5, 12.5), 1.0, flow_velocity=(0.5004, 0.2499))
    exact.update((12.5, 12.5), 1.0)
    np.testing.assert_allclose(np.array(measured.belief), np.array(exact.belief), rtol=1e-12)
    assert replace(_context(EAST)).land is None
