"""The report's exploration table: cells grouped by the explore mode each study's study.json
resolves (not by its label), with counts and medians worked out by hand from small synthetic
studies, the Wilson interval from statsmodels, and no table for a study of the paper's search."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd
import pytest
from statsmodels.stats.proportion import proportion_confint

from sourcetrack.report import build_report
from sourcetrack.report.build import load_config, load_trials, max_time_from_config
from sourcetrack.report.exploration import (
    explore_cells,
    explore_label,
    explore_rows,
    explores,
    matrix_rows,
    pooled_rows,
)
from sourcetrack.report.sensitivity.study import Study, make_study

T, F = True, False
# (success, localised, runtime_s, first_hit_s (None: no hit), path_m) per trial
MAIN_B2 = [(T, T, 400.0, 76.0, 100.0), (T, F, 200.0, 80.0, 200.0),
           (F, F, 600.0, None, 300.0), (T, T, 500.0, 90.0, 400.0)]
CAST_B2 = [(T, T, 300.0, 40.0, 10.0), (T, T, 320.0, 40.0, 20.0),
           (T, T, 340.0, 41.0, 30.0), (T, F, 100.0, 39.0, 40.0)]
NO_HIT = [(F, F, 600.0, None, 1000.0), (F, F, 600.0, None, 1200.0)]


def write_study(root: Path, cells: dict[tuple[str, str], list[tuple]],
                search: dict[str, dict | None], effort: bool = True) -> Path:
    """A study directory: trials.csv from ``cells`` {(variant, method): trials} and a study.json
    whose scenario ``s`` resolves ``search[s]`` (None: no search section, an older study)."""
    root.mkdir(parents=True, exist_ok=True)
    rows = []
    for (variant, method), trials in cells.items():
        for k, (ok, loc, rt, hit, path) in enumerate(trials, start=1):
            row = dict(variant=variant, scenario=variant.split("-")[0], start=1,
                       method=method, trial=k, seed=k, success=ok, localised=loc, hits=3,
                       error_m=1.0 if loc else 50.0, runtime_s=rt, status="ok")
            if effort:
                row |= dict(path_m=path, first_hit_s="" if hit is None else hit)
            rows.append(row)
    pd.DataFrame(rows).to_csv(root / "trials.csv", index=False)
    scenarios = []
    for s, sec in search.items():
        resolved: dict = {"name": s, "tracker": {"max_time": 600.0}}
        if sec is not None:
            resolved["search"] = {"explore": "none", "reacquire_after": None} | sec
        scenarios.append({"name": s, "content_key": s, "base_dir": str(root),
                          "variants": sorted({v for v, _ in cells if v.startswith(s + "-")}),
                          "resolved": resolved})
    (root / "study.json").write_text(json.dumps({
        "schema": 2, "status": "complete", "seed": 0, "methods": ["proposed", "bessel"],
        "scenarios": scenarios}))
    return root


def study(path: Path, label: str) -> Study:
    csv = path / "trials.csv"
    trials, errored, _ = load_trials(csv)
    cfg = load_config(path)
    return make_study(label, csv, path, trials, len(errored), cfg, max_time_from_config(cfg)[0])


def wilson(k: int, n: int) -> str:
    lo, hi = proportion_confint(k, n, alpha=0.05, method="wilson")
    return f"[{100 * lo:.0f}–{100 * hi:.0f}]"


@pytest.fixture
def main_dir(tmp_path: Path) -> Path:
    return write_study(tmp_path / "main", {("b-2", "proposed"): MAIN_B2,
                                           ("c-2", "bessel"): NO_HIT},
                       {"b": {}, "c": {}})


@pytest.fixture
def alt_dir(tmp_path: Path) -> Path:
    # labelled "zigzag" below: the table must say what ran (cast), not the label
    return write_study(tmp_path / "alt", {("b-2", "proposed"): CAST_B2,
                                          ("c-2", "bessel"): NO_HIT},
                       {"b": {"explore": "cast"},
                        "c": {"explore": "spiral", "reacquire_after": 60.0}})


def test_explore_label() -> None:
    assert explore_label(None) == "none"  # resolved before search: existed: the paper's
    assert explore_label({"explore": "lawnmower", "reacquire_after": None}) == "lawnmower"
    assert explore_label({"explore": "none", "reacquire_after": 60}) == \
        "none + reacquire after 60 s"


def test_cells_by_hand(main_dir: Path, alt_dir: Path) -> None:
    cells = explore_cells([study(main_dir, "main"), study(alt_dir, "zigzag")])
    got = {(c.variant, c.method, c.explore): c for c in cells}
    assert [(c.variant, c.explore) for c in cells] == [
        ("b-2", "none"), ("b-2", "cast"), ("c-2", "none"),
        ("c-2", "spiral + reacquire after 60 s")]
    none = got[("b-2", "proposed", "none")]
    assert (none.study, none.trials, none.first_hits, none.successes, none.localised,
            none.false_convergences) == ("main", 4, 3, 3, 2, 1)
    assert none.median_first_hit_s == 80.0  # of 76, 80, 90 (the trial with no hit left out)
    assert none.median_localise_s == 450.0  # runtimes of the two localised trials
    assert none.median_path_m == 250.0
    cast = got[("b-2", "proposed", "cast")]
    assert (cast.study, cast.first_hits, cast.localised, cast.false_convergences) == \
        ("zigzag", 4, 3, 1)
    assert (cast.median_first_hit_s, cast.median_localise_s, cast.median_path_m) == \
        (40.0, 320.0, 25.0)
    lost = got[("c-2", "bessel", "spiral + reacquire after 60 s")]
    assert (lost.first_hits, lost.localised) == (0, 0)
    assert math.isnan(lost.median_first_hit_s) and math.isnan(lost.median_localise_s)
    assert lost.median_path_m == 1100.0


def test_report_shows_the_table(main_dir: Path, alt_dir: Path, tmp_path: Path) -> None:
    out = build_report(main_dir, tmp_path / "rep", alternatives=[("zigzag", alt_dir)])
    md = (out / "report.md").read_text()
    assert "## Exploration: finding the plume" in md
    assert (f"| b-2 | Proposed | none | 4 | 3/4 | 80 | 3/4 | 2/4 (50 %) {wilson(2, 4)} | 1 "
            "| 450 | 250 |") in md
    assert (f"| b-2 | Proposed | cast | 4 | 4/4 | 40 | 4/4 | 3/4 (75 %) {wilson(3, 4)} | 1 "
            "| 320 | 25 |") in md
    assert (f"| c-2 | Bessel | spiral + reacquire after 60 s | 2 | 0/2 | – | 0/2 | "
            f"0/2 (0 %) {wilson(0, 2)} | 0 | – | 1100 |") in md
    # the compact tables, one a method: localised (first hits)
    assert "| variant | Proposed none | Proposed cast |\n|---|---|---|\n" \
        "| b-2 | 2 (3) | 3 (4) |\n" in md
    assert "| variant | Bessel none | Bessel spiral + reacquire after 60 s |\n|---|---|---|\n" \
        "| c-2 | 0 (0) | 0 (0) |\n" in md
    assert "Exploration: finding the plume" in (out / "report.html").read_text()
    csv = pd.read_csv(out / "exploration.csv")
    row = csv[(csv["variant"] == "b-2") & (csv["explore"] == "cast")].iloc[0]
    assert (row["study"], row["trials"], row["localised"], row["median_path_m"]) == \
        ("zigzag", 4, 3, 25.0)


def test_one_exploring_study_alone(alt_dir: Path, tmp_path: Path) -> None:
    md = (build_report(alt_dir, tmp_path / "rep") / "report.md").read_text()
    assert "| b-2 | Proposed | cast | 4 | 4/4 | 40 |" in md


def test_paper_search_has_no_table(main_dir: Path, alt_dir: Path, tmp_path: Path) -> None:
    out = build_report(main_dir, tmp_path / "rep", alternatives=[("zigzag", alt_dir)])
    assert (out / "exploration.csv").is_file()
    build_report(main_dir, out)  # the same directory, the paper's search only
    assert "Exploration" not in (out / "report.md").read_text()
    assert not (out / "exploration.csv").exists()  # the earlier run's is not left behind


def test_study_column_only_when_a_mode_repeats(main_dir: Path, alt_dir: Path,
                                               tmp_path: Path) -> None:
    s_main, s_alt = study(main_dir, "main"), study(alt_dir, "zigzag")
    header, _ = explore_rows(explore_cells([s_main, s_alt]))
    assert "study" not in header
    again = study(main_dir, "rerun")  # none twice for the same cells
    header, rows = explore_rows(explore_cells([s_main, s_alt, again]))
    assert header[3] == "study"
    assert [r[3] for r in rows if r[0] == "b-2" and r[2] == "none"] == ["main", "rerun"]
    header, _ = matrix_rows(explore_cells([s_main, s_alt, again]))
    assert "Proposed none main" in header and "Proposed none rerun" in header


def test_older_studies(tmp_path: Path) -> None:
    """No search section: the paper's search; no first_hit_s/path_m columns: n/a, not 0."""
    old = write_study(tmp_path / "old", {("b-2", "proposed"): MAIN_B2}, {"b": None},
                      effort=False)
    assert not explores([study(old, "old")])
    new = write_study(tmp_path / "new", {("b-2", "proposed"): CAST_B2},
                      {"b": {"explore": "cast"}})
    _, rows = explore_rows(explore_cells([study(old, "old"), study(new, "new")]))
    assert rows[0][:7] == ["b-2", "Proposed", "none", "4", "n/a", "–", "3/4"]
    assert rows[0][-1] == "–"


