"""An SSP 1.0 package as a scenario: ``l1fmu run FILE.ssp``.

The package's ``SystemStructure.ssd`` is read with fmpy's SSP support (``fmpy.ssp.ssd``): its
components (FMUs inside the package) become FMU-file components, its parameter bindings their
parameters, its connections the scenario's connections. fmpy does not read the default
experiment nor annotations; those few attributes are read here:

* start and stop from ``ssd:DefaultExperiment`` (a stop is required);
* the communication step from the OSP annotation (``osp:FixedStepAlgorithm baseStepSize``),
  which ``l1fmu ssp`` writes and libcosim reads; SSP 1.0 itself has no step, so a package
  without it is refused, with that reason;
* from l1fmu's own annotation (written by ``l1fmu ssp``): the algorithm, Gauss-Seidel order,
  recorded variables and metrics, so that a package runs as the scenario it was written from.
  Without it (another tool's package) the run is Jacobi, as libcosim and Ecos run a package,
  and records every Real output.

The FMUs are extracted into a temporary folder of this process, removed when it exits (or by
the next l1fmu command, if it was killed). What SSP allows but the master cannot run (nested
systems, system-level connectors, mapping transformations on connections, parameter mappings,
FMUs outside the package) is listed as problems, every one with its place, before anything runs.

A connection's ``ssc:LinearTransformation`` becomes a connection table with its ``gain``
(factor) and ``offset``, and ``suppressUnitConversion`` its ``suppress_unit_conversion``: read
from the SSD itself, because fmpy (0.3) looks for the transformation in the ``ssd`` namespace,
not in ``ssc`` where SSP 1.0 puts it.
"""

from __future__ import annotations

import atexit
import json
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Any
from collections.abc import Callable

from .. import tempdirs
from ..errors import Problem, ScenarioError
from .scenario import parse_scenario
from .scenario_model import Scenario
from .ssp import L1FMU_ANNOTATION, NS, OSP_ANNOTATION, SSD_NAME

def _boolean(text: str) -> bool:
    return text.strip().lower() in ("true", "1")


_TYPES: dict[str, Callable[[str], Any]] = {"Real": float, "Integer": int, "String": str,
                                           "Boolean": _boolean}
"""How a parameter value written as ``ssv:<type> value="..."`` is read."""


def read_ssp(path: str | Path) -> Scenario:
    """Read an SSP 1.0 package as a validated scenario of FMU-file components.

    Parameters
    ----------
    path : path
        The ``.ssp`` file.

    Raises
    ------
    l1fmu.errors.ScenarioError
        Listing every problem with its place (the element of ``SystemStructure.ssd`` at fault),
        when the package cannot be read or asks for what the master cannot run.
    """
    from fmpy.ssp.ssd import System, read_ssd

    path = Path(path)
    problems: list[Problem] = []
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            root = ET.fromstring(zf.read(SSD_NAME))
        ssd = read_ssd(str(path), validate=False)
    except (OSError, zipfile.BadZipFile) as exc:
        raise ScenarioError(str(path), [Problem("file", f"not an SSP package: {exc}")]) from None
    except KeyError:
        raise ScenarioError(str(path), [Problem("file", f"not an SSP package: no {SSD_NAME}")]
                            ) from None
    except Exception as exc:  # lxml's or ElementTree's parse errors carry the line
        raise ScenarioError(str(path), [Problem(SSD_NAME, f"cannot be read: {exc}")]) from None

    system = ssd.system
    data: dict[str, Any] = {"title": root.get("description") or ssd.name or path.stem,
                            "components": {}, "connections": []}
    data["experiment"], data["algorithm"] = _experiment(root, problems)
    for element in system.elements:
        place = f"{SSD_NAME}: {type(element).__name__.lower()} '{element.name}'"
        if isinstance(element, System):
            problems.append(Problem(place, "nested systems cannot run in l1fmu's master"))
        elif not hasattr(element, "source"):
            problems.append(Problem(place, "signal dictionaries cannot run in l1fmu's master"))
        elif element.source not in names:
            problems.append(Problem(place, f"source '{element.source}' is not in the package "
                                           "(only FMUs inside it can run)"))
        else:
            data["components"][element.name] = {"fmu": element.source,
                                                "parameters": _parameters(element, place,
                                                                          problems)}
    raw = root.findall("ssd:System/ssd:Connections/ssd:Connection", NS)
    for c, element in zip(system.connections, raw):
        place = (f"{SSD_NAME}: connection {c.startElement}.{c.startConnector} -> "
                 f"{c.endElement}.{c.endConnector}")
        if c.startElement is None or c.endElement is None:
            problems.append(Problem(place, "system-level connectors cannot run in l1fmu's "
                                           "master: connect component to component"))
            continue
        text = f"{c.startElement}.{c.startConnector} -> {c.endElement}.{c.endConnector}"
        data["connections"].append(_transformed(text, element, place, problems))
    data.update(_l1fmu_settings(root, problems))
    if problems:
        raise ScenarioError(str(path), problems)

    folder = tempdirs.make("ssp")
    atexit.register(tempdirs.remove, folder)
    with zipfile.ZipFile(path) as zf:
        for spec in data["components"].values():
            target = folder / spec["fmu"]
            if not target.exists():
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(zf.read(spec["fmu"]))
    return parse_scenario(data, source=str(path), base_dir=folder)


