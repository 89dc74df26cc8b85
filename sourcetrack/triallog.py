"""The trial log: one HDF5 file per trial, written by an observer of the trial loop.

This module owns the log's schema; ``read_trial_log`` is how plotting (or a user) reads it back.
Layout: ``timeseries/<field>`` (one value per tracker update, fields below), ``belief_snapshots``
(float32, at ``SNAPSHOT_TIMES_S`` and at the end) with ``belief_snapshot_t``, ``grid_x``/``grid_y``,
and attributes ``config``, ``result`` (JSON), ``arming_s``, ``plume_t0_s`` and identifiers.
A search with behaviours around its tracker (``search:``, docs/exploration.md) also has
``timeseries/behaviour``: which one steered at each update (``track``, ``reacquire`` or the
exploration's name, as bytes); the paper's search has none (every update is ``track``).
A log recorded for an animation (``belief_every`` = N) also has ``belief_frames`` (float32,
the belief after every N-th update and after the last) with ``belief_frame_update`` (their
0-based update indices); without it the log is the schema above, byte for byte.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from sourcetrack import __version__
from sourcetrack.atomic import atomic_path
from sourcetrack.errors import InputError
from sourcetrack.grid import Grid
from sourcetrack.observation import Observation
from sourcetrack.trackers.base import SCI

#: Times (s since tracking start) at which the trial log keeps a belief snapshot.
SNAPSHOT_TIMES_S = (0.0, 30.0, 60.0, 120.0, 240.0, 480.0)

FIELDS = (
    "t", "probe_t", "x", "y", "concentration", "hit", "waypoint_x", "waypoint_y", "estimate_x",
    "estimate_y", "sci_x_lo", "sci_x_hi", "sci_y_lo", "sci_y_hi", "sci_width_x", "sci_width_y",
)
#: gzip level of the belief snapshots and frames.
LOG_GZIP_LEVEL = 4
#: Most bytes of belief frames one log may hold in memory (and on disk before compression).
MAX_BELIEF_FRAME_BYTES = 1_000_000_000


def belief_frame_updates(n_updates: int, every: int) -> list[int]:
    """The updates whose belief an animation log keeps: every ``every``-th from the first, and
    the last (0-based)."""
    picked = list(range(0, n_updates, every))
    if n_updates and picked[-1] != n_updates - 1:
        picked.append(n_updates - 1)
    return picked


class TrialLogRecorder:
    """Preallocated per-update series and belief snapshots, filled as the trial runs."""

    def __init__(self, max_updates: int, behaviours: bool = False, belief_every: int = 0,
                 belief_cells: int = 0) -> None:
        """``behaviours``: record the ``behaviour`` series (a search with a ``search:``
        section beyond the paper's; without it the log is byte for byte the paper's schema).
        ``belief_every`` = N > 0: keep the belief after every N-th update and the last (an
        animation's frames); ``belief_cells``, the belief's size, bounds their memory."""
        if belief_every < 0:
            raise InputError("must be >= 1", field="--stride")
        if belief_every:
            frames = -(-max_updates // belief_every) + 1
            size = frames * belief_cells * 4
            if size > MAX_BELIEF_FRAME_BYTES:
                raise InputError(
                    f"would keep {frames:,} beliefs of {belief_cells:,} cells "
                    f"({size / 1e9:.1f} GB, at most {MAX_BELIEF_FRAME_BYTES / 1e9:g} GB): "
                    "use a larger stride", field="--stride")
        self.belief_every = int(belief_every)
        self.belief_frames: list[np.ndarray] = []
        self.belief_frame_update: list[int] = []
        self.max_updates = int(max_updates)
        self._rows: list[tuple[float, ...]] = []  # one per update, FIELDS' order
        self.behaviour: list[str] | None = [] if behaviours else None
        self.snapshots: list[np.ndarray] = []
        self.snapshot_t: list[float] = []
        self._next_snap = iter(SNAPSHOT_TIMES_S)
        self._snap_at = next(self._next_snap, None)

    @property
    def n(self) -> int:
        """Updates recorded so far."""
        return len(self._rows)

    def record(self, obs: Observation, hit: bool, waypoint: tuple[float, float] | None,
               estimate: tuple[float, float], sci: SCI, belief: np.ndarray,
               behaviour: str = "track") -> None:
        i = len(self._rows)
        if i >= self.max_updates:
            raise IndexError(f"the log holds {self.max_updates} updates")
        if self.behaviour is not None:
            self.behaviour.append(behaviour)
        x, y = obs.position_xy
        wx, wy = (math.nan, math.nan) if waypoint is None else waypoint
        ex, ey = estimate
        x_lo, x_hi, y_lo, y_hi = sci.x_lo, sci.x_hi, sci.y_lo, sci.y_hi
        # A tuple per update (one append); the columns are made when the log is written.
        self._rows.append((obs.t_s, obs.probe_t_s, x, y, obs.concentration, float(hit), wx, wy,
                           ex, ey, x_lo, x_hi, y_lo, y_hi, x_hi - x_lo, y_hi - y_lo))
        if self.belief_every and i % self.belief_every == 0:
            self.belief_frames.append(np.array(belief, dtype=np.float32))
            self.belief_frame_update.append(i)
        if self._snap_at is not None and obs.t_s >= self._snap_at:
            self.snapshot(obs.t_s, belief)
            self._snap_at = next(self._next_snap, None)

    def snapshot(self, t_s: float, belief: np.ndarray) -> None:
        self.snapshots.append(np.array(belief, dtype=np.float32))
        self.snapshot_t.append(t_s)

    def write(self, path: Path, *, grid: Grid, config: dict[str, Any], result: dict[str, Any],
              arming_s: float, plume_t0_s: float, plume_key: str) -> None:
        """Write the log atomically (temp file, then rename)."""
        with atomic_path(Path(path)) as tmp, h5py.File(tmp, "w") as h5:
            ts = h5.create_group("timeseries")
            table = np.array(self._rows, dtype=np.float64).reshape(len(self._rows), len(FIELDS))
            for j, k in enumerate(FIELDS):
                ts.create_dataset(k, data=np.ascontiguousarray(table[:, j]))
            if self.behaviour is not None:
                ts.create_dataset("behaviour", data=np.array(self.behaviour, dtype="S"))
            h5.create_dataset("belief_snapshots", data=np.stack(self.snapshots),
                              compression="gzip", compression_opts=LOG_GZIP_LEVEL, shuffle=True)
            h5.create_dataset("belief_snapshot_t", data=np.asarray(self.snapshot_t))
            if self.belief_every:
                self._write_belief_frames(h5)
            h5.create_dataset("grid_x", data=grid.x)
            h5.create_dataset("grid_y", data=grid.y)
            h5.attrs["config"] = json.dumps(config, sort_keys=True)
            h5.attrs["result"] = json.dumps(result, sort_keys=True)
            for k in ("method", "seed", "variant"):
                h5.attrs[k] = result[k]
            h5.attrs["arming_s"] = arming_s
            h5.attrs["plume_t0_s"] = plume_t0_s
            h5.attrs["plume_key"] = plume_key
            h5.attrs["sourcetrack_version"] = __version__
            h5.attrs["time_note"] = "t = s since tracking start; plume time = t + plume_t0_s"

    def _write_belief_frames(self, h5: h5py.File) -> None:
        frames, updates = list(self.belief_frames), list(self.belief_frame_update)
        if self.n and (not updates or updates[-1] != self.n - 1):
            frames.append(self.snapshots[-1])  # the final snapshot: after the last update
            updates.append(self.n - 1)
        shape = self.snapshots[-1].shape
        data = np.stack(frames) if frames else np.zeros((0, *shape), np.float32)
        h5.create_dataset("belief_frames", data=data, compression="gzip",
                          compression_opts=LOG_GZIP_LEVEL, shuffle=True,
                          chunks=(1, *shape) if frames else None)
        h5.create_dataset("belief_frame_update", data=np.asarray(updates, dtype=np.int64))
        h5["belief_frames"].attrs["every"] = self.belief_every


def first_hit_s(timeseries: dict[str, np.ndarray]) -> float | None:
    """Tracking time of the first above-threshold probe (None: no hit in the trial)."""
    idx = np.flatnonzero(timeseries["hit"] > 0)
    return float(timeseries["probe_t"][idx[0]]) if idx.size else None


@dataclass(frozen=True)
class TrialLog:
    timeseries: dict[str, np.ndarray]
    plume_t0_s: float
    result: dict[str, Any]


def read_trial_log(path: Path) -> TrialLog:
    with h5py.File(path, "r") as h5:
        ts = {k: h5["timeseries"][k][...] for k in h5["timeseries"]}
        if "behaviour" in ts:
            ts["behaviour"] = ts["behaviour"].astype(str)
        else:
            ts["behaviour"] = np.full(len(ts["t"]), "track")
        return TrialLog(ts, float(h5.attrs["plume_t0_s"]), json.loads(h5.attrs["result"]))
