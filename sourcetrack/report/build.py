"""``build_report``: read a study's trials, analyse them, write every report file atomically.

Everything is computed in memory first and only then written, each file by write-then-rename,
so a run that fails (bad input, a bug) leaves an earlier report exactly as it was.
"""

from __future__ import annotations

import json
import math
import pickle
import re
import warnings
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sourcetrack.atomic import write_bytes_atomic
from sourcetrack.errors import InputError
from sourcetrack.manifest import FILE_NAME as MANIFEST_FILE
from sourcetrack.manifest import read_manifest
from sourcetrack.report import document as d
from sourcetrack.report import exploration, figures, inference, tables, workers
from sourcetrack.report.options import MAIN_LABEL, check_jobs, check_labels
from sourcetrack.report.sensitivity.comparison import AlternativeResult, compare
from sourcetrack.report.sensitivity.export import Sensitivity
from sourcetrack.report.sensitivity.figure import success_figure
from sourcetrack.report.sensitivity.section import section_blocks
from sourcetrack.report.sensitivity.study import Study, make_study
from sourcetrack.report.stats import (
    ALPHA,
    Comparison,
    add_method_labels,
    all_comparisons,
    anova_frame,
    levene_frame,
    marginal_means,
    method_label,
    order_methods,
    order_variants,
)

#: The least of ``outcome.TRIALS_CSV_COLUMNS`` a trials.csv needs (one from another tool may
#: have no more); the others are used when present.
REQUIRED_COLUMNS: tuple[str, ...] = ("variant", "method", "success", "error_m", "runtime_s")
DEFAULT_MAX_TIME_S = 600.0
_TRUE = {"true", "t", "yes", "y", "1", "1.0"}
_FALSE = {"false", "f", "no", "n", "0", "0.0"}


@dataclass
class StudyData:
    """Parsed trials: ``trials`` has an outcome (status != error), ``errored`` crashed."""

    source: Path
    study_dir: Path
    trials: pd.DataFrame  # method, variant, success (bool), error_m, runtime_s (+ extras)
    errored: pd.DataFrame  # rows with status == error (method, variant as given)
    scenario_by_variant: dict[str, str]
    config: dict[str, Any] | None


def resolve_input(results: Path) -> tuple[Path, Path]:
    """(trials.csv, study directory) for a study directory or a CSV path."""
    results = Path(results)
    if results.is_dir():
        csv = results / "trials.csv"
        if not csv.is_file():
            raise InputError("no trials.csv in this directory", path=str(results))
        return csv, results
    if results.is_file():
        return results, results.parent
    raise InputError("no such file or directory", path=str(results))


def _parse_float(col: pd.Series) -> np.ndarray:
    return pd.to_numeric(col.str.strip().replace("", "nan"), errors="coerce").to_numpy(float)


def _bad_rows(mask: np.ndarray, frame: pd.DataFrame, column: str) -> str:
    idx = np.flatnonzero(mask)[:3]
    # +2: header line, 1-based lines
    shown = ", ".join(f"line {int(frame.index[i]) + 2}: {frame[column].iloc[i]!r}" for i in idx)
    more = f" and {int(mask.sum()) - len(idx)} more" if mask.sum() > len(idx) else ""
    return shown + more


def _optional_flag(t: pd.DataFrame, column: str, success: np.ndarray, csv: Path) -> np.ndarray:
    """``localised`` as 1.0/0.0, NaN where not recorded (CSVs from before it existed).

    A localised trial must be a success (localised = success and error within the radius).
    """
    if column not in t.columns:
        return np.full(len(t), np.nan)
    s = t[column].str.strip().str.lower()
    yes, no, blank = s.isin(_TRUE).to_numpy(), s.isin(_FALSE).to_numpy(), s.eq("").to_numpy()
    if not (yes | no | blank).all():
        raise InputError(f"{column} must be boolean (true/false, 1/0) or empty, got "
                         + _bad_rows(~(yes | no | blank), t, column), path=str(csv))
    if (yes & ~success).any():
        raise InputError(f"{column} is true for a trial that did not succeed: "
                         + _bad_rows(yes & ~success, t, column), path=str(csv))
    return np.where(blank, np.nan, yes.astype(float))


