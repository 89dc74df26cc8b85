"""Sensitivity section: the main study next to named alternative studies. Small synthetic study
directories (trials.csv + study.json) with hand-computed numbers; the configuration diff; the
variant pairing rules (suffix, position, a missing variant shown as "–"); the CLI's one-line
errors; and that the report without alternatives is exactly the report it was."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
import zlib
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from sourcetrack.cli import app
from sourcetrack.errors import InputError
from sourcetrack.report import build_report
from sourcetrack.report.build import load_config, load_trials, max_time_from_config
from sourcetrack.report.options import check_labels, parse_alternative
from sourcetrack.report.sensitivity.cells import cell_stats
from sourcetrack.report.sensitivity.comparison import compare
from sourcetrack.report.sensitivity.export import CSV_COLUMNS, Sensitivity
from sourcetrack.report.sensitivity.pairing import _suffix_tag, pair_scenarios
from sourcetrack.report.sensitivity.section import (
    diff_blocks,
    matching_items,
    reading,
    success_rows,
)
from sourcetrack.report.sensitivity.study import Study, make_study
from tests.report.test_build import HTTP_REF

REPO = Path(__file__).resolve().parents[2]
METHODS = ("proposed", "bessel")


def resolved(name: str, **changes: object) -> dict:
    """A small resolved scenario config; ``changes`` as dotted field -> value."""
    cfg = {
        "name": name,
        "plume": {"solver": "fv", "frames": None, "duration": 600.0},
        "guidance": {"policy": "on_arrival", "timeout": 60.0},
        "tracker": {"max_time": 600.0, "proposed": {"sigma_hit": 1.0}},
        "starts": [[60.0, 60.0], [120.0, 120.0]],
    }
    for key, value in changes.items():
        *path, leaf = key.split(".")
        node = cfg
        for p in path:
            node = node[p]
        node[leaf] = value
    return cfg


def write_study(
    root: Path,
    outcomes: dict[tuple[str, str], list[bool]],
    *,
    scenario_names: dict[str, str] | None = None,
    changes: dict[str, dict[str, object]] | None = None,
    seed: int = 0,
    status: str = "complete",
    runtime_fail_s: float = 600.0,
) -> Path:
    """Study dir from {(variant, method): [success per trial]}. Trial k's error is k m when it
    succeeds (200 m when not), its runtime 10*k s (``runtime_fail_s`` when it fails); the seed
    is a function of (seed, variant, trial), like the campaign's."""
    root.mkdir(parents=True, exist_ok=True)
    rows = []
    for (variant, method), succ in outcomes.items():
        scen, start = variant.rsplit("-", 1)
        for k, ok in enumerate(succ, start=1):
            s = zlib.crc32(f"{seed}/{variant}/{k}".encode())
            rows.append(dict(variant=variant, scenario=scen, start=int(start), method=method,
                             trial=k, seed=s, success=ok, error_m=float(k) if ok else 200.0,
                             runtime_s=10.0 * k if ok else runtime_fail_s, status="ok"))
    pd.DataFrame(rows).to_csv(root / "trials.csv", index=False)
    scen_variants: dict[str, list[str]] = {}
    for variant, _ in outcomes:
        scen_variants.setdefault(variant.rsplit("-", 1)[0], [])
        if variant not in scen_variants[variant.rsplit("-", 1)[0]]:
            scen_variants[variant.rsplit("-", 1)[0]].append(variant)
    changes = changes or {}
    cfg = {
        "schema": 1, "status": status, "seed": seed, "methods": list(METHODS),
        "sampling": {"min_trials": 4, "min_successes": 3, "max_trials": 10},
        "versions": {"sourcetrack": "0.1.0", "python": "3.11"},
        "run": {"host": str(root)},  # bookkeeping: never part of the diff
        "scenarios": [
            {"name": s, "content_key": s, "base_dir": str(root), "variants": vs,
             "resolved": resolved(s, **changes.get(s, changes.get("*", {})))}
            for s, vs in scen_variants.items()
        ],
    }
    (root / "study.json").write_text(json.dumps(cfg))
    return root


