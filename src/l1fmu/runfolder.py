"""The output folder of one run: a lock, ``run.json``, and ``results.csv`` streamed as the run
goes.

* **Lock.** A run holds ``.l1fmu-run.lock`` (``flock``) for its whole life; a second run into
  the same folder is refused at once (``FolderInUse``). The kernel drops the lock with the
  process, however it ends.
* **Streaming.** Rows go to ``results.csv.partial`` in chunks, flushed to disk at least every
  ``FLUSH_INTERVAL_S`` of wall time; a finished (or failed, or interrupted) run renames the
  complete file to ``results.csv``. Every chunk ends at a row boundary.
* **run.json** says what the run is (scenario path and SHA-256, engine, versions, process,
  start) and how it ended (``status`` running / done / failed / interrupted, ``reason``,
  ``exit_code``, end time, rows, last time). It and ``metrics.json`` are replaced atomically.
* **Watchdog.** A small process (``python -m l1fmu.watchdog``, in a session of its own, so a
  Ctrl-C meant for the run does not reach it) waits for the run's process to end. If it ended
  with ``run.json`` still "running" (SIGKILL, a crash, a lost interpreter), the watchdog keeps
  the complete rows of the partial file as ``results.csv``, marks the run interrupted and
  removes the temporary folders the process left (``recover``). It shares the folder's lock,
  so no new run can start in the folder before it is done.

A new run removes the previous run's files when it starts, never half-way through.

This module imports nothing heavy: the watchdog loads it alone.
"""

from __future__ import annotations

import datetime as _dt
import fcntl
import hashlib
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, TextIO

from . import tempdirs
from .interrupts import Interrupted
from .paths import PathError, write_atomically

LOCK_NAME = ".l1fmu-run.lock"
RUN_JSON = "run.json"
RESULTS = "results.csv"
PARTIAL = "results.csv.partial"
METRICS = "metrics.json"
FLUSH_INTERVAL_S = 1.0
KILLED_REASON = "the process ended without finishing (killed, or crashed)"
_VERSIONED = ("l1fmu", "numpy", "scipy", "numba", "fmpy", "pythonfmu")


class FolderInUse(PathError):
    """Another live run holds the output folder."""


def write_json(path: Path, data: Any) -> None:
    """``data`` as indented JSON, atomically."""
    write_atomically(path, lambda p: p.write_text(json.dumps(data, indent=2) + "\n"))


def csv_text(time_s, data) -> str:
    """Rows of ``time`` then the data columns: the time as the shortest text that reads back
    as the same double (``0.03``, not ``0.029999999999999999``), the data with 17 significant
    digits (exact); every row ends with a newline."""
    fmt = ",".join(["%.17g"] * data.shape[1]) if data.ndim == 2 and data.shape[1] else ""
    sep = "," if fmt else ""
    return "".join(f"{t!r}{sep}{fmt % tuple(row)}\n"
                   for t, row in zip(time_s.tolist(), data.tolist()))


class ResultsStream:
    """Appends rows of a growing ``Result`` to the partial file; ``close`` renames it."""

    def __init__(self, folder: Path, interval_s: float = FLUSH_INTERVAL_S):
        self.partial, self.final = folder / PARTIAL, folder / RESULTS
        self.interval_s = interval_s
        self.rows = 0
        self.last_time: float | None = None
        self._file: TextIO | None = None
        self._flushed = time.monotonic()

    def update(self, result, force: bool = False) -> None:
        """Write the rows of ``result`` not yet written, if ``interval_s`` has passed since
        the last write (or ``force``)."""
        now = time.monotonic()
        if not force and now - self._flushed < self.interval_s:
            return
        if self._file is None:
            self._file = open(self.partial, "w", encoding="ascii", newline="")
            self._file.write(",".join(["time", *result.columns]) + "\n")
        n = len(result.time)
        if n > self.rows:
            self._file.write(csv_text(result.time[self.rows:n], result.data[self.rows:n]))
            self.rows, self.last_time = n, float(result.time[n - 1])
        self._file.flush()
        os.fsync(self._file.fileno())
        self._flushed = now

    def close(self, result) -> Path:
        """Write the remaining rows of ``result`` and rename the complete file to
        ``results.csv``."""
        self.update(result, force=True)
        assert self._file is not None, "a forced update opens the file"
        self._file.close()
        self.partial.replace(self.final)
        return self.final


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": sys.version.split()[0]}
    for name in _VERSIONED:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


