"""The ``sourcetrack`` command line: a thin layer over the library API.

Every user error (bad file, field or argument) ends as one line on stderr and exit code 2.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer
import typer.core

from sourcetrack.errors import InputError, WorkError, echoed, renamed


def _help_type(param, ctx) -> str | None:
    """What the help shows in the type column: nothing for a flag, the metavar if one is set,
    else the plain type in capitals (INT, PATH, TEXT...; ``...`` for a repeatable one), not
    typer's ``<bool>`` / ``<list[Path]>``."""
    if getattr(param, "is_flag", False):
        return None
    if getattr(param, "metavar", None):
        return param.metavar
    try:
        desc = param.type_descriptor
        name = _HELP_TYPES.get(str(param.display_type(ctx)).strip("<>").removeprefix("list[")
                               .removesuffix("]"), "VALUE")
        return name + ("..." if desc.is_list else "")
    except Exception:  # noqa: BLE001 - a typer change: fall back to its own text
        return None


_HELP_TYPES = {"int": "INT", "float": "FLOAT", "str": "TEXT", "path": "PATH", "Path": "PATH",
               "file": "PATH", "directory": "DIR"}
for _cls in (typer.core.TyperOption, typer.core.TyperArgument):
    if hasattr(_cls, "display_type_rich"):
        _cls.display_type_rich = _help_type

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Batch experiment runner for active marine-pollution source tracking with a USV.",
)


def _version(value: bool) -> None:
    if value:
        from sourcetrack import __version__

        typer.echo(f"sourcetrack {__version__}")
        raise typer.Exit()


@app.callback()
def _options(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
) -> None:
    """Batch experiment runner for active marine-pollution source tracking with a USV."""


SET_HELP = (
    "Override a scenario field for this run, FIELD=VALUE (repeatable), e.g. "
    "guidance.policy=every_update."
)


def _check_dirs(**dirs: Path | None) -> None:
    """Output directories must be directories (or not exist yet) we can write in: checked
    before any work, by creating a file where the directory is or would be created."""
    import tempfile

    for option, path in dirs.items():
        if path is None:
            continue
        flag = f"--{option.replace('_', '-')}"
        if path.exists() and not path.is_dir():
            raise InputError(f"{path} exists and is not a directory", field=flag)
        probe = path
        while not probe.exists() and probe != probe.parent:
            probe = probe.parent
        try:
            with tempfile.NamedTemporaryFile(dir=probe, prefix=".sourcetrack-probe-"):
                pass
        except OSError as exc:
            raise InputError(f"cannot write in {probe} ({exc.strerror or exc})",
                             field=flag) from None


def _load(paths: list[Path], overrides: list[str] | None = None):
    """Load and validate every scenario (and the overrides) before anything is written."""
    from sourcetrack.config import load_scenario, parse_overrides, with_overrides

    parsed = parse_overrides(overrides or [])
    return [with_overrides(load_scenario(p), parsed, path=str(p)) for p in paths]


@app.command()
def simulate(
    scenarios: Annotated[list[Path], typer.Argument(help="Scenario YAML files.")],
    out: Annotated[Path, typer.Option(help="Directory for <name>.h5 plume files.")] = Path(
        "results/plumes"
    ),
    force: Annotated[bool, typer.Option(help="Recompute even when the cache matches.")] = False,
    plot: Annotated[
        bool, typer.Option(help="Also save PNG snapshots at the plume ages a trial sees.")
    ] = False,
    set_: Annotated[list[str] | None, typer.Option("--set", help=SET_HELP)] = None,
    seed: Annotated[int, typer.Option(
        help="Stochastic plume (e.g. puff): the seed of the realisation to write.")] = 0,
    ensemble: Annotated[int, typer.Option(
        help="Stochastic plume with --plot: realisations in the ensemble mean.")] = 20,
) -> None:
    """Solve the advection–diffusion plume (or import frames) into HDF5, cached by content.

    A stochastic plume (puff) writes one realisation, <name>_seed<N>.h5."""
    from sourcetrack.sim.backends import backend_for
    from sourcetrack.sim.store import ensure_plume_status, load_plume

    if not 0 <= seed < 2**63:
        raise InputError("must be in [0, 2^63)", field="--seed")
    if not 1 <= ensemble <= 1000:
        raise InputError("must be in [1, 1000]", field="--ensemble")
    loaded = _load(scenarios, set_)  # validate every file before writing anything
    _check_dirs(out=out)
    names: dict[str, Path] = {}
    for path, sc in zip(scenarios, loaded, strict=True):
        if sc.name in names:  # the second would overwrite the first's plume file
            raise InputError(f"is {sc.name!r}, as in {names[sc.name]}: both would write "
                             f"{sc.name}.h5", path=str(path), field="name")
        names[sc.name] = path
    from sourcetrack.sim.store import is_cached
    from sourcetrack.trial import COMPILING_NOTE, kernels_compiled, mark_compiled

    solving = any(not backend_for(sc).stochastic and (force or not is_cached(sc, out))
                  for sc in loaded)
    if solving and not kernels_compiled(["solver"]):
        note(COMPILING_NOTE)
    for sc in loaded:
        if backend_for(sc).stochastic:
            _simulate_realisation(sc, out, seed, ensemble if plot else 0)
            continue
        t0 = time.perf_counter()
        with _solve_progress(sc.name):
            path, cached = ensure_plume_status(sc, out, force=force)
        wall = time.perf_counter() - t0
        size_mb = path.stat().st_size / 1e6
        state = "cached" if cached else f"computed in {wall:.2f} s"
        typer.echo(f"{sc.name}: {path} ({state}, {size_mb:.1f} MB, solver {sc.plume.solver})")
        if plot:
            png = path.with_suffix(".png")
            drawn = _snapshots_key(sc, path)
            stamp = png.with_name(png.name + ".key")
            if cached and png.is_file() and _read_text(stamp) == drawn:
                typer.echo(f"{sc.name}: snapshots {png} (cached)")
                continue
            from sourcetrack.plotting import plot_plume_snapshots

            png = plot_plume_snapshots(load_plume(path), sc, png)
            from sourcetrack.atomic import write_text_atomic

            write_text_atomic(stamp, drawn)
            typer.echo(f"{sc.name}: snapshots {png}")
    if solving:
        mark_compiled(["solver"])


