"""The report of a sweep (``sourcetrack report SWEEP_DIR``; docs/sweeps.md): success,
localised rate and search time as functions of each swept field, one line per method with 95 %
intervals, a heat map for every pair of fields, a table per point, and a plain-language reading
with paired tests (every point runs the same seeds, so trial k of a variant at one value and at
another faced the same drift and plume).

It reads the sweep's ``sweep.json`` and each point's ``trials.csv`` and ``study.json`` (the
same readers as a study's report); everything is computed first and written last, each file
atomically, so a failed report leaves an earlier one as it was.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as sps

from sourcetrack.errors import InputError
from sourcetrack.report import document as d
from sourcetrack.report.build import (
    check_complete,
    load_config,
    load_trials,
    max_time_from_config,
    resolve_input,
    success_rule_text,
    write_atomic,
)
from sourcetrack.report.options import check_jobs
from sourcetrack.report.paired import exact_mcnemar_p as mcnemar_exact
from sourcetrack.report.stats import (
    ALPHA,
    add_method_labels,
    method_label,
    order_methods,
    wilson_interval,
)
from sourcetrack.report.tables import csv_text, p_text
from sourcetrack.report.workers import drawing_pool
from sourcetrack.sweep_manifest import FILE_NAME, SweepManifest, read_sweep_manifest


def is_sweep(path: Path) -> bool:
    """A sweep directory: it holds ``sweep.json``."""
    return Path(path).is_dir() and (Path(path) / FILE_NAME).is_file()


@dataclass
class SweepData:
    sweep_dir: Path
    manifest: SweepManifest
    fields: list[str]
    trials: pd.DataFrame  # one row per trial with an outcome: point, fields..., method, ...
    errored: int
    missing: list[str]  # points without a trials.csv yet
    configs: dict[str, dict[str, Any] | None]  # point name -> its study.json
    max_time_s: dict[str, float]  # point name -> its max_time


def load_sweep(sweep_dir: Path) -> SweepData:
    """Every point's trials, with the point's swept values as columns; ``InputError`` naming
    the file for a bad manifest or trials.csv."""
    sweep_dir = Path(sweep_dir)
    manifest = read_sweep_manifest(sweep_dir / FILE_NAME)
    fields = [a.field for a in manifest.grid]
    frames, missing, configs, max_times = [], [], {}, {}
    errored = 0
    for p in manifest.points:
        point_dir = sweep_dir / p.dir
        if not (point_dir / "trials.csv").is_file():
            missing.append(p.name)
            continue
        csv, study_dir = resolve_input(point_dir)
        trials, err, _ = load_trials(csv)
        config = load_config(study_dir)
        check_complete(csv, len(trials) + len(err), config)
        add_method_labels((config or {}).get("method_labels") or {})
        max_time_s, _ = max_time_from_config(config)
        success = trials["success"].to_numpy(bool)
        trials = trials.assign(
            point=p.name,
            time_s=np.where(success, trials["runtime_s"].to_numpy(float), max_time_s),
            **{f: _key(p.values[f]) for f in fields})
        frames.append(trials)
        configs[p.name] = config
        max_times[p.name] = max_time_s
        errored += len(err)
    if not frames:
        raise InputError("no point of this sweep has a trials.csv yet (run the sweep first)",
                         path=str(sweep_dir))
    return SweepData(sweep_dir, manifest, fields, pd.concat(frames, ignore_index=True),
                     errored, missing, configs, max_times)


def _key(value: Any) -> Any:
    """A swept value as a column value (lists and mappings as their JSON text)."""
    return value if isinstance(value, int | float | str | bool) else json.dumps(value)


def value_label(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def ordered_values(manifest: SweepManifest, field: str) -> list[Any]:
    """The field's values in the order of the grid (as given on the command line)."""
    axis = next(a for a in manifest.grid if a.field == field)
    return [_key(v) for v in axis.values]


