"""sourcetrack/trackers/sci.py against brute force on random marginals (docs/method.md §7)."""

from __future__ import annotations

import numpy as np
import pytest

from sourcetrack.grid import Grid
from sourcetrack.trackers.sci import credible_intervals, posterior_mean, shortest_run


def brute_shortest_run(mass: np.ndarray, gamma: float) -> tuple[int, int]:
    """Every start, its first end reaching γ of the total; the shortest wins, ties → first."""
    total = float(np.sum(mass, dtype=np.float64))
    best = (0, len(mass) - 1)
    for lo in range(len(mass)):
        acc = 0.0
        for hi in range(lo, len(mass)):
            acc += float(mass[hi])
            if acc >= gamma * total:
                if hi - lo < best[1] - best[0]:
                    best = (lo, hi)
                break
    return best


def marginals(rng: np.random.Generator):
    """Random marginals of several shapes and lengths (the tracker's are 100 and 50 bins)."""
    for n in (1, 2, 5, 50, 100):
        yield rng.dirichlet(np.ones(n))
        yield rng.dirichlet(np.full(n, 0.05))  # spiky
        m = np.exp(-0.5 * ((np.arange(n) - rng.uniform(0, n)) / rng.uniform(0.3, 8)) ** 2)
        yield m / m.sum()  # one bump, possibly cut by an edge
        m = rng.random(n)
        m[rng.random(n) < 0.5] = 0.0
        if m.sum() > 0:
            yield m / m.sum()  # with empty bins
        two = np.zeros(n)
        two[0] = two[-1] = 0.5
        yield two  # mass at both ends: the run must span everything


@pytest.mark.parametrize("gamma", [0.5, 0.9, 0.99, 0.999])
def test_shortest_run_equals_brute_force(gamma: float) -> None:
    rng = np.random.default_rng(int(gamma * 1000))
    count = 0
    for _ in range(40):
        for m in marginals(rng):
            assert shortest_run(m, gamma) == brute_shortest_run(m, gamma), (m, gamma)
            count += 1
    assert count > 500


def test_shortest_run_closed_forms() -> None:
    one = np.zeros(30)
    one[7] = 1.0
    assert shortest_run(one, 0.99) == (7, 7)
    # Uniform over n bins: the run needs ceil(γ·n) bins and the first such run wins.
    n = 100
    lo, hi = shortest_run(np.full(n, 1.0 / n), 0.99)
    assert (lo, hi) == (0, 98)
    lo, hi = shortest_run(np.full(50, 1.0 / 50), 0.9)
    assert (lo, hi) == (0, 44)
    # Unnormalised input: γ applies to the total.
    assert shortest_run(np.array([0.0, 2.0, 2.0, 0.0]), 0.99) == (1, 2)


def brute_sci(belief: np.ndarray, grid: Grid, gamma: float):
    mx = belief.sum(axis=0)
    my = belief.sum(axis=1)
    xl, xh = brute_shortest_run(mx, gamma)
    yl, yh = brute_shortest_run(my, gamma)
    xs = [grid.centre(0, i)[0] for i in range(grid.nx)]
    ys = [grid.centre(j, 0)[1] for j in range(grid.ny)]
    return xs[xl], xs[xh], ys[yl], ys[yh]


def test_credible_intervals_and_mean_equal_brute_force() -> None:
    grid = Grid(100, 50, 5.0)
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0 : grid.ny, 0 : grid.nx]
    for trial in range(30):
        cx, cy = rng.uniform(-5, grid.nx + 5), rng.uniform(-5, grid.ny + 5)
        sx, sy = rng.uniform(0.2, 20), rng.uniform(0.2, 10)
        b = np.exp(-0.5 * (((xx - cx) / sx) ** 2 + ((yy - cy) / sy) ** 2))
        b += (trial % 3 == 0) * 1e-3 * rng.random(grid.shape)
        b /= b.sum()
        sci = credible_intervals(b, grid, 0.99)
        assert (sci.x_lo, sci.x_hi, sci.y_lo, sci.y_hi) == brute_sci(b, grid, 0.99)
        assert sci.width_m == max(sci.x_hi - sci.x_lo, sci.y_hi - sci.y_lo)
        ex = sum(b[j, i] * grid.centre(j, i)[0] for j in range(grid.ny) for i in range(grid.nx))
        ey = sum(b[j, i] * grid.centre(j, i)[1] for j in range(grid.ny) for i in range(grid.nx))
        mx, my = posterior_mean(b, grid)
        assert mx == pytest.approx(ex, abs=1e-9) and my == pytest.approx(ey, abs=1e-9)


def test_width_is_distance_between_end_bin_centres() -> None:
    """docs/method.md §7: one bin has width 0, three bins 10 m (5 m cells)."""
    grid = Grid(100, 50, 5.0)
    b = np.zeros(grid.shape)
    b[20, 40] = 1.0
    sci = credible_intervals(b, grid, 0.99)
    assert sci.width_x_m == 0.0 and sci.width_y_m == 0.0
    assert sci.x_lo == pytest.approx(grid.centre(20, 40)[0])
    b = np.zeros(grid.shape)
    b[20, 40:43] = [0.3, 0.4, 0.3]
    sci = credible_intervals(b, grid, 0.99)
    assert sci.width_x_m == pytest.approx(10.0) and sci.width_y_m == 0.0
    assert sci.width_m <= 10.0  # the stopping rule's threshold is inclusive


