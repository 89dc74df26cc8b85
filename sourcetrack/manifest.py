"""The study manifest (``DIR/study.json``): defined once, written by the campaign, read by the
report and the CLI.

It says what a study directory holds: the resolved scenarios, methods and their labels, the
sampling rule, versions, the run's bookkeeping, whether the run finished (``status``) and how many
trial rows ``trials.csv`` must have (``summary.rows``). Readers validate it here, so a damaged or
foreign file is one line naming the file and the field; fields this version does not know are
kept (a newer writer's additions are not an error).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from sourcetrack.atomic import write_text_atomic
from sourcetrack.jsonfile import read_json_model

FILE_NAME = "study.json"
#: running: a compare is (or was killed while) running; interrupted: Ctrl-C or an error
#: stopped it; complete: every planned trial has a row.
StudyStatus = Literal["running", "interrupted", "complete"]


class _Open(BaseModel):
    model_config = ConfigDict(extra="allow", populate_by_name=True)


class ManifestScenario(_Open):
    name: str
    content_key: str
    base_dir: str
    variants: list[str]
    resolved: dict[str, Any]  # Scenario.resolved(): the whole validated configuration


class StudyTally(_Open):
    rows: int = Field(ge=0)
    ok: int = Field(ge=0)
    errors: int = Field(ge=0)
    successes: int = Field(ge=0)
    localised: int = Field(0, ge=0)
    executed: int = Field(ge=0)
    reused: int = Field(ge=0)


class StudyManifest(_Open):
    schema_version: int = Field(alias="schema")
    status: StudyStatus
    seed: int
    methods: list[str]
    method_labels: dict[str, str] = {}
    starts: list[int] | None = None
    sampling: dict[str, Any] = {}
    retry_errors: bool = False
    trial_fn: str = ""
    versions: dict[str, str] = {}
    scenarios: list[ManifestScenario]
    run: dict[str, Any] = {}
    #: scenario name -> plume file (null: realised per trial by a stochastic backend)
    plumes: dict[str, str | None] = {}
    summary: StudyTally | None = None
    earlier_runs: list[dict[str, Any]] = []

    def to_json(self) -> str:
        return json.dumps(self.to_data(), indent=2, allow_nan=False) + "\n"

    def to_data(self) -> dict[str, Any]:
        """Plain JSON-able data, keys as stored."""
        return self.model_dump(mode="json", by_alias=True, exclude_none=False)


def write_manifest(path: Path, manifest: StudyManifest) -> None:
    """Atomically: a reader never sees half a manifest."""
    write_text_atomic(Path(path), manifest.to_json())


def build_manifest(data: dict[str, Any]) -> StudyManifest:
    """Validate what a writer assembled (a writer's mistake is a bug, not bad input)."""
    return StudyManifest.model_validate(data)


def read_manifest(path: Path) -> StudyManifest:
    """The manifest at ``path``; ``InputError`` naming the file and the field when it is not one."""
    return read_json_model(path, StudyManifest, "study manifest")
