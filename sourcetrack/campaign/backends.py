"""Where trials run: processes on this machine (forked or loky), or a dask.distributed cluster.

Both backends execute ``execute_trial`` (a module-level function, so it pickles by reference)
on a ``TrialSpec`` and know nothing of a method's internals: they call the trial function.
``execute_trial`` never raises for an ``Exception`` in a trial; it returns an error outcome
with the message, so one exploding trial becomes one ``error`` row and the study goes on.

loky (default: this machine's processes; forked from the study process on Linux, ``forked``,
else loky's fresh interpreters). Trials go to the process's reusable executor
(``local_executor``) the moment the study asks for them: the dynamic rule's extra trials of a
cell start as soon as the result that calls for them is stored, while other cells' trials keep
the workers busy (no rounds: no worker waits for a round's last trial). Each result is handed
back (and stored) the moment it finishes. The same workers serve every study of the process
(``compare --alternative``, sweeps) and its plume preparation. Each plume file is decoded once,
on one worker, into a temporary copy that every worker memory-maps (``SharedPlume``: one copy
in the page cache, no worker decompressing 50 MB of its own; in RAM, ``/dev/shm``, while it has
room for it, so no copy waits on the disk); workers write logs straight into ``DIR/trials``. If
a worker process dies (segfault, OOM kill) or a trial runs past the timeout (its clock starts
when its marker file appears, so queueing and worker start-up do not count), the executor is
killed; the trials that were running then (known from marker files) are rerun alone, so only a
trial that kills its worker on its own becomes an error row, and the others are simply
requeued.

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

import bisect
import contextlib
import hashlib
import os
import signal
import time
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, Protocol

from sourcetrack.campaign import forked
from sourcetrack.campaign.lock import pid_alive
from sourcetrack.campaign.runner import TrialRunner, TrialSpec
from sourcetrack.campaign.worker import (
    InstalledPlume,
    PlumePath,
    SharedPlume,
    error_outcome,
    execute_trial,
    one_line,
    plume_installer,
    share_plume,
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


#: Thread-pool variables capped in every worker (as joblib's loky backend does): each worker
#: gets its share of the cores, so that libraries do not oversubscribe them.
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
               "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMBA_NUM_THREADS",
               "NUMEXPR_NUM_THREADS")
IDLE_WORKER_S = 300  # a worker idle this long exits (it is started again when needed)


def _worker_env(jobs: int) -> dict[str, str]:
    from joblib import cpu_count

    share = str(max(cpu_count() // jobs, 1))
    env = {var: os.environ.get(var, share) for var in THREAD_VARS}
    env["ENABLE_IPC"] = os.environ.get("ENABLE_IPC", "1")  # TBB schedulers coordinate
    return env


#: The warnings a resource tracker prints when it exits after this process: "leaked" locks of
#: workers that were killed (a study stopped, bad input while they started), which it then
#: removes itself. Not the user's concern, and they would follow a command's one-line error.
TRACKER_WARNINGS = "ignore:resource_tracker:UserWarning"


@contextlib.contextmanager
def _quiet_resource_trackers() -> Iterator[None]:
    """Start the resource trackers (separate processes, reading ``PYTHONWARNINGS`` when they
    start) with ``TRACKER_WARNINGS``; this process's own warnings are untouched."""
    before = os.environ.get("PYTHONWARNINGS")
    os.environ["PYTHONWARNINGS"] = ",".join(filter(None, [before, TRACKER_WARNINGS]))
    try:
        yield
    finally:
        if before is None:
            del os.environ["PYTHONWARNINGS"]
        else:
            os.environ["PYTHONWARNINGS"] = before


def local_start() -> str:
    """How this thread's local workers start: ``fork`` or ``loky`` (``forked.worker_start``),
    forked from the main thread only: a worker's parent-death signal follows the thread that
    forked it, so workers forked by a thread that ends would die with it."""
    import threading

    start = forked.worker_start()
    return start if threading.current_thread() is threading.main_thread() else "loky"


