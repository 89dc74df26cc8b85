"""Figures for plumes and single trials (the paper's Fig. 2 and Fig. 4), PNG via matplotlib.

Concentration is drawn on a logarithmic colour scale from 1/100 of the sonde's hit threshold to
the frame's maximum (lower values, zero included, in the lowest colour): on a linear scale the
steep source peak leaves the plume, and the threshold contour the trackers work with,
invisible. The white contour is always the hit threshold (``sonde.threshold``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from sourcetrack.atomic import atomic_path
from sourcetrack.config import Scenario
from sourcetrack.sim.plume import PlumeField
from sourcetrack.trackers import method_label
from sourcetrack.triallog import TrialLog, read_trial_log

#: The colour scale's floor, as a fraction of the hit threshold.
LOG_FLOOR = 0.01
#: Belief panels: the log colour scale spans this fraction of each snapshot's peak to the peak.
BELIEF_FLOOR = 1e-4


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _extent(plume: PlumeField) -> list[float]:
    return [
        float(plume.x[0] - plume.dx / 2),
        float(plume.x[-1] + plume.dx / 2),
        float(plume.y[0] - plume.dy / 2),
        float(plume.y[-1] + plume.dy / 2),
    ]


def _save(fig, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=120, bbox_inches="tight")
    return path


def _concentration_norm(frames: list[np.ndarray], threshold: float):
    """Log scale from ``LOG_FLOOR`` x threshold to the largest value of ``frames``."""
    from matplotlib.colors import LogNorm

    vmin = threshold * LOG_FLOOR
    vmax = max([float(np.nanmax(f)) for f in frames] + [0.0])
    return LogNorm(vmin=vmin, vmax=max(vmax, threshold * 10.0), clip=True)


def _show_concentration(ax, plume: PlumeField, frame: np.ndarray, norm):
    # Zero and negative cells (outside the plume) have no logarithm: show them at the floor.
    shown = np.clip(np.nan_to_num(frame, nan=0.0), norm.vmin, None)
    return ax.imshow(shown, origin="lower", extent=_extent(plume), cmap="viridis", norm=norm,
                     aspect="equal", interpolation="nearest")


def _threshold_contour(ax, plume: PlumeField, frame: np.ndarray, threshold: float) -> None:
    if np.nanmax(frame) >= threshold:
        ax.contour(plume.x, plume.y, frame, levels=[threshold], colors="w", linewidths=0.9,
                   linestyles="--")


def _threshold_handle(threshold: float):
    from matplotlib.lines import Line2D

    return Line2D([], [], color="w", ls="--", lw=0.9,
                  label=f"hit threshold {threshold:g} kg/m³ (contour)")


def _corner_centre(extent: list[float], corner: tuple[int, int], length: float):
    x0, x1, y0, y1 = extent
    w, h = x1 - x0, y1 - y0
    cx = x0 + 0.06 * w + length / 2 if corner[0] == 0 else x1 - 0.06 * w - length / 2
    cy = y1 - 0.06 * h - length / 2 if corner[1] == 1 else y0 + 0.10 * h + length / 2
    return cx, cy


def flow_arrow(ax, velocity: tuple[float, float], extent: list[float],
               avoid: tuple[np.ndarray, np.ndarray] | None = None) -> None:
    """An arrow pointing where the water moves, labelled with the speed (an annotation whose
    text starts with "flow"), in the corner with the fewest of the ``avoid`` points (x, y)
    (top left when none)."""
    x0, x1, y0, y1 = extent
    w, h = x1 - x0, y1 - y0
    speed = math.hypot(*velocity)
    if speed <= 0:
        return
    length = 0.1 * min(w, 2 * h)
    corners = [(0, 1), (1, 1), (0, 0), (1, 0)]
    if avoid is not None and len(avoid[0]):
        px, py = (np.asarray(a, float) for a in avoid)

        def crowd(corner: tuple[int, int]) -> int:
            cx, cy = _corner_centre(extent, corner, length)
            return int(((np.abs(px - cx) < 0.12 * w) & (np.abs(py - cy) < 0.2 * h)).sum())

        corners.sort(key=crowd)  # stable: ties keep the order above
    cx, cy = _corner_centre(extent, corners[0], length)
    ux, uy = velocity[0] / speed, velocity[1] / speed
    tail = (cx - ux * length / 2, cy - uy * length / 2)
    head = (cx + ux * length / 2, cy + uy * length / 2)
    ax.annotate("", xy=head, xytext=tail,
                arrowprops={"arrowstyle": "-|>", "color": "w", "lw": 1.8})
    ax.annotate(f"flow {speed:.2f} m/s", xy=(cx, cy - length / 2), xytext=(0, -3),
                textcoords="offset points", ha="center", va="top", color="w", fontsize=7,
                bbox={"boxstyle": "round,pad=0.2", "fc": "0.2", "ec": "none", "alpha": 0.6})


def _outside_legend(ax, handles=None, below: bool = False, **kw):
    """The legend right of (or below) the axes, off the data."""
    where = ({"loc": "upper center", "bbox_to_anchor": (0.5, -0.13), "ncols": 5} if below
             else {"loc": "upper left", "bbox_to_anchor": (1.02, 1.0)})
    kw = {**where, "borderaxespad": 0.0, "fontsize": 8, **kw}
    return ax.legend(handles=handles, **kw) if handles is not None else ax.legend(**kw)


def _mark_starts(ax, scenario: Scenario, size: float = 7) -> None:
    for k, (sx, sy) in enumerate(scenario.starts, start=1):
        ax.plot(sx, sy, marker="o", mfc="c", mec="k", ms=size, ls="none",
                label="starts (launch)" if k == 1 else "_nolegend_")
        ax.annotate(str(k), (sx, sy), xytext=(4, 3), textcoords="offset points", color="c",
                    fontsize=7)


# ----------------------------------------------------------------------------- plumes
def snapshot_ages_s(scenario: Scenario, n: int = 4) -> tuple[float, ...]:
    """Plume ages a trial sees: from the launch age to launch age + max_time (within the
    simulated duration), ``n`` of them evenly spaced."""
    first = scenario.vehicle.launch_plume_age
    last = min(first + scenario.tracker.max_time, scenario.plume.duration)
    return tuple(float(v) for v in np.linspace(first, max(first, last), n))


def _age_title(age: float, scenario: Scenario, plume: PlumeField) -> str:
    launch = scenario.vehicle.launch_plume_age
    since = age - launch
    what = "launch" if abs(since) < 1e-9 else f"launch + {since:.0f} s"
    held = age > float(plume.t[-1]) + 1e-9 or (
        age >= float(plume.t[-1]) - 1e-9 and launch + scenario.tracker.max_time > age + 1e-9)
    return f"age {age:.0f} s ({what}{', last frame' if held else ''})"


def plume_snapshots_figure(
    plume: PlumeField, scenario: Scenario, times_s: tuple[float, ...] | None = None
):
    """The figure of ``plot_plume_snapshots`` (not saved)."""
    plt = _pyplot()
    ages = tuple(dict.fromkeys(times_s if times_s is not None else snapshot_ages_s(scenario)))
    n = len(ages)  # a plume shorter than the launch age: one panel, not four equal ones
    cols = 2 if n == 4 else min(n, 3)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 2.9 * rows + 0.8),
                             constrained_layout=True, squeeze=False)
    thr = scenario.sonde.threshold
    frames = [plume.frame(a) for a in ages]
    norm = _concentration_norm(frames, thr)
    im = None
    for ax, age, frame in zip(axes.ravel(), ages, frames, strict=False):
        im = _show_concentration(ax, plume, frame, norm)
        if scenario.workspace.land is not None:
            draw_land(ax, scenario)
        _threshold_contour(ax, plume, frame, thr)
        ax.plot(*scenario.source.position, marker="*", color="r", mec="k", ms=11, ls="none",
                label="source")
        _mark_starts(ax, scenario)
        iy, ix = np.nonzero(frame >= thr)
        starts = np.asarray(scenario.starts, float).reshape(-1, 2)
        flow_arrow(ax, scenario_flow_arrow_velocity(scenario), _extent(plume),
                   avoid=(np.concatenate([plume.x[ix], starts[:, 0]]),
                          np.concatenate([plume.y[iy], starts[:, 1]])))
        ax.set_title(f"{scenario.name}: {_age_title(age, scenario, plume)}", fontsize=10)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    handles, _ = axes.ravel()[0].get_legend_handles_labels()
    fig.legend(handles=[*handles, _threshold_handle(thr)], loc="outside lower center",
               ncols=3, fontsize=8, facecolor="0.35", labelcolor="w", framealpha=1.0)
    last = scenario.vehicle.launch_plume_age + scenario.tracker.max_time
    fig.suptitle(
        f"{scenario.name}: the plume over a trial, launch age "
        f"{scenario.vehicle.launch_plume_age:g} s to launch + max_time ({last:g} s"
        + (f"; simulated to {float(plume.t[-1]):g} s, the last frame held after)"
           if last > float(plume.t[-1]) + 1e-9 else ")"),
        fontsize=10)
    fig.colorbar(im, ax=axes, shrink=0.8, extend="min",
                 label=f"concentration (kg/m³), log scale, floor {thr * LOG_FLOOR:g}")
    return fig


def plot_plume_snapshots(
    plume: PlumeField,
    scenario: Scenario,
    path: Path,
    times_s: tuple[float, ...] | None = None,
) -> Path:
    """Concentration at the plume ages a trial sees (``snapshot_ages_s`` unless ``times_s``),
    log colour scale, the hit-threshold contour, source, starts and flow marked."""
    plt = _pyplot()
    fig = plume_snapshots_figure(plume, scenario, times_s)
    out = _save(fig, path)
    plt.close(fig)
    return out


def plot_realisation_and_mean(
    realisation: PlumeField,
    mean_frames: list[np.ndarray],
    n_realisations: int,
    scenario: Scenario,
    path: Path,
    ages_s: tuple[float, ...],
) -> Path:
    """One realisation (top row) against the ensemble mean of ``n_realisations`` (bottom) at the
    plume ages a trial sees; the colour scale is shared and capped at the mean's maximum, and
    the white contour is the sonde's hit threshold."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, len(ages_s), figsize=(3.2 * len(ages_s), 4.6),
                             constrained_layout=True, squeeze=False)
    vmax = max(float(np.nanmax(f)) for f in mean_frames) or 1.0
    im = None
    rows = ((f"seed {realisation.attrs.get('seed', '?')}",
             [realisation.frame(a) for a in ages_s]),
            (f"mean of {n_realisations}", mean_frames))
    for r, (label, frames) in enumerate(rows):
        for c, (age, frame) in enumerate(zip(ages_s, frames, strict=True)):
            ax = axes[r, c]
            im = ax.imshow(frame, origin="lower", extent=_extent(realisation), cmap="viridis",
                           vmin=0.0, vmax=vmax, aspect="equal")
            if np.nanmax(frame) >= scenario.sonde.threshold:
                ax.contour(realisation.x, realisation.y, frame,
                           levels=[scenario.sonde.threshold], colors="w", linewidths=0.6)
            ax.plot(*scenario.source.position, marker="*", color="r", ms=8, ls="none")
            ax.set_title(f"{label}, age {age:.0f} s", fontsize=9)
            ax.tick_params(labelsize=7)
    fig.colorbar(im, ax=axes, shrink=0.8, label="concentration (kg/m³), capped")
    out = _save(fig, path)
    plt.close(fig)
    return out


