"""The `bessel` tracker: closed-form rate, tables, Bayes update, entropy change, tracker API."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.special import k0

from sourcetrack.errors import InputError
from sourcetrack.grid import Grid
from sourcetrack.trackers import bessel as B
from sourcetrack.trackers.base import Tracker, TrackerContext, make_tracker
from sourcetrack.trackers.bessel import BesselParams

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared"
EULER_GAMMA = 0.5772156649015329

# A broad, gently advected model: many cells matter, nothing under- or overflows.
BROAD = B.BesselModel(
    diffusivity_m2_s=2.0,
    lifetime_s=200.0,
    flow_velocity_m_s=(0.3, -0.2),
    emission_rate_per_s=0.4,
    sensor_radius_m=1.0,
)
# The shipped scenarios' physics: strongly advective, a needle-thin likelihood.
SHIPPED = B.BesselModel(
    diffusivity_m2_s=0.5,
    lifetime_s=600.0,
    flow_velocity_m_s=(1.2247, 1.2247),
    emission_rate_per_s=B.CALIBRATED_EMISSION_RATE_PER_S,
    sensor_radius_m=2.5,
)


def closed_form_rate(model: B.BesselModel, dx: float, dy: float) -> float:
    """R · exp(v·d/2D) K0(|d|/λ) / (exp(Va/2D) K0(a/λ)), straight from the formula (k0, not k0e)."""
    d_coef = model.diffusivity_m2_s
    tau = model.lifetime_s
    vx, vy = model.flow_velocity_m_s
    speed = math.hypot(vx, vy)
    lam = math.sqrt(d_coef * tau / (1.0 + speed**2 * tau / (4.0 * d_coef)))
    a = model.sensor_radius_m
    r = math.hypot(dx, dy)
    if r < a:
        return model.emission_rate_per_s
    num = math.exp((vx * dx + vy * dy) / (2 * d_coef)) * k0(r / lam)
    den = math.exp(speed * a / (2 * d_coef)) * k0(a / lam)
    return model.emission_rate_per_s * num / den


def brute_entropy_change(
    p: np.ndarray, model: B.BesselModel, grid: Grid, dt: float, cy: int, cx: int, poisson: bool
) -> float:
    """ΔS at candidate (cy, cx) from explicit posteriors (slow, obviously correct)."""

    def entropy(w: np.ndarray) -> float:
        w = w[w > 0]
        return float(-(w * np.log(w)).sum())

    s_now = entropy(p)
    xs, ys = grid.x, grid.y
    rx, ry = grid.centre(cy, cx)
    mu = np.empty(grid.shape)
    for iy in range(grid.ny):
        for ix in range(grid.nx):
            mu[iy, ix] = closed_form_rate(model, rx - xs[ix], ry - ys[iy]) * dt
    l_miss = np.exp(-mu)
    l_hit = -np.expm1(-mu)
    q = p.copy()
    q[cy, cx] = 0.0
    p_c = p[cy, cx]
    terms = []
    for lik in (l_miss, l_hit):
        w = q * lik
        a = w.sum()
        s_k = entropy(w / a) if a > 0 else s_now
        terms.append((a, s_k - s_now))
    if not poisson:
        return -p_c * s_now + sum(a * ds for a, ds in terms)
    h = (q * mu).sum() / q.sum()
    rho = (math.exp(-h), 1.0 - math.exp(-h))
    return -p_c * s_now + (1 - p_c) * sum(r * ds for r, (_, ds) in zip(rho, terms, strict=True))


def context(grid: Grid | None = None, **kw) -> TrackerContext:
    base = dict(
        grid=grid or Grid(100, 50, 5.0),
        flow_velocity=(1.2247, 1.2247),
        start_xy=(60.0, 60.0),
        threshold=0.1,
        sonde_interval_s=1.0,
    )
    base.update(kw)
    return TrackerContext(**base)


# --- the encounter-rate model ----------------------------------------------------------------
@pytest.mark.parametrize(
    "dx, dy", [(3.0, 0.0), (0.0, 4.0), (-6.0, 2.0), (10.0, -7.0), (25.0, 5.0), (-40.0, -30.0)]
)
def test_rate_matches_closed_form(dx: float, dy: float) -> None:
    got = float(BROAD.rate(np.array(dx), np.array(dy)))
    assert got == pytest.approx(closed_form_rate(BROAD, dx, dy), rel=1e-12)


def test_correlation_length_formula() -> None:
    # D τ / (1 + V²τ/4D) with D = 2, τ = 200, V² = 0.13.
    assert BROAD.correlation_length_m == pytest.approx(math.sqrt(400.0 / (1.0 + 0.13 * 200 / 8)))
    assert SHIPPED.correlation_length_m == pytest.approx(0.57705, abs=1e-5)


def test_rate_inside_the_sensor_radius_is_R() -> None:
    r = BROAD.rate(np.array([0.0, 0.5, -0.3]), np.array([0.0, 0.2, 0.9]))
    assert np.allclose(r, BROAD.emission_rate_per_s, rtol=1e-14)


def test_rate_larger_downstream_by_exp_Vs_over_D() -> None:
    """Searcher downstream of the source (r − r0 along v) sees more than upstream."""
    for model in (BROAD, SHIPPED):
        vx, vy = model.flow_velocity_m_s
        speed = math.hypot(vx, vy)
        for s in (5.0, 10.0, 20.0):
            down = float(model.rate(np.array(s * vx / speed), np.array(s * vy / speed)))
            up = float(model.rate(np.array(-s * vx / speed), np.array(-s * vy / speed)))
            assert down > up
            assert math.log(down / up) == pytest.approx(speed * s / model.diffusivity_m2_s)


def test_normalisation_reduces_to_vergassola_when_a_is_small() -> None:
    """For a ≪ λ and V a ≪ D our 1/K0(a/λ) matches Vergassola's 1/ln(λ/a) to O(1/ln(λ/a))."""
    m = B.BesselModel(1.0, 1e4, (1e-4, 0.0), 1.0, 1e-6)
    lam = m.correlation_length_m
    d = np.array([3.0, 10.0, 40.0])
    vergassola = 1.0 / math.log(lam / 1e-6) * np.exp(1e-4 * d / 2.0) * k0(d / lam)
    ratio = m.rate(d, np.zeros(3)) / vergassola
    expect = math.log(lam / 1e-6) / (math.log(lam / 1e-6) + math.log(2) - EULER_GAMMA)
    assert np.allclose(ratio, expect, rtol=1e-6)


