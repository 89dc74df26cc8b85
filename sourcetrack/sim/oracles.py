"""Closed-form plumes of a point source in uniform flow: the solver's test oracles.

A source of rate q (kg/s) mixed over a layer of depth H, diffusivity D, flow v (speed U),
switched on at t = 0, in an unbounded plane:

- steady:    c = q/(2πDH) · exp(v·x′/(2D)) · K0(U r/(2D)),   x′ = x − x0, r = |x′|;
- transient: c = ∫₀ᵗ q/(4πDHs) · exp(−|x′ − X(s)|²/(4Ds)) ds  (Hantush leaky-well form),
  X(s) the displacement of water released s seconds before t (v s for constant v, ∫v dt when
  a uniform v varies in time).

For constant v the transient integrand factors as exp(v·x′/(2D)) · exp(−a/s − b s)/s with
a = r²/(4D), b = U²/(4D); in u = ln s it is a smooth single bump, integrated per point by
composite Gauss–Legendre over the range where it is within e⁻⁴⁰ of its peak. The whole
exponent is summed before exponentiating, so nothing underflows far downstream.
Both fields are point values; they are singular at the source (r = 0 gives inf).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit
from scipy.special import k0e

Velocity = tuple[float, float] | Callable[[float], tuple[float, float]]

_DROP = 40.0  # integrate where the integrand is within exp(-_DROP) of its maximum
_PANELS = 48
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)


def _check(rate_kg_s: float, depth_m: float, diffusivity_m2_s: float) -> None:
    if not (depth_m > 0 and diffusivity_m2_s > 0 and rate_kg_s >= 0):
        raise ValueError("need depth_m > 0, diffusivity_m2_s > 0, rate_kg_s >= 0")


def steady_point_source(
    x: np.ndarray,
    y: np.ndarray,
    *,
    source_xy: tuple[float, float],
    rate_kg_s: float,
    depth_m: float,
    diffusivity_m2_s: float,
    velocity_m_s: tuple[float, float],
) -> np.ndarray:
    """Steady concentration (kg/m³) at points (x, y) (broadcast together)."""
    _check(rate_kg_s, depth_m, diffusivity_m2_s)
    vx, vy = float(velocity_m_s[0]), float(velocity_m_s[1])
    speed = math.hypot(vx, vy)
    if speed <= 0:
        raise ValueError("a 2-D point source has no steady state without flow")
    d = diffusivity_m2_s
    rx = np.asarray(x, dtype=float) - source_xy[0]
    ry = np.asarray(y, dtype=float) - source_xy[1]
    rx, ry = np.broadcast_arrays(rx, ry)
    r = np.hypot(rx, ry)
    arg = speed * r / (2.0 * d)
    with np.errstate(divide="ignore", invalid="ignore"):
        # K0(z) = k0e(z)·e^(−z): fold e^(−z) into the exponent to avoid overflow/underflow
        c = np.exp((vx * rx + vy * ry - speed * r) / (2.0 * d)) * k0e(arg)
    c = rate_kg_s / (2.0 * math.pi * d * depth_m) * c
    return np.where(r > 0, c, np.inf)


@njit(cache=True, error_model="numpy")
def _hantush_const(rx, ry, t_s, vx, vy, d, gl_x, gl_w, panels, drop):  # pragma: no cover
    """Σ over points of ∫_{-∞}^{ln t} exp(v·x′/2D − a e^{−u} − b e^{u}) du (see module doc)."""
    n = rx.shape[0]
    out = np.empty(n)
    b = (vx * vx + vy * vy) / (4.0 * d)
    ln_t = math.log(t_s)
    for p in range(n):
        r2 = rx[p] * rx[p] + ry[p] * ry[p]
        if r2 == 0.0:
            out[p] = np.inf
            continue
        a = r2 / (4.0 * d)
        lead = (vx * rx[p] + vy * ry[p]) / (2.0 * d)
        # peak of −a e^{−u} − b e^{u} on (−∞, ln t]
        if b > 0.0:
            u_m = min(0.5 * math.log(a / b), ln_t)
        else:
            u_m = ln_t
        e_m = -a * math.exp(-u_m) - b * math.exp(u_m)
        depth = drop - e_m  # > 0
        u_lo = math.log(a / depth)  # there a e^{−u} alone already exceeds `depth`
        u_hi = ln_t
        if b > 0.0:
            u_hi = min(ln_t, math.log(depth / b))
        if u_hi <= u_lo:
            out[p] = 0.0
            continue
        width = (u_hi - u_lo) / panels
        s = 0.0
        for k in range(panels):
            mid = u_lo + (k + 0.5) * width
            for q in range(gl_x.shape[0]):
                u = mid + 0.5 * width * gl_x[q]
                s += gl_w[q] * math.exp(lead - a * math.exp(-u) - b * math.exp(u))
        out[p] = 0.5 * width * s
    return out


@njit(cache=True, error_model="numpy")
def _hantush_path(rx, ry, t_s, d, tau, px, py, vmax, gl_x, gl_w, panels, drop):  # pragma: no cover
    """Same integral for a time-varying uniform flow; P(τ) = ∫₀^τ v tabulated on ``tau``."""
    n = rx.shape[0]
    out = np.empty(n)
    dtau = tau[1] - tau[0]
    m = tau.shape[0]
    # displacement over the last s seconds: P(t) − P(t − s), by linear interpolation
    pxt = px[m - 1]
    pyt = py[m - 1]
    ln_t = math.log(t_s)
    for p in range(n):
        r = math.sqrt(rx[p] * rx[p] + ry[p] * ry[p])
        if r == 0.0:
            out[p] = np.inf
            continue
        # for s < s_lo, |x′ − X(s)| ≥ r − vmax s and the exponent is below −drop
        q4 = 4.0 * d * drop
        if vmax > 0.0:
            bb = 2.0 * r * vmax + q4
            s_lo = (bb - math.sqrt(max(bb * bb - 4.0 * vmax * vmax * r * r, 0.0))) / (
                2.0 * vmax * vmax
            )
        else:
            s_lo = r * r / q4
        if s_lo >= t_s:
            out[p] = 0.0
            continue
        u_lo = math.log(s_lo)
        width = (ln_t - u_lo) / panels
        acc = 0.0
        for k in range(panels):
            mid = u_lo + (k + 0.5) * width
            for q in range(gl_x.shape[0]):
                u = mid + 0.5 * width * gl_x[q]
                s = math.exp(u)
                f = (t_s - s) / dtau
                i = min(max(int(f), 0), m - 2)
                w = f - i
                xs = pxt - ((1.0 - w) * px[i] + w * px[i + 1])
                ys = pyt - ((1.0 - w) * py[i] + w * py[i + 1])
                ex = rx[p] - xs
                ey = ry[p] - ys
                acc += gl_w[q] * math.exp(-(ex * ex + ey * ey) / (4.0 * d * s))
        out[p] = 0.5 * width * acc
    return out


def transient_point_source(
    x: np.ndarray,
    y: np.ndarray,
    t_s: float,
    *,
    source_xy: tuple[float, float],
    rate_kg_s: float,
    depth_m: float,
    diffusivity_m2_s: float,
    velocity_m_s: Velocity,
) -> np.ndarray:
    """Concentration (kg/m³) at points (x, y) at time ``t_s`` after the source switched on.

    ``velocity_m_s`` may be a function of time (uniform in space); then the displacement
    ∫v dt is tabulated at ≤ 0.01 s spacing and the integral is taken over ln s on a finer
    grid (slower than the constant-flow path).
    """
    _check(rate_kg_s, depth_m, diffusivity_m2_s)
    rx = np.asarray(x, dtype=float) - source_xy[0]
    ry = np.asarray(y, dtype=float) - source_xy[1]
    rx, ry = np.broadcast_arrays(rx, ry)
    shape = rx.shape
    if t_s <= 0:
        return np.zeros(shape)
    d = float(diffusivity_m2_s)
    flat_x = np.ascontiguousarray(rx, dtype=float).ravel()
    flat_y = np.ascontiguousarray(ry, dtype=float).ravel()
    if callable(velocity_m_s):
        n_tau = max(int(math.ceil(t_s / 0.01)), 1000) + 1
        tau = np.linspace(0.0, t_s, n_tau)
        v = np.array([velocity_m_s(float(s)) for s in tau], dtype=float).reshape(n_tau, 2)
        step = tau[1] - tau[0]
        px = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:, 0] + v[:-1, 0]) * step)))
        py = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:, 1] + v[:-1, 1]) * step)))
        vmax = float(np.max(np.hypot(v[:, 0], v[:, 1])))
        integral = _hantush_path(
            flat_x, flat_y, float(t_s), d, tau, px, py, vmax, _GL_X, _GL_W, 400, _DROP
        )
        # in u = ln s the integrand's 1/s is absorbed: ∫ q/(4πDH) exp(...) du
        pref = rate_kg_s / (4.0 * math.pi * d * depth_m)
    else:
        vx, vy = float(velocity_m_s[0]), float(velocity_m_s[1])
        integral = _hantush_const(
            flat_x, flat_y, float(t_s), vx, vy, d, _GL_X, _GL_W, _PANELS, _DROP
        )
        pref = rate_kg_s / (4.0 * math.pi * d * depth_m)
    return (pref * integral).reshape(shape)