# ----------------------------------------------------------------------------- trials
def trial_outcome(result: dict[str, Any], scenario: Scenario) -> str:
    """"success, localised", "success, false convergence" or "failure" (the SCI did not close
    within max_time). A log from before ``localised`` was recorded is scored from its error."""
    if not result.get("success"):
        return "failure"
    localised = result.get("localised")
    if localised is None:
        localised = float(result.get("error_m", math.inf)) <= scenario.scoring.localised_radius
    return "success, localised" if localised else "success, false convergence"


def trial_title(log: TrialLog, scenario: Scenario, frame_age_s: float) -> str:
    r = log.result
    outcome = trial_outcome(r, scenario)
    runtime = float(r.get("runtime_s", math.nan))
    time_text = (f"SCI closed at {runtime:.0f} s" if r.get("success")
                 else f"not closed within {scenario.tracker.max_time:g} s")
    return (
        f"{r.get('variant', '?')} · {method_label(str(r.get('method', '?')))} · seed "
        f"{r.get('seed', '?')}: {outcome}; error {float(r.get('error_m', math.nan)):.1f} m, "
        f"{time_text}\n"
        f"plume frame at age {frame_age_s:.0f} s (the end of tracking; tracking started at "
        f"plume age {log.plume_t0_s:.0f} s)"
    )