def _snapshots_key(sc, plume_path: Path) -> str:
    """What a plume's snapshot figure is drawn from: the scenario, the plume file (its content
    key and identity) and the plotting code. ``simulate --plot`` redraws only when it
    changed (drawing three figures took seconds of every ``make reproduce``)."""
    import importlib.util

    from sourcetrack import __version__
    from sourcetrack.hashing import content_hash
    from sourcetrack.sim.store import read_key

    spec = importlib.util.find_spec("sourcetrack.plotting")
    code = Path(spec.origin).stat() if spec and spec.origin else None
    st = plume_path.stat()
    return content_hash([sc.content_key(), read_key(plume_path), st.st_size, st.st_mtime_ns,
                         __version__, code and (code.st_size, code.st_mtime_ns)])


def _read_text(path: Path) -> str | None:
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None


@contextlib.contextmanager
def _solve_progress(name: str):
    """A progress bar for a plume solve, on a terminal (silent otherwise, and for a cache hit)."""
    if not sys.stderr.isatty():
        yield
        return
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from sourcetrack.sim.solver import reporting_progress

    with Progress(TextColumn(f"{name}: solving"), BarColumn(), TextColumn("eta"),
                  TimeRemainingColumn(), console=Console(stderr=True), transient=True) as bar:
        task = bar.add_task("solve", total=1.0)
        with reporting_progress(lambda done: bar.update(task, completed=done)):
            yield


def _simulate_realisation(sc, out: Path, seed: int, ensemble: int) -> None:
    """Write one realisation of a stochastic plume in the stored layout; with ``ensemble`` > 0
    also its figure beside the mean of that many realisations (seeds seed … seed+ensemble-1)."""
    from sourcetrack.hashing import content_hash
    from sourcetrack.sim.backends import realise
    from sourcetrack.sim.store import plume_config, write_plume

    t0 = time.perf_counter()
    realisation = realise(sc, seed)
    field = realisation.to_plume_field()
    field.attrs["seed"] = seed
    config = {**plume_config(sc), "realisation_seed": seed}
    path = out / f"{sc.name}_seed{seed}.h5"
    write_plume(path, field, config=config, key=content_hash(config), solver=sc.plume.solver)
    typer.echo(f"{sc.name}: {path} (realisation of seed {seed}, computed in "
               f"{time.perf_counter() - t0:.2f} s, {path.stat().st_size / 1e6:.1f} MB, "
               f"solver {sc.plume.solver})")
    if ensemble:
        import numpy as np

        from sourcetrack.plotting import plot_realisation_and_mean, snapshot_ages_s

        ages = snapshot_ages_s(sc)
        fields = [realisation, *(realise(sc, seed + i) for i in range(1, ensemble))]
        mean = [np.mean([f.frame(a) for f in fields], axis=0) for a in ages]
        png = plot_realisation_and_mean(field, mean, ensemble, sc, path.with_suffix(".png"),
                                        ages)
        typer.echo(f"{sc.name}: realisation and ensemble mean {png}")


@app.command()
def trial(
    scenario: Annotated[Path, typer.Argument(help="Scenario YAML file.")],
    start: Annotated[int, typer.Option(help="Start index, 1-based.")] = 1,
    method: Annotated[str, typer.Option(help="Search method (see `sourcetrack methods`).")] = (
        "proposed"
    ),
    seed: Annotated[int, typer.Option(help="Random seed (start drift, wave motion, noise).")] = 0,
    plumes: Annotated[Path, typer.Option(help="Plume cache directory.")] = Path("results/plumes"),
    out: Annotated[Path, typer.Option(help="Directory for the trial log.")] = Path(
        "results/trials"
    ),
    plot: Annotated[bool, typer.Option(help="Save the trajectory and SCI figures.")] = False,
    set_: Annotated[list[str] | None, typer.Option("--set", help=SET_HELP)] = None,
    animate: Annotated[Path | None, typer.Option(
        help="Also write the search as a film, OUT.gif (pillow) or OUT.mp4 (ffmpeg); the log "
             "then keeps the belief every --stride updates.")] = None,
    stride: Annotated[int, typer.Option(help="With --animate: tracker updates per frame.")] = 5,
    fps: Annotated[int, typer.Option(help="With --animate: frames per second.")] = 10,
) -> None:
    """Run one search and print its result; the last stdout line is one JSON object."""
    from sourcetrack.sim.backends import backend_for, realise
    from sourcetrack.sim.store import ensure_plume, is_cached, load_plume
    from sourcetrack.trackers import available_methods
    from sourcetrack.trial import COMPILING_NOTE, kernels_compiled, mark_compiled, run_trial

    (sc,) = _load([scenario], set_)
    _check_dirs(out=out, plumes=plumes)
    try:
        sc.start(start)
    except InputError as exc:
        raise renamed(exc, {"start": (None, "--start")}) from None
    if method not in available_methods():
        raise InputError(
            f"unknown method {echoed(method)}; valid methods: {', '.join(available_methods())}",
            field="--method",
        )
    if seed < 0:
        raise InputError("must be >= 0", field="--seed")
    if seed >= 2**63:
        raise InputError("must be below 2^63", field="--seed")
    if animate is not None:  # refused before the trial runs, not after
        from sourcetrack.animation import check_output

        check_output(animate, "--animate")
        _check_dirs(animate=animate.parent)
        if stride < 1:
            raise InputError("must be >= 1", field="--stride")
        if not 1 <= fps <= 100:
            raise InputError("must be in [1, 100]", field="--fps")
    kernels = [method] + ([] if backend_for(sc).stochastic or is_cached(sc, plumes)
                          else ["solver"])
    if not kernels_compiled(kernels):
        note(COMPILING_NOTE)
    # a stochastic backend's field is realised from the seed inside the trial
    plume = None if backend_for(sc).stochastic else load_plume(ensure_plume(sc, plumes))
    variant = f"{sc.name}-{start}"
    log_path = out / trial_log_name(sc, start, method, seed)
    result = run_trial(sc, start, method, seed, plume, log_path=log_path,
                       belief_every=stride if animate is not None else 0)
    mark_compiled(kernels)
    if not result.success:
        status = "failure (SCI did not close)"
    elif result.localised:
        status = "success, localised"
    else:
        status = "success by the SCI rule, but a false convergence (estimate off the source)"
    _say(
        f"{variant} {method} seed {seed}: {status} after {result.runtime_s:.0f} s "
        f"({result.updates} updates, {result.hits} hits, {result.wall_s:.3f} s wall); "
        f"estimate ({result.estimate[0]:.1f}, {result.estimate[1]:.1f}) m, "
        f"error {result.error_m:.2f} m, SCI {result.sci_m:.1f} m"
    )
    _say(f"log: {log_path}")
    if plot:
        from sourcetrack.plotting import plot_trial

        if plume is None:  # the frames of the realisation this trial faced
            plume = realise(sc, seed).to_plume_field()
        for png in plot_trial(log_path, plume, sc):
            _say(f"figure: {png}")
    if animate is not None:
        from sourcetrack.animation import read_replay, write_animation

        field = plume if plume is not None else realise(sc, seed)
        with _film_errors():
            frames = write_animation(read_replay(log_path), field, animate, stride=stride,
                                     fps=fps)
        _say(f"animation: {animate} ({frames} frames)")
    _say(json.dumps(result.to_dict()))


