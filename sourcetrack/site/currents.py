"""A current field from a CF-netCDF file (``flow.file``), read once with xarray.

What is read: two velocity variables, found by their CF standard names
(``eastward_sea_water_velocity``, ``northward_sea_water_velocity``; the ``surface_`` forms
too) or by the names given in ``flow.variables``, on a regular grid of 1-D coordinates (x, y
in metres, or longitude/latitude with ``flow.crs``), with an optional time axis (none, or one
record: a steady field). Size-1 extra axes (a single depth level) are dropped; any other axis is
an error. Units m/s (cm/s converted). NaN nodes are land.

How it is used: bilinear in the file's own coordinates (a lon/lat grid stays regular there; the
query points are projected back), linear between records, held at the last record after it.
A NaN node counts as 0 velocity in the interpolation (the current stops at the coast) and, for
``workspace.land: {from_currents: true}``, a point whose nearest node is NaN is land. The
components are taken as east/north in the local frame (the local projection's grid convergence,
under 0.1° within 10 km of the origin at mid-latitudes, is neglected).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sourcetrack.grid import Grid
from sourcetrack.site.deps import need
from sourcetrack.site.projection import LocalFrame, local_frame

STANDARD_NAMES = {
    "u": ("eastward_sea_water_velocity", "surface_eastward_sea_water_velocity"),
    "v": ("northward_sea_water_velocity", "surface_northward_sea_water_velocity"),
}
_X_NAMES = ("x", "lon", "longitude", "nav_lon", "easting")
_Y_NAMES = ("y", "lat", "latitude", "nav_lat", "northing")
_T_NAMES = ("time", "t", "ocean_time")
_SPEED_UNITS = {"m s-1": 1.0, "m/s": 1.0, "m s**-1": 1.0, "m.s-1": 1.0, "meter second-1": 1.0,
                "meters/second": 1.0, "metre/second": 1.0, "m s^-1": 1.0, "ms-1": 1.0,
                "cm s-1": 0.01, "cm/s": 0.01}
#: Most values of one velocity variable (float64 in memory: 160 MB).
MAX_CURRENT_VALUES = 20_000_000


class CurrentsError(ValueError):
    """Bad current input; ``field`` names the scenario field."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(message)


