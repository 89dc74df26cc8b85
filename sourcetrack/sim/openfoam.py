"""``plume.solver: openfoam``: the paper's CFD solver, run from the scenario (docs/openfoam.md).

The paper's plumes come from OpenFOAM's ``scalarTransportFoam`` (paper §III-A); this backend
writes that case from the scenario, runs it and reads the result into the usual HDF5 layout:

- mesh: one ``blockMesh`` block over the workspace, cells of ``resolution``/``refinement``, one
  cell thick (``depth`` m; front and back ``empty``: a 2-D case);
- flow: the scenario's uniform current as a fixed ``U`` (the face flux ``phi`` follows from it);
  the four sides are open (``inletOutlet``: nothing comes in, the plume leaves freely);
- a site (``workspace.land``, a current varying in space): the land cells are cut out of the
  block (``subsetMesh``), their faces a ``land`` wall (``T`` zero-gradient, ``U`` no-slip), and
  the face flux ``phi`` is written from the site's face velocities on the mesh (the fv solver's
  own discrete field: 0 through land), ``U`` at the cell centres from the same faces; a current
  that varies in time is refused (scalarTransportFoam reads ``U`` and ``phi`` once);
- source: ``scalarSemiImplicitSource`` (``volumeMode absolute``) injecting ``source.rate`` kg/s
  of tracer into the source's cells, spread over the four nearest cell centres by the same
  cloud-in-cell weights as the fv solver (one cell when the source is a cell centre, as in the
  paper's 5 m frames: 100 kg/s into a 1 m thick mesh, docs/calibration.md);
- ``DT`` = ``eddy_diffusivity`` + ``molecular_diffusivity`` (the fv solver's D);
- convection ``Gauss <convection_scheme>`` (TVD, van Leer by default), time ``time_scheme``, a
  fixed step dividing ``output_interval`` with Courant number ≤ ``max_courant``; a frame is
  written every output interval (ASCII) and read back from the time directories while the solver
  runs (each read directory but the last is then deleted, so the disk holds a few frames).

The case directory is kept beside the plume file, ``<plumes>/<name>.openfoam/`` (with
``log.blockMesh`` and ``log.scalarTransportFoam``); it is built under a temporary name and
renamed when the plume is complete, so an interrupted or failed run leaves no half case.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from sourcetrack.config import (
    MAX_CONCENTRATION,
    MAX_PLUME_GB,
    FieldError,
    NotBool,
    PlumeSettings,
    PositiveFloat,
    Scenario,
    limit_text,
    over_limit,
)
from sourcetrack.errors import InputError, WorkError
from sourcetrack.grid import Grid
from sourcetrack.sim.backends import _base_config, register_backend
from sourcetrack.sim.plume import PlumeField

#: Bump when a change of the case this module writes changes the fields it produces.
OPENFOAM_REVISION = 1
#: Bump when a change of the site case (land cut out, ``phi`` from the site) changes its fields;
#: in the key of site cases only (open water in a uniform current: keys unchanged).
OPENFOAM_SITE_REVISION = 1
#: Directory holding ``blockMesh`` and ``scalarTransportFoam``; unset: they are found on PATH.
BIN_ENV = "SOURCETRACK_OPENFOAM_BIN"
#: OpenFOAM's own installation directory (``etc/controlDict``), if not given as WM_PROJECT_DIR.
DEFAULT_PROJECT_DIRS = ("/usr/share/openfoam",)
INSTALL_HINT = ("OpenFOAM is not installed (blockMesh and scalarTransportFoam not found): "
                "apt-get install openfoam (Debian/Ubuntu), or set "
                f"{BIN_ENV} to the directory of its executables")
#: Mesh cells: OpenFOAM holds about 1 kB per cell in this case (218 MB resident at 125 000
#: cells, ~100 MB of it its libraries), so 2·10⁶ cells is about 2 GB.
MAX_OPENFOAM_CELLS = 2_000_000
#: Cell time steps of one run (cells × steps): about 10 min on one core here.
MAX_OPENFOAM_CELL_STEPS = 1.5e9
#: Measured (solver and reader, CPU time): scenario a at 1 m, 125 000 cells × 3 000 steps in
#: 142 s (bench/bench_openfoam.py; 1.8e6/s at 2.5 m, where writing frames weighs more).
OPENFOAM_CELL_STEPS_PER_S = 2.5e6
#: Seconds between looks at the running solver (new frames, Ctrl-C, its end).
POLL_S = 0.2

CONVECTION_SCHEMES = ("vanLeer", "limitedLinear 1", "SuperBee", "MUSCL", "upwind")
TIME_SCHEMES = ("Euler", "backward", "CrankNicolson 0.9")


class OpenfoamPlume(PlumeSettings):
    """``plume:`` with ``solver: openfoam``: the case sourcetrack writes for scalarTransportFoam."""

    solver: Literal["openfoam"] = "openfoam"
    depth: PositiveFloat = Field(1.0, description="m, thickness of the one-cell mesh (the mixed "
                                 "layer); concentration in kg/m³ (as the fv plume)")
    resolution: PositiveFloat = Field(2.5, description="m, output cell (the fv solver's)")
    refinement: Annotated[int, NotBool, Field(ge=1, le=16)] = Field(
        1, description="mesh cells per output cell and axis (output: their block means)")
    convection_scheme: Literal[CONVECTION_SCHEMES] = Field(  # type: ignore[valid-type]
        "vanLeer", description="div(phi,T) Gauss <scheme>: a TVD scheme (upwind: first order)")
    time_scheme: Literal[TIME_SCHEMES] = Field(  # type: ignore[valid-type]
        "Euler", description="ddt scheme (OpenFOAM's scalarTransportFoam tutorials use Euler)")
    max_courant: Annotated[float, Field(gt=0.0, le=1.0)] = Field(
        0.5, description="largest Courant number (|u|+|v|)·Δt/Δx of the fixed time step")

    def check(self, scenario: Scenario, trusted: bool) -> None:
        super().check(scenario, trusted)
        workspace = scenario.workspace
        size = workspace.size
        for axis, length in zip("xy", size, strict=True):
            n = length / self.resolution
            if abs(n - round(n)) > 1e-6:
                raise FieldError("plume.resolution",
                                 f"must divide the workspace size ({length} m along {axis})")
            if round(n) < 10:
                raise FieldError("plume.resolution", f"is too coarse: {length} m along {axis} "
                                 "gives fewer than 10 cells")
        if self.resolution > workspace.cell + 1e-9:
            raise FieldError("plume.resolution", "must not be coarser than workspace.cell")
        _check_steady(scenario, trusted)
        if scenario.workspace.land is not None and not trusted:
            from sourcetrack.sim.backends import _check_source_in_water

            _check_source_in_water(scenario, self.resolution / self.refinement)
        plan = plan_of(scenario, self, trusted=trusted)
        if over_limit(plan.cells, MAX_OPENFOAM_CELLS):
            field = "plume.refinement" if self.refinement > 1 else "plume.resolution"
            raise FieldError(field, f"gives {plan.cells:,} OpenFOAM cells "
                             f"({limit_text(f'{MAX_OPENFOAM_CELLS:,}')}): use coarser cells")
        gigabytes = plan.n_frames * plan.out_cells * 4 / 1e9
        if over_limit(gigabytes, MAX_PLUME_GB):
            raise FieldError(
                "plume.output_interval",
                f"with plume.resolution and plume.duration makes a {gigabytes:.1f} GB plume "
                f"({limit_text(f'{MAX_PLUME_GB:g} GB')}): store fewer frames or use coarser cells")
        peak = scenario.source.rate * self.duration / (plan.mesh_cell_m ** 2 * self.depth)
        if not peak < MAX_CONCENTRATION:
            field = "plume.depth" if self.depth < 1e-3 else "source.rate"
            raise FieldError(field, f"with source.rate and plume.depth could give {peak:.3g} "
                             f"kg/m³ (above {MAX_CONCENTRATION:g}): not a physical release")
        work = plan.cells * plan.n_steps
        if over_limit(work, MAX_OPENFOAM_CELL_STEPS):
            raise FieldError("plume.resolution", f"makes OpenFOAM run {plan.cells:,} cells × "
                             f"{plan.n_steps:,} steps (about "
                             f"{work / OPENFOAM_CELL_STEPS_PER_S:.2g} s on one core; "
                             f"{limit_text(f'{MAX_OPENFOAM_CELL_STEPS:.1e} cell steps')})")


@dataclass(frozen=True)
class CasePlan:
    """The sizes of a run, known before anything is written."""

    nx: int  # mesh cells along x
    ny: int
    refinement: int
    mesh_cell_m: float
    n_frames: int  # output frames, t = 0 .. (n_frames − 1)·interval
    steps_per_frame: int
    delta_t_s: float

    @property
    def cells(self) -> int:
        return self.nx * self.ny

    @property
    def out_cells(self) -> int:
        return self.cells // (self.refinement * self.refinement)

    @property
    def n_steps(self) -> int:
        return (self.n_frames - 1) * self.steps_per_frame


def _check_steady(scenario: Scenario, trusted: bool) -> None:
    """scalarTransportFoam reads ``U`` and ``phi`` once, at the start, and never updates them
    (docs/openfoam.md): a current that varies in time cannot be run, so it is refused."""
    flow = scenario.flow
    unsteady = flow.tidal is not None
    if flow.kind == "file" and not trusted:
        from sourcetrack.site import load_site

        unsteady = not load_site(scenario).flow.steady
    if unsteady:
        what = "a tidal current" if flow.tidal is not None else "a current file with a time axis"
        raise FieldError("flow", f"varies in time ({what}): the openfoam backend needs a steady "
                         "current (flow.velocity, with around_land: potential, or a current file "
                         "without a time axis); use plume.solver: fv")


def uses_site(scenario: Scenario) -> bool:
    """Land or a current that is not one uniform velocity: the site case (land cut out, phi
    from the site's face velocities)."""
    return scenario.workspace.land is not None or scenario.flow.kind != "uniform"


def mesh_grid(scenario: Scenario, p: OpenfoamPlume) -> Grid:
    """The mesh's cells as a grid (the block's cells, x fastest)."""
    return Grid.for_workspace(scenario.workspace.size, p.resolution / p.refinement)


def _speed_estimate(scenario: Scenario, trusted: bool = True) -> float:
    """Bound of |u| + |v| for the cost estimate at validation (the run uses the real faces);
    ``trusted`` as in ``check``: a current file is read for its speed only when not trusted."""
    from sourcetrack.sim.backends import _speed_bound

    flow = scenario.flow
    if flow.kind == "uniform":
        ux, uy = flow.velocity
        return abs(ux) + abs(uy)
    return math.sqrt(2.0) * _speed_bound(scenario, trusted=trusted)[0]


def plan_of(scenario: Scenario, p: OpenfoamPlume, speed_m_s: float | None = None,
            trusted: bool = True) -> CasePlan:
    """Mesh and time steps: the fewest equal steps per output interval within ``max_courant``
    (so every frame is a step's end, written exactly). ``speed_m_s``: the largest |u| + |v| of
    the run's current (default: the uniform current's, or an estimate for a site's)."""
    size = scenario.workspace.size
    cell = p.resolution / p.refinement
    nx, ny = (round(length / p.resolution) * p.refinement for length in size)
    speed = _speed_estimate(scenario, trusted) if speed_m_s is None else speed_m_s
    # Courant number (|u| + |v|) Δt / Δx, as OpenFOAM reports it on a uniform square mesh
    steps = max(1, math.ceil(p.output_interval * speed / (p.max_courant * cell) - 1e-9))
    n_frames = math.floor(p.duration / p.output_interval + 1e-9) + 1
    return CasePlan(nx, ny, p.refinement, cell, n_frames, steps, p.output_interval / steps)


@dataclass(frozen=True)
class Installation:
    block_mesh: str
    solver: str
    project_dir: str
    subset_mesh: str | None = None  # needed only to cut land out of the mesh

    def env(self) -> dict[str, str]:
        """The solver's environment: Debian's executables need only WM_PROJECT_DIR (its
        ``etc/bashrc`` does not source cleanly, docs/openfoam.md)."""
        env = dict(os.environ)
        env["WM_PROJECT_DIR"] = self.project_dir
        return env


def find_installation() -> Installation:
    """OpenFOAM's executables and installation directory, or one line saying how to install it
    (an input error, exit 2: the machine lacks what the scenario asks for)."""
    where = os.environ.get(BIN_ENV)
    found = []
    for exe in ("blockMesh", "scalarTransportFoam"):
        path = shutil.which(exe, path=where) if where is not None else shutil.which(exe)
        if path is None:
            raise InputError(INSTALL_HINT, field="plume.solver")
        found.append(path)
    candidates = [os.environ.get("WM_PROJECT_DIR", ""), *DEFAULT_PROJECT_DIRS]
    bin_dir = Path(found[1]).resolve().parent
    candidates += [str(bin_dir.parent / "share" / "openfoam"), str(bin_dir.parent)]
    subset = shutil.which("subsetMesh", path=str(Path(found[0]).parent))
    for project in candidates:
        if project and (Path(project) / "etc" / "controlDict").is_file():
            return Installation(found[0], found[1], project, subset)
    raise InputError(f"{INSTALL_HINT} (found {found[1]}, but no etc/controlDict of its "
                     "installation: set WM_PROJECT_DIR)", field="plume.solver")


@register_backend
class OpenFoam:
    """OpenFOAM's scalarTransportFoam on a case written from the scenario, cached like fv."""

    name: ClassVar[str] = "openfoam"
    stochastic: ClassVar[bool] = False
    Settings: ClassVar[type[PlumeSettings]] = OpenfoamPlume

    def key_config(self, scenario: Scenario) -> dict[str, Any]:
        cfg = _base_config(scenario)
        cfg["openfoam_revision"] = OPENFOAM_REVISION
        if uses_site(scenario):
            cfg["openfoam_site_revision"] = OPENFOAM_SITE_REVISION
        return cfg

    def build(self, scenario: Scenario, rng: np.random.Generator | None) -> PlumeField:
        from sourcetrack.sim.store import plume_target

        installation = find_installation()  # before anything is written
        target = plume_target()
        if target is None:  # not for the cache (a direct build): the case is thrown away
            with tempfile.TemporaryDirectory(prefix="sourcetrack-openfoam-") as tmp:
                return run_openfoam(scenario, Path(tmp) / "case", installation)
        case_dir = target.with_suffix(".openfoam")
        case_dir.parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=f".{case_dir.name}.", suffix=".tmp",
                                     dir=case_dir.parent))
        umask = os.umask(0)
        os.umask(umask)
        work.chmod(0o777 & ~umask)  # mkdtemp's is private; the case is the user's to read
        try:
            field = run_openfoam(scenario, work, installation,
                                 key_config=self.key_config(scenario))
        except WorkError as exc:  # keep the failed case for its log, under its own name
            failed = case_dir.with_name(case_dir.name + "-failed")
            shutil.rmtree(failed, ignore_errors=True)
            os.replace(work, failed)
            raise WorkError(str(exc).replace(str(work), str(failed))) from None
        except BaseException:
            shutil.rmtree(work, ignore_errors=True)
            raise
        shutil.rmtree(case_dir, ignore_errors=True)
        os.replace(work, case_dir)
        return field


