"""The paper's Fig. 5 (error of successful trials, log axis) and Fig. 6 (runtime, failures as
the time limit), drawn headless (Agg) and returned as PNG/PDF bytes so the caller can write
them atomically and embed the PNG in the HTML report.

Variants are categories: each (method, variant) cell is drawn on its own, never joined to the
next by a line, and a cell without data is simply absent (named in the caption). A method has
the same colour and marker in every report (``method_style``), whatever other methods the
study has.
"""

from __future__ import annotations

import contextvars
import hashlib
import io
import math
import pickle
import weakref
from collections.abc import Iterator, Sequence
from concurrent.futures import Executor, Future
from contextlib import contextmanager

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter  # noqa: E402
from matplotlib.transforms import TransformNode  # noqa: E402

from sourcetrack.report.stats import method_label  # noqa: E402

#: The built-in methods' colour and marker (matplotlib's first three cycle colours).
BUILTIN_STYLES: dict[str, tuple[str, str]] = {
    "proposed": ("#1f77b4", "o"),
    "cimb": ("#ff7f0e", "s"),
    "bessel": ("#2ca02c", "^"),
}
#: Any other method (a plug-in) gets a colour and a marker from these, chosen by a hash of its
#: name: the same in every report, independent of which other methods are present.
PLUGIN_COLOURS: tuple[str, ...] = ("#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
                                   "#bcbd22", "#17becf")
PLUGIN_MARKERS: tuple[str, ...] = ("D", "v", "P", "X", "<", ">", "h")
_OFFSET_SPAN = 0.45  # total x spread of the methods within one variant
_FC_COLOUR = "#d00000"
#: Errors below this (m) are drawn at it: an estimate at the source itself (the shipped sources
#: sit on tracker cell centres) has an error of rounding size, down to 1e-9 m, which would
#: stretch the log axis over many empty decades.
ERROR_FLOOR_M = 1e-3


class RenderedFigure:
    """A figure's file stem (e.g. "error_by_variant"), PNG and PDF bytes and caption. The bytes
    may still be rendering in a worker process (``report --jobs``): reading ``png`` or ``pdf``
    then waits for them, and raises what the rendering raised."""

    __slots__ = ("name", "caption", "_bytes", "_pending")

    def __init__(self, name: str, png: bytes, pdf: bytes, caption: str) -> None:
        self.name = name
        self.caption = caption
        self._bytes: tuple[bytes, bytes] | None = (png, pdf)
        self._pending: Future | None = None

    @classmethod
    def rendering(cls, name: str, pending: Future, caption: str) -> RenderedFigure:
        """The figure whose (png, pdf) bytes ``pending`` will deliver."""
        fig = cls(name, b"", b"", caption)
        fig._bytes, fig._pending = None, pending
        return fig

    def _resolved(self) -> tuple[bytes, bytes]:
        if self._bytes is None:
            from sourcetrack.report.workers import result

            self._bytes = result(self._pending)
            self._pending = None
        return self._bytes

    def wait(self) -> RenderedFigure:
        """The figure, once its bytes are here."""
        self._resolved()
        return self

    @property
    def png(self) -> bytes:
        return self._resolved()[0]

    @property
    def pdf(self) -> bytes:
        return self._resolved()[1]

    def __repr__(self) -> str:
        state = "rendering" if self._bytes is None else f"{len(self._bytes[0])} B png"
        return f"RenderedFigure({self.name!r}, {state})"