def load_trials(csv: Path) -> tuple[pd.DataFrame, pd.DataFrame, dict[str, str]]:
    """Read and validate ``csv``; return (trials with outcome, errored rows, scenario map)."""
    try:
        with warnings.catch_warnings():
            # index_col=False + ParserWarning as error: rows longer than the header are
            # refused instead of silently becoming an index or being cut.
            warnings.simplefilter("error", pd.errors.ParserWarning)
            raw = pd.read_csv(
                csv, dtype=str, keep_default_na=False, skipinitialspace=True, index_col=False
            )
    except pd.errors.EmptyDataError:
        raise InputError("empty file, expected a CSV header and trials", path=str(csv)) from None
    except (pd.errors.ParserError, pd.errors.ParserWarning, UnicodeDecodeError,
            ValueError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"not a readable CSV ({msg})", path=str(csv)) from None
    except OSError as exc:
        raise InputError(f"cannot read ({exc.strerror})", path=str(csv)) from None
    raw.columns = [str(c).strip() for c in raw.columns]
    missing = [c for c in REQUIRED_COLUMNS if c not in raw.columns]
    if missing:
        raise InputError(
            f"missing required column(s): {', '.join(missing)} "
            f"(required: {', '.join(REQUIRED_COLUMNS)})",
            path=str(csv),
        )
    if raw.empty:
        raise InputError("no trials (header only)", path=str(csv))
    for c in ("variant", "method"):
        raw[c] = raw[c].str.strip()
        if (raw[c] == "").any():
            raise InputError(
                f"empty {c} at {_bad_rows((raw[c] == '').to_numpy(), raw, c)}", path=str(csv)
            )
    if "status" in raw.columns:
        is_err = raw["status"].str.strip().str.lower().eq("error").to_numpy()
    else:
        is_err = np.zeros(len(raw), dtype=bool)
    errored = raw[is_err].copy()
    t = raw[~is_err].copy()
    if t.empty:
        raise InputError("every trial has status 'error'; nothing to report", path=str(csv))
    s = t["success"].str.strip().str.lower()
    ok, fail = s.isin(_TRUE).to_numpy(), s.isin(_FALSE).to_numpy()
    if not (ok | fail).all():
        raise InputError(
            "success must be boolean (true/false, 1/0), got "
            + _bad_rows(~(ok | fail), t, "success"),
            path=str(csv),
        )
    t["success"] = ok
    t["localised"] = _optional_flag(t, "localised", ok, csv)
    t["hits"] = _parse_float(t["hits"]) if "hits" in t.columns else np.nan
    for c in ("first_hit_s", "path_m"):  # search effort (studies before them: absent)
        t[c] = _parse_float(t[c]) if c in t.columns else np.nan
    t["error_m"] = _parse_float(t["error_m"])
    t["runtime_s"] = _parse_float(t["runtime_s"])
    for c in ("error_m", "runtime_s"):
        v = t[c].to_numpy(float)
        bad = ok & ~(np.isfinite(v) & (v >= 0))
        if bad.any():
            raise InputError(
                f"{c} must be a finite number >= 0 for a successful trial, got "
                + _bad_rows(bad, raw.loc[t.index], c),
                path=str(csv),
            )
    scen: dict[str, str] = {}
    if "scenario" in t.columns:
        for v, g in t.groupby("variant"):
            vals = set(g["scenario"].str.strip()) - {""}
            if len(vals) == 1:
                scen[str(v)] = vals.pop()
    return t.reset_index(drop=True), errored.reset_index(drop=True), scen


def load_config(study_dir: Path) -> dict[str, Any] | None:
    """The study's manifest (validated: ``sourcetrack.manifest``) as plain data; None without
    one (a trials.csv from another tool)."""
    path = study_dir / MANIFEST_FILE
    if not path.is_file():
        return None
    return read_manifest(path).to_data()


def check_complete(csv: Path, n_rows: int, config: dict[str, Any] | None) -> None:
    """Refuse a trials.csv with fewer rows than its study.json records (a cut or edited file
    would otherwise be reported as if it were the whole study)."""
    summary = (config or {}).get("summary")
    if not isinstance(summary, dict) or not isinstance(summary.get("rows"), int):
        return
    if n_rows != summary["rows"]:
        raise InputError(
            f"has {n_rows} trial rows but study.json records {summary['rows']}: the file is "
            "incomplete or was edited (rerun the same compare to regenerate it)", path=str(csv))


def max_time_from_config(cfg: dict[str, Any] | None) -> tuple[float, str]:
    """The trial time limit: every ``max_time``/``max_time_s`` in study.json, else 600 s."""
    vals = sorted({v for key in ("max_time", "max_time_s") for v in config_values(cfg, key)
                   if v > 0})
    if not vals:
        src = "study.json has no max_time" if cfg is not None else "no study.json"
        return DEFAULT_MAX_TIME_S, f"{src}; failures counted as {DEFAULT_MAX_TIME_S:g} s"
    if len(vals) == 1:
        return vals[0], f"max_time from study.json: {vals[0]:g} s"
    return vals[-1], (
        f"study.json has several max_time values ({', '.join(f'{v:g}' for v in vals)} s); "
        f"failures counted as the largest, {vals[-1]:g} s"
    )


def config_values(cfg: dict[str, Any] | None, key: str) -> list[float]:
    """Every distinct finite number stored under ``key`` anywhere in study.json, sorted."""
    found: list[float] = []

    def walk(x: Any) -> None:
        if isinstance(x, dict):
            for k, v in x.items():
                if k == key and isinstance(v, int | float) and not isinstance(v, bool):
                    found.append(float(v))
                else:
                    walk(v)
        elif isinstance(x, list):
            for v in x:
                walk(v)

    walk(cfg)
    return sorted({v for v in found if math.isfinite(v)})


def _setting(cfg: dict[str, Any] | None, key: str, name: str, unit: str = "",
             percent: bool = False) -> str:
    """``name = value`` from study.json (``name`` alone when it is not recorded)."""
    vals = config_values(cfg, key)
    if not vals:
        return name
    shown = " or ".join(f"{v:.0%}" if percent else f"{v:g}{unit}" for v in vals)
    return f"{name} = {shown}" + (" (by scenario)" if len(vals) > 1 else "")


