"""The paper's dynamic sampling rule, as a pure function of a cell's stored outcomes.

Per (method, variant) cell: run ``min_trials`` trials; while successes < ``min_successes`` and
attempts < ``max_trials``, run one more. The rule decides trial n+1 from trials 1..n only, so
the final set of trials is that of a sequential run whatever order parallel results arrive in.

An outcome is ``True`` (success), ``False`` (failure) or ``None`` (the trial errored). An
errored trial counts as an attempt (it uses up its trial index and seed, which keeps every cell
finite even when a bug makes every trial raise) but never as a success; it is not a failure
either: success rates are computed over ``ok`` trials only.

``plan_cell`` also works while trials are in flight: an index is *definitely needed* when the
rule would reach it even if every unknown outcome before it were a success (the rule only
wants fewer trials when there are more successes). Those indices can be dispatched at once
without ever producing a trial the sequential rule would not have run.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from sourcetrack.errors import InputError

Outcome = bool | None  # True: success, False: failure, None: error


@dataclass(frozen=True)
class SamplingRule:
    """Dynamic sampling parameters (paper: 4, 3, 10)."""

    min_trials: int = 4
    min_successes: int = 3
    max_trials: int = 10

    def __post_init__(self) -> None:
        if self.min_trials < 1:
            raise InputError(f"must be >= 1, got {self.min_trials}", field="min_trials")
        if self.min_successes < 0:
            raise InputError(f"must be >= 0, got {self.min_successes}", field="min_successes")
        if self.max_trials < self.min_trials:
            raise InputError(
                f"must be >= --min-trials ({self.min_trials}), got {self.max_trials}",
                field="max_trials",
            )

    def wants_more(self, attempts: int, successes: int) -> bool:
        """After ``attempts`` trials with ``successes`` successes: run another one?"""
        if attempts >= self.max_trials:
            return False
        return attempts < self.min_trials or successes < self.min_successes


@dataclass(frozen=True)
class CellPlan:
    """What a cell needs now.

    ``needed``: the definitely needed trial indices (1-based, ascending, contiguous from 1).
    ``todo``: those of them with no known outcome yet. ``complete``: nothing left to run; then
    ``needed`` is exactly the set of trials a sequential run of the rule produces.
    """

    needed: tuple[int, ...]
    todo: tuple[int, ...]

    @property
    def complete(self) -> bool:
        return not self.todo


def plan_cell(known: Mapping[int, Outcome], rule: SamplingRule) -> CellPlan:
    """Definitely needed and still unknown trial indices, given the known outcomes by index.

    Outcomes at indices beyond what the rule needs (stale or speculative records) are ignored.
    """
    needed: list[int] = []
    todo: list[int] = []
    successes = 0  # counting unknown outcomes as successes: the least-demanding assumption
    while rule.wants_more(len(needed), successes):
        j = len(needed) + 1
        needed.append(j)
        if j in known:
            successes += known[j] is True
        else:
            todo.append(j)
            successes += 1
    return CellPlan(tuple(needed), tuple(todo))


def sequential_trials(outcomes: Sequence[Outcome], rule: SamplingRule) -> int:
    """How many of the given outcomes (in trial order) a sequential run would use.

    Raises ``ValueError`` if the sequence is too short for the rule to come to a stop.
    """
    n = successes = 0
    while rule.wants_more(n, successes):
        if n >= len(outcomes):
            raise ValueError(f"the rule wants trial {n + 1} but only {len(outcomes)} were given")
        successes += outcomes[n] is True
        n += 1
    return n