def method_style(method: str) -> tuple[str, str]:
    """(colour, marker) of a method: fixed for the built-ins, from a hash of the (lower-case)
    name for any other, so it never depends on the study's set of methods."""
    key = str(method).lower()
    if key in BUILTIN_STYLES:
        return BUILTIN_STYLES[key]
    h = int.from_bytes(hashlib.sha256(key.encode("utf-8")).digest()[:8], "big")
    return PLUGIN_COLOURS[h % len(PLUGIN_COLOURS)], PLUGIN_MARKERS[
        (h // len(PLUGIN_COLOURS)) % len(PLUGIN_MARKERS)]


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
    """Long table method, variant, mean, se, median, q1, q3, n (every method x variant, n = 0
    and NaN statistics if absent); quartiles by linear interpolation (numpy's default)."""
    rows = []
    for m in methods:
        for v in variants:
            sel = frame[(frame["method"] == m) & (frame["variant"] == v)][value]
            mean, se, n = mean_se(sel)
            if n:
                q1, med, q3 = (float(q) for q in np.percentile(sel.to_numpy(float),
                                                                [25, 50, 75]))
            else:
                q1 = med = q3 = float("nan")
            rows.append((m, v, mean, se, med, q1, q3, n))
    return pd.DataFrame(rows, columns=["method", "variant", "mean", "se", "median", "q1", "q3",
                                       "n"])


def _offsets(k: int) -> np.ndarray:
    return (np.arange(k) - (k - 1) / 2.0) * (_OFFSET_SPAN / max(k - 1, 1)) if k > 1 \
        else np.zeros(k)


def log_ticks(lo: float, hi: float) -> list[float]:
    """Labelled ticks for a log axis from ``lo`` to ``hi``, never fewer than two: 1, 2, 5 x
    10^k over up to three decades, every integer multiple over a narrower range, powers of
    ten (every n-th, at most about eight) over a wider one."""
    if not (lo > 0 and hi > lo and math.isfinite(hi)):
        return []
    k0, k1 = math.floor(math.log10(lo)), math.ceil(math.log10(hi))

    def within(mults: Sequence[int], step: int = 1) -> list[float]:
        ticks = [m * 10.0 ** k for k in range(k0, k1 + 1, step) for m in mults]
        return [float(f"{t:.12g}") for t in ticks if lo <= t <= hi]

    if k1 - k0 > 3:
        step = max(1, math.ceil((k1 - k0) / 8))
        k0 = math.floor(k0 / step) * step  # powers of ten that are multiples of the step: 1 m
        return within((1,), step)
    for mults in ((1, 2, 5), tuple(range(1, 10))):
        ticks = within(mults)
        if len(ticks) >= 3:
            return ticks
    if len(ticks) >= 2:
        return ticks
    return [float(f"{lo:.2g}"), float(f"{hi:.2g}")]  # under a factor of 2: the ends


def _plain_number(y: float, _pos: object) -> str:
    """A tick label (a named function, not a lambda: a figure with it can be pickled)."""
    return f"{y:g}"


def _label_log_axis(ax) -> None:
    lo, hi = ax.get_ylim()
    if not lo > 0:  # limits a log axis cannot take: leave them to matplotlib
        return
    ticks = log_ticks(lo, hi)
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    # Plain numbers (1, 2, 5, 10, 20, ...) read better than 2x10^1 and skip mathtext.
    ax.yaxis.set_major_formatter(FuncFormatter(_plain_number))
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_ylim(lo, hi)


def _frame_axes(ax, variants: Sequence[str], ylabel: str, title: str) -> None:
    x0 = np.arange(len(variants), dtype=float)
    ax.set_xticks(x0, list(variants))
    ax.set_xlim(-0.5, len(variants) - 0.5)
    for b in x0[:-1] + 0.5:  # the variants are categories: a light rule between them
        ax.axvline(b, color="0.85", linewidth=0.6, zorder=0)
    ax.set_xlabel("Scenario variant")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="major", axis="y", alpha=0.3)


def _legend(ax, handles) -> None:
    """Below the axes, off the data."""
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.17), frameon=False,
              ncols=min(len(handles), 4), fontsize=8)


def _method_handle(m: str, **kw) -> Line2D:
    colour, marker = method_style(m)
    return Line2D([], [], color=colour, marker=marker, linestyle="none", label=method_label(m),
                  **kw)


#: The worker processes ``_render`` hands its figures to (``rendering_in``); None: drawn here.
_POOL: contextvars.ContextVar[Executor | None] = contextvars.ContextVar("render_pool",
                                                                        default=None)


@contextmanager
def rendering_in(pool: Executor | None) -> Iterator[None]:
    """Inside the block every figure ``_render`` is given is pickled and rendered in ``pool``
    (its bytes resolved when first read), so the caller goes on while it renders; with None,
    rendered in place, as outside the block."""
    token = _POOL.set(pool)
    try:
        yield
    finally:
        _POOL.reset(token)


