"""Local workers forked from the study process (Linux's default; docs/performance.md §3).

A loky worker is a new interpreter: before its first trial it imports numpy, pydantic, the
configuration, the trial modules and numba again, about 0.7 s of CPU each, while the study
process does the same on the same cores. A worker forked from the study process after it has
loaded all of that starts with it in memory (shared with the parent until written), so on
two cores the paper's study reaches its first trial sooner and spends less CPU in all.

The executor is the standard library's ``ProcessPoolExecutor`` with the fork start method,
made only when the study asks for workers (after its imports and its scenarios), and kept
for the process's later studies like loky's reusable executor. A worker that dies breaks
it, as with loky; the study then kills the rest and forks a new one (``forked_executor``).
Each worker asks the kernel for SIGKILL when the study process dies (``PR_SET_PDEATHSIG``),
since a forked worker holds its own copy of the task pipe's write end and would otherwise
wait on it for ever. Workers left without work for ``idle_s`` are stopped, as loky's idle
workers exit, so that a long-lived process (a notebook, a service calling the API) does not
keep them after its studies; the next study forks new ones. (The decoded plume copies they
mapped stay in the RAM filesystem for the process's later studies, as with loky, until
``backends.stop_local_workers`` or the process's exit.) Elsewhere, or
with ``SOURCETRACK_WORKERS=loky``, loky starts them.
"""

from __future__ import annotations

import contextlib
import gc
import multiprocessing
import os
import signal
import sys
import threading
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

from sourcetrack.errors import InputError

#: The environment variable that picks how local workers start: ``fork`` (Linux's default)
#: or ``loky`` (fresh interpreters; the default elsewhere, where forking is not safe).
START_ENV = "SOURCETRACK_WORKERS"
START_METHODS = ("fork", "loky")
_PR_SET_PDEATHSIG = 1  # linux/prctl.h

_CURRENT: dict[str, tuple[ProcessPoolExecutor, int]] = {}  # the executor and its size
#: Held while the executor is replaced or stopped: an idle executor's timer thread stops it
#: beside the main thread, which must not fork a replacement while the old one still stops.
_CURRENT_LOCK = threading.RLock()


