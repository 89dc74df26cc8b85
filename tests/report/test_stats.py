"""ANOVA and Levene against R's car::Anova / car::leveneTest (fixtures/make_fixture.R), and the
docs/method.md §9 traps: empty cells, stale categorical levels, type I by default."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest
import statsmodels.formula.api as smf
from statsmodels.stats.anova import anova_lm

from sourcetrack.report import stats as st
from tests.report.oracle import (
    assert_anova_matches,
    assert_levene_matches,
    r_anova,
    r_levene,
    successful_errors,
)

METHODS = ["proposed", "cimb", "bessel"]
VARIANTS = ["a-1", "a-2", "b-1", "b-2", "c-1", "c-2"]


@pytest.mark.parametrize("name", ["unbalanced", "empty_cell"])
def test_anova_types_2_3_and_pairs_match_r(name: str) -> None:
    errors = successful_errors(name)
    comps = st.all_comparisons(errors, METHODS, VARIANTS, "proposed")
    assert [c.name for c in comps] == ["all", "Proposed vs CIMB", "Proposed vs Bessel"]
    assert_anova_matches(st.anova_frame(comps), r_anova(name))


@pytest.mark.parametrize("name", ["unbalanced", "empty_cell"])
def test_levene_median_and_mean_match_r(name: str) -> None:
    comps = st.all_comparisons(successful_errors(name), METHODS, VARIANTS, "proposed")
    ours = st.levene_frame(comps)
    assert set(ours["center"]) == {"median", "mean"}
    assert_levene_matches(ours, r_levene(name))


def test_fixture_is_unbalanced_and_types_differ() -> None:
    """The oracle only discriminates if cells are unequal, so type II != type III for mains."""
    errors = successful_errors("unbalanced")
    counts = st.cell_counts(errors, METHODS, VARIANTS)
    assert counts.values.min() >= 2 and counts.values.max() <= 6
    assert len(np.unique(counts.values)) >= 3
    r = r_anova("unbalanced").set_index(["comparison", "type", "term"])
    assert abs(r.loc[("all", 2, "method"), "sum_sq"] - r.loc[("all", 3, "method"), "sum_sq"]) > 1


def test_type_iii_is_not_default_type_i() -> None:
    """Guard the trap: anova_lm's default (type I) differs from what we report."""
    errors = successful_errors("unbalanced")
    data = st.fresh_factors(errors, METHODS, VARIANTS)
    fit = smf.ols("error_m ~ C(method, Sum) * C(variant, Sum)", data=data).fit()
    type1 = anova_lm(fit)
    ours = st.two_way_anova(data)[3].set_index("term")
    assert abs(type1.iloc[1]["sum_sq"] - ours.loc["variant", "sum_sq"]) > 1


def test_empty_cell_drops_variant_and_says_not_estimable() -> None:
    errors = successful_errors("empty_cell")
    comps = {c.name: c for c in st.all_comparisons(errors, METHODS, VARIANTS, "proposed")}
    for name in ("all", "Proposed vs Bessel"):
        c = comps[name]
        assert c.dropped == {"c-2": ("bessel",)}
        assert "c-2" not in c.variants
        assert any(n.startswith("not estimable") and "c-2" in n for n in c.notes)
        assert c.anova[3].set_index("term").loc["method:variant", "df"] == (
            (len(c.methods) - 1) * (len(VARIANTS) - 2)
        )
    pc = comps["Proposed vs CIMB"]
    assert pc.variants == tuple(VARIANTS) and not pc.dropped
    # CIMB/b-2 holds a single success: kept for the ANOVA, flagged for Levene.
    assert any("one successful trial only in CIMB/b-2" in n for n in pc.notes)


def test_empty_cell_without_dropping_is_refused_not_misreported() -> None:
    """The statsmodels trap: with an empty cell it reports 10 interaction df where 9 exist.
    Our fitter must refuse the design instead of returning such a table."""
    errors = successful_errors("empty_cell")
    data = st.fresh_factors(errors, METHODS, VARIANTS)
    assert ((data["method"] == "bessel") & (data["variant"] == "c-2")).sum() == 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        naive = anova_lm(smf.ols("error_m ~ C(method, Sum) * C(variant, Sum)", data).fit(), typ=3)
    assert naive.loc["C(method, Sum):C(variant, Sum)", "df"] == 10  # the silent wrong answer
    with pytest.raises(ValueError, match="rank"):
        st.two_way_anova(data)


