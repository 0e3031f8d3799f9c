"""Saying what l1fmu is doing when it takes long enough to look like a hang."""

from __future__ import annotations

import contextlib
import sys
import threading


@contextlib.contextmanager
def announce_if_slow(message: str, after_s: float = 2.0):
    """Print ``message`` on stderr if the block is still running after ``after_s`` seconds.

    A timer thread prints it, so the block itself (e.g. numba compiling, which holds the GIL
    only between bytecodes) needs no progress hooks.
    """
    timer = threading.Timer(after_s, lambda: print(message, file=sys.stderr, flush=True))
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()
