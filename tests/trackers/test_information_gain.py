"""Fast information gain (region sums, series) == brute force, for both kernel methods.

The brute force builds every predicted posterior cell by cell and evaluates the divergences
literally (Σ p log(p/q) [+ (1 − p) log((1 − p)/(1 − q))], 0·log 0 = 0). Float64 is not good
enough for a reference: the literal Bernoulli sum cancels to ~1e-9 relative (see
``test_naive_float64_bernoulli_formula_is_the_inaccurate_one``). On small grids the reference
runs in 40-digit ``decimal`` arithmetic and the comparison is 1e-10 relative with no absolute
slack; on the 100 × 50 grid it runs in long double, and the comparison allows, on top of 1e-10
relative, the reference's own rounding bound (100·ε_ld·Σ|terms| + 10·√n·ε_ld ≈ 1e-16), with
40-digit spot checks of the candidates where that bound matters most.
"""

from __future__ import annotations

import math
from decimal import Decimal, localcontext

import numpy as np
import pytest
from scipy.stats import entropy

from sourcetrack.grid import Grid
from sourcetrack.trackers import cimb as C
from sourcetrack.trackers.base import TrackerContext, make_tracker
from sourcetrack.trackers.categorical_kl import (
    categorical_kl_direct,
    categorical_kl_regions,
    phi,
    phi_small,
)
from sourcetrack.trackers.kernel_work import KernelWork
from tests.trackers.test_kernel import axis_window, bfs_reference

LD = np.longdouble
RTOL = 1e-10


def context(grid: Grid, flow=(1.2247, 1.2247)) -> TrackerContext:
    return TrackerContext(
        grid=grid, flow_velocity=flow, start_xy=(0.0, 0.0), threshold=0.1, sonde_interval_s=1.0
    )


def reference_kernel(grid: Grid, iy: int, ix: int, hit: bool, ideal: float, sigma: float, authors):
    """Window values in plain Python math + the plain BFS: independent of the package."""
    cx, cy = grid.centre(iy, ix)
    local = {}
    for r in axis_window(iy, grid.ny, authors):
        for c in axis_window(ix, grid.nx, authors):
            if (r, c) == (iy, ix):
                d = 0.0 if hit else math.pi
            else:
                px, py = grid.centre(r, c)
                a = ideal - math.atan2(py - cy, px - cx)
                d = math.atan2(math.sin(a), math.cos(a))
            local[(r, c)] = math.exp(-(d**2) / (2 * sigma**2)) / (sigma * math.sqrt(2 * math.pi))
    return bfs_reference(local, iy, ix, grid.ny, grid.nx, authors)


def package_kernel(grid: Grid, iy: int, ix: int, hit: bool, ideal: float, sigma: float, authors):
    """The package's whole-grid kernel (checked against the BFS in test_kernel.py)."""
    cx, cy = grid.centre(iy, ix)
    return KernelWork(grid, authors).full_kernel(cx, cy, iy, ix, hit, ideal, sigma).copy()


EPS_LD = float(np.finfo(np.longdouble).eps)


def divergences_ld(q: np.ndarray, kern: np.ndarray, bound: list | None = None):
    """(categorical KL, Bernoulli KL) of the posterior after ``kern``, in long double.

    ``bound`` (if given) receives the reference's rounding bounds 100·ε·Σ|terms| of both.
    """
    qq = q.astype(LD)
    k = kern.astype(LD)
    k = k / k.sum()  # normalise the kernel, multiply, normalise (docs/method.md §4)
    post = qq * k
    post = post / post.sum()
    with np.errstate(divide="ignore", invalid="ignore"):
        # log(p/q) and log((1 − p)/(1 − q)) as log1p of the exact differences: same formula,
        # but each term keeps full long-double relative accuracy (a log of a rounded ratio near
        # 1 would carry ε absolute per cell, whatever the term's size).
        t1 = post * np.log1p((post - qq) / qq)
        t2 = (1 - post) * np.log1p((qq - post) / (1 - qq))
    t1 = np.where(np.isnan(t1), 0, t1)  # 0·log 0 = 0, as the authors' code does
    t2 = np.where(np.isnan(t2), 0, t2)
    if bound is not None:
        # Rounding of the terms, plus the posterior's normalisation error (relative ~√n·ε),
        # which enters a divergence linearly, not in proportion to its size.
        a1, a2 = float(np.abs(t1).sum()), float(np.abs(t2).sum())
        norm = 10 * math.sqrt(q.size) * EPS_LD
        bound.append((100 * EPS_LD * a1 + norm, 100 * EPS_LD * (a1 + a2) + norm))
    return float(t1.sum()), float(t1.sum() + t2.sum())


