"""``l1fmu check``: conformance of any FMI 2.0 or 3.0 FMU (ours or third-party), each checked
by the rules of the version its ``fmiVersion`` names.

Findings come in three kinds:

* **problems**: what the standard requires. The schema of the version and fmpy's checks of
  names, start values, causality/variability/initial combinations and units; the model
  structure (every output in ``Outputs``, the initial unknowns the standard lists, FMI 3
  aliases being no variables of their own); the FMU-state capability flags; binaries or
  sources at all; and every binary for this platform loads in a separate process, exports the
  functions of each interface type the FMU declares and reports the FMI version of the file.
* **warnings**: what the standard recommends: a description on every variable, a
  ``DefaultExperiment``, ``documentation/externalDependencies`` for an FMU that needs an
  execution tool.
* **notes**: facts that are no conformance matter: no co-simulation interface (the FMU cannot be
  a component of a scenario), binaries for other platforms (not loaded here), sources.
"""

from __future__ import annotations

import json
import platform
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fmpy import read_model_description
from fmpy.model_description import ValidationError

from .. import tempdirs

_FMI2_COMMON = (
    "fmi2GetTypesPlatform fmi2GetVersion fmi2SetDebugLogging fmi2Instantiate fmi2FreeInstance "
    "fmi2SetupExperiment fmi2EnterInitializationMode fmi2ExitInitializationMode fmi2Terminate "
    "fmi2Reset fmi2GetReal fmi2GetInteger fmi2GetBoolean fmi2GetString fmi2SetReal "
    "fmi2SetInteger fmi2SetBoolean fmi2SetString fmi2GetFMUstate fmi2SetFMUstate "
    "fmi2FreeFMUstate fmi2SerializedFMUstateSize fmi2SerializeFMUstate fmi2DeSerializeFMUstate "
    "fmi2GetDirectionalDerivative").split()
_FMI3_COMMON = (
    "fmi3GetVersion fmi3SetDebugLogging fmi3FreeInstance fmi3EnterInitializationMode "
    "fmi3ExitInitializationMode fmi3EnterEventMode fmi3Terminate fmi3Reset "
    + " ".join(f"fmi3{op}{t}" for op in ("Get", "Set") for t in (
        "Float32", "Float64", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64",
        "UInt64", "Boolean", "String", "Binary", "Clock"))
    + " fmi3GetNumberOfVariableDependencies fmi3GetVariableDependencies fmi3GetFMUState "
    "fmi3SetFMUState fmi3FreeFMUState fmi3SerializedFMUStateSize fmi3SerializeFMUState "
    "fmi3DeserializeFMUState fmi3GetDirectionalDerivative fmi3GetAdjointDerivative "
    "fmi3EnterConfigurationMode fmi3ExitConfigurationMode fmi3GetIntervalDecimal "
    "fmi3GetIntervalFraction fmi3GetShiftDecimal fmi3GetShiftFraction fmi3SetIntervalDecimal "
    "fmi3SetIntervalFraction fmi3SetShiftDecimal fmi3SetShiftFraction "
    "fmi3EvaluateDiscreteStates fmi3UpdateDiscreteStates").split()
FUNCTIONS = {
    ("2", "coSimulation"): _FMI2_COMMON + (
        "fmi2SetRealInputDerivatives fmi2GetRealOutputDerivatives fmi2DoStep fmi2CancelStep "
        "fmi2GetStatus fmi2GetRealStatus fmi2GetIntegerStatus fmi2GetBooleanStatus "
        "fmi2GetStringStatus").split(),
    ("2", "modelExchange"): _FMI2_COMMON + (
        "fmi2EnterEventMode fmi2NewDiscreteStates fmi2EnterContinuousTimeMode "
        "fmi2CompletedIntegratorStep fmi2SetTime fmi2SetContinuousStates fmi2GetDerivatives "
        "fmi2GetEventIndicators fmi2GetContinuousStates "
        "fmi2GetNominalsOfContinuousStates").split(),
    ("3", "coSimulation"): _FMI3_COMMON + (
        "fmi3InstantiateCoSimulation fmi3EnterStepMode fmi3GetOutputDerivatives "
        "fmi3DoStep").split(),
    ("3", "modelExchange"): _FMI3_COMMON + (
        "fmi3InstantiateModelExchange fmi3EnterContinuousTimeMode fmi3CompletedIntegratorStep "
        "fmi3SetTime fmi3SetContinuousStates fmi3GetContinuousStateDerivatives "
        "fmi3GetEventIndicators fmi3GetContinuousStates fmi3GetNominalsOfContinuousStates "
        "fmi3GetNumberOfEventIndicators fmi3GetNumberOfContinuousStates").split(),
    ("3", "scheduledExecution"): _FMI3_COMMON + (
        "fmi3InstantiateScheduledExecution fmi3ActivateModelPartition").split(),
}
"""The functions a binary must export, per FMI major version and interface type."""

