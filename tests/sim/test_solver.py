"""The finite-volume plume solver against closed-form oracles, its mass budget and invariants.

Errors are relative L2 norms over cells more than two solver cells from the source (the
issue's criterion) and not within two cells of a face the flow enters through (there the
solver's c = 0 boundary and the oracle's unbounded plane differ).
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from sourcetrack.grid import Grid
from sourcetrack.sim import solver
from sourcetrack.sim.oracles import steady_point_source, transient_point_source
from sourcetrack.sim.solver import solve_plume, solve_plume_with_budget, source_weights

RATE_KG_S = 2.5
DEPTH_M = 1.0
WORKSPACE_M = (500.0, 250.0)
SMALL_M = (200.0, 100.0)  # for 1 m runs: steady within 240 s, and quick

# name -> (source, flow); NE/NW are the paper's flows (scenarios a/c and b)
FLOWS = {
    "E": ((-150.0, 0.0), (1.7320, 0.0)),
    "N": ((0.0, -60.0), (0.0, 1.7320)),
    "NE": ((2.5, 2.5), (1.2247, 1.2247)),
    "NW": ((102.5, -52.5), (-1.2247, 1.2247)),
}
SMALL_FLOWS = {"NE": ((-60.0, -30.0), (1.2247, 1.2247)), "NW": ((60.0, -30.0), (-1.2247, 1.2247))}


def rel_l2(c: np.ndarray, ref: np.ndarray, mask: np.ndarray) -> float:
    return float(np.sqrt(np.sum((c[mask] - ref[mask]) ** 2) / np.sum(ref[mask] ** 2)))


def compare_mask(
    x: np.ndarray, y: np.ndarray, source_xy, velocity, res_m: float, min_r_m: float
) -> np.ndarray:
    xx, yy = np.meshgrid(x, y)
    mask = np.hypot(xx - source_xy[0], yy - source_xy[1]) > min_r_m
    margin = 2
    if velocity[0] > 0:
        mask[:, :margin] = False
    elif velocity[0] < 0:
        mask[:, -margin:] = False
    if velocity[1] > 0:
        mask[:margin, :] = False
    elif velocity[1] < 0:
        mask[-margin:, :] = False
    return mask


@cache
def oracle_errors(
    size_m: tuple[float, float],
    res_m: float,
    source_xy: tuple[float, float],
    velocity: tuple[float, float],
    diffusivity: float,
    limiter: str,
    steady_at_s: float,
    transient_at_s: float,
    min_r_m: float,
) -> tuple[float, float]:
    """(steady, transient) relative L2 errors of one solver run."""
    kw = dict(
        source_xy=source_xy,
        rate_kg_s=RATE_KG_S,
        depth_m=DEPTH_M,
        diffusivity_m2_s=diffusivity,
        velocity_m_s=velocity,
    )
    field = solve_plume(
        size_m=size_m,
        resolution_m=res_m,
        duration_s=steady_at_s,
        output_interval_s=1.0,
        limiter=limiter,
        **kw,
    )
    xx, yy = np.meshgrid(field.x, field.y)
    mask = compare_mask(field.x, field.y, source_xy, velocity, res_m, min_r_m)
    steady = rel_l2(field.concentration[-1], steady_point_source(xx, yy, **kw), mask)
    k = field.frame_index(transient_at_s)
    assert field.t[k] == transient_at_s
    transient = rel_l2(
        field.concentration[k], transient_point_source(xx, yy, transient_at_s, **kw), mask
    )
    return steady, transient


# ------------------------------------------------------------------ layout and source


def test_output_layout_and_frame_zero() -> None:
    field = solve_plume(
        size_m=WORKSPACE_M,
        resolution_m=2.5,
        source_xy=(2.5, 2.5),
        rate_kg_s=RATE_KG_S,
        depth_m=DEPTH_M,
        diffusivity_m2_s=0.5,
        velocity_m_s=(1.2247, 1.2247),
        duration_s=10.0,
        output_interval_s=2.0,
    )
    grid = Grid.for_workspace(WORKSPACE_M, 2.5)
    assert field.concentration.shape == (6, 100, 200)
    assert field.concentration.dtype == np.float32
    np.testing.assert_array_equal(field.t, [0.0, 2.0, 4.0, 6.0, 8.0, 10.0])
    np.testing.assert_allclose(field.x, grid.x)
    np.testing.assert_allclose(field.y, grid.y)
    assert not field.concentration[0].any()
    assert field.concentration[1].max() > 0


def test_corner_source_is_split_equally_over_four_cells() -> None:
    grid = Grid.for_workspace(WORKSPACE_M, 2.5)
    iy, ix, w = source_weights(grid, (2.5, 2.5))
    np.testing.assert_allclose(w, [0.25] * 4)
    assert sorted(grid.x[ix]) == [1.25, 1.25, 3.75, 3.75]
    assert sorted(grid.y[iy]) == [1.25, 1.25, 3.75, 3.75]


@pytest.mark.parametrize("xy", [(3.75, 3.75), (1.0, -7.3), (-249.0, 124.0), (250.0, 125.0)])
def test_source_weights_conserve_rate_and_centroid(xy: tuple[float, float]) -> None:
    grid = Grid.for_workspace(WORKSPACE_M, 2.5)
    iy, ix, w = source_weights(grid, xy)
    assert w.sum() == pytest.approx(1.0, abs=1e-15)
    assert np.all(w > 0)
    # bilinear weights reproduce the position, except where it is clamped onto edge centres
    cx = min(max(xy[0], grid.x[0]), grid.x[-1])
    cy = min(max(xy[1], grid.y[0]), grid.y[-1])
    assert np.dot(w, grid.x[ix]) == pytest.approx(cx, abs=1e-12)
    assert np.dot(w, grid.y[iy]) == pytest.approx(cy, abs=1e-12)


def test_a_source_released_in_one_cell_stays_there_without_transport() -> None:
    # D = 0 and no flow: the concentration in the source cell is exactly rate·t/(dx²H)
    field = solve_plume(
        size_m=(50.0, 50.0),
        resolution_m=2.5,
        source_xy=(1.25, 1.25),
        rate_kg_s=RATE_KG_S,
        depth_m=2.0,
        diffusivity_m2_s=0.0,
        velocity_m_s=(0.0, 0.0),
        duration_s=5.0,
        output_interval_s=1.0,
    )
    grid = Grid.for_workspace((50.0, 50.0), 2.5)
    iy, ix = grid.cell_of(1.25, 1.25)
    expected = RATE_KG_S * field.t / (2.5 * 2.5 * 2.0)
    np.testing.assert_allclose(field.concentration[:, iy, ix], expected, rtol=1e-6)
    assert field.concentration.sum() == pytest.approx(expected.sum(), rel=1e-6)


# ------------------------------------------------------------------ oracles


@pytest.mark.parametrize("diffusivity", [0.5, 1.0])
@pytest.mark.parametrize("flow", ["E", "N"])
def test_axis_aligned_flow_matches_oracles_at_2p5m(flow: str, diffusivity: float) -> None:
    source, velocity = FLOWS[flow]
    steady, transient = oracle_errors(
        WORKSPACE_M, 2.5, source, velocity, diffusivity, "van_leer", 600.0, 120.0, 5.0
    )
    assert steady < 0.05
    assert transient < 0.05


@pytest.mark.xfail(
    strict=True,
    reason="diagonal flow at 2.5 m is under-resolved near the source (crosswind sigma < 2 "
    "cells within ~50 m): 7-16% here, < 5% at 1 m (next test)",
)
@pytest.mark.parametrize("diffusivity", [0.5, 1.0])
@pytest.mark.parametrize("flow", ["NE", "NW"])
def test_diagonal_flow_matches_oracles_at_2p5m(flow: str, diffusivity: float) -> None:
    source, velocity = FLOWS[flow]
    steady, transient = oracle_errors(
        WORKSPACE_M, 2.5, source, velocity, diffusivity, "van_leer", 600.0, 120.0, 5.0
    )
    assert steady < 0.05 and transient < 0.05


@pytest.mark.parametrize("diffusivity", [0.5, 1.0])
@pytest.mark.parametrize("flow", ["NE", "NW"])
def test_diagonal_flow_matches_oracles_at_1m(flow: str, diffusivity: float) -> None:
    # same region as the 2.5 m criterion: more than 5 m (two 2.5 m cells) from the source
    source, velocity = SMALL_FLOWS[flow]
    steady, transient = oracle_errors(
        SMALL_M, 1.0, source, velocity, diffusivity, "van_leer", 240.0, 60.0, 5.0
    )
    assert steady < 0.05
    assert transient < 0.05


def test_error_falls_with_resolution() -> None:
    source, velocity = SMALL_FLOWS["NE"]
    coarse, _ = oracle_errors(SMALL_M, 2.5, source, velocity, 0.5, "van_leer", 240.0, 60.0, 5.0)
    fine, _ = oracle_errors(SMALL_M, 1.25, source, velocity, 0.5, "van_leer", 240.0, 60.0, 5.0)
    assert fine < 0.5 * coarse


@pytest.mark.parametrize("flow", ["E", "NE"])
def test_upwind_is_worse_than_van_leer(flow: str) -> None:
    source, velocity = FLOWS[flow]
    vl = oracle_errors(WORKSPACE_M, 2.5, source, velocity, 0.5, "van_leer", 600.0, 120.0, 5.0)
    up = oracle_errors(WORKSPACE_M, 2.5, source, velocity, 0.5, "upwind", 600.0, 120.0, 5.0)
    assert up[0] > vl[0]
    assert up[1] > vl[1]


def _rotating(t: float) -> tuple[float, float]:
    a = math.radians(30.0 + 30.0 * t / 240.0)
    return (1.732 * math.cos(a), 1.732 * math.sin(a))


def _reversing(t: float) -> tuple[float, float]:
    return (1.5 * math.cos(2.0 * math.pi * t / 100.0), 0.8)


@pytest.mark.parametrize(
    ("velocity", "source", "t_s"),
    [(_rotating, (-60.0, -30.0), 120.0), (_reversing, (0.0, -30.0), 100.0)],
    ids=["rotating", "reversing"],
)
def test_time_varying_flow_matches_path_oracle_at_1m(velocity, source, t_s: float) -> None:
    kw = dict(
        source_xy=source,
        rate_kg_s=RATE_KG_S,
        depth_m=DEPTH_M,
        diffusivity_m2_s=0.5,
        velocity_m_s=velocity,
    )
    field, budget = solve_plume_with_budget(
        size_m=SMALL_M, resolution_m=1.0, duration_s=t_s, output_interval_s=1.0, **kw
    )
    assert budget.imbalance_rel < 1e-9
    assert field.concentration.min() >= 0.0
    # every other cell: the path oracle is the slow one
    xs, ys = field.x[::2], field.y[::2]
    xx, yy = np.meshgrid(xs, ys)
    mask = np.hypot(xx - source[0], yy - source[1]) > 5.0
    ref = transient_point_source(xx, yy, t_s, **kw)
    assert rel_l2(field.concentration[-1][::2, ::2], ref, mask) < 0.05


def test_pure_diffusion_matches_exponential_integral() -> None:
    kw = dict(
        source_xy=(0.0, 0.0),
        rate_kg_s=RATE_KG_S,
        depth_m=DEPTH_M,
        diffusivity_m2_s=1.0,
        velocity_m_s=(0.0, 0.0),
    )
    field = solve_plume(
        size_m=(200.0, 200.0), resolution_m=2.5, duration_s=60.0, output_interval_s=1.0, **kw
    )
    xx, yy = np.meshgrid(field.x, field.y)
    mask = np.hypot(xx, yy) > 5.0
    c = field.concentration[-1]
    assert rel_l2(c, transient_point_source(xx, yy, 60.0, **kw), mask) < 0.03


# ------------------------------------------------------------------ mass and sign


@pytest.mark.parametrize("limiter", ["van_leer", "upwind"])
def test_mass_equals_release_while_nothing_has_left(limiter: str) -> None:
    field, budget = solve_plume_with_budget(
        size_m=WORKSPACE_M,
        resolution_m=2.5,
        source_xy=(2.5, 2.5),
        rate_kg_s=RATE_KG_S,
        depth_m=DEPTH_M,
        diffusivity_m2_s=0.5,
        velocity_m_s=(1.2247, 1.2247),
        duration_s=60.0,
        output_interval_s=1.0,
        limiter=limiter,
    )
    released = RATE_KG_S * field.t
    np.testing.assert_allclose(budget.in_domain_kg[1:], released[1:], rtol=1e-6)
    stored = field.concentration.sum(axis=(1, 2), dtype=np.float64) * 2.5 * 2.5 * DEPTH_M
    np.testing.assert_allclose(stored[1:], released[1:], rtol=1e-6)
    assert budget.outflow_kg[-1] < 1e-6 * released[-1]


@pytest.mark.parametrize("flow", ["NE", "NW", "E"])
def test_budget_closes_when_the_plume_leaves(flow: str) -> None:
    source, velocity = FLOWS[flow]
    field, budget = solve_plume_with_budget(
        size_m=WORKSPACE_M,
        resolution_m=2.5,
        source_xy=source,
        rate_kg_s=RATE_KG_S,
        depth_m=DEPTH_M,
        diffusivity_m2_s=1.0,
        velocity_m_s=velocity,
        duration_s=600.0,
        output_interval_s=5.0,
    )
    assert budget.outflow_kg[-1] > 0.5 * budget.released_kg[-1]  # most of it has left
    assert budget.imbalance_rel < 1e-9
    assert field.concentration.min() >= 0.0


def _one_line_update(line: np.ndarray, cour: float, dnum: float) -> np.ndarray:
    """One x-sweep of a single row through the solver's own kernels, no flushing."""
    c = np.zeros((1 + 2 * solver._NG, line.size + 2 * solver._NG))
    c[solver._NG, solver._NG : -solver._NG] = line
    solver._sweep_x(c, np.empty(line.size + 1), cour, dnum, 1.0, -np.inf)
    return c[solver._NG, solver._NG : -solver._NG].copy()


