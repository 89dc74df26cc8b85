"""run_study with fake trial functions, in-process (jobs=1): rule, rows, errors, resume."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import ClassVar

import pandas as pd
import pytest

from sourcetrack.campaign import CSV_COLUMNS, run_study, trial_seed
from sourcetrack.campaign.runner import FunctionTrials
from sourcetrack.campaign.sampling import SamplingRule, sequential_trials
from sourcetrack.errors import InputError
from tests.campaign import fakes

ROOT = 3
REPO = Path(__file__).resolve().parents[2]
PAPER_RULE = SamplingRule()


def study(tmp_path: Path, *, scenarios=None, methods=fakes.METHODS, out="out", **kw):
    args = dict(
        methods=list(methods),
        starts=None,
        out_dir=tmp_path / out,
        plumes_dir=tmp_path / "plumes",
        jobs=1,
        seed=ROOT,
        progress=False,
        trial_fn=fakes.fake_trial,
        plumes=fakes.FakePlumes(),
        known_methods=fakes.METHODS,
    )
    args.update(kw)
    return run_study([fakes.scenario("t")] if scenarios is None else scenarios, **args)


def read(path: Path) -> pd.DataFrame:
    return pd.read_csv(path, keep_default_na=False, dtype=str)


def stored_records(out_dir: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in (out_dir / "trials").glob("*.json")]


def expected_trials(scenario, start, method, rule=PAPER_RULE) -> list[str]:
    """The sequential rule applied to the fake's outcomes, trial by trial."""
    variant = f"{scenario.name}-{start}"
    seq = [
        fakes.outcome(scenario, start, method, trial_seed(ROOT, variant, j))
        for j in range(1, rule.max_trials + 1)
    ]
    as_outcome = [{"S": True, "F": False, "E": None}[k] for k in seq]
    return seq[: sequential_trials(as_outcome, rule)]


def test_rows_follow_the_rule(tmp_path):
    sc = fakes.scenario("t")
    summary = study(tmp_path, scenarios=[sc])
    df = read(summary.trials_csv)
    assert tuple(df.columns) == CSV_COLUMNS
    n_expected = 0
    for start in (1, 2):
        for method in fakes.METHODS:
            kinds = expected_trials(sc, start, method)
            n_expected += len(kinds)
            cell = df[(df.variant == f"t-{start}") & (df.method == method)]
            assert cell.trial.tolist() == [str(j) for j in range(1, len(kinds) + 1)]
            status = ["error" if k == "E" else "ok" for k in kinds]
            assert cell.status.tolist() == status
            success = {"S": "True", "F": "False", "E": ""}
            assert cell.success.tolist() == [success[k] for k in kinds]
            seeds = [str(trial_seed(ROOT, f"t-{start}", j)) for j in range(1, len(kinds) + 1)]
            assert cell.seed.tolist() == seeds
    # the scripted branches, spelt out
    counts = df[df.variant == "t-1"].groupby("method").size().to_dict()
    assert counts == {**counts, "all": 4, "recover": 5, "never": 10, "late": 7, "explode": 4}
    assert counts["errors"] == 7
    assert summary.rows == len(df) == n_expected
    assert summary.errors == (df.status == "error").sum() == 2 * (1 + 4)
    assert summary.exit_code == 1
    assert summary.executed == summary.rows and summary.reused == 0


def test_error_rows(tmp_path):
    summary = study(tmp_path, methods=["explode", "all"])
    df = read(summary.trials_csv)
    err = df[df.status == "error"]
    assert len(err) == 2 and set(err.method) == {"explode"} and set(err.trial) == {"2"}
    assert err.message.str.startswith("ValueError: boom in explode").all()
    for col in ("success", "error_m", "runtime_s", "estimate_x", "sci_m", "updates", "log"):
        assert (err[col] == "").all(), col
    record = json.loads((summary.out_dir / "trials" / f"{err.key.iloc[0]}.json").read_text())
    assert "Traceback" in record["traceback"] and "boom" in record["traceback"]
    cells = {(c.variant, c.method): c for c in summary.cells}
    explode = cells["t-1", "explode"]
    assert (explode.trials, explode.ok, explode.errors, explode.successes) == (4, 3, 1, 3)
    assert explode.success_rate == 1.0  # errors are not failures
    assert summary.error_messages[0].startswith("t-1 explode #2: ValueError")


def test_sys_exit_in_a_trial_is_an_error_row(tmp_path):
    summary = study(tmp_path, methods=["all"], trial_fn=fakes.exiting_trial)
    df = read(summary.trials_csv)
    assert df[df.trial == "1"].message.tolist() == ["SystemExit: 4"] * 2
    assert (df[df.trial != "1"].status == "ok").all()


