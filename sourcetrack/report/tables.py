"""Success-rate table in the paper's Table II layout, and plain-text renderings of the tables.

Rows are methods, columns the variants grouped by scenario, then ``Overall`` and ``Pooled``.
The paper's ``Overall`` is the unweighted mean of the per-variant rates (Bessel:
(60+100+100+50+100+0)/6 = 68.3 %, although 18 of its 33 trials succeeded), so ``Overall`` here
is the same mean; ``Pooled`` is successes / trials over all variants, with the counts.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from sourcetrack.report.stats import method_label, wilson_interval

# docs/method.md §9: the paper's Table II, for comparison only (never a target).
PAPER_SUCCESS_PCT: dict[str, dict[str, float]] = {
    "Proposed": {"a-1": 100, "a-2": 100, "b-1": 100, "b-2": 75, "c-1": 100, "c-2": 100,
                 "Overall": 95.8},
    "CIMB": {"a-1": 100, "a-2": 75, "b-1": 100, "b-2": 75, "c-1": 100, "c-2": 100,
             "Overall": 91.7},
    "Bessel": {"a-1": 60, "a-2": 100, "b-1": 100, "b-2": 50, "c-1": 100, "c-2": 0,
               "Overall": 68.3},
}
PAPER_VARIANTS: tuple[str, ...] = ("a-1", "a-2", "b-1", "b-2", "c-1", "c-2")

# The paper's Table III (pairwise two-way ANOVA on successful trials' errors; type not stated).
PAPER_ANOVA: dict[str, list[tuple[str, str, str]]] = {
    "Proposed vs CIMB": [
        ("method", "0.0038", "0.227"),
        ("variant", "<0.001", "0.531"),
        ("method:variant", "<0.001", "0.535"),
    ],
    "Proposed vs Bessel": [
        ("method", "<0.001", "0.408"),
        ("variant", "<0.001", "0.606"),
        ("method:variant", "0.233", "0.195"),
    ],
}


def scenario_of(variant: str) -> str:
    """``a-1`` -> ``a``; a name without a trailing ``-N`` / ``_N`` is its own scenario."""
    m = re.fullmatch(r"(.+?)[-_](\d+)", str(variant))
    return m.group(1) if m else str(variant)


@dataclass
class SuccessTable:
    methods: list[str]  # method ids, display order
    variants: list[str]  # natural order
    scenarios: list[tuple[str, list[str]]]  # consecutive groups (scenario, its variants)
    successes: pd.DataFrame  # methods x variants, int
    trials: pd.DataFrame  # methods x variants, int (0: no trial in that cell)

    def rate_pct(self, method: str, variant: str) -> float:
        n = int(self.trials.loc[method, variant])
        return 100.0 * int(self.successes.loc[method, variant]) / n if n else math.nan

    def overall_pct(self, method: str) -> float:
        """Unweighted mean of the per-variant rates (the paper's ``Overall``)."""
        rates = [self.rate_pct(method, v) for v in self.variants]
        rates = [r for r in rates if not math.isnan(r)]
        return float(np.mean(rates)) if rates else math.nan

    def pooled(self, method: str) -> tuple[int, int]:
        return int(self.successes.loc[method].sum()), int(self.trials.loc[method].sum())


def success_table(
    trials: pd.DataFrame,
    methods: Sequence[str],
    variants: Sequence[str],
    scenario_by_variant: dict[str, str] | None = None,
) -> SuccessTable:
    """Counts of successes and attempts per method x variant (``trials``: method, variant,
    success; crashed trials must already be removed)."""
    grp = trials.assign(success=trials["success"].astype(bool)).groupby(["method", "variant"])
    succ = grp["success"].sum().unstack("variant")
    tot = grp["success"].size().unstack("variant")
    succ = succ.reindex(index=list(methods), columns=list(variants)).fillna(0).astype(int)
    tot = tot.reindex(index=list(methods), columns=list(variants)).fillna(0).astype(int)
    scen = scenario_by_variant or {}
    groups: list[tuple[str, list[str]]] = []
    for v in variants:
        s = scen.get(v, scenario_of(v))
        if groups and groups[-1][0] == s:
            groups[-1][1].append(v)
        else:
            groups.append((s, [v]))
    return SuccessTable(list(methods), list(variants), groups, succ, tot)


def _pct(x: float) -> str:
    return "n/a" if math.isnan(x) else f"{x:.1f}%"


def wilson_text(successes: int, trials: int) -> str:
    """``[lo–hi]``: the Wilson score 95 % interval in whole percent."""
    lo, hi = wilson_interval(successes, trials)
    return f"[{100 * lo:.0f}–{100 * hi:.0f}]"


def cell_text(table: SuccessTable, method: str, variant: str) -> str:
    """``rate (successes/trials) [Wilson 95 % interval]``."""
    s, n = int(table.successes.loc[method, variant]), int(table.trials.loc[method, variant])
    if n == 0:
        return "n/a (0 trials)"
    return f"{_pct(table.rate_pct(method, variant))} ({s}/{n}) {wilson_text(s, n)}"


def pooled_text(table: SuccessTable, method: str) -> str:
    s, n = table.pooled(method)
    return "n/a" if n == 0 else f"{100.0 * s / n:.1f}% ({s}/{n}) {wilson_text(s, n)}"


def success_frame(table: SuccessTable) -> pd.DataFrame:
    """``success_rates.csv``: one row per method x variant plus an ``Overall`` row per method.

    ``rate_pct`` of ``Overall`` is the mean of the variant rates (paper); ``successes``,
    ``trials`` and ``pooled_rate_pct`` of ``Overall`` are pooled over variants.
    ``wilson_low_pct``/``wilson_high_pct``: the Wilson score 95 % interval of successes/trials
    (of a cell; of the pooled rate for ``Overall``).
    """
    rows = []
    scen = {v: s for s, vs in table.scenarios for v in vs}
    for m in table.methods:
        for v in table.variants:
            s, n = int(table.successes.loc[m, v]), int(table.trials.loc[m, v])
            r = table.rate_pct(m, v)
            lo, hi = wilson_interval(s, n)
            rows.append((method_label(m), m, scen[v], v, s, n, r, r, 100 * lo, 100 * hi))
        s, n = table.pooled(m)
        lo, hi = wilson_interval(s, n)
        rows.append((method_label(m), m, "", "Overall", s, n, table.overall_pct(m),
                     100.0 * s / n if n else math.nan, 100 * lo, 100 * hi))
    return pd.DataFrame(
        rows,
        columns=["method", "method_id", "scenario", "variant", "successes", "trials",
                 "rate_pct", "pooled_rate_pct", "wilson_low_pct", "wilson_high_pct"],
    )


def success_rows(table: SuccessTable) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the success table as display strings (md / html)."""
    header = ["Method", *table.variants, "Overall", "Pooled"]
    rows = [
        [method_label(m), *(cell_text(table, m, v) for v in table.variants),
         _pct(table.overall_pct(m)), pooled_text(table, m)]
        for m in table.methods
    ]
    return header, rows


def paper_success_rows() -> tuple[list[str], list[list[str]]]:
    header = ["Method (paper, for comparison)", *PAPER_VARIANTS, "Overall"]
    rows = [
        [m, *(f"{vals[v]:.1f}%" for v in PAPER_VARIANTS), f"{vals['Overall']:.1f}%"]
        for m, vals in PAPER_SUCCESS_PCT.items()
    ]
    return header, rows


def accounting_rows(trials: pd.DataFrame, table: SuccessTable
                    ) -> tuple[list[str], list[list[str]]]:
    """Per method x variant: successes by the paper's rule, localised, false convergences.

    ``trials`` has ``success`` (bool), ``localised`` (1.0/0.0, NaN when not recorded) and
    ``hits`` (NaN when not recorded). Overall rates are means of the per-variant rates.
    """
    header = ["Method", *table.variants, "Overall S", "Overall L", "FC", "no-hit S"]
    rows = []
    for m in table.methods:
        tm = trials[trials["method"] == m]
        row = [method_label(m)]
        s_rates, l_rates = [], []
        fc_total = no_hit = 0
        for v in table.variants:
            g = tm[tm["variant"] == v]
            n = len(g)
            if n == 0:
                row.append("n/a")
                continue
            s = int(g["success"].sum())
            loc = g["localised"].to_numpy(float)
            known = not np.isnan(loc).any()
            k = int((loc == 1.0).sum())
            s_rates.append(s / n)
            if known:
                l_rates.append(k / n)
                fc_total += s - k
            row.append(f"S {s}/{n}, L {k}, FC {s - k}" if known else f"S {s}/{n}, L n/a")
            hits = g["hits"].to_numpy(float)
            no_hit += int((g["success"].to_numpy(bool) & (hits == 0)).sum())
        known_all = len(l_rates) == len(s_rates) and bool(s_rates)
        row += [_pct(100.0 * float(np.mean(s_rates))) if s_rates else "n/a",
                _pct(100.0 * float(np.mean(l_rates))) if known_all else "n/a",
                str(fc_total) if known_all else "n/a",
                str(no_hit) if tm["hits"].notna().all() and len(tm) else "n/a"]
        rows.append(row)
    return header, rows


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    def esc(x: object) -> str:
        return str(x).replace("|", "\\|").replace("\n", " ")

    lines = ["| " + " | ".join(esc(h) for h in header) + " |",
             "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def success_markdown(table: SuccessTable) -> str:
    """``success_rates.md``: the table with its definition, ready to paste."""
    header, rows = success_rows(table)
    return (
        "Trial success rates (successes/trials) [Wilson score 95 % interval, %]. Overall: mean "
        "of the per-variant rates, as in the paper (no binomial interval: a mean of rates); "
        "Pooled: all successes / all trials.\n\n" + markdown_table(header, rows)
    )


_TEX_ESC = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#",
            "_": r"\_", "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}",
            "^": r"\textasciicircum{}"}


def tex_escape(text: str) -> str:
    return "".join(_TEX_ESC.get(c, c) for c in str(text))


def success_latex(table: SuccessTable) -> str:
    """``success_rates.tex``: booktabs table with scenario column groups, like the paper's."""
    nv = len(table.variants)
    lines = [
        "% Requires \\usepackage{booktabs} and \\usepackage{multirow}.",
        "% Overall: mean of the per-variant success rates (the paper's definition);",
        "% Pooled: all successes / all trials of the method.",
        "% [lo--hi]: Wilson score 95 % interval of successes/trials, in percent.",
        "\\begin{table*}[htbp]",
        "  \\centering",
        "  \\caption{Trial success rates across experimental scenarios (successes/trials) "
        "[Wilson 95\\,\\% interval]}",
        "  \\label{tab:success_rate}",
        "  \\begin{small}",
        "  \\begin{tabular}{l" + "c" * nv + "cc}",
        "    \\toprule",
    ]
    head = ["\\multirow{2}{*}{Method}"]
    rules = []
    col = 2
    for scen, vs in table.scenarios:
        head.append(f"\\multicolumn{{{len(vs)}}}{{c}}{{Scenario {tex_escape(scen)}}}")
        rules.append(f"\\cmidrule(lr){{{col}-{col + len(vs) - 1}}}")
        col += len(vs)
    head += ["\\multirow{2}{*}{Overall}", "\\multirow{2}{*}{Pooled}"]
    lines.append("    " + " & ".join(head) + " \\\\")
    lines.append("    " + " ".join(rules))
    lines.append("    & " + " & ".join(tex_escape(v) for v in table.variants) + " & & \\\\")
    lines.append("    \\midrule")
    for m in table.methods:
        cells = [tex_escape(method_label(m))]
        cells += [tex_escape(cell_text(table, m, v)) for v in table.variants]
        cells += [tex_escape(_pct(table.overall_pct(m))), tex_escape(pooled_text(table, m))]
        lines.append("    " + " & ".join(cells) + " \\\\")
    lines += ["    \\bottomrule", "  \\end{tabular}", "  \\end{small}", "\\end{table*}", ""]
    return "\n".join(lines)


def fmt_num(x: float, digits: int = 4) -> str:
    """Compact number for display tables (full precision stays in the CSVs)."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return ""
    if x == 0:
        return "0"
    ax = abs(x)
    if ax >= 1e5 or ax < 1e-3:
        return f"{x:.{digits - 1}e}"
    return f"{x:.1f}" if ax >= 1000 else f"{x:.{digits}g}"


def csv_text(frame: pd.DataFrame) -> str:
    """A table file's text: no index, Unix line ends (the same bytes on every platform)."""
    return frame.to_csv(index=False, lineterminator="\n")


def p_text(p: float | None) -> str:
    """A p-value in a sentence: "p < 0.001", "p = 0.0123" (3 significant digits)."""
    if p is None or math.isnan(p):
        return "p undefined"
    return "p < 0.001" if p < 0.001 else f"p = {p:.3g}"


def fmt_p(p: float) -> str:
    if p is None or math.isnan(p):
        return ""
    return "<0.001" if p < 0.001 else f"{p:.4f}"


def anova_rows(table: pd.DataFrame) -> tuple[list[str], list[list[str]]]:
    header = ["Term", "Sum sq", "df", "F", "p", "partial η²"]
    rows = [
        [str(r.term), fmt_num(r.sum_sq), str(int(r.df)), fmt_num(r.F), fmt_p(r.p),
         fmt_num(r.partial_eta_sq, 3)]
        for r in table.itertuples(index=False)
    ]
    return header, rows


def counts_rows(counts: pd.DataFrame) -> tuple[list[str], list[list[str]]]:
    header = ["Method", *map(str, counts.columns)]
    rows = [[method_label(m), *(str(int(x)) for x in counts.loc[m])] for m in counts.index]
    return header, rows


#: Per-trial search-effort columns of trials.csv (absent from studies made before them).
EFFORT_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("first_hit_s", "Time to first hit (s)", "s"),
    ("path_m", "Path length (m)", "m"),
)


