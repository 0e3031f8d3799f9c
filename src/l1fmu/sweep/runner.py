"""``run_sweep``: plan, skip finished runs, run the rest on Dask, write the results.

Files in ``out``:

* ``runs.jsonl``: one JSON object per finished run, appended (and flushed to disk) as each run
  ends: ``id``, ``index``, ``parameters``, ``status`` (``ok``, ``failed``, ``timeout``),
  ``metrics`` (per target, by metric name; empty unless ok), ``error``, ``error_type``,
  ``wall_time`` and ``cpu_time`` (s, of the run in its worker thread), ``sim_time`` (last
  simulated time), ``worker``,
  ``fmu_instances`` (``new`` or ``reused``), ``finished`` (UTC time), ``l1fmu`` (version).
* ``sweep.json``: the sweep's definition (scenario, its hash, variations, samples, seed).
* ``results.csv``, ``summary.md``, ``plots/*.png``: rewritten at the end of every invocation
  from the latest record of every run of the plan (see ``l1fmu.sweep.report``).

Re-running the same command skips every run whose latest record is ``ok`` and runs again the
``failed`` and ``timeout`` ones (a timeout or a crashed worker may not recur; a deterministic
failure costs one more run and is recorded again). ``retry_failed=False`` skips those too.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import logging
import os
import signal
import socket
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from collections.abc import Callable, Sequence

from .. import __version__, tempdirs
from ..errors import L1fmuError
from ..interrupts import Interrupted, deferred_signals
from ..notice import announce_if_slow
from .spec import Plan, Run, Vary, make_plan

ProgressCallback = Callable[[int, int, dict], None]


@dataclass
class SweepReport:
    """Outcome of ``run_sweep``.

    Attributes
    ----------
    out : Path
    plan : Plan
    records : list of dict
        Latest record of every run of the plan, in plan order (None for a run with none, e.g.
        after an interruption).
    ran : int
        Runs executed by this invocation.
    skipped : int
        Runs skipped because an earlier invocation finished them.
    wall_time : float
        Wall time of this invocation, s.
    files : list of Path
    """

    out: Path
    plan: Plan
    records: list[dict | None]
    ran: int
    skipped: int
    wall_time: float
    files: list[Path] = field(default_factory=list)

    def count(self, status: str) -> int:
        return sum(1 for r in self.records if r is not None and r["status"] == status)


class RunStore:
    """``runs.jsonl``: append one record per finished run; read the latest record per id."""

    def __init__(self, path: Path):
        self.path = Path(path)

    def load(self) -> tuple[dict[str, dict], int]:
        """Latest record per id, and the number of unreadable lines (e.g. a cut-off last line)."""
        latest: dict[str, dict] = {}
        bad = 0
        if not self.path.is_file():
            return latest, bad
        with self.path.open() as fh:
            for line in fh:
                if not line.strip():
                    continue
                try:
                    rec = json.loads(line)
                    latest[rec["id"]] = rec
                except (ValueError, KeyError, TypeError):
                    bad += 1
        return latest, bad

    def append(self, record: dict) -> None:
        """Append ``record`` as one line, on disk when this returns; a signal meanwhile is
        taken once the line is complete (``deferred_signals``)."""
        line = json.dumps(record, separators=(",", ":")) + "\n"
        with deferred_signals(), self.path.open("a") as fh:
            fh.write(line)
            fh.flush()
            os.fsync(fh.fileno())


def _task(plan: Plan, run: Run, engine: str, fmus: dict[str, str], fmu_dir: str | None,
          timeout: float | None, reuse: bool, token: str | None = None) -> dict[str, Any]:
    return {"id": run.id, "index": run.index, "parameters": run.parameters, "text": plan.text,
            "source": plan.source, "base_dir": str(plan.base_dir), "engine": engine,
            "fmus": fmus, "fmu_dir": fmu_dir, "timeout": timeout, "reuse": reuse,
            "sweep": token}


def _connect(workers: int | None, scheduler: str | None, connect_timeout: float,
             worker_timeout: float):
    """A Dask client on an existing scheduler (address or scheduler file) or on a new
    LocalCluster: ``(client, cluster, scratch)``, the last two None for a scheduler;
    ``scratch`` is the local cluster's folder, to be removed once the cluster is closed."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        if workers is not None:
            raise L1fmuError("give either workers (a local cluster) or a scheduler, not both")
        return _scheduler_client(scheduler, connect_timeout, worker_timeout), None, None
    n = 2 if workers is None else workers
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise L1fmuError(f"workers must be a positive integer, got {workers!r}")
    scratch = tempdirs.make("dask")
    try:
        # the scheduler and every worker put their dask-scratch-space there, not in the
        # temporary folder where it would stay behind; Dask's own logs are silenced below
        # CRITICAL: the sweep reports every run and every lost worker itself, and a worker whose
        # heartbeat meets the scheduler closing (a stop on a signal) logged a traceback
        with _signals_blocked(), dask.config.set({"temporary-directory": str(scratch)}):
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.CRITICAL)
    except BaseException:
        tempdirs.remove(scratch)
        raise
    try:
        return Client(cluster), cluster, scratch
    except BaseException:
        cluster.close()
        tempdirs.remove(scratch)
        raise


