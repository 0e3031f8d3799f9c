"""The master's hot loop in C (``steploop.c``) for runs whose slaves all give C calls: FMUs
(their FMI functions) and in-process components (their kernels, ``KernelSlave``).

The Master keeps initialisation, events, signals, progress and errors, and hands the loop
chunks of steps between them; the loop performs exactly the calls of the Python loop, on the
same buffers, so both give the same results bit for bit (``tests/test_master.py``). The library
is compiled once per machine and source version into ``~/.cache/l1fmu`` (or
``$XDG_CACHE_HOME/l1fmu``); without a C compiler the Master keeps its Python loop.

``L1FMU_MASTER_LOOP=python`` in the environment keeps the Python loop (for comparisons).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np

from ..paths import write_atomically
from ..timegrid import TIME_TOLERANCE

LOOP_VARIABLE = "L1FMU_MASTER_LOOP"
"""Environment variable: ``python`` keeps the Master's Python loop."""

CALL_SET_REAL, CALL_DO_STEP, CALL_GET_REAL, CALL_NON_FINITE = 1, 2, 3, 4
CALLS = {CALL_SET_REAL: "fmi2SetReal", CALL_DO_STEP: "fmi2DoStep", CALL_GET_REAL: "fmi2GetReal",
         CALL_NON_FINITE: "fmi2GetReal"}
"""The FMI call of each ``Stop.call`` code (a non-finite output is found after fmi2GetReal)."""

_SOURCE = Path(__file__).with_name("steploop.c")
_PD = ctypes.POINTER(ctypes.c_double)
_PI = ctypes.POINTER(ctypes.c_int64)
_PU = ctypes.POINTER(ctypes.c_uint32)
_PB = ctypes.POINTER(ctypes.c_uint8)


class SlavePlan(ctypes.Structure):
    """``SlavePlan`` of ``steploop.c``."""

    _fields_ = [
        ("component", ctypes.c_void_p), ("set_real", ctypes.c_void_p),
        ("do_step", ctypes.c_void_p), ("get_real", ctypes.c_void_p),
        ("multiple", ctypes.c_int64),
        ("in_vr", _PU), ("in_n", ctypes.c_int64), ("in_val", _PD), ("in_start", _PD),
        ("in_source", _PI), ("in_factor", _PD), ("in_offset", _PD), ("override_on", _PB),
        ("override_value", _PD), ("bias_on", _PB), ("bias_value", _PD),
        ("out_vr", _PU), ("out_n", ctypes.c_int64), ("out_val", _PD),
        ("hot_vr", _PU), ("hot_n", ctypes.c_int64), ("hot_slot", _PI), ("hot_val", _PD),
    ]


class Plan(ctypes.Structure):
    """``Plan`` of ``steploop.c``."""

    _fields_ = [
        ("n_slaves", ctypes.c_int64), ("slaves", ctypes.POINTER(SlavePlan)),
        ("order", _PI), ("jacobi", ctypes.c_int64), ("start", ctypes.c_double),
        ("h", ctypes.c_double), ("decimation", ctypes.c_int64), ("outputs", _PD),
        ("n_full", ctypes.c_int64), ("full_source", _PI), ("full", _PD),
        ("n_record", ctypes.c_int64), ("record_source", _PI), ("data", _PD),
        ("timed", ctypes.c_int64), ("times", ctypes.c_double * 3),
    ]


class Stop(ctypes.Structure):
    """``Stop`` of ``steploop.c``: where a chunk stopped early."""

    _fields_ = [("step", ctypes.c_int64), ("slave", ctypes.c_int64), ("call", ctypes.c_int64),
                ("status", ctypes.c_int64)]


_LIBRARY: list = []
"""The loaded library (a ``ctypes.CDLL``, or None where it cannot be built), once per
process."""
_FMI3: list = []
"""The loaded library for FMI 3.0 slaves (``fmi3_functions``), once per process."""
_KERNEL: list = []
"""The in-process components' calls (``kernel_functions``), once per process."""


