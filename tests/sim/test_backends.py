"""Plume backends: the registry, and a stochastic backend realised from the trial seed."""

from __future__ import annotations

import pytest

from sourcetrack.config import load_scenario, parse_scenario, with_overrides
from sourcetrack.errors import InputError
from sourcetrack.sim import backends
from sourcetrack.sim.store import compute_plume, plume_key
from sourcetrack.trial import run_trial
from tests.conftest import SCENARIOS
from tests.plugins import flicker_plume  # noqa: F401 - registers the 'flicker' backend


@pytest.fixture
def flicker():
    data = load_scenario(SCENARIOS / "a.yaml").resolved()
    data["plume"] = {"solver": "flicker", "duration": 600.0}
    data["tracker"]["max_time"] = 5.0
    return parse_scenario(data)


def test_builtin_backends_are_registered():
    assert {"fv", "frames"} <= set(backends.plume_backends())


def test_unknown_solver_names_the_field():
    data = load_scenario(SCENARIOS / "a.yaml").resolved()
    data["plume"]["solver"] = "lbm"
    with pytest.raises(InputError, match="plume.solver"):
        parse_scenario(data)


def test_a_backend_validates_its_own_section(flicker):
    data = flicker.resolved()
    assert data["plume"] == {"solver": "flicker", "eddy_diffusivity": 0.5,
                             "molecular_diffusivity": 4.9e-10, "duration": 600.0,
                             "output_interval": 1.0, "level_max": 0.2}
    for bad, field in (({"level_max": -1}, "plume.level_max"),
                       ({"level_max": 1e4}, "plume.level_max"),
                       ({"resolution": 2.5}, "plume.resolution")):
        with pytest.raises(InputError) as err:
            parse_scenario({**data, "plume": {**data["plume"], **bad}})
        assert err.value.field == field


def test_the_fv_section_refuses_another_backends_settings():
    data = load_scenario(SCENARIOS / "a.yaml").resolved()
    data["plume"]["frames"] = "x.tar.xz"
    with pytest.raises(InputError, match="not a setting of the 'fv' plume backend") as err:
        parse_scenario(data)
    assert err.value.field == "plume.frames"


def test_switching_the_backend_by_override_drops_the_old_backends_settings(tmp_path):
    frames = tmp_path / "frames.tar.xz"
    frames.write_bytes(b"")
    sc = load_scenario(SCENARIOS / "a.yaml")
    other = with_overrides(sc, {"plume.solver": "frames", "plume.frames": str(frames),
                                "plume.duration": 599.0}, path="a.yaml")
    assert other.resolved()["plume"] == {
        "solver": "frames", "eddy_diffusivity": 0.5, "molecular_diffusivity": 4.9e-10,
        "duration": 599.0, "output_interval": 1.0, "frames": str(frames)}
    with pytest.raises(InputError, match="plume.frames"):  # required by the new backend
        with_overrides(sc, {"plume.solver": "frames"}, path="a.yaml")
    with pytest.raises(InputError, match="--set plume.nonsense"):  # still no free-for-all
        with_overrides(sc, {"plume.nonsense": 1}, path="a.yaml")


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


@pytest.mark.parametrize("name", backends.plume_backends())
def test_every_backend_declares_its_section_and_kind(name):
    """Registry-wide: each backend's Settings is a PlumeSettings whose solver is its name."""
    model = backends.settings_model(name)
    assert model.model_fields["solver"].default == name
    cls = backends._BACKENDS.lookup(name)
    assert isinstance(cls.stochastic, bool) and cls.name == name
