"""The slave interface the master drives, and its in-process backend.

A slave is one instance of a block in a co-simulation: an l1fmu component stepped directly
(``DirectSlave``) or an FMU through fmpy (``l1fmu.cosim.fmu.FmuSlave``). The master only sees
this interface, so the two backends run the same algorithm and can be compared exactly.
"""

from __future__ import annotations

import ctypes
from abc import ABC, abstractmethod
from dataclasses import dataclass
from collections.abc import Callable
from typing import Any, cast

import numpy as np

from ..components import Component
from ..errors import L1fmuError, SlaveError
from . import steploop
from .ordering import REAL_TYPES, Dependencies


@dataclass(frozen=True)
class Port:
    """One scalar variable of a slave as the master sees it.

    Attributes
    ----------
    name : str
        Structured name (``eta[1]``).
    value_reference : int
        Value reference within the slave (per type).
    type : str
        ``Real``, ``Integer``, ``Boolean`` or ``String``.
    causality : str
        ``parameter``, ``input``, ``output`` (or ``local`` and others for third-party FMUs).
    variability : str
        ``fixed``, ``tunable``, ``continuous``, ``discrete`` or ``constant``.
    unit : str
        Unit symbol, empty when none is declared.
    start : number, bool, str or None
        Declared start value (of the variable's type), or None.
    optional : bool
        For inputs: whether it may stay unconnected. Inputs of third-party FMUs are optional
        (the FMU declares no such thing).
    """

    name: str
    value_reference: int
    type: str
    causality: str
    variability: str
    unit: str
    start: Any
    optional: bool = True




def description_dependencies(md, keys: Callable[[Any], list[int]] | None = None) -> Dependencies:
    """The dependencies an FMU declares in its model description (fmpy's ``ModelDescription``,
    FMI 2.0 or 3.0).

    An output missing from ``Outputs``, or listed without a ``dependencies`` attribute, depends
    on every input. An output missing from ``InitialUnknowns`` depends on no input if its
    ``initial`` is ``exact`` and on every input otherwise (an FMU without InitialUnknowns
    declares nothing).

    Parameters
    ----------
    md : fmpy.model_description.ModelDescription
    keys : callable, optional
        ``keys(variable)``: the port value references of a variable's Real elements (none for
        another type); default: its value reference, if it is of a type in ``REAL_TYPES``.
    """
    def real(v) -> list[int]:
        return [v.valueReference] if v.type in REAL_TYPES else []

    of = keys or real
    own = [v for v in md.modelVariables if getattr(v, "alias", None) is None]
    inputs = frozenset(k for v in own if v.causality == "input" for k in of(v))
    outputs = [v for v in own if v.causality == "output" and of(v)]

    def declared(unknowns) -> dict[int, frozenset[int] | None]:
        return {id(u.variable): None if u.dependencies is None else
                frozenset(k for d in u.dependencies if d.causality == "input" for k in of(d))
                for u in unknowns if u.variable is not None}

    step_of, initial_of = declared(md.outputs), declared(md.initialUnknowns)
    step, initial, assumed, assumed_initial = {}, {}, set(), set()
    for v in outputs:
        deps = step_of.get(id(v))
        if deps is None:
            deps = inputs
            assumed.update(of(v))
        initial_deps = initial_of.get(id(v))
        if initial_deps is None:
            initial_deps = frozenset() if id(v) not in initial_of and v.initial == "exact" \
                else inputs
            if initial_deps:
                assumed_initial.update(of(v))
        for key in of(v):
            step[key] = deps
            initial[key] = initial_deps
    return Dependencies(step, initial, frozenset(assumed), frozenset(assumed_initial))


def component_dependencies(component: type[Component]) -> Dependencies:
    """The dependencies of an l1fmu component class (those its FMU declares): no output
    depends on an input while stepping; at the start time every output depends on every input
    if the class has ``initial_feedthrough`` (a controller's first command), else on none."""
    ports, _ = ports_of(component)
    inputs = frozenset(p.value_reference for p in ports.values()
                       if p.causality == "input" and p.type == "Real")
    outputs = [p.value_reference for p in ports.values()
               if p.causality == "output" and p.type == "Real"]
    at_start = inputs if component.initial_feedthrough else frozenset()
    return Dependencies({vr: frozenset() for vr in outputs}, {vr: at_start for vr in outputs})


