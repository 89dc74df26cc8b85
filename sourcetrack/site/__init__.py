"""A user's own site: land and currents, from a scenario's ``workspace.land`` and ``flow``.

``load_site(scenario)`` is the one entry point: it returns a ``Site`` with the ``land``
(``Land``: ``mask(grid)``, ``contains(x, y)``) and the current (``FlowField``:
``velocity_m_s(t, x, y)``, ``face_velocities_m_s(grid, t)``), built once per scenario content
and cached. Below the simulator and the session alike: the map of land is public knowledge
(the tracker may exclude it), the current field is the simulator's truth. docs/site.md.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sourcetrack.errors import InputError
from sourcetrack.grid import Grid
from sourcetrack.site.flow import (
    FileFlow,
    FlowField,
    PotentialFlow,
    TidalFlow,
    UniformFlow,
)
from sourcetrack.site.land import Land, open_faces

if TYPE_CHECKING:
    from sourcetrack.config import Scenario

__all__ = ["FlowField", "Land", "Site", "load_site", "open_faces", "site_key_config",
           "tracker_grid", "point_grid", "check_site", "SiteError"]

#: Bump when a change of the land or flow code changes the fields it produces.
SITE_REVISION = 1
#: Most cells of the grid a potential flow is solved on for point queries.
MAX_POINT_GRID_CELLS = 1_000_000


class SiteError(ValueError):
    """Bad site input; ``field`` names the scenario field (config turns it into a FieldError)."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(message)


@dataclass(frozen=True, eq=False)
class Site:
    """The land and the current of one scenario."""

    land: Land
    flow: FlowField

    def land_mask(self, grid: Grid) -> Any:
        """Land at the cell centres of ``grid`` ([iy, ix], read-only)."""
        return self.land.mask(grid)


def tracker_grid(scenario: Scenario) -> Grid:
    """The tracker's grid of a scenario (``workspace.cell``)."""
    return Grid.for_workspace(scenario.workspace.size, scenario.workspace.cell)


def point_grid(scenario: Scenario) -> Grid:
    """The grid a potential flow is solved on for point queries (the boat, the puffs): a
    quarter of the tracker cell (1.25 m at the paper's 5 m: the fv solver's own internal grid
    there, so both see the same solution), coarsened to at most ``MAX_POINT_GRID_CELLS``."""
    ws = scenario.workspace
    cell = ws.cell / 4.0
    k = 1
    while (ws.size[0] / (cell * k)) * (ws.size[1] / (cell * k)) > MAX_POINT_GRID_CELLS:
        k *= 2
    return Grid.for_workspace(ws.size, cell * k)


_CACHE: dict[tuple, Site] = {}
_LOCK = threading.Lock()


def _cache_key(scenario: Scenario) -> tuple:
    from sourcetrack.hashing import content_hash

    data = scenario.resolved()
    return (content_hash({"w": data["workspace"], "f": data["flow"], "p": data["plume"]}),
            scenario.base_dir, *(_stamp(p) for p in _site_files(scenario)))


def _site_files(scenario: Scenario) -> list[Path]:
    from sourcetrack.config import LandFile

    files = []
    if scenario.flow.file is not None:
        files.append(scenario.flow.file_path(scenario.base_dir))
    if isinstance(scenario.workspace.land, LandFile):
        files.append(scenario.workspace.land.path(scenario.base_dir))
    return files


def site_file_stamps(scenario: Scenario) -> tuple:
    """(path, size, mtime) of each file the scenario's site reads (empty for open water with
    an inline current): what tells an in-process cache that a file was edited."""
    return tuple(_stamp(p) for p in _site_files(scenario))


def _stamp(path: Path) -> tuple:
    """A file's identity for the in-process cache: an edited file is read again."""
    try:
        st = path.stat()
    except OSError:
        return (str(path), None)
    return (str(path), st.st_size, st.st_mtime_ns)


def load_site(scenario: Scenario) -> Site:
    """The scenario's land and current (cached per content). Bad input: ``InputError``."""
    key = _cache_key(scenario)
    with _LOCK:
        site = _CACHE.get(key)
    if site is None:
        try:
            site = _build(scenario)
        except (SiteError, ValueError) as exc:
            raise InputError(str(exc), field=getattr(exc, "field", None)) from None
        with _LOCK:
            if len(_CACHE) > 16:
                _CACHE.clear()
            _CACHE[key] = site
    return site


