"""The analytic plume oracles against independent quadrature and known limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.special import exp1, k0

from sourcetrack.sim.oracles import steady_point_source, transient_point_source

KW = dict(source_xy=(2.5, 2.5), rate_kg_s=2.5, depth_m=1.0)


def hantush_by_quad(x, y, t, d, v) -> float:
    """Direct quadrature of ∫0^t q/(4πDHs) exp(−|x − x0 − v s|²/(4Ds)) ds."""
    rx, ry = x - KW["source_xy"][0], y - KW["source_xy"][1]

    def f(s: float) -> float:
        e = ((rx - v[0] * s) ** 2 + (ry - v[1] * s) ** 2) / (4 * d * s)
        return KW["rate_kg_s"] / (4 * math.pi * d * KW["depth_m"] * s) * math.exp(-e)

    peak = min(math.hypot(rx, ry) / max(math.hypot(*v), 1e-12), t)
    points = sorted({p for p in (0.5 * peak, peak, min(1.5 * peak, t)) if 0 < p < t})
    return quad(f, 0, t, points=points or None, limit=500, epsabs=0, epsrel=1e-12)[0]


@pytest.mark.parametrize("d", [0.05, 0.5, 1.0])
@pytest.mark.parametrize("v", [(1.2247, 1.2247), (-1.2247, 1.2247), (0.3, 0.0)])
def test_transient_matches_direct_quadrature(d: float, v) -> None:
    pts = [(10, 10), (5, 0), (100, 100), (-3, 8), (200, -20), (2.5, 6), (300, 0)]
    for t in (5.0, 60.0, 600.0):
        x = np.array([p[0] for p in pts], dtype=float)
        y = np.array([p[1] for p in pts], dtype=float)
        got = transient_point_source(x, y, t, diffusivity_m2_s=d, velocity_m_s=v, **KW)
        for (px, py), g in zip(pts, got, strict=True):
            ref = hantush_by_quad(px, py, t, d, v)
            if ref > 1e-250:
                assert g == pytest.approx(ref, rel=1e-7)


def test_transient_without_flow_is_the_exponential_integral() -> None:
    d, t = 0.7, 100.0
    r = np.array([1.0, 5.0, 20.0, 60.0])
    got = transient_point_source(
        r + 2.5, np.full(4, 2.5), t, diffusivity_m2_s=d, velocity_m_s=(0.0, 0.0), **KW
    )
    ref = 2.5 / (4 * math.pi * d) * exp1(r**2 / (4 * d * t))
    np.testing.assert_allclose(got, ref, rtol=1e-10)


def test_steady_is_the_k0_formula_and_the_long_time_limit() -> None:
    d, v = 0.5, (1.2247, 1.2247)
    x = np.linspace(-200, 240, 12)
    y = np.full(12, 50.0)
    steady = steady_point_source(x, y, diffusivity_m2_s=d, velocity_m_s=v, **KW)
    u = math.hypot(*v)
    rx, ry = x - 2.5, y - 2.5
    r = np.hypot(rx, ry)
    direct = (
        2.5 / (2 * math.pi * d) * np.exp((v[0] * rx + v[1] * ry) / (2 * d)) * k0(u * r / (2 * d))
    )
    np.testing.assert_allclose(steady, direct, rtol=1e-12)
    late = transient_point_source(x, y, 5000.0, diffusivity_m2_s=d, velocity_m_s=v, **KW)
    np.testing.assert_allclose(late, steady, rtol=1e-10)


def test_steady_does_not_overflow_far_downstream() -> None:
    c = steady_point_source(
        np.array([2000.0]), np.array([2000.0]), diffusivity_m2_s=0.05, velocity_m_s=(1, 1), **KW
    )
    assert np.isfinite(c).all() and c[0] > 0


def test_time_varying_path_reduces_to_the_constant_flow_form() -> None:
    d, v, t = 0.5, (1.2247, 1.2247), 120.0
    x, y = np.meshgrid(np.linspace(-30, 150, 10), np.linspace(-30, 150, 9))
    const = transient_point_source(x, y, t, diffusivity_m2_s=d, velocity_m_s=v, **KW)
    path = transient_point_source(x, y, t, diffusivity_m2_s=d, velocity_m_s=lambda s: v, **KW)
    np.testing.assert_allclose(path, const, rtol=1e-6, atol=1e-12 * const.max())


def test_time_varying_path_follows_the_displacement() -> None:
    # east for 60 s, then north for 60 s. At t = 120 s water released after 60 s lies on the
    # segment north of the source; water released before lies on the line 90 m north of it,
    # running east. The corner between the two segments stays clean.
    d, u, t = 0.2, 1.5, 120.0

    def vel(s: float) -> tuple[float, float]:
        return (u, 0.0) if s < 60.0 else (0.0, u)

    x0, y0 = KW["source_xy"]
    pts = np.array([[x0, y0 + 45.0], [x0 + 45.0, y0 + 90.0], [x0 + 45.0, y0 + 45.0]])
    north, east, corner = transient_point_source(
        pts[:, 0], pts[:, 1], t, diffusivity_m2_s=d, velocity_m_s=vel, **KW
    )
    assert north > 1e-3 and east > 1e-3
    assert corner < 1e-6 * min(north, east)


def test_source_point_is_infinite_and_shapes_broadcast() -> None:
    xx, yy = np.meshgrid(np.array([2.5, 10.0]), np.array([2.5, 3.0, 4.0]))
    s = steady_point_source(xx, yy, diffusivity_m2_s=1.0, velocity_m_s=(1.0, 0.0), **KW)
    t = transient_point_source(xx, yy, 10.0, diffusivity_m2_s=1.0, velocity_m_s=(1.0, 0.0), **KW)
    assert s.shape == t.shape == (3, 2)
    assert np.isinf(s[0, 0]) and np.isinf(t[0, 0])
    assert (
        transient_point_source(xx, yy, 0.0, diffusivity_m2_s=1.0, velocity_m_s=(1, 0), **KW).sum()
        == 0
    )