def file_digest(path: Path) -> str:
    """SHA-256 prefix of a file's bytes (what a cache key of a field made from it hashes)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


@dataclass(eq=False)
class GriddedCurrents:
    """Velocity nodes ``u, v [nt, ny, nx]`` (m/s, NaN = land) on native coordinates ``xn``,
    ``yn`` (ascending), at plume times ``t_s [nt]``; ``frame`` maps local metres to native."""

    xn: np.ndarray
    yn: np.ndarray
    t_s: np.ndarray
    u: np.ndarray
    v: np.ndarray
    frame: LocalFrame
    _weights: dict = field(default_factory=dict, repr=False)

    @property
    def steady(self) -> bool:
        return len(self.t_s) == 1

    @property
    def max_speed_m_s(self) -> float:
        s = np.hypot(self.u, self.v)
        return float(np.nanmax(s)) if np.any(np.isfinite(s)) else 0.0

    # --- interpolation -------------------------------------------------------------------
    def _stencil(self, x_m: np.ndarray, y_m: np.ndarray):
        """Bilinear stencil (ix, iy, wx, wy) of local points in the native grid (clamped)."""
        xn_, yn_ = self.frame.to_native(x_m, y_m)
        ix = np.clip(np.searchsorted(self.xn, xn_, side="right") - 1, 0, len(self.xn) - 2)
        iy = np.clip(np.searchsorted(self.yn, yn_, side="right") - 1, 0, len(self.yn) - 2)
        wx = np.clip((xn_ - self.xn[ix]) / (self.xn[ix + 1] - self.xn[ix]), 0.0, 1.0)
        wy = np.clip((yn_ - self.yn[iy]) / (self.yn[iy + 1] - self.yn[iy]), 0.0, 1.0)
        return ix, iy, wx, wy

    def _records(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Node velocities at plume time ``t_s`` (linear in time, held outside), NaN = 0."""
        # A steady field, or a time outside the records, is one record: keyed by its index,
        # so the boat's sub-steps (a new t each) reuse it instead of redoing the whole field.
        if self.steady or t_s <= self.t_s[0]:
            key: tuple = ("r", 0)
        elif t_s >= self.t_s[-1]:
            key = ("r", len(self.t_s) - 1)
        else:
            key = ("t", float(t_s))
        hit = self._weights.get(key)
        if hit is not None:
            return hit
        if key[0] == "r":
            u, v = self.u[key[1]], self.v[key[1]]
        else:
            k = int(np.searchsorted(self.t_s, t_s, side="right") - 1)
            a = (t_s - self.t_s[k]) / (self.t_s[k + 1] - self.t_s[k])
            u = (1.0 - a) * self.u[k] + a * self.u[k + 1]
            v = (1.0 - a) * self.v[k] + a * self.v[k + 1]
        out = (np.nan_to_num(u, nan=0.0), np.nan_to_num(v, nan=0.0))
        times = [x for x in self._weights if isinstance(x, tuple) and x[0] == "t"]
        if len(times) > 64:  # a small cache of node fields (point queries repeat t)
            for x in times:
                del self._weights[x]
        self._weights[key] = out
        return out

    @staticmethod
    def _bilinear(a: np.ndarray, ix, iy, wx, wy) -> np.ndarray:
        return ((1 - wy) * ((1 - wx) * a[iy, ix] + wx * a[iy, ix + 1])
                + wy * ((1 - wx) * a[iy + 1, ix] + wx * a[iy + 1, ix + 1]))

    def velocity_m_s(self, t_s: float, x_m: np.ndarray, y_m: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
        x, y = np.broadcast_arrays(np.asarray(x_m, float), np.asarray(y_m, float))
        st = self._stencil(x, y)
        u, v = self._records(t_s)
        return self._bilinear(u, *st), self._bilinear(v, *st)

    def face_velocities_m_s(self, grid: Grid, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Normal velocities at the face centres of ``grid``: each record's faces are
        interpolated once (the last few kept), then linear in time between two records (the
        same as interpolating the nodes in time first: both steps are linear)."""
        if self.steady or t_s <= self.t_s[0]:
            return self._record_faces(grid, 0)
        if t_s >= self.t_s[-1]:
            return self._record_faces(grid, len(self.t_s) - 1)
        k = int(np.searchsorted(self.t_s, t_s, side="right") - 1)
        a = (t_s - self.t_s[k]) / (self.t_s[k + 1] - self.t_s[k])
        (ux0, uy0), (ux1, uy1) = self._record_faces(grid, k), self._record_faces(grid, k + 1)
        return (1.0 - a) * ux0 + a * ux1, (1.0 - a) * uy0 + a * uy1

    def _record_faces(self, grid: Grid, k: int) -> tuple[np.ndarray, np.ndarray]:
        key = ("faces", grid, k)
        hit = self._weights.get(key)
        if hit is not None:
            return hit
        st = self._weights.get(grid)
        if st is None:
            from sourcetrack.site.flow import _face_points

            (xfx, xfy), (yfx, yfy) = _face_points(grid)
            st = self._weights[grid] = (self._stencil(xfx, yfx), self._stencil(xfy, yfy))
        u = np.nan_to_num(self.u[k], nan=0.0)
        v = np.nan_to_num(self.v[k], nan=0.0)
        faces = (self._bilinear(u, *st[0]), self._bilinear(v, *st[1]))
        for old in [x for x in self._weights if isinstance(x, tuple) and x[:2] == ("faces", grid)
                    and abs(x[2] - k) > 2]:
            del self._weights[old]  # a few records per grid: the run moves forward in time
        self._weights[key] = faces
        return faces

    def nan_at(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """True where the nearest node (in native coordinates) is NaN at the first record."""
        x, y = np.broadcast_arrays(np.asarray(x_m, float), np.asarray(y_m, float))
        ix, iy, wx, wy = self._stencil(x, y)
        jx = ix + (wx > 0.5)
        jy = iy + (wy > 0.5)
        bad = ~(np.isfinite(self.u[0]) & np.isfinite(self.v[0]))
        return bad[jy, jx]

    def covers(self, half: tuple[float, float]) -> bool:
        """Does the node hull (plus half a node spacing) contain the workspace's outline?"""
        hx, hy = half
        s = np.linspace(-1.0, 1.0, 41)
        px = np.concatenate([s * hx, s * hx, np.full(41, -hx), np.full(41, hx)])
        py = np.concatenate([np.full(41, -hy), np.full(41, hy), s * hy, s * hy])
        xn_, yn_ = self.frame.to_native(px, py)
        dx = 0.5 * float(np.min(np.diff(self.xn)))
        dy = 0.5 * float(np.min(np.diff(self.yn)))
        return bool(np.all(xn_ >= self.xn[0] - dx) and np.all(xn_ <= self.xn[-1] + dx)
                    and np.all(yn_ >= self.yn[0] - dy) and np.all(yn_ <= self.yn[-1] + dy))


def read_currents(path: Path, *, variables: dict[str, str | None], crs: str | None,
                  origin: tuple[float, float] | None, start_time: str | None) -> GriddedCurrents:
    """Read and check a current file; ``CurrentsError`` names the scenario field at fault."""
    xr = need("xarray", "flow.file")
    if not path.exists():
        raise CurrentsError("flow.file", f"{path} does not exist")
    try:
        ds = xr.open_dataset(path, decode_times=True)
    except Exception as exc:  # noqa: BLE001 - any reader failure is one line about the file
        if "h5netcdf" in str(exc) or "netCDF4" in str(exc):
            need("h5netcdf", "flow.file")
        raise CurrentsError("flow.file", f"{path.name} is not a readable netCDF file "
                            f"({exc.__class__.__name__}: {str(exc).splitlines()[0][:120]})"
                            ) from None
    with ds:
        u_name = _velocity_name(ds, "u", variables.get("u"), path)
        v_name = _velocity_name(ds, "v", variables.get("v"), path)
        u_da, v_da = ds[u_name], ds[v_name]
        if u_da.dims != v_da.dims:
            raise CurrentsError("flow.variables", f"{path.name}: {u_name} has axes {u_da.dims}, "
                                f"{v_name} has {v_da.dims}: they must be the same")
        u_da, v_da = _squeezed(u_da, path), _squeezed(v_da, path)
        x_dim = _axis_dim(ds, u_da, "X", variables.get("x"), _X_NAMES, path)
        y_dim = _axis_dim(ds, u_da, "Y", variables.get("y"), _Y_NAMES, path)
        rest = [d for d in u_da.dims if d not in (x_dim, y_dim)]
        t_dim = None
        if rest:
            t_dim = _axis_dim(ds, u_da, "T", variables.get("time"), _T_NAMES, path,
                              candidates=rest)
            rest = [d for d in rest if d != t_dim]
        if rest:
            raise CurrentsError("flow.variables", f"{path.name}: {u_name} has axes "
                                f"{u_da.dims}; expected (time, y, x) or (y, x)")
        order = ([t_dim] if t_dim else []) + [y_dim, x_dim]
        n_values = int(np.prod([u_da.sizes[d] for d in order]))
        if n_values > MAX_CURRENT_VALUES:
            raise CurrentsError("flow.file", f"{path.name}: {u_name} has {n_values:,} values "
                                f"(at most {MAX_CURRENT_VALUES:,}): cut the file to the site")
        xn = _coordinate(ds, x_dim, path)
        yn = _coordinate(ds, y_dim, path)
        x_units = str(ds[x_dim].attrs.get("units", "")).lower() if x_dim in ds else ""
        if crs is None and ("degree" in x_units or x_dim in ("lon", "longitude")):
            raise CurrentsError("flow.crs", f"{path.name}: {x_dim} is a longitude: give "
                                "flow.crs (EPSG:4326) and flow.origin [lon, lat]")
        u = np.asarray(u_da.transpose(*order).values, dtype=float) * _speed_scale(u_da, path)
        v = np.asarray(v_da.transpose(*order).values, dtype=float) * _speed_scale(v_da, path)
        t_s = _times(ds, t_dim, start_time, path)
    if u.ndim == 2:
        u, v = u[None], v[None]
    for axis, c in ((1, yn), (2, xn)):
        if c[0] > c[-1]:  # descending (latitude often is): flip to ascending
            u, v = np.flip(u, axis), np.flip(v, axis)
    xn, yn = np.sort(xn), np.sort(yn)
    if not (np.all(np.isfinite(u) == np.isfinite(v))):
        raise CurrentsError("flow.file", f"{path.name}: {u_name} and {v_name} are NaN at "
                            "different nodes (land must be NaN in both)")
    for name, arr in ((u_name, u), (v_name, v)):
        if np.any(np.isinf(arr)) or (np.isfinite(arr).any() and np.nanmax(np.abs(arr)) > 100):
            raise CurrentsError("flow.file", f"{path.name}: {name} has values beyond 100 m/s "
                                "(not a sea current; check its units)")
    if not np.isfinite(u).any():
        raise CurrentsError("flow.file", f"{path.name}: every node is NaN (no water)")
    try:
        frame = local_frame(crs, origin, "flow.crs")
    except ValueError as exc:
        raise CurrentsError("flow.crs", str(exc)) from None
    return GriddedCurrents(xn=xn, yn=yn, t_s=t_s, u=u, v=v, frame=frame)


def _velocity_name(ds, which: str, given: str | None, path: Path) -> str:
    if given is not None:
        if given not in ds.variables:
            raise CurrentsError(f"flow.variables.{which}", f"{path.name} has no variable "
                                f"{given!r} (it has {_names(ds)})")
        return given
    for name, var in ds.variables.items():
        if var.attrs.get("standard_name") in STANDARD_NAMES[which]:
            return str(name)
    raise CurrentsError(f"flow.variables.{which}", f"{path.name} has no variable with standard "
                        f"name {STANDARD_NAMES[which][0]} (it has {_names(ds)}): name it in "
                        f"flow.variables.{which}")


def _names(ds) -> str:
    names = [str(n) for n in ds.data_vars] or ["no data variables"]
    return ", ".join(names[:12]) + (", ..." if len(names) > 12 else "")


def _squeezed(da, path: Path):
    extra = [d for d in da.dims if da.sizes[d] == 1]
    return da.isel({d: 0 for d in extra}, drop=True) if len(da.dims) - len(extra) >= 2 else da


def _axis_dim(ds, da, axis: str, given: str | None, names: tuple[str, ...], path: Path,
              candidates: list[str] | None = None) -> str:
    dims = list(candidates if candidates is not None else da.dims)
    field = {"X": "x", "Y": "y", "T": "time"}[axis]
    if given is not None:
        if given not in da.dims:
            raise CurrentsError(f"flow.variables.{field}", f"{path.name}: {given!r} is not an "
                                f"axis of {da.name} (its axes are {', '.join(map(str, da.dims))})")
        return given
    std = {"X": ("projection_x_coordinate", "longitude", "grid_longitude"),
           "Y": ("projection_y_coordinate", "latitude", "grid_latitude"),
           "T": ("time",)}[axis]
    for d in dims:
        attrs = ds[d].attrs if d in ds.variables else {}
        if attrs.get("axis") == axis or attrs.get("standard_name") in std:
            return str(d)
    for d in dims:
        if str(d).lower() in names:
            return str(d)
    raise CurrentsError(f"flow.variables.{field}", f"{path.name}: cannot tell which axis of "
                        f"{da.name} {('(' + ', '.join(map(str, da.dims)) + ')')} is {field}; "
                        f"name it in flow.variables.{field}")


def _coordinate(ds, dim: str, path: Path) -> np.ndarray:
    if dim not in ds.variables:
        raise CurrentsError("flow.file", f"{path.name}: axis {dim!r} has no coordinate values")
    c = np.asarray(ds[dim].values, dtype=float)
    if c.ndim != 1 or len(c) < 2:
        raise CurrentsError("flow.file", f"{path.name}: coordinate {dim!r} needs at least 2 "
                            "values along its axis")
    d = np.diff(c)
    if not (np.all(np.isfinite(c)) and (np.all(d > 0) or np.all(d < 0))):
        raise CurrentsError("flow.file", f"{path.name}: coordinate {dim!r} is not strictly "
                            "monotonic")
    return c


def _speed_scale(da, path: Path) -> float:
    units = str(da.attrs.get("units", "m s-1")).strip()
    if units not in _SPEED_UNITS:
        raise CurrentsError("flow.file", f"{path.name}: {da.name} is in {units!r}; expected "
                            "m s-1 (or cm s-1)")
    return _SPEED_UNITS[units]


def _times(ds, t_dim: str | None, start_time: str | None, path: Path) -> np.ndarray:
    """Plume time (s) of each record: file time − start_time (default: the first record)."""
    if t_dim is None:
        if start_time is not None:
            raise CurrentsError("flow.start_time", f"{path.name} has no time axis (a steady "
                                "field)")
        return np.zeros(1)
    if t_dim not in ds.variables:
        raise CurrentsError("flow.file", f"{path.name}: axis {t_dim!r} has no time values")
    raw = np.asarray(ds[t_dim].values)
    if np.issubdtype(raw.dtype, np.datetime64):
        if start_time is None:
            t0 = raw[0]
        else:
            try:
                t0 = np.datetime64(start_time.replace("Z", ""))
            except ValueError:
                raise CurrentsError("flow.start_time", f"{start_time!r} is not an ISO 8601 "
                                    "date and time") from None
        t_s = (raw - t0) / np.timedelta64(1, "s")
    elif np.issubdtype(raw.dtype, np.timedelta64):
        t_s = raw / np.timedelta64(1, "s")
    else:
        units = str(ds[t_dim].attrs.get("units", "s")).strip().lower()
        if units not in ("s", "sec", "second", "seconds"):
            raise CurrentsError("flow.file", f"{path.name}: time {t_dim!r} is in {units!r}: "
                                "expected seconds or CF 'seconds since ...'")
        if start_time is not None:
            raise CurrentsError("flow.start_time", f"{path.name}: its time axis is plain "
                                "seconds (plume time); start_time applies to dated axes")
        t_s = raw.astype(float)
    t_s = np.asarray(t_s, dtype=float)
    if len(t_s) > 1 and not np.all(np.diff(t_s) > 0):
        raise CurrentsError("flow.file", f"{path.name}: time {t_dim!r} is not strictly "
                            "increasing")
    if not np.all(np.isfinite(t_s)):
        raise CurrentsError("flow.file", f"{path.name}: time {t_dim!r} has missing values")
    return t_s


def check_time_span(currents: GriddedCurrents, duration_s: float, path: Path) -> None:
    """A time-varying file must cover the plume's run: plume times 0 .. duration_s."""
    if currents.steady:
        return
    lo, hi = float(currents.t_s[0]), float(currents.t_s[-1])
    if lo > 1e-6 or hi < duration_s - 1e-6:
        raise CurrentsError("flow.start_time", f"{path.name} covers plume times {lo:g} .. "
                            f"{hi:g} s, not 0 .. {duration_s:g} s (plume.duration)")
    if not math.isfinite(hi):
        raise CurrentsError("flow.file", f"{path.name}: bad time axis")
