"""A whole scenario as one FMI 2.0 co-simulation slave: the scenario's own master inside.

``l1fmu export --scenario FILE`` (``l1fmu.cosim.scenario_export``) builds an FMU whose entry
module subclasses ``ScenarioSlave``. The FMU carries the scenario in canonical form
(``resources/l1fmu_scenario.toml``), every third-party FMU it names (``resources/l1fmu_inner/``)
and the l1fmu code the master runs. At ``fmi2EnterInitializationMode`` the slave builds the
scenario's master (``build_master``, engine ``direct``: l1fmu components in-process, FMU files
through the FMU backend); ``fmi2ExitInitializationMode`` initialises it and every
``fmi2DoStep(t, H)`` advances it by ``H``, a whole multiple of the scenario's step ``h``
(``Master.advance_to``): the scenario's algorithm, order, multi-rate and timed events run inside
unchanged, so the outputs at ``t_k`` are the bits ``l1fmu run`` records there.

The interface (``interface``), in this order of value references:

* parameters: the parameters the scenario sets, as ``component.parameter[i]``, with the
  scenario's value as start: Real ones ``tunable`` where the component's is (changed between
  steps as a timed event would), else ``fixed`` (until initialisation); Integer, Boolean and
  String ones (a controller's ``on_violation``, a plant's ``uncertainty``) ``fixed``;
* inputs: the Real inputs no connection and no event sets, start the component's;
* outputs: ``[export] outputs`` if given, else the recorded Real variables (``[record]
  variables``, default every output), each the value the master publishes at the current time.

FMU state (get, set, serialize) is the master's ``get_state`` with the FMU's own values: a
rollback, or a restore into a fresh instance (even in another process), continues with the same
bits. Only where every component is in-process (``has_state``).

Statuses go through the native layer (``l1fmu.fmi.native``): a refused or failed call logs one
line with status Error and returns fmi2Error; after a failure every doStep is refused. A failing
component inside is named in the log with its call and time (``SlaveError``).

While the FMU runs, its native layer serves fmi2GetReal of the outputs from the slave's values
and fmi2DoStep through the master's compiled loop (``Master.handoff``), both without Python;
a doStep the C side does not decide (an event or a refusal ahead, a failure to report) goes to
``do_step`` here. Where the master steps in Python, only fmi2GetReal is served so
(``forward_kernel``).
"""

from __future__ import annotations

import ctypes
import dataclasses
import functools
import hashlib
import json
import math
import pickle
import uuid
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numba import cfunc
from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Status

from .. import __version__, components
from ..errors import L1fmuError, SlaveError
from ..fmi.adapter import StateBytes, fmi_text
from ..fmi.model_description import LOG_CATEGORIES, base_units
from ..components.kernel import KERNEL_OPTIONS, KERNEL_SIGNATURE, STATUS_NEEDS_PREPARATION
from ..fmi.native import CTL_ERROR, CTL_FAST, CTL_TIME, Registration
from ..timegrid import TIME_TOLERANCE
from . import steploop
from .assembly import build_master, start_value
from .master import Master
from .ordering import REAL_TYPES
from .scenario import load_scenario
from .scenario_model import Scenario

if TYPE_CHECKING:
    from numba.core.ccallback import CFunc

SCENARIO_FILE = "l1fmu_scenario.toml"
"""The scenario inside the FMU's ``resources/``, in canonical form."""
INNER_FOLDER = "l1fmu_inner"
"""Folder of ``resources/`` with the third-party FMUs of the scenario."""


def forward_step(t, h, values, n_values, x, n_x, p, n_p):
    """The scenario FMU's kernel for the native layer where the master has no compiled loop:
    every doStep goes to Python, fmi2GetReal of the outputs is served from the values."""
    return STATUS_NEEDS_PREPARATION