class RunFolder:
    """One run's hold on its output folder (a context manager).

    Parameters
    ----------
    folder : path
        The output folder (exists and is writable: ``l1fmu.paths.output_folder``).
    scenario : path
        The scenario file, for ``run.json``.
    info : dict
        More facts for ``run.json`` (title, engine).

    Raises
    ------
    FolderInUse
        On entry, when another live run holds the folder.
    """

    def __init__(self, folder: str | Path, scenario: str | Path, **info: Any):
        self.folder = Path(folder)
        self.scenario = Path(scenario)
        self.info = info
        self.record: dict[str, Any] = {}
        self._lock: int | None = None
        self._watchdog: subprocess.Popen | None = None
        self._started = 0.0

    def __enter__(self) -> RunFolder:
        self._lock = os.open(self.folder / LOCK_NAME, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = _holder(self._lock)
            os.close(self._lock)
            self._lock = None
            raise FolderInUse(f"--out {self.folder} is in use by another l1fmu run{holder}: "
                              "wait for it to end, or choose another --out") from None
        try:
            os.ftruncate(self._lock, 0)
            os.pwrite(self._lock, f"pid {os.getpid()}, started {_now()}".encode(), 0)
            for name in (RESULTS, PARTIAL, METRICS):
                (self.folder / name).unlink(missing_ok=True)
            self._started = time.perf_counter()
            self.record = {"status": "running", "reason": None, "exit_code": None,
                           "scenario": str(self.scenario.resolve()),
                           "scenario_sha256":
                               hashlib.sha256(self.scenario.read_bytes()).hexdigest(),
                           **self.info, "pid": os.getpid(), "host": socket.gethostname(),
                           "started": _now(), "ended": None, "wall_time_s": None,
                           "rows": None, "last_time_s": None, "versions": _versions()}
            write_json(self.folder / RUN_JSON, self.record)
            self._watchdog = _start_watchdog(self.folder, self._lock)
        except BaseException as exc:  # a signal while the watchdog starts: run.json says so
            self.__exit__(type(exc), exc, exc.__traceback__)
            raise
        return self

    def results(self) -> ResultsStream:
        """The stream that writes this run's ``results.csv``."""
        return ResultsStream(self.folder)

    def finish(self, status: str, exit_code: int | None, reason: str | None = None,
               stream: ResultsStream | None = None) -> None:
        """Record how the run ended in ``run.json`` (``status``: done, failed, interrupted)."""
        self.record.update(status=status, exit_code=exit_code, reason=reason, ended=_now(),
                           wall_time_s=round(time.perf_counter() - self._started, 3))
        if stream is not None:
            self.record.update(rows=stream.rows, last_time_s=stream.last_time)
        write_json(self.folder / RUN_JSON, self.record)

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if self.record.get("status") == "running":  # ended by an exception
                if isinstance(exc, Interrupted):
                    self.finish("interrupted", exc.exit_code, str(exc))
                else:
                    self.finish("failed", None, f"{type(exc).__name__}: {exc}" if exc else None)
        finally:
            self._release()

    def _release(self) -> None:
        if self._watchdog is not None:
            assert self._watchdog.stdin is not None, "the watchdog starts with stdin=PIPE"
            self._watchdog.stdin.close()  # the run ended: the watchdog finds run.json final
            try:
                self._watchdog.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._watchdog.kill()
            self._watchdog = None
        if self._lock is not None:
            os.close(self._lock)
            self._lock = None


def _holder(lock_fd: int) -> str:
    """`` (pid N, started T)``, as the holder wrote it into the lock file. The holder writes it
    just after taking the lock, so an empty file is read again for up to 0.5 s."""
    for _ in range(50):
        text = os.pread(lock_fd, 200, 0).decode(errors="replace")
        if text:
            return f" ({text})"
        time.sleep(0.01)
    return ""


def _start_watchdog(folder: Path, lock_fd: int) -> subprocess.Popen | None:
    """The watchdog of a run in ``folder``, sharing its lock; None if it cannot start (the run
    goes on: only a kill would then leave ``run.json`` saying "running")."""
    try:
        return subprocess.Popen([sys.executable, "-m", "l1fmu.watchdog", str(folder.resolve())],
                                stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, pass_fds=(lock_fd,),
                                start_new_session=True)
    except OSError:
        return None


def _running_record(folder: Path) -> dict | None:
    """``run.json`` of ``folder`` if it says "running", else None."""
    try:
        record = json.loads((folder / RUN_JSON).read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) and record.get("status") == "running" else None


def unfinished(folder: str | Path) -> bool:
    """Whether ``run.json`` in ``folder`` says "running"."""
    return _running_record(Path(folder)) is not None


def recover(folder: str | Path) -> bool:
    """After the process of a run in ``folder`` ended: if ``run.json`` still says "running",
    remove the temporary folders no live process owns, keep the complete rows of the partial
    results as ``results.csv``, write an empty ``metrics.json`` and mark the run interrupted
    (last, so that a reader who sees it finds the rest done). Returns whether it did."""
    folder = Path(folder)
    record = _running_record(folder)
    if record is None:
        return False
    tempdirs.remove_leftovers()
    rows, last = _keep_complete_rows(folder / PARTIAL, folder / RESULTS)
    write_json(folder / METRICS, {})
    record.update(status="interrupted", reason=KILLED_REASON, exit_code=None, ended=_now(),
                  rows=rows, last_time_s=last)
    write_json(folder / RUN_JSON, record)
    return True


def _keep_complete_rows(partial: Path, final: Path) -> tuple[int | None, float | None]:
    """Cut ``partial`` after its last complete row and rename it to ``final``; returns the
    number of data rows and the last row's time (None, None if there was no file)."""
    try:
        with open(partial, "r+b") as f:
            data = f.read()
            end = data.rfind(b"\n") + 1
            f.truncate(end)
    except FileNotFoundError:
        return None, None
    lines = data[:end].splitlines()
    if not lines:  # not even the header: no results
        partial.unlink()
        return None, None
    partial.replace(final)
    rows = len(lines) - 1
    return rows, (float(lines[-1].split(b",", 1)[0]) if rows else None)
