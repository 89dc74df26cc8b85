"""End to end: build_report on the R fixtures (CSV outputs equal R), counting rules, the
self-contained HTML, input errors, and that a failed run leaves the previous report intact."""

from __future__ import annotations

import base64
import csv
import json
import re
import shutil
import warnings
from collections import Counter
from pathlib import Path

import pandas as pd
import pytest

from sourcetrack.errors import InputError
from sourcetrack.report import build, build_report
from tests.report.oracle import (
    FIXTURES,
    assert_anova_matches,
    assert_levene_matches,
    r_anova,
    r_levene,
)
from tests.report.test_tables import check_tabular

STUDY_JSON = {  # the least a manifest has (sourcetrack.manifest)
    "schema": 2,
    "status": "interrupted",
    "seed": 7,
    "methods": ["proposed", "cimb", "bessel"],
    "scenarios": [{"name": "a", "content_key": "0", "base_dir": ".", "variants": ["a-1", "a-2"],
                   "resolved": {"tracker": {"max_time": 450.0}}}],
}


def _study(tmp: Path, name: str, config: dict | None = None) -> Path:
    tmp.mkdir(parents=True, exist_ok=True)
    shutil.copy(FIXTURES / f"{name}.csv", tmp / "trials.csv")
    if config is not None:
        (tmp / "study.json").write_text(json.dumps(config))
    return tmp


@pytest.fixture(scope="module")
def unbalanced_report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    study = _study(tmp_path_factory.mktemp("unb") / "study", "unbalanced", STUDY_JSON)
    out = build_report(study)
    assert out == study / "report"
    return out


@pytest.fixture(scope="module")
def empty_cell_report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    study = _study(tmp_path_factory.mktemp("emp"), "empty_cell")
    # a trials.csv path (not a directory) and an explicit output directory
    return build_report(study / "trials.csv", out_dir=study / "elsewhere")


def test_outputs_exist(unbalanced_report: Path) -> None:
    names = {p.name for p in unbalanced_report.iterdir()}
    for stem in ("error_by_variant", "runtime_by_variant"):
        assert {f"{stem}.png", f"{stem}.pdf"} <= names
    assert {"success_rates.csv", "success_rates.md", "success_rates.tex", "anova.csv",
            "levene.csv", "report.md", "report.html"} <= names
    assert not [n for n in names if n.endswith(".tmp")]
    assert (unbalanced_report / "error_by_variant.pdf").read_bytes()[:5] == b"%PDF-"


@pytest.mark.parametrize("which", ["unbalanced", "empty_cell"])
def test_csv_outputs_match_r(which: str, unbalanced_report: Path, empty_cell_report: Path) -> None:
    out = unbalanced_report if which == "unbalanced" else empty_cell_report
    anova = pd.read_csv(out / "anova.csv")
    assert list(anova.columns) == ["comparison", "type", "term", "sum_sq", "df", "F", "p",
                                   "partial_eta_sq"]
    assert_anova_matches(anova, r_anova(which))
    levene = pd.read_csv(out / "levene.csv")
    assert list(levene.columns) == ["comparison", "center", "statistic", "df1", "df2", "p"]
    assert_levene_matches(levene, r_levene(which))


