"""Wall time of the `bessel` tracker, and its emission-rate calibration.

Timing (default): a 600-update trial on one core with the waypoint re-selected at *every*
update (the worst case), an idealised 2 m/s boat and a steady plume consistent with the model
(hits where the model's P(hit) ≥ 1/2 for a source at (2.5, 2.5)), the shipped physics
(D = 0.5 m²/s, flow (1.2247, 1.2247) m/s). Reports per-update times of ``update``,
``next_waypoint`` and ``sci``, the total for 600 updates and the real-time factor.

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python bench/bench_bessel.py

Calibration: recompute ``CALIBRATED_EMISSION_RATE_PER_S`` from the paper's OpenFOAM frames by
the documented rule (expected number of model hit cells = mean number of sonde hit cells over
frames 300–599 of scenario a), and show what the same rule would give on b and c.

    .venv/bin/python bench/bench_bessel.py --calibrate
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path

import numpy as np

from sourcetrack.grid import Grid
from sourcetrack.trackers import bessel as B
from sourcetrack.trackers.base import TrackerContext
from sourcetrack.trackers.bessel import BesselParams

SHARED = Path(__file__).resolve().parents[1] / ".." / "shared"
FRAMES = SHARED / "reference" / "paper-openfoam"
SCENARIOS = {  # docs/method.md §1: source, flow
    "a": ((2.5, 2.5), (1.2247, 1.2247)),
    "b": ((102.5, -52.5), (-1.2247, 1.2247)),
    "c": ((-102.5, -52.5), (1.2247, 1.2247)),
}


def run_trial(outcome_model: str, start: tuple[float, float], n_updates: int) -> dict[str, float]:
    grid = Grid(100, 50, 5.0)
    source, flow = SCENARIOS["a"]
    ctx = TrackerContext(
        grid=grid, flow_velocity=flow, start_xy=start, threshold=0.1, sonde_interval_s=1.0
    )
    t0 = time.perf_counter()
    tracker = B.BesselTracker(ctx, BesselParams(diffusivity=0.5, outcome_model=outcome_model))
    build_s = time.perf_counter() - t0
    t = tracker.tables
    hit_map = t.source_map(t.p_hit, *grid.cell_of(*source)) >= 0.5
    xy = np.array(start, dtype=float)
    up, wp_t, sci_t = [], [], []
    hits = 0
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    for _ in range(n_updates):
        conc = 1.0 if hit_map[grid.cell_of(*xy)] else 0.0
        hits += conc >= 0.1
        a = time.perf_counter()
        tracker.update((float(xy[0]), float(xy[1])), conc)
        b = time.perf_counter()
        tracker.sci()
        c = time.perf_counter()
        wp = np.array(tracker.next_waypoint())
        d = time.perf_counter()
        up.append(b - a)
        sci_t.append(c - b)
        wp_t.append(d - c)
        step = wp - xy
        dist = math.hypot(*step)
        xy = wp if dist <= 2.0 else xy + step / dist * 2.0
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    return {
        "build_s": build_s,
        "update_ms": 1e3 * statistics.median(up),
        "sci_ms": 1e3 * statistics.median(sci_t),
        "waypoint_ms": 1e3 * statistics.median(wp_t),
        "waypoint_p95_ms": 1e3 * float(np.percentile(wp_t, 95)),
        "wall_s": wall,
        "cpu_s": cpu,
        "hits": hits,
        "final_sci_m": tracker.sci().width_m,
    }


def bench(n_updates: int) -> None:
    # Compile (or load the numba cache) once, outside the timings.
    t0 = time.perf_counter()
    run_trial("exact", (60.0, 60.0), 2)
    run_trial("poisson_mean", (60.0, 60.0), 2)
    print(f"first calls incl. JIT/cache load: {time.perf_counter() - t0:.2f} s")
    print(
        f"{'outcomes':13s} {'start':>12s} {'build s':>8s} {'update':>7s} {'sci':>6s} "
        f"{'waypt':>6s} {'p95':>6s} {'trial s':>8s} {'cpu s':>6s} {'x real':>7s} {'hits':>5s}"
    )
    for model in ("exact", "poisson_mean"):
        for start in ((60.0, 60.0), (120.0, 120.0), (-120.0, 120.0)):
            r = run_trial(model, start, n_updates)
            print(
                f"{model:13s} {str(start):>12s} {r['build_s']:8.3f} {r['update_ms']:6.3f}m "
                f"{r['sci_ms']:5.3f}m {r['waypoint_ms']:5.3f}m {r['waypoint_p95_ms']:5.3f}m "
                f"{r['wall_s']:8.3f} {r['cpu_s']:6.3f} {n_updates / r['wall_s']:7.0f} "
                f"{r['hits']:5d}"
            )
    print("(times per update are medians, m = ms; 'x real' = simulated s per wall s at 1 s/update)")


def calibrate() -> None:
    from sourcetrack.sim.frames import import_frames

    grid = Grid(100, 50, 5.0)
    s = B.CALIBRATION_SETTINGS
    for name, (source, flow) in SCENARIOS.items():
        path = FRAMES / f"{name}.tar.xz"
        if not path.exists():
            print(f"{name}: {path} not found")
            continue
        field = import_frames(path)
        steady = np.clip(field.concentration[300:], 0, None) >= 0.1
        hit_cells = float(steady.mean(axis=0).sum())
        model = B.BesselModel(
            s["diffusivity_m2_s"], s["lifetime_s"], flow, 1.0, s["sensor_radius_m"]
        )
        rate = B.calibrate_emission_rate(hit_cells, grid, source, model, s["sonde_interval_s"])
        fitted = B.BesselModel(
            s["diffusivity_m2_s"], s["lifetime_s"], flow, rate, s["sensor_radius_m"]
        )
        t = B.offset_tables(grid, fitted, s["sonde_interval_s"])
        p_hit = t.source_map(t.p_hit, *grid.cell_of(*source))
        observed = steady.mean(axis=0) >= 0.5
        model_cells = p_hit >= 0.5
        print(
            f"{name}: sonde hit cells {hit_cells:.1f} -> R = {rate:.6g} 1/s"
            f"{'  (the shipped constant)' if name == 'a' else '  (for comparison only)'}; "
            f"P>=1/2 cells model {int(model_cells.sum())}, sonde {int(observed.sum())}, "
            f"overlap {int((model_cells & observed).sum())}"
        )
    print(f"shipped CALIBRATED_EMISSION_RATE_PER_S = {B.CALIBRATED_EMISSION_RATE_PER_S}")
    print(f"lambda = {fitted.correlation_length_m:.4f} m for these settings")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calibrate", action="store_true", help="recompute the emission rate")
    ap.add_argument("--updates", type=int, default=600, help="updates per timed trial")
    args = ap.parse_args()
    if args.calibrate:
        calibrate()
    else:
        bench(args.updates)


if __name__ == "__main__":
    main()
