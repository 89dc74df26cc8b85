"""Wall time of one trial on the harbour (land, tidal potential flow) against open water
(scenario a), interleaved pairs, and where a harbour trial's time goes (cProfile, top lines).

    .venv/bin/python bench/bench_harbour_trial.py [--plumes results/plumes] [--pairs 5]

Both plumes must be in --plumes (``sourcetrack simulate scenarios/a.yaml
scenarios/site/harbour.yaml``). Report the load (uptime) beside the figures.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sourcetrack.config import load_scenario  # noqa: E402
from sourcetrack.sim.store import ensure_plume, load_plume  # noqa: E402
from sourcetrack.trial import run_trial  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plumes", type=Path, default=REPO / "results" / "plumes")
    ap.add_argument("--pairs", type=int, default=5)
    ap.add_argument("--method", default="proposed")
    a = ap.parse_args()
    cases = {}
    for name, path in (("open water (a-1)", "scenarios/a.yaml"),
                       ("harbour (harbour-1)", "scenarios/site/harbour.yaml")):
        sc = load_scenario(REPO / path)
        cases[name] = (sc, load_plume(ensure_plume(sc, a.plumes)))
    for sc, plume in cases.values():  # compile and warm caches
        run_trial(sc, 1, a.method, 0, plume)
    walls: dict[str, list[float]] = {n: [] for n in cases}
    updates: dict[str, int] = {}
    for seed in range(a.pairs):
        for name, (sc, plume) in cases.items():
            t0 = time.perf_counter()
            r = run_trial(sc, 1, a.method, seed, plume)
            walls[name].append(time.perf_counter() - t0)
            updates[name] = r.updates
    for name, w in walls.items():
        print(f"{name}: {a.method}, median {statistics.median(w) * 1e3:.0f} ms per trial "
              f"(min {min(w) * 1e3:.0f}, max {max(w) * 1e3:.0f}; {len(w)} seeds; "
              f"{updates[name]} updates in the last)")
    sc, plume = cases["harbour (harbour-1)"]
    prof = cProfile.Profile()
    prof.runcall(run_trial, sc, 1, a.method, 0, plume)
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("cumulative").print_stats(14)
    print(out.getvalue())


if __name__ == "__main__":
    main()