def success_rule_text(cfg: dict[str, Any] | None, max_time_s: float) -> str:
    """The success rule and its two refinements, with this study's values."""
    return (
        "How a trial is scored. Success (the paper's rule): the tracker's stopping statistic, "
        "the wider of the smallest credible intervals of the x and y marginals (credible mass "
        f"{_setting(cfg, 'sci_mass', 'tracker.sci_mass', percent=True)}), closes to "
        f"{_setting(cfg, 'sci_threshold', 'tau (tracker.sci_threshold)', ' m')} within "
        f"max_time = {max_time_s:g} s, wherever it closes; a trial that does not is a failure "
        "and its runtime is counted as max_time. A success is localised when its estimate is "
        "also within "
        f"{_setting(cfg, 'localised_radius', 'scoring.localised_radius', ' m')} of the true "
        "source; the other successes are false convergences (the belief collapsed far from the "
        "source, often with no hit at all; docs/fidelity.md explains why they happen). A trial "
        "that ended in an error is neither and is left out."
    )


_DROPPED = re.compile(r"^(not estimable: .*); variant (\S+) is dropped from '(.*)'$")


def once_warnings(comps: Sequence[Comparison],
                  comps_localised: Sequence[Comparison] | None) -> list[str]:
    """The "not estimable" notes of every comparison, each cause once: a variant dropped for
    the same reason from several comparisons is one line naming them all."""
    grouped: dict[str, list[str]] = {}
    for group, suffix in ((comps, ""), (comps_localised or (), " (localised only)")):
        for c in group:
            for n in c.notes:
                if not n.startswith("not estimable"):
                    continue
                m = _DROPPED.match(n)
                cause, where = ((f"{m[1]}; variant {m[2]} is dropped from", f"'{m[3]}'{suffix}")
                                if m else (n, ""))
                grouped.setdefault(cause, [])
                if where and where not in grouped[cause]:
                    grouped[cause].append(where)
    return [f"{cause} {', '.join(where)}" if where else cause
            for cause, where in grouped.items()]


DEFAULT_REFERENCE = "proposed"


def resolve_reference(reference: str | None, methods: Sequence[str], source: Path) -> str:
    """The named method; by default the paper's Proposed, or the study's first method when it
    did not run Proposed."""
    if reference is None:
        return DEFAULT_REFERENCE if DEFAULT_REFERENCE in methods else methods[0]
    for m in methods:
        if m == reference:
            return m
    for m in methods:
        if reference.lower() in (m.lower(), method_label(m).lower()):
            return m
    raise InputError(
        f"reference method {reference!r} is not in the data (methods: {', '.join(methods)})",
        path=str(source),
    )


# ----------------------------------------------------------------------------- readings
def _effect_word(eta: float) -> str:
    # Cohen's (1988) conventional benchmarks for (partial) eta squared.
    if eta >= 0.14:
        return "large"
    if eta >= 0.06:
        return "medium"
    if eta >= 0.01:
        return "small"
    return "negligible"


_TERM_WORDS = {"method": "Method", "variant": "Variant", "method:variant": "Interaction"}


def anova_reading(comp: Comparison) -> str:
    """One plain-language paragraph generated from the numbers of the type III table."""
    t3 = comp.anova[3].set_index("term")
    t2 = comp.anova[2].set_index("term")
    res_df = int(t3.loc["Residual", "df"])
    parts = [
        f"{comp.n_obs} successful trials in {len(comp.methods) * len(comp.variants)} cells "
        f"(variants {', '.join(comp.variants)}); type III, sum-to-zero contrasts, alpha = {ALPHA}."
    ]
    for term in ("method", "variant", "method:variant"):
        r = t3.loc[term]
        sig = r["p"] < ALPHA
        parts.append(
            f"{_TERM_WORDS[term]}: {'significant' if sig else 'not significant'} "
            f"(F({int(r['df'])}, {res_df}) = {r['F']:.3g}, {tables.p_text(r['p'])}), partial η² = "
            f"{r['partial_eta_sq']:.3f} ({_effect_word(r['partial_eta_sq'])} by Cohen's "
            "benchmarks)."
        )
    if t3.loc["method:variant", "p"] < ALPHA:
        parts.append(
            "Because the interaction is significant, the difference between methods depends on "
            "the variant; the method main effect is an average over variants and should be read "
            "together with the error figure."
        )
    else:
        parts.append("There is no evidence at 0.05 that the method difference changes with the "
                     "variant.")
    differ = [
        _TERM_WORDS[t] for t in ("method", "variant", "method:variant")
        if (t3.loc[t, "p"] < ALPHA) != (t2.loc[t, "p"] < ALPHA)
    ]
    parts.append(
        "Type II (sensitivity) reaches the same verdict for every term."
        if not differ
        else "Type II (sensitivity) reaches a different verdict for: " + ", ".join(differ) + "."
    )
    mm = marginal_means(comp)
    if mm:
        best = min(mm, key=mm.get)
        parts.append(
            "Unweighted mean of the cell mean errors: "
            + ", ".join(f"{method_label(m)} {v:.3g} m" for m, v in mm.items())
            + f" (lowest: {method_label(best)})."
        )
    return " ".join(parts)


