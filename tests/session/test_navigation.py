"""The route planner: paths around land against closed-form bounds, and an independent check
(dense points along every leg) that no leg touches land."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sourcetrack.grid import Grid
from sourcetrack.session.navigation import (
    Navigator,
    astar,
    cells_crossed,
    path_length_m,
    safety_margin,
)


def _touches_land(grid: Grid, land: np.ndarray, a, b, step_m: float = 0.01) -> bool:
    """Dense sampling of a→b (the slow, obviously-correct reference)."""
    n = max(2, int(math.hypot(b[0] - a[0], b[1] - a[1]) / step_m) + 1)
    for f in np.linspace(0.0, 1.0, n):
        x, y = a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])
        if land[grid.cell_of(x, y)]:
            return True
    return False


def _wall():
    """40 × 30 cells of 1 m; a wall one cell thick at ix = 20 from the south edge up to
    iy = 21 (its top edge at y = 7 m): open water above it."""
    grid = Grid(40, 30, 1.0)
    land = np.zeros(grid.shape, dtype=bool)
    land[:22, 20] = True
    return grid, land


def test_the_path_around_a_wall_avoids_it_and_is_near_the_shortest():
    grid, land = _wall()
    start, goal = (-10.0, -5.0), (10.0, -5.0)
    legs = Navigator(grid, land).route(start, goal)
    assert legs is not None and legs[-1] == goal
    here = start
    for p in legs:
        assert not _touches_land(grid, land, here, p)
        here = p
    # closed form: the wall is x in [0, 1], top y = 7; every path passes over its top corners
    x_l, x_r, y_top = 0.0, 1.0, 7.0
    shortest = (math.hypot(x_l - start[0], y_top - start[1]) + (x_r - x_l)
                + math.hypot(goal[0] - x_r, y_top - goal[1]))
    # a feasible route one margin cell (plus the cell it rounds) off the wall, on the octile
    # metric of 8-connected steps, plus a cell at each end for the discretisation
    m = 2.0
    detour = (math.hypot(x_l - m - start[0], y_top + m - start[1]) + (x_r - x_l + 2 * m)
              + math.hypot(goal[0] - x_r - m, y_top + m - goal[1]))
    bound = detour * (1.0 / math.cos(math.pi / 8)) + 2 * grid.cell_m
    length = path_length_m(start, legs)
    assert shortest <= length <= bound


def test_a_clear_line_is_one_leg_to_the_exact_goal():
    grid, land = _wall()
    assert Navigator(grid, land).route((-10.0, 10.0), (10.0, 12.5)) == [(10.0, 12.5)]


def test_an_enclosed_goal_has_no_route():
    grid = Grid(20, 20, 1.0)
    land = np.zeros(grid.shape, dtype=bool)
    land[5:12, 5] = land[5:12, 11] = land[5, 5:12] = land[11, 5:12] = True
    assert Navigator(grid, land).route((-8.0, -8.0), (-1.5, -1.5)) is None


def test_no_step_cuts_a_land_corner():
    """Two land cells touching at a corner close the diagonal between them."""
    land = np.zeros((3, 3), dtype=bool)
    land[0, 1] = land[1, 0] = True
    assert astar(land, np.zeros_like(land), (0, 0), (1, 1)) is None  # (0, 0) is walled in
    land2 = np.zeros((3, 3), dtype=bool)
    land2[1, 0] = True
    path = astar(land2, np.zeros_like(land2), (0, 0), (2, 1))
    assert path is not None and (1, 0) not in path
    assert all(abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1 or not (land2[a[0], b[1]] or
               land2[b[0], a[1]]) for a, b in zip(path, path[1:], strict=False))


def _distance_to_land(grid: Grid, land: np.ndarray, x: float, y: float) -> float:
    """Euclidean distance from a point to the nearest land cell (its square)."""
    best = math.inf
    for iy, ix in np.argwhere(land):
        cx, cy = grid.centre(int(iy), int(ix))
        h = grid.cell_m / 2
        dx = max(abs(x - cx) - h, 0.0)
        dy = max(abs(y - cy) - h, 0.0)
        best = min(best, math.hypot(dx, dy))
    return best


def test_the_route_keeps_a_cell_from_land_when_water_allows():
    grid = Grid(30, 30, 1.0)
    land = np.zeros(grid.shape, dtype=bool)
    land[:20, 15] = True
    start, goal = (-5.0, -10.0), (5.0, -10.0)
    legs = Navigator(grid, land, margin_cells=1).route(start, goal)
    here = start
    for p in legs:
        for f in np.linspace(0.0, 1.0, 200):
            x, y = here[0] + f * (p[0] - here[0]), here[1] + f * (p[1] - here[1])
            assert _distance_to_land(grid, land, x, y) >= grid.cell_m - 1e-9
        here = p


def test_safety_margin_is_the_ring_of_eight_neighbours():
    land = np.zeros((5, 5), dtype=bool)
    land[2, 2] = True
    ring = safety_margin(land, 1)
    assert ring.sum() == 8 and not ring[2, 2] and ring[1:4, 1:4].sum() == 8


@pytest.mark.parametrize("a,b", [((0.5, 0.5), (4.5, 2.5)), ((0.5, 0.5), (3.5, 3.5)),
                                 ((4.2, 0.3), (0.1, 4.9)), ((2.5, 0.5), (2.5, 4.5))])
def test_cells_crossed_covers_every_cell_the_segment_visits(a, b):
    grid = Grid(5, 5, 1.0)
    shifted = [(p[0] + grid.x0, p[1] + grid.y0) for p in (a, b)]
    got = set(cells_crossed(grid, *shifted))
    for f in np.linspace(0, 1, 2001):
        x = shifted[0][0] + f * (shifted[1][0] - shifted[0][0])
        y = shifted[0][1] + f * (shifted[1][1] - shifted[0][1])
        assert grid.cell_of(x, y) in got