def test_shipped_physics_is_finite_everywhere_and_peaks_at_the_source() -> None:
    g = Grid(100, 50, 5.0)
    t = B.offset_tables(g, SHIPPED, 1.0)
    assert np.isfinite(t.log_p_hit).all() and np.isfinite(t.mu).all()
    assert (t.mu >= 0).all() and t.mu.max() == t.mu[g.ny - 1, g.nx - 1]
    assert np.allclose(t.p_hit + t.p_miss, 1.0, atol=1e-15)
    # log(1 − e^−μ) stays finite (no log 0) far upstream, where p_hit underflows to ~1e-300.
    assert t.log_p_hit.min() < -600


# --- double-grid tables ----------------------------------------------------------------------
@pytest.mark.parametrize("cell", [(0, 0), (3, 7), (7, 11), (5, 0)])
def test_window_equals_direct_computation(cell: tuple[int, int]) -> None:
    g = Grid(12, 8, 5.0)
    t = B.offset_tables(g, BROAD, 0.7)
    sy, sx = cell
    rx, ry = g.centre(sy, sx)
    direct = np.array(
        [[closed_form_rate(BROAD, rx - x0, ry - y0) * 0.7 for x0 in g.x] for y0 in g.y]
    )
    w = t.window(t.mu, sy, sx)
    assert w.base is not None and np.shares_memory(w, t.mu)  # a view, no copy
    np.testing.assert_allclose(w, direct, rtol=1e-12)
    np.testing.assert_allclose(t.window(t.p_hit, sy, sx), -np.expm1(-direct), rtol=1e-12)
    # The map over searcher cells for a source in `cell` is the same function, other argument.
    direct_src = np.array(
        [[closed_form_rate(BROAD, x - rx, y - ry) * 0.7 for x in g.x] for y in g.y]
    )
    np.testing.assert_allclose(t.source_map(t.mu, sy, sx), direct_src, rtol=1e-12)


def test_support_rows_cover_every_offset_above_the_cut() -> None:
    g = Grid(100, 50, 5.0)
    t = B.offset_tables(g, SHIPPED, 1.0)
    cols = np.arange(t.mu.shape[1])
    inside = (cols >= t.support_lo[:, None]) & (cols < t.support_hi[:, None])
    assert not ((t.mu >= B.SUPPORT_MU) & ~inside).any()
    assert inside[g.ny - 1, g.nx - 1]


