"""The bessel tracker's compiled short cuts give exactly what their plain forms give: the Bayes
update's table factors, the candidate window, the tie choice, the entropy pass's reuse and row
ranges (slow, obviously correct references in plain Python and numpy)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sourcetrack.grid import Grid
from sourcetrack.trackers import bessel as B

SHIPPED = B.BesselModel(0.5, 600.0, (-1.2247, 1.2247), B.CALIBRATED_EMISSION_RATE_PER_S, 2.5)


def reference_bayes(p: np.ndarray, log_lik: np.ndarray, cy: int, cx: int, zero: bool
                    ) -> np.ndarray:
    """The update as first written: max shift, e^(log L − m) per cell, normalise (twice if the
    sum drifted), all in row-major order with Python's math.exp."""
    p = p.copy()
    ny, nx = p.shape
    m = -math.inf
    for iy in range(ny):
        for ix in range(nx):
            if p[iy, ix] > 0.0 and log_lik[iy, ix] > m:
                m = float(log_lik[iy, ix])
    total = 0.0
    for iy in range(ny):
        for ix in range(nx):
            if p[iy, ix] > 0.0:
                p[iy, ix] = p[iy, ix] * math.exp(float(log_lik[iy, ix]) - m)
                total += p[iy, ix]
    if zero and total - p[cy, cx] > 0.0:
        total -= p[cy, cx]
        p[cy, cx] = 0.0
    inv = 1.0 / total
    s = 0.0
    for iy in range(ny):
        for ix in range(nx):
            p[iy, ix] *= inv
            s += p[iy, ix]
    if s != 1.0:
        p *= 1.0 / s
    return p


@pytest.mark.parametrize("hit", [False, True])
def test_bayes_update_with_table_factors_is_the_exp_formula_bit_for_bit(hit):
    g = Grid(30, 16, 5.0)
    t = B.offset_tables(g, SHIPPED, 1.0)
    rng = np.random.default_rng(4)
    p = rng.random(g.shape) ** 4
    p[rng.random(g.shape) < 0.1] = 0.0
    p /= p.sum()
    log_t, lik_t, win_t = ((t.log_p_hit, t.lik_hit, t.hit_window_max) if hit else
                           (t.log_p_miss, t.lik_miss, t.miss_window_max))
    shifted_cells = 0
    for iy, ix in ((0, 0), (15, 29), (7, 3), (3, 20), (8, 14), (8, 14)):
        log_lik = t.window(log_t, iy, ix)
        lik = t.window(lik_t, iy, ix)
        support = log_lik[p > 0]
        m = support.max()
        shifted_cells += np.count_nonzero(support - m != support)  # cells that need an exp
        for zero in (False, True):
            want = reference_bayes(p, log_lik, iy, ix, zero)
            got = p.copy()
            B._bayes_update(got, log_lik, lik, iy, ix, zero, win_t[iy, ix])
            assert got.tobytes() == want.tobytes()
        p = want
        p[int(win_t[iy, ix, 1]), int(win_t[iy, ix, 2])] = 0.0  # next time: the hint's cell out
        p /= p.sum()
    if not hit:
        assert shifted_cells > 0  # both branches (table entry, exp) were exercised


def test_window_maxima_are_the_windows_maxima():
    g = Grid(13, 7, 5.0)
    t = B.offset_tables(g, SHIPPED, 1.0)
    rng = np.random.default_rng(2)
    tables = [t.log_p_miss, t.log_p_hit, rng.integers(0, 3, t.mu.shape).astype(float)]
    for table in tables:
        got = B.window_maxima(table, g.ny, g.nx)
        for iy in range(g.ny):
            for ix in range(g.nx):
                w = t.window(table, iy, ix)
                m, r, c = got[iy, ix]
                assert m == w.max() and w[int(r), int(c)] == m


def test_exp_tables_are_the_compiled_exp_of_the_log_tables():
    t = B.offset_tables(Grid(20, 10, 5.0), SHIPPED, 1.0)
    for log_t, lik in ((t.log_p_miss, t.lik_miss), (t.log_p_hit, t.lik_hit)):
        assert lik.tobytes() == np.array([math.exp(v) for v in log_t.ravel()]).tobytes()
        assert not lik.flags.writeable


def test_support_rows_bound_the_rows_with_support():
    t = B.offset_tables(Grid(60, 30, 5.0), SHIPPED, 1.0)
    rows = np.flatnonzero(t.support_hi > t.support_lo)
    assert t.support_rows == (rows[0], rows[-1] + 1)


@pytest.mark.parametrize("cell", [(0, 0), (2, 3), (9, 14), (5, 7), (-3, 4), (12, 30)])
@pytest.mark.parametrize("window", [1, 5, 11])
def test_candidate_cells_are_the_row_major_block(cell, window):
    g = Grid(15, 10, 5.0)
    iy, ix = cell
    h = window // 2
    want = [(y, x) for y in range(max(iy - h, 0), min(iy + h, g.ny - 1) + 1)
            for x in range(max(ix - h, 0), min(ix + h, g.nx - 1) + 1)]
    cy, cx = B.candidate_cells(g, iy, ix, window)
    assert cy.dtype == cx.dtype == np.int64
    assert list(zip(cy.tolist(), cx.tolist(), strict=True)) == want


def reference_choice(delta_s, xy, position):
    best = float(np.min(delta_s))
    tied = np.flatnonzero(delta_s <= best + 1e-12)
    d2 = (xy[tied, 0] - position[0]) ** 2 + (xy[tied, 1] - position[1]) ** 2
    return int(tied[int(np.argmin(d2))])


def test_choose_candidate_compiled_equals_the_numpy_rule():
    rng = np.random.default_rng(9)
    for _ in range(300):
        n = int(rng.integers(1, 40))
        ds = rng.choice([0.0, -1e-13, -0.5, -0.5 + 4e-13, -0.3], n) + rng.normal(0, 1e-14, n)
        xy = rng.choice([-5.0, 0.0, 5.0, 10.0], (n, 2))
        pos = (float(rng.choice([0.0, 2.5, -2.5])), float(rng.choice([0.0, 2.5])))
        assert B.choose_candidate(ds, xy, pos) == reference_choice(ds, xy, pos)


def test_a_nan_in_delta_s_still_takes_the_numpy_path():
    xy = np.zeros((3, 2))
    with pytest.raises(ValueError):
        B.choose_candidate(np.array([0.0, math.nan, 1.0]), xy, (0.0, 0.0))


def test_entropy_pass_with_many_equal_values_matches_the_brute_force_entropy():
    g = Grid(40, 20, 5.0)
    t = B.offset_tables(g, SHIPPED, 1.0)
    p = np.full(g.shape, 1.0)
    p[5:9, 10:30] = 3.0  # runs of equal values (the pass reuses p log p along them)
    p[12, :] = 0.0  # an empty row
    p /= p.sum()
    cy, cx = B.candidate_cells(g, 6, 20, 5)
    scratch = B.EntropyScratch.for_shape(g.shape)
    work = np.empty(g.shape)
    B.expected_entropy_change(p, t, cy, cx, work=work, scratch=scratch)
    want = np.where(p > 0, p * np.log(np.where(p > 0, p, 1.0)), 0.0)
    np.testing.assert_allclose(scratch.plogp, want, rtol=1e-15, atol=0)
    for iy in range(g.ny):
        nz = np.flatnonzero(p[iy] >= B.FLUSH_BELIEF)
        lo, hi = (nz[0], nz[-1] + 1) if len(nz) else (g.nx, 0)
        assert (scratch.row_lo[iy], scratch.row_hi[iy]) == (lo, hi)
