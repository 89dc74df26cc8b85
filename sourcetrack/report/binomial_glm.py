"""Binomial GLM (logistic regression) of success ~ method x variant, and its likelihood-ratio
tests: the interaction first (full vs additive), then each main effect in the additive model
(type II; the same as R's ``anova`` of the nested ``glm`` fits).

Why this module is careful: a cell in which every trial succeeded (or none did) is the rule in
this study, not the exception, and it puts the maximum likelihood at infinity (quasi-complete
separation). ``glm`` in R and statsmodels then only warn and stop somewhere on the way there:
their coefficients and Wald tests are meaningless (the standard errors grow with the
coefficients), so no Wald test is reported. The likelihood itself converges, to its supremum,
and that limit is what a likelihood-ratio test compares. We compute it exactly: a linear
programme (Konis 2007, "Linear programming algorithms for detecting separated data in binary
logistic regression models") finds every cell that a direction of unbounded likelihood pushes
to 0 or 1; those cells have probability 0 or 1 in the limit and add nothing to the deviance;
the remaining cells have a finite maximum likelihood (no direction of recession is left),
which statsmodels fits without a warning. The chi-squared reference distribution of the
statistic stays an approximation, poorer with cells of four trials at the boundary; the report
says so and names the cells.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy import linalg
from scipy import stats as sps
from scipy.optimize import linprog
from scipy.special import xlogy
from statsmodels.genmod.families import Binomial
from statsmodels.genmod.generalized_linear_model import GLM
from statsmodels.tools.sm_exceptions import ConvergenceWarning

MODELS: tuple[str, ...] = ("full", "additive", "method", "variant", "null")
#: (term, smaller model, larger model): the interaction first, then the main effects.
LR_TESTS: tuple[tuple[str, str, str], ...] = (
    ("method:variant", "additive", "full"),
    ("method", "variant", "additive"),
    ("variant", "method", "additive"),
)
_LP_TOL = 1e-7
#: statsmodels' PerfectSeparationWarning is not among them: on grouped counts it fires whenever
#: the fitted proportions equal the observed ones, i.e. for every saturated fit; separation is
#: ruled out by ``separated_cells`` instead.
_FIT_WARNINGS = (ConvergenceWarning,)


@dataclass(frozen=True)
class ModelFit:
    name: str
    deviance: float  # -2 log-likelihood of the binary trials at the supremum (R's deviance)
    df_resid: int  # trials - rank of the design
    separated: tuple[tuple[str, str], ...]  # (method, variant) cells fitted at 0 or 1


@dataclass(frozen=True)
class LrTest:
    term: str
    lr_chisq: float
    df: int
    p: float


@dataclass
class GlmResult:
    methods: tuple[str, ...]
    variants: tuple[str, ...]
    cells: pd.DataFrame  # method, variant, successes, trials (cells with trials only)
    models: dict[str, ModelFit] = field(default_factory=dict)
    tests: list[LrTest] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def boundary_cells(self) -> list[tuple[str, str, int, int]]:
        """(method, variant, successes, trials) of the cells at 0 % or 100 %."""
        c = self.cells
        return [(str(m), str(v), int(k), int(n)) for m, v, k, n in zip(
            c["method"], c["variant"], c["successes"], c["trials"], strict=True)
            if k == 0 or k == n]

    @property
    def separated(self) -> bool:
        return any(m.separated for m in self.models.values())

    def frame(self) -> pd.DataFrame:
        """``glm.csv``: the LR tests, then each model's deviance."""
        rows = [{"kind": "lr_test", "name": t.term, "statistic": t.lr_chisq, "df": t.df,
                 "p": t.p, "separated_cells": ""} for t in self.tests]
        rows += [{"kind": "model", "name": m.name, "statistic": m.deviance, "df": m.df_resid,
                  "p": math.nan,
                  "separated_cells": " ".join(f"{a}/{b}" for a, b in m.separated)}
                 for m in self.models.values()]
        return pd.DataFrame(rows, columns=["kind", "name", "statistic", "df", "p",
                                           "separated_cells"])


def cell_table(trials: pd.DataFrame, methods: Sequence[str],
               variants: Sequence[str]) -> pd.DataFrame:
    """Successes and trials per (method, variant) cell that has at least one trial."""
    g = trials.assign(success=trials["success"].astype(bool)).groupby(
        ["method", "variant"], observed=True)["success"]
    c = pd.DataFrame({"successes": g.sum(), "trials": g.size()}).reset_index()
    rank_m = {m: i for i, m in enumerate(methods)}
    rank_v = {v: i for i, v in enumerate(variants)}
    c = c[c["method"].isin(rank_m) & c["variant"].isin(rank_v)]
    c = c.assign(_m=c["method"].map(rank_m), _v=c["variant"].map(rank_v))
    c = c.sort_values(["_m", "_v"]).drop(columns=["_m", "_v"]).reset_index(drop=True)
    return c.astype({"successes": int, "trials": int})


def _dummies(codes: np.ndarray, k: int) -> np.ndarray:
    """Treatment coding: one column per level but the first."""
    return (codes[:, None] == np.arange(1, k)[None, :]).astype(float)


