"""Sensitivity section: the main study next to named alternative studies (same scenarios and
seeds, one setting changed), so a better idea or a different assumption is measured against the
paper's default instead of replacing it.

Variant matching (documented in the report as it is applied). An alternative's variant is
paired with the main study's variant

1. of the same name; else
2. with the same start index in the paired scenario, where scenarios pair by
   a. the same name, else
   b. the same name but for one ``_tag`` suffix on either side (``a_paper`` <-> ``a``), when
      exactly one candidate fits, else
   c. position in the study (study.json order), only when the scenarios left unpaired are
      equally many on both sides.

A variant's scenario comes from study.json (``scenarios[].variants``), else the trials'
``scenario`` column, else its name (``a-1`` -> ``a``); its start index from the ``start``
column, else the trailing number of its name. What stays unpaired is shown, as its own column,
with "–" for the study that lacks it.

Overall success rate is the paper's: the mean of the per-variant rates. When the two studies
ran different variant sets for a method, the side-by-side comparison (tables, reading) is over
the variants both ran; ``sensitivity.csv``'s ``Overall`` rows are over each study's own
variants, like ``success_rates.csv``.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sourcetrack.report import document as d
from sourcetrack.report.options import (  # noqa: F401  (re-exported)
    MAIN_LABEL,
    check_label,
    check_labels,
    parse_alternative,
)
from sourcetrack.report.stats import method_label, natural_key, order_methods, order_variants
from sourcetrack.report.tables import scenario_of

MISSING = "–"  # en dash: the study has no trial in this cell
CSV_COLUMNS: tuple[str, ...] = (
    "study", "label", "method", "variant", "trials", "successes", "success_rate",
    "mean_error_m", "median_error_m", "mean_runtime_s", "localised", "false_convergences",
)
# Study-level fields of study.json that change what the trials do (run bookkeeping such as
# status, host, timings, plume file paths and library versions other than ours is ignored).
STUDY_FIELDS: tuple[str, ...] = (
    "seed", "methods", "starts", "sampling", "retry_errors", "trial_fn", "versions.sourcetrack",
)
# Fields of a resolved scenario that only name it.
IGNORED_SCENARIO_FIELDS: frozenset[str] = frozenset({"name", "base_dir"})
_TAG = re.compile(r"[A-Za-z][A-Za-z0-9]*")
_ABSENT = object()


# ----------------------------------------------------------------------------- input
@dataclass
class Study:
    """One study as the sensitivity section needs it."""

    label: str
    source: Path  # trials.csv
    study_dir: Path
    trials: pd.DataFrame  # outcome rows (status != error), as load_trials returns them
    n_errored: int
    config: dict[str, Any] | None
    max_time_s: float
    variants: list[str]  # natural order
    scenario_of_variant: dict[str, str]
    index_of_variant: dict[str, int | None]
    scenarios: list[str]  # study.json order, then any others in order of first variant

    @property
    def status(self) -> str | None:
        s = (self.config or {}).get("status")
        return s if isinstance(s, str) else None


def make_study(
    label: str,
    source: Path,
    study_dir: Path,
    trials: pd.DataFrame,
    n_errored: int,
    config: dict[str, Any] | None,
    max_time_s: float,
) -> Study:
    """Attach each variant's scenario and start index (see the module docstring)."""
    variants = order_variants(trials["variant"])
    from_json: dict[str, str] = {}
    order: list[str] = []
    for entry in (config or {}).get("scenarios") or []:
        if isinstance(entry, dict) and isinstance(entry.get("name"), str):
            order.append(entry["name"])
            for v in entry.get("variants") or []:
                from_json.setdefault(str(v), entry["name"])
    scen_col: dict[str, str] = {}
    starts: dict[str, int | None] = {}
    for v, g in trials.groupby("variant", sort=False):
        if "scenario" in g.columns:
            vals = set(g["scenario"].astype(str).str.strip()) - {""}
            if len(vals) == 1:
                scen_col[str(v)] = vals.pop()
        if "start" in g.columns:
            vals = set(g["start"].astype(str).str.strip()) - {""}
            if len(vals) == 1 and (only := vals.pop()).isdigit():
                starts[str(v)] = int(only)
    scen: dict[str, str] = {}
    index: dict[str, int | None] = {}
    for v in variants:
        scen[v] = from_json.get(v) or scen_col.get(v) or scenario_of(v)
        if v in starts:
            index[v] = starts[v]
        else:
            m = re.search(r"[-_](\d+)$", v)
            index[v] = int(m.group(1)) if m else None
    for v in variants:
        if scen[v] not in order:
            order.append(scen[v])
    return Study(label, source, study_dir, trials, n_errored, config, max_time_s, variants,
                 scen, index, order)


