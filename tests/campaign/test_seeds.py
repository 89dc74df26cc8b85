"""Trial seeds: a pure function of (root seed, variant, trial index)."""

from __future__ import annotations

import hashlib
import itertools
import os
import random
import subprocess
import sys

import numpy as np
import pytest

from sourcetrack.campaign.seeds import trial_seed, variant_code
from sourcetrack.errors import InputError

VARIANTS = ["a-1", "a-2", "b-1", "b-2", "c-1", "c-2"]


def test_matches_its_definition():
    code = int.from_bytes(hashlib.sha256(b"b-2").digest()[:8], "big")
    assert variant_code("b-2") == code
    state = np.random.SeedSequence([5, code, 3]).generate_state(1, dtype=np.uint64)[0]
    assert trial_seed(5, "b-2", 3) == int(state) >> 1


def test_pinned_value():
    # Stored trials are keyed by their seed: a silent change here would orphan them all.
    assert trial_seed(0, "a-1", 1) == 1589601426605086359


def test_independent_of_call_order():
    grid = list(itertools.product(range(3), VARIANTS, range(1, 11)))
    forward = {g: trial_seed(*g) for g in grid}
    shuffled = grid[:]
    random.Random(1).shuffle(shuffled)
    assert {g: trial_seed(*g) for g in shuffled} == forward


def test_distinct_and_in_range():
    seeds = [trial_seed(r, v, j) for r in range(3) for v in VARIANTS for j in range(1, 11)]
    assert len(set(seeds)) == len(seeds)
    assert all(0 <= s < 2**63 for s in seeds)


def test_not_salted_by_the_interpreter():
    code = "from sourcetrack.campaign.seeds import trial_seed; print(trial_seed(7, 'c-2', 9))"
    outs = {
        subprocess.run(
            [sys.executable, "-c", code],
            env={**os.environ, "PYTHONHASHSEED": salt},
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        for salt in ("1", "2")
    }
    assert outs == {str(trial_seed(7, "c-2", 9))}


def test_bad_root_seed():
    with pytest.raises(InputError, match="seed: "):
        trial_seed(-1, "a-1", 1)
    with pytest.raises(ValueError):
        trial_seed(0, "a-1", 0)
