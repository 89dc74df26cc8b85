"""Wall time of the kernel trackers (proposed, cimb) per update and per 600-update search.

Run on one core:

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python bench/bench_trackers.py

A synthetic search on scenario a's grid and flow: the boat moves 2 m/s towards its waypoint,
the waypoint is re-selected after *every* update by default (the costlier guidance policy;
``--policy on_arrival`` re-selects within 2 m of it), and a hit is scored inside a Gaussian
plume's footprint downstream of the scenario's source (only the synthetic sonde knows it; the
tracker is built from the public context). All updates run (no SCI stop). Prints per-call
times of update, sci, estimate and next_waypoint, the total per search, and a split of
next_waypoint into its stages.
Timings are the best of ``--repeats`` searches (the machine is shared; the best run is the
least disturbed one).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from sourcetrack.config import load_scenario
from sourcetrack.session.factory import tracker_context
from sourcetrack.trackers.base import make_tracker
from sourcetrack.trackers.candidate_regions import prepare_regions
from sourcetrack.trackers.candidate_selection import fill_candidates
from sourcetrack.trackers.kernel_tracker import KernelTracker
from sourcetrack.trackers.region_sums import binned_prefix_dd, rotated_span

ROOT = Path(__file__).resolve().parents[1]


def synthetic_hit(x: float, y: float, src: tuple[float, float], flow: tuple[float, float]) -> bool:
    """A steady Gaussian plume's above-threshold footprint: |crosswind| < 2σ(x) + 2.5 m,
    σ(x) = √(2·D·x/U) with D = 0.5 m²/s, up to 300 m downstream, plus a 5 m disc at ``src``."""
    dx, dy = x - src[0], y - src[1]
    if math.hypot(dx, dy) < 5.0:
        return True
    u = math.hypot(*flow)
    along = (dx * flow[0] + dy * flow[1]) / u
    cross = abs(dx * flow[1] - dy * flow[0]) / u
    return 0.0 < along < 300.0 and cross < 2.0 * math.sqrt(2.0 * 0.5 * along / u) + 2.5


def search(
    tracker,
    start,
    src,
    flow,
    updates: int,
    every_update: bool = True,
    speed_m_s: float = 2.0,
    checkpoint=None,
) -> dict:
    """One synthetic search; returns per-call times (s) and the final state.

    Runs all ``updates`` (no SCI stop) so that every search times the same number of calls.
    """
    t_upd = np.zeros(updates)
    t_sci = np.zeros(updates)
    t_est = np.zeros(updates)
    t_wp = np.zeros(updates)
    pos = np.array(start, dtype=float)
    tracker.reset(tuple(pos))
    clock = time.perf_counter
    hits = 0
    wp = None
    selected = np.zeros(updates, dtype=bool)
    for k in range(updates):
        hit = synthetic_hit(pos[0], pos[1], src, flow)
        hits += hit
        t0 = clock()
        tracker.update((float(pos[0]), float(pos[1])), 1.0 if hit else 0.0)
        t1 = clock()
        tracker.sci()
        t2 = clock()
        tracker.estimate()
        t3 = clock()
        if every_update or wp is None or float(np.hypot(*(wp - pos))) <= 2.0:
            wp = np.array(tracker.next_waypoint())
            selected[k] = True
        t4 = clock()
        t_upd[k], t_sci[k], t_est[k], t_wp[k] = t1 - t0, t2 - t1, t3 - t2, t4 - t3
        if checkpoint is not None and k % 50 == 25:
            checkpoint(tracker)
        step = wp - pos
        dist = float(np.hypot(*step))
        pos = pos + (step if dist <= speed_m_s else step * (speed_m_s / dist))
    return {
        "selected": selected,
        "update": t_upd,
        "sci": t_sci,
        "estimate": t_est,
        "next_waypoint": t_wp,
        "hits": hits,
        "estimate_xy": tracker.estimate(),
        "sci_m": tracker.sci().width_m,
    }


def stage_split(tr: KernelTracker, reps: int = 30) -> dict[str, float]:
    """Median µs of next_waypoint's stages on the tracker's current state."""
    g = tr.grid
    iy0, ix0 = g.cell_of(*tr.position_xy)
    q = tr._belief
    lx, ly = tr.last_hit_xy

    def cands():
        return fill_candidates(iy0, ix0, g.ny, g.nx, tr.half, tr._authors, tr._cand_iy, tr._cand_ix)

    n = cands()
    a_lo, b_lo = rotated_span(tr._cand_iy, tr._cand_ix, n, g.ny, g.nx, tr._authors)

    def table():
        binned_prefix_dd(q, a_lo, b_lo, tr._p_hi, tr._p_lo, tr._job.squares)

    def prep():
        prepare_regions(
            q,
            tr._p_hi,
            tr._p_lo,
            a_lo,
            b_lo,
            tr._cand_iy,
            tr._cand_ix,
            n,
            g.x0,
            g.y0,
            g.cell_m,
            lx,
            ly,
            tr._bearing,
            tr._w_hit,
            tr._lw_hit,
            tr.sigma_miss,
            tr._authors,
            tr._regular,
            tr._M,
            tr._S,
            tr._LS,
            tr._pc,
            tr._w,
            tr._lw,
            tr._vals,
            tr._lvals,
        )

    def divergence():
        tr.divergence.regions(tr._job, tr._kl)

    out = {}
    for name, f in (
        ("candidates", cands),
        ("mass table", table),
        ("regions", prep),
        ("divergence", divergence),
        ("next_waypoint (all)", tr.next_waypoint),
    ):
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            f()
            ts.append(time.perf_counter() - t0)
        out[name] = float(np.median(ts)) * 1e6
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default=str(ROOT / "scenarios" / "a.yaml"))
    ap.add_argument("--start", type=int, default=1)
    ap.add_argument("--updates", type=int, default=600)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--methods", nargs="+", default=["proposed", "cimb"])
    ap.add_argument(
        "--policy",
        choices=["every_update", "on_arrival"],
        default="every_update",
        help="re-select the waypoint after every update (default, the costlier) or on arrival",
    )
    args = ap.parse_args()

    sc = load_scenario(args.scenario)
    start = sc.start(args.start)
    src = tuple(sc.source.position)  # the synthetic sonde's, never the tracker's
    flow = tuple(sc.flow.velocity)
    print(
        f"scenario {sc.name}-{args.start}: start {start}, {args.updates} updates, "
        f"waypoint re-selected {args.policy.replace('_', ' ')}, best of {args.repeats}"
    )
    for method in args.methods:
        tr = make_tracker(method, tracker_context(sc, start), sc.tracker.params_for(method))
        every = args.policy == "every_update"
        search(tr, start, src, flow, 5)  # JIT warm-up (cached after the first run)
        runs = [search(tr, start, src, flow, args.updates, every) for _ in range(args.repeats)]
        totals = [
            sum(r[k].sum() for k in ("update", "sci", "estimate", "next_waypoint")) for r in runs
        ]
        best = runs[int(np.argmin(totals))]
        per = {k: best[k] for k in ("update", "next_waypoint", "sci", "estimate")}
        if not every:  # time only the calls that selected a waypoint
            per["next_waypoint"] = best["next_waypoint"][best["selected"]]
        core = best["update"] + best["next_waypoint"]  # per update, as the trial loop runs it
        total = float(min(totals))
        print(
            f"\n[{method}]  hits {best['hits']}/{args.updates}, final estimate "
            f"({best['estimate_xy'][0]:.1f}, {best['estimate_xy'][1]:.1f}) m, "
            f"SCI width {best['sci_m']:.1f} m, {int(best['selected'].sum())} waypoint selections"
        )
        for k, v in per.items():
            print(
                f"  {k:<14} mean {v.mean() * 1e6:8.1f} µs   median {np.median(v) * 1e6:8.1f} µs"
                f"   p95 {np.percentile(v, 95) * 1e6:8.1f} µs"
            )
        print(
            f"  update + next_waypoint: mean {core.mean() * 1e3:.3f} ms per update, "
            f"{core.sum():.3f} s per {args.updates}-update search"
        )
        print(
            f"  whole loop (with sci, estimate): {total:.3f} s  "
            f"(= {args.updates * sc.sonde.interval / total:.0f}× real time); "
            f"all repeats: {', '.join(f'{t:.3f}' for t in totals)} s"
        )
        splits: list[dict[str, float]] = []

        def sample(t, out=splits) -> None:
            out.append(stage_split(t))

        search(tr, start, src, flow, args.updates, every, checkpoint=sample)
        split = {k: float(np.mean([sp[k] for sp in splits])) for k in splits[0]}
        print(
            f"  next_waypoint stages (µs, mean over {len(splits)} states of a search): "
            + ", ".join(f"{k} {v:.0f}" for k, v in split.items())
        )
        if hasattr(tr.divergence, "last_order"):
            print(
                f"  last series order {tr.divergence.last_order}, "
                f"heavy cells {tr.divergence.last_heavy}"
            )


if __name__ == "__main__":
    main()
