"""Time to localise: Kaplan-Meier curves censored at max_time, and log-rank tests.

A trial that localised the source (``localised``; the paper's ``success`` when localisation
is not recorded) has its event at ``runtime_s``; every other trial is censored at max_time: a
failure ran to the limit, and a false convergence stopped without localising and will not
localise in that trial, so "not localised by max_time" is what both are. Nothing is censored
earlier, so 1 - KM(t) is simply the fraction of the trials localised by t; the estimator still
handles the limit properly where a mean of censored runtimes (the runtime figure) cannot.
Curves and tests come from statsmodels (``SurvfuncRight``, ``survdiff``); the log-rank test
is stratified by variant (the variants differ far more than the methods), and the unstratified
one is given beside it. Neither uses the pairing of the seeds (the McNemar test does).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from statsmodels.duration.survfunc import SurvfuncRight, survdiff

from sourcetrack.report.figures import (
    RenderedFigure,
    _method_handle,
    _render,
    method_style,
    plt,
)
from sourcetrack.report.stats import method_label


@dataclass(frozen=True)
class LogRank:
    comparison: str  # "all" or "<a> vs <b>" (method ids)
    methods: tuple[str, ...]
    stratified: bool
    chisq: float
    df: int
    p: float


def event_column(trials: pd.DataFrame) -> str:
    """``localised`` when every trial records it, else ``success``."""
    loc = trials["localised"].to_numpy(float) if "localised" in trials.columns else None
    return "localised" if loc is not None and not np.isnan(loc).any() else "success"


def time_to_event(trials: pd.DataFrame, max_time_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(time, event) per trial: the runtime of a localised trial, else max_time censored."""
    ev = trials[event_column(trials)].to_numpy(float) == 1.0
    rt = trials["runtime_s"].to_numpy(float)
    return np.where(ev, np.minimum(rt, max_time_s), max_time_s), ev


def kaplan_meier(time: np.ndarray, event: np.ndarray) -> SurvfuncRight | None:
    if len(time) == 0:
        return None
    return SurvfuncRight(np.asarray(time, float), np.asarray(event, float))


def km_frame(trials: pd.DataFrame, methods: Sequence[str], max_time_s: float) -> pd.DataFrame:
    """``km.csv``: per method (pooled over the variants) and event time: at risk, events,
    survival (not yet localised) and its Greenwood standard error."""
    time, event = time_to_event(trials, max_time_s)
    meth = trials["method"].to_numpy(str)
    rows = []
    for m in methods:
        sel = meth == m
        sf = kaplan_meier(time[sel], event[sel])
        if sf is None:
            continue
        for t, r, e, s, se in zip(sf.surv_times, sf.n_risk, sf.n_events, sf.surv_prob,
                                  sf.surv_prob_se, strict=True):
            rows.append((m, float(t), int(r), int(e), float(s), float(se)))
    return pd.DataFrame(rows, columns=["method", "time_s", "n_risk", "n_event", "surv",
                                       "surv_se"])


def median_time(time: np.ndarray, event: np.ndarray) -> float:
    """The first time by which at least half of the trials are localised (NaN: never)."""
    sf = kaplan_meier(time, event)
    if sf is None:
        return math.nan
    hit = np.flatnonzero(sf.surv_prob <= 0.5 + 1e-12)
    return float(sf.surv_times[hit[0]]) if hit.size else math.nan


def logrank(trials: pd.DataFrame, methods: Sequence[str], max_time_s: float,
            stratified: bool) -> LogRank | None:
    sub = trials[trials["method"].isin(methods)]
    present = [m for m in methods if (sub["method"] == m).any()]
    time, event = time_to_event(sub, max_time_s)
    name = "all" if len(methods) > 2 else " vs ".join(methods)
    if len(present) < 2 or not event.any():
        return None
    strata = sub["variant"].to_numpy(str) if stratified else None
    try:
        chisq, p = survdiff(time, event.astype(float), sub["method"].to_numpy(str),
                            strata=strata)
    except (np.linalg.LinAlgError, ValueError, ZeroDivisionError):
        return None  # a degenerate variance: no test rather than a wrong one
    if not (math.isfinite(chisq) and math.isfinite(p)):
        return None
    return LogRank(name, tuple(present), stratified, float(chisq), len(present) - 1, float(p))


def logrank_tests(trials: pd.DataFrame, methods: Sequence[str],
                  max_time_s: float) -> list[LogRank]:
    """All methods (when more than two), then every pair; stratified by variant and not."""
    groups = ([tuple(methods)] if len(methods) > 2 else []) + list(
        itertools.combinations(methods, 2))
    out = []
    for g in groups:
        for strat in (True, False):
            r = logrank(trials, g, max_time_s, strat)
            if r is not None:
                out.append(r)
    return out


