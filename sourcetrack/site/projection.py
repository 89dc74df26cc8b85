"""From a file's coordinates to the local frame (metres east/north of the workspace centre).

``crs`` null: the coordinates are local metres already. A geographic CRS (lon/lat): an azimuthal
equidistant projection about ``origin`` (lon, lat), exact in distance from the origin and with
under 0.1 % scale error within 100 km of it. A projected CRS in metres (UTM, a national grid):
local = projected − origin. pyproj is imported only here, and only when a CRS is given.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sourcetrack.site.deps import need

Transform = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class LocalFrame:
    """Both directions between native coordinates and local metres."""

    to_local: Transform
    to_native: Transform


def local_frame(crs: str | None, origin: tuple[float, float] | None, field: str) -> LocalFrame:
    """The transforms for ``crs``/``origin``; ``field`` names the setting in errors.

    Raises ``ValueError`` (message for ``field``) for an unknown CRS or one not in metres."""
    if crs is None:
        ox, oy = origin if origin is not None else (0.0, 0.0)
        return LocalFrame(lambda a, b: (np.asarray(a, float) - ox, np.asarray(b, float) - oy),
                          lambda a, b: (np.asarray(a, float) + ox, np.asarray(b, float) + oy))
    pyproj = need("pyproj", field)
    try:
        src = pyproj.CRS.from_user_input(crs)
    except pyproj.exceptions.CRSError:
        raise ValueError(f"unknown CRS {crs!r}") from None
    assert origin is not None  # config requires it with a crs
    if src.is_geographic:
        lon0, lat0 = origin
        if not (-180.0 <= lon0 <= 360.0 and -90.0 < lat0 < 90.0):
            raise ValueError(f"origin {list(origin)} is not a (lon, lat) in degrees")
        local = pyproj.CRS.from_proj4(
            f"+proj=aeqd +lat_0={lat0} +lon_0={lon0} +x_0=0 +y_0=0 +datum=WGS84 +units=m")
        fwd = pyproj.Transformer.from_crs(src, local, always_xy=True)
        inv = pyproj.Transformer.from_crs(local, src, always_xy=True)
        return LocalFrame(lambda a, b: _xy(fwd.transform(a, b)),
                          lambda a, b: _xy(inv.transform(a, b)))
    units = {ax.unit_name for ax in src.axis_info}
    if not units <= {"metre", "meter"}:
        raise ValueError(f"CRS {crs!r} is in {', '.join(sorted(units))}, not metres")
    ox, oy = origin
    return LocalFrame(lambda a, b: (np.asarray(a, float) - ox, np.asarray(b, float) - oy),
                      lambda a, b: (np.asarray(a, float) + ox, np.asarray(b, float) + oy))


def _xy(pair: tuple) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(pair[0], dtype=float), np.asarray(pair[1], dtype=float)