# --- predictive probabilities and entropy change ---------------------------------------------
def random_belief(shape: tuple[int, int], seed: int, zeros: int = 5) -> np.ndarray:
    rng = np.random.default_rng(seed)
    p = rng.random(shape) ** 3
    flat = p.ravel()
    flat[rng.choice(flat.size, zeros, replace=False)] = 0.0
    return p / p.sum()


@pytest.mark.parametrize("model_name", ["exact", "poisson_mean"])
def test_predictive_outcome_probabilities_sum_to_one(model_name: str) -> None:
    g = Grid(12, 8, 5.0)
    t = B.offset_tables(g, BROAD, 1.0)
    p = random_belief(g.shape, 1)
    for iy, ix in [(0, 0), (4, 6), (7, 11)]:
        pm, ph = B.outcome_probabilities(p, t, iy, ix, outcome_model=model_name)
        assert 0 < ph < 1 and pm + ph == pytest.approx(1.0, abs=1e-14)


def test_exact_predictive_is_the_mixture() -> None:
    g = Grid(12, 8, 5.0)
    t = B.offset_tables(g, BROAD, 1.0)
    p = random_belief(g.shape, 2)
    iy, ix = 3, 4
    rx, ry = g.centre(iy, ix)
    q = p.copy()
    q[iy, ix] = 0
    direct = (
        sum(
            q[j, i] * (1 - math.exp(-closed_form_rate(BROAD, rx - g.x[i], ry - g.y[j])))
            for j in range(g.ny)
            for i in range(g.nx)
        )
        / q.sum()
    )
    assert B.outcome_probabilities(p, t, iy, ix)[1] == pytest.approx(direct, rel=1e-12)


@pytest.mark.parametrize("poisson", [False, True])
def test_entropy_change_equals_brute_force_broad(poisson: bool) -> None:
    g = Grid(12, 8, 5.0)
    dt = 1.0
    t = B.offset_tables(g, BROAD, dt)
    p = random_belief(g.shape, 3)
    cy, cx = np.divmod(np.arange(g.nx * g.ny), g.nx)  # every cell is a candidate
    got = B.expected_entropy_change(
        p, t, cy, cx, outcome_model="poisson_mean" if poisson else "exact"
    )
    want = [
        brute_entropy_change(p, BROAD, g, dt, y, x, poisson) for y, x in zip(cy, cx, strict=True)
    ]
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    assert np.ptp(got) > 1e-2  # the candidates really differ: the test can fail


@pytest.mark.parametrize("poisson", [False, True])
def test_entropy_change_equals_brute_force_shipped_physics(poisson: bool) -> None:
    """Needle-thin likelihood, the support cut active, a belief with a dominant cell."""
    g = Grid(24, 14, 5.0)
    t = B.offset_tables(g, SHIPPED, 1.0)
    p = random_belief(g.shape, 4, zeros=20)
    p[5, 6] += 3.0  # one dominant cell (a candidate below), to exercise the "found" term
    p /= p.sum()
    cy, cx = B.candidate_cells(g, 6, 7, 5)
    got = B.expected_entropy_change(
        p, t, cy, cx, outcome_model="poisson_mean" if poisson else "exact"
    )
    want = [
        brute_entropy_change(p, SHIPPED, g, 1.0, y, x, poisson) for y, x in zip(cy, cx, strict=True)
    ]
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("poisson", [False, True])
def test_entropy_change_of_a_concentrated_belief_with_tiny_values_equals_brute_force(
    poisson: bool,
) -> None:
    """The decision reads only rows and columns that hold mass, and values below
    FLUSH_BELIEF as 0: against the brute force, which reads every cell as it is."""
    g = Grid(24, 14, 5.0)
    t = B.offset_tables(g, SHIPPED, 1.0)
    rng = np.random.default_rng(7)
    p = np.zeros(g.shape)
    p[4:8, 3:12] = rng.random((4, 9)) ** 3  # the mass: a block of rows
    p[9, 20] = 0.3  # a row whose mass sits at its east end only
    p[0:3, :] = 1e-300  # tiny, never zero: the brute force sums them
    p[12, ::3] = 5e-290
    p /= p.sum()
    assert (p[0:3] > 0).all() and (p[0:3] < B.FLUSH_BELIEF).all()
    cy, cx = B.candidate_cells(g, 6, 7, 7)
    got = B.expected_entropy_change(
        p, t, cy, cx, outcome_model="poisson_mean" if poisson else "exact"
    )
    want = [
        brute_entropy_change(p, SHIPPED, g, 1.0, y, x, poisson) for y, x in zip(cy, cx, strict=True)
    ]
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    assert np.ptp(got) > 1e-3


