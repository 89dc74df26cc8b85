"""Land in a tracker's world: no belief on land, no waypoint on land (docs/harbour.md).

The land chart is public (``TrackerContext.land``, True on land, the grid's shape), so every
method builds its prior over water only and keeps its candidates to water cells. These helpers
are the one way the built-in methods do it; without land (``None``) each returns exactly what
the method did before, bit for bit.
"""

from __future__ import annotations

import numpy as np

from sourcetrack.grid import Grid


def land_mask(land: np.ndarray | None, grid: Grid) -> np.ndarray | None:
    """The context's land mask checked against the grid (read-only), or None for open water."""
    if land is None:
        return None
    mask = np.asarray(land, dtype=bool)
    if mask.shape != grid.shape:
        raise ValueError(f"land mask shape {mask.shape} is not the grid's {grid.shape}")
    if mask.all():
        raise ValueError("the land mask covers the whole grid: no water to search")
    if not mask.any():
        return None
    mask = mask.copy()
    mask.flags.writeable = False
    return mask


def uniform_over_water(belief: np.ndarray, land: np.ndarray | None) -> None:
    """``belief`` ← the uniform prior over water cells, in place."""
    if land is None:
        belief.fill(1.0 / belief.size)
        return
    belief.fill(0.0)
    belief[~land] = 1.0 / float(np.count_nonzero(~land))


def water_candidates(cy: np.ndarray, cx: np.ndarray, land: np.ndarray | None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """The candidate cells (iy, ix) that are water, in their order."""
    if land is None:
        return cy, cx
    keep = ~land[cy, cx]
    return cy[keep], cx[keep]


def nearest_water_cell(land: np.ndarray, iy: int, ix: int) -> tuple[int, int]:
    """The water cell nearest (iy, ix) (itself if water); ties: the first row-major."""
    if not land[iy, ix]:
        return iy, ix
    water = np.argwhere(~land)
    d2 = (water[:, 0] - iy) ** 2 + (water[:, 1] - ix) ** 2
    wy, wx = water[int(np.argmin(d2))]
    return int(wy), int(wx)


def off_land(grid: Grid, land: np.ndarray | None, xy: tuple[float, float]
             ) -> tuple[float, float]:
    """``xy`` if it is on water, else the centre of the nearest water cell."""
    if land is None:
        return xy
    iy, ix = grid.cell_of(*xy)
    if not land[iy, ix]:
        return xy
    return grid.centre(*nearest_water_cell(land, iy, ix))
