"""The comparative study: methods × variants under the dynamic sampling rule (docs/method.md §9).

``run_study`` is the entry point of ``sourcetrack compare``. It knows nothing of a method's
internals, of the simulator or of numba: it runs a ``TrialRunner`` (``runner.py``: a name
for the trial keys, a plume provider, ``prepare`` in the parent, ``run`` in the workers; the
simulator's is ``sourcetrack.trial.SimulatedTrials``) and stores what comes back.

Order of work, and why:
1. Validate every argument before anything is written (bad input: ``InputError``, nothing on
   disk).
2. Read what is already stored for this configuration (content-keyed records, see
   ``store``) and plan each cell with the rule (``sampling.plan_cell``).
3. Make or fetch the plumes of the scenarios that still have work, once, in the parent, before
   any trial is dispatched.
4. Dispatch every definitely needed trial, store each result atomically as it arrives,
   regenerate ``trials.csv``, and re-plan: a cell's extra trials are dispatched as soon as the
   results before them make them necessary.

Errors: a trial that raises is stored as an ``error`` record. It counts as an attempt of its
cell (it consumed its trial index and seed; this keeps every cell within ``max_trials`` even if
every trial raises) but as neither a success nor a failure; its ``success`` cell in
``trials.csv`` is empty. On a rerun, errored trials are retried by default
(``retry_errors``): an error is not a result, and it may have been transient (a dead worker, a
timeout). Since a trial is a pure function of its inputs, a deterministic bug reproduces the
same error row, so reruns still converge on the rows of a clean run.

One study directory serves one study process at a time.
"""

from __future__ import annotations

import contextlib
import os
import platform
import shutil
import socket
import sys
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from sourcetrack.atomic import atomic_path
from sourcetrack.campaign.backends import (
    DaskRunner,
    LokyRunner,
    Runner,
    local_executor,
    start_local_workers,
    submit_deaf,
)
from sourcetrack.campaign.checks import (
    BACKENDS,
    check_picklable,
    refuse_changed_content,
    refuse_narrowing,
    validate_arguments,
)
from sourcetrack.campaign.lock import StudyLock
from sourcetrack.campaign.plan import PlanStatus, StudyPlan
from sourcetrack.campaign.progress import ProgressBar
from sourcetrack.campaign.runner import FunctionTrials, PlumeProvider, TrialRunner
from sourcetrack.campaign.sampling import SamplingRule
from sourcetrack.campaign.store import (
    RECORD_SCHEMA,
    TrialStore,
    import_parquet_writer,
    make_record,
    utc_now,
    write_trials_csv,
)
from sourcetrack.config import Scenario
from sourcetrack.errors import InputError
from sourcetrack.interrupts import held_interrupts, raise_if_interrupted
from sourcetrack.manifest import FILE_NAME, build_manifest, read_manifest, write_manifest
from sourcetrack.trackers import method_label

__all__ = ["BACKENDS", "CellPreview", "CellSummary", "StudyDir", "StudyPreview", "StudySummary",
           "run_studies", "run_study"]

DEFAULT_TRIAL_TIMEOUT_S = 3600.0
CSV_INTERVAL_S = 0.5  # trials.csv is refreshed at most this often mid-run (records are the truth)


@dataclass(frozen=True)
class CellSummary:
    """One (method, variant) cell of the final table."""

    scenario: str
    variant: str
    start: int
    method: str
    trials: int
    ok: int
    errors: int
    successes: int
    localised: int = 0  # successes whose estimate is within scoring.localised_radius

    @property
    def false_convergences(self) -> int:
        """Successes by the paper's rule whose estimate is not near the source."""
        return self.successes - self.localised

    @property
    def success_rate(self) -> float:
        """Successes over trials that ran to an outcome (errors excluded); NaN if none did."""
        return self.successes / self.ok if self.ok else float("nan")


@dataclass(frozen=True)
class CellPreview:
    """What a run would do in one cell: stored results it reuses, trials it starts at once,
    and at most how many new trials the sampling rule could still ask for."""

    variant: str
    method: str
    stored: int
    first_round: int
    at_most: int


@dataclass(frozen=True)
class StudyPreview:
    cells: tuple[CellPreview, ...]

    @property
    def first_round(self) -> int:
        return sum(c.first_round for c in self.cells)

    @property
    def at_most(self) -> int:
        return sum(c.at_most for c in self.cells)