def run_openfoam(scenario: Scenario, case: Path, installation: Installation,
                 key_config: dict[str, Any] | None = None) -> PlumeField:
    """Write the case into ``case``, mesh and run it, and return the frames read back."""
    p = scenario.plume
    assert isinstance(p, OpenfoamPlume)
    site = None
    if uses_site(scenario):
        from sourcetrack.site import load_site

        site = load_site(scenario)
        if not site.flow.steady:  # validation refuses it; a trusted config is checked here
            try:
                _check_steady(scenario, trusted=False)
            except FieldError as exc:
                raise InputError(str(exc), field=exc.field) from None
        grid_m = mesh_grid(scenario, p)
        faces = site.flow.face_velocities_m_s(grid_m, 0.0)
        speed = float(np.max(np.abs(faces[0]), initial=0.0) + np.max(np.abs(faces[1]),
                                                                      initial=0.0))
        plan = plan_of(scenario, p, speed)
    else:
        plan = plan_of(scenario, p)
    files = case_files(scenario, p, plan)
    if site is not None:  # the fields are written for the mesh that is left after the cut
        files = {rel: text for rel, text in files.items() if not rel.startswith("0/")}
    write_files(case, files)
    if key_config is not None:
        (case / "sourcetrack.json").write_text(json.dumps(key_config, indent=1, sort_keys=True))
    env = installation.env()
    _run_logged([installation.block_mesh, "-case", str(case)], case / "log.blockMesh", env)
    cell_index = np.arange(plan.cells)  # full-grid cell (x fastest) of each mesh cell
    if site is not None:
        land = site.land.mask(grid_m)
        if land.any():
            if installation.subset_mesh is None:
                raise InputError(f"{INSTALL_HINT} (subsetMesh, which cuts the land out of the "
                                 "mesh, is missing)", field="plume.solver")
            write_cell_set(case / "constant" / "polyMesh" / "sets" / "water",
                           np.flatnonzero(~land.ravel()))
            _run_logged([installation.subset_mesh, "water", "-patch", "land", "-overwrite",
                         "-case", str(case)], case / "log.subsetMesh", env)
        mesh = read_mesh(case / "constant" / "polyMesh")
        cell_index = mesh.cell_index(grid_m)
        if not np.array_equal(np.sort(cell_index), np.flatnonzero(~land.ravel())):
            raise WorkError(f"{case}: the mesh's cells are not the water cells of the grid")
        write_files(case, site_fields(mesh, grid_m, faces))
    n_mesh = cell_index.size
    fine = np.zeros((plan.n_frames, plan.cells), dtype=np.float32)
    seen = np.zeros(plan.n_frames, dtype=bool)
    seen[0] = True  # t = 0: the initial field, zero

    from sourcetrack.sim.solver import _PROGRESS

    progress = _PROGRESS.get()

    def consume(done: bool) -> None:
        times = _time_dirs(case)
        if not done:
            times = times[:-1]  # the newest may still be being written
        for t_s, path in times:
            k = round(t_s / p.output_interval)
            if 0 < k < plan.n_frames and abs(k * p.output_interval - t_s) <= 1e-6 * max(
                    1.0, p.output_interval):
                fine[k, cell_index] = read_internal_field(path / "T", n_mesh)  # land stays 0
                seen[k] = True
            if k != plan.n_frames - 1:
                shutil.rmtree(path, ignore_errors=True)
        if progress is not None:
            progress(float(seen.mean()))

    log = case / "log.scalarTransportFoam"
    _run_logged([installation.solver, "-case", str(case)], log, env, on_poll=consume)
    if not seen.all():
        missing = np.flatnonzero(~seen)
        raise WorkError(f"scalarTransportFoam wrote no frame at t = "
                        f"{missing[0] * p.output_interval:g} s ({missing.size} missing): see {log}")
    fine = fine.reshape(plan.n_frames, plan.ny, plan.nx)
    grid = Grid.for_workspace(scenario.workspace.size, p.resolution)
    r = plan.refinement
    if r > 1:
        out = fine.reshape(plan.n_frames, grid.ny, r, grid.nx, r).mean(axis=(2, 4),
                                                                       dtype=np.float64)
        fine = out.astype(np.float32)
    t = np.arange(plan.n_frames) * float(p.output_interval)
    attrs: dict[str, Any] = {"openfoam_delta_t_s": plan.delta_t_s, "openfoam_cells": n_mesh}
    if site is not None:
        attrs["openfoam_land_cells"] = plan.cells - n_mesh
    return PlumeField(fine, t, np.array(grid.x), np.array(grid.y), attrs=attrs)


