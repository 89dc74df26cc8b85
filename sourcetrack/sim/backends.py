"""Plume backends: where a concentration field comes from, found by ``plume.solver``.

A backend says what determines its field (``key_config``, hashed into the cache key and every
trial key), whether the field is a fixed precomputed one (cached as HDF5 by
``sourcetrack.sim.store``) or ``stochastic`` (realised per trial from the trial's seed, so every
method in trial k of a variant faces the same realisation), and builds it. Adding a backend is
one class with ``@register_backend``: ``fv`` (our solver), ``frames`` (imported ParaView /
OpenFOAM exports), ``puff`` (``sourcetrack.sim.puff``, a stochastic puff plume) and ``openfoam``
(``sourcetrack.sim.openfoam``, OpenFOAM's scalarTransportFoam run on a case written from the
scenario) are the built-ins.
"""

from __future__ import annotations

import hashlib
import math
import threading
from collections import OrderedDict
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal, Protocol

import numpy as np
from pydantic import Field

from sourcetrack.config import (
    MAX_CONCENTRATION,
    MAX_PLUME_GB,
    MAX_SOLVER_CELLS,
    MAX_SOLVER_UPDATES,
    SOLVER_UPDATES_PER_S,
    FieldError,
    NotBool,
    PlumeSettings,
    PositiveFloat,
    Scenario,
    limit_text,
    over_limit,
)
from sourcetrack.errors import InputError
from sourcetrack.registry import Registry
from sourcetrack.sim.plume import PlumeField

# Bump when a change of the solver or importer changes the fields it produces.
SOLVER_REVISION = 2
FRAMES_REVISION = 1
#: Stream of a trial's seed that realises a stochastic plume (the boat and sonde use others).
PLUME_STREAM = 0x9E37


class ConcentrationField(Protocol):
    """What the sonde (``sample``) and the figures and files (``frame``, ``to_plume_field``)
    need of a field; ``x``, ``y`` are the centres of its picture grid (m)."""

    x: np.ndarray
    y: np.ndarray

    def sample(self, time_s: float, x_m: float, y_m: float, mode: str = "nearest") -> float:
        """Concentration (kg/m³) at one point and plume time."""

    def frame(self, time_s: float) -> np.ndarray:
        """Concentration (kg/m³) on the (y, x) grid at plume time ``time_s``."""

    def to_plume_field(self) -> PlumeField:
        """The stored form (frames every output interval): for files, plotting, other tools."""


class PlumeBackend(Protocol):
    name: ClassVar[str]
    stochastic: ClassVar[bool]
    #: (optional, default False) a stochastic backend whose field is a pure function of the
    #: scenario and the generator and is never changed by sampling: its realisation may then
    #: serve the process's next trials of that seed (``realise_for_trial``)
    reusable_realisation: ClassVar[bool]
    #: the backend's ``plume:`` section: ``PlumeSettings`` plus its own settings
    Settings: ClassVar[type[PlumeSettings]]

    def key_config(self, scenario: Scenario) -> dict[str, Any]:
        """Everything that determines the field (JSON-able)."""

    def build(self, scenario: Scenario, rng: np.random.Generator | None) -> ConcentrationField:
        """The field; ``rng`` is given (and only then used) for a stochastic backend."""


def _builtin_modules() -> None:
    """Built-in backends that live in their own module (imported on first use of the registry:
    they import this module)."""
    import sourcetrack.sim.openfoam  # noqa: F401
    import sourcetrack.sim.puff  # noqa: F401


_BACKENDS = Registry("plume backend", "plume backends", field="plume.solver",
                     preload=_builtin_modules)
register_backend = _BACKENDS.register


def plume_backends() -> list[str]:
    return _BACKENDS.names()


def settings_model(name: str) -> type[PlumeSettings]:
    """The ``plume:`` section model of backend ``name`` (config validates with it)."""
    model = getattr(_BACKENDS.lookup(name), "Settings", PlumeSettings)
    if not (isinstance(model, type) and issubclass(model, PlumeSettings)):
        raise TypeError(f"plume backend {name!r}: Settings must subclass PlumeSettings")
    return model


def backend_for(scenario: Scenario) -> PlumeBackend:
    return _BACKENDS.lookup(scenario.plume.solver)()


def realise(scenario: Scenario, trial_seed: int) -> ConcentrationField:
    """The field of one trial of a stochastic backend, from the trial's seed alone."""
    rng = np.random.default_rng(np.random.SeedSequence([int(trial_seed), PLUME_STREAM]))
    return backend_for(scenario).build(scenario, rng)


#: Realisations a process keeps for its next trials (``realise_for_trial``): at most this
#: many, and at most these bytes of their arrays (a realisation larger is not kept).
REALISED_KEPT = 2
REALISED_CACHE_BYTES = 256 * 2**20
_REALISED: OrderedDict[tuple[int, int, tuple], tuple[Scenario, Any, int]] = OrderedDict()
_REALISED_LOCK = threading.Lock()


