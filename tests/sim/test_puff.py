"""The puff plume (``plume.solver: puff``): mean field, mass budget, seeds, bad parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sourcetrack import trial as trial_module
from sourcetrack.config import load_scenario, parse_scenario
from sourcetrack.errors import InputError
from sourcetrack.sim import backends
from sourcetrack.sim.oracles import transient_point_source
from sourcetrack.sim.puff import PuffField
from sourcetrack.trial import run_trial
from tests.conftest import SCENARIOS

SOURCE = (2.5, 2.5)
FLOW = (1.2247, 1.2247)
RATE = 100.0


def _puff(**plume) -> object:
    data = load_scenario(SCENARIOS / "a.yaml").resolved()
    data["plume"] = {"solver": "puff", **plume}
    data["tracker"]["max_time"] = 60.0
    return parse_scenario(data)


def test_puff_is_a_registered_stochastic_backend():
    assert "puff" in backends.plume_backends()
    sc = _puff()
    assert backends.backend_for(sc).stochastic
    assert sc.resolved()["plume"]["puff_rate"] == 1.0


def _mean_field_error(mean: np.ndarray, px, py, t_s: float, diffusivity: float) -> float:
    ref = transient_point_source(px, py, t_s, source_xy=SOURCE, rate_kg_s=RATE, depth_m=1.0,
                                 diffusivity_m2_s=diffusivity, velocity_m_s=FLOW)
    return float(np.mean(np.abs(mean - ref) / ref))


def test_ensemble_mean_without_meander_is_the_closed_form_with_the_effective_diffusivity():
    """N = 200 realisations, no meander: each puff's mean is a Gaussian of variance
    σ0² + (γ + 2 K_rw)·age, so the mean field is Hantush's with D = K_rw + γ/2 = 0.5 m²/s.
    Tolerance: mean relative error over 12 probes (20–100 m downstream, 0–6 m off the axis,
    at a whole step, t = 120 s) ≤ 2.5 %; measured ≈ 1.3 %. D off by 20 % gives ≥ 5 %, and
    forgetting the random walk (D = γ/2) ≈ 40 %: both must fail the same tolerance."""
    sc = _puff(duration=120.0, meander_speed=0.0, relative_diffusivity=0.25, growth_rate=0.5,
               initial_radius=0.05)
    ex, ey = FLOW[0] / math.hypot(*FLOW), FLOW[1] / math.hypot(*FLOW)
    probes = [(SOURCE[0] + s * ex - c * ey, SOURCE[1] + s * ey + c * ex)
              for s in (20.0, 40.0, 70.0, 100.0) for c in (0.0, 3.0, 6.0)]
    px = np.array([p[0] for p in probes])
    py = np.array([p[1] for p in probes])
    n, t_s = 200, 120.0
    acc = np.zeros(len(probes))
    for seed in range(n):
        field = backends.realise(sc, seed)
        acc += [field.sample(t_s, x, y) for x, y in probes]
    mean = acc / n
    assert _mean_field_error(mean, px, py, t_s, 0.5) <= 0.025
    for wrong in (0.4, 0.625, 0.25):
        assert _mean_field_error(mean, px, py, t_s, wrong) > 0.025, wrong


def test_the_meander_has_its_rms_speed_in_every_direction():
    """With no random walk and no growth, the first puff's offset from pure advection over its
    first 1.5 s is the meandering current times 1.5 s (T = 20 s: barely decorrelated). Over
    400 realisations its std per component is ``meander_speed`` within 10 % (sampling error
    ≈ 3.5 %), with no mean; without meander the offset is exactly 0."""
    sc = _puff(duration=10.0, relative_diffusivity=0.0, growth_rate=0.0, meander_speed=0.2)
    age = 1.5  # the first puff leaves at 0.5 s
    drift = np.asarray(SOURCE) + age * np.asarray(FLOW)
    offsets = np.array([backends.realise(sc, s).centres(2.0)[0][0] - drift
                        for s in range(400)]) / age
    assert offsets.std(axis=0) == pytest.approx([0.2, 0.2], rel=0.1)
    assert np.all(np.abs(offsets.mean(axis=0)) < 0.03)
    still = _puff(duration=10.0, relative_diffusivity=0.0, growth_rate=0.0, meander_speed=0.0)
    assert np.allclose(backends.realise(still, 0).centres(2.0)[0][0], drift)


@pytest.mark.parametrize("t_s", [37.0, 150.5, 420.0])
def test_mass_in_the_domain_is_what_was_released_less_what_left(t_s):
    sc = _puff(duration=450.0)
    field = backends.realise(sc, 11)
    assert isinstance(field, PuffField)
    # a puff is gone from the first step at which its centre is outside the workspace
    step_t = math.floor(t_s / sc.plume.time_step) * sc.plume.time_step
    centres, _ = field.centres(step_t)
    _, present = field.centres(t_s)
    hx, hy = sc.workspace.half
    inside = (np.abs(centres[:, 0]) <= hx) & (np.abs(centres[:, 1]) <= hy)
    inside = np.concatenate([inside, np.ones(len(present) - len(inside), bool)])  # new puffs
    assert np.array_equal(present, inside)
    released = field.released_mass(t_s)
    assert abs(released - RATE * t_s) <= RATE / sc.plume.puff_rate  # within one puff
    left = np.count_nonzero(~inside) * field.puff_mass_kg
    if t_s > 200:
        assert left > 0  # the test sees puffs leave
    # the concentration itself carries that mass: integrate it over the workspace and a margin
    # wider than the largest puff's cutoff
    margin, cell = 40.0, 1.0
    xs = np.arange(-hx - margin + cell / 2, hx + margin, cell)
    ys = np.arange(-hy - margin + cell / 2, hy + margin, cell)
    integral = field.frame(t_s, xs, ys).sum() * cell * cell * sc.plume.depth
    assert integral == pytest.approx(released - left, rel=1e-4)  # measured ≤ 1.5e-6
    assert field.mass_in_domain(t_s) == pytest.approx(released - left)


def test_frame_and_sample_agree():
    field = backends.realise(_puff(duration=200.0), 3)
    frame = field.frame(150.0)
    for iy, ix in ((25, 50), (30, 60), (40, 70), (10, 10)):
        assert frame[iy, ix] == pytest.approx(field.sample(150.0, field.x[ix], field.y[iy]))
    xy = (field.x[50], field.y[25])
    assert field.sample(150.0, *xy, "bilinear") == field.sample(150.0, *xy, "nearest")
    with pytest.raises(ValueError, match="sampling mode"):
        field.sample(150.0, *xy, "cubic")
    frames = field.to_plume_field(np.array([100.0, 150.0]))
    assert np.allclose(frames.concentration[1], frame, rtol=1e-6, atol=1e-6)


def test_the_field_is_continuous_in_time_and_held_after_the_duration():
    field = backends.realise(_puff(duration=200.0), 5)
    xy = (30.0, 30.0)
    a, b = field.sample(100.0 - 1e-7, *xy), field.sample(100.0 + 1e-7, *xy)
    assert a == pytest.approx(b, rel=1e-4, abs=1e-9)
    assert field.sample(200.0, *xy) == field.sample(900.0, *xy)
    assert field.sample(0.0, *xy) == 0.0 and field.sample(-5.0, *xy) == 0.0


def test_same_seed_same_realisation_different_seed_different():
    sc = _puff(duration=200.0)
    a, b, c = (backends.realise(sc, s) for s in (7, 7, 8))
    assert np.array_equal(a.pos, b.pos)
    probes = [(t, x, x) for t in (60.0, 120.5, 199.0) for x in (20.0, 40.0, 60.0)]
    assert [a.sample(*p) for p in probes] == [b.sample(*p) for p in probes]
    assert not np.array_equal(a.pos, c.pos)
    assert [a.sample(*p) for p in probes] != [c.sample(*p) for p in probes]


class _Recording:
    """A field that passes samples through and remembers them."""

    def __init__(self, field):
        self.field, self.x, self.y, self.reads = field, field.x, field.y, []

    def sample(self, time_s, x_m, y_m, mode="nearest"):
        c = self.field.sample(time_s, x_m, y_m, mode)
        self.reads.append((time_s, x_m, y_m, c))
        return c


def test_every_method_in_a_trial_samples_the_same_realisation(monkeypatch):
    sc = _puff(duration=240.0)
    fields: dict[tuple[str, int], _Recording] = {}
    method = {"name": ""}

    def recording_realise(scenario, seed):
        rec = _Recording(backends.realise(scenario, seed))
        fields[(method["name"], seed)] = rec
        return rec

    monkeypatch.setattr(trial_module, "realise_for_trial", recording_realise)
    for name in ("proposed", "cimb"):
        method["name"] = name
        run_trial(sc, 2, name, 4, None)
    run_trial(sc, 2, "cimb", 5, None)
    one, two, other = fields[("proposed", 4)], fields[("cimb", 4)], fields[("cimb", 5)]
    assert np.array_equal(one.field.pos, two.field.pos)
    assert not np.array_equal(one.field.pos, other.field.pos)
    # every reading either method took is what the other method's field holds there
    for rec, peer in ((one, two), (two, one)):
        assert rec.reads and any(c > 0 for *_, c in rec.reads)
        for t, x, y, c in rec.reads:
            assert peer.field.sample(t, x, y) == c


def test_the_compiled_amplitudes_are_the_step_by_step_recurrence_to_the_bit():
    from sourcetrack.sim.puff import ou_amplitudes

    rng = np.random.default_rng(3)
    rho = math.exp(-1.0 / 20.0)
    amps = np.empty((2, 300, 16))
    amps[:, 0] = rng.standard_normal((2, 16))
    kicks = rng.standard_normal((2, 299, 16)) * math.sqrt(1.0 - rho * rho)
    want = amps.copy()
    for k in range(1, 300):  # the numpy rows the realisation computed before
        want[:, k] = rho * want[:, k - 1] + kicks[:, k - 1]
    ou_amplitudes(amps, kicks, rho)
    assert np.array_equal(amps, want)


def test_a_trials_realisation_is_kept_for_the_next_method(monkeypatch):
    monkeypatch.setattr(backends, "_REALISED", type(backends._REALISED)())
    sc = _puff(duration=200.0)
    first = backends.realise_for_trial(sc, 4)
    assert backends.realise_for_trial(sc, 4) is first
    fresh = backends.realise(sc, 4)
    assert np.array_equal(first.pos, fresh.pos) and np.array_equal(first.exit_step,
                                                                    fresh.exit_step)
    assert backends.realise_for_trial(sc, 5) is not first
    with pytest.raises(ValueError, match="read-only"):
        first.pos[0, 0, 0] = 1.0  # shared by the trials of every method: never written
    assert backends.realise_for_trial(_puff(duration=200.0), 4) is not first  # another object


def test_a_backend_that_does_not_say_its_field_is_reusable_realises_every_trial(monkeypatch):
    """A plug-in's field may hold a state of its own (its own random stream, say)."""
    monkeypatch.setattr(backends, "_REALISED", type(backends._REALISED)())
    monkeypatch.delattr(backends.backend_for(_puff()).__class__, "reusable_realisation")
    sc = _puff(duration=200.0)
    first = backends.realise_for_trial(sc, 4)
    assert backends.realise_for_trial(sc, 4) is not first and first.pos.flags.writeable
    assert not backends._REALISED