def levene_reading(comp: Comparison) -> str:
    lv = comp.levene
    bits = []
    for center, name in (("median", "median-centred (Brown-Forsythe)"),
                         ("mean", "mean-centred (Levene's original)")):
        r = lv[center]
        if math.isnan(r.p):
            bits.append(f"{name}: undefined (no within-cell spread)")
        else:
            bits.append(f"{name}: W({r.df1}, {r.df2}) = {r.statistic:.3g}, {tables.p_text(r.p)}")
    verdict = {c: (not math.isnan(lv[c].p)) and lv[c].p < ALPHA for c in ("median", "mean")}
    if verdict["median"] and verdict["mean"]:
        tail = ("Both reject equal variances at 0.05: the ANOVA's homogeneity assumption is "
                "doubtful, and with unequal cell sizes its F tests may be too liberal or too "
                "conservative.")
    elif not verdict["median"] and not verdict["mean"]:
        tail = "Neither rejects equal variances at 0.05."
    else:
        which = "median" if verdict["median"] else "mean"
        tail = (f"The two centres disagree: only the {which}-centred test rejects equal "
                "variances at 0.05 (the median-centred one is the more robust to skewed errors).")
    return "Levene's test across the method x variant cells, " + "; ".join(bits) + ". " + tail


# ----------------------------------------------------------------------------- document
CAVEATS: tuple[str, ...] = (
    "Errors are conditioned on success: a method is judged only on the trials it solved, so a "
    "method that fails in the hard cases can look more accurate than one that solves them; read "
    "the error analysis together with the success rates.",
    "The sampling rule depends on outcomes (four trials, then more while fewer than three "
    "succeeded, up to ten), so the cell sizes are not fixed in advance; the ANOVA, Levene, "
    "GLM, paired and log-rank p-values treat them as if they were (a pair beyond the fourth "
    "trial exists because of the earlier outcomes of both cells).",
    "The runtime figure counts every failed trial at the time limit, so its means are censored "
    "and are not mean times to success.",
    "The paper does not state which ANOVA type it used; type III with sum-to-zero contrasts is "
    "primary here and type II is the sensitivity table.",
)


def _anova_section(doc: d.Document, comp: Comparison) -> None:
    title = "All methods" if comp.name == "all" else comp.name
    doc.add(d.Heading(3, title))
    loud = [n for n in comp.notes if n.startswith("not estimable")]
    quiet = [n for n in comp.notes if not n.startswith("not estimable")]
    if loud:  # said loudly once, under Warnings; here what it does to this comparison
        doc.add(d.Bullets(tuple(f"{n.removeprefix('not estimable: ')} (see Warnings)"
                                for n in loud)))
    h, r = tables.counts_rows(comp.counts)
    doc.table(h, r, "Successful trials per cell (before dropping)")
    if quiet:
        doc.add(d.Bullets(tuple(quiet)))
    if not comp.estimable:
        doc.add(d.Para(f"No ANOVA for '{comp.name}': not estimable (see Warnings)."))
    else:
        doc.add(d.Para(anova_reading(comp)))
        for typ, label in ((3, "Type III (sum-to-zero contrasts), primary"),
                           (2, "Type II, sensitivity")):
            h, r = tables.anova_rows(comp.anova[typ])
            doc.table(h, r, f"{title}: {label}")
    if comp.levene:
        doc.add(d.Para(levene_reading(comp)))
        rows = [
            [f"{c} ({'Brown-Forsythe' if c == 'median' else 'original'})",
             tables.fmt_num(v.statistic), str(v.df1), str(v.df2), tables.fmt_p(v.p)]
            for c, v in comp.levene.items()
        ]
        doc.table(["Levene centre", "W", "df1", "df2", "p"], rows, f"{title}: Levene's test")


def _paper_anova_rows(comps: Sequence[Comparison]) -> list[list[str]]:
    ours = {c.name: c for c in comps}
    rows = []
    for name, terms in tables.PAPER_ANOVA.items():
        c = ours.get(name)
        t3 = c.anova[3].set_index("term") if c is not None and c.estimable else None
        for term, p, eta in terms:
            mine_p = tables.fmt_p(t3.loc[term, "p"]) if t3 is not None else "n/a"
            mine_e = tables.fmt_num(t3.loc[term, "partial_eta_sq"], 3) if t3 is not None else "n/a"
            rows.append([name, term, p, eta, mine_p, mine_e])
    return rows