def realise_for_trial(scenario: Scenario, trial_seed: int) -> ConcentrationField:
    """``realise``, kept for the process's next trials of the same scenario object and seed.

    Every method in trial k of a variant faces the same realisation, and a study sends the
    methods' trial k one after the other (docs/performance.md §3): a worker that runs two of
    them builds the field once (the puff plume: about 26 ms of a 50-110 ms trial), if its
    backend says the field allows it (``reusable_realisation``; else as ``realise``). The same
    object is returned, so its arrays are made read-only: a trial that wrote to them would
    change its neighbours'. Keyed by the scenario object (kept alive by its entry, so its id
    cannot be reused), the seed and the stamps of the site's files (an edited current or land
    file is read again by ``realise``); the last ``REALISED_KEPT`` only (8 MB each for the
    turbulent scenarios): the methods of one trial come together, so a longer memory would
    only take the worker's memory.
    """
    if not getattr(backend_for(scenario), "reusable_realisation", False):
        return realise(scenario, trial_seed)  # a field with a state of its own, say
    from sourcetrack.site import site_file_stamps

    key = (id(scenario), int(trial_seed), site_file_stamps(scenario))  # an edited file: anew
    with _REALISED_LOCK:  # a dask worker may run trials in threads
        hit = _REALISED.get(key)
        if hit is not None and hit[0] is scenario:
            _REALISED.move_to_end(key)
            return hit[1]
    field = realise(scenario, trial_seed)
    arrays = [v for v in vars(field).values() if isinstance(v, np.ndarray)] \
        if hasattr(field, "__dict__") else []
    size = sum(a.nbytes for a in arrays)
    if size > REALISED_CACHE_BYTES:
        return field
    for a in arrays:
        a.flags.writeable = False
    with _REALISED_LOCK:
        while _REALISED and (len(_REALISED) >= REALISED_KEPT or size + sum(
                e[2] for e in _REALISED.values()) > REALISED_CACHE_BYTES):
            _REALISED.popitem(last=False)
        _REALISED[key] = (scenario, field, size)
    return field


def _base_config(scenario: Scenario) -> dict[str, Any]:
    from sourcetrack.site import site_key_config

    data = scenario.resolved()
    workspace = {"size": data["workspace"]["size"]}
    if "land" in data["workspace"]:
        workspace["land"] = data["workspace"]["land"]
    # the site's files by content (empty for open water and an inline current: keys unchanged)
    return {"workspace": workspace, "source": data["source"], "flow": data["flow"],
            "plume": dict(data["plume"]), **site_key_config(scenario)}


