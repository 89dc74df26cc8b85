"""`make bench`: every benchmark script in turn, one core each (figures go to stdout)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SCRIPTS = ["bench_goals.py", "bench_plume.py", "bench_plume.py --codecs", "bench_puff.py",
           "bench_trackers.py", "bench_bessel.py", "bench_trials.py",
           "bench_update_cost.py --rounds 3 --methods bessel,proposed,cimb --parts",
           "bench_scaling.py --seeds 0,1 --reps 2"]


def main() -> int:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    status = 0
    for name in SCRIPTS:
        print(f"\n=== {name}", flush=True)
        script, *args = name.split()
        status |= subprocess.call([sys.executable, str(HERE / script), *args], env=env)
    return status


if __name__ == "__main__":
    sys.exit(main())
