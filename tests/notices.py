"""What the CLI prints on stderr apart from its notices of slow work.

``l1fmu.notice.announce_if_slow`` prints "compiling the kernels of ..." when an import takes over
2 s (a cold numba cache, a loaded machine): a notice, not part of a command's error report, and
present or not by the machine's load. Tests of error lines drop it first.
"""

from __future__ import annotations

NOTICE = "compiling the kernels of "


def error_lines(stderr: str) -> list[str]:
    """The lines of ``stderr`` without the slow-import notices."""
    return [line for line in stderr.strip().splitlines() if not line.startswith(NOTICE)]
