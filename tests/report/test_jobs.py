"""``report --jobs``: the figures and strips rendered in worker processes give every file of the
report byte for byte; a worker's error is the serial path's error; Ctrl-C exits 130 with
nothing written and no worker left; a bad --jobs is one line."""

from __future__ import annotations

import io
import multiprocessing
import os
import pickle
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import pytest

from sourcetrack.errors import InputError, WorkError
from sourcetrack.report import build_report, figures, workers
from sourcetrack.report.build import load_trials
from sourcetrack.report.stats import order_methods, order_variants
from tests.conftest import REPO
from tests.report.oracle import FIXTURES

FORK = workers._start_method() == "fork"


class FakeStrips:
    """A picklable strip drawer: a small figure naming the log, where it was drawn recorded in
    ``seen`` (a directory); ``fail`` maps a log stem to the exception to raise."""

    def __init__(self, seen: Path, fail: dict[str, Exception] | None = None,
                 sleep_s: float = 0.0, die_in_worker: bool = False) -> None:
        self.seen, self.fail, self.sleep_s = seen, fail or {}, sleep_s
        self.die_in = -1 if not die_in_worker else os.getpid()  # dies where it is not made

    def __call__(self, log: Path, study_dir: Path, plume_file: str | None) -> bytes:
        (self.seen / f"{log.stem}.{os.getpid()}").write_text(str(plume_file))
        if self.die_in not in (-1, os.getpid()):
            os._exit(3)  # as a worker killed (out of memory, a signal)
        time.sleep(self.sleep_s)
        if log.stem in self.fail:
            raise self.fail[log.stem]
        fig = figures.plt.figure(figsize=(2.0, 1.0))
        fig.text(0.1, 0.5, f"{log.stem} {plume_file}")
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=40, metadata={"Software": None})
        figures.plt.close(fig)
        return buf.getvalue()


def _study(root: Path, name: str) -> Path:
    """A fixture study with a log per trial (so example strips) and a plume per scenario."""
    study = root / name
    (study / "trials").mkdir(parents=True)
    raw = pd.read_csv(FIXTURES / f"{name}.csv", dtype=str, keep_default_na=False)
    raw["log"] = ""
    raw.loc[raw["trial"] == "1", "log"] = raw["method"] + ".h5"
    raw.to_csv(study / "trials.csv", index=False)
    return study


