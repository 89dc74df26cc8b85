"""One search, end to end: a simulated boat with a sonde, driven by one tracker.

A trial is a pure function of (resolved scenario, start, method, seed) and the plume those
determine. The simulator side (plume, vehicle, sonde) and the tracker side meet only here, and
only through what a real boat would exchange: position, concentration, waypoint. The true
source is used for one thing: scoring the final estimate.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from sourcetrack import __version__
from sourcetrack.atomic import atomic_path
from sourcetrack.config import Scenario
from sourcetrack.grid import Grid
from sourcetrack.sim.plume import PlumeField
from sourcetrack.sim.sonde import Sonde
from sourcetrack.sim.vehicle import Vehicle
from sourcetrack.trackers import TrackerContext, make_tracker

#: Times (s since tracking start) at which the trial log keeps a belief snapshot.
SNAPSHOT_TIMES_S = (0.0, 30.0, 60.0, 120.0, 240.0, 480.0)


@dataclass(frozen=True)
class TrialResult:
    variant: str
    scenario: str
    start: int
    method: str
    seed: int
    success: bool  # the paper's rule: the SCI closed (<= tau) within max_time
    localised: bool  # success and error_m <= scoring.localised_radius
    hits: int  # probes at or above the sonde threshold
    error_m: float
    runtime_s: float
    estimate: tuple[float, float]
    sci_m: float
    updates: int
    wall_s: float

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["estimate"] = [float(self.estimate[0]), float(self.estimate[1])]
        return d


def tracker_context(scenario: Scenario, start_xy: tuple[float, float]) -> TrackerContext:
    """The public information a tracker is built from (never the true source)."""
    t = scenario.tracker
    return TrackerContext(
        grid=Grid.for_workspace(scenario.workspace.size, scenario.workspace.cell),
        flow_velocity=tuple(scenario.flow.velocity),
        start_xy=(float(start_xy[0]), float(start_xy[1])),
        threshold=scenario.sonde.threshold,
        sonde_interval_s=scenario.sonde.interval,
        candidate_window=t.candidate_window,
        sci_mass=t.sci_mass,
        sci_threshold_m=t.sci_threshold,
    )


def method_params(scenario: Scenario, method: str) -> Any:
    """The scenario's ``tracker.<method>`` sub-section with nulls resolved, or None."""
    return _resolve_params(getattr(scenario.tracker, method, None), scenario.plume.diffusivity)


def _resolve_params(params: Any, plume_diffusivity_m2_s: float) -> Any:
    """Infotaxis needs a diffusivity for its plume model; unless the scenario gives one, it
    takes the plume's (a survey team's estimate of the site's eddy diffusivity)."""
    if params is not None and getattr(params, "diffusivity", 0.0) is None:
        params = params.model_copy(update={"diffusivity": plume_diffusivity_m2_s})
    return params


class _Log:
    """Preallocated per-update time series for the trial log."""

    FIELDS = (
        "t",
        "probe_t",
        "x",
        "y",
        "concentration",
        "hit",
        "waypoint_x",
        "waypoint_y",
        "estimate_x",
        "estimate_y",
        "sci_x_lo",
        "sci_x_hi",
        "sci_y_lo",
        "sci_y_hi",
        "sci_width_x",
        "sci_width_y",
    )

    def __init__(self, n: int) -> None:
        self.data = {k: np.full(n, np.nan) for k in self.FIELDS}
        self.n = 0
        self.snapshots: list[np.ndarray] = []
        self.snapshot_t: list[float] = []

    def row(self, **values: float) -> None:
        i = self.n
        for k, v in values.items():
            self.data[k][i] = v
        self.n += 1

    def snapshot(self, t: float, belief: np.ndarray) -> None:
        self.snapshots.append(np.array(belief, dtype=np.float32))
        self.snapshot_t.append(t)


