"""The worker side of a campaign: rebuild the scenario, find the plume, run one trial, and turn
whatever happens into an outcome (an ``Exception`` becomes an error outcome, never a raise).

Plumes reach a worker in one of three ways: a decoded copy it memory-maps with the other
workers (loky: ``SharedPlume``), a path on a filesystem it shares with the parent (loaded once
per process, a small LRU keyed by path and mtime; loky with one worker, or a plume that could
not be shared), or installed in the process by a dask worker plugin (``PlumeInstaller``). A
field realised per trial (a stochastic backend) has no reference at all: the runner realises
it.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import tempfile
import time
import traceback
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sourcetrack.campaign.runner import PlumeProvider, TrialRunner, TrialSpec
from sourcetrack.config import VALIDATED_BY_PARENT, Scenario
from sourcetrack.outcome import measurements


@dataclass(frozen=True)
class PlumePath:
    """A plume file on a filesystem the worker shares with the parent (loky)."""

    path: str


@dataclass(frozen=True)
class SharedPlume:
    """A plume decoded once for all of this machine's workers (loky): a joblib pickle whose
    arrays each worker memory-maps (copy-on-write), so the workers share one copy in the page
    cache instead of each decompressing the file into memory of its own."""

    path: str
    source: str  # the plume file it was decoded from


#: The decoded copies may fill at most this share of a RAM filesystem (``share_plume``).
RAM_SHARE_FRACTION = 0.25


def share_plume(plumes: PlumeProvider, source: str, name: str, ram_dir: str | None,
                disk_dir: str) -> str:
    """Decode the plume file ``source`` into ``name`` in ``ram_dir`` or ``disk_dir`` (see
    ``SharedPlume``) and return the copy's path; run in a worker.

    A RAM filesystem (``/dev/shm``) is preferred: a copy written to the disk's temporary
    directory waits on its write-back (48 MB took 0.03–0.6 s there against 0.02–0.05 s in
    RAM; docs/performance.md). The copy goes there only while the filesystem stays at most
    ``RAM_SHARE_FRACTION`` full with it, so the copies (never evicted while the process runs)
    cannot take the machine's memory; otherwise, or if writing there fails, to the disk."""
    import joblib

    from sourcetrack.atomic import atomic_path

    plume = plumes.load(Path(source))
    if ram_dir is not None and _fits_in_ram(ram_dir, _array_bytes(plume)):
        dest = os.path.join(ram_dir, name)
        try:
            with atomic_path(dest) as tmp:
                joblib.dump(plume, tmp)
            return dest
        except OSError:
            pass  # full after all (another process wrote there meanwhile): the disk
    dest = os.path.join(disk_dir, name)
    with atomic_path(dest) as tmp:
        joblib.dump(plume, tmp)
    return dest


def _array_bytes(plume: Any) -> int:
    """The bytes of the numpy arrays among a plume's attributes: about its pickle's size."""
    import numpy as np

    return sum(v.nbytes for v in vars(plume).values() if isinstance(v, np.ndarray)) \
        if hasattr(plume, "__dict__") else 0


def _fits_in_ram(ram_dir: str, nbytes: int) -> bool:
    usage = shutil.disk_usage(ram_dir)
    return usage.free - nbytes >= (1.0 - RAM_SHARE_FRACTION) * usage.total


@dataclass(frozen=True)
class InstalledPlume:
    """A plume installed in the worker process by ``PlumeInstaller`` (dask, see
    ``dask_plugin``)."""

    cache_key: str


def plume_installer(cache_key: str, plume: Any) -> Any:
    """A dask worker plugin that hands one plume to every worker process, current and future.

    Built on first use: importing ``distributed`` takes over a second, which every loky worker
    and every study process would otherwise pay at import time."""
    from sourcetrack.campaign.dask_plugin import PlumeInstaller

    return PlumeInstaller(cache_key, plume)


_SCENARIOS: dict[str, Scenario] = {}
INSTALLED: dict[str, Any] = {}  # dask: plumes installed by PlumeInstaller, by cache key
_PLUMES: OrderedDict[tuple[str, int, int], Any] = OrderedDict()
PLUME_CACHE_SIZE = 4  # plumes loaded into a worker's own memory (about 50 MB each at 2.5 m)
_MAPPED: OrderedDict[tuple[str, int, int], Any] = OrderedDict()
#: shared plumes a worker keeps mapped: their pages are the page cache's, one copy for all
#: workers, so a run of several studies (make reproduce: 6 plumes) need not map them again
MAPPED_CACHE_SIZE = 16


def _scenario(spec: TrialSpec) -> Scenario:
    scenario = _SCENARIOS.get(spec.scenario_key)
    if scenario is None:
        # The parent validated it: rebuild the typed values without the checks that need the
        # parent's filesystem (a dask worker may not see the frames path).
        scenario = Scenario.model_validate({**spec.scenario_data, "base_dir": spec.base_dir},
                                           context={VALIDATED_BY_PARENT: True})
        _SCENARIOS[spec.scenario_key] = scenario
    return scenario