T, F = True, False
# main: proposed a-1 4/4, a-2 3/4, b-1 2/4; bessel a-1 1/4, a-2 0/4, b-1 4/4
MAIN = {
    ("a-1", "proposed"): [T, T, T, T], ("a-2", "proposed"): [T, F, T, T],
    ("b-1", "proposed"): [F, T, T, F],
    ("a-1", "bessel"): [F, T, F, F], ("a-2", "bessel"): [F, F, F, F],
    ("b-1", "bessel"): [T, T, T, T],
}
# alternative, same variants: proposed a-1 4/4, a-2 4/4, b-1 4/4; bessel a-1 0/4, a-2 0/4, b-1 2/4
ALT = {
    ("a-1", "proposed"): [T, T, T, T], ("a-2", "proposed"): [T, T, T, T],
    ("b-1", "proposed"): [T, T, T, T],
    ("a-1", "bessel"): [F, F, F, F], ("a-2", "bessel"): [F, F, F, F],
    ("b-1", "bessel"): [T, F, T, F],
}


def study(path: Path, label: str = "main") -> Study:
    csv = path / "trials.csv"
    trials, errored, _ = load_trials(csv)
    cfg = load_config(path)
    return make_study(label, csv, path, trials, len(errored), cfg, max_time_from_config(cfg)[0])


# ----------------------------------------------------------------------------- parsing
def test_parse_alternative(tmp_path: Path) -> None:
    assert parse_alternative(f"every update={tmp_path}") == ("every update", tmp_path)
    # only the first "=" separates; the path may hold more
    d = tmp_path / "x=y"
    d.mkdir()
    assert parse_alternative(f"L={d}") == ("L", d)
    for bad in ("nolabel", f"={tmp_path}", "label=", "=", f"main={tmp_path}"):
        with pytest.raises(InputError) as exc:
            parse_alternative(bad)
        assert "--alternative" in str(exc.value) and "\n" not in str(exc.value)
    with pytest.raises(InputError, match="no such file"):
        parse_alternative(f"L={tmp_path / 'absent'}")
    with pytest.raises(InputError, match="given twice"):
        check_labels(["a", "b", "a"])


# ----------------------------------------------------------------------------- matching
def test_pair_scenarios_rules() -> None:
    pairs, m_only, a_only = pair_scenarios(["a", "b", "c"], ["c_paper", "a_paper", "b_paper"])
    assert [(m, a) for m, a, _ in pairs] == [("a", "a_paper"), ("b", "b_paper"),
                                             ("c", "c_paper")]
    assert all(r == "same name but for the suffix _paper" for _, _, r in pairs)
    assert (m_only, a_only) == ([], [])
    # exact names first, then position for an equal number of leftovers
    pairs, m_only, a_only = pair_scenarios(["a", "b", "c"], ["b", "x", "y"])
    assert [(m, a, r) for m, a, r in pairs] == [("a", "x", "by position in the study"),
                                                ("b", "b", "same name"),
                                                ("c", "y", "by position in the study")]
    # an alternative with fewer scenarios: the rest stays unpaired, no positional guess
    pairs, m_only, a_only = pair_scenarios(["a", "b", "c"], ["b", "z"])
    assert [(m, a) for m, a, _ in pairs] == [("b", "b")]
    assert (m_only, a_only) == (["a", "c"], ["z"])
    # two suffix candidates: ambiguous, so not paired
    pairs, m_only, a_only = pair_scenarios(["a_p", "a_q", "b"], ["a"])
    assert pairs == [] and a_only == ["a"]
    # a tag is one word: "a" is not "a_x_y" minus a suffix
    assert _suffix_tag("a_x_y", "a") is None
    assert _suffix_tag("a_x_y", "a_x") == "y"