def run_trial(
    scenario: Scenario,
    start: int,
    method: str,
    seed: int,
    plume: PlumeField,
    log_path: Path | None = None,
) -> TrialResult:
    """Run one search from start ``start`` (1-based) with ``method``; optionally write its log.

    Probes are taken every ``sonde.interval``. With ``tracker.update_mode: fixed_interval`` the
    tracker folds in each probe as it arrives; with ``newest_probe`` it updates every
    ``tracker.compute_time`` on the newest probe, repeating it when none arrived since (the
    authors' loop ran as fast as compute allowed on the latest message; docs/fidelity.md).
    """
    start_xy = scenario.start(start)
    ss = np.random.SeedSequence(seed)
    vehicle_rng, sonde_rng = (np.random.default_rng(s) for s in ss.spawn(2))

    veh_cfg = scenario.vehicle
    vehicle = Vehicle(veh_cfg, scenario.flow.velocity, scenario.workspace.half, vehicle_rng)
    vehicle.place(*start_xy)
    sonde = Sonde(scenario.sonde, plume, sonde_rng)

    # The plume clock starts with the simulator; the boat is launched at launch_plume_age and
    # drifts with the waves while the firmware arms (5-10 s); then tracking starts.
    lo, hi = veh_cfg.arming_delay
    arming_s = float(vehicle_rng.uniform(lo, hi)) if hi > lo else lo
    vehicle.drift(arming_s, veh_cfg.arming_drift_fraction)
    plume_t0 = veh_cfg.launch_plume_age + arming_s

    # The authors initialise the last hit from the configured start, not from where the boat
    # is after the arming drift (source_loc.cpp constructor; docs/fidelity.md).
    context = tracker_context(scenario, start_xy)
    tracker = make_tracker(method, context, method_params(scenario, method))
    tracker.reset(start_xy)

    cfg = scenario.tracker
    probe_dt = scenario.sonde.interval
    update_dt = probe_dt if cfg.update_mode == "fixed_interval" else cfg.compute_time
    max_time = cfg.max_time
    tau = cfg.sci_threshold
    guidance = scenario.guidance
    radius = guidance.acceptance_radius
    max_updates = int(math.floor(max_time / update_dt + 1e-9)) + 1
    log = _Log(max_updates) if log_path is not None else None
    snap_iter = iter(SNAPSHOT_TIMES_S)
    next_snap = next(snap_iter, None)

    waypoint: tuple[float, float] | None = None
    waypoint_set_s = 0.0
    success = False
    updates = hits = probes = 0
    vehicle_t = 0.0  # s since tracking start, where the vehicle model is
    probe_t = 0.0
    x = y = c = 0.0
    elapsed = 0.0
    wall0 = time.perf_counter()
    while True:
        elapsed = updates * update_dt
        # Every probe due by now, each at the boat's position at its own time.
        while probes * probe_dt <= elapsed + 1e-9:
            t_probe = probes * probe_dt
            if t_probe > vehicle_t:
                vehicle.advance(waypoint, t_probe - vehicle_t, radius)
                vehicle_t = t_probe
            x, y = vehicle.position
            c = sonde.read(plume_t0 + t_probe, x, y)
            hits += sonde.is_hit(c)
            probe_t = t_probe
            probes += 1
        if elapsed > vehicle_t:
            vehicle.advance(waypoint, elapsed - vehicle_t, radius)
            vehicle_t = elapsed
        tracker.update((x, y), c)
        updates += 1
        sci = tracker.sci()
        if sci.width_m <= tau and hits >= cfg.min_hits:
            success = True
        elif updates >= max_updates:
            pass
        elif (
            waypoint is None
            or guidance.policy == "every_update"
            or vehicle.arrived
            or elapsed - waypoint_set_s >= guidance.timeout
        ):
            waypoint = tracker.next_waypoint()
            waypoint_set_s = elapsed
            vehicle.arrived = False
        if log is not None:
            ex, ey = tracker.estimate()
            log.row(
                t=elapsed,
                probe_t=probe_t,
                x=x,
                y=y,
                concentration=c,
                hit=float(sonde.is_hit(c)),
                waypoint_x=waypoint[0] if waypoint else np.nan,
                waypoint_y=waypoint[1] if waypoint else np.nan,
                estimate_x=ex,
                estimate_y=ey,
                sci_x_lo=sci.x_lo,
                sci_x_hi=sci.x_hi,
                sci_y_lo=sci.y_lo,
                sci_y_hi=sci.y_hi,
                sci_width_x=sci.width_x_m,
                sci_width_y=sci.width_y_m,
            )
            if next_snap is not None and elapsed >= next_snap:
                log.snapshot(elapsed, tracker.belief)
                next_snap = next(snap_iter, None)
        if success or updates >= max_updates:
            break
    wall_s = time.perf_counter() - wall0

    est = tracker.estimate()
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
        hits=int(hits),
        error_m=error_m,
        runtime_s=float(elapsed) if success else float(max_time),
        estimate=(float(est[0]), float(est[1])),
        sci_m=float(sci.width_m),
        updates=updates,
        wall_s=float(wall_s),
    )
    if log is not None and log_path is not None:
        log.snapshot(elapsed, tracker.belief)
        write_trial_log(Path(log_path), log, scenario, result, arming_s, plume_t0, plume)
    return result


