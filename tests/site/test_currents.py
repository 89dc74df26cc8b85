"""Current files (``flow.file``): reading, interpolation, land from NaN, keys, bad input."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from sourcetrack.config import load_scenario
from sourcetrack.errors import InputError
from sourcetrack.sim.backends import backend_for
from sourcetrack.sim.store import plume_key
from sourcetrack.site import load_site
from tests.conftest import REPO
from tests.site.files import scenario_file, uniform_currents, write_currents

pytest.importorskip("xarray")
pytest.importorskip("h5netcdf")


def _build(path):
    sc = load_scenario(path)
    return sc, backend_for(sc).build(sc, None)


def test_a_uniform_file_gives_the_plume_of_the_same_velocity(tmp_path):
    uniform_currents(tmp_path / "currents.nc", 1.2247, 0.6)
    _, ref = _build(scenario_file(tmp_path, "v.yaml"))
    sc, got = _build(scenario_file(tmp_path, "f.yaml", flow={"file": "currents.nc"}))
    assert sc.flow.kind == "file" and got.attrs.get("flow") == "field"
    peak = float(ref.concentration.max())
    assert peak > 0.01
    assert np.max(np.abs(got.concentration - ref.concentration)) <= 1e-9 * peak


def test_bilinear_in_space_linear_in_time(tmp_path):
    x = np.array([-110.0, 0.0, 110.0])
    y = np.array([-60.0, 60.0])
    u0 = np.array([[0.0, 1.0, 2.0], [0.0, 1.0, 2.0]])  # u = 1 + x/110 at t = 0
    u = np.stack([u0, 2 * u0])  # doubled at t = 100 s
    v = np.zeros_like(u)
    write_currents(tmp_path / "c.nc", u, v, x=x, y=y, time=np.array([0.0, 100.0]))
    sc = load_scenario(scenario_file(tmp_path, flow={"file": "c.nc"}))
    flow = load_site(sc).flow
    assert not flow.steady and not flow.uniform
    uu, vv = flow.velocity_m_s(50.0, np.array([55.0, -55.0]), np.array([0.0, 10.0]))
    np.testing.assert_allclose(uu, [1.5 * 1.5, 1.5 * 0.5])
    np.testing.assert_allclose(vv, 0.0)
    assert flow.velocity_m_s(500.0, 55.0, 0.0)[0] == pytest.approx(3.0)  # held after the end


def test_dated_time_axis_with_a_start_time(tmp_path):
    t = np.array(["2024-06-01T00:00", "2024-06-01T00:10"], dtype="datetime64[ns]")
    x, y = np.array([-110.0, 110.0]), np.array([-60.0, 60.0])
    u = np.stack([np.full((2, 2), 1.0), np.full((2, 2), 2.0)])
    write_currents(tmp_path / "c.nc", u, 0 * u, x=x, y=y, time=t)
    sc = load_scenario(scenario_file(tmp_path, flow={"file": "c.nc",
                                                     "start_time": "2024-06-01T00:05:00"}))
    flow = load_site(sc).flow
    assert flow.velocity_m_s(0.0, 0.0, 0.0)[0] == pytest.approx(1.5)
    assert flow.velocity_m_s(300.0, 0.0, 0.0)[0] == pytest.approx(2.0)


def test_lon_lat_file_projected_about_the_origin(tmp_path):
    pytest.importorskip("pyproj")
    lon0, lat0 = 4.0, 52.0
    dlon = 150.0 / (111_320.0 * np.cos(np.radians(lat0)))  # about 150 m
    dlat = 100.0 / 110_540.0
    lon = lon0 + np.linspace(-dlon, dlon, 7)
    lat = lat0 + np.linspace(-dlat, dlat, 5)
    u = np.tile(np.linspace(0.0, 1.2, 7), (5, 1))  # u grows eastwards, 0.2 per lon node
    write_currents(tmp_path / "c.nc", u, np.full_like(u, 0.3), x=lon, y=lat, lonlat=True)
    sc = load_scenario(scenario_file(tmp_path, flow={"file": "c.nc", "crs": "EPSG:4326",
                                                     "origin": [lon0, lat0]}))
    uu, vv = load_site(sc).flow.velocity_m_s(0.0, np.array([0.0, 50.0]), np.array([0.0, 0.0]))
    np.testing.assert_allclose(uu, [0.6, 0.6 + 0.4 * 50.0 / 100.0], atol=2e-3)
    np.testing.assert_allclose(vv, 0.3)


def test_longitudes_without_a_crs_are_refused(tmp_path):
    write_currents(tmp_path / "c.nc", np.ones((2, 2)), np.ones((2, 2)), x=[3.9, 4.1],
                   y=[51.9, 52.1], lonlat=True)
    with pytest.raises(InputError) as err:
        load_scenario(scenario_file(tmp_path, flow={"file": "c.nc"}))
    assert err.value.field == "flow.crs" and "longitude" in str(err.value)


def test_land_from_the_files_nan_cells(tmp_path):
    x = np.arange(-110.0, 111.0, 10.0)
    y = np.arange(-60.0, 61.0, 10.0)
    u = np.full((len(y), len(x)), 1.0)
    u[:, x >= 50.0] = np.nan  # land east of x = 45 (nearest node)
    write_currents(tmp_path / "c.nc", u, np.where(np.isnan(u), np.nan, 0.0), x=x, y=y)
    sc = load_scenario(scenario_file(tmp_path, flow={"file": "c.nc"},
                                     workspace__land={"from_currents": True},
                                     starts=[[0.0, 30.0]]))
    site = load_site(sc)
    from sourcetrack.site import tracker_grid

    mask = site.land_mask(tracker_grid(sc))
    g = tracker_grid(sc)
    np.testing.assert_array_equal(mask[0], g.x > 45.0)
    # a start on a NaN cell is refused, naming the start
    with pytest.raises(InputError) as err:
        load_scenario(scenario_file(tmp_path, "bad.yaml", flow={"file": "c.nc"},
                                    workspace__land={"from_currents": True},
                                    starts=[[60.0, 30.0]]))
    assert err.value.field == "starts.0" and "on land" in str(err.value)


@pytest.mark.parametrize(("flow", "field", "needle"), [
    ({"file": "c.nc"}, "flow.variables.u", "eastward_sea_water_velocity"),
    ({"file": "c.nc", "variables": {"u": "uo"}}, "flow.variables.v", "northward_sea_water"),
    ({"file": "c.nc", "variables": {"u": "nope", "v": "vo"}}, "flow.variables.u", "'nope'"),
    ({"file": "missing.nc"}, "flow.file", "does not exist"),
])
def test_a_file_without_the_needed_variables_is_a_one_line_error(tmp_path, flow, field, needle):
    uniform_currents(tmp_path / "c.nc", 1.0, 0.0, names=("uo", "vo"), standard=False)
    path = scenario_file(tmp_path, flow=flow)
    with pytest.raises(InputError) as err:
        load_scenario(path)
    assert err.value.field == field and needle in str(err.value), str(err.value)
    assert str(path) in str(err.value)


def test_named_variables_are_read(tmp_path):
    uniform_currents(tmp_path / "c.nc", 0.5, -0.25, names=("uo", "vo"), standard=False)
    sc = load_scenario(scenario_file(tmp_path, flow={"file": "c.nc",
                                                     "variables": {"u": "uo", "v": "vo"}}))
    assert load_site(sc).flow.velocity_m_s(0.0, 3.0, 4.0) == (pytest.approx(0.5),
                                                             pytest.approx(-0.25))


def test_a_file_that_does_not_cover_the_workspace_or_the_run(tmp_path):
    uniform_currents(tmp_path / "small.nc", 1.0, 0.0, half=(50.0, 60.0))
    with pytest.raises(InputError) as err:
        load_scenario(scenario_file(tmp_path, flow={"file": "small.nc"}))
    assert err.value.field == "flow.file" and "cover the workspace" in str(err.value)
    x, y = np.array([-110.0, 110.0]), np.array([-60.0, 60.0])
    write_currents(tmp_path / "short.nc", np.ones((2, 2, 2)), np.zeros((2, 2, 2)), x=x, y=y,
                   time=np.array([0.0, 20.0]))
    with pytest.raises(InputError) as err:
        load_scenario(scenario_file(tmp_path, flow={"file": "short.nc"}))  # duration 40 s
    assert err.value.field == "flow.start_time" and "0 .. 40 s" in str(err.value)


def test_the_cli_says_it_in_one_line_and_exits_2(tmp_path):
    uniform_currents(tmp_path / "c.nc", 1.0, 0.0, names=("uo", "vo"), standard=False)
    path = scenario_file(tmp_path, flow={"file": "c.nc"})
    proc = subprocess.run([sys.executable, "-m", "sourcetrack.cli", "simulate", str(path),
                           "--out", str(tmp_path / "plumes")], capture_output=True, text=True,
                          timeout=300, cwd=REPO)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "flow.variables.u" in lines[0] and "c.nc" in lines[0]
    assert "Traceback" not in proc.stderr and not (tmp_path / "plumes").exists()


def test_the_plume_key_follows_the_files_content(tmp_path):
    nc = uniform_currents(tmp_path / "c.nc", 1.0, 0.0)
    path = scenario_file(tmp_path, flow={"file": "c.nc"})
    key = plume_key(load_scenario(path))
    assert plume_key(load_scenario(path)) == key
    uniform_currents(nc, 1.1, 0.0)  # same name, other values
    assert plume_key(load_scenario(path)) != key


def test_a_projected_crs_is_shifted_to_the_origin(tmp_path):
    pytest.importorskip("pyproj")
    x0, y0 = 594_000.0, 5_757_000.0  # UTM 31N metres
    x = x0 + np.arange(-120.0, 121.0, 40.0)
    y = y0 + np.arange(-80.0, 81.0, 40.0)
    u = np.tile((x - x0) / 100.0, (len(y), 1))  # u = local x / 100
    write_currents(tmp_path / "c.nc", u, np.zeros_like(u), x=x, y=y)
    sc = load_scenario(scenario_file(tmp_path, flow={"file": "c.nc", "crs": "EPSG:32631",
                                                     "origin": [x0, y0]}))
    uu, _ = load_site(sc).flow.velocity_m_s(0.0, np.array([-50.0, 30.0]), np.array([0.0, 5.0]))
    np.testing.assert_allclose(uu, [-0.5, 0.3])
    with pytest.raises(InputError) as err:  # a CRS in feet is refused
        load_scenario(scenario_file(tmp_path, "ft.yaml", flow={
            "file": "c.nc", "crs": "EPSG:2229", "origin": [x0, y0]}))
    assert err.value.field == "flow.crs" and "not metres" in str(err.value)
