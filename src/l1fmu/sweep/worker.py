"""What runs inside a Dask worker: one sweep run, and the per-worker pool of FMU instances.

``execute(task)`` never raises for a failing run: it returns a record with status ``ok``,
``failed`` (SimulationFailed, BarrierViolation: a controller violated a barrier, whether its
``on_violation`` stopped the run or not; ScenarioError, any other error) or ``timeout``. The
timeout is checked by the master's progress callback (every 1000 communication steps) against
the run's wall time; it raises inside the run, the master closes its slaves, and the worker
stays alive for the next run. A single step that never returns is not interrupted (documented).

FMU instances are reused across the runs of a worker: after a run that ended without a slave
failure (ok or timeout) every instance is terminated and reset (``fmi2Reset``: pythonfmu
builds a fresh slave object, exactly as after ``fmi2Instantiate``); the next run sets its
parameters again and initialises. That saves reading three modelDescriptions, unzipping and
loading each FMU per run (~0.3 s per run for the ROV scenarios). After a slave failure the
instances of that run are freed and their extraction folders removed; idle instances are freed
when the worker closes (``SlavePoolPlugin.teardown``, with ``atexit`` as a fallback).

An interrupted sweep (SIGINT or SIGTERM on the client) calls ``stop_sweep`` on every worker:
its runs stop at their next progress check (status ``stopped``, instances freed) and its
tasks not yet started return at once, so that no worker has to be killed with FMU instances
open (their extraction folders would stay behind).
"""

from __future__ import annotations

import atexit
import functools
import threading
import time
import traceback
from pathlib import Path
from typing import Any

from ..cosim.fmu import FmuSlave
from ..cosim.assembly import create_slave
from ..errors import SlaveError

_MAX_IDLE = 16


class RunTimeout(Exception):
    """A run took longer than its wall-time limit."""


class RunStopped(Exception):
    """The sweep of the run was interrupted on the client."""


_stopped: set[str] = set()
"""Tokens of the sweeps whose runs stop (``stop_sweep``)."""
_running: dict[str, int] = {}
"""Runs going on in this process, by sweep token."""
_sweeps_lock = threading.Lock()


def stop_sweep(token: str) -> int:
    """Stop the runs of sweep ``token`` in this worker process (``Client.run``, which runs in
    the worker's event loop, beside its busy executor threads): a running one at its next
    progress check (every 1000 communication steps), a later one before it starts. Returns
    how many of its runs are still going here (poll until 0)."""
    with _sweeps_lock:
        _stopped.add(token)
        return _running.get(token, 0)


class _PooledFmuSlave(FmuSlave):
    """An FmuSlave whose ``close`` only terminates the instance, parking it for the pool."""

    def __init__(self, name: str, path: Path, key: tuple):
        super().__init__(name, path)
        self.key = key
        self.parked = False
        self.reusable = False
        self.runs = 0

    def close(self) -> None:
        if not self.parked:
            self.reusable = self.terminate()
            self.parked = True

    def reuse(self) -> bool:
        """``fmi2Reset`` a parked instance; False when it cannot serve another run."""
        if not (self.parked and self.reusable):
            return False
        try:
            self.reset()
        except SlaveError:
            return False
        self.parked = False
        return True

    def dispose(self) -> None:
        """Free the instance and remove its extraction folder."""
        self.parked = False
        FmuSlave.close(self)


