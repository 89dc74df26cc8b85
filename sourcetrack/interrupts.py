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
import sys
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


_REQUESTED = [False]  # a Ctrl-C arrived since remember_interrupts()


def remember_interrupts() -> None:
    """From now on a Ctrl-C raises KeyboardInterrupt as usual and is also remembered, so that
    one Python swallows (raised inside a weakref callback or a ``__del__`` during garbage
    collection, it is printed as "Exception ignored in ..." and the work goes on) is raised
    again at the study's next safe point (``raise_if_interrupted``)."""
    _REQUESTED[0] = False
    if threading.current_thread() is not threading.main_thread():
        return

    def on_sigint(signum, frame) -> None:
        _REQUESTED[0] = True
        signal.default_int_handler(signum, frame)

    signal.signal(signal.SIGINT, on_sigint)
    previous = sys.unraisablehook
    if getattr(previous, "_remembers_interrupts", False):
        return

    def quiet_interrupts(unraisable) -> None:
        # remembered above and raised at the next safe point: no "Exception ignored" traceback
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            return
        previous(unraisable)

    quiet_interrupts._remembers_interrupts = True  # type: ignore[attr-defined]
    sys.unraisablehook = quiet_interrupts


def raise_if_interrupted() -> None:
    """Raise KeyboardInterrupt if a Ctrl-C arrived (see ``remember_interrupts``)."""
    if _REQUESTED[0]:
        raise KeyboardInterrupt


def ignore_interrupts_from_now() -> None:
    """The work is done and saved; what is left is shutting down (loky joins its threads and
    stops its workers at exit, for up to seconds). A Ctrl-C then would only turn a finished run
    into a traceback ("Exception ignored in threading") or a death by the signal, so it is
    ignored for the rest of the process (Python leaves an ignored signal ignored at exit)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
