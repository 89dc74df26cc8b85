"""Calibrate the plume model against the paper's own OpenFOAM frames (issue 2, item 6).

Two questions, answered once for all scenarios (no per-scenario tuning):

1. Source-strength convention. Measured from the frames' mass budget: Σ T·V (V = 5 m × 5 m ×
   1 m, the OpenFOAM mesh is one 1 m cell thick) grows by a constant Q per frame until the plume
   reaches the boundary, and the source cell's steady value equals Q / ((|u|+|v|)·Δ·H), i.e. all
   of Q enters one 5 m cell and leaves it by upwind outflow. Our solver takes a total rate into a
   layer of ``depth`` metres, so only ``rate/depth`` matters: it is set to the measured Q/H.
2. Eddy diffusivity. A 1-D scan with the convention fixed; each candidate is solved at the
   scenario's resolution (2.5 m), block-averaged onto the 5 m tracker cells (for 2.5 m this is
   also exactly the bilinear sample at the 5 m centres, which sit on fine-cell corners) and
   compared with the paper frame of the same physical time. Selection rule: the largest mean
   IoU of the cells ≥ 0.1 at t = 300 s over scenarios a and b; ties go to the smaller D.
   Scenario c is reported, not used for the choice.

Paper frame ``output_i`` holds the field after i + 1 s of release (its mass is Q·(i + 1)), so
our t = 300 s is compared with ``output_299``; the table also shows ``output_300``.

Run (one thread; ~1 min, most of it reading the three archives):
    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python bench/calibrate_plume.py
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sourcetrack.config import load_scenario
from sourcetrack.sim.frames import import_frames
from sourcetrack.sim.solver import solve_plume

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / ".." / "shared" / "reference" / "paper-openfoam"
THRESHOLD = 0.1
CELL_M = 5.0
MESH_DEPTH_M = 1.0  # OpenFOAM mesh thickness: the c export's points sit at z = 0 and z = 1
SCAN_D = (0.0, 0.05, 0.1, 0.2, 0.3, 0.35, 0.4, 0.45, 0.5, 0.6, 0.7, 0.8, 1.0, 1.25, 1.5, 2.0)
TRANSECTS_M = (14 * CELL_M / math.sqrt(2), 42 * CELL_M / math.sqrt(2))  # 49.5 m, 148.5 m
COMPARE_T_S = 300.0
TRANSIENT_T_S = (30.0, 60.0, 90.0, 120.0)


@dataclass
class Case:
    name: str
    source_xy: tuple[float, float]
    velocity: tuple[float, float]
    resolution_m: float
    paper: np.ndarray  # (nt, 50, 100) float64, paper frame i at t = i + 1 s
    x: np.ndarray
    y: np.ndarray


def iou(a: np.ndarray, b: np.ndarray, thr: float = THRESHOLD) -> float:
    """Intersection over union of the cells at or above ``thr``."""
    ma, mb = a >= thr, b >= thr
    union = np.count_nonzero(ma | mb)
    return float(np.count_nonzero(ma & mb) / union) if union else 1.0


def transect(
    frame: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    src: tuple[float, float],
    vel: tuple[float, float],
    s_m: float,
) -> tuple[float, float, float]:
    """(centreline max, crosswind mean offset, crosswind σ) of the cells at along-flow s_m.

    Cells whose along-flow distance from the source is within ±Δ/(2√2) of ``s_m`` form the
    transect (for a diagonal flow: exactly one anti-diagonal of cells). Negatives count as 0.
    """
    speed = math.hypot(*vel)
    ex, ey = vel[0] / speed, vel[1] / speed
    gx, gy = np.meshgrid(x - src[0], y - src[1])
    s = gx * ex + gy * ey
    w = -gx * ey + gy * ex
    band = np.abs(s - s_m) < CELL_M / (2 * math.sqrt(2)) + 1e-6
    c = np.clip(frame[band], 0.0, None)
    ww = w[band]
    tot = c.sum()
    if tot <= 0:
        return 0.0, float("nan"), float("nan")
    mu = float((c * ww).sum() / tot)
    sig = float(math.sqrt(max((c * (ww - mu) ** 2).sum() / tot, 0.0)))
    return float(c.max()), mu, sig


def mass_budget(paper: np.ndarray, n_fit: int = 60) -> tuple[float, float]:
    """(Q per second, time of frame 0 in s) from the linear growth of Σ T·V before outflow."""
    mass = paper[:n_fit].sum(axis=(1, 2)) * CELL_M * CELL_M * MESH_DEPTH_M
    i = np.arange(n_fit, dtype=np.float64)
    slope, intercept = np.polyfit(i, mass, 1)
    return float(slope), float(intercept / slope)


def load_cases(names: list[str]) -> list[Case]:
    cases = []
    for name in names:
        sc = load_scenario(REPO / "scenarios" / f"{name}.yaml")
        t0 = time.perf_counter()
        pf = import_frames(PAPER / f"{name}.tar.xz")
        print(
            f"imported {name}.tar.xz: {pf.concentration.shape} ({pf.attrs['layout']}) "
            f"in {time.perf_counter() - t0:.1f} s"
        )
        cases.append(
            Case(
                name=name,
                source_xy=tuple(sc.source.position),
                velocity=tuple(sc.flow.velocity),
                resolution_m=float(sc.plume.resolution),
                paper=pf.concentration.astype(np.float64),
                x=pf.x,
                y=pf.y,
            )
        )
    return cases


def solve(case: Case, d_m2_s: float, q_per_h: float, resolution_m: float | None = None):
    """Our field for ``case`` on the 5 m cells at 0, 10, …, 300 s (block means)."""
    res = resolution_m or case.resolution_m
    rate_kg_s = 2.5
    pf = solve_plume(
        size_m=(500.0, 250.0),
        resolution_m=res,
        source_xy=case.source_xy,
        rate_kg_s=rate_kg_s,
        depth_m=rate_kg_s / q_per_h,
        diffusivity_m2_s=d_m2_s + 4.9e-10,
        velocity_m_s=case.velocity,
        duration_s=COMPARE_T_S,
        output_interval_s=10.0,
    )
    return pf, pf.resampled_to(case.x, case.y).astype(np.float64)


def metrics(case: Case, ours5: np.ndarray, t_s: float, paper_offset: int = 1) -> dict:
    k_ours = int(round(t_s / 10.0))
    k_paper = int(round(t_s)) - paper_offset
    a, p = ours5[k_ours], case.paper[k_paper]
    out = {
        "iou": iou(a, p),
        "n_ours": int((a >= THRESHOLD).sum()),
        "n_paper": int((p >= THRESHOLD).sum()),
        "peak_ours": float(a.max()),
        "peak_paper": float(p.max()),
    }
    for label, s_m in zip(("50", "150"), TRANSECTS_M, strict=True):
        ca, _, sa = transect(a, case.x, case.y, case.source_xy, case.velocity, s_m)
        cp, _, sp = transect(p, case.x, case.y, case.source_xy, case.velocity, s_m)
        out[f"axis_ours_{label}"], out[f"axis_paper_{label}"] = ca, cp
        out[f"sig_ours_{label}"], out[f"sig_paper_{label}"] = sa, sp
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenarios", nargs="+", default=["a", "b", "c"])
    args = ap.parse_args()
    cases = load_cases(args.scenarios)

    print("\n## 1. Source strength from the frames' mass budget\n")
    print(
        "| scenario | Q = d(Σ T·V)/dt (per s) | frame 0 at t (s) | source cell (steady) "
        "| Q/((|u|+|v|)·Δ·H) | cells ≥ 0.1 at output_299 |"
    )
    print("|---|---|---|---|---|---|")
    qs = []
    for c in cases:
        q, t_first = mass_budget(c.paper)
        qs.append(q)
        ix = int(np.argmin(np.abs(c.x - c.source_xy[0])))
        iy = int(np.argmin(np.abs(c.y - c.source_xy[1])))
        src_val = c.paper[299, iy, ix]
        pred = q / ((abs(c.velocity[0]) + abs(c.velocity[1])) * CELL_M * MESH_DEPTH_M)
        n_thr = int((c.paper[299] >= THRESHOLD).sum())
        print(f"| {c.name} | {q:.3f} | {t_first:.3f} | {src_val:.4f} | {pred:.4f} | {n_thr} |")
    q_per_h = round(float(np.mean(qs)))  # the convention: one number for all scenarios
    print(
        f"\nConvention: rate/depth = {q_per_h} kg s⁻¹ m⁻¹ "
        f"(= 2.5 kg/s into {2.5 / q_per_h:g} m, or {q_per_h} kg/s into 1 m); "
        f"{q_per_h / 2.5:g}× the paper's 2.5 kg/s over the 1 m mesh."
    )

    print(
        "\n## 2. Diffusivity scan (t = 300 s vs output_299; ours at the scenario resolution, "
        "block-averaged to 5 m)\n"
    )
    head = "| D (m²/s) | " + " | ".join(f"IoU {c.name}" for c in cases) + " | mean IoU a,b |"
    head += " σ50 a | σ150 a | axis50 a | axis150 a | peak a |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    results: dict[float, dict[str, dict]] = {}
    fields: dict[tuple[float, str], np.ndarray] = {}
    t0 = time.perf_counter()
    for d in SCAN_D:
        results[d] = {}
        for c in cases:
            _, ours5 = solve(c, d, q_per_h)
            fields[(d, c.name)] = ours5
            results[d][c.name] = metrics(c, ours5, COMPARE_T_S)
        r = results[d]
        ab = [r[n]["iou"] for n in ("a", "b") if n in r]
        ma = r.get("a")
        row = f"| {d:g} | " + " | ".join(f"{r[c.name]['iou']:.3f}" for c in cases)
        row += f" | {np.mean(ab):.3f} |"
        if ma:
            row += (
                f" {ma['sig_ours_50']:.2f} | {ma['sig_ours_150']:.2f} | "
                f"{ma['axis_ours_50']:.2f} | {ma['axis_ours_150']:.2f} | {ma['peak_ours']:.2f} |"
            )
        print(row)
    scan_s = time.perf_counter() - t0
    if "a" in results[SCAN_D[0]]:
        pa = results[SCAN_D[0]]["a"]
        print(
            f"| paper | | | | | {pa['sig_paper_50']:.2f} | {pa['sig_paper_150']:.2f} | "
            f"{pa['axis_paper_50']:.2f} | {pa['axis_paper_150']:.2f} | {pa['peak_paper']:.2f} |"
        )
    print(f"\n(scan: {len(SCAN_D) * len(cases)} solves in {scan_s:.1f} s)")

    def score(d: float) -> float:
        return float(np.mean([results[d][n]["iou"] for n in ("a", "b") if n in results[d]]))

    best = max(SCAN_D, key=lambda d: (round(score(d), 6), -d))
    print(f"\nSelected D = {best:g} m²/s (max mean IoU over a, b at t = 300 s; ties → smaller D)")

    print(f"\n## 3. Chosen model (rate/depth = {q_per_h}, D = {best:g}) per scenario\n")
    print(
        "| scenario | IoU@300 (output_299) | IoU@300 (output_300) | cells ≥0.1 ours/paper | "
        "peak ours/paper | axis 49.5 m ours/paper | axis 148.5 m ours/paper | "
        "σ 49.5 m ours/paper | σ 148.5 m ours/paper |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for c in cases:
        ours5 = fields[(best, c.name)]
        m = results[best][c.name]
        m0 = metrics(c, ours5, COMPARE_T_S, paper_offset=0)
        print(
            f"| {c.name} | {m['iou']:.3f} | {m0['iou']:.3f} | {m['n_ours']}/{m['n_paper']} | "
            f"{m['peak_ours']:.2f}/{m['peak_paper']:.2f} | "
            f"{m['axis_ours_50']:.2f}/{m['axis_paper_50']:.2f} | "
            f"{m['axis_ours_150']:.2f}/{m['axis_paper_150']:.2f} | "
            f"{m['sig_ours_50']:.2f}/{m['sig_paper_50']:.2f} | "
            f"{m['sig_ours_150']:.2f}/{m['sig_paper_150']:.2f} |"
        )

    print("\nTransient IoU (ours at t vs output_{t−1}):\n")
    print("| scenario | " + " | ".join(f"t={t:g}" for t in TRANSIENT_T_S) + " |")
    print("|---|" + "---|" * len(TRANSIENT_T_S))
    for c in cases:
        ours5 = fields[(best, c.name)]
        vals = [metrics(c, ours5, t)["iou"] for t in TRANSIENT_T_S]
        print(f"| {c.name} | " + " | ".join(f"{v:.3f}" for v in vals) + " |")

    # Sampling check: for a 2.5 m field the bilinear sample at a 5 m centre is the block mean.
    c0 = cases[0]
    pf, ours5 = solve(c0, best, q_per_h)
    k = len(pf.t) - 1
    pts = [(xx, yy) for yy in c0.y[::7] for xx in c0.x[::9]]
    diff = max(
        abs(
            pf.sample(pf.t[k], xx, yy, "bilinear")
            - ours5[k, int(np.argmin(np.abs(c0.y - yy))), int(np.argmin(np.abs(c0.x - xx)))]
        )
        for xx, yy in pts
    )
    print(
        f"\nbilinear sample at 5 m centres vs block mean ({c0.name}, t=300, {len(pts)} cells): "
        f"max |diff| = {diff:.2e}"
    )

    print("\nResolution check (chosen model, IoU at t = 300 s):\n")
    print("| scenario | 2.5 m | 1 m |")
    print("|---|---|---|")
    for c in cases:
        _, fine5 = solve(c, best, q_per_h, resolution_m=1.0)
        print(
            f"| {c.name} | {results[best][c.name]['iou']:.3f} | "
            f"{metrics(c, fine5, COMPARE_T_S)['iou']:.3f} |"
        )


if __name__ == "__main__":
    main()