@app.command()
def animate(
    log: Annotated[Path, typer.Argument(help="A trial log (.h5) written by `trial --animate`.")],
    out: Annotated[Path | None, typer.Option(
        help="The film, .gif (pillow) or .mp4 (ffmpeg); default: the log's name, .gif.")] = None,
    stride: Annotated[int | None, typer.Option(
        help="Tracker updates per frame (default: the stride the log recorded).")] = None,
    fps: Annotated[int, typer.Option(help="Frames per second.")] = 10,
    plumes: Annotated[Path, typer.Option(
        help="Plume cache directory (a stored plume; a stochastic one is realised again from "
             "the trial's seed).")] = Path("results/plumes"),
) -> None:
    """Draw a trial log as a film: plume, track, belief, SCI box, waypoint, hits, clock."""
    from sourcetrack.animation import (
        check_output,
        frame_updates,
        plume_for,
        read_replay,
        write_animation,
    )

    out = out if out is not None else log.with_suffix(".gif")
    check_output(out)
    _check_dirs(out=out.parent)
    if not 1 <= fps <= 100:
        raise InputError("must be in [1, 100]", field="--fps")
    replay = read_replay(log)
    frame_updates(replay, stride)  # refuse a log without the belief before loading a plume
    field = plume_for(replay, plumes)
    with _film_errors():
        frames = write_animation(replay, field, out, stride=stride, fps=fps)
    _say(f"animation: {out} ({frames} frames of {replay.updates} updates)")


@contextlib.contextmanager
def _film_errors():
    """A film that could not be written (ffmpeg failed): one line, exit 1."""
    from sourcetrack.animation import FilmError

    try:
        yield
    except FilmError as exc:
        typer.echo(f"sourcetrack: error: {exc}", err=True)
        raise typer.Exit(1) from None


def trial_log_name(sc, start: int, method: str, seed: int) -> str:
    """``<variant>_<method>_seed<N>_<content>.h5``: keyed by what the trial depends on, like the
    study's records, so two scenarios of one name (or one with --set) never share a log, and
    the same trial run again replaces its own."""
    from sourcetrack.campaign.store import scenario_trial_config
    from sourcetrack.hashing import content_hash

    content = content_hash(scenario_trial_config(sc, start, method), digits=8)
    return f"{sc.name}-{start}_{method}_seed{seed}_{content}.h5"


scenario_app = typer.Typer(no_args_is_help=True, help="Scenario files: check a site.")
app.add_typer(scenario_app, name="scenario")


@scenario_app.command("check")
def scenario_check(
    scenario: Annotated[Path, typer.Argument(help="Scenario YAML file.")],
    out: Annotated[Path | None, typer.Option(
        help="PNG to write (default: results/site/<name>.png).")] = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help=SET_HELP)] = None,
) -> None:
    """Validate a scenario and draw its site (land, currents as arrows, source, starts) to a
    PNG, before anything is simulated. Bad input: one line naming the file and field, exit 2."""
    (sc,) = _load([scenario], set_)  # validates the site too: files, land, starts, source
    png = out if out is not None else Path("results/site") / f"{sc.name}.png"
    if png.suffix.lower() != ".png":
        raise InputError(f"{png} must end in .png", field="--out")
    _check_dirs(out=png.parent)
    from sourcetrack.plotting import plot_site
    from sourcetrack.site import load_site, tracker_grid

    site = load_site(sc)
    grid = tracker_grid(sc)
    land = site.land_mask(grid)
    speed = site.flow.max_speed_m_s(sc.plume.duration)
    png.parent.mkdir(parents=True, exist_ok=True)
    plot_site(sc, png)
    _say(f"{scenario}: valid; workspace {sc.workspace.size[0]:g} x {sc.workspace.size[1]:g} m, "
         f"{grid.nx} x {grid.ny} tracker cells, {int(land.sum())} on land "
         f"({100.0 * land.mean():.1f} %); current {sc.flow.kind}"
         f"{'' if site.flow.steady else ', time-varying'}, at most {speed:.2f} m/s; "
         f"source and {len(sc.starts)} start(s) on water")
    _say(f"figure: {png}")


