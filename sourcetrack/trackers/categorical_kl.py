"""The categorical KL of a predicted posterior from the prior, free of cancellation: the
information gain's divergence for the proposed method (docs/method.md §5).

With p = q·K/Z, KL(p ‖ q) = Σ p·log(p/q) = Σ_R M_R·φ(1 − s_R) + (Σp − Σq), where
φ(u) = (1 − u)·log(1 − u) + u ≥ 0: a sum of non-negative terms, so a small divergence keeps its
digits. ``categorical_kl_regions`` evaluates it from the region data of every candidate
(``candidate_regions``), ``categorical_kl_direct`` cell by cell (a check). ``phi`` and
``direct_parts`` are shared with the Bernoulli KL of ``cimb``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sourcetrack.trackers.candidate_regions import Divergence, RegionJob
from sourcetrack.trackers.kernel_regions import N_REGIONS

# φ(u) = (1 − u)·log(1 − u) + u = Σ_{n≥2} uⁿ/(n(n − 1)) ≥ 0, the building block of both
# divergences in cancellation-free form; Horner series of φ(u)/u² = Σ_k u^k/((k + 2)(k + 1))
# for |u| < 0.1 with K terms, truncation ≤ 2|u|^K/((K + 2)(K + 1)(1 − |u|)) relative:
# K = 6 for |u| < 1e-3 (4e-20), 10 for |u| < 0.02 (2e-19), 15 for |u| < 0.1 (8e-18).
_PHI_K = 15
PHI_COEF = np.array([1.0 / ((k + 2) * (k + 1)) for k in range(_PHI_K)])


@njit(cache=True)
def phi(u: float) -> float:
    """(1 − u)·log(1 − u) + u for u ≤ 1, accurate to a few ulps also for tiny |u|."""
    a = abs(u)
    if a < 0.1:
        n_terms = 6 if a < 1e-3 else (10 if a < 0.02 else _PHI_K)
        acc = 0.0
        for k in range(n_terms - 1, -1, -1):
            acc = acc * u + PHI_COEF[k]
        return u * u * acc
    if u >= 1.0:
        return 1.0  # limit: 0·log 0 = 0
    return (1.0 - u) * math.log1p(-u) + u


@njit(cache=True)
def mass_defect(q: np.ndarray) -> float:
    """1 − Σq with a compensated sum (a float64 belief sums to 1 ± 1e-13)."""
    s = 0.0
    comp = 0.0
    for v in q.ravel():
        t = s + v
        if abs(s) >= abs(v):
            comp += (s - t) + v
        else:
            comp += (v - t) + s
        s = t
    return (1.0 - s) - comp


@njit(cache=True, inline="always")
def phi_small(u: float) -> float:
    """``phi(u)`` for |u| < 0.1, to the bit: its three Horner series (6, 10 and 15 terms)
    evaluated side by side, and the one ``phi`` would use taken. Without a branch, a loop
    over many u runs in SIMD lanes (``categorical_kl_regions``). Each series starts from its
    top coefficient, as ``phi``'s from 0.0 does (0·u + c = c exactly)."""
    c = PHI_COEF
    h15 = c[14]
    for k in range(13, 9, -1):
        h15 = h15 * u + c[k]
    h10 = c[9]
    h15 = h15 * u + c[9]
    for k in range(8, 5, -1):
        h10 = h10 * u + c[k]
        h15 = h15 * u + c[k]
    h6 = c[5]
    h10 = h10 * u + c[5]
    h15 = h15 * u + c[5]
    for k in range(4, -1, -1):
        h6 = h6 * u + c[k]
        h10 = h10 * u + c[k]
        h15 = h15 * u + c[k]
    a = abs(u)
    h = h6 if a < 1e-3 else (h10 if a < 0.02 else h15)
    return u * u * h


@njit(cache=True)
def categorical_kl_regions(
    regular: np.ndarray,
    M: np.ndarray,
    S: np.ndarray,
    LS: np.ndarray,
    n: int,
    offset: float,
    out: np.ndarray,
) -> None:
    """KL(post ‖ prior) for every candidate and outcome, from region data.

    KL = Σ_R M_R·s_R·log s_R = Σ_R M_R·φ(1 − s_R) + (Σp − Σq), with Σp = 1 exactly, so
    ``offset`` = 1 − Σq. Every φ term is ≥ 0: no cancellation even when KL → 0.

    The 25 terms of a candidate's outcome are computed first, without branches (SIMD lanes:
    ``phi_small``, or s·log s − s + 1 from ``LS`` where |1 − s| ≥ 0.1), a region without mass
    giving +0.0, then added in region order: the same sum, to the bit, as adding only the
    regions with mass, because the sum is never −0.0 (``offset`` is not: 1 − x is +0.0 when
    it is 0, and so is (1 − x) − y; a sum of two floats is −0.0 only if both are) and
    x + 0.0 = x for every other x, NaN and ±inf included.
    """
    terms = np.empty(N_REGIONS)
    for k in range(n):
        for o in range(2):
            for r in range(N_REGIONS):
                m = M[k, r]
                s = S[k, o, r]
                u = 1.0 - s
                small = phi_small(u)
                big = s * LS[k, o, r] - s + 1.0
                t = m * (small if (-0.1 < u and u < 0.1) else big)
                terms[r] = t if m > 0.0 else 0.0
            acc = offset
            for r in range(N_REGIONS):
                acc += terms[r]
            out[k, o] = acc


@njit(cache=True)
def direct_parts(q: np.ndarray, kernel: np.ndarray) -> tuple[float, float]:
    """(Σ q·φ(1 − s), 1 − Σq) for the posterior q·K/Z, s = K/Z, cell by cell."""
    ny, nx = q.shape
    z = 0.0
    for r in range(ny):
        for c in range(nx):
            z += q[r, c] * kernel[r, c]
    acc = 0.0
    for r in range(ny):
        for c in range(nx):
            if q[r, c] > 0.0:
                acc += q[r, c] * phi(1.0 - kernel[r, c] / z)
    return acc, mass_defect(q)


@njit(cache=True)
def categorical_kl_direct(q: np.ndarray, kernel: np.ndarray) -> float:
    """Σ p·log(p/q), p = q·K/Z, with 0·log 0 = 0 (cells where q = 0 contribute nothing)."""
    a, defect = direct_parts(q, kernel)
    return a + defect


class CategoricalKL(Divergence):
    """KL divergence of the categorical belief (the proposed method)."""

    name = "categorical"

    def regions(self, job: RegionJob, out: np.ndarray) -> None:
        categorical_kl_regions(job.regular, job.M, job.S, job.LS, job.n, job.defect, out)
