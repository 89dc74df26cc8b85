"""Scenario validation: one schema, clear one-line errors naming file and field."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from sourcetrack.config import Scenario, load_scenario, parse_overrides
from sourcetrack.errors import InputError
from tests.conftest import SCENARIOS

GOOD = {
    "name": "t",
    "workspace": {"size": [500.0, 250.0], "cell": 5.0},
    "source": {"position": [2.5, 2.5], "rate": 2.5},
    "flow": {"velocity": [1.2247, 1.2247]},
    "plume": {
        "solver": "fv",
        "eddy_diffusivity": 0.5,
        "depth": 1.0,
        "resolution": 2.5,
        "duration": 600.0,
        "output_interval": 1.0,
    },
    "starts": [[60.0, 60.0], [120.0, 120.0]],
}


def _write(tmp_path: Path, data, name="s.yaml") -> Path:
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data), encoding="utf-8")
    return p


def _with(path: str, value):
    data = yaml.safe_load(yaml.safe_dump(GOOD))
    keys = path.split(".")
    node = data
    for k in keys[:-1]:
        node = node[k]
    if value is _DELETE:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return data


_DELETE = object()


@pytest.mark.parametrize("name", ["a", "b", "c"])
def test_shipped_scenarios_load(name):
    sc = load_scenario(SCENARIOS / f"{name}.yaml")
    assert isinstance(sc, Scenario)
    assert sc.variants == [f"{name}-1", f"{name}-2"]
    assert sc.workspace.size == (500.0, 250.0)


def test_paper_table_values():
    a, b, c = (load_scenario(SCENARIOS / f"{n}.yaml") for n in "abc")
    assert a.source.position == (2.5, 2.5) and b.source.position == (102.5, -52.5)
    assert c.source.position == (-102.5, -52.5)
    assert b.flow.velocity == (-1.2247, 1.2247) and c.flow.velocity == (1.2247, 1.2247)
    assert a.starts == [(60.0, 60.0), (120.0, 120.0)]
    assert b.starts == [(0.0, 50.0), (-120.0, 120.0)]
    assert c.starts == [(0.0, 50.0), (120.0, 120.0)]


def test_defaults_fill_later_sections(tmp_path):
    sc = load_scenario(_write(tmp_path, GOOD))
    assert sc.sonde.threshold == 0.1 and sc.sonde.interval == 1.0
    assert sc.tracker.candidate_window == 11 and sc.tracker.sci_threshold == 10.0
    assert sc.guidance.acceptance_radius == 2.0
    assert sc.vehicle.arming_delay == (5.0, 10.0)


BAD = [
    ("syntax", "name: a\nworkspace: {size: [500, 250\n", "YAML error"),
    ("empty", "", "empty"),
    ("scalar", "just a string\n", "mapping"),
    ("tag", "name: !!python/object/apply:os.system ['touch PWNED']\n", "YAML error"),
    ("missing_section", _with("flow", _DELETE), "flow"),
    ("missing_field", _with("source.rate", _DELETE), "source.rate"),
    ("unknown_key", _with("plume.eddy_diffusivty", 0.5), "plume.eddy_diffusivty"),
    ("wrong_type", _with("source.rate", "lots"), "source.rate"),
    ("zero_rate", _with("source.rate", 0.0), "source.rate"),
    ("negative_diffusivity", _with("plume.eddy_diffusivity", -1.0), "plume.eddy_diffusivity"),
    ("negative_depth", _with("plume.depth", -1.0), "plume.depth"),
    ("zero_duration", _with("plume.duration", 0.0), "plume.duration"),
    ("source_outside", _with("source.position", [300.0, 0.0]), "source.position"),
    ("start_outside", _with("starts", [[0.0, 0.0], [0.0, 200.0]]), "starts.1"),
    ("coarse", _with("plume.resolution", 50.0), "plume.resolution"),
    (
        "frames_missing",
        _with("plume", {"solver": "frames", "frames": "nope.tar.xz"}),
        "plume.frames",
    ),
    ("zero_flow", _with("flow.velocity", [0.0, 0.0]), "flow.velocity"),
    ("nan", _with("source.rate", float("nan")), "source.rate"),
    ("duplicate_key", "name: a\nname: b\n", "duplicate"),
    ("huge_plume", _with("plume.output_interval", 0.001), "GB"),
]


@pytest.mark.parametrize(("case", "data", "needle"), BAD, ids=[b[0] for b in BAD])
def test_bad_input_is_one_line_error(tmp_path, case, data, needle):
    path = _write(tmp_path, data)
    with pytest.raises(InputError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert str(path) in msg
    assert needle in msg


def test_yaml_tag_never_runs(tmp_path):
    marker = tmp_path / "PWNED"
    path = _write(tmp_path, f"name: !!python/object/apply:os.system ['touch {marker}']\n")
    with pytest.raises(InputError):
        load_scenario(path)
    assert not marker.exists()


def test_missing_file():
    with pytest.raises(InputError, match="no such file"):
        load_scenario("does/not/exist.yaml")


@pytest.mark.parametrize("case", ["syntax", "tag", "wrong_type", "start_outside", "coarse"])
def test_cli_exit_code_2_no_traceback_nothing_written(tmp_path, case):
    data = dict((b[0], b[1]) for b in BAD)[case]
    good = _write(tmp_path, GOOD, "good.yaml")
    bad = _write(tmp_path, data, "bad.yaml")
    out = tmp_path / "plumes"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "sourcetrack.cli",
            "simulate",
            str(good),
            str(bad),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "bad.yaml" in lines[0]
    assert not out.exists() or not any(out.iterdir())


def _laughs(levels: int) -> str:
    head = yaml.safe_dump({k: v for k, v in GOOD.items() if k != "starts"})
    lines = ["x0: &l0 [[0.0, 1.0], [0.0, 1.0], [0.0, 1.0], [0.0, 1.0], [0.0, 1.0]]"]
    for i in range(1, levels):
        lines.append(f"x{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 9) + "]")
    return head + "\n".join(lines) + f"\nstarts: *l{levels - 1}\n"


def test_billion_laughs_is_refused_before_it_expands(tmp_path):
    # 9 levels of 9-fold aliases: 2 * 9^8 (about 8.6e7) nodes if expanded
    with pytest.raises(InputError, match="expands to more than"):
        load_scenario(_write(tmp_path, _laughs(9)))


def test_anchors_of_ordinary_size_still_work(tmp_path):
    text = yaml.safe_dump({k: v for k, v in GOOD.items() if k != "starts"})
    text += "s: &s [60.0, 60.0]\nstarts: [*s, [120.0, 120.0]]\n"
    with pytest.raises(InputError, match="s: is not a known field"):
        load_scenario(_write(tmp_path, text))  # the anchor parsed; the extra key is refused


@pytest.mark.parametrize("field", ["source.rate", "tracker.candidate_window", "sonde.interval"])
def test_booleans_are_not_numbers(tmp_path, field):
    data = _with(field, True) if field.split(".")[0] in GOOD else {
        **GOOD, field.split(".")[0]: {field.split(".")[1]: True}}
    with pytest.raises(InputError, match=f"{field}.*expected a number"):
        load_scenario(_write(tmp_path, data))


@pytest.mark.parametrize("name", ["..", ".hidden", "x" * 65, "a/b"])
def test_names_that_would_make_odd_files_are_refused(tmp_path, name):
    with pytest.raises(InputError, match="name"):
        load_scenario(_write(tmp_path, {**GOOD, "name": name}))


def test_a_cut_string_is_counted_without_its_quotes(tmp_path):
    with pytest.raises(InputError, match=r"\(5000 chars\)"):
        load_scenario(_write(tmp_path, {**GOOD, "name": "n" * 5000}))


def test_echoed_input_is_cut(tmp_path):
    with pytest.raises(InputError) as exc:
        load_scenario(_write(tmp_path, {**GOOD, "starts": "x" * 100_000}))
    assert len(str(exc.value)) < 400


@pytest.mark.parametrize(("field", "value", "needle"), [
    ("workspace.size", [40000.0, 40000.0], "tracker grid"),
    ("tracker.candidate_window", 100001, "wider than twice"),
    ("tracker.max_time", 1e9, "tracker updates per trial"),
    ("plume.resolution", 0.05, "solver cells"),
])
def test_inputs_that_would_take_the_machine_are_refused_with_the_estimate(tmp_path, field,
                                                                          value, needle):
    top, key = field.split(".")
    data = {**GOOD, top: {**GOOD.get(top, {}), key: value}}
    if field == "workspace.size":  # keep the plume solvable so the grid is what is refused
        data["plume"] = {**GOOD["plume"], "resolution": 5.0}
    with pytest.raises(InputError, match=needle) as exc:
        load_scenario(_write(tmp_path, data))
    assert field.split(".")[0] in str(exc.value)


@pytest.mark.parametrize(("field", "value", "needle"), [
    ("workspace.size", [40000.0, 40000.0], r"about 7\.7 s per tracker update on one core"),
    ("tracker.max_time", 1e9, r"about 6e\+05 s \(7 days\) per trial on one core"),
    ("tracker.candidate_window", 100001, r"about 15 s of tracker work per trial"),
])
def test_the_tracker_bounds_give_a_time_estimate(tmp_path, field, value, needle):
    """Updates x cells x candidates at 1 ns each: 64e6 x 121 per update; 1e9 x 5000 x 121;
    600 x 5000 x 5000 (the window clipped to the 100 x 50 grid)."""
    top, key = field.split(".")
    data = {**GOOD, top: {**GOOD.get(top, {}), key: value}}
    if field == "workspace.size":
        data["plume"] = {**GOOD["plume"], "resolution": 5.0}
    with pytest.raises(InputError, match=needle):
        load_scenario(_write(tmp_path, data))


def test_a_trial_whose_tracker_work_is_too_long_is_refused_naming_the_largest_factor(tmp_path):
    """1,000,000 cells (under the grid bound) x a 101 x 101 window x 600 updates: about 6,100 s."""
    data = {**GOOD, "workspace": {"size": [5000.0, 5000.0], "cell": 5.0},
            "tracker": {**GOOD.get("tracker", {}), "candidate_window": 101},
            "plume": {**GOOD["plume"], "resolution": 5.0}}
    with pytest.raises(InputError, match=r"about 6\.1e\+03 s \(1\.7 h\) of tracker work") as exc:
        load_scenario(_write(tmp_path, data))
    assert exc.value.field == "workspace.cell" and "SOURCETRACK_NO_LIMITS=1" in str(exc.value)
    data["tracker"]["candidate_window"] = 11  # 1e6 x 121 x 600: 73 s
    assert load_scenario(_write(tmp_path, data)).tracker.candidate_window == 11


@pytest.mark.parametrize(("field", "value"), [
    ("workspace.size", [40000.0, 40000.0]),
    ("tracker.max_time", 1e9),
    ("plume.resolution", 0.05),
])
def test_the_resource_bounds_can_be_lifted_on_purpose(tmp_path, monkeypatch, field, value):
    top, key = field.split(".")
    data = {**GOOD, top: {**GOOD.get(top, {}), key: value}}
    if field == "workspace.size":
        data["plume"] = {**GOOD["plume"], "resolution": 5.0}
    path = _write(tmp_path, data)
    with pytest.raises(InputError, match="SOURCETRACK_NO_LIMITS=1 lifts it"):
        load_scenario(path)
    monkeypatch.setenv("SOURCETRACK_NO_LIMITS", "1")
    assert load_scenario(path).name == GOOD["name"]  # validated, nothing allocated
# --- the search: section (issue 12) --------------------------------------------------------------


def test_search_defaults_are_the_papers_search():
    sc = Scenario.model_validate(GOOD)
    assert sc.search.explore == "none" and sc.search.reacquire_after is None
    assert not sc.search.active
    assert sc.search.params_for("cast").width > 0  # every behaviour's geometry is defaulted


BAD_SEARCH = [
    ("unknown_mode", {"explore": "zigzag"}, "search.explore", "cast, lawnmower, spiral"),
    ("null_mode", {"explore": None}, "search.explore", "string"),
    ("bool_mode", {"explore": False}, "search.explore", "string"),
    ("negative_time", {"reacquire_after": -5.0}, "search.reacquire_after", "greater than 0"),
    ("zero_time", {"reacquire_after": 0}, "search.reacquire_after", "greater than 0"),
    ("bool_time", {"reacquire_after": True}, "search.reacquire_after", "number"),
    ("word_time", {"reacquire_after": "soon"}, "search.reacquire_after", "number"),
    ("zero_width", {"cast": {"width": 0.0}}, "search.cast.width", "greater than 0"),
    ("nan_spacing", {"lawnmower": {"spacing": float("nan")}}, "search.lawnmower.spacing",
     "greater than 0"),
    ("unknown_geometry", {"spiral": {"radius": 3.0}}, "search.spiral.radius", "not a known"),
    ("unknown_section", {"zigzag": {}}, "search.zigzag", "registered behaviour"),
]


@pytest.mark.parametrize(("case", "search", "field", "needle"), BAD_SEARCH,
                         ids=[b[0] for b in BAD_SEARCH])
def test_bad_search_values_are_one_line_errors(tmp_path, case, search, field, needle):
    path = _write(tmp_path, {**GOOD, "search": search})
    with pytest.raises(InputError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg
    assert field in msg and needle in msg, msg


def test_hard_starts_are_the_papers_flows_with_the_starts_they_claim():
    """scenarios/hard: a, b and c's workspace, source, flow and plume; starts 70 m upstream on
    the axis, 100 m crosswind, a far downstream corner, and 50 m down the axis (in the plume)."""
    import math

    for name in "abc":
        base = load_scenario(SCENARIOS / f"{name}.yaml").resolved()
        hard = load_scenario(SCENARIOS / "hard" / f"{name}.yaml")
        data = hard.resolved()
        for section in ("workspace", "source", "flow", "plume", "tracker", "sonde", "search"):
            assert data[section] == base[section], (name, section)
        (sx, sy), (u, v) = hard.source.position, hard.flow.velocity
        fx, fy = u / math.hypot(u, v), v / math.hypot(u, v)

        def frame(p, sx=sx, sy=sy, fx=fx, fy=fy):  # (downstream, crosswind) of the source
            dx, dy = p[0] - sx, p[1] - sy
            return dx * fx + dy * fy, -dx * fy + dy * fx

        up, cross, corner, inside = (frame(p) for p in hard.starts)
        assert up == pytest.approx((-70.0, 0.0), abs=0.1)
        assert abs(cross[0]) < 0.1 and abs(cross[1]) == pytest.approx(100.0, abs=0.1)
        assert corner[0] > 150.0 and all(abs(c) > 100 for c in hard.starts[2])
        assert inside == pytest.approx((50.0, 0.0), abs=0.1)



def test_turbulent_hard_starts_are_the_hard_starts_on_the_puff_plume():
    """scenarios/hard/turbulent: everything of scenarios/hard (starts included) but the plume,
    which is scenarios/turbulent's; so the two measurements differ in the water alone."""
    for name in "abc":
        hard = load_scenario(SCENARIOS / "hard" / f"{name}.yaml")
        turbulent = load_scenario(SCENARIOS / "turbulent" / f"{name}.yaml").resolved()
        both = load_scenario(SCENARIOS / "hard" / "turbulent" / f"{name}.yaml")
        data, hard_data = both.resolved(), hard.resolved()
        for section in ("workspace", "source", "flow", "tracker", "sonde", "search"):
            assert data[section] == hard_data[section], (name, section)
        assert data["plume"] == turbulent["plume"], name
        assert data["plume"]["solver"] == "puff"
        assert both.starts == hard.starts
        assert both.name == f"hard_{name}_turbulent"


