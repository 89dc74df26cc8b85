"""Land: the closing rule, rasterisation on any grid, GeoJSON coasts, and the refusals."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from sourcetrack.config import load_scenario
from sourcetrack.errors import InputError
from sourcetrack.grid import Grid
from sourcetrack.site import load_site, tracker_grid
from sourcetrack.site.geometry import check_polygon, points_in_land, rasterise
from sourcetrack.site.land import open_faces
from tests.conftest import REPO
from tests.site.files import scenario_file, write_geojson

SQUARE = [[20.0, -50.0], [40.0, -50.0], [40.0, 10.0], [20.0, 10.0], [20.0, -50.0]]


@pytest.mark.parametrize(("ring", "needle"), [
    ([[0, 0], [10, 0], [10, 10], [0, 10]], "does not close"),
    ([[0, 0], [10, 0], [0, 0]], "does not close"),
    ([[0, 0], [10, 0], [10, 0], [0, 0]], "does not close"),  # 2 distinct vertices
    ([[0, 0], [10, 10], [10, 0], [0, 10], [0, 0]], "self-intersecting"),
    ([[0, 0], [5, 0], [10, 0], [0, 0]], "zero area"),
])
def test_the_closing_rule(ring, needle):
    assert needle in (check_polygon(ring) or "")


def test_a_closed_simple_ring_passes():
    assert check_polygon(SQUARE) is None
    assert check_polygon([[0, 0], [10, 0], [10, 0], [10, 10], [0, 0]]) is None  # repeats ok


def test_rasterise_agrees_with_the_point_test_on_any_grid():
    theta = np.linspace(0, 2 * np.pi, 50)
    star = np.column_stack([(20 + 8 * np.cos(5 * theta)) * np.cos(theta),
                            (20 + 8 * np.sin(5 * theta)) * np.sin(theta)])
    star[-1] = star[0]
    hole = np.array([[-3, -3], [3, -3], [3, 3], [-3, 3], [-3, -3]], float)
    polygons = [[star, hole]]
    for cell in (5.0, 1.25, 0.7):
        g = Grid.for_workspace((70.0, 70.0), cell) if cell != 0.7 else Grid(100, 100, 0.7)
        yy, xx = np.meshgrid(g.y, g.x, indexing="ij")
        np.testing.assert_array_equal(rasterise(polygons, g.x, g.y),
                                      points_in_land(polygons, xx, yy))
    g = Grid(100, 100, 0.7)
    m = rasterise(polygons, g.x, g.y)
    assert not m[50, 50] and m.sum() * 0.49 == pytest.approx(
        abs(0.5 * np.sum(star[:-1, 0] * star[1:, 1] - star[1:, 0] * star[:-1, 1])) - 36, rel=0.05)


def test_faces_are_closed_next_to_land():
    mask = np.zeros((3, 4), dtype=bool)
    mask[1, 2] = True
    fx, fy = open_faces(mask)
    assert fx.shape == (3, 5) and fy.shape == (4, 4)
    assert not fx[1, 2] and not fx[1, 3] and fx[1, 1] and fx[1, 4]
    assert not fy[1, 2] and not fy[2, 2] and fy[0, 2] and fy[3, 2]
    mask[0, 0] = True  # land at the west edge closes that edge face
    assert not open_faces(mask)[0][0, 0]


def test_inline_land_on_the_tracker_grid(tmp_path):
    sc = load_scenario(scenario_file(tmp_path, workspace__land=[SQUARE]))
    mask = load_site(sc).land_mask(tracker_grid(sc))
    assert mask.sum() == 4 * 12  # 20 m × 60 m of 5 m cells
    assert bool(load_site(sc).land.contains(30.0, 0.0)) and not load_site(sc).land.contains(
        45.0, 0.0)


def test_a_geojson_coast_is_the_inline_land(tmp_path):
    pytest.importorskip("shapely")
    write_geojson(tmp_path / "coast.geojson", [SQUARE], name="quay")
    a = load_scenario(scenario_file(tmp_path, "a.yaml", workspace__land=[SQUARE]))
    b = load_scenario(scenario_file(tmp_path, "b.yaml",
                                    workspace__land={"geojson": "coast.geojson"}))
    g = Grid.for_workspace((200.0, 100.0), 1.25)
    np.testing.assert_array_equal(load_site(a).land.mask(g), load_site(b).land.mask(g))


@pytest.mark.parametrize(("rings", "needle"), [
    ([SQUARE[:-1]], "does not close"),
    ([[[0, 0], [10, 10], [10, 0], [0, 10], [0, 0]]], "Self-intersection"),
])
def test_a_bad_geojson_coast_is_one_line(tmp_path, rings, needle):
    pytest.importorskip("shapely")
    write_geojson(tmp_path / "coast.geojson", rings)
    with pytest.raises(InputError) as err:
        load_scenario(scenario_file(tmp_path, workspace__land={"geojson": "coast.geojson"}))
    assert err.value.field == "workspace.land.geojson" and needle in str(err.value)
    assert "coast.geojson" in str(err.value)


@pytest.mark.parametrize(("sections", "field", "needle"), [
    ({"workspace__land": [SQUARE[:-1]]}, "workspace.land.0", "does not close"),
    ({"workspace__land": [SQUARE], "starts": [[60.0, 30.0], [30.0, 0.0]]}, "starts.1",
     "on land"),
    ({"workspace__land": [SQUARE], "source": {"position": [30.0, -20.0], "rate": 1.0}},
     "source.position", "on land"),
    ({"workspace__land": [[[-101, -51], [101, -51], [101, 51], [-101, 51], [-101, -51]]]},
     "workspace.land", "whole workspace"),
    ({"workspace__land": {"from_currents": True}}, "workspace.land.from_currents",
     "needs flow.file"),
    ({"flow": {"velocity": [1.0, 0.0], "tidal": {"major_m_s": 1.0}}}, "flow",
     "exactly one of"),
    ({"flow": {"tidal": {"major_m_s": 0.5, "minor_m_s": 0.8}}}, "flow.tidal.minor_m_s",
     "must not exceed"),
    ({"flow": {"velocity": [1.0, 0.0], "crs": "EPSG:4326"}}, "flow.crs", "only applies"),
])
def test_bad_site_input_is_one_line_naming_the_field(tmp_path, sections, field, needle):
    path = scenario_file(tmp_path, **sections)
    with pytest.raises(InputError) as err:
        load_scenario(path)
    assert err.value.field == field and needle in str(err.value), str(err.value)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_the_cli_refuses_a_start_on_land_with_exit_2(tmp_path):
    path = scenario_file(tmp_path, workspace__land=[SQUARE], starts=[[30.0, 0.0]])
    proc = subprocess.run([sys.executable, "-m", "sourcetrack.cli", "compare", str(path),
                           "--dry-run"], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "s.yaml: starts.0: " in lines[0] and "on land" in lines[0]


def test_open_water_scenarios_dump_no_site_fields():
    """What keeps the plume and trial keys of every earlier scenario as they were."""
    sc = load_scenario(REPO / "scenarios" / "a.yaml")
    data = sc.resolved()
    assert data["flow"] == {"velocity": [1.2247, 1.2247]}
    assert set(data["workspace"]) == {"size", "cell"}


def test_set_may_give_an_unset_site_field(tmp_path):
    from sourcetrack.config import with_overrides

    sc = load_scenario(scenario_file(tmp_path))
    tide = with_overrides(sc, {"flow.velocity": None, "flow.tidal": {"major_m_s": 0.5}},
                          path="s.yaml")
    assert tide.flow.kind == "tidal"
    walled = with_overrides(sc, {"workspace.land": [SQUARE]}, path="s.yaml")
    assert walled.workspace.land is not None


def test_a_missing_optional_package_says_how_to_install_it(tmp_path, monkeypatch):
    write_geojson(tmp_path / "coast.geojson", [SQUARE])
    monkeypatch.setitem(sys.modules, "shapely", None)  # import shapely now fails
    with pytest.raises(InputError) as err:
        load_scenario(scenario_file(tmp_path, workspace__land={"geojson": "coast.geojson"}))
    assert err.value.field == "workspace.land" and "pip install 'sourcetrack[site]'" in str(
        err.value)


def test_a_source_in_a_gap_narrower_than_a_solver_cell_is_refused(tmp_path):
    # two walls 0.5 m apart around the source: its four solver cells (1.25 m) are all land
    left = [[-60.0, -20.0], [-50.3, -20.0], [-50.3, 20.0], [-60.0, 20.0], [-60.0, -20.0]]
    right = [[-49.8, -20.0], [-40.0, -20.0], [-40.0, 20.0], [-49.8, 20.0], [-49.8, -20.0]]
    path = scenario_file(tmp_path, workspace__land=[left, right],
                         source={"position": [-50.0, 2.5], "rate": 1.0})
    with pytest.raises(InputError) as err:
        load_scenario(path)
    assert err.value.field == "source.position" and "only land cells" in str(err.value)


def test_open_water_plume_keys_hold_nothing_of_the_site():
    """The plume key (and so every trial key) of an open-water scenario in a uniform current
    hashes what it hashed before sites existed."""
    from sourcetrack.sim.store import plume_config

    for name in ("a.yaml", "turbulent/a.yaml"):
        cfg = plume_config(load_scenario(REPO / "scenarios" / name))
        assert set(cfg) <= {"workspace", "source", "flow", "plume", "solver_revision",
                            "puff_revision"}
        assert cfg["workspace"] == {"size": [500.0, 250.0]}
        assert cfg["flow"] == {"velocity": [1.2247, 1.2247]}


@pytest.mark.parametrize(("land", "field", "needle"), [
    ("coast.geojson", "workspace.land", "expected a list of polygons"),
    ([[1.0, 2.0]], "workspace.land.0.0", "valid tuple"),
    ([[[0, 0], [1, 0], [1, 1], [0, "a"], [0, 0]]], "workspace.land.0.3.1", "valid number"),
    ({"geojson": "a.json", "extra": 1}, "workspace.land.extra", "not a known field"),
    ([], "workspace.land", "empty list"),
])
def test_a_malformed_land_names_the_element(tmp_path, land, field, needle):
    with pytest.raises(InputError) as err:
        load_scenario(scenario_file(tmp_path, workspace__land=land))
    assert err.value.field == field and needle in str(err.value), str(err.value)