def test_paper_variants_match_by_suffix_and_start(tmp_path: Path) -> None:
    main = write_study(tmp_path / "main", MAIN)
    paper = {(v.replace("a-", "a_paper-").replace("b-", "b_paper-"), m): o
             for (v, m), o in ALT.items()}
    alt = write_study(tmp_path / "paper", paper,
                      changes={"*": {"plume.solver": "frames", "plume.duration": 599.0}})
    res = compare(study(main), study(alt, "paper plume"))
    assert res.matching.column_of == {"a_paper-1": "a-1", "a_paper-2": "a-2",
                                      "b_paper-1": "b-1"}
    assert res.matching.columns == ["a-1", "a-2", "b-1"]
    assert not res.sets_differ
    items = matching_items(res)
    assert any("a_paper ↔ a (same name but for the suffix _paper)" in i
               and "a_paper-2 → a-2" in i for i in items)
    # the diff pairs a with a_paper, ignores the names and lists the two changed fields
    rows = {(r.field, r.where): (r.main, r.alt) for r in res.diff.rows}
    assert rows == {("plume.solver", "all scenarios"): ("fv", "frames"),
                    ("plume.duration", "all scenarios"): ("600", "599")}


def test_start_column_wins_over_name(tmp_path: Path) -> None:
    main = write_study(tmp_path / "main", {("a-1", "proposed"): [T], ("a-2", "proposed"): [F]})
    alt = write_study(tmp_path / "alt", {("q-7", "proposed"): [T], ("q-9", "proposed"): [T]})
    t = pd.read_csv(alt / "trials.csv")
    t["start"] = t["variant"].map({"q-7": 2, "q-9": 1})
    t.to_csv(alt / "trials.csv", index=False)
    res = compare(study(main), study(alt, "alt"))
    assert res.matching.column_of == {"q-7": "a-2", "q-9": "a-1"}
    assert res.matching.scenario_pairs == [("a", "q", "by position in the study")]


# ----------------------------------------------------------------------------- config diff
def test_config_diff(tmp_path: Path) -> None:
    main = write_study(tmp_path / "main", MAIN)
    alt = write_study(
        tmp_path / "alt", ALT, seed=3,
        changes={"a": {"guidance.policy": "every_update", "plume.frames": "../a.tar.xz",
                       "tracker.max_time": 600},  # int 600 == 600.0: no difference
                 "b": {"guidance.policy": "every_update", "plume.frames": "../b.tar.xz",
                       "tracker.proposed.sigma_hit": 2.0}},
    )
    res = compare(study(main), study(alt, "every update"))
    got = [(r.field, r.where, r.main, r.alt) for r in res.diff.rows]
    assert got == [
        ("seed", "study", "0", "3"),
        ("guidance.policy", "all scenarios", "on_arrival", "every_update"),
        ("plume.frames", "a", "null", "../a.tar.xz"),
        ("plume.frames", "b", "null", "../b.tar.xz"),
        ("tracker.proposed.sigma_hit", "b", "1", "2"),
    ]
    assert res.diff.notes == []


def test_config_diff_edge_cases(tmp_path: Path) -> None:
    main = write_study(tmp_path / "main", MAIN)
    same = write_study(tmp_path / "same", ALT)
    res = compare(study(main), study(same, "same"))
    assert res.diff.rows == [] and res.diff.known
    blocks = diff_blocks(res)
    assert "no configuration difference" in blocks[0].text
    # a field present on one side only, and a list value
    cfg = json.loads((same / "study.json").read_text())
    cfg["scenarios"][0]["resolved"]["guidance"]["extra"] = [1, 2]
    cfg["scenarios"][0]["resolved"]["starts"] = [[60.0, 60.0]]
    (same / "study.json").write_text(json.dumps(cfg))
    got = {(r.field, r.where): (r.main, r.alt)
           for r in compare(study(main), study(same, "same")).diff.rows}
    assert got == {("guidance.extra", "a"): ("(absent)", "[1, 2]"),
                   ("starts", "a"): ("[[60.0, 60.0], [120.0, 120.0]]", "[[60.0, 60.0]]")}
    (same / "study.json").unlink()
    res = compare(study(main), study(same, "same"))
    assert not res.diff.known and "no study.json for same" in res.diff.notes[0]


