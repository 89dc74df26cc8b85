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