def warm_up() -> None:
    """Render a small figure with text to PNG and PDF: the PDF backend, its font subsetting
    (fontTools) and the font are loaded (about 0.2 s), once, before workers are forked."""
    fig = plt.figure(figsize=(1.0, 1.0))
    fig.text(0.5, 0.5, "0.1 m")
    try:
        figure_bytes(fig)
    finally:
        plt.close(fig)


def figure_bytes(fig: Figure) -> tuple[bytes, bytes]:
    """(PNG, PDF) of a figure, without the dates and versions that would make two renders of
    the same figure differ."""
    png, pdf = io.BytesIO(), io.BytesIO()
    fig.savefig(png, format="png", dpi=150, metadata={"Software": None})
    fig.savefig(pdf, format="pdf", metadata={"CreationDate": None, "Creator": None,
                                             "Producer": None})
    return png.getvalue(), pdf.getvalue()


@contextmanager
def _transform_links_by_id() -> Iterator[None]:
    """Unpickled transforms linked to their parents by the parents' own ids.

    A matplotlib transform keeps its dependants ("parents", which it invalidates when it
    changes) in a dict keyed by their ``id()``, and unpickling restores those keys as they
    were in the process that pickled them (matplotlib 3.11). A new transform that happens to
    sit at such an address in this process then overwrites the entry, a parent is no longer
    invalidated, and the PDF drawn after the PNG keeps a clip box at the PNG's dpi (seen in
    forked workers, whose addresses are the parent's: one report in a few). Re-keyed as each
    transform is unpickled, the figure renders as the original does."""
    original = TransformNode.__setstate__

    def setstate(self, data_dict):
        original(self, data_dict)
        parents = [ref() for ref in self._parents.values()]
        self._parents = {}
        for parent in parents:
            if parent is not None:
                key = id(parent)
                self._parents[key] = weakref.ref(
                    parent, lambda _, pop=self._parents.pop, k=key: pop(k, None))

    TransformNode.__setstate__ = setstate
    try:
        yield
    finally:
        TransformNode.__setstate__ = original


def render_pickled(pickled: bytes) -> tuple[bytes, bytes]:
    """A worker's task: ``figure_bytes`` of a pickled figure (the same bytes as the figure's
    own: pickling keeps every artist and setting)."""
    with _transform_links_by_id():
        fig = pickle.loads(pickled)
    try:
        return figure_bytes(fig)
    finally:
        plt.close(fig)


def _render(fig: Figure, name: str, caption: str) -> RenderedFigure:
    pool = _POOL.get()
    if pool is not None:
        try:
            pickled = pickle.dumps(fig, protocol=pickle.HIGHEST_PROTOCOL)
        except (pickle.PicklingError, TypeError, AttributeError):
            pickled = None  # e.g. a plug-in's figure holding a lambda: rendered here
        if pickled is not None:
            plt.close(fig)
            from sourcetrack.report.workers import submit

            return RenderedFigure.rendering(name, submit(pool, render_pickled, pickled),
                                            caption)
    try:
        png, pdf = figure_bytes(fig)
    finally:
        plt.close(fig)
    return RenderedFigure(name, png, pdf, caption)


def _missing(summary: pd.DataFrame) -> list[str]:
    return [f"{method_label(r.method)}/{r.variant}" for r in summary.itertuples() if r.n == 0]