def _run_logged(cmd: list[str], log_path: Path, env: dict[str, str],
                on_poll: Callable[[bool], None] | None = None) -> None:
    """Run ``cmd`` with its output in ``log_path``; ``on_poll(done)`` every POLL_S s and once
    at the end. Any exception here (a Ctrl-C) stops the process before it propagates; a run
    ended by SIGINT is a Ctrl-C; any other failure is one line naming the log."""
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                                stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)
        try:
            while True:
                try:
                    rc = proc.wait(timeout=POLL_S)
                except subprocess.TimeoutExpired:
                    if on_poll is not None:
                        on_poll(False)
                    continue
                break
            if rc == -signal.SIGINT:
                raise KeyboardInterrupt
            if rc != 0:
                raise WorkError(f"{Path(cmd[0]).name} failed (exit {rc}): "
                                f"{_fatal_line(log_path)}; see {log_path}")
            if on_poll is not None:
                on_poll(True)
        finally:
            _stop(proc)


def _die_with_parent() -> None:
    """In the child, before exec (Linux): SIGTERM when sourcetrack dies, however it dies (a
    kill -9 of sourcetrack must not leave OpenFOAM running)."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            ctypes.CDLL(None).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _fatal_line(log_path: Path) -> str:
    """The first line of OpenFOAM's error message in its log (it follows 'FOAM FATAL')."""
    try:
        lines = log_path.read_text(errors="replace").splitlines()
    except OSError:
        return "no log"
    for i, line in enumerate(lines):
        if "FOAM FATAL" in line:
            rest = [s.strip() for s in lines[i + 1:i + 4] if s.strip()]
            return " ".join(rest)[:200] or line.strip()
    tail = [s.strip() for s in lines if s.strip()]
    return tail[-1][:200] if tail else "empty log"


