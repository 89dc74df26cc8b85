"""``sourcetrack scenario check``: a valid site is drawn; bad input is one line, exit 2, nothing
written."""

from __future__ import annotations

import subprocess
import sys

from tests.conftest import REPO, SCENARIOS

HARBOUR = SCENARIOS / "site" / "harbour.yaml"


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sourcetrack.cli", *args], capture_output=True,
                          text=True, cwd=REPO, timeout=300)


def test_a_site_is_validated_and_drawn(tmp_path):
    png = tmp_path / "harbour.png"
    proc = _cli("scenario", "check", str(HARBOUR), "--out", str(png))
    assert proc.returncode == 0, proc.stderr
    assert png.exists() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "valid" in proc.stdout and "on land" in proc.stdout
    assert [p.name for p in tmp_path.iterdir()] == ["harbour.png"]  # no temporary left


def test_open_water_is_drawn_too(tmp_path):
    png = tmp_path / "a.png"
    proc = _cli("scenario", "check", str(SCENARIOS / "a.yaml"), "--out", str(png))
    assert proc.returncode == 0, proc.stderr
    assert png.exists()


def test_a_start_on_land_is_one_line_naming_the_field(tmp_path):
    png = tmp_path / "bad.png"
    proc = _cli("scenario", "check", str(HARBOUR), "--out", str(png),
                "--set", "starts=[[0.0, -100.0]]")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "starts" in lines[0] and "land" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr and not png.exists()


def test_an_unclosed_polygon_is_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(HARBOUR.read_text().replace(
        "[[-100.0, -5.0], [80.0, -5.0], [80.0, 5.0], [-100.0, 5.0], [-100.0, -5.0]]",
        "[[-100.0, -5.0], [80.0, -5.0], [80.0, 5.0], [-100.0, 5.0]]"))
    proc = _cli("scenario", "check", str(bad), "--out", str(tmp_path / "bad.png"))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "workspace.land" in lines[0] and str(bad) in lines[0], proc.stderr
    assert not (tmp_path / "bad.png").exists()


def test_the_output_must_be_a_png(tmp_path):
    proc = _cli("scenario", "check", str(HARBOUR), "--out", str(tmp_path / "x.jpg"))
    assert proc.returncode == 2 and "--out" in proc.stderr


def test_a_current_file_and_a_geojson_coast_are_drawn(tmp_path):
    import numpy as np
    import pytest

    pytest.importorskip("xarray")
    from tests.site.files import scenario_file, write_currents, write_geojson

    x = np.arange(-110.0, 110.1, 10.0)
    y = np.arange(-60.0, 60.1, 10.0)
    xx, yy = np.meshgrid(x, y)
    write_currents(tmp_path / "c.nc", 0.5 + 0.0 * xx, 0.1 * np.sin(xx / 30.0), x=x, y=y)
    write_geojson(tmp_path / "coast.geojson",
                  [[[-100.0, -50.0], [100.0, -50.0], [100.0, -35.0], [-100.0, -35.0],
                    [-100.0, -50.0]]])
    sc = scenario_file(tmp_path, flow={"file": "c.nc"},
                       workspace={"size": [200.0, 100.0], "cell": 5.0,
                                  "land": {"geojson": "coast.geojson"}})
    png = tmp_path / "site.png"
    proc = _cli("scenario", "check", str(sc), "--out", str(png))
    assert proc.returncode == 0, proc.stderr
    assert png.exists() and "file" in proc.stdout


def test_a_current_file_without_the_variables_is_one_line(tmp_path):
    import numpy as np
    import pytest

    pytest.importorskip("xarray")
    from tests.site.files import scenario_file, write_currents

    x = np.arange(-110.0, 110.1, 10.0)
    y = np.arange(-60.0, 60.1, 10.0)
    z = np.zeros((len(y), len(x)))
    write_currents(tmp_path / "c.nc", z, z, x=x, y=y, names=("a", "b"), standard=False)
    sc = scenario_file(tmp_path, flow={"file": "c.nc"})
    proc = _cli("scenario", "check", str(sc), "--out", str(tmp_path / "s.png"))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "flow" in lines[0], proc.stderr
    assert not (tmp_path / "s.png").exists()
