"""The FMU backend of the master: any FMI 2.0 co-simulation FMU through fmpy.

Variables are resolved by name once, from ``modelDescription.xml``. The step loop calls the
FMU's C functions directly (fmpy's ctypes prototypes, preallocated value-reference and value
arrays per call site), which is several times cheaper than fmpy's list-building wrappers.
Every status worse than fmi2Warning raises ``SlaveError`` with the component, the call, the
time, the status and the FMU's own log lines.
"""

from __future__ import annotations

import ctypes
import itertools
import math
import os
import threading
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

from .. import tempdirs
from ..errors import L1fmuError, SlaveError
from ..interrupts import check_signals, deferred_signals
from ..names import split_element
from .slave import Port, Slave, description_dependencies

_STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")
_KEYS = itertools.count(1)
_LOGS: dict[int, list[str]] = {}
"""Log lines per slave key; the key is the FMU instance's componentEnvironment."""


def _route_log(env, instance, status, category, message) -> None:
    lines = _LOGS.get(env or 0)
    if lines is None or len(lines) >= _MAX_LOG_LINES:
        return
    label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
    cat = category.decode(errors="replace") if category else ""
    text = message.decode(errors="replace") if message else ""
    lines.append(f"[{label}] {cat}: {text}")


_LOGGER = fmi2CallbackLoggerTYPE(_route_log)
"""One process-wide logger, never freed: fmpy's varargs proxy keeps a single target, so every
FMU instance logs through it and the component environment says which slave a line is for."""


def _install_logger_proxy(callbacks: fmi2CallbackFunctions) -> None:
    from fmpy.logging import addLoggerProxy

    addLoggerProxy(ctypes.byref(callbacks))
_MAX_LOG_LINES = 200
_LOADING = threading.Lock()
"""Held while fmpy loads a binary (it changes the process's working folder meanwhile)."""
EXTRACT_PREFIX = f"{tempdirs.PREFIX}fmu-"
"""Prefix of the temporary folders FMUs are extracted to (``l1fmu.tempdirs.make``)."""
_PINNED: list[ctypes.CDLL] = []
"""pythonfmu libraries whose exit fix is armed: kept loaded until the process exits."""


def arm_pythonfmu_exit_fix(library: ctypes.CDLL) -> bool:
    """Arm the exit fix for pythonfmu's double release in a loaded FMU library built by
    pythonfmu (any pythonfmu FMU, ours or not); do nothing for other libraries.

    pythonfmu 0.7.0's library releases its interpreter state twice at process exit: its static
    destructor (an exit handler registered when the library was loaded) frees the state, then
    its ELF finalizer ``finalizePythonInterpreter`` releases it again, a write into freed memory
    that corrupts the heap ("corrupted double-linked list", rc 134, in some runs). This
    registers ``finalizePythonInterpreter`` as an exit handler of its own, which runs before the
    static destructor (exit handlers run in reverse order), so the state is released once and
    both later releases find it empty. The library is pinned (``RTLD_NODELETE``) so that the
    handler stays valid until exit. l1fmu's own FMUs do the same in their native layer.

    Parameters
    ----------
    library : ctypes.CDLL
        The FMU's shared library, loaded (``FMU2Slave.dll``).

    Returns
    -------
    bool
        Whether the library is pythonfmu's (it exports ``finalizePythonInterpreter``).
    """
    try:
        finalize = ctypes.cast(library.finalizePythonInterpreter, ctypes.c_void_p)
    except AttributeError:
        return False
    pinned = ctypes.CDLL(library._name, mode=os.RTLD_NOLOAD | os.RTLD_NODELETE | os.RTLD_NOW)
    _PINNED.append(pinned)
    libc = ctypes.CDLL(None)
    libc.__cxa_atexit.argtypes = (ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p)
    if libc.__cxa_atexit(finalize, None, None) != 0:
        raise L1fmuError("cannot register the exit handler of a pythonfmu FMU")
    return True


def read_ports(path: Path) -> tuple[dict[str, Port], dict[str, list[str]]]:
    """Ports of an FMU's scalar variables, and structured-name groups (``eta`` → ``eta[1..6]``).

    Raises
    ------
    L1fmuError
        If the file is not a readable FMI 2.0 co-simulation FMU.
    """
    return _ports(_read_description(path))