def error_axes(
    errors: pd.DataFrame, methods: Sequence[str], variants: Sequence[str]
) -> tuple[Figure, int]:
    """The drawn error figure and its number of flagged false convergences (``errors``: the
    successful trials, with ``localised`` when recorded)."""
    summary = summarise(errors, "error_m", methods, variants)
    fig, ax = plt.subplots(figsize=(7.5, 4.4), layout="constrained")
    x0 = np.arange(len(variants), dtype=float)
    offsets = _offsets(len(methods))
    has_flag = "localised" in errors.columns
    n_fc = 0
    for i, m in enumerate(methods):
        colour, marker = method_style(m)
        s = summary[summary["method"] == m].set_index("variant").reindex(list(variants))
        ok = s["n"].to_numpy() > 0
        med, q1, q3 = (np.maximum(s[c].to_numpy(float), ERROR_FLOOR_M)
                       for c in ("median", "q1", "q3"))
        x = x0 + offsets[i]
        # Median with the interquartile range: both ends stay positive on the log axis.
        ax.errorbar(x[ok], med[ok], yerr=[med[ok] - q1[ok], q3[ok] - med[ok]],
                    fmt=marker, color=colour, markersize=7, linestyle="none", capsize=3,
                    elinewidth=1.2, zorder=3)
        mine = errors[errors["method"] == m]
        for j, v in enumerate(variants):
            cell = mine[mine["variant"] == v]
            if cell.empty:  # an empty cell is named where its point would be, not bridged
                ax.text(x[j], 0.03, "no success", transform=ax.get_xaxis_transform(),
                        rotation=90, ha="center", va="bottom", fontsize=6, color=colour)
                continue
            e = np.maximum(cell["error_m"].to_numpy(float), ERROR_FLOOR_M)
            jitter = np.linspace(-0.04, 0.04, len(e)) if len(e) > 1 else np.zeros(1)
            ax.plot(x[j] + 0.07 + jitter, e, marker=marker, linestyle="none", ms=3,
                    mfc="none", mec=colour, alpha=0.7, zorder=2)
            if has_flag:
                fc = (cell["localised"].to_numpy(float) == 0.0)
                n_fc += int(fc.sum())
                if fc.any():
                    ax.plot(x[j] + 0.07 + jitter[fc], e[fc], marker="o", linestyle="none",
                            ms=9, mfc="none", mec=_FC_COLOUR, mew=1.5, zorder=4)
    _frame_axes(ax, variants, "Location error (m)", "Estimation error (successful trials)")
    ax.set_yscale("log")
    shown = np.maximum(errors["error_m"].to_numpy(float), ERROR_FLOOR_M)
    shown = shown[np.isfinite(shown)]
    if shown.size:
        lo, hi = float(shown.min()), float(shown.max())
        ax.set_ylim(lo / 1.6, hi * 1.6)
    else:  # nothing localised: the cells say "no success" on a neutral 1 m – 1 km axis
        ax.set_ylim(1.0, 1000.0)
    if (errors["error_m"].to_numpy(float) < ERROR_FLOOR_M).any():
        ax.axhline(ERROR_FLOOR_M, color="0.6", linewidth=0.8, linestyle=":", zorder=1)
    _label_log_axis(ax)
    handles = [_method_handle(m) for m in methods]
    handles.append(Line2D([], [], color="0.3", marker="o", ms=3, mfc="none", linestyle="none",
                          label="one trial"))
    if n_fc:
        handles.append(Line2D([], [], marker="o", ms=9, mfc="none", mec=_FC_COLOUR, mew=1.5,
                              linestyle="none", label=f"false convergence ({n_fc})"))
    _legend(ax, handles)
    return fig, n_fc


def error_figure(
    errors: pd.DataFrame, methods: Sequence[str], variants: Sequence[str]
) -> RenderedFigure:
    """Fig. 5: location error of successful trials per cell, median with the interquartile
    range on a log axis (a symmetric standard-error bar would cross zero there), each trial
    shown beside it; false convergences (``localised`` false) ringed in red."""
    summary = summarise(errors, "error_m", methods, variants)
    fig, n_fc = error_axes(errors, methods, variants)
    caption = (
        "Source location error of the successful trials per variant and method (a success: "
        "the SCI closed to tau within max_time): the large marker is the median, its bar the "
        "interquartile range (none for a single trial), the small markers beside it the "
        "single trials; logarithmic axis (cf. the paper's Fig. 5, which shows means)."
    )
    if "localised" not in errors.columns or errors["localised"].isna().all():
        caption += " Localisation is not recorded in these trials: false convergences unknown."
    elif n_fc:
        caption += (f" Ringed in red: the {n_fc} false convergence(s), successes whose estimate "
                    "is farther than scoring.localised_radius from the source.")
    else:
        caption += " No false convergence: every success is localised."
    n_floor = int((errors["error_m"].to_numpy(float) < ERROR_FLOOR_M).sum())
    if n_floor:
        caption += (f" {n_floor} error(s) below {ERROR_FLOOR_M * 1000:g} mm (an estimate at the "
                    "source itself, to rounding) are drawn on the dotted line at "
                    f"{ERROR_FLOOR_M:g} m.")
    missing = _missing(summary)
    if missing:
        caption += " No successful trial, so no point: " + ", ".join(missing) + "."
    return _render(fig, "error_by_variant", caption)


