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
    unlogged = run_trial(sc, 1, method, 11, plume).to_dict()  # the log only reads the session
    unlogged.pop("wall_s")
    assert unlogged == da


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
        # The last logged SCI width and estimate are the reported ones.
        last = max(ts["sci_width_x"][-1], ts["sci_width_y"][-1])
        assert last == pytest.approx(res.sci_m)
        assert (ts["estimate_x"][-1], ts["estimate_y"][-1]) == res.estimate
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
    (log,) = tmp_path.glob("a-1_proposed_seed5_*.h5")  # named by content (README, trial)
    assert (tmp_path / f"{log.stem}_trajectory.png").exists()
    assert (tmp_path / f"{log.stem}_sci.png").exists()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--method", "nope"], "valid methods: bessel, cimb, entrotaxis, particle_filter, "
                               "proposed"),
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


# --- fidelity rules (issue 9): scripted plumes and a scripted tracker ---------------------------

from sourcetrack.sim.plume import PlumeField  # noqa: E402
from sourcetrack.trackers import base as tracker_base  # noqa: E402
from sourcetrack.trackers.base import SCI  # noqa: E402


def _uniform_plume(value: float) -> PlumeField:
    """A plume that reads ``value`` everywhere, at all times."""
    xs = np.array([-1.0, 0.0, 1.0])
    return PlumeField(np.full((2, 3, 3), value, dtype=np.float32), np.array([0.0, 1.0]), xs, xs)


class _Scripted:
    """Records what the trial loop tells it; its SCI is closed and its estimate fixed."""

    name = "scripted"
    estimate_xy = (0.0, 0.0)
    instances: list = []

    def __init__(self, context, params=None):
        self.context = context
        self.resets: list = []
        self.updates: list = []
        self.waypoints = 0
        _Scripted.instances.append(self)

    def reset(self, start_xy):
        self.resets.append(tuple(start_xy))

    def update(self, position_xy, concentration, flow_velocity=None):
        self.updates.append((tuple(position_xy), concentration))

    def next_waypoint(self):
        self.waypoints += 1
        return (0.0, 0.0)

    def estimate(self):
        return self.estimate_xy

    def sci(self):
        return SCI(0.0, 0.0, 0.0, 0.0)

    @property
    def belief(self):
        return np.full((50, 100), 1.0 / 5000)


@pytest.fixture
def scripted(monkeypatch):
    monkeypatch.setitem(tracker_base._REGISTRY, "scripted", _Scripted)
    _Scripted.instances = []
    _Scripted.estimate_xy = (0.0, 0.0)
    return _Scripted


def _scenario(**overrides):
    from sourcetrack.config import with_overrides

    sc = load_scenario(SCENARIOS / "b.yaml")
    return with_overrides(sc, overrides, path="b.yaml")


def test_initial_last_hit_is_the_configured_start_not_the_drifted_position(plume_a):
    """The authors initialise last_hit_position from start_position_x/y (source_loc.cpp)."""
    sc = _scenario()
    instances = []
    real = tracker_base.make_tracker

    def spy(method, context, params=None):
        t = real(method, context, params)
        instances.append(t)
        return t

    import sourcetrack.session.factory as trial_mod

    try:
        trial_mod.make_tracker = spy
        run_trial(sc, 2, "proposed", 0, _uniform_plume(0.0))
    finally:
        trial_mod.make_tracker = real
    (tracker,) = instances
    start = sc.start(2)
    assert tracker.context.start_xy == start
    # No probe was a hit, so the last hit is still the configured start ...
    assert tracker.last_hit_xy == start
    # ... although the boat had drifted away from it before the first probe.
    assert tracker.position_xy != start


def test_every_update_is_the_default_and_replans_on_every_probe(scripted):
    sc = _scenario(**{"tracker.min_hits": 10**6, "tracker.max_time": 20.0})
    assert sc.guidance.policy == "every_update"
    res = run_trial(sc, 1, "scripted", 0, _uniform_plume(0.0))
    (t,) = scripted.instances
    assert res.updates == 21 and len(t.updates) == 21
    assert t.waypoints == res.updates - 1  # none after the last update
    on_arrival = _scenario(**{"tracker.min_hits": 10**6, "tracker.max_time": 20.0,
                              "guidance.policy": "on_arrival", "guidance.timeout": 1000.0})
    run_trial(on_arrival, 1, "scripted", 0, _uniform_plume(0.0))
    assert 1 <= scripted.instances[-1].waypoints < 20


def test_min_hits_stops_nothing_before_a_hit(scripted):
    # The scripted SCI is closed from the first update: the paper's rule stops at once ...
    res = run_trial(_scenario(), 1, "scripted", 0, _uniform_plume(0.0))
    assert res.success and res.updates == 1 and res.hits == 0
    # ... with min_hits it cannot stop while no probe is a hit ...
    sc = _scenario(**{"tracker.min_hits": 1, "tracker.max_time": 30.0})
    res = run_trial(sc, 1, "scripted", 0, _uniform_plume(0.0))
    assert not res.success and res.updates == 31 and res.hits == 0
    assert res.runtime_s == 30.0
    # ... and stops on the update that brings the min_hits-th hit.
    sc = _scenario(**{"tracker.min_hits": 3})
    res = run_trial(sc, 1, "scripted", 0, _uniform_plume(1.0))
    assert res.success and res.hits == 3 and res.updates == 3


