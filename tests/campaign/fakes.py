"""Fake trial functions and plumes for the campaign tests.

Module-level, so loky and dask workers import them by reference. Each fake trial is a pure
function of (scenario, start, method, seed). Methods named in ``PATTERNS`` follow a scripted
outcome per trial index (S success, F failure, E raise); the index is recovered from the seed
by trying the (small) root seeds the tests use. ``coin`` is a seeded coin flip.
"""

from __future__ import annotations

import functools
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from sourcetrack.atomic import write_text_atomic
from sourcetrack.campaign.seeds import trial_seed
from sourcetrack.config import Scenario, parse_scenario
from sourcetrack.outcome import TrialResult

PATTERNS = {
    "all": "SSSSSSSSSS",  # 4 successes: stop at 4
    "recover": "SFFSSFFFFF",  # 2 of 4, then a success: stop at 5
    "never": "FFFFFFFFFF",  # never 3: stop at 10
    "late": "FFFFSSSFFF",  # 0 of 4: trials 5, 6, 7 are needed whatever they give
    "explode": "SESSFFFFFF",  # an error in trial 2; still 3 successes in 4
    "errors": "EEEESSSFFF",  # 4 errors: errors are attempts, not successes -> 7 trials
}
METHODS = (*PATTERNS, "coin")
ROOT_SEEDS = range(0, 16)
SLOW_S = 30.0  # the backends kill it long before


# Fake trials return the real result type, so the campaign sees exactly what run_trial gives.
FakeResult = TrialResult


@functools.cache
def _index_of_seed(variant: str) -> dict[int, int]:
    return {trial_seed(root, variant, j): j for root in ROOT_SEEDS for j in range(1, 13)}


def trial_index(variant: str, seed: int) -> int:
    """The trial index a seed belongs to (for the root seeds the tests use)."""
    try:
        return _index_of_seed(variant)[seed]
    except KeyError:
        raise AssertionError(f"seed {seed} is not a test seed") from None


def outcome(scenario: Scenario, start: int, method: str, seed: int) -> str:
    """'S', 'F' or 'E' for this trial."""
    if method == "coin":
        return "S" if np.random.default_rng(seed).random() < 0.5 else "F"
    j = trial_index(f"{scenario.name}-{start}", seed)
    return PATTERNS[method][j - 1]


def fake_trial(
    scenario: Scenario,
    start: int,
    method: str,
    seed: int,
    plume: Any,
    log_path: Path | None = None,
) -> FakeResult:
    assert isinstance(plume, str) and plume.startswith("plume "), plume
    if "FAKE_DIE_AFTER" in os.environ:  # kill -9 stand-in, used in a subprocess with jobs=1
        counter = Path(os.environ["FAKE_COUNTER"])
        n = int(counter.read_text()) + 1 if counter.exists() else 1
        counter.write_text(str(n))
        if n >= int(os.environ["FAKE_DIE_AFTER"]):
            os._exit(9)
    kind = outcome(scenario, start, method, seed)
    if kind == "E":
        raise ValueError(f"boom in {method} (seed {seed})")
    rng = np.random.default_rng([seed, len(method)])
    if log_path is not None:
        Path(log_path).write_bytes(f"log {scenario.name} {start} {method} {seed}".encode())
    x, y = rng.normal(0.0, 20.0, size=2)
    error_m = float(np.hypot(x, y))
    return FakeResult(
        variant=f"{scenario.name}-{start}",
        scenario=scenario.name,
        start=start,
        method=method,
        seed=seed,
        success=kind == "S",
        localised=kind == "S" and error_m <= 10.0,
        hits=int(rng.integers(0, 50)),
        error_m=error_m,
        runtime_s=float(rng.uniform(50, 600)),
        estimate=(float(x), float(y)),
        sci_m=float(rng.uniform(5, 50)),
        updates=int(rng.integers(10, 600)),
        wall_s=float(rng.uniform(0, 1)),  # differs from run to run in reality
    )


