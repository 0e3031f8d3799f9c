"""Export a scenario as an SSP 1.0 package (System Structure and Parameterization).

``write_ssp(scenario, path)`` writes a zip with

* ``SystemStructure.ssd``: one ``ssd:Component`` per scenario component, with connectors for
  every input and output and for every bound parameter; the scalar connections of the scenario
  (vector shorthand already expanded); ``ssd:Units`` for the declared units; a
  ``ssd:DefaultExperiment`` with the start and stop time;
* ``resources/*.fmu``: the FMUs (l1fmu component types exported when missing or stale,
  FMU-file components copied byte for byte);
* a connection's transform (gain, offset, unit conversion) as one ``ssc:LinearTransformation``
  (``factor``, ``offset``: the input is ``factor * output + offset``) on a connection marked
  ``suppressUnitConversion="true"``: the factor already holds the unit conversion, so a host
  that converts units itself (SSP lets it) must not convert again; libcosim and Ecos apply it
  (tests/test_transforms.py);
* the scenario's parameter values as one inline ``ssd:ParameterBinding`` per component
  (``ssd:ParameterValues`` holding an ``ssv:ParameterSet`` named ``PARAMETER_SET``), vector
  parameters expanded to their elements (``eta0`` → ``eta0[1]`` … ``eta0[6]``);
* what SSP cannot say but l1fmu's master needs to run the package as the scenario ran
  (``l1fmu run FILE.ssp``): the algorithm, the Gauss-Seidel order and the recorded variables,
  in an ``ssc:Annotation`` of type ``L1FMU_ANNOTATION`` that other tools ignore.

What libcosim (libcosimpy 0.0.6, ``CosimExecution.from_ssp_file``) does with it, measured:

* **Step size.** SSP 1.0 has no communication step. libcosim reads it from an OSP annotation of
  the default experiment, ``ssc:Annotation type="com.opensimulationplatform"`` →
  ``osp:Algorithm`` → ``osp:FixedStepAlgorithm baseStepSize="…"`` (seconds), written here.
  Without it, ``from_ssp_file(path)`` (no ``step_size`` argument) has no algorithm and the
  process dies with a segmentation fault. libcosim keeps time in integer nanoseconds,
  converting seconds by a truncating cast of ``seconds * 1e9``: the step must be a whole number
  of nanoseconds dividing ``stop - start``, and it is written as the double that truncates to
  exactly that many nanoseconds (``libcosim_seconds``). ``stopTime`` is informative only: run
  with ``simulate_until(stop_ns)``. libcosim steps from ``t_k = k·h_ns / 1e9`` with
  ``h_k = t_{k+1} - t_k`` (not the constant ``h`` of l1fmu's master), which changes results by
  rounding only (see tests/test_ssp.py).
* **Parameters.** Inline ``ssd:ParameterValues`` and ``.ssv`` files under ``resources/`` are
  both applied (Real, Integer, Boolean and String values); libcosim uses the *first* parameter
  binding of a component only, and a value it cannot apply (unknown name, wrong type) is only
  logged as a warning, not an error. Hence one binding per component, with every value,
  written after checking each name and type against the FMU. Ecos (ecospy 0.7.2,
  ``EcosSimulation(step_size, ssp_path).init(parameter_set=NAME)``) applies exactly the sets
  named ``NAME``, and ``init`` succeeds whatever it found: with one set name per component only
  one component got its values. Every set is therefore named ``PARAMETER_SET``, and both
  engines apply every component's values (tests/test_ssp_engines.py).
* **Algorithm.** libcosim's fixed-step algorithm is Jacobi: every component reads the outputs
  of ``t_k`` and all step (one step of delay on every connection). SSP carries no ordering, so
  a Gauss-Seidel scenario is written anyway (the system is the same) with a ``UserWarning``
  that an SSP host like libcosim will run it as Jacobi; compare against l1fmu's master with
  ``algorithm = "jacobi"``.

* **Initialisation.** libcosim propagates initial values while every FMU is in initialisation
  mode (as many passes as there are FMUs), then makes all of them leave it at once
  (``fixed_step_algorithm::initialize``); SSP 1.0 has no way to ask for another order. So a
  component starts from the values its sources show *in* initialisation mode, where l1fmu's
  master gives it those read after its sources left it (docs/ports.md, "Initialisation"). The
  package lists its components in l1fmu's initialisation order (the only order an SSD has), and
  ``write_ssp`` initialises each FMU-file component once with the scenario's parameters: a
  connected output whose value changes when it leaves initialisation mode (a plant that
  publishes its initial state only then) is named in a ``UserWarning``, because an SSP host
  like libcosim will start the components it feeds from the other value.

* **Names.** libcosim's parser (boost property_tree) matches the literal prefixed names
  ``ssd:``, ``ssc:``, ``ssv:``, ``osp:``, not namespaces, so exactly these prefixes are written.
  Its slave indices do not follow the order of the elements: look them up by instance name.

Rejected with ``L1fmuError`` (SSP cannot express them, or libcosim would run something else):

* timed events: SSP has none (libcosim's scenarios are a separate JSON/YAML format);
* step multiples other than 1: libcosim has per-FMU step sizes (``osp:StepSizeHint`` on a
  component) but another multi-rate scheme than l1fmu's master. Measured on the ROV task with
  the controller (or the plant) at 2 steps: the two differ by 30-60 % of the signal peaks
  within 0.2 s, and no shift by a step makes them agree. Only ``step_multiple = 1`` runs the
  same system in both;
* Enumeration and Binary parameters: libcosim's SSP parser aborts on them;
* a start, step or stop off the nanosecond grid, or a step that does not divide the run;
* a vector parameter with the wrong number of values.
"""