def _transformed(text: str, element: ET.Element, place: str, problems: list[Problem]):
    """A connection as the scenario writes it: ``text``, or a table with the connection's
    ``ssc:LinearTransformation`` (a mapping transformation is a problem)."""
    for kind in ("Boolean", "Integer", "Enumeration"):
        if element.find(f"ssc:{kind}MappingTransformation", NS) is not None:
            problems.append(Problem(place, f"{kind}MappingTransformation cannot run in l1fmu's "
                                           "master: it connects Real variables only"))
    if element.find("ssd:LinearTransformation", NS) is not None:
        problems.append(Problem(place, "LinearTransformation in the ssd namespace is not SSP 1.0 "
                                       "(it is ssc:LinearTransformation)"))
    linear = element.find("ssc:LinearTransformation", NS)
    suppress = _boolean(element.get("suppressUnitConversion", "false"))
    if linear is None and not suppress:
        return text
    left, _, right = text.partition(" -> ")
    entry: dict[str, Any] = {"from": left, "to": right, "suppress_unit_conversion": suppress}
    for key, attribute, default in (("gain", "factor", "1"), ("offset", "offset", "0")):
        value = default if linear is None else linear.get(attribute, default)
        try:
            entry[key] = float(value)
        except ValueError:
            problems.append(Problem(place, f"LinearTransformation {attribute} is not a number: "
                                           f"{value!r}"))
    return entry


def _experiment(root: ET.Element, problems: list[Problem]) -> tuple[dict, dict]:
    """``[experiment]`` (start, stop, step) and the default ``[algorithm]`` of a package."""
    experiment = root.find("ssd:DefaultExperiment", NS)
    place = f"{SSD_NAME}: DefaultExperiment"
    if experiment is None or experiment.get("stopTime") is None:
        problems.append(Problem(place, "the package gives no stop time (stopTime)"))
        return {}, {}
    out: dict[str, Any] = {}
    for key, attribute in (("start", "startTime"), ("stop", "stopTime")):
        try:
            out[key] = float(experiment.get(attribute, "0"))
        except ValueError:
            problems.append(Problem(place, f"{attribute} is not a number: "
                                           f"{experiment.get(attribute)!r}"))
    annotation = experiment.find(f"ssd:Annotations/ssc:Annotation[@type='{OSP_ANNOTATION}']", NS)
    fixed = None if annotation is None else annotation.find(
        "osp:Algorithm/osp:FixedStepAlgorithm", NS)
    step = None if fixed is None else fixed.get("baseStepSize")
    if step is None:
        problems.append(Problem(place, "the package gives no communication step: SSP 1.0 has "
                                       "none; l1fmu reads the OSP annotation's "
                                       "FixedStepAlgorithm baseStepSize (as libcosim does)"))
    else:
        try:
            out["step"] = float(step)
        except ValueError:
            problems.append(Problem(place, f"baseStepSize is not a number: {step!r}"))
    return out, {"kind": "jacobi"}


def _parameters(component, place: str, problems: list[Problem]) -> dict[str, Any]:
    """The values of a component's parameter bindings, in the types they are written in."""
    values: dict[str, Any] = {}
    for binding in component.parameterBindings:
        if binding.parameterMapping:
            problems.append(Problem(place, "parameter mappings cannot run in l1fmu's master"))
        for parameter_set in binding.parameterValues:
            for p in parameter_set.parameters:
                convert = _TYPES.get(p.type)
                if convert is None:
                    problems.append(Problem(f"{place}, parameter '{p.name}'",
                                            f"{p.type} values cannot be bound"))
                    continue
                try:
                    values[p.name] = convert(p.value)
                except (TypeError, ValueError):
                    problems.append(Problem(f"{place}, parameter '{p.name}'",
                                            f"not a {p.type} value: {p.value!r}"))
    return values


def _l1fmu_settings(root: ET.Element, problems: list[Problem]) -> dict[str, Any]:
    """Algorithm, order, record and metrics from l1fmu's annotation, when the package has it."""
    found = root.find(f"ssd:DefaultExperiment/ssd:Annotations/ssc:Annotation"
                      f"[@type='{L1FMU_ANNOTATION}']/l1fmu:Settings", NS)
    if found is None:
        return {}
    try:
        settings = json.loads(found.text or "")
    except ValueError as exc:
        problems.append(Problem(f"{SSD_NAME}: annotation {L1FMU_ANNOTATION}",
                                f"not the JSON l1fmu writes: {exc}"))
        return {}
    return {key: settings[key] for key in ("algorithm", "record", "metrics") if key in settings}
