"""Routes around land: the search session plans, the boat follows (docs/harbour.md).

The land chart is public information (a real boat carries a nautical chart), so the decision
side plans: a goal whose straight line from the boat crosses land, or the one-cell safety margin
around it, is reached by an 8-connected A* path on the tracker grid, shortened to the corners a
boat must turn at (line of sight), and commanded one leg at a time. The simulator enforces the
physics whatever the session sends: a boat never moves into land (``sim/vehicle.py``).

The margin is soft: a margin cell costs ``MARGIN_COST`` times a water cell, so a path avoids it
unless the start, the goal or a channel narrower than three cells leaves no other way. Land
cells are never entered, and a diagonal step never cuts a land corner.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from sourcetrack.grid import Grid
from sourcetrack.trackers.land import nearest_water_cell

XY = tuple[float, float]
Cell = tuple[int, int]  # (iy, ix)

MARGIN_COST = 10.0  # × the length of a step through a margin cell
_SQRT2 = math.sqrt(2.0)
_STEPS = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))


def safety_margin(land: np.ndarray, cells: int = 1) -> np.ndarray:
    """Water cells within ``cells`` (8-connected, Chebyshev) of land; outside the grid is water."""
    land = np.asarray(land, dtype=bool)
    grown = land.copy()
    for _ in range(int(cells)):
        g = grown.copy()
        g[1:, :] |= grown[:-1, :]
        g[:-1, :] |= grown[1:, :]
        g[:, 1:] |= grown[:, :-1]
        g[:, :-1] |= grown[:, 1:]
        g[1:, 1:] |= grown[:-1, :-1]
        g[1:, :-1] |= grown[:-1, 1:]
        g[:-1, 1:] |= grown[1:, :-1]
        g[:-1, :-1] |= grown[1:, 1:]
        grown = g
    return grown & ~land


def cells_crossed(grid: Grid, a: XY, b: XY) -> list[Cell]:
    """Every cell the segment a→b passes through (a supercover: a segment through a corner
    counts the cells on both sides of it); ends outside the grid are clamped."""
    c = grid.cell_m
    ax, ay = (a[0] - grid.x0) / c, (a[1] - grid.y0) / c
    bx, by = (b[0] - grid.x0) / c, (b[1] - grid.y0) / c
    iy, ix = grid.cell_of(*a)
    gy, gx = grid.cell_of(*b)
    out = [(iy, ix)]
    dx, dy = bx - ax, by - ay
    sx = 1 if dx > 0 else -1
    sy = 1 if dy > 0 else -1
    # parameter t in [0, 1] at which the segment crosses the next vertical / horizontal line
    t_dx = abs(1.0 / dx) if dx != 0 else math.inf
    t_dy = abs(1.0 / dy) if dy != 0 else math.inf
    nx_line = ix + (1 if sx > 0 else 0)
    ny_line = iy + (1 if sy > 0 else 0)
    t_x = (nx_line - ax) / dx if dx != 0 else math.inf
    t_y = (ny_line - ay) / dy if dy != 0 else math.inf
    ny, nx = grid.shape
    guard = 4 * (abs(gx - ix) + abs(gy - iy)) + 4
    while (iy, ix) != (gy, gx) and guard > 0:
        guard -= 1
        if abs(t_x - t_y) <= 1e-12:  # through a corner: both side cells, then the diagonal
            for cell in ((iy, ix + sx), (iy + sy, ix)):
                if 0 <= cell[0] < ny and 0 <= cell[1] < nx:
                    out.append(cell)
            ix += sx
            iy += sy
            t_x += t_dx
            t_y += t_dy
        elif t_x < t_y:
            ix += sx
            t_x += t_dx
        else:
            iy += sy
            t_y += t_dy
        if not (0 <= iy < ny and 0 <= ix < nx):
            break
        out.append((iy, ix))
    return out


def astar(land: np.ndarray, margin: np.ndarray, start: Cell, goal: Cell) -> list[Cell] | None:
    """Cheapest 8-connected cell path start→goal (both included) over water; None if none.

    A step costs its length in cells (1 or √2), × ``MARGIN_COST`` into a margin cell; land is
    never entered and a diagonal step needs both cells beside it to be water. The octile
    distance is the heuristic (admissible: no step is cheaper than its length). Ties pop in
    insertion order, so the path is deterministic."""
    ny, nx = land.shape
    if land[start] or land[goal]:
        return None
    g_cost = {start: 0.0}
    parent: dict[Cell, Cell] = {}
    gy, gx = goal

    def h(cell: Cell) -> float:
        dy, dx = abs(cell[0] - gy), abs(cell[1] - gx)
        return (dx + dy) + (_SQRT2 - 2.0) * min(dx, dy)

    heap = [(h(start), 0, start)]
    counter = 1
    closed: set[Cell] = set()
    while heap:
        _, _, cell = heapq.heappop(heap)
        if cell in closed:
            continue
        if cell == goal:
            path = [cell]
            while cell in parent:
                cell = parent[cell]
                path.append(cell)
            return path[::-1]
        closed.add(cell)
        cy, cx = cell
        base = g_cost[cell]
        for dy, dx in _STEPS:
            y, x = cy + dy, cx + dx
            if not (0 <= y < ny and 0 <= x < nx) or land[y, x]:
                continue
            if dy and dx and (land[cy, x] or land[y, cx]):
                continue  # no cutting a land corner
            step = _SQRT2 if dy and dx else 1.0
            if margin[y, x]:
                step *= MARGIN_COST
            cost = base + step
            if cost < g_cost.get((y, x), math.inf):
                g_cost[(y, x)] = cost
                parent[(y, x)] = cell
                heapq.heappush(heap, (cost + h((y, x)), counter, (y, x)))
                counter += 1
    return None


class Navigator:
    """Turns a goal into the legs the autopilot is given, on the tracker grid's land mask."""

    def __init__(self, grid: Grid, land: np.ndarray, margin_cells: int = 1) -> None:
        land = np.asarray(land, dtype=bool)
        if land.shape != grid.shape:
            raise ValueError(f"land mask shape {land.shape} is not the grid's {grid.shape}")
        self.grid = grid
        self.land = land
        self.margin = safety_margin(land, margin_cells)

    def on_land(self, xy: XY) -> bool:
        return bool(self.land[self.grid.cell_of(*xy)])

    def clear(self, a: XY, b: XY, allowed: set[Cell] | None = None) -> bool:
        """Whether a→b crosses no land and no margin cell (other than ``allowed`` ones)."""
        for cell in cells_crossed(self.grid, a, b):
            if self.land[cell] or (self.margin[cell] and not (allowed and cell in allowed)):
                return False
        return True

    def route(self, from_xy: XY, goal_xy: XY) -> list[XY] | None:
        """Legs from the boat to the goal (the goal last); None when no water path exists.

        The straight line when it is clear (so open water routes exactly as before); else the
        A* path's corners: from each corner, the farthest later path cell in line of sight
        (crossing no land, and no margin cell the path itself does not use)."""
        goal_xy = (float(goal_xy[0]), float(goal_xy[1]))
        start_cell = self.grid.cell_of(*from_xy)
        goal_cell = self.grid.cell_of(*goal_xy)
        ends = {start_cell, goal_cell}
        if self.clear(from_xy, goal_xy, ends):
            return [goal_xy]
        if self.land[start_cell]:  # the boat is on a land cell's edge: plan from water nearby
            start_cell = nearest_water_cell(self.land, *start_cell)
        path = astar(self.land, self.margin, start_cell, goal_cell)
        if path is None:
            return None
        allowed = set(path)
        points = [self.grid.centre(*c) for c in path]
        points[-1] = goal_xy
        legs: list[XY] = []
        here = (float(from_xy[0]), float(from_xy[1]))
        k = 0
        while k < len(points) - 1:
            j = len(points) - 1
            while j > k + 1 and not self.clear(here, points[j], allowed):
                j -= 1
            legs.append(points[j])
            here, k = points[j], j
        return legs or [goal_xy]


def path_length_m(start_xy: XY, legs: list[XY]) -> float:
    """Length of the polyline start → legs."""
    total, here = 0.0, start_xy
    for p in legs:
        total += math.hypot(p[0] - here[0], p[1] - here[1])
        here = p
    return total
