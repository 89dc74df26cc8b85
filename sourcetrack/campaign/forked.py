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
wait on it for ever. Elsewhere, or with ``SOURCETRACK_WORKERS=loky``, loky starts them.
"""

from __future__ import annotations

import contextlib
import gc
import multiprocessing
import os
import signal
import sys
from concurrent.futures import ProcessPoolExecutor

from sourcetrack.errors import InputError

#: The environment variable that picks how local workers start: ``fork`` (Linux's default)
#: or ``loky`` (fresh interpreters; the default elsewhere, where forking is not safe).
START_ENV = "SOURCETRACK_WORKERS"
START_METHODS = ("fork", "loky")
_PR_SET_PDEATHSIG = 1  # linux/prctl.h

_CURRENT: dict[str, tuple[ProcessPoolExecutor, int]] = {}  # the executor and its size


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


def forked_executor(jobs: int, env: dict[str, str]) -> ProcessPoolExecutor:
    """The process's executor of ``jobs`` forked workers, each with ``env`` set (the thread
    caps); a broken, shut-down or differently sized one is stopped and replaced. Call it from
    the main thread (``backends.local_executor`` does): a worker's parent-death signal
    follows the thread that forked it."""
    current, size = _CURRENT.get("executor", (None, 0))
    if current is not None:
        if not broken(current) and size == jobs:
            return current
        stop(current)
    executor = ProcessPoolExecutor(max_workers=jobs,
                                   mp_context=multiprocessing.get_context("fork"),
                                   initializer=_init_worker,
                                   initargs=(os.getpid(), env, _blas_threads(env)))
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
    """Whether ``executor`` can take no more work: a worker died, or it was shut down (its
    own flags, private, hence read with defaults)."""
    return bool(getattr(executor, "_broken", False) or getattr(executor, "_shutdown_thread", False))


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
    current = _CURRENT.get("executor", (None, 0))[0]
    if executor is None or executor is current:
        executor = current
        _CURRENT.pop("executor", None)
    if executor is None:
        return
    kill_workers(executor)
    with contextlib.suppress(Exception):
        executor.shutdown(wait=True, cancel_futures=True)