def design(cells: pd.DataFrame, methods: Sequence[str], variants: Sequence[str],
           model: str) -> np.ndarray:
    """The model's design matrix, one row per cell (treatment contrasts)."""
    mc = cells["method"].map({m: i for i, m in enumerate(methods)}).to_numpy()
    vc = cells["variant"].map({v: i for i, v in enumerate(variants)}).to_numpy()
    one = np.ones((len(cells), 1))
    a, b = _dummies(mc, len(methods)), _dummies(vc, len(variants))
    parts = {
        "null": [one],
        "method": [one, a],
        "variant": [one, b],
        "additive": [one, a, b],
        "full": [one, a, b, (a[:, :, None] * b[:, None, :]).reshape(len(cells), -1)],
    }[model]
    return np.hstack(parts)


def separated_cells(x: np.ndarray, successes: np.ndarray, trials: np.ndarray) -> np.ndarray:
    """Boolean mask of the cells a direction of unbounded likelihood pushes to 0 or 1.

    A direction d is one of recession when x·d >= 0 for every cell with a success, <= 0 for
    every cell with a failure (so = 0 for a mixed cell). The union of the supports of such
    directions is found by maximising, over the box |d| <= 1, the summed margin of the pure
    cells not yet found, until nothing more is found (a sum of recession directions is one).
    """
    fails = trials - successes
    pure_s, pure_f, mixed = (successes > 0) & (fails == 0), (fails > 0) & (successes == 0), \
        (successes > 0) & (fails > 0)
    sign = np.where(pure_s, 1.0, np.where(pure_f, -1.0, 0.0))
    a_ub = -(sign[:, None] * x)[pure_s | pure_f]
    a_eq = x[mixed] if mixed.any() else None
    b_eq = np.zeros(int(mixed.sum())) if mixed.any() else None
    found = np.zeros(len(x), dtype=bool)
    while True:
        todo = (pure_s | pure_f) & ~found
        if not todo.any():
            return found
        c = -(sign[todo, None] * x[todo]).sum(axis=0)
        res = linprog(c, A_ub=a_ub, b_ub=np.zeros(len(a_ub)), A_eq=a_eq, b_eq=b_eq,
                      bounds=[(-1.0, 1.0)] * x.shape[1], method="highs")
        if res.status != 0:
            raise RuntimeError(f"separation check failed: {res.message}")
        margin = sign * (x @ res.x)
        new = todo & (margin > _LP_TOL)
        if not new.any():
            return found
        found |= new


def _independent_columns(x: np.ndarray) -> np.ndarray:
    if x.size == 0:
        return x
    _, r, piv = linalg.qr(x, mode="economic", pivoting=True)
    d = np.abs(np.diag(r))
    rank = int((d > d.max() * 1e-10).sum()) if d.size and d.max() > 0 else 0
    return x[:, np.sort(piv[:rank])]


def fit_model(cells: pd.DataFrame, methods: Sequence[str], variants: Sequence[str],
              model: str) -> ModelFit:
    """The model's deviance at the supremum of its likelihood (exact, separation or not)."""
    x = design(cells, methods, variants, model)
    s = cells["successes"].to_numpy(float)
    n = cells["trials"].to_numpy(float)
    rank = int(np.linalg.matrix_rank(x))
    sep = separated_cells(x, s, n)
    keep = ~sep
    loglik = 0.0  # separated cells: probability 0 or 1 in the limit, log-likelihood 0
    if keep.any():
        xr = _independent_columns(x[keep])
        sk, nk = s[keep], n[keep]
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            res = GLM(np.column_stack([sk, nk - sk]), xr,
                      family=Binomial()).fit(tol=1e-13, maxiter=200)
        bad = [w for w in caught if issubclass(w.category, _FIT_WARNINGS)]
        if bad or not res.converged:  # would mean a wrong limit: never report it
            raise RuntimeError(f"GLM '{model}' did not converge on the non-separated cells"
                               + (f" ({bad[0].message})" if bad else ""))
        mu = np.clip(np.asarray(res.fittedvalues, float), 0.0, 1.0)
        loglik = float(np.sum(xlogy(sk, mu) + xlogy(nk - sk, 1.0 - mu)))
    cells_sep = tuple((str(a), str(b)) for a, b in
                      zip(cells["method"][sep], cells["variant"][sep], strict=True))
    return ModelFit(model, -2.0 * loglik, int(n.sum()) - rank, cells_sep)


def binomial_glm(trials: pd.DataFrame, methods: Sequence[str],
                 variants: Sequence[str]) -> GlmResult:
    """Fit the five nested models and the LR tests; ``trials``: method, variant, success
    (crashed trials removed). Fewer than two methods or variants: no test, a note."""
    cells = cell_table(trials, methods, variants)
    methods = tuple(m for m in methods if m in set(cells["method"]))
    variants = tuple(v for v in variants if v in set(cells["variant"]))
    out = GlmResult(methods, variants, cells)
    if len(methods) < 2 or len(variants) < 2:
        out.notes.append("the GLM needs at least two methods and two variants with trials")
        return out
    try:
        out.models = {m: fit_model(cells, methods, variants, m) for m in MODELS}
    except RuntimeError as exc:  # never a wrong table: say why there is none
        out.models = {}
        out.notes.append(f"the GLM could not be computed ({exc})")
        return out
    for term, small, big in LR_TESTS:
        a, b = out.models[small], out.models[big]
        stat = max(a.deviance - b.deviance, 0.0)
        df = a.df_resid - b.df_resid
        p = float(sps.chi2.sf(stat, df)) if df > 0 else math.nan
        out.tests.append(LrTest(term, stat, df, p))
    empty = [f"{m}/{v}" for m in methods for v in variants
             if not ((cells["method"] == m) & (cells["variant"] == v)).any()]
    if empty:
        out.notes.append("cells without any trial (not in the model): " + ", ".join(empty))
    return out