def _time_dirs(case: Path) -> list[tuple[float, Path]]:
    """Time directories after 0 written so far, in time order."""
    out = []
    with contextlib.suppress(FileNotFoundError):
        for entry in os.scandir(case):
            if not entry.is_dir():
                continue
            try:
                t_s = float(entry.name)
            except ValueError:
                continue
            if t_s > 0 and math.isfinite(t_s):
                out.append((t_s, Path(entry.path)))
    return sorted(out)


def read_internal_field(path: Path, n_cells: int) -> np.ndarray:
    """The ``internalField`` of an ASCII volScalarField file (``uniform v`` or
    ``nonuniform List<scalar> n (...)``), as n_cells float64 values."""
    try:
        text = path.read_text(encoding="ascii", errors="replace")
    except OSError as exc:
        raise WorkError(f"{path}: cannot read the field ({exc.strerror or exc})") from None
    start = text.find("internalField")
    if start < 0:
        raise WorkError(f"{path}: no internalField")
    head = text[start + len("internalField"):start + 200].split(None, 2)
    if head and head[0] == "uniform":
        return np.full(n_cells, float(head[1].rstrip(";")))
    if not (len(head) >= 2 and head[0] == "nonuniform" and head[1] == "List<scalar>"):
        raise WorkError(f"{path}: internalField is neither uniform nor an ASCII List<scalar>")
    pos = text.index("List<scalar>", start) + len("List<scalar>")
    open_at = text.find("(", pos)
    try:
        count = int(text[pos:open_at])
    except ValueError:
        raise WorkError(f"{path}: internalField has no list size") from None
    close_at = text.find(")", open_at)
    values = np.fromstring(text[open_at + 1:close_at], sep=" ")  # text mode: not deprecated
    if count != n_cells or values.size != n_cells:
        raise WorkError(f"{path}: internalField has {values.size} values, the mesh "
                        f"{n_cells} cells")
    return values


