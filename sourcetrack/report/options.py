"""Parsing of the report's ``--alternative LABEL=DIR`` and ``--jobs`` options, kept free of the
analysis imports (pandas, statsmodels, matplotlib) so a mistyped option fails at once, in one
line."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from sourcetrack.errors import InputError

MAIN_LABEL = "main"  # the label of the study being reported in the sensitivity section


def check_label(label: str) -> None:
    """A label is shown in tables and written to sensitivity.csv: one non-empty line."""
    if not label.strip() or any(c in label for c in "\n\r\t"):
        raise InputError(f"bad alternative label {label!r}", field="--alternative")
    if label.strip().lower() == MAIN_LABEL:
        raise InputError(f"the label {MAIN_LABEL!r} is reserved for the main study",
                         field="--alternative")


def check_labels(labels: Sequence[str]) -> None:
    """Every label valid and distinct (rows and CSV labels must say which study they are)."""
    seen: set[str] = set()
    for lab in labels:
        check_label(lab)
        if lab in seen:
            raise InputError(f"alternative label {lab!r} given twice", field="--alternative")
        seen.add(lab)


def parse_alternative(text: str) -> tuple[str, Path]:
    """``LABEL=DIR`` (DIR a study directory or a trials.csv) -> (label, path); InputError if
    the syntax is wrong or DIR does not exist. Only the first ``=`` separates."""
    label, sep, path = str(text).partition("=")
    label, path = label.strip(), path.strip()
    if not sep or not label or not path:
        raise InputError(f"expected LABEL=DIR, got {text!r}", field="--alternative")
    check_label(label)
    p = Path(path)
    if not p.exists():
        raise InputError(f"alternative {label!r}: no such file or directory", path=path)
    return label, p


def check_jobs(jobs: int, field: str = "--jobs") -> int:
    """``jobs`` (a report's worker processes) when it is a whole number >= 1; InputError
    naming ``field`` otherwise."""
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise InputError(f"must be a whole number >= 1, got {jobs!r}", field=field)
    return jobs