@pytest.mark.parametrize(("estimate", "localised"), [((100.0, -50.0), True),
                                                     ((0.0, 0.0), False)])
def test_hits_and_localised_on_a_scripted_trial(scripted, tmp_path, estimate, localised):
    scripted.estimate_xy = estimate
    sc = _scenario(**{"tracker.min_hits": 5})  # source (102.5, -52.5): 3.5 m or 116 m away
    res = run_trial(sc, 1, "scripted", 0, _uniform_plume(0.5), log_path=tmp_path / "t.h5")
    assert res.success and res.hits == 5
    assert res.localised is localised
    assert res.error_m == pytest.approx(math.hypot(estimate[0] - 102.5, estimate[1] + 52.5))
    d = res.to_dict()
    assert d["hits"] == 5 and d["localised"] is localised
    wider = _scenario(**{"tracker.min_hits": 5, "scoring.localised_radius": 200.0})
    assert run_trial(wider, 1, "scripted", 0, _uniform_plume(0.5)).localised
    # A below-threshold plume: no hits, so no localisation can be claimed from hits alone.
    res = run_trial(_scenario(), 1, "scripted", 0, _uniform_plume(0.05))
    assert res.hits == 0 and res.first_hit_s is None


def test_newest_probe_mode_repeats_the_newest_probe(scripted):
    sc = _scenario(**{"tracker.update_mode": "newest_probe", "tracker.compute_time": 0.25,
                      "tracker.min_hits": 10**6, "tracker.max_time": 10.0})
    res = run_trial(sc, 1, "scripted", 0, _uniform_plume(1.0))
    (t,) = scripted.instances
    assert res.updates == 41 == len(t.updates)
    assert res.hits == 11  # one probe a second, 0..10 s
    # Four updates per probe: the same position and reading until the next probe arrives.
    positions = [u[0] for u in t.updates]
    assert positions[0] == positions[1] == positions[2] == positions[3] != positions[4]
    assert len(set(positions)) == 11


def test_fixed_interval_updates_once_per_probe(scripted):
    sc = _scenario(**{"tracker.min_hits": 10**6, "tracker.max_time": 10.0,
                      "sonde.interval": 0.5})
    res = run_trial(sc, 1, "scripted", 0, _uniform_plume(1.0))
    assert res.updates == res.hits == 21
    assert len({u[0] for u in scripted.instances[0].updates}) == 21


# --- exploration behaviours around the tracker (issue 12) ---------------------------------------

#: rows of the default study recorded before the behaviours existed (scenario a, the fv plume):
#: with ``search.explore: none`` a trial must give exactly these
PAPER_ROWS = {
    (1, "proposed", 0): dict(hits=267, updates=301, runtime_s=300.0, success=True,
                             estimate=(1.8690133307087131, 2.028373299600472)),
    (2, "cimb", 1): dict(hits=317, updates=351, runtime_s=350.0, success=True,
                         estimate=(2.218013415851037, 2.0495291788666252)),
    (2, "bessel", 0): dict(hits=111, updates=122, runtime_s=121.0, success=True,
                           estimate=(0.4926394764217803, 0.47865631296806277)),
}


@pytest.mark.parametrize(("start", "method", "seed"), sorted(PAPER_ROWS))
def test_explore_none_gives_the_papers_rows(plume_a, start, method, seed):
    from sourcetrack.config import with_overrides

    sc, _, plume = plume_a
    explicit = with_overrides(sc, {"search.explore": "none", "search.reacquire_after": None},
                              path="a.yaml")
    want = PAPER_ROWS[(start, method, seed)]
    for scenario in (sc, explicit):
        got = run_trial(scenario, start, method, seed, plume).to_dict()
        assert {k: got[k] for k in ("hits", "updates", "runtime_s", "success")} == {
            k: want[k] for k in ("hits", "updates", "runtime_s", "success")}
        assert got["estimate"] == pytest.approx(list(want["estimate"]), rel=1e-12)


def test_explore_none_keeps_stored_trial_keys():
    from sourcetrack.campaign.store import scenario_trial_config
    from sourcetrack.config import with_overrides

    sc = load_scenario(SCENARIOS / "b.yaml")
    none = with_overrides(sc, {"search.explore": "none"}, path="b.yaml")
    cast = with_overrides(sc, {"search.explore": "cast"}, path="b.yaml")
    assert "search" not in scenario_trial_config(none, 1, "proposed")
    assert scenario_trial_config(none, 1, "proposed") == scenario_trial_config(sc, 1, "proposed")
    assert scenario_trial_config(cast, 1, "proposed")["search"]["explore"] == "cast"


