"""One compare per study directory: a live owner is refused, a stale lock is taken over."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys

import pytest

from sourcetrack.campaign.backends import stop_local_workers
from sourcetrack.campaign.lock import LOCK_NAME
from sourcetrack.errors import InputError
from tests.campaign.test_study import study


def _lock(out, pid, host=None):
    out.mkdir(parents=True, exist_ok=True)
    (out / LOCK_NAME).write_text(json.dumps(
        {"host": host or socket.gethostname(), "pid": pid, "started_utc": "then"}))


def test_a_running_owner_is_refused_with_one_line(tmp_path):
    _lock(tmp_path / "out", os.getpid())  # this very process: alive
    with pytest.raises(InputError, match="another compare") as exc:
        study(tmp_path)
    assert "\n" not in str(exc.value) and str(os.getpid()) in str(exc.value)
    assert not (tmp_path / "out" / "trials.csv").exists()


def test_a_refused_study_starts_no_workers(tmp_path, monkeypatch):
    import sourcetrack.campaign.study as study_module

    started = []
    monkeypatch.setattr(study_module, "start_local_workers", started.append)
    _lock(tmp_path / "out", os.getpid())
    with pytest.raises(InputError, match="another compare"):
        study(tmp_path, jobs=2)
    assert started == []
    (tmp_path / "out" / LOCK_NAME).unlink()  # the same study, free now, starts them
    try:
        assert study(tmp_path, jobs=2).rows > 0
    finally:
        stop_local_workers()
    assert started == [2]


def test_a_lock_from_another_host_is_refused(tmp_path):
    _lock(tmp_path / "out", 1, host="elsewhere.example")
    with pytest.raises(InputError, match="on elsewhere.example"):
        study(tmp_path)


def test_a_stale_lock_is_taken_over_and_released(tmp_path):
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    _lock(tmp_path / "out", gone.pid)
    summary = study(tmp_path)
    assert summary.rows > 0
    assert not (tmp_path / "out" / LOCK_NAME).exists()


def test_a_run_starting_in_the_same_instant_never_reads_an_empty_lock(tmp_path, monkeypatch):
    """A second run that looks at the lock while the first is still writing its content: it
    must find the owner named (or nothing yet), never an empty, unreadable lock."""
    import sourcetrack.campaign.lock as lock_module

    real_dump = json.dump
    seen: list[str] = []

    def peek_then_dump(obj, fh):
        if not seen:  # the other run arrives while this one is about to write its content
            path = tmp_path / LOCK_NAME
            seen.append(path.read_text() if path.exists() else "<none>")
        real_dump(obj, fh)

    monkeypatch.setattr(lock_module.json, "dump", peek_then_dump)
    with lock_module.StudyLock(tmp_path):
        pass
    assert seen[0] == "<none>" or json.loads(seen[0])["pid"] == os.getpid()
    for name in os.listdir(tmp_path):
        assert not name.endswith(".tmp")


def test_an_unreadable_lock_is_refused_without_question_marks(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / LOCK_NAME).write_text("")
    with pytest.raises(InputError, match="another compare") as exc:
        study(tmp_path)
    assert "?" not in str(exc.value) and "\n" not in str(exc.value)
