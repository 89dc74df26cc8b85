"""Paired comparisons of two methods on the common seeds.

Trial k of a variant has the same seed for every method (README, "Seeds"): the same start
drift, wave motion and, for a stochastic plume, the same plume. Two methods' trial k of a
variant are therefore a matched pair, and a paired test removes the trial-to-trial variation
they share. Pairs are matched on (variant, trial) and checked to have the same seed; with the
dynamic sampling rule a cell can have more trials than the other, and only the trials both
have are paired.

- success: exact McNemar test, i.e. the two-sided binomial test of the discordant pairs
  (one method succeeded, the other not) against 1/2. Per variant, and pooled over the variants:
  each pair is its own stratum, so pooling the pairs *is* the stratified (Mantel-Haenszel
  matched-pairs) test; the pooled p-values are Holm-adjusted over the pairs of methods.
- error and time: Wilcoxon signed-rank on the pairs where both succeeded, pooled over the
  variants, with R's defaults (``wilcox.test(paired = TRUE)``): zero differences dropped, the
  exact distribution when fewer than 50 non-zero differences and no ties, else the normal
  approximation with the tie correction and a continuity correction.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats as sps

POOLED = "pooled"
PAIR_KEY: tuple[str, ...] = ("variant", "trial")
WILCOXON_MEASURES: tuple[str, ...] = ("error_m", "runtime_s")


@dataclass(frozen=True)
class McNemar:
    method_a: str
    method_b: str
    variant: str  # or POOLED
    n_pairs: int
    a_only: int  # pairs where only method_a succeeded
    b_only: int
    p: float
    p_holm: float = math.nan  # pooled rows: Holm over the pairs of methods


@dataclass(frozen=True)
class SignedRank:
    measure: str
    method_a: str
    method_b: str
    n_pairs: int  # pairs where both succeeded
    n_nonzero: int
    v: float  # sum of the ranks of the positive differences a - b (R's V)
    p: float
    exact: bool
    median_diff: float  # median of a - b
    a_lower: int  # pairs where method_a's value is the smaller
    p_holm: float = math.nan  # Holm over the pairs of methods, per measure


def pair_trials(trials: pd.DataFrame, a: str, b: str) -> tuple[pd.DataFrame, list[str]]:
    """Trials of methods ``a`` and ``b`` matched on (variant, trial), columns suffixed _a/_b,
    and notes (pairs dropped because their seeds differ)."""
    cols = [c for c in ("variant", "trial", "seed", "success", "error_m", "runtime_s")
            if c in trials.columns]
    x = trials.loc[trials["method"] == a, cols]
    y = trials.loc[trials["method"] == b, cols]
    pairs = x.merge(y, on=list(PAIR_KEY), suffixes=("_a", "_b"), validate="one_to_one")
    notes = []
    if "seed" in cols:
        same = (pairs["seed_a"].astype(str).str.strip()
                == pairs["seed_b"].astype(str).str.strip()).to_numpy()
        if not same.all():
            notes.append(f"{int((~same).sum())} pair(s) of {a} and {b} have the same trial "
                         "index but different seeds: not paired, left out")
            pairs = pairs[same]
    return pairs.reset_index(drop=True), notes


def exact_mcnemar_p(a_only: int, b_only: int) -> float:
    """Two-sided exact McNemar p: binomial test of a_only of a_only + b_only against 1/2."""
    n = a_only + b_only
    if n == 0:
        return 1.0
    return float(sps.binomtest(a_only, n, 0.5).pvalue)


def signrank_exact_p(v: float, n: int) -> float:
    """Two-sided exact p of the signed-rank sum V with n untied non-zero differences (the
    distribution counted by dynamic programming over the 2^n sign patterns)."""
    counts = np.zeros(n * (n + 1) // 2 + 1)
    counts[0] = 1.0
    for k in range(1, n + 1):
        counts[k:] = counts[k:] + counts[:-k].copy()
    cdf = np.cumsum(counts) / counts.sum()
    vi = int(round(v))
    lower = cdf[vi]
    upper = 1.0 - (cdf[vi - 1] if vi >= 1 else 0.0)
    return float(min(1.0, 2.0 * min(lower, upper)))


def signed_rank(a_values: np.ndarray, b_values: np.ndarray) -> tuple[int, float, float, bool]:
    """(non-zero differences, V, two-sided p, exact?) of a - b, as R's paired wilcox.test."""
    d = np.asarray(a_values, float) - np.asarray(b_values, float)
    nz = d[d != 0]
    n = int(nz.size)
    if n == 0:
        return 0, 0.0, math.nan, False
    ranks = sps.rankdata(np.abs(nz))
    v = float(ranks[nz > 0].sum())
    ties = np.unique(np.abs(nz), return_counts=True)[1]
    exact = n < 50 and bool((ties == 1).all()) and nz.size == d.size
    if exact:
        return n, v, signrank_exact_p(v, n), True
    z = v - n * (n + 1) / 4.0
    sigma = math.sqrt(n * (n + 1) * (2 * n + 1) / 24.0 - float(np.sum(ties**3 - ties)) / 48.0)
    if sigma == 0:
        return n, v, math.nan, False
    z = (z - math.copysign(0.5, z) if z != 0 else 0.0) / sigma
    return n, v, float(2.0 * min(sps.norm.cdf(z), sps.norm.sf(z))), False


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjustment (R's ``p.adjust(p, "holm")``)."""
    p = np.asarray(p_values, float)
    order = np.argsort(p, kind="stable")
    scaled = (len(p) - np.arange(len(p))) * p[order]
    adj = np.empty_like(p)
    adj[order] = np.minimum(1.0, np.maximum.accumulate(scaled))
    return [float(x) for x in adj]


def method_pairs(methods: Sequence[str]) -> list[tuple[str, str]]:
    return list(itertools.combinations(methods, 2))


def mcnemar_table(trials: pd.DataFrame, methods: Sequence[str],
                  variants: Sequence[str]) -> tuple[list[McNemar], list[str]]:
    """Exact McNemar for every pair of methods, per variant and pooled (Holm over pairs)."""
    rows: list[McNemar] = []
    notes: list[str] = []
    pooled_idx = []
    for a, b in method_pairs(methods):
        pairs, n = pair_trials(trials, a, b)
        notes += n
        sa = pairs["success_a"].to_numpy(bool)
        sb = pairs["success_b"].to_numpy(bool)
        var = pairs["variant"].to_numpy(str)
        for v in (*variants, POOLED):
            sel = np.ones(len(pairs), bool) if v == POOLED else var == v
            if v != POOLED and not sel.any():
                continue
            ao, bo = int((sa & ~sb)[sel].sum()), int((~sa & sb)[sel].sum())
            if v == POOLED:
                pooled_idx.append(len(rows))
            rows.append(McNemar(a, b, v, int(sel.sum()), ao, bo, exact_mcnemar_p(ao, bo)))
    if pooled_idx:
        adj = holm([rows[i].p for i in pooled_idx])
        for i, p in zip(pooled_idx, adj, strict=True):
            rows[i] = dataclasses.replace(rows[i], p_holm=float(p))
    return rows, notes


def wilcoxon_table(trials: pd.DataFrame, methods: Sequence[str]) -> list[SignedRank]:
    """Signed-rank tests of error and runtime for every pair of methods, on the pairs where
    both succeeded, pooled over the variants."""
    out = []
    for a, b in method_pairs(methods):
        pairs, _ = pair_trials(trials, a, b)
        both = pairs[pairs["success_a"].astype(bool) & pairs["success_b"].astype(bool)]
        for measure in WILCOXON_MEASURES:
            xa = both[f"{measure}_a"].to_numpy(float)
            xb = both[f"{measure}_b"].to_numpy(float)
            n_nz, v, p, exact = signed_rank(xa, xb)
            med = float(np.median(xa - xb)) if len(xa) else math.nan
            out.append(SignedRank(measure, a, b, len(xa), n_nz, v, p, exact, med,
                                  int((xa < xb).sum())))
    for measure in WILCOXON_MEASURES:
        idx = [i for i, r in enumerate(out) if r.measure == measure and not math.isnan(r.p)]
        if idx:
            adj = holm([out[i].p for i in idx])
            for i, p in zip(idx, adj, strict=True):
                out[i] = dataclasses.replace(out[i], p_holm=float(p))
    return out


def mcnemar_frame(rows: Sequence[McNemar]) -> pd.DataFrame:
    return pd.DataFrame([r.__dict__ for r in rows],
                        columns=list(McNemar.__dataclass_fields__))


def wilcoxon_frame(rows: Sequence[SignedRank]) -> pd.DataFrame:
    return pd.DataFrame([r.__dict__ for r in rows],
                        columns=list(SignedRank.__dataclass_fields__))
