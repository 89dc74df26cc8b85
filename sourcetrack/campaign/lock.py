"""One ``compare`` per study directory: a lock file, with stale locks detected.

``DIR/.lock`` holds the owner's host, pid and start time. A second run finds it and stops with
one line naming the owner; a lock left by a process that no longer exists on this host (a
``kill -9``, a crash) is stale and taken over. A lock from another host cannot be checked, so it
is refused with the command to remove it.
"""

from __future__ import annotations

import json
import os
import socket
import tempfile
from datetime import UTC, datetime
from pathlib import Path
from types import TracebackType

from sourcetrack.errors import InputError

LOCK_NAME = ".lock"


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this machine (a zombie counts; another user's too)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


class StudyLock:
    def __init__(self, out_dir: Path) -> None:
        self.path = Path(out_dir) / LOCK_NAME
        self.held = False

    def acquire(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        me = {"host": socket.gethostname(), "pid": os.getpid(),
              "started_utc": datetime.now(UTC).isoformat(timespec="seconds")}
        for _ in range(2):
            if self._publish(me):
                self.held = True
                return
            self._refuse_or_clear()
        raise InputError("could not take the study lock", path=str(self.path))

    def _publish(self, me: dict[str, object]) -> bool:
        """Create the lock with its content in one step (a hard link of a written temp file):
        a second run that starts in the same instant never reads a lock still empty."""
        fd, tmp = tempfile.mkstemp(prefix=".lock.", suffix=".tmp", dir=self.path.parent)
        try:
            with os.fdopen(fd, "w") as fh:
                json.dump(me, fh)
            try:
                os.link(tmp, self.path)
            except FileExistsError:
                return False
            except OSError:  # a file system without hard links: create, then fill
                try:
                    lock_fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
                except FileExistsError:
                    return False
                with os.fdopen(lock_fd, "w") as fh:
                    json.dump(me, fh)
            return True
        finally:
            os.unlink(tmp)

    def _refuse_or_clear(self) -> None:
        try:
            owner = json.loads(self.path.read_text())
            host, pid = str(owner["host"]), int(owner["pid"])
        except (OSError, ValueError, KeyError, TypeError):
            owner, host, pid = {}, "", -1
        if host == socket.gethostname() and pid > 0 and not pid_alive(pid):
            self.path.unlink(missing_ok=True)  # stale: its process is gone
            return
        since = f", since {owner['started_utc']}" if owner.get("started_utc") else ""
        if host and host != socket.gethostname():
            who = f" (pid {pid} on {host}{since})"
        elif pid > 0:
            who = f" (pid {pid}{since})"
        else:
            who = " (its lock file does not say which)"
        raise InputError(
            f"another compare or sweep{who} is using this directory; wait for it, or remove "
            f"{self.path} if it is not running",
            path=str(self.path.parent),
        )

    def release(self) -> None:
        if self.held:
            self.path.unlink(missing_ok=True)
            self.held = False

    def __enter__(self) -> StudyLock:
        self.acquire()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.release()
