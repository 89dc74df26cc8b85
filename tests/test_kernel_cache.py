"""numba's cache of the package's kernels follows edits of *any* compiled module.

numba checks a cached kernel only against its own file, so a caller in an unchanged module
would keep running an edited callee's old code; ``kernel_cache`` drops the package's cache
when a compiled module changes. Checked on a two-module package in a subprocess, the way a
``git pull`` that edits only the callee's module would meet it.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from sourcetrack.kernel_cache import cache_files, drop_stale_kernel_caches, kernel_sources_hash

REPO = Path(__file__).resolve().parents[1]
CALLEE = "from numba import njit\n\n\n@njit(cache=True)\ndef f():\n    return {value}\n"
CALLER = (
    "from numba import njit\n\nfrom kpkg.a import f\n\n\n"
    "@njit(cache=True)\ndef g():\n    return f() + 1\n"
)
INIT = (
    "from pathlib import Path\n\nfrom sourcetrack.kernel_cache import drop_stale_kernel_caches\n\n"
    "if {guard}:\n    drop_stale_kernel_caches(Path(__file__).parent)\n"
)


def make_package(root: Path, guard: bool) -> Path:
    pkg = root / "kpkg"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text(INIT.format(guard=guard))
    (pkg / "a.py").write_text(CALLEE.format(value=1))
    (pkg / "b.py").write_text(CALLER)
    return pkg


def call_g(root: Path, env: dict) -> int:
    out = subprocess.run(
        [sys.executable, "-c", "import kpkg.b; print(kpkg.b.g())"], cwd=root, env=env,
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    return int(out.stdout.split()[-1])


@pytest.mark.parametrize("where", ["pycache", "NUMBA_CACHE_DIR"])
def test_a_callers_cached_kernel_follows_an_edit_of_its_callees_module(tmp_path, where) -> None:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    results = {}
    for guard in (True, False):
        root = tmp_path / f"guard-{guard}"
        pkg = make_package(root, guard)
        if where == "NUMBA_CACHE_DIR":
            env["NUMBA_CACHE_DIR"] = str(root / "numba")
        first = call_g(root, env)
        (pkg / "a.py").write_text(CALLEE.format(value=10))  # only the callee's module changes
        results[guard] = (first, call_g(root, env), call_g(root, env))
        if guard and where == "pycache":
            assert cache_files(pkg)  # numba cached the kernels again after the drop
    assert results[True] == (2, 11, 11)
    # Without the guard numba serves the caller's stale code (if this starts failing, numba
    # has learnt to follow dependencies and the guard could go).
    assert results[False] == (2, 2, 2)


def test_the_hash_covers_the_compiled_modules_only(tmp_path) -> None:
    pkg = make_package(tmp_path, True)
    (pkg / "notes.py").write_text("TEXT = 'no kernels here'\n")
    before = kernel_sources_hash(pkg)
    (pkg / "notes.py").write_text("TEXT = 'still none'\n")
    assert kernel_sources_hash(pkg) == before
    (pkg / "a.py").write_text(CALLEE.format(value=2))
    assert kernel_sources_hash(pkg) != before


def test_drop_deletes_only_when_the_modules_changed(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    pkg = make_package(tmp_path, True)
    cache = pkg / "__pycache__"
    cache.mkdir()
    index, data, pyc = cache / "a.f-5.py311.nbi", cache / "a.f-5.py311.0.nbc", cache / "a.pyc"
    for p in (index, data, pyc):
        p.write_bytes(b"x")
    assert drop_stale_kernel_caches(pkg)  # nothing recorded yet: dropped
    assert not index.exists() and not data.exists() and pyc.exists()
    index.write_bytes(b"x")
    assert not drop_stale_kernel_caches(pkg) and index.exists()  # unchanged: kept
    os.utime(pkg / "a.py", ns=(1, 1))  # touched, not changed: kept (the contents are read)
    assert not drop_stale_kernel_caches(pkg) and index.exists()
    (pkg / "b.py").write_text(CALLER + "\n")
    assert drop_stale_kernel_caches(pkg) and not index.exists()