def _int_list(text: str | None, option: str) -> list[int] | None:
    if text is None:
        return None
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(
            f"expected comma-separated whole numbers, got {text!r}", field=option
        ) from None


# The options ``compare`` and ``sweep`` share (a sweep is a study per grid point).
ScenariosArg = Annotated[list[Path], typer.Argument(help="Scenario YAML files.")]
MethodsOpt = Annotated[str | None, typer.Option(
    help="Comma-separated methods (default: the scenario's study.methods).")]
StartsOpt = Annotated[str | None, typer.Option(
    help="Comma-separated 1-based starts (default: all).")]
PlumesOpt = Annotated[Path, typer.Option(help="Plume cache directory.")]
JobsOpt = Annotated[int | None, typer.Option(help="Parallel workers (default: all cores).")]
BackendOpt = Annotated[str, typer.Option(help="loky (this machine) or dask.")]
SchedulerOpt = Annotated[str | None, typer.Option(
    help="dask scheduler, tcp://host:port; none: a local cluster.")]
SeedOpt = Annotated[int | None, typer.Option(help="Root seed (default: study.seed).")]
MinTrialsOpt = Annotated[int | None, typer.Option(help="Trials first run per cell (4).")]
MinSuccessesOpt = Annotated[int | None, typer.Option(help="Successes wanted per cell (3).")]
MaxTrialsOpt = Annotated[int | None, typer.Option(help="Attempts at most per cell (10).")]
SetOpt = Annotated[list[str] | None, typer.Option("--set", help=SET_HELP)]
ForceOpt = Annotated[bool, typer.Option(
    help="Allow a run covering fewer scenarios, methods or starts (a sweep: grid points) than "
         "the one in --out (its trials.csv then describes only this run's set).")]
DryRunOpt = Annotated[bool, typer.Option(
    help="Print the resolved scenarios and the planned trials; run and write nothing.")]


@dataclass(frozen=True)
class _StudyArgs:
    """What ``compare`` and ``sweep`` read from their shared options, checked."""

    paths: list[Path]
    loaded: list
    study: object
    methods: list[str]
    names: dict[str, tuple[str | None, str]]  # domain field -> (path, flag or field) for errors
    run: dict[str, object]  # the run_study keywords the options give


def _study_args(scenarios, methods, starts, out, plumes, jobs, backend, scheduler, seed,
                min_trials, min_successes, max_trials, set_, force, dry_run) -> _StudyArgs:
    """Load and check the scenarios and the shared options (nothing written)."""
    from sourcetrack.campaign.forked import worker_start

    worker_start()  # SOURCETRACK_WORKERS checked whatever runs the trials
    if backend == "loky" and not dry_run and (jobs is None or jobs > 1):
        from joblib import cpu_count

        from sourcetrack.campaign.backends import start_local_workers

        # New interpreters (loky) import while this process loads the scenarios and plans:
        # by the first trial they are ready; forked workers start later, from what this
        # process has loaded. Bad input stops them again at once (in the except below).
        start_local_workers(cpu_count() if jobs is None else jobs, early=True)
    try:
        return _checked_study_args(scenarios, methods, starts, out, plumes, jobs, backend,
                                   scheduler, seed, min_trials, min_successes, max_trials,
                                   set_, force, dry_run)
    except BaseException:
        _stop_workers()
        raise


def _checked_study_args(scenarios, methods, starts, out, plumes, jobs, backend, scheduler, seed,
                        min_trials, min_successes, max_trials, set_, force,
                        dry_run) -> _StudyArgs:
    loaded = _load(scenarios, set_)
    _check_dirs(out=out, plumes=plumes)
    cores = os.cpu_count() or 1
    if jobs is not None and jobs > cores and backend == "loky":
        typer.echo(f"sourcetrack: warning: --jobs {jobs} is more than this machine's {cores} "
                   "cores; trials will compete for them", err=True)
    study = loaded[0].study
    _check_one_study(scenarios, loaded, study, scenarios[0])
    method_list = (
        [m.strip() for m in methods.split(",") if m.strip()]
        if methods is not None
        else list(study.methods)
    )
    first = str(scenarios[0])
    given = {"methods": methods, "starts": starts, "backend": backend, "scheduler": scheduler,
             "jobs": jobs, "seed": seed, "min_trials": min_trials,
             "min_successes": min_successes, "max_trials": max_trials}
    names = {k: (None, "--" + k.replace("_", "-")) if v is not None or k in _FLAG_ONLY
             else (first, f"study.{k}") for k, v in given.items()}
    names["start"] = (None, "--starts")
    names["replace"] = (str(out), "--force")
    run = dict(
        methods=method_list,
        starts=_int_list(starts, "--starts"),
        plumes_dir=plumes,
        jobs=jobs,
        backend=backend,
        scheduler=scheduler,
        seed=study.seed if seed is None else seed,
        min_trials=study.min_trials if min_trials is None else min_trials,
        min_successes=study.min_successes if min_successes is None else min_successes,
        max_trials=study.max_trials if max_trials is None else max_trials,
        progress=None,
        replace=force,
        dry_run=dry_run,
    )
    return _StudyArgs(list(scenarios), loaded, study, method_list, names, run)


