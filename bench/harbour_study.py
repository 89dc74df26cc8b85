"""The harbour study (issue 14): every registered method x start on scenarios/site/harbour.yaml,
and its table (docs/harbour.md).

One ``sourcetrack compare`` directory with a fixed number of trials per cell (``--trials``;
min = max: every cell the same count, no dynamic sampling; small, for a 2-core machine). The CLI
is resumable: a rerun reuses every finished trial. The table reads ``trials.csv``:

    .venv/bin/python bench/harbour_study.py --out results/site/study [--trials 6] [--jobs 2]
    .venv/bin/python bench/harbour_study.py --out results/site/study --report-only
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sourcetrack.trackers import available_methods, method_label  # noqa: E402

HARBOUR = "scenarios/site/harbour.yaml"


def run(out: Path, plumes: Path, trials: int, jobs: int) -> None:
    cmd = [str(Path(sys.executable).parent / "sourcetrack"), "compare", HARBOUR,
           "--methods", ",".join(available_methods()), "--out", str(out), "--plumes", str(plumes),
           "--jobs", str(jobs), "--min-trials", str(trials), "--min-successes", "0",
           "--max-trials", str(trials)]
    print(" ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, cwd=REPO)


def _number(text: str | None) -> float | None:
    """A CSV number; None when empty or NaN (a trial without a first hit)."""
    try:
        value = float(text) if text else math.nan
    except ValueError:
        return None
    return None if math.isnan(value) else value


def _mean(values: list[float]) -> str:
    return f"{statistics.fmean(values):.0f}" if values else "–"


def table(out: Path) -> str:
    rows = list(csv.DictReader(open(out / "trials.csv", newline="")))
    cells: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in rows:
        if r["status"] == "ok":
            cells[(r["method"], r["variant"])].append(r)
    variants = sorted({r["variant"] for r in rows}, key=lambda v: int(v.rsplit("-", 1)[1]))
    methods = [m for m in available_methods() if any(m == c[0] for c in cells)]
    errors = sum(r["status"] != "ok" for r in rows)
    lines = [
        "| method | start | trials | success | localised | time to stop (s, successes) "
        "| first hit (s, trials with one) | path (m, all trials) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m in methods:
        for v in variants:
            rs = cells.get((m, v), [])
            if not rs:
                continue
            ok = [r for r in rs if r["success"] == "True"]
            loc = [r for r in ok if r["localised"] == "True"]
            hits = [h for h in (_number(r.get("first_hit_s")) for r in rs) if h is not None]
            lines.append(
                f"| {method_label(m)} | {v.rsplit('-', 1)[1]} | {len(rs)} | {len(ok)} | "
                f"{len(loc)} | {_mean([float(r['runtime_s']) for r in ok])} | "
                f"{_mean(hits)} ({len(hits)}) | {_mean([float(r['path_m']) for r in rs])} |")
    lines.append("")
    lines.append(f"{len(rows)} trials, {errors} errored.")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("results/site/study"))
    ap.add_argument("--plumes", type=Path, default=Path("results/plumes"))
    ap.add_argument("--trials", type=int, default=6)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--table", type=Path, help="also write the table (markdown) here")
    a = ap.parse_args()
    if not a.report_only:
        run(a.out, a.plumes, a.trials, a.jobs)
    text = table(a.out)
    print(text)
    if a.table is not None:
        from sourcetrack.atomic import atomic_path

        with atomic_path(a.table) as tmp:
            Path(tmp).write_text(text + "\n")


if __name__ == "__main__":
    main()