@dataclass(frozen=True)
class StudySummary:
    out_dir: Path
    trials_csv: Path
    study_json: Path
    rows: int
    ok: int
    errors: int
    successes: int
    executed: int  # trials run by this call
    reused: int  # rows taken from the store
    wall_s: float
    cells: tuple[CellSummary, ...] = ()
    error_messages: tuple[str, ...] = ()  # the first few, "variant method #trial: message"

    @property
    def exit_code(self) -> int:
        """0 when every trial ran to an outcome, 1 when any errored (for the CLI)."""
        return 1 if self.errors else 0


def _versions(backend: str) -> dict[str, str]:
    from importlib import metadata

    import numpy

    import sourcetrack

    out = {
        "sourcetrack": sourcetrack.__version__,
        "python": platform.python_version(),
        "numpy": numpy.__version__,
    }
    names = ["numba", "scipy", "joblib"] + (["dask", "distributed"] if backend == "dask" else [])
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def _ensure_plumes(
    todo: list[tuple[Scenario, Path, str]],
    plumes: PlumeProvider,
    jobs: int,
    meanwhile: Callable[[], None] = lambda: None,
) -> dict[str, Path | None]:
    """Plume file per plume content key (None: realised per trial); each distinct plume made
    once (in parallel if several). ``todo``: (scenario, its plume directory, its plume key),
    the keys computed once by the caller. ``meanwhile`` runs here while the workers make or
    check the plumes (after them, when this process does)."""
    by_key: dict[str, tuple[Scenario, Path]] = {}
    for s, directory, k in todo:
        by_key.setdefault(k, (s, directory))
    reusable = getattr(plumes, "reusable", None)  # optional (see PlumeProvider)
    here = {k for k, (s, d) in by_key.items() if reusable is not None and reusable(s, d)}
    work = [(k, sd) for k, sd in by_key.items() if k not in here]
    paths: dict[str, Path | None] = {}
    if work and len(by_key) > 1 and jobs > 1:  # on the workers, while ``meanwhile`` runs
        executor = local_executor(jobs)  # the study's own workers, kept for its trials
        futures = [submit_deaf(executor, _ensure_noting_warnings, plumes, s, d)
                   for _, (s, d) in work]
        meanwhile()
        for (k, _), future in zip(work, futures, strict=True):
            path, notes = future.result()  # a worker's warnings would be lost: say them here
            for note in notes:
                warnings.warn(note, stacklevel=2)
            paths[k] = path
    else:
        paths.update((k, plumes.ensure(s, d)) for k, (s, d) in work)
        meanwhile()
    paths.update((k, plumes.ensure(*by_key[k])) for k in here)  # cached: a few ms each
    return {k: None if paths[k] is None else Path(paths[k]) for k in by_key}


def _ensure_noting_warnings(plumes: PlumeProvider, scenario: Scenario,
                            plumes_dir: Path) -> tuple[Path | None, list[str]]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        path = plumes.ensure(scenario, plumes_dir)
    return path, [str(w.message) for w in caught]


@dataclass(frozen=True)
class StudyDir:
    """One study directory of a run: its scenarios, where it is stored, and the directory of
    each scenario's plume file (by scenario name). A plain study has one; a sweep has one per
    point, all served by one pool of workers (``run_studies``)."""

    scenarios: list[Scenario]
    out_dir: Path
    plumes_dirs: dict[str, Path]
    methods: tuple[str, ...] | None = None  # None: the run's methods (a compare alternative
    # may run fewer)


