"""The comparative study: methods × variants under the dynamic sampling rule (docs/method.md §9).

``run_study`` is the entry point of ``sourcetrack compare``. It knows nothing of a method's
internals, of the simulator or of numba: it runs a ``TrialRunner`` (``backends.py``: a name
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

import datetime as _dt
import json
import os
import platform
import socket
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from sourcetrack.atomic import write_text_atomic
from sourcetrack.campaign.backends import (
    DaskRunner,
    FunctionTrials,
    LokyRunner,
    PlumeProvider,
    Runner,
    TrialRunner,
    TrialSpec,
)
from sourcetrack.campaign.lock import StudyLock
from sourcetrack.campaign.sampling import Outcome, SamplingRule, plan_cell
from sourcetrack.campaign.seeds import trial_seed
from sourcetrack.campaign.store import (
    RECORD_SCHEMA,
    TrialStore,
    outcome_of,
    scenario_trial_config,
    trial_key,
    write_trials_csv,
)
from sourcetrack.config import Scenario
from sourcetrack.errors import InputError
from sourcetrack.outcome import MEASUREMENT_FIELDS
from sourcetrack.trackers import method_label

BACKENDS = ("loky", "dask")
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


@dataclass
class _Cell:
    scenario: Scenario
    start: int
    method: str
    variant: str
    scenario_key: str
    seeds: list[int]
    keys: list[str]
    known: dict[int, Outcome] = field(default_factory=dict)
    records: dict[int, dict[str, Any]] = field(default_factory=dict)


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


def _utc_now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _refuse_narrowing(study_json: Path, scenarios: Sequence[Scenario], methods: Sequence[str],
                      starts: Sequence[int] | None) -> None:
    """A run into an existing study must cover what it covered: otherwise trials.csv would be
    silently rewritten for a subset, and the report would take the subset for the study."""
    try:
        before = json.loads(study_json.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return
    if not isinstance(before, dict):
        return
    lost: list[str] = []
    old_methods = set(before.get("methods") or [])
    if old_methods - set(methods):
        lost.append("methods " + ", ".join(sorted(old_methods - set(methods))))
    old_variants = {str(v) for e in before.get("scenarios") or [] if isinstance(e, dict)
                    for v in e.get("variants") or []}
    new_variants = {f"{sc.name}-{k}" for sc in scenarios
                    for k in (starts if starts is not None else range(1, len(sc.starts) + 1))}
    if old_variants - new_variants:
        lost.append("variants " + ", ".join(sorted(old_variants - new_variants)))
    if lost:
        raise InputError(
            f"this study also holds {'; '.join(lost)}: this run would rewrite its trials.csv "
            "for a subset (use another directory, or allow replacing it)",
            path=str(study_json.parent), field="replace")


def _validate(
    scenarios: Sequence[Scenario],
    methods: Sequence[str],
    starts: Sequence[int] | None,
    backend: str,
    scheduler: str | None,
    jobs: int | None,
    seed: int,
    known_methods: Iterable[str] | None,
    trial_timeout_s: float | None,
    out_dir: Path,
) -> None:
    if not scenarios:
        raise InputError("no scenario given")
    names: dict[str, int] = {}
    for s in scenarios:
        if s.name in names:
            raise InputError(
                f"two scenarios are named {s.name!r}; variant names would clash", field="name"
            )
        names[s.name] = 1
    methods = list(methods)
    if not methods:
        raise InputError("no method given", field="methods")
    valid = sorted(known_methods) if known_methods is not None else None
    if valid is None:
        from sourcetrack.trackers import available_methods

        valid = available_methods()
    for m in methods:
        if m not in valid:
            raise InputError(
                f"unknown method {m!r}; valid methods: {', '.join(valid) or '(none registered)'}",
                field="methods",
            )
    if len(set(methods)) != len(methods):
        raise InputError("a method is listed twice", field="methods")
    if starts is not None:
        if not starts:
            raise InputError("no start given", field="starts")
        if len(set(starts)) != len(starts):
            raise InputError("a start is listed twice", field="starts")
        for s in scenarios:
            for k in starts:
                s.start(k)  # raises InputError when out of range
    if backend not in BACKENDS:
        raise InputError(
            f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}", field="backend"
        )
    if scheduler and backend != "dask":
        raise InputError("a scheduler needs the dask backend", field="scheduler")
    if jobs is not None and jobs < 1:
        raise InputError(f"must be >= 1, got {jobs}", field="jobs")
    if seed < 0:
        raise InputError(f"must be >= 0, got {seed}", field="seed")
    if trial_timeout_s is not None and not trial_timeout_s > 0:
        raise InputError(f"must be > 0, got {trial_timeout_s}", field="trial_timeout_s")
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("exists and is not a directory", path=str(out_dir))


def _check_picklable(objs: dict[str, Any]) -> None:
    """Fail before dispatch, not with a hung worker, if a payload cannot be shipped."""
    import cloudpickle

    for what, obj in objs.items():
        try:
            cloudpickle.dumps(obj)
        except Exception as exc:
            raise InputError(
                f"{what} cannot be sent to worker processes ({type(exc).__name__}: {exc})"
            ) from None


def _ensure_plumes(
    scenarios: list[Scenario],
    plumes: PlumeProvider,
    plumes_dir: Path,
    jobs: int,
    plume_keys: dict[str, str],
) -> dict[str, Path]:
    """Plume file per scenario name; each distinct plume made once (in parallel if several).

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

        paths = Parallel(n_jobs=min(jobs, len(todo)), backend="loky")(
            delayed(plumes.ensure)(s, plumes_dir) for _, s in todo
        )
    else:
        paths = [plumes.ensure(s, plumes_dir) for _, s in todo]
    path_of_key = {k: Path(p) for (k, _), p in zip(todo, paths, strict=True)}
    return {name: path_of_key[k] for name, k in key_of.items()}


