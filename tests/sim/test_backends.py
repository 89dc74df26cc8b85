"""Plume backends: the registry, and a stochastic backend realised from the trial seed."""

from __future__ import annotations

import numpy as np
import pytest

from sourcetrack.config import load_scenario, parse_scenario
from sourcetrack.errors import InputError
from sourcetrack.sim import backends
from sourcetrack.sim.plume import PlumeField
from sourcetrack.sim.store import compute_plume, plume_key
from sourcetrack.trial import run_trial
from tests.conftest import SCENARIOS


class Flicker:
    """A stochastic test backend: a uniform field whose level is drawn per realisation."""

    name = "flicker"
    stochastic = True

    def key_config(self, scenario):
        return {"flicker": scenario.source.rate}

    def build(self, scenario, rng):
        level = float(rng.uniform(0.0, 0.2))
        xs = np.array([-1.0, 0.0, 1.0])
        return PlumeField(np.full((2, 3, 3), level, dtype=np.float32), np.array([0.0, 1.0]),
                          xs, xs)


@pytest.fixture
def flicker(monkeypatch):
    monkeypatch.setitem(backends._BACKENDS, "flicker", Flicker)
    data = load_scenario(SCENARIOS / "a.yaml").resolved()
    data["plume"]["solver"] = "flicker"
    data["tracker"]["max_time"] = 5.0
    return parse_scenario(data)


def test_builtin_backends_are_registered():
    assert {"fv", "frames"} <= set(backends.plume_backends())


def test_unknown_solver_names_the_field():
    data = load_scenario(SCENARIOS / "a.yaml").resolved()
    data["plume"]["solver"] = "lbm"
    with pytest.raises(InputError, match="plume.solver"):
        parse_scenario(data)


def test_stochastic_fields_are_realised_from_the_trial_seed(flicker):
    a, b, c = (backends.realise(flicker, s).concentration[0, 0, 0] for s in (7, 7, 8))
    assert a == b and a != c
    with pytest.raises(InputError, match="realised per trial"):
        compute_plume(flicker)
    assert plume_key(flicker)  # still keyed by what determines it


def test_every_method_in_a_trial_faces_the_same_realisation(flicker):
    for seed in (3, 4, 5, 6):
        level = float(backends.realise(flicker, seed).concentration[0, 0, 0])
        hit = level >= flicker.sonde.threshold
        for method in ("proposed", "cimb", "bessel"):
            res = run_trial(flicker, 1, method, seed, None)
            # one probe per update; every probe reads the realised level
            assert res.hits == (res.updates if hit else 0), (method, seed, level)


def test_precomputed_backend_needs_its_field():
    sc = load_scenario(SCENARIOS / "a.yaml")
    with pytest.raises(ValueError, match="needs its field"):
        run_trial(sc, 1, "proposed", 0, None)
