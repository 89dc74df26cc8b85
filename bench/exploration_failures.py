"""What the localisation failures of an exploration study look like, from its trial logs, and
the exact McNemar test of two studies on their common seeds (docs/exploration.md, "b-2 and c-2
at 40 trials"):

    .venv/bin/python bench/exploration_failures.py results/c2-cast-40 results/c2-none-40

Per study and variant: localised with its Wilson interval, first hits and their median time;
for the trials that did not localise, the boat's median distance to the source after
``--late`` s, the fraction of hits then, misses in the last 100 s, the SCI width and its
lower edges at the end; how often the behaviour steering the boat changed. Then, for the
first two studies, localised on the same (variant, trial, seed): both, only the first, only
the second, neither, and the exact McNemar p. The source is read from study.json (the
resolved ``source.position``): the analysis knows it, the search never did.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sourcetrack.report.build import load_config  # noqa: E402
from sourcetrack.report.paired import exact_mcnemar_p  # noqa: E402
from sourcetrack.report.tables import wilson_text  # noqa: E402
from sourcetrack.triallog import read_trial_log  # noqa: E402


def sources(study: Path) -> dict[str, tuple[float, float]]:
    """Variant -> true source position, from the study's resolved scenarios."""
    out = {}
    for entry in (load_config(study) or {}).get("scenarios") or []:
        pos = entry["resolved"]["source"]["position"]
        for v in entry["variants"]:
            out[v] = (float(pos[0]), float(pos[1]))
    return out


def describe(study: Path, late_s: float) -> None:
    t = pd.read_csv(study / "trials.csv")
    src = sources(study)
    for v, g in t.groupby("variant"):
        loc = g["localised"].astype(bool)
        n, k = len(g), int(loc.sum())
        hits = g["first_hit_s"].dropna()
        print(f"{study.name} {v}: localised {k}/{n} ({100 * k / n:.1f} %) {wilson_text(k, n)}; "
              f"first hit {len(hits)}/{n}, median {hits.median():.1f} s "
              f"[IQR {hits.quantile(0.25):.0f}-{hits.quantile(0.75):.0f}]; "
              f"false convergences {int((g['success'] & ~loc).sum())}")
        switches = []
        rows = []
        for _, r in g.iterrows():
            ts = read_trial_log(study / "trials" / r["log"]).timeseries
            b = ts["behaviour"].astype(str)
            switches.append(int((b[1:] != b[:-1]).sum()))
            if loc[r.name]:
                continue
            late = ts["t"] >= late_s
            d = np.hypot(ts["x"][late] - src[v][0], ts["y"][late] - src[v][1])
            rows.append((int(r["trial"]), bool(r["success"]), float(np.median(d)),
                         float(ts["hit"][late].mean()),
                         int((ts["hit"][ts["t"] >= ts["t"][-1] - 100] == 0).sum()),
                         float(max(ts["sci_width_x"][-1], ts["sci_width_y"][-1])),
                         float(ts["sci_x_lo"][-1]), float(ts["sci_y_lo"][-1])))
        print(f"  behaviour changes per trial: {dict(pd.Series(switches).value_counts())}")
        print(f"  not localised (trial, success, median distance to source after {late_s:g} s "
              "(m), hit fraction then, misses in the last 100 s, SCI width at the end (m), "
              "SCI x_lo, y_lo (m)):")
        for row in rows:
            print("   ", row[0], row[1], *(f"{x:.1f}" if isinstance(x, float) else x
                                          for x in row[2:]))


def paired(a: Path, b: Path) -> None:
    ta, tb = (pd.read_csv(p / "trials.csv").set_index(["variant", "trial"]) for p in (a, b))
    common = ta.index.intersection(tb.index)
    ta, tb = ta.loc[common], tb.loc[common]
    if not (ta["seed"] == tb["seed"]).all():
        raise SystemExit("the two studies' common trials have different seeds: not paired")
    for v in sorted(common.get_level_values(0).unique()):
        la, lb = ta.loc[v, "localised"].astype(bool), tb.loc[v, "localised"].astype(bool)
        ao, bo = int((la & ~lb).sum()), int((~la & lb).sum())
        print(f"{v}, {a.name} vs {b.name} on {len(la)} common seeds: both {int((la & lb).sum())}"
              f", only {a.name} {ao}, only {b.name} {bo}, neither {int((~la & ~lb).sum())}; "
              f"exact McNemar p = {exact_mcnemar_p(ao, bo):.3g}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("studies", type=Path, nargs="+")
    ap.add_argument("--late", type=float, default=300.0, help="s; 'late' in the trial")
    args = ap.parse_args()
    for s in args.studies:
        describe(s, args.late)
    if len(args.studies) >= 2:
        paired(args.studies[0], args.studies[1])


if __name__ == "__main__":
    main()