@functools.cache
def forward_kernel() -> CFunc:
    """``forward_step`` as a C callback, made on first need (only where the master has no
    compiled loop): making it takes about 0.45 s even from numba's cache, which every scenario
    FMU's start would otherwise pay. The cache keeps it alive for the layer's pointer."""
    return cfunc(KERNEL_SIGNATURE, **KERNEL_OPTIONS)(forward_step)


@dataclass(frozen=True)
class ExposedVariable:
    """One scalar variable of a scenario FMU.

    Attributes
    ----------
    name : str
        ``component.variable`` (``ctrl.k_x[1]``).
    component, port : str
        The scenario component and its variable's element name.
    causality : {"parameter", "input", "output"}
    variability : {"fixed", "tunable", "continuous"}
    unit : str
        Unit symbol, empty if none.
    start : float, int, bool or str
        Start value, of the variable's type (NaN for outputs).
    description : str
    type : {"Real", "Integer", "Boolean", "String"}
        Its FMI 2.0 type; all but Real only for parameters.
    """

    name: str
    component: str
    port: str
    causality: str
    variability: str
    unit: str
    start: float | int | bool | str
    description: str
    type: str = "Real"


TYPED = {"Integer": int, "Boolean": bool, "String": str}
"""The FMI 2.0 types of the parameters a scenario FMU exposes besides Real, and their values'
Python types."""


def _description(scenario: Scenario, component: str, port: str) -> str:
    spec = scenario.components[component]
    if spec.type is None:
        return f"{port} of the FMU {spec.fmu.name if spec.fmu else component}"
    base = port.split("[", 1)[0]
    return components.get(spec.type).variable(base).description or port


def interface(scenario: Scenario) -> list[ExposedVariable]:
    """The variables a scenario FMU exposes, in value reference order (see the module)."""
    connected = {(d, dv) for _, _, d, dv in scenario.connections}
    evented = {(e["component"], p.name) for e in scenario.events for p in e["ports"]}
    params, inputs, outputs = [], [], []
    for name, spec in scenario.components.items():
        given = set(spec.parameters)
        for port in spec.ports.values():
            what = (scenario, name, port.name)
            if port.type in TYPED and port.causality == "parameter" and port.name in given:
                params.append(ExposedVariable(
                    f"{name}.{port.name}", name, port.name, "parameter", "fixed", "",
                    TYPED[port.type](spec.parameters[port.name]), _description(*what),
                    port.type))
            if port.type not in REAL_TYPES:
                continue
            if port.causality == "parameter" and (
                    port.name in given or port.name.split("[", 1)[0] in given):
                params.append(ExposedVariable(
                    f"{name}.{port.name}", name, port.name, "parameter",
                    "tunable" if port.variability == "tunable" else "fixed", port.unit,
                    start_value(spec, port), _description(*what)))
            elif port.causality == "input" and (name, port.name) not in connected | evented:
                inputs.append(ExposedVariable(
                    f"{name}.{port.name}", name, port.name, "input", "continuous", port.unit,
                    float(port.start if port.start is not None else 0.0), _description(*what)))
    for full in scenario.export_outputs or scenario.record:
        name, _, port_name = full.partition(".")
        port = scenario.components[name].ports[port_name]
        if port.type in REAL_TYPES:
            outputs.append(ExposedVariable(full, name, port_name, "output", "continuous",
                                           port.unit, math.nan,
                                           _description(scenario, name, port_name)))
    return params + inputs + outputs


def scenario_guid(model_identifier: str, variables: list[ExposedVariable], text: str) -> str:
    """Stable GUID of a scenario FMU: a UUID-5 of its interface and its scenario text."""
    items = [model_identifier, hashlib.sha256(text.encode()).hexdigest(),
             [dataclasses.astuple(v) for v in variables]]
    digest = hashlib.sha256(json.dumps(items, default=str).encode()).hexdigest()
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"l1fmu-scenario:{digest}")) + "}"