# ----------------------------------------------------------------------------- numbers
def test_cell_numbers_by_hand() -> None:
    t = pd.DataFrame({"success": [T, F, T, T], "error_m": [1.0, 200.0, 2.0, 9.0],
                      "runtime_s": [10.0, 100.0, 30.0, 40.0]})
    s = cell_stats(t, max_time_s=450.0)
    assert (s.trials, s.successes, s.success_rate) == (4, 3, 0.75)
    assert s.mean_error_m == pytest.approx(4.0)  # failures' errors excluded
    assert s.median_error_m == 2.0
    assert s.mean_runtime_s == pytest.approx((10 + 450 + 30 + 40) / 4)  # failure at limit


def test_side_by_side_and_csv(tmp_path: Path) -> None:
    main = write_study(tmp_path / "main", MAIN)
    alt = write_study(tmp_path / "alt", ALT, changes={"*": {"guidance.policy": "every_update"}})
    sens = Sensitivity(study(main), [compare(study(main), study(alt, "every"))])
    res = sens.results[0]
    h, rows = success_rows(res)
    assert h == ["Method (study)", "a-1", "a-2", "b-1", "Overall"]
    by = {r[0]: r[1:] for r in rows}
    assert by["Proposed (main)"] == ["100.0% (4/4) [51–100]", "75.0% (3/4) [30–95]",
                                     "50.0% (2/4) [15–85]", "75.0%"]
    assert by["Proposed (every)"] == ["100.0% (4/4) [51–100]", "100.0% (4/4) [51–100]",
                                      "100.0% (4/4) [51–100]", "100.0%"]
    assert by["Bessel (main)"][-1] == "41.7%"  # (25 + 0 + 100) / 3
    assert by["Bessel (every)"][-1] == "16.7%"  # (0 + 0 + 50) / 3
    f = sens.frame()
    assert tuple(f.columns) == CSV_COLUMNS
    o = f[f["variant"] == "Overall"].set_index(["label", "method"])
    assert o.loc[("main", "proposed"), "success_rate"] == pytest.approx(0.75)
    assert o.loc[("main", "proposed"), ["trials", "successes"]].tolist() == [12, 9]
    # successes of main proposed: trials 1-4, 1,3,4, 2,3 -> errors 1,2,3,4,1,3,4,2,3
    assert o.loc[("main", "proposed"), "mean_error_m"] == pytest.approx(23 / 9)
    assert o.loc[("main", "proposed"), "median_error_m"] == 3.0
    assert o.loc[("every", "bessel"), "mean_error_m"] == pytest.approx(2.0)  # b-1 trials 1, 3
    assert math.isnan(f.set_index(["label", "method", "variant"])
                      .loc[("every", "bessel", "a-1"), "mean_error_m"])
    assert set(f["study"]) == {str(main), str(alt)}
    text = reading(sens.main, res)
    assert "Proposed 75.0% → 100.0% (+25.0 points)" in text
    assert "Bessel 41.7% → 16.7% (−25.0 points)" in text
    assert "Largest gain: Proposed (+25.0 points)" in text
    assert "Largest loss: Bessel (−25.0 points)" in text
    # same seeds: paired trials and the outcomes that flipped (main -> alternative)
    assert res.paired == {"proposed": (12, 3, 0), "bessel": (12, 0, 3)}
    assert "24 trials share variant, method, trial index and seed" in text


def test_different_seeds_are_independent_samples(tmp_path: Path) -> None:
    main = write_study(tmp_path / "main", MAIN)
    alt = write_study(tmp_path / "alt", ALT, seed=5)
    res = compare(study(main), study(alt, "alt"))
    assert res.paired == {}
    assert "independent samples" in reading(study(main), res)


