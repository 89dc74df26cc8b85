"""Small site files for the tests: CF current files and GeoJSON coasts."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml


def write_currents(path: Path, u, v, *, x=None, y=None, time=None, names=("u", "v"),
                   standard=True, lonlat=False, units="m s-1") -> Path:
    """A CF current file: ``u``, ``v`` of shape (ny, nx) or (nt, ny, nx) on x, y (m, or
    lon/lat degrees), with an optional time axis (numpy datetime64 or seconds)."""
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    xd, yd = ("lon", "lat") if lonlat else ("x", "y")
    dims = ((("time",) if u.ndim == 3 else ()) + (yd, xd))
    if lonlat:
        coords = {xd: (xd, np.asarray(x, float), {"units": "degrees_east",
                                                  "standard_name": "longitude"}),
                  yd: (yd, np.asarray(y, float), {"units": "degrees_north",
                                                  "standard_name": "latitude"})}
    else:
        coords = {xd: (xd, np.asarray(x, float), {"units": "m", "axis": "X"}),
                  yd: (yd, np.asarray(y, float), {"units": "m", "axis": "Y"})}
    if time is not None:
        t = np.asarray(time)
        coords["time"] = ("time", t, {} if np.issubdtype(t.dtype, np.datetime64)
                          else {"units": "s"})
    attrs_u = {"units": units}
    attrs_v = {"units": units}
    if standard:
        attrs_u["standard_name"] = "eastward_sea_water_velocity"
        attrs_v["standard_name"] = "northward_sea_water_velocity"
    ds = xr.Dataset({names[0]: (dims, u, attrs_u), names[1]: (dims, v, attrs_v)},
                    coords=coords)
    ds.to_netcdf(path, engine="h5netcdf")
    return path


def uniform_currents(path: Path, u: float, v: float, half=(110.0, 60.0), step=10.0, **kw):
    x = np.arange(-half[0], half[0] + 1e-9, step)
    y = np.arange(-half[1], half[1] + 1e-9, step)
    return write_currents(path, np.full((len(y), len(x)), u), np.full((len(y), len(x)), v),
                          x=x, y=y, **kw)


def write_geojson(path: Path, rings: list[list[list[float]]], **properties) -> Path:
    features = [{"type": "Feature", "properties": properties,
                 "geometry": {"type": "Polygon", "coordinates": [r]}} for r in rings]
    path.write_text(json.dumps({"type": "FeatureCollection", "features": features}))
    return path


BASE = {
    "name": "site",
    "workspace": {"size": [200.0, 100.0], "cell": 5.0},
    "source": {"position": [-50.0, 2.5], "rate": 1.0},
    "flow": {"velocity": [1.2247, 0.6]},
    "plume": {"duration": 40.0, "resolution": 2.5},
    "starts": [[60.0, 30.0]],
}


def scenario_file(tmp_path: Path, name="s.yaml", **sections) -> Path:
    data = yaml.safe_load(yaml.safe_dump(BASE))
    for key, value in sections.items():
        section, _, field = key.partition("__")
        if field:
            data[section][field] = value
        else:
            data[section] = value
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p
