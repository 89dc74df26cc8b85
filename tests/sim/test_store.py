"""Plume files: layout, content-keyed cache, atomic writes."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings

import h5py
import numpy as np
import pytest
import yaml

from sourcetrack.config import parse_scenario
from sourcetrack.errors import InputError
from sourcetrack.sim import store

SMALL = {
    "name": "small",
    "workspace": {"size": [100.0, 50.0], "cell": 5.0},
    "source": {"position": [-20.0, 0.0], "rate": 10.0},
    "flow": {"velocity": [1.0, 0.2]},
    "plume": {"eddy_diffusivity": 0.5, "resolution": 2.5, "duration": 20.0,
              "output_interval": 1.0},
    "starts": [[0.0, 0.0]],
}


def _sc(**changes):
    data = json.loads(json.dumps(SMALL))
    for dotted, value in changes.items():
        node = data
        *head, last = dotted.split("__")
        for k in head:
            node = node.setdefault(k, {})
        node[last] = value
    return parse_scenario(data)


def test_layout_and_attributes(tmp_path):
    sc = _sc()
    path = store.ensure_plume(sc, tmp_path)
    with h5py.File(path) as h5:
        c = h5["concentration"]
        assert c.dtype == np.float32 and c.shape == (21, 20, 40)
        assert c.chunks == (1, 20, 40) and "32001" in c._filters  # Blosc
        assert h5.attrs["compression"].startswith("blosc:lz4")
        assert h5["t"][0] == 0.0 and h5["t"][-1] == 20.0
        assert h5["x"][0] == pytest.approx(-48.75) and h5["y"][-1] == pytest.approx(23.75)
        cfg = json.loads(h5.attrs["config"])
        assert cfg["plume"]["eddy_diffusivity"] == 0.5
        assert h5.attrs["key"] == store.plume_key(sc)
        assert h5.attrs["solver"] == "fv" and h5.attrs["sourcetrack_version"]
    field = store.load_plume(path)
    assert field.concentration.min() >= 0.0
    # Mass in the layer: concentration × cell area × depth, all released (nothing left yet).
    mass = field.concentration[-1].sum(dtype=np.float64) * 2.5 * 2.5 * 1.0
    assert mass == pytest.approx(10.0 * 20.0, rel=1e-5)


def test_cache_reused_and_invalidated(tmp_path):
    sc = _sc()
    path = store.ensure_plume(sc, tmp_path)
    mtime = path.stat().st_mtime_ns
    assert store.is_cached(sc, tmp_path)
    store.ensure_plume(sc, tmp_path)
    assert path.stat().st_mtime_ns == mtime  # reused
    for change in [
        {"plume__eddy_diffusivity": 0.6},
        {"plume__depth": 2.0},
        {"source__rate": 11.0},
        {"source__position": [-15.0, 0.0]},
        {"flow__velocity": [1.0, 0.4]},
        {"plume__resolution": 1.25},
        {"plume__duration": 21.0},
        {"plume__limiter": "upwind"},
        {"plume__scheme": "strang"},
    ]:
        assert not store.is_cached(_sc(**change), tmp_path), change
    # Fields that do not determine the plume keep the cache.
    for change in [{"starts": [[10.0, 0.0]]}, {"sonde__threshold": 0.2}]:
        assert store.is_cached(_sc(**change), tmp_path), change
    store.ensure_plume(sc, tmp_path, force=True)
    assert path.stat().st_mtime_ns != mtime


def test_reusable_only_when_the_key_matches_and_the_file_verified_since_it_changed(tmp_path):
    """``reusable``: what a study checks itself (a few ms) instead of on a worker; a file that
    would be verified in full (0.2 s) or made is not."""
    sc = _sc()
    assert not store.reusable(sc, tmp_path)  # no file
    path = store.ensure_plume(sc, tmp_path)
    assert not store.reusable(sc, tmp_path)  # made: its first reuse verifies it in full
    store.ensure_plume(sc, tmp_path)
    assert store.reusable(sc, tmp_path)
    assert not store.reusable(_sc(plume__depth=2.0), tmp_path)  # another key
    stamp = store.verified_stamp(path)
    stamp.unlink()
    assert not store.reusable(sc, tmp_path)  # never verified: ensure reads it in full
    store.ensure_plume(sc, tmp_path)
    assert stamp.exists() and store.reusable(sc, tmp_path)
    path.touch()  # changed since: verified again, in full, by ensure
    assert not store.reusable(sc, tmp_path)


def test_killed_write_leaves_no_file(tmp_path, monkeypatch):
    sc = _sc()
    old = store.ensure_plume(sc, tmp_path)
    before = old.read_bytes()

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(h5py.File, "create_dataset", boom, raising=False)
    monkeypatch.setattr(h5py.Group, "create_dataset", boom)
    with pytest.raises(KeyboardInterrupt):
        store.ensure_plume(sc, tmp_path, force=True)
    assert old.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["small.h5"]


def test_cli_simulate_reports_cache(tmp_path):
    scen = tmp_path / "small.yaml"
    scen.write_text(yaml.safe_dump(SMALL))
    cmd = [sys.executable, "-m", "sourcetrack.cli", "simulate", str(scen), "--out",
           str(tmp_path / "p")]
    first = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert first.returncode == 0, first.stderr
    assert "computed" in first.stdout
    second = subprocess.run([*cmd, "--plot"], capture_output=True, text=True, timeout=300)
    assert second.returncode == 0, second.stderr
    assert "cached" in second.stdout
    assert (tmp_path / "p" / "small.png").stat().st_size > 1000


def test_a_damaged_cache_is_recomputed_not_reused(tmp_path):
    import warnings as _w

    from sourcetrack.config import load_scenario
    from sourcetrack.sim.store import ensure_plume_status, load_plume
    from tests.conftest import SCENARIOS

    sc = load_scenario(SCENARIOS / "b.yaml")
    path, cached = ensure_plume_status(sc, tmp_path)
    assert not cached
    good = load_plume(path).concentration.copy()
    raw = bytearray(path.read_bytes())
    mid = len(raw) // 2
    raw[mid:mid + 4096] = bytes(4096)  # 4 KB overwritten in the middle
    path.write_bytes(bytes(raw))
    with _w.catch_warnings(record=True) as caught:
        _w.simplefilter("always")
        path2, cached = ensure_plume_status(sc, tmp_path)
    assert not cached and any("damaged" in str(w.message) for w in caught)
    assert (load_plume(path2).concentration == good).all()
    assert ensure_plume_status(sc, tmp_path)[1]  # intact now: reused


def test_an_overflowing_plume_is_refused_and_nothing_is_written(tmp_path, monkeypatch):
    with pytest.raises(InputError, match="not a physical release") as err:
        _sc(plume__depth=1e-300)  # refused before anything is solved
    assert err.value.field == "plume.depth"
    # and should a backend still produce a non-finite field, it is not stored
    from sourcetrack.sim import backends

    real_build = backends.FiniteVolume.build

    def overflowing(self, scenario, rng):
        field = real_build(self, scenario, rng)
        field.concentration[3, 2, 1] = np.inf
        return field

    monkeypatch.setattr(backends.FiniteVolume, "build", overflowing)
    with pytest.raises(InputError, match="float32 range") as err:
        store.ensure_plume(_sc(), tmp_path)
    assert err.value.field == "source.rate"
    assert not list(tmp_path.iterdir())


def test_a_plume_below_the_threshold_everywhere_is_warned_about(tmp_path):
    sc = _sc(source__rate=1e-6)
    with pytest.warns(UserWarning, match="never reaches sonde.threshold"):
        store.ensure_plume(sc, tmp_path)
    with pytest.warns(UserWarning, match="never reaches sonde.threshold"):
        store.ensure_plume(sc, tmp_path)  # reused from the cache: said again
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        store.ensure_plume(_sc(plume__duration=19.0), tmp_path / "ok")  # a normal plume: silent


def test_a_cached_plume_from_before_the_peak_attribute_is_still_checked(tmp_path):
    """Plumes written before ``max_concentration`` was stored (results/plumes has them): the
    peak comes from the data the integrity check reads, and the warning is said on reuse."""
    sc = _sc(source__rate=1e-6)
    with pytest.warns(UserWarning, match="never reaches sonde.threshold"):
        path = store.ensure_plume(sc, tmp_path)
    with h5py.File(path, "r+") as h5:
        peak = float(h5.attrs["max_concentration"])
        del h5.attrs["max_concentration"]
    with pytest.warns(UserWarning, match="never reaches sonde.threshold") as said:
        assert store.ensure_plume_status(sc, tmp_path) == (path, True)
    assert f"({peak:.3g} <" in str(said[0].message)
    assert store.intact_peak(path) == pytest.approx(peak)


def test_a_source_at_the_downstream_edge_is_warned_about(tmp_path):
    sc = _sc(source__position=[48.0, 0.0])  # flow (1, 0.2): the edge is 2 m downstream
    assert store.downstream_edge_m(sc) == pytest.approx(2.0 / (1 / (1 + 0.04) ** 0.5))
    with pytest.warns(UserWarning, match="leaves the domain at once"):
        store.ensure_plume(sc, tmp_path)
    with pytest.warns(UserWarning, match="leaves the domain at once"):
        assert store.ensure_plume_status(sc, tmp_path)[1]  # cached: said again
    assert store.downstream_edge_m(_sc()) == pytest.approx(70.0 * (1 + 0.04) ** 0.5)


def _legacy_gzip_file(path, field, key, config):
    """A plume file as the writer made it before the Blosc codec (gzip 1 + shuffle, no codec
    attributes)."""
    import hashlib

    nt, ny, nx = field.concentration.shape
    with h5py.File(path, "w") as h5:
        h5.create_dataset("concentration", data=field.concentration, chunks=(1, ny, nx),
                          compression="gzip", compression_opts=1, shuffle=True)
        for name in ("t", "x", "y"):
            h5.create_dataset(name, data=getattr(field, name))
        h5.attrs["config"] = json.dumps(config, sort_keys=True)
        h5.attrs["key"] = key
        h5.attrs["data_sha256"] = hashlib.sha256(field.concentration).hexdigest()
        h5.attrs["max_concentration"] = float(field.concentration.max())
        h5.attrs["solver"] = "fv"
        h5.attrs["sourcetrack_version"] = "0.1.0"
        h5.attrs["units"] = "concentration: kg/m^3; t: s; x, y: m (local frame)"


def test_a_written_plume_reads_back_bit_identical_and_names_its_codec(tmp_path):
    sc = _sc()
    field = store.compute_plume(sc)
    path = tmp_path / "small.h5"
    store.write_plume(path, field, config=store.plume_config(sc), key=store.plume_key(sc),
                      solver="fv")
    back = store.load_plume(path)
    want = np.asarray(field.concentration, dtype=np.float32)
    assert back.concentration.dtype == np.float32
    assert back.concentration.tobytes() == want.tobytes()  # bit for bit, signed zeros too
    for name in ("t", "x", "y"):
        assert np.array_equal(getattr(back, name), getattr(field, name))
    assert back.attrs["compression"] == "blosc:lz4 level 5, byte shuffle (HDF5 filter 32001)"
    assert "hdf5plugin" in back.attrs["reader_requires"]
    assert store.is_intact(path)


def test_the_codec_does_not_change_the_content_key_or_the_data(tmp_path):
    sc = _sc()
    field = store.compute_plume(sc)
    kw = dict(config=store.plume_config(sc), key=store.plume_key(sc), solver="fv")
    store.write_plume(tmp_path / "b.h5", field, **kw)
    store.write_plume(tmp_path / "g.h5", field, codec="gzip", **kw)
    with h5py.File(tmp_path / "b.h5") as b, h5py.File(tmp_path / "g.h5") as g:
        assert g["concentration"].compression == "gzip"
        assert g.attrs["reader_requires"] == "any HDF5 reader (e.g. h5py)"
        for name in ("key", "data_sha256", "config", "max_concentration"):
            assert b.attrs[name] == g.attrs[name], name
        assert b["concentration"][...].tobytes() == g["concentration"][...].tobytes()


def test_an_old_gzip_cache_is_still_read_verified_and_reused(tmp_path):
    sc = _sc()
    field = store.compute_plume(sc)
    path = store.plume_path(sc, tmp_path)
    _legacy_gzip_file(path, field, store.plume_key(sc), store.plume_config(sc))
    mtime = path.stat().st_mtime_ns
    assert store.is_intact(path)
    path2, cached = store.ensure_plume_status(sc, tmp_path)
    assert cached and path2.stat().st_mtime_ns == mtime  # same key: not rewritten
    assert store.load_plume(path).concentration.tobytes() == field.concentration.tobytes()
    # its stored SHA-256 is still checked
    with h5py.File(path, "r+") as h5:
        h5["concentration"][3, 5, 5] += 1.0
    assert not store.is_intact(path)


def test_without_hdf5plugin_writes_fall_back_to_gzip_with_one_warning(tmp_path, monkeypatch):
    monkeypatch.setattr(store, "_hdf5plugin", lambda: None)
    sc = _sc()
    with pytest.warns(UserWarning, match="hdf5plugin is not installed") as caught:
        path = store.ensure_plume(sc, tmp_path)
    assert len([w for w in caught if "hdf5plugin" in str(w.message)]) == 1
    with h5py.File(path) as h5:
        assert h5["concentration"].compression == "gzip"
        assert h5.attrs["compression"].startswith("gzip")
    assert store.is_intact(path)


def test_reading_blosc_without_hdf5plugin_fails_with_one_clear_line(tmp_path, monkeypatch):
    path = store.ensure_plume(_sc(), tmp_path)
    monkeypatch.setattr(store, "_hdf5plugin", lambda: None)
    real = h5py.h5z.filter_avail
    monkeypatch.setattr(h5py.h5z, "filter_avail", lambda code: code != 32001 and real(code))
    for read in (store.load_plume, store.is_intact):
        with pytest.raises(InputError, match="needs hdf5plugin") as err:
            read(path)
        assert "\n" not in str(err.value)


def test_a_reader_without_sourcetrack_needs_only_h5py_and_hdf5plugin(tmp_path):
    path = store.ensure_plume(_sc(), tmp_path)
    code = (
        "import hashlib, sys, h5py, hdf5plugin\n"
        "with h5py.File(sys.argv[1]) as h5:\n"
        "    c = h5['concentration'][...]\n"
        "    assert hashlib.sha256(c).hexdigest() == h5.attrs['data_sha256']\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-I", "-c", code, str(path)], capture_output=True,
                         text=True, timeout=120, cwd=tmp_path)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_plume_file_reads_in_xarray_with_named_dimensions(tmp_path):
    """xarray + h5netcdf open a written (Blosc) plume as is: dims t, y, x, coordinates and
    units; the values are the file's."""
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    import hdf5plugin  # noqa: F401  (registers the Blosc filter with HDF5)

    sc = _sc()
    path = store.ensure_plume(sc, tmp_path)
    field = store.load_plume(path)
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        c = ds["concentration"]
        assert c.dims == ("t", "y", "x") and c.shape == field.concentration.shape
        assert c.dtype == np.float32 and c.attrs["units"] == "kg m-3"
        for name, values in (("t", field.t), ("y", field.y), ("x", field.x)):
            assert name in ds.coords and ds[name].dims == (name,)
            assert ds[name].dtype == np.float64  # plain seconds, not decoded as timedelta
            np.testing.assert_array_equal(ds[name].to_numpy(), values)
        assert ds["t"].attrs["units"] == "s"
        assert ds["x"].attrs["units"] == ds["y"].attrs["units"] == "m"
        np.testing.assert_array_equal(c.to_numpy(), field.concentration)
        # a point by label is the frame's cell
        k, j, i = 7, 3, 11
        assert float(c.sel(t=field.t[k], y=field.y[j], x=field.x[i])) == \
            field.concentration[k, j, i]
    # the scales change neither the key nor the data digest
    with h5py.File(path) as h5:
        assert h5.attrs["key"] == store.plume_key(sc)
        assert store.is_intact(path)