def test_offset_tables_are_shared_per_grid_model_and_interval() -> None:
    g = Grid(12, 8, 5.0)
    a = B.shared_offset_tables(g, BROAD, 1.0)
    assert B.shared_offset_tables(Grid(12, 8, 5.0), BROAD, 1.0) is a
    other = B.shared_offset_tables(g, BROAD, 0.5)
    assert other is not a
    np.testing.assert_array_equal(other.mu, B.offset_tables(g, BROAD, 0.5).mu)
    assert not a.mu.flags.writeable  # shared, so read-only
    tr1 = B.BesselTracker(context(g), B.BesselParams(diffusivity=0.5))
    tr2 = B.BesselTracker(context(g), B.BesselParams(diffusivity=0.5))
    assert tr1.tables is tr2.tables


def test_entropy_change_of_a_certain_belief_is_zero() -> None:
    g = Grid(12, 8, 5.0)
    t = B.offset_tables(g, BROAD, 1.0)
    p = np.zeros(g.shape)
    p[2, 3] = 1.0
    got = B.expected_entropy_change(p, t, np.array([2, 0]), np.array([3, 0]))
    np.testing.assert_allclose(got, 0.0, atol=1e-15)


def test_tie_break_nearest_then_row_major() -> None:
    xy = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 0.0], [-5.0, 0.0]])
    ds = np.array([-1.0, -1.0, -0.5, -1.0 + 1e-14])
    # Candidates 0, 1 and 3 tie (within 1e-12 nats); candidate 2 is clearly worse.
    assert B.choose_candidate(ds, xy, (4.0, 0.0)) == 0
    assert B.choose_candidate(ds, xy, (-4.0, 0.0)) == 3
    ds2 = np.array([-1.0, -1.0, 0.0, 0.0])
    assert B.choose_candidate(ds2, xy, (5.0, 0.0)) == 0  # equal distances: first in order
    assert B.choose_candidate(np.array([0.0, -2.0, 0.0, 0.0]), xy, (0.0, 0.0)) == 1


def test_random_tie_break_draws_only_among_ties_reproducibly() -> None:
    xy = np.zeros((5, 2))
    ds = np.array([-1.0, 0.0, -1.0, -1.0, -0.9])
    picks = [
        B.choose_candidate(ds, xy, (0.0, 0.0), tie_break="random", rng=rng)
        for rng in (np.random.default_rng(s) for s in range(40))
    ]
    assert set(picks) == {0, 2, 3}
    again = [
        B.choose_candidate(ds, xy, (0.0, 0.0), tie_break="random", rng=np.random.default_rng(s))
        for s in range(40)
    ]
    assert picks == again


# --- the tracker -----------------------------------------------------------------------------
def test_registered_and_satisfies_protocol() -> None:
    tr = make_tracker("bessel", context(), BesselParams(diffusivity=0.5))
    assert isinstance(tr, B.BesselTracker) and isinstance(tr, Tracker)
    assert tr.name == "bessel"
    assert tr.belief.shape == (50, 100) and tr.belief.sum() == pytest.approx(1.0)
    assert not tr.belief.flags.writeable


def test_parameters_resolve_as_documented() -> None:
    with pytest.raises(InputError, match="diffusivity"):
        B.BesselTracker(context(), BesselParams())
    tr = B.BesselTracker(context(), BesselParams(), diffusivity_m2_s=0.7)
    assert tr.model.diffusivity_m2_s == 0.7
    tr = B.BesselTracker(context(), BesselParams(diffusivity=0.3), diffusivity_m2_s=0.7)
    assert tr.model.diffusivity_m2_s == 0.3  # an explicit scenario value wins
    assert tr.model.emission_rate_per_s == B.CALIBRATED_EMISSION_RATE_PER_S
    assert tr.model.sensor_radius_m == 2.5  # half a 5 m cell
    tr = B.BesselTracker(
        context(), BesselParams(diffusivity=0.3, emission_rate=2.0, sensor_radius=1.0)
    )
    assert (tr.model.emission_rate_per_s, tr.model.sensor_radius_m) == (2.0, 1.0)


