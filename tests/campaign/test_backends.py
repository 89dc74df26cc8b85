"""Local workers: jobs=1 and jobs=2 (forked or loky) give the same rows; dead workers and stuck
trials become errors."""

from __future__ import annotations

import json
import os
from collections import Counter

import pandas as pd
import pytest

from sourcetrack.campaign.forked import START_ENV, worker_start
from tests.campaign import fakes
from tests.campaign.test_study import REPO, read, study

METHODS = ["recover", "late", "explode", "coin"]
SCENARIOS = [fakes.scenario("t"), fakes.scenario("v", flow={"velocity": [-1.0, 1.0]})]


def rows(summary) -> pd.DataFrame:
    return read(summary.trials_csv).drop(columns="wall_s")


@pytest.fixture(scope="module")
def loky_rows(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("loky")
    one = study(tmp, scenarios=SCENARIOS, methods=METHODS, out="jobs1", jobs=1)
    two = study(tmp, scenarios=SCENARIOS, methods=METHODS, out="jobs2", jobs=2)
    return tmp, one, two


@pytest.fixture(scope="module")
def loky_two(tmp_path_factory):
    """jobs=2 on loky's workers (new interpreters) instead of forked ones."""
    tmp = tmp_path_factory.mktemp("loky-workers")
    before = os.environ.get(START_ENV)
    os.environ[START_ENV] = "loky"
    try:
        return study(tmp, scenarios=SCENARIOS, methods=METHODS, out="jobs2", jobs=2)
    finally:
        if before is None:
            del os.environ[START_ENV]
        else:
            os.environ[START_ENV] = before


def test_jobs_1_and_2_agree(loky_rows):
    tmp, one, two = loky_rows
    assert (
        one.rows
        == two.rows
        == 2 * 2 * (5 + 7 + 4) + sum(c.trials for c in one.cells if c.method == "coin")
    )
    assert rows(one).equals(rows(two))
    assert two.errors == one.errors == 4


def test_forked_and_loky_workers_agree(loky_rows, loky_two):
    _, one, two = loky_rows
    assert json.loads(two.study_json.read_text())["run"]["workers"] == worker_start()
    assert json.loads(loky_two.study_json.read_text())["run"]["workers"] == "loky"
    assert rows(loky_two).equals(rows(two))
    assert rows(loky_two).equals(rows(one))


def test_workers_load_each_plume_once(loky_rows):
    tmp, _, two = loky_rows
    loads = [line.split() for line in (tmp / "plumes" / "loads.log").read_text().splitlines()]
    per_process = Counter((pid, name) for pid, name in loads)
    assert max(per_process.values()) == 1  # never once per trial
    assert len(loads) < two.executed
    # jobs=2: each plume file is decoded once for both workers (they map that one copy),
    # not once per worker; the jobs=1 study loaded them in this process.
    in_workers = Counter(name for pid, name in loads if int(pid) != os.getpid())
    assert sorted(in_workers.values()) == [1] * len(SCENARIOS), loads


def test_dead_worker_becomes_an_error_row(tmp_path):
    summary = study(
        tmp_path,
        starts=[1],
        methods=["crash", "all"],
        jobs=2,
        trial_fn=fakes.crashing_trial,
        known_methods=["crash", "all"],
    )
    df = read(summary.trials_csv)
    err = df[df.status == "error"]
    assert set(zip(err.method, err.trial, strict=True)) == {("crash", "2")}
    assert len(err) == 1  # every other trial ran normally
    assert err.message.str.startswith("worker process died").all()
    assert (df[df.status == "ok"].success == "True").all()
    assert len(df) == 2 * 4


def test_a_worker_dying_while_decoding_a_plume_does_not_stop_the_study(tmp_path):
    """The shared decode's dead worker breaks the executor; the trials then get a new one
    and load the plume from its file (before: loky's TerminatedWorkerError escaped)."""
    marker = tmp_path / "died"
    summary = study(tmp_path, scenarios=SCENARIOS, methods=["all"], jobs=2,
                    plumes=fakes.DecodeKillsAWorker(marker))
    assert marker.exists()  # a worker did die
    df = read(summary.trials_csv)
    assert summary.errors == 0 and (df.status == "ok").all()
    assert rows(summary).equals(rows(study(tmp_path, scenarios=SCENARIOS, methods=["all"],
                                           out="jobs1", jobs=1)))


def test_stuck_trial_times_out(tmp_path):
    summary = study(
        tmp_path,
        scenarios=[fakes.scenario("t", starts=1)],
        methods=["slow", "all"],
        jobs=2,
        trial_fn=fakes.slow_trial,
        known_methods=["slow", "all"],
        trial_timeout_s=1.5,
    )
    df = read(summary.trials_csv)
    assert len(df) == 8
    err = df[df.status == "error"]
    assert err[["method", "trial"]].values.tolist() == [["slow", "1"]]
    assert err.message.tolist() == ["timed out after 1.5 s"]


def test_a_field_realised_per_trial_needs_no_plume_file(tmp_path):
    summary = study(tmp_path, scenarios=[fakes.scenario("st", starts=1)], methods=["all"],
                    jobs=2, trial_fn=fakes.realised_trial, plumes=fakes.RealisedPlumes())
    df = read(summary.trials_csv)
    assert len(df) == 4 and (df.status == "ok").all(), df.message.tolist()
    assert not (tmp_path / "plumes").exists() or not list((tmp_path / "plumes").glob("*.txt"))


def test_ctrl_c_between_two_results_says_nothing_of_joblib(tmp_path, monkeypatch):
    """A Ctrl-C that lands while the parent stores a result (not inside joblib's ``next``):
    the round's generator is closed unconsumed, and joblib warns "N tasks which were still
    being processed by the workers have been cancelled". The study says "interrupted"
    itself; that line must not reach the user, whatever the process's warning filters."""
    import warnings

    import sourcetrack.campaign.study as study_module

    real = study_module.make_record
    calls = []

    def interrupted_after_first(*args, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(study_module, "make_record", interrupted_after_first)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")  # as a caller's own filters may be
        with pytest.raises(KeyboardInterrupt):
            study(tmp_path, scenarios=[fakes.scenario("t", starts=1)], methods=["slow", "all"],
                  jobs=2, trial_fn=fakes.slow_trial, known_methods=["slow", "all"])
    said = [str(w.message) for w in caught]
    assert not [m for m in said if "tasks which were" in m or "You could benefit" in m], said
    assert json.loads((tmp_path / "out" / "study.json").read_text())["status"] == "interrupted"


def test_decoded_plumes_of_a_killed_process_are_removed(tmp_path, monkeypatch):
    """A process killed before its exit handler leaves its decoded plumes in the temporary
    directory and in RAM; the next process that shares plumes removes them (a live one's
    stay)."""
    import subprocess
    import sys
    import tempfile

    from sourcetrack.campaign import backends

    disk, ram = tmp_path / "tmp", tmp_path / "shm"
    disk.mkdir(), ram.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(disk))
    monkeypatch.setattr(backends, "RAM_DIR", ram)
    monkeypatch.setattr(backends, "_SHARE_DIRS", [])
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    left = []
    for parent in (disk, ram):
        orphan = parent / f"sourcetrack-plumes-{dead}-abc"
        alive = parent / f"sourcetrack-plumes-{os.getppid()}-abc"
        for d in (orphan, alive):
            d.mkdir()
            (d / "x.pkl").write_bytes(b"0")
        left.append((orphan, alive))
    mine_ram, mine_disk = backends._share_dirs()
    for orphan, alive in left:
        assert not orphan.exists() and alive.exists()
    assert mine_disk.parent == disk and mine_ram.parent == ram
    backends._remove_shared()
    assert not mine_disk.exists() and not mine_ram.exists()


def test_without_a_ram_filesystem_plumes_are_shared_on_disk(tmp_path, monkeypatch):
    import tempfile

    from sourcetrack.campaign import backends

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setattr(backends, "RAM_DIR", tmp_path / "no-such-dir")
    monkeypatch.setattr(backends, "_SHARE_DIRS", [])
    ram, disk = backends._share_dirs()
    assert ram is None and disk.parent == tmp_path
    backends._remove_shared()


class _OnePlume:
    """A plume provider whose every file is the same small field."""

    def load(self, path):
        import numpy as np

        from sourcetrack.sim.plume import PlumeField

        return PlumeField(np.ones((2, 3, 4), np.float32), np.arange(2.0), np.arange(4.0),
                          np.arange(3.0))


@pytest.mark.parametrize(("free", "where"), [(1000, "ram"), (800, "disk")])
def test_a_decoded_plume_goes_to_ram_only_while_ram_stays_three_quarters_free(
        tmp_path, monkeypatch, free, where):
    """The copies are kept while the process runs, so they may fill at most a quarter of the
    RAM filesystem; past that they go to the disk (the 96-byte field leaves 1000 − 96 ≥ 750
    bytes free, but not 800 − 96)."""
    import shutil
    from collections import namedtuple

    import joblib
    import numpy as np

    from sourcetrack.campaign import worker

    real = shutil.disk_usage
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(1000, 1000 - free, free)
                        if str(p).startswith(str(tmp_path / "ram")) else real(p))
    (tmp_path / "ram").mkdir(), (tmp_path / "disk").mkdir()
    dest = worker.share_plume(_OnePlume(), "a.h5", "a.pkl", str(tmp_path / "ram"),
                              str(tmp_path / "disk"))
    assert dest == str(tmp_path / where / "a.pkl")
    assert sorted(p.name for p in tmp_path.rglob("*.pkl")) == ["a.pkl"]
    assert np.array_equal(joblib.load(dest, mmap_mode="c").concentration, np.ones((2, 3, 4)))