def _check_one_study(paths, loaded, study, first) -> None:
    """The scenarios of one study: distinct names (they name the variants) and the study
    section of ``first`` (``study``) in every one (InputError naming the file and field)."""
    first_with_name: dict[str, Path] = {}
    for path, sc in zip(paths, loaded, strict=True):
        if sc.name in first_with_name:
            raise InputError(f"is {sc.name!r}, as in {first_with_name[sc.name]}: variant names "
                             "would clash", path=str(path), field="name")
        first_with_name[sc.name] = path
    for path, sc in zip(paths, loaded, strict=True):
        if sc.study != study:
            differing = [
                k for k in type(study).model_fields if getattr(sc.study, k) != getattr(study, k)
            ]
            raise InputError(
                f"differs from {first}'s; one study takes one study section",
                path=str(path),
                field=f"study.{differing[0]}",
            )


@app.command()
def compare(
    scenarios: ScenariosArg,
    methods: MethodsOpt = None,
    starts: StartsOpt = None,
    out: Annotated[Path, typer.Option(help="Study directory.")] = Path("results/study"),
    plumes: PlumesOpt = Path("results/plumes"),
    jobs: JobsOpt = None,
    backend: BackendOpt = "loky",
    scheduler: SchedulerOpt = None,
    seed: SeedOpt = None,
    min_trials: MinTrialsOpt = None,
    min_successes: MinSuccessesOpt = None,
    max_trials: MaxTrialsOpt = None,
    set_: SetOpt = None,
    force: ForceOpt = False,
    dry_run: DryRunOpt = False,
    alternative: Annotated[list[str] | None, typer.Option(
        metavar="LABEL:METHODS:FIELD=VALUE",
        help="Beside the study, run a named alternative of it into OUT-LABEL, the same as "
             "'compare ... --out OUT-LABEL [--methods METHODS] --set FIELD=VALUE' (METHODS '-': "
             "the same methods), on the same pool of workers: the studies run together, and "
             "the scenarios, plumes and compiled kernels the workers hold serve every study "
             "(repeatable).")] = None,
    alternative_scenarios: Annotated[list[str] | None, typer.Option(
        metavar="LABEL=FILE,FILE,...",
        help="The scenario files of alternative LABEL instead of the study's (the --alternative "
             "of that label, or else an alternative of these files alone: 'compare FILE ... "
             "--out OUT-LABEL' beside the study); their study sections must be the study's "
             "(repeatable).")] = None,
) -> None:
    """Run methods × variants with the paper's dynamic sampling rule, in parallel, resumably."""
    args = _study_args(scenarios, methods, starts, out, plumes, jobs, backend, scheduler, seed,
                       min_trials, min_successes, max_trials, set_, force, dry_run)
    files_of = _parse_alternative_scenarios(alternative_scenarios or [])
    alternatives = [_parse_alternative(a, out, scenarios, set_, files_of)
                    for a in alternative or []]
    labels = [a[0] for a in alternatives]
    alternatives += [_files_alternative(label, paths, out, set_)
                     for label, paths in files_of.items() if label not in labels]
    _check_alternatives(alternatives, args.loaded[0].study, scenarios[0])
    if dry_run or not alternatives:  # a dry run previews the study itself
        try:
            summary = _run_compare(args.loaded, out, args.run)
        except InputError as exc:
            raise renamed(exc, args.names) from None
        if dry_run:
            _print_preview(args.loaded, scenarios, summary)
            return
        summaries = [summary]
    else:
        try:
            summaries = _run_with_alternatives(args, out, alternatives)
        except InputError as exc:
            raise renamed(exc, args.names) from None
    from sourcetrack.interrupts import ignore_interrupts_from_now

    ignore_interrupts_from_now()  # all saved complete: a Ctrl-C has nothing to stop
    _stop_workers()
    status = 0
    for i, summary in enumerate(summaries):
        if i:
            _say(f"# alternative {alternatives[i - 1][0]}: {summary.out_dir}")
        status = max(status, _print_compare(summary))
    if status:
        raise typer.Exit(status)


def _run_with_alternatives(args, out: Path, alternatives) -> list:
    """The study and its alternatives as one run on one pool of workers (``run_studies``):
    each its own directory, exactly as separate runs leave them, but no study waits for the
    last trials of the one before, and a trial an alternative's setting does not reach runs
    once for both."""
    import shutil

    from sourcetrack.campaign.study import StudyDir, run_studies
    from sourcetrack.trial import SimulatedTrials

    plumes_dir = Path(args.run["plumes_dir"])
    dirs = [StudyDir(list(args.loaded), out, {s.name: plumes_dir for s in args.loaded})]
    dirs += [StudyDir(list(loaded), alt_out, {s.name: plumes_dir for s in loaded},
                      None if methods is None else tuple(methods))
             for _label, alt_out, loaded, methods, _paths in alternatives]
    run = {k: v for k, v in args.run.items() if k != "plumes_dir"}
    staging = out / ".staging"  # trial logs before they are placed in their studies
    summaries = run_studies(dirs, runner=SimulatedTrials(on_compile=note),
                            staging_dir=staging, **run)
    shutil.rmtree(staging, ignore_errors=True)
    return summaries


def _stop_workers() -> None:
    """Every study of the command is saved: stop its workers now rather than at exit, where
    loky joins them one by one (about 1 s)."""
    from sourcetrack.campaign.backends import stop_local_workers

    stop_local_workers()


def _parse_alternative(text: str, out: Path, paths: list[Path], set_: list[str] | None,
                       files_of: dict[str, list[Path]] | None = None):
    """``LABEL:METHODS:FIELD=VALUE`` → (label, OUT-LABEL, its scenarios, methods or None,
    their files); checked (scenarios and override included) before any study runs. Its
    scenario files are ``files_of[label]`` when given (--alternative-scenarios)."""
    parts = text.split(":", 2)
    if len(parts) != 3 or not parts[0] or "=" not in parts[2]:
        raise InputError(f"expected LABEL:METHODS:FIELD=VALUE, got {text!r}",
                         field="--alternative")
    label, methods, field = parts
    _check_label(label, "--alternative")
    method_list = None if methods == "-" else [m.strip() for m in methods.split(",") if m.strip()]
    if method_list is not None and not method_list:
        raise InputError(f"no methods in {text!r} ('-': the study's)", field="--alternative")
    alt_out = out.parent / f"{out.name}-{label}"
    _check_dirs(out=alt_out)
    paths = (files_of or {}).get(label, paths)
    return label, alt_out, _load(paths, [*(set_ or []), field]), method_list, paths