# ---------------------------------------------------------------------------- the case files

def _header(cls: str, obj: str, location: str | None = None) -> str:
    loc = f" location \"{location}\";" if location else ""
    return (f"FoamFile {{ version 2.0; format ascii; class {cls};{loc} object {obj}; }}\n"
            "// written by sourcetrack (plume.solver: openfoam)\n")


def _vec(x: float, y: float, z: float) -> str:
    return f"({x!r} {y!r} {z!r})"


def case_files(scenario: Scenario, p: OpenfoamPlume, plan: CasePlan) -> dict[str, str]:
    """Every file of the case (path relative to the case: its text)."""
    from sourcetrack.sim.solver import source_weights

    w_m, h_m = scenario.workspace.size
    x0, y0, x1, y1, z1 = -w_m / 2, -h_m / 2, w_m / 2, h_m / 2, p.depth
    ux, uy = scenario.flow.velocity if scenario.flow.kind == "uniform" else (0.0, 0.0)
    verts = " ".join(_vec(*v) for v in ((x0, y0, 0.0), (x1, y0, 0.0), (x1, y1, 0.0),
                                        (x0, y1, 0.0), (x0, y0, z1), (x1, y0, z1),
                                        (x1, y1, z1), (x0, y1, z1)))
    # a site's land: a `land` wall, empty here; subsetMesh moves the faces of the cut into it
    land_patch = "  land { type wall; faces (); }\n" if uses_site(scenario) else ""
    block_mesh = (
        _header("dictionary", "blockMeshDict", "system")
        + "convertToMeters 1;\n"
        f"vertices ( {verts} );\n"
        f"blocks ( hex (0 1 2 3 4 5 6 7) ({plan.nx} {plan.ny} 1) simpleGrading (1 1 1) );\n"
        "edges ();\n"
        "boundary (\n"
        "  sides { type patch; faces ( (0 4 7 3) (1 2 6 5) (0 1 5 4) (3 7 6 2) ); }\n"
        + land_patch
        + "  frontAndBack { type empty; faces ( (0 3 2 1) (4 5 6 7) ); }\n"
        ");\nmergePatchPairs ();\n")
    end_time = (plan.n_frames - 1) * p.output_interval
    control = (
        _header("dictionary", "controlDict", "system")
        + "application scalarTransportFoam;\nstartFrom startTime;\nstartTime 0;\n"
        f"stopAt endTime;\nendTime {end_time!r};\ndeltaT {plan.delta_t_s!r};\n"
        # every field (T, U, phi) only at the end; the frames: T alone, every output interval
        # (writing U and phi too made a 5 m run 1.7 × slower)
        f"writeControl timeStep;\nwriteInterval {max(plan.n_steps, 1)};\npurgeWrite 0;\n"
        "writeFormat ascii;\nwritePrecision 9;\nwriteCompression off;\n"
        "timeFormat general;\ntimePrecision 12;\nrunTimeModifiable false;\n"
        "functions { frames { type writeObjects; libs (\"libutilityFunctionObjects.so\"); "
        "objects (T); writeOption anyWrite; writeControl timeStep; "
        f"writeInterval {plan.steps_per_frame}; }} }}\n")
    schemes = (
        _header("dictionary", "fvSchemes", "system")
        + f"ddtSchemes {{ default {p.time_scheme}; }}\n"
        "gradSchemes { default Gauss linear; }\n"
        f"divSchemes {{ default none; div(phi,T) Gauss {p.convection_scheme}; }}\n"
        "laplacianSchemes { default Gauss linear corrected; }\n"
        "interpolationSchemes { default linear; }\n"
        "snGradSchemes { default corrected; }\n")
    solution = (
        _header("dictionary", "fvSolution", "system")
        + "solvers { T { solver PBiCGStab; preconditioner DILU; tolerance 1e-12; relTol 0; } }\n"
        "SIMPLE { nNonOrthogonalCorrectors 0; }\n")
    grid = Grid.for_workspace(scenario.workspace.size, plan.mesh_cell_m)
    if scenario.workspace.land is not None:  # the water cells among the four, as fv
        from sourcetrack.sim.solver import water_source_weights
        from sourcetrack.site import load_site

        iys, ixs, weights = water_source_weights(grid, scenario.source.position,
                                                 load_site(scenario).land.mask(grid))
    else:
        iys, ixs, weights = source_weights(grid, scenario.source.position)
    sources = []
    for n, (iy, ix, w) in enumerate(zip(iys, ixs, weights, strict=True)):
        centre = _vec(float(grid.x[ix]), float(grid.y[iy]), z1 / 2)
        rate = float(scenario.source.rate * w)
        sources.append(
            f"source{n} {{ type scalarSemiImplicitSource; active yes; selectionMode points; "
            f"points ({centre}); volumeMode absolute; "
            f"injectionRateSuSp {{ T ({rate!r} 0); }} }}\n")
    options = _header("dictionary", "fvOptions", "system") + "".join(sources)
    transport = (_header("dictionary", "transportProperties", "constant")
                 + f"DT DT [0 2 -1 0 0 0 0] {p.diffusivity!r};\n")
    tracer = (_header("volScalarField", "T", "0")
              + "dimensions [1 -3 0 0 0 0 0];\ninternalField uniform 0;\n"
              "boundaryField {\n"
              "  sides { type inletOutlet; inletValue uniform 0; value uniform 0; }\n"
              "  frontAndBack { type empty; }\n}\n")
    u = _vec(float(ux), float(uy), 0.0)
    velocity = (_header("volVectorField", "U", "0")
                + f"dimensions [0 1 -1 0 0 0 0];\ninternalField uniform {u};\n"
                "boundaryField {\n"
                f"  sides {{ type fixedValue; value uniform {u}; }}\n"
                "  frontAndBack { type empty; }\n}\n")
    return {"system/blockMeshDict": block_mesh, "system/controlDict": control,
            "system/fvSchemes": schemes, "system/fvSolution": solution,
            "system/fvOptions": options, "constant/transportProperties": transport,
            "0/T": tracer, "0/U": velocity}


