"""The fixed-step co-simulation master.

One algorithm for every backend. Time is an integer step counter: ``t_k = t0 + k h``, never
``t += h``. A component with step multiple ``m`` steps at every ``k`` divisible by ``m`` with
step ``m h``; the outputs it reaches at ``t_{k+m}`` are published to the others only when the
master's time reaches ``t_{k+m}`` (no look-ahead), and held in between.

Orderings (both documented in docs/architecture.md and tested):

* **Gauss-Seidel** (default): components step one after another in a fixed order; each reads
  its inputs right before its own step, so it sees the outputs at ``t_{k+1}`` of every component
  earlier in the order and those at ``t_k`` of the later ones. The order is the scenario's
  ``order`` if given, else a topological order of the connection graph in which a connection
  into an input that some output of its target depends on directly (``Slave.dependencies``,
  from ModelStructure) must go forward and the others should; cycles are broken at the
  first-listed component. A cycle of outputs that each depend directly on the input before it
  (an algebraic loop) cannot be ordered: ``AlgebraicLoop``. Plant and controller outputs are
  states or held values (no direct feedthrough), so a plant → controller → plant loop needs no
  iteration: the plant integrates over ``[t_k, t_{k+1}]`` with the control computed from
  ``x(t_k)``, then the controller reads ``x(t_{k+1})``.
* **Jacobi**: every component reads its inputs from the outputs at ``t_k``, then all step.
  This is libcosim's ordering (one step of delay on every connection).

Initialisation follows ``init_order`` (each component after those its initial outputs depend
on, from ``InitialUnknowns``): see ``Master._initialize``.

Timed events are applied at the start of the macro step ``k`` whose time ``t_k`` is the first
grid point at or after the event time (within 1e-9 of a step).

Interrupts (``l1fmu.interrupts``): with ``handle_signal`` installed (``l1fmu.cli.main`` does
so), SIGINT and SIGTERM inside a ``deferred_signals`` region are only noted; the master is such
a region and checks for a noted signal at every step boundary, so a run stops between two steps
(never inside an FMU call), closes every slave and raises ``Interrupted`` with the results up
to then.
"""

from __future__ import annotations

import ctypes
import math
import signal as _signal
import time as _time
from dataclasses import dataclass
from typing import TYPE_CHECKING
from collections.abc import Callable

import numpy as np

from ..errors import SlaveError
from ..interrupts import SIGNALS, Interrupted, deferred_signals
from ..timegrid import TIME_TOLERANCE
from . import steploop
from .ordering import (Algorithm, AlgebraicLoop, Connection, feedthrough_loop, dependency_order,
                       initial_strength, loop_message, step_strength, variable_namer)
from .recording import Recording, Result, Timing

if TYPE_CHECKING:  # typing only: the algorithm does not depend on the components (numba)
    from .slave import Slave


CHUNK_STEPS = 1000
"""Most steps the compiled loop takes before the master checks for signals and reports progress."""

@dataclass(frozen=True)
class Event:
    """A timed change of an input or a tunable parameter.

    Attributes
    ----------
    step : int
        Macro step index at whose start the event applies.
    target : int
        Slave index.
    vrs : tuple of int
        Value references of the Real elements changed.
    action : {"override", "bias", "reset"}
        ``override`` holds the value from now on; ``bias`` adds to the connected value of an
        input (or once to a parameter); ``reset`` removes an override or bias of an input, and
        returns a parameter to its value at the start of the run.
    values : tuple of float
        Values, one per element (unused for reset).
    is_input : bool
        Whether the targets are inputs (else tunable parameters).
    """

    step: int
    target: int
    vrs: tuple[int, ...]
    action: str
    values: tuple[float, ...]
    is_input: bool

class SimulationFailed(Exception):
    """A run stopped on a slave failure; ``result`` holds everything recorded until then."""

    def __init__(self, error: SlaveError, result: Result):
        self.error = error
        self.result = result
        super().__init__(str(error))

