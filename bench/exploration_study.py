"""Exploration study (issue 12): every method x explore mode, on the paper's starts and the
hard starts, and the table of what exploration buys and costs.

Each study is one ``sourcetrack compare`` directory ``<out>/<set>-<mode>`` with a fixed number
of trials per cell (``--trials``; min = max, so every cell has the same count, no dynamic
sampling); the CLI is resumable, so rerunning reuses every finished trial. The tables are the
report's (``sourcetrack.report.exploration``, the same cells ``sourcetrack report`` shows), read
from each study's trials.csv, the explore mode from its study.json:

    .venv/bin/python bench/exploration_study.py --out results/exploration [--jobs 2]
    .venv/bin/python bench/exploration_study.py --out results/exploration --report-only
    .venv/bin/python bench/exploration_study.py --study results/explore-cast-bc2 [--study ...]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sourcetrack.report.build import (  # noqa: E402
    load_config,
    load_trials,
    max_time_from_config,
    resolve_input,
)
from sourcetrack.report.exploration import (  # noqa: E402
    explore_cells,
    explore_rows,
    matrix_rows,
    pooled_rows,
)
from sourcetrack.report.sensitivity.study import Study, make_study  # noqa: E402
from sourcetrack.report.stats import add_method_labels  # noqa: E402
from sourcetrack.report.tables import markdown_table  # noqa: E402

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
        plumes: Path, extra: list[str]) -> None:
    cli = Path(sys.executable).with_name("sourcetrack")  # the CLI of this interpreter's venv
    for name in sets:
        for mode in modes:
            cmd = [str(cli), "compare", *SETS[name],
                   "--methods", methods, "--set", f"search.explore={mode}", *extra,
                   "--out", str(out / f"{name}-{mode}"), "--plumes", str(plumes),
                   "--jobs", str(jobs), "--min-trials", str(trials), "--max-trials", str(trials)]
            print("+", " ".join(cmd), flush=True)
            subprocess.run(cmd, check=True, cwd=REPO, stdout=subprocess.DEVNULL)


def read_study(path: Path) -> Study:
    """A study directory as the report reads it, labelled by the directory's name."""
    csv, study_dir = resolve_input(path)
    trials, errored, _ = load_trials(csv)
    config = load_config(study_dir)
    add_method_labels((config or {}).get("method_labels") or {})  # as the report does
    return make_study(study_dir.name, csv, study_dir, trials, len(errored), config,
                      max_time_from_config(config)[0])


def tables(paths: list[Path]) -> str:
    """The summed, compact and long tables of the studies (those that exist) in markdown."""
    studies = [read_study(p) for p in paths if (p / "trials.csv").exists()]
    if not studies:
        return "(no study yet)\n"
    cells = explore_cells(studies)
    methods = list(dict.fromkeys(c.method for c in cells))
    per_method = [markdown_table(*matrix_rows([c for c in cells if c.method == m]))
                  for m in methods]  # one narrow table a method: localised (first hits)
    return "\n".join([markdown_table(*pooled_rows(cells)), *per_method,
                      markdown_table(*explore_rows(cells))])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=REPO / "results/exploration")
    ap.add_argument("--sets", default="paper,hard")
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--methods", default="proposed,cimb,bessel")
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--plumes", type=Path, default=REPO / "results/plumes")
    ap.add_argument("--set", action="append", default=[], help="extra FIELD=VALUE overrides")
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--study", type=Path, action="append", default=[],
                    help="just tabulate these study directories (label: the directory name)")
    args = ap.parse_args()
    if args.study:
        print(tables(args.study), end="")
        return
    sets, modes = args.sets.split(","), args.modes.split(",")
    extra = [a for s in args.set for a in ("--set", s)]
    if not args.report_only:
        run(args.out, sets, modes, args.methods, args.trials, args.jobs, args.plumes, extra)
    text = ""
    for name in sets:
        studies = [args.out / f"{name}-{mode}" for mode in modes]
        text += f"\n## {name} starts\n\n{tables(studies)}"
    (args.out / "exploration.md").write_text(text.lstrip())
    print(text)


if __name__ == "__main__":
    main()
