"""What a campaign runs and how it reaches it: the trial-runner and plume-provider protocols, and
the plain, picklable description of one trial (``TrialSpec``) that a worker receives.

The simulator's runner is ``sourcetrack.trial.SimulatedTrials``; tests bring their own.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from sourcetrack.config import Scenario

TrialFn = Callable[..., Any]


@dataclass(frozen=True)
class TrialSpec:
    """Everything a worker needs to run one trial (plain, picklable data)."""

    key: str
    scenario_data: dict[str, Any]  # Scenario.resolved()
    base_dir: str
    scenario_key: str  # (content key, base_dir) identifies the scenario in worker caches
    variant: str
    scenario: str
    start: int
    method: str
    trial: int
    seed: int


class PlumeProvider(Protocol):
    """How plumes are made (in the parent) and read (in workers); picklable."""

    def key(self, scenario: Scenario) -> str: ...

    def ensure(self, scenario: Scenario, plumes_dir: Path) -> Path | None:
        """The field's file, made if missing; None when there is nothing to prepare (a field
        realised per trial by the runner, e.g. from the trial's seed)."""

    def load(self, path: Path) -> Any: ...

    # Optional: ``reusable(scenario, plumes_dir) -> bool``, whether ``ensure`` would return
    # at once (nothing to make or verify): a study then calls it here instead of on a worker
    # that may still be starting (without it, every plume is ensured on the workers).


class TrialRunner(Protocol):
    """What a campaign runs, and all it knows of it (picklable; workers receive it).

    ``name`` enters every trial key; ``plumes`` makes fields in the parent and reads them in
    workers; ``run`` is the trial itself; ``prepare`` runs once in the parent before workers
    start (e.g. compiling JIT kernels into the on-disk cache). ``sourcetrack.trial.
    SimulatedTrials`` is the simulator's runner; tests bring their own.
    """

    name: str
    plumes: PlumeProvider

    def run(self, scenario: Scenario, start: int, method: str, seed: int, plume: Any,
            log_path: Path | None = None) -> Any: ...

    def prepare(self, methods: list[str]) -> None: ...


class FunctionTrials:
    """A runner from a plain trial function and a plume provider (nothing to prepare)."""

    def __init__(self, trial_fn: TrialFn, plumes: PlumeProvider) -> None:
        self.trial_fn = trial_fn
        self.plumes = plumes
        module = getattr(trial_fn, "__module__", None) or "?"
        qual = getattr(trial_fn, "__qualname__", None) or type(trial_fn).__qualname__
        self.name = f"{module}.{qual}"

    def run(self, scenario: Scenario, start: int, method: str, seed: int, plume: Any,
            log_path: Path | None = None) -> Any:
        return self.trial_fn(scenario, start, method, seed, plume, log_path=log_path)

    def prepare(self, methods: list[str]) -> None:
        return None