class Master:
    """Fixed-step master over any set of slaves.

    Parameters
    ----------
    slaves : list of Slave
        The instances, in the order the scenario lists them.
    connections : list of Connection
    start, stop, step : float
        Experiment start and stop time and the base communication step, s.
    algorithm : {"gauss-seidel", "jacobi"}
    step_multiples : list of int, optional
        Per slave, the multiple of the base step it steps with (default 1 each).
    order : list of int, optional
        Gauss-Seidel order (slave indices); default: see the module docstring. The
        initialisation order is always derived from the dependencies (``Slave.dependencies``).
    events : list of Event, optional
    recording : Recording, optional
        Default: nothing recorded.
    compiled_loop : bool
        Step in chunks through the compiled loop (``steploop``) where every slave gives its C
        calls; the results are the same bits as the Python loop's (False keeps that one).

    Attributes
    ----------
    timing : Timing
        The run's wall time; the time inside each kind of slave call only with ``time_calls``
        set before the first step (reading the clock around every call costs about 1 us a step
        of the compiled loop, 20 % of the x/y mission's in-process step).
    """

    def __init__(self, slaves: list[Slave], connections: list[Connection], start: float,
                 stop: float, step: float, algorithm: Algorithm = "gauss-seidel",
                 step_multiples: list[int] | None = None, order: list[int] | None = None,
                 events: list[Event] | None = None, recording: Recording | None = None,
                 compiled_loop: bool = True):
        if not step > 0:
            raise ValueError("the communication step must be positive")
        self.slaves = slaves
        self.connections = connections
        self.start, self.stop, self.h = float(start), float(stop), float(step)
        self.n_steps = int(round((self.stop - self.start) / self.h))
        t_end = self.start + self.n_steps * self.h
        if abs(t_end - self.stop) > TIME_TOLERANCE * max(1.0, abs(self.stop)):
            raise ValueError(f"stop - start = {self.stop - self.start} s is not a whole number of "
                             f"steps of {self.h} s")
        self.algorithm = algorithm
        self.multiples = step_multiples or [1] * len(slaves)
        deps = [s.dependencies() for s in slaves]
        if algorithm == "gauss-seidel":
            loop = feedthrough_loop(connections, deps)
            if loop:
                raise AlgebraicLoop(loop, loop_message(loop, deps, variable_namer(slaves)))
        self.order = order if order is not None else \
            dependency_order(len(slaves), connections, step_strength(deps))
        self.init_order = dependency_order(len(slaves), connections, initial_strength(deps))
        self.events = sorted(events or [], key=lambda e: e.step)
        self.recording = recording or Recording()
        self.compiled_loop = compiled_loop
        self.timing = Timing()
        self.time_calls = False
        self._build_inputs()
        self._allocate()

    def _build_inputs(self) -> None:
        """Index tables built once: per slave, the outputs anyone reads, its inputs, and where
        each input comes from.

        Outputs that are connected or feed a metric ("hot") are fetched in one call after each
        step of the slave; the others are only recorded, and fetched only at recorded points
        (and whenever a multi-rate slave publishes)."""
        n = len(self.slaves)
        needed: list[set[int]] = [set() for _ in range(n)]
        hot: list[set[int]] = [set() for _ in range(n)]
        for c in self.connections:
            needed[c.source].add(c.source_vr)
            hot[c.source].add(c.source_vr)
        names = iter(self.recording.names)
        full_rate = set(self.recording.full_rate)
        for i, vrs in self.recording.vrs.items():
            for v in vrs:
                needed[i].add(int(v))
                if next(names) in full_rate:
                    hot[i].add(int(v))
        self._out_vrs = [np.array(sorted(v), dtype=np.intp) for v in needed]
        # every slave's output buffer is a view into one array, which the compiled loop reads
        sizes = [len(v) for v in self._out_vrs]
        self._out_offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.intp)
        self._outputs = np.zeros(int(self._out_offsets[-1]))
        self._out_buf = [self._outputs[a:a + n] for a, n in zip(self._out_offsets, sizes)]
        slot = [{int(vr): j for j, vr in enumerate(v)} for v in self._out_vrs]
        self._hot_vrs = [np.array(sorted(h), dtype=np.intp) for h in hot]
        self._hot_slots = [np.array([slot[i][v] for v in sorted(h)], dtype=np.intp)
                           for i, h in enumerate(hot)]
        self._record_plan = [(i, np.array([slot[i][int(v)] for v in vrs], dtype=np.intp))
                             for i, vrs in self.recording.vrs.items()]
        event_inputs: dict[int, list[int]] = {}
        for e in self.events:
            if e.is_input:
                event_inputs.setdefault(e.target, []).extend(e.vrs)
        self._in_vrs: list[np.ndarray] = []
        self._in_vals: list[np.ndarray] = []
        self._gathers: list[list[tuple[int, np.ndarray, np.ndarray]]] = []
        self._sources: list[list[int]] = []
        self._start_vals: list[np.ndarray] = []
        # per slave with a transformed connection: (connected positions, factors, offsets)
        self._in_scale: list[tuple[np.ndarray, np.ndarray, np.ndarray] | None] = []
        for i in range(n):
            conns = [c for c in self.connections if c.target == i]
            in_vrs = [c.target_vr for c in conns]
            in_vrs += sorted(set(event_inputs.get(i, [])) - set(in_vrs))
            position = {vr: p for p, vr in enumerate(in_vrs)}
            gathers = []
            for src in sorted({c.source for c in conns}):
                sc = [c for c in conns if c.source == src]
                gathers.append((src, np.array([slot[src][c.source_vr] for c in sc], dtype=np.intp),
                                np.array([position[c.target_vr] for c in sc], dtype=np.intp)))
            self._in_vrs.append(np.array(in_vrs, dtype=np.intp))
            self._in_vals.append(np.zeros(len(in_vrs)))
            self._gathers.append(gathers)
            self._sources.append([g[0] for g in gathers])
            self._in_scale.append(None if not any(c.transformed for c in conns) else (
                np.array([position[c.target_vr] for c in conns], dtype=np.intp),
                np.array([c.factor for c in conns]), np.array([c.offset for c in conns])))
        # per slave: input position -> the value an event set (override) or adds (bias)
        self._override: list[dict[int, float]] = [{} for _ in self.slaves]
        self._bias: list[dict[int, float]] = [{} for _ in self.slaves]

    # ------------------------------------------------------------------------------------
    def run(self, progress: Callable[[float], None] | None = None,
            on_rows: Callable[[Result], None] | None = None) -> Result:
        """Initialise, step from start to stop, and return the recorded signals.

        Built on ``initialize``, ``advance_to``, ``results`` and ``close``. Every slave is
        closed on every path (also on errors and interrupts).

        Parameters
        ----------
        progress : callable, optional
            Called with the completed fraction in [0, 1] every 1000 steps or so.
        on_rows : callable, optional
            Called as often with everything recorded so far (a ``Result`` of views: rows
            already given do not change), e.g. to stream it to a file.

        Raises
        ------
        SimulationFailed
            When a slave fails; it carries the results recorded until then.
        Interrupted
            On SIGINT or SIGTERM noted by ``handle_signal``: the run stops at the next step
            boundary (or after the last step). Also on a ``KeyboardInterrupt`` raised inside a
            call (Python's default SIGINT handler): then at once, with the results of the
            steps completed before it. Either way it carries the results recorded until then.
        """
        with deferred_signals():
            return self._run(progress, on_rows)

    def _run(self, progress: Callable[[float], None] | None,
             on_rows: Callable[[Result], None] | None) -> Result:
        wall0 = _time.perf_counter()

        def report(fraction: float) -> None:
            if progress is not None:
                progress(fraction)
            if on_rows is not None:
                on_rows(self.results())

        try:
            self.initialize()
            self._advance(self.n_steps, report)
        except SlaveError as err:
            raise SimulationFailed(err, self.results()) from err
        except Interrupted as exc:
            if exc.result is None:  # noted during the initialisation: stop at the start time
                exc.result, exc.t = self.results(), self._reached_time()
            raise
        except KeyboardInterrupt as exc:  # Python's default SIGINT handler, inside a call
            t_stop = self._reached_time()
            raise Interrupted(_signal.SIGINT, self.results(),
                              self.start if t_stop is None else t_stop) from exc
        finally:
            self.close()
            self.timing.total = _time.perf_counter() - wall0
        signum = SIGNALS.take()
        if signum is not None:  # noted during the last step or the closing
            raise Interrupted(signum, self.results(), self.stop)
        if progress is not None:
            progress(1.0)
        return self.results()

    def _allocate(self) -> None:
        """The run's recording arrays, empty (``results`` has no row yet)."""
        rec = self.recording
        n_rows = self.n_steps // rec.decimation + 1
        self._data = np.full((n_rows, len(rec.names)), np.nan)
        self._times = self.start + (np.arange(n_rows) * rec.decimation) * self.h
        self._full_cols = np.array([rec.names.index(n) for n in rec.full_rate], dtype=np.intp)
        self._full = np.full((self.n_steps + 1, len(self._full_cols)), np.nan)
        self._full_times = self.start + np.arange(self.n_steps + 1) * self.h
        self._row_values = np.zeros(len(rec.names))
        self._row = self._done = self._k = self._ev = 0
        self._loop: steploop.NativeLoop | None = None
        self._handoff: steploop.Handoff | None = None

    def _reached_time(self) -> float | None:
        """Time of the last recorded communication point (s), None before the first."""
        return float(self._full_times[self._done - 1]) if self._done else None

    def current(self, refresh: bool = True) -> np.ndarray:
        """The recorded Real variables at the current time, in ``recording.names`` order.

        Parameters
        ----------
        refresh : bool
            Fetch every output of the slaves stepping at the base step first (between
            recorded points only the connected ones are); False: as they stand (after a
            failure). A slower slave's outputs are those it published last either way.

        Raises
        ------
        SlaveError
            When a refresh fails.
        """
        if refresh:
            self._refresh_all()
        row = np.zeros(len(self.recording.names))
        self._record(row)
        return row

    def _refresh_all(self) -> None:
        """Fetch every output of the slaves with step multiple 1 (``l1fmu_handoff_step``
        does the same in C)."""
        for i, m in enumerate(self.multiples):
            if m == 1:
                self._refresh(i)

    @property
    def initialised(self) -> bool:
        """Whether ``initialize`` (or ``set_state``) has run: ``advance_to`` may step."""
        return self._done > 0

    @property
    def step_index(self) -> int:
        """Steps completed since ``initialize``: the master is at ``start + step_index * h``."""
        return self._k

    def results(self) -> Result:
        """Everything recorded since ``initialize`` (views: later steps do not change them).

        Returns
        -------
        Result
            The recorded rows up to the current time, with ``full`` at every communication
            point reached."""
        rec = self.recording
        return Result(rec.names, self._times[:self._row], self._data[:self._row],
                      Result(list(rec.full_rate), self._full_times[:self._done],
                             self._full[:self._done]))

    def initialize(self) -> None:
        """Initialise every slave in dependency order (``_initialize``) and record the start
        time; then ``advance_to`` steps. ``run`` does all of it; a caller stepping itself
        (e.g. an FMU around the master) calls ``close`` at the end.

        Raises
        ------
        SlaveError
            When a slave fails to initialise.
        """
        self._initialize()
        self._record(self._row_values, typed=True)
        self._data[0], self._full[0] = self._row_values, self._row_values[self._full_cols]
        self._row = self._done = 1
        self._loop = self._native_loop(self._full, self._data, self._full_cols)

    def advance_to(self, k_end: int) -> None:
        """Step from the current step index to ``k_end`` (time ``start + k_end * h``), events
        applied at the start of their steps, through the compiled loop where it serves.

        Raises
        ------
        ValueError
            If ``k_end`` is before the current step or past the stop time.
        SlaveError
            When a slave fails; ``results`` still holds every step completed before.
        Interrupted
            On a signal noted by ``handle_signal``, at the next step boundary.
        """
        self.catch_up()
        if not self._k <= k_end <= self.n_steps:
            raise ValueError(f"cannot step from step {self._k} to step {k_end} (the run has "
                             f"{self.n_steps} steps)")
        self._advance(k_end, None)

    def handoff(self, publish: list[str], positions: np.ndarray) -> int | None:
        """Lend the compiled loop to a caller that runs whole steps in C between the master's
        own calls: the scenario FMU's native doStep (``steploop.handoff_step``, registered with
        the layer as its kernel, this ``steploop.Handoff`` as its ``x``).

        Call after ``initialize``; the master keeps the handoff's step, row and next event up
        to date after each of its calls, and ``catch_up`` takes the steps run there back.

        Parameters
        ----------
        publish : list of str
            Recorded variables copied into the caller's ``values`` after each step there.
        positions : ndarray of int
            Their places in ``values``.

        Returns
        -------
        int or None
            The handoff's address; None where the master steps in Python.
        """
        if self._loop is None:
            return None
        names = self.recording.names
        self._handoff = self._loop.handoff([names.index(n) for n in publish], positions)
        self._lend()
        return ctypes.addressof(self._handoff)

    def catch_up(self) -> None:
        """Take over the steps run through the ``handoff`` since the master's last call.

        Raises
        ------
        SlaveError
            The failure the last of them stopped on (``results`` keeps every step before).
        """
        lent = self._handoff
        if lent is None or (lent.k == self._k and not lent.failed):
            return
        self._k, self._row, self._done = lent.k, lent.row, lent.k + 1
        if lent.failed:
            in_refresh, lent.failed = lent.failed == 2, 0
            assert self._loop is not None, "a handoff lends the compiled loop"
            self._native_failure(self._loop.stop, in_refresh)

    def _lend(self) -> None:
        """Write the current step, row and next event's step into the handoff, and the
        overrides and biases in force into the loop it lends."""
        lent = self._handoff
        if lent is not None and self._loop is not None:
            self._loop.sync_events(self._override, self._bias)
            lent.k, lent.row = self._k, self._row
            lent.limit = self.events[self._ev].step if self._ev < len(self.events) \
                else self.n_steps

    def get_state(self) -> dict:
        """Exact snapshot of the run so far: every slave's (``Slave.get_state``), the step,
        the events applied, the published outputs and everything recorded (picklable)."""
        self.catch_up()
        return {"slaves": [s.get_state() for s in self.slaves], "k": self._k, "ev": self._ev,
                "override": [dict(o) for o in self._override],
                "bias": [dict(b) for b in self._bias], "outputs": self._outputs.copy(),
                "start_vals": [v.copy() for v in self._start_vals],
                "row_values": self._row_values.copy(), "row": self._row, "done": self._done,
                "data": self._data[:self._row].copy(), "full": self._full[:self._done].copy()}

    def set_state(self, state: dict) -> None:
        """Continue from a snapshot of ``get_state``, taken by this master or by one of the
        same scenario and stop time (e.g. in a fresh process); ``initialize`` is not called."""
        for slave, slave_state in zip(self.slaves, state["slaves"]):
            slave.set_state(slave_state)
        self._k, self._ev = state["k"], state["ev"]
        self._override = [dict(o) for o in state["override"]]
        self._bias = [dict(b) for b in state["bias"]]
        self._outputs[:] = state["outputs"]  # in place: the slaves' buffers are views of it
        self._start_vals[:] = [v.copy() for v in state["start_vals"]]
        self._row_values[:] = state["row_values"]
        self._row, self._done = state["row"], state["done"]
        self._data[:self._row], self._full[:self._done] = state["data"], state["full"]
        if self._loop is None and self._done:
            self._loop = self._native_loop(self._full, self._data, self._full_cols)
        self._lend()

    def _advance(self, k_end: int, report: Callable[[float], None] | None) -> None:
        """``advance_to`` with progress reports (``report(fraction)``), as ``run`` gives them."""
        rec = self.recording
        loop, k = self._loop, self._k
        try:
            while k < k_end:
                signum = SIGNALS.take()
                if signum is not None:
                    raise Interrupted(signum, self.results(), float(self._full_times[k]))
                while self._ev < len(self.events) and self.events[self._ev].step <= k:
                    self._apply_event(self.events[self._ev])
                    self._ev += 1
                if loop is not None:
                    end = min(k_end, k + CHUNK_STEPS, self.events[self._ev].step
                              if self._ev < len(self.events) else self.n_steps)
                    loop.sync_events(self._override, self._bias)
                    reached = loop.run(k, end, self._row)
                    self._row += reached // rec.decimation - k // rec.decimation
                    self._done = reached + 1
                    if self.time_calls:
                        self.timing.set_real, self.timing.do_step, self.timing.get_real = \
                            loop.times()
                    if reached < end:
                        k = reached
                        self._native_failure(loop.stop)
                    k = end
                    if report is not None:
                        report(k / self.n_steps)
                    continue
                self._python_step(k)
                if k % 1000 == 0 and report is not None:
                    report((k + 1) / self.n_steps)
                k += 1
        finally:
            self._k = k
            self._lend()

    def _python_step(self, k: int) -> None:
        """Step ``k`` of the Python loop: every due slave steps, the outputs are recorded."""
        t = self.start + k * self.h
        record_step = (k + 1) % self.recording.decimation == 0
        if self.algorithm == "jacobi":
            due = [i for i in range(len(self.slaves)) if k % self.multiples[i] == 0]
            for i in due:
                self._gather(i)
            for i in due:
                self._step_slave(i, t)
            for i in range(len(self.slaves)):
                if (k + 1) % self.multiples[i] == 0:
                    self._refresh(i, record_step or self.multiples[i] > 1)
        else:
            for i in self.order:
                if k % self.multiples[i] == 0:
                    self._gather(i)
                    self._step_slave(i, t)
                if (k + 1) % self.multiples[i] == 0:
                    self._refresh(i, record_step or self.multiples[i] > 1)
        self._record(self._row_values, typed=record_step)
        self._full[k + 1] = self._row_values[self._full_cols]
        self._done = k + 2
        if record_step:
            self._data[self._row] = self._row_values
            self._row += 1

    def close(self) -> None:
        """Close every slave; a failing close does not keep the others open (nor does a
        signal: closing is a ``deferred_signals`` region)."""
        first: SlaveError | None = None
        with deferred_signals():
            for slave in self.slaves:
                try:
                    slave.close()
                except SlaveError as err:
                    first = first or err
        if first is not None:
            raise first

    def _initialize(self) -> None:
        """Initialisation in dependency order (``init_order``), so that every slave leaves
        initialisation mode with its inputs set from the outputs of the slaves before it, read
        after those left it (a plant may publish its initial state only then).

        One pass in initialisation mode first gives every input the value its source shows
        there; then, slave by slave, its inputs are set again from the sources (outputs read
        after they left, or in initialisation mode for those still in it), it leaves, and its
        outputs are read. All outputs are read once more before the first step.
        """
        for slave in self.slaves:
            slave.enter_initialization(self.start, self.stop)
        for i, slave in enumerate(self.slaves):
            self._start_vals.append(slave.get_real(self._in_vrs[i]).copy()
                                    if len(self._in_vrs[i]) else np.zeros(0))
        for e in self.events:
            if e.step == 0 and e.is_input:
                self._apply_event(e)
        for i in self.init_order:
            for src in self._sources[i]:
                self._refresh(src)
            self._gather(i)
        left: set[int] = set()
        for i in self.init_order:
            for src in self._sources[i]:
                if src not in left:
                    self._refresh(src)
            self._gather(i)
            self.slaves[i].exit_initialization()
            left.add(i)
            self._refresh(i)
        for i in range(len(self.slaves)):
            self._refresh(i)

    def _native_loop(self, full: np.ndarray, data: np.ndarray, full_cols: np.ndarray):
        """The compiled loop for this run, or None: where a slave has no C calls to give
        (``Slave.native_calls``) or the loop cannot be built (see ``steploop``)."""
        if not self.compiled_loop or self.recording.typed:
            return None
        steps = steploop.library()
        if steps is None:
            return None
        calls = [c for c in (s.native_calls() for s in self.slaves) if c is not None]
        if len(calls) < len(self.slaves):
            return None
        return steploop.NativeLoop(self, calls, full, data, full_cols, steps)

    def _native_failure(self, stop, everything: bool = False) -> None:
        """Raise the error the Python loop would have raised where the compiled one stopped
        (``everything``: in a fetch of every output, ``_refresh_all``)."""
        i, k = int(stop.slave), int(stop.step)
        slave, m = self.slaves[i], self.multiples[i]
        t = self.start + k * self.h
        if stop.call in (steploop.CALL_GET_REAL, steploop.CALL_NON_FINITE):
            everything = everything or (k + 1) % self.recording.decimation == 0 or m > 1
            slave.native_failure(steploop.CALLS[stop.call], int(stop.status), t + self.h,
                                 self._out_vrs[i] if everything else self._hot_vrs[i])
        slave.native_failure(steploop.CALLS[stop.call], int(stop.status), t, None)
        raise SlaveError(slave.name, steploop.CALLS[stop.call], t, f"status {int(stop.status)}",
                         "the compiled loop stopped on this call")  # never passed over

    def _refresh(self, i: int, everything: bool = True) -> None:
        """Fetch, in one call, the hot outputs of slave ``i`` (or all it has to give)."""
        vrs = self._out_vrs[i] if everything else self._hot_vrs[i]
        if len(vrs):
            t0 = _time.perf_counter() if self.time_calls else 0.0
            values = self.slaves[i].get_real(vrs)
            if everything:
                self._out_buf[i][:] = values
            else:
                self._out_buf[i][self._hot_slots[i]] = values
            if self.time_calls:
                self.timing.get_real += _time.perf_counter() - t0

    def _gather(self, i: int) -> None:
        vrs = self._in_vrs[i]
        if not len(vrs):
            return
        vals = self._in_vals[i]
        vals[:] = self._start_vals[i]
        for src, slots, pos in self._gathers[i]:
            vals[pos] = self._out_buf[src][slots]
        scale = self._in_scale[i]
        if scale is not None:  # the compiled loop computes the same, element by element
            pos, factor, offset = scale
            vals[pos] = factor * vals[pos] + offset
        for p, value in self._override[i].items():
            vals[p] = value
        for p, value in self._bias[i].items():
            vals[p] += value
        t0 = _time.perf_counter() if self.time_calls else 0.0
        self.slaves[i].set_real(vrs, vals)
        if self.time_calls:
            self.timing.set_real += _time.perf_counter() - t0

    def _step_slave(self, i: int, t: float) -> None:
        t0 = _time.perf_counter() if self.time_calls else 0.0
        self.slaves[i].do_step(t, self.multiples[i] * self.h)
        if self.time_calls:
            self.timing.do_step += _time.perf_counter() - t0

    def _record(self, row: np.ndarray, typed: bool = False) -> None:
        col = 0
        for i, slots in self._record_plan:
            row[col:col + len(slots)] = self._out_buf[i][slots]
            col += len(slots)
        if typed:
            for i, kind, vrs in self.recording.typed:
                row[col:col + len(vrs)] = self.slaves[i].get_typed(kind, vrs)
                col += len(vrs)

    def _apply_event(self, e: Event) -> None:
        if e.is_input:
            position = {int(vr): p for p, vr in enumerate(self._in_vrs[e.target])}
            for vr, value in zip(e.vrs, e.values):
                p = position[vr]
                if e.action == "override":
                    self._override[e.target][p] = value
                elif e.action == "bias":
                    self._bias[e.target][p] = value
                else:
                    self._override[e.target].pop(p, None)
                    self._bias[e.target].pop(p, None)
            return
        slave = self.slaves[e.target]
        vrs = np.array(e.vrs, dtype=np.intp)
        if e.action == "override":
            slave.set_real(vrs, np.array(e.values))
        elif e.action == "bias":
            slave.set_real(vrs, slave.get_real(vrs) + np.array(e.values))
        else:
            slave.set_real(vrs, np.array(e.values))

def event_step(t_event: float, start: float, h: float) -> int:
    """Macro step at whose start an event at ``t_event`` (s) applies."""
    return max(0, math.ceil((t_event - start) / h - TIME_TOLERANCE))