def _read_description(path: Path):
    """The FMU's model description, checked to be FMI 2.0 co-simulation."""
    try:
        md = read_model_description(str(path))
    except Exception as exc:
        raise L1fmuError(f"cannot read {path}: {exc}") from None
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        raise L1fmuError(f"{path} is not an FMI 2.0 co-simulation FMU "
                         f"(fmiVersion {md.fmiVersion})")
    member = binary_member(md)
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
    if member not in names:
        others = sorted({n.split("/")[1] for n in names
                         if n.startswith("binaries/") and n.count("/") >= 2})
        has = f"it has binaries for {', '.join(others)}" if others else "it has no binaries"
        raise L1fmuError(f"{path} has no binary for this platform ({member}; {has})")
    return md


def binary_member(md) -> str:
    """The archive member of an FMI 2.0 co-simulation FMU's binary for this platform."""
    return f"binaries/linux64/{md.coSimulation.modelIdentifier}.so"


@dataclass(frozen=True)
class FmuPort(Port):
    """A port of an FMU variable, with what its model description declares about its values.

    Attributes
    ----------
    min, max : float or None
        Declared bounds (of the variable, else of its declared type).
    items : tuple of (str, int)
        Enumeration items: name and value.
    type_name : str
        Name of the declared type, if any.
    """

    min: float | None = None
    max: float | None = None
    items: tuple[tuple[str, int], ...] = ()
    type_name: str = ""


_INT32 = (-2**31, 2**31 - 1)


def value_problem(port: Port, value: object) -> str | None:
    """Why ``value`` cannot be set to an FMU variable of ``port``'s declared type and bounds, or
    None. No value is truncated or converted to another type: an Integer takes an integer (or a
    float with an integral value), a Boolean ``true``/``false``, a String a string, a Real a
    finite number, an Enumeration one of its items, by name or value."""
    kind = port.type
    # a plain Port (not an FMU's) declares no items and no bounds
    items = port.items if isinstance(port, FmuPort) else ()
    type_name = port.type_name if isinstance(port, FmuPort) else ""
    if kind == "Real":
        if not isinstance(value, (int, float)) or isinstance(value, bool) or \
                not math.isfinite(value):
            return f"{port.name} is a Real: it needs a finite number, got {value!r}"
    elif kind in ("Integer", "Enumeration"):
        if kind == "Enumeration" and isinstance(value, str):
            names = [name for name, _ in items]
            if value in names:
                return None
            return (f"{port.name} is an Enumeration ({type_name}): {value!r} is none of "
                    f"its items ({_items(items)})")
        # a whole number: an int, or a float with an integral value
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                (isinstance(value, float) and not value.is_integer()):
            what = "an integer" if kind == "Integer" else "the name or value of an item"
            return f"{port.name} is an {kind}: it needs {what}, got {value!r}"
        if kind == "Enumeration" and int(value) not in [v for _, v in items]:
            return (f"{port.name} is an Enumeration ({type_name}): {int(value)} is none of "
                    f"its items ({_items(items)})")
        if not _INT32[0] <= value <= _INT32[1]:
            return f"{port.name} is an {kind}: {int(value)} is outside the 32-bit range"
    elif kind == "Boolean":
        if not isinstance(value, bool):
            return f"{port.name} is a Boolean: it needs true or false, got {value!r}"
        return None
    elif kind == "String":
        if not isinstance(value, str):
            return f"{port.name} is a String: it needs a string, got {value!r}"
        return None
    else:
        return f"{port.name} is of type {kind}, which l1fmu cannot set"
    # value is a number here: an item's name was answered above
    low, high = (port.min, port.max) if isinstance(port, FmuPort) else (None, None)
    if low is not None and value < low:
        return f"{port.name} = {value!r} is below its minimum {low:g}"
    if high is not None and value > high:
        return f"{port.name} = {value!r} is above its maximum {high:g}"
    return None


def _items(items: tuple[tuple[str, int], ...]) -> str:
    return ", ".join(f"{value} {name}" for name, value in items)


def _bound(text: str | None, kind: str) -> float | None:
    if text is None:
        return None
    return float(text) if kind == "Real" else int(text)


