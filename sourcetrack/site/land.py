"""Land of a site: polygons (inline or GeoJSON) or a current file's NaN cells, on any grid.

A cell is land when its centre is (the same rule on every grid: the tracker's, the plume
solver's, a picture's). A face is closed when a land cell is on either side of it; the
domain's outer faces are open when the cell inside is water (the solver's in/outflow rules
apply there).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sourcetrack.grid import Grid
from sourcetrack.site.deps import need
from sourcetrack.site.geometry import MAX_LAND_VERTICES, Polygon, points_in_land, rasterise

if TYPE_CHECKING:
    from sourcetrack.site.currents import GriddedCurrents


class LandError(ValueError):
    """Bad land input; ``field`` names the scenario field."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(message)


@dataclass(frozen=True, eq=False)
class Land:
    """Where the water is not. Empty (open water) when there are neither polygons nor a
    current file's mask."""

    polygons: tuple[Polygon, ...] = ()
    currents: GriddedCurrents | None = None  # land where its nearest node is NaN
    _masks: dict[Grid, np.ndarray] = field(default_factory=dict, repr=False)

    @property
    def empty(self) -> bool:
        return not self.polygons and self.currents is None

    def contains(self, x_m: Any, y_m: Any) -> np.ndarray:
        """True where the point (x_m, y_m) is on land (arrays of the same shape, or scalars)."""
        x = np.asarray(x_m, dtype=float)
        y = np.asarray(y_m, dtype=float)
        if self.currents is not None:
            return self.currents.nan_at(x, y)
        if not self.polygons:
            return np.zeros(np.broadcast(x, y).shape, dtype=bool)
        x, y = np.broadcast_arrays(x, y)
        return points_in_land(self.polygons, x, y)

    def mask(self, grid: Grid) -> np.ndarray:
        """Land at the cell centres of ``grid``, indexed ``[iy, ix]`` (read-only, cached)."""
        m = self._masks.get(grid)
        if m is None:
            if self.currents is not None:
                yy, xx = np.meshgrid(grid.y, grid.x, indexing="ij")
                m = self.currents.nan_at(xx, yy)
            elif self.polygons:
                m = rasterise(self.polygons, grid.x, grid.y)
            else:
                m = np.zeros(grid.shape, dtype=bool)
            m.setflags(write=False)
            self._masks[grid] = m
        return m


def open_faces(land_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which faces carry flux: (x faces ``[ny, nx + 1]``, y faces ``[ny + 1, nx]``).

    x face ``[j, i]`` lies between cells ``i − 1`` and ``i`` of row ``j`` (i = 0 and nx are the
    west and east edges); y face ``[k, i]`` between rows ``k − 1`` and ``k``. A face is open when
    every cell it touches is water."""
    water = ~np.asarray(land_mask, dtype=bool)
    ny, nx = water.shape
    fx = np.zeros((ny, nx + 1), dtype=bool)
    fx[:, 1:-1] = water[:, 1:] & water[:, :-1]
    fx[:, 0] = water[:, 0]
    fx[:, -1] = water[:, -1]
    fy = np.zeros((ny + 1, nx), dtype=bool)
    fy[1:-1] = water[1:] & water[:-1]
    fy[0] = water[0]
    fy[-1] = water[-1]
    return fx, fy


def polygons_inline(rings: list[list[tuple[float, float]]]) -> tuple[Polygon, ...]:
    """Inline land (already checked by the config): one outline per polygon, no holes."""
    return tuple([np.asarray(r, dtype=float)] for r in rings)


def polygons_geojson(path: Path, crs: str | None, origin: tuple[float, float] | None
                     ) -> tuple[Polygon, ...]:
    """The (Multi)Polygons of a GeoJSON file (a FeatureCollection, a Feature or a bare
    geometry), in local metres; each must be valid (closed, simple rings; shapely's rules)."""
    where = "workspace.land.geojson"
    shapely = need("shapely", where)
    from shapely.geometry import shape
    from shapely.validation import explain_validity

    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise LandError(where, f"{path} does not exist") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise LandError(where, f"{path} is not a readable GeoJSON file "
                        f"({exc.__class__.__name__})") from None
    geometries = _geometries(data)
    if not geometries:
        raise LandError(where, f"{path} has no Polygon or MultiPolygon")
    from sourcetrack.site.projection import local_frame

    try:
        frame = local_frame(crs, origin, "workspace.land.crs")
    except ValueError as exc:
        raise LandError("workspace.land.crs", str(exc)) from None
    polygons: list[Polygon] = []
    n_vertices = 0
    for k, geo in enumerate(geometries):
        label = f"{path.name}: geometry {k}"
        for ring in _rings(geo):
            if len(ring) < 4 or ring[0] != ring[-1]:
                raise LandError(where, f"{label} does not close: a ring's last position must "
                                "equal its first, around at least 3 distinct positions")
        try:
            g = shape(geo)
        except (ValueError, TypeError, AttributeError, shapely.errors.GEOSException) as exc:
            raise LandError(where, f"{label} is not a valid geometry ({exc})") from None
        if not g.is_valid:
            raise LandError(where, f"{label} is not a valid polygon: {explain_validity(g)}")
        for part in getattr(g, "geoms", [g]):
            rings = [np.asarray(part.exterior.coords, dtype=float)[:, :2]]
            rings += [np.asarray(r.coords, dtype=float)[:, :2] for r in part.interiors]
            local = []
            for r in rings:
                x, y = frame.to_local(r[:, 0], r[:, 1])
                local.append(np.column_stack([x, y]))
                n_vertices += len(r)
            polygons.append(local)
    if n_vertices > MAX_LAND_VERTICES:
        raise LandError(where, f"{path.name} has {n_vertices:,} vertices (at most "
                        f"{MAX_LAND_VERTICES:,}: simplify the coast)")
    return tuple(polygons)


def _geometries(data: Any) -> list[dict]:
    """Polygon and MultiPolygon geometries of a GeoJSON object (others are not land)."""
    if not isinstance(data, dict):
        return []
    kind = data.get("type")
    if kind == "FeatureCollection":
        return [g for f in data.get("features") or [] for g in _geometries(f)]
    if kind == "Feature":
        return _geometries(data.get("geometry"))
    if kind == "GeometryCollection":
        return [g for sub in data.get("geometries") or [] for g in _geometries(sub)]
    if kind in ("Polygon", "MultiPolygon"):
        return [data]
    return []


def _rings(geo: dict) -> list[list]:
    coords = geo.get("coordinates") or []
    try:
        if geo["type"] == "Polygon":
            return [[tuple(p[:2]) for p in r] for r in coords]
        return [[tuple(p[:2]) for p in r] for poly in coords for r in poly]
    except (TypeError, IndexError):
        return [[]]
