"""Fidelity sweep: how the study's results depend on guidance policy, sonde interval and plume.

Why it exists: the paper's numbers depend on details it does not state (when a new waypoint is
issued, how often the sonde is read, how the authors' compute-bound loop used its probes), and
our plume is a calibrated stand-in for the paper's OpenFOAM frames. This script runs one full
``sourcetrack compare`` study (paper's sampling rule, default seed) for every configuration of

    plume (ours: scenarios/{a,b,c}.yaml; paper: scenarios/paper/{a,b,c}.yaml)
      x guidance.policy (every_update, on_arrival) x sonde.interval (0.2, 0.5, 1, 2 s)
    + tracker.update_mode=newest_probe, tracker.compute_time=0.2 (every_update, 1 s), per plume

and writes the success / localised / false-convergence tables to ``<out>/fidelity_sweep.md``.
Each study is its own directory ``<out>/<plume>-<policy>-<interval>s[-newest]``; the CLI is
resumable, so rerunning the script reuses every finished trial.

    .venv/bin/python bench/fidelity_sweep.py --out results/fidelity-sweep [--jobs 2]
    .venv/bin/python bench/fidelity_sweep.py --report-only      # tables from what is on disk
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PLUMES = {
    "paper": ("scenarios/paper/a.yaml", "scenarios/paper/b.yaml", "scenarios/paper/c.yaml"),
    "ours": ("scenarios/a.yaml", "scenarios/b.yaml", "scenarios/c.yaml"),
}
POLICIES = ("every_update", "on_arrival")
INTERVALS = ("0.2", "0.5", "1", "2")
METHODS = ("proposed", "cimb", "bessel")
METHOD_LABELS = {"proposed": "Proposed", "cimb": "CIMB", "bessel": "Bessel"}
# The variants the issue asks about, per plume (the paper's scenario names carry "_paper").
FOCUS_VARIANTS = {"ours": ("b-2", "c-2"), "paper": ("b_paper-2", "c_paper-2")}
NEWEST_SETS = ("tracker.update_mode=newest_probe", "tracker.compute_time=0.2")


@dataclass(frozen=True)
class Config:
    """One study of the sweep."""

    plume: str
    policy: str
    interval: str
    newest: bool = False

    @property
    def name(self) -> str:
        return f"{self.plume}-{self.policy}-{self.interval}s" + ("-newest" if self.newest else "")

    @property
    def overrides(self) -> tuple[str, ...]:
        sets = (f"guidance.policy={self.policy}", f"sonde.interval={self.interval}")
        return sets + (NEWEST_SETS if self.newest else ())


def grid(plumes: Sequence[str]) -> list[Config]:
    """Every configuration, the most important first: the new defaults (every_update, 1 s) on
    the paper's plume, then the same on ours, then newest_probe, then the rest."""
    first = [Config(p, "every_update", "1") for p in plumes]
    newest = [Config(p, "every_update", "1", newest=True) for p in plumes]
    rest = [
        Config(p, pol, iv)
        for p in plumes
        for pol in POLICIES
        for iv in INTERVALS
        if Config(p, pol, iv) not in first
    ]
    return first + newest + rest


def compare_command(exe: str, cfg: Config, out: Path, plumes: Path, jobs: int) -> list[str]:
    cmd = [exe, "compare", *(str(REPO / s) for s in PLUMES[cfg.plume])]
    cmd += ["--out", str(out / cfg.name), "--plumes", str(plumes), "--jobs", str(jobs)]
    for s in cfg.overrides:
        cmd += ["--set", s]
    return cmd


# --------------------------------------------------------------------------- tables


@dataclass
class Cell:
    """Counts of one (method, variant) or one method over all variants."""

    n: int = 0  # trials that ran to an outcome (status ok)
    errors: int = 0
    success: int = 0
    localised: int = 0
    false_conv: int = 0  # success and not localised
    no_hit: int = 0  # hits == 0
    no_hit_success: int = 0

    def add(self, row: dict[str, str]) -> None:
        if row["status"] != "ok":
            self.errors += 1
            return
        self.n += 1
        success, localised = row["success"] == "True", row["localised"] == "True"
        hits = int(row["hits"]) if row["hits"] else 0
        self.success += success
        self.localised += localised
        self.false_conv += success and not localised
        self.no_hit += hits == 0
        self.no_hit_success += success and hits == 0


@dataclass
class Study:
    cfg: Config
    rows: list[dict[str, str]]
    wall_s: float | None  # summed over the compare runs in study.json that ran any trial
    cells: dict[tuple[str, str], Cell] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for row in self.rows:
            self.cells.setdefault((row["method"], row["variant"]), Cell()).add(row)

    def variants(self) -> list[str]:
        return sorted({v for _, v in self.cells})

    def methods(self) -> list[str]:
        found = {m for m, _ in self.cells}
        return [m for m in METHODS if m in found] + sorted(found - set(METHODS))

    def total(self, method: str) -> Cell:
        t = Cell()
        for (m, _), c in self.cells.items():
            if m == method:
                for name in vars(t):
                    setattr(t, name, getattr(t, name) + getattr(c, name))
        return t

    def overall(self, method: str, attr: str = "success") -> float:
        """Paper-style Overall: unweighted mean over variants of the per-variant rate."""
        rates = [getattr(c, attr) / c.n for (m, _), c in self.cells.items() if m == method and c.n]
        return 100.0 * sum(rates) / len(rates) if rates else float("nan")