INTERFACES = {"coSimulation": "co-simulation", "modelExchange": "model exchange",
              "scheduledExecution": "scheduled execution"}
PLATFORM = {"2": "linux64", "3": "x86_64-linux"}
"""The binaries folder of this machine (Linux x86-64), per FMI major version."""
LOAD_TIMEOUT_S = 60.0

_PROBE = r"""
import ctypes, json, sys
path, version_function, names = sys.argv[1], sys.argv[2], sys.argv[3].split()
try:
    lib = ctypes.CDLL(path)
except OSError as exc:
    print(json.dumps({"error": str(exc)}))
    sys.exit(0)
missing = [name for name in names if not hasattr(lib, name)]
version = None
if version_function not in missing:
    get_version = getattr(lib, version_function)
    get_version.restype, get_version.argtypes = ctypes.c_char_p, []
    version = (get_version() or b"").decode(errors="replace")
print(json.dumps({"missing": missing, "version": version}))
"""
"""Run in a child process: load a binary, list the missing functions, read its FMI version."""


@dataclass
class Findings:
    """What ``check_fmu`` found in one FMU.

    Attributes
    ----------
    path : Path
    fmi_version : str or None
        The ``fmiVersion`` of its model description, if it could be read.
    problems, warnings, notes : list of str
        One message each: what the standard requires, what it recommends, information.
    """

    path: Path
    fmi_version: str | None = None
    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """``ok`` or the number of problems, the number of warnings, and the FMI version."""
        head = "ok" if not self.problems else f"{len(self.problems)} problem(s)"
        if self.warnings:
            head += f", {len(self.warnings)} warning(s)"
        return head + (f" (FMI {self.fmi_version})" if self.fmi_version else "")


def check_fmu(path: str | Path) -> Findings:
    """Check an FMU by the rules of its own FMI version (see the module docstring).

    Parameters
    ----------
    path : path
        The ``.fmu`` file.
    """
    found = Findings(Path(path))
    path = found.path
    if not path.is_file():
        found.problems.append(f"no such file: {path}")
        return found
    if not zipfile.is_zipfile(path):
        found.problems.append(f"{path} is not an FMU: an FMU is a zip archive")
        return found
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
        try:
            root = ET.fromstring(zf.read("modelDescription.xml"))
        except KeyError:
            found.problems.append("no modelDescription.xml at the root of the archive")
            return found
        except ET.ParseError as exc:
            found.problems.append(f"modelDescription.xml is not well-formed XML: {exc}")
            return found
    version = found.fmi_version = root.get("fmiVersion")
    major = "2" if version == "2.0" else "3" if version and version.startswith("3.") else None
    if major is None:
        found.problems.append(f"fmiVersion {version!r}: l1fmu check knows FMI 2.0 and 3.0")
        return found
    found.problems += [f"the file path {n!r} contains a backslash" for n in names if "\\" in n]
    try:  # the schema of the version, names, start values, combinations, units
        read_model_description(str(path), validate=True, validate_variable_names=True)
    except ValidationError as exc:
        found.problems += list(exc.problems)
    except Exception as exc:  # fmpy's own parsing errors
        found.problems.append(f"modelDescription.xml cannot be read: {exc!r}")
        return found
    try:
        md = read_model_description(str(path), validate=False)
    except Exception:  # not even readable past its schema problems, already listed
        return found
    _model_structure(md, found)
    interfaces: dict[str, Any] = {}  # the interface types the FMU declares (fmpy's objects)
    for kind in INTERFACES:
        interface = getattr(md, kind, None)
        if interface is not None:
            interfaces[kind] = interface
    if "coSimulation" not in interfaces:
        present = ", ".join(INTERFACES[k] for k in interfaces) or "none"
        found.notes.append(f"no co-simulation interface (it has: {present}): it cannot be a "
                           "component of an l1fmu scenario")
    for kind, interface in interfaces.items():
        if interface.canSerializeFMUstate and not interface.canGetAndSetFMUstate:
            found.problems.append(f"{INTERFACES[kind]}: canSerializeFMUstate is true but "
                                  "canGetAndSetFMUstate is false")
    if md.defaultExperiment is None:
        found.warnings.append("no DefaultExperiment")
    undescribed = [v.name for v in md.modelVariables if v.alias is None and not v.description]
    if undescribed:
        shown = ", ".join(undescribed[:8]) + (" ..." if len(undescribed) > 8 else "")
        found.warnings.append(f"{len(undescribed)} variable(s) without a description: {shown}")
    documented = {f"documentation/externalDependencies.{ext}" for ext in ("txt", "html")} & names
    if any(i.needsExecutionTool for i in interfaces.values()) and not documented:
        found.warnings.append("needsExecutionTool is true but documentation/"
                              "externalDependencies.txt (or .html) is missing: nothing says "
                              "what the FMU needs to run")
    _binaries(path, names, major, interfaces, found)
    return found