# ----------------------------------------------------------------------------- matching
@dataclass
class Matching:
    """How an alternative's variants map onto the joint columns (main variant names)."""

    column_of: dict[str, str]  # alternative variant -> joint column
    scenario_pairs: list[tuple[str, str, str]]  # (main scenario, alt scenario, rule)
    main_only_scenarios: list[str]
    alt_only_scenarios: list[str]
    columns: list[str]  # joint order: main variants, then unpaired alternative variants
    main_only: list[str]  # main variants without a counterpart
    alt_only: list[str]  # alternative variants without a counterpart (original names)


def _suffix_tag(a: str, b: str) -> str | None:
    """``tag`` when ``a == b + '_' + tag`` or ``b == a + '_' + tag`` (tag one word)."""
    for long, short in ((a, b), (b, a)):
        if long.startswith(short + "_") and _TAG.fullmatch(long[len(short) + 1:]):
            return long[len(short) + 1:]
    return None


def pair_scenarios(
    main: Sequence[str], alt: Sequence[str]
) -> tuple[list[tuple[str, str, str]], list[str], list[str]]:
    """(pairs (main, alt, rule), main-only, alt-only) by name, one-suffix, then position."""
    pairs: list[tuple[str, str, str]] = []
    rest_m = list(main)
    rest_a: list[str] = []
    for s in alt:
        if s in rest_m:
            pairs.append((s, s, "same name"))
            rest_m.remove(s)
        else:
            rest_a.append(s)
    still: list[str] = []
    for s in rest_a:
        cands = [m for m in rest_m if _suffix_tag(s, m) is not None]
        if len(cands) == 1:
            pairs.append((cands[0], s, f"same name but for the suffix _{_suffix_tag(s, cands[0])}"))
            rest_m.remove(cands[0])
        else:
            still.append(s)
    if still and len(still) == len(rest_m):
        pairs += [(m, s, "by position in the study") for m, s in zip(rest_m, still, strict=True)]
        rest_m, still = [], []
    rank = {s: i for i, s in enumerate(main)}
    pairs.sort(key=lambda p: rank[p[0]])
    return pairs, rest_m, still


def match_variants(main: Study, alt: Study) -> Matching:
    """Pair the alternative's variants with the main study's (rules in the module docstring)."""
    pairs, m_only_s, a_only_s = pair_scenarios(main.scenarios, alt.scenarios)
    to_main_scen = {a: m for m, a, _ in pairs}
    by_key = {(main.scenario_of_variant[v], main.index_of_variant[v]): v for v in main.variants}
    taken: set[str] = set()
    column_of: dict[str, str] = {}
    for v in alt.variants:  # 1. same variant name
        if v in main.variants:
            column_of[v] = v
            taken.add(v)
    for v in alt.variants:  # 2. paired scenario, same start index
        if v in column_of:
            continue
        s, i = alt.scenario_of_variant[v], alt.index_of_variant[v]
        target = by_key.get((to_main_scen.get(s, ""), i)) if i is not None else None
        if target is not None and target not in taken:
            column_of[v] = target
            taken.add(target)
    alt_only = [v for v in alt.variants if v not in column_of]
    names = set(main.variants)
    for v in alt_only:
        col = v if v not in names else f"{v} ({alt.label})"
        column_of[v] = col
        names.add(col)
    columns = list(main.variants) + sorted((column_of[v] for v in alt_only), key=natural_key)
    main_only = [v for v in main.variants if v not in taken]
    return Matching(column_of, pairs, m_only_s, a_only_s, columns, main_only, alt_only)