def test_plume_file_gzip_reads_in_xarray_too(tmp_path):
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    sc = _sc()
    field = store.compute_plume(sc)
    path = tmp_path / "g.h5"
    store.write_plume(path, field, config=store.plume_config(sc), key="k", solver="fv",
                      codec="gzip")
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        assert ds["concentration"].dims == ("t", "y", "x")
        np.testing.assert_array_equal(ds["concentration"].to_numpy(), field.concentration)


def test_a_verified_plume_is_not_hashed_again_until_the_file_changes(tmp_path, monkeypatch):
    sc = _sc()
    path, cached = store.ensure_plume_status(sc, tmp_path)
    assert not cached
    assert store.ensure_plume_status(sc, tmp_path)[1]  # verified in full, stamp written
    assert store.verified_stamp(path).is_file()
    calls = []
    real = store.intact_peak
    monkeypatch.setattr(store, "intact_peak", lambda p: calls.append(p) or real(p))
    assert store.ensure_plume_status(sc, tmp_path)[1]
    assert calls == []  # same file: the stamp stands for the verification
    raw = bytearray(path.read_bytes())  # damaged in place, same size and inode
    mid = len(raw) // 2
    raw[mid:mid + 2048] = bytes(2048)
    path.write_bytes(bytes(raw))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _, cached = store.ensure_plume_status(sc, tmp_path)
    assert calls == [path]  # changed: verified again, found damaged, recomputed
    assert not cached and any("damaged" in str(w.message) for w in caught)
