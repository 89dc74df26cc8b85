"""``plume.solver: openfoam``: the case written from a scenario, the run, the read-back, the cache,
the failure paths, and the cross-check of fv against OpenFOAM and both against the closed form.

The tests that run OpenFOAM skip when it is not installed (``.ci/run`` installs it where it can);
they use small cases (a 200 m × 100 m workspace, frames every 10 s): about a minute in all.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import tarfile
import time
from pathlib import Path

import numpy as np
import pytest

from sourcetrack.config import load_scenario, parse_scenario, with_overrides
from sourcetrack.errors import InputError, WorkError
from sourcetrack.sim import backends, openfoam
from sourcetrack.sim.oracles import transient_point_source
from sourcetrack.sim.store import compute_plume, ensure_plume_status, load_plume
from tests.conftest import REPO, SCENARIOS, SHARED

needs_openfoam = pytest.mark.skipif(
    not openfoam.installed(), reason="OpenFOAM is not installed (apt-get install openfoam)")

OPENFOAM_A = str(SCENARIOS / "openfoam" / "a.yaml")
SMALL = {"size": [200.0, 100.0], "cell": 5.0}
SOURCE = (-57.5, -27.5)  # a 5 m tracker-cell centre; 2.5 m cell corner (four source cells)
FLOW = (1.2247, 1.2247)


def _scenario(**plume) -> object:
    """Scenario a's settings on a small workspace, with its plume from OpenFOAM."""
    data = load_scenario(SCENARIOS / "a.yaml").resolved()
    data["name"] = "small"
    data["workspace"] = dict(SMALL)
    data["source"]["position"] = list(SOURCE)
    data["starts"] = [[40.0, 20.0]]
    data["plume"] = {"solver": "openfoam", "duration": 600.0, "output_interval": 10.0,
                     "resolution": 2.5, **plume}
    return parse_scenario(data)


def rel_l2(a: np.ndarray, ref: np.ndarray, mask: np.ndarray) -> float:
    return float(np.sqrt(np.sum((a[mask] - ref[mask]) ** 2) / np.sum(ref[mask] ** 2)))


def iou(a: np.ndarray, b: np.ndarray, thr: float = 0.1) -> float:
    ma, mb = a >= thr, b >= thr
    return float(np.count_nonzero(ma & mb) / np.count_nonzero(ma | mb))


def _mask(x, y, cell_m: float) -> np.ndarray:
    """Cells more than two cells from the source and from the faces the flow enters (south,
    west): there the solvers' closed boundary and the closed form's open plane differ."""
    xx, yy = np.meshgrid(x, y)
    mask = np.hypot(xx - SOURCE[0], yy - SOURCE[1]) > 2 * cell_m
    mask[:2, :] = False
    mask[:, :2] = False
    return mask


# ---------------------------------------------------------------- without OpenFOAM


def test_openfoam_is_a_registered_cached_backend():
    assert "openfoam" in backends.plume_backends()
    sc = _scenario()
    assert not backends.backend_for(sc).stochastic
    plume = sc.resolved()["plume"]
    assert plume["convection_scheme"] == "vanLeer" and plume["depth"] == 1.0