def has_state(scenario: Scenario) -> bool:
    """Whether the scenario FMU can get and set its state: every component is in-process or an
    FMU that offers serializable state (``has_fmu_state``)."""
    if all(spec.fmu is None for spec in scenario.components.values()):
        return True
    from fmpy import read_model_description   # fmpy: needed only with an FMU inside

    from .fmu import has_fmu_state

    return all(spec.fmu is None or has_fmu_state(read_model_description(str(spec.fmu)))
               for spec in scenario.components.values())


def model_description_xml(model_identifier: str, scenario: Scenario, text: str) -> bytes:
    """``modelDescription.xml`` of the scenario FMU (deterministic)."""
    variables = interface(scenario)
    state = "true" if has_state(scenario) else "false"
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0", "modelName": model_identifier,
        "guid": scenario_guid(model_identifier, variables, text),
        "description": scenario.title or model_identifier,
        "generationTool": f"l1fmu {__version__} (scenario FMU, pythonfmu wrapper)",
        "version": __version__, "variableNamingConvention": "structured",
        "numberOfEventIndicators": "0"})
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": model_identifier, "needsExecutionTool": "true",
        "canHandleVariableCommunicationStepSize": "true", "canInterpolateInputs": "false",
        "maxOutputDerivativeOrder": "0", "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canNotUseMemoryManagementFunctions": "true", "canGetAndSetFMUstate": state,
        "canSerializeFMUstate": state, "providesDirectionalDerivative": "false"})
    units = sorted({v.unit for v in variables if v.unit})
    if units:
        defs = ET.SubElement(root, "UnitDefinitions")
        for unit in units:
            node = ET.SubElement(defs, "Unit", {"name": unit})
            try:
                ET.SubElement(node, "BaseUnit", {k: str(e) for k, e in base_units(unit).items()})
            except ValueError:  # a third-party FMU's unit outside SI: named only
                pass
    cats = ET.SubElement(root, "LogCategories")
    for name, text_ in LOG_CATEGORIES.items():
        ET.SubElement(cats, "Category", {"name": name, "description": text_})
    ET.SubElement(root, "DefaultExperiment", {
        "startTime": repr(scenario.start), "stopTime": repr(scenario.stop),
        "stepSize": repr(scenario.step)})
    model_vars = ET.SubElement(root, "ModelVariables")
    knowns, outputs = [], []
    for vr, v in enumerate(variables):
        attrib = {"name": v.name, "valueReference": str(vr), "description": v.description,
                  "causality": v.causality, "variability": v.variability}
        typed: dict[str, str] = {}
        if v.causality == "output":
            attrib["initial"] = "calculated"
            outputs.append(vr + 1)
        else:
            if v.causality == "parameter":
                attrib["initial"] = "exact"
            typed["start"] = _start_text(v)
            knowns.append(vr + 1)
        if v.unit:
            typed["unit"] = v.unit
        ET.SubElement(ET.SubElement(model_vars, "ScalarVariable", attrib), v.type, typed)
    structure = ET.SubElement(root, "ModelStructure")
    if outputs:
        out_node = ET.SubElement(structure, "Outputs")
        for i in outputs:  # published at the end of a step: no input reaches them within one
            ET.SubElement(out_node, "Unknown", {"index": str(i), "dependencies": ""})
        init_node = ET.SubElement(structure, "InitialUnknowns")
        for i in outputs:
            ET.SubElement(init_node, "Unknown",
                          {"index": str(i), "dependencies": " ".join(map(str, knowns))})
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def _start_text(v: ExposedVariable) -> str:
    """A start value as the model description writes it."""
    if v.type == "Boolean":
        return "true" if v.start else "false"
    if v.type == "Real":
        return repr(float(v.start))
    return str(v.start)


