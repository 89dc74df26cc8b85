"""Success and error of every method on every shipped variant, under both guidance policies.

    OMP_NUM_THREADS=1 NUMBA_NUM_THREADS=1 .venv/bin/python bench/bench_trials.py \
        [--seeds 4] [--methods proposed,cimb,bessel] [--policies on_arrival,every_update] [--jobs 2]

Seeds are 0..N-1 (the same for every method). Prints one markdown table per policy and the
per-update and per-trial wall times (compute only, plume loading excluded).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from sourcetrack.config import load_scenario, parse_overrides, with_overrides
from sourcetrack.sim.store import ensure_plume, load_plume

REPO = Path(__file__).resolve().parents[1]
_PLUMES: dict[str, object] = {}


def _one(args):
    from sourcetrack.trial import run_trial

    scenario_path, plumes_dir, start, method, seed, policy, overrides = args
    sc = with_overrides(load_scenario(scenario_path), {"guidance.policy": policy, **overrides},
                        path=str(scenario_path))
    if sc.name not in _PLUMES:
        _PLUMES[sc.name] = load_plume(ensure_plume(sc, plumes_dir))
    r = run_trial(sc, start, method, seed, _PLUMES[sc.name])
    return policy, method, r.variant, seed, r.success, r.error_m, r.runtime_s, r.updates, r.wall_s


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--methods", default="proposed,cimb,bessel")
    ap.add_argument("--policies", default="on_arrival,every_update")
    ap.add_argument("--scenarios", default="a,b,c")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--plumes", default=None)
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="override a scenario field, e.g. vehicle.launch_plume_age=120")
    args = ap.parse_args()
    overrides = parse_overrides(args.set)
    plumes = Path(args.plumes or tempfile.mkdtemp(prefix="sourcetrack-bench-"))
    paths = [REPO / "scenarios" / f"{n}.yaml" for n in args.scenarios.split(",")]
    for p in paths:
        ensure_plume(load_scenario(p), plumes)
    tasks = [
        (p, plumes, k, m, seed, pol, overrides)
        for pol in args.policies.split(",")
        for m in args.methods.split(",")
        for p in paths
        for k in (1, 2)
        for seed in range(args.seeds)
    ]
    with ProcessPoolExecutor(max_workers=args.jobs) as ex:
        rows = list(ex.map(_one, tasks, chunksize=1))
    variants = sorted({r[2] for r in rows})
    for pol in args.policies.split(","):
        extra = "".join(f", {k} = {v}" for k, v in overrides.items())
        print(f"\n### guidance = {pol} (seeds 0..{args.seeds - 1}{extra})\n")
        print("| method | " + " | ".join(variants) + " | overall | median error |")
        print("|---" * (len(variants) + 3) + "|")
        for m in args.methods.split(","):
            cells, all_ok = [], []
            for v in variants:
                sel = [r for r in rows if r[0] == pol and r[1] == m and r[2] == v]
                ok = [r for r in sel if r[4]]
                all_ok += [r[4] for r in sel]
                err = f"{statistics.mean(r[5] for r in ok):.1f} m" if ok else "–"
                rt = statistics.mean(r[6] for r in sel)
                cells.append(f"{len(ok)}/{len(sel)}, {err}, {rt:.0f} s")
            errs = [r[5] for r in rows if r[0] == pol and r[1] == m and r[4]]
            med = f"{statistics.median(errs):.2f} m" if errs else "–"
            rate = f"{sum(all_ok)}/{len(all_ok)} ({100 * sum(all_ok) / len(all_ok):.0f}%)"
            print(f"| {m} | " + " | ".join(cells) + f" | {rate} | {med} |")
        print("\ncell: successes/trials, mean error of successes, mean runtime (failures = 600 s)")
        for m in args.methods.split(","):
            sel = [r for r in rows if r[0] == pol and r[1] == m]
            per_update = sum(r[8] for r in sel) / sum(r[7] for r in sel)
            full = [r[8] for r in sel if r[7] >= 600]
            full_s = f"{statistics.mean(full):.3f} s" if full else "n/a (none ran 600 s)"
            print(f"- {m}: {1e3 * per_update:.3f} ms per update; mean wall of a 600 s trial "
                  f"{full_s}; mean wall per trial {statistics.mean(r[8] for r in sel):.3f} s")


if __name__ == "__main__":
    main()
