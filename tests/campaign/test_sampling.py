"""The dynamic sampling rule, against a plain sequential reference."""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sourcetrack.campaign.sampling import SamplingRule, plan_cell, sequential_trials
from sourcetrack.errors import InputError

PAPER = SamplingRule(4, 3, 10)
S, F, E = True, False, None


def reference(outcomes, min_trials=4, min_successes=3, max_trials=10):
    """The paper's rule as written: run 4; while successes < 3 and attempts < 10, one more."""
    ran = list(outcomes[:min_trials])
    while sum(o is True for o in ran) < min_successes and len(ran) < max_trials:
        ran.append(outcomes[len(ran)])
    return len(ran)


@pytest.mark.parametrize(
    ("outcomes", "n"),
    [
        ([S] * 10, 4),  # 4 successes: stop after the first batch
        ([S, S, S, F] + [S] * 6, 4),  # exactly 3 of 4
        ([S, F, F, S, S] + [F] * 5, 5),  # 2 of 4, then recovery at trial 5
        ([F, F, F, F, S, S, S] + [F] * 3, 7),  # 0 of 4: three more, all needed
        ([F] * 10, 10),  # never 3 in 10: stop at the cap
        ([S, S] + [F] * 8, 10),  # 2 successes and then nothing: the cap
        ([F] * 9 + [S], 10),
        ([E, E, E, E, S, S, S] + [F] * 3, 7),  # errors are attempts, not successes
        ([S, E, S, S] + [F] * 6, 4),
    ],
)
def test_sequential_branches(outcomes, n):
    assert sequential_trials(outcomes, PAPER) == n == reference(outcomes)
    plan = plan_cell(dict(enumerate(outcomes, start=1)), PAPER)
    assert plan.complete
    assert plan.needed == tuple(range(1, n + 1))


def test_first_batch_is_dispatched_at_once():
    plan = plan_cell({}, PAPER)
    assert plan.needed == plan.todo == (1, 2, 3, 4)
    assert not plan.complete


def test_definitely_needed_extras():
    # 0 successes in 4: trials 5, 6, 7 are needed whatever they give; 8 is not yet known.
    assert plan_cell({1: F, 2: F, 3: F, 4: F}, PAPER).todo == (5, 6, 7)
    # 2 of 4: only trial 5.
    assert plan_cell({1: S, 2: F, 3: S, 4: F}, PAPER).todo == (5,)
    # Unknown trial 2 counts as a possible success: no extra yet.
    assert plan_cell({1: S, 3: S, 4: F}, PAPER).todo == (2,)


def test_records_beyond_the_rule_are_ignored():
    known = {j: S for j in range(1, 11)}
    assert plan_cell(known, PAPER).needed == (1, 2, 3, 4)


def test_sequence_too_short():
    with pytest.raises(ValueError, match="wants trial 5"):
        sequential_trials([F, F, F, F], PAPER)


@pytest.mark.parametrize(
    ("args", "field"),
    [((0, 3, 10), "min_trials"), ((4, -1, 10), "min_successes"), ((4, 3, 3), "max_trials")],
)
def test_bad_parameters(args, field):
    with pytest.raises(InputError, match=field):
        SamplingRule(*args)


outcome = st.sampled_from([S, F, E])


@settings(max_examples=300, deadline=None)
@given(
    outcomes=st.lists(outcome, min_size=12, max_size=12),
    rule=st.tuples(st.integers(1, 5), st.integers(0, 5), st.integers(0, 6)).map(
        lambda t: SamplingRule(t[0], t[1], t[0] + t[2])
    ),
    order_seed=st.integers(0, 2**32 - 1),
)
def test_parallel_completion_order_never_changes_the_rows(outcomes, rule, order_seed):
    """Dispatch what the plan says, complete in-flight trials in a random order, re-plan:
    never a trial the sequential rule would not run, and the same final set."""
    n_seq = reference(outcomes, rule.min_trials, rule.min_successes, rule.max_trials)
    rng = random.Random(order_seed)
    known: dict[int, bool | None] = {}
    inflight: set[int] = set()
    dispatched: list[int] = []
    while True:
        plan = plan_cell(known, rule)
        assert set(plan.needed) <= set(range(1, n_seq + 1))
        for j in plan.todo:
            if j not in inflight:
                inflight.add(j)
                dispatched.append(j)
        if not inflight:
            break
        j = rng.choice(sorted(inflight))
        inflight.remove(j)
        known[j] = outcomes[j - 1]
    assert plan.complete
    assert plan.needed == tuple(range(1, n_seq + 1))
    assert sorted(dispatched) == list(range(1, n_seq + 1))  # each once, none wasted