def _plume(ref: Any, plumes: PlumeProvider | None) -> Any:
    if isinstance(ref, InstalledPlume):
        try:
            return INSTALLED[ref.cache_key]
        except KeyError:
            raise RuntimeError(
                f"plume {ref.cache_key} is not installed in this dask worker"
            ) from None
    if isinstance(ref, SharedPlume):
        import joblib

        return _cached((ref.path, 0, 0), lambda: joblib.load(ref.path, mmap_mode="c"),
                       _MAPPED, MAPPED_CACHE_SIZE)
    if not isinstance(ref, PlumePath):
        return ref  # the plume itself
    assert plumes is not None
    st = os.stat(ref.path)
    return _cached((ref.path, st.st_mtime_ns, st.st_size), lambda: plumes.load(Path(ref.path)),
                   _PLUMES, PLUME_CACHE_SIZE)


def _cached(key: tuple[str, int, int], load: Any, cache: OrderedDict, size: int) -> Any:
    """The worker's plume for ``key`` in ``cache``, loaded on a miss; the least recently
    used go first beyond ``size``."""
    plume = cache.get(key)
    if plume is None:
        plume = cache[key] = load()
        while len(cache) > size:
            cache.popitem(last=False)
    else:
        cache.move_to_end(key)
    return plume


def one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    msg = f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__
    return msg if len(msg) <= 300 else msg[:297] + "..."


def _measurements(result: Any) -> dict[str, Any]:
    """The trial function's result as normalised, JSON-able fields (raises if malformed)."""
    data = result.to_dict() if hasattr(result, "to_dict") else dict(result)
    return {"fields": measurements(data), "result": data}


def error_outcome(spec: TrialSpec, message: str, wall_s: float = 0.0, tb: str = "") -> dict:
    return {
        "key": spec.key,
        "status": "error",
        "message": message,
        "traceback": tb,
        "fields": {"wall_s": wall_s},
        "result": None,
        "log": "",
        "log_bytes": None,
        "worker": f"{socket.gethostname()}:{os.getpid()}",
    }


#: How much a loky worker may grow past its size after the first trial before loky restarts it
#: as a "memory leak": its plume cache (up to ``PLUME_CACHE_SIZE`` plumes) is meant to grow.
WORKER_GROWTH_BYTES = 2 * 1024**3


def _allow_plume_cache_growth() -> None:
    """Raise loky's leak threshold (300 MB by default, read in the worker after each task), so
    a healthy study is not interrupted by worker restarts that reload every plume."""
    try:
        from joblib.externals.loky import process_executor
    except ImportError:  # pragma: no cover - joblib always vendors loky
        return
    if process_executor._MAX_MEMORY_LEAK_SIZE < WORKER_GROWTH_BYTES:
        process_executor._MAX_MEMORY_LEAK_SIZE = WORKER_GROWTH_BYTES


def execute_trial(
    spec: TrialSpec,
    plume_ref: Any,
    runner: TrialRunner,
    trials_dir: str | None,
    write_log: bool,
) -> dict[str, Any]:
    """Run one trial in a worker; an ``Exception`` becomes an error outcome, never a raise.

    ``trials_dir`` (shared filesystem): the log goes straight to ``<key>.h5`` there (via a
    temporary name), and a ``.<key>.running`` marker tells the parent what was running if
    the process dies. Without it the log is returned as bytes.
    """
    _allow_plume_cache_growth()
    t0 = time.perf_counter()
    marker = Path(trials_dir) / f".{spec.key}.running" if trials_dir else None
    tmp_dir: str | None = None
    log_tmp: Path | None = None
    if marker is not None:
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.touch()
    try:
        if write_log:
            if trials_dir:
                log_tmp = Path(trials_dir) / f".{spec.key}.{os.getpid()}.h5.tmp"
            else:
                tmp_dir = tempfile.mkdtemp(prefix="sourcetrack-trial-")
                log_tmp = Path(tmp_dir) / f"{spec.key}.h5"
        try:
            scenario = _scenario(spec)
            plume = _plume(plume_ref, runner.plumes)
            result = runner.run(scenario, spec.start, spec.method, spec.seed, plume,
                                log_path=log_tmp)
            measured = _measurements(result)
        except (Exception, SystemExit) as exc:  # a trial must not end the study
            return error_outcome(
                spec, one_line(exc), time.perf_counter() - t0, traceback.format_exc()
            )
        fields = measured["fields"]
        fields.setdefault("wall_s", time.perf_counter() - t0)
        log_name, log_bytes = "", None
        if log_tmp is not None and log_tmp.exists():
            if trials_dir:
                os.replace(log_tmp, Path(trials_dir) / f"{spec.key}.h5")
                log_name = f"{spec.key}.h5"
            else:
                log_bytes = log_tmp.read_bytes()
        return {
            "key": spec.key,
            "status": "ok",
            "message": "",
            "traceback": "",
            "fields": fields,
            "result": measured["result"],
            "log": log_name,
            "log_bytes": log_bytes,
            "worker": f"{socket.gethostname()}:{os.getpid()}",
        }
    finally:
        if log_tmp is not None and trials_dir:
            with contextlib.suppress(FileNotFoundError):
                log_tmp.unlink()
        if tmp_dir is not None:
            shutil.rmtree(tmp_dir, ignore_errors=True)
        if marker is not None:
            with contextlib.suppress(FileNotFoundError):
                marker.unlink()