# ----------------------------------------------------------------------------- statistics
@dataclass(frozen=True)
class Rates:
    """Counts of one group of trials (a point and a method, or a value pooled over the rest)."""

    n: int
    successes: int
    localised: int
    time_mean_s: float
    time_lo_s: float
    time_hi_s: float

    @property
    def success(self) -> tuple[float, float, float]:
        """(rate, low, high) in %: the pooled rate and its Wilson 95 % interval."""
        return _pct(self.successes, self.n)

    @property
    def localised_rate(self) -> tuple[float, float, float]:
        return _pct(self.localised, self.n)


def _pct(k: int, n: int) -> tuple[float, float, float]:
    lo, hi = wilson_interval(k, n)
    return (100.0 * k / n if n else math.nan), 100.0 * lo, 100.0 * hi


def mean_interval(values: np.ndarray) -> tuple[float, float, float]:
    """Mean and its 95 % t interval (NaN bounds below two values)."""
    v = np.asarray(values, float)
    if v.size == 0:
        return math.nan, math.nan, math.nan
    mean = float(v.mean())
    if v.size < 2:
        return mean, math.nan, math.nan
    half = float(sps.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size))
    return mean, mean - half, mean + half


def rates(group: pd.DataFrame) -> Rates:
    loc = group["localised"].to_numpy(float)
    mean, lo, hi = mean_interval(group["time_s"].to_numpy(float))
    return Rates(len(group), int(group["success"].sum()), int(np.nansum(loc == 1.0)),
                 mean, lo, hi)


@dataclass(frozen=True)
class Paired:
    """Trial k of a variant at the field's first and last value, every other field equal."""

    pairs: int
    only_first: int  # succeeded at the first value only
    only_last: int
    p: float


def paired_ends(trials: pd.DataFrame, fields: Sequence[str], field: str, first: Any,
                last: Any, method: str, column: str = "success") -> Paired:
    """McNemar on ``column`` between the ``first`` and ``last`` value of ``field``."""
    others = [f for f in fields if f != field]
    keys = [*others, "variant", "trial"]
    mine = trials[trials["method"] == method]
    a = mine[mine[field] == first].set_index(keys)[column]
    b = mine[mine[field] == last].set_index(keys)[column]
    both = a.index.intersection(b.index)
    av = (a.loc[both].to_numpy(float) == 1.0)
    bv = (b.loc[both].to_numpy(float) == 1.0)
    only_first, only_last = int((av & ~bv).sum()), int((~av & bv).sum())
    return Paired(len(both), only_first, only_last, mcnemar_exact(only_first, only_last))


# ----------------------------------------------------------------------------- tables
def summary_frame(data: SweepData, methods: Sequence[str]) -> pd.DataFrame:
    """One row per point and method: counts, rates with Wilson intervals, mean time with its
    t interval, overall (mean of the per-variant rates)."""
    rows = []
    for p in data.manifest.points:
        at = data.trials[data.trials["point"] == p.name]
        if at.empty:
            continue
        for m in methods:
            g = at[at["method"] == m]
            if g.empty:
                continue
            r = rates(g)
            s, s_lo, s_hi = r.success
            loc, loc_lo, loc_hi = r.localised_rate
            overall = 100.0 * float(g.groupby("variant")["success"].mean().mean())
            rows.append({"point": p.name, **{f: _key(p.values[f]) for f in data.fields},
                         "method": m, "trials": r.n, "successes": r.successes,
                         "localised": r.localised,
                         "false_convergences": r.successes - r.localised,
                         "success_pct": s, "success_lo_pct": s_lo, "success_hi_pct": s_hi,
                         "overall_pct": overall,
                         "localised_pct": loc, "localised_lo_pct": loc_lo,
                         "localised_hi_pct": loc_hi,
                         "time_mean_s": r.time_mean_s, "time_lo_s": r.time_lo_s,
                         "time_hi_s": r.time_hi_s})
    return pd.DataFrame(rows)


