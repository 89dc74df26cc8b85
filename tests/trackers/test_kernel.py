"""Kernel values against hand-computed numbers; closed-form propagation = the authors' BFS."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sourcetrack.grid import Grid
from sourcetrack.trackers.flood_fill import band_region_sums, label_events
from sourcetrack.trackers.kernel_regions import (
    axis_range,
    gaussian_density,
    is_regular,
    multiply_normalise,
    multiply_normalise_offsets,
    offset_labels,
    wrap_angle,
)
from sourcetrack.trackers.kernel_work import KernelWork
from sourcetrack.trackers.reference_kernels import (
    flood_fill_kernel,
    local_kernel,
    propagated_kernel,
)

N0 = 1.0 / math.sqrt(2.0 * math.pi)  # N(0; 1)


def axis_window(i: int, n: int, authors: bool) -> range:
    """The authors' ``start = max(k − 1, 0), size = min(n − start, 3)`` in grid_map's index
    order k = n − 1 − i (grid_map index 0 is the east / north edge), or symmetric clipping."""
    if authors:
        k = n - 1 - i
        start = max(k - 1, 0)
        size = min(n - start, 3)
        return range(n - start - size, n - start)
    return range(max(i - 1, 0), min(i + 1, n - 1) + 1)


def bfs_reference(local: dict, iy: int, ix: int, ny: int, nx: int, authors: bool) -> np.ndarray:
    """Plain flood fill as the authors' C++ does it (sets, ring by ring, max on revisits).

    ``local`` maps the window's cells (r, c) to their kernel value. The vehicle's own cell is
    closed from the start, the other window cells are the first open ring; every neighbourhood
    (the window included) comes from ``axis_window``.
    """
    out = np.zeros((ny, nx))
    closed: set[tuple[int, int]] = set()
    open_: set[tuple[int, int]] = set()
    for r in axis_window(iy, ny, authors):
        for c in axis_window(ix, nx, authors):
            out[r, c] = local[(r, c)]
            (closed if (r, c) == (iy, ix) else open_).add((r, c))
    while open_:
        active = sorted(open_)
        closed.update(active)
        open_ = set()
        for r, c in active:
            for rr in axis_window(r, ny, authors):
                for cc in axis_window(c, nx, authors):
                    if (rr, cc) in closed:
                        continue
                    if (rr, cc) not in open_:
                        out[rr, cc] = out[r, c]
                        open_.add((rr, cc))
                    else:
                        out[rr, cc] = max(out[r, c], out[rr, cc])
    return out


def random_local(rng, iy: int, ix: int, ny: int, nx: int, authors: bool) -> dict:
    """Distinct random values on the rule's window: makes every max observable."""
    return {
        (r, c): rng.uniform(0.01, 1.0)
        for r in axis_window(iy, ny, authors)
        for c in axis_window(ix, nx, authors)
    }


def fast_kernel(local: dict, iy: int, ix: int, ny: int, nx: int, authors: bool) -> np.ndarray:
    """What the tracker computes: closed form where regular, exact flood fill in the band."""
    w = np.zeros((3, 3))
    if is_regular(iy, ix, ny, nx, authors):
        for (r, c), v in local.items():
            w[r - iy + 1, c - ix + 1] = v
        return propagated_kernel(w, iy, ix, (ny, nx))
    r_lo = min(axis_window(iy, ny, authors))
    c_lo = min(axis_window(ix, nx, authors))
    for (r, c), v in local.items():
        w[r - r_lo, c - c_lo] = v
    return flood_fill_kernel(w, iy, ix, (ny, nx), authors)


