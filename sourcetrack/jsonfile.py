"""Reading a JSON file that one pydantic model describes (study.json, sweep.json): one place
for the errors that name the file and the field."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TypeVar

from pydantic import BaseModel, ValidationError

from sourcetrack.errors import InputError

_M = TypeVar("_M", bound=BaseModel)


def read_json_model(path: Path, model: type[_M], what: str) -> _M:
    """The JSON file at ``path`` validated as ``model``; ``InputError`` naming the file and the
    field when it is not one (``what``: "study manifest", "sweep manifest", ...)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"not readable JSON ({exc})", path=str(path)) from None
    if not isinstance(data, dict):
        raise InputError(f"is not a {what} (top level is {type(data).__name__})",
                         path=str(path))
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"]) or "(top level)"
        msg = "is required but missing" if err["type"] == "missing" else err["msg"]
        raise InputError(f"is not a {what} of this version: {msg}", path=str(path),
                         field=loc) from None
