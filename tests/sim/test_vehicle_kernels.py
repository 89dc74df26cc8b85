"""The compiled open-water boat equals the Python sub-step loop, and its hypot CPython's, bit
for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sourcetrack.config import VehicleSettings
from sourcetrack.sim.vehicle import BlueBoat, Surroundings
from sourcetrack.sim.vehicle_kernels import py_hypot


def test_py_hypot_is_cpython_math_hypot_bit_for_bit():
    rng = np.random.default_rng(1)
    mismatches = 0
    for scale in (1e-310, 1e-300, 1e-3, 1.0, 300.0, 1e6, 1e300):
        a = rng.standard_normal(20000) * scale
        b = a * rng.choice([1.0, -1e-3, 1e-9, 0.0], a.size) + rng.standard_normal(a.size) * scale
        for x, y in zip(a.tolist(), b.tolist(), strict=True):
            mismatches += py_hypot(x, y) != math.hypot(x, y)
    assert mismatches == 0
    for x, y in ((0.0, 0.0), (-0.0, 3.0), (3.0, 4.0), (math.inf, math.nan), (math.nan, 1.0),
                 (5e-324, 5e-324), (1.7e308, 1.7e308)):
        got, want = py_hypot(x, y), math.hypot(x, y)
        assert got == want or (math.isnan(got) and math.isnan(want))


def _pair(seed: int, flow: tuple[float, float], **settings):
    """The same boat twice: open water (the compiled path) and with the same uniform flow given
    as a site current (the Python loop, whose arithmetic is the same for a constant current)."""
    cfg = VehicleSettings(**settings)
    compiled = BlueBoat(cfg, flow, (250.0, 125.0), np.random.default_rng(seed))
    python = BlueBoat(cfg, flow, (250.0, 125.0), np.random.default_rng(seed),
                      surroundings=Surroundings(flow_at=lambda t, x, y: flow))
    return compiled, python


def _state(boat: BlueBoat):
    s = boat.state
    return (s.x_m, s.y_m, s.heading_rad, s.speed_m_s, tuple(boat._noise), boat.arrived, boat.t_s)


@pytest.mark.parametrize("noise", [0.0, 0.05, 0.4])
def test_compiled_advance_equals_the_python_loop(noise):
    rng = np.random.default_rng(7)
    for trial in range(12):
        flow = tuple(float(v) for v in rng.normal(0.0, 1.2, 2))
        compiled, python = _pair(trial, flow, drift_noise=noise,
                                 max_turn_rate=float(rng.uniform(0.3, 2.0)))
        start = tuple(float(v) for v in rng.uniform(-200.0, 200.0, 2))
        for boat in (compiled, python):
            boat.place(*start)
            boat.drift(7.3, 0.5)
        waypoint = None
        for step in range(80):
            if step % 9 == 0:  # new waypoints, sometimes none, sometimes off the workspace
                waypoint = (None if rng.random() < 0.15 else
                            tuple(float(v) for v in rng.uniform(-300.0, 300.0, 2)))
                compiled.arrived = python.arrived = False
            duration = float(rng.choice([1.0, 0.7, 0.05, 2.3]))
            traces = ([], [])
            compiled.advance(waypoint, duration, 2.5, traces[0])
            python.advance(waypoint, duration, 2.5, traces[1])
            assert _state(compiled) == _state(python)
            assert traces[0] == traces[1]
            assert all(type(v) is float for xy in traces[0] for v in xy)


def test_compiled_advance_without_trace_moves_the_same():
    a, b = _pair(3, (-1.2247, 1.2247))
    for boat in (a, b):
        boat.place(0.0, 50.0)
    for _ in range(30):
        a.advance((40.0, -20.0), 1.0, 2.5)
        b.advance((40.0, -20.0), 1.0, 2.5, [])
    assert _state(a) == _state(b)


@pytest.mark.parametrize("noise", [0.0, 0.3])
def test_compiled_drift_equals_the_python_loop(noise):
    rng = np.random.default_rng(11)
    for trial in range(10):
        flow = tuple(float(v) for v in rng.normal(0.0, 2.0, 2))
        compiled, python = _pair(trial, flow, drift_noise=noise)
        start = tuple(float(v) for v in rng.uniform(-260.0, 260.0, 2))  # some off the edge
        for boat in (compiled, python):
            boat.place(*start)
        for duration in (float(rng.uniform(0.0, 12.0)), 0.04, 7.0):
            compiled.drift(duration, 0.5)
            python.drift(duration, 0.5)
            assert _state(compiled) == _state(python)
