"""The progress bar of ``compare`` (rich, on stderr, only on a terminal).

The bar's total is the trials planned so far (the sampling rule adds trials as results arrive);
the line also says at most how many the rule could still ask for, the successes so far and an
estimate of the time left at the current rate for the planned trials.
"""

from __future__ import annotations


class ProgressBar:
    """A rich progress bar on a terminal; silent otherwise."""

    def __init__(self, enabled: bool):
        self._bar = None
        if enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                TextColumn("eta"),
                TimeRemainingColumn(),
                console=Console(stderr=True),
                transient=False,
            )
            self._bar.start()
            self._task = self._bar.add_task("trials", total=None)

    def note(self, text: str) -> None:
        if self._bar is not None:
            self._bar.console.print(text)

    def update(self, done: int, total: int, errors: int, successes: int = 0,
               at_most: int | None = None) -> None:
        """``total``: trials planned now; ``at_most``: planned plus what the rule could add."""
        if self._bar is not None:
            self._bar.update(self._task, completed=done, total=total,
                             description=describe(successes, errors, total, at_most))

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


def plural(n: int, one: str, many: str | None = None) -> str:
    """``1 success``, ``2 successes``: a count with its noun."""
    return f"{n} {one if n == 1 else (many or one + 's')}"


def describe(successes: int, errors: int, planned: int, at_most: int | None) -> str:
    parts = [plural(successes, "success", "successes")]
    if errors:
        parts.append(plural(errors, "error"))
    if at_most is not None and at_most > planned:
        parts.append(f"planned {planned}, at most {at_most}")
    return "trials (" + ", ".join(parts) + ")"