class SlavePool:
    """Idle FMU instances of one worker thread, by FMU file (path, size, mtime) and name."""

    def __init__(self, max_idle: int = _MAX_IDLE):
        self.max_idle = max_idle
        self._idle: dict[tuple, list[_PooledFmuSlave]] = {}
        self._active: list[_PooledFmuSlave] = []
        self._lock = threading.Lock()
        self.closed = False
        self.reused = 0

    def create(self, spec, fmus: dict[str, Path]):
        """``build_master``'s slave factory: FMU components from the pool, others as usual."""
        if spec.fmu is not None:
            return self.acquire(spec.name, spec.fmu)
        if spec.type in fmus:
            return self.acquire(spec.name, fmus[spec.type])
        return create_slave(spec, fmus)

    def acquire(self, name: str, path: Path) -> FmuSlave:
        path = Path(path).resolve()
        st = path.stat()
        key = (str(path), st.st_size, st.st_mtime_ns, name)
        with self._lock:
            idle = self._idle.get(key)
            slave = idle.pop() if idle else None
        if slave is None:
            slave = _PooledFmuSlave(name, path, key)
        else:
            self.reused += 1
        slave.runs += 1
        with self._lock:
            self._active.append(slave)
        return slave

    def finish(self, healthy: bool) -> None:
        """After a run: reset its instances for reuse, or free them."""
        with self._lock:
            active, self._active = self._active, []
        for slave in active:
            if healthy and not self.closed and slave.reuse():
                with self._lock:
                    self._idle.setdefault(slave.key, []).append(slave)
            else:
                slave.dispose()
        with self._lock:
            extra = []
            while sum(map(len, self._idle.values())) > (0 if self.closed else self.max_idle):
                key = next(k for k, v in self._idle.items() if v)
                extra.append(self._idle[key].pop(0))
        for slave in extra:
            slave.dispose()

    def close(self, include_active: bool = False) -> None:
        """Free the idle instances (and, at exit, those of an unfinished run)."""
        with self._lock:
            self.closed = True
            slaves = [s for v in self._idle.values() for s in v]
            self._idle = {}
            if include_active:
                slaves += self._active
                self._active = []
        for slave in slaves:
            try:
                slave.dispose()
            except Exception:  # pragma: no cover - best effort at shutdown
                pass


_local = threading.local()
_pools: list[SlavePool] = []
_pools_lock = threading.Lock()


def _thread_pool() -> SlavePool:
    pool = getattr(_local, "the_pool", None)
    if pool is None or pool.closed:
        pool = _local.the_pool = SlavePool()
        with _pools_lock:
            _pools.append(pool)
    return pool


def close_pools(include_active: bool = False) -> None:
    """Free every idle FMU instance of this process (worker teardown; at exit also those of a
    run that never finished). A run still going frees its own instances when it ends."""
    with _pools_lock:
        pools = list(_pools)
    for pool in pools:
        pool.close(include_active)


atexit.register(close_pools, True)