def local_executor(jobs: int) -> Any:
    """The process's reusable executor of ``jobs`` local workers: forked from this process on
    Linux (``forked``), else loky's, started deaf to Ctrl-C: a Ctrl-C at the terminal then
    reaches only this process, which stops the study and its workers, instead of every worker
    also printing a KeyboardInterrupt traceback. Every study of a process (``compare
    --alternative``, a sweep, the plume preparation) gets the same workers, with what they
    hold (imports, plumes, compiled kernels); a broken or shut-down executor (a worker died,
    a stalled trial was killed) is replaced, deaf too."""
    if local_start() == "fork":
        with workers_deaf_to_ctrl_c():
            return forked.forked_executor(jobs, _worker_env(jobs), IDLE_WORKER_S)
    from multiprocessing import resource_tracker as stdlib_tracker

    from joblib.externals.loky import get_reusable_executor
    from joblib.externals.loky.backend import resource_tracker as loky_tracker

    # Both trackers unblock SIGINT after starting their process (SIG_UNBLOCK, not a restore):
    # start them first, so that nothing lifts the block while the workers are started.
    with _quiet_resource_trackers():
        stdlib_tracker.ensure_running()
        loky_tracker.ensure_running()
    with workers_deaf_to_ctrl_c():
        return get_reusable_executor(max_workers=jobs, timeout=IDLE_WORKER_S,
                                     env=_worker_env(jobs))


def executor_broken(executor: Any) -> bool:
    """Whether ``executor`` can take no more work (a worker died): loky's or a forked one."""
    flags = getattr(executor, "_flags", None)
    if flags is not None:
        return flags.broken is not None
    return forked.broken(executor)


def submit_deaf(executor: Any, fn: Any, *args: Any) -> Any:
    """``executor.submit`` with SIGINT blocked: a submit may start worker processes (loky
    replaces a worker that exited), which must not hear Ctrl-C either."""
    with workers_deaf_to_ctrl_c():
        return executor.submit(fn, *args)


def kill_local_workers(executor: Any, futures: Sequence[Any] = (), wait_s: float = 10.0) -> None:
    """Kill the executor's workers (SIGKILL) and wait until it has failed ``futures`` (the
    trials it held); the next submit gets a new executor or, with loky, new workers. (Not
    loky's ``shutdown(kill_workers=True)``: with trials still queued in the executor, loky's
    manager thread then dies on a KeyError and prints its traceback.)"""
    from concurrent.futures import ProcessPoolExecutor, wait

    if isinstance(executor, ProcessPoolExecutor):
        forked.kill_workers(executor)
    else:
        from joblib.externals.loky.backend.utils import kill_process_tree

        for process in list(getattr(executor, "_processes", {}).values()):
            with contextlib.suppress(OSError):
                kill_process_tree(process)  # as loky itself kills workers
    if futures:
        wait(futures, timeout=wait_s)


def file_ident(path: str | Path) -> str:
    """A plume file's identity: its path, modification time and size (a rewrite changes it)."""
    st = os.stat(path)
    return f"{path}|{st.st_mtime_ns}|{st.st_size}"


_STARTING: dict[str, tuple[Any, list[Any]]] = {}  # the executor and its start-up no-ops
_SHARED: dict[str, SharedPlume] = {}  # plume file identity -> its decoded copy
_SHARE_DIRS: list[Path] = []  # this process's directories of decoded plumes: disk, then RAM
#: A RAM filesystem for the decoded plumes, used when it exists and has room (``share_plume``).
RAM_DIR = Path("/dev/shm")


def _share_dirs() -> tuple[Path | None, Path]:
    """This process's directories of decoded plumes, in RAM (None: the machine has no RAM
    filesystem we may write) and on disk; removed when its workers stop or it exits."""
    if not _SHARE_DIRS:
        import atexit
        import tempfile

        prefix = f"sourcetrack-plumes-{os.getpid()}-"
        _remove_orphans(Path(tempfile.gettempdir()))
        _SHARE_DIRS.append(Path(tempfile.mkdtemp(prefix=prefix)))
        if RAM_DIR.is_dir() and os.access(RAM_DIR, os.W_OK | os.X_OK):
            _remove_orphans(RAM_DIR)
            with contextlib.suppress(OSError):
                _SHARE_DIRS.append(Path(tempfile.mkdtemp(prefix=prefix, dir=RAM_DIR)))
        atexit.register(_remove_shared)
    return (_SHARE_DIRS[1] if len(_SHARE_DIRS) > 1 else None), _SHARE_DIRS[0]


