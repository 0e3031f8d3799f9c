"""The FMI 2.0 ``modelDescription.xml`` of a component, generated from its description.

Written here rather than by pythonfmu, which omits units, output dependencies, InitialUnknowns
and a stable GUID (see docs/architecture.md). The GUID is a UUID-5 of the interface (model
identifier, every variable's name, type, causality, variability, unit, start value and bounds),
so it is the same on every build and changes exactly when the interface changes.
"""

from __future__ import annotations

import hashlib
import json
import re
import uuid
import xml.etree.ElementTree as ET
from typing import Any

from .. import __version__
from ..components import Component, Variable

_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_DERIVED = {"N": {"kg": 1, "m": 1, "s": -2}, "W": {"kg": 1, "m": 2, "s": -3},
            "J": {"kg": 1, "m": 2, "s": -2}, "Hz": {"s": -1}}
_FACTOR = re.compile(r"^([A-Za-z]+)(-?\d+)?$")

LOG_CATEGORIES = {
    "logStatusWarning": "Log messages with fmi2Warning status.",
    "logStatusDiscard": "Log messages with fmi2Discard status.",
    "logStatusError": "Log messages with fmi2Error status.",
    "logStatusFatal": "Log messages with fmi2Fatal status.",
    "logAll": "Log all messages.",
}


def base_units(unit: str) -> dict[str, int]:
    """SI base-unit exponents of a unit symbol such as ``N.m``, ``rad/s2`` or ``1/s``.

    Raises
    ------
    ValueError
        For a symbol outside SI base units, N, J, W and Hz.
    """
    exponents: dict[str, int] = {}
    numerator, _, denominator = unit.partition("/")
    for part, sign in ((numerator, 1), (denominator, -1)):
        for factor in filter(None, part.split(".")):
            if factor == "1":
                continue
            match = _FACTOR.match(factor)
            if not match:
                raise ValueError(f"cannot read unit '{unit}'")
            symbol, power = match.group(1), int(match.group(2) or 1)
            parts = _DERIVED.get(symbol, {symbol: 1} if symbol in _BASE else None)
            if parts is None:
                raise ValueError(f"unknown unit symbol '{symbol}' in '{unit}'")
            for base, e in parts.items():
                exponents[base] = exponents.get(base, 0) + sign * power * e
    return {k: v for k, v in exponents.items() if v}


def interface_guid(model_identifier: str, component: type[Component]) -> str:
    """Stable GUID of a component's FMU interface, as ``{xxxxxxxx-...}``."""
    items: list[object] = [model_identifier]
    for var in component.variables():
        items.append([var.name, var.type, var.causality, var.variability, var.unit,
                      var.start_values(), list(var.shape), var.min, var.max, list(var.choices)])
    digest = hashlib.sha256(json.dumps(items, sort_keys=True, default=str).encode()).hexdigest()
    return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, f"l1fmu:{digest}")) + "}"


def _fmt(value: Any) -> str:
    return repr(float(value))


def _type_element(var: Variable, index: int) -> ET.Element:
    attrib: dict[str, str] = {}
    if var.causality != "output":
        start = var.start_values()[index] if var.type == "Real" else var.start
        if var.type == "Real":
            attrib["start"] = _fmt(start)
        elif var.type == "Boolean":
            attrib["start"] = "true" if start else "false"
        else:
            attrib["start"] = str(start)
    if var.type == "Real":
        unit = var.element_unit(index)
        if unit:
            attrib["unit"] = unit
    if var.type in ("Real", "Integer"):
        for key in ("min", "max"):
            bound = getattr(var, key)
            if bound is not None:
                attrib[key] = _fmt(bound) if var.type == "Real" else str(int(bound))
    return ET.Element(var.type, attrib)


def model_description(component: type[Component], model_identifier: str,
                      step_size: float | None = None) -> ET.Element:
    """The ``fmiModelDescription`` element of a component's co-simulation FMU.

    Parameters
    ----------
    component : Component subclass
    model_identifier : str
        FMU model identifier (file names of the binary and the FMU).
    step_size : float, optional
        DefaultExperiment step size, s (default: the component's ``default_step``).
    """
    doc = (component.__doc__ or "").strip().splitlines()
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0",
        "modelName": model_identifier,
        "guid": interface_guid(model_identifier, component),
        "description": component.summary or (doc[0] if doc else model_identifier),
        "generationTool": f"l1fmu {__version__} (pythonfmu wrapper)",
        "version": __version__,
        "variableNamingConvention": "structured",
        "numberOfEventIndicators": "0",
    })
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": model_identifier,
        "needsExecutionTool": "true",
        "canHandleVariableCommunicationStepSize": "true",
        "canInterpolateInputs": "false",
        "maxOutputDerivativeOrder": "0",
        "canRunAsynchronuously": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canNotUseMemoryManagementFunctions": "true",
        "canGetAndSetFMUstate": "true",
        "canSerializeFMUstate": "true",
        "providesDirectionalDerivative": "false",
    })
    units = sorted({u for var in component.variables() if var.type == "Real"
                    for u in ((var.unit,) if isinstance(var.unit, str) else var.unit) if u})
    if units:
        defs = ET.SubElement(root, "UnitDefinitions")
        for unit in units:
            node = ET.SubElement(defs, "Unit", {"name": unit})
            ET.SubElement(node, "BaseUnit", {k: str(v) for k, v in base_units(unit).items()})
    cats = ET.SubElement(root, "LogCategories")
    for name, text in LOG_CATEGORIES.items():
        ET.SubElement(cats, "Category", {"name": name, "description": text})
    ET.SubElement(root, "DefaultExperiment", {
        "startTime": "0.0", "stopTime": "10.0",
        "stepSize": _fmt(step_size if step_size is not None else component.default_step)})
    variables = ET.SubElement(root, "ModelVariables")
    outputs, inputs, parameters = [], [], []
    for i, s in enumerate(component.scalar_variables(), 1):
        var = s.variable
        attrib = {"name": s.name, "valueReference": str(s.value_reference),
                  "description": var.description or var.name,
                  "causality": var.causality, "variability": var.variability}
        if var.causality == "parameter":
            attrib["initial"] = "exact"
            parameters.append(i)
        elif var.causality == "output":
            attrib["initial"] = "calculated"
            outputs.append(i)
        else:
            inputs.append(i)
        node = ET.SubElement(variables, "ScalarVariable", attrib)
        node.append(_type_element(var, s.index))
    structure = ET.SubElement(root, "ModelStructure")
    if outputs:
        out_node = ET.SubElement(structure, "Outputs")
        for i in outputs:
            ET.SubElement(out_node, "Unknown", {"index": str(i), "dependencies": ""})
        init_node = ET.SubElement(structure, "InitialUnknowns")
        knowns = sorted(parameters + (inputs if component.initial_feedthrough else []))
        for i in outputs:
            ET.SubElement(init_node, "Unknown",
                          {"index": str(i), "dependencies": " ".join(map(str, knowns))})
    ET.indent(root)
    return root


def model_description_xml(component: type[Component], model_identifier: str) -> bytes:
    """``modelDescription.xml`` as UTF-8 bytes (deterministic: no date, fixed GUID)."""
    root = model_description(component, model_identifier)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"
