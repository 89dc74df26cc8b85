"""Forked local workers: how they are chosen, what they inherit, and that they die with the
study process."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import pytest
from joblib import cpu_count

from sourcetrack.campaign import forked
from sourcetrack.campaign.backends import executor_broken, local_executor, submit_deaf
from sourcetrack.errors import InputError

REPO = Path(__file__).resolve().parents[2]
linux_only = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork: Linux")


def test_the_start_method_defaults_to_fork_on_linux_only(monkeypatch):
    monkeypatch.delenv(forked.START_ENV, raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert forked.worker_start() == "fork"
    monkeypatch.setattr(sys, "platform", "darwin")
    assert forked.worker_start() == "loky"
    monkeypatch.setenv(forked.START_ENV, "loky")
    monkeypatch.setattr(sys, "platform", "linux")
    assert forked.worker_start() == "loky"


@pytest.mark.parametrize(("platform", "value", "says"), [
    ("linux", "spawn", "must be one of fork, loky, got 'spawn'"),
    ("darwin", "fork", "Linux only"),
])
def test_a_bad_start_method_names_the_variable(monkeypatch, platform, value, says):
    monkeypatch.setattr(sys, "platform", platform)
    monkeypatch.setenv(forked.START_ENV, value)
    with pytest.raises(InputError, match=says) as err:
        forked.worker_start()
    assert err.value.field == forked.START_ENV


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_the_cli_rejects_a_bad_start_method_with_exit_2(tmp_path, jobs):
    """Checked at the boundary, also where no worker would start (one job)."""
    env = {**os.environ, "PYTHONPATH": str(REPO), forked.START_ENV: "threads"}
    proc = subprocess.run(
        [sys.executable, "-m", "sourcetrack.cli", "compare", str(REPO / "scenarios" / "a.yaml"),
         "--out", str(tmp_path / "out"), "--jobs", jobs],
        capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and forked.START_ENV in lines[0] and "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()


def _environment() -> tuple[int, int, str | None, tuple[int, ...]]:
    from threadpoolctl import threadpool_info

    blas = tuple(lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas")
    return os.getpid(), os.getppid(), os.environ.get("OMP_NUM_THREADS"), blas


@linux_only
def test_forked_workers_are_children_with_the_thread_caps(monkeypatch):
    from threadpoolctl import threadpool_limits

    monkeypatch.setenv(forked.START_ENV, "fork")
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    cap = max(cpu_count() // 2, 1)
    with threadpool_limits(limits=cap + 1, user_api="blas"):  # what the workers inherit
        executor = local_executor(2)
    try:
        assert executor is local_executor(2)  # kept for the process's next study
        seen = {submit_deaf(executor, _environment).result(timeout=60) for _ in range(8)}
        assert {ppid for _, ppid, *_ in seen} == {os.getpid()}
        assert {caps for *_, caps, _ in seen} == {str(cap)}
        # The BLAS library was loaded before the fork: its own thread count is capped too.
        assert {blas for *_, blas in seen} == {(cap,) * len(next(iter(seen))[3])}
        assert next(iter(seen))[3]  # numpy's BLAS is there to cap
    finally:
        forked.stop()


def _assert_replaced(old, new, old_pid: int) -> None:
    """``new`` is another executor, with other workers, and ``old``'s are all gone."""
    assert new is not old
    assert submit_deaf(new, os.getpid).result(timeout=60) != old_pid
    assert not any(p.is_alive() for p in (old._processes or {}).values())


@linux_only
def test_a_broken_executor_is_replaced(monkeypatch):
    monkeypatch.setenv(forked.START_ENV, "fork")
    executor = local_executor(2)
    try:
        pid = submit_deaf(executor, os.getpid).result(timeout=60)
        os.kill(pid, signal.SIGKILL)
        deadline = time.monotonic() + 30
        while not executor_broken(executor) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert executor_broken(executor)
        _assert_replaced(executor, local_executor(2), pid)
    finally:
        forked.stop()


@linux_only
def test_another_size_replaces_the_executor(monkeypatch):
    monkeypatch.setenv(forked.START_ENV, "fork")
    try:
        two = local_executor(2)
        first = submit_deaf(two, os.getpid).result(timeout=60)
        _assert_replaced(two, local_executor(1), first)
    finally:
        forked.stop()


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.fixture
def idle_executor(monkeypatch):
    """The process's forked executor of two workers, with a short idle time set per test
    (``idle_executor(seconds)``) after its start: its own timer (300 s, armed by its start-up
    task) is cancelled by the next submit, so a slow moment before that cannot stop it."""
    monkeypatch.setenv(forked.START_ENV, "fork")

    def make(idle_s: float):
        executor = local_executor(2)
        executor.idle_s = idle_s
        return executor

    yield make
    forked.stop()


@linux_only
def test_idle_workers_are_stopped_and_then_replaced(idle_executor):
    """As loky's idle workers exit: a process that keeps running after its studies (a
    notebook) does not keep its workers."""
    executor = idle_executor(0.3)
    pids = {submit_deaf(executor, os.getpid).result(timeout=60) for _ in range(4)}
    deadline = time.monotonic() + 30
    while not (executor_broken(executor) and all(map(_gone, pids))) \
            and time.monotonic() < deadline:
        time.sleep(0.05)
    assert executor_broken(executor) and all(map(_gone, pids))
    with pytest.raises(BrokenProcessPool):
        executor.submit(os.getpid)
    _assert_replaced(executor, local_executor(2), next(iter(pids)))


