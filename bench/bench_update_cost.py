"""Per-update cost of whole trials, per method, one core: this checkout against another.

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python bench/bench_update_cost.py \
        [--methods bessel,proposed,cimb] [--variants b-2,a-1] [--seeds 0,1,2] [--rounds 5] \
        [--vs OTHER_CHECKOUT] [--parts] [--log] [--plumes DIR]

Each round starts one fresh process per checkout (this one, then ``--vs``'s: A B A B …, so a
drifting machine speed hits both alike). A process runs one warm-up trial per method (numba's
cache load and the per-process tables are not what is measured), then ``run_trial`` (no log)
once per variant and seed: tracker and environment construction are inside the timed call.
Printed per method and checkout, as the median over rounds: µs of wall time per update, the
same in CPU time (steadier on a shared machine), ms for a 600-update trial at that rate, and
the real-time factor of a 600 s trial at the wall and at the CPU rate (600 s over 600 updates'
time); with ``--vs`` the ratio A/B of the wall figures, pair by pair. ``--parts`` (this
checkout only) splits one round into env.step, tracker.update, tracker.sci,
tracker.next_waypoint and the rest of the loop, with timers wrapped around those calls (a few
tenths of a µs each). ``--log``: every timed trial writes its log (to a temporary file), as a
study's trials do; the times then include the log's per-update record and its file.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _worker(args: argparse.Namespace) -> None:
    """Measure in this process (sourcetrack from PYTHONPATH) and print one JSON line."""
    from sourcetrack.config import load_scenario
    from sourcetrack.sim.store import ensure_plume, load_plume
    from sourcetrack.trial import run_trial

    variants = []
    for v in args.variants.split(","):
        name, start = v.rsplit("-", 1)
        sc = load_scenario(REPO / "scenarios" / f"{name}.yaml")
        variants.append((sc, int(start), load_plume(Path(ensure_plume(sc, args.plumes)))))
    seeds = [int(s) for s in args.seeds.split(",")]
    log_dir = Path(tempfile.mkdtemp(prefix="bench-update-cost-")) if args.log else None
    log_path = None if log_dir is None else log_dir / "trial.h5"
    out = {}
    for method in args.methods.split(","):
        run_trial(variants[0][0], variants[0][1], method, 99, variants[0][2],
                  log_path=log_path)  # warm-up
        wall = cpu = 0.0
        updates = 0
        sim_s = 0.0
        for sc, start, field in variants:
            for seed in seeds:
                w0, c0 = time.perf_counter(), time.process_time()
                r = run_trial(sc, start, method, seed, field, log_path=log_path)
                wall += time.perf_counter() - w0
                cpu += time.process_time() - c0
                updates += r.updates
                sim_s += r.runtime_s
        out[method] = {"wall_s": wall, "cpu_s": cpu, "updates": updates, "sim_s": sim_s}
    if log_dir is not None:
        shutil.rmtree(log_dir, ignore_errors=True)
    print(json.dumps(out))


def _parts(args: argparse.Namespace) -> dict[str, dict[str, float]]:
    """One round in this process with timers around the loop's calls: µs per update each."""
    import sourcetrack.trial as trial_mod
    from sourcetrack.config import load_scenario
    from sourcetrack.sim.store import ensure_plume, load_plume

    acc: dict[str, float] = defaultdict(float)

    def timed(obj, name, key):
        fn = getattr(obj, name)
        clock = time.perf_counter

        def wrapper(*a, **k):
            t0 = clock()
            r = fn(*a, **k)
            acc[key] += clock() - t0
            return r

        setattr(obj, name, wrapper)

    env_cls, build = trial_mod.SurveyEnv, trial_mod.build_session

    def env_factory(*a, **k):
        env = env_cls(*a, **k)
        timed(env, "step", "env.step")
        return env

    def session_factory(*a, **k):
        session = build(*a, **k)
        for name in ("update", "sci", "next_waypoint"):
            timed(session.tracker, name, f"tracker.{name}")
        return session

    trial_mod.SurveyEnv, trial_mod.build_session = env_factory, session_factory
    result = {}
    try:
        for method in args.methods.split(","):
            updates = 0
            total = 0.0
            sums: dict[str, float] = defaultdict(float)
            for v in args.variants.split(","):
                name, start = v.rsplit("-", 1)
                sc = load_scenario(REPO / "scenarios" / f"{name}.yaml")
                field = load_plume(Path(ensure_plume(sc, args.plumes)))
                trial_mod.run_trial(sc, int(start), method, 99, field)
                for seed in (int(s) for s in args.seeds.split(",")):
                    acc.clear()
                    t0 = time.perf_counter()
                    r = trial_mod.run_trial(sc, int(start), method, seed, field)
                    total += time.perf_counter() - t0
                    updates += r.updates
                    for k, t in acc.items():
                        sums[k] += t
            parts = {k: t / updates * 1e6 for k, t in sums.items()}
            parts["rest"] = total / updates * 1e6 - sum(parts.values())
            result[method] = parts
    finally:
        trial_mod.SurveyEnv, trial_mod.build_session = env_cls, build
    return result


