"""Study report: success table, two-way ANOVA (types II/III), Levene, figures, md/html,
and the sensitivity section comparing named alternative studies.

The analysis modules are imported on first use, so ``sourcetrack.report.options`` (the CLI's
option parsing) stays light."""

from __future__ import annotations

from typing import Any

__all__ = ["REQUIRED_COLUMNS", "build_report"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from sourcetrack.report import build

        return getattr(build, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
