"""The watchdog of one run: ``python -m l1fmu.watchdog FOLDER``, started by
``l1fmu.runfolder.RunFolder`` with its standard input a pipe from the run's process.

It waits for the end of that pipe (the run's process closed it, or ended in any way), then
completes the folder if the run did not (``l1fmu.runfolder.recover``, which also removes the
temporary folders that no live process owns).
"""

import os
import sys
import time

from l1fmu import runfolder

PARENT_EXIT_WAIT_S = 10.0


def main(folder: str) -> int:
    """Wait for the run's process, then recover ``folder``; returns 0."""
    parent = os.getppid()
    while sys.stdin.buffer.read(4096):
        pass
    if not runfolder.unfinished(folder):
        return 0
    # The pipe can close before the dying process has closed its other files (the locks of its
    # temporary folders); once this process has a new parent, it has closed them all.
    t0 = time.monotonic()
    while os.getppid() == parent and time.monotonic() - t0 < PARENT_EXIT_WAIT_S:
        time.sleep(0.001)
    runfolder.recover(folder)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