@pytest.mark.parametrize("zero_visited", [True, False])
def test_update_is_bayes_with_the_documented_zeroing(zero_visited: bool) -> None:
    g = Grid(12, 8, 5.0)
    ctx = context(g, flow_velocity=BROAD.flow_velocity_m_s, start_xy=(0.0, 0.0))
    params = BesselParams(
        diffusivity=BROAD.diffusivity_m2_s,
        lifetime=BROAD.lifetime_s,
        emission_rate=BROAD.emission_rate_per_s,
        sensor_radius=BROAD.sensor_radius_m,
        zero_visited=zero_visited,
    )
    tr = B.BesselTracker(ctx, params)
    p = np.full(g.shape, 1.0 / g.ny / g.nx)
    for pos, conc in [
        ((1.0, 2.0), 0.0),
        ((-12.0, 7.0), 0.5),
        ((-12.0, 7.0), 0.05),
        ((20, -9), 1.0),
    ]:
        tr.update(pos, conc)
        iy, ix = g.cell_of(*pos)
        rx, ry = g.centre(iy, ix)
        mu = np.array([[closed_form_rate(BROAD, rx - x0, ry - y0) for x0 in g.x] for y0 in g.y])
        hit = conc >= ctx.threshold
        p = p * (1 - np.exp(-mu) if hit else np.exp(-mu))
        if zero_visited and not hit:
            p[iy, ix] = 0.0
        p /= p.sum()
        np.testing.assert_allclose(tr.belief, p, rtol=1e-11, atol=1e-300)
        assert tr.belief.sum() == pytest.approx(1.0, abs=1e-14)


def test_update_survives_an_observation_the_model_calls_impossible() -> None:
    """A hit far upstream of every cell with mass: the max-shifted update stays normalised."""
    tr = B.BesselTracker(context(), BesselParams(diffusivity=0.5))
    for _ in range(3):
        tr.update((-240.0, -120.0), 5.0)  # south-west corner: everything else is downstream
    b = tr.belief
    assert np.isfinite(b).all() and b.sum() == pytest.approx(1.0) and b.min() >= 0


def synthetic_hits(model: B.BesselModel, grid: Grid, source_xy: tuple[float, float]):
    """A steady 'plume' consistent with the model: a hit where P(hit) ≥ 1/2."""
    t = B.offset_tables(grid, model, 1.0)
    hit_map = t.source_map(t.p_hit, *grid.cell_of(*source_xy)) >= 0.5

    def probe(xy: tuple[float, float]) -> float:
        return 1.0 if hit_map[grid.cell_of(*xy)] else 0.0

    return probe


def run_steps(tr: B.BesselTracker, probe, start: tuple[float, float], n: int):
    xy = start
    path = []
    for _ in range(n):
        tr.update(xy, probe(xy))
        wp = tr.next_waypoint()
        path.append(wp)
        xy = wp  # an idealised boat: it reaches the waypoint before the next probe
    return path


def test_smoke_step_by_step_on_a_model_consistent_plume() -> None:
    ctx = context(start_xy=(60.0, 60.0))
    tr = make_tracker("bessel", ctx, BesselParams(diffusivity=0.5))
    source = (2.5, 2.5)
    probe = synthetic_hits(tr.model, ctx.grid, source)
    xy = ctx.start_xy
    g = ctx.grid
    for _ in range(120):
        tr.update(xy, probe(xy))
        b = tr.belief
        assert b.min() >= 0 and b.sum() == pytest.approx(1.0, abs=1e-12)
        wp = tr.next_waypoint()
        iy, ix = g.cell_of(*xy)
        jy, jx = g.cell_of(*wp)
        assert abs(jy - iy) <= 5 and abs(jx - ix) <= 5  # inside the 11 × 11 window
        assert wp == g.centre(jy, jx)
        xy = wp
        if tr.sci().width_m <= ctx.sci_threshold_m:
            break
    sci = tr.sci()
    est = tr.estimate()
    assert sci.width_m <= ctx.sci_threshold_m, "did not localise a source its own model explains"
    assert math.dist(est, source) < 5.0


