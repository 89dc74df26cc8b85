"""A trial as a film (GIF through pillow, MP4 through ffmpeg) and as a strip of thumbnails.

Each frame is one tracker update of a trial log: on the left the plume at that plume time (a
stochastic plume's own realisation, instantaneous, from the trial's seed), the boat, its track
so far, hits, the current waypoint, the estimate and its SCI box; on the right the belief after
that update as a heat map with the same track and box; a clock above. The belief of every
update is not in an ordinary trial log: ``sourcetrack trial --animate`` records it every
``stride`` updates (``triallog.belief_frame_updates``); the strip of the report draws the
updates whose belief every log keeps (the snapshots). Frames are drawn one at a time into one
figure and streamed to the file: memory does not grow with the length of the trial.
docs/animations.md describes the commands.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from pydantic import ValidationError

from sourcetrack.atomic import atomic_path
from sourcetrack.config import VALIDATED_BY_PARENT, Scenario
from sourcetrack.errors import InputError
from sourcetrack.plotting import BELIEF_FLOOR, LOG_FLOOR, _pyplot
from sourcetrack.triallog import belief_frame_updates

#: File types ``write_animation`` makes, by suffix.
FORMATS = (".gif", ".mp4")
#: Updates per frame when the user gives none (a 600 s trial at 1 s updates: 120 frames).
DEFAULT_STRIDE = 5
DEFAULT_FPS = 10
#: Frame size (inches) and resolution of the films; the strip's panels are smaller.
FRAME_SIZE_IN = (10.0, 4.0)  # 900 x 360 px: even, as H.264 needs
FRAME_DPI = 90
#: The boat's marker colour: in neither colour map, so it can be found in a frame's pixels.
BOAT_COLOUR = "#ff00ff"
#: Most frames one film may have (a GIF viewer holds them all; use a larger stride).
MAX_FRAMES = 5000


class FilmError(RuntimeError):
    """The film could not be written (ffmpeg failed): one line, exit code 1."""


def check_output(path: Path, option: str = "--out") -> str:
    """The format of ``path`` ('gif' or 'mp4'), refused in one line before any work when the
    suffix is unknown or MP4 is asked for without ffmpeg."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise InputError(f"{path}: must end in .gif or .mp4", field=option)
    if path.exists() and path.is_dir():
        raise InputError(f"{path} is a directory", field=option)
    if suffix == ".mp4" and not ffmpeg_available():
        raise InputError(f"{path}: an MP4 needs ffmpeg, which is not on PATH (install it, e.g. "
                         "apt-get install ffmpeg, or write a .gif)", field=option)
    return suffix.lstrip(".")


def ffmpeg_available() -> bool:
    """Whether matplotlib's ffmpeg writer can run (its configured binary is on PATH)."""
    import matplotlib
    from matplotlib import animation

    return (shutil.which(matplotlib.rcParams["animation.ffmpeg_path"]) is not None
            and animation.writers.is_available("ffmpeg"))


# ----------------------------------------------------------------------------- the log
@dataclass
class Replay:
    """What a trial log holds, read for drawing: the series, the scenario it ran, the belief
    grid and where each kept belief is (update index -> (dataset, row))."""

    path: Path
    scenario: Scenario
    timeseries: dict[str, np.ndarray]
    result: dict[str, Any]
    seed: int
    plume_t0_s: float
    plume_key: str
    grid_x: np.ndarray
    grid_y: np.ndarray
    frame_updates: np.ndarray  # updates with a recorded belief frame (empty: none recorded)
    frame_every: int  # the recording stride (0: none)
    snapshot_updates: np.ndarray  # updates whose belief a snapshot holds

    @property
    def updates(self) -> int:
        return len(self.timeseries["t"])


