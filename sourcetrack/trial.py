"""One search, end to end: a simulated boat with a sonde, driven by one tracker.

A trial is a pure function of (resolved scenario, start, method, seed) and the plume those
determine. The simulator side (plume, vehicle, sonde) and the tracker side meet only here, and
only through what a real boat would exchange: position, concentration, waypoint. The true
source is used for one thing: scoring the final estimate.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

from sourcetrack.atomic import write_text_atomic
from sourcetrack.config import Scenario
from sourcetrack.grid import Grid
from sourcetrack.hashing import content_hash
from sourcetrack.interrupts import held_interrupts
from sourcetrack.outcome import TrialResult
from sourcetrack.session import MaxTime
from sourcetrack.session.factory import build_session
from sourcetrack.sim.backends import backend_for, realise_for_trial
from sourcetrack.sim.env import SurveyEnv
from sourcetrack.sim.plume import PlumeField
from sourcetrack.sim.store import ensure_plume, load_plume, plume_key
from sourcetrack.sim.store import reusable as store_reusable
from sourcetrack.trackers import TrackerContext, make_tracker
from sourcetrack.triallog import TrialLogRecorder


def run_trial(
    scenario: Scenario,
    start: int,
    method: str,
    seed: int,
    plume: PlumeField | None,
    log_path: Path | None = None,
    belief_every: int = 0,
) -> TrialResult:
    """Run one search from start ``start`` (1-based) with ``method``; optionally write its log.

    ``belief_every`` = N > 0 keeps the belief after every N-th update in the log (the frames of
    an animation); it only reads the session, so the trial is the same with or without it.

    ``plume`` is the cached field of a precomputed backend; a stochastic backend's field is
    realised here from ``seed`` (pass None). The environment (plume, boat, sonde) and the
    session (tracker, guidance, stop rules) meet only here, through observations and
    waypoints; the true source is used only to score.
    """
    start_xy = scenario.start(start)
    step_s = scenario.update_interval_s
    backend = backend_for(scenario)
    if backend.stochastic:  # realised from the trial's seed: the same for every method
        plume = realise_for_trial(scenario, seed)
    elif plume is None:
        raise ValueError("a precomputed plume backend needs its field (sim.store.load_plume)")
    env = SurveyEnv(scenario, plume, step_s)
    session = build_session(scenario, start_xy, method)
    session.report_estimate = log_path is not None
    recorder = None
    grid = Grid.for_workspace(scenario.workspace.size, scenario.workspace.cell)
    if log_path is not None:
        recorder = TrialLogRecorder(MaxTime(scenario.tracker.max_time, step_s).max_updates,
                                    behaviours=session.behaviours is not None,
                                    belief_every=belief_every, belief_cells=grid.nx * grid.ny)

    wall0 = time.perf_counter()
    obs = env.reset(seed, start_xy)
    session.start(start_xy)
    path_m, last_xy = 0.0, obs.position_xy
    while True:
        path_m += math.hypot(obs.position_xy[0] - last_xy[0], obs.position_xy[1] - last_xy[1])
        last_xy = obs.position_xy
        decision = session.observe(obs)
        if recorder is not None:
            recorder.record(obs, session.is_hit(obs.concentration), session.waypoint,
                            session.estimate_after_update, decision.sci, session.belief,
                            session.behaviour)
        if decision.stop is not None:
            break
        obs = env.step(decision.waypoint)
    wall_s = time.perf_counter() - wall0

    success = decision.stop.success
    est = session.estimate()
    src = scenario.source.position
    error_m = float(math.hypot(est[0] - src[0], est[1] - src[1]))
    result = TrialResult(
        variant=f"{scenario.name}-{start}",
        scenario=scenario.name,
        start=start,
        method=method,
        seed=int(seed),
        success=success,
        localised=success and error_m <= scenario.scoring.localised_radius,
        hits=session.hits,
        error_m=error_m,
        runtime_s=float(obs.t_s) if success else float(scenario.tracker.max_time),
        estimate=(float(est[0]), float(est[1])),
        sci_m=float(decision.sci.width_m),
        updates=session.updates,
        wall_s=float(wall_s),
        path_m=float(path_m),
        first_hit_s=session.first_hit_s,
    )
    if recorder is not None and log_path is not None:
        recorder.snapshot(obs.t_s, session.belief)
        launch = env.launch
        recorder.write(
            Path(log_path),
            grid=grid, config=scenario.resolved(), result=result.to_dict(),
            arming_s=launch.arming_s,
            plume_t0_s=launch.plume_t0_s, plume_key=str(getattr(plume, "attrs", {}).get("key", "")),
        )
    return result


COMPILING_NOTE = "compiling kernels (first run only; cached from then on)"


def _compiled_markers(names: list[str]) -> list[Path]:
    """Markers of compiled sets of kernels (a method's, or "solver"), one per source version:
    beside numba's own cache when NUMBA_CACHE_DIR sets it, else in the user's cache."""
    import os

    import numba

    import sourcetrack

    root = Path(os.environ.get("NUMBA_CACHE_DIR") or Path.home() / ".cache" / "sourcetrack")
    package = Path(sourcetrack.__file__).parent
    stamp = []
    for p in sorted(package.rglob("*.py")):
        st = p.stat()
        stamp.append((str(p.relative_to(package)), st.st_mtime_ns, st.st_size))
    version = content_hash([numba.__version__, stamp])
    return [root / "compiled" / f"{version}-{n}" for n in names]


def _numba_indexes() -> list[Path]:
    """numba's cache indexes (``*.nbi``) of this package's kernels, where numba keeps them
    (``kernel_cache.cache_files``)."""
    from sourcetrack.kernel_cache import cache_files

    return cache_files(suffixes=(".nbi",))


def kernels_compiled(names: list[str]) -> bool:
    """Whether the kernels of ``names`` (methods, or "solver") were compiled for this source
    version and numba's cache still holds them: False on a first run, after an upgrade, and
    once an index the marker lists is gone (a deleted ``__pycache__``: the workers would
    each compile them again, unannounced, inside their first trials)."""
    try:
        for marker in _compiled_markers(names):
            listed = marker.read_text(encoding="utf-8").splitlines()
            if not all(Path(p).exists() for p in listed):
                return False
        return True
    except FileNotFoundError:
        return False
    except (OSError, UnicodeDecodeError):
        return True  # nothing to say then


def mark_compiled(names: list[str]) -> None:
    """Mark ``names`` compiled, listing numba's cache indexes as they are now."""
    try:
        listing = "".join(f"{p}\n" for p in _numba_indexes())
        for marker in _compiled_markers(names):
            write_text_atomic(marker, listing, durable=False)
    except OSError:
        pass  # only a message depends on it


def warm_up(methods: list[str]) -> None:
    """Compile each method's numba kernels once, here, before worker processes start.

    Workers then load them from numba's on-disk cache instead of each compiling (which takes
    seconds and enough memory for loky to recycle the worker as a suspected leak).
    """
    grid = Grid(24, 12, 5.0)
    with held_interrupts() as interrupts:  # numba swallows a Ctrl-C raised while it compiles
        for method in methods:
            _warm_up_one(method, grid)
            interrupts.check()


def _warm_up_one(method: str, grid: Grid) -> None:
    context = TrackerContext(grid=grid, flow_velocity=(1.0, 1.0), start_xy=(0.0, 0.0),
                             threshold=0.1, sonde_interval_s=1.0, plume_diffusivity_m2_s=0.5)
    try:
        tracker = make_tracker(method, context)
        tracker.reset((0.0, 0.0))
        for xy, c in (((0.0, 0.0), 1.0), ((5.0, 5.0), 0.0), ((55.0, 25.0), 0.0)):
            tracker.update(xy, c)
            tracker.next_waypoint()
            tracker.sci()
            tracker.estimate()
            if hasattr(tracker, "sci_and_estimate"):  # what a logged trial calls
                tracker.sci_and_estimate()
    except Exception:  # noqa: BLE001 - only a speed-up: the trials report the error
        return


class StorePlumes:
    """The simulator's fields for a campaign: ``sourcetrack.sim.store`` (computed once, cached
    as HDF5, content-keyed); a stochastic backend has nothing to prepare."""

    def key(self, scenario: Scenario) -> str:
        return plume_key(scenario)

    def ensure(self, scenario: Scenario, plumes_dir: Path) -> Path | None:
        if backend_for(scenario).stochastic:
            return None  # realised per trial, from the trial's seed, in run_trial
        return Path(ensure_plume(scenario, plumes_dir))

    def reusable(self, scenario: Scenario, plumes_dir: Path) -> bool:
        return backend_for(scenario).stochastic or store_reusable(scenario, plumes_dir)

    def load(self, path: Path) -> PlumeField:
        return load_plume(Path(path))


class SimulatedTrials:
    """The campaign's runner for simulated searches: ``run_trial`` on cached plumes, with the
    numba kernels compiled once in the parent (``warm_up``) before workers start."""

    #: enters every trial key (the same name the trial function always had)
    name = "sourcetrack.trial.run_trial"

    def __init__(self, on_compile: Callable[[str], None] | None = None) -> None:
        """``on_compile``: told once, before a first run compiles the kernels (which takes
        seconds with no other sign of life)."""
        self.plumes = StorePlumes()
        self.on_compile = on_compile

    def __getstate__(self) -> dict:
        # ``on_compile`` serves ``prepare``, in the parent: sent to every worker with each
        # trial, it made each import the module that defined it (the CLI: typer, click).
        return {**self.__dict__, "on_compile": None}

    def run(self, scenario: Scenario, start: int, method: str, seed: int,
            plume: PlumeField | None, log_path: Path | None = None) -> TrialResult:
        return run_trial(scenario, start, method, seed, plume, log_path=log_path)

    def prepare(self, methods: list[str]) -> None:
        """Compile the methods' kernels here unless this source version already did: then
        the workers load them from numba's cache, and the parent skips the warm-up trial
        runs (about 0.4 s per study process)."""
        if kernels_compiled(methods):
            return
        if self.on_compile is not None:
            self.on_compile(COMPILING_NOTE)
        warm_up(methods)
        mark_compiled(methods)
