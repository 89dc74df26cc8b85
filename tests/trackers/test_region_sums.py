"""Region sums from the binned rotated prefix table equal direct sums over the region labels."""

from __future__ import annotations

import numpy as np
import pytest

from sourcetrack.trackers.kernel_regions import N_REGIONS, region_label
from sourcetrack.trackers.region_sums import (
    SQUARE_FLOOR,
    binned_prefix_dd,
    outer_region_sums,
    rotated_bin,
    rotated_span,
    row_bin_runs,
    table_shape,
    two_sum,
    window_sums,
)
from tests.trackers.test_kernel import positions

NO_SQUARES = np.zeros((0, 0, 1))


@pytest.mark.parametrize("ny,nx", [(50, 100), (7, 9), (3, 4)])
def test_region_sums_equal_direct_sums(ny: int, nx: int) -> None:
    """The O(1) binned rotated-prefix region sums equal a bincount over the region labels."""
    rng = np.random.default_rng(nx)
    q = rng.random((ny, nx))
    half = 5
    hi = np.empty(table_shape(half))
    lo = np.empty(table_shape(half))
    out = np.empty(N_REGIONS)
    for iy0, ix0 in positions(ny, nx):
        # All candidates of a window around (iy0, ix0) share one table.
        rows = range(max(iy0 - half, 0), min(iy0 + half, ny - 1) + 1)
        cols = range(max(ix0 - half, 0), min(ix0 + half, nx - 1) + 1)
        cand = np.array([(r, c) for r in rows for c in cols], dtype=np.int64)
        a_lo, b_lo = rotated_span(
            cand[:, 0].copy(), cand[:, 1].copy(), len(cand), ny, nx, False
        )
        binned_prefix_dd(q, a_lo, b_lo, hi, lo, NO_SQUARES)
        assert hi[-1, -1] + lo[-1, -1] == pytest.approx(q.sum(), rel=1e-15)
        for iy, ix in cand[:: max(1, len(cand) // 7)]:
            labels = np.array(
                [[region_label(r - iy, c - ix) for c in range(nx)] for r in range(ny)]
            )
            direct = np.bincount(labels.ravel(), weights=q.ravel(), minlength=N_REGIONS)
            outer_region_sums(hi, lo, a_lo, b_lo, int(iy), int(ix), nx, out)
            window_sums(q, int(iy), int(ix), out)
            np.testing.assert_allclose(out, direct, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("ny,nx", [(50, 100), (7, 9), (3, 4), (40, 1)])
def test_row_runs_give_each_cell_its_rotated_bin(ny: int, nx: int) -> None:
    """The runs of a row visit the table slot ``rotated_bin`` gives each cell, for spans that
    put the exact bins inside, across and beyond the grid."""
    nb = table_shape(5)[0] - 1
    runs = np.empty((6, 3), dtype=np.int64)
    for a_lo in range(-nb - 2, nx + ny + 2, 3):
        for b_lo in range(-nb - 2, nx + ny + 2, 5):
            for r in range(ny):
                n = row_bin_runs(r, nx, a_lo, b_lo, nb, runs)
                assert runs[0, 0] == 0 and runs[n, 0] == nx and n <= 5
                for s in range(n):
                    for c in range(runs[s, 0], runs[s + 1, 0]):
                        ia = rotated_bin(r - c + nx - 1, a_lo, nb) + 1
                        ib = rotated_bin(r + c, b_lo, nb) + 1
                        flat = runs[s, 1] + (c - runs[s, 0]) * runs[s, 2]
                        assert flat == ia * (nb + 1) + ib


def test_prefix_table_is_the_cell_by_cell_double_double() -> None:
    """binned_prefix_dd's bins hold, bit for bit, the TwoSums of their cells in row-major
    order (the reference adds them cell by cell), zeros and open bins included."""
    rng = np.random.default_rng(3)
    ny, nx = 30, 60
    q = rng.random((ny, nx)) ** 8
    q[rng.random(q.shape) < 0.2] = 0.0
    shape = table_shape(5)
    nb = shape[0] - 1
    hi, lo = np.empty(shape), np.empty(shape)
    for a_lo, b_lo in ((20, 30), (-40, 80), (90, -5), (0, 0)):
        ref_hi, ref_lo = np.zeros(shape), np.zeros(shape)
        for r in range(ny):
            for c in range(nx):
                if q[r, c] != 0.0:
                    ia = rotated_bin(r - c + nx - 1, a_lo, nb) + 1
                    ib = rotated_bin(r + c, b_lo, nb) + 1
                    t, e = two_sum(ref_hi[ia, ib], q[r, c])
                    ref_hi[ia, ib] = t
                    ref_lo[ia, ib] += e
        binned_prefix_dd(q, a_lo, b_lo, hi, lo, NO_SQUARES)
        # The prefix passes are not invertible exactly: run them on the reference bins too.
        again_hi, again_lo = np.empty(shape), np.empty(shape)
        _prefix_only(ref_hi, ref_lo, again_hi, again_lo)
        assert hi.tobytes() == again_hi.tobytes() and lo.tobytes() == again_lo.tobytes()


def _prefix_only(bins_hi, bins_lo, hi, lo) -> None:
    """binned_prefix_dd's prefix passes over given bins (a copy of its second half)."""
    nb = hi.shape[0] - 1
    hi[:] = bins_hi
    lo[:] = bins_lo
    for a in range(1, nb + 1):
        s = comp = 0.0
        for b in range(1, nb + 1):
            s, e = two_sum(s, hi[a, b])
            comp += e + lo[a, b]
            hi[a, b] = s
            lo[a, b] = comp
    for a in range(1, nb + 1):
        for b in range(1, nb + 1):
            t, e = two_sum(hi[a, b], hi[a - 1, b])
            hi[a, b] = t
            lo[a, b] += lo[a - 1, b] + e


def test_squares_table_is_the_cell_by_cell_sum() -> None:
    """The squares' table built in the mass pass holds, bit for bit, each bin's v²/(1 − v)
    over its cells with SQUARE_FLOOR ≤ v < 1 added in row-major order, then prefix sums along
    b and then a (the reference adds cell by cell and accumulates with ``np.cumsum``, which
    adds in sequence); the mass table is the same with or without it, and the pass returns
    the largest value below 1."""
    rng = np.random.default_rng(4)
    ny, nx = 30, 60
    q = rng.random((ny, nx)) ** 8
    q[rng.random(q.shape) < 0.2] = 0.0
    q[rng.random(q.shape) < 0.2] = 1e-200  # below the floor
    q[5, 5], q[5, 6] = SQUARE_FLOOR, np.nextafter(SQUARE_FLOOR, 0.0)
    q[3, 7] = 1.0  # a full cell adds nothing to the squares
    shape = table_shape(5)
    nb = shape[0] - 1
    hi, lo, squares = np.empty(shape), np.empty(shape), np.full((*shape, 1), np.nan)
    plain_hi, plain_lo = np.empty(shape), np.empty(shape)
    for a_lo, b_lo in ((20, 30), (-40, 80), (90, -5), (0, 0)):
        bins = np.zeros(shape)
        for r in range(ny):
            for c in range(nx):
                v = q[r, c]
                if SQUARE_FLOOR <= v < 1.0:
                    ia = rotated_bin(r - c + nx - 1, a_lo, nb) + 1
                    ib = rotated_bin(r + c, b_lo, nb) + 1
                    bins[ia, ib] += v * (v / (1.0 - v))
        ref = np.cumsum(np.cumsum(bins, axis=1), axis=0)
        assert binned_prefix_dd(q, a_lo, b_lo, hi, lo, squares) == q[q < 1.0].max()
        assert binned_prefix_dd(q, a_lo, b_lo, plain_hi, plain_lo, NO_SQUARES) == 0.0
        assert squares[:, :, 0].tobytes() == ref.tobytes()
        assert hi.tobytes() == plain_hi.tobytes() and lo.tobytes() == plain_lo.tobytes()
