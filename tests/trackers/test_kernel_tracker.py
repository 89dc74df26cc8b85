"""The kernel trackers (proposed, cimb) used step by step, as a boat's node would use them."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sourcetrack.grid import Grid
from sourcetrack.trackers.base import SCI, Tracker, TrackerContext, available_methods, make_tracker
from sourcetrack.trackers.candidate_selection import select_candidate
from sourcetrack.trackers.cimb import CIMB
from sourcetrack.trackers.kernel_regions import is_regular
from sourcetrack.trackers.kernel_tracker import KernelParams, KernelTracker
from sourcetrack.trackers.proposed import Proposed
from tests.trackers.test_kernel import axis_window, bfs_reference

GRID = Grid(100, 50, 5.0)
METHODS = ["proposed", "cimb"]


def ctx(start=(60.0, 60.0), flow=(1.2247, 1.2247), window=11) -> TrackerContext:
    return TrackerContext(
        grid=GRID, flow_velocity=flow, start_xy=start, threshold=0.1, sonde_interval_s=1.0,
        candidate_window=window,
    )  # fmt: skip


def run(tracker: KernelTracker, steps: int, seed: int) -> list[tuple[float, float]]:
    """A synthetic search: noisy moves towards each waypoint, random hits."""
    rng = np.random.default_rng(seed)
    pos = np.array(tracker.position_xy)
    path = []
    for _ in range(steps):
        tracker.update(tuple(pos), float(rng.random() < 0.3) * 0.5)
        wp = np.array(tracker.next_waypoint())
        path.append(tuple(wp))
        pos = pos + 0.5 * (wp - pos) + rng.normal(0, 1.0, 2)
    return path


def test_registry_and_protocol() -> None:
    assert {"proposed", "cimb"} <= set(available_methods())
    for method, cls in (("proposed", Proposed), ("cimb", CIMB)):
        tr = make_tracker(method, ctx(), KernelParams())
        assert type(tr) is cls and tr.name == method
        assert isinstance(tr, Tracker)
        assert make_tracker(method, ctx(), None).sigma_miss == 2.0  # defaults: 1 and 2 rad


@pytest.mark.parametrize("method", METHODS)
def test_step_by_step_smoke(method: str) -> None:
    tr = make_tracker(method, ctx())
    tr.reset((60.0, 60.0))
    b = tr.belief
    assert b.shape == GRID.shape and b.sum() == pytest.approx(1.0)
    assert np.allclose(b, 1.0 / b.size)
    assert tr.estimate() == pytest.approx((0.0, 0.0), abs=1e-9)
    with pytest.raises(ValueError):
        b[0, 0] = 1.0  # read-only view
    for step in range(30):
        tr.update((60.0 - step, 60.0 - step), 1.0 if step % 4 == 0 else 0.0)
        assert tr.belief.sum() == pytest.approx(1.0, abs=1e-12)
        assert np.all(tr.belief >= 0)
        sci = tr.sci()
        assert isinstance(sci, SCI) and sci.width_m >= 0
        x, y = tr.next_waypoint()
        iy0, ix0 = GRID.cell_of(*tr.position_xy)
        iy, ix = GRID.cell_of(x, y)
        assert (x, y) == GRID.centre(iy, ix)  # a cell centre, in metres
        assert abs(iy - iy0) <= 5 and abs(ix - ix0) <= 5
        ex, ey = tr.estimate()
        assert -250 <= ex <= 250 and -125 <= ey <= 125
    assert tr.updates == 30 and tr.hits == 8


def test_waypoint_is_the_argmax_of_the_information_gain() -> None:
    for method in METHODS:
        tr = make_tracker(method, ctx())
        run(tr, 25, seed=3)
        s = tr.information_gain()
        k = int(np.argmax(s.ig))
        assert s.ig[k] > 0
        assert tr.next_waypoint() == GRID.centre(int(s.iy[k]), int(s.ix[k]))
        assert np.allclose(s.ig, s.p_hit * s.kl_hit + (1 - s.p_hit) * s.kl_miss)


def test_hit_rule_and_last_hit() -> None:
    tr = make_tracker("proposed", ctx())
    tr.update((10.0, 10.0), 0.0999)
    assert tr.last_hit_xy == (60.0, 60.0)  # a miss keeps the start as last hit
    tr.update((12.0, 13.0), 0.1)  # concentration == threshold is a hit
    assert tr.last_hit_xy == (12.0, 13.0)
    tr.update((20.0, 13.0), float("nan"))  # no reading is not a hit
    assert tr.last_hit_xy == (12.0, 13.0)


def reference_update(belief, pos, hit, ideal, sigma, authors):
    """Direct docs/method.md §4 update with the plain BFS kernel (Python math window)."""
    iy, ix = GRID.cell_of(*pos)
    local = {}
    for r in axis_window(iy, GRID.ny, authors):
        for c in axis_window(ix, GRID.nx, authors):
            if (r, c) == (iy, ix):
                d = 0.0 if hit else math.pi
            else:
                px, py = GRID.centre(r, c)
                a = ideal - math.atan2(py - pos[1], px - pos[0])
                d = math.atan2(math.sin(a), math.cos(a))
            local[(r, c)] = math.exp(-(d**2) / (2 * sigma**2)) / (sigma * math.sqrt(2 * math.pi))
    kern = bfs_reference(local, iy, ix, GRID.ny, GRID.nx, authors)
    kern = kern / kern.sum()
    post = belief * kern
    return post / post.sum()


@pytest.mark.parametrize("rule", ["authors", "symmetric"])
def test_update_equals_direct_formula(rule: str) -> None:
    params = dict(sigma_hit=1.0, sigma_miss=2.0, edge_rule=rule)
    tr = make_tracker("proposed", ctx(start=(120.0, 120.0)), params)
    assert tr.edge_rule == rule
    rng = np.random.default_rng(1)
    flow = math.atan2(1.2247, 1.2247)
    last = (120.0, 120.0)
    ref = np.full(GRID.shape, 1.0 / GRID.ny / GRID.nx)
    # The start of the "-2" variants is in the north row (the authors' shifted band), then
    # interior probes and one at the east edge.
    probes = [(120.0, 120.0), (118.3, 121.2), (110.0, 112.0), (60.0, 40.0), (248.0, -30.0)]
    for pos in probes:
        hit = bool(rng.random() < 0.5)
        if hit:
            ideal, sigma = flow + math.pi, 1.0
        else:
            ideal, sigma = math.atan2(last[1] - pos[1], last[0] - pos[0]), 2.0
        ref = reference_update(ref, pos, hit, ideal, sigma, rule == "authors")
        tr.update(pos, 1.0 if hit else 0.0)
        last = pos if hit else last
        np.testing.assert_allclose(tr.belief, ref, rtol=1e-12, atol=1e-300)


def test_flow_speed_does_not_matter_only_its_direction() -> None:
    a = make_tracker("proposed", ctx(flow=(1.0, 1.0)))
    b = make_tracker("proposed", ctx(flow=(3.0, 3.0)))
    assert run(a, 15, seed=2) == run(b, 15, seed=2)
    assert np.array_equal(a.belief, b.belief)


def test_proposed_and_cimb_share_the_update_and_differ_in_the_gain() -> None:
    p, c = make_tracker("proposed", ctx()), make_tracker("cimb", ctx())
    rng = np.random.default_rng(4)
    for _ in range(20):
        pos = (rng.uniform(0, 100), rng.uniform(0, 100))
        conc = float(rng.random() < 0.4)
        p.update(pos, conc)
        c.update(pos, conc)
    assert np.array_equal(p.belief, c.belief)
    gp, gc = p.information_gain().ig, c.information_gain().ig
    assert not np.allclose(gp, gc, rtol=1e-6)
    assert np.all(gc >= gp - 1e-15)  # the Bernoulli sum adds a non-negative term


def test_runs_are_deterministic() -> None:
    for method in METHODS:
        a, b = make_tracker(method, ctx()), make_tracker(method, ctx())
        assert run(a, 40, seed=7) == run(b, 40, seed=7)
        assert np.array_equal(a.belief, b.belief)
        assert a.next_waypoint() == a.next_waypoint()  # scoring does not change the state


def test_tie_break_nearest_then_row_major() -> None:
    iy = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2])
    ix = np.array([0, 1, 2, 0, 1, 2, 0, 1, 2])
    ig = np.array([5, 1, 5, 1, 1, 1, 5, 1, 5], dtype=float)
    # Four tied corners, all at squared distance 2 from the vehicle cell (1, 1): first wins.
    assert select_candidate(ig, iy, ix, 1, 1) == 0
    # Nearest tied candidate wins even if later in row-major order.
    assert select_candidate(ig, iy, ix, 2, 2) == 8
    # Within 1e-12 relative counts as a tie (rounding between equivalent evaluations).
    ig2 = ig.copy()
    ig2[8] = 5 * (1 - 1e-13)
    assert select_candidate(ig2, iy, ix, 2, 2) == 8
    ig2[8] = 5 * (1 - 1e-9)
    assert select_candidate(ig2, iy, ix, 2, 2) == 2  # no longer tied: (0, 2) is at d² = 4


def test_uniform_belief_gives_symmetric_ties_resolved_deterministically() -> None:
    """Flow along +x, vehicle mid-grid, uniform belief: mirror candidates tie exactly."""
    t = make_tracker("proposed", ctx(start=GRID.centre(25, 50), flow=(1.0, 0.0)))
    t.set_state(np.ones(GRID.shape), GRID.centre(25, 50), GRID.centre(25, 50))
    s = t.information_gain()
    first = t.next_waypoint()
    assert all(t.next_waypoint() == first for _ in range(3))
    best = s.ig.max()
    tied = np.flatnonzero(s.ig >= best * (1 - 1e-12))
    assert len(tied) >= 1
    d2 = (s.iy[tied] - 25) ** 2 + (s.ix[tied] - 50) ** 2
    k = tied[np.flatnonzero(d2 == d2.min())[0]]
    assert first == GRID.centre(int(s.iy[k]), int(s.ix[k]))


def test_candidate_windows_follow_the_edge_rule() -> None:
    authors = make_tracker("proposed", ctx())
    sym = make_tracker(
        "proposed", ctx(), dict(sigma_hit=1.0, sigma_miss=2.0, edge_rule="symmetric")
    )
    for tr in (authors, sym):
        tr.set_state(np.ones(GRID.shape), (0.0, 0.0), GRID.centre(25, 50))
        assert len(tr.candidates()[0]) == 121
        tr.set_state(np.ones(GRID.shape), (0.0, 0.0), GRID.centre(0, 0))  # south-west corner
        iy, ix = tr.candidates()
        assert (iy.min(), iy.max(), ix.min(), ix.max()) == (0, 5, 0, 5)
    # North-east corner: the authors' window is shifted inward (keeps 11 × 11).
    for tr, expected in ((authors, (39, 49, 89, 99)), (sym, (44, 49, 94, 99))):
        tr.set_state(np.ones(GRID.shape), (0.0, 0.0), GRID.centre(49, 99))
        iy, ix = tr.candidates()
        assert (iy.min(), iy.max(), ix.min(), ix.max()) == expected
        assert np.all(np.diff(iy * GRID.nx + ix) > 0)  # row-major


def test_bad_edge_rule_and_bad_state_are_refused() -> None:
    with pytest.raises(ValueError):
        make_tracker("proposed", ctx(), dict(sigma_hit=1, sigma_miss=2, edge_rule="x"))
    tr = make_tracker("cimb", ctx())
    with pytest.raises(ValueError):
        tr.set_state(np.ones((3, 3)), (0, 0), (0, 0))
    with pytest.raises(ValueError):
        tr.set_state(np.zeros(GRID.shape), (0, 0), (0, 0))


def test_edge_band_candidates_use_the_exact_fill() -> None:
    """Next to the north edge (authors' rule) candidates are scored from the cached flood fill."""
    tr = make_tracker("cimb", ctx(start=(120.0, 120.0)))
    tr.update((120.0, 120.0), 0.0)
    s = tr.information_gain()
    band = ~np.array([is_regular(int(a), int(b), GRID.ny, GRID.nx, True) for a, b in
                      zip(s.iy, s.ix, strict=True)])  # fmt: skip
    assert band.any() and (~band).any()
    assert np.all(np.isfinite(s.ig)) and np.all(s.ig >= 0)


@pytest.mark.parametrize("start", [(240.0, 120.0), (120.0, 120.0), (240.0, 10.0)])
def test_edge_band_masses_are_the_exact_sums_over_their_labels(start) -> None:
    """The band candidates' region masses (from the prefix table, around their window's
    centre) equal the correctly rounded sums over their flood fill's labels to within a few
    ulps of the total mass, and they add up to Σq as the closed-form candidates' do."""
    rng = np.random.default_rng(7)
    tr = make_tracker("proposed", ctx(start=start))
    belief = rng.random(GRID.shape) ** 8
    belief[rng.random(GRID.shape) < 0.2] = 0.0
    tr.set_state(belief, (0.0, 0.0), start)
    tr.information_gain()
    band = tr._job.band
    assert band is not None and len(band.cand) > 0
    q = tr.belief
    for j, k in enumerate(band.cand):
        labels = band.labels[j]
        exact = np.array([math.fsum(q[labels == lab].tolist()) for lab in range(25)])
        m = tr._M[k]
        assert np.all(np.abs(m - exact) <= 4e-16 * exact + 1e-30), (j, m - exact)
        assert math.fsum(m.tolist()) == pytest.approx(1.0, abs=4e-16)


def pruned_and_full(tr: KernelTracker) -> tuple[int, np.ndarray, bool, int, np.ndarray]:
    """(winner, gains, settled by the first look) of the decision with pruning (next_waypoint's),
    then (winner, gains) without."""
    k_pruned = tr._evaluate(prune=True)
    ig_pruned = tr._ig[: tr._job.n].copy()
    settled = tr.divergence.last_exact == 0
    k_full = tr._evaluate()
    return k_pruned, ig_pruned, settled, k_full, tr._ig[: tr._job.n].copy()


@pytest.mark.parametrize("start", [(60.0, 60.0), (240.0, 120.0), (-240.0, -120.0)])
def test_pruned_decisions_pick_the_full_decisions_winner(start) -> None:
    """CIMB's next_waypoint computes only the candidates whose gain bound reaches the best
    gain's tie band: the same winner as scoring every candidate, and the same gains to the
    bit for the candidates it computes, over a whole synthetic search (interior, the edge
    band, a corner). When the first look settles a decision (the best lower bound above
    every other upper bound), the winner keeps its lower bound: at most its gain."""
    tr = make_tracker("cimb", ctx(start=start))
    rng = np.random.default_rng(abs(int(start[0])))
    pos = np.array(start)
    computed = []
    n_settled = 0
    for _ in range(150):
        tr.update(tuple(pos), float(rng.random() < 0.3) * 0.5)
        k_pruned, ig_pruned, settled, k_full, ig_full = pruned_and_full(tr)
        assert k_pruned == k_full
        done = np.isfinite(ig_pruned)
        if settled:
            assert np.flatnonzero(done).tolist() == [k_full]
            assert ig_pruned[k_full] <= ig_full[k_full]
        else:
            assert np.array_equal(ig_pruned[done], ig_full[done])
        assert np.all(ig_full[~done] < ig_full[k_full])  # pruned: below the winner
        computed.append(0 if settled else int(done.sum()))
        n_settled += settled
        wp = np.array(tr.next_waypoint())
        pos = pos + 0.5 * (wp - pos) + rng.normal(0, 1.0, 2)
    assert np.median(computed) < 0.5 * len(ig_full)  # the pruning does prune
    assert n_settled > 0  # (the exact pass: test_pruned_band_decisions_...)


def test_pruned_band_decisions_pick_the_full_decisions_winner() -> None:
    """In the edge band too (north and east edges, the NE corner), the pruned decision has
    the full decision's winner, the same gains to the bit where it computes them, and prunes
    only candidates below the winner; over these beliefs most band decisions settle at the
    first look, and some go on to the exact pass and compute a band candidate exactly."""
    from tests.trackers.test_information_gain import make_belief

    rng = np.random.default_rng(7)
    settled_band = exact_band = exact_any = 0
    for kind in ["uniform", "random", "heavy-tailed", "concentrated", "with-zeros"] * 4:
        for iy, ix in [(49, 30), (48, 70), (20, 99), (35, 98), (49, 99), (47, 96)]:
            tr = make_tracker("cimb", ctx())
            tr.set_state(make_belief(kind, GRID, rng), (rng.uniform(-250, 250), 0.0),
                         GRID.centre(iy, ix))  # fmt: skip
            k_pruned, ig_pruned, settled, k_full, ig_full = pruned_and_full(tr)
            band = ~tr._job.regular[: tr._job.n]
            assert band.any()
            assert k_pruned == k_full
            done = np.isfinite(ig_pruned)
            if settled:
                assert np.flatnonzero(done).tolist() == [k_full]
                assert ig_pruned[k_full] <= ig_full[k_full]
                settled_band += 1
            else:
                assert np.array_equal(ig_pruned[done], ig_full[done])
                exact_band += bool((done & band).any())
                exact_any += 1
            assert np.all(ig_full[~done] < ig_full[k_full])
    assert settled_band > 0 and exact_band > 0, (settled_band, exact_band)
    assert exact_any > 0


@pytest.mark.parametrize("kind", ["random", "heavy-tailed", "concentrated", "with-zeros"])
def test_second_term_bounds_hold(kind: str) -> None:
    """``second_term_bounds``' upper bounds ≥ the exact second term ≥ its lower bounds, for
    every closed-form candidate, both outcomes, at interior and edge positions, as the first
    look uses them (every cell through the squares' table), and likewise for every
    edge-band candidate; the lower bounds hold a fair share of the term."""
    from sourcetrack.trackers import cimb as C
    from sourcetrack.trackers.categorical_kl import categorical_kl_regions
    from tests.trackers.test_information_gain import make_belief

    rng = np.random.default_rng(len(kind))
    n_band = quick = 0
    lower_share = []
    for iy, ix in [(25, 50), (0, 0), (49, 3), (10, 97), (44, 93)]:
        tr = make_tracker("cimb", ctx())
        tr.set_state(make_belief(kind, GRID, rng), (rng.uniform(-250, 250), 0.0),
                     GRID.centre(iy, ix))  # fmt: skip
        tr._evaluate()
        job, d = tr._job, tr.divergence
        first = np.zeros((job.n, 2))
        categorical_kl_regions(job.regular, job.M, job.S, job.LS, job.n, 0.0, first)
        band = job.band
        centre, region_label = (band.centre, band.region_label) if band else d._no_band
        # The second term alone (not kl − first: it can be below the rounding of the sum).
        second = np.zeros((job.n, 2))
        C.bernoulli_second_term(
            job.q, job.a_lo, job.b_lo, job.cand_iy, job.cand_ix, job.n, job.regular, job.M,
            job.S, job.band_slot, job.band_labels, centre, region_label, d._T, d._need,
            d._ratio, d._heavy, d._band_T, job.squares, job.q_top, False, job.p_hit, d._bound,
            second)  # fmt: skip
        np.testing.assert_allclose(first + second, tr._kl[: job.n], rtol=1e-14)
        assert job.q_top == job.q[job.q < 1.0].max()
        bounds = np.empty((job.n, 4))
        C.all_second_term_bounds(job.q, job.a_lo, job.b_lo, job.cand_iy, job.cand_ix, job.n,
                                 job.regular, job.S, job.band_slot, centre, region_label,
                                 job.squares, job.q_top, job.p_hit, first, True,
                                 bounds)  # fmt: skip
        n_band += int((~job.regular[: job.n]).sum())
        # The series' tables round relative to their totals: a candidate's tiny term (1e-22
        # in one state) is off by ≈ 2e-14 of the largest second term there.
        atol = 1e-14 * second.max()
        for k in range(job.n):
            for o in range(2):
                assert bounds[k, o] * (1 + 1e-12) + atol >= second[k, o], (kind, iy, ix, k, o)
                assert bounds[k, 2 + o] <= second[k, o] * (1 + 1e-12) + atol, (kind, iy, ix, k, o)
        lower_share.append(bounds[: job.n, 2:].sum() / second.sum())
        # The first look's own call: the candidates that cannot reach the best first term keep
        # the quicker, looser bounds (``quick_upper_bounds``), still above the term.
        looked = np.empty((job.n, 4))
        C.all_second_term_bounds(job.q, job.a_lo, job.b_lo, job.cand_iy, job.cand_ix, job.n,
                                 job.regular, job.S, job.band_slot, centre, region_label,
                                 job.squares, job.q_top, job.p_hit, first, False,
                                 looked)  # fmt: skip
        for k in range(job.n):
            for o in range(2):
                assert looked[k, o] >= bounds[k, o] * (1 - 1e-12), (kind, iy, ix, k, o)
                assert looked[k, 2 + o] <= second[k, o] * (1 + 1e-12) + atol
        quick += int((looked[: job.n, :2] > bounds[: job.n, :2] * (1 + 1e-9)).any(axis=1).sum())
    assert n_band > 0
    assert np.median(lower_share) > 0.3, lower_share  # the lower bounds are not trivially 0
    assert quick > 0  # some candidates took the quick bounds


def test_phi_factor_bounds_each_cell_and_is_tight_for_small_u() -> None:
    """(1 − q)φ(u) ≤ c·d²·q²/(1 − q) for every q ≤ q_top and every d with p = (1 + d)q ≤ 1,
    with c from ``phi_factor`` at r_top = q_top/(1 − q_top), and ≥ the same with
    ``phi_factor_below`` (φ here from its series for |u| < 0.1, its closed form with log1p
    otherwise); both are no looser than needed: bound / exact → 1 as u → 0."""
    from sourcetrack.trackers import cimb as C

    def exact(q: float, d: float) -> float:
        u = q * d / (1.0 - q)
        if abs(u) < 0.1:
            phi = math.fsum(u**n / (n * (n - 1)) for n in range(2, 40))
        else:
            phi = (1.0 - u) * math.log1p(-u) + u if u < 1.0 else 1.0
        return (1.0 - q) * phi

    for q_top in (1e-6, 0.01, 0.2, 0.5, 0.9):
        for q in np.linspace(0.0, q_top, 7)[1:]:
            for d in np.concatenate([np.linspace(-1, 0, 9), np.linspace(0, 1 / q - 1, 13)]):
                r_top = q_top / (1.0 - q_top)
                base = d * d * q * q / (1.0 - q)
                assert exact(q, d) <= C.phi_factor(float(d), r_top) * base * (1 + 1e-12) + 1e-300
                assert exact(q, d) >= C.phi_factor_below(float(d), r_top) * base * (1 - 1e-12)
    assert C.phi_factor(-0.3, 0.5) == 0.5 and C.phi_factor(0.0, 0.5) == 0.5
    assert C.phi_factor_below(0.3, 0.5) == 0.5 and C.phi_factor_below(-3.0, 0.5) == 0.0
    q, d = 1e-4, 1e-3
    for d in (1e-3, -1e-3):
        base = d * d * q * q / (1.0 - q) / exact(q, d)
        assert 1.0 <= C.phi_factor(d, q / (1.0 - q)) * base < 1.0001
        assert 0.9999 < C.phi_factor_below(d, q / (1.0 - q)) * base <= 1.0


def test_pruned_decision_without_a_finite_gain_finds_no_winner() -> None:
    """A belief whose gains are all NaN: the first look has no finite lower bound, the exact
    pass computes every candidate, and the pruned decision, like the full one, finds no
    winner (next_waypoint then raises)."""
    tr = make_tracker("cimb", ctx())
    tr.divergence._bound[:] = -np.inf  # as an earlier exact pass leaves its computed ones
    tr._belief[:] = np.nan
    assert tr._evaluate(prune=True) == -1
    assert tr.divergence.last_exact == tr._job.n
    assert tr._evaluate() == -1
    with pytest.raises(RuntimeError, match="not finite"):
        tr.next_waypoint()