def test_failures_counted_in_rates_not_in_errors(unbalanced_report: Path) -> None:
    # Independent count with the csv module: crashed rows out, failures in.
    expected: Counter[tuple[str, str, str]] = Counter()
    with open(FIXTURES / "unbalanced.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            if row["status"] == "error":
                continue
            expected[(row["method"], row["variant"], "trials")] += 1
            expected[(row["method"], row["variant"], "successes")] += row["success"] == "True"
    rates = pd.read_csv(unbalanced_report / "success_rates.csv")
    cells = rates[rates["variant"] != "Overall"]
    n_fail = 0
    for r in cells.itertuples(index=False):
        assert r.trials == expected[(r.method_id, r.variant, "trials")]
        assert r.successes == expected[(r.method_id, r.variant, "successes")]
        n_fail += r.trials - r.successes
    assert n_fail > 10  # the fixture has failures, and they are counted
    # the failures' errors (>= 250 m) would change every sum of squares; R excluded them and
    # anova.csv equals R (test_csv_outputs_match_r), and the residual df counts successes only
    a = pd.read_csv(unbalanced_report / "anova.csv")
    res = a[(a["comparison"] == "all") & (a["term"] == "Residual")]["df"].iloc[0]
    n_success = sum(v for k, v in expected.items() if k[2] == "successes")
    assert res == n_success - 18
    info = json.loads((unbalanced_report / "analysis.json").read_text())
    assert info["errored"] == 1


def test_crashed_trials_reported(unbalanced_report: Path) -> None:
    md = (unbalanced_report / "report.md").read_text()
    assert "1 crashed trial" in md and "CIMB / a-1: 1 trial(s)" in md


def test_max_time_from_study_json(unbalanced_report: Path) -> None:
    info = json.loads((unbalanced_report / "analysis.json").read_text())
    assert info["max_time_s"] == 450.0
    md = (unbalanced_report / "report.md").read_text()
    assert "counts as 450 s" in md
    assert '"seed": 7' in md  # configuration shown
    assert "study status is 'interrupted'" in md


def test_max_time_lookup() -> None:
    assert build.max_time_from_config(None)[0] == 600.0
    assert build.max_time_from_config({"a": [{"max_time": 300}, {"max_time_s": 400}]})[0] == 400
    assert build.max_time_from_config({"tracker": {"max_time": True}})[0] == 600.0


def test_empty_cell_is_loud_in_report(empty_cell_report: Path) -> None:
    for name in ("report.md", "report.html"):
        text = (empty_cell_report / name).read_text()
        assert "WARNING" in text
        assert "not estimable: no successful trial for Bessel in variant c-2" in text
    info = json.loads((empty_cell_report / "analysis.json").read_text())
    dropped = {c["comparison"]: c["dropped_variants"] for c in info["comparisons"]}
    assert dropped == {"all": {"c-2": ["bessel"]}, "Proposed vs CIMB": {},
                       "Proposed vs Bessel": {"c-2": ["bessel"]}}


HTTP_REF = re.compile(r"""(src|href)\s*=\s*["']?\s*(https?:)?//|url\(\s*["']?\s*(https?:)?//|"""
                      r"""@import""", re.I)


def test_html_is_self_contained(unbalanced_report: Path, empty_cell_report: Path) -> None:
    for out in (unbalanced_report, empty_cell_report):
        html = (out / "report.html").read_text()
        assert not HTTP_REF.search(html)
        assert "<link" not in html.lower() and "<script" not in html.lower()
        srcs = re.findall(r'src="([^"]*)"', html)
        assert len(srcs) == 3 and all(s.startswith("data:image/png;base64,") for s in srcs)
        for s in srcs:
            assert base64.b64decode(s.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"


def test_html_checker_catches_external_refs() -> None:
    for bad in ('<img src="http://x/y.png">', "<a href='https://x'>", "url(http://x)",
                '<img src="//cdn.x/y.png">'):
        assert HTTP_REF.search(bad), bad


def test_report_contents(unbalanced_report: Path) -> None:
    md = (unbalanced_report / "report.md").read_text()
    for needle in ("paper, for comparison", "Type III (sum-to-zero contrasts)", "Type II",
                   "median-centred", "mean-centred", "Errors are conditioned on success",
                   "sampling rule depends on outcomes", "error_by_variant.png",
                   "Proposed vs CIMB", "Proposed vs Bessel", "partial η²"):
        assert needle in md, needle
    # the plain-language reading follows the numbers: every term significant in this fixture
    assert "Interaction: significant (F(10, 65)" in md
    tex = (unbalanced_report / "success_rates.tex").read_text()
    assert check_tabular(tex) == 5


def _write(tmp: Path, text: str) -> Path:
    p = tmp / "trials.csv"
    p.write_text(text)
    return p


def test_missing_columns_named(tmp_path: Path) -> None:
    p = _write(tmp_path, "variant,method,success,extra\na-1,proposed,True,1\n")
    with pytest.raises(InputError) as exc:
        build_report(p)
    msg = str(exc.value)
    assert str(p) in msg and "error_m" in msg and "runtime_s" in msg and "\n" not in msg
    assert not (tmp_path / "report").exists()


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("", "empty"),
        ("variant,method,success,error_m,runtime_s\n", "no trials"),
        ("variant,method,success,error_m,runtime_s\na-1,proposed,maybe,1,2\n", "boolean"),
        ("variant,method,success,error_m,runtime_s\na-1,proposed,True,,2\n", "error_m"),
        ('variant,method,success,error_m,runtime_s\na-1,proposed,True,1,2\n"a,b\n', "CSV"),
        ("variant,method,success,error_m,runtime_s\na-1,proposed,True,1,2,3,4\n", "CSV"),
    ],
)
def test_bad_input_is_input_error(tmp_path: Path, text: str, needle: str) -> None:
    with pytest.raises(InputError, match=needle):
        build_report(_write(tmp_path, text))
    assert not (tmp_path / "report").exists()


