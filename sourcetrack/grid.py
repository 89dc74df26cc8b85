"""Regular cell-centred grids over a workspace centred on the origin."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class Grid:
    """``nx`` × ``ny`` square cells of ``cell_m`` metres; arrays are indexed ``[iy, ix]``."""

    nx: int
    ny: int
    cell_m: float

    @classmethod
    def for_workspace(cls, size_m: tuple[float, float], cell_m: float) -> Grid:
        return cls(int(round(size_m[0] / cell_m)), int(round(size_m[1] / cell_m)), float(cell_m))

    @property
    def x0(self) -> float:
        """West edge (m)."""
        return -self.nx * self.cell_m / 2.0

    @property
    def y0(self) -> float:
        """South edge (m)."""
        return -self.ny * self.cell_m / 2.0

    @cached_property
    def x(self) -> np.ndarray:
        """Cell-centre x coordinates (m), west to east (read-only, computed once)."""
        return _frozen(self.x0 + (np.arange(self.nx) + 0.5) * self.cell_m)

    @cached_property
    def y(self) -> np.ndarray:
        """Cell-centre y coordinates (m), south to north (read-only, computed once)."""
        return _frozen(self.y0 + (np.arange(self.ny) + 0.5) * self.cell_m)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.ny, self.nx)

    def cell_of(self, x_m: float, y_m: float) -> tuple[int, int]:
        """(iy, ix) of the cell containing a point; points outside are clamped to the edge."""
        # math.floor == int(np.floor(.)) for every float (and raises alike on inf/NaN)
        ix = math.floor((x_m - self.x0) / self.cell_m)
        iy = math.floor((y_m - self.y0) / self.cell_m)
        ny, nx = self.ny, self.nx
        return (0 if iy < 0 else (ny - 1 if iy >= ny else iy),
                0 if ix < 0 else (nx - 1 if ix >= nx else ix))

    def centre(self, iy: int, ix: int) -> tuple[float, float]:
        return (self.x0 + (ix + 0.5) * self.cell_m, self.y0 + (iy + 0.5) * self.cell_m)


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a
