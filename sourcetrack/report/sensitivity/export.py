"""The section's machine-readable outputs: sensitivity.csv (every study's cells under the joint
variant names, then Overall over its own variants) and the analysis.json entry.
``Sensitivity`` holds the main study and the compared alternatives; the report builds from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import pandas as pd

from sourcetrack.report.sensitivity.cells import cell_stats, overall_stats, with_joint_column
from sourcetrack.report.sensitivity.comparison import AlternativeResult
from sourcetrack.report.sensitivity.study import Study
from sourcetrack.report.stats import natural_key, order_methods, wilson_interval
from sourcetrack.report.tables import csv_text

CSV_COLUMNS: tuple[str, ...] = (
    "study", "label", "method", "variant", "trials", "successes", "success_rate",
    "mean_error_m", "median_error_m", "mean_runtime_s", "localised", "false_convergences",
    "pooled_ci_lo", "pooled_ci_hi",  # Wilson 95 % of successes/trials (pooled for Overall)
)


def _csv_rows(study: Study, column_of: dict[str, str] | None) -> list[dict[str, Any]]:
    """``sensitivity.csv`` rows of one study: its cells under the joint variant names (an
    alternative's mapped to the main study's), then ``Overall`` over its own variants."""
    t = with_joint_column(study, column_of)
    rows = []
    for m in order_methods(t["method"]):
        tm = t[t["method"] == m]
        cols = sorted(set(tm["column"]), key=natural_key)
        items = [(c, cell_stats(tm[tm["column"] == c], study.max_time_s)) for c in cols]
        items.append(("Overall", overall_stats(tm, study.max_time_s, cols, "column")))
        for c, s in items:
            rows.append({
                "study": str(study.study_dir), "label": study.label, "method": m,
                "variant": c, "trials": s.trials, "successes": s.successes,
                "success_rate": s.success_rate, "mean_error_m": s.mean_error_m,
                "median_error_m": s.median_error_m, "mean_runtime_s": s.mean_runtime_s,
                "localised": s.localised, "false_convergences": s.false_convergences,
                **dict(zip(("pooled_ci_lo", "pooled_ci_hi"),
                           wilson_interval(s.successes, s.trials), strict=True)),
            })
    return rows


@dataclass
class Sensitivity:
    main: Study
    results: list[AlternativeResult]

    def frame(self) -> pd.DataFrame:
        rows = _csv_rows(self.main, None)
        for r in self.results:
            rows += _csv_rows(r.study, r.matching.column_of)
        return pd.DataFrame(rows, columns=list(CSV_COLUMNS))

    def csv(self) -> str:
        return csv_text(self.frame())

    def summary(self) -> list[dict[str, Any]]:
        """analysis.json entry: what was compared with what, and how variants were paired."""
        return [
            {
                "label": r.study.label,
                "source": str(r.study.source),
                "variant_map": dict(r.matching.column_of),
                "scenario_pairs": [list(p) for p in r.matching.scenario_pairs],
                "main_only_variants": r.matching.main_only,
                "alternative_only_variants": r.matching.alt_only,
                "config_diff": [vars(x) for x in r.diff.rows],
                "config_notes": r.diff.notes,
                "overall_success_points": {
                    mc.method: (None if math.isnan(mc.delta_points) else mc.delta_points)
                    for mc in r.per_method
                },
            }
            for r in self.results
        ]
