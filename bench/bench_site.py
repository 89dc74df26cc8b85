"""Cost of a site's current in the plume solver, paired against the uniform path (docs/site.md).

On scenario a's workspace (500 m × 250 m, 2.5 m output cells, 1.25 m internal, D = 0.5 m²/s,
the paper's flow), a 600 s plume:

- ``uniform``: the original kernels (``velocity_m_s``);
- ``field``: the face-velocity kernels given the same uniform field (the same plume, bit for
  bit — checked here too);
- ``potential``: a breakwater in the flow's way, ``around_land: potential`` (the solve included);
- ``tidal-potential``: the same with a tidal far field (face velocities per substep).

Runs are interleaved (uniform, field, potential, tidal-potential, then again) ``--repeats``
times; medians of CPU time (the steadier figure on a shared machine) and wall time, after one
warm-up round (numba's cache loaded). Print ``uptime`` beside the figures.

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python bench/bench_site.py --repeats 3
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from sourcetrack.grid import Grid
from sourcetrack.sim.solver import solve_plume
from sourcetrack.site.flow import PotentialFlow, UniformFlow
from sourcetrack.site.land import Land

SIZE_M = (500.0, 250.0)
FLOW = (1.2247, 1.2247)
WALL = np.array([[40.0, 20.0], [60.0, 20.0], [60.0, 90.0], [40.0, 90.0], [40.0, 20.0]])


def _runs():
    land = Land(polygons=([WALL],))
    fine = Grid.for_workspace(SIZE_M, 1.25)

    def tide(t):
        s = np.cos(2 * np.pi * t / 1200.0)
        return FLOW[0] * s, FLOW[1] * s

    return {
        "uniform": dict(velocity_m_s=FLOW),
        "field": dict(velocity_m_s=(0.0, 0.0), flow=UniformFlow(FLOW)),
        "potential": dict(velocity_m_s=(0.0, 0.0),
                          flow=lambda: PotentialFlow(lambda t: FLOW, 1.732, land, fine, True)),
        "tidal-potential": dict(velocity_m_s=(0.0, 0.0),
                                flow=lambda: PotentialFlow(tide, 1.732, land, fine, False)),
    }


def _solve(kw):
    kw = dict(kw)
    if callable(kw.get("flow")):
        kw["flow"] = kw["flow"]()  # a fresh field: its potential solve is timed too
    t0, c0 = time.perf_counter(), time.process_time()
    field = solve_plume(size_m=SIZE_M, resolution_m=2.5, source_xy=(2.5, 2.5), rate_kg_s=2.5,
                        depth_m=1.0, diffusivity_m2_s=0.5, duration_s=600.0,
                        output_interval_s=1.0, **kw)
    return time.perf_counter() - t0, time.process_time() - c0, field


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    runs = _runs()
    fields = {name: _solve(kw)[2] for name, kw in runs.items()}  # warm-up
    same = np.array_equal(fields["uniform"].concentration, fields["field"].concentration)
    print(f"field kernels on the uniform field: bit-identical to the uniform path: {same}")
    times: dict[str, list[tuple[float, float]]] = {name: [] for name in runs}
    for _ in range(args.repeats):
        for name, kw in runs.items():
            wall, cpu, _ = _solve(kw)
            times[name].append((wall, cpu))
    base = statistics.median(c for _, c in times["uniform"])
    print(f"{'run':>16} {'cpu s':>8} {'wall s':>8} {'cpu / uniform':>14}")
    for name, ts in times.items():
        cpu = statistics.median(c for _, c in ts)
        wall = statistics.median(w for w, _ in ts)
        print(f"{name:>16} {cpu:8.2f} {wall:8.2f} {cpu / base:14.2f}")


if __name__ == "__main__":
    main()