class FvPlume(PlumeSettings):
    """``plume:`` with ``solver: fv``: our finite-volume solver's settings."""

    solver: Literal["fv"] = "fv"
    depth: PositiveFloat = Field(1.0, description="m, mixed layer; concentration in kg/m³")
    resolution: PositiveFloat = Field(2.5, description="m, solver cell")
    scheme: Literal["alternating", "strang"] = Field(
        "alternating",
        description="alternating = sweep order alternates, solved on cells <= 1.25 m and "
        "block-averaged; strang = the legacy classic Strang split on the output grid, frozen "
        "(kept only to reproduce earlier comparisons; 8-18 % off the closed forms)",
    )
    limiter: Literal["superbee", "mc", "van_leer", "upwind"] | None = Field(
        None, description="flux limiter; null: superbee (alternating) or van_leer (strang)"
    )
    refinement: Annotated[int, NotBool, Field(ge=1, le=16)] | None = Field(
        None, description="internal cells per output cell and axis; null: automatic"
    )

    def check(self, scenario: Scenario, trusted: bool) -> None:
        super().check(scenario, trusted)
        workspace = scenario.workspace
        size = workspace.size
        solver_cells = (size[0] / self.resolution) * (size[1] / self.resolution)
        if over_limit(solver_cells, MAX_SOLVER_CELLS):
            raise FieldError("plume.resolution", f"gives {solver_cells:,.0f} solver cells "
                             f"({limit_text(f'{MAX_SOLVER_CELLS:,}')}): use coarser cells")
        for axis, length in zip("xy", size, strict=True):
            n = length / self.resolution
            if abs(n - round(n)) > 1e-6:
                raise FieldError("plume.resolution",
                                 f"must divide the workspace size ({length} m along {axis})")
            if round(n) < 10:
                raise FieldError("plume.resolution", f"is too coarse: {length} m along {axis} "
                                 "gives fewer than 10 solver cells")
        if self.resolution > workspace.cell + 1e-9:
            raise FieldError("plume.resolution", "must not be coarser than workspace.cell")
        n_frames = math.floor(self.duration / self.output_interval + 1e-9) + 1
        cells = round(size[0] / self.resolution) * round(size[1] / self.resolution)
        gigabytes = n_frames * cells * 4 / 1e9
        if over_limit(gigabytes, MAX_PLUME_GB):
            raise FieldError(
                "plume.output_interval",
                f"with plume.resolution and plume.duration makes a {gigabytes:.1f} GB plume "
                f"({limit_text(f'{MAX_PLUME_GB:g} GB')}): store fewer frames or use coarser cells",
            )
        from sourcetrack.sim.solver import cell_updates, effective_refinement
        from sourcetrack.sim.solver_strang_legacy import STRANG_LIMITERS

        fine_cell = self.resolution / effective_refinement(self.resolution, self.refinement,
                                                           self.scheme)
        # All of the release in one cell for the whole run: an upper bound of the field.
        peak = scenario.source.rate * self.duration / (fine_cell * fine_cell * self.depth)
        if not peak < MAX_CONCENTRATION:
            field = "plume.depth" if self.depth < 1e-3 else "source.rate"
            raise FieldError(field, f"with source.rate and plume.depth could give {peak:.3g} "
                             f"kg/m³ (above {MAX_CONCENTRATION:g}, float32 overflows at 3.4e38): "
                             "not a physical release")
        speed, speed_field = _speed_bound(scenario, trusted)
        updates, advection, diffusion = cell_updates(
            workspace.size, fine_cell, speed, self.diffusivity, self.duration)
        if over_limit(updates, MAX_SOLVER_UPDATES):
            field = speed_field if advection >= diffusion else "plume.eddy_diffusivity"
            raise FieldError(field, f"makes the plume solve about {updates:.2g} cell updates "
                             f"(about {updates / SOLVER_UPDATES_PER_S:.2g} s on one core; "
                             f"{limit_text(f'{MAX_SOLVER_UPDATES:.0e}')})")
        if self.scheme == "strang" and self.limiter not in (None, *STRANG_LIMITERS):
            raise FieldError("plume.limiter", "the strang scheme takes van_leer or upwind")
        needs_field = scenario.workspace.land is not None or scenario.flow.kind in (
            "potential", "file")
        if needs_field and self.scheme != "alternating":
            raise FieldError("plume.scheme", "land and non-uniform currents need the "
                             "alternating scheme")
        if scenario.workspace.land is not None and not trusted:
            _check_source_in_water(scenario, fine_cell)
        if scenario.flow.kind == "potential":
            from sourcetrack.site.potential import MAX_POTENTIAL_CELLS

            fine = (size[0] / fine_cell) * (size[1] / fine_cell)
            if over_limit(fine, MAX_POTENTIAL_CELLS):
                raise FieldError("plume.resolution", f"gives {fine:,.0f} solver cells for the "
                                 f"potential-flow solve ({limit_text(f'{MAX_POTENTIAL_CELLS:,}')})"
                                 ": use coarser cells")


def _check_source_in_water(scenario: Scenario, fine_cell: float) -> None:
    """The solver spreads the release over the water cells among the four around the source:
    there must be one (a source in a gap narrower than a solver cell has none)."""
    from sourcetrack.grid import Grid
    from sourcetrack.sim.solver import source_weights
    from sourcetrack.site import load_site

    fine = Grid.for_workspace(scenario.workspace.size, fine_cell)
    land = load_site(scenario).land.mask(fine)
    iys, ixs, _ = source_weights(fine, scenario.source.position)
    if land[iys, ixs].all():
        raise FieldError("source.position", f"has only land cells around it on the "
                         f"{fine_cell:g} m solver grid: move it into open water")


#: Bound of a potential flow's speed over its far field's, for the cost estimate before the
#: solve (round obstacles: 2; a sharp corner is faster still near its tip, then the estimate is
#: low and the solve takes longer than estimated, never longer than its real step rule needs).
POTENTIAL_SPEEDUP_ESTIMATE = 2.0


def _speed_bound(scenario: Scenario, trusted: bool) -> tuple[float, str]:
    """A speed bound for the solver's cost estimate, and the field to blame for it."""
    flow = scenario.flow
    if flow.kind == "file":
        if trusted:
            return 0.0, "flow.file"
        from sourcetrack.site import load_site

        return load_site(scenario).flow.max_speed_m_s(scenario.plume.duration), "flow.file"
    name = "flow.velocity" if flow.velocity is not None else "flow.tidal"
    gain = POTENTIAL_SPEEDUP_ESTIMATE if flow.kind == "potential" else 1.0
    return flow.speed * gain, name