def test_the_case_is_the_scenario():
    """Mesh over the workspace, one cell thick, fixed uniform U, DT = D, frames every interval,
    the release split over the four cells around the source (cloud-in-cell, as fv)."""
    sc = _scenario(depth=2.0, eddy_diffusivity=0.3)
    p = sc.plume
    plan = openfoam.plan_of(sc, p)
    files = openfoam.case_files(sc, p, plan)
    assert "(80 40 1)" in files["system/blockMeshDict"]
    assert "(-100.0 -50.0 0.0)" in files["system/blockMeshDict"]
    assert "(100.0 50.0 2.0)" in files["system/blockMeshDict"]
    assert "frontAndBack { type empty;" in files["system/blockMeshDict"]
    assert "uniform (1.2247 1.2247 0.0)" in files["0/U"]
    assert f"DT DT [0 2 -1 0 0 0 0] {0.3 + 4.9e-10!r};" in files["constant/transportProperties"]
    assert "Gauss vanLeer" in files["system/fvSchemes"]
    # Courant number (|u| + |v|) Δt / Δx ≤ 0.5 with a whole number of steps per frame
    assert plan.delta_t_s * plan.steps_per_frame == pytest.approx(10.0)
    assert (FLOW[0] + FLOW[1]) * plan.delta_t_s / 2.5 <= 0.5
    assert f"objects (T); writeOption anyWrite; writeControl timeStep; writeInterval " \
           f"{plan.steps_per_frame};" in files["system/controlDict"]
    assert "endTime 600.0;" in files["system/controlDict"]
    rates = [float(line.split("T (")[1].split()[0])
             for line in files["system/fvOptions"].splitlines() if "injectionRateSuSp" in line]
    assert rates == pytest.approx([25.0] * 4)
    # at 5 m the source is a cell centre: all of it in that cell (the paper's convention)
    sc5 = _scenario(resolution=5.0)
    fv_options = openfoam.case_files(sc5, sc5.plume, openfoam.plan_of(sc5, sc5.plume))
    assert fv_options["system/fvOptions"].count("injectionRateSuSp") == 1
    assert "((-57.5 -27.5 0.5))" in fv_options["system/fvOptions"]


def test_settings_are_validated_at_the_boundary():
    for bad, field in (({"resolution": 3.0}, "plume.resolution"),
                       ({"resolution": 10.0}, "plume.resolution"),  # coarser than the cell
                       ({"convection_scheme": "linear"}, "plume.convection_scheme"),
                       ({"max_courant": 2.0}, "plume.max_courant"),
                       ({"refinement": 0}, "plume.refinement"),
                       ({"scheme": "strang"}, "plume.scheme")):  # an fv setting
        with pytest.raises(InputError) as err:
            _scenario(**bad)
        assert err.value.field == field, bad


def test_an_absurd_case_is_refused_with_its_estimate(monkeypatch):
    monkeypatch.delenv("SOURCETRACK_NO_LIMITS", raising=False)
    with pytest.raises(InputError, match=r"OpenFOAM cells \(limit 2,000,000") as err:
        _scenario(resolution=0.05)
    assert err.value.field == "plume.resolution"
    with pytest.raises(InputError, match=r"steps \(about .* s on one core; limit") as err:
        _scenario(resolution=0.5, duration=20000.0, output_interval=100.0)
    assert err.value.field == "plume.resolution"


def test_ascii_fields_are_read_as_written(tmp_path):
    header = "FoamFile { version 2.0; format ascii; class volScalarField; object T; }\n"
    (tmp_path / "u").write_text(header + "dimensions [1 -3 0 0 0 0 0];\n"
                                "internalField   uniform 0;\n")
    (tmp_path / "n").write_text(header + "internalField   nonuniform List<scalar> \n3\n(\n1.5\n"
                                "-2e-50\n3\n)\n;\nboundaryField { sides { type inletOutlet; "
                                "inletValue uniform 0; value nonuniform List<scalar> 2(4 5); } }\n")
    assert openfoam.read_internal_field(tmp_path / "u", 4).tolist() == [0.0] * 4
    assert openfoam.read_internal_field(tmp_path / "n", 3).tolist() == [1.5, -2e-50, 3.0]
    with pytest.raises(WorkError, match="3 values, the mesh 4 cells"):
        openfoam.read_internal_field(tmp_path / "n", 4)


def _no_openfoam(monkeypatch, tmp_path) -> None:
    empty = tmp_path / "no-openfoam-here"
    empty.mkdir()
    monkeypatch.setenv(openfoam.BIN_ENV, str(empty))


def test_without_openfoam_one_line_says_how_to_install_it_and_nothing_is_written(
        monkeypatch, tmp_path):
    _no_openfoam(monkeypatch, tmp_path)
    out = tmp_path / "plumes"
    with pytest.raises(InputError, match="apt-get install openfoam") as err:
        ensure_plume_status(_scenario(), out)
    assert err.value.field == "plume.solver"
    assert not out.exists() or not any(out.iterdir())


