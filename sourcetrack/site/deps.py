"""Optional dependencies of a site (the ``site`` extra), imported only when a scenario uses them."""

from __future__ import annotations

import importlib
from types import ModuleType

#: what needs each module, for the error line
_WHAT = {"shapely": "a GeoJSON coast", "pyproj": "a CRS (lon/lat or projected coordinates)",
         "xarray": "a current file", "h5netcdf": "a current file (netCDF-4)"}


class MissingDependency(ValueError):
    """An optional package a scenario needs is not installed (a one-line input error)."""


def need(module: str, field: str) -> ModuleType:
    """Import ``module`` or raise ``MissingDependency`` saying how to install it."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingDependency(
            f"{_WHAT.get(module, field)} needs the Python package {module!r}, which is not "
            f"installed: pip install 'sourcetrack[site]' (or pip install {module})") from None