def load_study(out: Path, cfg: Config) -> Study | None:
    d = out / cfg.name
    try:
        with (d / "trials.csv").open(newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except FileNotFoundError:
        return None
    wall: float | None = None
    try:
        meta = json.loads((d / "study.json").read_text(encoding="utf-8"))
        runs = [*meta.get("earlier_runs", []), meta.get("run") or {}]
        wall = sum(float(r.get("wall_s") or 0.0) for r in runs if r.get("executed"))
    except (OSError, ValueError):
        pass
    return Study(cfg, rows, wall)


def pct(k: int, n: int) -> str:
    return f"{k}/{n} ({100.0 * k / n:.0f}%)" if n else f"{k}/0"


def md_table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def summary_table(studies: Sequence[Study]) -> list[str]:
    header = ["plume", "policy", "interval", *(METHOD_LABELS.get(m, m) for m in METHODS)]
    header += ["errors", "wall (s)"]
    rows = []
    for s in studies:
        cells = []
        for m in METHODS:
            t = s.total(m)
            cells.append(
                f"{s.overall(m):.0f} / {s.overall(m, 'localised'):.0f} / {t.false_conv}"
                if t.n
                else "-"
            )
        iv = f"{s.cfg.interval} s" + (" newest_probe" if s.cfg.newest else "")
        errors = sum(s.total(m).errors for m in s.methods())
        wall = f"{s.wall_s:.0f}" if s.wall_s is not None else "?"
        rows.append([s.cfg.plume, s.cfg.policy, iv, *cells, str(errors), wall])
    return md_table(header, rows)


def study_table(s: Study) -> list[str]:
    header = ["method", "success", "localised", "false conv.", "no-hit trials", "Overall", "errors"]
    rows = []
    for m in s.methods():
        t = s.total(m)
        rows.append(
            [
                METHOD_LABELS.get(m, m),
                pct(t.success, t.n),
                f"{t.localised}/{t.n}",
                str(t.false_conv),
                str(t.no_hit),
                f"{s.overall(m):.1f}%",
                str(t.errors),
            ]
        )
    return md_table(header, rows)


def focus_table(studies: Sequence[Study]) -> list[str]:
    header = ["configuration", "variant", *(METHOD_LABELS.get(m, m) for m in METHODS)]
    rows = []
    for s in studies:
        for v in FOCUS_VARIANTS.get(s.cfg.plume, ()):
            cells = []
            for m in METHODS:
                c = s.cells.get((m, v))
                cells.append(
                    f"{pct(c.success, c.n)}, loc {c.localised}, FC {c.false_conv}, 0-hit {c.no_hit}"
                    if c
                    else "-"
                )
            rows.append([s.cfg.name, v, *cells])
    return md_table(header, rows)


def anomalies(studies: Sequence[Study]) -> list[str]:
    """Plain statements of what looks wrong, one line per (study, variant, method): errored
    trials, successes without a single hit, localised trials that are not successes."""
    found: dict[tuple[str, str, str, str], list[dict[str, str]]] = {}
    for s in studies:
        for row in s.rows:
            if row["status"] != "ok":
                kind = f"status {row['status']}"
            elif row["success"] == "True" and row["hits"] in ("", "0"):
                kind = "success with 0 hits"
            elif row["localised"] == "True" and row["success"] != "True":
                kind = "localised but not a success"
            else:
                continue
            found.setdefault((s.cfg.name, row["variant"], row["method"], kind), []).append(row)
    lines = []
    for (name, variant, method, kind), rows in found.items():
        trials = ",".join(r["trial"] for r in rows)
        errs = [float(r["error_m"]) for r in rows if r["error_m"] not in ("", "nan")]
        detail = f", error_m {min(errs):.0f}-{max(errs):.0f}" if errs else ""
        msgs = {r["message"] for r in rows if r["message"]}
        detail += f", {'; '.join(sorted(msgs))}" if msgs else ""
        lines.append(f"- {name} {variant} {method}: {kind}, trials #{trials}{detail}")
    return lines or ["- none"]


def report(studies: Sequence[Study], missing: Sequence[Config]) -> str:
    out = [
        "# Fidelity sweep",
        "",
        "One `sourcetrack compare` study per configuration (the paper's sampling rule, seed 0).",
        "Summary cells: Overall success % / Overall localised % / false convergences (count);",
        "Overall = unweighted mean of the per-variant rates (as the paper's Overall). A false",
        "convergence is a success by the SCI rule whose estimate is outside",
        "scoring.localised_radius. Wall = the study's compare runs that ran trials (study.json),",
        "plume preparation excluded (the plumes are prepared once, before the first study).",
        "",
        "## Summary",
        "",
        *summary_table(studies),
        "",
        "## b-2 and c-2",
        "",
        *focus_table(studies),
        "",
        "## Anomalies",
        "",
        *anomalies(studies),
        "",
    ]
    if missing:
        out += ["## Not run", "", *(f"- {c.name}" for c in missing), ""]
    for s in studies:
        out += [f"## {s.cfg.name}", "", "`--set " + " --set ".join(s.cfg.overrides) + "`", ""]
        out += [*study_table(s), ""]
    return "\n".join(out)


def write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


# --------------------------------------------------------------------------- main


def run(cmd: list[str], log: Path) -> tuple[int, float, str]:
    """Run ``cmd``, its output to ``log``; (exit code, wall s, last line of its output)."""
    print("$ " + shlex.join(cmd), flush=True)
    log.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with log.open("w", encoding="utf-8") as f:
        rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, check=False).returncode
    wall = time.perf_counter() - t0
    tail = log.read_text(encoding="utf-8", errors="replace").strip().splitlines()[-1:]
    last = tail[0] if tail else ""
    print(f"  exit {rc}, {wall:.1f} s: {last}", flush=True)
    return rc, wall, last


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out",
        type=Path,
        default=REPO / "results" / "fidelity-sweep",
        help="sweep directory (one study directory per configuration)",
    )
    ap.add_argument(
        "--plumes", type=Path, default=REPO / "results" / "plumes", help="plume cache directory"
    )
    ap.add_argument(
        "--sourcetrack",
        default=str(Path(sys.executable).with_name("sourcetrack")),
        help="the sourcetrack executable (default: beside this Python)",
    )
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument(
        "--plume",
        choices=sorted(PLUMES),
        action="append",
        help="restrict to this plume (repeatable; default: paper and ours)",
    )
    ap.add_argument(
        "--only",
        action="append",
        default=[],
        help="run only this study name, e.g. paper-every_update-1s (repeatable)",
    )
    ap.add_argument(
        "--budget-min", type=float, default=None, help="start no new study after this many minutes"
    )
    ap.add_argument("--report-only", action="store_true", help="only tabulate what is on disk")
    args = ap.parse_args(argv)

    configs = grid(args.plume or ["paper", "ours"])  # all of them are tabulated
    to_run = configs
    if args.only:
        unknown = set(args.only) - {c.name for c in configs}
        if unknown:
            ap.error(f"unknown study name(s): {', '.join(sorted(unknown))}")
        to_run = [c for c in configs if c.name in args.only]

    commands: list[str] = []
    walls: dict[str, tuple[int, float, str]] = {}
    if not args.report_only:
        t_start = time.perf_counter()
        # The plumes once, up front, so that no study's wall time includes an import.
        scenarios = sorted({s for c in to_run for s in PLUMES[c.plume]})
        sim = [
            args.sourcetrack,
            "simulate",
            *(str(REPO / s) for s in scenarios),
            "--out",
            str(args.plumes),
        ]
        commands.append(shlex.join(sim))
        rc, _, _ = run(sim, args.out / "logs" / "simulate.log")
        if rc != 0:
            print("simulate failed; see the log", file=sys.stderr)
            return rc
        for cfg in to_run:
            elapsed_min = (time.perf_counter() - t_start) / 60.0
            if args.budget_min is not None and elapsed_min > args.budget_min:
                print(f"budget of {args.budget_min} min spent, not starting {cfg.name}")
                continue
            cmd = compare_command(args.sourcetrack, cfg, args.out, args.plumes, args.jobs)
            commands.append(shlex.join(cmd))
            walls[cfg.name] = run(cmd, args.out / "logs" / f"{cfg.name}.log")

    studies: list[Study] = []
    missing: list[Config] = []
    for cfg in configs:
        study = load_study(args.out, cfg)
        if study is None:
            missing.append(cfg)
        else:
            studies.append(study)
    text = report(studies, missing)
    if commands:
        text += "\n## Commands run (last invocation)\n\n```sh\n" + "\n".join(commands) + "\n```\n"
    if walls:
        text += "\n## Wall time of the last invocation\n\n"
        text += "\n".join(
            md_table(
                ["study", "exit", "wall (s)", "compare's last line"],
                [[n, str(rc), f"{w:.1f}", last] for n, (rc, w, last) in walls.items()],
            )
        )
        text += "\n"
    write_atomic(args.out / "fidelity_sweep.md", text)
    print(text)
    print("\nCommands run:\n" + "\n".join(commands) if commands else "")
    print(f"written: {args.out / 'fidelity_sweep.md'}")
    # compare exits 1 when some trial errored (reported above); anything else is a failure.
    return 1 if any(rc not in (0, 1) for rc, _, _ in walls.values()) else 0


if __name__ == "__main__":
    sys.exit(main())
