"""Potential flow around land on a regular grid: a uniform far field deflected by the coast.

The velocity is u = ∇φ with ∇²φ = 0 in the water, no normal flow through land (∂φ/∂n = 0 on
every face between water and land) and the far field on the workspace's edge (φ = U·x at the
ghost centres beyond each open edge face: a Dirichlet condition, always solvable whatever part
of the edge the land covers, which the pure-Neumann u·n = U·n is not). Cell-centred finite
volumes: face velocity (φ_right − φ_left)/dx, so each water cell's equation is exactly "the
face fluxes sum to zero": the discrete divergence is zero to the linear solver's precision,
which is what keeps the plume solver's tracer from piling up or thinning out.

The problem is linear in the far field: solutions for unit far fields along x and y are solved
once per grid (one sparse factorisation, scipy's SuperLU, two right-hand sides) and combined
with U(t) (a tidal far field costs no more than a steady one). Water cut off from every edge
(a lagoon closed by land) has no defined flow: it is still (φ = 0 there).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sourcetrack.grid import Grid

#: Most water cells of one solve (a direct sparse solve: memory grows about as n log n).
MAX_POTENTIAL_CELLS = 2_000_000


@dataclass(frozen=True)
class UnitFlows:
    """Face velocities for unit far fields along x (``*_x``) and y (``*_y``) on ``grid``:
    x faces ``fx_* [ny, nx+1]``, y faces ``fy_* [ny+1, nx]``; zero on closed faces."""

    grid: Grid
    fx_x: np.ndarray
    fy_x: np.ndarray
    fx_y: np.ndarray
    fy_y: np.ndarray
    land: np.ndarray

    def centre_velocities(self) -> tuple[np.ndarray, ...]:
        """Cell-centre (u, v) for each unit far field (face means; 0 on land)."""
        water = ~self.land
        out = []
        for fx, fy in ((self.fx_x, self.fy_x), (self.fx_y, self.fy_y)):
            out.append(np.where(water, 0.5 * (fx[:, :-1] + fx[:, 1:]), 0.0))
            out.append(np.where(water, 0.5 * (fy[:-1] + fy[1:]), 0.0))
        return tuple(out)  # (u_x, v_x, u_y, v_y)

    def centre_lists(self) -> tuple[list[list[float]], ...]:
        """``centre_velocities`` as nested Python lists (cached): what a per-point scalar
        look-up indexes without numpy's per-call cost; built once per solution, not per
        trial."""
        cache = self.__dict__.get("_centre_lists")
        if cache is None:
            cache = tuple(a.tolist() for a in self.centre_velocities())
            object.__setattr__(self, "_centre_lists", cache)
        return cache

    @property
    def max_gain(self) -> float:
        """Largest speed for a unit far field in any direction (Cauchy–Schwarz bound)."""
        u_x, v_x, u_y, v_y = self.centre_velocities()
        faces = max(float(np.max(np.hypot(self.fx_x, self.fx_y))),
                    float(np.max(np.hypot(self.fy_x, self.fy_y))))
        cells = float(np.max(np.sqrt(u_x**2 + v_x**2 + u_y**2 + v_y**2)))
        return max(faces, cells, 1.0)

    def interpolate(self, x_m: np.ndarray, y_m: np.ndarray
                    ) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
        """Bilinear cell-centre velocities at points: ((u from x̂, u from ŷ), (v from x̂, v
        from ŷ)), clamped at the edges."""
        cache = self.__dict__.get("_centres")
        if cache is None:
            cache = self.centre_velocities()
            object.__setattr__(self, "_centres", cache)
        u_x, v_x, u_y, v_y = cache
        g = self.grid
        x, y = np.broadcast_arrays(np.asarray(x_m, float), np.asarray(y_m, float))
        gx = np.clip((x - g.x0) / g.cell_m - 0.5, 0.0, g.nx - 1.0)
        gy = np.clip((y - g.y0) / g.cell_m - 0.5, 0.0, g.ny - 1.0)
        ix = np.minimum(gx.astype(np.int64), g.nx - 2)
        iy = np.minimum(gy.astype(np.int64), g.ny - 2)
        wx, wy = gx - ix, gy - iy

        def bil(a):
            return ((1 - wy) * ((1 - wx) * a[iy, ix] + wx * a[iy, ix + 1])
                    + wy * ((1 - wx) * a[iy + 1, ix] + wx * a[iy + 1, ix + 1]))

        return (bil(u_x), bil(u_y)), (bil(v_x), bil(v_y))


def solve_unit_flows(grid: Grid, land_mask: np.ndarray) -> UnitFlows:
    """Potential flows on ``grid`` for unit far fields along x and along y (see module)."""
    import scipy.sparse as sp
    from scipy.ndimage import label
    from scipy.sparse.linalg import splu

    land = np.asarray(land_mask, dtype=bool)
    ny, nx = land.shape
    water = ~land
    # Water connected (through faces) to an open edge face: the rest is cut off and still.
    comps, _ = label(water)
    edge = np.unique(np.concatenate([comps[0], comps[-1], comps[:, 0], comps[:, -1]]))
    active = water & np.isin(comps, edge[edge > 0])
    n = int(active.sum())
    if n > MAX_POTENTIAL_CELLS:
        raise ValueError(f"the potential-flow solve needs {n:,} water cells (at most "
                         f"{MAX_POTENTIAL_CELLS:,}): use coarser plume cells")
    index = np.full((ny, nx), -1, dtype=np.int64)
    index[active] = np.arange(n)
    h = grid.cell_m
    xc = grid.x0 + (np.arange(nx) + 0.5) * h
    yc = grid.y0 + (np.arange(ny) + 0.5) * h
    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    diag = np.zeros(n)
    rhs = np.zeros((n, 2))  # columns: unit far field along x, along y

    # interior faces between two active cells: x pairs, then y pairs
    for a_idx, b_idx in ((index[:, :-1], index[:, 1:]), (index[:-1], index[1:])):
        both = (a_idx >= 0) & (b_idx >= 0)
        a, b = a_idx[both], b_idx[both]
        rows += [a, b]
        cols += [b, a]
        np.add.at(diag, a, 1.0)
        np.add.at(diag, b, 1.0)
    # open edge faces: ghost centre one cell beyond, φ_ghost = far-field potential there
    yy, xx = np.meshgrid(yc, xc, indexing="ij")
    for sel, gx, gy in (
        (index[:, 0], xx[:, 0] - h, yy[:, 0]),
        (index[:, -1], xx[:, -1] + h, yy[:, -1]),
        (index[0], xx[0], yy[0] - h),
        (index[-1], xx[-1], yy[-1] + h),
    ):
        ok = sel >= 0
        k = sel[ok]
        np.add.at(diag, k, 1.0)
        np.add.at(rhs[:, 0], k, gx[ok])
        np.add.at(rhs[:, 1], k, gy[ok])
    off = np.ones(sum(len(r) for r in rows))
    mat = sp.csc_matrix(
        (np.concatenate([diag, -off]),
         (np.concatenate([np.arange(n), *rows]), np.concatenate([np.arange(n), *cols]))),
        shape=(n, n))
    phis = splu(mat).solve(rhs) if n else np.zeros((0, 2))

    out = []
    for j, (ex, ey) in enumerate(((1.0, 0.0), (0.0, 1.0))):
        phi = np.zeros((ny, nx))
        phi[active] = phis[:, j]
        fx = np.zeros((ny, nx + 1))
        fy = np.zeros((ny + 1, nx))
        inner_x = active[:, :-1] & active[:, 1:]
        fx[:, 1:-1] = np.where(inner_x, (phi[:, 1:] - phi[:, :-1]) / h, 0.0)
        inner_y = active[:-1] & active[1:]
        fy[1:-1] = np.where(inner_y, (phi[1:] - phi[:-1]) / h, 0.0)
        ghost = ex * xx + ey * yy  # far-field potential, shifted by one cell at each edge
        fx[:, 0] = np.where(active[:, 0], (phi[:, 0] - (ghost[:, 0] - ex * h)) / h, 0.0)
        fx[:, -1] = np.where(active[:, -1], ((ghost[:, -1] + ex * h) - phi[:, -1]) / h, 0.0)
        fy[0] = np.where(active[0], (phi[0] - (ghost[0] - ey * h)) / h, 0.0)
        fy[-1] = np.where(active[-1], ((ghost[-1] + ey * h) - phi[-1]) / h, 0.0)
        out += [fx, fy]
    return UnitFlows(grid=grid, fx_x=out[0], fy_x=out[1], fx_y=out[2], fy_y=out[3], land=land)