def _scheduler_client(scheduler: str, connect_timeout: float, worker_timeout: float):
    """A client of the scheduler at ``scheduler`` (an address or a scheduler file) once it has
    a worker; saying what it waits for once that takes 2 s.

    Raises
    ------
    l1fmu.errors.L1fmuError
        Naming the address tried, when ``scheduler`` is neither a scheduler file nor an
        address, the scheduler cannot be reached within ``connect_timeout`` s, or no worker
        joins within ``worker_timeout`` s.
    """
    from distributed import Client
    from distributed.comm.addressing import parse_address, parse_host_port

    address = scheduler
    if Path(scheduler).is_file():
        try:
            address = json.loads(Path(scheduler).read_text())["address"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise L1fmuError(f"--scheduler {scheduler}: not a Dask scheduler file (no 'address' "
                             f"in it: {type(exc).__name__}: {exc})") from None
        where = f"the Dask scheduler at {address} (from {scheduler})"
    else:
        where = f"the Dask scheduler at {address}"
    try:
        scheme, location = parse_address(str(address))
        endpoint = parse_host_port(location) if scheme in ("tcp", "tls") else None
    except (ValueError, TypeError) as exc:
        raise L1fmuError(f"--scheduler {scheduler}: neither a scheduler file nor an address like "
                         f"tcp://host:8786 ({exc})") from None
    with announce_if_slow(f"connecting to {where}, for at most {connect_timeout:g} s ..."):
        try:
            client = Client(address, timeout=connect_timeout)
        except Exception as exc:  # distributed raises OSError and others
            reason = _unreachable(endpoint) if endpoint else f"{type(exc).__name__}: {exc}"
            raise L1fmuError(f"cannot connect to {where} within {connect_timeout:g} s: {reason}; "
                             "check that the scheduler runs and that the address is right") \
                from None
    with announce_if_slow(f"connected to {where}; waiting for a Dask worker to join, for at "
                          f"most {worker_timeout:g} s ..."):
        try:
            client.wait_for_workers(1, timeout=worker_timeout)
        except TimeoutError:
            client.close()
            raise L1fmuError(f"no Dask worker joined {where} within {worker_timeout:g} s "
                             f"(start one with `dask worker {address}`)") from None
    return client


def _unreachable(endpoint: tuple[str, int], timeout: float = 2.0) -> str:
    """Why a Dask client could not connect to ``(host, port)``, from one plain TCP connection
    attempt (distributed's own error only says that it timed out)."""
    try:
        socket.create_connection(endpoint, timeout=timeout).close()
    except OSError as exc:
        return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    return "the port accepts connections, but no Dask scheduler answered"


@contextlib.contextmanager
def _signals_blocked():
    """SIGINT and SIGTERM blocked in this thread while the block runs.

    Threads and processes started meanwhile inherit the blocked mask: the worker processes of
    a LocalCluster (spawned from its event-loop thread, also when a worker is restarted) then
    never take a Ctrl-C or a SIGTERM sent to the whole process group. Only this process does,
    and it stops the runs and closes the cluster; a worker still ends when its nanny closes it
    (or kills it) and when this process dies (distributed's parent-alive pipe). A signal that
    arrives meanwhile is delivered to this thread when the block ends.

    multiprocessing's resource tracker is started first: starting it unblocks both signals in
    the thread that starts it, which would otherwise be the cluster's event-loop thread.
    """
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()
    signals = {signal.SIGINT, signal.SIGTERM}
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, signals)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def _preflight(client, fmus: dict[str, str]) -> None:
    from .worker import worker_info

    try:
        infos = client.run(worker_info, fmus)
    except Exception as exc:
        raise L1fmuError(f"a Dask worker cannot run l1fmu sweeps ({type(exc).__name__}: {exc}); "
                         "workers need the same Python environment with l1fmu installed") from None
    problems = []
    for address, info in infos.items():
        if info["version"] != __version__:
            problems.append(f"{address} has l1fmu {info['version']}, the client {__version__}")
        if info["missing"]:
            problems.append(f"{address} does not see {', '.join(info['missing'])} (workers need "
                            "the client's files, e.g. a shared file system)")
    if problems:
        raise L1fmuError("Dask workers not usable for this sweep:\n  " + "\n  ".join(problems))