def cells_frame(data: SweepData) -> pd.DataFrame:
    """One row per point, method and variant: trials, successes, localised."""
    g = data.trials.groupby(["point", *data.fields, "method", "variant"], sort=False)
    out = g.agg(trials=("success", "size"), successes=("success", "sum"),
                localised=("localised", lambda s: int((s.to_numpy(float) == 1.0).sum())))
    return out.reset_index()


def _rate_text(rate: tuple[float, float, float]) -> str:
    v, lo, hi = rate
    return "n/a" if math.isnan(v) else f"{v:.0f} [{lo:.0f}–{hi:.0f}]"


def _time_text(mean: float, lo: float, hi: float) -> str:
    if math.isnan(mean):
        return "n/a"
    return f"{mean:.0f}" + ("" if math.isnan(lo) else f" [{lo:.0f}–{hi:.0f}]")


def table_rows(summary: pd.DataFrame, fields: Sequence[str]) -> tuple[list[str], list[list]]:
    header = [*fields, "method", "n", "success % [95 %]", "overall %", "localised % [95 %]",
              "FC", "mean time s [95 %]"]
    rows = []
    for r in summary.to_dict("records"):
        rows.append([*(value_label(r[f]) for f in fields), method_label(r["method"]),
                     str(r["trials"]),
                     _rate_text((r["success_pct"], r["success_lo_pct"], r["success_hi_pct"])),
                     f"{r['overall_pct']:.0f}",
                     _rate_text((r["localised_pct"], r["localised_lo_pct"],
                                 r["localised_hi_pct"])),
                     str(r["false_convergences"]),
                     _time_text(r["time_mean_s"], r["time_lo_s"], r["time_hi_s"])])
    return header, rows


def by_value(data: SweepData, field: str, methods: Sequence[str]) -> dict[str, list[Rates]]:
    """Per method, the trials at each value of ``field`` pooled over the other fields."""
    values = ordered_values(data.manifest, field)
    out = {}
    for m in methods:
        mine = data.trials[data.trials["method"] == m]
        out[m] = [rates(mine[mine[field] == v]) for v in values]
    return out


# ----------------------------------------------------------------------------- figures
_METRICS = (("success", "Success (%)", "success rate"),
            ("localised_rate", "Localised (%)", "localised rate"),
            ("time", "Mean search time (s)", "mean search time"))


def field_figure(data: SweepData, field: str, methods: Sequence[str]) -> Any:
    """Success, localised rate and mean time against ``field``: one line per method, 95 %
    intervals (Wilson for the rates, t for the time), the other fields pooled."""
    from sourcetrack.report import figures  # matplotlib only when drawn

    plt = figures.plt
    values = ordered_values(data.manifest, field)
    per = by_value(data, field, methods)
    fig, axes = plt.subplots(1, 3, figsize=(11.0, 3.6), layout="constrained")
    x0 = np.arange(len(values), dtype=float)
    offsets = figures._offsets(len(methods)) * 0.5
    for ax, (metric, ylabel, _) in zip(axes, _METRICS, strict=True):
        for i, m in enumerate(methods):
            colour, marker = figures.method_style(m)
            if metric == "time":
                pts = [(r.time_mean_s, r.time_lo_s, r.time_hi_s) for r in per[m]]
            else:
                pts = [getattr(r, metric) for r in per[m]]
            y, lo, hi = (np.array(c, float) for c in zip(*pts, strict=True))
            err = np.vstack([np.nan_to_num(y - lo), np.nan_to_num(hi - y)])
            ax.errorbar(x0 + offsets[i], y, yerr=err, color=colour, marker=marker,
                        markersize=6, capsize=3, linewidth=1.3, label=method_label(m))
        ax.set_xticks(x0, [value_label(v) for v in values])
        ax.set_xlim(-0.5, len(values) - 0.5)
        ax.set_xlabel(field)
        ax.set_ylabel(ylabel)
        ax.grid(True, axis="y", alpha=0.3)
        if metric != "time":
            ax.set_ylim(-3, 103)
        else:
            top = max(data.max_time_s.values())
            ax.axhline(top, color="0.35", linewidth=1.0, linestyle="--")
            ax.set_ylim(0, top * 1.08)
    axes[0].legend(frameon=False, fontsize=8)
    others = [f for f in data.fields if f != field]
    pooled = f", pooled over {', '.join(others)}" if others else ""
    caption = (f"Success rate, localised rate and mean search time against {field}{pooled}, "
               "one line per method. Bars: 95 % intervals (Wilson score for the rates, which "
               "stays inside 0–100 % for small samples; Student t for the mean time). A failed "
               "trial counts as max_time (dashed), so the time is censored there.")
    name = "sweep_" + "".join(c if c.isalnum() else "_" for c in field)
    return figures._render(fig, name, caption)