def read_replay(path: Path) -> Replay:
    """Read a trial log for drawing; ``InputError`` naming the file when it is not one."""
    from sourcetrack.triallog import read_trial_log

    path = Path(path)
    if not path.is_file():
        raise InputError("no such trial log", path=str(path))
    try:
        log = read_trial_log(path)
        with h5py.File(path, "r") as h5:
            attrs = {k: h5.attrs[k] for k in ("config", "seed", "plume_key") if k in h5.attrs}
            missing = [k for k in ("config", "seed") if k not in attrs]
            if missing or "belief_snapshots" not in h5:
                raise InputError("is not a sourcetrack trial log (no "
                                 f"{(missing or ['belief_snapshots'])[0]})", path=str(path))
            grid_x, grid_y = h5["grid_x"][...], h5["grid_y"][...]
            snap_t = h5["belief_snapshot_t"][...]
            if "belief_frames" in h5:
                kept = h5["belief_frame_update"][...].astype(int)
                every = int(h5["belief_frames"].attrs.get("every", 0))
            else:
                kept, every = np.zeros(0, int), 0
            config = json.loads(attrs["config"])
    except InputError:
        raise
    except (OSError, KeyError, ValueError) as exc:
        raise InputError(f"is not a readable trial log ({exc})", path=str(path)) from None
    try:  # validated when the trial ran; the checks that need its filesystem are skipped
        scenario = Scenario.model_validate({**config, "base_dir": str(path.parent)},
                                           context={VALIDATED_BY_PARENT: True})
    except ValidationError as exc:
        loc = ".".join(str(p) for p in exc.errors()[0]["loc"])
        raise InputError(f"its recorded configuration is not valid for this version "
                         f"({exc.errors()[0]['msg']})", path=str(path),
                         field=f"config.{loc}") from None
    t = log.timeseries["t"]
    # a snapshot is taken at the first update at or after its time, and one after the last
    snapshot_updates = np.array([int(np.searchsorted(t, s, side="left")) for s in snap_t],
                                dtype=int).clip(0, max(len(t) - 1, 0))
    return Replay(path, scenario, log.timeseries, log.result, int(attrs["seed"]),
                  log.plume_t0_s, str(attrs.get("plume_key", "")), grid_x, grid_y,
                  kept, every, snapshot_updates)


def frame_updates(replay: Replay, stride: int | None) -> list[int]:
    """The updates a film of ``replay`` shows at ``stride`` (default: the recorded stride):
    every ``stride``-th from the first, and the last. Refused when the log lacks their belief."""
    if replay.frame_every <= 0:
        raise InputError(
            "records no belief per update (belief_frames): make the film with `sourcetrack "
            "trial ... --animate OUT`, which records it", path=str(replay.path))
    stride = replay.frame_every if stride is None else stride
    if stride < 1:
        raise InputError("must be >= 1", field="--stride")
    if stride % replay.frame_every:
        raise InputError(f"must be a multiple of {replay.frame_every}, the stride the log "
                         f"{replay.path} recorded the belief at", field="--stride")
    picked = belief_frame_updates(replay.updates, stride)
    if len(picked) > MAX_FRAMES:
        raise InputError(f"gives {len(picked):,} frames (at most {MAX_FRAMES:,}): use a larger "
                         "stride", field="--stride")
    return picked


class Beliefs:
    """The belief after an update, read from the log one at a time (never all at once)."""

    def __init__(self, replay: Replay) -> None:
        self._h5 = h5py.File(replay.path, "r")
        self._frames = {int(u): k for k, u in enumerate(replay.frame_updates)}
        self._snaps = {int(u): k for k, u in enumerate(replay.snapshot_updates)}

    def __call__(self, update: int) -> np.ndarray:
        if update in self._frames:
            return self._h5["belief_frames"][self._frames[update]]
        if update in self._snaps:
            return self._h5["belief_snapshots"][self._snaps[update]]
        raise KeyError(f"no belief recorded after update {update}")

    def close(self) -> None:
        self._h5.close()