def test_compiled_shortest_run_equals_numpy_reference() -> None:
    from sourcetrack.trackers.sci import shortest_run_numpy

    rng = np.random.default_rng(42)
    for _ in range(300):
        n = int(rng.integers(1, 120))
        mass = rng.dirichlet(np.full(n, rng.choice([0.05, 1.0, 20.0])))
        gamma = float(rng.choice([0.5, 0.9, 0.99, 0.999]))
        assert shortest_run(mass, gamma) == shortest_run_numpy(mass, gamma)


def test_compiled_intervals_equal_numpy_marginals() -> None:
    from sourcetrack.trackers.sci import shortest_run_numpy

    rng = np.random.default_rng(7)
    grid = Grid(100, 50, 5.0)
    for _ in range(50):
        belief = rng.dirichlet(np.full(5000, 0.05)).reshape(50, 100)
        got = credible_intervals(belief, grid, 0.99)
        xl, xh = shortest_run_numpy(belief.sum(axis=0), 0.99)
        yl, yh = shortest_run_numpy(belief.sum(axis=1), 0.99)
        assert (got.x_lo, got.x_hi, got.y_lo, got.y_hi) == (
            grid.x[xl], grid.x[xh], grid.y[yl], grid.y[yh])


def _numpy_mean(belief: np.ndarray, grid: Grid) -> tuple[float, float]:
    """The posterior mean as numpy's reductions give it (the formula the compiled sums keep)."""
    total = float(belief.sum())
    return (float(belief.sum(axis=0) @ grid.x) / total,
            float(belief.sum(axis=1) @ grid.y) / total)


def _bits(values) -> bytes:
    return np.asarray(values, dtype=np.float64).tobytes()  # -0.0 and NaN compared too


def _beliefs(rng: np.random.Generator, shape: tuple[int, int], n: int):
    """Spread, peaked, sparse and tiny-valued beliefs (the sums' rounding differs with each)."""
    for k in range(n):
        b = rng.dirichlet(np.full(shape[0] * shape[1], [0.05, 1.0, 20.0][k % 3])).reshape(shape)
        if k % 4 == 1:
            b[rng.random(shape) < 0.5] = 0.0
        if k % 4 == 2:
            b = b ** 7 + 1e-300
        yield b / b.sum() if k % 5 else b * 3.0  # also unnormalised


@pytest.mark.parametrize(
    "size", [(500, 250, 5.0), (100, 50, 5.0), (65, 35, 5.0), (2000, 1000, 5.0)])
def test_compiled_mean_equals_numpy_reductions_to_the_bit(size):
    grid = Grid(*size)
    rng = np.random.default_rng(11)
    for b in _beliefs(rng, grid.shape, 12 if grid.nx < 400 else 3):
        assert _bits(posterior_mean(b, grid)) == _bits(_numpy_mean(b, grid))


def test_compiled_sums_equal_numpy_on_every_shape():
    """One column (numpy sums it pairwise), one row, columns of -0.0, read-only input, and
    more cells than numpy's reduction buffer (8,192)."""
    from sourcetrack.trackers.sci import _mean_sums

    rng = np.random.default_rng(13)
    for k, (ny, nx) in enumerate([(1, 1), (1, 9), (9, 1), (300, 1), (1, 300), (7, 3),
                                  (129, 2), (50, 100), (91, 137), (200, 400)]):
        b = rng.random((ny, nx)) ** (1 + k)
        if k % 3 == 0:
            b[:, 0] = -0.0
        if k % 2:
            b.flags.writeable = False
        total, mx, my = _mean_sums(b)
        assert _bits(total) == _bits(b.sum())
        assert _bits(mx) == _bits(b.sum(axis=0)) and _bits(my) == _bits(b.sum(axis=1))


def test_sci_and_mean_equal_the_two_calls_to_the_bit():
    from sourcetrack.trackers.sci import sci_and_mean

    grid = Grid(500, 250, 5.0)
    rng = np.random.default_rng(12)
    for b in _beliefs(rng, grid.shape, 30):
        gamma = float(rng.choice([0.5, 0.9, 0.99]))
        sci, mean = sci_and_mean(b, grid, gamma)
        assert sci == credible_intervals(b, grid, gamma)
        assert _bits(mean) == _bits(_numpy_mean(b, grid))
    # What the compiled path does not take goes the numpy way, with the same answers.
    b = next(_beliefs(rng, grid.shape, 1))
    for other in (np.asfortranarray(b), b.astype(np.float32)):
        assert sci_and_mean(other, grid, 0.99) == (
            credible_intervals(other, grid, 0.99), _numpy_mean(other, grid))


def test_sci_and_estimate_follows_a_replaced_sci_or_estimate():
    """A grid method whose estimate or SCI is replaced (in a subclass, on the instance, on the
    class after the fact) gets that one from ``sci_and_estimate``, not the shared pass."""
    from sourcetrack.trackers.base import TrackerContext
    from sourcetrack.trackers.belief import GridBelief

    grid = Grid(100, 50, 5.0)
    context = TrackerContext(grid, (1.0, 0.0), (0.0, 0.0), 0.1, 1.0)

    class Plain(GridBelief):
        def __init__(self):
            self.context, self.grid = context, grid
            self._belief = np.full(grid.shape, 1.0 / grid.ny / grid.nx)

    class Peak(Plain):
        def estimate(self):
            return (1.0, 2.0)

    plain = Plain()
    assert plain.sci_and_estimate() == (plain.sci(), plain.estimate())
    assert Peak().sci_and_estimate()[1] == (1.0, 2.0)
    plain.estimate = lambda: (3.0, 4.0)
    assert plain.sci_and_estimate()[1] == (3.0, 4.0)
    other = Plain()
    Plain.estimate = lambda self: (5.0, 6.0)
    assert other.sci_and_estimate()[1] == (5.0, 6.0)
