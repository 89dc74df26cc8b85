"""Write-then-rename: a failed write names the user's file, never the temporary one."""

from __future__ import annotations

import os

import pytest

from sourcetrack.atomic import write_text_atomic


def test_a_target_that_cannot_be_replaced_is_named_and_nothing_is_left(tmp_path):
    target = tmp_path / "trials.csv"
    target.mkdir()  # a real failure of the rename: a file cannot replace a directory
    (target / "keep").write_text("x")
    with pytest.raises(OSError) as exc:
        write_text_atomic(target, "a,b\n")
    assert exc.value.filename == str(target) and ".tmp" not in str(exc.value)
    assert sorted(os.listdir(tmp_path)) == ["trials.csv"]
    assert (target / "keep").read_text() == "x"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes in a read-only directory")
def test_a_directory_that_cannot_be_written_is_named_by_the_target(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(PermissionError) as exc:
            write_text_atomic(ro / "study.json", "{}")
        assert exc.value.filename == str(ro / "study.json")
    finally:
        ro.chmod(0o700)


@pytest.mark.parametrize("durable", [True, False])
def test_durable_writes_fsync_and_the_others_do_not(tmp_path, monkeypatch, durable):
    synced = []
    monkeypatch.setattr(os, "fsync", lambda fd: synced.append(fd))
    write_text_atomic(tmp_path / "f.json", "{}", durable=durable)
    assert (tmp_path / "f.json").read_text() == "{}"
    assert bool(synced) == durable
    assert os.listdir(tmp_path) == ["f.json"]
