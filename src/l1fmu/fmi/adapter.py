"""The one generic adapter from an l1fmu component to pythonfmu's ``Fmi2Slave``.

Every FMU that ``l1fmu export`` builds contains a two-line module that subclasses
``ComponentSlave`` and names its component type; everything else is here. Values move
between the FMI calls and the component's arrays in one vectorised operation per call.

pythonfmu turns any escaping Python exception into fmi2Fatal, and it cannot return fmi2Error
at all. So nothing escapes: a failing call is logged through the FMI logger with status Error
and the FMU enters a failed state in which every ``fmi2DoStep`` returns fmi2Discard (the only
non-OK status pythonfmu lets Python return) and logs the cause again. Such failures are a
failing initialisation (e.g. a controller started outside its bounds) and an exception or a
non-finite output inside a step.

Refused calls change nothing and are logged with status Error: a step with h ≤ 0 or not
finite, starting elsewhere than the current time, ending past the stop time, or with a
non-finite input returns fmi2Discard at once; setting an output, or a fixed parameter after
initialisation, is ignored (pythonfmu setters cannot return a status) and the next
``fmi2DoStep`` returns fmi2Discard.
"""

from __future__ import annotations

import ctypes
import math
import os
import pickle
from typing import ClassVar

import numpy as np
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status

from .. import components
from ..errors import ParameterError
from .model_description import LOG_CATEGORIES, interface_guid, model_description

PYLOAD_LIBRARY = "libl1fmu_pyload.so"
_TIME_EPS = 1e-9
_HELD_NAMESPACES: list[dict] = []


def hold_namespace(namespace: dict) -> None:
    """Keep one more reference to an FMU module's globals; the generated module calls this.

    pythonfmu 0.7.0's native ``findClass`` re-executes the FMU module's code in the module's
    dict on every fmi2Instantiate and then releases that dict once although it only borrowed it
    (``Py_DECREF`` after ``PyModule_GetDict``). Without a compensating reference the dict is
    freed after a few instantiations and the process later crashes in the garbage collector or
    at exit. The module calls this at import and again on each re-execution, so every extra
    release is balanced before it happens.
    """
    _HELD_NAMESPACES.append(namespace)


def _arm_exit_fix() -> None:
    """Arm the loader's workaround for pythonfmu's double release at process exit.

    pythonfmu 0.7.0 releases its interpreter state twice when the process exits (a static
    destructor and a fini-array finalizer), which corrupts the heap: hosts then abort at exit
    ("corrupted double-linked list"), native and Python hosts alike. The loader's handler runs
    the finalizer once, early, so that the later calls find nothing left to release.
    """
    try:
        lib = ctypes.CDLL(PYLOAD_LIBRARY, mode=os.RTLD_NOLOAD)
    except OSError:
        return
    lib.l1fmu_arm_exit_fix()


def _as_slice(offsets: np.ndarray) -> np.ndarray | slice:
    """A contiguous run of offsets as a slice (a view, no copy), else the offsets."""
    if len(offsets) and np.array_equal(offsets, np.arange(offsets[0], offsets[0] + len(offsets))):
        return slice(int(offsets[0]), int(offsets[0]) + len(offsets))
    return offsets