def logrank_frame(rows: Sequence[LogRank]) -> pd.DataFrame:
    return pd.DataFrame(
        [(r.comparison, r.stratified, r.chisq, r.df, r.p) for r in rows],
        columns=["comparison", "stratified", "chisq", "df", "p"])


def spread_labels(ends: list[tuple[float, str, str]],
                  gap: float = 0.08) -> list[tuple[float, str, str]]:
    """End-of-curve labels (y, text, colour) moved apart to at least ``gap`` (curves that end
    at the same fraction would print their k/n on top of each other)."""
    out = sorted(ends)
    for i in range(1, len(out)):  # upwards
        if out[i][0] - out[i - 1][0] < gap:
            out[i] = (out[i - 1][0] + gap, *out[i][1:])
    over = out[-1][0] - 1.0 if out else 0.0
    if over > 0:  # then back under the top of the axes, downwards
        out[-1] = (1.0, *out[-1][1:])
        for i in range(len(out) - 2, -1, -1):
            out[i] = (min(out[i][0], out[i + 1][0] - gap), *out[i][1:])
    return out


def km_figure(trials: pd.DataFrame, methods: Sequence[str], variants: Sequence[str],
              max_time_s: float) -> RenderedFigure:
    """Fraction of trials localised by time t (1 - KM), per method: all variants together,
    then one small panel per variant."""
    time, event = time_to_event(trials, max_time_s)
    meth = trials["method"].to_numpy(str)
    var = trials["variant"].to_numpy(str)
    panels = [("all variants", np.ones(len(trials), bool))] + [
        (v, var == v) for v in variants]
    ncols = min(4, len(panels))
    nrows = math.ceil(len(panels) / ncols)
    height = 2.3 * nrows + 0.8
    # a fixed layout: the constrained one doubles the time to render (make reproduce runs it)
    fig, axes = plt.subplots(nrows, ncols, figsize=(2.6 * ncols + 0.6, height),
                             sharex=True, sharey=True, squeeze=False)
    fig.subplots_adjust(left=0.55 / (2.6 * ncols + 0.6), right=0.95, top=1 - 0.3 / height,
                        bottom=0.95 / height, wspace=0.25, hspace=0.45)
    for ax, (title, sel) in zip(axes.flat, panels, strict=False):
        ends: list[tuple[float, str, str]] = []
        for m in methods:
            s = sel & (meth == m)
            sf = kaplan_meier(time[s], event[s])
            if sf is None:
                continue
            colour, _ = method_style(m)
            t = np.concatenate([[0.0], sf.surv_times, [max_time_s]])
            f = 1.0 - np.concatenate([[1.0], sf.surv_prob, [sf.surv_prob[-1]
                                                             if len(sf.surv_prob) else 1.0]])
            ax.step(t, f, where="post", color=colour, linewidth=1.4)
            ends.append((float(f[-1]), f"{int(event[s].sum())}/{int(s.sum())}", colour))
        for y, text, colour in spread_labels(ends):
            ax.annotate(text, (max_time_s, y), xytext=(2, 0), textcoords="offset points",
                        fontsize=6, color=colour, va="center", annotation_clip=False)
        ax.set_title(title, fontsize=9)
        ax.set_xlim(0, max_time_s)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=7)
    for i, ax in enumerate(axes.flat):
        if i >= len(panels):
            ax.set_visible(False)
        elif i + ncols >= len(panels):  # the lowest panel of its column: label its time axis
            ax.xaxis.set_tick_params(labelbottom=True)
            ax.set_xlabel("time (s)", fontsize=8)
    for ax in axes[:, 0]:
        ax.set_ylabel("fraction localised", fontsize=8)
    fig.legend(handles=[_method_handle(m) for m in methods], loc="lower center",
               ncols=min(len(methods), 5), frameon=False, fontsize=8)
    ev = event_column(trials)
    caption = (
        "Time to localise: the fraction of trials that had "
        + ("localised the source (a success within scoring.localised_radius)"
           if ev == "localised" else "succeeded (localisation is not recorded)")
        + f" by time t, 1 - Kaplan-Meier, censored at max_time = {max_time_s:g} s; the first "
        "panel pools the variants, the others are one variant each; k/n at the right end: k of "
        "n trials localised. "
        + ", ".join(method_label(m) for m in methods) + "."
    )
    return _render(fig, "time_to_localise", caption)