def heatmap_figure(data: SweepData, rows_field: str, cols_field: str,
                   methods: Sequence[str]) -> Any:
    """Success and localised rate over two fields (pooled over any others): one panel per
    method and rate, each cell annotated with its rate and counts."""
    from sourcetrack.report import figures

    plt = figures.plt
    rv, cv = ordered_values(data.manifest, rows_field), ordered_values(data.manifest, cols_field)
    fig, axes = plt.subplots(2, len(methods), figsize=(3.2 * len(methods) + 0.8, 5.6),
                             layout="constrained", squeeze=False)
    image = None
    for j, m in enumerate(methods):
        mine = data.trials[data.trials["method"] == m]
        for i, (metric, label) in enumerate((("success", "success"),
                                             ("localised_rate", "localised"))):
            ax = axes[i, j]
            grid = np.full((len(rv), len(cv)), np.nan)
            text = [["" for _ in cv] for _ in rv]
            for a, r_val in enumerate(rv):
                for b, c_val in enumerate(cv):
                    g = mine[(mine[rows_field] == r_val) & (mine[cols_field] == c_val)]
                    if g.empty:
                        continue
                    r = rates(g)
                    grid[a, b] = getattr(r, metric)[0]
                    k = r.successes if metric == "success" else r.localised
                    text[a][b] = f"{grid[a, b]:.0f}%\n{k}/{r.n}"
            image = ax.imshow(grid, vmin=0, vmax=100, cmap="viridis", origin="lower",
                              aspect="auto")
            for a in range(len(rv)):
                for b in range(len(cv)):
                    if text[a][b]:
                        ax.text(b, a, text[a][b], ha="center", va="center", fontsize=7,
                                color="white" if grid[a, b] < 60 else "black")
            ax.set_xticks(range(len(cv)), [value_label(v) for v in cv])
            ax.set_yticks(range(len(rv)), [value_label(v) for v in rv])
            ax.set_xlabel(cols_field)
            ax.set_ylabel(rows_field)
            ax.set_title(f"{method_label(m)}: {label}", fontsize=9)
    if image is not None:
        fig.colorbar(image, ax=axes, shrink=0.8, label="rate (%)")
    others = [f for f in data.fields if f not in (rows_field, cols_field)]
    pooled = f", pooled over {', '.join(others)}" if others else ""
    caption = (f"Success rate (top) and localised rate (bottom) over {rows_field} and "
               f"{cols_field}{pooled}, per method; each cell: the pooled rate and successes "
               "(or localised trials) over trials.")
    name = "sweep_heatmap_" + "".join(c if c.isalnum() else "_"
                                      for c in f"{rows_field}__{cols_field}")
    return figures._render(fig, name, caption)


