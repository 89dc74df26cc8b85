"""HDF5 plume files: the layout other tools read, the content key, and the cache.

Layout of ``<name>.h5``:
- ``concentration`` (t, y, x) float32, kg/m³ in the mixed layer, chunked one frame per chunk,
  compressed losslessly with Blosc (LZ4, level 5, byte shuffle; HDF5 filter 32001) from the
  ``hdf5plugin`` package. Files written before that (or without ``hdf5plugin``) use gzip level 1 +
  shuffle and read as before: the codec is not part of the content key;
- ``t`` (s), ``x``, ``y`` (cell-centre coordinates in the local frame, m), float64;
- (new files) ``t``, ``y``, ``x`` are HDF5 dimension scales attached to the axes of
  ``concentration``, and every dataset has ``units`` and ``long_name`` attributes, so
  ``xarray.open_dataset(path, engine="h5netcdf")`` (after ``import hdf5plugin`` for a Blosc
  file) gives named dimensions t, y, x with coordinates and units;
- root attributes: ``config`` (JSON of the resolved plume-determining configuration),
  ``key`` (hash of everything that determines the field), ``data_sha256`` (of the float32
  concentration bytes), ``max_concentration``, ``solver``, ``sourcetrack_version``, ``units``,
  and (new files) ``compression`` (the codec) and ``reader_requires`` (what a reader without
  sourcetrack must install: ``pip install h5py hdf5plugin`` and ``import hdf5plugin`` before
  opening, or an HDF5 with the Blosc filter on ``HDF5_PLUGIN_PATH``).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import threading
import warnings
from contextvars import ContextVar
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from sourcetrack import __version__
from sourcetrack.atomic import atomic_path, write_text_atomic
from sourcetrack.config import Scenario
from sourcetrack.errors import InputError
from sourcetrack.hashing import content_hash
from sourcetrack.sim.backends import backend_for
from sourcetrack.sim.plume import PlumeField


def plume_config(scenario: Scenario) -> dict[str, Any]:
    """The resolved configuration that determines the plume field (and nothing else)."""
    return backend_for(scenario).key_config(scenario)


def plume_key(scenario: Scenario) -> str:
    return _key_of(plume_config(scenario))


def _key_of(config: dict[str, Any]) -> str:
    return content_hash(config)


#: The plume file being built (inside ``ensure_plume``): see ``plume_target``.
_TARGET: ContextVar[Path | None] = ContextVar("plume_target", default=None)


def plume_target() -> Path | None:
    """The HDF5 file the plume now being built will be written to, or None outside
    ``ensure_plume``: a backend that keeps work files (a CFD case and its log) puts them beside
    it (``<name>.<backend>/``)."""
    return _TARGET.get()


def compute_plume(scenario: Scenario) -> PlumeField:
    """Build the scenario's field with its backend (a precomputed, deterministic one)."""
    backend = backend_for(scenario)
    if backend.stochastic:
        raise InputError(f"plume backend {backend.name!r} is realised per trial, not cached",
                         field="plume.solver")
    return backend.build(scenario, None)


#: The codec of new plume files (``write_plume``'s default).
CODEC = "blosc-lz4"
CODECS = ("blosc-lz4", "gzip")
_BLOSC_FILTER = 32001
_ABOUT = {
    "blosc-lz4": (
        "blosc:lz4 level 5, byte shuffle (HDF5 filter 32001)",
        "h5py and hdf5plugin (pip install h5py hdf5plugin; import hdf5plugin before opening), "
        "or any HDF5 reader with the Blosc filter 32001 on HDF5_PLUGIN_PATH",
    ),
    "gzip": ("gzip level 1, byte shuffle (built into HDF5)", "any HDF5 reader (e.g. h5py)"),
}


def _hdf5plugin():
    """The ``hdf5plugin`` module (importing it registers its filters with HDF5), or None."""
    try:
        import hdf5plugin
    except ImportError:
        return None
    return hdf5plugin