def test_mismatched_variant_set(tmp_path: Path) -> None:
    main = write_study(tmp_path / "main", MAIN)
    short = {k: v for k, v in ALT.items() if k[0] != "a-2"}
    short[("c-1", "proposed")] = [T, F]  # and one the main study lacks
    alt = write_study(tmp_path / "alt", short)
    res = compare(study(main), study(alt, "short"))
    assert res.sets_differ
    assert res.matching.main_only == ["a-2"] and res.matching.alt_only == ["c-1"]
    h, rows = success_rows(res)
    assert h == ["Method (study)", "a-1", "a-2", "b-1", "c-1", "Overall",
                 "Overall (shared variants)"]
    by = {r[0]: r[1:] for r in rows}
    assert by["Proposed (short)"] == ["100.0% (4/4) [51–100]", "–", "100.0% (4/4) [51–100]",
                                      "50.0% (1/2) [9–91]", "83.3%", "100.0%"]
    # shared: a-1, b-1 -> (100 + 50) / 2
    assert by["Proposed (main)"] == ["100.0% (4/4) [51–100]", "75.0% (3/4) [30–95]",
                                     "50.0% (2/4) [15–85]", "–", "75.0%", "75.0%"]
    assert by["Bessel (short)"][3] == "–"
    mc = {m.method: m for m in res.per_method}
    assert mc["proposed"].shared == ["a-1", "b-1"]
    assert mc["proposed"].delta_points == pytest.approx(25.0)
    items = matching_items(res)
    assert "only in the main study (– for short): a-2" in items
    assert "only in short (– for main): c-1" in items
    text = reading(study(main), res)
    assert "over the variants both studies ran" in text


def test_method_only_in_one_study(tmp_path: Path) -> None:
    main = write_study(tmp_path / "main", {k: v for k, v in MAIN.items() if k[1] == "proposed"})
    alt = write_study(tmp_path / "alt", ALT)
    res = compare(study(main), study(alt, "alt"))
    by = {r[0]: r[1:] for r in success_rows(res)[1]}
    assert by["Bessel (main)"] == ["–"] * 5  # 3 variants, Overall, Overall (shared)
    assert "Bessel" not in reading(study(main), res).split("Cells hold")[0]


