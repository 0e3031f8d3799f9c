"""The one generic adapter from an l1fmu component to pythonfmu's ``Fmi2Slave``.

Every FMU that ``l1fmu export`` builds carries this module in its own copy of l1fmu's code
and an entry module that subclasses ``ComponentSlave`` and names its component type;
everything else is here. The FMU's binary is
l1fmu's native layer (``native/layer.c``), which forwards the control plane to pythonfmu and so
to this class, and serves the data plane (fmi2SetReal of inputs, fmi2GetReal, fmi2DoStep)
itself through the ``Plane`` this class registers: the component's buffers and its compiled
kernel. Every refusal and its message are made here; the layer only reports a failing kernel.

Statuses: nothing escapes to pythonfmu (it would return fmi2Fatal). A call that fails or is
refused is logged through the FMI logger with status Error and returns fmi2Error: the layer
reads the control block's error flag, since pythonfmu itself can only return OK or Discard.

* Refused, nothing changed: a step with h ≤ 0 or not finite, from another time than the
  FMU's, past the stop time, or with a non-finite input; setting an output, a fixed parameter
  after initialisation, a value outside the variable's declared min/max, a String outside its
  choices; a state of another FMU.
* Failed, every later doStep refused: a failing initialisation (e.g. a controller started
  outside its bounds) and a kernel failure or non-finite output inside a step.

Every message passes through ``fmi_text``: pythonfmu hands it to the logger as a printf
format, so a ``%`` in a user's string must not reach it unescaped.
"""

from __future__ import annotations

import math
import pickle
import time
from typing import ClassVar

import numpy as np
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status

from .. import components
from ..components.kernel import MESSAGES
from ..errors import ParameterError
from ..timegrid import TIME_TOLERANCE
from .model_description import LOG_CATEGORIES, interface_guid, model_description
from .native import CTL_ERROR, CTL_FAST, CTL_KERNEL_STATUS, CTL_STOP_LIMIT, CTL_TIME, Registration

_STATE_MAGIC = b"l1fmu-state-1\n"
_HELD_NAMESPACES: list[dict] = []


def fmi_text(message: str) -> str:
    """``message`` as an FMI 2.0 log format that prints it verbatim (every ``%`` doubled)."""
    return message.replace("%", "%%")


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


class StateBytes:
    """pythonfmu's serialisation hooks for an l1fmu slave's ``(guid, payload)`` FMU states
    (``state_to_bytes``, ``state_from_bytes``); a base class before ``Fmi2Slave``."""

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return state_to_bytes(state)

    @staticmethod
    def _fmu_state_from_bytes(data: bytes):
        return state_from_bytes(data)