class IdleStoppingExecutor(ProcessPoolExecutor):
    """A ``ProcessPoolExecutor`` that stops its workers once it has had no work for
    ``idle_s`` seconds (a timer armed when its last task ends, cancelled by the next
    submit). Once stopped it is broken: a submit raises ``BrokenProcessPool``, and
    ``forked_executor`` forks a replacement."""

    def __init__(self, *args: object, idle_s: float, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.idle_s = float(idle_s)
        self._idle_lock = threading.Lock()
        self._outstanding = 0
        self._idle_timer: threading.Timer | None = None
        self._stopping = False
        self.idle_stopped = False

    def submit(self, fn, /, *args, **kwargs):  # type: ignore[no-untyped-def, override]
        with self._idle_lock:
            if self.idle_stopped:
                raise BrokenProcessPool("its workers were stopped after being idle")
            if self._idle_timer is not None:
                self._idle_timer.cancel()
                self._idle_timer = None
            self._outstanding += 1
        try:
            future = super().submit(fn, *args, **kwargs)
        except BaseException:
            self._task_done(None)
            raise
        future.add_done_callback(self._task_done)
        return future

    def _task_done(self, _future: Future | None) -> None:
        with self._idle_lock:
            self._outstanding -= 1
            if self._outstanding or self._stopping or broken(self):
                return  # busy, or stopped already (its failed tasks end here too)
            timer = threading.Timer(self.idle_s, self._expire)
            timer.daemon = True
            self._idle_timer = timer
            timer.start()

    def cancel_idle_timer(self) -> None:
        """No idle stop any more, and no timer armed by a task that ends from now on (the
        executor is being stopped anyway)."""
        with self._idle_lock:
            self._stopping = True
            if self._idle_timer is not None:
                self._idle_timer.cancel()
                self._idle_timer = None

    def _expire(self) -> None:
        with self._idle_lock:
            if (self._outstanding or self._stopping
                    or self._idle_timer is not threading.current_thread()):
                return  # work came in meanwhile (its submit cancelled this timer), or a stop
            self.idle_stopped = True
            self._idle_timer = None
        stop(self)


def worker_start() -> str:
    """``fork`` or ``loky``: from ``SOURCETRACK_WORKERS``, else fork on Linux only."""
    value = os.environ.get(START_ENV, "").strip()
    linux = sys.platform.startswith("linux")
    if not value:
        return "fork" if linux else "loky"
    if value not in START_METHODS:
        raise InputError(f"must be one of {', '.join(START_METHODS)}, got {value!r}",
                         field=START_ENV)
    if value == "fork" and not linux:
        raise InputError("fork is offered on Linux only (use loky)", field=START_ENV)
    return value


def forked_executor(jobs: int, env: dict[str, str], idle_s: float) -> ProcessPoolExecutor:
    """The process's executor of ``jobs`` forked workers, each with ``env`` set (the thread
    caps), stopped after ``idle_s`` seconds without work; a broken, shut-down, idle-stopped
    or differently sized one is stopped and replaced. Call it from the main thread
    (``backends.local_executor`` does): a worker's parent-death signal follows the thread
    that forked it."""
    with _CURRENT_LOCK:
        return _current_or_new(jobs, env, idle_s)


def _current_or_new(jobs: int, env: dict[str, str], idle_s: float) -> ProcessPoolExecutor:
    current, size = _CURRENT.get("executor", (None, 0))
    if current is not None:
        if not broken(current) and size == jobs:
            return current
        stop(current)
    executor = IdleStoppingExecutor(max_workers=jobs,
                                    mp_context=multiprocessing.get_context("fork"),
                                    initializer=_init_worker,
                                    initargs=(os.getpid(), env, _blas_threads(env)),
                                    idle_s=idle_s)
    # Fork every worker now (the fork start method starts them all on the first task) with
    # the heap frozen: a worker's collections then skip the inherited objects instead of
    # touching (and so copying) their pages. The parent's own collections take them again.
    gc.freeze()
    try:
        executor.submit(int)  # returns once every worker is forked
    finally:
        gc.unfreeze()
    _CURRENT["executor"] = (executor, jobs)
    return executor


def broken(executor: ProcessPoolExecutor) -> bool:
    """Whether ``executor`` can take no more work: a worker died, or it was shut down or
    stopped when idle (its own flags, private, hence read with defaults)."""
    return bool(getattr(executor, "_broken", False) or getattr(executor, "_shutdown_thread", False)
                or getattr(executor, "idle_stopped", False))


def _blas_threads(env: dict[str, str]) -> int | None:
    """The BLAS threads a worker may use: the cap in ``env`` (None: no cap to apply)."""
    value = env.get("OPENBLAS_NUM_THREADS") or env.get("OMP_NUM_THREADS") or ""
    return int(value) if value.isdigit() and int(value) > 0 else None


def _init_worker(parent_pid: int, env: dict[str, str], blas_threads: int | None) -> None:
    """In a new worker: die with the parent, take the thread caps, and ignore Ctrl-C (the
    study process handles it; the inherited handler is the parent's). The BLAS library was
    loaded (and its thread count read) before the fork, so the cap is applied to it directly
    (threadpoolctl), not only through the environment. (numba's thread count cannot change
    after its import; sourcetrack has no parallel kernels.)"""
    import ctypes

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent_pid:  # the parent died before the request took effect
        os._exit(1)
    os.environ.update(env)
    if blas_threads is not None:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=blas_threads, user_api="blas")


def kill_workers(executor: ProcessPoolExecutor) -> None:
    """SIGKILL every worker of ``executor``: it then fails what it held (broken)."""
    for process in list((getattr(executor, "_processes", None) or {}).values()):
        with contextlib.suppress(OSError, AttributeError, ValueError):
            process.kill()


def stop(executor: ProcessPoolExecutor | None = None) -> None:
    """Kill the workers of ``executor`` (default: this process's) and wait for its threads,
    so that a later fork does not happen beside them (other libraries' threads, such as
    pyarrow's allocator's, may still be alive: they are fork-safe)."""
    with _CURRENT_LOCK:  # the whole stop: no replacement forks while this one stops
        current = _CURRENT.get("executor", (None, 0))[0]
        if executor is None or executor is current:
            executor = current
            _CURRENT.pop("executor", None)
        if executor is None:
            return
        if isinstance(executor, IdleStoppingExecutor):
            executor.cancel_idle_timer()
        kill_workers(executor)
        with contextlib.suppress(Exception):
            executor.shutdown(wait=True, cancel_futures=True)