def _ports(md) -> tuple[dict[str, Port], dict[str, list[str]]]:
    ports: dict[str, Port] = {}
    members: dict[str, list[tuple[tuple[int, ...], str]]] = {}
    for v in md.modelVariables:
        declared = v.declaredType
        unit = v.unit or (declared.unit if declared is not None else None) or ""
        low = v.min if v.min is not None else getattr(declared, "min", None)
        high = v.max if v.max is not None else getattr(declared, "max", None)
        items = tuple((i.name, int(i.value)) for i in declared.items) if declared else ()
        ports[v.name] = FmuPort(v.name, v.valueReference, v.type, v.causality,
                                v.variability or "continuous", unit, v.start,
                                min=_bound(low, v.type), max=_bound(high, v.type), items=items,
                                type_name=declared.name if declared is not None else "")
        element = split_element(v.name)
        if element is not None:
            members.setdefault(element[0], []).append((element[1], v.name))
    groups = {base: [name for _, name in sorted(items)] for base, items in members.items()}
    return ports, groups


def load_fmu2(md: Any, unzipped: str, instance_name: str) -> FMU2Slave:
    """Load an extracted FMI 2.0 FMU's binary with fmpy, leaving the working folder as it was.

    fmpy changes into the binary's folder to load it, and stays there if loading fails. The
    working folder is the process's: two threads loading at once must take turns, else one
    restores the other's binary folder, which is removed with that instance (every later
    relative path of the process then fails). Every load of l1fmu's goes through here.

    Parameters
    ----------
    md : fmpy.model_description.ModelDescription
        The FMU's model description.
    unzipped : str
        The folder the FMU was extracted to.
    instance_name : str
        The instance name fmpy passes to ``fmi2Instantiate``.

    Returns
    -------
    fmpy.fmi2.FMU2Slave
        The loaded library, not yet instantiated.
    """
    with _LOADING:
        cwd = os.getcwd()
        try:
            return FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                             modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=instance_name)
        finally:
            os.chdir(cwd)