from __future__ import annotations

import json
import math
import warnings
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import L1fmuError
from ..fmi.folder import ensure_fmus
from ..paths import write_atomically
from .assembly import initialization_order
from .scenario_model import ComponentSpec, Scenario
from .slave import Port
from .transforms import BASE_UNITS, UnitDefinition, fmu_units, si_unit

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "l1fmu": "urn:l1fmu:ssp:1",
}
OSP_ANNOTATION = "com.opensimulationplatform"
L1FMU_ANNOTATION = "org.l1fmu.scenario"
"""The type of l1fmu's annotation: ``l1fmu:Settings`` holding, as JSON, the scenario's
``algorithm``, ``record`` and ``metrics`` (``Scenario.to_dict``), read back by
``l1fmu.cosim.ssp_read``."""
SSD_NAME = "SystemStructure.ssd"
PARAMETER_SET = "parameters"
"""The name of every component's parameter set: Ecos applies the one named set given to its
``init`` to every component that has a set of that name; libcosim applies the first binding of
each component, whatever its name."""
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_NS_PER_S = 1_000_000_000

for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)


def _q(tag: str) -> str:
    prefix, _, name = tag.partition(":")
    return f"{{{NS[prefix]}}}{name}"


def _el(parent: ET.Element | None, tag: str, **attrib: str) -> ET.Element:
    attrib = {k.rstrip("_"): v for k, v in attrib.items()}
    return ET.Element(_q(tag), attrib) if parent is None else ET.SubElement(parent, _q(tag), attrib)


def step_nanoseconds(scenario: Scenario) -> tuple[int, int, int]:
    """Start, step and stop of a scenario in integer nanoseconds, as libcosim keeps time.

    Raises
    ------
    L1fmuError
        If the start, step or stop is not a whole number of nanoseconds, or the step does not
        divide ``stop - start``.
    """
    values, problems = _nanoseconds(scenario)
    if problems:
        raise L1fmuError("cannot write this scenario as SSP for libcosim: " + "; ".join(problems))
    return values["start"], values["step"], values["stop"]


def _nanoseconds(scenario: Scenario) -> tuple[dict[str, int], list[str]]:
    """``step_nanoseconds``'s values by name, and what prevents them."""
    problems = []
    values = {}
    for key in ("start", "step", "stop"):
        seconds = float(getattr(scenario, key))
        exact = seconds * _NS_PER_S
        ns = round(exact)
        if abs(exact - ns) > 1e-6 + 1e-12 * abs(exact):
            problems.append(f"experiment.{key} = {seconds!r} s is not a whole number of "
                            "nanoseconds (libcosim keeps time in integer nanoseconds)")
        values[key] = ns
    if not problems and (values["stop"] - values["start"]) % values["step"]:
        problems.append(f"the step of {values['step']} ns does not divide stop - start = "
                        f"{values['stop'] - values['start']} ns")
    return values, problems


