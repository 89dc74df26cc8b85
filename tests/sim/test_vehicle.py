"""The USV stand-in: limits, arrival, drift, boundary."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sourcetrack.config import VehicleSettings as VehicleConfig
from sourcetrack.sim.vehicle import BlueBoat as Vehicle


def _boat(flow=(0.0, 0.0), **kw) -> Vehicle:
    cfg = VehicleConfig(**{"drift_noise": 0.0, **kw})
    v = Vehicle(cfg, flow, (250.0, 125.0), np.random.default_rng(0))
    v.place(0.0, 0.0)
    return v


def test_reaches_waypoint_within_radius_and_holds():
    boat = _boat()
    target = (60.0, 30.0)
    for _ in range(120):
        boat.advance(target, 1.0, 2.0)
        if boat.arrived:
            break
    assert boat.arrived
    assert math.dist(boat.position, target) <= 2.0 + 1e-9
    for _ in range(10):
        boat.advance(target, 1.0, 2.0)
    assert math.dist(boat.position, target) <= 2.0 + 1e-9


def test_speed_and_acceleration_limits():
    boat = _boat(cruise_speed=2.0, max_acceleration=0.5)
    boat.state.heading_rad = 0.0
    boat.advance((200.0, 0.0), 1.0, 2.0)
    # From rest, one second at 0.5 m/s² covers at most 0.25 m (plus one Euler step of slack).
    assert boat.position[0] <= 0.5 * 0.5 * 1.0**2 + 0.5 * 0.1
    prev = boat.position[0]
    for _ in range(30):
        boat.advance((200.0, 0.0), 1.0, 2.0)
        assert boat.position[0] - prev <= 2.0 + 1e-9
        prev = boat.position[0]
    assert boat.state.speed_m_s == pytest.approx(2.0)


def test_turn_rate_limit():
    boat = _boat(max_turn_rate=0.5)
    boat.state.heading_rad = 0.0
    boat.advance((-100.0, 0.0), 1.0, 2.0)
    assert abs(boat.state.heading_rad) <= 0.5 + 1e-9


def test_arming_drift_is_the_flow_fraction():
    boat = _boat(flow=(1.0, -0.5))
    boat.drift(8.0, 0.5)
    assert boat.position == pytest.approx((4.0, -2.0))


def test_station_keeping_cancels_mean_drift():
    boat = _boat(flow=(1.2247, 1.2247), drift_fraction=0.2)
    target = (20.0, 0.0)
    for _ in range(200):
        boat.advance(target, 1.0, 2.0)
    assert math.dist(boat.position, target) <= 3.0


def test_boundary_clamps():
    boat = _boat(flow=(2.0, 0.0))
    boat.place(249.0, 0.0)
    boat.drift(10.0, 1.0)
    assert boat.position[0] == pytest.approx(250.0)


def test_noise_reproducible_by_seed():
    def run(seed):
        cfg = VehicleConfig(drift_noise=0.1)
        v = Vehicle(cfg, (1.0, 1.0), (250.0, 125.0), np.random.default_rng(seed))
        v.place(0.0, 0.0)
        for _ in range(20):
            v.advance((50.0, 50.0), 1.0, 2.0)
        return v.position

    assert run(3) == run(3)
    assert run(3) != run(4)


def test_wave_motion_normals_are_the_generators_stream_whatever_the_blocks():
    """The normals drawn ahead in blocks are the stream call-by-call draws give: across block
    refills, for requests larger than a block (a long arming drift), read-only."""
    from sourcetrack.sim.vehicle import NORMALS_BLOCK

    boat = _boat(drift_noise=0.15)
    sizes = [37, 10, 10, NORMALS_BLOCK // 2 - 3, 10, 2 * NORMALS_BLOCK + 5, 1, 10, 600, 10]
    got = []
    for n in sizes:
        z = boat._normals_array(n)
        assert z.shape == (2 * n,) and not z.flags.writeable
        got.append(z.copy())
    rng = np.random.default_rng(0)
    expected = [rng.standard_normal(2 * n) for n in sizes]
    assert all(np.array_equal(a, b) for a, b in zip(got, expected, strict=True))
    assert _boat(drift_noise=0.0)._normals_array(10) is None