def test_pooled_over_variants(main_dir: Path, alt_dir: Path) -> None:
    cells = explore_cells([study(main_dir, "main"), study(alt_dir, "zigzag")])
    header, rows = pooled_rows(cells)
    assert header == ["method", "explore", "variants", "localised [95 %]", "first hit",
                      "false conv."]
    assert rows == [
        ["Proposed", "none", "1", f"2/4 (50 %) {wilson(2, 4)}", "3/4", "1"],
        ["Proposed", "cast", "1", f"3/4 (75 %) {wilson(3, 4)}", "4/4", "1"],
        ["Bessel", "none", "1", f"0/2 (0 %) {wilson(0, 2)}", "0/2", "0"],
        ["Bessel", "spiral + reacquire after 60 s", "1", f"0/2 (0 %) {wilson(0, 2)}", "0/2",
         "0"]]
    # two variants of one mode summed: 2 + 3 localised of 8, 3 + 4 first hits
    both = write_study(main_dir.parent / "both", {("b-2", "proposed"): MAIN_B2,
                                                  ("c-2", "proposed"): CAST_B2},
                       {"b": {"explore": "cast"}, "c": {"explore": "cast"}})
    _, rows = pooled_rows(explore_cells([study(both, "both")]))
    assert rows == [["Proposed", "cast", "2", f"5/8 (62 %) {wilson(5, 8)}", "7/8", "2"]]


def test_cli_report_with_alternatives(main_dir: Path, alt_dir: Path, tmp_path: Path) -> None:
    """What a user types: the section comes with ``report STUDY --alternative LABEL=DIR``."""
    from typer.testing import CliRunner

    from sourcetrack.cli import app

    out = tmp_path / "cli"
    res = CliRunner().invoke(app, ["report", str(main_dir), "--out", str(out),
                                   "--alternative", f"zigzag={alt_dir}"])
    assert res.exit_code == 0, res.output
    md = (out / "report.md").read_text()
    assert "| b-2 | Proposed | cast | 4 | 4/4 | 40 |" in md
    assert (out / "exploration.csv").is_file()
