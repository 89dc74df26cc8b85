"""The paper's Fig. 5 (error of successful trials, log axis) and Fig. 6 (runtime, failures as
the time limit), drawn headless (Agg) and returned as PNG/PDF bytes so the caller can write
them atomically and embed the PNG in the HTML report."""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import FuncFormatter  # noqa: E402

from sourcetrack.report.stats import method_label  # noqa: E402

_MARKERS = ("o", "s", "^", "D", "v", "P", "X")
_OFFSET_SPAN = 0.3  # total x spread of the methods within one variant


@dataclass(frozen=True)
class RenderedFigure:
    name: str  # file stem, e.g. "error_by_variant"
    png: bytes
    pdf: bytes
    caption: str


def mean_se(values: pd.Series) -> tuple[float, float, int]:
    """Mean, standard error of the mean (ddof=1; NaN for n < 2) and n."""
    v = values.to_numpy(dtype=float)
    n = v.size
    if n == 0:
        return float("nan"), float("nan"), 0
    se = float(np.std(v, ddof=1) / np.sqrt(n)) if n > 1 else float("nan")
    return float(np.mean(v)), se, n


def summarise(
    frame: pd.DataFrame, value: str, methods: Sequence[str], variants: Sequence[str]
) -> pd.DataFrame:
    """Long table method, variant, mean, se, n (every method x variant, n = 0 if absent)."""
    rows = []
    for m in methods:
        for v in variants:
            sel = frame[(frame["method"] == m) & (frame["variant"] == v)][value]
            mean, se, n = mean_se(sel)
            rows.append((m, v, mean, se, n))
    return pd.DataFrame(rows, columns=["method", "variant", "mean", "se", "n"])


def _minor_log_label(y: float, _pos: int) -> str:
    if y <= 0:
        return ""
    lead = round(y / 10.0 ** np.floor(np.log10(y)))
    return f"{y:g}" if lead in (2, 5) else ""


def _draw(
    summary: pd.DataFrame,
    methods: Sequence[str],
    variants: Sequence[str],
    ylabel: str,
    log_y: bool,
    title: str,
) -> Figure:
    fig, ax = plt.subplots(figsize=(7.0, 4.0), layout="constrained")
    x0 = np.arange(len(variants), dtype=float)
    k = len(methods)
    offsets = (np.arange(k) - (k - 1) / 2.0) * (_OFFSET_SPAN / max(k - 1, 1))
    for i, m in enumerate(methods):
        s = summary[summary["method"] == m].set_index("variant").reindex(list(variants))
        mean = s["mean"].to_numpy(dtype=float)
        se = np.nan_to_num(s["se"].to_numpy(dtype=float), nan=0.0)
        ok = np.isfinite(mean)
        if log_y:
            # Keep the lower bar on the positive axis; the upper bar is the full SE.
            lower = np.where(ok, np.minimum(se, mean * (1.0 - 1e-6)), 0.0)
        else:
            lower = se
        ax.errorbar(
            x0[ok] + offsets[i], mean[ok], yerr=[lower[ok], se[ok]], marker=_MARKERS[i % 7],
            linestyle="-", linewidth=0.8, capsize=3, label=method_label(m),
        )
    ax.set_xticks(x0, list(variants))
    ax.set_xlabel("Scenario variant")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if log_y:
        ax.set_yscale("log")
        # Plain numbers (1, 2, 5, 10, 20, ...) read better than 2x10^1 and skip mathtext.
        ax.yaxis.set_major_formatter(FuncFormatter(lambda y, _: f"{y:g}"))
        ax.yaxis.set_minor_formatter(FuncFormatter(_minor_log_label))
    ax.grid(True, which="major", axis="y", alpha=0.3)
    ax.legend(frameon=False)
    return fig


def _render(fig: Figure, name: str, caption: str) -> RenderedFigure:
    png, pdf = io.BytesIO(), io.BytesIO()
    fig.savefig(png, format="png", dpi=150, metadata={"Software": None})
    fig.savefig(pdf, format="pdf", metadata={"CreationDate": None, "Creator": None,
                                             "Producer": None})
    plt.close(fig)
    return RenderedFigure(name, png.getvalue(), pdf.getvalue(), caption)


def error_figure(
    errors: pd.DataFrame, methods: Sequence[str], variants: Sequence[str]
) -> RenderedFigure:
    """Fig. 5: mean location error of successful trials, SE bars, log axis."""
    summary = summarise(errors, "error_m", methods, variants)
    missing = [f"{method_label(r.method)}/{r.variant}" for r in summary.itertuples() if r.n == 0]
    caption = (
        "Source location error of successful trials per variant and method: mean with "
        "standard-error bars (none for a single trial), logarithmic axis (cf. the paper's Fig. 5)."
    )
    if missing:
        caption += " No successful trial, so no point: " + ", ".join(missing) + "."
    fig = _draw(summary, methods, variants, "Location error (m)", True, "Estimation error")
    return _render(fig, "error_by_variant", caption)


def runtime_figure(
    trials: pd.DataFrame, methods: Sequence[str], variants: Sequence[str], max_time_s: float
) -> RenderedFigure:
    """Fig. 6: mean runtime of all trials, a failed trial counted as ``max_time_s``."""
    rt = trials["runtime_s"].to_numpy(dtype=float)
    capped = np.where(trials["success"].to_numpy(dtype=bool), rt, max_time_s)
    frame = trials.assign(runtime_s=capped)
    summary = summarise(frame, "runtime_s", methods, variants)
    caption = (
        "Runtime per variant and method: mean with standard-error bars over all trials; a "
        f"failed trial counts as {max_time_s:g} s, the time limit (cf. the paper's Fig. 6)."
    )
    fig = _draw(summary, methods, variants, "Runtime (s)", False, "Tracking runtime")
    ax = fig.axes[0]
    ax.axhline(max_time_s, color="0.5", linewidth=0.8, linestyle=":")
    return _render(fig, "runtime_by_variant", caption)
