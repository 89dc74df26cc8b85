"""Potential flow around land: no flow through land, no divergence, the far field, and the
closed form of the flow past a circular cylinder (a round island)."""

from __future__ import annotations

import numpy as np
import pytest

from sourcetrack.grid import Grid
from sourcetrack.site.flow import PotentialFlow
from sourcetrack.site.geometry import rasterise
from sourcetrack.site.land import Land, open_faces
from sourcetrack.site.potential import solve_unit_flows

RADIUS_M = 20.0
HALF_M = 200.0  # the domain edge, 10 radii out


def _island(cell_m: float = 1.0) -> tuple[Grid, np.ndarray, Land]:
    grid = Grid.for_workspace((2 * HALF_M, 2 * HALF_M), cell_m)
    theta = np.linspace(0.0, 2 * np.pi, 721)
    ring = np.column_stack([RADIUS_M * np.cos(theta), RADIUS_M * np.sin(theta)])
    ring[-1] = ring[0]
    land = Land(polygons=([ring],))
    return grid, land.mask(grid), land


def _divergence(fx: np.ndarray, fy: np.ndarray, h: float) -> np.ndarray:
    return (fx[:, 1:] - fx[:, :-1] + fy[1:] - fy[:-1]) / h


def test_open_water_is_the_far_field_exactly():
    grid = Grid(40, 30, 2.0)
    sol = solve_unit_flows(grid, np.zeros(grid.shape, dtype=bool))
    np.testing.assert_allclose(sol.fx_x, 1.0, atol=1e-12)
    np.testing.assert_allclose(sol.fy_x, 0.0, atol=1e-12)
    np.testing.assert_allclose(sol.fx_y, 0.0, atol=1e-12)
    np.testing.assert_allclose(sol.fy_y, 1.0, atol=1e-12)


@pytest.fixture(scope="module")
def island():
    grid, mask, land = _island()
    return grid, mask, land, solve_unit_flows(grid, mask)


def test_no_normal_flow_through_land_faces(island):
    grid, mask, _, sol = island
    ox, oy = open_faces(mask)
    assert (~ox).sum() > 100  # the island closes faces
    for fx, fy in ((sol.fx_x, sol.fy_x), (sol.fx_y, sol.fy_y)):
        assert np.all(fx[~ox] == 0.0) and np.all(fy[~oy] == 0.0)
    # and the water beside the island does move, faster than the far field (about 2 U)
    assert np.abs(sol.fx_x[ox]).max() > 1.5 and np.abs(sol.fy_y[oy]).max() > 1.5


def test_divergence_free(island):
    grid, mask, _, sol = island
    for fx, fy in ((sol.fx_x, sol.fy_x), (sol.fx_y, sol.fy_y)):
        div = _divergence(fx, fy, grid.cell_m)[~mask]
        assert np.abs(div).max() * grid.cell_m < 1e-9  # relative to a unit far field


def test_far_field_is_the_given_current(island):
    grid, mask, land, sol = island
    flow = PotentialFlow(lambda t: (0.6, -0.8), 1.0, land, grid, steady=True)
    far = np.array([-190.0, 190.0, -190.0, 190.0]), np.array([-190.0, 190.0, 190.0, -190.0])
    u, v = flow.velocity_m_s(0.0, *far)
    # the cylinder's disturbance at 13 radii is (a/r)^2 = 0.6 % of the far field
    np.testing.assert_allclose(u, 0.6, atol=0.01)
    np.testing.assert_allclose(v, -0.8, atol=0.01)


def test_matches_the_flow_past_a_cylinder(island):
    """u = U (1 − a²(x² − y²)/r⁴), v = −2 U a² x y / r⁴ outside r = a; L2 error relative to the
    exact speed, over the water from 1.5 a out to half-way to the edge."""
    grid, mask, _, sol = island
    u_x, v_x, _, _ = sol.centre_velocities()
    yy, xx = np.meshgrid(grid.y, grid.x, indexing="ij")
    r2 = xx**2 + yy**2
    a2 = RADIUS_M**2
    u_exact = 1.0 - a2 * (xx**2 - yy**2) / r2**2
    v_exact = -2.0 * a2 * xx * yy / r2**2
    ring = (r2 >= (1.5 * RADIUS_M) ** 2) & (r2 <= (0.5 * HALF_M) ** 2)
    err = np.sqrt(np.sum((u_x - u_exact)[ring] ** 2 + (v_x - v_exact)[ring] ** 2)
                  / np.sum(u_exact[ring] ** 2 + v_exact[ring] ** 2))
    assert err < 0.05, err
    # the field is not just the far field: the island's disturbance is what is measured
    dist = np.sqrt(np.sum((1.0 - u_exact)[ring] ** 2 + v_exact[ring] ** 2)
                   / np.sum(u_exact[ring] ** 2 + v_exact[ring] ** 2))
    assert dist > 3 * err, (dist, err)


def test_a_closed_lagoon_is_still():
    grid = Grid(60, 60, 1.0)
    outer = np.array([[-20, -20], [20, -20], [20, 20], [-20, 20], [-20, -20]], float)
    inner = np.array([[-10, -10], [10, -10], [10, 10], [-10, 10], [-10, -10]], float)
    mask = rasterise([[outer, inner]], grid.x, grid.y)  # a ring of land around water
    sol = solve_unit_flows(grid, mask)
    yy, xx = np.meshgrid(grid.y, grid.x, indexing="ij")
    lagoon = (np.abs(xx) < 10) & (np.abs(yy) < 10)
    u_x, v_x, u_y, v_y = sol.centre_velocities()
    assert np.all(u_x[lagoon] == 0.0) and np.all(v_y[lagoon] == 0.0)
    assert np.abs(u_x[~mask & ~lagoon]).max() > 1.0
