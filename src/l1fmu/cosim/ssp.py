"""Export a scenario as an SSP 1.0 package (System Structure and Parameterization).

``write_ssp(scenario, path)`` writes a zip with

* ``SystemStructure.ssd``: one ``ssd:Component`` per scenario component, with connectors for
  every input and output and for every bound parameter; the scalar connections of the scenario
  (vector shorthand already expanded); ``ssd:Units`` for the declared units; a
  ``ssd:DefaultExperiment`` with the start and stop time;
* ``resources/*.fmu``: the FMUs (l1fmu component types exported when missing or stale,
  FMU-file components copied byte for byte);
* the scenario's parameter values as one inline ``ssd:ParameterBinding`` per component
  (``ssd:ParameterValues`` holding an ``ssv:ParameterSet``), vector parameters expanded to
  their elements (``eta0`` → ``eta0[1]`` … ``eta0[6]``).

What libcosim (libcosimpy 0.0.6, ``CosimExecution.from_ssp_file``) does with it, measured:

* **Step size.** SSP 1.0 has no communication step. libcosim reads it from an OSP annotation of
  the default experiment, ``ssc:Annotation type="com.opensimulationplatform"`` →
  ``osp:Algorithm`` → ``osp:FixedStepAlgorithm baseStepSize="…"`` (seconds), which is written
  here. Without it (and without the ``step_size`` argument of ``from_ssp_file``) libcosim
  has no algorithm. libcosim keeps time in integer nanoseconds and truncates the step to
  them, so the step must be a whole number of nanoseconds and divide ``stop - start``.
* **Parameters.** Inline ``ssd:ParameterValues`` and ``.ssv`` files under ``resources/`` are
  both applied (Real, Integer, Boolean and String values); libcosim uses the *first* parameter
  binding of a component only, and a value it cannot apply (unknown name, wrong type) is only
  logged as a warning, not an error. Hence one binding per component, with every value,
  written after checking each name and type against the FMU.
* **Algorithm.** libcosim's fixed-step algorithm is Jacobi: every component reads the outputs
  of ``t_k`` and all step (one step of delay on every connection). SSP carries no ordering, so
  a Gauss-Seidel scenario is written anyway (the system is the same) with a ``UserWarning``
  that an SSP host like libcosim will run it as Jacobi; compare against l1fmu's master with
  ``algorithm = "jacobi"``.

Rejected with ``L1fmuError`` (SSP cannot express them, or libcosim would run something else):
timed events (SSP has no events; libcosim scenarios are a separate file format), step multiples
other than 1 (libcosim has per-FMU step sizes, ``osp:StepSizeHint``, but transfers a slow
component's outputs only when its long step ends, while l1fmu's master lets others read them as
soon as the step is taken: the two would not run the same system), Enumeration and Binary
parameters (libcosim's SSP parser aborts on them), and a step that is not a whole number of
nanoseconds or does not divide the experiment.
"""

from __future__ import annotations