def library():
    """``l1fmu_steps`` of the compiled loop, or None (no compiler, or the switch says python)."""
    if os.environ.get(LOOP_VARIABLE, "native").strip().lower() == "python":
        return None
    if not _LIBRARY:
        _LIBRARY.append(_load())
    return None if _LIBRARY[0] is None else _LIBRARY[0].l1fmu_steps


def _load():
    """The compiled library with ``l1fmu_steps``'s signature set, or None (said once)."""
    try:
        path = _build()
    except (OSError, subprocess.CalledProcessError) as exc:
        print(f"note: the master's compiled loop is not available ({exc}); using its Python "
              "loop", file=sys.stderr)
        return None
    lib = ctypes.CDLL(str(path))
    lib.l1fmu_steps.argtypes = [ctypes.POINTER(Plan), ctypes.c_int64, ctypes.c_int64,
                                ctypes.c_int64, ctypes.POINTER(Stop)]
    lib.l1fmu_steps.restype = ctypes.c_int64
    return lib


class Fmi3Slave(ctypes.Structure):
    """``Fmi3Slave`` of ``steploop.c``: an FMI 3.0 instance behind FMI 2-style Real calls."""

    _fields_ = [
        ("instance", ctypes.c_void_p), ("set_float64", ctypes.c_void_p),
        ("get_float64", ctypes.c_void_p), ("do_step", ctypes.c_void_p),
        ("key_var", _PI), ("key_slot", _PI), ("var_vr", _PU), ("var_first", _PI),
        ("var_size", _PI), ("values", _PD), ("listed", _PB), ("call_var", _PI),
        ("call_vr", _PU), ("call_values", _PD), ("last_successful_time", ctypes.c_double),
        ("early_return", ctypes.c_int64),
    ]


FMI3_TERMINATE = 16
"""What ``l1fmu_fmi3_do_step`` returns when the FMU asks to end the simulation with an OK or
Warning status (``Fmi3Slave.early_return``: 1 terminateSimulation, 2 earlyReturn)."""


def fmi3_functions() -> tuple:
    """``l1fmu_fmi3_set_real``, ``l1fmu_fmi3_get_real`` and ``l1fmu_fmi3_do_step`` of the
    compiled library, with their ctypes signatures: the Real calls of an FMI 3.0 slave, in both
    of the Master's loops (whatever ``L1FMU_MASTER_LOOP`` says).

    Raises
    ------
    OSError
        If the library cannot be built (no C compiler).
    """
    if not _FMI3:
        try:
            lib = ctypes.CDLL(str(_build()))
        except subprocess.CalledProcessError as exc:
            raise OSError(f"the compiled loop does not build: {exc.stderr}") from None
        keys = ctypes.POINTER(ctypes.c_uint32)
        calls = (lib.l1fmu_fmi3_set_real, lib.l1fmu_fmi3_get_real, lib.l1fmu_fmi3_do_step)
        for fn in calls[:2]:
            fn.argtypes = [ctypes.c_void_p, keys, ctypes.c_size_t, _PD]
        calls[2].argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        for fn in calls:
            fn.restype = ctypes.c_int
        _FMI3.append(calls)
    return _FMI3[0]


class KernelSlave(ctypes.Structure):
    """``KernelSlave`` of ``steploop.c``: an in-process component behind FMI 2-style Real
    calls, on its own buffers; ``python(t, h, kernel_status)`` is the Python side."""

    _fields_ = [
        ("values", _PD), ("n_values", ctypes.c_int64), ("x", _PD), ("n_x", ctypes.c_int64),
        ("p", _PD), ("n_p", ctypes.c_int64), ("clock", _PD), ("offset", _PI),
        ("inputs", _PI), ("n_inputs", ctypes.c_int64), ("kernel", ctypes.c_void_p),
        ("python", ctypes.c_void_p),
    ]


PYTHON_STEP = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_double, ctypes.c_double, ctypes.c_int32)
"""Signature of ``KernelSlave.python``: FMI status of the step from ``t`` by ``h`` done in
Python (``kernel_status`` 0) or of the kernel failure ``kernel_status`` reported there."""