class _Progress:
    """A rich progress bar on a terminal; silent otherwise."""

    def __init__(self, enabled: bool):
        self._bar = None
        if enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
            )

            self._bar = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                console=Console(stderr=True),
                transient=False,
            )
            self._bar.start()
            self._task = self._bar.add_task("trials", total=None)

    def note(self, text: str) -> None:
        if self._bar is not None:
            self._bar.console.print(text)

    def update(self, done: int, total: int, errors: int) -> None:
        if self._bar is not None:
            desc = f"trials ({errors} errors)" if errors else "trials"
            self._bar.update(self._task, completed=done, total=total, description=desc)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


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
) -> StudySummary:
    """Run (or resume) the study; return counts so the caller can exit non-zero on errors.

    ``runner`` runs the trials (``trial_fn`` with ``plumes`` makes one, for tests and simple
    alternatives); ``known_methods`` (default: the tracker registry) is for runners whose
    methods are not trackers. ``trial_timeout_s`` bounds one
    trial's running time (dask: per trial; loky: a round with no result for that long is
    aborted and its running trials rerun alone; not enforced with ``jobs=1``).
    ``replace``: allow a run that covers fewer scenarios, methods or starts than the study
    already in ``out_dir`` (its trials.csv and study.json then describe the new, smaller set;
    the stored trials stay on disk). Without it such a run is refused.
    """
    t_start = time.perf_counter()
    out_dir = Path(out_dir)
    plumes_dir = Path(plumes_dir)
    methods = list(methods)
    rule = SamplingRule(min_trials, min_successes, max_trials)
    _validate(
        scenarios,
        methods,
        starts,
        backend,
        scheduler,
        jobs,
        seed,
        known_methods,
        trial_timeout_s,
        out_dir,
    )
    if not replace:
        _refuse_narrowing(out_dir / "study.json", scenarios, methods, starts)
    if runner is None:
        if trial_fn is None or plumes is None:
            raise TypeError("run_study needs a runner (sourcetrack.trial.SimulatedTrials()) "
                            "or a trial_fn with its plumes")
        runner = FunctionTrials(trial_fn, plumes)
    plumes = runner.plumes
    if jobs is None:
        from joblib import cpu_count

        jobs = max(1, cpu_count())
    fn_name = runner.name
    store = TrialStore(out_dir)

    # Cells, their seeds and content keys; what the store already holds.
    cells: list[_Cell] = []
    plume_keys: dict[str, str] = {}
    for sc in scenarios:
        sc_key = f"{sc.content_key()}@{sc.base_dir}"
        # The plume's own key covers what the scenario text does not: solver revisions and,
        # for imported frames, the data themselves.
        plume_content = plume_keys[sc.name] = plumes.key(sc)
        for k in starts if starts is not None else range(1, len(sc.starts) + 1):
            variant = f"{sc.name}-{k}"
            seeds = [trial_seed(seed, variant, j) for j in range(1, rule.max_trials + 1)]
            for m in methods:
                config = {**scenario_trial_config(sc, k, m), "plume_key": plume_content}
                keys = [
                    trial_key(config, start=k, method=m, trial=j, seed=s, trial_fn=fn_name)
                    for j, s in enumerate(seeds, start=1)
                ]
                cells.append(_Cell(sc, k, m, variant, sc_key, seeds, keys))
    for cell in cells:
        for j, key in enumerate(cell.keys, start=1):
            rec = store.get(key)
            if rec is None or (retry_errors and rec.get("status") != "ok"):
                continue
            cell.known[j] = outcome_of(rec)
            cell.records[j] = rec
    where: dict[str, tuple[_Cell, int]] = {
        key: (cell, j) for cell in cells for j, key in enumerate(cell.keys, start=1)
    }

    def plans() -> list[tuple[_Cell, Any]]:
        return [(c, plan_cell(c.known, rule)) for c in cells]

    initial = plans()
    reused = sum(1 for c, p in initial for j in p.needed if j in c.known)
    pending_scenarios: dict[str, Scenario] = {}
    for c, p in initial:
        if not p.complete:
            pending_scenarios.setdefault(c.scenario.name, c.scenario)

    def spec_of(cell: _Cell, j: int) -> TrialSpec:
        return TrialSpec(
            key=cell.keys[j - 1],
            scenario_data=cell.scenario.resolved(),
            base_dir=cell.scenario.base_dir,
            scenario_key=cell.scenario_key,
            variant=cell.variant,
            scenario=cell.scenario.name,
            start=cell.start,
            method=cell.method,
            trial=j,
            seed=cell.seeds[j - 1],
        )

    if pending_scenarios:
        first = next(c for c, p in initial if not p.complete)
        _check_picklable(
            {
                "the trial runner": runner,
                "the plume provider": plumes,
                "a trial specification": spec_of(first, 1),
            }
        )

    show = sys.stderr.isatty() if progress is None else progress
    bar = _Progress(show)
    pool: Runner | None = None
    executed = 0
    errors_seen: list[str] = []
    started_utc = _utc_now()
    study_json = out_dir / "study.json"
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
        "trial_fn": fn_name,
        "versions": _versions(backend),
        "scenarios": [
            {
                "name": s.name,
                "content_key": s.content_key(),
                "base_dir": s.base_dir,
                "variants": [
                    c.variant for c in cells if c.scenario is s and c.method == methods[0]
                ],
                "resolved": s.resolved(),
            }
            for s in scenarios
        ],
        "run": {
            "host": socket.gethostname(),
            "started_utc": started_utc,
            "backend": backend,
            "jobs": jobs,
            "scheduler": scheduler,
        },
    }

    def current_rows() -> list[dict[str, Any]]:
        return [c.records[j] for c, p in plans() for j in p.needed if j in c.records]

    meta["earlier_runs"] = _earlier_runs(study_json)

    def write_outputs(status: str, summary: dict[str, Any] | None = None) -> None:
        write_trials_csv(trials_csv, current_rows())
        meta["status"] = status
        if summary is not None:
            meta["summary"] = summary
        if status != "running":
            meta["run"]["finished_utc"] = _utc_now()
            meta["run"]["wall_s"] = round(time.perf_counter() - t_start, 3)
            meta["run"]["executed"] = executed
        write_text_atomic(study_json, json_dumps(meta))

    status = "interrupted"
    lock = StudyLock(out_dir)
    lock.acquire()
    try:
        plume_paths: dict[str, Path] = {}
        if pending_scenarios:
            bar.note(f"plumes: {len(pending_scenarios)} scenario(s) -> {plumes_dir}")
            t_plumes = time.perf_counter()
            plume_paths = _ensure_plumes(
                list(pending_scenarios.values()), plumes, plumes_dir, jobs, plume_keys
            )
            meta["plumes"] = {name: str(p) for name, p in plume_paths.items()}
            meta["run"]["plumes_s"] = round(time.perf_counter() - t_plumes, 3)
            runner.prepare(list(methods))  # e.g. JIT kernels compiled once, not per worker
        out_dir.mkdir(parents=True, exist_ok=True)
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
            for c in cells:
                if c.scenario.name in plume_paths and c.scenario_key not in seen_keys:
                    seen_keys.add(c.scenario_key)
                    pool.add_plume(c.scenario_key, plume_paths[c.scenario.name])
            inflight: set[str] = set()

            def dispatch() -> tuple[int, int]:
                new: list[TrialSpec] = []
                total = done = 0
                for c, p in plans():
                    total += len(p.needed)
                    done += len(p.needed) - len(p.todo)
                    for j in p.todo:
                        key = c.keys[j - 1]
                        if key not in inflight:
                            inflight.add(key)
                            new.append(spec_of(c, j))
                pool.submit(new)
                return done, total

            done, total = dispatch()
            bar.update(done, total, 0)
            last_csv = time.perf_counter()
            while pool.busy():
                arrived = pool.results()
                for spec, out in arrived:
                    cell, j = where[spec.key]
                    record = _make_record(spec, out, fn_name, cell.scenario_key)
                    record = store.put(record, out.get("log_bytes"))
                    inflight.discard(spec.key)
                    cell.known[j] = outcome_of(record)
                    cell.records[j] = record
                    executed += 1
                    if record["status"] != "ok":
                        errors_seen.append(
                            f"{spec.variant} {spec.method} #{spec.trial}: {record['message']}"
                        )
                if arrived:
                    if time.perf_counter() - last_csv > CSV_INTERVAL_S:
                        write_trials_csv(trials_csv, current_rows())
                        last_csv = time.perf_counter()
                    done, total = dispatch()
                    bar.update(done, total, len(errors_seen))
        status = "complete"
    finally:
        bar.close()
        if pool is not None:
            pool.close()
        if status != "complete" and out_dir.is_dir():
            write_outputs(status)
        lock.release()

    rows = current_rows()
    cell_summaries = []
    for c, p in plans():
        recs = [c.records[j] for j in p.needed]
        ok = [r for r in recs if r["status"] == "ok"]
        cell_summaries.append(
            CellSummary(
                scenario=c.scenario.name,
                variant=c.variant,
                start=c.start,
                method=c.method,
                trials=len(recs),
                ok=len(ok),
                errors=len(recs) - len(ok),
                successes=sum(bool(r["success"]) for r in ok),
                localised=sum(bool(r.get("localised")) for r in ok),
            )
        )
    err_rows = [r for r in rows if r["status"] != "ok"]
    summary = StudySummary(
        out_dir=out_dir,
        trials_csv=trials_csv,
        study_json=study_json,
        rows=len(rows),
        ok=len(rows) - len(err_rows),
        errors=len(err_rows),
        successes=sum(cs.successes for cs in cell_summaries),
        executed=executed,
        reused=reused,
        wall_s=time.perf_counter() - t_start,
        cells=tuple(cell_summaries),
        error_messages=tuple(
            f"{r['variant']} {r['method']} #{r['trial']}: {r['message']}" for r in err_rows[:10]
        ),
    )
    write_outputs(
        "complete",
        {
            "rows": summary.rows,
            "ok": summary.ok,
            "errors": summary.errors,
            "successes": summary.successes,
            "localised": sum(cs.localised for cs in cell_summaries),
            "executed": summary.executed,
            "reused": summary.reused,
        },
    )
    return summary


