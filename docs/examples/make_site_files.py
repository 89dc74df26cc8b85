"""Write an example site: ``coast.geojson`` and ``currents.nc`` in lon/lat, for ``site.yaml``.

The site: a straight coast along the south of a 400 m × 200 m workspace, a quay jutting out of
it, and a tidal current along the coast on a 20 m grid, hourly records over two hours, slowing
towards the shore (a boundary layer 40 m thick) and NaN on land. Adapt it to your data: what
matters to sourcetrack is

- two velocity variables with CF standard names ``eastward_sea_water_velocity`` and
  ``northward_sea_water_velocity`` (or any names, given in ``flow.variables``), in m s-1,
  NaN on land;
- 1-D coordinates: ``lon``/``lat`` in degrees (then ``flow.crs: EPSG:4326`` and
  ``flow.origin: [lon, lat]`` of the workspace centre) or ``x``/``y`` in metres;
- an optional ``time`` axis (CF dates, or seconds of plume time), covering the plume's run;
- GeoJSON Polygons whose rings are closed (last position = first).

This field is not divergence-free at the quay (the current is simply stopped there): the
plume file records it as ``divergence_rel`` (docs/site.md says what that does to mass).

usage: python docs/examples/make_site_files.py [OUT_DIR]   (needs sourcetrack[site])
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ORIGIN = (4.2800, 51.9500)  # lon, lat of the workspace centre (any coast will do)
HALF_M = (200.0, 100.0)
COAST_Y_M = -70.0  # the shore line, m north of the centre
QUAY = [[-30.0, -100.0], [-10.0, -100.0], [-10.0, -20.0], [-30.0, -20.0], [-30.0, -100.0]]
SHORE = [[-230.0, -130.0], [230.0, -130.0], [230.0, COAST_Y_M], [-230.0, COAST_Y_M],
         [-230.0, -130.0]]
TIDE_M_S = 0.6  # peak along-shore speed far from the shore
PERIOD_S = 44712.0  # M2
GRID_M = 20.0


def frame():
    """Local metres <-> lon/lat: the azimuthal equidistant projection sourcetrack uses."""
    import pyproj

    local = pyproj.CRS.from_proj4(f"+proj=aeqd +lat_0={ORIGIN[1]} +lon_0={ORIGIN[0]} "
                                  "+x_0=0 +y_0=0 +datum=WGS84 +units=m")
    to_lonlat = pyproj.Transformer.from_crs(local, "EPSG:4326", always_xy=True)
    return to_lonlat


def in_ring(ring, x, y):
    """Even-odd point-in-polygon test (vectorised over the points)."""
    r = np.asarray(ring, float)
    inside = np.zeros(np.shape(x), dtype=bool)
    for (x1, y1), (x2, y2) in zip(r[:-1], r[1:], strict=True):
        crosses = (y1 > y) != (y2 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        inside ^= crosses & (x < xc)
    return inside


def main(out_dir: Path) -> None:
    import xarray as xr

    out_dir.mkdir(parents=True, exist_ok=True)
    to_lonlat = frame()
    # the coast as GeoJSON, in lon/lat
    features = []
    for name, ring in (("shore", SHORE), ("quay", QUAY)):
        lon, lat = to_lonlat.transform([p[0] for p in ring], [p[1] for p in ring])
        coords = [[float(a), float(b)] for a, b in zip(lon, lat, strict=True)]
        coords[-1] = coords[0]  # exactly closed after the transform
        features.append({"type": "Feature", "properties": {"name": name},
                         "geometry": {"type": "Polygon", "coordinates": [coords]}})
    (out_dir / "coast.geojson").write_text(json.dumps(
        {"type": "FeatureCollection", "features": features}, indent=1))

    # the current on a regular lon/lat grid a little larger than the workspace
    lon_c, lat_c = to_lonlat.transform([-HALF_M[0] - 40, HALF_M[0] + 40],
                                       [-HALF_M[1] - 40, HALF_M[1] + 40])
    nx = int(2 * (HALF_M[0] + 40) / GRID_M) + 1
    ny = int(2 * (HALF_M[1] + 40) / GRID_M) + 1
    lon = np.linspace(lon_c[0], lon_c[1], nx)
    lat = np.linspace(lat_c[0], lat_c[1], ny)
    import pyproj

    local = pyproj.Transformer.from_crs(
        "EPSG:4326", to_lonlat.source_crs, always_xy=True)
    lon2, lat2 = np.meshgrid(lon, lat)
    x, y = local.transform(lon2, lat2)
    land = in_ring(SHORE, x, y) | in_ring(QUAY, x, y)
    times = np.arange(3) * 3600.0  # hourly, two hours
    shear = 1.0 - np.exp(-np.clip(y - COAST_Y_M, 0.0, None) / 40.0)
    u = np.stack([TIDE_M_S * np.cos(2 * np.pi * t / PERIOD_S) * shear for t in times])
    v = np.zeros_like(u)
    u[:, land] = np.nan
    v[:, land] = np.nan
    dates = np.datetime64("2024-06-01T06:00:00") + times.astype("timedelta64[s]")
    ds = xr.Dataset(
        {"uo": (("time", "lat", "lon"), u, {"standard_name": "eastward_sea_water_velocity",
                                            "units": "m s-1"}),
         "vo": (("time", "lat", "lon"), v, {"standard_name": "northward_sea_water_velocity",
                                            "units": "m s-1"})},
        coords={"time": ("time", dates),
                "lat": ("lat", lat, {"standard_name": "latitude", "units": "degrees_north"}),
                "lon": ("lon", lon, {"standard_name": "longitude", "units": "degrees_east"})},
        attrs={"Conventions": "CF-1.8", "title": "sourcetrack example site current"})
    ds.to_netcdf(out_dir / "currents.nc", engine="h5netcdf")
    print(f"wrote {out_dir / 'coast.geojson'} and {out_dir / 'currents.nc'}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent)
