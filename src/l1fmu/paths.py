"""Output paths checked before any work starts (a mistake in one is an input error, exit 2,
with one clear line, not a traceback after the simulation has run), and files written whole:
under a name of the writing process, then renamed into place."""

from __future__ import annotations

import os
import secrets
import tempfile
from pathlib import Path
from collections.abc import Callable

from .errors import L1fmuError


class PathError(L1fmuError):
    """An output path that cannot be used; the message says why."""


def folder_place(path: str | Path, what: str) -> Path:
    """``path``, checked to be a folder or a place where one can be made.

    Raises
    ------
    PathError
        When ``path`` is a file or lies under a file.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise PathError(f"{what} {path} is a file, not a folder")
    ancestor = next((p for p in path.parents if p.exists()), None)
    if ancestor is not None and not ancestor.is_dir():
        raise PathError(f"{what} {path} lies under {ancestor}, which is a file")
    return path


def output_folder(path: str | Path, what: str) -> Path:
    """``path`` as a folder that exists (created if needed) and can be written into.

    Parameters
    ----------
    path : path
    what : str
        How the user named it, for the message (``--out``).

    Raises
    ------
    PathError
        When ``path`` is a file, lies under a file, cannot be created or is not writable.
    """
    path = folder_place(path, what)
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise PathError(f"{what} {path} cannot be written into: {exc.strerror}") from None
    return path


def output_file(path: str | Path, what: str) -> Path:
    """``path`` as a file that can be written (its folder checked by ``output_folder``).

    Raises
    ------
    PathError
        When ``path`` is a folder, or its folder cannot be used.
    """
    path = Path(path)
    if path.is_dir():
        raise PathError(f"{what} {path} is a folder, not a file")
    output_folder(path.parent, f"the folder of {what}")
    return path


def temporary_sibling(path: str | Path, suffix: str = ".tmp") -> Path:
    """A name beside ``path`` that is this process's own (``<name>.<pid>.<random><suffix>``),
    for writing a file that is then renamed to ``path``.

    Only a name: the caller creates the file inside its ``try``, so an interrupt before it
    leaves nothing to remove (``tempfile.mkstemp`` creates the file before the ``try`` can
    own it)."""
    path = Path(path)
    return path.with_name(f"{path.stem}.{os.getpid()}.{secrets.token_hex(4)}{suffix}")


def write_atomically(path: str | Path, write: Callable[[Path], object], suffix: str = ".tmp",
                     mode: int = 0o644) -> Path:
    """``write(tmp)`` under a ``temporary_sibling`` name, then give it ``mode`` and rename it to
    ``path``: ``path`` is never half-written, whoever else writes it at the same time, and a
    failure or an interrupt leaves no partial file. Returns ``path``."""
    path = Path(path)
    tmp = temporary_sibling(path, suffix)
    try:
        write(tmp)
        os.chmod(tmp, mode)
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path

