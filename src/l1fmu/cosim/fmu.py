"""The FMU backend of the master: any FMI 2.0 or 3.0 co-simulation FMU through fmpy.

Variables are resolved by name once, from ``modelDescription.xml``. The step loop calls the
FMU's C functions directly (fmpy's ctypes prototypes, preallocated value-reference and value
arrays per call site), which is several times cheaper than fmpy's list-building wrappers.
Every status worse than Warning raises ``SlaveError`` with the component, the call, the
time, the status and the FMU's own log lines.

FMI 3.0: every element of a variable is a scalar port with a structured name (``y[1]``,
``A[2,1]``; ``l1fmu.names``), Float64 ports are the Real ones, the integer types are Integer
ports (each within its own range), Boolean, String and Enumeration keep their names. A port's
``value_reference`` is then a key, one per element (``_layout3``); the FMU's Float64 calls go
through ``steploop.c``'s FMI 3.0 functions, which set and get whole variables.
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
from typing import Any, cast

import numpy as np
from fmpy import extract, platform_tuple, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2Byte, fmi2CallbackAllocateMemoryTYPE,
                       fmi2CallbackFreeMemoryTYPE, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE,
                       fmi2FMUstate)
from fmpy.fmi3 import FMU3Slave, fmi3IntermediateUpdateCallback, fmi3LogMessageCallback

from .. import tempdirs
from ..errors import L1fmuError, SlaveError
from ..interrupts import check_signals, deferred_signals
from ..names import split_element
from . import steploop
from .ordering import Dependencies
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
_LOGGER3 = fmi3LogMessageCallback(
    lambda env, status, category, message: _route_log(env, None, status, category, message))
"""The same for FMI 3.0 instances (whose log callback has no varargs and no instance)."""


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
    """Ports of an FMU's scalar variables (FMI 3.0: of every array element), and
    structured-name groups (``eta`` → ``eta[1..6]``).

    Raises
    ------
    L1fmuError
        If the file is not a readable FMI 2.0 or 3.0 co-simulation FMU.
    """
    return _ports(_read_description(path))


def is_fmi3(md) -> bool:
    """Whether a model description (fmpy's) is FMI 3.0's."""
    return str(md.fmiVersion).startswith("3.")


def has_fmu_state(md) -> bool:
    """Whether an FMU (fmpy's model description) offers what ``FmuSlave.get_state`` takes: FMI
    2.0 co-simulation with canGetAndSetFMUstate and canSerializeFMUstate."""
    cs = md.coSimulation
    return not is_fmi3(md) and cs is not None and bool(cs.canGetAndSetFMUstate) \
        and bool(cs.canSerializeFMUstate)


def _read_description(path: Path):
    """The FMU's model description, checked to be FMI 2.0 or 3.0 co-simulation."""
    try:
        md = read_model_description(str(path))
    except Exception as exc:
        raise L1fmuError(f"cannot read {path}: {exc}") from None
    if (md.fmiVersion != "2.0" and not is_fmi3(md)) or md.coSimulation is None:
        raise L1fmuError(f"{path} is not an FMI 2.0 or 3.0 co-simulation FMU "
                         f"(fmiVersion {md.fmiVersion}"
                         f"{'' if md.coSimulation is not None else ', no CoSimulation'})")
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
    """The archive member of a co-simulation FMU's binary for this platform."""
    folder = platform_tuple if is_fmi3(md) else "linux64"
    return f"binaries/{folder}/{md.coSimulation.modelIdentifier}.so"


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
    fmi_type : str
        FMI 3.0: the variable's own type (``Float64``, ``UInt8``, ...); empty for FMI 2.0.
    """

    min: float | None = None
    max: float | None = None
    items: tuple[tuple[str, int], ...] = ()
    type_name: str = ""
    fmi_type: str = ""


_INT32 = (-2**31, 2**31 - 1)
_FMI3_CTYPES: dict[str, Any] = {
    "Int8": ctypes.c_int8, "UInt8": ctypes.c_uint8, "Int16": ctypes.c_int16,
    "UInt16": ctypes.c_uint16, "Int32": ctypes.c_int32, "UInt32": ctypes.c_uint32,
    "Int64": ctypes.c_int64, "UInt64": ctypes.c_uint64, "Float64": ctypes.c_double,
    "Boolean": ctypes.c_bool, "String": ctypes.c_char_p}
"""C type of each FMI 3.0 type l1fmu sets and gets (an Enumeration is an Int64)."""
_FMI3_RANGES = {name: (-2**(8 * ctypes.sizeof(c) - 1), 2**(8 * ctypes.sizeof(c) - 1) - 1)
                if name.startswith("Int") else (0, 2**(8 * ctypes.sizeof(c)) - 1)
                for name, c in _FMI3_CTYPES.items() if "Int" in name}
_FMI3_RANGES["Enumeration"] = _FMI3_RANGES["Int64"]
_FMI3_KINDS = {"Float64": "Real", "Boolean": "Boolean", "String": "String",
               "Enumeration": "Enumeration", **{name: "Integer" for name in _FMI3_RANGES}}
"""The port type of each FMI 3.0 type l1fmu sets and gets (the others keep their own)."""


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
        fmi_type = port.fmi_type if isinstance(port, FmuPort) else ""
        low, high = _FMI3_RANGES.get(fmi_type, _INT32)
        if not low <= value <= high:
            if fmi_type:
                return (f"{port.name} is an {fmi_type}: {int(value)} is outside its range "
                        f"{low}..{high}")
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
    if is_fmi3(md):
        return _ports3(md)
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


def _layout3(md) -> tuple[list[tuple[Any, int]], dict[int, list[int]]]:
    """The keys of an FMI 3.0 FMU's scalars: one per element of every variable, in the order of
    the model description (an array's elements in row-major order).

    Returns
    -------
    elements : list of (variable, int)
        Per key: its variable (fmpy's) and the element's place in it (0 for a scalar).
    keys : dict
        ``id(variable)`` → its keys; an ``<Alias>`` has its variable's.
    """
    elements: list[tuple[Any, int]] = []
    keys: dict[int, list[int]] = {}
    for v in md.modelVariables:
        if v.alias is None:
            size = int(np.prod(v.shape)) if v.shape else 1
            keys[id(v)] = list(range(len(elements), len(elements) + size))
            elements += [(v, e) for e in range(size)]
    for v in md.modelVariables:
        if v.alias is not None:
            keys[id(v)] = keys[id(v.alias)]
    return elements, keys


def _element_names(v) -> list[str]:
    """Structured names of a variable's elements (``y[1]``, ``A[2,1]``), row-major."""
    if not v.shape:
        return [v.name]
    return [f"{v.name}[{','.join(str(i + 1) for i in index)}]"
            for index in np.ndindex(*v.shape)]


def _starts3(v, kind: str, size: int) -> list[Any]:
    """Declared start value of each element of an FMI 3.0 variable (None where none is)."""
    if v.start is None:
        return [None] * size
    parts = [v.start] if kind == "String" else str(v.start).split()
    if kind == "Real":
        values: list[Any] = [float(x) for x in parts]
    elif kind == "Boolean":
        values = [x in ("true", "1") for x in parts]
    elif kind in ("Integer", "Enumeration"):
        values = [int(x) for x in parts]
    else:
        values = parts
    return values * size if len(values) == 1 else values


def _ports3(md) -> tuple[dict[str, Port], dict[str, list[str]]]:
    """``_ports`` of an FMI 3.0 FMU: a port per element, keyed by ``_layout3``."""
    _, keys = _layout3(md)
    ports: dict[str, Port] = {}
    groups: dict[str, list[str]] = {}
    members: dict[str, list[tuple[tuple[int, ...], str]]] = {}
    for v in md.modelVariables:
        declared = v.declaredType
        kind = _FMI3_KINDS.get(v.type, v.type)
        unit = v.unit or (declared.unit if declared is not None else None) or ""
        low = v.min if v.min is not None else getattr(declared, "min", None)
        high = v.max if v.max is not None else getattr(declared, "max", None)
        items = tuple((i.name, int(i.value)) for i in declared.items) \
            if declared is not None and kind == "Enumeration" else ()
        variability = v.variability or ("continuous" if v.type.startswith("Float") else "discrete")
        names = _element_names(v)
        for name, key, start in zip(names, keys[id(v)], _starts3(v, kind, len(names))):
            ports[name] = FmuPort(name, key, kind, v.causality, variability, unit, start,
                                  min=_bound(low, kind), max=_bound(high, kind), items=items,
                                  type_name=declared.name if declared is not None else "",
                                  fmi_type=v.type)
        if v.shape:
            groups[v.name] = names
        elif (element := split_element(v.name)) is not None:
            members.setdefault(element[0], []).append((element[1], v.name))
    groups.update({base: [name for _, name in sorted(items)] for base, items in members.items()})
    return ports, groups


def fmu_dependencies(md) -> Dependencies:
    """The dependencies an FMU's model description declares, by port value reference
    (``l1fmu.cosim.slave.description_dependencies``; FMI 3.0: by key, every element of an
    output depending on every element of the inputs its variable lists)."""
    if not is_fmi3(md):
        return description_dependencies(md)
    _, keys = _layout3(md)
    return description_dependencies(md, lambda v: keys[id(v)] if v.type == "Float64" else [])


def _load_locked(cls, md: Any, unzipped: str, instance_name: str):
    """fmpy's ``cls`` (FMU2Slave or FMU3Slave) for an extracted FMU, under ``_LOADING``."""
    with _LOADING:
        cwd = os.getcwd()
        try:
            return cls(guid=md.guid, unzipDirectory=unzipped,
                       modelIdentifier=md.coSimulation.modelIdentifier,
                       instanceName=instance_name)
        finally:
            os.chdir(cwd)


def load_fmu3(md: Any, unzipped: str, instance_name: str) -> FMU3Slave:
    """``load_fmu2`` for an FMI 3.0 FMU (the same lock): fmpy's FMU3Slave, not instantiated."""
    return _load_locked(FMU3Slave, md, unzipped, instance_name)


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
    return _load_locked(FMU2Slave, md, unzipped, instance_name)


class FmuSlave(Slave):
    """An FMU instance (FMI 2.0 or 3.0) driven through its C API.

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
        self._api = "fmi2"
        """Prefix of the FMU's C functions: ``fmi2`` or ``fmi3``."""
        self._calls = {name: name for name in ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep")}
        """The FMU's own name of each Real call (FMI 3.0: fmi3SetFloat64, ...)."""
        # a signal (SIGINT, SIGTERM) is only noted while the FMU is extracted and instantiated,
        # and raised after that, with the instance freed and its folder removed
        with deferred_signals():
            try:
                self.md = _read_description(self.path)
                self.ports, self.groups = _ports(self.md)
                self._unzipped = unzipped = str(tempdirs.make("fmu"))
                extract(str(self.path), unzipdir=unzipped)
                if is_fmi3(self.md):
                    self._instantiate3(unzipped)
                else:
                    self._instantiate(unzipped)
                check_signals()
            except BaseException:
                self.close()
                raise

    def _load(self, unzipped: str, loader) -> None:
        """Load the binary with ``loader`` (``load_fmu2`` or ``load_fmu3``) into ``_fmu``."""
        library = Path(unzipped, binary_member(self.md))
        try:
            self._fmu = loader(self.md, unzipped, self.name)
        except Exception as exc:  # not loadable, or a function missing (fmpy binds them all)
            cause = exc.__context__ if isinstance(exc.__context__, OSError) else exc
            reason = str(cause).replace(f"{library}: ", "").replace(str(library), library.name)
            raise L1fmuError(f"component '{self.name}': {binary_member(self.md)} of {self.path} "
                             f"cannot be loaded: {reason} (`l1fmu check` tells more)") from None
        arm_pythonfmu_exit_fix(self._fmu.dll)

    def _instantiate(self, unzipped: str) -> None:
        name = self.name
        self._load(unzipped, load_fmu2)
        assert self._fmu is not None
        self._callbacks = self._make_callbacks()
        f = self._fmu._functions
        self._component = self._instance = f["fmi2Instantiate"](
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

    def _instantiate3(self, unzipped: str) -> None:
        """FMI 3.0: instantiate, and make the ``Fmi3Slave`` of ``steploop.c`` that the Real
        calls go through (``_component`` is its address, ``_instance`` the FMU's)."""
        name = self.name
        self._api = "fmi3"
        self._calls = {"fmi2SetReal": "fmi3SetFloat64", "fmi2GetReal": "fmi3GetFloat64",
                       "fmi2DoStep": "fmi3DoStep"}
        try:
            self._set_real_c, self._get_real_c, self._do_step_c = steploop.fmi3_functions()
        except OSError as exc:
            raise L1fmuError(f"component '{name}': FMI 3.0 FMUs need l1fmu's compiled step "
                             f"functions, which are not available: {exc}") from None
        self._load(unzipped, load_fmu3)
        assert self._fmu is not None
        self._key = next(_KEYS)
        _LOGS[self._key] = self._log
        f = self._fmu._functions
        self._instance = f["fmi3InstantiateCoSimulation"](
            name.encode(), self.md.guid.encode(),
            (str(Path(unzipped, "resources")) + os.sep).encode(), False, True, False, False,
            None, 0, ctypes.c_void_p(self._key), _LOGGER3, fmi3IntermediateUpdateCallback())
        if not self._instance:
            raise SlaveError(name, "fmi3InstantiateCoSimulation", 0.0, "failed",
                             self._log_text())
        self._instantiated = True
        self._fmu.component = self._instance
        self._elements, keys = _layout3(self.md)
        floats = [v for v in self.md.modelVariables if v.alias is None and v.type == "Float64"]
        size = np.array([len(keys[id(v)]) for v in floats], dtype=np.int64)
        first = np.concatenate([[0], np.cumsum(size)]).astype(np.int64)
        key_var = np.full(len(self._elements), -1, dtype=np.int64)
        key_slot = np.full(len(self._elements), -1, dtype=np.int64)
        for i, v in enumerate(floats):
            key_var[keys[id(v)]] = i
            key_slot[keys[id(v)]] = first[i] + np.arange(size[i])
        n_values = int(first[-1])
        i64, u32 = ctypes.POINTER(ctypes.c_int64), ctypes.POINTER(ctypes.c_uint32)
        f64, u8 = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_uint8)
        # the tables and scratch arrays of steploop.c's Fmi3Slave, in its field order
        arrays: list[tuple[np.ndarray, Any]] = [(key_var, i64), (key_slot, i64),
                  (np.array([v.valueReference for v in floats], dtype=np.uint32), u32),
                  (first[:-1].copy(), i64), (size, i64), (np.zeros(n_values), f64),
                  (np.zeros(len(floats), dtype=np.uint8), u8),
                  (np.zeros(len(floats), dtype=np.int64), i64),
                  (np.zeros(len(floats), dtype=np.uint32), u32), (np.zeros(n_values), f64)]
        self._adapter_arrays = [a for a, _ in arrays]
        self._float_values, self._key_slot = arrays[5][0], key_slot
        self._typed_values: dict[int, list[Any]] = {}
        self._start_shadows()
        calls = [ctypes.cast(f[c], ctypes.c_void_p).value
                 for c in ("fmi3SetFloat64", "fmi3GetFloat64", "fmi3DoStep")]
        self._adapter = steploop.Fmi3Slave(self._instance, *calls,
                                           *(a.ctypes.data_as(t) for a, t in arrays))
        self._component = ctypes.addressof(self._adapter)

    def _start_shadows(self) -> None:
        """FMI 3.0: the values l1fmu keeps of every variable it may set, from the declared
        starts (an array is set whole: the elements not given keep these)."""
        starts = {p.value_reference: p.start for p in self.ports.values()}
        self._typed_values.clear()
        for k, (v, _) in enumerate(self._elements):
            if v.type == "Float64":
                self._float_values[self._key_slot[k]] = 0.0 if starts[k] is None else starts[k]
            else:
                self._typed_values.setdefault(id(v), []).append(starts[k])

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
            if status == steploop.FMI3_TERMINATE and self._api == "fmi3":
                self._broken = False   # the FMU asked to stop: fmi3Terminate is the next call
                what = "terminateSimulation" if self._adapter.early_return == 1 else "earlyReturn"
                raise SlaveError(self.name, call, self._time, f"{what} requested",
                                 self._log_text())
            label = _STATUS[status] if status < len(_STATUS) else str(status)
            raise SlaveError(self.name, call, self._time, f"{self._api}{label}",
                             self._log_text())

    def dependencies(self) -> Dependencies:
        """What the model description declares (``fmu_dependencies``)."""
        return fmu_dependencies(self.md)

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
            pairs = list(zip(ports, given * len(ports) if len(given) == 1 else given))
            if self._api == "fmi3":
                self._set_start3(name, pairs)
                continue
            for port, v in pairs:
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

    def _set_start3(self, name: str, pairs: list[tuple[Port, Any]]) -> None:
        """FMI 3.0 ``set_start`` of one name: its Float64 elements through the Real call, the
        others into their variables' kept values, each such variable then set whole."""
        reals = [(p.value_reference, float(v)) for p, v in pairs if p.type == "Real"]
        if reals:
            _, buf, vr_p, val_p, n = self._buffer(np.array([k for k, _ in reals]))
            buf[:] = [v for _, v in reals]
            self._check(self._set_real_c(self._component, vr_p, n, val_p),
                        f"fmi3SetFloat64 {name}")
        touched: dict[int, Any] = {}
        for port, v in pairs:
            if port.type != "Real":
                variable, element = self._elements[port.value_reference]
                number = dict(getattr(port, "items", ())).get(v, v)   # an item's name
                self._typed_values[id(variable)][element] = number
                touched[id(variable)] = variable
        for variable in touched.values():
            call, values = self._typed_call(variable, "Set")
            values[:] = [str(v).encode() if variable.type == "String" else v
                         for v in self._typed_values[id(variable)]]
            self._check(self._functions()[call](
                self._instance, (ctypes.c_uint32 * 1)(variable.valueReference), 1, values,
                len(values)), f"{call} {variable.name}")

    def _typed_call(self, variable, op: str) -> tuple[str, Any]:
        """FMI 3.0: the name of the ``op`` (Get or Set) function of a variable that is not a
        Float64, and a C array for all of its elements."""
        kind = "Int64" if variable.type == "Enumeration" else variable.type
        size = int(np.prod(variable.shape)) if variable.shape else 1
        return f"fmi3{op}{kind}", (_FMI3_CTYPES[kind] * size)()

    def enter_initialization(self, t0: float, stop: float) -> None:
        self._time = float(t0)
        f = self._functions()
        if self._api == "fmi3":
            self._check(f["fmi3EnterInitializationMode"](self._instance, False, 0.0, float(t0),
                                                         True, float(stop)),
                        "fmi3EnterInitializationMode")
            return
        self._check(f["fmi2SetupExperiment"](self._instance, 0, 0.0, float(t0), 1, float(stop)),
                    "fmi2SetupExperiment")
        self._check(f["fmi2EnterInitializationMode"](self._instance),
                    "fmi2EnterInitializationMode")

    def exit_initialization(self) -> None:
        call = f"{self._api}ExitInitializationMode"
        self._check(self._functions()[call](self._instance), call)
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
            self._check(status, self._calls["fmi2SetReal"])

    def get_real(self, vrs: np.ndarray) -> np.ndarray:
        """Values of Real variables; the array is reused by the next call with the same vrs."""
        _, buf, vr_p, val_p, n = self._buffer(vrs)
        status = self._get_real_c(self._component, vr_p, n, val_p)
        if status > 1:
            self._check(status, self._calls["fmi2GetReal"])
        if not np.isfinite(buf).all():
            bad_vrs = set(vrs[~np.isfinite(buf)].tolist())
            bad = [p.name for p in self.ports.values()
                   if p.type == "Real" and p.value_reference in bad_vrs]
            shown = ", ".join(bad[:6]) + (f" and {len(bad) - 6} more" if len(bad) > 6 else "")
            raise SlaveError(self.name, self._calls["fmi2GetReal"], self._time, "non-finite value",
                             f"  {shown} {'is' if len(bad) == 1 else 'are'} not finite\n"
                             f"{self._log_text()}")
        return buf

    def get_typed(self, kind: str, vrs: np.ndarray) -> np.ndarray:
        """Integer or Enumeration (``fmi2GetInteger``) or Boolean (``fmi2GetBoolean``) values,
        as numbers (Boolean: 0 or 1); FMI 3.0: of any integer type, Enumeration or Boolean."""
        if self._api == "fmi3":
            return self._get_typed3(vrs)
        call = "fmi2GetBoolean" if kind == "Boolean" else "fmi2GetInteger"
        vr_c = (ctypes.c_uint * len(vrs))(*(int(v) for v in vrs))
        values = (ctypes.c_int * len(vrs))()
        self._check(self._functions()[call](self._component, vr_c, len(vrs), values), call)
        return np.array(values[:], dtype=float) if kind != "Boolean" else \
            np.array([float(v != 0) for v in values])

    def _get_typed3(self, keys: np.ndarray) -> np.ndarray:
        """FMI 3.0 ``get_typed``: each variable got whole, once, its elements picked."""
        got: dict[int, Any] = {}
        out = np.zeros(len(keys))
        for j, key in enumerate(keys):
            variable, element = self._elements[int(key)]
            if id(variable) not in got:
                call, values = self._typed_call(variable, "Get")
                self._check(self._functions()[call](
                    self._instance, (ctypes.c_uint32 * 1)(variable.valueReference), 1, values,
                    len(values)), f"{call} {variable.name}")
                got[id(variable)] = values
            out[j] = float(got[id(variable)][element])
        return out

    def do_step(self, t: float, h: float) -> None:
        self._time = t
        status = self._do_step_c(self._component, t, h, 1)
        if status > 1:
            self._check(status, self._calls["fmi2DoStep"])
        self._time = t + h

    def native_calls(self) -> tuple[int, int, int, int]:
        """Addresses of the instance and of its fmi2SetReal, fmi2GetReal and fmi2DoStep, for the
        master's compiled loop (``steploop``); FMI 3.0: of its ``Fmi3Slave`` and of
        ``steploop.c``'s FMI 3.0 functions, which have the same signatures."""
        set_real, get_real, do_step = (ctypes.cast(fn, ctypes.c_void_p).value for fn in (
            self._set_real_c, self._get_real_c, self._do_step_c))
        # bound symbols of a loaded library (ctypes refuses missing ones): never NULL
        assert set_real is not None and get_real is not None and do_step is not None
        return self._component, set_real, get_real, do_step

    def native_failure(self, call: str, status: int, t: float, vrs: np.ndarray | None) -> None:
        """Raise the ``SlaveError`` of a call that failed in the compiled loop at time ``t``:
        ``status`` > 1, or < 0 for non-finite outputs of ``vrs`` (fetched again to name them).
        ``call`` is the FMI 2.0 name (``steploop.CALLS``), reported as the FMU's own."""
        call = self._calls.get(call, call)
        self._time = t
        if status < 0:
            if vrs is None:
                raise SlaveError(self.name, call, t, "non-finite value", self._log_text())
            self.get_real(vrs)
        self._check(status, call)

    def has_state(self) -> bool:
        """Whether ``get_state`` serves: an FMI 2.0 FMU that declares canGetAndSetFMUstate and
        canSerializeFMUstate."""
        return has_fmu_state(self.md)

    def _require_state(self, call: str) -> None:
        """Raise the ``SlaveError`` of ``call`` where the FMU offers no serializable state."""
        if not self.has_state():
            raise SlaveError(self.name, call, self._time, "not offered",
                             "  the FMU does not declare canGetAndSetFMUstate and "
                             "canSerializeFMUstate (FMI 2.0)")

    def get_state(self) -> object:
        """The FMU's serialized state (``fmi2GetFMUstate``, ``fmi2SerializeFMUstate``; the
        FMU's copy freed again) with the slave's time and life-cycle flag (picklable).

        Raises
        ------
        SlaveError
            When the FMU does not declare serializable state, or a call fails.
        """
        self._require_state("fmi2GetFMUstate")
        f = self._functions()
        state, size = fmi2FMUstate(), ctypes.c_size_t()
        self._check(f["fmi2GetFMUstate"](self._instance, ctypes.byref(state)), "fmi2GetFMUstate")
        try:
            self._check(f["fmi2SerializedFMUstateSize"](self._instance, state, ctypes.byref(size)),
                        "fmi2SerializedFMUstateSize")
            data = (fmi2Byte * size.value)()
            self._check(f["fmi2SerializeFMUstate"](self._instance, state, data, size),
                        "fmi2SerializeFMUstate")
        finally:
            f["fmi2FreeFMUstate"](self._instance, ctypes.byref(state))
        return bytes(data), self._time, self._initialized

    def set_state(self, state: object) -> None:
        """Restore a state of ``get_state`` (``fmi2DeSerializeFMUstate``,
        ``fmi2SetFMUstate``), into this instance or a fresh one of the same FMU.

        Raises
        ------
        SlaveError
            As ``get_state``.
        """
        data, time, initialized = cast(tuple, state)
        self._require_state("fmi2SetFMUstate")
        f = self._functions()
        handle = fmi2FMUstate()
        buffer = (fmi2Byte * len(data)).from_buffer_copy(data)
        self._check(f["fmi2DeSerializeFMUstate"](self._instance, buffer, len(data),
                                                 ctypes.byref(handle)), "fmi2DeSerializeFMUstate")
        try:
            self._check(f["fmi2SetFMUstate"](self._instance, handle), "fmi2SetFMUstate")
        finally:
            f["fmi2FreeFMUstate"](self._instance, ctypes.byref(handle))
        self._time, self._initialized = float(time), bool(initialized)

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
            return self._functions()[f"{self._api}Terminate"](self._instance) <= 1
        return True

    def reset(self) -> None:
        """``fmi2Reset`` (``fmi3Reset``): back to the instantiated state, ready for
        ``set_start``."""
        call = f"{self._api}Reset"
        self._check(self._functions()[call](self._instance), call)
        if self._api == "fmi3":
            self._start_shadows()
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
                    self._fmu._functions[f"{self._api}FreeInstance"](self._instance)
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
