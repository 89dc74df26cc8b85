"""Write-then-rename helpers so a killed run never leaves a half-written file."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path next to ``target``; rename it over ``target`` on success.

    On any exception the temporary file is removed and ``target`` is left as it was.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp",
                                        dir=target.parent)
    except OSError as exc:
        raise _naming(exc, target) from None
    os.close(fd)
    tmp = Path(tmp_name)
    # mkstemp makes the file private (0600); give it the permissions a plain open() would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        yield tmp
        try:
            os.replace(tmp, target)
        except OSError as exc:  # e.g. an immutable target: the user's file, not our temp name
            raise _naming(exc, target) from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def _naming(exc: OSError, target: Path) -> OSError:
    """The same error, naming the file the user knows rather than a temporary one."""
    return type(exc)(exc.errno, exc.strerror, str(target))


def write_bytes_atomic(target: str | os.PathLike[str], data: bytes,
                       durable: bool = True) -> None:
    """Write ``data`` to ``target`` atomically (fsync, then rename). ``durable=False`` skips
    the fsync: still whole or absent if the process dies, but after a crash of the machine
    itself the file may be empty; for files whose readers treat that as missing (a study's
    trial records: the trial is rerun), where an fsync per file would cost more than the
    file (about 1 ms each, blocking the study's dispatch)."""
    with atomic_path(target) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
            if durable:
                fh.flush()
                os.fsync(fh.fileno())


def write_text_atomic(target: str | os.PathLike[str], text: str, durable: bool = True) -> None:
    """Write ``text`` (UTF-8) to ``target`` atomically (fsync unless not ``durable``, then
    rename)."""
    write_bytes_atomic(target, text.encode("utf-8"), durable)