def run_study(
    scenarios: list[Scenario],
    *,
    methods: list[str],
    starts: list[int] | None,
    out_dir: Path,
    plumes_dir: Path,
    jobs: int | None,
    backend: str = "loky",
    scheduler: str | None = None,
    seed: int = 0,
    min_trials: int = 4,
    min_successes: int = 3,
    max_trials: int = 10,
    progress: bool | None = None,
    runner: TrialRunner | None = None,
    trial_fn: Callable[..., Any] | None = None,
    plumes: PlumeProvider | None = None,
    known_methods: Iterable[str] | None = None,
    retry_errors: bool = True,
    write_logs: bool = True,
    trial_timeout_s: float | None = DEFAULT_TRIAL_TIMEOUT_S,
    replace: bool = False,
    dry_run: bool = False,
) -> StudySummary | StudyPreview:
    """Run (or resume) the study; return counts so the caller can exit non-zero on errors.

    ``runner`` runs the trials (``trial_fn`` with ``plumes`` makes one, for tests and simple
    alternatives); ``known_methods`` (default: the tracker registry) is for runners whose
    methods are not trackers. ``trial_timeout_s`` bounds one
    trial's running time, counted from when the trial starts (dask: per trial; loky: its
    workers are killed and the trials that were running rerun alone; not enforced with
    ``jobs=1``).
    ``replace``: allow a run that covers fewer scenarios, methods or starts than the study
    already in ``out_dir``, or a scenario of the same name whose settings changed (its
    trials.csv and study.json then describe the new set; the stored trials stay on disk, keyed
    by content, and are reused if the old settings come back). Without it such a run is
    refused.
    ``dry_run``: check and plan only; return a ``StudyPreview`` and write nothing.
    """
    target = StudyDir(list(scenarios), Path(out_dir),
                      {s.name: Path(plumes_dir) for s in scenarios})
    (result,) = run_studies(
        [target], methods=methods, starts=starts, jobs=jobs, backend=backend,
        scheduler=scheduler, seed=seed, min_trials=min_trials, min_successes=min_successes,
        max_trials=max_trials, progress=progress, runner=runner, trial_fn=trial_fn,
        plumes=plumes, known_methods=known_methods, retry_errors=retry_errors,
        write_logs=write_logs, trial_timeout_s=trial_timeout_s, replace=replace,
        dry_run=dry_run)
    return result


class _Target:
    """The state of one study directory during a run: its plan, store, manifest data, lock."""

    def __init__(self, where: StudyDir, plan: StudyPlan, store: TrialStore,
                 retry_errors: bool) -> None:
        self.where = where
        self.out_dir = where.out_dir
        self.plan = plan
        self.store = store
        plan.attach_stored(store, retry_errors)
        self.initial = plan.plans()
        self.reused = sum(1 for c, p in self.initial for j in p.needed if j in c.known)
        self.pending: dict[str, Scenario] = {}
        for c, p in self.initial:
            if not p.complete:
                self.pending.setdefault(c.scenario.name, c.scenario)
        self.study_json = self.out_dir / FILE_NAME
        self.trials_csv = self.out_dir / "trials.csv"
        self.counts = _Counts()
        self.meta: dict[str, Any] = {}
        self.lock = StudyLock(self.out_dir)
        self.new_dir = False
        self.started = False  # its outputs written: from now on a failure rewrites them
        self.plume_paths: dict[str, Path | None] = {}

    def preview(self, rule: SamplingRule) -> StudyPreview:
        return StudyPreview(tuple(
            CellPreview(c.variant, c.method, stored=sum(j in c.known for j in p.needed),
                        first_round=len(p.todo),
                        at_most=0 if p.complete else rule.max_trials - len(c.known))
            for c, p in self.initial))

    def write_outputs(self, status: str, t_start: float,
                      summary: dict[str, Any] | None = None) -> None:
        # trials.parquet when the run stops; meanwhile it is the last run's (a subset)
        write_trials_csv(self.trials_csv, self.plan.rows(), parquet=status != "running")
        meta = self.meta
        meta["status"] = status
        if summary is not None:
            meta["summary"] = summary
        if status != "running":
            meta["run"]["finished_utc"] = utc_now()
            meta["run"]["wall_s"] = round(time.perf_counter() - t_start, 3)
            meta["run"]["executed"] = self.counts.executed
        write_manifest(self.study_json, build_manifest(meta))