def _remove_orphans(tmp: Path) -> None:
    """The directories of processes that were killed (no exit handler ran): their pid is gone."""
    import shutil

    for orphan in tmp.glob("sourcetrack-plumes-*-*"):
        pid = orphan.name.split("-")[2]
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(orphan, ignore_errors=True)
        except OSError:
            pass  # alive (another user's, or not ours to signal)


def _remove_shared() -> None:
    import shutil

    _SHARED.clear()
    while _SHARE_DIRS:
        shutil.rmtree(_SHARE_DIRS.pop(), ignore_errors=True)


def start_local_workers(jobs: int, early: bool = False) -> Any:
    """Start the workers now (see ``local_executor``) without waiting for them, so that their
    start-up overlaps whatever this process does next; returns the executor. ``early``:
    before this process has loaded its modules and scenarios, when only new interpreters
    (loky) gain from starting at once; forked workers are then started later (None)."""
    if early and local_start() == "fork":
        return None
    executor = local_executor(jobs)
    known = _STARTING.get("current")
    if known is None or known[0] is not executor:
        _STARTING["current"] = (executor, [submit_deaf(executor, _nothing) for _ in range(jobs)])
    return executor


def ready_local_executor(jobs: int) -> Any:
    """The executor once at least one of its workers has run a task (a trial's timeout must
    not count the workers' start-up)."""
    from concurrent.futures import FIRST_COMPLETED, wait

    executor = start_local_workers(jobs)
    wait(_STARTING["current"][1], return_when=FIRST_COMPLETED)
    return executor


def remove_orphan_logs(trials_dir: Path) -> None:
    """Remove the temporary logs of workers that were killed mid-write (a study stopped by a
    signal): ``.<key>.<pid>.h5.tmp`` and its own temporary name, whose worker ``pid`` is
    gone. A live worker's (another study sharing the directory) is left alone."""
    for stale in trials_dir.glob(".*.h5.tmp*"):
        parts = stale.name.split(".")
        if "h5" not in parts:
            continue
        pid = parts[parts.index("h5") - 1]
        if pid.isdigit() and not pid_alive(int(pid)):
            with contextlib.suppress(FileNotFoundError):
                stale.unlink()


def _later_first(spec: TrialSpec) -> int:
    return -spec.trial


#: Trials handed to the executor beyond one per worker, so that a worker that finishes takes
#: its next trial at once instead of waiting for the parent to store the result first.
PREFETCH = 1


