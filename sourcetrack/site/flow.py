"""The current of a site as a field: velocity at any (t, x, y), and face velocities on a grid.

Every field answers two questions:

- ``velocity_m_s(t_s, x_m, y_m)``: (u, v) in m/s at plume time ``t_s`` (s since the source
  started) and points in local metres, vectorised (numpy broadcasting) — the boat's drift,
  the puffs, the pictures;
- ``face_velocities_m_s(grid, t_s)``: the normal velocity on every cell face of a regular grid
  (x faces ``[ny, nx + 1]``, y faces ``[ny + 1, nx]``, the layout of ``land.open_faces``), zero
  on faces closed by land — what the finite-volume plume solver moves the tracer with.

Kinds (``flow`` in the scenario): ``UniformFlow`` (``velocity``: constant everywhere),
``TidalFlow`` (``tidal``: uniform, varying in time), ``PotentialFlow`` (``around_land:
potential``: a uniform far field deflected around the land, ``sourcetrack.site.potential``) and
``FileFlow`` (``file``: gridded data, ``sourcetrack.site.currents``). Over land the velocity of
``velocity_m_s`` is 0 for the potential and file kinds and the far field for the uniform ones;
no caller should rely on it (nothing moves on land).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from sourcetrack.grid import Grid
from sourcetrack.site.land import Land, open_faces

if TYPE_CHECKING:
    from sourcetrack.site.currents import GriddedCurrents

Pair = tuple[np.ndarray, np.ndarray]


class FlowField(ABC):
    """A current over the workspace (see the module docstring)."""

    #: does not vary in time
    steady: bool = True
    #: the same velocity at every point (land faces aside)
    uniform: bool = True

    def __init__(self, land: Land) -> None:
        self.land = land
        self._open: dict[Grid, tuple[np.ndarray, np.ndarray]] = {}

    @abstractmethod
    def velocity_m_s(self, t_s: float, x_m: Any, y_m: Any) -> Pair:
        """(u, v) in m/s at plume time ``t_s`` and the points (x_m, y_m) (broadcast)."""

    @abstractmethod
    def max_speed_m_s(self, duration_s: float) -> float:
        """A bound of the speed over the workspace and plume times 0 .. duration_s."""

    def face_velocities_m_s(self, grid: Grid, t_s: float) -> Pair:
        """Normal velocity (m/s) on the x faces ``[ny, nx+1]`` and y faces ``[ny+1, nx]`` of
        ``grid`` at plume time ``t_s``; 0 on faces closed by land. Fresh arrays."""
        fx, fy = self._faces(grid, t_s)
        ox, oy = self.open_faces(grid)
        return np.where(ox, fx, 0.0), np.where(oy, fy, 0.0)

    def open_faces(self, grid: Grid) -> tuple[np.ndarray, np.ndarray]:
        """``land.open_faces`` of this site's land on ``grid`` (cached)."""
        faces = self._open.get(grid)
        if faces is None:
            faces = self._open[grid] = open_faces(self.land.mask(grid))
        return faces

    def _faces(self, grid: Grid, t_s: float) -> Pair:
        """Face velocities before land closes any (default: the field at the face centres)."""
        xf, yf = _face_points(grid)
        ux, _ = self.velocity_m_s(t_s, xf[0], yf[0])
        _, uy = self.velocity_m_s(t_s, xf[1], yf[1])
        return np.asarray(ux, dtype=float), np.asarray(uy, dtype=float)

    def uniform_velocity_m_s(self, t_s: float) -> tuple[float, float]:
        """The one velocity of a uniform field at ``t_s`` (a non-uniform field: TypeError)."""
        raise TypeError(f"{type(self).__name__} is not uniform in space")


def _face_points(grid: Grid) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """Centres of the x faces and of the y faces of ``grid``: ((x, x'), (y, y'))."""
    xe = grid.x0 + np.arange(grid.nx + 1) * grid.cell_m
    ye = grid.y0 + np.arange(grid.ny + 1) * grid.cell_m
    xfx, yfx = np.meshgrid(xe, grid.y)  # [ny, nx+1]
    xfy, yfy = np.meshgrid(grid.x, ye)  # [ny+1, nx]
    return (xfx, xfy), (yfx, yfy)


