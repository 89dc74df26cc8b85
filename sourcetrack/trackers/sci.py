"""Posterior summaries shared by every method: mean estimate and smallest credible intervals."""

from __future__ import annotations

import numpy as np

from sourcetrack.grid import Grid
from sourcetrack.trackers.base import SCI


def shortest_run(mass: np.ndarray, gamma: float) -> tuple[int, int]:
    """Shortest run ``[lo, hi]`` (inclusive bin indices) of consecutive bins with mass >= γ.

    Ties go to the run that starts first. O(n log n): for every start the smallest end comes
    from a binary search in the cumulative sum.
    """
    total = float(mass.sum())
    # Guard against round-off: a normalised belief must always admit the full range.
    need = min(gamma * total, total) * (1.0 - 1e-12)
    csum = np.concatenate(([0.0], np.cumsum(mass, dtype=np.float64)))
    # Run [i, j] has mass csum[j+1] - csum[i]; smallest j+1 with csum[j+1] >= csum[i] + need.
    ends = np.searchsorted(csum, csum[:-1] + need, side="left")
    valid = ends <= len(mass)
    lengths = np.where(valid, ends - np.arange(len(mass)), np.iinfo(np.int64).max)
    lo = int(np.argmin(lengths))
    hi = int(ends[lo]) - 1
    return lo, max(hi, lo)


def credible_intervals(belief: np.ndarray, grid: Grid, gamma: float) -> SCI:
    """γ-SCI of the x and y marginals; widths are distances between the end bin centres."""
    mx = belief.sum(axis=0)
    my = belief.sum(axis=1)
    xs, ys = grid.x, grid.y
    xl, xh = shortest_run(mx, gamma)
    yl, yh = shortest_run(my, gamma)
    return SCI(float(xs[xl]), float(xs[xh]), float(ys[yl]), float(ys[yh]))


def posterior_mean(belief: np.ndarray, grid: Grid) -> tuple[float, float]:
    total = float(belief.sum())
    return (
        float(belief.sum(axis=0) @ grid.x) / total,
        float(belief.sum(axis=1) @ grid.y) / total,
    )
