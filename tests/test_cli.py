"""The command line: bad input is one line, exit code 2, nothing written."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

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
    assert "``" not in proc.stdout  # plain text, not the docstrings' markup


def test_set_overrides_are_validated(tmp_path):
    for item, needle in [
        ("guidance.polcy=x", "--set guidance.polcy"),
        ("guidance.policy=x", "guidance.policy"),
        ("nothing", "FIELD=VALUE"),
        ("plume.depth=-1", "plume.depth"),
    ]:
        proc = _cli("simulate", str(SCENARIOS / "a.yaml"), "--set", item, "--out",
                    str(tmp_path / "p"))
        assert proc.returncode == 2, item
        assert needle in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "p").exists()


def test_set_override_changes_the_trial(tmp_path):
    import json

    base = ["trial", str(SCENARIOS / "a.yaml"), "--plumes", str(tmp_path / "p"), "--out",
            str(tmp_path / "t")]
    a = json.loads(_cli(*base).stdout.strip().splitlines()[-1])
    b = json.loads(_cli(*base, "--set", "guidance.policy=on_arrival").stdout.strip()
                   .splitlines()[-1])
    assert a["updates"] != b["updates"] or a["estimate"] != b["estimate"]


def test_trial_on_a_stochastic_plume_realises_it_from_the_seed(tmp_path):
    base = ["trial", str(SCENARIOS / "turbulent" / "a.yaml"), "--plumes", str(tmp_path / "p"),
            "--out", str(tmp_path / "t"), "--seed", "2", "--set", "tracker.max_time=60"]
    proc = _cli(*base)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["variant"] == "a_turbulent-1" and result["updates"] > 0
    assert any((tmp_path / "t").glob("a_turbulent-1_proposed_seed2*.h5"))
    assert not (tmp_path / "p").exists()  # nothing cached: realised per trial


@pytest.mark.parametrize(
    "args",
    [
        ["trial", str(SCENARIOS / "a.yaml"), "--seed", "abc"],
        ["trial", str(SCENARIOS / "a.yaml"), "--bogus"],
        ["nope"],
        ["compare"],
        ["methods", "extra"],
    ],
)
def test_usage_errors_are_one_line_exit_2(args):
    proc = _cli(*args)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


def test_no_arguments_shows_help():
    proc = _cli()
    assert proc.returncode == 0 and "Usage" in proc.stdout + proc.stderr


@pytest.mark.parametrize(
    "args",
    [
        ["simulate", str(SCENARIOS / "a.yaml"), "--out", "{file}"],
        ["trial", str(SCENARIOS / "a.yaml"), "--out", "{file}"],
        ["trial", str(SCENARIOS / "a.yaml"), "--plumes", "{file}"],
        ["compare", str(SCENARIOS / "a.yaml"), "--plumes", "{file}", "--out", "{dir}/s"],
        ["compare", str(SCENARIOS / "a.yaml"), "--out", "{file}"],
    ],
)
def test_output_path_that_is_a_file(tmp_path, args):
    afile = tmp_path / "afile"
    afile.write_text("keep me")
    proc = _cli(*[a.format(file=afile, dir=tmp_path) for a in args])
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr and str(afile) in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert afile.read_text() == "keep me"
    assert not (tmp_path / "s").exists()


def test_compare_rejects_differing_study_sections(tmp_path):
    other = tmp_path / "b2.yaml"
    other.write_text((SCENARIOS / "b.yaml").read_text() + "study: {seed: 5}\n")
    proc = _cli("compare", str(SCENARIOS / "a.yaml"), str(other), "--out", str(tmp_path / "s"))
    assert proc.returncode == 2
    assert "study.seed" in proc.stderr and "b2.yaml" in proc.stderr
    assert not (tmp_path / "s").exists()


def test_compare_names_the_flag_or_the_scenario_field(tmp_path):
    """A bad sampling value is reported where the user set it: a flag, or the YAML field."""
    proc = _cli("compare", str(SCENARIOS / "a.yaml"), "--max-trials", "2", "--out",
                str(tmp_path / "s"), "--plumes", str(tmp_path / "p"))
    assert proc.returncode == 2 and "--max-trials: " in proc.stderr, proc.stderr
    proc = _cli("compare", str(SCENARIOS / "a.yaml"), "--set", "study.max_trials=2", "--out",
                str(tmp_path / "s"), "--plumes", str(tmp_path / "p"))
    assert proc.returncode == 2 and "a.yaml: study.max_trials: " in proc.stderr, proc.stderr


MISBEHAVING = Path(__file__).resolve().parent / "plugins" / "misbehaving.py"


def test_compare_with_errored_trials_exits_1(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "sourcetrack.cli", "compare", str(SCENARIOS / "a.yaml"),
         "--methods", "raises", "--starts", "1", "--jobs", "1", "--out", str(tmp_path / "s"),
         "--plumes", str(tmp_path / "p")],
        capture_output=True, text=True, timeout=600, cwd=REPO,
        env={**os.environ, "SOURCETRACK_PLUGINS": str(MISBEHAVING)})
    assert proc.returncode == 1, proc.stderr
    assert "this method always fails" in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_ctrl_c_during_compare_exits_130_and_marks_the_study_interrupted(tmp_path, jobs):
    """As from a terminal: SIGINT to the whole process group (with --jobs 2, the workers too)."""
    started = tmp_path / "started"
    args = [sys.executable, "-m", "sourcetrack.cli", "compare", str(SCENARIOS / "a.yaml"),
            "--methods", "sleepy", "--starts", "1", "--jobs", jobs, "--out", str(tmp_path / "s"),
            "--plumes", str(tmp_path / "p")]
    env = {**os.environ, "SOURCETRACK_PLUGINS": str(MISBEHAVING),
           "SLEEPY_STARTED": str(started)}
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=REPO, env=env, start_new_session=True)
    deadline = time.monotonic() + 300
    running = tmp_path / "s" / "study.json"  # written when the trials start
    while not (started.exists() and running.exists()) and time.monotonic() < deadline \
            and proc.poll() is None:
        time.sleep(0.1)
    time.sleep(0.5)
    assert running.exists(), proc.communicate()
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    study = json.loads((tmp_path / "s" / "study.json").read_text())
    assert study["status"] == "interrupted"
    deadline = time.monotonic() + 60  # and no worker outlives the study
    while time.monotonic() < deadline:
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.2)
    else:
        raise AssertionError("worker processes are still running after the interrupt")


@pytest.mark.parametrize("after_s", [0.0, 0.3])
def test_ctrl_c_after_a_complete_compare_is_not_an_interruption(tmp_path, after_s):
    """A Ctrl-C once the study is saved complete and its summary shown (while loky stops its
    workers and joins its threads at exit): exit 0 as the study, nothing on stderr, never a
    traceback ("Exception ignored in threading") nor a death by the signal."""
    args = [sys.executable, "-m", "sourcetrack.cli", "compare", str(SCENARIOS / "a.yaml"),
            "--methods", "cimb", "--starts", "1", "--jobs", "2", "--out", str(tmp_path / "s"),
            "--plumes", str(tmp_path / "p")]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=REPO, start_new_session=True)
    for line in proc.stdout:  # timed from the summary line, not from the start
        if "results:" in line:
            time.sleep(after_s)
            os.killpg(proc.pid, signal.SIGINT)
            break
    _, err = proc.communicate(timeout=120)
    err = "\n".join(e for e in err.splitlines() if "compiling kernels" not in e)
    assert proc.returncode == 0, (proc.returncode, err)
    assert err == "", err
    assert json.loads((tmp_path / "s" / "study.json").read_text())["status"] == "complete"


@pytest.mark.parametrize(("args", "needle"), [
    (["trial", str(SCENARIOS / "a.yaml"), "--seed", str(2**70)], "--seed: must be below 2^63"),
    (["compare", str(SCENARIOS / "a.yaml"), "--starts", "3"], "--starts: start index 3"),
])
def test_more_bad_arguments_are_one_line(tmp_path, args, needle):
    proc = _cli(*args, "--plumes", str(tmp_path / "p"), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr


def test_version():
    proc = _cli("--version")
    assert proc.returncode == 0 and proc.stdout.startswith("sourcetrack ")


def test_the_heap_is_frozen_after_the_last_exit_handler():
    """The command's exit skips the interpreter's final collections (main's last handler
    freezes the heap); a handler registered before main runs after it and sees the freeze."""
    code = ("import atexit, gc, sys\n"
            "atexit.register(lambda: print('frozen', gc.get_freeze_count() > 0))\n"
            "from sourcetrack.cli import main\n"
            "sys.argv = ['sourcetrack', '--version']\n"
            "main()\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[-1] == "frozen True"


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs a read-only /proc")
def test_an_unwritable_output_directory_is_refused_before_any_work(tmp_path):
    proc = _cli("trial", str(SCENARIOS / "a.yaml"), "--plumes", str(tmp_path / "p"), "--out",
                "/proc/sourcetrack-out")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--out: cannot write in /proc" in lines[0], proc.stderr
    assert not (tmp_path / "p").exists()  # nothing computed


def test_methods_json_lists_parameters_with_defaults():
    proc = _cli("methods", "--json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["methods"]["proposed"]["parameters"]["sigma_hit"]["default"] == 1.0
    assert data["methods"]["bessel"]["label"] == "Bessel"
    assert data["common"]["max_time"]["default"] == 600.0


def test_trial_into_a_closed_pipe_still_writes_its_log_and_figures(tmp_path):
    """``sourcetrack trial … --plot | head -1``: the reader goes, the work is still done."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "sourcetrack.cli", "trial", str(SCENARIOS / "a.yaml"), "--plot",
         "--plumes", str(tmp_path / "p"), "--out", str(tmp_path / "t")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=REPO)
    proc.stdout.close()  # the reader is gone before the first line
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err.decode()
    (log,) = (tmp_path / "t").glob("a-1_proposed_seed0_*.h5")
    assert log.with_name(log.stem + "_trajectory.png").exists()