def build_document(
    data: StudyData,
    table: tables.SuccessTable,
    comps: Sequence[Comparison],
    figs: Sequence[figures.RenderedFigure],
    reference: str,
    max_time_note: str,
    extra: Sequence[d.Block] = (),
    comps_localised: Sequence[Comparison] | None = None,
    max_time_s: float = DEFAULT_MAX_TIME_S,
    beyond: Sequence[d.Block] = (),
    strips: Sequence[d.Block] = (),
) -> d.Document:
    """The report; ``beyond`` (the statistics beyond the paper's) follows the paper's tests,
    ``extra`` (the sensitivity section) goes before the configuration."""
    doc = d.Document("sourcetrack study report")
    n_ok = int(data.trials["success"].sum())
    doc.add(d.Para(
        f"Source: {data.source.name} in {data.study_dir}. {len(data.trials)} trials with an "
        f"outcome ({n_ok} successful), {len(data.errored)} crashed trial(s) excluded, "
        f"{len(table.methods)} methods, {len(table.variants)} variants. Reference method for "
        f"the pairwise comparisons: {method_label(reference)}."
    ))
    warnings_ = once_warnings(comps, comps_localised)
    status = (data.config or {}).get("status")
    if isinstance(status, str) and status != "complete":
        warnings_.insert(0, f"study.json says the study status is {status!r}, not 'complete': "
                            "its trials may be incomplete")
    if warnings_:
        doc.add(d.Heading(2, "Warnings"), d.Bullets(tuple(dict.fromkeys(warnings_)), True))

    doc.add(d.Heading(2, "Success rates"))
    doc.add(d.Para(success_rule_text(data.config, max_time_s)))
    h, r = tables.success_rows(table)
    doc.table(h, r, "This study: successes/trials per variant [Wilson score 95 % interval, %]. "
                    "Overall: mean of the per-variant rates (the paper's definition; a mean of "
                    "rates has no binomial interval); Pooled: all successes / all trials.")
    h, r = tables.paper_success_rows()
    doc.table(h, r, "Paper's Table II, for comparison (not a target)")
    h, r = tables.accounting_rows(data.trials, table)
    doc.table(h, r, "Success accounting per cell: S = successes by the paper's rule, L = "
                    "localised, FC = false convergences (S - L), n = trials; no-hit S = "
                    "successes without a single above-threshold probe")
    if len(data.errored):
        cnt = data.errored.groupby(["method", "variant"]).size()
        items = tuple(f"{method_label(m)} / {v}: {n} trial(s)" for (m, v), n in cnt.items())
        doc.add(d.Para("Trials that ended in an error (status = error) are excluded from every "
                       "table and figure:"), d.Bullets(items))
        if "message" in data.errored.columns:
            msgs = sorted(set(data.errored["message"].astype(str)) - {""})[:10]
            if msgs:
                doc.add(d.Code("\n".join(msgs), "error messages (first 10 distinct)"))

    doc.add(d.Heading(2, "Error analysis (successful trials only)"))
    doc.add(d.Para(
        "Two-way ANOVA of the location error, error_m ~ method x variant, on the successful "
        "trials; failed trials are counted in the success rates only. A variant in which some "
        "method of a comparison has no successful trial is dropped from that comparison (the "
        "full model is not estimable with an empty cell)."
    ))
    if not comps:
        doc.add(d.Para("Only one method in the data: no comparison to make."))
    for comp in comps:
        _anova_section(doc, comp)
    doc.add(d.Heading(2, "Error analysis without false convergences (localised trials only)"))
    if comps_localised is None:
        doc.add(d.Para("The trials do not record 'localised' (a study from before it existed): "
                       "no analysis without false convergences."))
    else:
        doc.add(d.Para(
            "The same ANOVA on the localised trials only: a false convergence has an error of "
            "tens to hundreds of metres and can drive the method and variant effects alone."
        ))
        for comp in comps_localised:
            _anova_section(doc, comp)
    rows = _paper_anova_rows(comps)
    if rows:
        doc.table(["Comparison", "Term", "p (paper)", "partial η² (paper)", "p (ours, III)",
                   "partial η² (ours, III)"], rows,
                  "Paper's Table III, for comparison, next to our type III values")
    doc.add(*beyond)

    doc.add(d.Heading(2, "Figures"))
    for f in figs:
        doc.add(d.Image(f"{f.name}.png", f.png, f.caption))
    doc.add(d.Para(max_time_note + "."))
    doc.add(*strips)
    doc.add(*extra)

    doc.add(d.Heading(2, "Study configuration"))
    if data.config is None:
        doc.add(d.Para("No study.json next to the trials: the configuration is unknown."))
    else:
        doc.add(d.Code(json.dumps(data.config, indent=2, sort_keys=False, default=str),
                       "study.json"))
    doc.add(d.Heading(2, "Caveats"), d.Bullets(CAVEATS))
    return doc


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write-then-rename, so a failed report never leaves a half file."""
    write_bytes_atomic(path, data.encode("utf-8") if isinstance(data, str) else data)


#: Draws one trial's thumbnail strip: (trial log, study directory, the plume file study.json
#: names for its scenario or None) -> PNG bytes; raises InputError with the reason it cannot.
TrialStrip = Callable[[Path, Path, "str | None"], bytes]
STRIP_PREFIX = "trial_strip_"


def example_trials(trials: pd.DataFrame, methods: Sequence[str],
                   variants: Sequence[str]) -> pd.DataFrame:
    """The trials the report draws: trial 1 of the first variant for every method (the same
    seed, so the same start drift and, for a stochastic plume, the same realisation)."""
    if not {"log", "trial"} <= set(trials.columns) or not variants:
        return trials.iloc[0:0]
    first = trials[(trials["variant"] == variants[0])
                   & (trials["trial"].str.strip() == "1") & (trials["log"].str.strip() != "")]
    order = {m: k for k, m in enumerate(methods)}
    return first.sort_values("method", key=lambda c: c.map(order)).drop_duplicates("method")


def _each_strip(draw: TrialStrip,
                strips: Sequence[tuple[Path, Path, str | None]]) -> list[bytes | InputError]:
    """Every strip's PNG, or the InputError that says why it cannot be drawn."""
    out: list[bytes | InputError] = []
    for log, study_dir, plume_file in strips:
        try:
            out.append(draw(log, study_dir, plume_file))
        except InputError as exc:
            out.append(exc)
    return out


