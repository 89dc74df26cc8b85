"""Sweeps with fake trial functions, in-process (jobs=1) unless said: the grid, point names,
one study per point, paired seeds, shared plumes and trials, resume after a kill."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from sourcetrack.campaign import run_study
from sourcetrack.campaign.sweep import (
    grid_points,
    parse_grid,
    point_name,
    run_sweep,
    split_values,
    value_text,
)
from sourcetrack.errors import InputError
from sourcetrack.sweep_manifest import read_sweep_manifest
from tests.campaign import fakes

ROOT = 3
REPO = Path(__file__).resolve().parents[2]
CALLS: list[tuple[str, int]] = []  # (method, seed) of every counted_trial call, in-process


def counted_trial(scenario, start, method, seed, plume, log_path=None):
    """fake_trial, counting its calls (jobs=1 runs in this process)."""
    CALLS.append((method, seed))
    return fakes.fake_trial(scenario, start, method, seed, plume, log_path)


counted_trial.__qualname__ = "fake_trial"  # the same trial keys as fake_trial


def sweep(tmp_path: Path, grid=("sonde.threshold=0.1,0.2", "sonde.interval=1,2"), *,
          scenarios=None, methods=("all", "coin", "never"), out="sw", **kw):
    scenarios = [fakes.scenario("t")] if scenarios is None else scenarios
    axes = parse_grid(list(grid))
    points = grid_points(axes, scenarios, ["t.yaml"] * len(scenarios))
    args = dict(methods=list(methods), starts=None, out_dir=tmp_path / out,
                plumes_dir=tmp_path / "plumes", jobs=1, seed=ROOT, progress=False,
                trial_fn=fakes.fake_trial, plumes=fakes.FakePlumes(),
                known_methods=fakes.METHODS)
    args.update(kw)
    return run_sweep(scenarios, axes, points, **args)


def read(path: Path) -> pd.DataFrame:
    return pd.read_csv(path, keep_default_na=False, dtype=str)


def test_split_values_respects_brackets_and_quotes():
    assert split_values("0.1, 0.2") == ["0.1", "0.2"]
    assert split_values("[5, 10],[1,2]") == ["[5, 10]", "[1,2]"]
    assert split_values("'a,b',c") == ["'a,b'", "c"]
    assert split_values("{x: 1, y: 2}") == ["{x: 1, y: 2}"]


def test_point_names_are_readable_safe_and_deterministic():
    assert point_name({"sonde.threshold": 0.1, "sonde.interval": 2.0}) == \
        "sonde.threshold=0.1__sonde.interval=2"
    assert value_text(1e-5) == "1e-05" and value_text(True) == "true"
    name = point_name({"vehicle.arming_delay": [5.0, 10.0], "x": "a/b c"})
    assert name == "vehicle.arming_delay=[5,10]__x=a%2Fb%20c"
    assert "/" not in point_name({"f": "../../etc"})
    long = point_name({"f": "v" * 500})
    assert len(long) <= 120 and long == point_name({"f": "v" * 500})
    assert long != point_name({"f": "v" * 499 + "w"})  # cut names keep a digest of the whole


@pytest.mark.parametrize(("items", "needle"), [
    ([], "--grid: give at least one"),
    (["sonde.threshold"], "--grid: expected FIELD=V1,V2"),
    (["sonde.threshold=0.1,,0.2"], "--grid sonde.threshold: has an empty value"),
    (["sonde.threshold=0.1", "sonde.threshold=0.2"], "--grid sonde.threshold: is given twice"),
    (["name=x,y"], "--grid name: is not a swept field"),
    (["study.seed=1,2"], "--grid study.seed: is not a swept field"),
    (["sonde.threshold=[1,"], "--grid sonde.threshold: cannot read the value"),
    (["a=" + ",".join(["1"] * 101)], "at most 100"),
    ([f"f{i}=1,2,3,4,5,6,7,8,9,10" for i in range(4)], "10,000 points; at most 1,000"),
])
def test_bad_grids_name_the_flag(items, needle):
    with pytest.raises(InputError) as exc:
        parse_grid(items)
    assert needle in str(exc.value)


def test_grid_and_set_may_not_share_a_field():
    with pytest.raises(InputError, match="--grid sonde.threshold: is also set by --set"):
        parse_grid(["sonde.threshold=0.1,0.2"], {"sonde.threshold": 0.3})


@pytest.mark.parametrize(("item", "needle"), [
    ("sonde.thresold=0.1,0.2", "t.yaml: --grid sonde.thresold: is not a known field"),
    ("sonde.threshold=0.1,-1", "--grid sonde.threshold: value sonde.threshold=-1: input "
                               "should be greater than 0"),
    ("sonde.interval=1,1e-6", "--grid sonde.interval: value sonde.interval=1e-6: "
                              "tracker.max_time: makes"),
    ("sonde.threshold=0.1,0.10", "--grid sonde.threshold: values 0.1 and 0.10 are the same"),
])
def test_bad_values_name_the_flag_the_value_and_the_field(item, needle):
    with pytest.raises(InputError) as exc:
        grid_points(parse_grid([item]), [fakes.scenario("t")], ["t.yaml"])
    assert needle in str(exc.value)


def test_a_combination_refused_names_both_values():
    # each value is fine alone; together the tracker would take too many updates
    grid = parse_grid(["sonde.interval=1,0.001", "tracker.max_time=600,1200"])
    with pytest.raises(InputError) as exc:
        grid_points(grid, [fakes.scenario("t")], ["t.yaml"])
    assert "--grid: values sonde.interval=0.001, tracker.max_time=1200: tracker.max_time" \
        in str(exc.value)


def test_one_study_per_point_with_the_same_seeds(tmp_path):
    summary = sweep(tmp_path)
    names = [p.name for p, _ in summary.points]
    assert names == ["sonde.threshold=0.1__sonde.interval=1",
                     "sonde.threshold=0.1__sonde.interval=2",
                     "sonde.threshold=0.2__sonde.interval=1",
                     "sonde.threshold=0.2__sonde.interval=2"]
    manifest = read_sweep_manifest(summary.sweep_json)
    assert manifest.status == "complete"
    assert [(a.field, a.values) for a in manifest.grid] == [
        ("sonde.threshold", [0.1, 0.2]), ("sonde.interval", [1.0, 2.0])]
    assert [p.dir for p in manifest.points] == names
    assert manifest.points[1].values == {"sonde.threshold": 0.1, "sonde.interval": 2.0}
    frames = {}
    for point, s in summary.points:
        study = json.loads((tmp_path / "sw" / point.name / "study.json").read_text())
        assert study["status"] == "complete"
        resolved = study["scenarios"][0]["resolved"]
        assert resolved["sonde"]["threshold"] == point.values["sonde.threshold"]
        assert resolved["sonde"]["interval"] == point.values["sonde.interval"]
        frames[point.name] = read(s.trials_csv)
    seeds = {n: f.set_index(["variant", "method", "trial"]).seed for n, f in frames.items()}
    keys = {n: set(f.key) for n, f in frames.items()}
    first = names[0]
    for n in names[1:]:  # paired: trial k of a variant has the same seed at every point
        common = seeds[first].index.intersection(seeds[n].index)
        assert len(common) > 0 and (seeds[first][common] == seeds[n][common]).all()
        assert keys[first].isdisjoint(keys[n])  # the swept field is in every trial's key
    # a point is an ordinary study: the same as compare with the values set
    alone = run_study([fakes.scenario("t", sonde={"threshold": 0.2, "interval": 2.0})],
                      methods=["all", "coin", "never"], starts=None,
                      out_dir=tmp_path / "alone", plumes_dir=tmp_path / "plumes", jobs=1,
                      seed=ROOT, progress=False, trial_fn=fakes.fake_trial,
                      plumes=fakes.FakePlumes(), known_methods=fakes.METHODS)
    assert read(alone.trials_csv).drop(columns="wall_s").equals(
        frames[names[-1]].drop(columns="wall_s"))


def test_points_that_keep_the_plume_share_it_others_get_their_own(tmp_path):
    sweep(tmp_path, grid=("sonde.threshold=0.1,0.2",), methods=["all"])
    ensured = (tmp_path / "plumes" / "ensure.log").read_text().split()
    assert ensured == ["t"]  # one plume for both points
    summary = sweep(tmp_path, grid=("flow.velocity=[1.2247, 1.2247],[-1.0, 1.0]",),
                    methods=["all"], out="sw2")
    dirs = {json.loads((s.study_json).read_text())["plumes"]["t"] for _, s in summary.points}
    assert len(dirs) == 2  # two plumes, two files
    base, other = sorted(dirs, key=len)
    assert Path(base).parent == tmp_path / "plumes"  # the scenario's own plume: shared
    assert Path(other).parent.parent == tmp_path / "plumes"  # the other one: its own directory
    texts = {Path(p).read_text() for p in dirs}
    assert texts == {"plume t"}  # (the fake's content) in two files that never overwrite


def test_a_trial_no_swept_field_reaches_runs_once_and_is_stored_everywhere(tmp_path):
    CALLS.clear()
    # a method's parameter section enters only that method's trial keys: the fake method
    # 'all' has the same trials at both values of Proposed's sigma_hit
    summary = sweep(tmp_path, grid=("tracker.proposed.sigma_hit=1,2",), methods=["all"],
                    trial_fn=counted_trial)
    (p1, s1), (p2, s2) = summary.points
    a, b = read(s1.trials_csv), read(s2.trials_csv)
    assert a.equals(b)  # the same keys: a method's trials depend only on its own section
    assert len(CALLS) == len(a)  # run once, stored in both points
    for _, row in a.iterrows():
        for s in (s1, s2):
            assert (s.out_dir / "trials" / f"{row.key}.json").is_file()
            assert (s.out_dir / "trials" / row.log).read_bytes().startswith(b"log t ")
    assert not (tmp_path / "sw" / ".staging").exists()


def test_interrupted_sweep_resumes_to_the_clean_rows(tmp_path):
    clean = sweep(tmp_path, out="clean")
    with pytest.raises(KeyboardInterrupt):
        sweep(tmp_path, out="resumed", trial_fn=fakes.Interrupt(after=40))
    manifest = read_sweep_manifest(tmp_path / "resumed" / "sweep.json")
    assert manifest.status == "interrupted"
    statuses = [json.loads((tmp_path / "resumed" / p.dir / "study.json").read_text())["status"]
                for p in manifest.points]
    assert set(statuses) == {"interrupted"}
    resumed = sweep(tmp_path, out="resumed")
    assert read_sweep_manifest(resumed.sweep_json).status == "complete"
    for (pc, sc), (pr, sr) in zip(clean.points, resumed.points, strict=True):
        assert pc.name == pr.name
        assert read(sc.trials_csv).drop(columns="wall_s").equals(
            read(sr.trials_csv).drop(columns="wall_s"))


def test_killed_sweep_resumes_to_the_clean_rows(tmp_path):
    """kill -9 stand-in: the sweep process dies (os._exit) inside its 50th trial."""
    clean = sweep(tmp_path, out="clean")
    code = ("from pathlib import Path\n"
            "from tests.campaign.test_sweep import sweep\n"
            f"sweep(Path({str(tmp_path)!r}), out='killed')\n")
    env = {**os.environ, "FAKE_DIE_AFTER": "50", "FAKE_COUNTER": str(tmp_path / "counter"),
           "PYTHONPATH": str(REPO)}
    proc = subprocess.run([sys.executable, "-c", code], env=env, cwd=REPO, capture_output=True)
    assert proc.returncode == 9, proc.stderr.decode()[-2000:]
    assert read_sweep_manifest(tmp_path / "killed" / "sweep.json").status == "running"
    stored = sum(len(list((tmp_path / "killed" / p.name / "trials").glob("*.json")))
                 for p, _ in clean.points)
    assert stored == 49
    resumed = sweep(tmp_path, out="killed")
    assert sum(s.executed for _, s in resumed.points) == \
        sum(s.rows for _, s in clean.points) - 49 + sum(
            s.errors for _, s in clean.points)  # stored errors are retried
    for (_, sc), (_, sr) in zip(clean.points, resumed.points, strict=True):
        assert read(sc.trials_csv).drop(columns="wall_s").equals(
            read(sr.trials_csv).drop(columns="wall_s"))


def test_a_smaller_grid_into_a_sweep_is_refused_unless_forced(tmp_path):
    sweep(tmp_path, methods=["all"])
    with pytest.raises(InputError, match="also holds the point"):
        sweep(tmp_path, grid=("sonde.threshold=0.1", "sonde.interval=1,2"), methods=["all"])
    forced = sweep(tmp_path, grid=("sonde.threshold=0.1", "sonde.interval=1,2"),
                   methods=["all"], replace=True)
    assert forced.points and all(s.executed == 0 for _, s in forced.points)
    assert len(read_sweep_manifest(forced.sweep_json).points) == 2
    wider = sweep(tmp_path, grid=("sonde.threshold=0.1,0.2,0.4", "sonde.interval=1,2"),
                  methods=["all"])  # more points: fine, the stored ones are reused
    assert [s.executed == 0 for _, s in wider.points] == [True] * 4 + [False] * 2


def test_dry_run_writes_nothing(tmp_path):
    preview = sweep(tmp_path, dry_run=True)
    assert len(preview.points) == 4
    assert all(p.first_round == 2 * 3 * 4 for _, p in preview.points)
    assert not (tmp_path / "sw").exists() and not (tmp_path / "plumes").exists()


def test_bad_input_writes_nothing(tmp_path):
    with pytest.raises(InputError, match="unknown method"):
        sweep(tmp_path, methods=["all", "nope"])
    assert not (tmp_path / "sw").exists() and not (tmp_path / "plumes").exists()


def test_parallel_sweep_matches_the_sequential_one(tmp_path):
    one = sweep(tmp_path, out="one", methods=["all", "coin"])
    two = sweep(tmp_path, out="two", methods=["all", "coin"], jobs=2)
    for (_, a), (_, b) in zip(one.points, two.points, strict=True):
        assert read(a.trials_csv).drop(columns="wall_s").equals(
            read(b.trials_csv).drop(columns="wall_s"))
        assert not list((b.out_dir / "trials").glob(".*"))  # no markers or temporaries


def test_a_sweep_in_use_is_refused_and_left_as_it_was(tmp_path):
    from sourcetrack.campaign.lock import StudyLock

    first = sweep(tmp_path, methods=["all"])
    before = first.sweep_json.read_text()
    with StudyLock(tmp_path / "sw"), pytest.raises(InputError, match="another compare or sweep"):
        sweep(tmp_path, methods=["all"])
    assert first.sweep_json.read_text() == before
