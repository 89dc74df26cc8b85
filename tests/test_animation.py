"""Films of real trials: the frames a GIF holds are the frames drawn directly (first and last),
one per stride, the boat where the log says it was, a stochastic plume's own realisation; the
belief recording leaves the trial as it was; every bad input is one line and exit 2."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from PIL import Image

from sourcetrack import animation
from sourcetrack.config import load_scenario, with_overrides
from sourcetrack.errors import InputError
from sourcetrack.sim.backends import realise
from sourcetrack.sim.store import ensure_plume, load_plume
from sourcetrack.trial import run_trial
from tests.conftest import REPO, SCENARIOS

MAX_TIME_S = 40.0  # a short search: about 41 updates at the sonde's 1 s


@pytest.fixture(scope="module")
def short_a(tmp_path_factory):
    """Scenario a cut to a 40 s search, its plume (a fresh cache) and the directory."""
    sc = with_overrides(load_scenario(SCENARIOS / "a.yaml"), {"tracker.max_time": MAX_TIME_S},
                        path="a.yaml")
    plumes = tmp_path_factory.mktemp("plumes")
    return sc, plumes, load_plume(ensure_plume(sc, plumes))


def _gif_frames(path: Path) -> list[np.ndarray]:
    out = []
    with Image.open(path) as im:
        for k in range(im.n_frames):
            im.seek(k)
            out.append(np.asarray(im.convert("RGB"), dtype=np.int16))
    return out


def test_belief_recording_leaves_the_trial_and_its_log_as_they_were(short_a, tmp_path):
    sc, _, plume = short_a
    plain = run_trial(sc, 2, "proposed", 3, plume, log_path=tmp_path / "plain.h5").to_dict()
    film = run_trial(sc, 2, "proposed", 3, plume, log_path=tmp_path / "film.h5",
                     belief_every=4).to_dict()
    plain.pop("wall_s"), film.pop("wall_s")
    assert film == plain
    with h5py.File(tmp_path / "plain.h5") as a, h5py.File(tmp_path / "film.h5") as b:
        assert "belief_frames" not in a
        for name in ("timeseries/x", "timeseries/hit", "timeseries/sci_x_lo",
                     "belief_snapshots", "belief_snapshot_t"):
            np.testing.assert_array_equal(a[name][...], b[name][...])
        n = len(b["timeseries/t"])
        updates = b["belief_frame_update"][...]
        expected = list(range(0, n, 4)) + ([n - 1] if (n - 1) % 4 else [])
        assert list(updates) == expected
        # the belief after the last update is the final snapshot; the one after update 0 is
        # the first snapshot (taken at t = 0)
        np.testing.assert_array_equal(b["belief_frames"][-1], b["belief_snapshots"][-1])
        np.testing.assert_array_equal(b["belief_frames"][0], b["belief_snapshots"][0])


@pytest.mark.parametrize("stride", [3, 7])
def test_a_gif_of_a_real_trial_holds_its_frames(short_a, tmp_path, stride):
    sc, _, plume = short_a
    log = tmp_path / "log.h5"
    result = run_trial(sc, 1, "proposed", 1, plume, log_path=log, belief_every=stride)
    replay = animation.read_replay(log)
    n = result.updates
    assert replay.updates == n and n > 2 * stride
    gif = tmp_path / "film.gif"
    frames = animation.write_animation(replay, plume, gif, stride=stride)
    expected = math.ceil(n / stride) + (1 if (n - 1) % stride else 0)  # and the last update
    got = _gif_frames(gif)
    assert frames == expected == len(got)

    direct = list(animation.iter_frames(replay, plume, [0, n - 1]))
    assert got[0].shape == direct[0].shape
    for gif_frame, drawn in ((got[0], direct[0]), (got[-1], direct[1])):
        # a GIF has 256 colours per frame: the same picture up to quantisation
        assert np.abs(gif_frame - drawn).mean() < 1.5
    assert np.abs(direct[0].astype(np.int16) - direct[1]).mean() > 3.0  # they differ

    # the boat (a colour no colour map has) is drawn where the log puts it, first and last
    film = animation.FilmFigure(replay, plume)
    try:
        film.paint(0, np.ones((len(replay.grid_y), len(replay.grid_x))))
        film.rgb()
        boat = np.array([255, 0, 255])
        for frame, i in ((got[0], 0), (got[-1], n - 1)):
            px, py = film.painter.boat_pixel(i, film.fig)
            patch = frame[int(py) - 2:int(py) + 3, int(px) - 2:int(px) + 3]
            assert np.abs(patch - boat).sum(axis=-1).min() < 60, (i, px, py)
        px0, py0 = film.painter.boat_pixel(0, film.fig)
        far = got[-1][int(py0) - 2:int(py0) + 3, int(px0) - 2:int(px0) + 3]
        assert np.abs(far - boat).sum(axis=-1).min() > 60  # the boat has left its start
        film.paint(n - 1, np.ones((len(replay.grid_y), len(replay.grid_x))))
        t_last = float(replay.timeseries["t"][-1])
        assert f"t = {t_last:.0f} s" in film.clock.get_text()
        assert f"update {n}/{n}" in film.clock.get_text()
    finally:
        film.close()


def test_a_stochastic_plume_is_the_trials_own_realisation_at_each_frame(tmp_path):
    sc = with_overrides(load_scenario(SCENARIOS / "turbulent" / "a.yaml"),
                        {"tracker.max_time": 20.0}, path="a.yaml")
    log = tmp_path / "puff.h5"
    run_trial(sc, 1, "proposed", 4, None, log_path=log, belief_every=5)
    replay = animation.read_replay(log)
    plume = animation.plume_for(replay, tmp_path / "unused")
    own, other = realise(sc, 4), realise(sc, 5)
    film = animation.FilmFigure(replay, plume)
    try:
        i = replay.updates - 1
        film.paint(i, np.ones((len(replay.grid_y), len(replay.grid_x))))
        shown = np.asarray(film.painter.plume_image.get_array(), float)
        age = replay.plume_t0_s + float(replay.timeseries["t"][i])
        floor = film.painter.norm.vmin
        np.testing.assert_allclose(shown, np.clip(own.frame(age), floor, None), rtol=1e-12)
        assert not np.allclose(shown, np.clip(other.frame(age), floor, None))
    finally:
        film.close()
    assert not (tmp_path / "unused").exists()  # nothing to precompute for a puff plume


def test_stride_must_fit_the_recorded_belief(short_a, tmp_path):
    sc, _, plume = short_a
    log = tmp_path / "log.h5"
    run_trial(sc, 1, "cimb", 0, plume, log_path=log, belief_every=3)
    replay = animation.read_replay(log)
    with pytest.raises(InputError, match="multiple of 3"):
        animation.frame_updates(replay, 4)
    assert animation.frame_updates(replay, 6)[:3] == [0, 6, 12]
    plain = tmp_path / "plain.h5"
    run_trial(sc, 1, "cimb", 0, plume, log_path=plain)
    with pytest.raises(InputError, match="records no belief per update"):
        animation.frame_updates(animation.read_replay(plain), None)


def test_a_strip_draws_the_logged_snapshots(short_a, tmp_path):
    sc, _, plume = short_a
    log = tmp_path / "log.h5"
    run_trial(sc, 1, "proposed", 1, plume, log_path=log)
    replay = animation.read_replay(log)
    # snapshots at 0 and 30 s and one after the last update (40 s)
    assert list(replay.snapshot_updates) == [0, 30, replay.updates - 1]
    assert animation.strip_updates(replay, 6) == [0, 30, replay.updates - 1]
    png = animation.strip_png(replay, plume, 6)
    with Image.open(__import__("io").BytesIO(png)) as im:
        assert im.format == "PNG" and im.size[0] > 2 * im.size[1]


# ----------------------------------------------------------------------------- the CLI
def _cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sourcetrack.cli", *args], capture_output=True,
                          text=True, timeout=600, cwd=REPO, env=env)


def _one_line_exit_2(proc: subprocess.CompletedProcess, needle: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_cli_trial_animate_then_animate_again(short_a, tmp_path):
    _, plumes, _ = short_a
    out = tmp_path / "t"
    proc = _cli("trial", str(SCENARIOS / "a.yaml"), "--set", f"tracker.max_time={MAX_TIME_S}",
                "--seed", "2", "--plumes", str(plumes), "--out", str(out),
                "--animate", str(tmp_path / "f.gif"), "--stride", "4")
    assert proc.returncode == 0, proc.stderr
    with Image.open(tmp_path / "f.gif") as im:
        n_first = im.n_frames
    assert f"({n_first} frames)" in proc.stdout
    (log,) = out.glob("*.h5")
    proc = _cli("animate", str(log), "--stride", "8", "--plumes", str(plumes))
    assert proc.returncode == 0, proc.stderr
    with Image.open(log.with_suffix(".gif")) as im:
        assert n_first - 1 <= 2 * im.n_frames - 1 <= n_first + 1  # about half as many frames


@pytest.mark.parametrize(("option", "needle"), [("f.txt", "must end in .gif or .mp4"),
                                                ("f.mp4", "needs ffmpeg")])
def test_cli_trial_refuses_a_film_it_cannot_write_before_running(tmp_path, option, needle):
    env = {**os.environ, "PATH": str(tmp_path)}  # no ffmpeg on this PATH
    proc = _cli("trial", str(SCENARIOS / "a.yaml"), "--plumes", str(tmp_path / "p"),
                "--out", str(tmp_path / "t"), "--animate", str(tmp_path / option), env=env)
    _one_line_exit_2(proc, needle)
    assert "--animate" in proc.stderr
    assert not (tmp_path / "p").exists() and not (tmp_path / "t").exists()


def test_cli_animate_bad_inputs(short_a, tmp_path):
    sc, plumes, plume = short_a
    _one_line_exit_2(_cli("animate", str(tmp_path / "missing.h5")), "no such trial log")
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    _one_line_exit_2(_cli("animate", str(tmp_path / "junk.h5")), "not a readable trial log")
    plain = tmp_path / "plain.h5"
    run_trial(sc, 1, "proposed", 0, plume, log_path=plain)
    _one_line_exit_2(_cli("animate", str(plain), "--plumes", str(plumes)),
                     "records no belief per update")
    assert not plain.with_suffix(".gif").exists()
    film = tmp_path / "film.h5"
    run_trial(sc, 1, "proposed", 0, plume, log_path=film, belief_every=2)
    _one_line_exit_2(_cli("animate", str(film), "--stride", "3"), "multiple of 2")
    _one_line_exit_2(_cli("animate", str(film), "--out", str(tmp_path / "x.png")),
                     "must end in .gif or .mp4")
    # a plume directory holding another plume under the scenario's name: the trial's own is
    # made there (a cache miss is work, as for `trial`), never the other one drawn
    other = tmp_path / "other"
    ensure_plume(with_overrides(sc, {"flow.velocity": [1.0, 0.5]}, path="a.yaml"), other)
    proc = _cli("animate", str(film), "--plumes", str(other), "--out", str(tmp_path / "y.gif"))
    assert proc.returncode == 0, proc.stderr
    with h5py.File(other / "a.h5") as h5:
        assert h5.attrs["key"] == animation.read_replay(film).plume_key


@pytest.mark.skipif(not animation.ffmpeg_available(), reason="ffmpeg is not installed")
def test_an_mp4_of_a_real_trial(short_a, tmp_path):
    sc, _, plume = short_a
    log = tmp_path / "log.h5"
    result = run_trial(sc, 1, "proposed", 1, plume, log_path=log, belief_every=5)
    mp4 = tmp_path / "film.mp4"
    frames = animation.write_animation(animation.read_replay(log), plume, mp4, stride=5)
    n = result.updates
    assert frames == math.ceil(n / 5) + (1 if (n - 1) % 5 else 0)
    probe = subprocess.run(["ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0",
                            "-show_entries", "stream=nb_read_frames", "-of", "csv=p=0",
                            str(mp4)], capture_output=True, text=True, check=True)
    assert int(probe.stdout.strip()) == frames


def test_the_report_draws_a_strip_per_method_of_a_real_study(tmp_path):
    study, plumes = tmp_path / "study", tmp_path / "plumes"
    proc = _cli("compare", str(SCENARIOS / "a.yaml"), "--methods", "proposed,cimb", "--starts",
                "1", "--min-trials", "2", "--max-trials", "2", "--min-successes", "1", "--set",
                "tracker.max_time=30", "--out", str(study), "--plumes", str(plumes),
                "--jobs", "1")
    assert proc.returncode == 0, proc.stderr
    proc = _cli("report", str(study), "--strip-frames", "3")
    assert proc.returncode == 0, proc.stderr
    report = study / "report"
    md = (report / "report.md").read_text()
    assert "## Example trials" in md and "Trial 1 of variant a-1" in md
    for method in ("proposed", "cimb"):
        png = report / f"trial_strip_{method}.png"
        assert f"]({png.name})" in md
        with Image.open(png) as im:
            assert im.format == "PNG"
    assert md.count("](trial_strip_") == 2  # one strip a method, no more
    # drawn in worker processes (the strips by StudyStrips' own copies): the same files
    proc = _cli("report", str(study), "--strip-frames", "3", "--jobs", "2", "--out",
                str(tmp_path / "report2"))
    assert proc.returncode == 0, proc.stderr
    names = sorted(p.name for p in report.iterdir())
    assert names == sorted(p.name for p in (tmp_path / "report2").iterdir())
    for name in names:
        assert (report / name).read_bytes() == (tmp_path / "report2" / name).read_bytes(), name
    # the plume gone: the report still builds and says why there is no strip
    (plumes / "a.h5").unlink()
    proc = _cli("report", str(study))
    assert proc.returncode == 0, proc.stderr
    md = (report / "report.md").read_text()
    assert "Proposed: no strip (" in md and "is not in the study's directories" in md
    assert not (report / "trial_strip_proposed.png").exists()  # not left from the last run
    proc = _cli("report", str(study), "--strip-frames", "0")
    assert proc.returncode == 0 and "Example trials" not in (report / "report.md").read_text()
