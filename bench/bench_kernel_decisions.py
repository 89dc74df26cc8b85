"""The kernel methods' decision (``next_waypoint``) replayed on the beliefs of real trials.

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python bench/bench_kernel_decisions.py \
        [--methods proposed,cimb] [--every 4] [--reps 3] [--plumes DIR] \
        [--save FILE | --check FILE]

Runs scenario a, b and c from both starts (seed 0) with each method, keeps the tracker's state
(belief, position, last hit, flow) at every ``--every``-th decision, then times the decision
alone (as ``next_waypoint`` makes it, CIMB pruning the candidates that cannot win) on those
states: CPU time (``time.process_time``, less disturbed than the wall clock on
a shared machine), best of ``--reps`` per trial, printed per trial and as the mean per
decision, with the share of decisions that have edge-band candidates (the authors' rule; their
region data come from cached flood fills). ``--save FILE`` writes the winner, the information
gains and the divergences of every replayed decision; ``--check FILE`` compares them, bit for
bit, with a saved run (of an earlier version, say) and prints how many decisions differ, how
many winners differ, and the largest change of a gain relative to its decision's largest gain:
a speed-up that keeps every sum's operations prints 0 differing decisions, one that reorders
sums should print 0 differing winners. Not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from sourcetrack.config import load_scenario
from sourcetrack.session.factory import build_session
from sourcetrack.sim.store import ensure_plume, load_plume
from sourcetrack.trackers.kernel_tracker import KernelTracker
from sourcetrack.trial import run_trial

REPO = Path(__file__).resolve().parents[1]


def record(method: str, scenario: str, start: int, every: int, plumes: str) -> list[tuple]:
    """The tracker's state before every ``every``-th decision of one trial (seed 0)."""
    sc = load_scenario(REPO / "scenarios" / f"{scenario}.yaml")
    field = load_plume(ensure_plume(sc, plumes))
    states: list[tuple] = []
    original = KernelTracker.next_waypoint

    def keep(self):
        if self.updates % every == 0:
            states.append((self._belief.copy(), self.position_xy, self.last_hit_xy,
                           self.flow_velocity))  # fmt: skip
        return original(self)

    KernelTracker.next_waypoint = keep
    try:
        run_trial(sc, start, method, 0, field)
    finally:
        KernelTracker.next_waypoint = original
    return states


def replay(method: str, scenario: str, states: list[tuple], reps: int):
    """(best CPU seconds over the states, band decisions, per-state winner / IG / KL, how
    many pruned decisions picked another winner than scoring every candidate)."""
    sc = load_scenario(REPO / "scenarios" / f"{scenario}.yaml")
    tracker = build_session(sc, sc.start(1), method).tracker
    best = np.inf
    outputs = []
    band = mismatch = 0
    for rep in range(reps):
        spent = 0.0
        for belief, position, last_hit, flow in states:
            tracker._belief[:] = belief
            tracker.position_xy, tracker.last_hit_xy = position, last_hit
            tracker.orient(flow)
            t0 = time.process_time()
            k = tracker._evaluate(prune=True)  # what next_waypoint runs
            spent += time.process_time() - t0
            if rep == 0:
                k_full = tracker._evaluate()  # every candidate scored, for --save / --check
                mismatch += int(k != k_full)
                n = tracker._job.n
                band += int(not tracker._regular[:n].all())
                outputs.append((k_full, tracker._ig[:n].copy(), tracker._kl[:n].copy()))
        best = min(best, spent)
    return best, band, outputs, mismatch


def _same(a: np.ndarray | None, b: np.ndarray) -> bool:
    return a is not None and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--methods", default="proposed,cimb")
    ap.add_argument("--every", type=int, default=4)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--plumes", default=str(REPO / "results" / "plumes"))
    ap.add_argument("--save", type=Path)
    ap.add_argument("--check", type=Path)
    args = ap.parse_args()
    saved = {}
    reference = dict(np.load(args.check)) if args.check else None
    differ = winners = pruned_differ = 0
    worst = 0.0  # largest |Δ IG| / max IG of one decision
    print("| method | trial | decisions | with band | µs per decision (CPU) |")
    print("|---|---|---|---|---|")
    for method in args.methods.split(","):
        total_s, total_n = 0.0, 0
        for scenario in "abc":
            for start in (1, 2):
                states = record(method, scenario, start, args.every, args.plumes)
                replay(method, scenario, states[:2], 1)  # compiled kernels loaded
                spent, band, outputs, mismatch = replay(method, scenario, states, args.reps)
                pruned_differ += mismatch
                total_s += spent
                total_n += len(states)
                print(f"| {method} | {scenario}-{start} | {len(states)} | {band} "
                      f"| {spent / len(states) * 1e6:.1f} |")  # fmt: skip
                for i, (k, ig, kl) in enumerate(outputs):
                    key = f"{method}/{scenario}-{start}/{i}"
                    saved[f"{key}/k"] = np.array(k)
                    saved[f"{key}/ig"] = ig
                    saved[f"{key}/kl"] = kl
                    if reference is not None:
                        differ += not all(
                            _same(reference.get(f"{key}/{part}"), saved[f"{key}/{part}"])
                            for part in ("k", "ig", "kl")
                        )  # fmt: skip
                        ref_k, ref_ig = reference.get(f"{key}/k"), reference.get(f"{key}/ig")
                        winners += ref_k is None or int(ref_k) != k
                        if ref_ig is not None and ref_ig.shape == ig.shape:
                            scale = float(np.max(np.abs(ref_ig))) or 1.0
                            worst = max(worst, float(np.max(np.abs(ig - ref_ig))) / scale)
        print(f"| {method} | all | {total_n} | | {total_s / total_n * 1e6:.1f} |")
    print(f"\npruned decisions (next_waypoint's) whose winner differs from scoring every "
          f"candidate: {pruned_differ}")  # fmt: skip
    if args.save:
        np.savez(args.save, **saved)
    if reference is not None:
        print(f"\ndecisions whose winner, information gains or divergences differ from "
              f"{args.check}: {differ}; whose winner differs: {winners}; largest change of "
              f"an information gain, relative to the decision's largest: {worst:.2e}")  # fmt: skip


if __name__ == "__main__":
    main()