def test_a_decoded_plume_that_cannot_be_written_to_ram_goes_to_disk(tmp_path, monkeypatch):
    import joblib

    from sourcetrack.campaign import worker

    real = joblib.dump

    def full_in_ram(value, filename, *args, **kwargs):
        if str(filename).startswith(str(tmp_path / "ram")):
            raise OSError(28, "No space left on device")
        return real(value, filename, *args, **kwargs)

    monkeypatch.setattr(joblib, "dump", full_in_ram)
    (tmp_path / "ram").mkdir(), (tmp_path / "disk").mkdir()
    dest = worker.share_plume(_OnePlume(), "a.h5", "a.pkl", str(tmp_path / "ram"),
                              str(tmp_path / "disk"))
    assert dest == str(tmp_path / "disk" / "a.pkl")
    assert not list((tmp_path / "ram").iterdir())  # no half-written copy left behind


def test_a_worker_keeps_six_shared_plumes_mapped_while_their_trials_interleave(monkeypatch):
    """make reproduce's one run holds six plumes (a, b, c and the paper's three): a worker maps
    each shared plume once however its trials interleave, while plumes loaded into its own
    memory stay bounded by PLUME_CACHE_SIZE."""
    import joblib

    from sourcetrack.campaign import worker

    loads = Counter()

    def fake_load(path, mmap_mode=None):
        loads[path] += 1
        return f"plume {path}"

    monkeypatch.setattr(joblib, "load", fake_load)
    monkeypatch.setattr(worker, "_MAPPED", worker.OrderedDict())
    refs = [worker.SharedPlume(f"/shared/{k}.pkl", f"{k}.h5") for k in "abcdef"]
    for _ in range(5):
        for ref in refs:
            assert worker._plume(ref, None) == f"plume {ref.path}"
    assert loads == Counter({ref.path: 1 for ref in refs})
    assert worker.PLUME_CACHE_SIZE < len(refs) <= worker.MAPPED_CACHE_SIZE