# ----------------------------------------------------------------------------- config diff
@dataclass(frozen=True)
class DiffRow:
    field: str  # dotted path, e.g. guidance.policy
    where: str  # "study", "all scenarios", or "a" / "a ↔ a_paper"
    main: str
    alt: str


@dataclass
class ConfigDiff:
    rows: list[DiffRow] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    known: bool = True  # False: a study.json is missing, nothing could be compared


def flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts -> {dotted.path: leaf}; lists and scalars are leaves."""
    if not isinstance(data, dict):
        return {prefix: data} if prefix else {}
    out: dict[str, Any] = {}
    for k, v in data.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) and v:
            out.update(flatten(v, key))
        else:
            out[key] = v
    return out


def fmt_value(v: Any) -> str:
    """A config value as one short line: null/true/false, numbers without trailing zeros."""
    if v is _ABSENT:
        return "(absent)"
    if v is None or isinstance(v, bool):
        return json.dumps(v)
    if isinstance(v, float):
        return f"{v:.12g}"
    if isinstance(v, int | str):
        return str(v)
    return json.dumps(v, separators=(", ", ": "), default=str)


def _same(a: Any, b: Any) -> bool:
    """Equal values (600 == 600.0; lists and dicts element-wise), a bool never equal to 1."""
    if (a is _ABSENT) != (b is _ABSENT) or isinstance(a, bool) != isinstance(b, bool):
        return False
    try:
        return bool(a == b)
    except (TypeError, ValueError):
        return json.dumps(a, sort_keys=True, default=str) == json.dumps(b, sort_keys=True,
                                                                        default=str)


def _differences(a: dict[str, Any], b: dict[str, Any]) -> list[tuple[str, Any, Any]]:
    keys = list(a) + [k for k in b if k not in a]
    return [(k, a.get(k, _ABSENT), b.get(k, _ABSENT)) for k in keys
            if not _same(a.get(k, _ABSENT), b.get(k, _ABSENT))]


def _resolved(cfg: dict[str, Any] | None) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for entry in (cfg or {}).get("scenarios") or []:
        if isinstance(entry, dict) and isinstance(entry.get("resolved"), dict):
            flat = flatten(entry["resolved"])
            out[str(entry.get("name"))] = {
                k: v for k, v in flat.items() if k not in IGNORED_SCENARIO_FIELDS
            }
    return out


def config_diff(main: Study, alt: Study, matching: Matching) -> ConfigDiff:
    """Dotted fields whose values differ between the two study.json files: study settings,
    then the resolved scenarios of each paired scenario (names and base_dir ignored)."""
    if main.config is None or alt.config is None:
        which = " and ".join(
            s.label for s in (main, alt) if s.config is None
        )
        return ConfigDiff(notes=[f"no study.json for {which}: the configuration difference "
                                 "is unknown"], known=False)
    diff = ConfigDiff()
    m_flat, a_flat = flatten(main.config), flatten(alt.config)
    pick = {k: m_flat.get(k, _ABSENT) for k in m_flat if _is_study_field(k)}
    pick_a = {k: a_flat.get(k, _ABSENT) for k in a_flat if _is_study_field(k)}
    for k, va, vb in _differences(pick, pick_a):
        diff.rows.append(DiffRow(k, "study", fmt_value(va), fmt_value(vb)))
    m_res, a_res = _resolved(main.config), _resolved(alt.config)
    per_field: dict[str, list[tuple[str, str, str]]] = {}
    compared = 0
    for ms, as_, _rule in matching.scenario_pairs:
        if ms not in m_res or as_ not in a_res:
            diff.notes.append(f"no resolved configuration for scenario "
                              f"{ms if ms not in m_res else as_} in study.json")
            continue
        compared += 1
        where = ms if ms == as_ else f"{ms} ↔ {as_}"
        for k, va, vb in _differences(m_res[ms], a_res[as_]):
            per_field.setdefault(k, []).append((where, fmt_value(va), fmt_value(vb)))
    for k, hits in per_field.items():
        values = {(m, a) for _, m, a in hits}
        if len(hits) == compared and len(values) == 1 and compared > 1:
            m, a = values.pop()
            diff.rows.append(DiffRow(k, "all scenarios", m, a))
        else:
            diff.rows += [DiffRow(k, w, m, a) for w, m, a in hits]
    # study settings first, then what changed in every scenario, then per-scenario changes
    rank = {"study": 0, "all scenarios": 1}
    diff.rows.sort(key=lambda r: rank.get(r.where, 2))
    for s in matching.main_only_scenarios:
        diff.notes.append(f"scenario {s} is only in the main study")
    for s in matching.alt_only_scenarios:
        diff.notes.append(f"scenario {s} is only in {alt.label}")
    return diff


def _is_study_field(key: str) -> bool:
    return any(key == f or key.startswith(f + ".") for f in STUDY_FIELDS)


# ----------------------------------------------------------------------------- numbers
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
    sel = t[t[column].isin(list(variants))]
    rates = [sel.loc[sel[column] == v, "success"].mean() for v in variants
             if (sel[column] == v).any()]
    rate = float(np.mean(rates)) if rates else math.nan
    return cell_stats(sel, max_time_s, rate, len(rates))


def _with_column(study: Study, column_of: dict[str, str] | None) -> pd.DataFrame:
    cols = ["method", "variant", "success", "localised", "error_m", "runtime_s"]
    t = study.trials[[c for c in cols if c in study.trials.columns]].copy()
    t["column"] = t["variant"].map(column_of) if column_of else t["variant"]
    return t


def _rows(study: Study, column_of: dict[str, str] | None) -> list[dict[str, Any]]:
    """``sensitivity.csv`` rows of one study: its cells under the joint variant names (an
    alternative's mapped to the main study's), then ``Overall`` over its own variants."""
    t = _with_column(study, column_of)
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
            })
    return rows


# ----------------------------------------------------------------------------- comparison
@dataclass
class MethodComparison:
    method: str
    shared: list[str]  # joint columns both studies ran for this method
    main: CellStats | None  # over ``shared`` (None: the study did not run the method)
    alt: CellStats | None

    @property
    def delta_points(self) -> float:
        if self.main is None or self.alt is None:
            return math.nan
        return 100.0 * (self.alt.success_rate - self.main.success_rate)


@dataclass
class AlternativeResult:
    study: Study
    matching: Matching
    diff: ConfigDiff
    methods: list[str]
    main_cells: dict[tuple[str, str], CellStats]  # (method, column)
    alt_cells: dict[tuple[str, str], CellStats]
    per_method: list[MethodComparison]
    own_overall: dict[str, tuple[CellStats | None, CellStats | None]]  # all own variants
    paired: dict[str, tuple[int, int, int]]  # method -> (pairs, fail->success, success->fail)

    @property
    def sets_differ(self) -> bool:
        return any(
            set(self._cols(self.main_cells, m)) != set(self._cols(self.alt_cells, m))
            for m in self.methods
        )

    @staticmethod
    def _cols(cells: dict[tuple[str, str], CellStats], method: str) -> list[str]:
        return [c for (m, c) in cells if m == method]


def _cells(t: pd.DataFrame, max_time_s: float) -> dict[tuple[str, str], CellStats]:
    return {(str(m), str(c)): cell_stats(g, max_time_s)
            for (m, c), g in t.groupby(["method", "column"], sort=False)}


def _paired_outcomes(main: Study, alt: Study, column_of: dict[str, str]
                     ) -> dict[str, tuple[int, int, int]]:
    """Trials of the same (paired) variant, method and trial index drawn with the same seed in
    both studies: the same random draws, so an outcome change is due to the setting."""
    need = {"trial", "seed"}
    if not (need <= set(main.trials.columns) and need <= set(alt.trials.columns)):
        return {}
    cols = ["method", "variant", "trial", "seed", "success"]
    a = alt.trials[cols].copy()
    a["variant"] = a["variant"].map(column_of)
    m = main.trials[cols]
    j = m.merge(a, on=["method", "variant", "trial", "seed"], suffixes=("_m", "_a"))
    out = {}
    for meth, g in j.groupby("method", sort=False):
        sm, sa = g["success_m"].to_numpy(bool), g["success_a"].to_numpy(bool)
        out[str(meth)] = (len(g), int((~sm & sa).sum()), int((sm & ~sa).sum()))
    return out


def compare(main: Study, alt: Study) -> AlternativeResult:
    """Everything the section shows for one alternative."""
    matching = match_variants(main, alt)
    diff = config_diff(main, alt, matching)
    tm, ta = _with_column(main, None), _with_column(alt, matching.column_of)
    methods = order_methods(list(tm["method"]) + list(ta["method"]))
    main_cells, alt_cells = _cells(tm, main.max_time_s), _cells(ta, alt.max_time_s)
    per_method, own = [], {}
    for m in methods:
        cm = {c for (mm, c) in main_cells if mm == m}
        ca = {c for (mm, c) in alt_cells if mm == m}
        shared = [c for c in matching.columns if c in cm and c in ca]
        sm = overall_stats(tm[tm["method"] == m], main.max_time_s, shared, "column") \
            if cm else None
        sa = overall_stats(ta[ta["method"] == m], alt.max_time_s, shared, "column") \
            if ca else None
        per_method.append(MethodComparison(m, shared, sm, sa))
        own[m] = (
            overall_stats(tm[tm["method"] == m], main.max_time_s, sorted(cm, key=natural_key),
                          "column") if cm else None,
            overall_stats(ta[ta["method"] == m], alt.max_time_s, sorted(ca, key=natural_key),
                          "column") if ca else None,
        )
    paired = _paired_outcomes(main, alt, matching.column_of)
    return AlternativeResult(alt, matching, diff, methods, main_cells, alt_cells, per_method,
                             own, paired)


# ----------------------------------------------------------------------------- text
def _pct(x: float) -> str:
    return MISSING if x is None or math.isnan(x) else f"{100.0 * x:.1f}%"


def _num(x: float | None, digits: int = 3) -> str:
    if x is None or math.isnan(x):
        return MISSING
    return f"{x:.{digits}g}" if abs(x) < 1000 else f"{x:.0f}"


def _points(x: float) -> str:
    if math.isnan(x):
        return "n/a"
    if abs(x) < 0.05:
        return "no change"
    return f"{'+' if x > 0 else '−'}{abs(x):.1f} points"


def _cell(s: CellStats | None) -> str:
    return MISSING if s is None else f"{_pct(s.success_rate)} ({s.successes}/{s.trials})"


def row_label(method: str, label: str) -> str:
    return f"{method_label(method)} ({label})"


def success_rows(res: AlternativeResult) -> tuple[list[str], list[list[str]]]:
    """Side-by-side success table: per method a main row and an alternative row."""
    cols = res.matching.columns
    header = ["Method (study)", *cols, "Overall"]
    if res.sets_differ:
        header.append("Overall (shared variants)")
    rows = []
    for mc in res.per_method:
        for label, cells, own, shared in (
            (MAIN_LABEL, res.main_cells, res.own_overall[mc.method][0], mc.main),
            (res.study.label, res.alt_cells, res.own_overall[mc.method][1], mc.alt),
        ):
            row = [row_label(mc.method, label), *(_cell(cells.get((mc.method, c))) for c in cols),
                   _pct(own.success_rate) if own else MISSING]
            if res.sets_differ:
                row.append(_pct(shared.success_rate) if shared else MISSING)
            rows.append(row)
    return header, rows


def method_rows(res: AlternativeResult) -> tuple[list[str], list[list[str]]]:
    header = ["Method (study)", "Variants", "Trials", "Successes", "Localised",
              "False convergences", "Overall success", "Mean error (m)", "Median error (m)",
              "Mean runtime (s)"]
    rows = []
    for mc in res.per_method:
        for label, s in ((MAIN_LABEL, mc.main), (res.study.label, mc.alt)):
            if s is None:
                rows.append([row_label(mc.method, label), MISSING, "0", "0", *[MISSING] * 6])
            else:
                rows.append([row_label(mc.method, label), str(s.n_variants), str(s.trials),
                             str(s.successes),
                             MISSING if s.localised is None else str(s.localised),
                             MISSING if s.localised is None else str(s.false_convergences),
                             _pct(s.success_rate), _num(s.mean_error_m),
                             _num(s.median_error_m), _num(s.mean_runtime_s)])
    return header, rows


def reading(main: Study, res: AlternativeResult) -> str:
    """Plain-language paragraph generated from the numbers: who gains or loses how much."""
    lab = res.study.label
    both = [mc for mc in res.per_method if mc.main is not None and mc.alt is not None]
    if not both:
        return (f"No method was run in both the main study and {lab}: nothing to compare.")
    scope = "" if not res.sets_differ else ", over the variants both studies ran"
    parts = [
        f"{lab} against the main study, overall success rate (mean of the per-variant "
        f"rates{scope}): "
        + "; ".join(f"{method_label(mc.method)} {_pct(mc.main.success_rate)} → "
                    f"{_pct(mc.alt.success_rate)} ({_points(mc.delta_points)})" for mc in both)
        + "."
    ]
    gains = [mc for mc in both if mc.delta_points >= 0.05]
    losses = [mc for mc in both if mc.delta_points <= -0.05]
    for word, group, pick in (("gain", gains, max), ("loss", losses, min)):
        if group:
            best = pick(mc.delta_points for mc in group)
            who = [method_label(mc.method) for mc in group
                   if abs(mc.delta_points - best) < 0.05]
            parts.append(f"Largest {word}: {' and '.join(who)} ({_points(best)}).")
    if not gains and not losses:
        parts.append("No method's overall success rate changes.")
    parts.append(
        "Location error of the successful trials, mean (median): "
        + "; ".join(f"{method_label(mc.method)} {_num(mc.main.mean_error_m)} "
                    f"({_num(mc.main.median_error_m)}) m → {_num(mc.alt.mean_error_m)} "
                    f"({_num(mc.alt.median_error_m)}) m" for mc in both)
        + ". Mean runtime, failures at the time limit: "
        + "; ".join(f"{method_label(mc.method)} {_num(mc.main.mean_runtime_s)} s → "
                    f"{_num(mc.alt.mean_runtime_s)} s" for mc in both)
        + "."
    )
    sizes = [s.trials for cells in (res.main_cells, res.alt_cells) for s in cells.values()
             if s.trials]
    nvar = max((mc.main.n_variants for mc in both), default=1)
    if sizes:
        lo, hi = min(sizes), max(sizes)
        parts.append(
            f"Cells hold {lo}–{hi} trials, so one trial moves a cell's rate by "
            f"{100 / hi:.0f}–{100 / lo:.0f} points and an Overall over {nvar} variants by "
            f"{100 / hi / nvar:.1f}–{100 / lo / nvar:.1f} points: differences of that size are "
            "within what a single trial can produce."
            if lo != hi else
            f"Cells hold {lo} trials each, so one trial moves a cell's rate by {100 / lo:.0f} "
            f"points and an Overall over {nvar} variants by {100 / lo / nvar:.1f} points."
        )
    if res.paired:
        n = sum(p[0] for p in res.paired.values())
        flips = []
        for m in order_methods(res.paired):
            pairs, up, down = res.paired[m]
            change = ", ".join(x for x in (f"{up} failure(s) → success" if up else "",
                                           f"{down} success(es) → failure" if down else "") if x)
            flips.append(f"{method_label(m)} ({pairs}): {change or 'no outcome changes'}")
        parts.append(
            f"{n} trials share variant, method, trial index and seed with a main-study trial "
            "(the same random draws); among them, per method (paired trials): "
            + "; ".join(flips) + "."
        )
    elif {"seed", "trial"} <= set(main.trials.columns):
        parts.append("No trial shares its seed with a main-study trial (the seed depends on the "
                     "root seed and the variant name), so the two are independent samples.")
    return " ".join(parts)


def diff_blocks(res: AlternativeResult) -> list[d.Block]:
    lab = res.study.label
    blocks: list[d.Block] = []
    if res.diff.rows:
        header = ["Field", "Where", MAIN_LABEL, lab]
        rows = [[r.field, r.where, r.main, r.alt] for r in res.diff.rows]
        blocks.append(d.Table(tuple(header), tuple(tuple(r) for r in rows),
                              f"Configuration difference, main → {lab} (from the two "
                              "study.json files; names and base_dir ignored)"))
    elif res.diff.known:
        blocks.append(d.Para(f"study.json shows no configuration difference between the main "
                             f"study and {lab} (they may still differ in code or plume files)."))
    if res.diff.notes:
        blocks.append(d.Bullets(tuple(res.diff.notes)))
    return blocks


def matching_items(res: AlternativeResult) -> list[str]:
    """How the alternative's variants were paired, when that is not simply by name."""
    mt, alt = res.matching, res.study
    items = []
    for ms, as_, rule in mt.scenario_pairs:
        vs = [f"{a} → {mt.column_of[a]}" for a in alt.variants
              if alt.scenario_of_variant[a] == as_ and a not in mt.alt_only
              and mt.column_of[a] != a]
        if rule == "same name" and not vs:
            continue
        items.append(f"scenario {as_} ↔ {ms} ({rule}); variants by start index"
                     + (": " + ", ".join(vs) if vs else ""))
    if mt.main_only:
        items.append(f"only in the main study (– for {alt.label}): " + ", ".join(mt.main_only))
    if mt.alt_only:
        items.append(f"only in {alt.label} (– for main): "
                     + ", ".join(mt.column_of[v] for v in mt.alt_only))
    return items