def run_studies(
    dirs: Sequence[StudyDir],
    *,
    methods: list[str],
    starts: list[int] | None,
    jobs: int | None,
    backend: str = "loky",
    scheduler: str | None = None,
    seed: int = 0,
    min_trials: int = 4,
    min_successes: int = 3,
    max_trials: int = 10,
    progress: bool | None = None,
    runner: TrialRunner | None = None,
    trial_fn: Callable[..., Any] | None = None,
    plumes: PlumeProvider | None = None,
    known_methods: Iterable[str] | None = None,
    retry_errors: bool = True,
    write_logs: bool = True,
    trial_timeout_s: float | None = DEFAULT_TRIAL_TIMEOUT_S,
    replace: bool = False,
    dry_run: bool = False,
    staging_dir: Path | None = None,
    on_start: Callable[[], None] | None = None,
) -> list[StudySummary] | list[StudyPreview]:
    """Run (or resume) several studies with one pool of workers: each directory is a study
    of its own (records, trials.csv, study.json, lock), exactly as ``run_study`` would leave
    it, and the same starts, seed and sampling rule apply to all (see ``run_study`` for the
    arguments); ``methods`` too, unless a directory names its own (``StudyDir.methods``). A
    trial whose content key appears in several directories (a setting that does not reach it)
    runs once and is stored in each.

    ``staging_dir``: where loky workers write trial logs before they are moved into their
    directories; needed for more than one directory (one directory: its own trials/).
    ``on_start``: called once the plumes are ready, just before the first directory is
    written (nothing is written before it: a failure until then leaves no trace).
    Returns one summary (or, with ``dry_run``, one preview) per directory, in order.
    """
    t_start = time.perf_counter()
    dirs = [StudyDir(list(d.scenarios), Path(d.out_dir), dict(d.plumes_dirs),
                     tuple(methods if d.methods is None else d.methods)) for d in dirs]
    if not dirs:
        raise InputError("no study to run")
    if len({d.out_dir.resolve() for d in dirs}) != len(dirs):
        raise ValueError("two studies of one run share a directory")
    methods = list(dict.fromkeys(m for d in dirs for m in d.methods))
    rule = SamplingRule(min_trials, min_successes, max_trials)
    for d in dirs:
        validate_arguments(d.scenarios, list(d.methods), starts, backend, scheduler, jobs,
                           seed, known_methods, trial_timeout_s, d.out_dir)
    if not replace:
        for d in dirs:
            own = list(d.methods)
            refuse_narrowing(d.out_dir / FILE_NAME, d.scenarios, own, starts)
            refuse_changed_content(d.out_dir / FILE_NAME, d.scenarios, own, starts)
    if runner is None:
        if trial_fn is None or plumes is None:
            raise TypeError("run_study needs a runner (sourcetrack.trial.SimulatedTrials()) "
                            "or a trial_fn with its plumes")
        runner = FunctionTrials(trial_fn, plumes)
    plumes = runner.plumes
    if jobs is None:
        from joblib import cpu_count

        jobs = max(1, cpu_count())
    if len(dirs) == 1:
        staging = dirs[0].out_dir / "trials"
    elif staging_dir is None:
        raise TypeError("run_studies needs a staging_dir for more than one study")
    else:
        staging = Path(staging_dir)
    targets: list[_Target] = []
    key_memo: dict[str, str] = {}  # scenario content key -> plume key (imported frames: slow)
    plume_keys_of: list[dict[str, str]] = []
    for d in dirs:
        keys = {}
        for sc in d.scenarios:
            ck = f"{sc.content_key()}@{sc.base_dir}"
            if ck not in key_memo:
                key_memo[ck] = plumes.key(sc)
            keys[sc.name] = key_memo[ck]
        plume_keys_of.append(keys)
        plan = StudyPlan(d.scenarios, list(d.methods), starts, seed, rule, runner.name,
                         keys)
        targets.append(_Target(d, plan, TrialStore(d.out_dir), retry_errors))
    if dry_run:
        return [t.preview(rule) for t in targets]
    first_pending = next(((t, c) for t in targets for c, p in t.initial if not p.complete),
                         None)
    if first_pending is not None:
        t, c = first_pending
        check_picklable({"the trial runner": runner, "the plume provider": plumes,
                         "a trial specification": t.plan.spec(c, 1)})
        # No more workers than trials can run at once: the first round is the widest.
        first_round = {c.keys[j - 1] for t in targets for c, p in t.initial for j in p.todo}
        jobs = min(jobs, max(1, len(first_round)))

    bar = ProgressBar(sys.stderr.isatty() if progress is None else progress)
    versions = _versions(backend)
    for t in targets:
        t.meta = {
            "schema": RECORD_SCHEMA,
            "status": "running",
            "seed": seed,
            "methods": list(t.where.methods),
            "method_labels": {m: method_label(m) for m in t.where.methods},
            "starts": list(starts) if starts is not None else None,
            "sampling": asdict(rule),
            "retry_errors": retry_errors,
            "trial_fn": runner.name,
            "versions": versions,
            "scenarios": [
                {"name": s.name, "content_key": s.content_key(), "base_dir": s.base_dir,
                 "variants": t.plan.variants_of(s), "resolved": s.resolved()}
                for s in t.where.scenarios
            ],
            "run": {"host": socket.gethostname(), "started_utc": utc_now(), "backend": backend,
                    "jobs": jobs, "scheduler": scheduler},
            "earlier_runs": _earlier_runs(t.study_json),
        }

    status = "interrupted"
    pool: Runner | None = None
    locked: list[_Target] = []
    try:
        for t in targets:
            t.new_dir = not t.out_dir.exists()
            t.lock.acquire()
            locked.append(t)
        if first_pending is not None and backend == "loky" and jobs > 1:
            # Once the studies are this process's (a study another process holds forks no
            # workers). Their start-up overlaps the rest of the set-up here (forked workers
            # start now, from what this process has loaded; loky's were started by the CLI
            # and still import); a failure below leaves them idle until they are stopped.
            start_local_workers(jobs)
        todo = [(sc, t.where.plumes_dirs[name], keys[name])
                for t, keys in zip(targets, plume_keys_of, strict=True)
                for name, sc in t.pending.items()]
        if todo:
            where = sorted({str(d) for _, d, _ in todo})
            bar.note(f"plumes: {len({k for *_, k in todo})} plume(s) for {len(todo)} "
                     f"scenario(s) -> {', '.join(where[:3])}{' ...' if len(where) > 3 else ''}")
            t_plumes = time.perf_counter()
            prepare_s = []

            def prepare() -> None:  # e.g. JIT kernels compiled once, not per worker
                t0 = time.perf_counter()
                runner.prepare(list(methods))
                # needed by the final writes, when the workers are idle (a run with nothing
                # to run has no plume check and no trials to overlap it with)
                import_parquet_writer()
                prepare_s.append(time.perf_counter() - t0)

            by_key = _ensure_plumes(todo, plumes, jobs, meanwhile=prepare)
            plumes_s = round(time.perf_counter() - t_plumes - sum(prepare_s), 3)
            for t, keys in zip(targets, plume_keys_of, strict=True):
                if not t.pending:
                    continue
                t.plume_paths = {name: by_key[keys[name]] for name in t.pending}
                # null: the field is realised per trial (a stochastic backend)
                t.meta["plumes"] = {name: None if p is None else str(p)
                                    for name, p in t.plume_paths.items()}
                t.meta["run"]["plumes_s"] = plumes_s
        if on_start is not None:
            on_start()
        for t in targets:
            t.out_dir.mkdir(parents=True, exist_ok=True)
            t.started = True
            t.write_outputs("running", t_start)
        if todo:
            if backend == "dask":
                pool = DaskRunner(scheduler, jobs, runner, write_logs, trial_timeout_s)
            else:
                staging.mkdir(parents=True, exist_ok=True)
                pool = LokyRunner(jobs, runner, staging, write_logs, trial_timeout_s)
            described = pool.describe()
            for t in targets:
                t.meta["run"]["jobs"] = jobs
                t.meta["run"].update(described)
            seen_keys: set[str] = set()
            for t in targets:
                for c in t.plan.cells:
                    if c.scenario.name in t.plume_paths and c.scenario_key not in seen_keys:
                        seen_keys.add(c.scenario_key)
                        pool.add_plume(c.scenario_key, t.plume_paths[c.scenario.name])
            _execute(targets, pool, staging, bar, runner.name, t_start)
        summaries = []
        for t in targets:  # saved complete under the lock, before the pool is shut down
            summary = _summarise(t.plan, t.out_dir, t.trials_csv, t.study_json,
                                 t.counts.executed, t.reused, time.perf_counter() - t_start)
            t.write_outputs("complete", t_start, {
                "rows": summary.rows, "ok": summary.ok, "errors": summary.errors,
                "successes": summary.successes,
                "localised": sum(cs.localised for cs in summary.cells),
                "executed": summary.executed, "reused": summary.reused,
            })
            summaries.append(summary)
        status = "complete"
    finally:
        # A Ctrl-C during the clean-up must not skip the rest of it (the locks, the status);
        # once the studies are saved complete, there is nothing left for it to stop.
        with held_interrupts(drop=status == "complete"):
            bar.close()
            if pool is not None:
                pool.close()
            for t in locked:
                if status != "complete" and t.started:
                    t.write_outputs(status, t_start)
                t.lock.release()
                if t.new_dir and not t.started:
                    with contextlib.suppress(OSError):
                        t.out_dir.rmdir()  # the lock made it; leave no empty study behind
    return summaries