def _check_label(label: str, flag: str) -> None:
    if not all(ch.isalnum() or ch in "-_." for ch in label) or label.startswith("."):
        raise InputError(f"label {label!r} must be letters, digits, '-', '_' or '.' (it names "
                         "a directory)", field=flag)


def _parse_alternative_scenarios(texts: list[str]) -> dict[str, list[Path]]:
    """``LABEL=FILE,FILE,...`` → {label: files}, in order; each label once."""
    out: dict[str, list[Path]] = {}
    flag = "--alternative-scenarios"
    for text in texts:
        label, sep, files = text.partition("=")
        paths = [Path(f.strip()) for f in files.split(",") if f.strip()]
        if not sep or not label or not paths:
            raise InputError(f"expected LABEL=FILE,FILE,..., got {text!r}", field=flag)
        _check_label(label, flag)
        if label in out:
            raise InputError(f"label {label!r} given twice", field=flag)
        out[label] = paths
    return out


def _files_alternative(label: str, paths: list[Path], out: Path, set_: list[str] | None):
    """An alternative of other scenario files alone (the study's options and --set)."""
    alt_out = out.parent / f"{out.name}-{label}"
    _check_dirs(out=alt_out)
    return label, alt_out, _load(paths, set_), None, paths


def _check_alternatives(alternatives, study, first) -> None:
    """Labels used once; each alternative's scenarios one study with the study's section."""
    seen: set[str] = set()
    for label, _out, loaded, _methods, paths in alternatives:
        if label in seen:
            raise InputError(f"label {label!r} given twice", field="--alternative")
        seen.add(label)
        _check_one_study(paths, loaded, study, first)


@app.command()
def sweep(
    scenarios: ScenariosArg,
    grid: Annotated[list[str], typer.Option(
        metavar="FIELD=V1,V2,...",
        help="A scenario field and its values (repeatable; values read like --set values), "
             "e.g. sonde.interval=0.5,1,2. The sweep runs the product of every --grid.")],
    methods: MethodsOpt = None,
    starts: StartsOpt = None,
    out: Annotated[Path, typer.Option(
        help="Sweep directory: sweep.json and one study directory per point.")] = Path(
        "results/sweep"),
    plumes: PlumesOpt = Path("results/plumes"),
    jobs: JobsOpt = None,
    backend: BackendOpt = "loky",
    scheduler: SchedulerOpt = None,
    seed: SeedOpt = None,
    min_trials: MinTrialsOpt = None,
    min_successes: MinSuccessesOpt = None,
    max_trials: MaxTrialsOpt = None,
    set_: SetOpt = None,
    force: ForceOpt = False,
    dry_run: DryRunOpt = False,
) -> None:
    """Run the study at every point of a grid of settings, one study directory per point, on
    one pool of workers, resumably; the same seeds at every point (paired)."""
    from sourcetrack.campaign.sweep import grid_points, parse_grid, run_sweep
    from sourcetrack.config import parse_overrides
    from sourcetrack.trial import SimulatedTrials

    args = _study_args(scenarios, methods, starts, out, plumes, jobs, backend, scheduler, seed,
                       min_trials, min_successes, max_trials, set_, force, dry_run)
    axes = parse_grid(grid, parse_overrides(set_ or []))
    points = grid_points(axes, args.loaded, [str(p) for p in scenarios])
    try:
        summary = run_sweep(args.loaded, axes, points, out_dir=out,
                            runner=SimulatedTrials(on_compile=note),
                            scenario_paths=[str(p) for p in scenarios], overrides=set_ or [],
                            **args.run)
    except InputError as exc:
        raise renamed(exc, args.names) from None
    if dry_run:
        _print_preview(args.loaded, scenarios, None)
        for point, preview in summary.points:
            _say(f"# point {point.name}")
            _print_planned(preview)
        total = sum(p.first_round for _, p in summary.points)
        at_most = sum(p.at_most for _, p in summary.points)
        _say(f"{len(summary.points)} points: {total} trials now, at most {at_most} in all; "
             "nothing was run or written (--dry-run)")
        return
    from sourcetrack.interrupts import ignore_interrupts_from_now

    ignore_interrupts_from_now()  # saved complete: a Ctrl-C from here has nothing to stop
    _stop_workers()
    executed = reused = rows = 0
    for point, s in summary.points:
        typer.echo(f"# {point.name}: {out / point.name}")
        _print_cells(s)
        executed, reused, rows = executed + s.executed, reused + s.reused, rows + s.rows
    errors = [m for _, s in summary.points for m in s.error_messages]
    typer.echo(f"{len(summary.points)} points, {rows} trial rows ({executed} stored now, "
               f"{reused} reused), {summary.wall_s:.1f} s; sweep: {summary.sweep_json}")
    for msg in errors[:10]:
        typer.echo(f"error: {msg}", err=True)
    if summary.exit_code:
        raise typer.Exit(summary.exit_code)


def _print_preview(loaded, paths, preview) -> None:
    import yaml

    for path, sc in zip(paths, loaded, strict=True):
        _say(f"# {path}: resolved")
        _say(yaml.safe_dump(sc.resolved(), sort_keys=False, width=100).rstrip())
    if preview is None:
        return
    _print_planned(preview)
    _say(f"{preview.first_round} trials now, at most {preview.at_most} in all; nothing was run "
         "or written (--dry-run)")


def _print_planned(preview) -> None:
    _say("# planned trials (stored: reused; now: started at once; at most: new trials the "
         "sampling rule could still need)")
    for c in preview.cells:
        _say(f"{c.variant:14s} {c.method:12s} stored {c.stored:3d}  now {c.first_round:3d}  "
             f"at most {c.at_most:3d}")