def _draw_strips(draw: TrialStrip,
                 strips: Sequence[tuple[Path, Path, str | None]]) -> list[bytes | InputError]:
    """A worker's task: ``_each_strip`` by the worker's own copy of the drawer (so one plume
    file open and one set of imports for them all, as in place), the drawer closed after."""
    try:
        return _each_strip(draw, strips)
    finally:
        close = getattr(draw, "close", None)
        if callable(close):
            close()


class StripDrawing:
    """The "Example trials" section: one strip per method (or the reason it is missing).
    ``submit`` hands them to a pool, as one task (when the drawer can be pickled); otherwise
    they are drawn in place when ``blocks`` is called."""

    def __init__(self, data: StudyData, methods: Sequence[str], variants: Sequence[str],
                 draw: TrialStrip) -> None:
        self.variant = variants[0] if variants else ""
        self.draw = draw
        self.study_dir = data.study_dir
        picked = example_trials(data.trials, methods, variants)
        plumes = (data.config or {}).get("plumes") or {}
        self.strips: list[tuple[str, Path, str | None, str]] = []
        for _, row in picked.iterrows():
            method = str(row["method"])
            log = data.study_dir / "trials" / str(row["log"]).strip()
            plume = plumes.get(str(row.get("scenario", "")).strip())
            caption = (f"{method_label(method)}, {self.variant} trial 1 (seed {row['seed']})"
                       if "seed" in row else f"{method_label(method)}, {self.variant} trial 1")
            self.strips.append((method, log, plume, caption))
        self.pending: Future | None = None

    def submit(self, pool: Executor | None) -> None:
        """The strips to ``pool`` (none: they are drawn in ``blocks``)."""
        if pool is None or not self.strips:
            return
        try:
            pickle.dumps(self.draw)
        except (pickle.PicklingError, TypeError, AttributeError):
            return  # e.g. a closure: drawn here
        self.pending = workers.submit(pool, _draw_strips, self.draw, self._inputs())

    def _inputs(self) -> list[tuple[Path, Path, str | None]]:
        return [(log, self.study_dir, plume) for _, log, plume, _ in self.strips]

    def _drawn(self) -> list[bytes | InputError]:
        if self.pending is not None:
            return workers.result(self.pending)
        return _each_strip(self.draw, self._inputs())

    def blocks(self) -> tuple[list[d.Block], list[d.Image]]:
        """The section's blocks and its images (waiting for the strips drawn elsewhere)."""
        if not self.strips:
            return [], []
        blocks: list[d.Block] = [d.Heading(2, "Example trials"), d.Para(
            f"Trial 1 of variant {self.variant} for each method: every method faced the same "
            "seed (start drift, wave motion and, in turbulent water, the plume's realisation). "
            "Each strip shows the search at the updates whose belief the trial log keeps (its "
            "snapshots): above, the plume at that time with the track (white), hits (orange), "
            "the current waypoint (yellow +), the boat (magenta), the estimate (green x) and "
            "its SCI box (dashed); below, the belief relative to its peak (log scale). "
            "`sourcetrack trial ... --animate OUT.gif` makes the film of a trial "
            "(docs/animations.md).")]
        images: list[d.Image] = []
        for (method, _, _, caption), png in zip(self.strips, self._drawn(), strict=True):
            if isinstance(png, InputError):
                blocks.append(d.Para(f"{method_label(method)}: no strip ({png})."))
                continue
            safe = re.sub(r"[^A-Za-z0-9_.-]", "_", method)
            image = d.Image(f"{STRIP_PREFIX}{safe}.png", png, caption)
            blocks.append(image)
            images.append(image)
        return blocks, images


def strip_blocks(data: StudyData, methods: Sequence[str], variants: Sequence[str],
                 draw: TrialStrip) -> tuple[list[d.Block], list[d.Image]]:
    """The "Example trials" section, drawn here (``StripDrawing`` without a pool)."""
    return StripDrawing(data, methods, variants, draw).blocks()


SENSITIVITY_FILES: tuple[str, ...] = (
    "sensitivity.csv", "sensitivity_success.png", "sensitivity_success.pdf",
)
#: Files a report writes only when it has their section: an earlier run's copy is removed
#: when this run has none, so the directory never holds a table the report does not describe.
OPTIONAL_OUTPUTS: tuple[str, ...] = (
    *SENSITIVITY_FILES, exploration.FILE_NAME, "anova_localised.csv", "mcnemar.csv",
    "wilcoxon.csv", "km.csv", "logrank.csv",
)


