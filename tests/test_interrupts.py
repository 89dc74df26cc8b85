"""A Ctrl-C inside ``held_interrupts`` waits for the next check (or the block's end)."""

from __future__ import annotations

import os
import signal

import pytest

from sourcetrack.interrupts import held_interrupts


def test_a_held_ctrl_c_is_raised_at_the_next_check():
    reached = []
    with pytest.raises(KeyboardInterrupt), held_interrupts() as held:
        os.kill(os.getpid(), signal.SIGINT)  # as if numba were compiling now
        reached.append("after the signal")
        held.check()
        reached.append("after the check")
    assert reached == ["after the signal"]


def test_a_held_ctrl_c_is_raised_when_the_block_ends_and_the_handler_is_restored():
    before = signal.getsignal(signal.SIGINT)
    with pytest.raises(KeyboardInterrupt), held_interrupts():
        os.kill(os.getpid(), signal.SIGINT)
    assert signal.getsignal(signal.SIGINT) is before
    with held_interrupts() as held:  # nothing pending: nothing raised
        held.check()


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_a_ctrl_c_python_swallows_in_a_weakref_callback_is_raised_at_the_next_check():
    """A KeyboardInterrupt raised inside a garbage collector's callback is printed as
    "Exception ignored" and lost; a study would run on and exit 0. Remembered, it is raised at
    the study's next safe point (the CLI remembers from its start)."""
    import os
    import signal
    import sys
    import time
    import weakref

    from sourcetrack import interrupts

    previous = signal.getsignal(signal.SIGINT)
    hook = sys.unraisablehook
    interrupts.remember_interrupts()
    try:
        interrupts.raise_if_interrupted()  # nothing yet

        class Obj:
            pass

        def on_collect(_ref) -> None:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.2)  # the handler runs here, inside the callback: swallowed

        obj = Obj()
        ref = weakref.ref(obj, on_collect)
        del obj  # the callback runs now; its KeyboardInterrupt does not reach this frame
        assert ref() is None
        with pytest.raises(KeyboardInterrupt):
            interrupts.raise_if_interrupted()
    finally:
        signal.signal(signal.SIGINT, previous)
        sys.unraisablehook = hook
        interrupts._REQUESTED[0] = False