class Handoff(ctypes.Structure):
    """``Handoff`` of ``steploop.c``: a master's compiled loop lent to ``l1fmu_handoff_step``
    (``Master.handoff``)."""

    _fields_ = [
        ("plan", ctypes.c_void_p), ("stop", ctypes.c_void_p), ("k", ctypes.c_int64),
        ("row", ctypes.c_int64), ("limit", ctypes.c_int64), ("failed", ctypes.c_int64),
        ("tolerance", ctypes.c_double), ("publish_from", _PI), ("publish_to", _PI),
        ("n_publish", ctypes.c_int64),
    ]


def _own_functions() -> tuple[int, int, int, int] | None:
    """Addresses of the loop library's own calls (see ``kernel_functions``, ``handoff_step``),
    or None where the loop does not run (``library``)."""
    if library() is None:
        return None
    if not _KERNEL:
        lib = _LIBRARY[0]   # loaded by library()
        _KERNEL.append(tuple(ctypes.cast(fn, ctypes.c_void_p).value for fn in (
            lib.l1fmu_kernel_set_real, lib.l1fmu_kernel_get_real, lib.l1fmu_kernel_do_step,
            lib.l1fmu_handoff_step)))
    return _KERNEL[0]


def kernel_functions() -> tuple[int, int, int] | None:
    """Addresses of ``l1fmu_kernel_set_real``, ``l1fmu_kernel_get_real`` and
    ``l1fmu_kernel_do_step``, the calls of an in-process component in the compiled loop; None
    where the loop does not run."""
    own = _own_functions()
    return None if own is None else own[:3]


def handoff_step() -> int | None:
    """Address of ``l1fmu_handoff_step``, a kernel for the native layer (``steploop.c``); None
    where the loop does not run."""
    own = _own_functions()
    return None if own is None else own[3]


def _build() -> Path:
    """The compiled loop in the cache folder, built there first if needed (atomically)."""
    source = _SOURCE.read_bytes()
    tag = f"{sysconfig.get_platform()}-{sys.implementation.cache_tag}".encode()
    digest = hashlib.sha256(source + tag).hexdigest()[:16]
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "l1fmu"
    target = cache / f"steploop-{digest}.so"
    if target.is_file():
        return target
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise OSError("no C compiler (cc or gcc) on PATH")
    cache.mkdir(parents=True, exist_ok=True)
    return write_atomically(target, lambda tmp: subprocess.run(
        # no fused multiply-add: a transformed input must be the Python loop's bits
        [cc, "-shared", "-fPIC", "-O2", "-std=c99", "-ffp-contract=off", "-Wall", "-Wextra",
         "-Werror", "-fvisibility=hidden", str(_SOURCE), "-o", str(tmp)], check=True,
        capture_output=True),
        ".so.tmp", 0o755)


def _ptr(a: np.ndarray, kind):
    return a.ctypes.data_as(kind)


