"""Where trials run: joblib/loky processes on this machine, or a dask.distributed cluster.

Both backends execute ``execute_trial`` (a module-level function, so it pickles by reference)
on a ``TrialSpec`` and know nothing of a method's internals: they call the trial function.
``execute_trial`` never raises for an ``Exception`` in a trial; it returns an error outcome
with the message, so one exploding trial becomes one ``error`` row and the study goes on.

loky (default). Trials run in rounds of ``joblib.Parallel(return_as="generator_unordered",
batch_size=1)``: each result is handed back (and stored) the moment it finishes. joblib
consumes its task iterator in a callback thread, so trials discovered while a round runs
(the dynamic rule's extra trials) wait for the next round, which starts as soon as the current
one drains. Workers load each plume once per process (a small LRU keyed by path and mtime)
and write logs straight into ``DIR/trials``. If a worker process dies (segfault, OOM kill) or a
round stalls past the timeout, joblib aborts the round; the trials that were running at that
moment (known from marker files) are rerun alone, so only a trial that kills its worker on its
own becomes an error row, and the others are simply requeued.

dask. ``client.submit``/``distributed.wait`` directly, never joblib's dask backend (which hangs
instead of raising when a worker dies or an argument does not pickle). A dead worker's task
is retried by the scheduler and ends as ``KilledWorker`` (an error row) after
``distributed.scheduler.allowed-failures``. At most as many trials are in flight as the
cluster has threads, so the per-trial timeout measures running time, not queueing; a trial
past it becomes an error row and its worker is restarted (a Python thread cannot be stopped).
Workers need no shared filesystem: a trial ships with its resolved scenario; each plume is
loaded once in the parent and installed in every worker process by a worker plugin
(``PlumeInstaller``), which dask also runs on workers that join or restart later, and the
trial's log comes back as bytes for the parent to store. (Scattering the plume instead does
not hold: dask's active memory manager drops the extra replicas within seconds, so workers
would fetch 50 MB again and again, and a restarted worker can take the last copy with it.)
"""

from __future__ import annotations

import contextlib
import hashlib
import multiprocessing
import signal
import time
import uuid
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, Protocol

from sourcetrack.campaign.runner import TrialRunner, TrialSpec
from sourcetrack.campaign.worker import (
    InstalledPlume,
    PlumePath,
    error_outcome,
    execute_trial,
    one_line,
    plume_installer,
)
from sourcetrack.errors import InputError

Result = tuple[TrialSpec, dict[str, Any]]


class Runner(Protocol):
    name: str

    def add_plume(self, scenario_key: str, path: Path | None) -> None:
        """Make the field at ``path`` (None: realised per trial) available to the workers."""

    def submit(self, specs: Sequence[TrialSpec]) -> None: ...

    def busy(self) -> bool: ...

    def results(self) -> list[Result]: ...

    def describe(self) -> dict[str, Any]: ...

    def close(self) -> None: ...


@contextlib.contextmanager
def workers_deaf_to_ctrl_c() -> Iterator[None]:
    """SIGINT blocked in this thread meanwhile: processes and threads started now inherit the
    block (a signal mask survives fork and exec, and Python does not unblock it). A Ctrl-C
    meanwhile is delivered on exit."""
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - not POSIX
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _nothing() -> None:
    return None


def start_loky_workers(jobs: int) -> None:
    """Start joblib's reusable loky pool of ``jobs`` workers, and its manager thread, deaf to
    Ctrl-C: a Ctrl-C at the terminal then reaches only this process, which stops the study and
    its workers, instead of every worker also printing a KeyboardInterrupt traceback. Later
    ``Parallel(n_jobs=jobs, backend="loky")`` calls reuse the pool (a worker that dies is
    replaced by the manager thread, deaf too). Called before each round: a pool that broke
    (a worker died) is rebuilt by the next ``Parallel`` call, and must start deaf too."""
    if jobs < 2:
        return
    from multiprocessing import resource_tracker as stdlib_tracker

    from joblib import Parallel, delayed
    from joblib.externals.loky.backend import resource_tracker as loky_tracker

    # Both trackers unblock SIGINT after starting their process (SIG_UNBLOCK, not a restore):
    # start them first, so that nothing lifts the block while the workers are started.
    stdlib_tracker.ensure_running()
    loky_tracker.ensure_running()
    with workers_deaf_to_ctrl_c():
        Parallel(n_jobs=jobs, backend="loky")(delayed(_nothing)() for _ in range(jobs))


