"""Paired tests on the common seeds against R (fixtures/make_inference_fixture.R: binom.test,
p.adjust, wilcox.test) and closed forms."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from sourcetrack.report import paired as pr
from tests.report.oracle import (
    PAIRED,
    PAIRED_METHODS,
    PAIRED_VARIANTS,
    close,
    paired_trials,
    r_table,
)


@pytest.mark.parametrize("name", PAIRED)
def test_mcnemar_matches_r(name: str) -> None:
    rows, notes = pr.mcnemar_table(paired_trials(name), PAIRED_METHODS, PAIRED_VARIANTS)
    assert notes == []
    ours = pr.mcnemar_frame(rows)
    ref = r_table(name, "mcnemar")
    key = ["method_a", "method_b", "variant"]
    assert sorted(map(tuple, ours[key].values)) == sorted(map(tuple, ref[key].values))
    m = ours.merge(ref, on=key, suffixes=("", "_R"), validate="one_to_one")
    for r in m.itertuples(index=False):
        assert (r.n_pairs, r.a_only, r.b_only) == (r.n_pairs_R, r.a_only_R, r.b_only_R), r
        assert close(r.p, float(r.p_R)), r
        assert close(float(r.p_holm), float(r.p_holm_R)), r


@pytest.mark.parametrize("name", PAIRED)
def test_wilcoxon_matches_r(name: str) -> None:
    ours = pr.wilcoxon_frame(pr.wilcoxon_table(paired_trials(name), PAIRED_METHODS))
    ref = r_table(name, "wilcoxon")
    key = ["measure", "method_a", "method_b"]
    m = ours.merge(ref, on=key, suffixes=("", "_R"), validate="one_to_one")
    assert len(m) == len(ref) == 6
    assert m["exact"].any() and not m["exact"].all()  # both branches are checked
    for r in m.itertuples(index=False):
        assert (r.n_pairs, r.n_nonzero, bool(r.exact)) == (r.n_pairs_R, r.n_nonzero_R,
                                                          bool(r.exact_R)), r
        assert close(r.v, float(r.v_R)) and close(r.p, float(r.p_R)), r
        assert close(r.median_diff, float(r.median_diff_R)) or r.median_diff == 0.0, r


@pytest.mark.parametrize("a_only,b_only,p", [(0, 5, 1 / 16), (1, 6, 16 / 128), (3, 3, 1.0),
                                              (0, 0, 1.0), (2, 0, 0.5)])
def test_exact_mcnemar_closed_form(a_only: int, b_only: int, p: float) -> None:
    """2 P(X <= min) for X ~ Binomial(a_only + b_only, 1/2), capped at 1."""
    assert pr.exact_mcnemar_p(a_only, b_only) == pytest.approx(p, rel=1e-12)


def test_signrank_exact_closed_form() -> None:
    """n = 3 untied: V takes 0..6 with counts 1,1,1,2,1,1,1 over 8 sign patterns."""
    assert pr.signrank_exact_p(6, 3) == pytest.approx(2 / 8, rel=1e-12)
    assert pr.signrank_exact_p(0, 3) == pytest.approx(2 / 8, rel=1e-12)
    assert pr.signrank_exact_p(3, 3) == pytest.approx(1.0)
    assert pr.signrank_exact_p(1, 3) == pytest.approx(min(1.0, 2 * 2 / 8), rel=1e-12)
    n, v, p, exact = pr.signed_rank(np.array([1.0, 2.5, 4.0]), np.array([0.0, 0.5, 1.0]))
    assert (n, v, exact) == (3, 6.0, True) and p == pytest.approx(0.25)


def test_signed_rank_all_zero_differences_is_undefined() -> None:
    n, v, p, exact = pr.signed_rank(np.ones(4), np.ones(4))
    assert n == 0 and math.isnan(p) and not exact


def test_holm_matches_hand_computation() -> None:
    # sorted 0.01, 0.02, 0.04 -> 0.03, 0.04, 0.04 (monotone), original order restored
    assert pr.holm([0.04, 0.01, 0.02]) == pytest.approx([0.04, 0.03, 0.04])
    assert pr.holm([0.5, 0.6]) == pytest.approx([1.0, 1.0])


def test_pairs_need_the_same_seed_and_both_cells() -> None:
    t = paired_trials("paired_mixed")
    pairs, notes = pr.pair_trials(t, "proposed", "cimb")
    # cimb/b-2 ran 6 of the variant's 8 trials: only 6 pairs there
    assert (pairs["variant"] == "b-2").sum() == 6 and notes == []
    bad = t.copy()
    sel = (bad["method"] == "cimb") & (bad["variant"] == "a-1") & (bad["trial"] == "3")
    bad.loc[sel, "seed"] = "123"
    pairs2, notes2 = pr.pair_trials(bad, "proposed", "cimb")
    assert len(pairs2) == len(pairs) - 1 and "different seeds" in notes2[0]


def test_mcnemar_counts_by_hand() -> None:
    """Two methods, one variant, four seeds: a wins 2, b wins 1, one tie."""
    t = pd.DataFrame({"method": ["a"] * 4 + ["b"] * 4, "variant": ["v"] * 8,
                      "trial": ["1", "2", "3", "4"] * 2, "seed": ["1", "2", "3", "4"] * 2,
                      "success": [True, True, False, True, False, False, True, True],
                      "error_m": 1.0, "runtime_s": 10.0})
    rows, _ = pr.mcnemar_table(t, ["a", "b"], ["v"])
    per, pooled = rows
    assert (per.n_pairs, per.a_only, per.b_only) == (4, 2, 1)
    assert pooled.variant == pr.POOLED and pooled.p == pytest.approx(1.0)
    assert pooled.p_holm == pytest.approx(1.0)