def divergences_decimal(q: np.ndarray, kern: np.ndarray) -> tuple[float, float]:
    """``divergences_ld`` in 40-digit decimal arithmetic (inputs converted exactly)."""
    with localcontext() as ctx:
        ctx.prec = 40
        qq = [Decimal(float(v)) for v in q.ravel()]
        kk = [Decimal(float(v)) for v in kern.ravel()]
        ksum = sum(kk)
        kk = [k / ksum for k in kk]
        z = sum(a * b for a, b in zip(qq, kk, strict=True))
        cat = bern = Decimal(0)
        for a, b in zip(qq, kk, strict=True):
            p = a * b / z
            if p > 0:
                cat += p * (p / a).ln()
            if 1 - p > 0:
                bern += (1 - p) * ((1 - p) / (1 - a)).ln()
        return float(cat), float(cat + bern)


def brute_force(tracker, kernel_fn, divergences=divergences_ld) -> dict[str, np.ndarray]:
    """IG of every candidate for both methods, from full posteriors.

    With the long-double reference the result also holds "<method>_bound": its rounding bound.
    """
    g = tracker.grid
    q = np.array(tracker.belief)
    lx, ly = tracker.last_hit_xy
    cand_iy, cand_ix = tracker.candidates()
    flow = math.atan2(tracker.context.flow_velocity[1], tracker.context.flow_velocity[0])
    authors = tracker.edge_rule == "authors"
    out = {"proposed": [], "cimb": [], "proposed_bound": [], "cimb_bound": []}
    for iy, ix in zip(cand_iy, cand_ix, strict=True):
        cx, cy = g.centre(iy, ix)
        hit = kernel_fn(g, iy, ix, True, flow + math.pi, 1.0, authors)
        miss = kernel_fn(g, iy, ix, False, math.atan2(ly - cy, lx - cx), 2.0, authors)
        kw = {"bound": []} if divergences is divergences_ld else {}
        (c_h, b_h), (c_m, b_m) = divergences(q, hit, **kw), divergences(q, miss, **kw)
        p = float(q[iy, ix])
        out["proposed"].append(p * c_h + (1 - p) * c_m)
        out["cimb"].append(p * b_h + (1 - p) * b_m)
        if kw:
            (e1h, e2h), (e1m, e2m) = kw["bound"]
            out["proposed_bound"].append(p * e1h + (1 - p) * e1m)
            out["cimb_bound"].append(p * e2h + (1 - p) * e2m)
    return {k: np.array(v) for k, v in out.items()}


def decimal_ig(tracker, k: int, bernoulli: bool) -> float:
    """40-digit IG of candidate k (package kernels), for spot checks on the full grid."""
    g = tracker.grid
    q = np.array(tracker.belief)
    iy, ix = (int(a[k]) for a in tracker.candidates())
    cx, cy = g.centre(iy, ix)
    lx, ly = tracker.last_hit_xy
    authors = tracker.edge_rule == "authors"
    hit = package_kernel(g, iy, ix, True, tracker.ideal_hit_rad, 1.0, authors)
    miss = package_kernel(g, iy, ix, False, math.atan2(ly - cy, lx - cx), 2.0, authors)
    i = int(bernoulli)
    p = float(q[iy, ix])
    return p * divergences_decimal(q, hit)[i] + (1 - p) * divergences_decimal(q, miss)[i]


