"""One compare per study directory: a live owner is refused, a stale lock is taken over."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys

import pytest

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