def test_deterministic() -> None:
    ctx = context(start_xy=(120.0, 120.0))
    runs = []
    for _ in range(2):
        tr = make_tracker("bessel", ctx, BesselParams(diffusivity=0.5))
        probe = synthetic_hits(tr.model, ctx.grid, (2.5, 2.5))
        path = run_steps(tr, probe, ctx.start_xy, 40)
        runs.append((path, tr.belief.copy()))
    assert runs[0][0] == runs[1][0]
    assert np.array_equal(runs[0][1], runs[1][1])


def test_reset_restores_the_uniform_prior() -> None:
    tr = make_tracker("bessel", context(), BesselParams(diffusivity=0.5))
    tr.update((60.0, 60.0), 1.0)
    tr.reset((0.0, 0.0))
    assert np.all(tr.belief == 1.0 / 5000)
    assert tr.sci().width_m == pytest.approx(490.0)  # 99 of 100 uniform x bins hold 0.99


def test_poisson_mean_option_runs() -> None:
    tr = make_tracker(
        "bessel", context(), BesselParams(diffusivity=0.5, outcome_model="poisson_mean")
    )
    tr.update((60.0, 60.0), 0.0)
    wp = tr.next_waypoint()
    assert tr.last_delta_s is not None and np.isfinite(tr.last_delta_s).all()
    centre = tr.grid.centre(*tr.grid.cell_of(60.0, 60.0))
    assert max(abs(wp[0] - centre[0]), abs(wp[1] - centre[1])) <= 25.0


# --- calibration -----------------------------------------------------------------------------
def test_calibration_round_trip() -> None:
    g = Grid(100, 50, 5.0)
    r = B.calibrate_emission_rate(150.0, g, (2.5, 2.5), SHIPPED, 1.0)
    m = B.BesselModel(0.5, 600.0, (1.2247, 1.2247), r, 2.5)
    assert B.expected_hit_cells(g, (2.5, 2.5), m, 1.0) == pytest.approx(150.0, rel=1e-9)


@pytest.mark.shared
def test_calibrated_constant_reproduces_from_the_paper_frames() -> None:
    path = SHARED / "reference" / "paper-openfoam" / "a.tar.xz"
    if not path.exists():
        pytest.skip("paper frames not available")
    from sourcetrack.sim.frames import import_frames

    field = import_frames(path)
    steady = np.clip(field.concentration[300:], 0, None) >= 0.1
    hit_cells = float(steady.mean(axis=0).sum())
    g = Grid(100, 50, 5.0)
    s = B.CALIBRATION_SETTINGS
    m = B.BesselModel(
        s["diffusivity_m2_s"], s["lifetime_s"], s["flow_velocity_m_s"], 1.0, s["sensor_radius_m"]
    )
    r = B.calibrate_emission_rate(hit_cells, g, (2.5, 2.5), m, s["sonde_interval_s"])
    assert r == pytest.approx(B.CALIBRATED_EMISSION_RATE_PER_S, rel=1e-3)


@pytest.mark.parametrize(("move_set", "n"), [("neighbours4", 4), ("neighbours8", 8)])
def test_vergassola_move_set_moves_to_a_neighbour_and_zeroes_visited_cells(move_set, n):
    grid = Grid(20, 10, 5.0)
    ctx = TrackerContext(grid=grid, flow_velocity=(1.0, 0.5), start_xy=(0.0, 0.0),
                         threshold=0.1, sonde_interval_s=1.0)
    tracker = B.BesselTracker(ctx, BesselParams(diffusivity=0.5, move_set=move_set))
    xy = (2.5, 2.5)
    for step in range(6):
        concentration = 1.0 if step == 2 else 0.0  # a hit too: zeroed like a miss (OTTO)
        tracker.update(xy, concentration)
        iy, ix = grid.cell_of(*xy)
        assert tracker.belief[iy, ix] == 0.0
        assert tracker.belief.sum() == pytest.approx(1.0)
        nxt = tracker.next_waypoint()
        assert len(tracker.last_delta_s) == n  # away from the edges: all n neighbours
        jy, jx = grid.cell_of(*nxt)
        assert (jy, jx) != (iy, ix)
        assert max(abs(jy - iy), abs(jx - ix)) == 1
        if n == 4:
            assert abs(jy - iy) + abs(jx - ix) == 1
        xy = nxt
    # A corner cell has only 2 (or 3) neighbours on the grid.
    cy, cx = B.neighbour_cells(grid, 0, 0, n)
    assert len(cy) == (2 if n == 4 else 3)


def test_window_move_set_keeps_the_paper_rule():
    assert BesselParams().move_set == "window"