def plume_for(replay: Replay, plumes_dir: Path | None, *, compute: bool = True,
              plume_file: Path | None = None):
    """The field the trial faced: a stochastic plume realised again from the trial's seed;
    a stored one from ``plume_file`` or ``plumes_dir`` when its content key is the log's (with
    ``compute``, made into ``plumes_dir`` when missing, as ``trial`` would), its frames read
    from the file as they are drawn (``open_stored_frames``)."""
    from sourcetrack.sim.backends import backend_for, realise
    from sourcetrack.sim.store import ensure_plume, plume_path, read_key

    sc = replay.scenario
    if backend_for(sc).stochastic:
        return realise(sc, replay.seed)
    tried = [p for p in (plume_file, plume_path(sc, plumes_dir) if plumes_dir else None) if p]
    for path in tried:
        if path.is_file() and (not replay.plume_key or read_key(path) == replay.plume_key):
            return open_stored_frames(path)
    if compute and plumes_dir is not None:
        path = Path(ensure_plume(sc, plumes_dir))
        if not replay.plume_key or read_key(path) == replay.plume_key:
            return open_stored_frames(path)
    where = ", ".join(str(p) for p in tried) or "no plume directory"
    raise InputError(f"the plume this trial faced (key {replay.plume_key or '?'}) is not in "
                     f"{where}", field="--plumes", path=str(replay.path))


# ----------------------------------------------------------------------------- drawing
def _extent_of(x: np.ndarray, y: np.ndarray) -> list[float]:
    dx = float(x[1] - x[0]) if len(x) > 1 else 1.0
    dy = float(y[1] - y[0]) if len(y) > 1 else 1.0
    return [float(x[0] - dx / 2), float(x[-1] + dx / 2), float(y[0] - dy / 2),
            float(y[-1] + dy / 2)]