import math
import tempfile
import warnings
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import L1fmuError
from .scenario import ComponentSpec, Scenario
from .slave import Port

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
OSP_ANNOTATION = "com.opensimulationplatform"
SSD_NAME = "SystemStructure.ssd"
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
        If the step is not a whole number of nanoseconds (libcosim truncates it), or the start
        or stop is not on the nanosecond grid, or the step does not divide ``stop - start``.
    """
    problems = []
    values = {}
    for key in ("start", "step", "stop"):
        seconds = float(getattr(scenario, key))
        ns = round(seconds * _NS_PER_S)
        # libcosim converts seconds to nanoseconds with a truncating duration_cast.
        if math.trunc(seconds * _NS_PER_S) != ns or abs(seconds * _NS_PER_S - ns) > 1e-6:
            problems.append(f"experiment.{key} = {seconds!r} s is not a whole number of "
                            "nanoseconds (libcosim keeps time in integer nanoseconds)")
        values[key] = ns
    if not problems and values["step"] > 0 and (values["stop"] - values["start"]) % values["step"]:
        problems.append(f"the step of {values['step']} ns does not divide stop - start = "
                        f"{values['stop'] - values['start']} ns")
    if problems:
        raise L1fmuError("cannot write this scenario as SSP for libcosim: " + "; ".join(problems))
    return values["start"], values["step"], values["stop"]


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
        For what SSP or libcosim cannot express: events, step multiples other than 1,
        Enumeration or Binary parameters, a step off the nanosecond grid or not dividing the
        experiment (every problem is listed).

    Warns
    -----
    UserWarning
        For a Gauss-Seidel scenario: SSP has no ordering and libcosim runs Jacobi.
    """
    problems = _problems(scenario)
    try:
        _, step_ns, _ = step_nanoseconds(scenario)
    except L1fmuError as exc:
        problems.append(str(exc).split(": ", 1)[1])
        step_ns = 0
    if problems:
        raise L1fmuError(f"cannot write {scenario.source} as SSP: " + "; ".join(problems))
    if scenario.algorithm != "jacobi":
        warnings.warn(f"{scenario.source}: the scenario uses {scenario.algorithm}, but SSP "
                      "carries no ordering and libcosim runs every component Jacobi-style (one "
                      "step of delay on every connection); compare with algorithm = \"jacobi\"",
                      UserWarning, stacklevel=2)

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    exported = _component_fmus([s.type for s in scenario.components.values()
                                if s.fmu is None and s.type], fmu_dir)
    sources: dict[str, Path] = {}       # component name -> FMU file
    resources: dict[Path, str] = {}     # FMU file -> name inside resources/
    for name, spec in scenario.components.items():
        fmu = (Path(spec.fmu) if spec.fmu is not None else exported[spec.type]).resolve()
        sources[name] = fmu
        if fmu not in resources:
            entry = fmu.name
            if entry in resources.values():
                entry = f"{name}_{fmu.name}"
            resources[fmu] = entry

    ssd = ssd_xml(scenario, {n: f"resources/{resources[f]}" for n, f in sources.items()},
                  step_ns / _NS_PER_S)
    tmp = path.with_name(path.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        info = zipfile.ZipInfo(SSD_NAME, date_time=_ZIP_DATE)
        info.compress_type = zipfile.ZIP_DEFLATED
        zout.writestr(info, ssd)
        for fmu, entry in sorted(resources.items(), key=lambda item: item[1]):
            info = zipfile.ZipInfo(f"resources/{entry}", date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_STORED   # an FMU is a zip already
            zout.writestr(info, fmu.read_bytes())
    tmp.replace(path)
    return path


def _component_fmus(component_types: list[str], fmu_dir: Path | None) -> dict[str, Path]:
    """FMU files of l1fmu component types, exported into ``fmu_dir`` when missing or stale."""
    from . import fmu as _fmu

    if hasattr(_fmu, "ensure_fmus"):
        return dict(_fmu.ensure_fmus(component_types, fmu_dir))
    return {t: _fmu.fmu_for_type(t, fmu_dir) for t in dict.fromkeys(component_types)}


def _problems(scenario: Scenario) -> list[str]:
    problems = []
    if scenario.events:
        times = ", ".join(f"{ev['time']:g} s" for ev in scenario.events)
        problems.append(f"it has {len(scenario.events)} timed event(s) (at {times}); SSP has no "
                        "events (remove them, or run the scenario with l1fmu's master)")
    for name, spec in scenario.components.items():
        if spec.step_multiple != 1:
            problems.append(f"components.{name}.step_multiple = {spec.step_multiple}: libcosim's "
                            "per-FMU step sizes transfer outputs at the end of the long step, "
                            "l1fmu's master as soon as it is taken, so only step_multiple = 1 "
                            "runs the same system")
        for pname, ports, _ in _parameter_values(spec):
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


def _unit_element(units: ET.Element, defined: set[str], unit: str) -> bool:
    """Add an ``ssc:Unit`` for a unit symbol once; False when it cannot be expressed."""
    from ..fmi.model_description import base_units

    if unit in defined:
        return True
    try:
        exponents = base_units(unit)
    except ValueError:
        return False
    u = _el(units, "ssc:Unit", name=unit)
    _el(u, "ssc:BaseUnit", **{k: str(v) for k, v in exponents.items()})
    defined.add(unit)
    return True


def ssd_xml(scenario: Scenario, sources: dict[str, str], step: float) -> bytes:
    """The ``SystemStructure.ssd`` of a scenario.

    Parameters
    ----------
    scenario : Scenario
    sources : dict
        Component name → FMU path inside the package (``resources/l1fmu_rov.fmu``).
    step : float
        Communication step, s, written as libcosim's ``osp:FixedStepAlgorithm baseStepSize``.
    """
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
    for cname, spec in scenario.components.items():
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
            if port.type == "Real" and port.unit and _unit_element(units, defined, port.unit):
                attrib["unit"] = port.unit
            _el(conn, f"ssc:{port.type}", **attrib)
        if not len(connectors):
            comp.remove(connectors)
        if params:
            bindings = _el(comp, "ssd:ParameterBindings")
            binding = _el(bindings, "ssd:ParameterBinding", type="application/x-ssp-parameter-set")
            values = _el(binding, "ssd:ParameterValues")
            pset = _el(values, "ssv:ParameterSet", version="1.0", name=f"{cname}_parameters")
            plist = _el(pset, "ssv:Parameters")
            for _, ports, flat in params:
                for port, value in zip(ports, flat):
                    tag, text = _format_value(port, value)
                    _el(_el(plist, "ssv:Parameter", name=port.name), tag, value=text)
    connections = _el(system, "ssd:Connections")
    for src, src_var, dst, dst_var in scenario.connections:
        _el(connections, "ssd:Connection", startElement=src, startConnector=src_var,
            endElement=dst, endConnector=dst_var)
    if not len(connections):
        system.remove(connections)
    if defined:
        root.append(units)
    experiment = _el(root, "ssd:DefaultExperiment", startTime=repr(float(scenario.start)),
                     stopTime=repr(float(scenario.stop)))
    annotations = _el(experiment, "ssd:Annotations")
    annotation = _el(annotations, "ssc:Annotation", type=OSP_ANNOTATION)
    algorithm = _el(annotation, "osp:Algorithm")
    _el(algorithm, "osp:FixedStepAlgorithm", baseStepSize=repr(float(step)))
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def extract_ssp(path: str | Path, folder: str | Path | None = None) -> Path:
    """Unpack an SSP package (for tools that want a folder); returns the folder."""
    folder = Path(folder) if folder is not None else Path(tempfile.mkdtemp(prefix="l1fmu_ssp_"))
    with zipfile.ZipFile(path) as z:
        z.extractall(folder)
    return folder


__all__ = ["write_ssp", "ssd_xml", "step_nanoseconds", "extract_ssp", "NS", "SSD_NAME"]
