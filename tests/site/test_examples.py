"""The example site of docs/site.md: its generator writes files the example scenario reads."""

from __future__ import annotations

import importlib.util
import shutil

import numpy as np
import pytest

from sourcetrack.config import load_scenario, with_overrides
from sourcetrack.grid import Grid
from sourcetrack.sim.backends import backend_for
from sourcetrack.site import load_site, tracker_grid
from tests.conftest import REPO

EXAMPLES = REPO / "docs" / "examples"


def test_the_example_site_loads_and_makes_a_plume(tmp_path):
    for module in ("xarray", "h5netcdf", "pyproj", "shapely"):
        pytest.importorskip(module)
    spec = importlib.util.spec_from_file_location("make_site_files",
                                                  EXAMPLES / "make_site_files.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    gen.main(tmp_path)
    shutil.copy(EXAMPLES / "site.yaml", tmp_path / "site.yaml")
    sc = load_scenario(tmp_path / "site.yaml")
    site = load_site(sc)
    mask = site.land_mask(tracker_grid(sc))
    g = tracker_grid(sc)
    # the shore south of y = -70 m and the quay (x -30..-10 m) are land, the basin is water
    assert mask[g.y < -70.0].all() and not mask[g.y > -20.0].any()
    quay = (g.x > -30.0) & (g.x < -10.0)
    assert mask[np.ix_((g.y > -70.0) & (g.y < -20.0), quay)].all()
    # the file's current: along the shore, slower near it
    u, v = site.flow.velocity_m_s(0.0, np.array([100.0, 100.0]), np.array([80.0, -60.0]))
    assert u[0] > 0.5 and 0.0 < u[1] < 0.3 and np.allclose(v, 0.0, atol=1e-9)
    short = with_overrides(sc, {"plume.duration": 30.0}, path="site.yaml")
    field = backend_for(short).build(short, None)
    assert field.concentration[-1].max() > 0.1
    # output cells (2.5 m) made only of land solver cells (1.25 m) hold nothing
    fine = site.land.mask(Grid.for_workspace(sc.workspace.size, 1.25))
    ny, nx = field.concentration.shape[1:]
    all_land = fine.reshape(ny, 2, nx, 2).all(axis=(1, 3))
    assert all_land.sum() > 1000 and field.concentration[:, all_land].max() == 0.0
