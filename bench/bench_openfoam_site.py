"""fv against OpenFOAM on a site: the harbour (``scenarios/site/harbour.yaml``) in a steady
current.

The harbour's current is a tide (``flow.tidal``) deflected round the land; the openfoam backend
refuses a current that varies in time (docs/openfoam.md), so both solvers run the harbour with
the tide frozen at t = 0 (the same far field, ``flow.velocity`` = ``tidal.velocity_at(0)``, with
``around_land: potential``): everything else is the scenario's. For OpenFOAM on its 2.5 m mesh
and with ``refinement`` 2 (fv's own 1.25 m internal cells), at t = 60, 300 and 600 s:

- relative L2 of OpenFOAM against fv (‖OF − fv‖₂ / ‖fv‖₂ over the water cells more than two
  cells from the source) and IoU of the cells ≥ 0.1 kg/m³;
- the largest concentration in a land cell (0 in both: land is cut out / closed);
- the mass budget: tracer in the water, what has left through the open sides, and their sum
  against the release (fv: its own budget; OpenFOAM: a ``surfaceFieldValue`` function object
  summing phi·T over the ``sides`` patch every step, added to the case for this bench only);
- wall and CPU time of each solve.

Run: nice .venv/bin/python bench/bench_openfoam_site.py
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # run as `python bench/...`
from bench_openfoam import iou, rel_l2, timed  # noqa: E402

from sourcetrack.config import load_scenario, with_overrides
from sourcetrack.grid import Grid
from sourcetrack.sim import openfoam
from sourcetrack.sim.backends import solver_flow
from sourcetrack.sim.solver import solve_plume_with_budget
from sourcetrack.site import load_site

REPO = Path(__file__).resolve().parents[1]
TIMES_S = (60.0, 300.0, 600.0)

_OUTFLOW = (
    "outflow { type surfaceFieldValue; libs (\"libfieldFunctionObjects.so\"); "
    "regionType patch; name sides; operation weightedSum; weightField phi; fields (T); "
    "writeFields false; log false; writeControl timeStep; writeInterval 1; } ")


def steady_harbour(path: Path, solver: str, **extra):
    base = load_scenario(path)
    u, v = base.flow.tidal.velocity_at(0.0)
    sets = {"flow.tidal": None, "flow.velocity": [float(u), float(v)],
            "plume.solver": solver, **extra}
    return with_overrides(base, sets, path="bench")


def solve_fv(sc):
    p = sc.plume
    velocity, field = solver_flow(sc)
    return solve_plume_with_budget(
        size_m=sc.workspace.size, resolution_m=p.resolution, source_xy=sc.source.position,
        rate_kg_s=sc.source.rate, depth_m=p.depth, diffusivity_m2_s=p.diffusivity,
        velocity_m_s=velocity, duration_s=p.duration, output_interval_s=p.output_interval,
        limiter=p.limiter, scheme=p.scheme, refinement=p.refinement, flow=field)


def solve_openfoam(sc):
    """The backend's run, its controlDict with the outflow function object added; returns the
    field and the outflow (kg) at each frame time."""
    original = openfoam.case_files

    def with_outflow(*args):
        files = original(*args)
        control = files["system/controlDict"]
        files["system/controlDict"] = control.replace("functions { ", "functions { "
                                                      + _OUTFLOW, 1)
        return files

    openfoam.case_files = with_outflow
    try:
        with tempfile.TemporaryDirectory(prefix="bench-openfoam-site-") as tmp:
            case = Path(tmp) / "case"
            field = openfoam.run_openfoam(sc, case, openfoam.find_installation())
            dat = next(case.glob("postProcessing/outflow/0/*.dat"))
            rows = np.loadtxt(dat, comments="#")
    finally:
        openfoam.case_files = original
    t, rate = rows[:, 0], rows[:, 1]  # kg/m³ · m³/s over the sides, out > 0
    dt = np.diff(np.concatenate([[0.0], t]))
    gone = np.cumsum(rate * dt)  # kg: phi is the flux through the layer's faces
    return field, np.interp(field.t, np.concatenate([[0.0], t]), np.concatenate([[0.0], gone]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "site" /
                    "harbour.yaml")
    ap.add_argument("--refinements", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--control", action="store_true",
                    help="also OpenFOAM with the land ignored (open water, the far field "
                    "uniform) against fv with it: what the figures look like when land is lost")
    args = ap.parse_args()
    print(f"# fv vs OpenFOAM on {args.scenario.name}, the tide frozen at t = 0; load "
          f"{os.getloadavg()[0]:.1f}, {os.cpu_count()} cores")
    fv_sc = steady_harbour(args.scenario, "fv")
    solve_fv(steady_harbour(args.scenario, "fv", **{"plume.duration": 2.0}))  # compile, warm
    (fv, budget), fv_wall, fv_cpu = timed(solve_fv, fv_sc)
    p = fv_sc.plume
    grid = Grid.for_workspace(fv_sc.workspace.size, p.resolution)
    land = load_site(fv_sc).land.mask(grid)
    cell_v = p.resolution ** 2 * p.depth
    xx, yy = np.meshgrid(grid.x, grid.y)
    src = fv_sc.source.position
    mask = (np.hypot(xx - src[0], yy - src[1]) > 2 * p.resolution) & ~land
    print(f"far field {fv_sc.flow.velocity} m/s, around_land: potential; {land.sum()} of "
          f"{land.size} cells land; fv {fv_wall:.2f} s wall, {fv_cpu:.2f} s CPU, "
          f"land max {float(fv.concentration[:, land].max()):.3g}")
    print("\n| OpenFOAM mesh | t (s) | L2 OF vs fv | IoU | OF water / out / sum vs released | "
          "fv water / out / sum vs released |")
    print("|---|---|---|---|---|---|")
    for r in args.refinements:
        of_sc = steady_harbour(args.scenario, "openfoam", **{"plume.refinement": r})
        load0 = os.getloadavg()[0]
        (of, of_out), of_wall, of_cpu = timed(solve_openfoam, of_sc)
        for t_s in TIMES_S:
            k = int(round(t_s / p.output_interval))
            a, b = fv.frame(t_s), of.frame(t_s)
            released = fv_sc.source.rate * t_s
            of_in = float(b.sum(dtype=np.float64)) * cell_v
            fv_in, fv_out = float(budget.in_domain_kg[k]), float(budget.outflow_kg[k])
            print(f"| {p.resolution / r:g} m | {t_s:g} | {rel_l2(b, a, mask):.3f} | "
                  f"{iou(a, b):.3f} | {of_in:.0f} / {of_out[k]:.0f} / "
                  f"{(of_in + of_out[k]) / released - 1:+.1e} | {fv_in:.0f} / {fv_out:.0f} / "
                  f"{(fv_in + fv_out) / released - 1:+.1e} |")
        print(f"|  | OpenFOAM {of_wall:.1f} s wall, {of_cpu:.1f} s CPU, Δt = "
              f"{of.attrs['openfoam_delta_t_s']:.3g} s, {of.attrs['openfoam_cells']} cells, "
              f"land max {float(of.concentration[:, land].max()):.3g}, load {load0:.1f}–"
              f"{os.getloadavg()[0]:.1f} | | | |")
    if args.control:
        open_sc = steady_harbour(args.scenario, "openfoam",
                                 **{"workspace.land": None, "flow.around_land": None})
        of, _ = solve_openfoam(open_sc)
        for t_s in TIMES_S:
            a, b = fv.frame(t_s), of.frame(t_s)
            print(f"| control: land ignored in OpenFOAM, 2.5 m | {t_s:g} | "
                  f"{rel_l2(b, a, mask):.3f} | {iou(a, b):.3f} | land max "
                  f"{float(of.frame(t_s)[land].max()):.3g} | |")
    print(f"\n(finished {time.strftime('%H:%M UTC', time.gmtime())})")


if __name__ == "__main__":
    main()