#: joblib warns when a round's generator is closed before it is consumed ("N tasks which were
#: still being processed by the workers have been cancelled", or "N tasks have been
#: successfully executed but not used"; both end with this advice). That happens when a
#: Ctrl-C lands while the parent handles a result, between two ``next`` calls (a Ctrl-C inside
#: ``next`` takes joblib's other path, which says nothing): hence only now and then. The study
#: says "interrupted" itself. ``LokyRunner`` closes its rounds with this silenced; the
#: process-wide filter is a backstop for a generator collected later (a second Ctrl-C).
JOBLIB_EARLY_EXIT = r".*You could benefit from adjusting the input task iterator"
warnings.filterwarnings("ignore", message=JOBLIB_EARLY_EXIT, category=UserWarning)


class LokyRunner:
    """Rounds of ``joblib.Parallel(backend="loky", return_as="generator_unordered")``."""

    name = "loky"

    def __init__(
        self,
        jobs: int,
        runner: TrialRunner,
        trials_dir: Path,
        write_log: bool,
        timeout_s: float | None,
    ):
        self.jobs = jobs
        self.runner = runner
        self.trials_dir = Path(trials_dir)
        self.write_log = write_log
        self.timeout_s = timeout_s
        self._refs: dict[str, PlumePath | None] = {}
        self._queue: list[TrialSpec] = []
        self._suspects: list[TrialSpec] = []
        self._round: Any = None
        self._pending: dict[str, TrialSpec] = {}
        self._blind_aborts = 0
        for stale in self.trials_dir.glob(".*.running"):
            with contextlib.suppress(FileNotFoundError):
                stale.unlink()

    def add_plume(self, scenario_key: str, path: Path | None) -> None:
        self._refs[scenario_key] = None if path is None else PlumePath(str(Path(path).resolve()))

    def submit(self, specs: Sequence[TrialSpec]) -> None:
        self._queue.extend(specs)

    def busy(self) -> bool:
        return bool(self._queue or self._pending or self._suspects)

    def _args(self, spec: TrialSpec) -> tuple:
        return (
            spec,
            self._refs[spec.scenario_key],
            self.runner,
            str(self.trials_dir),
            self.write_log,
        )

    def _start_round(self) -> None:
        from joblib import Parallel, delayed

        specs, self._queue = self._queue, []
        self._pending = {s.key: s for s in specs}
        parallel = Parallel(
            n_jobs=self.jobs,
            backend="loky",
            return_as="generator_unordered",
            batch_size=1,
            timeout=self.timeout_s if self.jobs > 1 else None,  # sequential: not enforceable
        )
        start_loky_workers(self.jobs)
        self._round = parallel(delayed(execute_trial)(*self._args(s)) for s in specs)

    def results(self) -> list[Result]:
        while True:
            if self._suspects:
                return [self._run_alone(self._suspects.pop(0))]
            if self._round is None:
                if not self._queue:
                    return []
                self._start_round()
            try:
                out = next(self._round)
            except StopIteration:
                self._round = None
                continue
            except Exception:  # a worker died or the round stalled: joblib aborted it
                self._round = None
                self._recover()
                continue
            return [(self._pending.pop(out["key"]), out)]

    def _recover(self) -> None:
        """Requeue an aborted round; what was running then is rerun alone.

        If no trial was marked as running (the worker died before starting it) twice in a
        row, every pending trial is run alone, so the study always moves on."""
        pending, self._pending = list(self._pending.values()), {}
        markers = {s.key: self.trials_dir / f".{s.key}.running" for s in pending}
        suspects = [s for s in pending if markers[s.key].exists()]
        self._blind_aborts = 0 if suspects else self._blind_aborts + 1
        if self._blind_aborts >= 2:
            suspects, self._blind_aborts = pending, 0
        for spec in pending:
            with contextlib.suppress(FileNotFoundError):
                markers[spec.key].unlink()
            (self._suspects if spec in suspects else self._queue).append(spec)

    def _run_alone(self, spec: TrialSpec) -> Result:
        """One suspect trial in a round of its own: if it kills its worker or stalls now, it
        is the culprit and becomes an error row."""
        from joblib import Parallel, delayed

        t0 = time.perf_counter()
        try:
            parallel = Parallel(
                n_jobs=self.jobs, backend="loky", return_as="generator", timeout=self.timeout_s
            )
            start_loky_workers(self.jobs)
            return spec, next(iter(parallel([delayed(execute_trial)(*self._args(spec))])))
        except (TimeoutError, multiprocessing.TimeoutError):
            msg = f"timed out after {self.timeout_s:g} s"
        except Exception as exc:
            msg = f"worker process died ({one_line(exc)})"
        with contextlib.suppress(FileNotFoundError):
            (self.trials_dir / f".{spec.key}.running").unlink()
        return spec, error_outcome(spec, msg, time.perf_counter() - t0)

    def describe(self) -> dict[str, Any]:
        return {"backend": "loky", "jobs": self.jobs}

    def close(self) -> None:
        """Abandon the round in flight (after a Ctrl-C or an error), without joblib's advice."""
        round_, self._round = self._round, None
        if round_ is not None:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message=JOBLIB_EARLY_EXIT,
                                        category=UserWarning)
                round_.close()