def _model_structure(md, found: Findings) -> None:
    """Outputs, initial unknowns and their dependencies as the standard lists them (FMI 3
    aliases are no variables of their own; fmpy 0.3.32 counts them as outputs that must be
    initial unknowns)."""
    variables = [v for v in md.modelVariables if v.alias is None]
    outputs = {v.name for v in variables if v.causality == "output"}
    listed = [u.variable.name for u in md.outputs]
    for name in sorted(outputs - set(listed)):
        found.problems.append(f"output {name} is missing from the ModelStructure outputs")
    for name in sorted(set(listed) - outputs):
        found.problems.append(f"ModelStructure lists {name} as an output, but it is not one")
    expected = {v.name for v in variables if v.causality == "calculatedParameter" or (
        v.causality == "output" and v.initial in ("approx", "calculated") and not v.clocks)}
    for unknown in md.derivatives:
        for v in (unknown.variable.derivative, unknown.variable):
            if v is not None and v.initial in ("approx", "calculated"):
                expected.add(v.name)
    initial = {u.variable.name for u in md.initialUnknowns}
    for kind, unknowns in (("output", md.outputs), ("derivative", md.derivatives),
                           ("initial unknown", md.initialUnknowns)):
        for u in unknowns:
            if u.dependenciesKind is not None and (
                    u.dependencies is None or len(u.dependencies) != len(u.dependenciesKind)):
                found.problems.append(f"the {kind} {u.variable.name} (line {u.sourceline}): "
                                      "dependenciesKind does not match dependencies")
    for name in sorted(expected - initial):
        found.problems.append(f"{name} is missing from the ModelStructure initial unknowns")
    for name in sorted(initial - expected):
        found.problems.append(f"ModelStructure lists {name} as an initial unknown, which the "
                              "standard does not allow")


def _binaries(path: Path, names: set[str], major: str, interfaces: dict[str, Any],
              found: Findings) -> None:
    """Binaries (and sources) present; each one for this platform loaded in a child process."""
    platforms = sorted({n.split("/")[1] for n in names
                        if n.startswith("binaries/") and n.count("/") >= 2 and not n.endswith("/")})
    sources = any(n.startswith("sources/") and not n.endswith("/") for n in names)
    if not platforms and not sources:
        found.problems.append("no binaries and no sources: nothing can run this FMU")
        return
    here = PLATFORM[major] if sys.platform.startswith("linux") and \
        platform.machine() in ("x86_64", "AMD64") else None
    others = [p for p in platforms if p != here]
    if others:
        found.notes.append(f"binaries for {', '.join(others)} are not loaded on this machine")
    if sources:
        found.notes.append("ships sources (l1fmu does not compile them)")
    if here is None:
        found.notes.append("binaries are only loaded on Linux x86-64")
        return
    needed: dict[str, list[str]] = {}
    for kind, interface in interfaces.items():
        needed.setdefault(interface.modelIdentifier, []).extend(FUNCTIONS[(major, kind)])
    folder = tempdirs.make("check")
    try:
        for identifier, functions in needed.items():
            member = f"binaries/{here}/{identifier}.so"
            if member not in names:
                found.notes.append(f"no binary for this platform ({member}): it cannot run here")
                continue
            with zipfile.ZipFile(path) as zf:
                library = Path(zf.extract(member, folder))
            problem = _load_problem(library, major, list(dict.fromkeys(functions)))
            if problem:
                found.problems.append(f"{member}: {problem}")
    finally:
        tempdirs.remove(folder)


def _load_problem(library: Path, major: str, functions: list[str]) -> str | None:
    """What is wrong with a binary when loaded in a fresh process, or None."""
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE, str(library), f"fmi{major}GetVersion",
                               " ".join(functions)], capture_output=True, text=True,
                              timeout=LOAD_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return f"loading it did not finish within {LOAD_TIMEOUT_S:.0f} s"
    if proc.returncode != 0:
        code = proc.returncode
        how = f"signal {-code}" if code < 0 else f"exit code {code}"
        return f"loading it ended the process ({how})"
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    if "error" in result:
        return f"cannot be loaded: {result['error'].replace(str(library), library.name)}"
    if result["missing"]:
        shown = ", ".join(result["missing"][:6])
        more = f" and {len(result['missing']) - 6} more" if len(result["missing"]) > 6 else ""
        return f"does not export {shown}{more}"
    version = result["version"]
    if not (version == "2.0" if major == "2" else str(version).startswith("3.")):
        return f"fmi{major}GetVersion returns {version!r}, not the FMU's FMI version"
    return None
