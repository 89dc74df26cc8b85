"""``sourcetrack sweep`` and ``report`` on a sweep from the command line: exit codes, one-line
errors, nothing written on bad input, and a real sweep killed (SIGKILL, Ctrl-C) and resumed
to exactly the rows of a clean run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from tests.conftest import REPO, SCENARIOS

#: two fields x two values on one scenario, small: one start, two methods, short searches
GRID = ["--grid", "sonde.threshold=0.1,0.2", "--grid", "sonde.interval=1,2"]
SMALL = ["--starts", "1", "--methods", "proposed,bessel", "--set", "tracker.max_time=150",
         "--min-trials", "3", "--min-successes", "2", "--max-trials", "5"]
POINTS = ["sonde.threshold=0.1__sonde.interval=1", "sonde.threshold=0.1__sonde.interval=2",
          "sonde.threshold=0.2__sonde.interval=1", "sonde.threshold=0.2__sonde.interval=2"]


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sourcetrack.cli", *args], capture_output=True,
                          text=True, timeout=900, cwd=REPO)


def _sweep_args(tmp_path: Path, out: str, jobs: str = "1") -> list[str]:
    return [sys.executable, "-m", "sourcetrack.cli", "sweep", str(SCENARIOS / "a.yaml"), *GRID,
            *SMALL, "--jobs", jobs, "--out", str(tmp_path / out), "--plumes",
            str(tmp_path / "plumes")]


def _rows(sweep_dir: Path) -> dict[str, pd.DataFrame]:
    return {p: pd.read_csv(sweep_dir / p / "trials.csv", dtype=str, keep_default_na=False)
            .drop(columns="wall_s") for p in POINTS}


def _records(sweep_dir: Path) -> int:
    return sum(len(list((sweep_dir / p / "trials").glob("*.json"))) for p in POINTS)


@pytest.mark.parametrize(("grid", "needle"), [
    (["--grid", "sonde.thresold=0.1,0.2"], "--grid sonde.thresold: is not a known field"),
    (["--grid", "sonde.threshold=0.1,-2"], "--grid sonde.threshold: value sonde.threshold=-2"),
    (["--grid", "sonde.threshold=0.1,[1,"], "--grid sonde.threshold: cannot read the value"),
    (["--grid", "sonde.threshold"], "--grid: expected FIELD=V1,V2"),
    (["--grid", "name=b"], "--grid name: is not a swept field"),
    (["--grid", "sonde.threshold=0.1", "--set", "sonde.threshold=0.2"], "is also set by --set"),
    (["--grid", "sonde.threshold=0.1", "--methods", "nope"], "--methods: unknown method"),
    ([], "Missing option '--grid'"),
])
def test_bad_sweeps_are_one_line_exit_2_and_write_nothing(tmp_path, grid, needle):
    proc = _cli("sweep", str(SCENARIOS / "a.yaml"), *grid, "--out", str(tmp_path / "s"),
                "--plumes", str(tmp_path / "p"))
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "s").exists() and not (tmp_path / "p").exists()


def test_dry_run_prints_every_point_and_writes_nothing(tmp_path):
    proc = _cli("sweep", str(SCENARIOS / "a.yaml"), *GRID, *SMALL, "--dry-run", "--out",
                str(tmp_path / "s"), "--plumes", str(tmp_path / "p"))
    assert proc.returncode == 0, proc.stderr
    for p in POINTS:
        assert f"# point {p}" in proc.stdout
    assert "4 points: 24 trials now, at most 40 in all" in proc.stdout
    assert not (tmp_path / "s").exists() and not (tmp_path / "p").exists()


@pytest.fixture(scope="module")
def clean_sweep(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("clean")
    proc = subprocess.run(_sweep_args(tmp, "clean"), capture_output=True, text=True,
                          timeout=900, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert "4 points, " in proc.stdout
    return tmp / "clean"


def _start_and_wait(tmp_path: Path, out: str, jobs: str, records: int) -> subprocess.Popen:
    """Start a sweep in its own process group; return once ``records`` trials are stored."""
    proc = subprocess.Popen(_sweep_args(tmp_path, out, jobs), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=REPO,
                            start_new_session=True)
    deadline = time.monotonic() + 600
    while proc.poll() is None and time.monotonic() < deadline:
        if (tmp_path / out).is_dir() and _records(tmp_path / out) >= records:
            return proc
        time.sleep(0.02)
    out_, err = proc.communicate()
    raise AssertionError(f"the sweep ended before {records} trials were stored: {err}")


def _wait_for_the_group(pgid: int) -> None:
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.2)
    raise AssertionError("processes of the sweep are still running")


def test_a_killed_sweep_resumes_to_the_rows_of_a_clean_run(tmp_path, clean_sweep):
    """SIGKILL to the sweep and its workers mid-way, then the same command again."""
    total = _records(clean_sweep)
    proc = _start_and_wait(tmp_path, "killed", "2", records=3)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    _wait_for_the_group(proc.pid)
    killed = tmp_path / "killed"
    stored = _records(killed)
    assert 3 <= stored < total  # killed mid-way
    assert json.loads((killed / "sweep.json").read_text())["status"] == "running"
    again = subprocess.run(_sweep_args(tmp_path, "killed", "2"), capture_output=True,
                           text=True, timeout=900, cwd=REPO)
    assert again.returncode == 0, again.stderr
    assert json.loads((killed / "sweep.json").read_text())["status"] == "complete"
    clean, resumed = _rows(clean_sweep), _rows(killed)
    for p in POINTS:
        assert clean[p].equals(resumed[p]), p
        assert json.loads((killed / p / "study.json").read_text())["status"] == "complete"
    assert _records(killed) == total


def test_ctrl_c_exits_130_and_the_rerun_finishes_the_sweep(tmp_path, clean_sweep):
    proc = _start_and_wait(tmp_path, "stopped", "1", records=2)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    _wait_for_the_group(proc.pid)
    stopped = tmp_path / "stopped"
    assert json.loads((stopped / "sweep.json").read_text())["status"] == "interrupted"
    statuses = {json.loads((stopped / p / "study.json").read_text())["status"] for p in POINTS}
    assert statuses == {"interrupted"}
    again = subprocess.run(_sweep_args(tmp_path, "stopped"), capture_output=True, text=True,
                           timeout=900, cwd=REPO)
    assert again.returncode == 0, again.stderr
    clean, resumed = _rows(clean_sweep), _rows(stopped)
    assert all(clean[p].equals(resumed[p]) for p in POINTS)


def test_report_on_a_sweep(tmp_path, clean_sweep):
    proc = _cli("report", str(clean_sweep), "--out", str(tmp_path / "r"))
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "r" / "report.html").is_file()
    assert (tmp_path / "r" / "sweep_heatmap_sonde_interval__sonde_threshold.png").is_file()
    md = (tmp_path / "r" / "report.md").read_text()
    assert "## By sonde.interval" in md and "Bessel" in md
    # a point is a study directory of its own: its report is the study report
    point = _cli("report", str(clean_sweep / POINTS[0]), "--out", str(tmp_path / "p"))
    assert point.returncode == 0, point.stderr
    assert "Error analysis" in (tmp_path / "p" / "report.md").read_text()


@pytest.mark.parametrize(("args", "needle"), [
    (["--alternative", "x={point}"], "--alternative: a sweep's report has no"),
    (["--reference", "bessel"], "--reference: a sweep's report compares values"),
])
def test_report_options_a_sweep_does_not_take(tmp_path, clean_sweep, args, needle):
    args = [a.replace("{point}", str(clean_sweep / POINTS[0])) for a in args]
    proc = _cli("report", str(clean_sweep), *args, "--out", str(tmp_path / "r"))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert not (tmp_path / "r").exists()


def test_points_that_change_the_plume_get_their_own_plume_files(tmp_path):
    """The plume-key rule with the real plume store: the sonde interval shares a plume, the
    eddy diffusivity does not; each point's plume file holds its own content key."""
    from sourcetrack.config import load_scenario, with_overrides
    from sourcetrack.sim.store import plume_key, read_key

    args = ["sweep", str(SCENARIOS / "a.yaml"), "--grid", "plume.eddy_diffusivity=0.5,0.6",
            "--grid", "sonde.interval=1,2", "--starts", "1", "--methods", "bessel", "--set",
            "tracker.max_time=30", "--min-trials", "1", "--max-trials", "1", "--min-successes",
            "0", "--jobs", "1", "--out", str(tmp_path / "s"), "--plumes", str(tmp_path / "p")]
    proc = _cli(*args)
    assert proc.returncode == 0, proc.stderr
    files = sorted((tmp_path / "p").rglob("*.h5"))
    assert len(files) == 2  # two plumes for four points
    base = load_scenario(SCENARIOS / "a.yaml")
    for d in (tmp_path / "s").iterdir():
        if not d.name.startswith("plume."):
            continue
        study = json.loads((d / "study.json").read_text())
        path = Path(study["plumes"]["a"])
        diffusivity = float(d.name.split("__")[0].split("=")[1])
        sc = with_overrides(base, {"plume.eddy_diffusivity": diffusivity}, path="a.yaml")
        assert read_key(path) == plume_key(sc)
        assert (path.parent == tmp_path / "p") == (diffusivity == 0.5)  # the as-given plume
    mtimes = [f.stat().st_mtime_ns for f in files]
    again = _cli(*args)
    assert again.returncode == 0 and "(0 stored now, 4 reused)" in again.stdout
    assert [f.stat().st_mtime_ns for f in files] == mtimes
