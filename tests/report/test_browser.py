"""report.html in a real browser (headless Chromium): every image loaded, no console error, the
tables there, a screenshot kept; and the checker itself catches a broken page. Skipped, with
the reason, where there is no Chromium."""

from __future__ import annotations

import base64
import io
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

from sourcetrack.report import build_report
from sourcetrack.report.browser import WINDOW_WIDTH_PX, check_page, find_browser
from tests.conftest import REPO, SCENARIOS
from tests.report.oracle import FIXTURES

needs_chromium = pytest.mark.skipif(find_browser() is None,
                                    reason="no Chromium (apt-get install chromium)")


def _png(path: Path) -> Image.Image:
    with Image.open(io.BytesIO(path.read_bytes())) as im:
        im.load()
        return im


@needs_chromium
def test_a_report_loads_in_the_browser_with_its_images_and_tables(tmp_path: Path) -> None:
    study = tmp_path / "study"
    study.mkdir()
    shutil.copy(FIXTURES / "unbalanced.csv", study / "trials.csv")
    out = build_report(study)
    html = (out / "report.html").read_text()
    check = check_page(out / "report.html", out / "screenshot.png")
    assert check.title == "sourcetrack study report"
    assert len(check.images) == html.count("<img ") >= 2
    assert check.broken_images == [] and all(i["width"] > 100 for i in check.images)
    assert check.console_errors == []
    assert len(check.tables) == html.count("<table>") > 5
    success = next(t for t in check.tables if t["caption"].startswith("This study"))
    assert success["rows"] == 3 and success["columns"] > 3  # one row per method
    shot = _png(out / "screenshot.png")
    assert shot.format == "PNG" and shot.size[0] == WINDOW_WIDTH_PX
    assert shot.size[1] == min(check.height_px, 16000) > 2000


@needs_chromium
def test_the_checker_sees_a_broken_image_and_console_errors(tmp_path: Path) -> None:
    buf = io.BytesIO()
    Image.new("RGB", (40, 30), "red").save(buf, format="PNG")
    ok = base64.b64encode(buf.getvalue()).decode()
    page = tmp_path / "broken.html"
    page.write_text(
        "<!DOCTYPE html><html><head><title>t</title></head><body>"
        f'<img alt="fine" src="data:image/png;base64,{ok}">'
        '<img alt="cut" src="data:image/png;base64,iVBORw0KGgo=">'
        f'<img alt="gone" src="{(tmp_path / "missing.png").as_uri()}">'
        "<table><thead><tr><th>a</th></tr></thead><tbody><tr><td>1</td></tr></tbody></table>"
        "<script>console.error('boom'); null.f();</script></body></html>")
    check = check_page(page)
    assert [i["alt"] for i in check.broken_images] == ["cut", "gone"]
    assert [i["loaded"] for i in check.images] == [True, False, False]
    assert any("boom" in e for e in check.console_errors)
    assert any("TypeError" in e for e in check.console_errors)
    assert not check.ok and len(check.tables) == 1 and check.screenshot is None


def _cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sourcetrack.cli", *args], capture_output=True,
                          text=True, timeout=600, cwd=REPO, env=env)


@needs_chromium
def test_cli_report_screenshot_of_a_real_study_with_its_strips(tmp_path: Path) -> None:
    study = tmp_path / "study"
    proc = _cli("compare", str(SCENARIOS / "a.yaml"), "--methods", "proposed,bessel",
                "--starts", "1", "--min-trials", "1", "--max-trials", "1", "--min-successes",
                "1", "--set", "tracker.max_time=30", "--out", str(study), "--plumes",
                str(tmp_path / "plumes"), "--jobs", "1")
    assert proc.returncode == 0, proc.stderr
    proc = _cli("report", str(study), "--screenshot")
    assert proc.returncode == 0, proc.stderr
    loaded = re.search(r"browser: (\d+)/(\d+) images loaded", proc.stdout)
    assert loaded and loaded[1] == loaded[2] and int(loaded[1]) >= 4, proc.stdout  # figures, strips
    assert "0 console errors" in proc.stdout
    assert _png(study / "report" / "screenshot.png").size[0] == WINDOW_WIDTH_PX


def test_cli_report_screenshot_without_chromium_is_refused_before_building(tmp_path: Path):
    study = tmp_path / "study"
    study.mkdir()
    shutil.copy(FIXTURES / "unbalanced.csv", study / "trials.csv")
    env = {**os.environ, "SOURCETRACK_CHROMIUM": str(tmp_path / "no-such-browser")}
    proc = _cli("report", str(study), "--screenshot", env=env)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--screenshot" in lines[0] and "Chromium" in lines[0]
    assert not (study / "report").exists()
