"""Plume backends: where a concentration field comes from, found by ``plume.solver``.

A backend says what determines its field (``key_config``, hashed into the cache key and every
trial key), whether the field is a fixed precomputed one (cached as HDF5 by
``sourcetrack.sim.store``) or ``stochastic`` (realised per trial from the trial's seed, so every
method in trial k of a variant faces the same realisation), and builds it. Adding a backend is
one class with ``@register_backend``: ``fv`` (our solver) and ``frames`` (imported ParaView /
OpenFOAM exports) are the built-ins.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any, ClassVar, Protocol

import numpy as np

from sourcetrack.config import Scenario
from sourcetrack.errors import InputError
from sourcetrack.registry import Registry
from sourcetrack.sim.plume import PlumeField

# Bump when a change of the solver or importer changes the fields it produces.
SOLVER_REVISION = 2
FRAMES_REVISION = 1
#: Stream of a trial's seed that realises a stochastic plume (the boat and sonde use others).
PLUME_STREAM = 0x9E37


class ConcentrationField(Protocol):
    """What the sonde (``sample``) and the figures (``x``, ``y``, ``frame_index``,
    ``concentration``) need of a field."""

    x: np.ndarray
    y: np.ndarray

    def sample(self, time_s: float, x_m: float, y_m: float, mode: str = "nearest") -> float: ...


class PlumeBackend(Protocol):
    name: ClassVar[str]
    stochastic: ClassVar[bool]

    def key_config(self, scenario: Scenario) -> dict[str, Any]:
        """Everything that determines the field (JSON-able)."""

    def build(self, scenario: Scenario, rng: np.random.Generator | None) -> PlumeField:
        """The field; ``rng`` is given (and only then used) for a stochastic backend."""


_BACKENDS = Registry("plume backend", "plume backends", field="plume.solver")
register_backend = _BACKENDS.register


def plume_backends() -> list[str]:
    return _BACKENDS.names()


def backend_for(scenario: Scenario) -> PlumeBackend:
    return _BACKENDS.lookup(scenario.plume.solver)()


def realise(scenario: Scenario, trial_seed: int) -> PlumeField:
    """The field of one trial of a stochastic backend, from the trial's seed alone."""
    rng = np.random.default_rng(np.random.SeedSequence([int(trial_seed), PLUME_STREAM]))
    return backend_for(scenario).build(scenario, rng)


def _base_config(scenario: Scenario) -> dict[str, Any]:
    data = scenario.resolved()
    return {"workspace": {"size": data["workspace"]["size"]}, "source": data["source"],
            "flow": data["flow"], "plume": dict(data["plume"])}


@register_backend
class FiniteVolume:
    """Our finite-volume solver (``sourcetrack.sim.solver``), cached once per scenario."""

    name: ClassVar[str] = "fv"
    stochastic: ClassVar[bool] = False

    def key_config(self, scenario: Scenario) -> dict[str, Any]:
        cfg = _base_config(scenario)
        cfg["plume"].pop("frames", None)
        cfg["solver_revision"] = SOLVER_REVISION
        return cfg

    def build(self, scenario: Scenario, rng: np.random.Generator | None) -> PlumeField:
        from sourcetrack.sim.solver import solve_plume

        p = scenario.plume
        return solve_plume(
            size_m=scenario.workspace.size, resolution_m=p.resolution,
            source_xy=scenario.source.position, rate_kg_s=scenario.source.rate,
            depth_m=p.depth, diffusivity_m2_s=p.diffusivity,
            velocity_m_s=scenario.flow.velocity, duration_s=p.duration,
            output_interval_s=p.output_interval, limiter=p.limiter, scheme=p.scheme,
            refinement=p.refinement,
        )


@register_backend
class ImportedFrames:
    """The paper's (or any) ParaView CSV frames on the tracker grid, keyed by their content."""

    name: ClassVar[str] = "frames"
    stochastic: ClassVar[bool] = False

    def key_config(self, scenario: Scenario) -> dict[str, Any]:
        cfg = _base_config(scenario)
        frames = scenario.frames_path()
        assert frames is not None
        plume = cfg["plume"]
        # The import grid is the paper's 5 m tracker grid; solver settings do not apply.
        for k in ("eddy_diffusivity", "molecular_diffusivity", "resolution", "limiter", "scheme",
                  "refinement"):
            plume.pop(k, None)
        plume["frames"] = str(frames)
        cfg["workspace"]["cell"] = scenario.workspace.cell
        cfg.update(_frames_fingerprint(frames))
        cfg["source"] = {}  # the data are what they are; the source is only metadata
        return cfg

    def build(self, scenario: Scenario, rng: np.random.Generator | None) -> PlumeField:
        from sourcetrack.sim.frames import import_frames

        p = scenario.plume
        frames = scenario.frames_path()
        assert frames is not None
        if not frames.exists():
            raise InputError(f"frames path {frames} does not exist", field="plume.frames")
        field = import_frames(frames, size_m=scenario.workspace.size,
                              cell_m=scenario.workspace.cell)
        n_keep = int(np.floor(p.duration / p.output_interval + 1e-9)) + 1
        if field.t[-1] > p.duration + 1e-9:
            field = PlumeField(field.concentration[:n_keep], field.t[:n_keep], field.x, field.y)
        return field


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
