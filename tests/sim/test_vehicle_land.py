"""The boat on a site: it never enters land (driving or drifting), and the local current pushes
it; a current that is the same everywhere gives the open-water model bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sourcetrack.config import VehicleSettings as VehicleConfig
from sourcetrack.sim.vehicle import BlueBoat, Surroundings, make_vehicle


def _wall(x_m: float, y_m: float) -> bool:
    """Land: a quay wall 4 m thick, x in [20, 24], from the south edge up to y = 40."""
    return 20.0 <= x_m <= 24.0 and y_m <= 40.0


def _boat(flow=(0.0, 0.0), site: Surroundings | None = None, seed=0, **kw) -> BlueBoat:
    cfg = VehicleConfig(**kw)
    v = BlueBoat(cfg, flow, (250.0, 125.0), np.random.default_rng(seed), surroundings=site)
    v.place(0.0, 0.0)
    return v


def test_driving_at_a_wall_stops_at_the_shore_and_never_enters():
    boat = _boat(site=Surroundings(is_land=_wall))
    trace: list[tuple[float, float]] = []
    for _ in range(60):
        boat.advance((60.0, 0.0), 1.0, 2.0, trace)
    assert trace and not any(_wall(x, y) for x, y in trace)
    assert boat.groundings > 0
    assert 19.0 < boat.position[0] < 20.0  # at the shore, on the water side


def test_drift_into_land_stops_at_the_shore():
    boat = _boat(flow=(2.0, 0.0), site=Surroundings(is_land=_wall), drift_noise=0.0)
    boat.drift(60.0, 1.0)  # 120 m of drift eastwards into the wall
    assert not _wall(*boat.position) and 19.0 < boat.position[0] < 20.0


def test_noise_and_current_along_a_shore_never_cross_it():
    """Strong wave motion and a current onto the wall, many seeds: no position on land."""
    for seed in range(5):
        boat = _boat(flow=(1.0, 0.3), site=Surroundings(is_land=_wall), seed=seed,
                     drift_noise=0.5)
        trace: list[tuple[float, float]] = []
        boat.drift(10.0, 0.5)
        assert not _wall(*boat.position)
        for _ in range(100):
            boat.advance((40.0, 10.0), 1.0, 2.0, trace)
        assert not any(_wall(x, y) for x, y in trace)


def test_a_uniform_current_as_a_field_is_bit_identical():
    flow = (1.2247, 1.2247)

    def run(site):
        boat = _boat(flow=flow, site=site, seed=3, drift_noise=0.05)
        boat.drift(7.0, 0.1)
        trace: list[tuple[float, float]] = []
        for w in ((60.0, 30.0), (-40.0, 20.0), (10.0, -50.0)):
            for _ in range(20):
                boat.advance(w, 1.0, 2.0, trace)
        return trace, boat.state

    plain = run(None)
    field = run(Surroundings(flow_at=lambda t, x, y: flow, is_land=lambda x, y: False))
    assert plain[0] == field[0] and plain[1] == field[1]


def test_the_local_current_pushes_the_boat():
    """Still water west of x = 0, 1 m/s north east of it: an unpowered boat drifts only east."""
    def flow_at(t, x, y):
        return (0.0, 1.0) if x > 0.0 else (0.0, 0.0)

    west = _boat(site=Surroundings(flow_at=flow_at), drift_noise=0.0)
    west.place(-10.0, 0.0)
    west.drift(10.0, 0.5)
    east = _boat(site=Surroundings(flow_at=flow_at), drift_noise=0.0)
    east.place(10.0, 0.0)
    east.drift(10.0, 0.5)
    assert west.position == (-10.0, 0.0)
    assert east.position == pytest.approx((10.0, 5.0))


def test_the_current_is_sampled_at_the_right_time():
    """A tidal current that reverses at t = 5 s (plume time, from t0_s = 3 s)."""
    def flow_at(t, x, y):
        return (1.0, 0.0) if t < 5.0 else (-1.0, 0.0)

    boat = _boat(site=Surroundings(flow_at=flow_at, t0_s=3.0), drift_noise=0.0)
    boat.drift(2.0, 1.0)
    assert boat.position[0] == pytest.approx(2.0)
    boat.drift(2.0, 1.0)
    assert boat.position[0] == pytest.approx(0.0)
    assert math.isclose(boat.t_s, 4.0)


def test_a_model_without_surroundings_is_refused_on_a_site_in_one_line():
    from sourcetrack.errors import InputError
    from sourcetrack.sim import vehicle as vm

    class OpenWaterOnly(BlueBoat):
        name = "open_water_only"

        def __init__(self, config, flow, half, rng):
            super().__init__(config, flow, half, rng)

    vm._VEHICLES["open_water_only"] = OpenWaterOnly
    try:
        cfg = VehicleConfig().model_copy(update={"model": "open_water_only"})
        with pytest.raises(InputError, match="surroundings"):
            make_vehicle(cfg, (1.0, 0.0), (50.0, 50.0), np.random.default_rng(0),
                         Surroundings(is_land=_wall))
    finally:
        vm._VEHICLES.pop("open_water_only", None)