def _filter_options(codec: str) -> tuple[str, dict[str, Any]]:
    """(codec actually used, h5py ``create_dataset`` keywords) for ``codec``.

    Without ``hdf5plugin`` a Blosc write falls back to gzip with a one-line warning: the
    content, and so the cache key, are the same, gzip only writes slower (README,
    "Dependencies, and why"); a study should not stop for a missing speed-up.
    """
    if codec not in CODECS:
        raise ValueError(f"unknown plume codec {codec!r} (one of {', '.join(CODECS)})")
    if codec == "blosc-lz4":
        plugin = _hdf5plugin()
        if plugin is not None:
            return codec, dict(plugin.Blosc(cname="lz4", clevel=5, shuffle=plugin.Blosc.SHUFFLE))
        warnings.warn("hdf5plugin is not installed: writing the plume with gzip (slower); "
                      "pip install hdf5plugin", stacklevel=3)
    # level 1: portable; level 4 is 4% smaller but 35% slower to write
    return "gzip", {"compression": "gzip", "compression_opts": 1, "shuffle": True}


def _readable(dset: h5py.Dataset, path: Path) -> None:
    """Make the dataset's filters available (``hdf5plugin`` is imported only when a file needs
    it), or raise one clear line saying what to install."""
    plist = dset.id.get_create_plist()
    for i in range(plist.get_nfilters()):
        code = plist.get_filter(i)[0]
        if h5py.h5z.filter_avail(code):
            continue
        if _hdf5plugin() is None or not h5py.h5z.filter_avail(code):
            what = "Blosc" if code == _BLOSC_FILTER else f"HDF5 filter {code}"
            raise InputError(f"compressed with {what}: reading it needs hdf5plugin "
                             "(pip install hdf5plugin)", path=str(path))


def write_plume(
    path: Path, field: PlumeField, *, config: dict[str, Any], key: str, solver: str,
    codec: str = CODEC,
) -> float:
    """Write atomically: a killed run never leaves a half file under ``path``. Returns the
    field's maximum; a field that is not finite (overflowed float32) is refused, unwritten.

    The SHA-256 of the data is taken in a second thread while HDF5 compresses and writes
    (hashlib releases the GIL on large buffers): it costs about as much as a Blosc write.
    """
    nt, ny, nx = field.concentration.shape
    data = np.ascontiguousarray(field.concentration, dtype=np.float32)
    # max propagates NaN and shows +inf, min shows -inf: two passes, no boolean array
    peak = float(np.max(data, initial=0.0))
    if not (math.isfinite(peak) and math.isfinite(float(np.min(data, initial=0.0)))):
        raise InputError("gives concentrations beyond the float32 range (overflow): the "
                         "release is not physical for this plume", field="source.rate")
    used, options = _filter_options(codec)
    digest: list[str] = []
    hasher = threading.Thread(target=lambda: digest.append(_data_digest(data)), daemon=True)
    hasher.start()
    try:
        with atomic_path(path) as tmp:
            with h5py.File(tmp, "w") as h5:
                conc = h5.create_dataset("concentration", data=data, chunks=(1, ny, nx),
                                         **options)
                for name in ("t", "x", "y"):
                    h5.create_dataset(name, data=np.asarray(getattr(field, name),
                                                            dtype=np.float64))
                _describe(h5, conc)
                h5.attrs["config"] = json.dumps(config, sort_keys=True)
                h5.attrs["key"] = key
                h5.attrs["max_concentration"] = peak
                h5.attrs["solver"] = solver
                h5.attrs["sourcetrack_version"] = __version__
                h5.attrs["units"] = "concentration: kg/m^3; t: s; x, y: m (local frame)"
                h5.attrs["compression"], h5.attrs["reader_requires"] = _ABOUT[used]
                hasher.join()
                h5.attrs["data_sha256"] = digest[0]
    finally:
        hasher.join()
    return peak


#: What each dataset is, for readers that follow the netCDF/CF conventions (xarray, ncdump):
#: (units, long_name); the units are UDUNITS strings ("s", not "seconds", so that xarray keeps
#: ``t`` as plain float seconds instead of decoding it as a time delta).
VARIABLES: dict[str, tuple[str, str]] = {
    "concentration": ("kg m-3", "tracer concentration in the mixed layer"),
    "t": ("s", "plume time since the release began"),
    "y": ("m", "y of the cell centre, local frame"),
    "x": ("m", "x of the cell centre, local frame"),
}


