"""Where one trial's compute time goes, per method, on one core.

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python bench/bench_trial_profile.py \
        [--methods proposed,cimb,bessel] [--seeds 0,1] [--reps 3] [--plumes DIR] [--cprofile]

Runs ``run_trial`` (no log) on every shipped variant (a-1 … c-2) for each method and seed and
prints, per method: wall time per update (ms) of the trial loop, the time of a 600-update trial
(600 × that mean, and the measured time-out trials when there are any), the real-time factor
(600 s of simulated search / that time), the same factor with the trial's set-up included (the
whole ``run_trial`` call: session, tracker and environment built, per trial), and a split into
vehicle (the environment advancing the boat) / sonde (its readings) / tracker.update /
tracker.sci / next_waypoint / rest of the loop. The totals come from unpatched runs (best of
``--reps``); the split from ``--reps`` more runs with timers wrapped around those five parts
(a few µs of overhead per update). ``--cprofile`` also prints the top functions of one b-2
trial.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time
from collections import defaultdict
from pathlib import Path

import sourcetrack.trial as trial_mod
from sourcetrack.config import load_scenario
from sourcetrack.sim.store import ensure_plume, load_plume
from sourcetrack.trial import run_trial

REPO = Path(__file__).resolve().parents[1]
VARIANTS = [(s, k) for s in "abc" for k in (1, 2)]
PARTS = ("vehicle", "sonde", "tracker.update", "tracker.sci", "next_waypoint")


def _timed(fn, key, acc):
    """``fn`` with its wall time added to ``acc[key]``."""
    clock = time.perf_counter

    def wrapper(*args, **kwargs):
        t0 = clock()
        out = fn(*args, **kwargs)
        acc[key] += clock() - t0
        return out

    return wrapper


class _Patched:
    """Context manager: time the trial loop's five parts (the environment's boat and sonde,
    the tracker's three calls) through the names ``run_trial`` builds them with."""

    def __init__(self, acc: dict[str, float]) -> None:
        self.acc = acc

    def __enter__(self):
        acc = self.acc
        clock = time.perf_counter
        self.saved = (trial_mod.SurveyEnv, trial_mod.build_session)
        env_cls, build = self.saved

        class TimedEnv(env_cls):
            def _advance_to(self, t_s):
                t0 = clock()
                super()._advance_to(t_s)
                acc["vehicle"] += clock() - t0

            def _read(self, probe_t, x, y):
                t0 = clock()
                out = super()._read(probe_t, x, y)
                acc["sonde"] += clock() - t0
                return out

        def session(*a, **k):
            s = build(*a, **k)
            t = s.tracker
            t.update = _timed(t.update, "tracker.update", acc)
            t.sci = _timed(t.sci, "tracker.sci", acc)
            t.next_waypoint = _timed(t.next_waypoint, "next_waypoint", acc)
            return s

        trial_mod.SurveyEnv, trial_mod.build_session = TimedEnv, session
        return self

    def __exit__(self, *exc):
        trial_mod.SurveyEnv, trial_mod.build_session = self.saved


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--methods", default="proposed,cimb,bessel")
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--plumes", default="/tmp/pl_prof")
    ap.add_argument("--cprofile", action="store_true")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    scen = {s: load_scenario(REPO / "scenarios" / f"{s}.yaml") for s in "abc"}
    plumes = {s: load_plume(ensure_plume(sc, args.plumes)) for s, sc in scen.items()}

    print(
        "| method | updates | ms/update | 600-update trial (s) | time-out trials (s) "
        "| real-time × | with set-up × | " + " | ".join(PARTS) + " | rest |"
    )
    print("|---" * (8 + len(PARTS)) + "|")
    for method in args.methods.split(","):
        jobs = [(s, k, seed) for s, k in VARIANTS for seed in seeds]
        run_trial(scen["a"], 1, method, 0, plumes["a"])  # warm-up (numba caches, imports)
        updates = 0
        wall = 0.0
        whole = 0.0  # the run_trial calls, set-up included
        timeouts: list[float] = []
        for s, k, seed in jobs:
            runs = []
            for _ in range(args.reps):
                t0 = time.perf_counter()
                r = run_trial(scen[s], k, method, seed, plumes[s])
                runs.append((time.perf_counter() - t0, r))
            best = min(runs, key=lambda x: x[1].wall_s)[1]
            updates += best.updates
            wall += best.wall_s
            whole += min(c for c, _ in runs)
            if not best.success:
                timeouts.append(best.wall_s)
        # Split: per trial, the timed run with the smallest total out of ``reps``.
        acc: dict[str, float] = defaultdict(float)
        patched_wall = 0.0
        for s, k, seed in jobs:
            runs = []
            for _ in range(args.reps):
                one: dict[str, float] = defaultdict(float)
                with _Patched(one):
                    runs.append((run_trial(scen[s], k, method, seed, plumes[s]).wall_s, one))
            wall_k, one = min(runs, key=lambda r: r[0])
            patched_wall += wall_k
            for part, v in one.items():
                acc[part] += v
        per_update = wall / updates
        trial_600 = 600 * per_update
        split = [acc[p] / updates * 1e3 for p in PARTS]
        rest = (patched_wall - sum(acc.values())) / updates * 1e3
        to = f"{min(timeouts):.3f}–{max(timeouts):.3f} (n={len(timeouts)})" if timeouts else "—"
        with_setup = 600 * whole / updates
        print(
            f"| {method} | {updates} | {per_update * 1e3:.3f} | {trial_600:.3f} | {to} "
            f"| {600.0 / trial_600:.0f} | {600.0 / with_setup:.0f} | "
            + " | ".join(f"{v:.3f}" for v in split)
            + f" | {rest:.3f} |"
        )
    print(
        "\nsplit columns: ms per update (timed run, includes wrapper overhead); "
        "real-time × = 600 s / (600 × ms per update); with set-up: the whole run_trial call "
        "(best of --reps) per update instead"
    )

    if args.cprofile:
        for method in args.methods.split(","):
            pr = cProfile.Profile()
            pr.enable()
            run_trial(scen["b"], 2, method, 0, plumes["b"])
            pr.disable()
            print(f"\n## cProfile, b-2 seed 0, {method}")
            pstats.Stats(pr).sort_stats("tottime").print_stats(12)


if __name__ == "__main__":
    main()