def run_sweep(scenario_path: str | Path, varies: Sequence[Vary | str], samples: int | None = None,
              seed: int = 0, out: str | Path = "out/sweep", workers: int | None = None,
              scheduler: str | None = None, timeout: float | None = None, engine: str = "fmi",
              fmu_dir: str | Path | None = None, progress: ProgressCallback | None = None,
              retry_failed: bool = True, reuse_instances: bool = True,
              connect_timeout: float = 5.0, worker_timeout: float = 60.0,
              plots: bool = True) -> SweepReport:
    """Run a parameter sweep of a scenario on Dask distributed.

    Parameters
    ----------
    scenario_path : path
        The scenario file.
    varies : list of str or Vary
        ``NAME=SPEC`` variations (see ``l1fmu.sweep.spec``).
    samples : int, optional
        Draws of the random variations per grid point (required if there is one).
    seed : int
        Seed of the random draws.
    out : path
        Output folder (created); see the module docstring for what is written.
    workers : int, optional
        Worker processes of the local cluster (default 2, one thread each).
    scheduler : str, optional
        Address (``tcp://host:8786``) or scheduler file of an existing Dask scheduler, instead
        of a local cluster.
    timeout : float, optional
        Wall-time limit of one run, s, checked every 1000 communication steps.
    engine : {"fmi", "direct"}
        ``fmi``: every l1fmu component runs as its FMU (exported once here if missing or stale).
    fmu_dir : path, optional
        Folder of the FMUs (default ``fmus``). Workers must see it at the same path.
    progress : callable, optional
        ``progress(done, total, record)`` in this process after every finished run.
    retry_failed : bool
        Run again the runs whose latest record is failed or timeout (default), else skip them.
    reuse_instances : bool
        Reuse FMU instances across the runs of a worker (fmi2Reset).
    connect_timeout : float
        How long to try reaching an existing scheduler, s.
    worker_timeout : float
        How long to wait for the first worker of an existing scheduler, s.
    plots : bool
        Write the PNG plots (needs matplotlib).

    Returns
    -------
    SweepReport

    Raises
    ------
    l1fmu.errors.ScenarioError
        When the scenario or a variation has problems (nothing runs).
    l1fmu.errors.L1fmuError
        For bad arguments, or when the cluster cannot be reached or used.
    """
    t_start = time.perf_counter()
    if engine not in ("fmi", "direct"):
        raise L1fmuError(f"unknown engine '{engine}' (known: fmi, direct)")
    if timeout is not None and not timeout > 0:
        raise L1fmuError(f"timeout must be positive, got {timeout!r}")
    plan = make_plan(scenario_path, varies, samples, seed)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    store = RunStore(out / "runs.jsonl")
    latest, bad = store.load()
    if bad:
        print(f"warning: {bad} unreadable line(s) in {store.path} ignored", file=sys.stderr)
    done_status = ("ok",) if retry_failed else ("ok", "failed", "timeout")
    todo = [r for r in plan.runs if latest.get(r.id, {}).get("status") not in done_status]
    skipped = len(plan.runs) - len(todo)
    _write_definition(out / "sweep.json", plan, engine)
    ran = 0
    try:
        if todo:
            ran = _execute(plan, todo, store, latest, engine, fmu_dir, timeout, workers,
                           scheduler, progress, reuse_instances, connect_timeout, worker_timeout)
    except KeyboardInterrupt as exc:
        report = _finish(out, plan, store, 0, skipped, t_start, plots)  # what finished is kept
        if isinstance(exc, Interrupted):
            done = sum(r is not None for r in report.records)
            exc.note = f"after {done} of {len(plan.runs)} runs; their records are in {store.path}"
        raise
    return _finish(out, plan, store, ran, skipped, t_start, plots)