@dataclass
class _Counts:
    executed: int = 0  # trials run (and stored) by this call, kept current for an interruption
    errors: int = 0


def _place_log(source: Path, dest: Path, move: bool) -> None:
    """A trial's log from the staging directory into a study's trials/ (atomically)."""
    if source == dest:
        return
    if move:
        try:
            os.replace(source, dest)
        except FileNotFoundError:  # the study's first log (its trials/ is made on demand)
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.replace(source, dest)
        return
    with atomic_path(dest) as tmp:
        tmp.unlink()
        try:
            os.link(source, tmp)
        except OSError:
            shutil.copyfile(source, tmp)


def _execute(targets: list[_Target], pool: Runner, staging: Path, bar: ProgressBar,
             runner_name: str, t_start: float) -> None:
    """Dispatch what is due in every study, store each result (in every study that has its
    key) as it arrives, re-plan."""
    inflight: set[str] = set()
    owners: dict[str, list[tuple[_Target, Any, int]]] = {}
    for t in targets:
        for cell in t.plan.cells:
            for j, key in enumerate(cell.keys, start=1):
                owners.setdefault(key, []).append((t, cell, j))
    errors = 0

    def dispatch() -> PlanStatus:
        new = []
        done = total = successes = at_most = 0
        for t in targets:
            specs, st = t.plan.due(inflight)
            for spec in specs:
                if spec.key not in inflight:  # another study may have asked for it already
                    inflight.add(spec.key)
                    new.append(spec)
            done, total = done + st.done, total + st.total
            successes, at_most = successes + st.successes, at_most + st.at_most
        pool.submit(new)
        return PlanStatus(done, total, successes, at_most)

    status = dispatch()
    bar.update(status.done, status.total, 0, status.successes, status.at_most)
    last_csv = time.perf_counter()
    dirty: set[int] = set()
    while pool.busy():
        raise_if_interrupted()  # a Ctrl-C swallowed in a garbage collector's callback
        arrived = pool.results()
        for spec, out in arrived:
            waiting = [(t, c, j) for t, c, j in owners[spec.key] if j not in c.records
                       or c.records[j].get("status") != "ok"]
            log_name = out.get("log") or ""
            source = staging / log_name if log_name else None
            for i, (t, cell, j) in enumerate(waiting):
                if source is not None:
                    _place_log(source, t.store.log_path(spec.key), move=i == len(waiting) - 1)
                record = make_record(spec, out, runner_name, cell.scenario_key)
                record = t.store.put(record, out.get("log_bytes"))
                t.plan.record(cell, j, record)
                t.counts.executed += 1
                t.counts.errors += record["status"] != "ok"
                dirty.add(id(t))
            if source is not None and not waiting:  # nobody wants it (cannot happen): no orphan
                source.unlink(missing_ok=True)
            errors += out["status"] != "ok"
            inflight.discard(spec.key)
        if arrived:
            if time.perf_counter() - last_csv > CSV_INTERVAL_S:
                for t in targets:
                    if id(t) in dirty:
                        write_trials_csv(t.trials_csv, t.plan.rows(), parquet=False,
                                         durable=False)
                dirty.clear()
                last_csv = time.perf_counter()
            status = dispatch()
            bar.update(status.done, status.total, errors, status.successes, status.at_most)