def section_blocks(main: Study, results: Sequence[AlternativeResult],
                   figure: Any | None = None) -> list[d.Block]:
    """The report's "Sensitivity" section."""
    blocks: list[d.Block] = [
        d.Heading(2, "Sensitivity"),
        d.Para(
            "Named alternatives, each run as its own study (same scenarios and seeds, one "
            "setting changed), next to this (main) study. Variants are paired by name, else by "
            "start index within paired scenarios (same name; else the same but for one _tag "
            "suffix, e.g. a_paper ↔ a; else position in the study). Overall is the mean of the "
            "per-variant success rates; when the studies ran different variants, the comparison "
            "is over the variants both ran. Errors are of successful trials only; runtimes "
            "count a failure at its study's time limit. Machine-readable: sensitivity.csv."
        ),
    ]
    for res in results:
        alt = res.study
        lab = alt.label
        blocks.append(d.Heading(3, f"{lab} ({alt.study_dir})"))
        n_ok = int(alt.trials["success"].sum())
        blocks.append(d.Para(
            f"Alternative '{lab}': {alt.source.name} in {alt.study_dir}; {len(alt.trials)} "
            f"trials with an outcome ({n_ok} successful), {alt.n_errored} crashed trial(s) "
            "excluded."
        ))
        warn = []
        if alt.status is not None and alt.status != "complete":
            warn.append(f"study.json says the status of {lab} is {alt.status!r}, not "
                        "'complete': its trials may be incomplete")
        if res.sets_differ:
            warn.append(f"the main study and {lab} ran different variant sets; – marks a "
                        "variant a study did not run")
        if warn:
            blocks.append(d.Bullets(tuple(warn), warning=True))
        blocks += diff_blocks(res)
        items = matching_items(res)
        if items:
            blocks += [d.Para("Variant matching:"), d.Bullets(tuple(items))]
        h, r = success_rows(res)
        blocks.append(d.Table(tuple(h), tuple(tuple(x) for x in r),
                              f"Success rates, main and {lab}: successes/trials per variant "
                              f"(– : not run); Overall: mean of the per-variant rates"))
        h, r = method_rows(res)
        cap = ("Per method, over the variants both studies ran: success, location error of "
               "successful trials, runtime (failures at the time limit)")
        blocks.append(d.Table(tuple(h), tuple(tuple(x) for x in r), cap))
        blocks.append(d.Para(reading(main, res)))
    if figure is not None:
        blocks.append(d.Image(f"{figure.name}.png", figure.png, figure.caption))
    return blocks