def test_outputs_and_logs(tmp_path):
    sc = fakes.scenario("t")
    summary = study(tmp_path, scenarios=[sc], methods=["all", "explode"], starts=[2])
    df = read(summary.trials_csv)
    assert set(df.variant) == {"t-2"}
    ok = df[df.status == "ok"]
    for key, log in zip(ok.key, ok.log, strict=True):
        assert log == f"{key}.h5"
        assert (summary.out_dir / "trials" / log).read_bytes().startswith(b"log t 2 ")
    assert not list((summary.out_dir / "trials").glob(".*"))  # no temporaries or markers left
    meta = json.loads(summary.study_json.read_text())
    assert meta["status"] == "complete"
    assert meta["seed"] == ROOT and meta["methods"] == ["all", "explode"]
    assert meta["sampling"] == {"min_trials": 4, "min_successes": 3, "max_trials": 10}
    assert {"sourcetrack", "numpy", "python"} <= set(meta["versions"])
    assert meta["scenarios"][0]["resolved"] == sc.resolved()
    assert meta["summary"]["rows"] == len(df)


def test_plumes_made_once_before_trials(tmp_path):
    same = [fakes.scenario("t"), fakes.scenario("u")]  # same physics: one plume
    study(tmp_path, scenarios=same, methods=["all"])
    assert (tmp_path / "plumes" / "ensure.log").read_text().split() == ["t"]
    other = fakes.scenario("v", flow={"velocity": [-1.0, 1.0]})
    study(tmp_path, scenarios=[fakes.scenario("w"), other], methods=["all"], out="out2")
    assert sorted((tmp_path / "plumes" / "ensure.log").read_text().split()) == ["t", "v", "w"]
    # in-process (jobs=1): each plume loaded once, not once per trial
    loads = (tmp_path / "plumes" / "loads.log").read_text().split("\n")
    assert len([x for x in loads if x]) == 2


def test_rerun_reuses_everything(tmp_path):
    first = study(tmp_path, methods=["all", "never", "explode"])
    csv1 = first.trials_csv.read_text()
    first.trials_csv.unlink()  # the records are the truth: trials.csv is rebuilt from them
    again = study(tmp_path, methods=["all", "never", "explode"], retry_errors=False)
    assert again.executed == 0 and again.reused == first.rows
    assert again.trials_csv.read_text() == csv1
    assert (tmp_path / "plumes" / "ensure.log").read_text().split() == ["t"]  # not needed
    meta = json.loads(again.study_json.read_text())
    assert [r["executed"] for r in meta["earlier_runs"]] == [first.rows]  # timings survive
    assert meta["run"]["executed"] == 0
    retry = study(tmp_path, methods=["all", "never", "explode"])  # errors are retried
    assert retry.executed == first.errors == 2
    assert (
        read(retry.trials_csv)
        .drop(columns="wall_s")
        .equals(read(first.trials_csv).drop(columns="wall_s"))
    )


def test_interrupted_run_resumes_to_the_clean_rows(tmp_path):
    clean = study(tmp_path, out="clean")
    with pytest.raises(KeyboardInterrupt):
        study(tmp_path, out="resumed", trial_fn=fakes.Interrupt(after=23))
    meta = json.loads((tmp_path / "resumed" / "study.json").read_text())
    assert meta["status"] == "interrupted"
    stored = stored_records(tmp_path / "resumed")
    assert len(stored) == 22
    resumed = study(tmp_path, out="resumed")
    n_err = sum(r["status"] == "error" for r in stored)
    assert n_err > 0
    assert resumed.executed == clean.rows - 22 + n_err  # stored errors are retried
    a = read(clean.trials_csv).drop(columns="wall_s")
    b = read(resumed.trials_csv).drop(columns="wall_s")
    assert a.equals(b)