class Slave(ABC):
    """What the master needs from a block: named scalar ports and the FMI co-simulation calls.

    Every call that fails raises ``SlaveError`` naming the slave, the call and the time.
    """

    name: str
    ports: dict[str, Port]
    groups: dict[str, list[str]]

    def resolve(self, name: str) -> list[Port]:
        """Ports named by an element name (``eta[2]``) or a base name (``eta``: all elements)."""
        return resolve_ports(self.ports, self.groups, name)

    def dependencies(self) -> Dependencies:
        """Direct dependencies of the Real outputs on the Real inputs. This default says what
        FMI says of an FMU that declares none: every output depends on every input."""
        inputs = frozenset(p.value_reference for p in self.ports.values()
                           if p.causality == "input" and p.type == "Real")
        outputs = frozenset(p.value_reference for p in self.ports.values()
                            if p.causality == "output" and p.type == "Real")
        return Dependencies({vr: inputs for vr in outputs}, {vr: inputs for vr in outputs},
                            outputs if inputs else frozenset(), outputs if inputs else frozenset())

    @abstractmethod
    def set_start(self, values: dict[str, object]) -> None:
        """Set parameters and start values by element name, before initialisation."""

    @abstractmethod
    def enter_initialization(self, t0: float, stop: float) -> None:
        """Set up the experiment on ``[t0, stop]`` (s) and enter initialisation mode."""

    @abstractmethod
    def exit_initialization(self) -> None:
        """Leave initialisation mode; the next call is ``do_step``."""

    @abstractmethod
    def set_real(self, vrs: np.ndarray, values: np.ndarray) -> None:
        """Set Real variables by value reference."""

    @abstractmethod
    def get_real(self, vrs: np.ndarray) -> np.ndarray:
        """Get Real variables by value reference (a new array)."""

    @abstractmethod
    def do_step(self, t: float, h: float) -> None:
        """Advance from ``t`` by ``h`` seconds."""

    def get_typed(self, kind: str, vrs: np.ndarray) -> np.ndarray:
        """Values of Integer, Enumeration or Boolean variables (``kind``) as numbers, for
        recording."""
        raise NotImplementedError(f"{type(self).__name__} records Real variables only")

    def native_calls(self) -> tuple[int, int, int, int] | None:
        """Addresses of the slave's C instance and of its set-Real, get-Real and do-step
        functions (FMI 2 signatures), for the master's compiled loop (``steploop``); None if it
        has none (the master then steps in Python)."""
        return None

    def native_failure(self, call: str, status: int, t: float, vrs: np.ndarray | None) -> None:
        """Raise the error of a call that failed in the master's compiled loop at time ``t``
        (s): ``status`` > 1, or < 0 for non-finite outputs of ``vrs``."""
        raise NotImplementedError(f"{type(self).__name__} does not run in the compiled loop")

    def get_state(self) -> object:
        """An exact snapshot of the slave, for ``Master.get_state`` (picklable)."""
        raise NotImplementedError(f"{type(self).__name__} gives no state snapshot")

    def set_state(self, state: object) -> None:
        """Restore a snapshot of ``get_state`` into this slave (or a fresh one of the same
        component)."""
        raise NotImplementedError(f"{type(self).__name__} takes no state snapshot")

    def terminate(self) -> bool:
        """End the run (``fmi2Terminate`` where the state allows it); this default ends
        nothing and offers no reuse.

        Returns
        -------
        bool
            Whether ``reset`` can make the slave serve another run.
        """
        return False

    def reset(self) -> None:
        """Back to the state right after creation, ready for ``set_start`` (after
        ``terminate`` returned True).

        Raises
        ------
        SlaveError
            When the slave refuses.
        """
        raise NotImplementedError(f"{type(self).__name__} cannot be reset")

    @abstractmethod
    def close(self) -> None:
        """Terminate and free; safe to call more than once and after a failure."""


def resolve_ports(ports: dict[str, Port], groups: dict[str, list[str]], name: str) -> list[Port]:
    """Ports named by an element name (``eta[2]``) or a base name (``eta``: all elements).

    Raises
    ------
    KeyError
        If neither names a variable.
    """
    if name in ports:
        return [ports[name]]
    if name in groups:
        return [ports[n] for n in groups[name]]
    raise KeyError(name)


def ports_of(component: type[Component]) -> tuple[dict[str, Port], dict[str, list[str]]]:
    """Ports and base-name groups of a component class, as its FMU would expose them."""
    ports: dict[str, Port] = {}
    groups: dict[str, list[str]] = {}
    for s in component.scalar_variables():
        var = s.variable
        start = var.start_values()[s.index] if var.type == "Real" else var.start
        ports[s.name] = Port(s.name, s.value_reference, var.type, var.causality,
                             var.variability, s.unit, start, var.optional)
        if var.shape:
            groups.setdefault(var.name, []).append(s.name)
    return ports, groups


