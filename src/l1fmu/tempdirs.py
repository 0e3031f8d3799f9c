"""Temporary folders that do not outlive their process, however it ends.

Every folder l1fmu makes in the temporary directory (FMU extractions, exports, Dask scratch)
comes from ``make``: its name starts with ``l1fmu-<kind>-`` and it holds an ``.owner`` file
that the creating process keeps locked (``flock``) while the folder is in use. The kernel drops
the lock when the process ends, also by SIGKILL or a crash, so ``remove_leftovers`` (run when a
command starts, and by a run's watchdog when its process died) tells a leftover from a folder
in use without trusting process ids, and removes it. A folder without an ``.owner`` file is
never touched (its creator may be between ``mkdtemp`` and taking the lock).
"""

from __future__ import annotations

import fcntl
import os
import shutil
import tempfile
from pathlib import Path

PREFIX = "l1fmu-"
OWNER = ".owner"
_held: dict[str, int] = {}
"""Folder -> descriptor of its locked owner file, for the folders this process made."""


def make(kind: str) -> Path:
    """A new folder ``<tmp>/l1fmu-<kind>-XXXX`` owned (locked) by this process until
    ``remove``."""
    path = tempfile.mkdtemp(prefix=f"{PREFIX}{kind}-")
    fd = os.open(os.path.join(path, OWNER), os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
    fcntl.flock(fd, fcntl.LOCK_EX)
    _held[path] = fd
    return Path(path)


def remove(path: str | Path) -> None:
    """Remove a folder made by ``make`` and drop its lock (no error if it is gone)."""
    path = str(path)
    shutil.rmtree(path, ignore_errors=True)
    fd = _held.pop(path, None)
    if fd is not None:
        os.close(fd)


def remove_leftovers(root: str | Path | None = None) -> list[Path]:
    """Remove the l1fmu folders in ``root`` (default: the temporary directory) whose owner
    process has ended; returns them. Folders in use by a live process stay."""
    root = Path(root or tempfile.gettempdir())
    removed: list[Path] = []
    try:
        entries = [e for e in os.scandir(root) if e.name.startswith(PREFIX)]
    except OSError:
        return removed
    for entry in entries:
        if entry.path in _held or not entry.is_dir(follow_symlinks=False):
            continue
        try:
            fd = os.open(os.path.join(entry.path, OWNER), os.O_RDWR | os.O_CLOEXEC)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:  # held: in use
            os.close(fd)
            continue
        try:
            shutil.rmtree(entry.path, ignore_errors=True)
            removed.append(Path(entry.path))
        finally:
            os.close(fd)
    return removed
