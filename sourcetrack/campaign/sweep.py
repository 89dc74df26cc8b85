"""Sweeps: the study over the Cartesian product of a grid of scenario settings
(``sourcetrack sweep``; docs/sweeps.md).

Each grid point is a study directory of its own, ``DIR/<point>/`` (``study.json``,
``trials.csv``, records: resumable and reportable alone), named from its values
(``sonde.threshold=0.1__sonde.interval=2``); ``DIR/sweep.json`` lists the grid and the points.
Every point runs the same methods, starts, root seed and sampling rule, so trial k of a
variant faces the same seed, hence the same drift and plume realisation, at every point: the
points are paired. One pool of workers serves all points (``study.run_studies``).

Plumes: a point whose settings change the plume (its provider's content key differs from that
of the scenario as given) gets its plume files in a directory of their own,
``PLUMES/<name>-<key>/``, because a plume file is named after its scenario; the others share
``PLUMES`` with ``compare``.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import shutil
import socket
import time
import urllib.parse
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sourcetrack.campaign.lock import StudyLock
from sourcetrack.campaign.runner import PlumeProvider, TrialRunner
from sourcetrack.campaign.store import utc_now
from sourcetrack.campaign.study import (
    DEFAULT_TRIAL_TIMEOUT_S,
    StudyDir,
    StudyPreview,
    StudySummary,
    run_studies,
)
from sourcetrack.config import Scenario, parse_overrides, with_overrides
from sourcetrack.errors import InputError, cut
from sourcetrack.hashing import content_hash
from sourcetrack.interrupts import held_interrupts
from sourcetrack.sweep_manifest import (
    FILE_NAME,
    SCHEMA,
    build_sweep_manifest,
    read_sweep_manifest,
    write_sweep_manifest,
)

#: Most points a sweep may have (each is a whole study: 1000 of the paper's take hours).
MAX_POINTS = 1000
#: Most values one --grid flag may list.
MAX_VALUES = 100
#: Longest point directory name before it is cut and given a digest.
MAX_NAME = 120
#: Fields a sweep does not vary: the name makes the variants (and the seeds: pairing), the
#: study section is the sweep's own options (--seed, --min-trials, ...), one for every point.
FIXED_FIELDS = ("name", "study")
#: Characters a point name keeps as they are; any other is %-escaped.
_SAFE = "._-+,[]{}:"


@dataclass(frozen=True)
class GridAxis:
    """One ``--grid FIELD=V1,V2,...``: the field, the values as typed and as parsed."""

    field: str
    texts: tuple[str, ...]
    values: tuple[Any, ...]

    @property
    def flag(self) -> str:
        return f"--grid {cut(self.field)}"


@dataclass(frozen=True)
class GridPoint:
    """One point of the product: its directory name, the validated value of every swept
    field, and the scenarios with those values set."""

    name: str
    values: dict[str, Any]
    scenarios: tuple[Scenario, ...]


def split_values(text: str) -> list[str]:
    """``0.1,[5, 10],'a,b'`` → ``['0.1', '[5, 10]', "'a,b'"]``: commas inside brackets,
    braces or quotes do not separate values."""
    out, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def parse_grid(items: Sequence[str], overridden: Iterable[str] = ()) -> list[GridAxis]:
    """The ``--grid`` items as axes (values parsed like ``--set`` values); ``InputError``
    naming the flag and the field. ``overridden``: the fields ``--set`` sets (not sweepable
    at once)."""
    if not items:
        raise InputError("give at least one FIELD=V1,V2,...", field="--grid")
    set_fields = set(overridden)
    axes: list[GridAxis] = []
    for item in items:
        field, sep, rest = item.partition("=")
        field = field.strip()
        if not sep or not field:
            raise InputError(f"expected FIELD=V1,V2,..., got {cut(repr(item))}", field="--grid")
        flag = f"--grid {cut(field)}"
        if field.split(".")[0] in FIXED_FIELDS:
            raise InputError("is not a swept field: the scenario name and the study section "
                             "(use --seed, --min-trials, ...) are one for every point",
                             field=flag)
        if any(a.field == field for a in axes):
            raise InputError("is given twice (list every value in one --grid)", field=flag)
        if field in set_fields:
            raise InputError("is also set by --set: a field is either set or swept", field=flag)
        texts = split_values(rest)
        if any(not t for t in texts):
            raise InputError(f"has an empty value in {cut(repr(rest))}", field=flag)
        if len(texts) > MAX_VALUES:
            raise InputError(f"lists {len(texts)} values; at most {MAX_VALUES}", field=flag)
        values = []
        for t in texts:
            try:
                values.append(parse_overrides([f"{field}={t}"], option=flag)[field])
            except InputError as exc:
                raise InputError(f"cannot read the value {cut(repr(t))}", field=flag) from exc
        axes.append(GridAxis(field, tuple(texts), tuple(values)))
    n = math.prod(len(a.values) for a in axes)
    if n > MAX_POINTS:
        raise InputError(f"the grid has {n:,} points; at most {MAX_POINTS:,}",
                         field="--grid")
    return axes


def _apply(scenario: Scenario, path: str, settings: dict[str, Any],
           texts: dict[str, str], flag: str) -> Scenario:
    """``scenario`` with the swept settings; an error names the --grid flag, the value(s) and
    the field that refused them."""
    try:
        return with_overrides(scenario, settings, path=path)
    except InputError as exc:
        unknown = next((f for f in settings if exc.field == f"--set {cut(f)}"), None)
        if unknown is not None:
            raise InputError(exc.message, path=exc.path, field=f"--grid {cut(unknown)}") from None
        alone = len(settings) == 1 and exc.field in settings  # the message is about it
        where = "" if exc.field is None or alone else f"{exc.field}: "
        shown = ", ".join(f"{f}={cut(t, 40)}" for f, t in texts.items())
        raise InputError(f"{'value' if len(texts) == 1 else 'values'} {shown}: {where}"
                         f"{exc.message}", path=exc.path, field=flag) from None


def _value_at(data: dict[str, Any], dotted: str, default: Any) -> Any:
    node: Any = data
    for k in dotted.split("."):
        if not isinstance(node, dict) or k not in node:
            return default
        node = node[k]
    return node


def value_text(value: Any) -> str:
    """A value as a point name shows it: numbers short (``0.1``, ``2``, ``1e-05``), text as
    is, lists and mappings compact (``[5,10]``, ``{x:1}``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.12g}"
    if isinstance(value, int | str):
        return str(value)
    if isinstance(value, list | tuple):
        return "[" + ",".join(value_text(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ",".join(f"{k}:{value_text(v)}" for k, v in sorted(value.items())) + "}"
    return json.dumps(value, separators=(",", ":"), sort_keys=True)


def point_name(values: dict[str, Any]) -> str:
    """A deterministic, readable, filesystem-safe directory name for a point:
    ``field=value`` joined by ``__``, unsafe characters %-escaped, long names cut and given a
    digest of the whole."""
    name = "__".join(f"{urllib.parse.quote(f, safe=_SAFE)}="
                     f"{urllib.parse.quote(value_text(v), safe=_SAFE)}"
                     for f, v in values.items())
    if name.startswith("."):
        name = "%2E" + name[1:]
    if len(name) > MAX_NAME:
        name = f"{name[:MAX_NAME - 17]}~{content_hash(values, digits=16)}"
    return name


def grid_points(axes: Sequence[GridAxis], scenarios: Sequence[Scenario],
                paths: Sequence[str]) -> list[GridPoint]:
    """Every point of the product, its scenarios validated (each value first on its own, so
    a bad value is named alone, then every combination)."""
    for axis in axes:
        for text, value in zip(axis.texts, axis.values, strict=True):
            for sc, path in zip(scenarios, paths, strict=True):
                _apply(sc, path, {axis.field: value}, {axis.field: text}, axis.flag)
    points: list[GridPoint] = []
    names: dict[str, dict[str, str]] = {}
    for combo in itertools.product(*(range(len(a.values)) for a in axes)):
        settings = {a.field: a.values[i] for a, i in zip(axes, combo, strict=True)}
        texts = {a.field: a.texts[i] for a, i in zip(axes, combo, strict=True)}
        flag = axes[0].flag if len(axes) == 1 else "--grid"
        at = tuple(_apply(sc, path, settings, texts, flag)
                   for sc, path in zip(scenarios, paths, strict=True))
        resolved = at[0].resolved()
        values = {f: _value_at(resolved, f, v) for f, v in settings.items()}
        name = point_name(values)
        if name in names:
            same = next(f for f in texts if texts[f] != names[name][f])
            raise InputError(f"values {names[name][same]} and {texts[same]} are the same value",
                             field=f"--grid {cut(same)}")
        names[name] = texts
        points.append(GridPoint(name, values, at))
    return points


@dataclass(frozen=True)
class SweepSummary:
    out_dir: Path
    sweep_json: Path
    points: tuple[tuple[GridPoint, StudySummary], ...]
    wall_s: float

    @property
    def exit_code(self) -> int:
        return 1 if any(s.errors for _, s in self.points) else 0


@dataclass(frozen=True)
class SweepPreview:
    points: tuple[tuple[GridPoint, StudyPreview], ...]


def _plume_dirs(points: Sequence[GridPoint], base: Sequence[Scenario], plumes: PlumeProvider,
                plumes_dir: Path) -> list[dict[str, Path]]:
    """Per point, the plume directory of each scenario: PLUMES when its plume is that of the
    scenario as given, else PLUMES/<name>-<key> (plume files are named after the scenario)."""
    base_key = {sc.name: plumes.key(sc) for sc in base}
    memo: dict[str, str] = {}
    out = []
    for p in points:
        dirs = {}
        for sc in p.scenarios:
            ck = sc.content_key()
            key = memo.get(ck) or memo.setdefault(ck, plumes.key(sc))
            dirs[sc.name] = plumes_dir if key == base_key[sc.name] else \
                plumes_dir / f"{sc.name}-{key[:16]}"
        out.append(dirs)
    return out


def _earlier_runs(sweep_json: Path, points: Sequence[GridPoint],
                  refuse: bool) -> list[dict[str, Any]]:
    """The earlier runs' bookkeeping; with ``refuse``, a rerun into a sweep must cover its
    points (else sweep.json would forget some)."""
    if not sweep_json.is_file():
        return []
    try:
        before = read_sweep_manifest(sweep_json)
    except InputError:
        return []  # not a manifest this run could narrow: it is rewritten
    lost = sorted({p.name for p in before.points} - {p.name for p in points})
    if lost and refuse:
        raise InputError(f"this sweep also holds the point(s) {', '.join(lost[:5])}"
                         f"{' ...' if len(lost) > 5 else ''}: this run would drop them from "
                         "sweep.json (use another directory, or allow replacing it)",
                         path=str(sweep_json.parent), field="replace")
    return [*before.earlier_runs, before.run][-50:]


def run_sweep(
    scenarios: list[Scenario],
    axes: Sequence[GridAxis],
    points: Sequence[GridPoint],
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
    scenario_paths: Sequence[str] = (),
    overrides: Sequence[str] = (),
) -> SweepSummary | SweepPreview:
    """Run (or resume) the sweep of ``points`` (``grid_points``) of the base ``scenarios``;
    the other arguments are those of ``run_study``, the same for every point. ``replace``
    also allows a run with fewer points than the sweep in ``out_dir``."""
    t_start = time.perf_counter()
    out_dir = Path(out_dir)
    plumes_dir = Path(plumes_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("exists and is not a directory", path=str(out_dir))
    provider = runner.plumes if runner is not None else plumes
    if provider is None:
        raise TypeError("run_sweep needs a runner or a trial_fn with its plumes")
    sweep_json = out_dir / FILE_NAME
    earlier = _earlier_runs(sweep_json, points, refuse=not replace)
    dirs = [StudyDir(list(p.scenarios), out_dir / p.name, d)
            for p, d in zip(points, _plume_dirs(points, scenarios, provider, plumes_dir),
                            strict=True)]
    common = dict(methods=methods, starts=starts, jobs=jobs, backend=backend,
                  scheduler=scheduler, seed=seed, min_trials=min_trials,
                  min_successes=min_successes, max_trials=max_trials, progress=progress,
                  runner=runner, trial_fn=trial_fn, plumes=plumes, known_methods=known_methods,
                  retry_errors=retry_errors, write_logs=write_logs,
                  trial_timeout_s=trial_timeout_s, replace=replace,
                  staging_dir=out_dir / ".staging")
    if dry_run:
        previews = run_studies(dirs, dry_run=True, **common)
        return SweepPreview(tuple(zip(points, previews, strict=True)))  # type: ignore[arg-type]

    data: dict[str, Any] = {
        "schema": SCHEMA,
        "kind": "sweep",
        "status": "running",
        "grid": [{"field": a.field, "values": list(dict.fromkeys(
            json.dumps(p.values[a.field], sort_keys=True) for p in points))} for a in axes],
        "points": [{"name": p.name, "dir": p.name, "values": p.values} for p in points],
        "scenarios": list(scenario_paths) or [sc.name for sc in scenarios],
        "methods": list(methods),
        "starts": list(starts) if starts is not None else None,
        "seed": seed,
        "sampling": {"min_trials": min_trials, "min_successes": min_successes,
                     "max_trials": max_trials},
        "overrides": list(overrides),
        "run": {"host": socket.gethostname(), "started_utc": utc_now(), "backend": backend,
                "jobs": jobs},
        "earlier_runs": earlier,
    }
    for axis in data["grid"]:
        axis["values"] = [json.loads(v) for v in axis["values"]]
    build_sweep_manifest(data)  # a writer's mistake fails here, before any work
    new_dir = not out_dir.exists()
    lock = StudyLock(out_dir)
    started = False

    def write(status: str) -> None:
        data["status"] = status
        if status != "running":
            data["run"]["finished_utc"] = utc_now()
            data["run"]["wall_s"] = round(time.perf_counter() - t_start, 3)
        write_sweep_manifest(sweep_json, build_sweep_manifest(data))

    def on_start() -> None:
        nonlocal started
        started = True
        write("running")

    status = "interrupted"
    lock.acquire()
    try:
        summaries = run_studies(dirs, on_start=on_start, **common)
        status = "complete"
    finally:
        # as run_studies: a Ctrl-C during the clean-up must not skip the status or the lock
        with held_interrupts(drop=status == "complete"):
            if started:
                write(status)
            lock.release()
            if status == "complete":
                shutil.rmtree(out_dir / ".staging", ignore_errors=True)
            if new_dir and not started:
                with contextlib.suppress(OSError):
                    out_dir.rmdir()
    return SweepSummary(out_dir, sweep_json, tuple(zip(points, summaries, strict=True)),
                        time.perf_counter() - t_start)