class DirectSlave(Slave):
    """In-process backend: an l1fmu component stepped directly.

    In the master's compiled loop the component steps in C (``steploop.KernelSlave``: its
    kernel on its own buffers); a step the kernel hands back, and every failure, runs through
    ``do_step`` here, so both loops give the same bits and the same errors.

    Parameters
    ----------
    name : str
        Instance name in the scenario.
    component : Component
        The component instance (owned by the slave from now on).
    """

    def __init__(self, name: str, component: Component):
        self.name = name
        self.component = component
        self.ports, self.groups = ports_of(type(component))
        self._time = 0.0
        self.log: list[str] = []
        """What the component reported (``Component.log``), oldest first."""
        component.log = self.log.append
        self._native: steploop.KernelSlave | None = None
        self._keep: tuple = ()
        self._pending: BaseException | None = None

    def _fail(self, call: str, exc: Exception) -> SlaveError:
        detail = "\n".join([str(exc)] + [f"  reported: {line}" for line in self.log[-20:]])
        return SlaveError(self.name, call, self._time, type(exc).__name__, detail)

    def dependencies(self) -> Dependencies:
        return component_dependencies(type(self.component))

    def set_start(self, values: dict[str, object]) -> None:
        try:
            self.component.set_parameters(values)
        except L1fmuError as exc:
            raise self._fail("setStart", exc) from exc

    def enter_initialization(self, t0: float, stop: float) -> None:
        self._time = float(t0)
        self.component.enter_initialization(t0)

    def exit_initialization(self) -> None:
        try:
            self.component.exit_initialization()
        except Exception as exc:
            raise self._fail("exitInitializationMode", exc) from exc

    def set_real(self, vrs: np.ndarray, values: np.ndarray) -> None:
        self.component.set_values(self.component.real_offsets(vrs), values)

    def get_real(self, vrs: np.ndarray) -> np.ndarray:
        try:
            values = self.component.get_values(self.component.real_offsets(vrs))
        except Exception as exc:
            raise self._fail("getReal", exc) from exc
        if not np.isfinite(values).all():
            names = {p.value_reference: p.name for p in self.ports.values() if p.type == "Real"}
            bad = [names[int(vr)] for vr, v in zip(vrs, values) if not np.isfinite(v)]
            raise SlaveError(self.name, "getReal", self._time, "non-finite value",
                             f"  {', '.join(bad)} {'is' if len(bad) == 1 else 'are'} not finite")
        return values

    def do_step(self, t: float, h: float) -> None:
        self._time = t
        try:
            self.component.step(t, h)
        except Exception as exc:
            raise self._fail("doStep", exc) from exc
        self._time = t + h   # a later getReal is at the step's end, as FmuSlave's

    def get_typed(self, kind: str, vrs: np.ndarray) -> np.ndarray:
        """The component's Integer or Boolean parameters (its options) as numbers."""
        names = {p.value_reference: p.name for p in self.ports.values() if p.type == kind}
        return np.array([float(self.component.options[names[int(vr)]]) for vr in vrs])

    def get_state(self) -> object:
        """The component's snapshot (``Component.get_state``) and the slave's time."""
        return self.component.get_state(), self._time

    def set_state(self, state: object) -> None:
        component_state, time = cast(tuple, state)
        self._time = float(time)
        self.component.set_state(component_state)
        self._point()

    def native_calls(self) -> tuple[int, int, int, int] | None:
        """The component as a ``steploop.KernelSlave`` and the loop's in-process calls; None
        where the component has no C kernel or the compiled loop does not run."""
        kernel = type(self.component).native_kernel
        functions = steploop.kernel_functions()
        if kernel is None or functions is None:
            return None
        comp = self.component
        scalars = comp.scalar_variables()
        offset = np.array([s.offset for s in scalars], dtype=np.int64)
        inputs = np.array([s.offset for s in scalars
                           if s.variable.causality == "input" and s.offset >= 0], dtype=np.int64)
        python = steploop.PYTHON_STEP(self._python_step)
        self._native = steploop.KernelSlave(
            offset=offset.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
            inputs=inputs.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)), n_inputs=len(inputs),
            kernel=kernel.address, python=ctypes.cast(python, ctypes.c_void_p).value)
        self._keep = (offset, inputs, python)
        self._point()
        return (ctypes.addressof(self._native), *functions)

    def _point(self) -> None:
        """Point the ``KernelSlave`` at the component's buffers (``x`` and ``p`` are new arrays
        after a preparation or a state restore)."""
        native, comp = self._native, self.component
        if native is None:
            return
        double = ctypes.POINTER(ctypes.c_double)
        for name in ("values", "x", "p"):
            a = getattr(comp, name)
            setattr(native, name, a.ctypes.data_as(double))
            setattr(native, f"n_{name}", len(a))
        native.clock = comp.clock.ctypes.data_as(double)

    def _python_step(self, t: float, h: float, kernel_status: int) -> int:
        """``KernelSlave.python``: the step in Python (``kernel_status`` 0) or the report of
        the kernel's failure; the FMI status, with the error kept for ``native_failure``."""
        try:
            if kernel_status == 0:
                self.do_step(t, h)
                return 0
            self._time = t
            try:
                self.component.raise_failure(kernel_status, t)
            except Exception as exc:
                raise self._fail("doStep", exc) from exc
        except BaseException as exc:  # nothing may leave a C callback
            self._pending = exc
        finally:
            self._point()
        return 3

    def native_failure(self, call: str, status: int, t: float, vrs: np.ndarray | None) -> None:
        self._time = t
        pending, self._pending = self._pending, None
        if pending is not None:
            raise pending
        if status < 0 and vrs is not None:
            self.get_real(vrs)
        raise SlaveError(self.name, call, t, f"status {status}", "in the compiled loop")

    def terminate(self) -> bool:
        """Nothing to end in-process: always reusable."""
        return True

    def reset(self) -> None:
        """The component back to its construction (``Component.reset``), the log emptied."""
        self.component.reset()
        self._time = 0.0
        self.log.clear()
        self._pending = None

    def close(self) -> None:
        """Nothing to free in-process."""