def _build(scenario: Scenario) -> Site:
    ws, flow = scenario.workspace, scenario.flow
    currents = None
    if flow.file is not None:
        from sourcetrack.site.currents import check_time_span, read_currents

        path = flow.file_path(scenario.base_dir)
        names = flow.variables.model_dump() if flow.variables is not None else {}
        currents = read_currents(path, variables=names, crs=flow.crs, origin=flow.origin,
                                 start_time=flow.start_time)
        if not currents.covers(ws.half):
            raise SiteError("flow.file", f"{path.name} does not cover the workspace (its nodes "
                            "must span it, to within half a node spacing)")
        check_time_span(currents, scenario.plume.duration, path)
    land = _land(scenario, currents)
    if flow.kind == "file":
        assert currents is not None
        field: FlowField = FileFlow(currents, land)
    elif flow.kind == "uniform":
        field = UniformFlow(flow.velocity, land)
    else:
        if flow.tidal is not None:
            far, max_far, steady = flow.tidal.velocity_at, flow.tidal.max_speed, False
        else:
            v = flow.velocity
            far, max_far, steady = (lambda t, v=v: v), flow.speed, True
        if flow.kind == "tidal":
            field = TidalFlow(far, max_far, land)
        else:
            field = PotentialFlow(far, max_far, land, point_grid(scenario), steady)
    return Site(land=land, flow=field)


def _land(scenario: Scenario, currents: Any) -> Land:
    from sourcetrack.config import LandFile, LandFromCurrents
    from sourcetrack.site.land import LandError, polygons_geojson, polygons_inline

    spec = scenario.workspace.land
    if spec is None:
        return Land()
    if isinstance(spec, LandFromCurrents):
        if currents is None:
            raise SiteError("workspace.land.from_currents", "needs flow.file (the land is its "
                            "NaN cells)")
        return Land(currents=currents)
    if isinstance(spec, LandFile):
        try:
            return Land(polygons=polygons_geojson(spec.path(scenario.base_dir), spec.crs,
                                                  spec.origin))
        except LandError as exc:
            raise SiteError(exc.field, str(exc)) from None
    return Land(polygons=polygons_inline(spec))


def check_site(scenario: Scenario) -> None:
    """Validation of a scenario's site (files read): ``SiteError`` naming the field for a start
    or source on land, a workspace all land, a bad file. Called by the config's cross-checks."""
    if scenario.workspace.land is None and scenario.flow.file is None:
        return
    key = _cache_key(scenario)
    with _LOCK:
        cached = _CACHE.get(key)
    try:
        site = cached or _build(scenario)
    except SiteError:
        raise
    except ValueError as exc:  # a missing optional package, a bad CRS
        raise SiteError(getattr(exc, "field", "flow.file" if scenario.flow.file else
                                "workspace.land"), str(exc)) from None
    land = site.land
    if land.empty:
        return
    mask = land.mask(tracker_grid(scenario))
    if mask.all():
        raise SiteError("workspace.land", "covers the whole workspace (no water cell on the "
                        "tracker grid)")
    if bool(land.contains(*scenario.source.position)):
        raise SiteError("source.position", f"{list(scenario.source.position)} is on land "
                        "(workspace.land)")
    for i, start in enumerate(scenario.starts):
        if bool(land.contains(*start)):
            raise SiteError(f"starts.{i}", f"{list(start)} is on land (workspace.land)")
    with _LOCK:
        _CACHE[key] = site


def site_key_config(scenario: Scenario) -> dict[str, Any]:
    """What a plume's (and so every trial's) content key must add for the site: digests of the
    files' bytes (a changed file changes the key). Empty for open water with an inline current,
    so the keys of such scenarios are those they had before sites existed."""
    out: dict[str, Any] = {}
    flow, spec = scenario.flow, scenario.workspace.land
    if flow.file is not None:
        from sourcetrack.site.currents import file_digest

        path = flow.file_path(scenario.base_dir)
        out["flow_file_digest"] = file_digest(path) if path.exists() else "missing"
    from sourcetrack.config import LandFile

    if isinstance(spec, LandFile):
        from sourcetrack.site.currents import file_digest

        path = spec.path(scenario.base_dir)
        out["land_file_digest"] = file_digest(path) if path.exists() else "missing"
    if flow.kind != "uniform" or spec is not None:
        out["site_revision"] = SITE_REVISION
    return out