def libcosim_seconds(ns: int) -> float:
    """The double nearest to ``ns`` nanoseconds that libcosim reads back as exactly ``ns``.

    libcosim converts seconds to nanoseconds by a truncating ``duration_cast`` of
    ``seconds * 1e9``; for some steps (65 µs, 1.001 ms, ...) the nearest double gives one
    nanosecond less. This returns the next double up in that case.
    """
    x = ns / _NS_PER_S
    while math.trunc(x * _NS_PER_S) < ns:
        x = math.nextafter(x, math.inf)
    while math.trunc(x * _NS_PER_S) > ns:
        x = math.nextafter(x, -math.inf)
    return x


def write_ssp(scenario: Scenario, path: str | Path, fmu_dir: Path | None = None) -> Path:
    """Write a scenario as an SSP 1.0 package that libcosim runs with the scenario's step.

    Parameters
    ----------
    scenario : Scenario
        A validated scenario (``load_scenario`` / ``parse_scenario``).
    path : path
        The ``.ssp`` file to write (its folder is created).
    fmu_dir : path, optional
        Where the FMUs of l1fmu component types are (exported there when missing or stale);
        default ``fmus``.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    L1fmuError
        For what SSP or libcosim cannot express: FMI 3.0 FMUs, events, step multiples other
        than 1, Enumeration or Binary parameters, a step off the nanosecond grid or not dividing the
        experiment (every problem is listed).

    Warns
    -----
    UserWarning
        For a Gauss-Seidel scenario: SSP has no ordering and libcosim runs Jacobi. For
        connected outputs of FMU-file components that change when their FMU leaves
        initialisation mode (``late_outputs``): libcosim starts their targets from the value of
        initialisation mode.
    """
    problems = _problems(scenario) + _nanoseconds(scenario)[1]
    if problems:
        raise L1fmuError(f"cannot write {scenario.source} as SSP: " + "; ".join(problems))
    if scenario.algorithm != "jacobi":
        warnings.warn(f"{scenario.source}: the scenario uses {scenario.algorithm}, but SSP "
                      "carries no ordering and libcosim runs every component Jacobi-style (one "
                      "step of delay on every connection); compare with algorithm = \"jacobi\"",
                      UserWarning, stacklevel=2)

    late = late_outputs(scenario)
    if late:
        warnings.warn(f"{scenario.source}: {', '.join(late)} change when their FMU leaves "
                      "initialisation mode; SSP carries no initialisation order, and an SSP "
                      "host that makes every FMU leave it at once (libcosim) starts the "
                      "components they feed from the first value (l1fmu's master gives them "
                      "the second)", UserWarning, stacklevel=2)

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    exported = ensure_fmus(scenario.component_types, fmu_dir)
    sources: dict[str, Path] = {}       # component name -> FMU file
    resources: dict[Path, str] = {}     # FMU file -> name inside resources/
    for name, spec in scenario.components.items():
        fmu = (Path(spec.fmu) if spec.fmu is not None else exported[str(spec.type)]).resolve()
        sources[name] = fmu
        if fmu not in resources:
            entry = fmu.name
            if entry in resources.values():
                entry = f"{name}_{fmu.name}"
            resources[fmu] = entry

    ssd = ssd_xml(scenario, {n: f"resources/{resources[f]}" for n, f in sources.items()})

    def write(tmp: Path) -> None:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
            info = zipfile.ZipInfo(SSD_NAME, date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            zout.writestr(info, ssd)
            for fmu, entry in sorted(resources.items(), key=lambda item: item[1]):
                info = zipfile.ZipInfo(f"resources/{entry}", date_time=_ZIP_DATE)
                info.compress_type = zipfile.ZIP_STORED   # an FMU is a zip already
                zout.writestr(info, fmu.read_bytes())

    return write_atomically(path, write, ".ssp.tmp")


def late_outputs(scenario: Scenario) -> list[str]:
    """Connected outputs of FMU-file components whose value changes when their FMU leaves
    initialisation mode, as ``"name.variable (before -> after)"``.

    Each such component is instantiated once, given the scenario's parameters, and read in and
    after initialisation mode (inputs at their start values). l1fmu's own components publish
    their initial outputs in initialisation mode, and are not run.
    """
    from .fmu import FmuSlave

    used: dict[str, list[str]] = {}
    for src, src_var, _, _ in scenario.connections:
        used.setdefault(src, []).append(src_var)
    late = []
    for name, spec in scenario.components.items():
        if spec.fmu is None or name not in used:
            continue
        ports = [spec.ports[v] for v in dict.fromkeys(used[name])]
        vrs = np.array([p.value_reference for p in ports], dtype=np.intp)
        slave = FmuSlave(name, spec.fmu)
        try:
            slave.set_start(spec.parameters)
            slave.enter_initialization(scenario.start, scenario.stop)
            before = slave.get_real(vrs).copy()
            slave.exit_initialization()
            after = slave.get_real(vrs)
        finally:
            slave.close()
        late += [f"{name}.{p.name} ({b:.6g} -> {a:.6g})"
                 for p, b, a in zip(ports, before, after) if b != a]
    return late


def _problems(scenario: Scenario) -> list[str]:
    from .fmu import FmuPort

    problems = []
    for name, spec in scenario.components.items():
        if spec.fmu is not None and any(isinstance(p, FmuPort) and p.fmi_type
                                        for p in spec.ports.values()):
            problems.append(f"components.{name} is an FMI 3.0 FMU: libcosim (libcosimpy "
                            "0.0.6) refuses FMI 3.0 FMUs (\"Unsupported FMI version\"), and "
                            "SSP 1.0 has no connectors for array elements (run the scenario "
                            "with l1fmu's master)")
    if scenario.events:
        times = ", ".join(f"{ev['time']:g} s" for ev in scenario.events)
        problems.append(f"it has {len(scenario.events)} timed event(s) (at {times}); SSP has no "
                        "events (remove them, or run the scenario with l1fmu's master)")
    for name, spec in scenario.components.items():
        if spec.step_multiple != 1:
            problems.append(f"components.{name}.step_multiple = {spec.step_multiple}: "
                            "libcosim's per-FMU step sizes follow another multi-rate scheme than "
                            "l1fmu's master, so only step_multiple = 1 runs the same system")
        for pname, ports, flat in _parameter_values(spec):
            if len(flat) != len(ports):
                problems.append(f"components.{name}.parameters.{pname} has {len(flat)} value(s) "
                                f"for {len(ports)} element(s)")
            bad = sorted({p.type for p in ports if p.type not in ("Real", "Integer", "Boolean",
                                                                   "String")})
            if bad:
                problems.append(f"components.{name}.parameters.{pname} is of type "
                                f"{', '.join(bad)}, which libcosim's SSP parser cannot bind")
    return problems


def _parameter_values(spec: ComponentSpec) -> list[tuple[str, list[Port], list[Any]]]:
    """Per scenario parameter: its scalar ports and one value per port."""
    out = []
    for pname, value in spec.parameters.items():
        ports = spec.resolve(pname)
        if isinstance(value, (list, tuple, np.ndarray)):
            flat = list(np.asarray(value, dtype=object).ravel())
            if len(flat) == 1:
                flat = flat * len(ports)
        else:
            flat = [value] * len(ports)
        out.append((pname, ports, flat))
    return out


def _format_value(port: Port, value: Any) -> tuple[str, str]:
    """The ssv element name and the ``value`` attribute of one parameter value."""
    if port.type == "Real":
        return "ssv:Real", repr(float(value))
    if port.type == "Integer":
        return "ssv:Integer", str(int(value))
    if port.type == "Boolean":
        return "ssv:Boolean", "true" if bool(value) else "false"
    return "ssv:String", str(value)


def _unit_element(units: ET.Element, defined: set[str], spec: ComponentSpec, unit: str) -> bool:
    """Add an ``ssc:Unit`` for a unit symbol once (as the component's FMU defines it, else as
    an SI symbol); False when it cannot be expressed."""
    if unit in defined:
        return True
    definition: UnitDefinition | None = fmu_units(spec.fmu).get(unit) \
        if spec.fmu is not None else None
    definition = definition or si_unit(unit)
    if definition is None:
        return False
    attrib = {b: str(e) for b, e in zip(BASE_UNITS, definition.exponents) if e}
    if definition.factor != 1.0:
        attrib["factor"] = repr(definition.factor)
    if definition.offset != 0.0:
        attrib["offset"] = repr(definition.offset)
    _el(_el(units, "ssc:Unit", name=unit), "ssc:BaseUnit", **attrib)
    defined.add(unit)
    return True


def ssd_xml(scenario: Scenario, sources: dict[str, str]) -> bytes:
    """The ``SystemStructure.ssd`` of a scenario (no checks beyond ``step_nanoseconds``).

    Parameters
    ----------
    scenario : Scenario
    sources : dict
        Component name → FMU path inside the package (``resources/l1fmu_rov.fmu``).
    """
    start_ns, step_ns, _ = step_nanoseconds(scenario)
    name = Path(scenario.source).stem if scenario.source and scenario.source != "<scenario>" \
        else "l1fmu_system"
    root = _el(None, "ssd:SystemStructureDescription", name=name, version="1.0",
               generationTool="l1fmu")
    if scenario.title:
        root.set("description", scenario.title)
    system = _el(root, "ssd:System", name=name)
    elements = _el(system, "ssd:Elements")
    units = ET.Element(_q("ssd:Units"))
    defined: set[str] = set()
    for cname in initialization_order(scenario):
        spec = scenario.components[cname]
        comp = _el(elements, "ssd:Component", name=cname, source=sources[cname],
                   type="application/x-fmu-sharedlibrary")
        params = _parameter_values(spec)
        bound = {p.name for _, ports, _ in params for p in ports}
        connectors = _el(comp, "ssd:Connectors")
        for port in spec.ports.values():
            if port.causality in ("input", "output"):
                kind = port.causality
            elif port.causality == "parameter" and port.name in bound:
                kind = "parameter"
            else:
                continue
            conn = _el(connectors, "ssd:Connector", name=port.name, kind=kind)
            attrib = {}
            if port.type == "Real" and port.unit and _unit_element(units, defined, spec,
                                                                   port.unit):
                attrib["unit"] = port.unit
            _el(conn, f"ssc:{port.type}", **attrib)
        if not len(connectors):
            comp.remove(connectors)
        if params:
            bindings = _el(comp, "ssd:ParameterBindings")
            binding = _el(bindings, "ssd:ParameterBinding", type="application/x-ssp-parameter-set")
            values = _el(binding, "ssd:ParameterValues")
            pset = _el(values, "ssv:ParameterSet", version="1.0", name=PARAMETER_SET)
            plist = _el(pset, "ssv:Parameters")
            for _, ports, flat in params:
                for port, value in zip(ports, flat):
                    tag, text = _format_value(port, value)
                    _el(_el(plist, "ssv:Parameter", name=port.name), tag, value=text)
    connections = _el(system, "ssd:Connections")
    for k, (src, src_var, dst, dst_var) in enumerate(scenario.connections):
        conn = _el(connections, "ssd:Connection", startElement=src, startConnector=src_var,
                   endElement=dst, endConnector=dst_var)
        if k in scenario.transforms:
            factor, offset = scenario.transforms[k]
            conn.set("suppressUnitConversion", "true")
            _el(conn, "ssc:LinearTransformation", factor=repr(factor), offset=repr(offset))
    if not len(connections):
        system.remove(connections)
    if defined:
        root.append(units)
    experiment = _el(root, "ssd:DefaultExperiment", startTime=repr(libcosim_seconds(start_ns)),
                     stopTime=repr(float(scenario.stop)))
    annotations = _el(experiment, "ssd:Annotations")
    annotation = _el(annotations, "ssc:Annotation", type=OSP_ANNOTATION)
    algorithm = _el(annotation, "osp:Algorithm")
    _el(algorithm, "osp:FixedStepAlgorithm", baseStepSize=repr(libcosim_seconds(step_ns)))
    settings = {k: v for k, v in scenario.to_dict().items() if k in ("algorithm", "record",
                                                                      "metrics")}
    ours = _el(annotations, "ssc:Annotation", type=L1FMU_ANNOTATION)
    _el(ours, "l1fmu:Settings").text = json.dumps(settings, sort_keys=True)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


__all__ = ["write_ssp", "ssd_xml", "late_outputs", "step_nanoseconds", "libcosim_seconds", "NS",
           "SSD_NAME", "OSP_ANNOTATION", "L1FMU_ANNOTATION", "PARAMETER_SET"]