def test_only_the_last_realisations_are_kept_within_their_byte_budget(monkeypatch):
    monkeypatch.setattr(backends, "_REALISED", type(backends._REALISED)())
    sc = _puff(duration=200.0)
    a, b = (backends.realise_for_trial(sc, s) for s in (1, 2))
    assert backends.realise_for_trial(sc, 1) is a  # both kept (REALISED_KEPT = 2) ...
    backends.realise_for_trial(sc, 3)
    assert backends.realise_for_trial(sc, 2) is not b  # ... then the oldest used leaves
    one = backends.realise(sc, 1)
    size = sum(v.nbytes for v in vars(one).values() if isinstance(v, np.ndarray))
    monkeypatch.setattr(backends, "REALISED_CACHE_BYTES", size + size // 2)
    c = backends.realise_for_trial(sc, 4)  # the others leave: they would not fit beside it
    assert len(backends._REALISED) == 1 and backends.realise_for_trial(sc, 4) is c
    monkeypatch.setattr(backends, "REALISED_CACHE_BYTES", size - 1)
    big = backends.realise_for_trial(sc, 5)  # larger than the budget: not kept
    assert backends.realise_for_trial(sc, 5) is not big and big.pos.flags.writeable


def test_a_kept_realisation_gives_each_method_the_trial_it_gets_alone(monkeypatch):
    sc = _puff(duration=240.0)
    monkeypatch.setattr(backends, "_REALISED", type(backends._REALISED)())
    shared = [run_trial(sc, 2, name, 4, None) for name in ("proposed", "cimb", "bessel")]
    monkeypatch.setattr(trial_module, "realise_for_trial", backends.realise)  # nothing kept
    alone = [run_trial(sc, 2, name, 4, None) for name in ("proposed", "cimb", "bessel")]
    for x, y in zip(shared, alone, strict=True):
        assert {**x.__dict__, "wall_s": 0} == {**y.__dict__, "wall_s": 0}


@pytest.mark.parametrize(("setting", "value", "field"), [
    ("puff_rate", -1.0, "plume.puff_rate"),
    ("puff_rate", 0.0, "plume.puff_rate"),
    ("puff_rate", 1e4, "plume.puff_rate"),  # bounded work: puffs × steps over the limit
    ("initial_radius", 0.0, "plume.initial_radius"),
    ("growth_rate", -0.1, "plume.growth_rate"),
    ("relative_diffusivity", -0.1, "plume.relative_diffusivity"),
    ("meander_speed", -0.1, "plume.meander_speed"),
    ("meander_length", 2.0, "plume.meander_length"),  # below the 5 m cell
    ("meander_time", 0.0, "plume.meander_time"),
    ("meander_modes", 0, "plume.meander_modes"),
    ("meander_modes", 100_000, "plume.meander_modes"),
    ("meander_modes", True, "plume.meander_modes"),
    ("time_step", 15.0, "plume.time_step"),  # over half the meander time
    ("depth", 0.0, "plume.depth"),
    ("resolution", 2.5, "plume.resolution"),  # an fv setting
])
def test_bad_puff_parameters_are_one_line_errors_naming_the_field(setting, value, field):
    data = _puff().resolved()
    data["plume"][setting] = value
    with pytest.raises(InputError) as err:
        parse_scenario(data, path="t.yaml")
    assert err.value.field == field
    assert "\n" not in str(err.value)


def test_a_negative_source_rate_is_refused_by_the_source():
    data = _puff().resolved()
    data["source"]["rate"] = -2.0
    with pytest.raises(InputError) as err:
        parse_scenario(data)
    assert err.value.field == "source.rate"


@pytest.mark.parametrize("name", ["a", "b", "c"])
def test_the_turbulent_scenarios_are_the_laminar_ones_in_puff_water(name):
    laminar = load_scenario(SCENARIOS / f"{name}.yaml")
    turbulent = load_scenario(SCENARIOS / "turbulent" / f"{name}.yaml")
    assert turbulent.plume.solver == "puff" and turbulent.name == f"{name}_turbulent"
    for section in ("workspace", "source", "flow", "starts"):
        assert getattr(turbulent, section) == getattr(laminar, section), section
    # the boat sees plume ages up to launch + arming + max_time: the puffs are simulated so far
    v = turbulent.vehicle
    assert turbulent.plume.duration >= (v.launch_plume_age + v.arming_delay[1]
                                        + turbulent.tracker.max_time)
    # the shipped values are the model's defaults (docs/puff.md)
    defaults = type(turbulent.plume)(duration=turbulent.plume.duration)
    assert turbulent.plume == defaults