def positions(ny: int, nx: int):
    """Interior, all four edges, all four corners, and one and two cells in from them."""
    pts = set()
    for r in (0, 1, 2, ny // 2, ny - 3, ny - 2, ny - 1):
        for c in (0, 1, 2, nx // 2, nx - 3, nx - 2, nx - 1):
            pts.add((min(max(r, 0), ny - 1), min(max(c, 0), nx - 1)))
    return sorted(pts)


RULES = [pytest.param(True, id="authors"), pytest.param(False, id="symmetric")]


@pytest.mark.parametrize("authors", RULES)
@pytest.mark.parametrize("ny,nx", [(50, 100), (7, 9), (12, 5), (2, 2), (3, 3), (2, 11), (1, 6)])
def test_fast_kernel_equals_bfs_cell_for_cell(ny: int, nx: int, authors: bool) -> None:
    rng = np.random.default_rng(ny * 1000 + nx)
    for iy, ix in positions(ny, nx):
        local = random_local(rng, iy, ix, ny, nx, authors)
        ref = bfs_reference(local, iy, ix, ny, nx, authors)
        fast = fast_kernel(local, iy, ix, ny, nx, authors)
        np.testing.assert_array_equal(fast, ref, err_msg=f"grid {ny}x{nx}, vehicle {(iy, ix)}")


@pytest.mark.parametrize("authors", RULES)
def test_every_position_of_a_small_grid(authors: bool) -> None:
    """Exhaustive sweep: the closed form holds everywhere it claims to, the fill elsewhere."""
    ny, nx = 8, 10
    rng = np.random.default_rng(5)
    for iy in range(ny):
        for ix in range(nx):
            local = random_local(rng, iy, ix, ny, nx, authors)
            ref = bfs_reference(local, iy, ix, ny, nx, authors)
            np.testing.assert_array_equal(fast_kernel(local, iy, ix, ny, nx, authors), ref)
            # The exact fill is valid everywhere, not only in the band.
            r_lo, c_lo = min(axis_window(iy, ny, authors)), min(axis_window(ix, nx, authors))
            w = np.zeros((3, 3))
            for (r, c), v in local.items():
                w[r - r_lo, c - c_lo] = v
            np.testing.assert_array_equal(flood_fill_kernel(w, iy, ix, (ny, nx), authors), ref)


def test_authors_rule_shifts_the_window_only_at_north_and_east_edges() -> None:
    n = 10
    assert list(axis_window(n - 1, n, True)) == [n - 3, n - 2, n - 1]
    assert list(axis_window(n - 1, n, False)) == [n - 2, n - 1]
    assert list(axis_window(0, n, True)) == list(axis_window(0, n, False)) == [0, 1]
    for i in range(n):
        assert tuple(axis_range(i, n, 1, True)) == (
            min(axis_window(i, n, True)), max(axis_window(i, n, True)))  # fmt: skip
        assert tuple(axis_range(i, n, 1, False)) == (
            min(axis_window(i, n, False)), max(axis_window(i, n, False)))  # fmt: skip
    # Candidate windows (half-width 5): shifted inward at the east/north edge, clipped at west.
    assert tuple(axis_range(n + 10 - 1, n + 10, 5, True)) == (n + 10 - 11, n + 10 - 1)
    assert tuple(axis_range(0, 20, 5, True)) == (0, 5)


def test_bfs_equality_on_real_kernels() -> None:
    """Real (tied-value) kernels from the angular Gaussian, on the 100 × 50 tracker grid."""
    grid = Grid(100, 50, 5.0)
    rng = np.random.default_rng(7)
    for authors in (True, False):
        work = KernelWork(grid, authors)
        both = ((True, 1.0), (False, 2.0))
        cases = [((25, 50), both), ((48, 98), both), ((1, 1), both)]
        edges = [(0, 0), (0, 99), (49, 0), (49, 99), (0, 40), (49, 60), (20, 0), (30, 99)]
        cases += [(pos, (both[n % 2],)) for n, pos in enumerate(edges)]
        for (iy, ix), outcomes in cases:
            for hit, sigma in outcomes:
                cx, cy = grid.centre(iy, ix)
                x, y = cx + rng.uniform(-2.4, 2.4), cy + rng.uniform(-2.4, 2.4)
                ideal = rng.uniform(-math.pi, math.pi)
                fast = work.full_kernel(x, y, iy, ix, hit, ideal, sigma).copy()
                local = {}
                for r in axis_window(iy, grid.ny, authors):
                    for c in axis_window(ix, grid.nx, authors):
                        if (r, c) == (iy, ix):
                            local[(r, c)] = gaussian_density(0.0 if hit else math.pi, sigma)
                        else:
                            px, py = grid.centre(r, c)
                            d = wrap_angle(ideal - math.atan2(py - y, px - x))
                            local[(r, c)] = gaussian_density(d, sigma)
                ref = bfs_reference(local, iy, ix, grid.ny, grid.nx, authors)
                np.testing.assert_allclose(fast, ref, rtol=1e-15, atol=0)


def test_region_values_take_at_most_nine_distinct_values() -> None:
    rng = np.random.default_rng(3)
    local = random_local(rng, 5, 5, 11, 11, False)
    k = fast_kernel(local, 5, 5, 11, 11, False)
    assert set(np.unique(k)) == set(local.values())


def test_hit_kernel_hand_computed() -> None:
    """Flow to the east: the ideal (upstream) direction is west, σ = 1 rad."""
    grid = Grid(10, 10, 5.0)
    iy, ix = 4, 6
    pos = grid.centre(iy, ix)
    w = local_kernel(grid, pos, True, math.pi, 1.0)
    e = math.exp
    expected = np.array(
        [
            # south row: SW (bearing −3π/4 → diff π/4), S (diff π/2), SE (diff 3π/4)
            [N0 * e(-(math.pi / 4) ** 2 / 2), N0 * e(-(math.pi / 2) ** 2 / 2),
             N0 * e(-(3 * math.pi / 4) ** 2 / 2)],
            # middle row: W (diff 0), own cell N(0; 1), E (diff π)
            [N0, N0, N0 * e(-(math.pi**2) / 2)],
            [N0 * e(-(math.pi / 4) ** 2 / 2), N0 * e(-(math.pi / 2) ** 2 / 2),
             N0 * e(-(3 * math.pi / 4) ** 2 / 2)],
        ]
    )  # fmt: skip
    np.testing.assert_allclose(w, expected, rtol=1e-14)
    assert w[1, 0] == pytest.approx(0.3989422804014327, rel=1e-15)
    assert w[1, 2] == pytest.approx(0.00286914634635448, rel=1e-13)  # N(π; 1)
    assert w[0, 0] == pytest.approx(0.29306417380007, rel=1e-13)  # N(π/4; 1)


def test_miss_kernel_hand_computed_off_centre() -> None:
    """Miss, σ = 2, vehicle off its cell centre: bearings come from the true position."""
    grid = Grid(10, 10, 5.0)
    iy, ix = 4, 6
    cx, cy = grid.centre(iy, ix)
    pos = (cx + 1.0, cy - 2.0)
    ideal = math.atan2(30.0, -40.0)  # towards a last hit up and to the west
    w = local_kernel(grid, pos, False, ideal, 2.0)
    # Own cell: N(π; 2).
    assert w[1, 1] == pytest.approx(0.0580885758293958, rel=1e-13)  # N(π; 2)
    # North-east neighbour: centre (cx + 5, cy + 5); bearing atan2(7, 4).
    d = ideal - math.atan2(7.0, 4.0)
    assert w[2, 2] == pytest.approx(math.exp(-(d**2) / 8) / (2 * math.sqrt(2 * math.pi)))
    # West neighbour: bearing atan2(2, −6); the difference wraps to [−π, π].
    d = math.atan2(math.sin(ideal - math.atan2(2.0, -6.0)), math.cos(ideal - math.atan2(2, -6)))
    assert abs(d) <= math.pi
    assert w[1, 0] == pytest.approx(math.exp(-(d**2) / 8) / (2 * math.sqrt(2 * math.pi)))


def test_wrap_angle_uses_the_short_way_round() -> None:
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-3 * math.pi / 2) == pytest.approx(math.pi / 2)
    assert gaussian_density(7 * math.pi / 4 - 2 * math.pi, 1.0) == pytest.approx(
        gaussian_density(wrap_angle(7 * math.pi / 4), 1.0)
    )


def test_off_grid_window_cells_are_zero_at_a_corner() -> None:
    grid = Grid(6, 4, 5.0)
    w = local_kernel(grid, grid.centre(0, 5), True, 0.3, 1.0)
    assert (w[0, :] == 0).all() and (w[:, 2] == 0).all()
    assert (w[1:, :2] > 0).all()


def test_multiply_normalise_matches_direct_formula() -> None:
    rng = np.random.default_rng(11)
    ny, nx = 9, 13
    belief = rng.random((ny, nx))
    belief /= belief.sum()
    local = random_local(rng, 0, 4, ny, nx, False)
    w = np.zeros((3, 3))
    for (r, c), v in local.items():
        w[r + 1, c - 4 + 1] = v
    kern = bfs_reference(local, 0, 4, ny, nx, False)
    kn = kern / kern.sum()
    expected = belief * kn / (belief * kn).sum()
    b = belief.copy()
    multiply_normalise(b, w, 0, 4, np.empty(25))
    np.testing.assert_allclose(b, expected, rtol=1e-13)
    assert b.sum() == pytest.approx(1.0, abs=1e-14)


@pytest.mark.parametrize("ny,nx", [(9, 13), (50, 100), (1, 5)])
def test_update_from_offset_labels_is_the_closed_form_update(ny: int, nx: int) -> None:
    """The update reading labels from the offset table gives the closed form's belief to the
    bit, for vehicle cells everywhere (corners and edges included)."""
    rng = np.random.default_rng(nx)
    table = offset_labels(ny, nx)
    belief = rng.random((ny, nx)) ** 4
    belief /= belief.sum()
    for iy in sorted({0, ny // 2, ny - 1}):
        for ix in sorted({0, 1, nx // 3, nx - 2, nx - 1}):
            w = rng.random((3, 3)) + 0.01
            a, b = belief.copy(), belief.copy()
            za = multiply_normalise(a, w, iy, ix, np.empty(25))
            zb = multiply_normalise_offsets(b, w, iy, ix, np.empty(25), table)
            assert za == zb and a.tobytes() == b.tobytes()


def test_band_sums_from_label_runs_equal_the_cell_by_cell_sums() -> None:
    """The edge-band candidates' region masses from the label runs are, bit for bit, the sums
    a cell-by-cell pass in row-major order gives; the runs' events are every label change of
    every map, by row, column and map."""
    grid = Grid(100, 50, 5.0)
    work = KernelWork(grid, True)
    cand_iy = np.array([49, 49, 48, 49, 30, 48], dtype=np.int64)
    cand_ix = np.array([10, 11, 11, 99, 98, 0], dtype=np.int64)
    band = work.band_set(("test", 1), cand_iy, cand_ix, np.zeros(len(cand_iy), dtype=np.bool_))
    labels = band.labels
    nb, ny, nx = labels.shape
    expected_events = [(r, c, j, labels[j, r, c]) for r in range(ny) for c in range(1, nx)
                       for j in range(nb) if labels[j, r, c] != labels[j, r, c - 1]]  # fmt: skip
    got = [(r, int(band.col[e]), int(band.slot[e]), int(band.new[e]))
           for r in range(ny) for e in range(band.row_start[r], band.row_start[r + 1])]  # fmt: skip
    assert got == [(r, c, j, int(v)) for r, c, j, v in expected_events]
    assert np.array_equal(band.first, labels[:, :, 0].T)
    direct = label_events(labels)  # the stand-alone version agrees
    for a, b in zip(direct, (band.first, band.row_start, band.col, band.slot, band.new),
                    strict=True):  # fmt: skip
        assert np.array_equal(a, b)
    rng = np.random.default_rng(5)
    q = rng.random((ny, nx)) ** 6
    out = np.empty((nb, 25))
    band_region_sums(q, nb, band.first, band.row_start, band.col, band.slot, band.new,
                     np.empty(nb), np.empty(nb, dtype=np.int64), out)  # fmt: skip
    ref = np.zeros((nb, 25))
    for r in range(ny):
        for c in range(nx):
            for j in range(nb):
                ref[j, labels[j, r, c]] += q[r, c]
    assert out.tobytes() == ref.tobytes()