class ScenarioSlave(StateBytes, Fmi2Slave):
    """A scenario's master as an FMI 2.0 co-simulation slave (see the module).

    Subclasses (the generated entry module) set ``boot_notes``, the loader's warnings.
    """

    boot_notes: ClassVar[tuple[str, ...]] = ()
    log_categories = LOG_CATEGORIES

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.modelName = type(self).__name__
        path = Path(self.resources) / SCENARIO_FILE
        self._text = path.read_text(encoding="utf-8")
        self.scenario = load_scenario(path)
        self.variables = interface(self.scenario)
        self.guid = scenario_guid(self.modelName, self.variables, self._text)
        self._has_state = has_state(self.scenario)   # reads inner FMUs' descriptions: once
        self._values = np.array([v.start if v.type == "Real" else 0.0 for v in self.variables])
        self._typed = {vr: v.start for vr, v in enumerate(self.variables) if v.type != "Real"}
        self._outputs = [vr for vr, v in enumerate(self.variables) if v.causality == "output"]
        none = np.zeros(0, dtype=np.int64)
        get_offset = np.full(len(self.variables), -1, dtype=np.int64)
        get_offset[self._outputs] = self._outputs
        self._plane = Registration(self.resources, self.modelName, get_offset,
                                   np.full(len(self.variables), -1, dtype=np.int64), none, none,
                                   {})
        self._ctl = self._plane.ctl
        self._empty = np.zeros(0)
        self._handoff = self._empty
        self._changed: set[int] = set()
        self._master: Master | None = None
        self._slave_of: dict[str, int] = {n: i for i, n in enumerate(self.scenario.components)}
        self._columns = np.zeros(0, dtype=np.intp)
        self._t0, self._stop = self.scenario.start, self.scenario.stop
        self._failure: str | None = None
        for note in self.boot_notes:
            self.log(fmi_text(note), status=Fmi2Status.warning, category="logStatusWarning")

    def to_xml(self, model_options=None):
        """The modelDescription element (``model_description_xml``)."""
        return ET.fromstring(model_description_xml(self.modelName, self.scenario, self._text))

    # ---- statuses -----------------------------------------------------------------------
    def _log_error(self, message: str) -> bool:
        """Log ``message`` with status Error; the current call returns fmi2Error."""
        self._ctl[CTL_ERROR] = 1.0
        self.log(fmi_text(message), status=Fmi2Status.error, category="logStatusError")
        return False

    def _fail(self, message: str) -> bool:
        """Enter the failed state (every later doStep is refused) and log why."""
        if self._failure is None:
            self._failure = message
        self._ctl[CTL_FAST] = 0.0
        return self._log_error(message)

    def _activate(self) -> None:
        """Hand fmi2GetReal of the outputs and fmi2DoStep to the native layer (after
        initialisation or a state restore, inside the forwarded call, as the layer requires)."""
        master = self._master
        if master is None or not self._initialised():
            return
        address = master.handoff([self.variables[vr].name for vr in self._outputs],
                                 np.array(self._outputs, dtype=np.int64))
        step = steploop.handoff_step()
        if address is None or step is None:
            self._plane.register((self._values, self._empty, self._empty),
                                 forward_kernel().address)
        else:  # the layer passes x to the kernel: here the handoff, not a state vector
            self._handoff = np.ctypeslib.as_array(
                (ctypes.c_uint8 * ctypes.sizeof(steploop.Handoff)).from_address(address))
            self._plane.register((self._values, self._handoff, self._empty), step)
        self._ctl[CTL_TIME] = self._now()
        self._ctl[CTL_FAST] = 1.0 if self._failure is None else 0.0

    # ---- life cycle ---------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time, tolerance):
        self._t0 = float(start_time)
        self._stop = float(stop_time) if stop_time is not None else self.scenario.stop

    def enter_initialization_mode(self):
        if abs(self._t0 - self.scenario.start) > TIME_TOLERANCE * max(1.0, abs(self._t0)):
            return self._fail(f"enterInitializationMode refused: the scenario starts at t = "
                              f"{self.scenario.start!r}, the host asked for {self._t0!r}")
        n_steps = max(1, round((self._stop - self.scenario.start) / self.scenario.step))
        scenario = dataclasses.replace(  # two rows kept: the outputs are read at each step
            self.scenario, stop=self._stop, decimation=n_steps, metrics=[],
            record=[v.name for v in self.variables if v.causality == "output"])
        try:
            self._master = build_master(scenario, "direct")
        except (L1fmuError, ValueError) as exc:
            return self._fail(f"building the scenario's master failed: {exc}")
        names = self._master.recording.names
        self._columns = np.array([names.index(self.variables[vr].name) for vr in self._outputs],
                                 dtype=np.intp)
        return True

    def exit_initialization_mode(self):
        master = self._master
        if master is None:
            return self._fail("exitInitializationMode refused: the scenario's master was not "
                              "built (see the log of enterInitializationMode)")
        try:
            for vr in sorted(self._changed):
                self._push(vr)
            master.initialize()
            self._publish()
        except SlaveError as exc:
            return self._fail(f"initialisation failed: {exc}")
        self._activate()
        return True

    def do_step(self, current_time, step_size):
        master = self._master
        if self._failure is None and master is not None and self._initialised():
            try:
                master.catch_up()
            except SlaveError as exc:
                self._publish(refresh=False)
                return self._fail(f"doStep at t = {current_time!r} failed: {exc}")
        if self._failure is not None or master is None or not self._initialised():
            return self._log_error(f"doStep at t = {current_time!r} refused: "
                                   + (f"the FMU failed earlier: {self._failure}"
                                      if self._failure else "the FMU is not initialised"))
        h = master.h
        m = round(step_size / h)
        if m < 1 or abs(m * h - step_size) > TIME_TOLERANCE * max(h, abs(step_size)):
            return self._log_error(f"doStep at t = {current_time!r} refused: the step "
                                   f"{step_size!r} s is not a whole multiple of the scenario's "
                                   f"step {h!r} s")
        now = self._now()
        if abs(current_time - now) > TIME_TOLERANCE * max(1.0, abs(now)):
            return self._log_error(f"doStep refused: it starts at t = {current_time!r} but the "
                                   f"scenario is at t = {now!r}")
        if master.step_index + m > master.n_steps:
            return self._log_error(f"doStep refused: t + h = {current_time + step_size!r} is "
                                   f"past the stop time {master.stop!r}")
        try:
            master.advance_to(master.step_index + m)
            self._publish()
        except SlaveError as exc:
            self._publish(refresh=False)
            return self._fail(f"doStep at t = {current_time!r} failed: {exc}")
        return True

    def terminate(self):
        """Close every component of the scenario."""
        if self._master is not None:
            try:
                self._master.close()
            except SlaveError as exc:
                self._log_error(f"terminate: {exc}")

    # ---- values -------------------------------------------------------------------------
    def _initialised(self) -> bool:
        """Whether the master has left initialisation (it has recorded the start time)."""
        return self._master is not None and self._master.initialised

    def _publish(self, refresh: bool = True) -> None:
        """Outputs: the values the master publishes at its current time (and that time for
        the layer); ``refresh``: see ``Master.current``."""
        master = self._master
        if master is not None:
            self._values[self._outputs] = master.current(refresh)[self._columns]
            self._ctl[CTL_TIME] = self._now()

    def _now(self) -> float:
        """The master's current time (s)."""
        master = self._master
        assert master is not None, "the master is built"
        return master.start + master.step_index * master.h

    def _push(self, vr: int) -> None:
        """Hand the value of parameter or input ``vr`` to its component."""
        v = self.variables[vr]
        master = self._master
        assert master is not None, "values reach the components once the master is built"
        slave = master.slaves[self._slave_of[v.component]]
        if v.type != "Real":
            slave.set_start({v.port: self._typed[vr]})
            return
        port = slave.ports[v.port]
        slave.set_real(np.array([port.value_reference], dtype=np.intp),
                       np.array([self._values[vr]]))

    def _not_of(self, kind: str, vrs: list[int], call: str) -> bool:
        """Log a refusal of ``call`` if a value reference is not a variable of type ``kind``."""
        bad = [vr for vr in vrs if not 0 <= vr < len(self.variables)
               or self.variables[vr].type != kind]
        if bad:
            self._log_error(f"{call} refused: value reference(s) {bad} are not {kind} variables "
                            "of this FMU")
        return bool(bad)

    def get_real(self, vrs):
        vrs = list(vrs)
        if self._not_of("Real", vrs, "getReal"):
            return [0.0] * len(vrs)
        return self._values[vrs].tolist()

    def _get_typed(self, kind: str, vrs) -> list:
        vrs = list(vrs)
        if self._not_of(kind, vrs, f"get{kind}"):
            return [TYPED[kind]()] * len(vrs)
        return [self._typed[vr] for vr in vrs]

    def _set_typed(self, kind: str, vrs, values) -> None:
        vrs = list(vrs)
        if self._not_of(kind, vrs, f"set{kind}"):
            return
        if self._initialised():
            self._log_error(f"setting {', '.join(self.variables[vr].name for vr in vrs)} "
                            "refused: fixed parameters cannot change after initialisation")
            return
        for vr, value in zip(vrs, values):
            self._typed[vr] = TYPED[kind](value)
            self._changed.add(vr)

    def get_integer(self, vrs):
        return self._get_typed("Integer", vrs)

    def get_boolean(self, vrs):
        return self._get_typed("Boolean", vrs)

    def get_string(self, vrs):
        return self._get_typed("String", vrs)

    def set_integer(self, vrs, values):
        self._set_typed("Integer", vrs, values)

    def set_boolean(self, vrs, values):
        self._set_typed("Boolean", vrs, values)

    def set_string(self, vrs, values):
        self._set_typed("String", vrs, values)

    def set_real(self, vrs, values):
        vrs = list(vrs)
        if self._not_of("Real", vrs, "setReal"):
            return
        bad = [self.variables[vr].name for vr in vrs if self.variables[vr].causality == "output"]
        if bad:
            self._log_error(f"setting {', '.join(bad)} refused: outputs cannot be set")
            return
        running = self._initialised()
        fixed = [self.variables[vr].name for vr in vrs if self.variables[vr].variability == "fixed"]
        if running and fixed:
            self._log_error(f"setting {', '.join(fixed)} refused: fixed parameters cannot change "
                            "after initialisation")
            return
        for vr, value in zip(vrs, values):
            self._values[vr] = float(value)
            if running:
                try:
                    self._push(vr)
                except SlaveError as exc:
                    self._log_error(f"setting {self.variables[vr].name} failed: {exc}")
            else:
                self._changed.add(vr)

    # ---- state --------------------------------------------------------------------------
    def _get_fmu_state(self):
        if not self._has_state:
            self._log_error("getFMUstate refused: an FMU inside offers no serializable state")
            return (None, b"")
        master = self._master.get_state() if self._master is not None and \
            self._initialised() else None
        return (self.guid, pickle.dumps((master, self._values.copy(), dict(self._typed),
                                         sorted(self._changed), self._failure, self._t0,
                                         self._stop),
                                        protocol=pickle.HIGHEST_PROTOCOL))

    def _set_fmu_state(self, state):
        guid, payload = state if isinstance(state, tuple) and len(state) == 2 else (None, b"")
        if guid != self.guid:
            self._log_error("setFMUstate refused: the state was not saved by this FMU "
                            f"({self.modelName}, interface {self.guid})")
            return
        master_state, values, typed, changed, failure, t0, stop = pickle.loads(payload)
        if master_state is not None:
            if self._master is not None and self._stop != stop:
                self.terminate()
                self._master = None
            self._t0, self._stop = t0, stop
            if self._master is None and not self.enter_initialization_mode():
                return
            assert self._master is not None, "built by enter_initialization_mode"
            try:
                self._master.set_state(master_state)
            except (SlaveError, ValueError) as exc:
                self._fail(f"setFMUstate failed: {exc}")
                return
        self._values[:] = values
        self._typed = dict(typed)
        self._changed, self._failure = set(changed), failure
        self._activate()
