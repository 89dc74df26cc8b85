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
import platform
import socket
import sys
import time
import warnings
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from sourcetrack.campaign.backends import (
    DaskRunner,
    LokyRunner,
    Runner,
    start_loky_workers,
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
    make_record,
    utc_now,
    write_trials_csv,
)
from sourcetrack.config import Scenario
from sourcetrack.errors import InputError
from sourcetrack.interrupts import held_interrupts
from sourcetrack.manifest import FILE_NAME, build_manifest, read_manifest, write_manifest
from sourcetrack.trackers import method_label

__all__ = ["BACKENDS", "CellPreview", "CellSummary", "StudyPreview", "StudySummary", "run_study"]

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
    scenarios: list[Scenario],
    plumes: PlumeProvider,
    plumes_dir: Path,
    jobs: int,
    plume_keys: dict[str, str],
) -> dict[str, Path | None]:
    """Plume file per scenario name (None: realised per trial); each distinct plume made once
    (in parallel if several).

    ``plume_keys`` (scenario name → plume content key) is computed once by the caller.
    """
    by_key: dict[str, Scenario] = {}
    key_of: dict[str, str] = {}
    for s in scenarios:
        k = plume_keys[s.name]
        key_of[s.name] = k
        by_key.setdefault(k, s)
    todo = list(by_key.items())
    if len(todo) > 1 and jobs > 1:
        from joblib import Parallel, delayed

        start_loky_workers(min(jobs, len(todo)))
        made = Parallel(n_jobs=min(jobs, len(todo)), backend="loky")(
            delayed(_ensure_noting_warnings)(plumes, s, plumes_dir) for _, s in todo)
        paths = []
        for path, notes in made:  # a worker's warnings would be lost with it: say them here
            for note in notes:
                warnings.warn(note, stacklevel=2)
            paths.append(path)
    else:
        paths = [plumes.ensure(s, plumes_dir) for _, s in todo]
    path_of_key = {k: None if p is None else Path(p)
                   for (k, _), p in zip(todo, paths, strict=True)}
    return {name: path_of_key[k] for name, k in key_of.items()}