class FramePainter:
    """Draws update ``i`` of a trial on a pair of axes (plume, belief); ``paint`` changes only
    the data of the artists made once here, so a film redraws one figure."""

    def __init__(self, replay: Replay, plume, ax_plume, ax_belief, *, small: bool = False):
        from matplotlib.colors import LogNorm
        from matplotlib.patches import Rectangle

        self.replay, self.plume = replay, plume
        self.ax_plume, self.ax_belief = ax_plume, ax_belief
        sc = replay.scenario
        self.threshold = sc.sonde.threshold
        ts = replay.timeseries
        self.px, self.py = np.asarray(plume.x, float), np.asarray(plume.y, float)
        ex = _extent_of(self.px, self.py)
        t = ts["t"]
        ages = [replay.plume_t0_s + float(t[k]) for k in (0, len(t) // 2, len(t) - 1)] \
            if len(t) else [replay.plume_t0_s]
        peak = max(float(np.nanmax(plume.frame(a))) for a in ages)
        self.norm = LogNorm(vmin=self.threshold * LOG_FLOOR,
                            vmax=max(peak, self.threshold * 10.0), clip=True)
        blank = np.full((len(self.py), len(self.px)), self.norm.vmin)
        self.plume_image = ax_plume.imshow(blank, origin="lower", extent=ex, cmap="viridis",
                                           norm=self.norm, aspect="equal",
                                           interpolation="nearest")
        bex = _extent_of(replay.grid_x, replay.grid_y)
        blank_b = np.full((len(replay.grid_y), len(replay.grid_x)), BELIEF_FLOOR)
        self.belief_image = ax_belief.imshow(blank_b, origin="lower", extent=bex, cmap="magma",
                                             norm=LogNorm(BELIEF_FLOOR, 1.0), aspect="equal",
                                             interpolation="nearest")
        ms = 0.6 if small else 1.0
        src = sc.source.position
        self.track, self.hits, self.waypoint, self.boat, self.sci, self.estimate = {}, {}, {}, \
            {}, {}, {}
        for name, ax in (("plume", ax_plume), ("belief", ax_belief)):
            ax.plot(*src, marker="*", color="r", mec="k" if name == "plume" else "w", mew=0.5,
                    ms=11 * ms, ls="none", label="source", zorder=5)
            (self.track[name],) = ax.plot([], [], color="w" if name == "plume" else "c",
                                          lw=0.8, alpha=0.9, label="track", zorder=3)
            (self.hits[name],) = ax.plot([], [], "o", color="orange", mec="none", ms=3 * ms,
                                         ls="none", label="hits", zorder=4)
            (self.waypoint[name],) = ax.plot([], [], "+", color="yellow", ms=9 * ms, mew=1.6,
                                             ls="none", label="waypoint", zorder=6)
            (self.estimate[name],) = ax.plot([], [], "x", color="lime", ms=8 * ms, mew=1.6,
                                             ls="none", label="estimate", zorder=6)
            (self.boat[name],) = ax.plot([], [], "o", color=BOAT_COLOUR, mec="k", mew=0.6,
                                         ms=7 * ms, ls="none", label="boat", zorder=7)
            self.sci[name] = ax.add_patch(Rectangle((0, 0), 0, 0, fill=False, ec="lime",
                                                    ls="--", lw=1.0, visible=False,
                                                    label=f"{sc.tracker.sci_mass:.0%}-SCI"))
            ax.set_xlim(ex[:2])
            ax.set_ylim(ex[2:])
            ax.tick_params(labelsize=6 if small else 8)
        self._contour = None
        self.animated = False  # True: a film blits these artists over a fixed background
        gx = replay.grid_x
        self.half_cell = float(gx[1] - gx[0]) / 2 if len(gx) > 1 else sc.workspace.cell / 2

    def clock(self, i: int) -> str:
        t = float(self.replay.timeseries["t"][i])
        age = self.replay.plume_t0_s + t
        return f"t = {t:.0f} s (plume age {age:.0f} s), update {i + 1}/{self.replay.updates}"

    def paint(self, i: int, belief: np.ndarray) -> None:
        ts = self.replay.timeseries
        age = self.replay.plume_t0_s + float(ts["t"][i])
        frame = np.asarray(self.plume.frame(age), float)
        self.plume_image.set_data(np.clip(np.nan_to_num(frame, nan=0.0), self.norm.vmin, None))
        if self._contour is not None:
            self._contour.remove()
            self._contour = None
        if np.nanmax(frame) >= self.threshold:
            self._contour = self.ax_plume.contour(self.px, self.py, frame,
                                                  levels=[self.threshold], colors="w",
                                                  linewidths=0.7, linestyles="--")
            self._contour.set_animated(self.animated)
        b = np.asarray(belief, float)
        peak = float(b.max()) if b.size else 0.0
        rel = np.clip(b / peak, BELIEF_FLOOR, 1.0) if peak > 0 else np.full(b.shape,
                                                                             BELIEF_FLOOR)
        self.belief_image.set_data(rel)
        x, y = ts["x"][: i + 1], ts["y"][: i + 1]
        hit = ts["hit"][: i + 1] > 0.5
        wx, wy = float(ts["waypoint_x"][i]), float(ts["waypoint_y"][i])
        ex_, ey_ = float(ts["estimate_x"][i]), float(ts["estimate_y"][i])
        half = self.half_cell  # the SCI's ends are cell centres: the box covers its cells
        box = [float(ts[k][i]) + d for k, d in (("sci_x_lo", -half), ("sci_x_hi", half),
                                                ("sci_y_lo", -half), ("sci_y_hi", half))]
        for name in ("plume", "belief"):
            self.track[name].set_data(x, y)
            self.hits[name].set_data(x[hit], y[hit])
            ok = math.isfinite(wx) and math.isfinite(wy)
            self.waypoint[name].set_data([wx] if ok else [], [wy] if ok else [])
            self.estimate[name].set_data([ex_], [ey_])
            self.boat[name].set_data([x[-1]], [y[-1]])
            if all(map(math.isfinite, box)):
                self.sci[name].set_bounds(box[0], box[2], box[1] - box[0], box[3] - box[2])
                self.sci[name].set_visible(True)
            else:
                self.sci[name].set_visible(False)

    def changing(self) -> dict[Any, list[Any]]:
        """The artists a frame changes, per axes, in drawing order (image first)."""
        out = {}
        for name, ax in (("plume", self.ax_plume), ("belief", self.ax_belief)):
            image = self.plume_image if name == "plume" else self.belief_image
            contour = [self._contour] if name == "plume" and self._contour is not None else []
            out[ax] = [image, *contour, self.sci[name], self.track[name], self.hits[name],
                       self.waypoint[name], self.estimate[name], self.boat[name]]
        return out

    def boat_pixel(self, i: int, fig) -> tuple[float, float]:
        """Where the boat of update ``i`` is drawn on the plume axes, in image pixels (x right,
        y down), once the figure is laid out."""
        ts = self.replay.timeseries
        px, py = self.ax_plume.transData.transform((float(ts["x"][i]), float(ts["y"][i])))
        return float(px), float(fig.bbox.height - py)


def _title(replay: Replay) -> str:
    from sourcetrack.plotting import trial_outcome
    from sourcetrack.trackers import method_label

    r = replay.result
    return (f"{r.get('variant', '?')} · {method_label(str(r.get('method', '?')))} · seed "
            f"{r.get('seed', '?')}: {trial_outcome(r, replay.scenario)}")


class FilmFigure:
    """One figure for every frame of a film: plume | belief, the clock and a legend above."""

    def __init__(self, replay: Replay, plume, blit: bool = True) -> None:
        plt = _pyplot()
        self.fig = plt.figure(figsize=FRAME_SIZE_IN, dpi=FRAME_DPI, layout="constrained")
        ax_p, ax_b = self.fig.subplots(1, 2)
        self.painter = FramePainter(replay, plume, ax_p, ax_b)
        ax_p.set_title("plume (instantaneous), track, hits, waypoint", fontsize=8)
        ax_b.set_title("belief / peak (log), estimate, SCI", fontsize=8)
        self.fig.colorbar(self.painter.plume_image, ax=ax_p, shrink=0.8, extend="min",
                          label="kg/m³").ax.tick_params(labelsize=7)
        self.fig.colorbar(self.painter.belief_image, ax=ax_b, shrink=0.8).ax.tick_params(
            labelsize=7)
        self.clock = self.fig.suptitle("", fontsize=9)
        self.replay = replay
        from matplotlib.patches import Patch

        p = self.painter
        handles = [*ax_p.get_lines()[:1], p.track["plume"], p.hits["plume"],
                   p.waypoint["plume"], p.estimate["plume"], p.boat["plume"],
                   Patch(fill=False, ec="lime", ls="--",
                         label=f"{replay.scenario.tracker.sci_mass:.0%}-SCI (cells)")]
        self.fig.legend(handles=handles, loc="outside lower center", ncols=7, fontsize=7,
                        facecolor="0.35", labelcolor="w", framealpha=1.0)
        self._background = None
        self.blit = blit

    def paint(self, i: int, belief: np.ndarray) -> None:
        """Draw frame ``i`` into the figure's canvas. The first frame lays the figure out and
        draws it whole; with ``blit`` what no frame changes (axes, ticks, colour bars, legend)
        is then kept as a background and each frame draws only its own artists over it."""
        self.painter.paint(i, belief)
        self.clock.set_text(f"{_title(self.replay)} · {self.painter.clock(i)}")
        canvas = self.fig.canvas
        if self._background is None:
            canvas.draw()  # the layout, with every artist in it
            self.fig.set_layout_engine("none")  # then frozen: every frame the same
            if not self.blit:
                self._background = False
                return
            self.painter.animated = True
            for artist in self._changing():
                artist.set_animated(True)
            canvas.draw()
            self._background = canvas.copy_from_bbox(self.fig.bbox)
        if not self.blit:
            canvas.draw()
            return
        canvas.restore_region(self._background)
        renderer = canvas.get_renderer()
        for ax, artists in self.painter.changing().items():
            for artist in artists:
                ax.draw_artist(artist)
            for spine in ax.spines.values():  # the image covers half of each frame line
                spine.draw(renderer)
        self.fig.draw_artist(self.clock)

    def _changing(self) -> list[Any]:
        return [a for arts in self.painter.changing().values() for a in arts] + [self.clock]

    def rgb(self) -> np.ndarray:
        """The frame last painted as an (h, w, 3) uint8 array."""
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        _pyplot().close(self.fig)


# ----------------------------------------------------------------------------- writers
def _movie_writers():
    from matplotlib import animation
    from matplotlib.animation import AbstractMovieWriter

    class StreamingGifWriter(AbstractMovieWriter):
        """matplotlib's writer protocol for a GIF written frame by frame with pillow's GIF
        encoder (matplotlib's PillowWriter holds every frame until the end): each frame is
        quantised to its own 256-colour palette and appended to the open file."""

        def setup(self, fig, outfile, dpi=None):
            super().setup(fig, outfile, dpi)
            self._fh = open(outfile, "wb")  # noqa: SIM115 - closed in finish
            self._first = True

        def grab_frame(self, **savefig_kwargs):
            from PIL import GifImagePlugin, Image

            rgb = np.asarray(self.fig.canvas.buffer_rgba())[..., :3]  # as the film painted it
            im = Image.fromarray(rgb).quantize(256, method=Image.Quantize.MEDIANCUT,
                                               dither=Image.Dither.NONE)
            ms = round(1000 / self.fps)
            if self._first:
                header, _ = GifImagePlugin.getheader(im.copy(), info={"loop": 0,
                                                                      "duration": ms})
                for chunk in header:
                    self._fh.write(chunk)
                self._first = False
            for chunk in GifImagePlugin.getdata(im, duration=ms, include_color_table=True):
                self._fh.write(chunk)

        def finish(self):
            self._fh.write(b";")
            self._fh.close()

    class CanvasFFMpegWriter(animation.FFMpegWriter):
        """matplotlib's ffmpeg writer fed the canvas as the film painted it (its own
        ``grab_frame`` redraws the whole figure, which would drop the blitted artists)."""

        def grab_frame(self, **savefig_kwargs):
            self._proc.stdin.write(bytes(self.fig.canvas.buffer_rgba()))

    return StreamingGifWriter, CanvasFFMpegWriter


def _writer(fmt: str, fps: int):
    gif, mp4 = _movie_writers()
    if fmt == "gif":
        return gif(fps=fps)
    # the file is a temporary name: say the container, ffmpeg cannot guess it from there
    return mp4(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p", "-f", "mp4"])


def write_animation(replay: Replay, plume, out: Path, *, stride: int | None = None,
                    fps: int = DEFAULT_FPS) -> int:
    """Write the film of ``replay`` to ``out`` (.gif or .mp4) atomically; return its frame
    count (``frame_updates``: one per ``stride`` updates, and the last)."""
    fmt = check_output(Path(out))
    if not 1 <= fps <= 100:
        raise InputError("must be in [1, 100]", field="--fps")
    picked = frame_updates(replay, stride)
    film = FilmFigure(replay, plume)
    beliefs = Beliefs(replay)
    try:
        writer = _writer(fmt, fps)
        with atomic_path(Path(out)) as tmp:
            with writer.saving(film.fig, str(tmp), dpi=FRAME_DPI):
                for i in picked:
                    film.paint(i, beliefs(i))
                    writer.grab_frame()
    except subprocess.CalledProcessError as exc:
        said = " ".join(str(exc.stderr or "").split())[-200:]
        raise FilmError(f"{out}: ffmpeg failed (exit {exc.returncode}): {said}") from None
    finally:
        beliefs.close()
        film.close()
    return len(picked)


def iter_frames(replay: Replay, plume, updates: list[int],
                blit: bool = False) -> Iterator[np.ndarray]:
    """The frames of ``updates`` as RGB arrays, by default each drawn whole (no blitting: the
    reference a film's frames are checked against)."""
    film = FilmFigure(replay, plume, blit=blit)
    beliefs = Beliefs(replay)
    try:
        for i in updates:
            film.paint(i, beliefs(i))
            yield film.rgb()
    finally:
        beliefs.close()
        film.close()


# ----------------------------------------------------------------------------- strip
STRIP_FRAMES = 6


def strip_updates(replay: Replay, n: int = STRIP_FRAMES) -> list[int]:
    """``n`` updates spread over the trial among those whose belief the log holds (every log
    holds the snapshots; a film log, more), the first and the last always."""
    have = np.union1d(replay.snapshot_updates, replay.frame_updates).astype(int)
    if len(have) <= n:
        return [int(u) for u in have]
    want = np.linspace(0, replay.updates - 1, n)
    picked: list[int] = []
    for w in want:
        for u in have[np.argsort(np.abs(have - w), kind="stable")]:
            if int(u) not in picked:
                picked.append(int(u))
                break
    return sorted(picked)


def strip_png(replay: Replay, plume, n: int = STRIP_FRAMES, dpi: int = 80) -> bytes:
    """A row of ``n`` frames of the trial (plume above, belief below), as PNG bytes."""
    import io

    plt = _pyplot()
    picked = strip_updates(replay, n)
    sc = replay.scenario
    w, h = sc.workspace.size
    panel_w = 2.0
    fig, axes = plt.subplots(2, len(picked), figsize=(panel_w * len(picked) + 0.4,
                                                      2 * panel_w * h / w + 1.0),
                             dpi=dpi, squeeze=False, layout="constrained")
    beliefs = Beliefs(replay)
    try:
        for col, i in enumerate(picked):
            painter = FramePainter(replay, plume, axes[0, col], axes[1, col], small=True)
            painter.paint(i, beliefs(i))
            t = float(replay.timeseries["t"][i])
            axes[0, col].set_title(f"t = {t:.0f} s", fontsize=7)
            for ax in axes[:, col]:
                ax.set_xticks([])
                ax.set_yticks([])
        axes[0, 0].set_ylabel("plume", fontsize=7)
        axes[1, 0].set_ylabel("belief", fontsize=7)
        fig.suptitle(_title(replay), fontsize=8)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi)
    finally:
        beliefs.close()
        plt.close(fig)
    return buf.getvalue()


def _stochastic(scenario: Scenario) -> bool:
    from sourcetrack.sim.backends import backend_for

    return backend_for(scenario).stochastic


def open_stored_frames(path: Path):
    """A stored plume file as a ``PlumeField`` whose frames stay on disk: ``frame`` reads the
    one asked for (files are chunked one frame per chunk), so a strip of six frames does not
    decompress the whole plume. Close it with ``.attrs['h5'].close()``."""
    import contextlib

    from sourcetrack.sim.plume import PlumeField

    with contextlib.suppress(ImportError):
        import hdf5plugin  # noqa: F401 - registers the Blosc filter plume files use
    try:
        h5 = h5py.File(path, "r")
        field = PlumeField(h5["concentration"], h5["t"][...], h5["x"][...], h5["y"][...],
                           {"h5": h5, "key": str(h5.attrs.get("key", ""))})
        field.frame(float(field.t[0]))  # fails here, not in the middle of a figure
        return field
    except (OSError, KeyError, ValueError) as exc:
        raise InputError(f"not a readable plume file ({exc})", path=str(path)) from None


class StudyStrips:
    """The report's thumbnail strips of a study's trials: its logs (``trials/<key>.h5``) over
    the plumes study.json names (read frame by frame, never recomputed: a missing plume is a
    reason, not work)."""

    def __init__(self, frames: int = STRIP_FRAMES) -> None:
        self.frames = frames
        self._plume: tuple[str, Any] | None = None  # (path, field): one stored plume open

    def __call__(self, log_path: Path, study_dir: Path, plume_file: str | None) -> bytes:
        """PNG bytes; ``InputError`` (its message is the reason) when it cannot be drawn."""
        replay = read_replay(log_path)
        if _stochastic(replay.scenario):
            return strip_png(replay, plume_for(replay, None), self.frames)
        candidates = []
        if plume_file:
            p = Path(plume_file)
            candidates = [p] if p.is_absolute() else [p, study_dir / p, study_dir.parent / p,
                                                      study_dir.parent.parent / p]
        found = next((c for c in candidates if c.is_file()), None)
        if found is None:
            raise InputError(f"the plume file study.json names ({plume_file or 'none'}) is not "
                             "in the study's directories or here")
        if self._plume is None or self._plume[0] != str(found):
            self.close()
            self._plume = (str(found), open_stored_frames(found))
        plume = self._plume[1]
        if replay.plume_key and plume.attrs["key"] != replay.plume_key:
            raise InputError(f"{found} is not the plume this trial faced (content key "
                             f"{plume.attrs['key']}, the log's {replay.plume_key})")
        return strip_png(replay, plume, self.frames)

    def close(self) -> None:
        if self._plume is not None:
            self._plume[1].attrs["h5"].close()
            self._plume = None

    def __getstate__(self) -> dict[str, Any]:
        # Sent to a report worker (report --jobs) without the open plume: it opens its own.
        return {"frames": self.frames, "_plume": None}