class ComponentSlave(Fmi2Slave):
    """An FMI 2.0 co-simulation slave around one l1fmu component.

    Subclasses set ``component_type`` (a registered component name) and ``built_guid`` (the
    GUID written into the FMU at export). An FMU whose installed l1fmu describes a different
    interface than the one it was built for refuses to instantiate, with a message saying to
    re-export.
    """

    component_type: ClassVar[str] = ""
    built_guid: ClassVar[str] = ""
    log_categories = LOG_CATEGORIES

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        _arm_exit_fix()
        cls = components.get(self.component_type)
        self.modelName = type(self).__name__
        self.guid = interface_guid(self.modelName, cls)
        if self.built_guid and self.built_guid != self.guid:
            raise RuntimeError(f"{self.modelName} was exported for interface {self.built_guid} but "
                               f"the installed l1fmu gives {self.guid}: run `l1fmu export` again")
        self.component = cls()
        scalars = cls.scalar_variables()
        self._offsets = np.array([s.offset for s in scalars], dtype=np.intp)
        self._names = [s.name for s in scalars]
        self._option_of = {s.value_reference: s.variable for s in scalars if s.variable.type != "Real"}
        self._outputs = frozenset(s.value_reference for s in scalars
                                  if s.variable.causality == "output")
        self._fixed = frozenset(s.value_reference for s in scalars
                                if s.variable.causality == "parameter"
                                and s.variable.variability == "fixed")
        self._output_offsets = _as_slice(np.array(
            [s.offset for s in scalars if s.variable.causality == "output" and s.offset >= 0],
            dtype=np.intp))
        self._positions: dict[tuple, np.ndarray] = {}
        self._t0 = 0.0
        self._stop = self._stop_limit = math.inf
        self._failure: str | None = None
        self._refused: str | None = None

    # ---- description -------------------------------------------------------------------
    def to_xml(self, model_options=None):
        """The modelDescription element (l1fmu's own, see ``model_description``)."""
        return model_description(type(self.component), self.modelName)

    # ---- failures -------------------------------------------------------------------------
    def _fail(self, message: str) -> None:
        if self._failure is None:
            self._failure = message
        self.log(message, status=Fmi2Status.error, category="logStatusError")

    def _refuse_call(self, message: str) -> bool:
        self.log(message, status=Fmi2Status.error, category="logStatusError")
        return False

    def _refuse_set(self, vrs) -> bool:
        """Whether ``vrs`` include an output, or a fixed parameter after initialisation (logged)."""
        if self._outputs.isdisjoint(vrs) and not (self.component.initialized
                                                   and not self._fixed.isdisjoint(vrs)):
            return False
        outputs = [self._names[vr] for vr in vrs if vr in self._outputs]
        if outputs:
            self._refused = f"setting {', '.join(outputs)} refused: outputs cannot be set"
        else:
            fixed = [self._names[vr] for vr in vrs if vr in self._fixed]
            self._refused = (f"setting {', '.join(fixed)} refused: fixed parameters cannot change "
                             "after initialisation")
        self.log(self._refused, status=Fmi2Status.error, category="logStatusError")
        return True

    # ---- life cycle -------------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time, tolerance):
        self._t0 = float(start_time)
        self._stop = float(stop_time) if stop_time is not None else math.inf
        self._stop_limit = self._stop + _TIME_EPS * max(1.0, abs(self._stop))

    def enter_initialization_mode(self):
        self.component.enter_initialization(self._t0)

    def exit_initialization_mode(self):
        try:
            self.component.exit_initialization()
        except Exception as exc:
            self._fail(f"initialisation failed: {type(exc).__name__}: {exc}")

    def do_step(self, current_time, step_size):
        if self._failure is not None:
            self.log(f"doStep at t = {current_time} refused: the FMU failed earlier: "
                     f"{self._failure}", status=Fmi2Status.discard, category="logStatusDiscard")
            return False
        if self._refused is not None:
            message, self._refused = self._refused, None
            return self._refuse_call(f"doStep at t = {current_time!r} refused after an earlier "
                                     f"refused call: {message}")
        now = self.component.time
        if abs(current_time - now) > _TIME_EPS * max(1.0, abs(now)):
            return self._refuse_call(f"doStep refused: it starts at t = {current_time!r} but the "
                                     f"FMU is at t = {now!r}")
        if current_time + step_size > self._stop_limit:
            return self._refuse_call(f"doStep refused: t + h = {current_time + step_size!r} is "
                                     f"past the stop time {self._stop!r}")
        try:
            self.component.check_step(step_size)
        except ValueError as exc:
            return self._refuse_call(f"doStep at t = {current_time!r} refused: {exc}")
        try:
            self.component.advance(current_time, step_size)
        except Exception as exc:
            self._fail(f"doStep at t = {current_time!r} failed: {type(exc).__name__}: {exc}")
            return False
        if not math.isfinite(float(self.component.values[self._output_offsets].sum())):
            self._fail(f"doStep at t = {current_time!r}: an output became non-finite")
            return False
        return True

    def terminate(self):
        """Nothing to release."""

    # ---- values ---------------------------------------------------------------------------
    def _positions_of(self, vrs) -> np.ndarray:
        """Positions in the component's ``values`` of value references (cached per list)."""
        key = tuple(vrs)
        positions = self._positions.get(key)
        if positions is None:
            positions = self._positions[key] = self._offsets[list(key)]
        return positions

    def get_real(self, vrs):
        positions = self._positions_of(vrs)
        if self._outputs.isdisjoint(vrs):
            return self.component.values[positions].tolist()
        try:
            return self.component.get_values(positions).tolist()
        except Exception as exc:
            self._fail(f"getReal failed: {type(exc).__name__}: {exc}")
            return [math.nan] * len(vrs)

    def set_real(self, vrs, values):
        if not self._refuse_set(vrs):
            self.component.set_values(self._positions_of(vrs), values)

    def _get_options(self, vrs):
        return [self.component.options[self._option_of[vr].name] for vr in vrs]

    def _set_options(self, vrs, values):
        if self._refuse_set(vrs):
            return
        for vr, value in zip(vrs, values):
            try:
                self.component.set_parameter(self._option_of[vr].name, value)
            except (ParameterError, KeyError) as exc:
                self._fail(f"setting {self._names[vr]} refused: {exc}")

    get_integer = get_boolean = get_string = _get_options
    set_integer = set_boolean = set_string = _set_options

    # ---- state ------------------------------------------------------------------------------
    def _get_fmu_state(self):
        return (self.component.get_state(), self._t0, self._stop, self._stop_limit, self._failure,
                self._refused)

    def _set_fmu_state(self, state):
        (component_state, self._t0, self._stop, self._stop_limit, self._failure,
         self._refused) = state
        self.component.set_state(component_state)

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        return pickle.loads(data)
