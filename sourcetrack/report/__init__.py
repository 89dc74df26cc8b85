"""Study report: success table, two-way ANOVA (types II/III), Levene, figures, md/html."""

from sourcetrack.report.build import REQUIRED_COLUMNS, build_report

__all__ = ["REQUIRED_COLUMNS", "build_report"]