@register_backend
class FiniteVolume:
    """Our finite-volume solver (``sourcetrack.sim.solver``), cached once per scenario."""

    name: ClassVar[str] = "fv"
    stochastic: ClassVar[bool] = False
    Settings: ClassVar[type[PlumeSettings]] = FvPlume

    def key_config(self, scenario: Scenario) -> dict[str, Any]:
        cfg = _base_config(scenario)
        cfg["solver_revision"] = SOLVER_REVISION
        return cfg

    def build(self, scenario: Scenario, rng: np.random.Generator | None) -> PlumeField:
        from sourcetrack.sim.solver import solve_plume

        p = scenario.plume
        assert isinstance(p, FvPlume)
        velocity, field = solver_flow(scenario)
        return solve_plume(
            size_m=scenario.workspace.size, resolution_m=p.resolution,
            source_xy=scenario.source.position, rate_kg_s=scenario.source.rate,
            depth_m=p.depth, diffusivity_m2_s=p.diffusivity,
            velocity_m_s=velocity, duration_s=p.duration,
            output_interval_s=p.output_interval, limiter=p.limiter, scheme=p.scheme,
            refinement=p.refinement, flow=field,
        )


def solver_flow(scenario: Scenario) -> tuple[Any, Any]:
    """What the fv solver moves the tracer with: (velocity_m_s, None) for open water in a
    uniform current (the paper's path: constant, or a function of time for a tide), else
    (None-equivalent, the site's ``FlowField``) for the face-velocity kernels."""
    flow = scenario.flow
    if scenario.workspace.land is None:
        if flow.kind == "uniform":
            return flow.velocity, None
        if flow.kind == "tidal":
            return flow.tidal.velocity_at, None
    from sourcetrack.site import load_site

    return (0.0, 0.0), load_site(scenario).flow


class FramesPlume(PlumeSettings):
    """``plume:`` with ``solver: frames``: where the exported frames are."""

    solver: Literal["frames"] = "frames"
    frames: str = Field(description="ParaView CSV frames (a directory or .tar[.xz]), relative "
                        "to the scenario file")

    def check(self, scenario: Scenario, trusted: bool) -> None:
        super().check(scenario, trusted)
        base_dir = scenario.base_dir
        path = self.path(base_dir)
        if not trusted and not path.exists():
            raise FieldError("plume.frames", f"{path} does not exist")

    def path(self, base_dir: str) -> Path:
        p = Path(self.frames)
        return p if p.is_absolute() else (Path(base_dir) / p).resolve()


@register_backend
class ImportedFrames:
    """The paper's (or any) ParaView CSV frames on the tracker grid, keyed by their content."""

    name: ClassVar[str] = "frames"
    stochastic: ClassVar[bool] = False
    Settings: ClassVar[type[PlumeSettings]] = FramesPlume

    def key_config(self, scenario: Scenario) -> dict[str, Any]:
        cfg = _base_config(scenario)
        frames = _frames_path(scenario)
        plume = cfg["plume"]
        # The data are what they are: the water's diffusivity is only metadata (Bessel's
        # default), and the import grid is the tracker grid.
        for k in ("eddy_diffusivity", "molecular_diffusivity"):
            plume.pop(k, None)
        plume["frames"] = str(frames)
        cfg["workspace"]["cell"] = scenario.workspace.cell
        cfg.update(_frames_fingerprint(frames))
        cfg["source"] = {}  # the data are what they are; the source is only metadata
        return cfg

    def build(self, scenario: Scenario, rng: np.random.Generator | None) -> PlumeField:
        from sourcetrack.sim.frames import import_frames

        p = scenario.plume
        frames = _frames_path(scenario)
        if not frames.exists():
            raise InputError(f"frames path {frames} does not exist", field="plume.frames")
        field = import_frames(frames, size_m=scenario.workspace.size,
                              cell_m=scenario.workspace.cell)
        n_keep = int(np.floor(p.duration / p.output_interval + 1e-9)) + 1
        if field.t[-1] > p.duration + 1e-9:
            field = PlumeField(field.concentration[:n_keep], field.t[:n_keep], field.x, field.y)
        return field


def _frames_path(scenario: Scenario) -> Path:
    plume = scenario.plume
    assert isinstance(plume, FramesPlume)
    return plume.path(scenario.base_dir)


def _frames_fingerprint(path: Path) -> dict[str, Any]:
    """Identify the imported data by content (file bytes, or names and sizes in a directory)."""
    if not path.exists():
        raise InputError(f"frames path {path} does not exist", field="plume.frames")
    h = hashlib.sha256()
    if path.is_dir():
        for f in sorted(path.iterdir()):
            if f.is_file():
                st = f.stat()
                h.update(f"{f.name}:{st.st_size}:{int(st.st_mtime)}\n".encode())
    else:
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return {"frames_digest": h.hexdigest()[:16], "frames_revision": FRAMES_REVISION}