def test_cli_without_openfoam_exits_2_with_one_line(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "plumes"
    proc = subprocess.run(
        [sys.executable, "-m", "sourcetrack.cli", "simulate", OPENFOAM_A,
         "--out", str(out)], capture_output=True, text=True, timeout=120, cwd=REPO,
        env={**os.environ, openfoam.BIN_ENV: str(empty)})
    assert proc.returncode == 2, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and "apt-get install openfoam" in errors[0], proc.stderr
    assert "plume.solver" in errors[0] and "Traceback" not in proc.stderr
    assert not out.exists() or not any(out.iterdir())


def _fake_openfoam(tmp_path: Path, solver_script: str) -> dict[str, str]:
    """An installation whose blockMesh succeeds and whose scalarTransportFoam is a script."""
    bin_dir, project = tmp_path / "fakebin", tmp_path / "fakeproject"
    (project / "etc").mkdir(parents=True)
    (project / "etc" / "controlDict").write_text("")
    bin_dir.mkdir()
    for name, body in (("blockMesh", "echo meshed"), ("scalarTransportFoam", solver_script)):
        exe = bin_dir / name
        exe.write_text(f"#!/bin/sh\n{body}\n")
        exe.chmod(0o755)
    return {openfoam.BIN_ENV: str(bin_dir), "WM_PROJECT_DIR": str(project)}


def test_a_failed_run_is_one_line_naming_its_kept_log_and_no_plume(monkeypatch, tmp_path):
    for k, v in _fake_openfoam(tmp_path, "echo '--> FOAM FATAL ERROR :'; "
                               "echo '    cannot find patch sides'; exit 1").items():
        monkeypatch.setenv(k, v)
    out = tmp_path / "plumes"
    with pytest.raises(WorkError, match="scalarTransportFoam failed .exit 1.: cannot find patch "
                                        "sides; see .*small.openfoam-failed/log.scalar") as err:
        ensure_plume_status(_scenario(), out)
    assert "\n" not in str(err.value)
    assert sorted(p.name for p in out.iterdir()) == ["small.openfoam-failed"]
    assert "FOAM FATAL" in (out / "small.openfoam-failed" / "log.scalarTransportFoam").read_text()


def test_cli_failed_run_exits_1(tmp_path):
    env = {**os.environ, **_fake_openfoam(tmp_path, "exit 3")}
    proc = subprocess.run(
        [sys.executable, "-m", "sourcetrack.cli", "simulate", OPENFOAM_A,
         "--out", str(tmp_path / "p")], capture_output=True, text=True, timeout=120, cwd=REPO,
        env=env)
    assert proc.returncode == 1, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and "scalarTransportFoam failed (exit 3)" in errors[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "p" / "a_openfoam.h5").exists()


def test_a_run_missing_frames_is_a_failure_not_a_plume(monkeypatch, tmp_path):
    for k, v in _fake_openfoam(tmp_path, "exit 0").items():
        monkeypatch.setenv(k, v)
    with pytest.raises(WorkError, match=r"wrote no frame at t = 10 s \(60 missing\)"):
        compute_plume(_scenario())


# ---------------------------------------------------------------- with OpenFOAM


@needs_openfoam
def test_mass_enters_at_the_source_rate_and_the_layout_is_the_stores(tmp_path):
    """Before the plume reaches the boundary, Σ c·V = rate·t exactly (the semi-implicit source
    injects source.rate kg/s into the one-cell layer of plume.depth m): the 100 kg/s convention
    of docs/calibration.md, whatever the depth."""
    sc = _scenario(duration=30.0, output_interval=5.0, depth=2.0)
    path, cached = ensure_plume_status(sc, tmp_path)
    assert not cached
    field = load_plume(path)
    assert field.concentration.shape == (7, 40, 80)
    np.testing.assert_allclose(field.t, np.arange(0.0, 31.0, 5.0))
    np.testing.assert_allclose(field.x[[0, -1]], [-98.75, 98.75])
    np.testing.assert_allclose(field.y[[0, -1]], [-48.75, 48.75])
    assert field.attrs["solver"] == "openfoam"
    mass = field.concentration.astype(np.float64).sum(axis=(1, 2)) * 2.5 * 2.5 * 2.0
    np.testing.assert_allclose(mass, 100.0 * field.t, rtol=1e-5, atol=1e-6)
    assert field.concentration[0].max() == 0.0
    case = tmp_path / "small.openfoam"
    assert (case / "log.scalarTransportFoam").read_text().rstrip().endswith("End")
    assert (case / "log.blockMesh").is_file() and (case / "system" / "fvOptions").is_file()
    assert json.loads((case / "sourcetrack.json").read_text())["openfoam_revision"] == 1
    # the frames read back are deleted but the last (and the initial field)
    assert sorted(d.name for d in case.iterdir() if d.name[0].isdigit()) == ["0", "30"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


@needs_openfoam
def test_the_cache_reuses_the_file_and_a_changed_scenario_reruns_the_case(tmp_path):
    sc = _scenario(duration=20.0, output_interval=10.0)
    path, cached = ensure_plume_status(sc, tmp_path)
    assert not cached
    log = tmp_path / "small.openfoam" / "log.scalarTransportFoam"
    first = (path.stat().st_mtime_ns, log.stat().st_mtime_ns)
    mass = load_plume(path).concentration[-1].sum(dtype=np.float64)
    path2, cached = ensure_plume_status(sc, tmp_path)
    assert cached and path2 == path
    assert (path.stat().st_mtime_ns, log.stat().st_mtime_ns) == first  # not rerun
    changed = with_overrides(sc, {"source.rate": 50.0}, path="test")
    with pytest.warns(UserWarning, match="holds the plume of other settings"):
        _, cached = ensure_plume_status(changed, tmp_path)
    assert not cached
    assert log.stat().st_mtime_ns != first[1]
    case_cfg = json.loads((tmp_path / "small.openfoam" / "sourcetrack.json").read_text())
    assert case_cfg["source"]["rate"] == 50.0
    assert "(12.5 0)" in (tmp_path / "small.openfoam" / "system" / "fvOptions").read_text()
    assert load_plume(path).concentration[-1].sum(dtype=np.float64) == pytest.approx(
        0.5 * mass, rel=1e-5)  # the field is linear in the rate


@needs_openfoam
def test_fv_and_openfoam_agree_and_both_match_the_closed_form(tmp_path):
    """Same scenario and resolution (2.5 m, D = 0.5 m²/s, scenario a's flow, a 200 × 100 m
    workspace), t = 60 and 600 s: relative L2 and IoU of the cells ≥ 0.1, each solver against
    the closed form (Hantush) and against each other. Measured (L2 fv/OF, fv/closed, OF/closed):
    60 s 0.222, 0.045, 0.234; 600 s 0.207, 0.044, 0.223; IoU fv/closed 0.98, OF/closed 0.85,
    fv/OF 0.87. OpenFOAM on the 2.5 m mesh is the more diffusive (docs/openfoam.md). D doubled
    in either solver fails these bounds (OF: L2 fv/OF 0.43, IoU 0.69; fv: L2 fv/closed 0.29);
    the release rate is checked exactly by the mass test."""
    of_sc = _scenario()
    fv_sc = with_overrides(of_sc, {"plume.solver": "fv"}, path="test")
    of, fv = compute_plume(of_sc), compute_plume(fv_sc)
    xx, yy = np.meshgrid(of.x, of.y)
    mask = _mask(of.x, of.y, 2.5)
    kw = dict(source_xy=SOURCE, rate_kg_s=100.0, depth_m=1.0, diffusivity_m2_s=0.5 + 4.9e-10,
              velocity_m_s=FLOW)
    for t_s, bounds in ((60.0, (0.27, 0.06, 0.28)), (600.0, (0.25, 0.06, 0.27))):
        ref = transient_point_source(xx, yy, t_s, **kw)
        a, b = fv.frame(t_s), of.frame(t_s)
        l2_fv_of, l2_fv, l2_of = rel_l2(a, b, mask), rel_l2(a, ref, mask), rel_l2(b, ref, mask)
        measured = (l2_fv_of, l2_fv, l2_of)
        assert all(v < bound for v, bound in zip(measured, bounds, strict=True)), (t_s, measured)
        assert iou(a, ref) > 0.95 and iou(b, ref) > 0.8 and iou(a, b) > 0.82, t_s


def _simulate_until_openfoam_runs(out: Path, *args: str) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-m", "sourcetrack.cli", "simulate", OPENFOAM_A, "--out", str(out),
         *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
        start_new_session=True)
    deadline = time.monotonic() + 120
    running = False
    while not running and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
        logs = list(out.glob(".a_openfoam.openfoam.*/log.scalarTransportFoam")) if out.exists() \
            else []
        running = bool(logs) and "Time = " in logs[0].read_text(errors="replace")
    assert running, proc.communicate()
    return proc


def _wait_group_gone(pgid: int, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.2)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(pgid, signal.SIGKILL)  # not left behind by a failing test
    raise AssertionError("scalarTransportFoam still runs")


@needs_openfoam
def test_ctrl_c_stops_openfoam_and_leaves_nothing(tmp_path):
    """As from a terminal: SIGINT to the process group while scalarTransportFoam runs."""
    out = tmp_path / "plumes"
    proc = _simulate_until_openfoam_runs(out)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert not any(out.iterdir()), list(out.iterdir())  # no plume, no case, no temporary
    _wait_group_gone(proc.pid)


@needs_openfoam
def test_openfoam_does_not_outlive_a_killed_sourcetrack(tmp_path):
    """A run far longer than the wait (an hour of plume), so only a stop can end it in time."""
    out = tmp_path / "plumes"
    proc = _simulate_until_openfoam_runs(out, "--set", "plume.duration=3600",
                                         "--set", "plume.output_interval=60")
    os.kill(proc.pid, signal.SIGKILL)  # sourcetrack only: no handler runs
    proc.communicate(timeout=60)
    _wait_group_gone(proc.pid, timeout_s=10.0)
    assert not (out / "a_openfoam.h5").exists() and not (out / "a_openfoam.openfoam").exists()


def _paper_frame(archive: Path, index: int) -> bytes:
    """The CSV of one frame (``output_<index>``) of a paper archive."""
    want = f"dispersion/output_{index}.csv"
    with tarfile.open(archive, "r|xz") as tf:
        for member in tf:
            if member.name == want:
                data = tf.extractfile(member)
                assert data is not None
                text = data.read()
                break
        else:
            raise AssertionError(f"{want} not in {archive}")
    return text


@pytest.fixture(scope="module")
def paper_a_300(tmp_path_factory) -> np.ndarray:
    """The paper's scenario a at output_299 (300 s of release, docs/calibration.md), 5 m cells."""
    from sourcetrack.sim.frames import import_frames

    if not (SHARED / "reference" / "paper-openfoam").is_dir():
        pytest.skip("../shared is not present")
    frame_dir = tmp_path_factory.mktemp("paper")
    archive = SHARED / "reference" / "paper-openfoam" / "a.tar.xz"
    (frame_dir / "output_0.csv").write_bytes(_paper_frame(archive, 299))
    return import_frames(frame_dir).concentration[0]


@needs_openfoam
@pytest.mark.parametrize(("extra", "bound"), [
    # the shipped scenario a: D = 0.5 m²/s (calibrated for fv at 2.5 m); measured IoU 0.814
    ({}, 0.75),
    # the paper's stated physics: molecular diffusivity alone; measured IoU 0.989
    ({"plume.eddy_diffusivity": 1e-12}, 0.95),
])
def test_openfoam_at_5m_matches_the_papers_own_frames(paper_a_300, extra, bound):
    """Scenario a on the paper's 5 m mesh through sourcetrack vs the paper's own OpenFOAM
    frame at t = 300 s: IoU of the cells ≥ 0.1 (docs/openfoam.md has the measured values)."""
    sc = load_scenario(SCENARIOS / "openfoam" / "a.yaml")
    sc = with_overrides(sc, {"plume.resolution": 5.0, "plume.duration": 300.0,
                             "plume.output_interval": 10.0, **extra}, path="test")
    ours = compute_plume(sc).frame(300.0)
    assert ours.shape == paper_a_300.shape == (50, 100)
    assert iou(ours, paper_a_300) >= bound


# ---------------------------------------------------------------- a site: land and currents

#: A 20 m × 20 m block in the plume's path, 18 m downstream of the source (scenario a's
#: diagonal current, SOURCE at (-57.5, -27.5)): the plume runs into it and round it.
LAND_BLOCK = [[[-40.0, -15.0], [-20.0, -15.0], [-20.0, 5.0], [-40.0, 5.0], [-40.0, -15.0]]]


def _land_scenario(land: bool = True, **plume) -> object:
    """The small scenario with the block and the current deflected round it (potential flow),
    40 s of plume: the plume reaches the block but not the workspace's edges."""
    data = _scenario(duration=40.0, output_interval=10.0, **plume).resolved()
    data["flow"] = {"velocity": list(FLOW)}
    if land:
        data["workspace"]["land"] = LAND_BLOCK
        data["flow"]["around_land"] = "potential"
    return parse_scenario(data)


def test_a_site_case_has_a_land_wall_and_its_own_key():
    open_sc, land_sc = _land_scenario(land=False), _land_scenario()
    plan = openfoam.plan_of(land_sc, land_sc.plume)
    files = openfoam.case_files(land_sc, land_sc.plume, plan)
    assert "land { type wall; faces (); }" in files["system/blockMeshDict"]
    open_files = openfoam.case_files(open_sc, open_sc.plume, plan)
    assert "land" not in open_files["system/blockMeshDict"]  # open water: the case as before
    backend = backends.backend_for(land_sc)
    assert backend.key_config(land_sc)["openfoam_site_revision"] == 1
    assert "openfoam_site_revision" not in backend.key_config(open_sc)
    assert backend.key_config(land_sc)["workspace"]["land"] == LAND_BLOCK


def test_a_current_that_varies_in_time_is_refused(tmp_path):
    """scalarTransportFoam reads U and phi once (docs/openfoam.md): a tide, or a current file
    with a time axis, is refused when the scenario is read; a steady file is accepted."""
    from tests.site.files import write_currents

    tidal = {"tidal": {"major_m_s": 0.5, "minor_m_s": 0.05, "orientation_deg": 180.0}}
    data = _scenario().resolved()
    data["flow"] = tidal
    with pytest.raises(InputError, match="varies in time .a tidal current.: the openfoam "
                                         "backend needs a steady current") as err:
        parse_scenario(data)
    assert err.value.field == "flow"
    x, y = np.arange(-110.0, 111.0, 10.0), np.arange(-60.0, 61.0, 10.0)
    ones = np.ones((2, y.size, x.size))
    write_currents(tmp_path / "tide.nc", ones, 0.5 * ones, x=x, y=y, time=[0.0, 3600.0])
    write_currents(tmp_path / "still.nc", ones[0], 0.5 * ones[0], x=x, y=y)
    data["flow"] = {"file": str(tmp_path / "tide.nc")}
    with pytest.raises(InputError, match="a current file with a time axis") as err:
        parse_scenario(data)
    assert err.value.field == "flow"
    data["flow"] = {"file": str(tmp_path / "still.nc")}
    assert parse_scenario(data).flow.kind == "file"


def test_cli_refuses_a_tide_with_exit_2_and_writes_nothing(tmp_path):
    out = tmp_path / "plumes"
    proc = subprocess.run(
        [sys.executable, "-m", "sourcetrack.cli", "simulate", str(SCENARIOS / "site" /
                                                                   "harbour.yaml"),
         "--set", "plume.solver=openfoam", "--out", str(out)],
        capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 2, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and "flow: varies in time" in errors[0], proc.stderr
    assert "harbour.yaml" in errors[0] and "Traceback" not in proc.stderr
    assert not out.exists() or not any(out.iterdir())


@needs_openfoam
def test_land_is_a_wall_the_mass_is_kept_and_fv_agrees(tmp_path):
    """The block cut out of the mesh (a ``land`` wall), phi from the site's potential flow.
    On OpenFOAM's 1.25 m mesh (refinement 2: fv's own internal cells) at t = 20 and 40 s:

    - no tracer in a land cell, while the water cells next to the block hold > 0.1 kg/m³;
    - the mass: Σ c·V = rate·t (nothing has reached the open edges, so the outflow is 0, and
      nothing crosses the wall; measured to 1e-7);
    - against fv on the same scenario (water cells > 2 cells from the source): relative L2
      measured 0.073 and 0.076, IoU of the cells ≥ 0.1 0.84 and 0.88. Land ignored in either
      solver fails these bounds: fv in open water against this OpenFOAM field L2 0.33, 0.69
      and IoU 0.46, 0.50 (checked below); OpenFOAM in open water against fv with the block
      L2 0.29, 0.53, IoU 0.53, 0.54 (measured; not rerun here)."""
    from sourcetrack.grid import Grid
    from sourcetrack.site import load_site

    sc = _land_scenario(refinement=2)
    path, cached = ensure_plume_status(sc, tmp_path)
    assert not cached
    of = load_plume(path)
    fv = compute_plume(with_overrides(sc, {"plume.solver": "fv"}, path="test"))
    fv_open = compute_plume(with_overrides(_land_scenario(land=False), {"plume.solver": "fv"},
                                           path="test"))
    grid = Grid.for_workspace(SMALL["size"], 2.5)
    land = load_site(sc).land.mask(grid)
    assert land.sum() == 64
    case = tmp_path / "small.openfoam"
    mesh = openfoam.read_mesh(case / "constant" / "polyMesh")
    assert mesh.n_cells == 160 * 80 - 4 * 64  # the block's cells are cut out of the mesh
    assert mesh.patches["land"][1] == 4 * 16  # its four 20 m sides of 1.25 m faces
    assert of.concentration[:, land].max() == 0.0
    next_to_land = ~land & (np.roll(land, 1, 0) | np.roll(land, -1, 0) | np.roll(land, 1, 1)
                            | np.roll(land, -1, 1))
    assert of.frame(40.0)[next_to_land].max() > 0.1
    mass = of.concentration.astype(np.float64).sum(axis=(1, 2)) * 2.5 * 2.5
    np.testing.assert_allclose(mass, 100.0 * of.t, rtol=1e-5, atol=1e-6)
    xx, yy = np.meshgrid(grid.x, grid.y)
    mask = (np.hypot(xx - SOURCE[0], yy - SOURCE[1]) > 2 * 2.5) & ~land
    for t_s in (20.0, 40.0):
        a, b = fv.frame(t_s), of.frame(t_s)
        assert rel_l2(b, a, mask) < 0.12 and iou(a, b) > 0.78, t_s
        c = fv_open.frame(t_s)
        assert not (rel_l2(b, c, mask) < 0.12 and iou(c, b) > 0.78), t_s  # the control
    boundary = (case / "constant" / "polyMesh" / "boundary").read_text()
    assert "land" in boundary and "wall" in boundary
    # the flux written: the potential flow's, mapped onto the cut mesh face by face with the
    # right signs, so every cell's net outflow is 0 (a face mapped wrong breaks this at O(1))
    phi_text = (case / "0" / "phi").read_text()
    phi = openfoam.read_internal_field(case / "0" / "phi", mesh.n_internal)
    start, count = mesh.patches["sides"]
    sides_text = phi_text[phi_text.index("sides {"):]
    sides = np.fromstring(sides_text[sides_text.index("(") + 1:sides_text.index(")")], sep=" ")
    assert sides.size == count and np.abs(sides).max() > 0
    net = np.bincount(mesh.owner[:mesh.n_internal], phi, mesh.n_cells) - np.bincount(
        mesh.neighbour, phi, mesh.n_cells) + np.bincount(mesh.owner[start:start + count], sides,
                                                         mesh.n_cells)
    assert np.abs(net).max() < 1e-9 * np.abs(phi).max()
    assert (case / "log.subsetMesh").read_text().rstrip().endswith("End")
