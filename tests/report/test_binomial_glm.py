"""The binomial GLM's deviances and likelihood-ratio tests against R's glm
(fixtures/make_inference_fixture.R), with and without separation, and the separation finder
on closed-form cases."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from sourcetrack.report import binomial_glm as bg
from tests.report.oracle import (
    PAIRED,
    PAIRED_METHODS,
    PAIRED_VARIANTS,
    REL_TOL,
    close,
    paired_trials,
    r_table,
)


@pytest.mark.parametrize("name", PAIRED)
def test_model_deviances_match_r(name: str) -> None:
    fit = bg.binomial_glm(paired_trials(name), PAIRED_METHODS, PAIRED_VARIANTS)
    ref = r_table(name, "glm_models")
    assert set(ref["model"]) == set(bg.MODELS)
    assert bool(ref["converged"].all())
    for r in ref.itertuples(index=False):
        ours = fit.models[r.model]
        assert ours.df_resid == int(r.df_resid), r
        assert close(ours.deviance, float(r.deviance)), (r, ours)


@pytest.mark.parametrize("name", PAIRED)
def test_lr_tests_match_r(name: str) -> None:
    fit = bg.binomial_glm(paired_trials(name), PAIRED_METHODS, PAIRED_VARIANTS)
    ref = r_table(name, "glm_lr").set_index("term")
    assert [t.term for t in fit.tests] == ["method:variant", "method", "variant"]
    for t in fit.tests:
        assert t.df == int(ref.loc[t.term, "df"])
        assert close(t.lr_chisq, float(ref.loc[t.term, "lr_chisq"])), t
        assert close(t.p, float(ref.loc[t.term, "p"])), t
    frame = fit.frame()
    assert list(frame["name"][:3]) == ["method:variant", "method", "variant"]


def test_separation_is_found_and_named() -> None:
    """paired_separated has Bessel/b-2 at 0 % and all of b-1 at 100 %."""
    fit = bg.binomial_glm(paired_trials("paired_separated"), PAIRED_METHODS, PAIRED_VARIANTS)
    assert fit.separated
    assert {(m, v) for m, v, _, _ in fit.boundary_cells} == {
        ("proposed", "b-1"), ("cimb", "b-1"), ("bessel", "b-1"), ("bessel", "b-2")}
    # saturated: every pure cell is at the boundary; additive: only the all-success variant
    # (Bessel/b-2 alone cannot be sent to 0 by a method + variant effect)
    assert set(fit.models["full"].separated) == {(m, v) for m, v, _, _ in fit.boundary_cells}
    assert set(fit.models["additive"].separated) == {
        ("proposed", "b-1"), ("cimb", "b-1"), ("bessel", "b-1")}
    assert fit.models["method"].separated == () and fit.models["null"].separated == ()
    mixed = bg.binomial_glm(paired_trials("paired_mixed"), PAIRED_METHODS, PAIRED_VARIANTS)
    assert not mixed.separated and mixed.boundary_cells == []


def test_saturated_deviance_is_closed_form() -> None:
    """The full model fits every cell's own proportion: -2 sum[s log p + f log(1 - p)]."""
    trials = paired_trials("paired_separated")
    fit = bg.binomial_glm(trials, PAIRED_METHODS, PAIRED_VARIANTS)
    dev = 0.0
    for _, g in trials.groupby(["method", "variant"]):
        s, n = int(g["success"].sum()), len(g)
        for k in (s, n - s):
            dev -= 2 * k * math.log(k / n) if k else 0.0
    assert fit.models["full"].deviance == pytest.approx(dev, rel=REL_TOL)


def test_separated_cells_closed_form() -> None:
    """One factor, three levels: a level at 100 % and one at 0 % are separated, the mixed one
    is not; the intercept-only model has no separation."""
    cells = pd.DataFrame({"method": ["x", "y", "z"], "variant": ["v"] * 3,
                          "successes": [3, 0, 2], "trials": [3, 4, 5]})
    x = bg.design(cells, ["x", "y", "z"], ["v"], "method")
    s, n = cells["successes"].to_numpy(float), cells["trials"].to_numpy(float)
    assert bg.separated_cells(x, s, n).tolist() == [True, True, False]
    assert bg.separated_cells(x[:, :1], s, n).tolist() == [False, False, False]


def test_two_by_two_with_zero_cell_matches_limit() -> None:
    """2 x 2 cells, one at 0/4: the additive model cannot reach it, the full one does; the
    LR statistic of the interaction is then the saturated minus the additive deviance,
    checked against a fit by brute force (Newton on the additive model, no separation)."""
    rows = [("a", "v", 3, 4), ("a", "w", 2, 4), ("b", "v", 1, 4), ("b", "w", 0, 4)]
    trials = pd.DataFrame([(m, v, i < s) for m, v, s, n in rows for i in range(n)],
                          columns=["method", "variant", "success"])
    fit = bg.binomial_glm(trials, ["a", "b"], ["v", "w"])
    assert fit.models["full"].separated == (("b", "w"),)
    assert fit.models["additive"].separated == ()
    # additive by Newton's method from scratch
    x = np.array([[1, 0, 0], [1, 0, 1], [1, 1, 0], [1, 1, 1]], float)
    s = np.array([3, 2, 1, 0], float)
    n = np.full(4, 4.0)
    beta = np.zeros(3)
    for _ in range(100):
        mu = 1 / (1 + np.exp(-x @ beta))
        beta += np.linalg.solve(x.T @ (x * (n * mu * (1 - mu))[:, None]), x.T @ (s - n * mu))
    mu = 1 / (1 + np.exp(-x @ beta))
    dev_add = -2 * float(np.sum(s * np.log(mu) + (n - s) * np.log(1 - mu)))
    assert fit.models["additive"].deviance == pytest.approx(dev_add, rel=1e-10)
    p = s / n
    dev_full = -2 * float(sum(k * math.log(q) for k, q in zip(s, p, strict=True) if k)
                          + sum((m - k) * math.log(1 - q)
                                for k, m, q in zip(s, n, p, strict=True) if m - k))
    inter = fit.tests[0]
    assert inter.term == "method:variant" and inter.df == 1
    assert inter.lr_chisq == pytest.approx(dev_add - dev_full, rel=1e-10)


def test_one_method_gives_no_test() -> None:
    t = paired_trials("paired_mixed")
    fit = bg.binomial_glm(t[t["method"] == "cimb"], ["cimb"], PAIRED_VARIANTS)
    assert fit.tests == [] and fit.notes


def test_a_fit_that_fails_gives_a_note_not_a_table(monkeypatch) -> None:
    def boom(*args, **kwargs):
        raise RuntimeError("GLM 'full' did not converge on the non-separated cells")

    monkeypatch.setattr(bg, "fit_model", boom)
    fit = bg.binomial_glm(paired_trials("paired_mixed"), PAIRED_METHODS, PAIRED_VARIANTS)
    assert fit.tests == [] and fit.models == {}
    assert "could not be computed" in fit.notes[0]