#: compare options that have no scenario field behind them
_FLAG_ONLY = frozenset({"backend", "scheduler", "jobs", "starts"})


def _run_compare(loaded, out, run):
    from sourcetrack.campaign import run_study
    from sourcetrack.trial import SimulatedTrials

    return run_study(loaded, runner=SimulatedTrials(on_compile=note), out_dir=out, **run)


def _print_cells(summary) -> None:
    from sourcetrack.campaign.progress import plural

    for cell in summary.cells:
        typer.echo(
            f"{cell.variant:>6} {cell.method:<9} {cell.successes}/{cell.ok} successes, "
            f"{cell.localised} localised, "
            f"{plural(cell.false_convergences, 'false convergence')}"
            + (f", {cell.errors} errored" if cell.errors else "")
        )


def _print_compare(summary) -> int:
    """Print the summary; return the exit code it calls for."""
    from sourcetrack.campaign.progress import plural

    _print_cells(summary)
    typer.echo(
        f"{plural(summary.rows, 'trial')} ({summary.executed} run now, {summary.reused} reused), "
        f"{plural(summary.successes, 'success', 'successes')}, "
        f"{plural(summary.errors, 'error')}, {summary.wall_s:.1f} s; "
        f"results: {summary.trials_csv}"
    )
    for msg in summary.error_messages[:10]:
        typer.echo(f"error: {msg}", err=True)
    return summary.exit_code


@app.command()
def report(
    results: Annotated[Path, typer.Argument(
        help="A study directory, a trials.csv or a sweep directory (with sweep.json).")],
    out: Annotated[Path | None, typer.Option(help="Output directory (default RESULTS/report).")] = (
        None
    ),
    reference: Annotated[str | None, typer.Option(
        help="Reference method of the pairwise ANOVAs (default: proposed, else the study's "
             "first method).")] = None,
    alternative: Annotated[
        list[str] | None,
        typer.Option(
            metavar="LABEL=DIR",
            help="A named alternative study (a study directory or trials.csv) to compare with "
            "RESULTS in a Sensitivity section (repeatable), e.g. 'every update=results/study-eu'.",
        ),
    ] = None,
    strip_frames: Annotated[int, typer.Option(
        help="Frames in each example trial's thumbnail strip (0: no strips).")] = 6,
    screenshot: Annotated[bool, typer.Option(
        help="Open report.html in headless Chromium: check that every image loaded, no "
             "console error and the tables are there; keep screenshot.png beside it.")] = False,
    jobs: Annotated[int, typer.Option(
        help="Worker processes rendering the figures and strips while the statistics are "
             "computed (1: all in this process). The files are the same.")] = 1,
) -> None:
    """Success table, two-way ANOVA with partial eta squared, Levene, figures, report.md/html."""
    from sourcetrack.report.options import check_jobs, parse_alternative

    alternatives = [parse_alternative(a) for a in alternative or []]  # fail fast, before imports
    check_jobs(jobs)
    if not 0 <= strip_frames <= 20:
        raise InputError("must be in [0, 20]", field="--strip-frames")
    _check_dirs(out=out)
    if screenshot:  # refused before the report is built, not after
        from sourcetrack.report.browser import find_browser

        if find_browser() is None:
            raise InputError("no Chromium found (on Debian: apt-get install chromium; or set "
                             "SOURCETRACK_CHROMIUM to the browser)", field="--screenshot")
    from sourcetrack.sweep_manifest import FILE_NAME as SWEEP_FILE

    if (results / SWEEP_FILE).is_file():
        out_dir = _report_sweep(results, out, reference, alternatives, jobs)
        if screenshot:
            _browser_check(out_dir)
        return
    from sourcetrack.report import build_report

    strips = None
    if strip_frames:
        from sourcetrack.animation import StudyStrips

        strips = StudyStrips(strip_frames)
    try:
        out_dir = build_report(results, out, reference, alternatives or None,
                               trial_strip=strips, jobs=jobs)
    finally:
        if strips is not None:
            strips.close()
    status = _study_status(results)
    if status not in (None, "complete"):
        typer.echo(f"sourcetrack: warning: the study's status is {status!r}, not 'complete': "
                   "its trials may be incomplete (rerun the same compare to finish it)", err=True)
    typer.echo(f"report: {out_dir / 'report.html'} (and report.md, tables, figures in {out_dir})")
    if screenshot:
        _browser_check(out_dir)


def _browser_check(out_dir: Path) -> None:
    """report --screenshot: what headless Chromium saw; exit 1 when it saw a problem."""
    from sourcetrack.report.browser import check_page

    try:
        check = check_page(out_dir / "report.html", out_dir / "screenshot.png")
    except (RuntimeError, TimeoutError) as exc:
        typer.echo(f"sourcetrack: error: {' '.join(str(exc).split())}", err=True)
        raise typer.Exit(1) from None
    for text in check.notes:
        note(text)
    loaded = len(check.images) - len(check.broken_images)
    typer.echo(f"browser: {loaded}/{len(check.images)} images loaded, {len(check.tables)} "
               f"tables, {len(check.console_errors)} console errors; screenshot: "
               f"{check.screenshot}")
    if not check.ok:
        for text in check.problems()[:10]:
            typer.echo(f"sourcetrack: error: report.html: {text}", err=True)
        raise typer.Exit(1)