@linux_only
def test_a_busy_executor_is_not_stopped_as_idle(idle_executor):
    """The idle clock starts when the last task ends: a task longer than it runs to the end."""
    executor = idle_executor(0.2)
    long = submit_deaf(executor, time.sleep, 1.5)
    time.sleep(0.5)
    short = submit_deaf(executor, os.getpid)  # submitted while the long one runs
    assert short.result(timeout=60) > 0
    assert long.result(timeout=60) is None  # a stop mid-task would fail it


@linux_only
def test_a_task_ending_while_the_executor_stops_arms_no_timer(idle_executor):
    executor = idle_executor(60.0)
    task = submit_deaf(executor, time.sleep, 0.3)
    executor.cancel_idle_timer()  # what stop() does first, before killing the workers
    task.result(timeout=60)
    time.sleep(0.1)  # the done-callbacks run in the executor's own thread
    assert executor._idle_timer is None


@linux_only
def test_a_pool_stopped_for_idleness_just_after_its_check_is_replaced(tmp_path, monkeypatch):
    """The runner checks its executor, then submits: an idle stop in between (a timer firing
    at that moment) must not reach the study as BrokenProcessPool."""
    from sourcetrack.campaign.backends import LokyRunner

    monkeypatch.setenv(forked.START_ENV, "fork")
    try:
        pool = LokyRunner(2, None, tmp_path, False, None)
        stopped = pool._pool()
        old_pid = submit_deaf(stopped, os.getpid).result(timeout=60)
        stopped.idle_stopped = True  # as the timer does, then it stops the executor
        forked.stop(stopped)
        real_pool = LokyRunner._pool
        handed = [stopped]  # the check already passed: the stopped one is handed out once
        monkeypatch.setattr(pool, "_pool", lambda: handed.pop() if handed else real_pool(pool))
        assert pool._submit(os.getpid).result(timeout=60) != old_pid
    finally:
        forked.stop()


class _Cycle:
    def __init__(self) -> None:
        self.me = self


@linux_only
def test_the_parents_garbage_stays_collectable(monkeypatch):
    """The heap is frozen only while the workers fork: a cycle that was garbage then is
    still collected in the parent afterwards."""
    import gc
    import weakref

    monkeypatch.setenv(forked.START_ENV, "fork")
    cycle = _Cycle()
    alive = weakref.ref(cycle)
    del cycle
    try:
        local_executor(2)
        assert gc.get_freeze_count() == 0
        gc.collect()
        assert alive() is None
    finally:
        forked.stop()


@linux_only
def test_another_thread_gets_lokys_workers(monkeypatch):
    """Workers forked from a thread would die when it ends (their parent-death signal
    follows the thread): from any thread but the main one, loky starts them."""
    import threading
    from concurrent.futures import ProcessPoolExecutor

    from sourcetrack.campaign.backends import local_start, stop_local_workers

    monkeypatch.setenv(forked.START_ENV, "fork")
    got = {}

    def start() -> None:
        got["start"] = local_start()
        got["executor"] = local_executor(1)

    thread = threading.Thread(target=start)
    thread.start()
    thread.join()
    try:
        assert local_start() == "fork" and got["start"] == "loky"
        assert not isinstance(got["executor"], ProcessPoolExecutor)
        assert submit_deaf(got["executor"], os.getpid).result(timeout=120) != os.getpid()
    finally:
        got["executor"].shutdown(wait=True, kill_workers=True)
        stop_local_workers()


def _gone(pid: int) -> bool:
    """Exited (a zombie counts: nobody may reap it in a container)."""
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return True
    return "State:\tZ" in state or "State:\tX" in state


@linux_only
def test_forked_workers_die_with_the_study_process(tmp_path):
    """A forked worker holds the task pipe's write end itself, so it would wait on it for ever
    once the study process is killed; it asks for SIGKILL when its parent dies."""
    script = (
        "import os, signal, sys\n"
        "from sourcetrack.campaign import forked\n"
        "ex = forked.forked_executor(2, {}, 300.0)\n"
        "ex.submit(os.getpid).result(timeout=60)\n"  # every worker is forked on the first
        "print(' '.join(map(str, ex._processes)), flush=True)\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = tmp_path / "pids.txt"
    # Files, not pipes: a worker left alive would hold a pipe open and block the wait.
    with open(out, "w") as fh, open(tmp_path / "stderr.txt", "w") as err:
        proc = subprocess.run([sys.executable, "-c", script], stdout=fh, stderr=err, env=env,
                              cwd=tmp_path, timeout=120)
    pids = [int(p) for p in out.read_text().split()]
    try:
        assert proc.returncode == -signal.SIGKILL, (tmp_path / "stderr.txt").read_text()
        assert len(pids) == 2
        deadline = time.monotonic() + 30
        while not all(_gone(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert all(_gone(p) for p in pids)
    finally:  # never leave them behind, whatever failed
        for p in pids:
            if not _gone(p):
                os.kill(p, signal.SIGKILL)