def _describe(h5: h5py.File, conc: h5py.Dataset) -> None:
    """Make ``t``, ``y``, ``x`` HDF5 dimension scales of ``concentration`` and give every
    dataset ``units`` and ``long_name``: ``xarray.open_dataset(f, engine="h5netcdf")`` then
    reads named dimensions t, y, x with their coordinates. Only attributes: the data, and so
    the digest and the content key, are untouched."""
    for name, (units, long_name) in VARIABLES.items():
        h5[name].attrs["units"] = units
        h5[name].attrs["long_name"] = long_name
    for axis, name in enumerate(("t", "y", "x")):
        h5[name].make_scale(name)
        conc.dims[axis].attach_scale(h5[name])


def _data_digest(concentration: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(concentration, dtype=np.float32)).hexdigest()


def is_intact(path: Path) -> bool:
    """The file reads in full and its concentration matches the digest stored with it (a file
    from before digests were stored only has to read in full)."""
    return intact_peak(path) is not None


def intact_peak(path: Path) -> float | None:
    """The plume's largest concentration when the file is intact (as ``is_intact``), else None.

    The peak is the stored ``max_concentration``, or, for a file from before that attribute,
    the maximum of the data this check reads in full anyway.
    """
    try:
        with h5py.File(path, "r") as h5:
            dset = h5["concentration"]
            _readable(dset, path)
            data = dset[...]
            digest = h5.attrs.get("data_sha256")
            stored = h5.attrs.get("max_concentration")
    except InputError:
        raise  # readable once hdf5plugin is installed: not damaged
    except Exception:  # noqa: BLE001 - any failure to read means: not intact
        return None
    if digest is not None and str(digest) != _data_digest(data):
        return None
    if stored is not None:
        return float(stored)
    return float(np.max(data)) if data.size else 0.0


def _identity(path: Path) -> str:
    """What changes whenever the file is rewritten, replaced or touched."""
    st = path.stat()
    return f"{st.st_size}:{st.st_mtime_ns}:{st.st_ino}:{st.st_ctime_ns}"


def verified_stamp(path: Path) -> Path:
    """``<name>.h5.verified``: the identity of the plume file when it was last verified."""
    return path.with_name(path.name + ".verified")


def intact_peak_cached(path: Path) -> float | None:
    """``intact_peak``, remembered across processes: a file whose identity (size, mtime, inode,
    ctime) is the one recorded with its peak when it last verified is not read and hashed
    again (about 0.2 s per 48 MB plume, paid by every study before). Any rewrite, copy or touch
    changes the identity and the file is verified in full again."""
    peak = _stamped_peak(path)
    if peak is not None:
        return peak
    peak = intact_peak(path)
    if peak is not None:
        with contextlib.suppress(OSError):  # only a speed-up: a read-only cache still works
            write_text_atomic(verified_stamp(path), f"{_identity(path)}\n{peak!r}")
    return peak


def _stamped_peak(path: Path) -> float | None:
    """The peak recorded when the file last verified intact, if it has not changed since."""
    with contextlib.suppress(OSError, ValueError):
        identity, peak_text = verified_stamp(path).read_text(encoding="utf-8").split("\n")
        if identity == _identity(path):
            return float(peak_text)
    return None


def read_key(path: Path) -> str | None:
    """The content key stored in a plume file, or None when it is missing or unreadable."""
    try:
        with h5py.File(path, "r") as h5:
            return str(h5.attrs.get("key", "")) or None
    except (OSError, KeyError):
        return None


def load_plume(path: str | os.PathLike[str]) -> PlumeField:
    path = Path(path)
    try:
        with h5py.File(path, "r") as h5:
            dset = h5["concentration"]
            _readable(dset, path)
            return PlumeField(
                concentration=dset[...],
                t=h5["t"][...],
                x=h5["x"][...],
                y=h5["y"][...],
                attrs={
                    k: (v if not isinstance(v, bytes) else v.decode()) for k, v in h5.attrs.items()
                },
            )
    except FileNotFoundError:
        raise InputError("no such plume file", path=str(path)) from None
    except (OSError, KeyError) as exc:
        raise InputError(f"not a readable plume file ({exc})", path=str(path)) from None


