"""Stop rules: when a search ends, and whether it ended in success.

A rule looks at the session's progress after each update and returns an outcome or None. The
session applies its rules in order; the first that fires ends the search.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

from sourcetrack.trackers.base import SCI


@dataclass(frozen=True)
class Progress:
    """The session's state after an update, as the stop rules see it."""

    updates: int
    hits: int
    t_s: float
    sci: SCI


@dataclass(frozen=True)
class Stop:
    success: bool
    reason: str


class StopRule(Protocol):
    def check(self, progress: Progress) -> Stop | None: ...


@dataclass(frozen=True)
class SciClosed:
    """The paper's rule (docs/method.md §7): success once the wider SCI is at most ``tau_m``.

    ``min_hits`` > 0 refuses to stop before that many above-threshold probes: with no hit, every
    miss points the kernel back at the start and the belief can collapse far from the source.
    """

    tau_m: float
    min_hits: int = 0

    def check(self, progress: Progress) -> Stop | None:
        if progress.sci.width_m <= self.tau_m and progress.hits >= self.min_hits:
            return Stop(True, "sci")
        return None


@dataclass(frozen=True)
class MaxTime:
    """Failure at the last update that fits within ``max_time_s`` (updates every
    ``update_interval_s`` from t = 0)."""

    max_time_s: float
    update_interval_s: float

    @cached_property
    def max_updates(self) -> int:
        return int(math.floor(self.max_time_s / self.update_interval_s + 1e-9)) + 1

    def check(self, progress: Progress) -> Stop | None:
        return Stop(False, "max_time") if progress.updates >= self.max_updates else None
