"""SIGINT and SIGTERM as a clean stop: the handler, the regions it does not cut short, and the
``Interrupted`` exception every command turns into exit code 130 or 143.

``l1fmu.cli.main`` installs ``handle_signal``. Code that must not be cut short in the middle
(an FMU call, a step of the master, the writing of a file whose half would be garbage) runs in
a ``deferred_signals`` region, where a signal is only noted, and stops at its own safe points
(``check_signals``). This module is at the bottom of the package, so that every layer (``fmi``,
``cosim``, the runners) can use it.
"""

from __future__ import annotations

import signal
import sys
import threading
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from pathlib import Path

    from .cosim.recording import Result


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM: the work stopped where it could stop cleanly.

    A subclass of ``KeyboardInterrupt``, so that ``except Exception`` never swallows it.

    Attributes
    ----------
    signum : int
    result : Result or None
        From the master: everything recorded up to the step boundary where it stopped.
    t : float or None
        From the master: that step boundary (time of the last completed step), s.
    saved : path or None
        Where the results were written (set by ``l1fmu.runner.run_to_folder``).
    note : str or None
        Said after "interrupted by SIGxxx" when nothing was saved.
    """

    def __init__(self, signum: int, result: Result | None = None, t: float | None = None):
        super().__init__(signum)
        self.signum = int(signum)
        self.result = result
        self.t = t
        self.saved: Path | None = None
        self.note: str | None = None

    @property
    def signal_name(self) -> str:
        try:
            return signal.Signals(self.signum).name
        except ValueError:
            return f"signal {self.signum}"

    @property
    def exit_code(self) -> int:
        """The shell convention: 128 + signal number (130 for SIGINT, 143 for SIGTERM)."""
        return 128 + self.signum

    def __str__(self) -> str:
        return f"interrupted by {self.signal_name}"


class _SignalState:
    """What ``handle_signal`` has seen. Only the main thread runs signal handlers, so only
    regions entered by the main thread defer them."""

    def __init__(self) -> None:
        self.depth = 0
        self.pending: int | None = None
        self.received: int | None = None

    def reset(self) -> None:
        self.pending = self.received = None

    def take(self) -> int | None:
        """The noted signal, if any, now no longer pending."""
        signum, self.pending = self.pending, None
        return signum


SIGNALS = _SignalState()


def handle_signal(signum: int, frame=None) -> None:
    """Handler for SIGINT and SIGTERM: inside a ``deferred_signals`` region, note the signal;
    elsewhere (or for a second signal while one is still noted) raise ``Interrupted``."""
    if SIGNALS.received is None:
        SIGNALS.received = signum
    if SIGNALS.depth > 0 and SIGNALS.pending is None:
        SIGNALS.pending = signum
        return
    SIGNALS.pending = None
    raise Interrupted(signum)


def check_signals() -> None:
    """Raise ``Interrupted`` for a signal noted inside a region (a safe point)."""
    signum = SIGNALS.take()
    if signum is not None:
        raise Interrupted(signum)


class deferred_signals:
    """Context manager: a region that ``handle_signal`` does not interrupt. Code inside stops
    at its own safe points (``check_signals``); a signal still noted when the outermost region
    is left is raised there, unless an exception is already on its way (it then stays noted
    for the next check, and ``SIGNALS.received`` still tells what arrived). Regions nest; in
    other threads they do nothing."""

    def __enter__(self) -> deferred_signals:
        self._counted = threading.current_thread() is threading.main_thread()
        if self._counted:
            SIGNALS.depth += 1
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self._counted:
            return
        SIGNALS.depth -= 1
        if SIGNALS.depth == 0 and exc_type is None and sys.exc_info()[1] is None:
            check_signals()