def _ensure_noting_warnings(plumes: PlumeProvider, scenario: Scenario,
                            plumes_dir: Path) -> tuple[Path | None, list[str]]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        path = plumes.ensure(scenario, plumes_dir)
    return path, [str(w.message) for w in caught]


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
    trial's running time (dask: per trial; loky: a round with no result for that long is
    aborted and its running trials rerun alone; not enforced with ``jobs=1``).
    ``replace``: allow a run that covers fewer scenarios, methods or starts than the study
    already in ``out_dir``, or a scenario of the same name whose settings changed (its
    trials.csv and study.json then describe the new set; the stored trials stay on disk, keyed
    by content, and are reused if the old settings come back). Without it such a run is
    refused.
    ``dry_run``: check and plan only; return a ``StudyPreview`` and write nothing.
    """
    t_start = time.perf_counter()
    out_dir = Path(out_dir)
    plumes_dir = Path(plumes_dir)
    methods = list(methods)
    rule = SamplingRule(min_trials, min_successes, max_trials)
    validate_arguments(scenarios, methods, starts, backend, scheduler, jobs, seed,
                       known_methods, trial_timeout_s, out_dir)
    if not replace:
        refuse_narrowing(out_dir / FILE_NAME, scenarios, methods, starts)
        refuse_changed_content(out_dir / FILE_NAME, scenarios, methods, starts)
    if runner is None:
        if trial_fn is None or plumes is None:
            raise TypeError("run_study needs a runner (sourcetrack.trial.SimulatedTrials()) "
                            "or a trial_fn with its plumes")
        runner = FunctionTrials(trial_fn, plumes)
    plumes = runner.plumes
    if jobs is None:
        from joblib import cpu_count

        jobs = max(1, cpu_count())
    store = TrialStore(out_dir)
    plume_keys = {sc.name: plumes.key(sc) for sc in scenarios}
    plan = StudyPlan(scenarios, methods, starts, seed, rule, runner.name, plume_keys)
    plan.attach_stored(store, retry_errors)
    initial = plan.plans()
    reused = sum(1 for c, p in initial for j in p.needed if j in c.known)
    pending_scenarios: dict[str, Scenario] = {}
    for c, p in initial:
        if not p.complete:
            pending_scenarios.setdefault(c.scenario.name, c.scenario)
    if dry_run:
        return StudyPreview(tuple(
            CellPreview(c.variant, c.method, stored=sum(j in c.known for j in p.needed),
                        first_round=len(p.todo),
                        at_most=0 if p.complete else rule.max_trials - len(c.known))
            for c, p in initial))
    if pending_scenarios:
        first = next(c for c, p in initial if not p.complete)
        check_picklable({"the trial runner": runner, "the plume provider": plumes,
                         "a trial specification": plan.spec(first, 1)})

    bar = ProgressBar(sys.stderr.isatty() if progress is None else progress)
    study_json = out_dir / FILE_NAME
    trials_csv = out_dir / "trials.csv"
    meta: dict[str, Any] = {
        "schema": RECORD_SCHEMA,
        "status": "running",
        "seed": seed,
        "methods": methods,
        "method_labels": {m: method_label(m) for m in methods},
        "starts": list(starts) if starts is not None else None,
        "sampling": asdict(rule),
        "retry_errors": retry_errors,
        "trial_fn": runner.name,
        "versions": _versions(backend),
        "scenarios": [
            {"name": s.name, "content_key": s.content_key(), "base_dir": s.base_dir,
             "variants": plan.variants_of(s), "resolved": s.resolved()}
            for s in scenarios
        ],
        "run": {"host": socket.gethostname(), "started_utc": utc_now(), "backend": backend,
                "jobs": jobs, "scheduler": scheduler},
        "earlier_runs": _earlier_runs(study_json),
    }
    counts = _Counts()

    def write_outputs(status: str, summary: dict[str, Any] | None = None) -> None:
        write_trials_csv(trials_csv, plan.rows())
        meta["status"] = status
        if summary is not None:
            meta["summary"] = summary
        if status != "running":
            meta["run"]["finished_utc"] = utc_now()
            meta["run"]["wall_s"] = round(time.perf_counter() - t_start, 3)
            meta["run"]["executed"] = counts.executed
        write_manifest(study_json, build_manifest(meta))

    status = "interrupted"
    trials_started = False  # before that, a failure (bad plume input, Ctrl-C) rewrites nothing
    pool: Runner | None = None
    new_dir = not out_dir.exists()
    lock = StudyLock(out_dir)
    lock.acquire()
    try:
        plume_paths: dict[str, Path | None] = {}
        if pending_scenarios:
            bar.note(f"plumes: {len(pending_scenarios)} scenario(s) -> {plumes_dir}")
            t_plumes = time.perf_counter()
            plume_paths = _ensure_plumes(
                list(pending_scenarios.values()), plumes, plumes_dir, jobs, plume_keys
            )
            # null: the field is realised per trial (a stochastic backend)
            meta["plumes"] = {name: None if p is None else str(p)
                              for name, p in plume_paths.items()}
            meta["run"]["plumes_s"] = round(time.perf_counter() - t_plumes, 3)
            runner.prepare(list(methods))  # e.g. JIT kernels compiled once, not per worker
        out_dir.mkdir(parents=True, exist_ok=True)
        trials_started = True
        write_outputs("running")
        if pending_scenarios:
            # No more workers than trials can run at once: the first round is the widest.
            jobs = min(jobs, max(1, sum(len(p.todo) for _, p in initial)))
            meta["run"]["jobs"] = jobs
            if backend == "dask":
                pool = DaskRunner(scheduler, jobs, runner, write_logs, trial_timeout_s)
            else:
                store.trials_dir.mkdir(parents=True, exist_ok=True)
                pool = LokyRunner(jobs, runner, store.trials_dir, write_logs, trial_timeout_s)
            meta["run"].update(pool.describe())
            seen_keys: set[str] = set()
            for c in plan.cells:
                if c.scenario.name in plume_paths and c.scenario_key not in seen_keys:
                    seen_keys.add(c.scenario_key)
                    pool.add_plume(c.scenario_key, plume_paths[c.scenario.name])
            _execute(plan, pool, store, bar, trials_csv, runner.name, counts)
        summary = _summarise(plan, out_dir, trials_csv, study_json, counts.executed, reused,
                             time.perf_counter() - t_start)
        write_outputs("complete", {  # under the lock, before the pool is shut down
            "rows": summary.rows, "ok": summary.ok, "errors": summary.errors,
            "successes": summary.successes,
            "localised": sum(cs.localised for cs in summary.cells),
            "executed": summary.executed, "reused": summary.reused,
        })
        status = "complete"
    finally:
        # A Ctrl-C during the clean-up must not skip the rest of it (the lock, the status);
        # once the study is saved complete, there is nothing left for it to stop.
        with held_interrupts(drop=status == "complete"):
            bar.close()
            if pool is not None:
                pool.close()
            if status != "complete" and trials_started:
                write_outputs(status)
            lock.release()
            if new_dir and not trials_started:
                with contextlib.suppress(OSError):
                    out_dir.rmdir()  # the lock made it; leave no empty study behind
    return summary


@dataclass
class _Counts:
    executed: int = 0  # trials run (and stored) by this call, kept current for an interruption
    errors: int = 0


def _execute(plan: StudyPlan, pool: Runner, store: TrialStore, bar: ProgressBar,
             trials_csv: Path, runner_name: str, counts: _Counts) -> None:
    """Dispatch what is due, store each result as it arrives, re-plan."""
    inflight: set[str] = set()

    def dispatch() -> PlanStatus:
        new, status = plan.due(inflight)
        inflight.update(spec.key for spec in new)
        pool.submit(new)
        return status

    status = dispatch()
    bar.update(status.done, status.total, 0, status.successes, status.at_most)
    last_csv = time.perf_counter()
    while pool.busy():
        arrived = pool.results()
        for spec, out in arrived:
            cell, j = plan.locate(spec.key)
            record = make_record(spec, out, runner_name, cell.scenario_key)
            record = store.put(record, out.get("log_bytes"))
            inflight.discard(spec.key)
            plan.record(cell, j, record)
            counts.executed += 1
            counts.errors += record["status"] != "ok"
        if arrived:
            if time.perf_counter() - last_csv > CSV_INTERVAL_S:
                write_trials_csv(trials_csv, plan.rows())
                last_csv = time.perf_counter()
            status = dispatch()
            bar.update(status.done, status.total, counts.errors, status.successes,
                       status.at_most)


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
