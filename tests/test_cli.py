"""The command line: bad input is one line, exit code 2, nothing written."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.conftest import REPO, SCENARIOS


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sourcetrack.cli", *args], capture_output=True,
                          text=True, timeout=300, cwd=REPO)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--methods", "proposed,nope"], "unknown method 'nope'"),
        (["--methods", ","], "no method"),
        (["--starts", "x"], "--starts"),
        (["--starts", "3"], "start"),
        (["--backend", "slurm"], "backend"),
    ],
)
def test_compare_bad_arguments(tmp_path, args, needle):
    out = tmp_path / "study"
    proc = _cli("compare", str(SCENARIOS / "a.yaml"), *args, "--out", str(out), "--plumes",
                str(tmp_path / "plumes"))
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists() and not (tmp_path / "plumes").exists()


def test_compare_unreadable_scenario(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    proc = _cli("compare", str(SCENARIOS / "a.yaml"), str(bad), "--out", str(tmp_path / "s"))
    assert proc.returncode == 2
    assert "bad.yaml" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "s").exists()


def test_report_missing_columns(tmp_path):
    csv = tmp_path / "trials.csv"
    csv.write_text("variant,method,success\na-1,proposed,True\n")
    proc = _cli("report", str(csv))
    assert proc.returncode == 2
    assert "error_m" in proc.stderr and "runtime_s" in proc.stderr
    assert not (tmp_path / "report").exists()


def test_methods_listing():
    proc = _cli("methods")
    assert proc.returncode == 0
    for name in ("proposed", "cimb", "bessel", "sigma_hit", "lifetime"):
        assert name in proc.stdout