def test_the_exploration_study_sets_name_shipped_scenarios_on_the_water_they_claim():
    """bench/exploration_study.py: every set is three shipped files; the turbulent sets are the
    puff plume and the others the fv plume, so a table's heading names the water it measured."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "exploration_study", SCENARIOS.parent / "bench" / "exploration_study.py")
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)
    assert {"paper", "hard", "turbulent", "hard_turbulent"} <= set(study.SETS)
    for name, files in study.SETS.items():
        solvers = {load_scenario(SCENARIOS.parent / f).plume.solver for f in files}
        assert len(files) == 3 and solvers == ({"puff"} if "turbulent" in name else {"fv"}), name

@pytest.mark.parametrize(("field", "value", "needle"), [
    ("source.rate", 1e308, "not a physical release"),
    ("plume.depth", 1e-300, "not a physical release"),
    ("flow.velocity", [1e6, 0.0], "cell updates"),
    ("flow.velocity", [1e30, 0.0], "cell updates"),
    ("plume.eddy_diffusivity", 1e30, "cell updates"),
])
def test_a_plume_that_would_overflow_or_never_finish_is_refused_up_front(tmp_path, field, value,
                                                                        needle):
    with pytest.raises(InputError, match=needle) as exc:
        load_scenario(_write(tmp_path, _with(field, value)))
    assert exc.value.field == field and "\n" not in str(exc.value)


def test_a_huge_workspace_is_refused_in_a_short_line(tmp_path):
    with pytest.raises(InputError, match="tracker grid") as exc:
        load_scenario(_write(tmp_path, _with("workspace.size", [1e300, 1e300])))
    assert len(str(exc.value)) < 300 and "e+598 cells" in str(exc.value)


def test_a_number_of_a_hundred_thousand_digits_is_a_one_line_error(tmp_path):
    """Python refuses to read more than 4300 digits (ValueError, not a YAML error): in a file
    and in a --set, a one-line error naming where, cut."""
    with pytest.raises(InputError, match="a whole number of 100000 digits") as exc:
        load_scenario(_write(tmp_path, "name: t\nsource: {rate: " + "9" * 100_000 + "}\n"))
    assert "s.yaml" in str(exc.value) and len(str(exc.value)) < 300
    with pytest.raises(InputError, match="--set: cannot read the value") as exc:
        parse_overrides(["source.rate=" + "9" * 100_000])
    assert "100000 digits" in str(exc.value) and len(str(exc.value)) < 300