def crashing_trial(scenario, start, method, seed, plume, log_path=None):
    """Kills its worker process on trial 2 of method 'crash' (a segfault stand-in)."""
    if method == "crash" and trial_index(f"{scenario.name}-{start}", seed) == 2:
        os._exit(3)
    return fake_trial(scenario, start, "all", seed, plume, log_path)


def slow_trial(scenario, start, method, seed, plume, log_path=None):
    """Trial 1 of method 'slow' hangs for a while (a stuck trial); all else is like 'all'."""
    if method == "slow" and trial_index(f"{scenario.name}-{start}", seed) == 1:
        time.sleep(SLOW_S)
    return fake_trial(scenario, start, "all", seed, plume, log_path)


def exiting_trial(scenario, start, method, seed, plume, log_path=None):
    """Calls sys.exit() on trial 1 (a trial function must not end the study)."""
    if trial_index(f"{scenario.name}-{start}", seed) == 1:
        sys.exit(4)
    return fake_trial(scenario, start, "all", seed, plume, log_path)


def realised_trial(scenario, start, method, seed, plume, log_path=None):
    """A trial whose field is realised inside it (a stochastic backend): it gets no plume."""
    assert plume is None, plume
    return fake_trial(scenario, start, method, seed, "plume realised", log_path)


class Unpicklable:
    """A trial function that cannot be shipped to a worker."""

    def __init__(self):
        self.lock = threading.Lock()

    def __call__(self, *args, **kwargs):
        return fake_trial(*args, **kwargs)


class Interrupt:
    """A trial function raising KeyboardInterrupt on its N-th call in this process (jobs=1)."""

    def __init__(self, after: int):
        self.after = after
        self.calls = 0
        self.__qualname__ = "fake_trial"  # same content keys as fake_trial
        self.__module__ = fake_trial.__module__

    def __call__(self, *args, **kwargs):
        self.calls += 1
        if self.calls >= self.after:
            raise KeyboardInterrupt
        return fake_trial(*args, **kwargs)


class FakePlumes:
    """A 'plume' is a small text file; ensure() calls and load() calls are logged to files."""

    def key(self, scenario: Scenario) -> str:
        return scenario.content_key("workspace", "source", "flow", "plume")

    def ensure(self, scenario: Scenario, plumes_dir: Path) -> Path:
        plumes_dir = Path(plumes_dir)
        plumes_dir.mkdir(parents=True, exist_ok=True)
        path = plumes_dir / f"{self.key(scenario)}.txt"
        with open(plumes_dir / "ensure.log", "a") as fh:
            fh.write(f"{scenario.name}\n")
        if not path.exists():
            write_text_atomic(path, f"plume {scenario.name}")
        return path

    def load(self, path: Path) -> str:
        with open(Path(path).parent / "loads.log", "a") as fh:
            fh.write(f"{os.getpid()} {Path(path).name}\n")
        return Path(path).read_text()


class DecodeKillsAWorker(FakePlumes):
    """The first load in a worker process kills that worker (a plume decode that runs out of
    memory, say); every later load, in any process, works."""

    def __init__(self, marker: Path):
        self.parent_pid = os.getpid()
        self.marker = Path(marker)

    def load(self, path: Path) -> Any:
        if os.getpid() != self.parent_pid and not self.marker.exists():
            self.marker.touch()
            os._exit(3)
        return super().load(path)


class RealisedPlumes(FakePlumes):
    """A provider with nothing to prepare: its fields are realised per trial."""

    def ensure(self, scenario: Scenario, plumes_dir: Path) -> None:
        return None


def scenario(name: str = "t", starts: int = 2, **overrides: Any) -> Scenario:
    data: dict[str, Any] = {
        "name": name,
        "workspace": {"size": [500.0, 250.0], "cell": 5.0},
        "source": {"position": [2.5, 2.5], "rate": 2.5},
        "flow": {"velocity": [1.2247, 1.2247]},
        "starts": [[60.0, 60.0], [120.0, 120.0], [-60.0, 60.0]][:starts],
    }
    for k, v in overrides.items():
        data[k] = v
    return parse_scenario(data)
