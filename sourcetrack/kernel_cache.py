"""numba's on-disk cache of the package's kernels, dropped when any compiled module changes.

numba checks a cached function only against the file it is defined in. A kernel that calls a
kernel of another module keeps its cached machine code, the old callee compiled into it, after
only that other module changed (a ``git pull`` that edits the callee's file): it would run the
old code, silently. So at import the package hashes every one of its modules that uses numba,
and when the hash differs from the one recorded beside the cache it deletes the package's
cache files first; numba then compiles them again, once.

Where numba keeps them: in ``__pycache__`` beside each source file, or under
``NUMBA_CACHE_DIR`` when that is set (in a directory per source directory, named after it;
``cache_files``). Not reached: numba's user-wide cache, which it uses when ``__pycache__`` is
not writable (a read-only install); set ``NUMBA_CACHE_DIR`` there. Costs ≈ 3 ms per process
(reading the modules).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
SUFFIXES = (".nbi", ".nbc")  # numba's index and data files


def _sources(package: Path) -> list[tuple[str, Path]]:
    """(relative path, path) of the package's modules, in a fixed order."""
    out = []
    for root, dirs, files in os.walk(package):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for f in sorted(files):
            if f.endswith(".py"):
                p = Path(root, f)
                out.append((p.relative_to(package).as_posix(), p))
    return out


def _stat_hash(sources: list[tuple[str, Path]]) -> str:
    """Hash of the modules' paths, sizes and modification times: when it is unchanged the
    contents need not be read again (≈ 1 ms instead of ≈ 4)."""
    h = hashlib.sha256()
    for rel, path in sources:
        st = path.stat()
        h.update(f"{rel}\0{st.st_size}\0{st.st_mtime_ns}\0".encode())
    return h.hexdigest()


def kernel_sources_hash(
    package: Path = PACKAGE, sources: list[tuple[str, Path]] | None = None
) -> str:
    """SHA-256 of every module of ``package`` (``sources``: its ``_sources``, if at hand) that
    mentions numba (path and contents)."""
    h = hashlib.sha256()
    for rel, path in _sources(package) if sources is None else sources:
        data = path.read_bytes()
        if b"numba" in data:
            h.update(rel.encode() + b"\0" + data + b"\0")
    return h.hexdigest()


def cache_files(package: Path = PACKAGE, suffixes: tuple[str, ...] = SUFFIXES) -> list[Path]:
    """numba's cache files of ``package``'s kernels, where numba keeps them (see above)."""
    cache = os.environ.get("NUMBA_CACHE_DIR")
    if not cache:
        return sorted(p for p in package.rglob("__pycache__/*") if p.suffix in suffixes)
    import re

    numba_dir = re.compile(r"^(?P<name>.+)_[0-9a-f]{40}$")  # <source dir>_<sha1 of its path>
    names = {package.name} | {d.name for d in package.rglob("*") if d.is_dir()}
    root = Path(cache)
    out = []
    for p in root.rglob("*"):
        if p.suffix not in suffixes:
            continue
        m = numba_dir.match(p.parent.name)
        if (m and m["name"] in names) or package.name in p.relative_to(root).parts[:-1]:
            out.append(p)  # (the second: older numba versions mirror the source path)
    return sorted(out)


def _key_file(package: Path) -> Path:
    cache = os.environ.get("NUMBA_CACHE_DIR")
    if not cache:
        return package / "__pycache__" / "kernels.sha256"
    where = hashlib.sha1(str(package).encode()).hexdigest()[:12]
    return Path(cache) / f"{package.name}-{where}.kernels.sha256"


def drop_stale_kernel_caches(package: Path = PACKAGE) -> bool:
    """Delete ``package``'s numba cache files if its compiled modules changed since they were
    recorded (or nothing was recorded); returns whether it did. Never raises: without a
    writable cache numba compiles in memory anyway."""
    try:
        marker = _key_file(package)
        try:
            recorded = marker.read_text(encoding="ascii").split()
        except (OSError, UnicodeDecodeError):
            recorded = []
        sources = _sources(package)
        stats = _stat_hash(sources)
        if recorded[1:] == [stats]:
            return False
        key = kernel_sources_hash(package, sources)
        dropped = recorded[:1] != [key]
        if dropped:
            for p in cache_files(package):
                p.unlink(missing_ok=True)
        from sourcetrack.atomic import write_text_atomic  # here: tempfile costs ≈ 8 ms to import

        write_text_atomic(marker, f"{key} {stats}\n", durable=False)
        return dropped
    except OSError:
        return False