def _finish(out, plan, store, ran, skipped, t_start, plots) -> SweepReport:
    from .report import write_reports

    latest, _ = store.load()
    records = [latest.get(r.id) for r in plan.runs]
    report = SweepReport(out, plan, records, ran, skipped, time.perf_counter() - t_start)
    report.files = write_reports(report, plots=plots)
    return report


def _execute(plan, todo, store, latest, engine, fmu_dir, timeout, workers, scheduler, progress,
             reuse, connect_timeout, worker_timeout) -> int:
    from distributed import as_completed

    fmus: dict[str, str] = {}
    if engine == "fmi":
        # imported here: it imports the components (numba), which the CLI's start-up avoids
        from ..fmi.folder import ensure_fmus

        types = [c["type"] for c in plan.data.get("components", {}).values() if "type" in c]
        fmus = {t: str(p.resolve()) for t, p in ensure_fmus(types, fmu_dir).items()}
    client = cluster = scratch = None
    futures = []
    ran = 0
    token = uuid.uuid4().hex[:8]
    try:
        # a local cluster starts in full (a half-started one leaves worker processes behind);
        # a signal meanwhile stops the sweep right after, with the cluster closed below
        with deferred_signals() if scheduler is None else contextlib.nullcontext():
            client, cluster, scratch = _connect(workers, scheduler, connect_timeout,
                                                worker_timeout)
        from .plugin import SlavePoolPlugin

        _preflight(client, fmus)
        client.register_plugin(SlavePoolPlugin(), name=SlavePoolPlugin.name)
        from .worker import execute

        # the folder the client checked, absolute: a worker's cwd may differ from the client's
        dir_text = str(Path(next(iter(fmus.values()))).parent) if fmus else None
        by_key = {}
        for run in todo:
            fut = client.submit(execute, _task(plan, run, engine, fmus, dir_text, timeout, reuse,
                                               token),
                                key=f"l1fmu-run-{run.index}-{run.id}-{token}", pure=False,
                                priority=-run.index)
            futures.append(fut)
            by_key[fut.key] = run
        for fut in as_completed(futures):
            run = by_key[fut.key]
            try:
                record = fut.result()
            except Exception as exc:  # the worker died (KilledWorker) or the task was lost
                record = {"id": run.id, "index": run.index, "parameters": run.parameters,
                          "status": "failed", "metrics": {}, "error": f"{type(exc).__name__}: "
                          f"{exc}", "error_type": type(exc).__name__, "wall_time": None,
                          "cpu_time": None, "sim_time": None, "worker": None,
                          "fmu_instances": None}
            record["finished"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
            record["l1fmu"] = __version__
            store.append(record)
            latest[run.id] = record
            ran += 1
            fut.release()
            if progress is not None:
                progress(ran, len(todo), record)
    except KeyboardInterrupt:
        if client is not None and futures:
            _stop_runs(client, token)
        raise
    finally:
        with deferred_signals():  # shutting the cluster down is not cut short
            for fut in futures:
                if not fut.done():
                    fut.cancel()
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()
            if scratch is not None:
                tempdirs.remove(scratch)
    return ran


def _stop_runs(client, token: str, wait: float = 20.0) -> None:
    """On an interrupt: stop the sweep's runs on every worker and wait (at most ``wait`` s)
    until none is going, so that each closes its FMU instances before the workers shut down."""
    from .worker import stop_sweep

    deadline = time.monotonic() + wait
    with deferred_signals():
        try:
            while any(client.run(stop_sweep, token).values()) and time.monotonic() < deadline:
                time.sleep(0.05)
        except Exception:  # pragma: no cover - best effort: the workers may be gone already
            pass


def _write_definition(path: Path, plan: Plan, engine: str) -> None:
    import hashlib

    info = {"scenario": plan.source,
            "scenario_sha256": hashlib.sha256(plan.text.encode()).hexdigest(),
            "varies": [v.text or v.name for v in plan.varies], "samples": plan.samples,
            "seed": plan.seed, "runs": len(plan.runs), "engine": engine, "l1fmu": __version__}
    path.write_text(json.dumps(info, indent=2) + "\n")