def write_files(case: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        path = case / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="ascii")


# ---------------------------------------------------------------------- the site's mesh

def write_cell_set(path: Path, cells: np.ndarray) -> None:
    """A ``cellSet`` file (the cells subsetMesh keeps)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    body = "\n".join(map(str, cells.tolist()))
    path.write_text(_header("cellSet", path.name, "constant/polyMesh/sets")
                    + f"{cells.size}\n(\n{body}\n)\n", encoding="ascii")


def _list_body(path: Path) -> tuple[int, str]:
    """The size and the text between the outer parentheses of an ASCII OpenFOAM list file."""
    try:
        text = path.read_text(encoding="ascii", errors="replace")
    except OSError as exc:
        raise WorkError(f"{path}: cannot read the mesh ({exc.strerror or exc})") from None
    head = text.find("FoamFile")
    pos = text.find("}", head) + 1 if head >= 0 else 0
    open_at = text.find("(", pos)
    close_at = text.rfind(")")
    lines = [ln.split("//")[0].strip() for ln in text[pos:open_at].splitlines()]
    try:
        count = int([ln for ln in lines if ln][-1])
    except (IndexError, ValueError):
        raise WorkError(f"{path}: not an ASCII list") from None
    return count, text[open_at + 1:close_at]


def _numbers(path: Path, per_item: int, what: type) -> np.ndarray:
    count, body = _list_body(path)
    values = np.fromstring(body.replace("(", " ").replace(")", " "), sep=" ")
    if values.size != count * per_item:
        raise WorkError(f"{path}: {values.size} numbers for {count} entries")
    return values.astype(what).reshape(count, per_item) if per_item > 1 else values.astype(what)


@dataclass(frozen=True)
class Mesh:
    """What the site case needs of an OpenFOAM mesh (read from its ASCII polyMesh)."""

    face_centres: np.ndarray  # [n_faces, 3]
    face_areas: np.ndarray  # [n_faces, 3], area vectors out of the owner
    owner: np.ndarray
    neighbour: np.ndarray
    n_internal: int
    n_cells: int
    patches: dict[str, tuple[int, int]]  # name: (start face, n faces)

    def cell_centres(self) -> np.ndarray:
        """Centroids of the hexahedra: the mean of their six face centres."""
        total = np.zeros((self.n_cells, 3))
        np.add.at(total, self.owner, self.face_centres)
        np.add.at(total, self.neighbour, self.face_centres[:self.n_internal])
        count = np.bincount(self.owner, minlength=self.n_cells) + np.bincount(
            self.neighbour, minlength=self.n_cells)
        return total / count[:, None]

    def cell_index(self, grid: Grid) -> np.ndarray:
        """The cell of ``grid`` (flat, x fastest) each mesh cell is, by its centre's position."""
        c = self.cell_centres()
        ix = np.floor((c[:, 0] - grid.x0) / grid.cell_m).astype(np.int64)
        iy = np.floor((c[:, 1] - grid.y0) / grid.cell_m).astype(np.int64)
        if ix.min() < 0 or iy.min() < 0 or ix.max() >= grid.nx or iy.max() >= grid.ny:
            raise WorkError("the OpenFOAM mesh has cells outside the workspace")
        return iy * grid.nx + ix