def test_queued_trials_go_highest_index_first_in_the_order_they_came(tmp_path, monkeypatch):
    """The queue's order (the highest trial index first, equal indices in the order the study
    asked for them) against the plain rule: a stable sort of everything queued so far, after
    every batch, also after trials were put back at its head."""
    import random

    from sourcetrack.campaign import backends
    from sourcetrack.campaign.runner import TrialSpec

    monkeypatch.setattr(backends, "execute_trial", lambda spec, *rest: spec.key)
    rng = random.Random(3)
    pool = backends.LokyRunner(1, None, tmp_path, write_log=False, timeout_s=None)
    reference: list[TrialSpec] = []
    ran, expected = [], []
    for batch in range(40):
        specs = [TrialSpec(f"{batch}-{i}", {}, "", "s", "v", "s", 1, "m", rng.randint(1, 10), 0)
                 for i in range(rng.randint(0, 6))]
        pool.add_plume("s", None)
        if batch == 20:  # as after a killed executor: two trials put back at the head
            assert len(reference) >= 2 and pool._queue == reference
            back = [pool._queue.pop(), pool._queue.pop()]
            del reference[-2:]
            pool._queue[:0] = back
            pool._requeued = True
            reference[:0] = back
        pool.submit(specs)
        reference = sorted(reference + specs, key=lambda s: -s.trial)
        for _ in range(rng.randint(0, 3)):
            if reference:
                expected.append(reference.pop(0).key)
                ran += [spec.key for spec, _ in pool.results()]
    expected += [spec.key for spec in reference]
    while pool.busy():
        ran += [spec.key for spec, _ in pool.results()]
    assert ran == expected and len(ran) > 50


def test_the_resource_trackers_say_nothing_after_the_command(tmp_path):
    """A worker killed while it starts (bad input, a stopped study) can leave a lock its
    resource tracker removes when it exits, after the command, with two warnings that would
    follow the command's one-line error; they are not the user's concern. (loky's workers:
    forked ones start no resource tracker.)"""
    import subprocess
    import sys

    script = (
        "from joblib.externals.loky.backend import resource_tracker\n"
        "from sourcetrack.campaign.backends import local_executor, stop_local_workers\n"
        "import warnings\n"
        "local_executor(1)\n"
        "resource_tracker.register('/sourcetrack-test-no-such-lock', 'semlock')\n"
        "stop_local_workers()\n"
        "warnings.warn('the command keeps its own warnings')\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO), "SOURCETRACK_WORKERS": "loky"}
    env.pop("PYTHONWARNINGS", None)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env=env, cwd=tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "resource_tracker" not in proc.stderr, proc.stderr  # its pipe closes after it
    assert "the command keeps its own warnings" in proc.stderr


def test_the_logs_of_killed_workers_are_removed(tmp_path):
    """A worker killed while writing its log (a study stopped by a signal) leaves its
    temporary files; the next study's runner removes them, not a live worker's."""
    import subprocess
    import sys

    from sourcetrack.campaign.backends import LokyRunner

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    alive = str(os.getpid())
    names = {pid: [f".{'a' * 16}.{pid}.h5.tmp", f"..{'a' * 16}.{pid}.h5.tmp.x1y2.tmp"]
             for pid in (dead, alive)}
    for group in names.values():
        for name in group:
            (tmp_path / name).write_bytes(b"half")
    (tmp_path / "kept.h5").write_bytes(b"a finished log")
    LokyRunner(2, None, tmp_path, write_log=True, timeout_s=None)  # as a study starts
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == sorted([*names[alive], "kept.h5"])