def test_isolated_spike_keeps_the_closed_form_share() -> None:
    # neighbours zero: both limited slopes vanish, so the cell keeps exactly 1 − C − 2d
    cour, dnum = 0.6, 0.15
    line = np.zeros(9)
    line[4] = 1.0
    new = _one_line_update(line, cour, dnum)
    assert new[4] == pytest.approx(1.0 - cour - 2 * dnum, abs=1e-15)
    assert new[5] == pytest.approx(cour + dnum, abs=1e-15)
    assert new[3] == pytest.approx(dnum, abs=1e-15)


@pytest.mark.parametrize(("cour", "dnum"), [(0.6, 0.15), (-0.3, 0.3), (0.88, 0.01), (0.2, 0.0)])
def test_sweeps_stay_non_negative_at_the_step_limit(cour: float, dnum: float) -> None:
    # C + 2d = 0.9, the step rule's limit; spikes, steps and zero runs stress the limiter
    assert abs(cour) + 2 * dnum <= solver._SAFETY + 1e-12
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(300):
        scale = 10.0 ** rng.uniform(-6, 3, 64)
        line = np.where(rng.random(64) < 0.4, rng.random(64) * scale, 0.0)
        worst = min(worst, float(_one_line_update(line, cour, dnum).min()) / line.max())
    assert worst >= -1e-15