def test_killed_process_resumes_to_the_clean_rows(tmp_path):
    """kill -9 stand-in: the study process dies (os._exit) inside its 30th trial."""
    clean = study(tmp_path, out="clean")
    code = (
        "from pathlib import Path\n"
        "from tests.campaign.test_study import study\n"
        f"study(Path({str(tmp_path)!r}), out='killed')\n"
    )
    env = {
        **os.environ,
        "FAKE_DIE_AFTER": "30",
        "FAKE_COUNTER": str(tmp_path / "counter"),
        "PYTHONPATH": str(REPO),
    }
    proc = subprocess.run([sys.executable, "-c", code], env=env, cwd=REPO, capture_output=True)
    assert proc.returncode == 9, proc.stderr.decode()[-2000:]
    trials_dir = tmp_path / "killed" / "trials"
    stored = stored_records(tmp_path / "killed")
    assert len(stored) == 29
    assert list(trials_dir.glob(".*.running"))  # the dying trial's marker
    # debris a kill can leave: a half-written record and log (temporaries), a log with no record
    (trials_dir / ".abc.json.x.tmp").write_text('{"key": "ab')
    (trials_dir / "0123456789abcdef0123.h5").write_bytes(b"orphan")
    resumed = study(tmp_path, out="killed")
    n_err = sum(r["status"] == "error" for r in stored)
    assert resumed.executed == clean.rows - 29 + n_err  # stored errors are retried
    a = read(clean.trials_csv).drop(columns="wall_s")
    b = read(resumed.trials_csv).drop(columns="wall_s")
    assert a.equals(b)
    assert not b.duplicated(["variant", "method", "trial"]).any()


def test_changed_configuration_gets_new_trials(tmp_path):
    base = study(tmp_path, methods=["all"])
    keys_before = set(read(base.trials_csv).key)
    changed = fakes.scenario("t", sonde={"threshold": 0.2})
    after = study(tmp_path, methods=["all"], scenarios=[changed], replace=True)  # see below
    assert after.executed == after.rows == base.rows  # nothing reused
    keys_after = set(read(after.trials_csv).key)
    assert keys_before.isdisjoint(keys_after)
    assert len(list((tmp_path / "out" / "trials").glob("*.json"))) == 2 * base.rows
    # the study section does not change a trial: a new seed does
    resampled = fakes.scenario("t", sonde={"threshold": 0.2}, study={"max_trials": 12})
    assert study(tmp_path, methods=["all"], scenarios=[resampled]).executed == 0
    assert study(tmp_path, methods=["all"], scenarios=[changed], seed=4).executed == base.rows


def test_wider_rule_runs_only_the_extra_trials(tmp_path):
    narrow = study(tmp_path, methods=["never", "late"], max_trials=6)
    assert narrow.rows == 2 * (6 + 6)
    wide = study(tmp_path, methods=["never", "late"])
    assert wide.executed == 2 * (4 + 1)  # never: 7..10, late: 7
    clean = study(tmp_path, methods=["never", "late"], out="clean")
    assert read(wide.trials_csv).equals(read(clean.trials_csv))


def test_all_methods_face_the_same_seeds(tmp_path):
    df = read(study(tmp_path, methods=["all", "coin", "never"]).trials_csv)
    by = df.groupby(["variant", "trial"]).seed.nunique()
    assert (by == 1).all()


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"methods": []}, "no method given"),
        ({"methods": ["all", "nope"]}, "unknown method 'nope'; valid methods: all"),
        ({"methods": ["all", "all"]}, "listed twice"),
        ({"starts": [3]}, "start index 3 is out of range"),
        ({"starts": []}, "no start given"),
        ({"backend": "ray"}, "unknown backend"),
        ({"scheduler": "tcp://localhost:8786"}, "needs the dask backend"),
        ({"jobs": 0}, "jobs: "),
        ({"seed": -1}, "seed: "),
        ({"max_trials": 3}, "max_trials: "),
        ({"scenarios": [fakes.scenario("t"), fakes.scenario("t", starts=1)]}, "two scenarios"),
        ({"trial_fn": fakes.Unpicklable()}, "cannot be sent to worker processes"),
        ({"scenarios": []}, "no scenario given"),
    ],
)
def test_bad_input_writes_nothing(tmp_path, kw, match):
    with pytest.raises(InputError, match=match) as info:
        study(tmp_path, **kw)
    assert "\n" not in str(info.value)
    assert not (tmp_path / "out").exists()
    assert not (tmp_path / "plumes").exists()


def test_registry_is_the_default_method_check(tmp_path, monkeypatch):
    import sourcetrack.trackers as trackers

    monkeypatch.setattr(trackers, "available_methods", lambda: ["proposed"])
    with pytest.raises(InputError, match="valid methods: proposed"):
        study(tmp_path, methods=["all"], known_methods=None)


class _PreparingRunner(FunctionTrials):
    calls: ClassVar[list] = []

    def prepare(self, methods):
        self.calls.append(list(methods))


def test_the_runner_is_prepared_once_in_the_parent(tmp_path):
    _PreparingRunner.calls.clear()
    runner = _PreparingRunner(fakes.fake_trial, fakes.FakePlumes())
    study(tmp_path, methods=["all", "never"], runner=runner, trial_fn=None, plumes=None)
    assert _PreparingRunner.calls == [["all", "never"]]
    study(tmp_path, methods=["all", "never"], runner=runner, trial_fn=None, plumes=None)
    assert len(_PreparingRunner.calls) == 1  # nothing pending: nothing to prepare


