"""Per-cell numbers of a study: success, location error of the successful trials and runtime
(a failure counted at the study's time limit) for one (method, variant) cell, and Overall over
several variants (the mean of the per-variant rates, the paper's).

An alternative's trials are counted under the joint variant columns (``pairing.Matching``), so
its cells line up with the main study's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from sourcetrack.report.sensitivity.study import Study


@dataclass(frozen=True)
class CellStats:
    trials: int
    successes: int
    success_rate: float  # fraction; Overall: mean of the per-variant rates
    mean_error_m: float  # successful trials only
    median_error_m: float
    mean_runtime_s: float  # every trial, a failure counted as the time limit
    n_variants: int = 1
    localised: int | None = None  # None: the trials do not record it

    @property
    def false_convergences(self) -> int | None:
        return None if self.localised is None else self.successes - self.localised


def _runtime_capped(t: pd.DataFrame, max_time_s: float) -> np.ndarray:
    return np.where(t["success"].to_numpy(bool), t["runtime_s"].to_numpy(float), max_time_s)


def cell_stats(t: pd.DataFrame, max_time_s: float, rate: float | None = None,
               n_variants: int = 1) -> CellStats:
    n = len(t)
    ok = t["success"].to_numpy(bool)
    err = t["error_m"].to_numpy(float)[ok]
    rt = _runtime_capped(t, max_time_s)
    loc = t["localised"].to_numpy(float) if "localised" in t.columns else np.full(n, np.nan)
    return CellStats(
        n, int(ok.sum()),
        (ok.sum() / n if n else math.nan) if rate is None else rate,
        float(np.mean(err)) if err.size else math.nan,
        float(np.median(err)) if err.size else math.nan,
        float(np.mean(rt)) if n else math.nan,
        n_variants,
        None if np.isnan(loc).any() else int((loc == 1.0).sum()),
    )


def overall_stats(t: pd.DataFrame, max_time_s: float, variants: Sequence[str],
                  column: str = "variant") -> CellStats:
    """Pooled counts, errors and runtimes over ``variants``; the rate is the mean of their
    per-variant rates (the paper's Overall)."""
    wanted = list(variants)
    sel = t[t[column].isin(wanted)]
    # per-variant rates on plain arrays: one pass per variant instead of three pandas filters
    # (a report of 15 alternatives asks 192 times); a mean of 0/1 values is exact either way
    cols = sel[column].to_numpy()
    won = sel["success"].to_numpy(bool)
    rates = []
    for v in wanted:
        mine = cols == v
        if mine.any():
            rates.append(won[mine].mean())
    rate = float(np.mean(rates)) if rates else math.nan
    return cell_stats(sel, max_time_s, rate, len(rates))


def with_joint_column(study: Study, column_of: dict[str, str] | None) -> pd.DataFrame:
    """The study's outcome rows with a ``column``: the joint variant name (``column_of``, an
    alternative's matching; None: the variant's own name)."""
    cols = ["method", "variant", "success", "localised", "error_m", "runtime_s"]
    t = study.trials[[c for c in cols if c in study.trials.columns]].copy()
    t["column"] = t["variant"].map(column_of) if column_of else t["variant"]
    return t


def stats_per_cell(t: pd.DataFrame, max_time_s: float) -> dict[tuple[str, str], CellStats]:
    """``cell_stats`` of every (method, column) cell of ``with_joint_column``'s rows."""
    return {(str(m), str(c)): cell_stats(g, max_time_s)
            for (m, c), g in t.groupby(["method", "column"], sort=False)}