class LokyRunner:
    """Trials on the process's local executor (``jobs`` > 1) or in this process (``jobs`` 1).

    A trial is submitted as soon as the study asks for it: the dynamic rule's extra trials of
    a cell start the moment the result that calls for them is stored, while the other cells'
    trials keep the workers busy (there are no rounds, so no worker waits for a round's last
    trial). At most ``jobs`` + ``PREFETCH`` trials are in the executor at once; the others wait
    here, the highest trial index first (a cell that far into the rule is the one that may
    still call for more: starting it early shortens the study's tail). The order never changes
    a result: a trial is a pure function of its spec.

    If a worker process dies, the executor fails every trial it holds; if no result comes for
    ``timeout_s``, the executor is killed. Either way the trials that were running (known from
    their marker files) are rerun alone, so only a trial that kills its worker or stalls on
    its own becomes an error row; the others are requeued.
    """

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
        self._queue: list[TrialSpec] = []  # the highest trial index first (see submit)
        self._requeued = False  # trials put back at the queue's head, which is then unsorted
        self._suspects: list[TrialSpec] = []
        self._running: dict[Any, TrialSpec] = {}  # future -> its trial
        self._marked: dict[str, float] = {}  # running trial's key -> its marker's time
        self._progress_t = time.time()  # the last result, or the first trial into an idle pool
        self._blind_aborts = 0
        self._executor: Any = None
        self._unshared = False  # plumes added but not yet shared with the workers
        for stale in self.trials_dir.glob(".*.running"):
            with contextlib.suppress(FileNotFoundError):
                stale.unlink()
        remove_orphan_logs(self.trials_dir)

    def add_plume(self, scenario_key: str, path: Path | None) -> None:
        self._refs[scenario_key] = None if path is None else PlumePath(str(Path(path).resolve()))
        self._unshared = self._unshared or path is not None

    def _share_plumes(self) -> None:
        """Decode each plume file once, in parallel on the workers, for all of them to map
        (``SharedPlume``); kept for the process's later studies. A plume that cannot be shared
        (e.g. no space for the copy) is loaded by each worker from its file, as before."""
        self._unshared = False
        todo: dict[str, tuple[str, Any]] = {}
        idents: dict[str, str] = {}
        for key, ref in self._refs.items():
            if not isinstance(ref, PlumePath):
                continue
            ident = idents[key] = file_ident(ref.path)
            if ident in _SHARED:
                self._refs[key] = _SHARED[ident]
            elif ident not in todo:
                name = hashlib.sha256(ident.encode()).hexdigest()[:20] + ".pkl"
                ram, disk = _share_dirs()
                todo[ident] = (ref.path, self._submit(
                    share_plume, self.runner.plumes, ref.path, name,
                    None if ram is None else str(ram), str(disk)))
        for ident, (source, fut) in todo.items():
            with contextlib.suppress(Exception):
                _SHARED[ident] = SharedPlume(fut.result(), source)
        for key, ident in idents.items():
            if ident in _SHARED:
                self._refs[key] = _SHARED[ident]

    def submit(self, specs: Sequence[TrialSpec]) -> None:
        if self._requeued:
            self._queue.extend(specs)
            self._queue.sort(key=_later_first)  # stable: equal indices keep the cell order
            self._requeued = False
        else:  # the same order, without sorting the whole queue at every submit
            for spec in specs:
                bisect.insort_right(self._queue, spec, key=_later_first)
        self._fill()

    def busy(self) -> bool:
        return bool(self._queue or self._running or self._suspects)

    def _args(self, spec: TrialSpec) -> tuple:
        return (
            spec,
            self._refs[spec.scenario_key],
            self.runner,
            str(self.trials_dir),
            self.write_log,
        )

    def _pool(self) -> Any:
        # A worker that died outside a trial (decoding a plume) leaves the executor broken:
        # the next submit would raise, so take the process's replacement instead.
        if self._executor is None or executor_broken(self._executor):
            self._executor = ready_local_executor(self.jobs)
        return self._executor

    def _submit(self, fn: Any, *args: Any) -> Any:
        """``submit_deaf`` on the pool; an executor stopped for being idle between the pool's
        check and the submit (``forked.IdleStoppingExecutor``) is replaced and the task
        submitted to the new one."""
        try:
            return submit_deaf(self._pool(), fn, *args)
        except RuntimeError:  # BrokenProcessPool, or a shut-down executor's refusal
            if not executor_broken(self._executor):
                raise
            self._executor = None
            return submit_deaf(self._pool(), fn, *args)

    def _fill(self) -> None:
        if self.jobs < 2 or self._suspects:
            return  # sequential, or a suspect is next and must run alone
        if self._unshared and self._queue:
            self._share_plumes()
        if not self._running:
            self._progress_t = time.time()
        while self._queue and len(self._running) < self.jobs + PREFETCH:
            spec = self._queue.pop(0)
            self._running[self._submit(execute_trial, *self._args(spec))] = spec

    def results(self) -> list[Result]:
        if self.jobs < 2:  # in this process, one at a time (no timeout: not enforceable)
            if not self._queue:
                return []
            spec = self._queue.pop(0)
            return [(spec, execute_trial(*self._args(spec)))]
        if self._suspects and not self._running:
            return [self._run_alone(self._suspects.pop(0))]
        self._fill()
        if not self._running:
            return []
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(list(self._running), timeout=self._wait_s(),
                       return_when=FIRST_COMPLETED)
        if not done:
            if self._stalled():  # kill the workers, rerun what was running
                self._abort()
            return []
        out: list[Result] = []
        broken = False
        for fut in done:
            try:
                result = fut.result()
            except Exception:  # the executor broke (a worker died): it failed every trial
                broken = True
                continue
            spec = self._running.pop(fut)
            self._marked.pop(spec.key, None)
            out.append((spec, result))
        if broken:
            self._abort()
            return out
        self._progress_t = time.time()
        self._blind_aborts = 0
        self._fill()
        return out

    def _started(self) -> list[float]:
        """When each trial in the executor started running (its marker's time), for those
        that did: a trial still queued in the executor has no clock yet."""
        out = []
        for spec in self._running.values():
            started = self._marked.get(spec.key)  # a marker, once there, keeps its time
            if started is None:
                with contextlib.suppress(FileNotFoundError):
                    marker = self.trials_dir / f".{spec.key}.running"
                    started = self._marked[spec.key] = marker.stat().st_mtime
            if started is not None:
                out.append(started)
        return out

    def _clock_start(self) -> float:
        """When the timeout's clock started: the oldest running trial's marker, or the last
        progress when none has started (a worker stuck before its trial)."""
        started = self._started()
        return min(started) if started else self._progress_t

    def _wait_s(self) -> float | None:
        """How long to wait for a result before checking for a stalled trial."""
        if self.timeout_s is None:
            return None
        return max(0.05, self._clock_start() + self.timeout_s - time.time())

    def _stalled(self) -> bool:
        """A trial has run for ``timeout_s``, or nothing has started nor finished for that
        long."""
        return time.time() - self._clock_start() >= self.timeout_s

    def _kill_workers(self, futures: Sequence[Any] = ()) -> None:
        self._marked.clear()  # what ran is killed: a rerun makes a new marker
        executor, self._executor = self._executor, None
        if executor is not None:
            kill_local_workers(executor, futures)

    def _abort(self) -> None:
        """Kill the executor and requeue its trials; those that were running are rerun alone.

        If no trial was marked as running (the worker died before starting it) twice in a
        row, every pending trial is run alone, so the study always moves on."""
        pending = list(self._running.values())
        self._kill_workers(list(self._running))
        self._running.clear()
        markers = {s.key: self.trials_dir / f".{s.key}.running" for s in pending}
        suspects = [s for s in pending if markers[s.key].exists()]
        self._blind_aborts = 0 if suspects else self._blind_aborts + 1
        if self._blind_aborts >= 2:
            suspects, self._blind_aborts = pending, 0
        for spec in pending:
            with contextlib.suppress(FileNotFoundError):
                markers[spec.key].unlink()
        self._suspects.extend(suspects)
        self._queue[:0] = [s for s in pending if s not in suspects]
        self._requeued = True

    def _run_alone(self, spec: TrialSpec) -> Result:
        """One suspect trial with nothing else running: if it kills its worker or stalls now,
        it is the culprit and becomes an error row."""
        from concurrent.futures import wait

        t0 = time.perf_counter()
        try:
            fut = self._submit(execute_trial, *self._args(spec))
            self._running = {fut: spec}
            self._progress_t = time.time()
            while not wait([fut], timeout=self._wait_s())[0]:
                if self._stalled():
                    msg = f"timed out after {self.timeout_s:g} s"
                    break
            else:
                result = fut.result()
                self._running.clear()
                self._marked.pop(spec.key, None)
                self._progress_t = time.time()
                return spec, result
        except Exception as exc:
            msg = f"worker process died ({one_line(exc)})"
        self._kill_workers(list(self._running))
        self._running.clear()
        with contextlib.suppress(FileNotFoundError):
            (self.trials_dir / f".{spec.key}.running").unlink()
        return spec, error_outcome(spec, msg, time.perf_counter() - t0)

    def describe(self) -> dict[str, Any]:
        return {"backend": "loky", "jobs": self.jobs,
                "workers": "in process" if self.jobs < 2 else local_start()}

    def close(self) -> None:
        """Abandon what is in flight (after a Ctrl-C or an error): the workers are killed, so
        none goes on with a trial nobody will store. An idle executor is kept for the next
        study of this process."""
        if self._running:
            self._kill_workers(list(self._running))
            for spec in self._running.values():  # killed mid-trial: no marker left behind
                with contextlib.suppress(FileNotFoundError):
                    (self.trials_dir / f".{spec.key}.running").unlink()
            self._running.clear()
        self._queue.clear()
        self._suspects.clear()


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
        ident = file_ident(path)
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


def stop_local_workers() -> None:
    """Stop this process's local workers now, idle ones at once (SIGKILL: nothing of theirs
    is left to save), instead of at interpreter exit, where loky asks each to finish and
    joins them (about 1 s after a study)."""
    from concurrent.futures import ProcessPoolExecutor

    known = _STARTING.pop("current", None)
    if known is not None and not isinstance(known[0], ProcessPoolExecutor):
        with contextlib.suppress(Exception):
            known[0].shutdown(wait=True, kill_workers=True)
    forked.stop()
    _remove_shared()