def read_mesh(poly_mesh: Path) -> Mesh:
    """The ASCII polyMesh blockMesh (and subsetMesh) wrote: quadrilateral faces only."""
    points = _numbers(poly_mesh / "points", 3, float)
    faces = _numbers(poly_mesh / "faces", 5, np.int64)
    if not np.all(faces[:, 0] == 4):
        raise WorkError(f"{poly_mesh / 'faces'}: not a mesh of quadrilaterals")
    quad = points[faces[:, 1:]]  # [n_faces, 4, 3]
    centres = quad.mean(axis=1)
    areas = 0.5 * np.cross(quad[:, 2] - quad[:, 0], quad[:, 3] - quad[:, 1])
    owner = _numbers(poly_mesh / "owner", 1, np.int64)
    neighbour = _numbers(poly_mesh / "neighbour", 1, np.int64)
    try:
        text = (poly_mesh / "boundary").read_text(encoding="ascii", errors="replace")
    except OSError as exc:
        raise WorkError(f"{poly_mesh / 'boundary'}: cannot read the mesh "
                        f"({exc.strerror or exc})") from None
    patches = {m.group(1): (int(m.group(3)), int(m.group(2))) for m in re.finditer(
        r"(\w+)\s*\{[^}]*?nFaces\s+(\d+);[^}]*?startFace\s+(\d+);", text)}
    return Mesh(centres, areas, owner, neighbour, int(neighbour.size), int(owner.max()) + 1,
                patches)