def test_ctrl_c_during_a_plume_solve_exits_130_and_writes_no_plume(tmp_path):
    """The solve runs in compiled chunks: an interrupt is seen between them, not at the end."""
    out = tmp_path / "plumes"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sourcetrack.cli", "simulate", str(SCENARIOS / "a.yaml"),
         "--out", str(out), "--set", "plume.resolution=0.5", "--set", "plume.duration=8000",
         "--set", "plume.output_interval=20"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
    time.sleep(15.0)  # imports and a first compilation done, well inside a solve of a minute
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError("the solve did not stop within 20 s of Ctrl-C") from None
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert not list(out.glob("*.h5"))


def test_duplicate_scenario_names_name_the_file(tmp_path):
    proc = _cli("compare", str(SCENARIOS / "a.yaml"), str(SCENARIOS / "a.yaml"), "--out",
                str(tmp_path / "s"), "--plumes", str(tmp_path / "p"))
    assert proc.returncode == 2
    line = proc.stderr.strip().splitlines()
    assert len(line) == 1 and "a.yaml: name: is 'a', as in" in line[0], proc.stderr


def test_simulate_writes_one_realisation_of_a_stochastic_plume(tmp_path):
    from sourcetrack.sim.store import load_plume

    scenario = str(SCENARIOS / "turbulent" / "a.yaml")
    short = ["--set", "plume.duration=60", "--set", "plume.output_interval=5"]
    for out, seed in (("s3", "3"), ("s3again", "3"), ("s4", "4")):
        proc = _cli("simulate", scenario, "--out", str(tmp_path / out), "--seed", seed, *short,
                    *(["--plot", "--ensemble", "3"] if out == "s3" else []))
        assert proc.returncode == 0, proc.stderr
    a, again, other = (load_plume(tmp_path / d / f"a_turbulent_seed{s}.h5")
                       for d, s in (("s3", 3), ("s3again", 3), ("s4", 4)))
    assert a.concentration.shape == (13, 50, 100) and a.concentration.max() > 0
    assert (a.concentration == again.concentration).all()  # the seed's realisation
    assert not (a.concentration == other.concentration).all()
    assert (tmp_path / "s3" / "a_turbulent_seed3.png").stat().st_size > 10_000
    proc = _cli("simulate", scenario, "--out", str(tmp_path / "x"), "--ensemble", "0", "--plot")
    assert proc.returncode == 2 and "--ensemble" in proc.stderr


