"""Worker processes that draw a report's figures and example strips (``report --jobs N``)
while the main process goes on reading the alternatives and computing the statistics.

Matplotlib's rendering (savefig) is most of a report's time and runs on one core; a figure is
drawn in the main process, pickled (a few ms) and rendered in a worker, which gives the same
PNG and PDF bytes. The pool exists only for ``jobs > 1``: ``--jobs 1`` draws everything in
place, as before. Workers are forked on Linux (they start with the modules already imported)
and spawned elsewhere; they ignore Ctrl-C, which the main process handles by cancelling what
has not started and waiting for what has, so no worker outlives the report.
"""

from __future__ import annotations

import multiprocessing
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from typing import TypeVar

from sourcetrack.errors import WorkError
from sourcetrack.interrupts import held_interrupts
from sourcetrack.report import figures
from sourcetrack.report.options import check_jobs

T = TypeVar("T")


def _start_method() -> str:
    return "fork" if sys.platform.startswith("linux") else "spawn"


def _worker_init() -> None:
    """Ctrl-C reaches the whole process group: the main process alone acts on it (a worker
    interrupted while waiting for work would die with a traceback). The worker starts with
    SIGINT blocked (``_sigint_blocked``), so none arrives before it is ignored."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


@contextmanager
def _sigint_blocked() -> Iterator[None]:
    """SIGINT held back in the block (the workers start inside it and inherit the mask); one
    that came meanwhile is raised when the block ends."""
    block = (hasattr(signal, "pthread_sigmask")
             and threading.current_thread() is threading.main_thread())
    if block:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        if block:
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


@contextmanager
def drawing_pool(jobs: int,
                 warm_up: Sequence[Callable[[], None]] = ()) -> Iterator[Executor | None]:
    """``jobs`` worker processes for the block, every figure ``figures._render`` is given in
    it rendered there; None (and no process) for ``jobs == 1``. ``warm_up`` runs here first
    (imports, font caches): forked workers start with it done instead of each doing it. The
    pool is shut down on every way out of the block: what has not started is cancelled, what
    runs is waited for."""
    check_jobs(jobs)
    if jobs == 1:
        yield None
        return
    if _start_method() == "fork":
        for prepare in warm_up:
            prepare()
    pool: ProcessPoolExecutor | None = None
    try:
        with _sigint_blocked():
            pool = ProcessPoolExecutor(max_workers=jobs,
                                       mp_context=multiprocessing.get_context(_start_method()),
                                       initializer=_worker_init)
            pool.submit(int)  # the workers start here (all at once when forked)
        with figures.rendering_in(pool):
            yield pool
    finally:
        if pool is not None:
            with held_interrupts():  # a second Ctrl-C here would leave the workers behind
                pool.shutdown(wait=True, cancel_futures=True)


def _died(exc: BrokenProcessPool) -> WorkError:
    return WorkError(f"a report worker process died ({exc}); rerun with --jobs 1")


def submit(pool: Executor, fn: Callable[..., T], *args: object) -> Future[T]:
    """``pool.submit``; a pool broken by a worker that died is a WorkError."""
    try:
        return pool.submit(fn, *args)
    except BrokenProcessPool as exc:
        raise _died(exc) from None


def result(pending: Future[T]) -> T:
    """The task's result, or the exception it raised (an InputError as the serial path raises
    it); a worker that died (killed, out of memory) is a WorkError."""
    try:
        return pending.result()
    except BrokenProcessPool as exc:
        raise _died(exc) from None