def test_stale_categorical_levels_cannot_leak_into_pairwise_model() -> None:
    errors = successful_errors("unbalanced")
    ghost = errors.copy()
    ghost["method"] = pd.Categorical(ghost["method"], categories=[*METHODS, "ghost"])
    ghost["variant"] = pd.Categorical(ghost["variant"], categories=[*VARIANTS, "z-9"])
    sub = ghost[ghost["method"].isin(["proposed", "cimb"])]
    assert len(sub["method"].cat.categories) == 4  # pandas keeps the unused levels

    data = st.fresh_factors(sub, ["proposed", "cimb"], VARIANTS)
    assert list(data["method"].cat.categories) == ["proposed", "cimb"]
    assert list(data["variant"].cat.categories) == VARIANTS

    comps = st.all_comparisons(ghost, METHODS, VARIANTS, "proposed")
    assert_anova_matches(st.anova_frame(comps), r_anova("unbalanced"))
    assert_levene_matches(st.levene_frame(comps), r_levene("unbalanced"))


def test_method_without_any_success_is_not_estimable() -> None:
    errors = successful_errors("unbalanced")
    errors = errors[errors["method"] != "bessel"]
    comps = {c.name: c for c in st.all_comparisons(errors, METHODS, VARIANTS, "proposed")}
    assert not comps["Proposed vs Bessel"].estimable
    assert any("no successful trial at all" in n for n in comps["Proposed vs Bessel"].notes)
    assert comps["Proposed vs CIMB"].estimable
    assert set(st.anova_frame(list(comps.values()))["comparison"]) == {"Proposed vs CIMB"}


def test_no_residual_df_is_not_estimable() -> None:
    rows = [(m, v, 1.0 + i + 3 * j) for i, m in enumerate(["proposed", "cimb"])
            for j, v in enumerate(["a-1", "a-2"])]
    errors = pd.DataFrame(rows, columns=["method", "variant", "error_m"])
    comp = st.analyse_comparison(errors, ["proposed", "cimb"], ["a-1", "a-2"], "x")
    assert not comp.estimable
    assert any("residual" in n for n in comp.notes)


def test_partial_eta_sq_definition() -> None:
    comps = st.all_comparisons(successful_errors("unbalanced"), METHODS, VARIANTS, "proposed")
    t = comps[0].anova[3].set_index("term")
    ss_res = t.loc["Residual", "sum_sq"]
    for term in ("method", "variant", "method:variant"):
        ss = t.loc[term, "sum_sq"]
        assert t.loc[term, "partial_eta_sq"] == pytest.approx(ss / (ss + ss_res), rel=1e-14)


def test_natural_order_and_labels() -> None:
    assert st.order_variants(["b-1", "a-10", "a-2", "c-1", "a-1"]) == [
        "a-1", "a-2", "a-10", "b-1", "c-1"]
    assert st.order_methods(["zeta", "bessel", "proposed", "alpha", "cimb"]) == [
        "proposed", "cimb", "bessel", "alpha", "zeta"]
    assert [st.method_label(m) for m in ("proposed", "cimb", "bessel", "other")] == [
        "Proposed", "CIMB", "Bessel", "other"]


def test_two_methods_give_all_and_the_pair_one_method_gives_nothing() -> None:
    errors = successful_errors("unbalanced")
    two = errors[errors["method"] != "bessel"]
    comps = st.all_comparisons(two, ["proposed", "cimb"], VARIANTS, "proposed")
    assert [c.name for c in comps] == ["all", "Proposed vs CIMB"]
    a = st.anova_frame(comps)
    assert np.allclose(a[a.comparison == "all"]["sum_sq"].to_numpy(),
                       a[a.comparison == "Proposed vs CIMB"]["sum_sq"].to_numpy())
    assert st.all_comparisons(errors[errors["method"] == "cimb"], ["cimb"], VARIANTS, "cimb") == []


@pytest.mark.parametrize("k,n", [(0, 4), (3, 4), (4, 4), (1, 10), (7, 10), (50, 90)])
def test_wilson_interval_matches_statsmodels(k, n):
    from statsmodels.stats.proportion import proportion_confint

    from sourcetrack.report.stats import wilson_interval

    lo, hi = wilson_interval(k, n)
    ref_lo, ref_hi = proportion_confint(k, n, alpha=0.05, method="wilson")
    assert lo == pytest.approx(ref_lo, abs=1e-12) and hi == pytest.approx(ref_hi, abs=1e-12)
    assert 0.0 <= lo <= k / n <= hi <= 1.0


@pytest.mark.parametrize("name", ["paired_mixed", "paired_separated"])
def test_wilson_interval_matches_r_prop_test(name: str) -> None:
    """R's prop.test(correct = FALSE) interval is Wilson's (fixtures/make_inference_fixture.R)."""
    from sourcetrack.report.stats import wilson_interval
    from tests.report.oracle import close, r_table

    ref = r_table(name, "wilson")
    assert len(ref) == 15
    if name == "paired_separated":  # the ends: 0/n and n/n
        assert (ref["successes"] == 0).any() and (ref["successes"] == ref["trials"]).any()
    for r in ref.itertuples(index=False):
        lo, hi = wilson_interval(int(r.successes), int(r.trials))
        assert close(lo, float(r.lower)) or abs(lo - float(r.lower)) < 1e-15, r
        assert close(hi, float(r.upper)) or abs(hi - float(r.upper)) < 1e-15, r