class ComponentSlave(StateBytes, Fmi2Slave):
    """An FMI 2.0 co-simulation slave around one l1fmu component.

    Subclasses set ``component_type`` (a registered component name) and ``boot_notes``
    (warnings of the FMU's loader, logged at instantiation).
    """

    component_type: ClassVar[str] = ""
    boot_notes: ClassVar[tuple[str, ...]] = ()
    log_categories = LOG_CATEGORIES

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        started = time.monotonic()
        cls = components.get(self.component_type)
        loading = time.monotonic() - started
        self.modelName = type(self).__name__
        self.guid = interface_guid(self.modelName, cls)
        self.component = cls()
        self.component.log = self._report
        scalars = cls.scalar_variables()
        self._offsets = np.array([s.offset for s in scalars], dtype=np.intp)
        self._names = [s.name for s in scalars]
        self._option_of = {s.value_reference: s.variable for s in scalars
                           if s.variable.type != "Real"}
        self._outputs = frozenset(s.value_reference for s in scalars
                                  if s.variable.causality == "output")
        self._fixed = frozenset(s.value_reference for s in scalars
                                if s.variable.causality == "parameter"
                                and s.variable.variability == "fixed")
        self._bounded = {s.value_reference: s.variable for s in scalars if s.variable.type == "Real"
                         and (s.variable.min is not None or s.variable.max is not None)}
        inputs = [s for s in scalars if s.variable.causality == "input" and s.offset >= 0]
        outputs = np.array([s.offset for s in scalars
                            if s.variable.causality == "output" and s.offset >= 0], dtype=np.int64)
        self._output_offsets = outputs
        settable = np.full(len(scalars), -1, dtype=np.int64)
        for s in inputs:
            if s.value_reference not in self._bounded:
                settable[s.value_reference] = s.offset
        self._plane = Registration(self.resources, self.modelName, self._offsets, settable,
                                   np.array([s.offset for s in inputs], dtype=np.int64), outputs,
                                   MESSAGES)
        self._ctl = self._plane.ctl
        self.component.clock = self._ctl[CTL_TIME:CTL_TIME + 1]
        self._positions: dict[tuple, np.ndarray] = {}
        self._t0 = 0.0
        self._stop = math.inf
        self._failure: str | None = None
        for note in self.boot_notes:
            self._warn(note)
        if self.resources and not self._plane.linked:
            self._warn("the FMU's native layer was not found beside its resources: every call "
                       "runs through pythonfmu (slower, and failures return fmi2Discard)")
        if loading > 2.0:
            self._warn(f"loading the kernels of {self.component_type} took {loading:.1f} s: numba "
                       "compiled them because its cache was empty or stale (`l1fmu export` "
                       "fills it)")

    # ---- description -------------------------------------------------------------------
    def to_xml(self, model_options=None):
        """The modelDescription element (l1fmu's own, see ``model_description``)."""
        return model_description(type(self.component), self.modelName)

    # ---- statuses ---------------------------------------------------------------------------
    def _warn(self, message: str) -> None:
        self.log(fmi_text(message), status=Fmi2Status.warning, category="logStatusWarning")

    def _report(self, message: str) -> None:
        """Log what the component reports with status Error; the call itself succeeds."""
        self.log(fmi_text(message), status=Fmi2Status.error, category="logStatusError")

    def _log_error(self, message: str) -> None:
        """Log ``message`` with status Error; the current FMI call returns fmi2Error."""
        self._ctl[CTL_ERROR] = 1.0
        self.log(fmi_text(message), status=Fmi2Status.error, category="logStatusError")

    def _fail(self, message: str) -> None:
        """Enter the failed state: the data plane stops, every later doStep is refused."""
        if self._failure is None:
            self._failure = message
        self._ctl[CTL_FAST] = 0.0
        self._log_error(message)

    def _refuse_call(self, message: str) -> bool:
        self._log_error(message)
        return False

    def _failed(self) -> str | None:
        """Why the FMU failed, also when its kernel failed in the native layer."""
        status = int(self._ctl[CTL_KERNEL_STATUS])
        if self._failure is None and status:
            self._failure = f"a step failed: {MESSAGES.get(status, f'kernel status {status}')}"
        return self._failure

    def _activate(self) -> None:
        """Hand the data plane to the native layer (after initialisation or a state restore)."""
        comp = self.component
        kernel = type(comp).native_kernel
        if not self._plane.register((comp.values, comp.x, comp.p),
                                    None if kernel is None else kernel.address) \
                and self._plane.linked:
            self._warn("the native layer refused the data plane: every call runs through Python")
        self._ctl[CTL_FAST] = 1.0 if self._failed() is None else 0.0

    def _refusal(self, vrs, values=None) -> str | None:
        """Why setting ``vrs`` (to ``values``) is refused, or None."""
        outputs = [self._names[vr] for vr in vrs if vr in self._outputs]
        if outputs:
            return f"setting {', '.join(outputs)} refused: outputs cannot be set"
        fixed = [self._names[vr] for vr in vrs if vr in self._fixed]
        if fixed and self.component.initialized:
            return (f"setting {', '.join(fixed)} refused: fixed parameters cannot change after "
                    "initialisation")
        for vr, value in zip(vrs, values if values is not None and self._bounded else ()):
            var = self._bounded.get(vr)
            problem = var.out_of_bounds(self._names[vr], value) if var is not None else None
            if problem is not None:
                return f"setting {self._names[vr]} refused: {problem}"
        return None

    def _refuse_set(self, vrs, values=None) -> bool:
        """Whether setting ``vrs`` (to ``values``) is refused; a refusal is logged."""
        message = self._refusal(vrs, values)
        if message is not None:
            self._log_error(message)
        return message is not None

    # ---- life cycle -------------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time, tolerance):
        self._t0 = float(start_time)
        self._stop = float(stop_time) if stop_time is not None else math.inf
        self._ctl[CTL_STOP_LIMIT] = self._stop + TIME_TOLERANCE * max(1.0, abs(self._stop))

    def enter_initialization_mode(self):
        self._ctl[CTL_FAST] = 0.0
        self.component.enter_initialization(self._t0)

    def exit_initialization_mode(self):
        try:
            self.component.exit_initialization()
        except Exception as exc:
            self._fail(f"initialisation failed: {type(exc).__name__}: {exc}")
            return
        self._activate()

    def do_step(self, current_time, step_size):
        failure = self._failed()
        if failure is not None:
            return self._refuse_call(f"doStep at t = {current_time!r} refused: the FMU failed "
                                     f"earlier: {failure}")
        now = self.component.time
        if abs(current_time - now) > TIME_TOLERANCE * max(1.0, abs(now)):
            return self._refuse_call(f"doStep refused: it starts at t = {current_time!r} but the "
                                     f"FMU is at t = {now!r}")
        if current_time + step_size > self._ctl[CTL_STOP_LIMIT]:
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
        if not np.isfinite(self.component.values[self._output_offsets]).all():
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
        if not self._refuse_set(vrs, values):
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
                self._refuse_call(f"setting {self._names[vr]} refused: {exc}")

    get_integer = get_boolean = get_string = _get_options
    set_integer = set_boolean = set_string = _set_options

    # ---- state ------------------------------------------------------------------------------
    def _get_fmu_state(self):
        return (self.guid, pickle.dumps((self.component.get_state(), self._t0, self._stop,
                                         self._ctl[CTL_STOP_LIMIT], self._failed()),
                                        protocol=pickle.HIGHEST_PROTOCOL))

    def _set_fmu_state(self, state):
        guid, payload = state if isinstance(state, tuple) and len(state) == 2 else (None, b"")
        if guid != self.guid:
            self._refuse_call("setFMUstate refused: the state was not saved by this FMU "
                              f"({self.modelName}, interface {self.guid})"
                              + (f" but by one with interface {guid}" if guid else ""))
            return
        component_state, t0, stop, stop_limit, failure = pickle.loads(payload)
        try:
            self.component.set_state(component_state)
        except Exception as exc:
            self._fail(f"setFMUstate failed: {type(exc).__name__}: {exc}")
            return
        self._t0, self._stop, self._failure = t0, stop, failure
        self._ctl[CTL_STOP_LIMIT] = stop_limit
        self._ctl[CTL_KERNEL_STATUS] = 0.0
        if self.component.initialized:
            self._activate()
        else:
            self._ctl[CTL_FAST] = 0.0


def state_to_bytes(state: tuple[str, bytes]) -> bytes:
    """A serialized FMU state: the ``(guid, payload)`` of an l1fmu slave's ``_get_fmu_state``."""
    guid, payload = state
    return _STATE_MAGIC + guid.encode() + b"\n" + payload


def state_from_bytes(data: bytes) -> tuple[str | None, bytes | None]:
    """The (guid, payload) of a serialized state; anything else gives a state that the slaves'
    ``_set_fmu_state`` refuse (nothing is unpickled before its GUID matches)."""
    if not data.startswith(_STATE_MAGIC) or b"\n" not in data[len(_STATE_MAGIC):]:
        return (None, None)
    guid, payload = data[len(_STATE_MAGIC):].split(b"\n", 1)
    return (guid.decode(errors="replace"), payload)
