"""Ctrl-C while numba compiles: held until the compiler is done, then raised; and a Ctrl-C
after a command's work is saved: nothing is left to stop.

numba runs parts of its compiler through C callbacks, and a KeyboardInterrupt raised inside
one is printed and ignored ("Exception ignored on calling ctypes callback"); the command then
goes on, or fails later on a half-built library. Code that may compile runs inside
``held_interrupts()``: a Ctrl-C meanwhile is recorded, and raised as KeyboardInterrupt at the
next ``check()`` or when the block ends, outside the compiler.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager


class HeldInterrupts:
    def __init__(self) -> None:
        self.pending = False

    def check(self) -> None:
        """Raise the held Ctrl-C now (call it where stopping is safe)."""
        if self.pending:
            self.pending = False
            raise KeyboardInterrupt


@contextmanager
def held_interrupts(drop: bool = False) -> Iterator[HeldInterrupts]:
    """Record a Ctrl-C in the block and raise it when the block ends (``drop``: forget it, for
    clean-up after the work is saved)."""
    held = HeldInterrupts()
    if threading.current_thread() is not threading.main_thread():
        yield held  # signals reach the main thread only: nothing to hold here
        return

    def record(signum, frame) -> None:
        held.pending = True

    previous = signal.signal(signal.SIGINT, record)
    try:
        yield held
    finally:
        signal.signal(signal.SIGINT, previous)
    if not drop:
        held.check()


def ignore_interrupts_from_now() -> None:
    """The work is done and saved; what is left is shutting down (loky joins its threads and
    stops its workers at exit, for up to seconds). A Ctrl-C then would only turn a finished run
    into a traceback ("Exception ignored in threading") or a death by the signal, so it is
    ignored for the rest of the process (Python leaves an ignored signal ignored at exit)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