def exploration_blocks(cells: Sequence[exploration.ExploreCell]) -> list[d.Block]:
    """The "Exploration" section (docs/exploration.md): summed, compact and long tables."""
    blocks: list[d.Block] = [d.Heading(2, "Exploration: finding the plume"), d.Para(
        "Each study's search as its study.json resolves it (search.explore: none is the "
        "paper's search, the tracker steering from the start; cast, lawnmower or spiral steer "
        "the boat until the first above-threshold probe, the tracker updating its belief from "
        "every probe; docs/exploration.md). Cells of the main study and of every alternative "
        "are shown side by side, grouped by the mode that ran, not by the study's label. "
        "Machine-readable: exploration.csv.")]
    h, r = exploration.pooled_rows(cells)
    blocks.append(d.Table(tuple(h), tuple(tuple(x) for x in r), exploration.POOLED_CAPTION))
    for method in dict.fromkeys(c.method for c in cells):  # one narrow table a method
        h, r = exploration.matrix_rows([c for c in cells if c.method == method])
        blocks.append(d.Table(tuple(h), tuple(tuple(x) for x in r),
                              f"{method_label(method)}: {exploration.MATRIX_CAPTION}"))
    h, r = exploration.explore_rows(cells)
    blocks.append(d.Table(tuple(h), tuple(tuple(x) for x in r), exploration.CAPTION))
    return blocks


def load_alternatives(
    alternatives: Sequence[tuple[str, Path]], main: Study
) -> list[AlternativeResult]:
    """Read and validate every alternative study (InputError naming it) and compare each
    with the main study."""
    check_labels([str(lab) for lab, _ in alternatives])
    results = []
    for label, path in alternatives:
        try:
            csv, study_dir = resolve_input(Path(path))
        except InputError as exc:
            raise InputError(f"alternative {label!r}: {exc}") from None
        trials, errored, _ = load_trials(csv)
        config = load_config(study_dir)
        max_time_s, _ = max_time_from_config(config)
        alt = make_study(str(label), csv, study_dir, trials, len(errored), config, max_time_s)
        results.append(compare(main, alt))
    return results


def build_report(
    results: Path,
    out_dir: Path | None = None,
    reference: str | None = None,
    alternatives: Sequence[tuple[str, Path]] | None = None,
    trial_strip: TrialStrip | None = None,
    jobs: int = 1,
) -> Path:
    """Analyse RESULTS (a study directory or a trials.csv) and write the report; return its
    directory (default ``<study dir>/report``). ``alternatives``: (label, study dir or
    trials.csv) pairs compared with RESULTS in a "Sensitivity" section and sensitivity.csv;
    when any of the studies explores (``search.explore``), an "Exploration" section and
    exploration.csv tabulate every study's cells by the explore mode that ran.
    ``trial_strip`` draws the example trials' strips (the report itself never reads a plume:
    the CLI passes ``sourcetrack.animation.StudyStrips``); without it there are none.
    ``jobs`` > 1: the figures and strips are rendered in that many worker processes
    (``sourcetrack.report.workers``) while this one goes on; the files are the same bytes.
    Raises InputError on bad input (before anything is written)."""
    check_jobs(jobs, "jobs")
    data, methods, variants, ref = _read_study(Path(results), reference)
    strips = (StripDrawing(data, methods, variants, trial_strip) if trial_strip is not None
              else None)
    with workers.drawing_pool(jobs, [figures.warm_up]) as pool:
        if strips is not None:  # first: they need only the trials and take the longest
            strips.submit(pool)
        report = _made_report(data, methods, variants, ref, alternatives, strips)
    return _write_report(report, out_dir)


@dataclass
class _MadeReport:
    """Every output of a report, in memory (every figure's bytes resolved)."""

    study_dir: Path
    figs: list[figures.RenderedFigure]
    strip_images: list[d.Image]
    text_outputs: dict[str, str]


def _read_study(results: Path,
                reference: str | None) -> tuple[StudyData, list[str], list[str], str]:
    """The main study's trials (validated), its methods and variants in order, and the
    reference method."""
    csv, study_dir = resolve_input(results)
    trials, errored, scen = load_trials(csv)
    config = load_config(study_dir)
    check_complete(csv, len(trials) + len(errored), config)
    add_method_labels((config or {}).get("method_labels") or {})
    data = StudyData(csv, study_dir, trials, errored, scen, config)
    methods = order_methods(trials["method"])
    variants = order_variants(trials["variant"])
    return data, methods, variants, resolve_reference(reference, methods, csv)


