"""The plume solver in a site's current: per-face velocities, land faces closed.

Oracles: the uniform-path solver (a uniform field must give its plume), the arc a continuous
release draws in solid-body rotation, and exact bookkeeping (no mass in land cells, the release
= what is in the domain + what left, non-negative everywhere).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sourcetrack.grid import Grid
from sourcetrack.sim.solver import solve_plume_with_budget
from sourcetrack.site.flow import FlowField, PotentialFlow, UniformFlow
from sourcetrack.site.land import Land


class _Analytic(FlowField):
    """A steady field given by a function of (x, y), for the tests."""

    uniform = False

    def __init__(self, fn, land: Land | None = None, max_speed: float = 10.0):
        super().__init__(land or Land())
        self._fn = fn
        self._max = max_speed

    def velocity_m_s(self, t_s, x_m, y_m):
        x, y = np.broadcast_arrays(np.asarray(x_m, float), np.asarray(y_m, float))
        return self._fn(x, y)

    def max_speed_m_s(self, duration_s):
        return self._max


def _solve(flow, *, size=(200.0, 100.0), res=2.5, source=(-50.0, 2.5), duration=60.0,
           diffusivity=0.5, velocity=(0.0, 0.0), refinement=None):
    return solve_plume_with_budget(
        size_m=size, resolution_m=res, source_xy=source, rate_kg_s=1.0, depth_m=1.0,
        diffusivity_m2_s=diffusivity, velocity_m_s=velocity, duration_s=duration,
        output_interval_s=1.0, refinement=refinement, flow=flow)


@pytest.mark.parametrize("velocity", [(1.2247, 0.6), (-0.7, -1.1), (0.0, 1.5)])
def test_a_uniform_field_gives_the_uniform_path_plume(velocity):
    ref, _ = _solve(None, velocity=velocity)
    got, budget = _solve(UniformFlow(velocity))
    assert got.attrs["flow"] == "field" and "flow" not in ref.attrs
    peak = float(ref.concentration.max())
    assert peak > 0.01
    assert np.max(np.abs(got.concentration - ref.concentration)) <= 1e-12 * peak
    assert budget.imbalance_rel < 1e-9


def test_solid_body_rotation_draws_the_arc():
    """Released at r0 from t = 0, the tracer covers the arc 0 .. Ωt uniformly in angle: its
    centroid is at angle Ωt/2 and radius r0 sin(Ωt/2)/(Ωt/2), its mean radius is r0.
    Measured: centroid 0.10 m off, mean radius 0.04 m off (1 m cells)."""
    omega, r0, t_end = 0.02, 50.0, 78.0  # a quarter turn, 1 m/s at r0
    flow = _Analytic(lambda x, y: (-omega * y, omega * x), max_speed=omega * 150.0)
    field, budget = _solve(flow, size=(200.0, 200.0), res=1.0, source=(r0, 0.0),
                           duration=t_end, diffusivity=0.05)
    c = field.concentration[-1].astype(float)
    xx, yy = np.meshgrid(field.x, field.y)
    m = c.sum()
    cx, cy = (c * xx).sum() / m, (c * yy).sum() / m
    phi = omega * t_end
    r_c = r0 * math.sin(phi / 2) / (phi / 2)
    assert math.hypot(cx - r_c * math.cos(phi / 2), cy - r_c * math.sin(phi / 2)) < 0.5
    mean_r = (c * np.hypot(xx, yy)).sum() / m
    assert abs(mean_r - r0) < 0.2  # no spiralling out (or in) of the split scheme
    # the front: nothing has gone past the angle the first release reached (beyond 5°)
    angle = np.arctan2(yy, xx)
    ahead = (angle > phi + math.radians(5)) | (angle < -math.radians(5))
    assert c[ahead].sum() < 1e-3 * m
    assert budget.imbalance_rel < 1e-9 and field.concentration.min() >= 0.0


def _wall_land() -> Land:
    ring = np.array([[0.0, -50.0], [10.0, -50.0], [10.0, 20.0], [0.0, 20.0], [0.0, -50.0]])
    return Land(polygons=([ring],))


@pytest.mark.parametrize("kind", ["potential", "tidal-potential", "uniform"])
def test_no_mass_enters_land_and_mass_is_conserved(kind):
    land = _wall_land()
    grid = Grid.for_workspace((200.0, 100.0), 1.25)
    if kind == "potential":
        flow = PotentialFlow(lambda t: (1.0, 0.0), 1.0, land, grid, steady=True)
    elif kind == "tidal-potential":  # the far field turns and slackens: faces per substep
        flow = PotentialFlow(lambda t: (1.2 * math.cos(t / 40.0), 0.6 * math.sin(t / 40.0)),
                             1.4, land, grid, steady=False)
    else:  # the far field everywhere, land faces closed: the water stops at the wall
        flow = UniformFlow((1.0, 0.0), land)
    field, budget = _solve(flow, res=1.25, refinement=1, source=(-30.0, -10.0), duration=90.0)
    mask = land.mask(grid)
    assert mask.sum() == 8 * 56
    assert np.all(field.concentration[:, mask] == 0.0)
    assert field.concentration.min() >= 0.0
    assert budget.imbalance_rel < 1e-6
    # the plume does reach the wall (so "nothing in land" is a real constraint)
    coast = np.zeros_like(mask)  # water cells beside the wall, on any side
    coast[:, :-1] |= mask[:, 1:]
    coast[:, 1:] |= mask[:, :-1]
    coast[:-1] |= mask[1:]
    coast[1:] |= mask[:-1]
    coast &= ~mask
    assert field.concentration[:, coast].max() > 0.01


def test_a_divergent_field_stays_non_negative_and_conserves_mass():
    """Water leaving the middle both ways at C = 1: the middle cell's two outfluxes would be
    twice its content without the divergent-cell scaling (and clipping the negative would
    lose mass)."""
    flow = _Analytic(lambda x, y: (np.sign(x) * 2.0, np.sign(y) * 2.0), max_speed=3.0)
    # 41 cells each way: the middle cell is centred on x = y = 0, its faces flow outwards
    field, budget = _solve(flow, size=(102.5, 102.5), res=2.5, refinement=1, source=(0.0, 0.0),
                           duration=30.0, diffusivity=0.0)
    assert field.concentration.min() >= 0.0
    assert budget.imbalance_rel < 1e-9
    assert budget.outflow_kg[-1] > 0.0


def test_a_tidal_field_gives_the_plume_of_the_uniform_time_varying_path():
    """Face velocities per substep (the field path) against the uniform path's velocity
    function, for the same tidal ellipse: the same plume to round-off."""
    from sourcetrack.config import Tidal
    from sourcetrack.site.flow import TidalFlow

    tide = Tidal(major_m_s=1.5, minor_m_s=0.4, orientation_deg=30.0, period_s=80.0)
    ref, _ = _solve(None, velocity=tide.velocity_at)
    got, budget = _solve(TidalFlow(tide.velocity_at, tide.max_speed))
    assert ref.attrs["substeps_per_output"] == got.attrs["substeps_per_output"]
    peak = float(ref.concentration.max())
    assert np.max(np.abs(got.concentration - ref.concentration)) <= 1e-9 * peak
    assert budget.imbalance_rel < 1e-9
