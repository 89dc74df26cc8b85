"""Kernel values against hand-computed numbers; closed-form propagation = the authors' BFS."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sourcetrack.grid import Grid
from sourcetrack.trackers.flood_fill import closed_form_labels
from sourcetrack.trackers.kernel_regions import (
    N_REGIONS,
    axis_range,
    gaussian_density,
    is_regular,
    multiply_normalise,
    multiply_normalise_offsets,
    offset_labels,
    region_label,
    window_centre,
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


BAND_SHAPES = [(a, b) for a in range(1, 17) for b in range(1, 17)] + [
    (50, 100), (100, 50), (7, 200), (200, 7), (101, 103),
]  # fmt: skip


def band_cells(ny: int, nx: int) -> list[tuple[int, int]]:
    """Every probe cell of the authors' edge band (two rows / columns at north and east)."""
    return [(r, c) for r in range(ny) for c in range(nx) if not is_regular(r, c, ny, nx, True)]


def test_band_fills_are_unions_of_closed_form_regions_around_their_window_centre() -> None:
    """Every band cell of every swept grid: the exact fill's labels are constant on each
    closed-form region around ``window_centre`` (what lets its region sums come from the
    prefix tables), and ``BandSet`` holds that map."""
    n = 0
    for ny, nx in BAND_SHAPES:
        work = KernelWork(Grid(nx, ny, 5.0), True)
        table = offset_labels(ny, nx)
        for iy, ix in band_cells(ny, nx):
            labels = work.band_map(iy, ix)[0]
            cy, cx = window_centre(iy, ny, True), window_centre(ix, nx, True)
            assert (cy, cx) == (iy, ix) or not is_regular(iy, ix, ny, nx, True)
            region = table[ny - 1 - cy : 2 * ny - 1 - cy, nx - 1 - cx : 2 * nx - 1 - cx]
            out = np.empty(N_REGIONS, dtype=np.int64)
            assert closed_form_labels(labels, cy, cx, table, out), (ny, nx, iy, ix)
            for rg in range(N_REGIONS):
                cells = labels[region == rg]
                assert (out[rg] == -1) == (cells.size == 0)
                assert np.all(cells == out[rg])
            n += 1
    assert n > 5000
    # The check can fail: one cell moved to another label is no longer a union.
    ny, nx = 50, 100
    labels = KernelWork(Grid(nx, ny, 5.0), True).band_map(49, 40)[0].copy()
    labels[10, 20] = (labels[10, 20] + 1) % 25
    cy, cx = window_centre(49, ny, True), window_centre(40, nx, True)
    assert not closed_form_labels(labels, cy, cx, offset_labels(ny, nx), np.empty(25, np.int64))


@pytest.mark.parametrize("ny,nx", [(50, 100), (7, 9), (5, 3), (2, 11)])
def test_band_partition_holds_for_the_plain_flood_fill(ny: int, nx: int) -> None:
    """Independent of the package's fill: the plain BFS (``bfs_reference``) with distinct random
    window values is constant on every closed-form region around the window's centre."""
    rng = np.random.default_rng(ny * nx)
    n = 0
    for iy, ix in band_cells(ny, nx)[:: max(1, len(band_cells(ny, nx)) // 40)]:
        ref = bfs_reference(random_local(rng, iy, ix, ny, nx, True), iy, ix, ny, nx, True)
        cy, cx = window_centre(iy, ny, True), window_centre(ix, nx, True)
        region = np.array([[region_label(r - cy, c - cx) for c in range(nx)] for r in range(ny)])
        for rg in np.unique(region):
            values = ref[region == rg]
            assert np.all(values == values[0]), (iy, ix, rg)
        n += 1
    assert n > 0


def test_band_set_holds_each_candidates_window_centre_and_region_labels() -> None:
    grid = Grid(100, 50, 5.0)
    work = KernelWork(grid, True)
    cand_iy = np.array([49, 49, 48, 49, 30, 48], dtype=np.int64)
    cand_ix = np.array([10, 11, 11, 99, 98, 0], dtype=np.int64)
    band = work.band_set(("test", 1), cand_iy, cand_ix, np.zeros(len(cand_iy), dtype=np.bool_))
    table = offset_labels(50, 100)
    for j, k in enumerate(band.cand):
        iy, ix = int(cand_iy[k]), int(cand_ix[k])
        cy, cx = band.centre[j]
        assert (cy, cx) == (window_centre(iy, 50, True), window_centre(ix, 100, True))
        region = table[49 - cy : 99 - cy, 99 - cx : 199 - cx]
        assert np.array_equal(band.labels[j], band.region_label[j][region])
    assert tuple(band.centre[3]) == (48, 98) and tuple(band.centre[5]) == (48, 0)


def test_a_band_fill_that_is_not_a_union_of_regions_is_one_clear_error(monkeypatch) -> None:
    """Should the partition ever fail, the trial stops with one line naming the cell and grid
    (WorkError: exit code 1), never a wrong sum."""
    from sourcetrack.errors import WorkError
    from sourcetrack.trackers import kernel_work

    monkeypatch.setattr(kernel_work, "_CLOSED_FORM", {})
    monkeypatch.setattr(kernel_work, "closed_form_labels", lambda *args: False)
    work = KernelWork(Grid(100, 50, 5.0), True)
    with pytest.raises(WorkError, match=r"edge-band cell \(49, 10\) on a 50 x 100 grid") as err:
        work.band_set(("test-fail", 1), np.array([49]), np.array([10]), np.array([False]))
    assert "\n" not in str(err.value)