def plume_path(scenario: Scenario, plumes_dir: str | os.PathLike[str]) -> Path:
    return Path(plumes_dir) / f"{scenario.name}.h5"


def is_cached(scenario: Scenario, plumes_dir: str | os.PathLike[str]) -> bool:
    """True when ``plumes_dir/<name>.h5`` exists and its content key matches the scenario."""
    path = plume_path(scenario, plumes_dir)
    return path.exists() and read_key(path) == plume_key(scenario)


def reusable(scenario: Scenario, plumes_dir: str | os.PathLike[str]) -> bool:
    """Whether ``ensure_plume`` would return the cached file at once: its key is the
    scenario's and it verified intact since it last changed (a few ms: its frames are not
    read). A study checks these itself and leaves only the others to its workers."""
    return (is_cached(scenario, plumes_dir)
            and _stamped_peak(plume_path(scenario, plumes_dir)) is not None)


def ensure_plume_status(
    scenario: Scenario, plumes_dir: str | os.PathLike[str], force: bool = False
) -> tuple[Path, bool]:
    """Like ``ensure_plume``, and say whether the file was reused from the cache.

    The configuration and its key are computed once (for imported frames the key hashes the
    whole archive).
    """
    path = plume_path(scenario, plumes_dir)
    config = plume_config(scenario)
    key = _key_of(config)
    stored_key = read_key(path) if path.exists() else None
    if not force and stored_key == key:
        peak = intact_peak_cached(path)
        if peak is not None:
            _warn_if_implausible(scenario, peak)  # on every use, not only when made
            return path, True
        warnings.warn(f"{path}: the cached plume is damaged; recomputing it", stacklevel=2)
    elif not force and stored_key is not None:  # one file per name: say what is replaced
        warnings.warn(f"{path}: holds the plume of other settings of scenario "
                      f"{scenario.name!r}; recomputing it for these (it is replaced once the "
                      "new one is complete)",
                      stacklevel=2)
    token = _TARGET.set(path)
    try:
        field = compute_plume(scenario)
    finally:
        _TARGET.reset(token)
    peak = write_plume(path, field, config=config, key=key, solver=scenario.plume.solver)
    _warn_if_implausible(scenario, peak)
    return path, False


def downstream_edge_m(scenario: Scenario) -> float:
    """Distance (m) from the source to the workspace edge along the flow (at the source, at
    plume time 0 for a current that varies; inf when it is still there)."""
    sx, sy = scenario.source.position
    if scenario.flow.is_uniform_constant:
        vx, vy = scenario.flow.velocity
    else:
        from sourcetrack.site import load_site

        u, v = load_site(scenario).flow.velocity_m_s(0.0, sx, sy)
        vx, vy = float(u), float(v)
    speed = math.hypot(vx, vy)
    if speed <= 0.0:
        return math.inf
    ux, uy = vx / speed, vy / speed
    hx, hy = scenario.workspace.half
    out = math.inf
    for s, u, h in ((sx, ux, hx), (sy, uy, hy)):
        if u > 0:
            out = min(out, (h - s) / u)
        elif u < 0:
            out = min(out, (-h - s) / u)
    return out


def _warn_if_implausible(scenario: Scenario, peak: float) -> None:
    """One-line warnings for a plume no trial could use (said whenever it is made or reused)."""
    downstream = downstream_edge_m(scenario)
    if downstream < 2 * scenario.workspace.cell:
        warnings.warn(f"{scenario.name}: source.position is {downstream:.1f} m from the "
                      "workspace edge downstream: its plume leaves the domain at once",
                      stacklevel=3)
    threshold = scenario.sonde.threshold
    if peak < threshold:
        warnings.warn(f"{scenario.name}: the plume never reaches sonde.threshold "
                      f"({peak:.3g} < {threshold:g} kg/m³): no trial can get a hit", stacklevel=3)


def ensure_plume(
    scenario: Scenario, plumes_dir: str | os.PathLike[str], force: bool = False
) -> Path:
    """Reuse ``plumes_dir/<name>.h5`` when its key matches, else compute and write it."""
    return ensure_plume_status(scenario, plumes_dir, force)[0]