def _run(checkout: Path, args: argparse.Namespace) -> dict:
    env = {**os.environ, "PYTHONPATH": str(checkout), "OMP_NUM_THREADS": "1",
           "NUMBA_NUM_THREADS": "1"}
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--methods", args.methods,
           "--variants", args.variants, "--seeds", args.seeds, "--plumes", str(args.plumes),
           *(["--log"] if args.log else [])]
    done = subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--methods", default="bessel,proposed,cimb")
    ap.add_argument("--variants", default="b-2", help="scenario-start list, e.g. a-1,b-2")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--vs", type=Path, default=None, help="another checkout to compare with")
    ap.add_argument("--parts", action="store_true")
    ap.add_argument("--log", action="store_true", help="the timed trials write their logs")
    ap.add_argument("--plumes", type=Path, default=REPO / "results" / "plumes")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        _worker(args)
        return
    load0 = os.getloadavg()[0]
    checkouts = [("A", REPO)] + ([("B", args.vs.resolve())] if args.vs else [])
    rows: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for _ in range(args.rounds):
        for label, path in checkouts:
            for method, r in _run(path, args).items():
                rows[(label, method)].append(r)
    load = os.getloadavg()[0]
    print(f"variants {args.variants}, seeds {args.seeds}, {args.rounds} rounds, "
          f"load average {load0:.2f} at the start, {load:.2f} at the end")
    print(f"{'method':24s} {'run':3s} {'wall µs/upd':>11s} {'cpu µs/upd':>10s} "
          f"{'ms/600 upd':>10s} {'× real time':>11s} {'(cpu)':>7s} {'A/B':>6s}")
    for method in args.methods.split(","):
        walls = {}
        for label, _path in checkouts:
            rs = rows[(label, method)]
            wall = [r["wall_s"] / r["updates"] * 1e6 for r in rs]
            cpu = [r["cpu_s"] / r["updates"] * 1e6 for r in rs]
            walls[label] = wall
            w = statistics.median(wall)
            ratio = ""
            if label == "B":
                pairs = zip(walls["A"], wall, strict=True)
                ratio = f"{statistics.median(a / b for a, b in pairs):.2f}"
            c = statistics.median(cpu)
            print(f"{method:24s} {label:3s} {w:11.1f} {c:10.1f} {w * 600 / 1e3:10.1f} "
                  f"{1e6 / w:11.0f} {1e6 / c:7.0f} {ratio:>6s}")
    for label, path in checkouts:
        print(f"  {label}: {path}")
    if args.parts:
        print("\nsplit (this checkout, µs per update, one round):")
        for method, parts in _parts(args).items():
            print(f"  {method:24s} " + "  ".join(f"{k} {v:.1f}" for k, v in parts.items()))


if __name__ == "__main__":
    main()
