"""The sweep manifest (``DIR/sweep.json``): defined once, written by the campaign's sweep, read
by the report and the CLI.

A sweep directory holds one study directory per grid point (each with its own ``study.json``,
``trials.csv`` and records) and this file at the top: the grid (each swept field and its
values), the points (their directory, relative to the sweep, and the value of every swept
field), the scenarios, methods, seed and sampling rule shared by every point, and whether the
run finished. Readers validate it here: a damaged or foreign file is one line naming the file
and the field.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from sourcetrack.atomic import write_text_atomic
from sourcetrack.errors import InputError
from sourcetrack.jsonfile import read_json_model

FILE_NAME = "sweep.json"
SCHEMA = 1
SweepStatus = Literal["running", "interrupted", "complete"]


class _Open(BaseModel):
    model_config = ConfigDict(extra="allow", populate_by_name=True)


class GridAxis(_Open):
    field: str = Field(min_length=1)
    values: list[Any] = Field(min_length=1)  # the validated values, as JSON


class GridPoint(_Open):
    name: str = Field(min_length=1)
    dir: str = Field(min_length=1)  # relative to the sweep directory
    values: dict[str, Any]  # swept field -> its value at this point


class SweepManifest(_Open):
    schema_version: int = Field(alias="schema")
    kind: Literal["sweep"] = "sweep"
    status: SweepStatus
    grid: list[GridAxis] = Field(min_length=1)
    points: list[GridPoint] = Field(min_length=1)
    scenarios: list[str] = []
    methods: list[str] = []
    starts: list[int] | None = None
    seed: int = 0
    sampling: dict[str, Any] = {}
    overrides: list[str] = []  # the --set items every point shares
    run: dict[str, Any] = {}
    earlier_runs: list[dict[str, Any]] = []

    def to_json(self) -> str:
        return json.dumps(self.model_dump(mode="json", by_alias=True), indent=2,
                          allow_nan=False) + "\n"


def write_sweep_manifest(path: Path, manifest: SweepManifest) -> None:
    """Atomically: a reader never sees half a manifest."""
    write_text_atomic(Path(path), manifest.to_json())


def build_sweep_manifest(data: dict[str, Any]) -> SweepManifest:
    """Validate what a writer assembled (a writer's mistake is a bug, not bad input)."""
    return SweepManifest.model_validate(data)


def read_sweep_manifest(path: Path) -> SweepManifest:
    """The manifest at ``path``; ``InputError`` naming the file and the field when it is not
    one (or when two points share a directory, or a point misses a swept field)."""
    path = Path(path)
    manifest = read_json_model(path, SweepManifest, "sweep manifest")
    fields = [a.field for a in manifest.grid]
    seen: set[str] = set()
    for i, p in enumerate(manifest.points):
        if p.dir in seen:
            raise InputError(f"directory {p.dir!r} is listed twice", path=str(path),
                             field=f"points.{i}.dir")
        seen.add(p.dir)
        if Path(p.dir).is_absolute() or ".." in Path(p.dir).parts:
            raise InputError(f"directory {p.dir!r} is not inside the sweep", path=str(path),
                             field=f"points.{i}.dir")
        missing = [f for f in fields if f not in p.values]
        if missing:
            raise InputError(f"has no value for {missing[0]}", path=str(path),
                             field=f"points.{i}.values")
    return manifest