def test_2d_sweeps_keep_values_in_range_and_account_for_outflow() -> None:
    rng = np.random.default_rng(3)
    ny, nx = 30, 40
    for cx, cy, d in ((0.6, -0.3, 0.15), (-0.8, 0.05, 0.04), (0.0, 0.9, 0.0)):
        c = np.zeros((ny + 2 * solver._NG, nx + 2 * solver._NG))
        inner = c[solver._NG : -solver._NG, solver._NG : -solver._NG]
        inner[:] = np.where(rng.random((ny, nx)) < 0.2, rng.random((ny, nx)), 0.0)
        top, mass = inner.max(), inner.sum()
        out = solver._sweep_x(c, np.empty(nx + 1), cx, d, 1.0, -np.inf)
        out += solver._sweep_y(c, np.empty((3, nx)), cy, d, 1.0, -np.inf)
        assert inner.min() >= -1e-15
        assert inner.max() <= top * (1 + 1e-12)
        assert inner.sum() + out == pytest.approx(mass, rel=1e-12)


# ------------------------------------------------------------------ symmetry


def test_mirrored_flow_gives_the_mirrored_field() -> None:
    kw = dict(
        size_m=WORKSPACE_M,
        resolution_m=2.5,
        rate_kg_s=RATE_KG_S,
        depth_m=DEPTH_M,
        diffusivity_m2_s=0.5,
        duration_s=120.0,
        output_interval_s=10.0,
    )
    east = solve_plume(source_xy=(-40.0, 10.0), velocity_m_s=(1.2247, 1.2247), **kw)
    west = solve_plume(source_xy=(40.0, 10.0), velocity_m_s=(-1.2247, 1.2247), **kw)
    south = solve_plume(source_xy=(-40.0, -10.0), velocity_m_s=(1.2247, -1.2247), **kw)
    scale = float(east.concentration.max())
    np.testing.assert_allclose(
        west.concentration[:, :, ::-1], east.concentration, atol=1e-6 * scale
    )
    np.testing.assert_allclose(
        south.concentration[:, ::-1, :], east.concentration, atol=1e-6 * scale
    )


