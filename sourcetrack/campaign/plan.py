"""The study's cells (method × variant), their seeds and trial keys, and what each still needs.

A cell's trial j has a fixed seed (``seeds.trial_seed``) and a content key (``store.trial_key``)
from the configuration its method's trials depend on, so stored results are found again by any
later run of the same configuration. ``StudyPlan`` re-plans every cell with the sampling rule
(``sampling.plan_cell``) from the outcomes known so far: it is the study's only mutable state.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from sourcetrack.campaign.runner import TrialSpec
from sourcetrack.campaign.sampling import CellPlan, Outcome, SamplingRule, plan_cell
from sourcetrack.campaign.seeds import trial_seed
from sourcetrack.campaign.store import TrialStore, outcome_of, scenario_trial_config, trial_key
from sourcetrack.config import Scenario


class PlanStatus(NamedTuple):
    done: int  # needed trials with an outcome
    total: int  # needed trials so far (the rule adds more as results arrive)
    successes: int
    at_most: int  # trials the study could still comprise


@dataclass
class Cell:
    scenario: Scenario
    start: int
    method: str
    variant: str
    scenario_key: str  # (content key, base_dir): identifies the scenario in worker caches
    seeds: list[int]
    keys: list[str]
    known: dict[int, Outcome] = field(default_factory=dict)
    records: dict[int, dict[str, Any]] = field(default_factory=dict)
    # plan_cell of ``known`` and its needed trials' successes, until the next record
    planned: tuple[CellPlan, int] | None = field(default=None, repr=False, compare=False)


class StudyPlan:
    """Every cell of a study and the records known for it."""

    def __init__(self, scenarios: Sequence[Scenario], methods: Sequence[str],
                 starts: Sequence[int] | None, seed: int, rule: SamplingRule,
                 runner_name: str, plume_keys: dict[str, str]) -> None:
        """``plume_keys``: scenario name → the plume's own content key (it covers what the
        scenario text does not: solver revisions and, for imported frames, the data)."""
        self.rule = rule
        self.cells: list[Cell] = []
        for sc in scenarios:
            sc_key = f"{sc.content_key()}@{sc.base_dir}"
            for k in starts if starts is not None else range(1, len(sc.starts) + 1):
                variant = f"{sc.name}-{k}"
                seeds = [trial_seed(seed, variant, j) for j in range(1, rule.max_trials + 1)]
                for m in methods:
                    config = {**scenario_trial_config(sc, k, m), "plume_key": plume_keys[sc.name]}
                    keys = [trial_key(config, start=k, method=m, trial=j, seed=s,
                                      trial_fn=runner_name)
                            for j, s in enumerate(seeds, start=1)]
                    self.cells.append(Cell(sc, k, m, variant, sc_key, seeds, keys))
        self._resolved: dict[str, dict[str, Any]] = {}  # scenario key -> resolved data
        # ``due``'s running state: the cells a record changed since (all at first), each cell's
        # share of the status, the sums, and the cells (by index) with trials to run
        self._changed: set[int] = set(range(len(self.cells)))
        self._share: list[tuple[int, int, int, int]] = [(0, 0, 0, 0)] * len(self.cells)
        self._sums = (0, 0, 0, 0)
        self._open: set[int] = set()
        self._index = {id(c): i for i, c in enumerate(self.cells)}

    def attach_stored(self, store: TrialStore, retry_errors: bool) -> None:
        """Take every stored record of these trials (errored ones only if not retried)."""
        for cell in self.cells:
            for j, key in enumerate(cell.keys, start=1):
                rec = store.get(key)
                if rec is None or (retry_errors and rec.get("status") != "ok"):
                    continue
                self.record(cell, j, rec)

    def record(self, cell: Cell, j: int, record: dict[str, Any]) -> None:
        cell.known[j] = outcome_of(record)
        cell.records[j] = record
        cell.planned = None
        self._changed.add(self._index[id(cell)])

    def _planned(self, cell: Cell) -> tuple[CellPlan, int]:
        """The cell's plan and the successes among its needed trials: re-planned only after
        a record arrived (a run of many studies asks after every batch of results)."""
        if cell.planned is None:
            p = plan_cell(cell.known, self.rule)
            cell.planned = (p, sum(bool(cell.known.get(j)) for j in p.needed))
        return cell.planned

    def plans(self) -> list[tuple[Cell, CellPlan]]:
        return [(c, self._planned(c)[0]) for c in self.cells]

    def rows(self) -> list[dict[str, Any]]:
        """The records of every needed trial that has one: the rows of ``trials.csv``."""
        return [c.records[j] for c, p in self.plans() for j in p.needed if j in c.records]

    def variants_of(self, scenario: Scenario) -> list[str]:
        first = self.cells[0].method if self.cells else None
        return [c.variant for c in self.cells if c.scenario is scenario and c.method == first]

    def spec(self, cell: Cell, j: int) -> TrialSpec:
        """What a worker needs to run trial ``j`` of ``cell``."""
        data = self._resolved.get(cell.scenario_key)
        if data is None:
            data = self._resolved[cell.scenario_key] = cell.scenario.resolved()
        return TrialSpec(key=cell.keys[j - 1], scenario_data=data,
                         base_dir=cell.scenario.base_dir, scenario_key=cell.scenario_key,
                         variant=cell.variant, scenario=cell.scenario.name, start=cell.start,
                         method=cell.method, trial=j, seed=cell.seeds[j - 1])

    def due(self, inflight: set[str]) -> tuple[list[TrialSpec], PlanStatus]:
        """Specs of the needed trials not yet run nor in flight, and where the study stands.

        It runs after every batch of results (a run of 16 studies: 18,000 times), so only the
        cells a record changed are planned again; the others keep their share of the status,
        and only the cells with trials to run are visited, in the cells' order. A cell whose
        trials are all in flight is not visited again until one of them is recorded: the
        caller takes a key out of ``inflight`` only with its record."""
        total, done, successes, at_most = self._sums
        for i in self._changed:
            c = self.cells[i]
            p, wins = self._planned(c)
            share = (len(p.needed), len(p.needed) - len(p.todo), wins,
                     len(p.needed) if p.complete else self.rule.max_trials)
            old = self._share[i]
            self._share[i] = share
            total += share[0] - old[0]
            done += share[1] - old[1]
            successes += share[2] - old[2]
            at_most += share[3] - old[3]
            if p.todo:
                self._open.add(i)
            else:
                self._open.discard(i)
        self._changed.clear()
        self._sums = (total, done, successes, at_most)
        new: list[TrialSpec] = []
        waiting = []
        for i in sorted(self._open):
            c = self.cells[i]
            ready = [j for j in self._planned(c)[0].todo if c.keys[j - 1] not in inflight]
            if ready:
                new.extend(self.spec(c, j) for j in ready)
            else:  # all in flight: nothing to give until one of them is recorded
                waiting.append(i)
        self._open.difference_update(waiting)
        return new, PlanStatus(done, total, successes, at_most)