def test_unknown_reference_and_missing_path(tmp_path: Path) -> None:
    study = _study(tmp_path / "s", "unbalanced")
    with pytest.raises(InputError, match="reference method 'nope'"):
        build_report(study, reference="nope")
    with pytest.raises(InputError, match="trials.csv"):
        build_report(tmp_path)
    with pytest.raises(InputError, match="no such file"):
        build_report(tmp_path / "absent.csv")
    (study / "study.json").write_text("{not json")
    with pytest.raises(InputError, match="study.json"):
        build_report(study)
    (study / "study.json").write_text(json.dumps({**STUDY_JSON, "status": "half-done"}))
    with pytest.raises(InputError, match="study.json: status") as err:
        build_report(study)
    assert "not a study manifest" in str(err.value)


def test_failed_run_keeps_previous_report(
    unbalanced_report: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "copy"
    shutil.copytree(unbalanced_report, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def boom(*_a: object, **_k: object) -> None:
        raise RuntimeError("boom")

    monkeypatch.setattr(build.figures, "runtime_figure", boom)
    with pytest.raises(RuntimeError, match="boom"):
        build_report(FIXTURES / "empty_cell.csv", out_dir=out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def _accounting_csv(tmp: Path) -> Path:
    """Two methods x two variants, 4 trials each; cimb on b-2 has two false convergences."""
    lines = ["variant,scenario,method,trial,success,localised,hits,error_m,runtime_s,status"]
    for v in ("b-1", "b-2"):
        for m in ("proposed", "cimb"):
            for k in range(4):
                fc = m == "cimb" and v == "b-2" and k < 2
                fail = m == "proposed" and v == "b-1" and k == 3
                err = 250.0 + k if fc else 0.5 + 0.1 * k + (0.3 if m == "cimb" else 0.0)
                success = not fail
                localised = success and not fc
                hits = 0 if fc else 40 + k
                lines.append(f"{v},b,{m},{k},{success},{localised},{hits},{err},"
                             f"{300 + k if success else 600},ok")
    return _write(tmp, "\n".join(lines) + "\n")


def test_success_accounting_and_anova_without_false_convergences(tmp_path: Path) -> None:
    out = build_report(_accounting_csv(tmp_path))
    md = (out / "report.md").read_text()
    assert "S 4/4, L 2, FC 2" in md  # cimb on b-2
    assert "S 3/4, L 3, FC 0" in md  # proposed on b-1
    assert "Error analysis without false convergences" in md
    analysis = json.loads((out / "analysis.json").read_text())
    assert analysis["successes"] == 15 and analysis["localised"] == 13
    assert analysis["false_convergences"] == 2
    with_fc = pd.read_csv(out / "anova.csv")
    without = pd.read_csv(out / "anova_localised.csv")
    # Residual df: n_obs - 4 cells; the two false convergences are the difference.
    res = lambda f: int(f[(f.term == "Residual") & (f.type == 3)]["df"].iloc[0])  # noqa: E731
    assert res(with_fc) - res(without) == 2


def test_localised_must_imply_success(tmp_path: Path) -> None:
    p = _write(tmp_path, "variant,method,success,localised,error_m,runtime_s\n"
                         "a-1,proposed,False,True,1,600\n")
    with pytest.raises(InputError, match="localised is true for a trial that did not succeed"):
        build_report(p)


def test_old_csv_without_localised_says_so(unbalanced_report: Path) -> None:
    md = (unbalanced_report / "report.md").read_text()
    assert "do not record 'localised'" in md
    assert not (unbalanced_report / "anova_localised.csv").exists()


def test_a_cut_trials_csv_is_refused(tmp_path: Path) -> None:
    from tests.campaign.test_study import study

    summary = study(tmp_path)
    text = summary.trials_csv.read_text()
    cut = text[: len(text) // 3]
    cut = cut[: cut.rfind("\n") + 1]  # whole rows only: the subtler cut
    summary.trials_csv.write_text(cut)
    with pytest.raises(InputError, match="study.json records"):
        build_report(summary.out_dir)


def test_cli_says_an_interrupted_study_on_the_console(tmp_path: Path) -> None:
    import subprocess
    import sys

    d = _study(tmp_path / "study", "unbalanced", STUDY_JSON)  # status: interrupted
    proc = subprocess.run([sys.executable, "-m", "sourcetrack.cli", "report", str(d)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "warning: the study's status is 'interrupted'" in proc.stderr


def test_the_report_reads_the_columns_the_campaign_writes() -> None:
    from sourcetrack.outcome import TRIALS_CSV_COLUMNS
    from sourcetrack.report.build import REQUIRED_COLUMNS

    assert set(REQUIRED_COLUMNS) <= set(TRIALS_CSV_COLUMNS)
    unbalanced = pd.read_csv(FIXTURES / "unbalanced.csv", nrows=0)
    assert set(unbalanced.columns) <= set(TRIALS_CSV_COLUMNS)  # the fixtures are real files


def test_a_study_without_proposed_is_reported_against_its_first_method(tmp_path: Path) -> None:
    rows = pd.read_csv(FIXTURES / "unbalanced.csv", dtype=str, keep_default_na=False)
    rows = rows[rows["method"] != "proposed"]
    study = tmp_path / "study"
    study.mkdir()
    rows.to_csv(study / "trials.csv", index=False)
    out = build_report(study)
    info = json.loads((out / "analysis.json").read_text())
    assert info["reference"] == "cimb", info.get("reference")


def test_each_warning_is_said_once(empty_cell_report: Path) -> None:
    """The empty cell drops c-2 from two comparisons (and their localised-only twins): one
    loud line naming them all, and no loud repeat inside the sections."""
    md = (empty_cell_report / "report.md").read_text()
    loud = [ln for ln in md.splitlines() if "**WARNING:**" in ln]
    assert len(loud) == len(set(loud))
    cause = [ln for ln in loud if "no successful trial for Bessel in variant c-2" in ln]
    assert len(cause) == 1
    assert "'all'" in cause[0] and "'Proposed vs Bessel'" in cause[0]
    assert md.count("no successful trial for Bessel in variant c-2") >= 2  # quiet pointers
    assert "(see Warnings)" in md


def test_success_rule_is_defined_in_the_report(unbalanced_report: Path) -> None:
    md = (unbalanced_report / "report.md").read_text()
    rule = md.index("How a trial is scored")
    assert rule < md.index("| Method |")  # before the first table that counts successes
    text = md[rule:].split("\n", 1)[0]
    for needle in ("tau (tracker.sci_threshold)", "max_time = 450 s", "localised",
                   "false convergences", "scoring.localised_radius"):
        assert needle in text, needle


@pytest.fixture(scope="module")
def paired_report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The separated paired fixture with search-effort columns (first_hit_s, path_m)."""
    study = tmp_path_factory.mktemp("paired")
    raw = pd.read_csv(FIXTURES / "paired_separated.csv", dtype=str, keep_default_na=False)
    k = pd.to_numeric(raw["trial"], errors="coerce").fillna(0).astype(int)
    raw["first_hit_s"] = [("" if i % 3 == 0 else f"{10 * i}") for i in k]
    raw["path_m"] = [f"{100 + 5 * i}" for i in k]
    raw.to_csv(study / "trials.csv", index=False)
    return build_report(study)


def test_beyond_the_paper_section_and_files(paired_report: Path) -> None:
    names = {p.name for p in paired_report.iterdir()}
    assert {"glm.csv", "mcnemar.csv", "wilcoxon.csv", "km.csv", "logrank.csv",
            "time_to_localise.png", "time_to_localise.pdf"} <= names
    md = (paired_report / "report.md").read_text()
    for needle in ("## Beyond the paper's tests", "Likelihood-ratio tests of success",
                   "Cells at 0 % or 100 %: ", "Bessel/b-2 0/8", "Wald tests are meaningless",
                   "Exact McNemar test of success, pooled", "Wilcoxon signed-rank",
                   "Log-rank tests of the time to localise", "![Time to localise",
                   "Time to first hit (s): median", "Path length (m): median",
                   "Wilson score 95 % interval"):
        assert needle in md, needle
    # the GLM table shows R's LR statistics (fixture)
    glm = pd.read_csv(paired_report / "glm.csv")
    ref = pd.read_csv(FIXTURES / "paired_separated_glm_lr_R.csv").set_index("term")
    tests = glm[glm["kind"] == "lr_test"].set_index("name")
    for term in ref.index:
        assert tests.loc[term, "statistic"] == pytest.approx(ref.loc[term, "lr_chisq"],
                                                             rel=1e-8)
    info = json.loads((paired_report / "analysis.json").read_text())
    assert "bessel/b-2" in info["beyond_paper"]["glm_boundary_cells"]
    assert info["beyond_paper"]["time_event"] == "localised"


def test_effort_table_counts_trials_without_a_hit(paired_report: Path) -> None:
    md = (paired_report / "report.md").read_text()
    section = md.split("Time to first hit (s): median")[1].split("\n\n")[1]
    prop = next(ln for ln in section.splitlines() if ln.startswith("| Proposed"))
    # a-1 has trials 1..4; trial 3 has no hit: median of 10, 20, 40 = 20, 3 of 4 with a hit
    assert prop.split(" | ")[1] == "20 [15–30] (3/4)"


def test_study_without_effort_columns_says_so(unbalanced_report: Path) -> None:
    md = (unbalanced_report / "report.md").read_text()
    assert "do not record the time to the first hit or the path length" in md


@pytest.mark.parametrize("case", ["one_method", "nothing_localised", "no_trial_index"])
def test_beyond_the_paper_degrades_with_a_reason(tmp_path: Path, case: str) -> None:
    raw = pd.read_csv(FIXTURES / "paired_mixed.csv", dtype=str, keep_default_na=False)
    ok = raw["status"] != "error"
    if case == "one_method":
        raw = raw[raw["method"] == "cimb"]
    elif case == "nothing_localised":
        raw.loc[ok, ["success", "localised"]] = "False"
    else:
        raw = raw.drop(columns=["trial"])
    raw.to_csv(tmp_path / "trials.csv", index=False)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        md = (build_report(tmp_path) / "report.md").read_text()
    assert not [w for w in seen if "ylim" in str(w.message)]  # e.g. a log axis from 0
    section = md.split("## Beyond the paper's tests")[1].split("## Figures")[0]
    expected = {
        "one_method": ["No GLM: the GLM needs at least two methods",
                       "No paired comparison: fewer than two methods", "No log-rank test"],
        "nothing_localised": ["No log-rank test", "no pair where both succeeded",
                              "both succeeded or both failed"],
        "no_trial_index": ["trials.csv has no 'trial' column: trials cannot be paired"],
    }[case]
    for needle in expected:
        assert needle in section, needle


def test_a_report_over_an_earlier_one_leaves_only_its_own_files(
        paired_report: Path, tmp_path: Path) -> None:
    """An earlier report's optional tables (McNemar, Wilcoxon, Kaplan–Meier, ...) are removed
    when the new report has no such section: the directory holds what a fresh one would."""
    reused = tmp_path / "reused"
    shutil.copytree(paired_report, reused)
    study = _study(tmp_path / "one", "unbalanced", STUDY_JSON)
    fresh = build_report(study, tmp_path / "fresh")
    build_report(study, reused)
    assert {p.name for p in reused.iterdir()} == {p.name for p in fresh.iterdir()}