def _median_iqr(values: np.ndarray) -> str:
    q1, med, q3 = np.percentile(values, [25, 50, 75])
    return f"{med:.0f} [{q1:.0f}–{q3:.0f}]"


def effort_rows(trials: pd.DataFrame, table: SuccessTable, column: str
                ) -> tuple[list[str], list[list[str]]] | None:
    """Per method x variant: median [interquartile range] of ``column`` over the trials that
    have it, and k/n when only k of the cell's n trials do (``first_hit_s`` is empty for a
    trial that never had a hit). None when the study does not record the column."""
    if column not in trials.columns or not np.isfinite(trials[column].to_numpy(float)).any():
        return None
    header = ["Method", *table.variants, "All variants"]
    rows = []
    for m in table.methods:
        tm = trials[trials["method"] == m]
        row = [method_label(m)]
        for sel in [*(tm["variant"] == v for v in table.variants), tm["method"] == m]:
            vals = tm.loc[sel, column].to_numpy(float)
            have = vals[np.isfinite(vals)]
            if vals.size == 0:
                row.append("n/a")
            elif have.size == 0:
                row.append(f"none (0/{vals.size})")
            else:
                tail = "" if have.size == vals.size else f" ({have.size}/{vals.size})"
                row.append(_median_iqr(have) + tail)
        rows.append(row)
    return header, rows