@pytest.mark.parametrize("command", ["simulate", "trial", "animate", "compare", "report", "methods",
                                     ""])
def test_help_shows_plain_types_not_typer_annotations(command):
    from typer.testing import CliRunner

    from sourcetrack.cli import app

    result = CliRunner().invoke(app, [command, "--help"] if command else ["--help"],
                                env={"COLUMNS": "100"})
    assert result.exit_code == 0
    for annotation in ("<bool>", "<list[", "<int>", "<str>", "<path>", "``"):
        assert annotation not in result.output, (command, annotation)


def test_compare_dry_run_plans_and_writes_nothing(tmp_path):
    proc = _cli("compare", str(SCENARIOS / "a.yaml"), "--out", str(tmp_path / "s"), "--plumes",
                str(tmp_path / "p"), "--methods", "proposed,cimb", "--dry-run")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert lines[-1].startswith("16 trials now, at most 40 in all")
    assert sum("stored   0  now   4  at most  10" in line for line in lines) == 4
    assert "cruise_speed: 2.0" in proc.stdout  # the resolved scenario
    assert not list(tmp_path.iterdir())


def test_the_compile_note_appears_on_a_first_run_only(tmp_path):
    """A fresh numba cache: the note, once; the same cache warm: no note."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    args = [sys.executable, "-m", "sourcetrack.cli", "trial", str(SCENARIOS / "a.yaml"),
            "--plumes", str(tmp_path / "p"), "--out", str(tmp_path / "t"), "--set",
            "tracker.max_time=30", "--set", "plume.duration=150"]
    first = subprocess.run(args, capture_output=True, text=True, cwd=REPO, env=env, timeout=600)
    assert first.returncode == 0, first.stderr
    assert first.stderr.count("compiling kernels (first run only") == 1
    again = subprocess.run(args, capture_output=True, text=True, cwd=REPO, env=env, timeout=600)
    assert again.returncode == 0 and "compiling" not in again.stderr, again.stderr


def test_simulate_refuses_two_scenarios_that_would_write_one_file(tmp_path):
    other = tmp_path / "other.yaml"
    other.write_text((SCENARIOS / "b.yaml").read_text().replace("name: b", "name: a"))
    proc = _cli("simulate", str(SCENARIOS / "a.yaml"), str(other), "--out", str(tmp_path / "p"))
    assert proc.returncode == 2 and "both would write a.h5" in proc.stderr
    assert not (tmp_path / "p").exists() or not list((tmp_path / "p").iterdir())


def test_trials_of_two_scenarios_with_one_name_keep_both_logs_and_say_the_plume_changed(
        tmp_path):
    """Trial logs are named by content: another scenario called ``a`` gets its own log, the
    same trial again replaces its own; the plume file (one per name) is recomputed, said."""
    other = tmp_path / "other.yaml"
    other.write_text((SCENARIOS / "a.yaml").read_text().replace("rate: 100.0", "rate: 50.0"))
    args = ("--plumes", str(tmp_path / "p"), "--out", str(tmp_path / "t"))
    first = _cli("trial", str(SCENARIOS / "a.yaml"), *args)
    assert first.returncode == 0, first.stderr
    second = _cli("trial", str(other), *args)
    assert second.returncode == 0, second.stderr
    assert "a.h5: holds the plume of other settings of scenario 'a'" in second.stderr
    logs = sorted((tmp_path / "t").glob("a-1_proposed_seed0_*.h5"))
    assert len(logs) == 2
    again = _cli("trial", str(other), *args)  # the same trial: its own log, no new one
    assert again.returncode == 0 and "holds the plume" not in again.stderr
    assert sorted((tmp_path / "t").glob("a-1_proposed_seed0_*.h5")) == logs
    assert json.loads(first.stdout.splitlines()[-1]) != json.loads(second.stdout.splitlines()[-1])


@pytest.mark.parametrize("args", [
    ["trial", str(SCENARIOS / "a.yaml"), "--method", "m" * 5000],
    ["compare", str(SCENARIOS / "a.yaml"), "--methods", "m" * 5000, "--dry-run"],
    ["compare", str(SCENARIOS / "a.yaml"), "--set", "guidance.policy=" + "p" * 5000, "--dry-run"],
    ["compare", str(SCENARIOS / "a.yaml"), "--set", "plume.solver=" + "s" * 5000, "--dry-run"],
    ["compare", str(SCENARIOS / "a.yaml"), "--set", "k" * 5000 + "=1", "--dry-run"],
])
def test_error_lines_cut_what_they_echo(tmp_path, args):
    proc = _cli(*args, "--plumes", str(tmp_path / "p"), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and len(lines[0]) < 400, lines[0][:300]


@pytest.mark.parametrize("command", ["simulate", "compare"])
def test_ctrl_c_while_numba_compiles_still_exits_130(tmp_path, command):
    """A fresh numba cache: the interrupt arrives while kernels compile (numba would swallow a
    KeyboardInterrupt raised in its callbacks and carry on); it is held, then honoured."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    args = [sys.executable, "-m", "sourcetrack.cli", command, str(SCENARIOS / "a.yaml")]
    args += (["--out", str(tmp_path / "p")] if command == "simulate" else
             ["--out", str(tmp_path / "s"), "--plumes", str(tmp_path / "p"), "--jobs", "2"])
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=REPO, env=env, start_new_session=True)
    time.sleep(4.0)  # past the imports, into the first compile
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "Exception ignored" not in err, err