# ---- one run --------------------------------------------------------------------------
def execute(task: dict[str, Any]) -> dict[str, Any]:
    """Run one sweep run; returns its record (see ``l1fmu.sweep.runner`` for the fields)."""
    from ..cosim.master import SimulationFailed
    from ..cosim.assembly import build_master
    from ..errors import L1fmuError, ScenarioError
    from ..metrics.evaluate import evaluate
    from ..violations import stopped_by_violation, summary_lines, violations
    from .spec import varied_scenario

    t0, c0 = time.perf_counter(), time.thread_time()
    timeout = task.get("timeout")
    record: dict[str, Any] = {"id": task["id"], "index": task["index"],
                              "parameters": task["parameters"], "status": "ok", "metrics": {},
                              "error": None, "error_type": None, "wall_time": None,
                              "cpu_time": None, "sim_time": None, "worker": _worker_name(),
                              "fmu_instances": None}

    token: str = task.get("sweep") or ""

    def progress(fraction: float) -> None:
        if token in _stopped:
            raise RunStopped(f"the sweep was interrupted (at {100 * fraction:.0f}% of the "
                             "experiment)")
        if timeout is not None and time.perf_counter() - t0 > timeout:
            raise RunTimeout(f"run exceeded its time limit of {timeout:g} s "
                             f"(stopped at {100 * fraction:.0f}% of the experiment)")

    engine = task["engine"]
    fmus = {k: Path(v) for k, v in (task.get("fmus") or {}).items()}
    reuse = engine == "fmi" and task.get("reuse", True)
    pool = _thread_pool() if reuse else None
    healthy = True
    with _sweeps_lock:
        _running[token] = _running.get(token, 0) + 1
    try:
        if token in _stopped:
            raise RunStopped("the sweep was interrupted before this run started")
        missing = [str(p) for p in fmus.values() if not p.is_file()]
        if missing:
            raise FileNotFoundError("FMU file(s) not found on this worker (workers must see the "
                                    f"client's files): {', '.join(missing)}")
        base, data = _parsed(task["text"], task["source"], task["base_dir"])
        scenario = varied_scenario(base, data, task["parameters"], task["text"])
        if pool is not None:
            before = pool.reused
            # FMU paths come from the client, where ensure_fmus ran once for the sweep
            master = build_master(scenario, "fmi", fmus=fmus, slave_factory=pool.create)
            record["fmu_instances"] = "reused" if pool.reused > before else "new"
        else:
            master = build_master(scenario, engine, Path(task["fmu_dir"]) if task.get("fmu_dir")
                                  else None)
        result = master.run(progress)
        record["sim_time"] = float(result.time[-1]) if len(result.time) else None
        record["metrics"] = evaluate(scenario.metrics, result)
        found = violations(scenario, result)
        if found:  # on_violation = "continue": the run ended, but it is not a success
            record.update(status="failed", error="; ".join(summary_lines(found, scenario.n_steps)),
                          error_type="BarrierViolation", metrics={})
    except SimulationFailed as exc:
        healthy = False
        found = violations(scenario, exc.result)
        violated = bool(found) and stopped_by_violation(found, exc)
        record.update(status="failed", error="; ".join(summary_lines(found, scenario.n_steps))
                      if violated else str(exc),
                      error_type="BarrierViolation" if violated else "SimulationFailed",
                      sim_time=float(exc.result.time[-1]) if len(exc.result.time) else None)
    except ScenarioError as exc:
        record.update(status="failed", error=str(exc), error_type="ScenarioError")
    except RunTimeout as exc:
        record.update(status="timeout", error=str(exc), error_type="RunTimeout")
    except RunStopped as exc:
        healthy = False  # free the instances now: the worker is probably closing
        record.update(status="stopped", error=str(exc), error_type="RunStopped")
    except L1fmuError as exc:
        healthy = False
        record.update(status="failed", error=str(exc), error_type=type(exc).__name__)
    except Exception as exc:  # anything else is a failed run, never a dead sweep
        healthy = False
        record.update(status="failed", error=f"{type(exc).__name__}: {exc}\n"
                      + "".join(traceback.format_exc(limit=8)), error_type=type(exc).__name__)
    finally:
        try:
            if pool is not None:
                pool.finish(healthy)
        finally:
            with _sweeps_lock:
                _running[token] -= 1
                if not _running[token]:
                    del _running[token]
    record["wall_time"] = time.perf_counter() - t0
    record["cpu_time"] = time.thread_time() - c0
    return record


@functools.lru_cache(maxsize=4)
def _parsed(text: str, source: str, base_dir: str) -> tuple[Any, dict[str, Any]]:
    """The validated scenario of a sweep and its dict, parsed once per worker process (every
    run of the sweep shares them, unchanged: ``varied_scenario`` makes each run's copy)."""
    from ..cosim.scenario import parse_scenario
    from ..cosim.tomlpos import tomllib

    data = tomllib.loads(text)
    return parse_scenario(data, source, text, Path(base_dir)), data


def _worker_name() -> str | None:
    try:
        from distributed import get_worker

        return get_worker().address
    except Exception:
        return None


def worker_info(fmus: dict[str, str]) -> dict[str, Any]:
    """Pre-flight check run on every worker: l1fmu version and missing FMU files."""
    from .. import __version__

    return {"version": __version__, "missing": [p for p in fmus.values() if not Path(p).is_file()]}
