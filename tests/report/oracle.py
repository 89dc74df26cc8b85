"""Shared helpers for the report tests: the R oracle fixtures (see fixtures/make_fixture.R)."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

FIXTURES = Path(__file__).resolve().parent / "fixtures"
REL_TOL = 1e-8


def successful_errors(name: str) -> pd.DataFrame:
    """Successful, non-crashed trials of a fixture, parsed independently of the report code."""
    raw = pd.read_csv(FIXTURES / f"{name}.csv", dtype=str, keep_default_na=False)
    keep = (raw["status"] != "error") & (raw["success"] == "True")
    out = raw.loc[keep, ["method", "variant", "error_m"]].copy()
    out["error_m"] = out["error_m"].astype(float)
    return out.reset_index(drop=True)


def r_anova(name: str) -> pd.DataFrame:
    return pd.read_csv(FIXTURES / f"{name}_anova_R.csv")


def r_levene(name: str) -> pd.DataFrame:
    return pd.read_csv(FIXTURES / f"{name}_levene_R.csv")


def close(a: float, b: float, rel: float = REL_TOL) -> bool:
    if isinstance(b, float) and math.isnan(b):
        return isinstance(a, float) and math.isnan(a)
    return abs(a - b) <= rel * abs(b)


def assert_anova_matches(ours: pd.DataFrame, ref: pd.DataFrame) -> None:
    """Every R row has exactly one matching row of ours, equal to REL_TOL; same row set."""
    key = ["comparison", "type", "term"]
    assert sorted(map(tuple, ours[key].astype(str).values)) == sorted(
        map(tuple, ref[key].astype(str).values)
    )
    merged = ours.merge(ref, on=key, suffixes=("", "_R"), validate="one_to_one")
    for r in merged.itertuples(index=False):
        assert int(r.df) == int(r.df_R), r
        for col in ("sum_sq", "F", "p", "partial_eta_sq"):
            assert close(float(getattr(r, col)), float(getattr(r, col + "_R"))), (col, r)


def assert_levene_matches(ours: pd.DataFrame, ref: pd.DataFrame) -> None:
    key = ["comparison", "center"]
    assert sorted(map(tuple, ours[key].values)) == sorted(map(tuple, ref[key].values))
    merged = ours.merge(ref, on=key, suffixes=("", "_R"), validate="one_to_one")
    for r in merged.itertuples(index=False):
        assert (int(r.df1), int(r.df2)) == (int(r.df1_R), int(r.df2_R)), r
        assert close(float(r.statistic), float(r.statistic_R)), r
        assert close(float(r.p), float(r.p_R)), r


#: The paired fixtures of make_inference_fixture.R (trial k of a variant: one seed for all).
PAIRED = ("paired_mixed", "paired_separated")
PAIRED_METHODS = ["proposed", "cimb", "bessel"]
PAIRED_VARIANTS = ["a-1", "a-2", "b-1", "b-2"]
PAIRED_MAX_TIME_S = 600.0


def paired_trials(name: str) -> pd.DataFrame:
    """The fixture's trials with an outcome, parsed independently of the report code."""
    raw = pd.read_csv(FIXTURES / f"{name}.csv", dtype=str, keep_default_na=False)
    t = raw[raw["status"] != "error"].copy()
    t["success"] = t["success"] == "True"
    t["localised"] = (t["localised"] == "True").astype(float)
    for c in ("error_m", "runtime_s"):
        t[c] = t[c].astype(float)
    return t.reset_index(drop=True)


def r_table(name: str, what: str) -> pd.DataFrame:
    """``<name>_<what>_R.csv``; "NA" is R's missing value, "null" a model name."""
    return pd.read_csv(FIXTURES / f"{name}_{what}_R.csv", keep_default_na=False,
                       na_values=["NA"])