def test_the_log_records_the_behaviour_and_the_tracker_hears_every_probe(scripted, tmp_path):
    from sourcetrack.triallog import first_hit_s, read_trial_log

    # below threshold everywhere: the cast steers throughout, the closed SCI cannot stop it
    sc = _scenario(**{"search.explore": "cast", "tracker.max_time": 20.0})
    res = run_trial(sc, 2, "scripted", 0, _uniform_plume(0.0), log_path=tmp_path / "c.h5")
    (t,) = scripted.instances
    assert not res.success and res.updates == 21 == len(t.updates) and t.waypoints == 0
    log = read_trial_log(tmp_path / "c.h5")
    assert list(log.timeseries["behaviour"]) == ["cast"] * 21
    assert first_hit_s(log.timeseries) is None
    # a hit on the first probe: the tracker takes over at once and the SCI may stop the search
    res = run_trial(sc, 2, "scripted", 0, _uniform_plume(1.0), log_path=tmp_path / "h.h5")
    assert res.success and res.hits == 1
    ts = read_trial_log(tmp_path / "h.h5").timeseries
    assert list(ts["behaviour"]) == ["track"] and first_hit_s(ts) == 0.0
    # the paper's search writes the paper's log (no behaviour series), read back as tracking
    run_trial(_scenario(), 2, "scripted", 0, _uniform_plume(1.0), log_path=tmp_path / "p.h5")
    assert "behaviour" not in _timeseries(tmp_path / "p.h5")
    assert list(read_trial_log(tmp_path / "p.h5").timeseries["behaviour"]) == ["track"]


def test_exploration_waypoints_stay_inside_the_workspace_on_a_real_boat(scripted, tmp_path):
    from sourcetrack.triallog import read_trial_log

    for mode in ("cast", "lawnmower", "spiral"):
        sc = _scenario(**{"search.explore": mode, "tracker.max_time": 300.0})
        run_trial(sc, 2, "scripted", 0, _uniform_plume(0.0), log_path=tmp_path / f"{mode}.h5")
        ts = read_trial_log(tmp_path / f"{mode}.h5").timeseries
        hx, hy = sc.workspace.half
        assert np.all(np.abs(ts["waypoint_x"][:-1]) <= hx - sc.workspace.cell + 1e-9)
        assert np.all(np.abs(ts["waypoint_y"][:-1]) <= hy - sc.workspace.cell + 1e-9)
        assert len({(x, y) for x, y in zip(ts["waypoint_x"], ts["waypoint_y"],
                                           strict=True)}) > 3  # it moved on from leg to leg


def test_a_trial_records_its_path_and_first_hit(plume_a, tmp_path):
    """The path is the sum of the boat's moves between updates; the first hit is the first
    above-threshold probe (None when there is none)."""
    sc, _, plume = plume_a
    log = tmp_path / "t.h5"
    r = run_trial(sc, 1, "proposed", 0, plume, log_path=log)
    ts = _timeseries(log)
    n = r.updates
    xy = np.column_stack([ts["x"][:n], ts["y"][:n]])
    assert r.path_m == pytest.approx(float(np.hypot(*np.diff(xy, axis=0).T).sum()), rel=1e-9)
    assert r.path_m > 50.0
    hits = np.flatnonzero(ts["hit"][:n] > 0)
    assert r.first_hit_s == pytest.approx(float(ts["probe_t"][hits[0]]))


def test_the_simulated_runner_reaches_workers_without_the_parents_callback():
    """``on_compile`` (the CLI's note) serves the parent's ``prepare``: pickled for a worker
    it made the worker import the CLI, with typer and click, before its first trial."""
    import pickle

    from sourcetrack.cli import note
    from sourcetrack.trial import SimulatedTrials

    runner = SimulatedTrials(on_compile=note)
    assert runner.on_compile is note  # the parent keeps it
    code = ("import pickle, sys\n"
            f"r = pickle.loads(bytes.fromhex({pickle.dumps(runner).hex()!r}))\n"
            "print('sourcetrack.cli' in sys.modules, 'typer' in sys.modules, r.on_compile,"
            " type(r.plumes).__name__)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=REPO)
    assert out.stdout.split() == ["False", "False", "None", "StorePlumes"]


def test_kernels_count_as_compiled_only_while_numbas_cache_holds_them(tmp_path, monkeypatch):
    """A marker alone is not enough: with numba's cache deleted (``__pycache__`` removed, the
    marker kept) the parent must warm up again, or each worker compiles inside its trials."""
    from sourcetrack.trial import kernels_compiled, mark_compiled

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))  # markers and indexes both there
    index = tmp_path / "work" / "sourcetrack" / "trackers" / "k.f-1.py311.nbi"
    index.parent.mkdir(parents=True)
    index.write_bytes(b"")
    (tmp_path / "other" / "pkg").mkdir(parents=True)
    (tmp_path / "other" / "pkg" / "x.nbi").write_bytes(b"")  # not this package's
    assert not kernels_compiled(["m"])
    mark_compiled(["m"])
    assert kernels_compiled(["m"]) and not kernels_compiled(["m", "n"])
    (tmp_path / "other" / "pkg" / "x.nbi").unlink()
    assert kernels_compiled(["m"])
    index.unlink()
    assert not kernels_compiled(["m"])
    index.write_bytes(b"")
    assert kernels_compiled(["m"])
