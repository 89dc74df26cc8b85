"""Our fv solver against OpenFOAM (``plume.solver: openfoam``) on the same scenario, and both
against the closed form; OpenFOAM through sourcetrack against the paper's own frames.

For each resolution: scenario a (``scenarios/a.yaml``, D = 0.5 m²/s) solved by fv and by
OpenFOAM in the same process, one after the other (``--pairs`` times, interleaved fv, OpenFOAM,
fv, ...; medians), then

- relative L2 (‖a − b‖₂ / ‖b‖₂ over cells more than two output cells from the source and not
  within two cells of an inflow face, as tests/sim/test_solver.py) at t = 60 and 600 s: fv vs
  OpenFOAM (OpenFOAM the reference), fv vs the closed form, OpenFOAM vs the closed form
  (``sourcetrack.sim.oracles.transient_point_source`` at the cell centres);
- IoU of the cells ≥ 0.1 kg/m³ for the same pairs (all cells);
- wall time of each solve (fv: ``solve_plume`` after a warm-up call, numba compiled; OpenFOAM:
  writing the case, blockMesh, scalarTransportFoam and reading the frames back) and their ratio.

``--paper`` adds scenario a at 5 m (the paper's mesh) through OpenFOAM and fv against the
paper's frame ``output_299`` (t = 300 s, docs/calibration.md), IoU of the cells ≥ 0.1, with the
scenario's own settings and with the paper's stated molecular diffusivity alone (eddy 1e-12).

Run (one core each; OpenFOAM at 1 m takes minutes):
    nice .venv/bin/python bench/bench_openfoam.py --resolutions 2.5 1.0 --paper
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from sourcetrack.config import load_scenario, with_overrides
from sourcetrack.sim.backends import backend_for
from sourcetrack.sim.openfoam import find_installation, run_openfoam
from sourcetrack.sim.oracles import transient_point_source

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO.parent / "shared" / "reference" / "paper-openfoam"
THRESHOLD = 0.1
TIMES_S = (60.0, 600.0)


def rel_l2(a: np.ndarray, ref: np.ndarray, mask: np.ndarray) -> float:
    return float(np.sqrt(np.sum((a[mask] - ref[mask]) ** 2) / np.sum(ref[mask] ** 2)))


def iou(a: np.ndarray, b: np.ndarray, thr: float = THRESHOLD) -> float:
    ma, mb = a >= thr, b >= thr
    union = np.count_nonzero(ma | mb)
    return float(np.count_nonzero(ma & mb) / union) if union else 1.0


def compare_mask(x, y, source_xy, velocity, cell_m: float) -> np.ndarray:
    xx, yy = np.meshgrid(x, y)
    mask = np.hypot(xx - source_xy[0], yy - source_xy[1]) > 2 * cell_m
    if velocity[0] > 0:
        mask[:, :2] = False
    elif velocity[0] < 0:
        mask[:, -2:] = False
    if velocity[1] > 0:
        mask[:2, :] = False
    elif velocity[1] < 0:
        mask[-2:, :] = False
    return mask


def scenario_at(base, solver: str, resolution: float, **extra):
    sets = {"plume.solver": solver, "plume.resolution": resolution, **extra}
    return with_overrides(base, sets, path="bench")


def solve_fv(sc):
    return backend_for(sc).build(sc, None)


def solve_openfoam(sc):
    with tempfile.TemporaryDirectory(prefix="bench-openfoam-") as tmp:
        return run_openfoam(sc, Path(tmp) / "case", find_installation())


def timed(fn, sc):
    """(field, wall s, CPU s of this process and its finished children: OpenFOAM's)."""
    def cpu() -> float:
        me, kids = (resource.getrusage(w) for w in (resource.RUSAGE_SELF,
                                                    resource.RUSAGE_CHILDREN))
        return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime

    t0, c0 = time.perf_counter(), cpu()
    field = fn(sc)
    return field, time.perf_counter() - t0, cpu() - c0


def compare_resolution(base, resolution: float, pairs: int) -> None:
    fv_sc = scenario_at(base, "fv", resolution)
    of_sc = scenario_at(base, "openfoam", resolution)
    solve_fv(scenario_at(base, "fv", resolution, **{"plume.duration": 2.0}))  # compile/warm
    fv_walls, of_walls, fv_cpus, of_cpus = [], [], [], []
    load = []
    for _ in range(pairs):
        load.append(os.getloadavg()[0])
        fv, wall, cpu = timed(solve_fv, fv_sc)
        fv_walls.append(wall)
        fv_cpus.append(cpu)
        of, wall, cpu = timed(solve_openfoam, of_sc)
        of_walls.append(wall)
        of_cpus.append(cpu)
    load.append(os.getloadavg()[0])
    src, vel = base.source.position, base.flow.velocity
    kw = dict(source_xy=src, rate_kg_s=base.source.rate, depth_m=1.0,
              diffusivity_m2_s=fv_sc.plume.diffusivity, velocity_m_s=vel)
    mask = compare_mask(fv.x, fv.y, src, vel, resolution)
    xx, yy = np.meshgrid(fv.x, fv.y)
    print(f"\n## {resolution:g} m ({len(fv.x)} × {len(fv.y)} cells), scenario {base.name}, "
          f"OpenFOAM Δt = {of.attrs['openfoam_delta_t_s']:g} s")
    print("\n| t (s) | L2 fv vs OF | L2 fv vs closed | L2 OF vs closed | IoU fv/OF | "
          "IoU fv/closed | IoU OF/closed |")
    print("|---|---|---|---|---|---|---|")
    for t_s in TIMES_S:
        a, b = fv.frame(t_s), of.frame(t_s)
        ref = transient_point_source(xx, yy, t_s, **kw)
        print(f"| {t_s:g} | {rel_l2(a, b, mask):.4f} | {rel_l2(a, ref, mask):.4f} | "
              f"{rel_l2(b, ref, mask):.4f} | {iou(a, b):.3f} | {iou(a, ref):.3f} | "
              f"{iou(b, ref):.3f} |")
    fv_med, of_med = statistics.median(fv_walls), statistics.median(of_walls)
    def listed(values, fmt="{:.2f}"):
        return ", ".join(fmt.format(v) for v in values)

    fv_cpu, of_cpu = statistics.median(fv_cpus), statistics.median(of_cpus)
    print(f"\nwall (median of {pairs}): fv {fv_med:.2f} s, OpenFOAM {of_med:.2f} s; "
          f"OpenFOAM / fv = {of_med / fv_med:.1f}×  (fv {listed(fv_walls)}; "
          f"OF {listed(of_walls)}; load {listed(load, '{:.1f}')})")
    print(f"CPU (median of {pairs}): fv {fv_cpu:.2f} s, OpenFOAM {of_cpu:.2f} s (solver and "
          f"reader); OpenFOAM / fv = {of_cpu / fv_cpu:.1f}×")


def compare_paper(base, paper_dir: Path) -> None:
    from sourcetrack.sim.frames import import_frames

    archive = paper_dir / f"{base.name}.tar.xz"
    if not archive.exists():
        print(f"\n(no {archive}: paper comparison skipped)")
        return
    paper = import_frames(archive, size_m=base.workspace.size, cell_m=5.0)
    ref = paper.concentration[299]  # output_299: 300 s of release (docs/calibration.md)
    print(f"\n## Scenario {base.name} at 5 m vs the paper's frames (output_299, t = 300 s), "
          "IoU of cells ≥ 0.1")
    print("\n| solver | D (m²/s) | scheme | IoU | cells ≥ 0.1 ours/paper | peak ours/paper "
          "| wall (s) |")
    print("|---|---|---|---|---|---|---|")
    variants = [
        ("openfoam", {}, "vanLeer, Euler (defaults)"),
        ("openfoam", {"plume.convection_scheme": "upwind"}, "upwind, Euler"),
        ("openfoam", {"plume.eddy_diffusivity": 1e-12}, "vanLeer, Euler"),
        ("openfoam", {"plume.eddy_diffusivity": 1e-12, "plume.convection_scheme": "upwind"},
         "upwind, Euler"),
        ("fv", {}, "fv defaults"),
    ]
    for solver, extra, label in variants:
        sc = scenario_at(base, solver, 5.0, **{"plume.duration": 300.0, **extra})
        field, wall, _ = timed(solve_openfoam if solver == "openfoam" else solve_fv, sc)
        ours = field.frame(300.0)
        print(f"| {solver} | {sc.plume.diffusivity:.3g} | {label} | {iou(ours, ref):.3f} | "
              f"{np.count_nonzero(ours >= THRESHOLD)}/{np.count_nonzero(ref >= THRESHOLD)} | "
              f"{ours.max():.2f}/{ref.max():.2f} | {wall:.1f} |")
    print(f"(load {os.getloadavg()[0]:.1f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "a.yaml")
    ap.add_argument("--resolutions", type=float, nargs="*", default=[2.5, 1.0])
    ap.add_argument("--pairs", type=int, default=1)
    ap.add_argument("--paper", action="store_true")
    ap.add_argument("--paper-dir", type=Path, default=PAPER, help="the paper's frames")
    args = ap.parse_args()
    base = load_scenario(args.scenario)
    print(f"# fv vs OpenFOAM ({find_installation().solver}); load {os.getloadavg()[0]:.1f}, "
          f"{os.cpu_count()} cores")
    for res in args.resolutions:
        compare_resolution(base, res, args.pairs)
    if args.paper:
        compare_paper(base, args.paper_dir)


if __name__ == "__main__":
    main()
