"""The report's statistics beyond the paper's ANOVA and Levene (which stay as they are):
success as a binomial GLM with likelihood-ratio tests, paired tests on the common seeds, time
to localise (Kaplan-Meier, log-rank), and the search effort per cell. Each part is a table and a
plain-language reading generated from its numbers; the CSVs carry full precision."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from sourcetrack.report import document as d
from sourcetrack.report import tables
from sourcetrack.report.binomial_glm import GlmResult, binomial_glm
from sourcetrack.report.figures import RenderedFigure
from sourcetrack.report.paired import (
    POOLED,
    McNemar,
    SignedRank,
    mcnemar_frame,
    mcnemar_table,
    wilcoxon_frame,
    wilcoxon_table,
)
from sourcetrack.report.stats import ALPHA, method_label, wilson_interval
from sourcetrack.report.survival import (
    LogRank,
    event_column,
    km_figure,
    km_frame,
    logrank_frame,
    logrank_tests,
    median_time,
    time_to_event,
)

_MEASURE_WORDS = {"error_m": ("location error", "m"), "runtime_s": ("time to stop", "s")}


_p = tables.p_text


def _verdict(p: float) -> str:
    return "significant" if not math.isnan(p) and p < ALPHA else "not significant"


@dataclass
class Inference:
    methods: list[str]
    variants: list[str]
    max_time_s: float
    glm: GlmResult
    mcnemar: list[McNemar] = field(default_factory=list)
    wilcoxon: list[SignedRank] = field(default_factory=list)
    paired_notes: list[str] = field(default_factory=list)
    km: pd.DataFrame | None = None
    logrank: list[LogRank] = field(default_factory=list)
    event: str = "localised"
    localised_by_limit: dict[str, tuple[int, int, float]] = field(default_factory=dict)
    figure: RenderedFigure | None = None
    effort: dict[str, tuple[list[str], list[list[str]]] | None] = field(default_factory=dict)

    # ------------------------------------------------------------------ outputs
    def outputs(self) -> dict[str, str]:
        """The CSV files of the section (full precision)."""
        csv = tables.csv_text
        out = {"glm.csv": csv(self.glm.frame())}
        if self.mcnemar:
            out["mcnemar.csv"] = csv(mcnemar_frame(self.mcnemar))
            out["wilcoxon.csv"] = csv(wilcoxon_frame(self.wilcoxon))
        if self.km is not None:
            out["km.csv"] = csv(self.km)
            out["logrank.csv"] = csv(logrank_frame(self.logrank))
        return out

    def summary(self) -> dict[str, Any]:
        """For analysis.json."""
        return {
            "glm": [{"term": t.term, "lr_chisq": t.lr_chisq, "df": t.df, "p": t.p}
                    for t in self.glm.tests],
            "glm_boundary_cells": [f"{m}/{v}" for m, v, _, _ in self.glm.boundary_cells],
            "glm_separated": {n: [f"{a}/{b}" for a, b in f.separated]
                              for n, f in self.glm.models.items() if f.separated},
            "mcnemar_pooled": [r.__dict__ for r in self.mcnemar if r.variant == POOLED],
            "time_event": self.event,
            "logrank": [r.__dict__ | {"methods": list(r.methods)} for r in self.logrank],
            "paired_notes": self.paired_notes,
        }

    # ------------------------------------------------------------------ document
    def blocks(self) -> list[d.Block]:
        doc = d.Document("")
        doc.add(d.Heading(2, "Beyond the paper's tests"))
        doc.add(d.Para(
            "The paper's ANOVA and Levene above condition on success and ignore that every "
            "method faced the same seeds; the tests below use every trial, the pairing of the "
            "seeds, and the time a search takes. Intervals for rates are Wilson score 95 % "
            f"intervals; tests are two-sided at alpha = {ALPHA}."))
        self._glm_blocks(doc)
        self._paired_blocks(doc)
        self._survival_blocks(doc)
        self._effort_blocks(doc)
        return doc.blocks

    def _glm_blocks(self, doc: d.Document) -> None:
        g = self.glm
        doc.add(d.Heading(3, "Success: logistic regression (binomial GLM)"))
        if not g.tests:
            doc.add(d.Para("No GLM: " + "; ".join(g.notes) + "."))
            return
        n = int(g.cells["trials"].sum())
        doc.table(["Term", "LR χ²", "df", "p"],
                  [[t.term, tables.fmt_num(t.lr_chisq), str(t.df), tables.fmt_p(t.p)]
                   for t in g.tests],
                  "Likelihood-ratio tests of success ~ method x variant (logit link): the "
                  "interaction (full vs additive model), then each main effect in the "
                  "additive model (type II)")
        doc.add(d.Para(glm_reading(g, n)))
        if g.notes:
            doc.add(d.Bullets(tuple(g.notes)))

    def _paired_blocks(self, doc: d.Document) -> None:
        doc.add(d.Heading(3, "Paired comparisons on the common seeds"))
        if not self.mcnemar:
            doc.add(d.Para("No paired comparison: "
                           + ("; ".join(self.paired_notes) or "fewer than two methods") + "."))
            return
        doc.add(d.Para(
            "Trial k of a variant has the same seed for every method (the same start drift, "
            "wave motion and plume), so two methods' trial k is a matched pair; only trials "
            "that both cells ran are paired (the sampling rule gives some cells more). Success: "
            "exact McNemar test (two-sided binomial test of the discordant pairs against 1/2). "
            "Pooled over the variants: each pair is its own stratum, so this is the stratified "
            "matched-pairs test; its p-values are Holm-adjusted over the pairs of methods. "
            "Per variant (unadjusted): with 4 to 10 pairs, only a large difference can show."))
        for note in self.paired_notes:
            doc.add(d.Para(note, warning=True))
        pooled = [r for r in self.mcnemar if r.variant == POOLED]
        doc.table(["Pair (A vs B)", "pairs", "only A succeeded", "only B succeeded",
                   "exact p", "Holm p"],
                  [[_pair(r.method_a, r.method_b), str(r.n_pairs), str(r.a_only),
                    str(r.b_only), tables.fmt_p(r.p), tables.fmt_p(r.p_holm)] for r in pooled],
                  "Exact McNemar test of success, pooled over the variants")
        by_pair: dict[tuple[str, str], dict[str, McNemar]] = {}
        for r in self.mcnemar:
            by_pair.setdefault((r.method_a, r.method_b), {})[r.variant] = r
        doc.table(["Pair (A vs B)", *self.variants],
                  [[_pair(a, b), *(f"{c[v].a_only}:{c[v].b_only} (p {tables.fmt_p(c[v].p)})"
                                   if v in c else "n/a" for v in self.variants)]
                   for (a, b), c in by_pair.items()],
                  "Per variant: only-A : only-B discordant pairs (exact McNemar p, "
                  "unadjusted)")
        doc.add(d.Para(mcnemar_reading(pooled)))
        rows = [[_MEASURE_WORDS[w.measure][0], _pair(w.method_a, w.method_b), str(w.n_pairs),
                 str(w.n_nonzero), tables.fmt_num(w.v), tables.fmt_num(w.median_diff),
                 f"{w.a_lower}/{w.n_pairs}", tables.fmt_p(w.p), tables.fmt_p(w.p_holm),
                 "–" if math.isnan(w.p) else "exact" if w.exact else "normal"]
                for w in self.wilcoxon]
        doc.table(["Measure", "Pair (A vs B)", "both succeeded", "non-zero", "V",
                   "median A − B", "A smaller", "p", "Holm p", "p from"], rows,
                  "Wilcoxon signed-rank test on the pairs where both methods succeeded, "
                  "pooled over the variants (as R's wilcox.test: zero differences dropped; "
                  "exact without ties, else normal with continuity correction); Holm over the "
                  "pairs of methods, per measure")
        doc.add(d.Para(wilcoxon_reading(self.wilcoxon)))

    def _survival_blocks(self, doc: d.Document) -> None:
        doc.add(d.Heading(3, "Time to localise (Kaplan-Meier)"))
        what = ("localised the source (a success within scoring.localised_radius)"
                if self.event == "localised"
                else "succeeded (the trials do not record localisation)")
        doc.add(d.Para(
            f"Event: the trial {what}, at its runtime; every other trial is censored at "
            f"max_time = {self.max_time_s:g} s (a false convergence stopped early but never "
            "localised, so it counts as not localised by the limit). Curves from statsmodels' "
            "SurvfuncRight; log-rank tests (statsmodels' survdiff) stratified by variant, the "
            "unstratified ones beside them. The log-rank test treats the methods' trials as "
            "independent: it does not use the pairing (the McNemar test does)."))
        if self.figure is not None:
            doc.add(d.Image(f"{self.figure.name}.png", self.figure.png, self.figure.caption))
        rows = []
        for m, (k, n, med) in self.localised_by_limit.items():
            lo, hi = wilson_interval(k, n)
            rows.append([method_label(m), f"{k}/{n}",
                         f"{100 * k / n:.1f}% [{100 * lo:.0f}–{100 * hi:.0f}]" if n else "n/a",
                         "not reached" if math.isnan(med) else f"{med:g}"])
        doc.table(["Method", "localised by max_time", "rate [Wilson 95 %]",
                   "median time to localise (s)"], rows,
                  "All variants pooled; the median is the first time by which half of the "
                  "trials had localised (Kaplan-Meier)")
        if self.logrank:
            doc.table(["Comparison", "stratified by variant", "χ²", "df", "p"],
                      [[_comparison(r), "yes" if r.stratified else "no", tables.fmt_num(r.chisq),
                        str(r.df), tables.fmt_p(r.p)] for r in self.logrank],
                      "Log-rank tests of the time to localise")
            doc.add(d.Para(logrank_reading(self.logrank, self.localised_by_limit)))
        else:
            doc.add(d.Para("No log-rank test: it needs two methods and at least one trial "
                           "that localised."))

    def _effort_blocks(self, doc: d.Document) -> None:
        doc.add(d.Heading(3, "Search effort per cell"))
        shown = False
        for column, title, _ in tables.EFFORT_COLUMNS:
            tab = self.effort.get(column)
            if tab is None:
                continue
            shown = True
            note = (" over the trials that had a hit ((k/n): only k of the cell's n did)"
                    if column == "first_hit_s" else " over all trials")
            doc.table(tab[0], tab[1], f"{title}: median [interquartile range]{note}")
        if not shown:
            doc.add(d.Para("The trials do not record the time to the first hit or the path "
                           "length (first_hit_s, path_m: a study made before they existed); "
                           "rerun the study to have them."))
        else:
            doc.add(d.Para(
                "The time to the first above-threshold probe says how long a method needed to "
                "find the plume at all; the path length (the boat's track summed over its "
                "positions at each probe) what the search cost in distance."))


def _pair(a: str, b: str) -> str:
    return f"{method_label(a)} vs {method_label(b)}"


def _comparison(r: LogRank) -> str:
    return "all methods" if r.comparison == "all" else _pair(*r.methods)


def glm_reading(g: GlmResult, n: int) -> str:
    t = {x.term: x for x in g.tests}
    inter, meth, var = t["method:variant"], t["method"], t["variant"]
    parts = [
        f"{n} trials in {len(g.cells)} method x variant cells.",
        f"Interaction: {_verdict(inter.p)} (LR χ²({inter.df}) = {inter.lr_chisq:.3g}, "
        f"{_p(inter.p)}): "
        + ("how much more often one method succeeds depends on the variant."
           if inter.p < ALPHA else
           "no evidence that the methods' difference in success changes with the variant."),
        f"Method: {_verdict(meth.p)} (LR χ²({meth.df}) = {meth.lr_chisq:.3g}, {_p(meth.p)}); "
        f"variant: {_verdict(var.p)} (LR χ²({var.df}) = {var.lr_chisq:.3g}, {_p(var.p)})."
        + (" With a significant interaction the method effect is an average over the variants."
           if inter.p < ALPHA else ""),
    ]
    boundary = g.boundary_cells
    if boundary:
        parts.append(
            "Cells at 0 % or 100 %: "
            + ", ".join(f"{method_label(m)}/{v} {s}/{k}" for m, v, s, k in boundary)
            + ". There the maximum likelihood lies at infinity (separation"
            + (": the " + "; the ".join(
                f"{name} model pushes {', '.join(f'{method_label(a)}/{b}' for a, b in f.separated)}"
                " to 0 or 1" for name, f in g.models.items() if f.separated)
               if g.separated else "")
            + "), so coefficients, standard errors and Wald tests are meaningless and are not "
            "shown. The LR statistics use the likelihood's supremum, computed exactly (those "
            "cells at 0 or 1, the rest fitted; R's glm approaches the same value while warning "
            "'fitted probabilities numerically 0 or 1'), but their χ² p-values are "
            "approximations, poorer with so many cells at the boundary and 4-10 trials a cell: "
            "read them as a guide and the exact McNemar tests below as the check.")
    parts.append("The GLM treats the trials as independent; they are paired across methods by "
                 "their seeds, which the McNemar tests use.")
    return " ".join(parts)


def mcnemar_reading(pooled: Sequence[McNemar]) -> str:
    bits = []
    for r in pooled:
        a, b = method_label(r.method_a), method_label(r.method_b)
        if r.a_only + r.b_only == 0:
            bits.append(f"{a} vs {b}: on all {r.n_pairs} common seeds both succeeded or both "
                        "failed, nothing to tell them apart")
            continue
        lead = a if r.a_only > r.b_only else b if r.b_only > r.a_only else None
        verdict = (f"{lead} succeeds more often on the same seeds" if lead and r.p_holm < ALPHA
                   else "no detectable difference in success")
        bits.append(f"{a} vs {b}: of {r.n_pairs} pairs, only {a} succeeded in {r.a_only} and "
                    f"only {b} in {r.b_only} ({_p(r.p)}, Holm {_p(r.p_holm)}): {verdict}")
    return "Reading: " + "; ".join(bits) + "."


def wilcoxon_reading(rows: Sequence[SignedRank]) -> str:
    bits = []
    for w in rows:
        a, b = method_label(w.method_a), method_label(w.method_b)
        what, unit = _MEASURE_WORDS[w.measure]
        if w.n_pairs == 0:
            bits.append(f"{what}, {a} vs {b}: no pair where both succeeded")
            continue
        lower = a if w.median_diff < 0 else b if w.median_diff > 0 else None
        tail = (f"{lower}'s is lower (Holm {_p(w.p_holm)})"
                if lower and not math.isnan(w.p_holm) and w.p_holm < ALPHA
                else f"no detectable difference (Holm {_p(w.p_holm)})")
        bits.append(f"{what}, {a} vs {b}: {w.n_pairs} pairs, {a} lower in {w.a_lower}, median "
                    f"difference {w.median_diff:.3g} {unit}; {tail}")
    return ("Reading: " + "; ".join(bits) + ". These condition on both succeeding, like the "
            "ANOVA; the time to localise below does not.")


def logrank_reading(rows: Sequence[LogRank],
                    by_limit: dict[str, tuple[int, int, float]]) -> str:
    strat = [r for r in rows if r.stratified]
    bits = []
    for r in strat:
        bits.append(f"{_comparison(r)}: {_verdict(r.p)} (χ²({r.df}) = {r.chisq:.3g}, "
                    f"{_p(r.p)})")
    fast = [(m, med) for m, (_, _, med) in by_limit.items() if not math.isnan(med)]
    lead = ""
    if fast:
        m, med = min(fast, key=lambda x: x[1])
        lead = (f" The shortest median time to localise is {method_label(m)}'s, {med:g} s "
                "(all variants pooled).")
    return ("Reading (log-rank, stratified by variant, unadjusted): " + "; ".join(bits) + "."
            + lead + " A significant test says the curves differ somewhere, sooner or more "
            "often; the figure shows which.")


def analyse(trials: pd.DataFrame, methods: Sequence[str], variants: Sequence[str],
            max_time_s: float, table: tables.SuccessTable) -> Inference:
    """Everything in the section, from the trials with an outcome (crashed ones removed)."""
    methods, variants = list(methods), list(variants)
    inf = Inference(methods, variants, max_time_s, binomial_glm(trials, methods, variants))
    if len(methods) >= 2:
        if "trial" not in trials.columns:
            inf.paired_notes.append("trials.csv has no 'trial' column: trials cannot be paired")
        elif trials.duplicated(["method", "variant", "trial"]).any():
            inf.paired_notes.append("trials.csv has a trial index twice in one cell: trials "
                                    "cannot be paired")
        else:
            inf.mcnemar, notes = mcnemar_table(trials, methods, variants)
            inf.paired_notes += list(dict.fromkeys(notes))
            inf.wilcoxon = wilcoxon_table(trials, methods)
    inf.event = event_column(trials)
    time, event = time_to_event(trials, max_time_s)
    meth = trials["method"].to_numpy(str)
    for m in methods:
        sel = meth == m
        inf.localised_by_limit[m] = (int(event[sel].sum()), int(sel.sum()),
                                     median_time(time[sel], event[sel]))
    inf.km = km_frame(trials, methods, max_time_s)
    inf.logrank = logrank_tests(trials, methods, max_time_s)
    inf.figure = km_figure(trials, methods, variants, max_time_s)
    inf.effort = {c: tables.effort_rows(trials, table, c) for c, _, _ in tables.EFFORT_COLUMNS}
    return inf