def _report_sweep(results: Path, out: Path | None, reference, alternatives,
                  jobs: int = 1) -> Path:
    """``report`` on a sweep directory: the sweep's own report (docs/sweeps.md)."""
    if alternatives:
        raise InputError("a sweep's report has no alternatives (report a point's directory "
                         "to compare it with others)", field="--alternative")
    if reference is not None:
        raise InputError("a sweep's report compares values, not methods (report a point's "
                         "directory for the pairwise method comparisons)", field="--reference")
    from sourcetrack.report.sweep import build_sweep_report
    from sourcetrack.sweep_manifest import FILE_NAME, read_sweep_manifest

    out_dir = build_sweep_report(results, out, jobs=jobs)
    status = read_sweep_manifest(results / FILE_NAME).status
    if status != "complete":
        typer.echo(f"sourcetrack: warning: the sweep's status is {status!r}, not 'complete': "
                   "rerun the same sweep to finish it", err=True)
    typer.echo(f"report: {out_dir / 'report.html'} (and report.md, tables, figures in {out_dir})")
    return out_dir


@app.command()
def methods(
    as_json: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False,
) -> None:
    """List the search methods and their scenario parameters (tracker.<method>.<param>)."""
    from sourcetrack.config import TrackerSettings
    from sourcetrack.trackers.base import available_methods, tracker_class

    listing = {}
    for name in available_methods():
        cls = tracker_class(name)
        model = getattr(cls, "Params", None)
        doc = (cls.__doc__ or "").strip().splitlines()
        params = {} if model is None else {
            k: {"default": f.default, "description": f.description or ""}
            for k, f in model.model_fields.items()}
        listing[name] = {"label": cls.label, "summary": doc[0] if doc else "", "parameters": params}
    common = {k: {"default": f.default, "description": f.description or ""}
              for k, f in TrackerSettings.model_fields.items()}
    if as_json:
        typer.echo(json.dumps({"methods": listing, "common": common}, indent=1, default=str))
        return
    for name, info in listing.items():
        typer.echo(f"{name} ({info['label']}): {info['summary']}")
        for k, p in info["parameters"].items():
            typer.echo(f"    tracker.{name}.{k} = {p['default']!r:<10} {p['description']}")
        if not info["parameters"]:
            typer.echo("    (no parameters)")
    typer.echo("common to every method:")
    for k, p in common.items():
        typer.echo(f"    tracker.{k} = {p['default']!r:<10} {p['description']}")


def _usage_error_types() -> tuple[type[BaseException], ...]:
    """Click's usage-error base class, from click and from the copy typer may vendor."""
    types: list[type[BaseException]] = []
    try:
        import click

        types.append(click.ClickException)
    except ImportError:  # pragma: no cover - typer always brings one of the two
        pass
    try:
        from typer._click.exceptions import ClickException as VendoredClickException

        types.append(VendoredClickException)
    except ImportError:
        pass
    return tuple(types)


def note(text: str) -> None:
    """A one-line status message on stderr ("sourcetrack: ...")."""
    typer.echo(f"sourcetrack: {text}", err=True)


def _say(text: str) -> None:
    """Print a line; if the reader has gone (``| head -1``), say nothing more but finish the
    work (the log and figures are still written)."""
    try:
        typer.echo(text)
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # later writes, and the exit flush, go nowhere


def _study_status(results: Path) -> str | None:
    from sourcetrack.manifest import FILE_NAME, read_manifest

    study_json = (results if results.is_dir() else results.parent) / FILE_NAME
    if not study_json.is_file():
        return None
    try:
        return read_manifest(study_json).status
    except InputError:
        return None  # the report itself says what is wrong with it


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    text = " ".join(str(message).split())
    print(f"sourcetrack: warning: {text}", file=sys.stderr)


def main() -> None:
    """Console entry point: user errors become one line and exit code 2, never a traceback."""
    import atexit
    import gc
    import warnings

    # The last exit handler (they run last-registered first): the heap is about to be freed
    # anyway, so the interpreter's final collections need not walk it (≈ 0.3 s of a study's
    # exit, most of it in the cycle collector, over a thousand modules' objects). Every exit
    # handler has run by then and every output is closed (written whole, then renamed); only
    # garbage in reference cycles is left to the operating system, uncollected.
    atexit.register(gc.freeze)

    warnings.showwarning = _one_line_warning  # our warnings (and libraries') as one line each
    from sourcetrack.interrupts import remember_interrupts

    remember_interrupts()  # a Ctrl-C that Python swallows still stops a study
    usage_errors = _usage_error_types()
    try:
        # Without standalone mode click *returns* the code of an Exit raised in a command (and
        # typer turns Ctrl-C into Exit(130)): it must reach the shell.
        code = app(standalone_mode=False)
        if isinstance(code, int) and code:
            if code == 130:
                typer.echo("sourcetrack: interrupted", err=True)
            sys.exit(code)
    except InputError as exc:
        typer.echo(f"sourcetrack: error: {exc}", err=True)
        sys.exit(2)
    except WorkError as exc:
        typer.echo(f"sourcetrack: error: {exc}", err=True)
        sys.exit(1)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        typer.echo("sourcetrack: aborted", err=True)
        sys.exit(130)
    except KeyboardInterrupt:
        typer.echo("sourcetrack: interrupted", err=True)
        sys.exit(130)
    except usage_errors as exc:
        if type(exc).__name__ == "NoArgsIsHelpError":  # help was requested by giving nothing
            typer.echo(exc.format_message(), err=True)  # type: ignore[attr-defined]
            sys.exit(0)
        message = " ".join(exc.format_message().split())  # type: ignore[attr-defined]
        typer.echo(f"sourcetrack: error: {message} (see --help)", err=True)
        sys.exit(getattr(exc, "exit_code", 2) or 2)
    except OSError as exc:  # e.g. an output path that is a file, a full disk, no permission
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        typer.echo(f"sourcetrack: error: {where}{exc.strerror or exc}", err=True)
        sys.exit(
            2
            if isinstance(
                exc,
                (
                    FileExistsError,
                    NotADirectoryError,
                    IsADirectoryError,
                    PermissionError,
                    FileNotFoundError,
                ),
            )
            else 1
        )


if __name__ == "__main__":
    main()