# ----------------------------------------------------------------------------- readings
def field_reading(data: SweepData, field: str, methods: Sequence[str]) -> list[str]:
    """One sentence per method: the rates at the field's first and last value, their
    intervals, and the paired test between the two ends."""
    values = ordered_values(data.manifest, field)
    if len(values) < 2:
        return [f"{field} has one value ({value_label(values[0])}): nothing to compare."]
    per = by_value(data, field, methods)
    first, last = values[0], values[-1]
    f_txt, l_txt = value_label(first), value_label(last)
    out = []
    for m in methods:
        a, b = per[m][0], per[m][-1]
        pair = paired_ends(data.trials, data.fields, field, first, last, m)
        pair_loc = paired_ends(data.trials, data.fields, field, first, last, m, "localised")
        s_a, s_b = a.success, b.success
        overlap = not (s_a[2] < s_b[1] or s_b[2] < s_a[1])
        if pair.p < ALPHA:
            verdict = (f"success is {'higher' if pair.only_last > pair.only_first else 'lower'} "
                       f"at {field} = {l_txt} than at {f_txt} ({p_text(pair.p)})")
        else:
            verdict = (f"no evidence at {ALPHA} that success differs between the two "
                       f"({p_text(pair.p)})")
        trend = " → ".join(f"{r.success[0]:.0f}" for r in per[m])
        out.append(
            f"{method_label(m)}: success {trend} % over {field} = "
            f"{', '.join(value_label(v) for v in values)} "
            f"({_rate_text(s_a)} at {f_txt}, {_rate_text(s_b)} at {l_txt}; the intervals "
            f"{'overlap' if overlap else 'do not overlap'}); localised "
            f"{a.localised_rate[0]:.0f} % → {b.localised_rate[0]:.0f} %; mean time "
            f"{a.time_mean_s:.0f} s → {b.time_mean_s:.0f} s. Paired on the same seeds "
            f"({pair.pairs} pairs of trial k of a variant, other fields equal): "
            f"{pair.only_first} succeed only at {f_txt}, {pair.only_last} only at {l_txt}; "
            f"{verdict}. Localised, paired: {pair_loc.only_first} only at {f_txt}, "
            f"{pair_loc.only_last} only at {l_txt} ({p_text(pair_loc.p)}).")
    return out


CAVEATS: tuple[str, ...] = (
    "Rates pooled over variants count every trial the dynamic sampling rule ran; the rule "
    "runs more trials where fewer succeed, so a pooled rate weighs the hard variants more "
    "than the paper's Overall (the mean of the per-variant rates, also in the table).",
    "A failed trial counts as max_time: the mean time is censored there and is not a mean "
    "time to success.",
    "Each interval and test is for one comparison; across many points and methods some "
    "'significant' differences are expected by chance (no correction for multiplicity).",
    "Lines pool over the other swept fields: when two fields interact, read the heat map.",
    "The paired test uses the trials present at both values (trial k exists at both when the "
    "rule ran it at both; the first min_trials always are).",
)