# ----------------------------------------------------------------------------- build + CLI
@pytest.fixture(scope="module")
def reports(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("sens")
    main = write_study(root / "main", MAIN)
    alt = write_study(root / "alt", ALT, changes={"*": {"guidance.policy": "every_update"}},
                      status="interrupted")
    plain = build_report(main, out_dir=root / "plain")
    # in-process (typer's runner): the option plumbing end to end without a second import of
    # the analysis stack; the one-line error path runs the real entry point in a subprocess
    cli = CliRunner().invoke(app, [
        "report", str(main), "--out", str(root / "with"), "--alternative", f"every update={alt}",
        "--alternative", f"again={alt / 'trials.csv'}",
    ])
    assert cli.exit_code == 0, cli.output
    return {"root": root, "main": main, "alt": alt, "plain": plain, "with": root / "with"}


def test_cli_writes_the_section(reports: dict[str, Path]) -> None:
    out = reports["with"]
    f = pd.read_csv(out / "sensitivity.csv")
    assert tuple(f.columns) == CSV_COLUMNS
    assert list(dict.fromkeys(f["label"])) == ["main", "every update", "again"]
    assert (out / "sensitivity_success.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "sensitivity_success.pdf").read_bytes()[:5] == b"%PDF-"
    md = (out / "report.md").read_text()
    for needle in ("## Sensitivity", "### every update", "| guidance.policy | all scenarios | "
                   "on_arrival | every_update |", "Proposed (every update)",
                   "status of every update is 'interrupted'", "sensitivity_success.png"):
        assert needle in md, needle
    info = json.loads((out / "analysis.json").read_text())
    assert [s["label"] for s in info["sensitivity"]] == ["every update", "again"]
    html = (out / "report.html").read_text()
    assert "<h2>Sensitivity</h2>" in html and not HTTP_REF.search(html)
    srcs = re.findall(r'src="([^"]*)"', html)
    assert len(srcs) == 4 and all(s.startswith("data:image/png;base64,") for s in srcs)
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def _without_section(md: str) -> str:
    return re.sub(r"## Sensitivity\n.*?(?=## Study configuration)", "", md, flags=re.S)


def test_main_report_unchanged_without_alternatives(reports: dict[str, Path]) -> None:
    plain, with_ = reports["plain"], reports["with"]
    names = {p.name for p in plain.iterdir()}
    assert not any(n.startswith("sensitivity") for n in names)
    md = (plain / "report.md").read_text()
    assert "Sensitivity" not in md and "Sensitivity" not in (plain / "report.html").read_text()
    assert "sensitivity" not in json.loads((plain / "analysis.json").read_text())
    # the section is purely additive: every other file is byte-identical, and report.md with
    # the section cut out is the plain report
    for n in names - {"report.md", "report.html", "analysis.json"}:
        assert (plain / n).read_bytes() == (with_ / n).read_bytes(), n
    assert _without_section((with_ / "report.md").read_text()) == md
    info_w = json.loads((with_ / "analysis.json").read_text())
    info_w.pop("sensitivity")
    assert info_w == json.loads((plain / "analysis.json").read_text())


def test_rerun_without_alternatives_removes_stale_section(reports: dict[str, Path]) -> None:
    out = reports["root"] / "rerun"
    shutil.copytree(reports["with"], out)
    build_report(reports["main"], out_dir=out)
    assert not [p for p in out.iterdir() if p.name.startswith("sensitivity")]
    assert (out / "report.md").read_bytes() == (reports["plain"] / "report.md").read_bytes()


def test_bad_alternative_writes_nothing(reports: dict[str, Path]) -> None:
    bad = reports["root"] / "bad"
    bad.mkdir()
    (bad / "trials.csv").write_text("variant,method,success\na-1,proposed,True\n")
    out = reports["root"] / "never"
    with pytest.raises(InputError, match="missing required column"):
        build_report(reports["main"], out_dir=out, alternatives=[("bad", bad)])
    with pytest.raises(InputError, match="alternative 'gone'.*no such file"):
        build_report(reports["main"], out_dir=out, alternatives=[("gone", bad / "nope")])
    with pytest.raises(InputError, match="given twice"):
        build_report(reports["main"], out_dir=out,
                     alternatives=[("x", reports["alt"]), ("x", reports["alt"])])
    assert not out.exists()


@pytest.mark.parametrize(
    ("arg", "needle"),
    # the other bad forms are covered in-process by test_parse_alternative
    [("no-equals-sign", "expected LABEL=DIR"), ("L=/nonexistent/study", "no such file")],
)
def test_cli_bad_alternative_is_one_line_exit_2(
    reports: dict[str, Path], arg: str, needle: str
) -> None:
    out = reports["root"] / "cli_bad"
    p = subprocess.run(
        [sys.executable, "-m", "sourcetrack.cli", "report", str(reports["main"]), "--out",
         str(out), "--alternative", arg],
        capture_output=True, text=True, cwd=REPO, timeout=60,
    )
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in p.stderr, p.stderr
    assert not out.exists()


def test_cell_stats_count_localised_and_false_convergences() -> None:
    t = pd.DataFrame({"success": [True, True, True, False], "localised": [1.0, 0.0, 1.0, 0.0],
                      "error_m": [0.5, 280.0, 1.0, 50.0], "runtime_s": [100, 80, 200, 600]})
    s = cell_stats(t, 600.0)
    assert (s.successes, s.localised, s.false_convergences) == (3, 2, 1)
    unknown = cell_stats(t.assign(localised=float("nan")), 600.0)
    assert unknown.localised is None and unknown.false_convergences is None


def test_an_alternative_sharing_no_variant_is_read_as_nothing_to_compare(tmp_path: Path) -> None:
    main = write_study(tmp_path / "main", MAIN)
    foreign = {(f"{s}-1", m): v for (variant, m), v in ALT.items()
               for s in ("q", "r", "x", "y") if variant == "a-1"}
    alt = write_study(tmp_path / "alt", foreign)
    res = compare(study(main), study(alt, "foreign"))
    assert reading(study(main), res).endswith("nothing to compare.")