def _face_flux(mesh: Mesh, grid: Grid, faces: tuple[np.ndarray, np.ndarray],
               first: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The flux (m³/s, out of the owner) and the normal velocity of faces first..first+count:
    the site's face velocity on the x or y face of ``grid`` each mesh face is."""
    fx, fy = faces
    c = mesh.face_centres[first:first + count]
    a = mesh.face_areas[first:first + count]
    along_x = np.abs(a[:, 0]) >= np.abs(a[:, 1])
    u = np.zeros(count)
    ix = np.rint((c[:, 0] - grid.x0) / grid.cell_m).astype(np.int64)
    jy = np.floor((c[:, 1] - grid.y0) / grid.cell_m).astype(np.int64)
    u[along_x] = fx[jy[along_x], ix[along_x]]
    ix = np.floor((c[:, 0] - grid.x0) / grid.cell_m).astype(np.int64)
    jy = np.rint((c[:, 1] - grid.y0) / grid.cell_m).astype(np.int64)
    u[~along_x] = fy[jy[~along_x], ix[~along_x]]
    return u * np.where(along_x, a[:, 0], a[:, 1]), u


def _scalars(values: np.ndarray) -> str:
    return f"nonuniform List<scalar> {values.size}\n(\n" + "\n".join(
        map(repr, values.tolist())) + "\n)"


def _vectors(u: np.ndarray, v: np.ndarray) -> str:
    rows = "\n".join(f"({a!r} {b!r} 0)" for a, b in zip(u.tolist(), v.tolist(), strict=True))
    return f"nonuniform List<vector> {u.size}\n(\n{rows}\n)"


def site_fields(mesh: Mesh, grid: Grid, faces: tuple[np.ndarray, np.ndarray]) -> dict[str, str]:
    """``0/T``, ``0/U`` and ``0/phi`` of the site case. ``phi`` is the site's face velocity
    times the face area on every face (0 through land: the discrete field the fv solver moves
    the tracer with, divergence-free for a potential flow); scalarTransportFoam reads it rather
    than interpolating ``U``. ``U`` (written for ParaView and the ``inletOutlet`` sides, not
    used for the transport): at a cell centre the mean of its faces' normal velocities, on a
    side face its normal velocity and the tangential one of its cell."""
    fx, fy = faces
    cell_u = 0.5 * (fx[:, :-1] + fx[:, 1:]).ravel()
    cell_v = 0.5 * (fy[:-1] + fy[1:]).ravel()
    index = mesh.cell_index(grid)
    u_c, v_c = cell_u[index], cell_v[index]
    phi_internal, _ = _face_flux(mesh, grid, faces, 0, mesh.n_internal)
    boundary_phi, boundary_u = [], []
    for name in ("sides", "land"):
        if name not in mesh.patches:
            continue
        start, count = mesh.patches[name]
        flux, normal = _face_flux(mesh, grid, faces, start, count)
        if name == "land":
            flux = np.zeros(count)  # closed (the site's land faces are 0 already)
        boundary_phi.append(f"  {name} {{ type calculated; value {_scalars(flux)}; }}\n")
        if name == "sides":
            owner = mesh.owner[start:start + count]
            along_x = np.abs(mesh.face_areas[start:start + count, 0]) >= np.abs(
                mesh.face_areas[start:start + count, 1])
            bu = np.where(along_x, normal, u_c[owner])
            bv = np.where(along_x, v_c[owner], normal)
            boundary_u.append(f"  sides {{ type fixedValue; value {_vectors(bu, bv)}; }}\n")
        else:
            boundary_u.append("  land { type noSlip; }\n")
    land_t = "  land { type zeroGradient; }\n" if "land" in mesh.patches else ""
    tracer = (_header("volScalarField", "T", "0")
              + "dimensions [1 -3 0 0 0 0 0];\ninternalField uniform 0;\n"
              "boundaryField {\n"
              "  sides { type inletOutlet; inletValue uniform 0; value uniform 0; }\n"
              + land_t + "  frontAndBack { type empty; }\n}\n")
    velocity = (_header("volVectorField", "U", "0")
                + f"dimensions [0 1 -1 0 0 0 0];\ninternalField {_vectors(u_c, v_c)};\n"
                "boundaryField {\n" + "".join(boundary_u) + "  frontAndBack { type empty; }\n}\n")
    phi = (_header("surfaceScalarField", "phi", "0")
           + f"dimensions [0 3 -1 0 0 0 0];\ninternalField {_scalars(phi_internal)};\n"
           "boundaryField {\n" + "".join(boundary_phi)
           + "  frontAndBack { type empty; value nonuniform List<scalar> 0(); }\n}\n")
    return {"0/T": tracer, "0/U": velocity, "0/phi": phi}


def installed() -> bool:
    """OpenFOAM can be run here (the tests skip without it)."""
    try:
        find_installation()
    except InputError:
        return False
    return True