def read_belief_snapshots(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(snapshots (n, ny, nx), their times since tracking start, grid_x, grid_y) of a trial
    log; empty arrays for a log without them."""
    with h5py.File(path, "r") as h5:
        if "belief_snapshots" not in h5:
            return np.zeros((0, 0, 0)), np.zeros(0), np.zeros(0), np.zeros(0)
        return (h5["belief_snapshots"][...], h5["belief_snapshot_t"][...],
                h5["grid_x"][...], h5["grid_y"][...])


def _unique_waypoints(ts: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    wx, wy = ts["waypoint_x"], ts["waypoint_y"]
    ok = np.isfinite(wx) & np.isfinite(wy)
    wx, wy = wx[ok], wy[ok]
    if wx.size == 0:
        return wx, wy
    keep = np.ones(wx.size, dtype=bool)
    keep[1:] = (np.diff(wx) != 0) | (np.diff(wy) != 0)
    return wx[keep], wy[keep]


def _index_at(t: np.ndarray, t_s: float) -> int:
    return int(min(max(np.searchsorted(t, t_s, side="right") - 1, 0), len(t) - 1))


def trial_figure(log_path: Path, plume: PlumeField, scenario: Scenario):
    """The trajectory figure of ``plot_trial`` (not saved): the track over the plume frame at
    the end of tracking, hits and misses, waypoints, source, start, estimate and its final SCI,
    a flow arrow, the legend right of the map; below it one panel per belief snapshot."""
    from matplotlib.colors import LogNorm
    from matplotlib.patches import Rectangle

    plt = _pyplot()
    log = read_trial_log(log_path)
    ts, plume_t0 = log.timeseries, log.plume_t0_s
    t = ts["t"]
    src = scenario.source.position
    thr = scenario.sonde.threshold
    beliefs, belief_t, gx, gy = read_belief_snapshots(log_path)
    n_snap = len(beliefs)

    ex = _extent(plume)
    aspect = (ex[3] - ex[2]) / (ex[1] - ex[0])
    width = max(10.0, 2.3 * n_snap)
    top_h = (width - 2.5) * aspect + 2.2  # the map as wide as the panel row, legend below
    bottom_h = (width / max(n_snap, 1) - 0.3) * aspect + 1.2
    fig = plt.figure(figsize=(width, top_h + (bottom_h if n_snap else 0.0)),
                     layout="constrained")
    top, bottom = (fig.subfigures(2, 1, height_ratios=[top_h, bottom_h]) if n_snap
                   else (fig, None))
    ax = top.subplots()
    age = plume_t0 + (float(t[-1]) if len(t) else 0.0)
    frame = plume.frame(age)
    norm = _concentration_norm([frame], thr)
    im = _show_concentration(ax, plume, frame, norm)
    if scenario.workspace.land is not None:
        draw_land(ax, scenario)
    _threshold_contour(ax, plume, frame, thr)
    ax.plot(ts["x"], ts["y"], color="w", lw=0.8, alpha=0.8, label="USV track (probes)")
    steered = ts["behaviour"] != "track"  # exploring or re-acquiring (docs/exploration.md)
    if steered.any():
        ax.plot(ts["x"][steered], ts["y"][steered], ".", color="c", ms=2,
                label="exploring / re-acquiring")
    hits = ts["hit"] > 0.5
    ax.plot(ts["x"][~hits], ts["y"][~hits], "x", color="0.75", ms=3, mew=0.8,
            label=f"miss ({int((~hits).sum())})")
    ax.plot(ts["x"][hits], ts["y"][hits], "o", color="orange", mec="none", ms=3,
            label=f"hit ({int(hits.sum())})")
    wx, wy = _unique_waypoints(ts)
    ax.plot(wx, wy, "+", color="yellow", ms=6, mew=1.0, label=f"waypoints ({wx.size})")
    ax.plot(*src, marker="*", color="r", mec="k", ms=13, ls="none", label="source")
    if len(t):
        ax.plot(ts["x"][0], ts["y"][0], marker="o", mfc="c", mec="k", ms=7, ls="none",
                label="tracking start")
        ax.plot(ts["estimate_x"][-1], ts["estimate_y"][-1], marker="x", color="m", ms=10,
                mew=2, ls="none", label="final estimate")
        lo_x, hi_x, lo_y, hi_y = (float(ts[k][-1]) for k in
                                  ("sci_x_lo", "sci_x_hi", "sci_y_lo", "sci_y_hi"))
        if all(map(math.isfinite, (lo_x, hi_x, lo_y, hi_y))):
            ax.add_patch(Rectangle((lo_x, lo_y), hi_x - lo_x, hi_y - lo_y, fill=False,
                                   ec="m", ls=":", lw=1.0,
                                   label=f"final {scenario.tracker.sci_mass:.0%}-SCI"))
    iy, ix = np.nonzero(frame >= thr)
    flow_arrow(ax, scenario_flow_arrow_velocity(scenario), _extent(plume),
               avoid=(np.concatenate([ts["x"], wx, plume.x[ix]]),
                      np.concatenate([ts["y"], wy, plume.y[iy]])))
    ax.set_xlim(_extent(plume)[:2])
    ax.set_ylim(_extent(plume)[2:])
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    handles, _ = ax.get_legend_handles_labels()
    _outside_legend(ax, [*handles, _threshold_handle(thr)], below=True, facecolor="0.35",
                    labelcolor="w", framealpha=1.0)
    top.colorbar(im, ax=ax, shrink=0.8, extend="min", label="concentration (kg/m³), log")
    top.suptitle(trial_title(log, scenario, age), fontsize=10)

    if bottom is not None:
        axes = np.atleast_1d(bottom.subplots(1, n_snap, sharey=True))
        cell = float(gx[1] - gx[0]) if len(gx) > 1 else scenario.workspace.cell
        ext = [gx[0] - cell / 2, gx[-1] + cell / 2, gy[0] - cell / 2, gy[-1] + cell / 2]
        bim = None
        for k, (bx, b, ts_k) in enumerate(zip(axes, beliefs, belief_t, strict=True)):
            peak = float(np.max(b)) if b.size else 0.0
            rel = np.clip(b / peak, BELIEF_FLOOR, 1.0) if peak > 0 else np.full(b.shape,
                                                                                 BELIEF_FLOOR)
            bim = bx.imshow(rel, origin="lower", extent=ext, cmap="magma", aspect="equal",
                            norm=LogNorm(BELIEF_FLOOR, 1.0), interpolation="nearest")
            i = _index_at(t, float(ts_k))
            if len(t):
                bx.plot(ts["x"][: i + 1], ts["y"][: i + 1], color="c", lw=0.6)
                bx.plot(ts["estimate_x"][i], ts["estimate_y"][i], "x", color="lime", ms=6,
                        mew=1.5)
            bx.plot(*src, marker="*", color="r", mec="w", mew=0.4, ms=8, ls="none")
            end = k == n_snap - 1
            bx.set_title(f"t = {float(ts_k):.0f} s{' (end)' if end else ''}", fontsize=8)
            bx.tick_params(labelsize=6)
        bottom.colorbar(bim, ax=list(axes), shrink=0.9, label="belief / peak (log)")
        bottom.suptitle("Belief over the source position at the logged snapshots (s since "
                        "tracking start): cyan track so far, green x the estimate, red star "
                        "the source", fontsize=8)
    return fig


def sci_figure(log_path: Path, scenario: Scenario):
    """Estimate x, y over time with the SCI band, and the SCI widths against τ (not saved)."""
    plt = _pyplot()
    log = read_trial_log(log_path)
    ts = log.timeseries
    t = ts["t"]
    src = scenario.source.position
    tau = scenario.tracker.sci_threshold
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True, constrained_layout=True)
    for ax, axis, true in zip(axes, "xy", src, strict=False):
        ax.fill_between(t, ts[f"sci_{axis}_lo"], ts[f"sci_{axis}_hi"], alpha=0.3,
                        label=f"{scenario.tracker.sci_mass:.0%}-SCI")
        ax.plot(t, ts[f"estimate_{axis}"], label="estimate")
        ax.axhline(true, color="r", ls="--", lw=1, label="true source")
        ax.set_ylabel(f"{axis} (m)")
        _outside_legend(ax)
    ax = axes[2]
    floor = scenario.workspace.cell / 2  # a one-bin interval has width 0: draw it at half a cell
    for axis in "xy":
        ax.plot(t, np.maximum(ts[f"sci_width_{axis}"], floor), label=f"SCI width {axis}")
    ax.axhline(tau, color="k", ls=":", lw=1, label=f"τ = {tau:g} m")
    ax.set_yscale("log")
    ax.set_ylabel("SCI width (m)")
    _outside_legend(ax)
    axes[-1].set_xlabel("time since tracking start (s)")
    title = trial_title(log, scenario, log.plume_t0_s + (float(t[-1]) if len(t) else 0.0))
    fig.suptitle(title.splitlines()[0], fontsize=10)
    return fig


def plot_trial(log_path: Path, plume: PlumeField, scenario: Scenario) -> list[Path]:
    """``<log>_trajectory.png`` (``trial_figure``) and ``<log>_sci.png`` (``sci_figure``)."""
    plt = _pyplot()
    stem = Path(log_path).with_suffix("")
    outputs = []
    for fig, suffix in ((trial_figure(log_path, plume, scenario), "trajectory"),
                        (sci_figure(log_path, scenario), "sci")):
        outputs.append(_save(fig, Path(f"{stem}_{suffix}.png")))
        plt.close(fig)
    return outputs


# ----------------------------------------------------------------------------- sites
#: Arrows across the workspace's longer side in a site drawing.
SITE_ARROWS = 24


def scenario_flow_arrow_velocity(scenario: Scenario) -> tuple[float, float]:
    """The one vector the plume and trial figures' arrow shows: the constant current, or on a
    site the current at the source when the boat is launched."""
    if scenario.flow.velocity is not None and scenario.flow.kind == "uniform":
        return tuple(scenario.flow.velocity)
    from sourcetrack.site import load_site

    u, v = load_site(scenario).flow.velocity_m_s(scenario.vehicle.launch_plume_age,
                                                 *scenario.source.position)
    return float(u), float(v)


def draw_land(ax, scenario: Scenario) -> bool:
    """Land in grey at a quarter of the tracker cell; False when the site has none."""
    from sourcetrack.site import load_site, point_grid

    site = load_site(scenario)
    if site.land.empty:
        return False
    g = point_grid(scenario)
    mask = np.asarray(site.land.mask(g), dtype=float)
    ax.imshow(np.ma.masked_equal(mask, 0.0), origin="lower", cmap="Greys", vmin=0.0, vmax=1.6,
              extent=[g.x0, g.x0 + g.nx * g.cell_m, g.y0, g.y0 + g.ny * g.cell_m],
              interpolation="nearest", aspect="equal", zorder=1)
    return True


def draw_currents(ax, scenario: Scenario, t_s: float):
    """The current at plume time ``t_s`` as arrows on a regular lattice over the water (their
    length is the speed, one scale for the figure); returns the quiver."""
    from sourcetrack.site import load_site

    site = load_site(scenario)
    hx, hy = scenario.workspace.half
    step = 2 * max(hx, hy) / SITE_ARROWS
    xs = np.arange(-hx + step / 2, hx, step)
    ys = np.arange(-hy + step / 2, hy, step)
    xx, yy = np.meshgrid(xs, ys)
    u, v = (np.broadcast_to(np.asarray(a, float), xx.shape).copy()
            for a in site.flow.velocity_m_s(t_s, xx, yy))
    water = ~np.asarray(site.land.contains(xx, yy), dtype=bool)
    speed = np.hypot(u, v)[water]
    typical = float(np.median(speed)) if speed.size else 0.0
    # the median current is 0.8 of the lattice step long (the fastest may overlap)
    return ax.quiver(xx[water], yy[water], u[water], v[water], speed, cmap="viridis",
                     angles="xy", scale_units="xy", scale=max(typical, 1e-9) / (0.8 * step),
                     width=0.0025, zorder=2)


def plot_site(scenario: Scenario, out_png: Path) -> Path:
    """The site before anything is simulated: land, the current as arrows (at the launch age,
    and at the end of the longest search when the current changes in time), the source, the
    starts and the tracker grid's extent."""
    from sourcetrack.site import load_site

    plt = _pyplot()
    site = load_site(scenario)
    t0 = scenario.vehicle.launch_plume_age
    times = [t0] if site.flow.steady else [t0, t0 + scenario.tracker.max_time]
    hx, hy = scenario.workspace.half
    fig, axes = plt.subplots(1, len(times), figsize=(6.4 * len(times), 6.4 * hy / hx + 1.2),
                             squeeze=False)
    for ax, t in zip(axes[0], times, strict=True):
        has_land = draw_land(ax, scenario)
        q = draw_currents(ax, scenario, t)
        ax.plot(*scenario.source.position, marker="*", color="r", mec="k", ms=13, ls="none",
                label="source", zorder=4)
        for k, (sx, sy) in enumerate(scenario.starts, start=1):
            ax.plot(sx, sy, marker="o", mfc="c", mec="k", ms=8, ls="none", zorder=4,
                    label="starts" if k == 1 else "_nolegend_")
            ax.annotate(str(k), (sx, sy), xytext=(5, 4), textcoords="offset points",
                        color="k", fontsize=8, zorder=5)
        ax.set_xlim(-hx, hx)
        ax.set_ylim(-hy, hy)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        kind = scenario.flow.kind
        ax.set_title(f"{scenario.name}: current ({kind}) at plume age {t:.0f} s"
                     + (", land grey" if has_land else ""), fontsize=10)
        fig.colorbar(q, ax=ax, shrink=0.8, label="current speed (m/s)")
        ax.legend(loc="upper left", fontsize=8, framealpha=0.8)
    fig.tight_layout()
    out = _save(fig, Path(out_png))
    plt.close(fig)
    return out