def build_document(data: SweepData, methods: Sequence[str], summary: pd.DataFrame,
                   field_figs: dict[str, Any], heat_figs: list[Any]) -> d.Document:
    doc = d.Document("sourcetrack sweep report")
    m = data.manifest
    n_points = len(m.points)
    grid_text = "; ".join(f"{a.field} = {', '.join(value_label(_key(v)) for v in a.values)}"
                          for a in m.grid)
    doc.add(d.Para(
        f"Sweep in {data.sweep_dir}: {n_points} points ({grid_text}), methods "
        f"{', '.join(method_label(x) for x in methods)}, scenarios {', '.join(m.scenarios)}, "
        f"root seed {m.seed}. {len(data.trials)} trials with an outcome "
        f"({int(data.trials['success'].sum())} successful), {data.errored} crashed trial(s) "
        "excluded. Every point runs the same seeds: trial k of a variant faces the same drift "
        "and plume at every point, so points are compared pair by pair."))
    warns = []
    if m.status != "complete":
        warns.append(f"sweep.json says the sweep status is {m.status!r}, not 'complete': rerun "
                     "the same sweep to finish it")
    if data.missing:
        warns.append(f"{len(data.missing)} point(s) have no trials yet and are left out: "
                     + ", ".join(data.missing[:5]) + (" ..." if len(data.missing) > 5 else ""))
    for name, cfg in data.configs.items():
        status = (cfg or {}).get("status")
        if isinstance(status, str) and status != "complete":
            warns.append(f"point {name}: study status {status!r}, its trials may be incomplete")
    if warns:
        doc.add(d.Heading(2, "Warnings"), d.Bullets(tuple(warns), True))
    first_cfg = next(iter(data.configs.values()))
    doc.add(d.Para(success_rule_text(first_cfg, max(data.max_time_s.values()))))
    for field in data.fields:
        doc.add(d.Heading(2, f"By {field}"))
        f = field_figs[field]
        doc.add(d.Image(f"{f.name}.png", f.png, f.caption))
        doc.add(d.Bullets(tuple(field_reading(data, field, methods))))
    if heat_figs:
        doc.add(d.Heading(2, "Two fields together"))
        for f in heat_figs:
            doc.add(d.Image(f"{f.name}.png", f.png, f.caption))
    doc.add(d.Heading(2, "Every point"))
    h, r = table_rows(summary, data.fields)
    doc.table(h, r, "Per point and method: n trials; success and localised rates pooled over "
                    "the variants with Wilson 95 % intervals; overall = mean of the per-variant "
                    "success rates (the paper's definition); FC = false convergences; mean time "
                    "with failures at max_time, Student t 95 % interval.")
    doc.add(d.Heading(2, "Caveats"), d.Bullets(CAVEATS))
    doc.add(d.Heading(2, "Sweep manifest"))
    doc.add(d.Code(m.to_json(), "sweep.json"))
    return doc


def build_sweep_report(sweep_dir: Path, out_dir: Path | None = None, jobs: int = 1) -> Path:
    """Analyse the sweep in ``sweep_dir`` and write its report (default ``SWEEP/report``);
    InputError on bad input, before anything is written. ``jobs`` > 1: the figures are
    rendered in that many worker processes (the same bytes)."""
    check_jobs(jobs, "jobs")
    data = load_sweep(Path(sweep_dir))
    methods = order_methods(data.trials["method"])
    summary = summary_frame(data, methods)
    with drawing_pool(jobs):
        field_figs = {f: field_figure(data, f, methods) for f in data.fields}
        heat_figs = [heatmap_figure(data, b, a, methods)
                     for a, b in itertools.combinations(data.fields, 2)]
        for f in [*field_figs.values(), *heat_figs]:
            f.wait()
    doc = build_document(data, methods, summary, field_figs, heat_figs)
    analysis = {
        "sweep": str(data.sweep_dir),
        "fields": data.fields,
        "points": [p.name for p in data.manifest.points if p.name not in data.missing],
        "missing_points": data.missing,
        "trials": int(len(data.trials)),
        "errored": data.errored,
        "paired": [
            {"field": f, "method": m, **vars(paired_ends(
                data.trials, data.fields, f, ordered_values(data.manifest, f)[0],
                ordered_values(data.manifest, f)[-1], m))}
            for f in data.fields for m in methods],
    }
    texts = {
        "sweep_summary.csv": csv_text(summary),
        "sweep_cells.csv": csv_text(cells_frame(data)),
        "analysis.json": json.dumps(analysis, indent=2) + "\n",
        "report.md": d.to_markdown(doc),
        "report.html": d.to_html(doc),
    }
    out = Path(out_dir) if out_dir is not None else data.sweep_dir / "report"
    for f in [*field_figs.values(), *heat_figs]:
        write_atomic(out / f"{f.name}.png", f.png)
        write_atomic(out / f"{f.name}.pdf", f.pdf)
    for name, text in texts.items():  # the reports last: they refer to the rest
        write_atomic(out / name, text)
    return out