def runtime_axes(
    trials: pd.DataFrame, methods: Sequence[str], variants: Sequence[str], max_time_s: float
) -> Figure:
    """The drawn runtime figure: mean +- SE per cell with failures counted at ``max_time_s``
    (the bar kept within 0 and the limit); a hollow marker and "k/n" beside it when k of the
    cell's n trials are censored at the limit."""
    success = trials["success"].to_numpy(dtype=bool)
    rt = trials["runtime_s"].to_numpy(dtype=float)
    frame = trials.assign(runtime_s=np.where(success, rt, max_time_s), censored=~success)
    summary = summarise(frame, "runtime_s", methods, variants)
    fig, ax = plt.subplots(figsize=(7.5, 4.4), layout="constrained")
    x0 = np.arange(len(variants), dtype=float)
    offsets = _offsets(len(methods))
    for i, m in enumerate(methods):
        colour, marker = method_style(m)
        s = summary[summary["method"] == m].set_index("variant").reindex(list(variants))
        mine = frame[frame["method"] == m]
        cens = np.array([int(mine.loc[mine["variant"] == v, "censored"].sum())
                         for v in variants])
        n = s["n"].to_numpy()
        mean = s["mean"].to_numpy(float)
        se = np.nan_to_num(s["se"].to_numpy(float), nan=0.0)
        lower, upper = np.minimum(se, mean), np.minimum(se, max_time_s - mean)
        x = x0 + offsets[i]
        for filled, sel in ((True, (n > 0) & (cens == 0)), (False, (n > 0) & (cens > 0))):
            if not sel.any():
                continue
            ax.errorbar(x[sel], mean[sel], yerr=[lower[sel], upper[sel]], fmt=marker,
                        color=colour, mfc=colour if filled else "white", mec=colour,
                        markersize=7, linestyle="none", capsize=3, elinewidth=1.2, zorder=3)
        for j in np.flatnonzero(cens > 0):
            ax.annotate(f"{cens[j]}/{n[j]}", (x[j], mean[j]), xytext=(5, -9),
                        textcoords="offset points", fontsize=6, color=colour)
    _frame_axes(ax, variants, "Runtime (s)", "Tracking runtime (all trials)")
    ax.axhline(max_time_s, color="0.35", linewidth=1.0, linestyle="--", zorder=1)
    ax.annotate(f"max_time = {max_time_s:g} s: a failed trial is counted here", (1.0, max_time_s),
                xycoords=("axes fraction", "data"), xytext=(-3, 3), textcoords="offset points",
                ha="right", va="bottom", fontsize=7, color="0.25")
    ax.set_ylim(0, max_time_s * 1.1)
    handles = [_method_handle(m) for m in methods]
    handles.append(Line2D([], [], color="0.3", marker="o", mfc="white", linestyle="none",
                          label="k/n: k of n trials censored at max_time"))
    handles.append(Line2D([], [], color="0.35", linestyle="--", label=f"max_time {max_time_s:g} s"))
    _legend(ax, handles)
    return fig


def runtime_figure(
    trials: pd.DataFrame, methods: Sequence[str], variants: Sequence[str], max_time_s: float
) -> RenderedFigure:
    """Fig. 6: mean runtime of all trials, a failed trial counted as ``max_time_s``."""
    fig = runtime_axes(trials, methods, variants, max_time_s)
    n_cens = int((~trials["success"].to_numpy(dtype=bool)).sum())
    caption = (
        "Runtime per variant and method: mean with standard-error bars over all trials "
        f"(cf. the paper's Fig. 6). A failed trial (the SCI did not close to tau within "
        f"max_time) counts as {max_time_s:g} s, the dashed line: the runtime is censored "
        f"there ({n_cens} trial(s) in all), so a hollow marker, whose cell has k of n trials "
        "at the limit (the k/n beside it), is a lower bound on the time the method would need, "
        "not a mean time to success."
    )
    missing = _missing(summarise(trials, "runtime_s", methods, variants))
    if missing:
        caption += " No trial, so no point: " + ", ".join(missing) + "."
    return _render(fig, "runtime_by_variant", caption)
