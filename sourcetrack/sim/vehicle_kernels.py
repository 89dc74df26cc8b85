"""Compiled open-water sub-steps of the BlueBoat model (``vehicle.BlueBoat.advance``).

The boat runs ten sub-steps every sonde interval, so in plain Python its loop was a good part of
every trial's cost whatever the method. This is the same loop, operation for operation, compiled
with numba: the same IEEE operations in the same order, the same libm ``atan2``/``cos``/``sin``
that Python's ``math`` calls, Python's float ``%`` (numba follows CPython's rule), and
``py_hypot``, a port of CPython 3.11's ``math.hypot`` (numba's ``math.hypot`` calls libm's,
which differs from CPython's in the last bit for about 0.2 % of inputs). tests/sim/
test_vehicle_kernels.py checks both against the Python loop and ``math.hypot`` bit for bit.

Self-contained: numba's cache notices edits only to a compiled function's own file.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_T27 = 134217729.0  # 2**27 + 1: Veltkamp's splitter for doubles


@njit(cache=True, inline="always")
def _split_square(v, csum, frac1, frac2, frac3):
    """Add v² to the compensated sum (csum, frac1..3) exactly as CPython's ``vector_norm``."""
    t = v * _T27
    hi = t - (t - v)
    lo = v - hi
    sq = hi * hi
    old = csum
    csum += sq
    frac1 += (old - csum) + sq
    cross = 2.0 * hi * lo
    old = csum
    csum += cross
    frac2 += (old - csum) + cross
    frac3 += lo * lo
    return csum, frac1, frac2, frac3


@njit(cache=True)
def py_hypot(x: float, y: float) -> float:
    """``math.hypot(x, y)`` of CPython 3.11 (``vector_norm`` with n = 2), bit for bit.

    Lossless power-of-two scaling, Veltkamp–Dekker squaring, compensated sums and one
    differential correction of the square root; a subnormal largest part is divided out."""
    ax = abs(x)
    ay = abs(y)
    big = ay if ay > ax else ax
    if math.isinf(big):
        return big
    if math.isnan(ax) or math.isnan(ay):
        return math.nan
    if big == 0.0:
        return big
    _, big_e = math.frexp(big)
    if big_e < -1023:  # subnormal: divide by the largest part instead of scaling
        csum = 1.0
        frac1 = 0.0
        for v in (ax / big, ay / big):
            sq = v * v
            old = csum
            csum += sq
            frac1 += (old - csum) + sq
        return big * math.sqrt(csum - 1.0 + frac1)
    scale = math.ldexp(1.0, -big_e)
    csum, frac1, frac2, frac3 = _split_square(ax * scale, 1.0, 0.0, 0.0, 0.0)
    csum, frac1, frac2, frac3 = _split_square(ay * scale, csum, frac1, frac2, frac3)
    h = math.sqrt(csum - 1.0 + (frac1 + frac2 + frac3))
    t = h * _T27
    hi = t - (t - h)
    lo = h - hi
    v = -hi * hi
    old = csum
    csum += v
    frac1 += (old - csum) + v
    v = -2.0 * hi * lo
    old = csum
    csum += v
    frac2 += (old - csum) + v
    v = -lo * lo
    old = csum
    csum += v
    frac3 += (old - csum) + v
    v = csum - 1.0 + (frac1 + frac2 + frac3)
    return (h + v / (2.0 * h)) / scale


