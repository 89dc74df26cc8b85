"""The puff plume in a site's current: puffs move with the local current and are reflected by
land (docs/site.md says why reflected, not absorbed)."""

from __future__ import annotations

import numpy as np

from sourcetrack.config import load_scenario, parse_scenario
from sourcetrack.sim import backends
from sourcetrack.site import load_site, point_grid
from tests.conftest import SCENARIOS

# a breakwater across the plume's path 40–60 m downstream of the source (flow to the NE)
WALL = [[30.0, 20.0], [60.0, 20.0], [60.0, 70.0], [30.0, 70.0], [30.0, 20.0]]
FAR_ISLAND = [[-240.0, -120.0], [-200.0, -120.0], [-200.0, -90.0], [-240.0, -90.0],
              [-240.0, -120.0]]


def _puff(land=None, flow=None, **plume):
    data = load_scenario(SCENARIOS / "turbulent" / "a.yaml").resolved()
    data["plume"].update(duration=120.0, **plume)
    data["tracker"]["max_time"] = 60.0
    if land is not None:
        data["workspace"]["land"] = land
    if flow is not None:
        data["flow"] = flow
    return parse_scenario(data)


def test_land_out_of_reach_changes_nothing_but_round_off():
    """The site path (per-step current at each puff) against the open-water path: the same
    uniform current, land the plume never reaches."""
    open_water = backends.realise(_puff(), 3)
    with_land = backends.realise(_puff(land=[FAR_ISLAND]), 3)
    assert with_land.attrs.get("land") == "reflecting"
    np.testing.assert_allclose(with_land.pos, open_water.pos, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(with_land.exit_step, open_water.exit_step)


def test_no_puff_centre_is_ever_on_land_and_no_mass_is_lost():
    sc = _puff(land=[WALL])
    site = load_site(sc)
    grid = point_grid(sc)
    mask = site.land.mask(grid)
    hits = 0
    for seed in range(3):
        field = backends.realise(sc, seed)
        xy = field.pos.reshape(-1, 2)
        inside = ((np.abs(xy[:, 0]) < 250.0) & (np.abs(xy[:, 1]) < 125.0))
        ix = np.floor((xy[inside, 0] - grid.x0) / grid.cell_m).astype(int)
        iy = np.floor((xy[inside, 1] - grid.y0) / grid.cell_m).astype(int)
        assert not mask[iy, ix].any()
        # the puffs did reach the wall: some are within a cell of it
        near = (np.abs(xy[:, 0] - 30.0) < 2.0) & (xy[:, 1] > 20.0) & (xy[:, 1] < 70.0)
        hits += int(near.sum())
        # reflected, not absorbed: every puff released is present or left by the edge
        t = 100.0
        assert field.mass_in_domain(t) + np.count_nonzero(
            field.exit_step[: int(field.released_mass(t) / field.puff_mass_kg)]
            <= int(t / field.dt)) * field.puff_mass_kg == field.released_mass(t)
    assert hits > 10


def test_puffs_follow_the_potential_flow_around_the_wall():
    """Without meander or random walk a puff is a particle of the current: it goes round the
    wall instead of piling against it."""
    sc = _puff(land=[WALL], flow={"velocity": [1.2247, 1.2247], "around_land": "potential"},
               meander_speed=0.0, relative_diffusivity=0.0)
    field = backends.realise(sc, 0)
    xy, present = field.centres(110.0)
    oldest = xy[:20][present[:20]]
    # the first puffs are past the wall (beyond its far side or above its top) ...
    assert np.all((oldest[:, 0] > 60.0) | (oldest[:, 1] > 70.0))
    # ... and none is stuck against its face
    stuck = (np.abs(xy[:, 0] - 30.0) < 1.0) & (xy[:, 1] > 25.0) & (xy[:, 1] < 65.0)
    assert not stuck[present].any()


def test_a_kept_realisation_is_built_again_once_a_site_file_is_edited(tmp_path, monkeypatch):
    """A notebook that edits its coast file and runs the same scenario object again gets the
    field of the new coast (``backends.realise_for_trial`` keys on the files' stamps)."""
    import os

    from tests.site.files import write_geojson

    monkeypatch.setattr(backends, "_REALISED", type(backends._REALISED)())
    coast = write_geojson(tmp_path / "coast.geojson", [FAR_ISLAND])
    data = _puff().resolved()
    data["workspace"]["land"] = {"geojson": "coast.geojson"}
    sc = parse_scenario(data, base_dir=str(tmp_path))
    before = backends.realise_for_trial(sc, 3)
    assert backends.realise_for_trial(sc, 3) is before
    write_geojson(coast, [WALL])
    os.utime(coast, ns=(os.stat(coast).st_atime_ns, os.stat(coast).st_mtime_ns + 10**9))
    after = backends.realise_for_trial(sc, 3)
    assert after is not before
    np.testing.assert_array_equal(after.pos, backends.realise(sc, 3).pos)
    assert not np.array_equal(after.pos, before.pos)