def _earlier_runs(study_json: Path, keep: int = 50) -> list[dict[str, Any]]:
    """The ``run`` entries of earlier invocations on this directory (timings survive reruns)."""
    import json

    try:
        old = json.loads(study_json.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    runs = [r for r in old.get("earlier_runs", []) if isinstance(r, dict)]
    if isinstance(old.get("run"), dict):
        runs.append(old["run"])
    return runs[-keep:]


def json_dumps(data: Any) -> str:
    import json

    return json.dumps(data, indent=1, sort_keys=False, default=str) + "\n"


def _make_record(spec: TrialSpec, out: dict[str, Any], fn_name: str, scenario_key: str) -> dict:
    """The stored record of a finished trial: identity from the campaign, measurements from
    the trial function (its own identity fields are not trusted over the campaign's)."""
    fields = out.get("fields") or {}
    record: dict[str, Any] = {
        "schema": RECORD_SCHEMA,
        "key": spec.key,
        "variant": spec.variant,
        "scenario": spec.scenario,
        "start": spec.start,
        "method": spec.method,
        "trial": spec.trial,
        "seed": spec.seed,
        **dict.fromkeys(name for name, _ in MEASUREMENT_FIELDS),
        "status": out["status"],
        "message": out.get("message", ""),
        "log": out.get("log", ""),
    }
    record.update(fields)
    record.update(
        {
            "result": out.get("result"),
            "traceback": out.get("traceback", ""),
            "trial_fn": fn_name,
            "scenario_key": scenario_key,
            "worker": out.get("worker", ""),
            "pid_parent": os.getpid(),
            "finished_utc": _utc_now(),
        }
    )
    return record