def _summarise(plan: StudyPlan, out_dir: Path, trials_csv: Path, study_json: Path,
               executed: int, reused: int, wall_s: float) -> StudySummary:
    rows = plan.rows()
    cells = []
    for c, p in plan.plans():
        recs = [c.records[j] for j in p.needed]
        ok = [r for r in recs if r["status"] == "ok"]
        cells.append(CellSummary(
            scenario=c.scenario.name, variant=c.variant, start=c.start, method=c.method,
            trials=len(recs), ok=len(ok), errors=len(recs) - len(ok),
            successes=sum(bool(r["success"]) for r in ok),
            localised=sum(bool(r.get("localised")) for r in ok),
        ))
    err_rows = [r for r in rows if r["status"] != "ok"]
    return StudySummary(
        out_dir=out_dir, trials_csv=trials_csv, study_json=study_json, rows=len(rows),
        ok=len(rows) - len(err_rows), errors=len(err_rows),
        successes=sum(cs.successes for cs in cells), executed=executed, reused=reused,
        wall_s=wall_s, cells=tuple(cells),
        error_messages=tuple(f"{r['variant']} {r['method']} #{r['trial']}: {r['message']}"
                             for r in err_rows[:10]),
    )


def _earlier_runs(study_json: Path, keep: int = 50) -> list[dict[str, Any]]:
    """The ``run`` entries of earlier invocations on this directory (timings survive reruns)."""
    if not study_json.is_file():
        return []
    try:
        old = read_manifest(study_json)
    except InputError:
        return []
    return [*old.earlier_runs, old.run][-keep:]
