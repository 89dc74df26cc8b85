"""Success-rate table: counts, the paper's Overall definition, and a LaTeX table that parses
(and compiles, when pdflatex is installed)."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pandas as pd
import pytest
from statsmodels.stats.proportion import proportion_confint

from sourcetrack.report import tables

VARIANTS = ["a-1", "a-2", "b-1", "b-2", "c-1", "c-2"]
# The paper's Table II trial counts implied by its rates under the sampling rule (method.md §9).
PAPER_COUNTS = {
    "proposed": [(4, 4), (4, 4), (4, 4), (3, 4), (4, 4), (4, 4)],
    "cimb": [(4, 4), (3, 4), (4, 4), (3, 4), (4, 4), (4, 4)],
    "bessel": [(3, 5), (4, 4), (4, 4), (3, 6), (4, 4), (0, 10)],
}


def paper_like_trials() -> pd.DataFrame:
    rows = []
    for m, cells in PAPER_COUNTS.items():
        for v, (s, n) in zip(VARIANTS, cells, strict=True):
            rows += [(m, v, i < s) for i in range(n)]
    return pd.DataFrame(rows, columns=["method", "variant", "success"])


def make_table() -> tables.SuccessTable:
    return tables.success_table(paper_like_trials(), list(PAPER_COUNTS), VARIANTS)


def test_overall_is_mean_of_variant_rates_like_the_paper() -> None:
    t = make_table()
    for label, m in (("Proposed", "proposed"), ("CIMB", "cimb"), ("Bessel", "bessel")):
        assert round(t.overall_pct(m), 1) == tables.PAPER_SUCCESS_PCT[label]["Overall"]
        for v in VARIANTS:
            assert t.rate_pct(m, v) == tables.PAPER_SUCCESS_PCT[label][v]
    assert t.pooled("bessel") == (18, 33)
    # [Wilson 95 % interval]: statsmodels' proportion_confint(method="wilson") gives
    # 18/33 -> [38, 70], 3/5 -> [23, 88], 0/10 -> [0, 28] (in whole percent)
    assert tables.pooled_text(t, "bessel") == "54.5% (18/33) [38–70]"
    assert tables.cell_text(t, "bessel", "a-1") == "60.0% (3/5) [23–88]"
    assert tables.cell_text(t, "bessel", "c-2") == "0.0% (0/10) [0–28]"


def test_success_frame_counts() -> None:
    f = tables.success_frame(make_table()).set_index(["method_id", "variant"])
    assert f.loc[("bessel", "b-2"), ["successes", "trials"]].tolist() == [3, 6]
    assert f.loc[("bessel", "Overall"), ["successes", "trials"]].tolist() == [18, 33]
    assert f.loc[("bessel", "Overall"), "rate_pct"] == pytest.approx(410 / 6)
    assert f.loc[("bessel", "Overall"), "pooled_rate_pct"] == pytest.approx(100 * 18 / 33)
    assert f.loc[("proposed", "a-1"), "method"] == "Proposed"
    assert f.loc[("cimb", "a-1"), "scenario"] == "a"
    lo, hi = proportion_confint(18, 33, method="wilson")
    assert f.loc[("bessel", "Overall"), ["wilson_low_pct", "wilson_high_pct"]].tolist() == \
        pytest.approx([100 * lo, 100 * hi], rel=1e-12)


def test_missing_cell_is_na_not_zero() -> None:
    trials = paper_like_trials()
    trials = trials[~((trials["method"] == "cimb") & (trials["variant"] == "c-1"))]
    t = tables.success_table(trials, list(PAPER_COUNTS), VARIANTS)
    assert tables.cell_text(t, "cimb", "c-1") == "n/a (0 trials)"
    assert t.overall_pct("cimb") == pytest.approx((100 + 75 + 100 + 75 + 100) / 5)


def test_scenario_grouping() -> None:
    t = make_table()
    assert t.scenarios == [("a", ["a-1", "a-2"]), ("b", ["b-1", "b-2"]), ("c", ["c-1", "c-2"])]
    assert tables.scenario_of("harbour_12") == "harbour"
    assert tables.scenario_of("solo") == "solo"


def _strip_comments(tex: str) -> str:
    return "\n".join(re.sub(r"(?<!\\)%.*", "", line) for line in tex.splitlines())


def check_tabular(tex: str) -> int:
    """Balanced \\begin/\\end; every tabular row fills exactly the declared columns."""
    body = _strip_comments(tex)
    stack: list[str] = []
    for kind, env in re.findall(r"\\(begin|end)\{([^}]*)\}", body):
        if kind == "begin":
            stack.append(env)
        else:
            assert stack and stack.pop() == env, f"unbalanced \\end{{{env}}}"
    assert not stack, f"unclosed environments {stack}"
    m = re.search(r"\\begin\{tabular\}\{([^}]*)\}(.*?)\\end\{tabular\}", body, re.S)
    assert m, "no tabular"
    ncols = len(re.findall(r"[lcr]", m.group(1)))
    rows = [r for r in re.split(r"\\\\", m.group(2))]
    checked = 0
    for row in rows:
        row = re.sub(r"\\(toprule|midrule|bottomrule)", "", row)
        row = re.sub(r"\\cmidrule(\([^)]*\))?\{[^}]*\}", "", row)
        if not row.strip():
            continue
        cells = re.split(r"(?<!\\)&", row)
        width = 0
        for c in cells:
            mc = re.search(r"\\multicolumn\{(\d+)\}", c)
            width += int(mc.group(1)) if mc else 1
        assert width == ncols, f"row has {width} columns, tabular has {ncols}: {row!r}"
        checked += 1
    return checked


def test_latex_table_parses_as_tabular() -> None:
    tex = tables.success_latex(make_table())
    assert "\\toprule" in tex and "\\midrule" in tex and "\\bottomrule" in tex
    assert "\\multicolumn{2}{c}{Scenario a}" in tex and "\\cmidrule(lr){6-7}" in tex
    assert "60.0\\% (3/5)" in tex
    assert check_tabular(tex) == 2 + 3  # two header rows, three methods


def test_latex_checker_catches_a_bad_row() -> None:
    tex = tables.success_latex(make_table()).replace(" & 100.0\\% (4/4)", "", 1)
    with pytest.raises(AssertionError, match="columns"):
        check_tabular(tex)


def test_latex_escapes_method_names() -> None:
    trials = pd.DataFrame({"method": ["my_method"] * 2, "variant": ["a-1"] * 2,
                           "success": [True, False]})
    tex = tables.success_latex(tables.success_table(trials, ["my_method"], ["a-1"]))
    assert "my\\_method" in tex
    check_tabular(tex)


@pytest.mark.skipif(shutil.which("pdflatex") is None, reason="pdflatex not installed")
def test_latex_table_compiles(tmp_path: Path) -> None:
    doc = ("\\documentclass{article}\\usepackage{booktabs}\\usepackage{multirow}"
           "\\begin{document}\n" + tables.success_latex(make_table()) + "\n\\end{document}\n")
    (tmp_path / "t.tex").write_text(doc)
    res = subprocess.run(["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "t.tex"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout[-2000:]


def test_markdown_table_shape() -> None:
    md = tables.success_markdown(make_table())
    lines = [ln for ln in md.splitlines() if ln.startswith("|")]
    assert len(lines) == 2 + 3
    assert all(ln.count("|") == len(VARIANTS) + 4 for ln in lines)
    assert "| Bessel | 60.0% (3/5) [23–88] |" in md
