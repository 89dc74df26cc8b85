"""Exploration study (issue 12): every method x explore mode, on the paper's starts and the
hard starts, and the table of what exploration buys and costs.

Each study is one ``sourcetrack compare`` directory ``<out>/<set>-<mode>`` with a fixed number
of trials per cell (``--trials``; min = max, so every cell has the same count, no dynamic
sampling); the CLI is resumable, so rerunning reuses every finished trial. The table reads
``trials.csv`` and each trial's log (time to the first hit, path length):

    .venv/bin/python bench/exploration_study.py --out results/exploration [--jobs 2]
    .venv/bin/python bench/exploration_study.py --out results/exploration --report-only
    .venv/bin/python bench/exploration_study.py --study results/explore-cast-bc2   # one dir
"""

from __future__ import annotations

import argparse
import csv
import statistics
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sourcetrack.triallog import first_hit_s, read_trial_log  # noqa: E402

SETS = {
    "paper": ["scenarios/a.yaml", "scenarios/b.yaml", "scenarios/c.yaml"],
    "hard": ["scenarios/hard/a.yaml", "scenarios/hard/b.yaml", "scenarios/hard/c.yaml"],
    # the same starts on the puff plume (docs/puff.md): the turbulent-water measurement
    "turbulent": ["scenarios/turbulent/a.yaml", "scenarios/turbulent/b.yaml",
                  "scenarios/turbulent/c.yaml"],
    "hard_turbulent": ["scenarios/hard/turbulent/a.yaml", "scenarios/hard/turbulent/b.yaml",
                       "scenarios/hard/turbulent/c.yaml"],
}
MODES = ["none", "cast", "lawnmower", "spiral"]


def run(out: Path, sets: list[str], modes: list[str], methods: str, trials: int, jobs: int,
        extra: list[str]) -> None:
    for name in sets:
        for mode in modes:
            cmd = [str(REPO / ".venv/bin/sourcetrack"), "compare", *SETS[name],
                   "--methods", methods, "--set", f"search.explore={mode}", *extra,
                   "--out", str(out / f"{name}-{mode}"), "--jobs", str(jobs),
                   "--min-trials", str(trials), "--max-trials", str(trials)]
            print("+", " ".join(cmd), flush=True)
            subprocess.run(cmd, check=True, cwd=REPO, stdout=subprocess.DEVNULL)


def path_length_m(ts: dict[str, np.ndarray]) -> float:
    """Along the probe positions (one a sonde interval): the distance the boat covered."""
    return float(np.sum(np.hypot(np.diff(ts["x"]), np.diff(ts["y"]))))


def cells(study: Path) -> dict[tuple[str, str], list[dict]]:
    out: dict[tuple[str, str], list[dict]] = {}
    with open(study / "trials.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            if row["status"] != "ok":
                continue
            rec = {"success": row["success"] == "True", "localised": row["localised"] == "True",
                   "runtime_s": float(row["runtime_s"]), "first_hit_s": None, "path_m": None}
            if row["log"]:
                ts = read_trial_log(study / "trials" / row["log"]).timeseries
                rec["first_hit_s"], rec["path_m"] = first_hit_s(ts), path_length_m(ts)
            out.setdefault((row["variant"], row["method"]), []).append(rec)
    return out


def _med(values: list[float]) -> str:
    return f"{statistics.median(values):.0f}" if values else "–"


def table(studies: dict[str, Path]) -> str:
    lines = ["| variant | method | explore | n | first hit | median t first hit (s) | success "
             "| localised | false conv. | median t localise (s) | median path (m) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    rows = []
    for mode, study in studies.items():
        if not (study / "trials.csv").exists():
            continue
        for (variant, method), recs in cells(study).items():
            n = len(recs)
            hit = [r["first_hit_s"] for r in recs if r["first_hit_s"] is not None]
            loc = [r["runtime_s"] for r in recs if r["localised"]]
            false = sum(r["success"] and not r["localised"] for r in recs)
            paths = [r["path_m"] for r in recs if r["path_m"] is not None]
            rows.append((variant, method, MODES.index(mode) if mode in MODES else 9, (
                f"| {variant} | {method} | {mode} | {n} | {len(hit)}/{n} | {_med(hit)} "
                f"| {sum(r['success'] for r in recs)}/{n} | {len(loc)}/{n} "
                f"({100 * len(loc) / n:.0f} %) | {false} | {_med(loc)} | {_med(paths)} |")))
    lines += [r[3] for r in sorted(rows)]
    return "\n".join(lines) + "\n"


def compact(studies: dict[str, Path], methods: list[str]) -> str:
    """Localised / trials (first hits) per variant, method and mode: the README's table."""
    data: dict[tuple[str, str, str], str] = {}
    variants: list[str] = []
    for mode, study in studies.items():
        if not (study / "trials.csv").exists():
            continue
        for (variant, method), recs in cells(study).items():
            hits = sum(r["first_hit_s"] is not None for r in recs)
            loc = sum(r["localised"] for r in recs)
            data[(variant, method, mode)] = f"{loc} ({hits})"
            if variant not in variants:
                variants.append(variant)
    modes = list(studies)
    head = "| variant | " + " | ".join(f"{m} {mode}" for m in methods for mode in modes) + " |"
    lines = [head, "|---" * (1 + len(methods) * len(modes)) + "|"]
    for v in sorted(variants):
        lines.append(f"| {v} | " + " | ".join(data.get((v, m, mode), "–")
                                             for m in methods for mode in modes) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=REPO / "results/exploration")
    ap.add_argument("--sets", default="paper,hard")
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--methods", default="proposed,cimb,bessel")
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], help="extra FIELD=VALUE overrides")
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--study", type=Path, action="append", default=[],
                    help="just tabulate these study directories (label: the directory name)")
    args = ap.parse_args()
    if args.study:
        print(table({p.name: p for p in args.study}), end="")
        return
    sets, modes = args.sets.split(","), args.modes.split(",")
    extra = [a for s in args.set for a in ("--set", s)]
    if not args.report_only:
        run(args.out, sets, modes, args.methods, args.trials, args.jobs, extra)
    text = ""
    for name in sets:
        studies = {mode: args.out / f"{name}-{mode}" for mode in modes}
        text += (f"\n## {name} starts\n\nLocalised of the trials (trials with a first hit):"
                 f"\n\n{compact(studies, args.methods.split(','))}\n{table(studies)}")
    (args.out / "exploration.md").write_text(text.lstrip())
    print(text)


if __name__ == "__main__":
    main()