class NativeLoop:
    """A Master's plan for the compiled loop; built after initialisation.

    Parameters
    ----------
    master : Master
        Its index tables, buffers and slaves; the loop reads and writes the Master's own
        buffers, so the two loops can take turns.
    calls : list of tuple
        Per slave, ``Slave.native_calls()``: the addresses of its instance and of its
        set-Real, get-Real and do-step functions.
    full, data : ndarray
        The run's full-rate and recorded arrays, written in place.
    full_cols : ndarray
        Record columns kept at full rate.
    """

    def __init__(self, master, calls: list[tuple[int, int, int, int]], full: np.ndarray,
                 data: np.ndarray, full_cols: np.ndarray, steps) -> None:
        self._steps = steps
        self._keep: list = [full, data]
        outputs = master._outputs
        base = master._out_offsets
        n = len(master.slaves)
        plans = (SlavePlan * n)()
        self._overrides = []
        self._synced: tuple = ()
        for i, (component, set_real, get_real, do_step) in enumerate(calls):
            in_vr = np.ascontiguousarray(master._in_vrs[i], dtype=np.uint32)
            source = np.full(len(in_vr), -1, dtype=np.int64)
            for src, slots, pos in master._gathers[i]:
                source[pos] = base[src] + slots
            factor, offset = np.ones(len(in_vr)), np.zeros(len(in_vr))
            scale = master._in_scale[i]
            if scale is not None:
                factor[scale[0]], offset[scale[0]] = scale[1], scale[2]
            on = np.zeros((2, len(in_vr)), dtype=np.uint8)
            value = np.zeros((2, len(in_vr)))
            start = np.ascontiguousarray(master._start_vals[i], dtype=float)
            in_val = np.zeros(len(in_vr))
            out_vr = np.ascontiguousarray(master._out_vrs[i], dtype=np.uint32)
            hot_vr = np.ascontiguousarray(master._hot_vrs[i], dtype=np.uint32)
            hot_slot = np.ascontiguousarray(master._hot_slots[i], dtype=np.int64)
            hot_val = np.zeros(len(hot_vr))
            self._keep += [in_vr, source, factor, offset, on, value, start, in_val, out_vr,
                           hot_vr, hot_slot, hot_val]
            self._overrides.append((on, value))
            plans[i] = SlavePlan(
                component, set_real, do_step, get_real, master.multiples[i],
                _ptr(in_vr, _PU), len(in_vr), _ptr(in_val, _PD), _ptr(start, _PD),
                _ptr(source, _PI), None if scale is None else _ptr(factor, _PD),
                None if scale is None else _ptr(offset, _PD), _ptr(on[0], _PB),
                _ptr(value[0], _PD), _ptr(on[1], _PB), _ptr(value[1], _PD), _ptr(out_vr, _PU),
                len(out_vr), _ptr(master._out_buf[i], _PD), _ptr(hot_vr, _PU), len(hot_vr),
                _ptr(hot_slot, _PI), _ptr(hot_val, _PD))
        order = np.ascontiguousarray(master.order, dtype=np.int64)
        record_source = np.array([base[i] + s for i, slots in master._record_plan for s in slots],
                                 dtype=np.int64)
        self._record_source = record_source
        full_source = np.ascontiguousarray(record_source[full_cols], dtype=np.int64)
        self._keep += [plans, order, record_source, full_source, outputs]
        self.plan = Plan(n, plans, _ptr(order, _PI), int(master.algorithm == "jacobi"),
                         master.start, master.h, master.recording.decimation, _ptr(outputs, _PD),
                         len(full_source), _ptr(full_source, _PI), _ptr(full, _PD),
                         len(record_source), _ptr(record_source, _PI), _ptr(data, _PD),
                         int(master.time_calls))
        self.stop = Stop()
        self._handoff_arrays: tuple = ()

    def handoff(self, columns: list[int], positions: np.ndarray) -> Handoff:
        """A ``Handoff`` of this plan (step, row and limit still to be written) that publishes
        the recorded ``columns`` into the caller's values at ``positions``."""
        sources = np.ascontiguousarray(self._record_source[columns], dtype=np.int64)
        targets = np.ascontiguousarray(positions, dtype=np.int64)
        self._handoff_arrays = (sources, targets)   # alive as long as the newest handoff
        return Handoff(plan=ctypes.addressof(self.plan), stop=ctypes.addressof(self.stop),
                       tolerance=TIME_TOLERANCE, publish_from=_ptr(sources, _PI),
                       publish_to=_ptr(targets, _PI), n_publish=len(columns))

    def sync_events(self, overrides: list[dict], biases: list[dict]) -> None:
        """Copy the Master's current overrides and biases (input position → value) in."""
        if self._synced == (overrides, biases):
            return
        self._synced = ([dict(o) for o in overrides], [dict(b) for b in biases])
        for (on, value), override, bias in zip(self._overrides, overrides, biases):
            on[:] = 0
            for row, table in ((0, override), (1, bias)):
                for p, v in table.items():
                    on[row, p] = 1
                    value[row, p] = v

    def run(self, k0: int, k1: int, first_row: int) -> int:
        """Steps ``k0`` to ``k1 - 1``; the first step not completed (``k1`` on success, else
        ``self.stop`` says where and why)."""
        return self._steps(ctypes.byref(self.plan), k0, k1, first_row, ctypes.byref(self.stop))

    def times(self) -> tuple[float, float, float]:
        """Seconds spent in fmi2SetReal, fmi2DoStep and fmi2GetReal so far (measured only with
        the master's ``time_calls``)."""
        return tuple(self.plan.times)
