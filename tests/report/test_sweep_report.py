"""The sweep report: its numbers against independent counts of the points' trials.csv and
closed forms, its figures, and its refusals."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sourcetrack.campaign.sweep import grid_points, parse_grid, run_sweep
from sourcetrack.errors import InputError
from sourcetrack.report.sweep import (
    build_sweep_report,
    is_sweep,
    load_sweep,
    mcnemar_exact,
    mean_interval,
    paired_ends,
)
from tests.campaign import fakes

Z = 1.959963984540054


def make_sweep(tmp_path: Path, grid=("sonde.threshold=0.1,0.2", "sonde.interval=1,2"),
               methods=("all", "coin", "never", "late"), out="sw") -> Path:
    scenarios = [fakes.scenario("t")]
    axes = parse_grid(list(grid))
    run_sweep(scenarios, axes, grid_points(axes, scenarios, ["t.yaml"]),
              methods=list(methods), starts=None, out_dir=tmp_path / out,
              plumes_dir=tmp_path / "plumes", jobs=1, seed=3, progress=False,
              trial_fn=fakes.fake_trial, plumes=fakes.FakePlumes(),
              known_methods=fakes.METHODS)
    return tmp_path / out


def test_mcnemar_exact_closed_forms():
    assert mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(0, 5) == pytest.approx(2 / 2**5, abs=1e-12)
    assert mcnemar_exact(5, 1) == pytest.approx(2 * (1 + 6) / 2**6, abs=1e-12)
    assert mcnemar_exact(3, 3) == 1.0


def test_mean_interval_closed_form():
    mean, lo, hi = mean_interval(np.array([1.0, 2.0, 3.0, 4.0]))
    half = 3.182446305284263 * math.sqrt(5 / 3) / 2  # t(0.975, 3) * sd / sqrt(n)
    assert (mean, lo, hi) == pytest.approx((2.5, 2.5 - half, 2.5 + half), abs=1e-9)
    assert math.isnan(mean_interval(np.array([7.0]))[1])


def test_paired_ends_counts_pairs_by_variant_trial_and_the_other_fields():
    rows = []
    # field a at 1 and 3, field b fixed at 0 and 1; pairs are (b, variant, trial)
    outcome = {(1, 0, 1): 1, (3, 0, 1): 0, (1, 0, 2): 0, (3, 0, 2): 1, (1, 1, 1): 1,
               (3, 1, 1): 0, (1, 1, 2): 1}  # (3, 1, 2) missing: not a pair
    for (a, b, trial), s in outcome.items():
        rows.append({"a": a, "b": b, "variant": "t-1", "trial": trial, "method": "m",
                     "success": bool(s), "localised": float(s)})
    frame = pd.DataFrame(rows)
    pair = paired_ends(frame, ["a", "b"], "a", 1, 3, "m")
    assert (pair.pairs, pair.only_first, pair.only_last) == (3, 2, 1)
    assert pair.p == pytest.approx(mcnemar_exact(2, 1))


def test_summary_matches_independent_counts(tmp_path):
    sweep_dir = make_sweep(tmp_path)
    out = build_sweep_report(sweep_dir)
    summary = pd.read_csv(out / "sweep_summary.csv")
    manifest = json.loads((sweep_dir / "sweep.json").read_text())
    assert len(summary) == 4 * 4
    for point in manifest["points"]:
        raw = pd.read_csv(sweep_dir / point["dir"] / "trials.csv", dtype=str,
                          keep_default_na=False)
        raw = raw[raw.status == "ok"]
        for method, g in raw.groupby("method"):
            row = summary[(summary.point == point["name"]) & (summary.method == method)]
            assert len(row) == 1
            row = row.iloc[0]
            n, k = len(g), int((g.success == "True").sum())
            loc = int((g.localised == "True").sum())
            assert (row.trials, row.successes, row.localised) == (n, k, loc)
            assert row["sonde.threshold"] == point["values"]["sonde.threshold"]
            assert row.success_pct == pytest.approx(100 * k / n, abs=1e-9)
            if k == 0:  # Wilson at 0 successes: [0, z²/(n + z²)]
                assert row.success_lo_pct == 0.0
                assert row.success_hi_pct == pytest.approx(100 * Z**2 / (n + Z**2), abs=1e-8)
            if k == n:  # and at n of n: [n/(n + z²), 1]
                assert row.success_lo_pct == pytest.approx(100 * n / (n + Z**2), abs=1e-8)
            times = np.where(g.success == "True", g.runtime_s.astype(float), 600.0)
            assert row.time_mean_s == pytest.approx(times.mean(), abs=1e-9)
            per_variant = g.groupby("variant").success.apply(lambda s: (s == "True").mean())
            assert row.overall_pct == pytest.approx(100 * per_variant.mean(), abs=1e-9)


def test_report_files_figures_and_readings(tmp_path):
    sweep_dir = make_sweep(tmp_path)
    assert is_sweep(sweep_dir) and not is_sweep(sweep_dir / "sonde.threshold=0.1__sonde.interval=1")
    out = build_sweep_report(sweep_dir)
    names = {p.name for p in out.iterdir()}
    for stem in ("sweep_sonde_threshold", "sweep_sonde_interval",
                 "sweep_heatmap_sonde_interval__sonde_threshold"):
        assert {f"{stem}.png", f"{stem}.pdf"} <= names
        assert (out / f"{stem}.png").read_bytes().startswith(b"\x89PNG")
    md = (out / "report.md").read_text()
    assert "## By sonde.threshold" in md and "## Two fields together" in md
    assert md.count("Paired on the same seeds") == 2 * 4  # per field and method
    html = (out / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 3 and "<table>" in html
    assert "src=\"http" not in html
    cells = pd.read_csv(out / "sweep_cells.csv")
    assert set(cells.variant) == {"t-1", "t-2"} and cells.trials.sum() == \
        pd.read_csv(out / "sweep_summary.csv").trials.sum()
    analysis = json.loads((out / "analysis.json").read_text())
    # the fake's outcome is a function of the seed alone (it ignores the sonde): with the same
    # seeds at every point, "coin" agrees with itself pair by pair, no discordant pair, p = 1
    for entry in analysis["paired"]:
        assert entry["only_first"] == entry["only_last"] == 0 and entry["p"] == 1.0
        assert entry["pairs"] > 0


def test_one_field_has_no_heat_map(tmp_path):
    out = build_sweep_report(make_sweep(tmp_path, grid=("sonde.threshold=0.1,0.2,0.4",),
                                        methods=("coin",)))
    assert not list(out.glob("sweep_heatmap_*"))
    summary = pd.read_csv(out / "sweep_summary.csv")
    assert list(summary["sonde.threshold"]) == [0.1, 0.2, 0.4]


def test_a_point_without_trials_is_a_warning_and_no_trials_at_all_an_error(tmp_path):
    sweep_dir = make_sweep(tmp_path, methods=("all",))
    (sweep_dir / "sonde.threshold=0.2__sonde.interval=2" / "trials.csv").unlink()
    out = build_sweep_report(sweep_dir)
    assert "1 point(s) have no trials yet" in (out / "report.md").read_text()
    for p in sweep_dir.glob("sonde*/trials.csv"):
        p.unlink()
    with pytest.raises(InputError, match="no point of this sweep has a trials.csv"):
        load_sweep(sweep_dir)


@pytest.mark.parametrize(("text", "needle"), [
    ("{", "sweep.json: not readable JSON"),
    ("[]", "is not a sweep manifest"),
    ('{"schema": 1, "status": "complete", "grid": [], "points": []}', "sweep.json: grid"),
    ('{"schema": 1, "status": "complete", "grid": [{"field": "a", "values": [1]}], '
     '"points": [{"name": "x", "dir": "../x", "values": {"a": 1}}]}', "not inside the sweep"),
    ('{"schema": 1, "status": "complete", "grid": [{"field": "a", "values": [1]}], '
     '"points": [{"name": "x", "dir": "x", "values": {}}]}', "points.0.values: has no value"),
])
def test_a_bad_manifest_is_one_error_naming_the_file(tmp_path, text, needle):
    (tmp_path / "sweep.json").write_text(text)
    with pytest.raises(InputError) as exc:
        build_sweep_report(tmp_path)
    assert needle in str(exc.value)
    assert not (tmp_path / "report").exists()