class DaskRunner:
    """``client.submit`` + ``distributed.wait`` on an existing or a local cluster."""

    name = "dask"

    def __init__(
        self,
        scheduler: str | None,
        jobs: int,
        runner: TrialRunner,
        write_log: bool,
        timeout_s: float | None,
    ):
        try:
            import distributed
        except ImportError:
            raise InputError(
                "needs dask.distributed: pip install 'sourcetrack[dask]'", field="backend"
            ) from None
        self._distributed = distributed
        self.runner = runner
        self.write_log = write_log
        self.timeout_s = timeout_s
        self.scheduler = scheduler
        self._cluster = None
        if scheduler:
            try:
                self.client = distributed.Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise InputError(
                    f"cannot reach the dask scheduler at {scheduler} ({one_line(exc)})",
                    field="scheduler",
                ) from None
        else:
            import logging

            self._cluster = distributed.LocalCluster(
                n_workers=jobs,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            self.client = distributed.Client(self._cluster)
        self._refs: dict[str, InstalledPlume | None] = {}  # scenario key -> installed plume
        self._plugins: dict[str, str] = {}  # plume cache key -> plugin name
        self._nonce = uuid.uuid4().hex[:8]
        self._queue: list[TrialSpec] = []
        self._inflight: dict[Any, tuple[TrialSpec, float]] = {}
        self._capacity = 1
        self._capacity_t = -1e9

    def capacity(self) -> int:
        """Trials kept in flight: one per worker thread, refreshed every few seconds as workers
        come and go. Not more, so that a trial's timeout clock runs only while it runs."""
        now = time.monotonic()
        if now - self._capacity_t > 5.0:
            self._capacity = max(1, sum(self.client.nthreads().values()))
            self._capacity_t = now
        return self._capacity

    def add_plume(self, scenario_key: str, path: Path | None) -> None:
        """Load the plume here and install it in every worker, once per plume file."""
        if path is None:  # realised per trial in the worker
            self._refs[scenario_key] = None
            return
        path = Path(path).resolve()
        st = path.stat()
        ident = f"{path}|{st.st_mtime_ns}|{st.st_size}"
        # One name per study run, so concurrent studies on one cluster never share a plugin.
        cache_key = hashlib.sha256(ident.encode()).hexdigest()[:16] + "-" + self._nonce
        if cache_key not in self._plugins:
            plugin = plume_installer(cache_key, self.runner.plumes.load(path))
            self.client.register_plugin(plugin, name=plugin.name)
            self._plugins[cache_key] = plugin.name
        self._refs[scenario_key] = InstalledPlume(cache_key)

    def submit(self, specs: Sequence[TrialSpec]) -> None:
        self._queue.extend(specs)

    def busy(self) -> bool:
        return bool(self._queue or self._inflight)

    def results(self) -> list[Result]:
        cap = self.capacity()
        while self._queue and len(self._inflight) < cap:
            spec = self._queue.pop(0)
            fut = self.client.submit(
                execute_trial,
                spec,
                self._refs[spec.scenario_key],
                self.runner,
                None,
                self.write_log,
                key=f"trial-{spec.variant}-{spec.method}-{spec.trial}-{spec.key}-{time.time_ns()}",
                pure=False,
            )
            self._inflight[fut] = (spec, time.monotonic())
        if not self._inflight:
            return []
        wait_s = 5.0
        if self.timeout_s is not None:
            first = min(t for _, t in self._inflight.values())
            wait_s = max(0.05, min(wait_s, first + self.timeout_s - time.monotonic()))
        try:
            done, _ = self._distributed.wait(
                list(self._inflight), timeout=wait_s, return_when="FIRST_COMPLETED"
            )
        except TimeoutError:
            done = set()
        out: list[Result] = []
        for fut in done:
            spec, t0 = self._inflight.pop(fut)
            try:
                res = fut.result()
            except (Exception, SystemExit) as exc:  # KilledWorker, CancelledError, ...
                res = error_outcome(spec, f"dask: {one_line(exc)}", time.monotonic() - t0)
            fut.release()
            out.append((spec, res))
        if self.timeout_s is not None:
            now = time.monotonic()
            expired = [f for f, (_, t0) in self._inflight.items() if now - t0 > self.timeout_s]
            for fut in expired:
                spec, t0 = self._inflight.pop(fut)
                msg = f"timed out after {self.timeout_s:g} s"
                out.append((spec, error_outcome(spec, msg, now - t0)))
            if expired:
                self._free_workers_of(expired)
        return out

    def _free_workers_of(self, futures: list[Any]) -> None:
        """Cancel timed-out trials and restart the workers running them: a Python thread
        cannot be stopped, and a stuck one would hold its slot for the rest of the study.
        Best effort (needs workers under a nanny, the default of ``dask worker``)."""
        keys = {f.key for f in futures}
        try:
            busy = [w for w, ks in self.client.processing().items() if keys & set(ks)]
        except Exception:
            busy = []
        for fut in futures:
            fut.cancel()
        if busy:
            with contextlib.suppress(Exception):
                self.client.restart_workers(busy, timeout=60, raise_for_error=False)
        self._capacity_t = -1e9

    def describe(self) -> dict[str, Any]:
        info = self.client.scheduler_info()
        return {
            "backend": "dask",
            "scheduler": self.scheduler or "LocalCluster",
            "workers": len(info.get("workers", {})),
            "threads": sum(self.client.nthreads().values()),
        }

    def close(self) -> None:
        for fut in list(self._inflight):
            fut.cancel()
        self._inflight.clear()
        for name in self._plugins.values():  # free the plumes on a cluster that outlives us
            with contextlib.suppress(Exception):
                self.client.unregister_worker_plugin(name)
        self._plugins.clear()
        with contextlib.suppress(Exception):
            self.client.close()
        if self._cluster is not None:
            with contextlib.suppress(Exception):
                self._cluster.close()