def test_simulated_trials_prepare_builds_every_method():
    from sourcetrack.trackers import available_methods
    from sourcetrack.trial import SimulatedTrials

    SimulatedTrials().prepare(available_methods())  # must not raise for any registered method


class _RevisedPlumes(fakes.FakePlumes):
    """The same scenario text, but a plume whose content key changed (a solver revision)."""

    def key(self, scenario):
        return "revised-" + super().key(scenario)


def test_a_changed_plume_gets_new_trials(tmp_path):
    first = study(tmp_path, methods=["all"])
    again = study(tmp_path, methods=["all"], plumes=_RevisedPlumes())
    assert again.reused == 0 and again.executed == first.executed


def test_workers_are_capped_at_the_trials_that_can_run(tmp_path):
    """--jobs 1000 for 8 trials starts at most 8 workers (recorded in study.json)."""
    summary = study(tmp_path, scenarios=[fakes.scenario("t", starts=1)], methods=["all", "coin"],
                    jobs=1000)
    run = json.loads(summary.study_json.read_text())["run"]
    assert run["jobs"] == 8


def test_a_narrower_run_into_a_study_is_refused_unless_replacing(tmp_path):
    study(tmp_path, methods=["all", "coin"])
    with pytest.raises(InputError, match="also holds methods coin"):
        study(tmp_path, methods=["all"])
    with pytest.raises(InputError, match="also holds variants t-2"):
        study(tmp_path, methods=["all", "coin"], starts=[1])
    wider = study(tmp_path, methods=["all", "coin", "never"])  # covering more is fine
    assert {c.method for c in wider.cells} == {"all", "coin", "never"}
    narrow = study(tmp_path, methods=["all"], replace=True)
    assert {c.method for c in narrow.cells} == {"all"}


def test_a_run_with_changed_settings_under_the_same_name_is_refused_unless_replacing(tmp_path):
    first = study(tmp_path, methods=["all", "coin"])
    csv_before = first.trials_csv.read_bytes()
    changed = fakes.scenario("t", sonde={"threshold": 0.2})
    with pytest.raises(InputError,
                       match=r"t: sonde.threshold is 0.2 here but 0.1 in the stored study") as exc:
        study(tmp_path, scenarios=[changed], methods=["all", "coin"])
    assert exc.value.field == "replace" and "\n" not in str(exc.value)
    assert first.trials_csv.read_bytes() == csv_before  # nothing rewritten
    same = study(tmp_path, scenarios=[fakes.scenario("t", study={"max_trials": 6})],
                 methods=["all", "coin"])  # the study section is not what a trial depends on
    assert same.executed == 0
    replaced = study(tmp_path, scenarios=[changed], methods=["all", "coin"], replace=True)
    assert replaced.reused == 0 and replaced.executed > 0
    back = study(tmp_path, methods=["all", "coin"], replace=True)  # the old trials are still kept
    assert back.executed == 0 and back.reused == first.rows
    more = study(tmp_path, scenarios=[fakes.scenario("t", starts=3)], methods=["all", "coin"])
    assert more.rows > first.rows  # a start added: t-1 and t-2 are as they were


class WarningPlumes(fakes.FakePlumes):
    def ensure(self, scenario, plumes_dir):
        import warnings

        warnings.warn(f"plume of {scenario.name} looks odd", stacklevel=1)
        return super().ensure(scenario, plumes_dir)


def test_warnings_of_plumes_made_in_parallel_reach_the_parent(tmp_path):
    scenarios = [fakes.scenario("t"), fakes.scenario("v", flow={"velocity": [-1.0, 1.0]})]
    with pytest.warns(UserWarning) as caught:
        study(tmp_path, scenarios=scenarios, methods=["all"], jobs=2, plumes=WarningPlumes())
    said = {str(w.message) for w in caught}
    assert {"plume of t looks odd", "plume of v looks odd"} <= said


class PidPlumes(fakes.FakePlumes):
    """Logs which process ensures each plume; plumes of scenario ``cached`` are reusable."""

    def reusable(self, scenario, plumes_dir):
        return scenario.name == "cached"

    def ensure(self, scenario, plumes_dir):
        Path(plumes_dir).mkdir(parents=True, exist_ok=True)
        with open(Path(plumes_dir) / "ensured_by.log", "a") as fh:
            fh.write(f"{scenario.name} {os.getpid()}\n")
        return super().ensure(scenario, plumes_dir)