# ----------------------------------------------------------------------------- figure
def success_figure(main: Study, results: Sequence[AlternativeResult]) -> Any:
    """Overall success rate per method, one bar per study (main first)."""
    from sourcetrack.report import figures  # matplotlib only when drawn

    plt = figures.plt
    labels = [MAIN_LABEL] + [r.study.label for r in results]
    methods = order_methods([m for r in results for m in r.methods])
    vals = np.full((len(labels), len(methods)), np.nan)
    for j, m in enumerate(methods):
        for i, r in enumerate(results):
            own_main, own_alt = r.own_overall.get(m, (None, None))
            if own_main is not None:
                vals[0, j] = 100.0 * own_main.success_rate
            if own_alt is not None:
                vals[i + 1, j] = 100.0 * own_alt.success_rate
    fig, ax = plt.subplots(figsize=(7.0, 3.8), layout="constrained")
    x = np.arange(len(methods), dtype=float)
    width = 0.8 / len(labels)
    for i, lab in enumerate(labels):
        pos = x + (i - (len(labels) - 1) / 2) * width
        ok = np.isfinite(vals[i])
        bars = ax.bar(pos[ok], vals[i][ok], width * 0.95, label=lab)
        ax.bar_label(bars, fmt="%.0f", fontsize=7, padding=1)
    ax.set_xticks(x, [method_label(m) for m in methods])
    ax.set_ylim(0, 110)
    ax.set_ylabel("Overall success rate (%)")
    ax.set_title("Success rate: main study and alternatives")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(frameon=False, fontsize=8, ncols=min(len(labels), 4), loc="upper center",
              bbox_to_anchor=(0.5, -0.1))
    caption = ("Overall success rate (mean of the per-variant rates, each study over its own "
               "variants) per method, the main study and each alternative.")
    return figures._render(fig, "sensitivity_success", caption)


# ----------------------------------------------------------------------------- all
@dataclass
class Sensitivity:
    main: Study
    results: list[AlternativeResult]

    def frame(self) -> pd.DataFrame:
        rows = _rows(self.main, None)
        for r in self.results:
            rows += _rows(r.study, r.matching.column_of)
        return pd.DataFrame(rows, columns=list(CSV_COLUMNS))

    def csv(self) -> str:
        return self.frame().to_csv(index=False, lineterminator="\n")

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