def _made_report(data: StudyData, methods: list[str], variants: list[str], ref: str,
                 alternatives: Sequence[tuple[str, Path]] | None,
                 strips_drawing: StripDrawing | None) -> _MadeReport:
    """Every figure (rendered in the pool ``figures.rendering_in`` names, if any), table and
    the reports, in memory."""
    csv, study_dir, trials, errored, scen, config = (
        data.source, data.study_dir, data.trials, data.errored, data.scenario_by_variant,
        data.config)
    # The two main figures need only the trials: with a pool they render while the
    # alternatives are read and the statistics computed.
    max_time_s, max_time_note = max_time_from_config(config)
    figs = [
        figures.error_figure(trials.loc[trials["success"], ["method", "variant", "error_m",
                                                             "localised"]], methods, variants),
        figures.runtime_figure(trials, methods, variants, max_time_s),
    ]
    sens: Sensitivity | None = None
    main = make_study(MAIN_LABEL, csv, study_dir, trials, len(errored), config, max_time_s)
    if alternatives:
        sens = Sensitivity(main, load_alternatives(alternatives, main))
    studies = [main, *(r.study for r in (sens.results if sens is not None else []))]
    explore_cells = (exploration.explore_cells(studies) if exploration.explores(studies)
                     else None)

    table = tables.success_table(trials, methods, variants, scen)
    errors = trials.loc[trials["success"], ["method", "variant", "error_m"]]
    comps = all_comparisons(errors, methods, variants, ref)
    localised = trials["localised"].to_numpy(float)
    comps_localised = None
    if not np.isnan(localised).all():
        errors_loc = trials.loc[localised == 1.0, ["method", "variant", "error_m"]]
        comps_localised = all_comparisons(errors_loc, methods, variants, ref)
    beyond = inference.analyse(trials, methods, variants, max_time_s, table)
    if beyond.figure is not None:
        figs.append(beyond.figure)
    extra: list[d.Block] = []
    if sens is not None:
        sens_fig = success_figure(sens.main, sens.results)
        figs.append(sens_fig)
        extra = section_blocks(sens.main, sens.results, sens_fig)
    if explore_cells is not None:
        extra = [*exploration_blocks(explore_cells), *extra]
    strips, strip_images = (strips_drawing.blocks() if strips_drawing is not None
                            else ([], []))
    doc = build_document(data, table, comps, figs[:2], ref, max_time_note, extra,
                         comps_localised, max_time_s, beyond.blocks(), strips)
    analysis = {
        "source": str(csv),
        "reference": ref,
        "max_time_s": max_time_s,
        "trials": int(len(trials)),
        "successes": int(trials["success"].sum()),
        "localised": None if comps_localised is None else int((localised == 1.0).sum()),
        "false_convergences": None if comps_localised is None
        else int(trials["success"].sum() - (localised == 1.0).sum()),
        "errored": int(len(errored)),
        "comparisons": [
            {
                "comparison": c.name,
                "methods": list(c.methods),
                "variants": list(c.variants),
                "dropped_variants": {v: list(ms) for v, ms in c.dropped.items()},
                "estimable": c.estimable,
                "n_obs": c.n_obs,
                "notes": c.notes,
            }
            for c in comps
        ],
    }
    analysis["beyond_paper"] = beyond.summary()
    if sens is not None:
        analysis["sensitivity"] = sens.summary()
    text_outputs = {
        "success_rates.csv": tables.csv_text(tables.success_frame(table)),
        "success_rates.md": tables.success_markdown(table),
        "success_rates.tex": tables.success_latex(table),
        "anova.csv": tables.csv_text(anova_frame(comps)),
        "levene.csv": tables.csv_text(levene_frame(comps)),
    }
    if comps_localised is not None:
        text_outputs["anova_localised.csv"] = tables.csv_text(anova_frame(comps_localised))
    text_outputs.update(beyond.outputs())
    if sens is not None:
        text_outputs["sensitivity.csv"] = sens.csv()
    if explore_cells is not None:
        text_outputs[exploration.FILE_NAME] = tables.csv_text(
            exploration.explore_frame(explore_cells))
    text_outputs.update({
        "analysis.json": json.dumps(analysis, indent=2) + "\n",
        "report.md": d.to_markdown(doc),
        "report.html": d.to_html(doc),
    })

    for f in figs:  # every byte here before the pool is shut down
        f.wait()
    return _MadeReport(study_dir, figs, strip_images, text_outputs)


def _write_report(report: _MadeReport, out_dir: Path | None) -> Path:
    """Write every file of ``report`` atomically, the reports last; remove what an earlier
    report wrote that this one does not describe."""
    figs, strip_images, text_outputs = report.figs, report.strip_images, report.text_outputs
    out = Path(out_dir) if out_dir is not None else report.study_dir / "report"
    for f in figs:
        write_atomic(out / f"{f.name}.png", f.png)
        write_atomic(out / f"{f.name}.pdf", f.pdf)
    for image in strip_images:
        write_atomic(out / image.filename, image.png)
    kept = {image.filename for image in strip_images}
    for old in out.glob(f"{STRIP_PREFIX}*.png"):  # an earlier run's, no longer described
        if old.name not in kept:
            old.unlink(missing_ok=True)
    for name, text in text_outputs.items():  # the reports last: they refer to the rest
        write_atomic(out / name, text)
    written = set(text_outputs) | {f"{f.name}.{ext}" for f in figs for ext in ("png", "pdf")}
    for name in OPTIONAL_OUTPUTS:
        if name not in written:
            (out / name).unlink(missing_ok=True)
    return out