@njit(cache=True)
def advance_open_water(x: float, y: float, heading: float, speed: float, noise_x: float,
                       noise_y: float, settings: np.ndarray, waypoint_x: float,
                       waypoint_y: float, has_waypoint: bool, n: int, dt: float,
                       acceptance_radius_m: float, arrived: bool, z: np.ndarray,
                       has_noise: bool, trace: np.ndarray
                       ) -> tuple[float, float, float, float, float, float, bool]:
    """``BlueBoat.advance`` in open water with a uniform flow: from the state (x, y, heading,
    speed, noise x, noise y), the state after n sub-steps and ``arrived``. ``settings``:
    cruise speed, max acceleration, max turn rate, mean drift x and y (drift fraction ×
    flow), half sizes x and y, the OU coefficients a and b. ``z``: the 2n wave-motion normals
    (read only with ``has_noise``). ``trace`` (≥ n × 2): the position after each sub-step.
    Floats in and a tuple out: no array to build or read per call."""
    cruise = settings[0]
    max_acceleration = settings[1]
    mean_x = settings[3]
    mean_y = settings[4]
    hx = settings[5]
    hy = settings[6]
    a = settings[7]
    b = settings[8]
    neg_hx = -hx
    neg_hy = -hy
    two_acc = 2.0 * max_acceleration
    max_turn = settings[2] * dt
    neg_max_turn = -max_turn
    max_dv = max_acceleration * dt
    neg_max_dv = -max_dv
    pi = math.pi
    two_pi = 2.0 * math.pi
    half_pi = math.pi / 2
    wx = waypoint_x
    wy = waypoint_y
    for k in range(n):
        if has_noise:
            noise_x = a * noise_x + b * z[2 * k]
            noise_y = a * noise_y + b * z[2 * k + 1]
            drift_x = mean_x + noise_x
            drift_y = mean_y + noise_y
        else:
            drift_x = mean_x + 0.0
            drift_y = mean_y + 0.0
        want_x = 0.0
        want_y = 0.0
        if has_waypoint:
            dx = wx - x
            dy = wy - y
            dist = py_hypot(dx, dy)
            if dist <= acceptance_radius_m:
                arrived = True
            if not (arrived or dist < 1e-9):
                brake = math.sqrt(two_acc * dist)
                ground_speed = brake if brake < cruise else cruise
                want_x = dx / dist * ground_speed
                want_y = dy / dist * ground_speed
        cmd_x = want_x - mean_x
        cmd_y = want_y - mean_y
        cmd_speed = py_hypot(cmd_x, cmd_y)
        if cruise < cmd_speed:
            cmd_speed = cruise
        if cmd_speed > 1e-6:
            err = math.atan2(cmd_y, cmd_x) - heading
            err = (err + pi) % two_pi - pi
            turn = neg_max_turn if neg_max_turn > err else err
            heading += max_turn if max_turn < turn else turn
            off = abs(err)
            c = math.cos(half_pi if half_pi < off else off)
            cmd_speed *= c if c > 0.0 else 0.0
        dv = cmd_speed - speed
        dv = neg_max_dv if neg_max_dv > dv else dv
        speed += max_dv if max_dv < dv else dv
        x += (speed * math.cos(heading) + drift_x) * dt
        y += (speed * math.sin(heading) + drift_y) * dt
        x = neg_hx if neg_hx > x else x
        x = hx if hx < x else x
        y = neg_hy if neg_hy > y else y
        y = hy if hy < y else y
        trace[k, 0] = x
        trace[k, 1] = y
    return x, y, heading, speed, noise_x, noise_y, arrived


@njit(cache=True)
def drift_open_water(state: np.ndarray, drift_x: float, drift_y: float, hx: float, hy: float,
                     n: int, dt: float, a: float, b: float, z: np.ndarray, has_noise: bool,
                     t_s: float) -> float:
    """``BlueBoat.drift`` in open water with a uniform flow, in place; returns the boat clock.

    ``state`` as in ``advance_open_water``; ``drift_x``/``drift_y``: the flow's share
    (fraction × flow). The position is clamped to the workspace after each sub-step as
    Python's ``min(max(x, −h), h)`` does, and the clock adds ``dt`` once per sub-step."""
    x = state[0]
    y = state[1]
    noise_x = state[4]
    noise_y = state[5]
    neg_hx = -hx
    neg_hy = -hy
    for k in range(n):
        nx = 0.0
        ny = 0.0
        if has_noise:
            noise_x = a * noise_x + b * z[2 * k]
            noise_y = a * noise_y + b * z[2 * k + 1]
            nx = noise_x
            ny = noise_y
        x += (drift_x + nx) * dt
        y += (drift_y + ny) * dt
        x = neg_hx if neg_hx > x else x
        x = hx if hx < x else x
        y = neg_hy if neg_hy > y else y
        y = hy if hy < y else y
        t_s += dt
    state[0] = x
    state[1] = y
    state[4] = noise_x
    state[5] = noise_y
    return t_s