@pytest.fixture(scope="module")
def studies(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("jobs")
    return _study(root, "paired_separated"), _study(root, "paired_mixed")


def _pids(seen: Path) -> set[int]:
    return {int(p.suffix[1:]) for p in seen.iterdir()}


def test_jobs_2_writes_every_file_as_jobs_1(studies, tmp_path, monkeypatch) -> None:
    before = set(multiprocessing.active_children())  # other tests' workers
    main, alt = studies
    rendered_in = tmp_path / "rendered"
    rendered_in.mkdir()
    own = figures.figure_bytes

    def recorded(fig):  # a forked worker inherits it: where each figure was rendered
        if fig.axes:  # not the warm-up's
            (rendered_in / f"{os.urandom(8).hex()}.{os.getpid()}").touch()
        return own(fig)

    monkeypatch.setattr(figures, "figure_bytes", recorded)
    outs = {}
    for jobs in (1, 2):
        seen = tmp_path / f"seen{jobs}"
        seen.mkdir()
        draw = FakeStrips(seen, fail={"cimb": InputError("no plume here", path="cimb.h5")})
        outs[jobs] = build_report(main, tmp_path / f"out{jobs}", alternatives=[("mixed", alt)],
                                  trial_strip=draw, jobs=jobs)
        where = _pids(seen)
        assert where == {os.getpid()} if jobs == 1 else os.getpid() not in where
    names = {p.name for p in outs[1].iterdir()}
    assert names == {p.name for p in outs[2].iterdir()}
    for stem in ("error_by_variant", "runtime_by_variant", "time_to_localise",
                 "sensitivity_success"):
        assert {f"{stem}.png", f"{stem}.pdf"} <= names
    assert {"trial_strip_proposed.png", "trial_strip_bessel.png"} <= names
    assert "trial_strip_cimb.png" not in names
    for name in sorted(names):
        assert (outs[1] / name).read_bytes() == (outs[2] / name).read_bytes(), name
    md = (outs[2] / "report.md").read_text()
    assert "CIMB: no strip (cimb.h5: no plume here)." in md
    if FORK:
        rendered = [int(p.suffix[1:]) for p in rendered_in.iterdir()]
        assert rendered.count(os.getpid()) == 4 == len(rendered) - 4  # 4 here, 4 in workers
    assert set(multiprocessing.active_children()) <= before  # the pool is gone


def test_a_sweep_report_with_jobs_2_is_the_same_files(tmp_path, monkeypatch) -> None:
    from sourcetrack.report.sweep import build_sweep_report
    from tests.report.test_sweep_report import make_sweep

    sweep = make_sweep(tmp_path)
    here = []
    own = figures.figure_bytes
    monkeypatch.setattr(figures, "figure_bytes",
                        lambda fig: (here.append(bool(fig.axes)), own(fig))[1])
    one = build_sweep_report(sweep, tmp_path / "r1")
    n_one, here[:] = sum(here), []
    two = build_sweep_report(sweep, tmp_path / "r2", jobs=2)
    assert n_one == 3 and sum(here) == 0  # 3 figures, none drawn here with a pool
    names = sorted(p.name for p in one.iterdir())
    assert names == sorted(p.name for p in two.iterdir())
    assert sum(n.endswith(".pdf") for n in names) == 3
    for name in names:
        assert (one / name).read_bytes() == (two / name).read_bytes(), name


def test_a_strip_drawer_that_cannot_be_pickled_is_drawn_here(studies, tmp_path) -> None:
    main, _ = studies
    seen = tmp_path / "seen"
    seen.mkdir()
    inner = FakeStrips(seen)
    out = build_report(main, tmp_path / "out", jobs=2,
                       trial_strip=lambda log, study, plume: inner(log, study, plume))
    assert _pids(seen) == {os.getpid()}
    assert (out / "trial_strip_cimb.png").read_bytes()[:4] == b"\x89PNG"


def test_an_error_in_a_worker_propagates_and_nothing_is_written(studies, tmp_path) -> None:
    before = set(multiprocessing.active_children())  # other tests' workers
    main, _ = studies
    seen = tmp_path / "seen"
    seen.mkdir()
    draw = FakeStrips(seen, fail={"bessel": ZeroDivisionError("a bug in the drawer")})
    for jobs in (1, 2):
        with pytest.raises(ZeroDivisionError, match="a bug in the drawer"):
            build_report(main, tmp_path / f"out{jobs}", trial_strip=draw, jobs=jobs)
        assert not (tmp_path / f"out{jobs}").exists()
    assert set(multiprocessing.active_children()) <= before


def test_a_worker_that_dies_is_a_work_error(studies, tmp_path) -> None:
    before = set(multiprocessing.active_children())  # other tests' workers
    seen = tmp_path / "seen"
    seen.mkdir()
    with pytest.raises(WorkError, match="a report worker process died"):
        build_report(studies[0], tmp_path / "out", trial_strip=FakeStrips(seen, die_in_worker=True),
                     jobs=2)
    assert not (tmp_path / "out").exists()
    assert set(multiprocessing.active_children()) <= before


def test_bad_jobs_is_refused(studies, tmp_path) -> None:
    with pytest.raises(InputError, match="jobs: must be a whole number >= 1, got 0"):
        build_report(studies[0], tmp_path / "out", jobs=0)
    proc = subprocess.run([sys.executable, "-m", "sourcetrack.cli", "report", str(studies[0]),
                           "--out", str(tmp_path / "out"), "--jobs", "0"], capture_output=True,
                          text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "sourcetrack: error: --jobs: must be a whole number >= 1, got 0"]
    assert not (tmp_path / "out").exists()


def test_an_input_error_pickles_as_itself() -> None:
    exc = pickle.loads(pickle.dumps(InputError("no plume", path="a.h5", field="plume")))
    assert (type(exc), str(exc), exc.message, exc.path, exc.field) == (
        InputError, "a.h5: plume: no plume", "no plume", "a.h5", "plume")


SCRIPT = """
import sys
from pathlib import Path
from sourcetrack.report import build_report
from tests.report.test_jobs import FakeStrips

try:
    build_report(Path({study!r}), Path({out!r}), trial_strip=FakeStrips(Path({seen!r}),
                 sleep_s=1.0), jobs=2)
except KeyboardInterrupt:
    sys.exit(130)
"""


@pytest.mark.skipif(not hasattr(signal, "SIGINT") or os.name != "posix", reason="POSIX only")
def test_ctrl_c_while_workers_draw_exits_130_with_nothing_written(studies, tmp_path) -> None:
    """As from a terminal: SIGINT to the whole process group, the workers too."""
    seen, out = tmp_path / "seen", tmp_path / "out"
    seen.mkdir()
    script = SCRIPT.format(study=str(studies[0]), out=str(out), seen=str(seen))
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(script)], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + 120
    while not any(seen.iterdir()) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert any(seen.iterdir()), proc.communicate()  # a worker is drawing
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err, err
    assert not out.exists()
    deadline = time.monotonic() + 30  # and no worker outlives it
    while time.monotonic() < deadline:
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        raise AssertionError("worker processes are still running after the interrupt")


def _transforms(root: object) -> list:
    """Every matplotlib transform reachable from ``root`` through attributes and containers."""
    from matplotlib.transforms import TransformNode

    found, seen, stack = [], set(), [root]
    while stack:
        obj = stack.pop()
        if id(obj) in seen:
            continue
        seen.add(id(obj))
        if isinstance(obj, dict):
            stack.extend(obj.values())
        elif isinstance(obj, list | tuple | set):
            stack.extend(obj)
        elif type(obj).__module__.startswith("matplotlib") and hasattr(obj, "__dict__"):
            if isinstance(obj, TransformNode):
                found.append(obj)
            stack.extend(vars(obj).values())
    return found


def test_an_unpickled_figure_links_each_transform_to_its_parents_by_their_ids(studies) -> None:
    """matplotlib keys a transform's parents by id(); unpickled as pickled, the keys are the
    original figure's ids (alive here), and a new transform at such an address would cut a
    link (the stale clip box a forked worker once drew into a PDF)."""
    trials, _, _ = load_trials(studies[0] / "trials.csv")
    fig = figures.runtime_axes(trials, order_methods(trials["method"]),
                               order_variants(trials["variant"]), 600.0)
    pickled = pickle.dumps(fig)
    with figures._transform_links_by_id():
        copy = pickle.loads(pickled)
    linked = [(id(r()), k) for t in _transforms(copy) for k, r in t._parents.items()
              if r() is not None]
    assert len(linked) > 20
    assert all(real == key for real, key in linked)
    figures.plt.close(fig), figures.plt.close(copy)
