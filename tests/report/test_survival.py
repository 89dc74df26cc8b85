"""Kaplan-Meier and log-rank against R's survival package (fixtures/make_inference_fixture.R),
and the time-to-event rule."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from sourcetrack.report import survival as sv
from tests.report.oracle import (
    PAIRED,
    PAIRED_MAX_TIME_S,
    PAIRED_METHODS,
    PAIRED_VARIANTS,
    close,
    paired_trials,
    r_table,
)


@pytest.mark.parametrize("name", PAIRED)
def test_kaplan_meier_matches_survfit(name: str) -> None:
    ours = sv.km_frame(paired_trials(name), PAIRED_METHODS, PAIRED_MAX_TIME_S)
    ref = r_table(name, "km")
    assert len(ours) == len(ref)
    m = ours.merge(ref, left_on=["method", "time_s"], right_on=["method", "time"],
                   suffixes=("", "_R"), validate="one_to_one")
    assert len(m) == len(ref)
    for r in m.itertuples(index=False):
        assert (r.n_risk, r.n_event) == (r.n_risk_R, r.n_event_R), r
        assert close(r.surv, float(r.surv_R)), r
        assert close(r.surv_se, float(r.std_err)), r  # Greenwood


@pytest.mark.parametrize("name", PAIRED)
def test_logrank_matches_survdiff(name: str) -> None:
    ours = sv.logrank_frame(sv.logrank_tests(paired_trials(name), PAIRED_METHODS,
                                             PAIRED_MAX_TIME_S))
    ref = r_table(name, "logrank")
    assert len(ours) == len(ref) == 8
    m = ours.merge(ref, on=["comparison", "stratified"], suffixes=("", "_R"),
                   validate="one_to_one")
    assert len(m) == 8
    for r in m.itertuples(index=False):
        assert r.df == r.df_R
        assert close(r.chisq, float(r.chisq_R)) and close(r.p, float(r.p_R)), r


def test_event_is_localised_and_others_censored_at_max_time() -> None:
    t = pd.DataFrame({"success": [True, True, False], "localised": [1.0, 0.0, 0.0],
                      "runtime_s": [50.0, 80.0, 600.0], "method": "m", "variant": "v"})
    time, event = sv.time_to_event(t, 600.0)
    assert time.tolist() == [50.0, 600.0, 600.0] and event.tolist() == [True, False, False]
    t["localised"] = np.nan  # not recorded: the paper's success is the event
    assert sv.event_column(t) == "success"
    time, event = sv.time_to_event(t, 600.0)
    assert time.tolist() == [50.0, 80.0, 600.0] and event.tolist() == [True, True, False]


def test_km_without_early_censoring_is_the_empirical_fraction() -> None:
    """Only censoring at the limit: 1 - S(t) is the fraction localised by t."""
    time = np.array([10.0, 20.0, 20.0, 40.0, 600.0, 600.0])
    event = np.array([1, 1, 1, 1, 0, 0], bool)
    sf = sv.kaplan_meier(time, event)
    assert sf.surv_times.tolist() == [10.0, 20.0, 40.0]
    assert 1 - sf.surv_prob == pytest.approx([1 / 6, 3 / 6, 4 / 6], rel=1e-12)
    assert sv.median_time(time, event) == 20.0
    assert math.isnan(sv.median_time(time[3:], event[3:]))  # 1 of 3: never half


def test_figure_renders_every_variant() -> None:
    fig = sv.km_figure(paired_trials("paired_mixed"), PAIRED_METHODS, PAIRED_VARIANTS,
                       PAIRED_MAX_TIME_S)
    assert fig.name == "time_to_localise" and fig.png[:4] == b"\x89PNG"
    assert fig.pdf[:5] == b"%PDF-" and "censored at max_time = 600 s" in fig.caption


def test_end_labels_are_spread_and_stay_under_the_top() -> None:
    ends = [(1.0, "4/4", "g"), (1.0, "4/4", "o"), (0.75, "3/4", "b"), (0.2, "1/5", "r")]
    ys = [y for y, _, _ in sv.spread_labels(ends, gap=0.08)]
    assert max(ys) == 1.0 and ys == sorted(ys)
    assert min(b - a for a, b in zip(ys, ys[1:], strict=False)) >= 0.08 - 1e-12
    assert ys[0] == 0.2  # far from the others: left where its curve ends