def warm_up(methods: list[str]) -> None:
    """Compile each method's numba kernels once, here, before worker processes start.

    Workers then load them from numba's on-disk cache instead of each compiling (which takes
    seconds and enough memory for loky to recycle the worker as a suspected leak).
    """
    from sourcetrack.config import Tracker as TrackerConfig

    grid = Grid(24, 12, 5.0)
    defaults = TrackerConfig()
    for method in methods:
        context = TrackerContext(grid=grid, flow_velocity=(1.0, 1.0), start_xy=(0.0, 0.0),
                                 threshold=0.1, sonde_interval_s=1.0)
        params = _resolve_params(getattr(defaults, method, None), 0.5)
        tracker = make_tracker(method, context, params)
        tracker.reset((0.0, 0.0))
        for xy, c in (((0.0, 0.0), 1.0), ((5.0, 5.0), 0.0), ((55.0, 25.0), 0.0)):
            tracker.update(xy, c)
            tracker.next_waypoint()
            tracker.sci()
            tracker.estimate()


#: The campaign layer calls ``trial_fn.warm_up(methods)`` in the parent when it exists.
run_trial.warm_up = warm_up  # type: ignore[attr-defined]


def write_trial_log(
    path: Path,
    log: _Log,
    scenario: Scenario,
    result: TrialResult,
    arming_s: float,
    plume_t0: float,
    plume: PlumeField,
) -> None:
    """One HDF5 file per trial, everything needed to replay and plot the search."""
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as h5:
            ts = h5.create_group("timeseries")
            for k, arr in log.data.items():
                ts.create_dataset(k, data=arr[: log.n])
            h5.create_dataset(
                "belief_snapshots",
                data=np.stack(log.snapshots),
                compression="gzip",
                compression_opts=4,
                shuffle=True,
            )
            h5.create_dataset("belief_snapshot_t", data=np.asarray(log.snapshot_t))
            grid = Grid.for_workspace(scenario.workspace.size, scenario.workspace.cell)
            h5.create_dataset("grid_x", data=grid.x)
            h5.create_dataset("grid_y", data=grid.y)
            h5.attrs["config"] = json.dumps(scenario.resolved(), sort_keys=True)
            h5.attrs["result"] = json.dumps(result.to_dict(), sort_keys=True)
            h5.attrs["method"] = result.method
            h5.attrs["seed"] = result.seed
            h5.attrs["variant"] = result.variant
            h5.attrs["arming_s"] = arming_s
            h5.attrs["plume_t0_s"] = plume_t0
            h5.attrs["plume_key"] = str(plume.attrs.get("key", ""))
            h5.attrs["sourcetrack_version"] = __version__
            h5.attrs["time_note"] = "t = s since tracking start; plume time = t + plume_t0_s"
