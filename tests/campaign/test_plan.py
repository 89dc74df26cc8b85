"""StudyPlan.due against a slow obviously-correct reference: every cell planned afresh."""

from __future__ import annotations

import random

from sourcetrack.campaign.plan import StudyPlan
from sourcetrack.campaign.sampling import SamplingRule, plan_cell
from tests.campaign import fakes


def _reference(plan: StudyPlan, inflight: set[str]) -> tuple[list[str], tuple[int, ...]]:
    keys, total, done, successes, at_most = [], 0, 0, 0, 0
    for c in plan.cells:
        p = plan_cell(c.known, plan.rule)
        total += len(p.needed)
        done += len(p.needed) - len(p.todo)
        successes += sum(bool(c.known.get(j)) for j in p.needed)
        at_most += len(p.needed) if p.complete else plan.rule.max_trials
        keys += [c.keys[j - 1] for j in p.todo if c.keys[j - 1] not in inflight]
    return keys, (done, total, successes, at_most)


def test_due_replans_only_what_changed_and_agrees_with_planning_every_cell_afresh():
    """Records arrive in a random order (some beyond what the rule needs, as a stale or
    speculative one would) while others are in flight; after each, ``due`` gives the same
    trials, in the same order, and the same status as planning every cell from scratch."""
    rng = random.Random(7)
    rule = SamplingRule(4, 3, 10)
    plan = StudyPlan([fakes.scenario("t", starts=3), fakes.scenario("u", starts=2)],
                     ["all", "slow"], None, 0, rule, "fn", {"t": "k1", "u": "k2"})
    inflight: set[str] = set()
    for step in range(1000):
        specs, status = plan.due(inflight)
        keys, expected = _reference(plan, inflight)
        assert [s.key for s in specs] == keys
        assert tuple(status) == expected
        if status.done == status.total:
            break
        inflight |= {s.key for s in specs if rng.random() < 0.7}
        if step < 300:  # anywhere, also beyond what the rule needs
            cell = rng.choice(plan.cells)
            j = rng.randint(1, rule.max_trials)
        else:  # then what is still to run, until the study is complete
            cell = next(c for c in plan.cells if plan_cell(c.known, rule).todo)
            j = plan_cell(cell.known, rule).todo[0]
        outcome = rng.choice([{"status": "ok", "success": True},
                              {"status": "ok", "success": False}, {"status": "error"}])
        plan.record(cell, j, outcome)
        inflight.discard(cell.keys[j - 1])
    assert status.done == status.total and step > 300