class FmuSlave(Slave):
    """An FMU instance driven through its C API.

    Parameters
    ----------
    name : str
        Instance name in the scenario.
    path : path
        The ``.fmu`` file; it is extracted to a temporary folder removed by ``close``.
    """

    def __init__(self, name: str, path: Path):
        self.name = name
        self.path = Path(path)
        self._unzipped: str | None = None
        self._fmu: FMU2Slave | None = None
        """fmpy's handle of the loaded library, from instantiation until ``close``."""
        self._key: int | None = None
        """This slave's key in ``_LOGS``, once its callbacks are made."""
        self._instantiated = False
        self._initialized = False
        self._broken = False
        self._time = 0.0
        self._log: list[str] = []
        self._buffers: dict[bytes, tuple] = {}
        # a signal (SIGINT, SIGTERM) is only noted while the FMU is extracted and instantiated,
        # and raised after that, with the instance freed and its folder removed
        with deferred_signals():
            try:
                self.md = _read_description(self.path)
                self.ports, self.groups = _ports(self.md)
                self._unzipped = unzipped = str(tempdirs.make("fmu"))
                extract(str(self.path), unzipdir=unzipped)
                self._instantiate(unzipped)
                check_signals()
            except BaseException:
                self.close()
                raise

    def _instantiate(self, unzipped: str) -> None:
        name = self.name
        library = Path(unzipped, binary_member(self.md))
        try:
            self._fmu = load_fmu2(self.md, unzipped, name)
        except Exception as exc:  # not loadable, or a function missing (fmpy binds them all)
            cause = exc.__context__ if isinstance(exc.__context__, OSError) else exc
            reason = str(cause).replace(f"{library}: ", "").replace(str(library), library.name)
            raise L1fmuError(f"component '{name}': {binary_member(self.md)} of {self.path} "
                             f"cannot be loaded: {reason} (`l1fmu check` tells more)") from None
        arm_pythonfmu_exit_fix(self._fmu.dll)
        self._callbacks = self._make_callbacks()
        f = self._fmu._functions
        self._component = f["fmi2Instantiate"](
            name.encode(), 1, self.md.guid.encode(),
            Path(unzipped, "resources").as_uri().encode(),
            ctypes.byref(self._callbacks), 0, 1)
        if not self._component:
            raise SlaveError(name, "fmi2Instantiate", 0.0, "failed", self._log_text())
        self._instantiated = True
        self._fmu.component = self._component
        self._set_real_c = f["fmi2SetReal"]
        self._get_real_c = f["fmi2GetReal"]
        self._do_step_c = f["fmi2DoStep"]

    # ---- logging ----------------------------------------------------------------------
    def _make_callbacks(self) -> fmi2CallbackFunctions:
        """Callbacks whose component environment routes the FMU's log lines to this slave."""
        from fmpy import calloc, free

        self._key = next(_KEYS)
        _LOGS[self._key] = self._log
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = _LOGGER
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        callbacks.componentEnvironment = ctypes.c_void_p(self._key)
        _install_logger_proxy(callbacks)
        return callbacks

    def _log_text(self) -> str:
        return "\n".join(f"  FMU log: {line}" for line in self._log[-20:])

    def _functions(self) -> dict[str, Any]:
        """fmpy's prototypes of the FMU's C functions, by name. Only while the FMU is loaded:
        from the constructor (which fails without it) until ``close``."""
        assert self._fmu is not None, f"component '{self.name}' is closed"
        return self._fmu._functions

    def _check(self, status: int, call: str) -> None:
        if status > 1:
            if status >= 3:
                self._broken = True
            label = _STATUS[status] if status < len(_STATUS) else str(status)
            raise SlaveError(self.name, call, self._time, f"fmi2{label}", self._log_text())

    def dependencies(self):
        """What the model description declares (``l1fmu.cosim.slave.description_dependencies``)."""
        return description_dependencies(self.md)

    # ---- calls ----------------------------------------------------------------------------
    def set_start(self, values: dict[str, object]) -> None:
        """Set parameters and start values by name: a value, or one per element of a group,
        each already checked by ``value_problem`` (scenario validation)."""
        f = self._functions()
        for name, value in values.items():
            ports = self.resolve(name)
            # as the scenario gives them (checked, so a Real's is a number): converted below
            given: list[Any] = list(np.ravel(np.asarray(value, dtype=object))) \
                if isinstance(value, (list, tuple, np.ndarray)) else [value]
            for port, v in zip(ports, given * len(ports) if len(given) == 1 else given):
                vr = (ctypes.c_uint * 1)(port.value_reference)
                if port.type == "Real":
                    status = f["fmi2SetReal"](self._component, vr, 1,
                                              (ctypes.c_double * 1)(float(v)))
                elif port.type in ("Integer", "Enumeration"):
                    number = dict(getattr(port, "items", ())).get(v, v)   # an item's name
                    status = f["fmi2SetInteger"](self._component, vr, 1,
                                                 (ctypes.c_int * 1)(int(number)))
                elif port.type == "Boolean":
                    status = f["fmi2SetBoolean"](self._component, vr, 1,
                                                 (ctypes.c_int * 1)(int(bool(v))))
                else:
                    status = f["fmi2SetString"](self._component, vr, 1,
                                                (ctypes.c_char_p * 1)(str(v).encode()))
                self._check(status, f"fmi2Set{port.type} {port.name}")

    def enter_initialization(self, t0: float, stop: float) -> None:
        self._time = float(t0)
        f = self._functions()
        self._check(f["fmi2SetupExperiment"](self._component, 0, 0.0, float(t0), 1, float(stop)),
                    "fmi2SetupExperiment")
        self._check(f["fmi2EnterInitializationMode"](self._component),
                    "fmi2EnterInitializationMode")

    def exit_initialization(self) -> None:
        self._check(self._functions()["fmi2ExitInitializationMode"](self._component),
                    "fmi2ExitInitializationMode")
        self._initialized = True

    def _buffer(self, vrs: np.ndarray) -> tuple:
        key = vrs.tobytes()
        entry = self._buffers.get(key)
        if entry is None:
            vr_c = np.ascontiguousarray(vrs, dtype=np.uint32)
            values = np.zeros(len(vrs))
            entry = (vr_c, values, vr_c.ctypes.data_as(ctypes.POINTER(ctypes.c_uint)),
                     values.ctypes.data_as(ctypes.POINTER(ctypes.c_double)), len(vrs))
            self._buffers[key] = entry
        return entry

    def set_real(self, vrs: np.ndarray, values: np.ndarray) -> None:
        _, buf, vr_p, val_p, n = self._buffer(vrs)
        buf[:] = values
        status = self._set_real_c(self._component, vr_p, n, val_p)
        if status > 1:
            self._check(status, "fmi2SetReal")

    def get_real(self, vrs: np.ndarray) -> np.ndarray:
        """Values of Real variables; the array is reused by the next call with the same vrs."""
        _, buf, vr_p, val_p, n = self._buffer(vrs)
        status = self._get_real_c(self._component, vr_p, n, val_p)
        if status > 1:
            self._check(status, "fmi2GetReal")
        if not np.isfinite(buf).all():
            bad_vrs = set(vrs[~np.isfinite(buf)].tolist())
            bad = [p.name for p in self.ports.values()
                   if p.type == "Real" and p.value_reference in bad_vrs]
            shown = ", ".join(bad[:6]) + (f" and {len(bad) - 6} more" if len(bad) > 6 else "")
            raise SlaveError(self.name, "fmi2GetReal", self._time, "non-finite value",
                             f"  {shown} {'is' if len(bad) == 1 else 'are'} not finite\n"
                             f"{self._log_text()}")
        return buf

    def get_typed(self, kind: str, vrs: np.ndarray) -> np.ndarray:
        """Integer or Enumeration (``fmi2GetInteger``) or Boolean (``fmi2GetBoolean``) values,
        as numbers (Boolean: 0 or 1)."""
        call = "fmi2GetBoolean" if kind == "Boolean" else "fmi2GetInteger"
        vr_c = (ctypes.c_uint * len(vrs))(*(int(v) for v in vrs))
        values = (ctypes.c_int * len(vrs))()
        self._check(self._functions()[call](self._component, vr_c, len(vrs), values), call)
        return np.array(values[:], dtype=float) if kind != "Boolean" else \
            np.array([float(v != 0) for v in values])

    def do_step(self, t: float, h: float) -> None:
        self._time = t
        status = self._do_step_c(self._component, t, h, 1)
        if status > 1:
            self._check(status, "fmi2DoStep")
        self._time = t + h

    def native_calls(self) -> tuple[int, int, int, int]:
        """Addresses of the instance and of its fmi2SetReal, fmi2GetReal and fmi2DoStep, for the
        master's compiled loop (``steploop``)."""
        set_real, get_real, do_step = (ctypes.cast(fn, ctypes.c_void_p).value for fn in (
            self._set_real_c, self._get_real_c, self._do_step_c))
        # bound symbols of a loaded library (ctypes refuses missing ones): never NULL
        assert set_real is not None and get_real is not None and do_step is not None
        return self._component, set_real, get_real, do_step

    def native_failure(self, call: str, status: int, t: float, vrs: np.ndarray | None) -> None:
        """Raise the ``SlaveError`` of a call that failed in the compiled loop at time ``t``:
        ``status`` > 1, or < 0 for non-finite outputs of ``vrs`` (fetched again to name them)."""
        self._time = t
        if status < 0:
            if vrs is None:
                raise SlaveError(self.name, call, t, "non-finite value", self._log_text())
            self.get_real(vrs)
        self._check(status, call)

    def terminate(self) -> bool:
        """``fmi2Terminate`` where the state allows it (initialised, no Error or Fatal before).

        Returns
        -------
        bool
            Whether the instance can be reset and used for another run.
        """
        if not self._instantiated or self._broken:
            return False
        if self._initialized:
            self._initialized = False
            return self._functions()["fmi2Terminate"](self._component) <= 1
        return True

    def reset(self) -> None:
        """``fmi2Reset``: back to the instantiated state, ready for ``set_start``."""
        self._check(self._functions()["fmi2Reset"](self._component), "fmi2Reset")
        self._time = 0.0
        self._initialized = False
        self._log.clear()

    def close(self) -> None:
        """Terminate (if initialised), free the instance, unload and remove the extraction
        (a ``deferred_signals`` region: a signal does not cut it short)."""
        with deferred_signals():
            try:
                if self._instantiated and self._fmu is not None:
                    self.terminate()
                    self._fmu._functions["fmi2FreeInstance"](self._component)
                    self._instantiated = False
                if self._fmu is not None:
                    self._fmu.freeLibrary()
                    self._fmu = None
            finally:
                if self._key is not None:
                    _LOGS.pop(self._key, None)
                if self._unzipped is not None:
                    tempdirs.remove(self._unzipped)
                    self._unzipped = None
