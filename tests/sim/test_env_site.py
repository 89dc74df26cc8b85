"""The environment on a site: each observation carries the current at the probe's position and
plume time; open water with one constant current keeps the scenario's vector."""

from __future__ import annotations

import numpy as np
import pytest

from sourcetrack.config import load_scenario
from sourcetrack.sim.env import SiteSampler, SurveyEnv
from sourcetrack.site import load_site
from tests.conftest import SCENARIOS
from tests.site.files import scenario_file, write_currents


class Still:
    """A plume that is nothing anywhere (the flow is what is checked)."""

    def concentration(self, t_s, x, y):
        return 0.0

    def __getattr__(self, name):
        raise AttributeError(name)


def _sheared(tmp_path):
    """u grows eastwards, v northwards: a current that differs at every probe."""
    x = np.arange(-110.0, 110.1, 10.0)
    y = np.arange(-60.0, 60.1, 10.0)
    xx, yy = np.meshgrid(x, y)
    write_currents(tmp_path / "c.nc", 0.5 + 0.004 * xx, 0.002 * yy, x=x, y=y)
    return load_scenario(scenario_file(tmp_path, flow={"file": "c.nc"}))


def test_observations_carry_the_local_current(tmp_path):
    pytest.importorskip("xarray")
    sc = _sheared(tmp_path)
    from sourcetrack.sim.store import ensure_plume, load_plume

    plume = load_plume(ensure_plume(sc, tmp_path / "plumes"))
    env = SurveyEnv(sc, plume, sc.update_interval_s)
    obs = env.reset(3, sc.start(1))
    flow = load_site(sc).flow
    seen = set()
    for k in range(20):
        t = env.launch.plume_t0_s + obs.probe_t_s
        u, v = flow.velocity_m_s(t, *obs.position_xy)
        assert obs.flow_velocity == (float(u), float(v))
        seen.add(obs.flow_velocity)
        obs = env.step((-60.0, 0.0) if k < 10 else (40.0, -30.0))
    assert len(seen) > 10  # it changed as the boat moved


def test_open_water_keeps_the_scenarios_vector():
    sc = load_scenario(SCENARIOS / "a.yaml")
    assert SiteSampler.for_scenario(sc) is None
    env = SurveyEnv(sc, Still(), sc.update_interval_s)
    assert env.flow_velocity == tuple(float(v) for v in sc.flow.velocity)


def test_the_land_test_is_exact_at_the_shore():
    sc = load_scenario(SCENARIOS / "site" / "harbour.yaml")
    sampler = SiteSampler(sc)
    land = load_site(sc).land
    rng = np.random.default_rng(0)
    # points within a metre of the breakwater's south face (y = -5) and of the quay (y = -75)
    xs = rng.uniform(-99.0, 79.0, 400)
    ys = np.concatenate([rng.uniform(-6.0, -4.0, 200), rng.uniform(-76.0, -74.0, 200)])
    for x, y in zip(xs, ys, strict=True):
        assert sampler.is_land(x, y) == bool(land.contains(x, y))


@pytest.mark.parametrize("flow", [None, {"velocity": [-0.5, 0.1], "around_land": "potential"}])
def test_the_scalar_current_lookup_is_the_fields_own(flow):
    """The boat's per-sub-step look-up gives the potential flow's own numbers, bit for bit
    (the harbour's tidal far field, and a steady one)."""
    from sourcetrack.config import with_overrides

    sc = load_scenario(SCENARIOS / "site" / "harbour.yaml")
    if flow is not None:
        sc = with_overrides(sc, {"flow": flow}, path="harbour.yaml")
    sampler = SiteSampler(sc)
    assert sampler._lookup is not None
    flow = load_site(sc).flow
    rng = np.random.default_rng(1)
    xs = np.concatenate([rng.uniform(-210.0, 210.0, 1500), [-200.0, 200.0, 0.0, -99.9, 80.1]])
    ys = np.concatenate([rng.uniform(-130.0, 130.0, 1500), [-125.0, 125.0, -5.0, 4.9, -75.0]])
    ts = rng.uniform(0.0, 2000.0, len(xs))
    for t, x, y in zip(ts, xs, ys, strict=True):
        u, v = flow.velocity_m_s(t, x, y)
        assert sampler._lookup(t, x, y) == (float(u), float(v))


def test_the_scalar_lookup_tables_are_built_once_per_site_not_per_trial():
    """Every trial builds its own sampler; the potential flow's centre velocities it indexes
    are the site's (cached per content), not a new copy each time (6 ms a harbour trial)."""
    sc = load_scenario(SCENARIOS / "site" / "harbour.yaml")
    first, second = SiteSampler(sc), SiteSampler(sc)
    assert first._lookup is not None and second._lookup is not None
    assert first._lookup.fields is second._lookup.fields