QUICK = ["--set", "tracker.max_time=30", "--set", "plume.duration=150", "--starts", "1",
         "--min-trials", "2", "--min-successes", "1", "--max-trials", "2", "--jobs", "1"]


def _rows(study_dir: Path) -> list[list[str]]:
    import csv

    with open(study_dir / "trials.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return [[v for k, v in r.items() if k != "wall_s"] for r in rows]


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_compare_alternatives_give_the_rows_of_separate_studies(tmp_path, jobs):
    """The study and its alternatives run together on one pool (in this process with one
    job, on loky workers with two), each leaving what a separate run would."""
    plumes = str(tmp_path / "p")
    proc = _cli("compare", str(SCENARIOS / "a.yaml"), *QUICK, "--jobs", jobs,
                "--methods", "proposed,bessel", "--out", str(tmp_path / "s"), "--plumes", plumes,
                "--alternative", "r20:bessel:tracker.bessel.emission_rate=20",
                "--alternative", "arrival:-:guidance.policy=on_arrival")
    assert proc.returncode == 0, proc.stderr
    assert not (tmp_path / "s" / ".staging").exists()
    assert "# alternative r20" in proc.stdout and "# alternative arrival" in proc.stdout
    for label, methods, field in (("r20", "bessel", "tracker.bessel.emission_rate=20"),
                                  ("arrival", "proposed,bessel", "guidance.policy=on_arrival")):
        alone = _cli("compare", str(SCENARIOS / "a.yaml"), *QUICK, "--methods", methods,
                     "--set", field, "--out", str(tmp_path / f"alone-{label}"), "--plumes",
                     plumes)
        assert alone.returncode == 0, alone.stderr
        got, want = _rows(tmp_path / f"s-{label}"), _rows(tmp_path / f"alone-{label}")
        assert got == want and len(got) == 2 * len(methods.split(","))
    assert _rows(tmp_path / "s") != _rows(tmp_path / "s-arrival")  # the override took effect


def test_compare_alternative_scenarios_give_the_rows_of_their_own_studies(tmp_path):
    """--alternative-scenarios: other scenario files beside the study, alone and with an
    --alternative's setting, as separate compares of those files leave them."""
    plumes = str(tmp_path / "p")
    a, b = str(SCENARIOS / "a.yaml"), str(SCENARIOS / "b.yaml")
    proc = _cli("compare", a, *QUICK, "--methods", "proposed", "--out", str(tmp_path / "s"),
                "--plumes", plumes, "--alternative-scenarios", f"other={b}",
                "--alternative-scenarios", f"other-arrival={b}",
                "--alternative", "other-arrival:-:guidance.policy=on_arrival")
    assert proc.returncode == 0, proc.stderr
    assert "# alternative other-arrival" in proc.stdout and "# alternative other:" in proc.stdout
    for label, extra in (("other", []), ("other-arrival", ["--set", "guidance.policy=on_arrival"])):
        alone = _cli("compare", b, *QUICK, "--methods", "proposed", *extra,
                     "--out", str(tmp_path / f"alone-{label}"), "--plumes", plumes)
        assert alone.returncode == 0, alone.stderr
        got, want = _rows(tmp_path / f"s-{label}"), _rows(tmp_path / f"alone-{label}")
        assert got == want and {r[0] for r in got} == {"b-1"}, got
    assert _rows(tmp_path / "s-other") != _rows(tmp_path / "s-other-arrival")


def test_compare_refuses_alternative_scenarios_of_another_study_section(tmp_path):
    """Their trials would run with the study's seed and sampling rule, not their own."""
    other = tmp_path / "b.yaml"
    other.write_text((SCENARIOS / "b.yaml").read_text() + "\nstudy:\n  seed: 7\n")
    proc = _cli("compare", str(SCENARIOS / "a.yaml"), "--out", str(tmp_path / "s"), "--plumes",
                str(tmp_path / "p"), "--alternative-scenarios", f"x={other}")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "study.seed" in proc.stderr and str(other) in proc.stderr
    assert not (tmp_path / "s").exists()


def test_compare_alternative_sharing_trials_stores_each_log_in_each_study(tmp_path):
    """A Bessel setting does not reach proposed's trials: the same keys in both studies, run
    once on the workers and placed in both directories (a link or copy, then the move)."""
    proc = _cli("compare", str(SCENARIOS / "a.yaml"), *QUICK, "--jobs", "2",
                "--methods", "proposed,bessel", "--out", str(tmp_path / "s"), "--plumes",
                str(tmp_path / "p"), "--alternative", "r20:-:tracker.bessel.emission_rate=20")
    assert proc.returncode == 0, proc.stderr
    import csv

    logs = {}
    for name in ("s", "s-r20"):
        with open(tmp_path / name / "trials.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert rows and all(r["log"] for r in rows)
        for r in rows:
            assert (tmp_path / name / "trials" / r["log"]).is_file(), (name, r["log"])
        logs[name] = {r["method"]: r["log"] for r in rows}
    assert logs["s"]["proposed"] == logs["s-r20"]["proposed"]  # the same trials
    assert logs["s"]["bessel"] != logs["s-r20"]["bessel"]
    shared = logs["s"]["proposed"]  # run once: one log file, linked into both studies
    assert os.path.samefile(tmp_path / "s" / "trials" / shared,
                            tmp_path / "s-r20" / "trials" / shared)


@pytest.mark.parametrize(("flag", "value", "needle"), [
    ("--alternative", "nolabel", "LABEL:METHODS:FIELD=VALUE"),
    ("--alternative", "x:-:guidance.policy", "LABEL:METHODS:FIELD=VALUE"),
    ("--alternative", "../up:-:guidance.policy=on_arrival", "names a directory"),
    ("--alternative", "x:-:guidance.nope=1", "guidance.nope"),
    ("--alternative-scenarios", "nolabel", "LABEL=FILE"),
    ("--alternative-scenarios", "x=", "LABEL=FILE"),
    ("--alternative-scenarios", "../up=a.yaml", "names a directory"),
    ("--alternative-scenarios", "x=missing.yaml", "missing.yaml"),
])
def test_compare_refuses_a_bad_alternative_before_running_anything(tmp_path, flag, value, needle):
    proc = _cli("compare", str(SCENARIOS / "a.yaml"), "--out", str(tmp_path / "s"), "--plumes",
                str(tmp_path / "p"), flag, value)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in proc.stderr
    assert not list(tmp_path.iterdir())


def test_simulate_plot_redraws_only_what_changed(tmp_path):
    """``simulate --plot`` on a cached plume keeps its figure when nothing it is drawn from
    changed, and draws it again when the scenario did."""
    scenario = str(SCENARIOS / "a.yaml")
    short = ["--set", "plume.duration=30", "--set", "workspace.cell=10"]
    png = tmp_path / "p" / "a.png"
    first = _cli("simulate", scenario, "--out", str(tmp_path / "p"), "--plot", *short)
    assert first.returncode == 0, first.stderr
    drawn = png.stat().st_mtime_ns
    again = _cli("simulate", scenario, "--out", str(tmp_path / "p"), "--plot", *short)
    assert again.returncode == 0, again.stderr
    assert f"snapshots {png} (cached)" in again.stdout
    assert png.stat().st_mtime_ns == drawn
    changed = _cli("simulate", scenario, "--out", str(tmp_path / "p"), "--plot", *short,
                   "--set", "source.position=[100, 100]")
    assert changed.returncode == 0, changed.stderr
    assert "(cached)" not in changed.stdout and png.stat().st_mtime_ns != drawn