class UniformFlow(FlowField):
    """``flow.velocity``: the paper's current, one velocity everywhere and always."""

    def __init__(self, velocity_m_s: tuple[float, float], land: Land | None = None) -> None:
        super().__init__(land or Land())
        self.velocity = (float(velocity_m_s[0]), float(velocity_m_s[1]))

    def velocity_m_s(self, t_s: float, x_m: Any, y_m: Any) -> Pair:
        shape = np.broadcast(np.asarray(x_m), np.asarray(y_m)).shape
        return np.full(shape, self.velocity[0]), np.full(shape, self.velocity[1])

    def uniform_velocity_m_s(self, t_s: float) -> tuple[float, float]:
        return self.velocity

    def max_speed_m_s(self, duration_s: float) -> float:
        return float(np.hypot(*self.velocity))

    def _faces(self, grid: Grid, t_s: float) -> Pair:
        return (np.full((grid.ny, grid.nx + 1), self.velocity[0]),
                np.full((grid.ny + 1, grid.nx), self.velocity[1]))


class TidalFlow(FlowField):
    """``flow.tidal``: uniform in space, a tidal ellipse plus residual in time."""

    steady = False

    def __init__(self, velocity_at: Callable[[float], tuple[float, float]], max_speed: float,
                 land: Land | None = None) -> None:
        super().__init__(land or Land())
        self._at = velocity_at
        self._max = float(max_speed)

    def velocity_m_s(self, t_s: float, x_m: Any, y_m: Any) -> Pair:
        u, v = self._at(float(t_s))
        shape = np.broadcast(np.asarray(x_m), np.asarray(y_m)).shape
        return np.full(shape, u), np.full(shape, v)

    def uniform_velocity_m_s(self, t_s: float) -> tuple[float, float]:
        return self._at(float(t_s))

    def max_speed_m_s(self, duration_s: float) -> float:
        return self._max

    def _faces(self, grid: Grid, t_s: float) -> Pair:
        u, v = self._at(float(t_s))
        return np.full((grid.ny, grid.nx + 1), u), np.full((grid.ny + 1, grid.nx), v)


class PotentialFlow(FlowField):
    """``around_land: potential``: the far field U(t) deflected around the land.

    The potential problem is linear, so the field is U_x(t)·F_x + U_y(t)·F_y, with F_x, F_y the
    solutions for unit far fields along x and y, solved once per grid
    (``sourcetrack.site.potential``). Point queries interpolate the solution on ``point_grid``
    (cell-centre velocities, bilinear)."""

    uniform = False

    def __init__(self, far_field: Callable[[float], tuple[float, float]], max_far_speed: float,
                 land: Land, point_grid: Grid, steady: bool) -> None:
        super().__init__(land)
        self._far = far_field
        self._max_far = float(max_far_speed)
        self.point_grid = point_grid
        self.steady = steady
        self._unit: dict[Grid, Any] = {}
        self._max_gain: float | None = None

    def unit_solution(self, grid: Grid):
        """The unit-far-field solutions on ``grid`` (``potential.UnitFlows``, cached)."""
        sol = self._unit.get(grid)
        if sol is None:
            from sourcetrack.site.potential import solve_unit_flows

            sol = self._unit[grid] = solve_unit_flows(grid, self.land.mask(grid))
        return sol

    def _faces(self, grid: Grid, t_s: float) -> Pair:
        sol = self.unit_solution(grid)
        u, v = self._far(float(t_s))
        return u * sol.fx_x + v * sol.fx_y, u * sol.fy_x + v * sol.fy_y

    def velocity_m_s(self, t_s: float, x_m: Any, y_m: Any) -> Pair:
        sol = self.unit_solution(self.point_grid)
        u, v = self._far(float(t_s))
        ax, ay = sol.interpolate(np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float))
        # ax = (F_x·x̂ at the points, F_y·x̂), ay likewise for ŷ
        return u * ax[0] + v * ax[1], u * ay[0] + v * ay[1]

    def max_speed_m_s(self, duration_s: float) -> float:
        if self._max_gain is None:
            self._max_gain = self.unit_solution(self.point_grid).max_gain
        return self._max_far * self._max_gain


class FileFlow(FlowField):
    """``flow.file``: a gridded current from a CF-netCDF file, bilinear in space (in the file's
    own coordinates) and linear in time; NaN nodes count as 0 velocity (``currents``)."""

    uniform = False

    def __init__(self, currents: GriddedCurrents, land: Land) -> None:
        super().__init__(land)
        self.currents = currents
        self.steady = currents.steady

    def velocity_m_s(self, t_s: float, x_m: Any, y_m: Any) -> Pair:
        return self.currents.velocity_m_s(float(t_s), np.asarray(x_m, float),
                                          np.asarray(y_m, float))

    def max_speed_m_s(self, duration_s: float) -> float:
        return self.currents.max_speed_m_s

    def _faces(self, grid: Grid, t_s: float) -> Pair:
        return self.currents.face_velocities_m_s(grid, float(t_s))
