"""One search end to end: determinism, the JSON contract, bad arguments, shipped scenarios."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from sourcetrack.config import load_scenario
from sourcetrack.sim.store import ensure_plume, load_plume
from sourcetrack.trial import run_trial
from tests.conftest import REPO, SCENARIOS

REQUIRED = {"variant", "method", "seed", "success", "error_m", "runtime_s", "estimate", "sci_m",
            "updates", "wall_s"}


@pytest.fixture(scope="module")
def plume_a(tmp_path_factory):
    sc = load_scenario(SCENARIOS / "a.yaml")
    path = ensure_plume(sc, tmp_path_factory.mktemp("plumes"))
    return sc, path, load_plume(path)


def _timeseries(path: Path) -> dict[str, np.ndarray]:
    with h5py.File(path) as h5:
        return {k: h5["timeseries"][k][...] for k in h5["timeseries"]}


@pytest.mark.parametrize("method", ["proposed", "cimb", "bessel"])
def test_seeded_trials_are_bit_identical(plume_a, tmp_path, method):
    sc, _, plume = plume_a
    a = run_trial(sc, 1, method, 11, plume, log_path=tmp_path / "a.h5")
    b = run_trial(sc, 1, method, 11, plume, log_path=tmp_path / "b.h5")
    da, db = a.to_dict(), b.to_dict()
    da.pop("wall_s"), db.pop("wall_s")
    assert da == db
    ta, tb = _timeseries(tmp_path / "a.h5"), _timeseries(tmp_path / "b.h5")
    for k in ta:
        np.testing.assert_array_equal(ta[k], tb[k], err_msg=k)
    c = run_trial(sc, 1, method, 12, plume)
    assert c.to_dict()["estimate"] != da["estimate"] or c.updates != a.updates


def test_trial_log_contents(plume_a, tmp_path):
    sc, _, plume = plume_a
    res = run_trial(sc, 2, "proposed", 3, plume, log_path=tmp_path / "t.h5")
    with h5py.File(tmp_path / "t.h5") as h5:
        ts = h5["timeseries"]
        assert len(ts["t"]) == res.updates
        for k in ("x", "y", "concentration", "hit", "waypoint_x", "estimate_x", "sci_x_lo",
                  "sci_width_y"):
            assert len(ts[k]) == res.updates
        assert np.all(np.diff(ts["t"][...]) > 0)
        assert h5["belief_snapshots"].shape[1:] == (50, 100)
        np.testing.assert_allclose(h5["belief_snapshots"][-1].sum(), 1.0, rtol=1e-5)
        assert json.loads(h5.attrs["result"])["seed"] == 3
        assert json.loads(h5.attrs["config"])["name"] == "a"
        # The last logged SCI width is the reported one.
        last = max(ts["sci_width_x"][-1], ts["sci_width_y"][-1])
        assert last == pytest.approx(res.sci_m)
        hits = ts["hit"][...] > 0.5
        np.testing.assert_array_equal(hits, ts["concentration"][...] >= sc.sonde.threshold)


def _cli(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sourcetrack.cli", *args], capture_output=True,
                          text=True, timeout=600, cwd=cwd)


def test_cli_trial_json_last_line(plume_a, tmp_path):
    _, plume_path, _ = plume_a
    proc = _cli("trial", str(SCENARIOS / "a.yaml"), "--start", "1", "--method", "proposed",
                "--seed", "5", "--plumes", str(plume_path.parent), "--out", str(tmp_path),
                "--plot")
    assert proc.returncode == 0, proc.stderr
    last = json.loads(proc.stdout.strip().splitlines()[-1])
    assert REQUIRED <= set(last)
    assert last["variant"] == "a-1" and last["seed"] == 5
    assert (tmp_path / "a-1_proposed_seed5.h5").exists()
    assert (tmp_path / "a-1_proposed_seed5_trajectory.png").exists()
    assert (tmp_path / "a-1_proposed_seed5_sci.png").exists()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--method", "nope"], "valid methods: bessel, cimb, proposed"),
        (["--start", "3"], "--start"),
        (["--start", "0"], "--start"),
    ],
)
def test_cli_trial_bad_arguments(tmp_path, args, needle):
    proc = _cli("trial", str(SCENARIOS / "a.yaml"), *args, "--plumes", str(tmp_path / "p"),
                "--out", str(tmp_path / "t"))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert not (tmp_path / "p").exists() and not (tmp_path / "t").exists()


@pytest.mark.slow
def test_proposed_on_shipped_a(plume_a, capsys):
    """Proposed on a-1 and a-2 over several seeds: report, and assert only what must hold."""
    sc, _, plume = plume_a
    rows = []
    for start in (1, 2):
        for seed in range(3):
            res = run_trial(sc, start, "proposed", seed, plume)
            rows.append(res)
            if res.success:
                assert res.error_m < 25.0, res
                assert res.sci_m <= sc.tracker.sci_threshold
                assert res.runtime_s <= sc.tracker.max_time
            else:
                assert res.runtime_s == sc.tracker.max_time
            assert math.isfinite(res.error_m)
    ok = [r for r in rows if r.success]
    with capsys.disabled():
        mean = np.mean([r.error_m for r in ok]) if ok else float("nan")
        print(f"\n[proposed on a-1/a-2] {len(ok)}/{len(rows)} successes, mean error {mean:.2f} m")
