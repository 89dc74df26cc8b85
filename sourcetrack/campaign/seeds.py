"""Trial seeds: a pure function of (root seed, variant, trial index).

The seed never depends on run order, parallelism, backend, resumption or the method, so every
method faces the same random draws (arming delay, drift, sonde noise) in trial k of a variant.
The variant name enters through a SHA-256 digest, never Python's per-process salted ``hash()``.

Changing this derivation silently orphans every stored trial (their content keys include the
seed), which is why a test pins one value.
"""

from __future__ import annotations

import hashlib

import numpy as np

from sourcetrack.errors import InputError

SEED_BITS = 63  # fits a signed 64-bit integer: safe in CSV, JSON, pandas and HDF5 attributes


def variant_code(variant: str) -> int:
    """A stable 64-bit integer for a variant name (first 8 bytes of its SHA-256, big-endian)."""
    return int.from_bytes(hashlib.sha256(variant.encode("utf-8")).digest()[:8], "big")


def trial_seed(root_seed: int, variant: str, trial: int) -> int:
    """Seed of trial ``trial`` (1-based) of ``variant`` under ``root_seed``; a 63-bit int."""
    if root_seed < 0:
        raise InputError(f"must be >= 0, got {root_seed}", field="seed")
    if trial < 1:
        raise ValueError(f"trial indices are 1-based, got {trial}")
    ss = np.random.SeedSequence([int(root_seed), variant_code(variant), int(trial)])
    return int(ss.generate_state(1, dtype=np.uint64)[0]) >> (64 - SEED_BITS)