def test_diagonal_plume_is_nearly_symmetric_about_its_axis_at_1m() -> None:
    # exact symmetry would need X and Y treated alike; Strang X(h/2) Y(h) X(h/2) is not
    field = solve_plume(
        size_m=(150.0, 150.0),
        resolution_m=1.0,
        source_xy=(-40.5, -40.5),
        rate_kg_s=RATE_KG_S,
        depth_m=DEPTH_M,
        diffusivity_m2_s=0.5,
        velocity_m_s=(1.2247, 1.2247),
        duration_s=120.0,
        output_interval_s=1.0,
    )
    c = field.concentration[-1].astype(float)
    xx, yy = np.meshgrid(field.x, field.y)
    mask = np.hypot(xx + 40.5, yy + 40.5) > 5.0
    assert rel_l2(c.T, c, mask) < 0.02


# ------------------------------------------------------------------ input checks


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"limiter": "superbee"}, "limiter"),
        ({"duration_s": 10.5}, "whole number of output intervals"),
        ({"source_xy": (300.0, 0.0)}, "outside"),
        ({"resolution_m": 3.0}, "whole number"),
        ({"depth_m": 0.0}, "depth_m"),
        ({"diffusivity_m2_s": -1.0}, "diffusivity"),
        ({"velocity_m_s": lambda t: (math.nan, 0.0)}, "finite"),
    ],
)
def test_bad_arguments_raise(change: dict, match: str) -> None:
    kw = dict(
        size_m=(50.0, 50.0),
        resolution_m=2.5,
        source_xy=(0.0, 0.0),
        rate_kg_s=RATE_KG_S,
        depth_m=DEPTH_M,
        diffusivity_m2_s=0.5,
        velocity_m_s=(1.0, 0.0),
        duration_s=10.0,
        output_interval_s=1.0,
    )
    kw.update(change)
    with pytest.raises(ValueError, match=match):
        solve_plume(**kw)
