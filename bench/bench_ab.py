"""This checkout's trials against another commit's, alternated trial by trial in one process.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_ab.py --base HEAD~3 \
        [--methods proposed,cimb,bessel] [--seeds 0,1,2] [--reps 4] [--plumes DIR]

A whole-command comparison (``farm-bench --vs``) pairs runs seconds apart; on a shared machine
whose speed moves by ±20 % within minutes that leaves a per-method speed-up of 5-10 % inside the
noise. Here both versions live in one process: the base commit's package is exported
(``git archive``) as ``sourcetrack_base`` into a cache directory, its imports renamed, and each
trial (a, b, c × both starts × ``--seeds``) runs ``--reps`` times, alternately with each
version (the order swapped every repetition), so that both see the same machine within
milliseconds. Per trial the best wall time of each version is kept; printed per method: the
median and range of the per-trial ratios (this checkout / base), the ratio of the sums, both
real-time factors, and how many trials gave the same result (every field but ``wall_s``).
The first call of each method is made before timing (numba's cache loads, or compiles the
base copy once: its cache is kept beside the copy). Not a test: nothing is asserted.
"""

from __future__ import annotations

import argparse
import importlib
import io
import re
import shutil
import subprocess
import sys
import tarfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CACHE = Path.home() / ".cache" / "sourcetrack" / "bench_ab"
_IMPORTS = re.compile(r"\bsourcetrack(?=[.\s])|\bsourcetrack$", re.MULTILINE)


def export_base(ref: str) -> Path:
    """A directory holding the package of commit ``ref`` as ``sourcetrack_base`` (cached)."""
    found = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--verify", f"{ref}^{{commit}}"],
                           capture_output=True, text=True)
    if found.returncode != 0:
        print(f"bench_ab: --base {ref!r} is not a commit of {REPO}", file=sys.stderr)
        sys.exit(2)
    sha = found.stdout.strip()
    root = CACHE / sha
    pkg = root / "sourcetrack_base"
    if not (pkg / "__init__.py").is_file():
        blob = subprocess.run(["git", "-C", str(REPO), "archive", sha, "sourcetrack"],
                              check=True, capture_output=True).stdout
        tmp = root / "sourcetrack_base.partial"
        shutil.rmtree(tmp, ignore_errors=True)  # what an interrupted export left
        shutil.rmtree(pkg, ignore_errors=True)
        with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
            for member in tar.getmembers():
                if member.isfile() and member.name.startswith("sourcetrack/"):
                    rel = member.name[len("sourcetrack/"):]
                    data = tar.extractfile(member).read()
                    if rel.endswith(".py"):
                        data = _IMPORTS.sub("sourcetrack_base", data.decode()).encode()
                    out = tmp / rel
                    out.parent.mkdir(parents=True, exist_ok=True)
                    out.write_bytes(data)
        tmp.rename(pkg)
    return root


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", required=True, help="the commit to compare with (any git ref)")
    ap.add_argument("--methods", default="proposed,cimb,bessel")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--reps", type=int, default=4)
    ap.add_argument("--plumes", default=str(REPO / "results" / "plumes"))
    args = ap.parse_args()
    sys.path.insert(0, str(export_base(args.base)))
    versions = {}
    for tag, pkg in (("this", "sourcetrack"), ("base", "sourcetrack_base")):
        config = importlib.import_module(f"{pkg}.config")
        store = importlib.import_module(f"{pkg}.sim.store")
        trial = importlib.import_module(f"{pkg}.trial")
        versions[tag] = (config.load_scenario, store.load_plume, trial.run_trial)
    from sourcetrack.config import load_scenario
    from sourcetrack.sim.store import ensure_plume

    methods = args.methods.split(",")
    seeds = [int(s) for s in args.seeds.split(",")]
    ratios: dict[str, list[float]] = {m: [] for m in methods}
    sums = {m: np.zeros(3) for m in methods}  # this, base, simulated seconds
    same = {m: 0 for m in methods}
    for name in "abc":
        path = REPO / "scenarios" / f"{name}.yaml"
        h5 = Path(ensure_plume(load_scenario(path), args.plumes))
        loaded = {tag: (load(path), plume(h5)) for tag, (load, plume, _) in versions.items()}

        def run(tag, start, method, seed, loaded=loaded):
            sc, field = loaded[tag]
            return versions[tag][2](sc, start, method, seed, field)

        for m in methods:
            run("this", 1, m, 0)
            run("base", 1, m, 0)
            for start in (1, 2):
                for seed in seeds:
                    walls: dict[str, list[float]] = {"this": [], "base": []}
                    results = {}
                    for rep in range(args.reps):
                        for tag in (("this", "base") if rep % 2 else ("base", "this")):
                            r = run(tag, start, m, seed)
                            walls[tag].append(r.wall_s)
                            results[tag] = {k: v for k, v in r.to_dict().items() if k != "wall_s"}
                    a, b = min(walls["this"]), min(walls["base"])
                    ratios[m].append(a / b)
                    sums[m] += (a, b, r.runtime_s)
                    same[m] += results["this"] == results["base"]
    print(f"this checkout against {args.base} (best of {args.reps} per trial, alternated)")
    print("| method | trials | this / base per trial, median (range) | ratio of sums | "
          "this × real time | base × real time | same result |")
    print("|---|---|---|---|---|---|---|")
    for m in methods:
        r = np.array(ratios[m])
        this_s, base_s, sim_s = sums[m]
        print(f"| {m} | {len(r)} | {np.median(r):.3f} ({r.min():.2f}–{r.max():.2f}) | "
              f"{this_s / base_s:.3f} | {sim_s / this_s:,.0f}× | {sim_s / base_s:,.0f}× | "
              f"{same[m]} of {len(r)} |")


if __name__ == "__main__":
    main()