def test_reusable_plumes_are_ensured_here_and_the_others_on_the_workers(tmp_path):
    """A cached plume costs a few ms to check: the parent does it rather than wait for workers
    that may still be importing; the plumes to make still go to the workers, in parallel."""
    scenarios = [fakes.scenario("cached"), fakes.scenario("v", flow={"velocity": [-1.0, 1.0]}),
                 fakes.scenario("w", flow={"velocity": [1.0, -1.0]})]
    summary = study(tmp_path, scenarios=scenarios, methods=["all"], jobs=2, plumes=PidPlumes())
    assert summary.errors == 0
    by = dict(line.split() for line in (tmp_path / "plumes" / "ensured_by.log").read_text()
              .splitlines())
    assert set(by) == {"cached", "v", "w"}
    assert by["cached"] == str(os.getpid())
    assert by["v"] != str(os.getpid()) and by["w"] != str(os.getpid())
    # one plume left to make beside a reusable one: still made on a worker (the parent's
    # warm-up runs meanwhile), as when both were made there
    (tmp_path / "plumes" / "ensured_by.log").unlink()
    study(tmp_path, scenarios=scenarios[:2], methods=["all"], jobs=2, plumes=PidPlumes(),
          out="two")
    by = dict(line.split() for line in (tmp_path / "plumes" / "ensured_by.log").read_text()
              .splitlines())
    assert by["cached"] == str(os.getpid()) and by["v"] != str(os.getpid())


def test_the_progress_line_says_successes_errors_and_what_may_still_come():
    from sourcetrack.campaign.progress import describe

    assert describe(3, 0, 24, 60) == "trials (3 successes, planned 24, at most 60)"
    assert describe(5, 2, 30, 30) == "trials (5 successes, 2 errors)"
    assert describe(1, 1, 4, 4) == "trials (1 success, 1 error)"
    assert describe(0, 0, 4, 4) == "trials (0 successes)"


def test_at_most_counts_open_cells_at_max_trials(tmp_path):
    from sourcetrack.campaign.plan import StudyPlan
    from sourcetrack.campaign.sampling import SamplingRule

    rule = SamplingRule(4, 3, 10)
    plan = StudyPlan([fakes.scenario("t", starts=1)], ["all"], None, 0, rule, "fn",
                     {"t": "k"})
    status = plan.due(set())[1]
    assert status.at_most == 10 and status.successes == 0
    cell = plan.cells[0]
    for j in range(1, 5):
        plan.record(cell, j, {"status": "ok", "success": True})
    status = plan.due(set())[1]
    assert status.at_most == 4 and status.successes == 4  # 4 of 4: the cell is complete


class RefusingPlumes(fakes.FakePlumes):
    def ensure(self, scenario, plumes_dir):
        raise InputError("a plume input no backend can make", field="plume.depth")


def test_a_bad_plume_input_leaves_a_stored_study_as_it_was(tmp_path):
    summary = study(tmp_path, methods=["all"])
    csv_before = summary.trials_csv.read_text()
    manifest_before = json.loads(summary.study_json.read_text())
    with pytest.raises(InputError, match="no backend can make"):
        study(tmp_path, methods=["all"], scenarios=[fakes.scenario("t", source={
            "position": [0.0, 0.0], "rate": 3.0})], plumes=RefusingPlumes(), replace=True)
    assert summary.trials_csv.read_text() == csv_before
    assert json.loads(summary.study_json.read_text())["status"] == manifest_before["status"]
    with pytest.raises(InputError):  # into a new directory: nothing written at all
        study(tmp_path, methods=["all"], out="fresh", plumes=RefusingPlumes())
    assert not (tmp_path / "fresh").exists()


def test_trials_csv_refreshed_mid_run_without_fsync_and_fsynced_when_the_run_ends(
        tmp_path, monkeypatch):
    """The refreshes while a study runs are not fsynced (the records are the truth, and a
    rerun writes the table again); the table a finished run leaves is."""
    import sourcetrack.campaign.study as study_module
    from sourcetrack.campaign import store

    monkeypatch.setattr(study_module, "CSV_INTERVAL_S", -1.0)  # refresh after every result
    writes: list[bool] = []
    real_write = store.write_text_atomic

    def noting(target, text, durable=True):
        if Path(target).name == "trials.csv":
            writes.append(durable)
        return real_write(target, text, durable)

    monkeypatch.setattr(store, "write_text_atomic", noting)
    summary = study(tmp_path)
    assert summary.rows > 2 and len(writes) > 3
    assert writes[0] and writes[-1] and not any(writes[1:-1])
    assert len(read(summary.trials_csv)) == summary.rows