def make_belief(kind: str, grid: Grid, rng: np.random.Generator) -> np.ndarray:
    ny, nx = grid.shape
    if kind == "uniform":
        return np.ones((ny, nx))
    if kind == "random":
        return rng.random((ny, nx)) ** 3
    if kind == "heavy-tailed":  # a few cells carry most of the mass: many "heavy" cells
        return np.exp(6.0 * rng.standard_normal((ny, nx)))
    if kind == "concentrated":
        yy, xx = np.mgrid[0:ny, 0:nx]
        cy, cx = rng.uniform(0, ny), rng.uniform(0, nx)
        return np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / 8.0) + 1e-9 * rng.random((ny, nx))
    if kind == "with-zeros":
        b = rng.random((ny, nx))
        b[rng.random((ny, nx)) < 0.4] = 0.0
        return b
    raise ValueError(kind)


def probe_positions(grid: Grid) -> list[tuple[int, int]]:
    ny, nx = grid.shape
    return [
        (ny // 2, nx // 2),  # interior
        (0, nx // 2),  # south edge
        (ny - 1, nx // 3),  # north edge (the authors' shifted band)
        (ny // 2, 0),  # west edge
        (ny // 3, nx - 2),  # next to the east edge
        (0, 0),
        (0, nx - 1),
        (ny - 1, 0),
        (ny - 1, nx - 1),
        (ny - 6, nx - 7),  # candidate window reaches the band
    ]


def trackers_at(grid, belief, iy, ix, last_hit, rule, window=11):
    out = {}
    for method in ("proposed", "cimb"):
        ctx = context(grid)
        ctx = TrackerContext(**{**ctx.__dict__, "candidate_window": window})
        tr = make_tracker(method, ctx)
        tr.edge_rule, tr._authors = rule, rule == "authors"  # the rule is a parameter in waiting
        tr._work = KernelWork(grid, tr._authors)
        tr.set_state(belief, last_hit, grid.centre(iy, ix))
        out[method] = tr
    return out


def compare(trackers, ref) -> None:
    """|fast − ref| ≤ 1e-10·|ref| (+ the reference's rounding bound, when it has one)."""
    for method, tr in trackers.items():
        ig = tr.information_gain().ig
        assert np.all(np.isfinite(ig)), method
        slack = ref.get(f"{method}_bound", np.zeros_like(ig))
        if slack.size == 0:
            slack = np.zeros_like(ig)
        err = np.abs(ig - ref[method])
        bad = err > RTOL * np.abs(ref[method]) + slack
        assert not bad.any(), (method, np.flatnonzero(bad), ig[bad], ref[method][bad])


@pytest.mark.parametrize("rule", ["authors", "symmetric"])
def test_fast_ig_equals_brute_force_small_grid_reference_kernels(rule: str) -> None:
    """Small grid, every kernel from the plain BFS, 40-digit reference: fully independent."""
    grid = Grid(11, 10, 5.0)
    rng = np.random.default_rng(1 if rule == "authors" else 2)
    kinds = ["random", "heavy-tailed", "concentrated", "with-zeros"]
    for n, (iy, ix) in enumerate([(4, 5), (0, 0), (9, 10), (9, 1)]):
        belief = make_belief(kinds[n % len(kinds)], grid, rng)
        last_hit = (rng.uniform(-27, 27), rng.uniform(-25, 25))
        trs = trackers_at(grid, belief, iy, ix, last_hit, rule, window=7)
        ref = brute_force(trs["proposed"], reference_kernel, divergences_decimal)
        compare(trs, ref)


@pytest.mark.parametrize("kind", ["random", "heavy-tailed", "concentrated", "with-zeros"])
def test_fast_ig_equals_brute_force_tracker_grid(kind: str) -> None:
    """The 100 × 50 tracker grid at interior, edge and corner positions, both edge rules."""
    grid = Grid(100, 50, 5.0)
    kinds = ["random", "heavy-tailed", "concentrated", "with-zeros"]
    rng = np.random.default_rng(kinds.index(kind))
    orders = set()
    positions = probe_positions(grid)
    mine = positions[kinds.index(kind) :: len(kinds)] + [positions[0]]  # all covered over kinds
    for n, (iy, ix) in enumerate(mine):
        rule = ("authors", "symmetric")[(n + kinds.index(kind)) % 2]
        belief = make_belief(kind, grid, rng)
        last_hit = (rng.uniform(-250, 250), rng.uniform(-125, 125))
        trs = trackers_at(grid, belief, iy, ix, last_hit, rule)
        compare(trs, brute_force(trs["proposed"], package_kernel))
        orders.add((trs["cimb"].divergence.last_order, trs["cimb"].divergence.last_heavy > 0))
        if n == 0:  # 40-digit spot check where the long-double bound is loosest
            ref = brute_force(trs["proposed"], package_kernel)
            for method, tr in trs.items():
                k = int(np.argmax(ref[f"{method}_bound"] / ref[method]))
                exact = decimal_ig(tr, k, method == "cimb")
                assert tr.information_gain().ig[k] == pytest.approx(exact, rel=RTOL, abs=0)
    if kind == "heavy-tailed":
        assert any(h for _, h in orders), "this belief should exercise the exact heavy cells"


def test_fast_ig_after_real_updates() -> None:
    """Beliefs shaped by a sequence of real hits and misses, as in a search."""
    grid = Grid(100, 50, 5.0)
    rng = np.random.default_rng(9)
    for method in ("proposed", "cimb"):
        tr = make_tracker(method, context(grid))
        pos = np.array([60.0, 60.0])
        tr.reset(tuple(pos))
        for step in range(80):
            tr.update(tuple(pos), 1.0 if rng.random() < 0.3 else 0.0)
            wp = np.array(tr.next_waypoint())
            pos = pos + 0.6 * (wp - pos) + rng.normal(0, 1.0, 2)
            if step % 40 == 39:
                ref = brute_force(tr, package_kernel)[method]
                np.testing.assert_allclose(tr.information_gain().ig, ref, rtol=RTOL, atol=0)


def test_uniform_belief_and_degenerate_belief() -> None:
    grid = Grid(100, 50, 5.0)
    trs = trackers_at(grid, np.ones(grid.shape), 25, 50, (10.0, 10.0), "authors")
    compare(trs, brute_force(trs["proposed"], package_kernel))
    # All mass in one cell: every posterior equals the prior, so every IG is exactly 0.
    b = np.zeros(grid.shape)
    b[20, 40] = 1.0
    for tr in trackers_at(grid, b, 22, 43, (0.0, 0.0), "authors").values():
        ig = tr.information_gain().ig
        assert np.all(np.isfinite(ig)) and np.max(np.abs(ig)) < 1e-15


def test_categorical_kl_matches_scipy_entropy() -> None:
    grid = Grid(100, 50, 5.0)
    rng = np.random.default_rng(4)
    trs = trackers_at(grid, rng.random(grid.shape), 30, 20, (-50.0, 40.0), "authors")
    tr = trs["proposed"]
    s = tr.information_gain()
    q = np.array(tr.belief)
    for k in (0, 17, 60, len(s.ig) - 1):
        iy, ix = int(s.iy[k]), int(s.ix[k])
        cx, cy = grid.centre(iy, ix)
        for hit, expected in ((True, s.kl_hit[k]), (False, s.kl_miss[k])):
            ideal = tr.ideal_hit_rad if hit else math.atan2(40.0 - cy, -50.0 - cx)
            kern = package_kernel(grid, iy, ix, hit, ideal, 1.0 if hit else 2.0, True)
            post = q * kern
            assert entropy(post.ravel(), q.ravel()) == pytest.approx(expected, rel=1e-12)


def test_bernoulli_cell_term_matches_direct_formula() -> None:
    """(1 − q)φ(u) = (1 − p)log((1 − p)/(1 − q)) + (p − q), p = s·q, across both branches."""
    rng = np.random.default_rng(5)
    with localcontext() as ctx:
        ctx.prec = 50
        for _ in range(2000):
            q = 10 ** rng.uniform(-9, -0.01)
            s = rng.uniform(0.0, min(150.0, 1.0 / q))
            dq, ds = Decimal(q), Decimal(s)
            p = ds * dq
            direct = (1 - p) * ((1 - p) / (1 - dq)).ln() + (p - dq)
            assert C.cell_term(q, s) == pytest.approx(float(direct), rel=1e-12, abs=0)
    assert C.cell_term(0.0, 3.0) == 0.0
    assert C.cell_term(1.0, 1.0) == 0.0
    assert C.cell_term(0.5, 2.0) == pytest.approx(0.5)  # p = 1: 0·log 0 = 0, then p − q


def test_phi_against_decimal() -> None:
    """φ(u) = (1 − u)log(1 − u) + u to ~1e-14 relative on both branches and tiny |u|."""
    rng = np.random.default_rng(8)
    us = np.concatenate(
        [
            rng.uniform(-0.2, 0.2, 500),
            10 ** rng.uniform(-12, -0.5, 500) * rng.choice([-1, 1], 500),
            rng.uniform(-140, 0.999, 200),
        ]
    )
    with localcontext() as ctx:
        ctx.prec = 50
        for u in us:
            d = Decimal(float(u))
            exact = float((1 - d) * (1 - d).ln() + d)
            assert phi(float(u)) == pytest.approx(exact, rel=5e-14, abs=0)
    assert phi(0.0) == 0.0 and phi(1.0) == 1.0


def test_phi_small_is_phi_to_the_bit() -> None:
    """The branch-free series equals ``phi`` bit for bit wherever it is used (|u| < 0.1),
    across each switch between 6, 10 and 15 terms, both signs, zeros and subnormals."""
    rng = np.random.default_rng(11)
    mags = np.concatenate([10.0 ** rng.uniform(-320, -1.0001, 20_000), rng.uniform(0, 0.1, 5000),
                           [0.0, 5e-324, 1e-3, np.nextafter(1e-3, 0), np.nextafter(1e-3, 1),
                            0.02, np.nextafter(0.02, 0), np.nextafter(0.02, 1),
                            np.nextafter(0.1, 0)]])
    for u in np.concatenate([mags, -mags]):
        if abs(u) < 0.1:
            a, b = phi_small(float(u)), phi(float(u))
            assert np.float64(a).view(np.int64) == np.float64(b).view(np.int64), u


def _kl_regions_reference(M, S, LS, n, offset):
    """categorical_kl_regions term by term, as it was written first: skip the regions
    without mass, φ for |1 − s| < 0.1, s·log s − s + 1 otherwise."""
    out = np.zeros((n, 2))
    with np.errstate(invalid="ignore"):  # s·log s at s = 0 (a region without mass)
        for k, o in np.ndindex(n, 2):
            acc = offset
            for r in range(M.shape[1]):
                m = M[k, r]
                if m > 0.0:
                    s = S[k, o, r]
                    u = 1.0 - s
                    acc += m * (phi(u) if -0.1 < u < 0.1 else s * LS[k, o, r] - s + 1.0)
            out[k, o] = acc
    return out


@pytest.mark.parametrize("offset", [0.0, 3e-17, -2e-16])
def test_categorical_kl_regions_against_term_by_term(offset: float) -> None:
    """Every candidate's KL equals the term-by-term sum to the bit, with regions of no mass
    (zero, negative, NaN: skipped even where their ratio or log is not finite) and ratios on
    both sides of each of phi's switches."""
    rng = np.random.default_rng(int(offset * 1e18) % 97)
    n, nr = 60, 25
    M = rng.random((n, nr)) * 10.0 ** rng.uniform(-9, 0, (n, nr))
    M[rng.random((n, nr)) < 0.15] = 0.0
    M[rng.random((n, nr)) < 0.03] = -1e-19
    M[rng.random((n, nr)) < 0.02] = np.nan
    u = rng.choice([-1, 1], (n, 2, nr)) * 10.0 ** rng.uniform(-7, 0.2, (n, 2, nr))
    S = np.clip(1.0 - u, 0.0, None)
    with np.errstate(divide="ignore"):
        LS = np.log(S)
    S[:, 0][M != M] = np.inf  # a NaN-mass region with a non-finite ratio
    out = np.zeros((n + 1, 2))
    categorical_kl_regions(np.ones(n, dtype=np.bool_), M, S, LS, n, offset, out)
    ref = _kl_regions_reference(M, S, LS, n, offset)
    assert np.array_equal(out[:n].view(np.int64), ref.view(np.int64))
    assert np.all(out[n] == 0.0)  # rows beyond n untouched


def test_bernoulli_direct_matches_direct_formula() -> None:
    rng = np.random.default_rng(6)
    q = rng.random((7, 9))
    q /= q.sum()
    kern = rng.uniform(0.01, 1.0, (7, 9))
    post = q * kern / (q * kern).sum()
    t = post * np.log(post / q) + (1 - post) * np.log((1 - post) / (1 - q))
    assert C.bernoulli_direct(q, kern) == pytest.approx(t.sum(), rel=1e-9)
    ld = divergences_ld(q, kern)[1]
    assert C.bernoulli_direct(q, kern) == pytest.approx(ld, rel=1e-13)


def test_series_bound_table() -> None:
    """u_max(N) satisfies the truncation bound and grows with N."""
    for n in range(2, C.N_MAX + 1):
        u = C.U_MAX[n]
        assert 2 * u ** (n - 1) / (n * (n + 1) * (1 - u)) <= C.TOL * (1 + 1e-9)
        # The bound is a real remainder bound: check it against the series itself.
        tail = sum(u**k / (k * (k - 1)) for k in range(n + 1, 400))
        assert tail <= C.TOL * u * u / 2 * (1 + 1e-9)
    assert np.all(np.diff(C.U_MAX[2:]) > 0)


def _orders_reference(q: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Each cell's series order by its definition, cell by cell: the smallest N ≥ 2 with
    q·σ/(1 − q) ≤ u_max(N), N_MAX + 1 beyond the table, 0 for an empty or full cell."""
    need = np.zeros(q.shape, dtype=np.int64)
    ratio = np.zeros(q.shape)
    for idx, v in np.ndenumerate(q):
        if v <= 0.0 or v >= 1.0:
            continue
        ratio[idx] = v / (1.0 - v)
        u = ratio[idx] * sigma
        nd = 2
        while nd <= C.N_MAX and u > C.U_MAX[nd]:
            nd += 1
        need[idx] = nd
    return need, ratio


@pytest.mark.parametrize("seed", range(6))
def test_series_orders_against_cell_by_cell_reference(seed: int) -> None:
    """The branch-free orders pass: each cell's order and ratio, and the count of cells
    needing more than each order, as the definition gives them, on beliefs spanning every
    order (empty, full and NaN cells included: a NaN needs order 2, as before)."""
    rng = np.random.default_rng(seed)
    q = 10.0 ** rng.uniform(-12, -0.05, (23, 37))
    q[rng.random(q.shape) < 0.05] = 0.0
    q[0, 0], q[1, 1] = 1.0, 1.5
    if seed % 2:
        q[2, 2] = np.nan
    sigma = [0.3, 1.0, 4.0, 25.0, 1e3, np.inf][seed]
    need = np.full(q.shape, -1, dtype=np.int8)
    ratio = np.full(q.shape, -1.0)
    above = np.full(C.N_MAX + 1, -1, dtype=np.int64)
    C.series_orders(q, sigma, need, ratio, above)
    ref_need, ref_ratio = _orders_reference(q, sigma)
    assert np.array_equal(need, ref_need)
    used = ref_need > 0
    assert np.array_equal(ratio[used], ref_ratio[used], equal_nan=True)
    for m in range(2, C.N_MAX + 1):
        assert above[m] == np.count_nonzero(ref_need > m)
    if np.isfinite(sigma):
        assert len(np.unique(ref_need)) >= 5  # the belief reaches several orders


def test_naive_float64_bernoulli_formula_is_the_inaccurate_one() -> None:
    """Why the brute force runs in long double: the naive float64 sum cancels badly."""
    grid = Grid(100, 50, 5.0)
    rng = np.random.default_rng(0)
    q = rng.random(grid.shape)
    q /= q.sum()
    kern = package_kernel(grid, 25, 50, False, 1.0, 2.0, True)
    post = q * kern / (q * kern).sum()
    naive = float(np.sum((1 - post) * np.log((1 - post) / (1 - q))))
    accurate = divergences_ld(q, kern)[1] - divergences_ld(q, kern)[0]
    fast = C.bernoulli_direct(q, kern) - categorical_kl_direct(q, kern)
    assert abs(fast - accurate) <= 1e-9 * abs(accurate)
    assert abs(naive - accurate) > 1e-3 * abs(fast - accurate)  # naive is far worse


@pytest.mark.parametrize("case", ["north_row", "corner_cell"])
def test_fast_ig_equals_brute_force_with_land_around_the_edge_band(case: str) -> None:
    """Land leaves only the north row of the candidate window, or only the north-east corner
    cell: the band candidates' window centres lie outside the remaining candidates' rotated
    span (by two cells in the corner), which must then include them."""
    grid = Grid(100, 50, 5.0)
    ny, nx = grid.shape
    land = np.zeros(grid.shape, dtype=bool)
    if case == "north_row":
        land[ny - 12 : ny - 1, 20:80] = True
        boat, n_water = (ny - 1, 50), 11
    else:
        land[ny - 12 :, nx - 12 :] = True
        land[ny - 1, nx - 1] = False
        boat, n_water = (ny - 1, nx - 1), 1
    rng = np.random.default_rng(11)
    belief = rng.random(grid.shape) ** 3
    belief[land] = 0.0
    trs = {}
    for method in ("proposed", "cimb"):
        ctx = TrackerContext(**{**context(grid).__dict__, "land": land})
        tr = make_tracker(method, ctx)
        tr.set_state(belief, (-100.0, 30.0), grid.centre(*boat))
        trs[method] = tr
    iy, ix = trs["proposed"].candidates()
    assert np.all(iy == ny - 1) and len(iy) == n_water
    compare(trs, brute_force(trs["proposed"], package_kernel))


@pytest.mark.parametrize("iy,ix", [(49, 50), (48, 99), (49, 99), (20, 98)])
def test_fast_ig_equals_brute_force_one_cell_window_in_the_band(iy: int, ix: int) -> None:
    """A one-cell candidate window in the band: its window's centre is a cell away, outside
    the candidates' own span (the tables leave room for it)."""
    grid = Grid(100, 50, 5.0)
    rng = np.random.default_rng(iy + ix)
    trs = trackers_at(grid, make_belief("random", grid, rng), iy, ix, (0.0, 0.0), "authors", 1)
    assert len(trs["proposed"].candidates()[0]) == 1
    compare(trs, brute_force(trs["proposed"], package_kernel))
