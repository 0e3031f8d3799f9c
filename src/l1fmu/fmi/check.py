"""``l1fmu check``: conformance checks for any FMI 2.0 co-simulation FMU (ours or third-party).

Runs fmpy's validation (the FMI 2 XSD, variable names, model structure, start values,
causality/variability combinations, units) and adds the checks of docs/architecture.md's FMI
checklist that fmpy leaves out.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

from fmpy import read_model_description
from fmpy.validation import validate_fmu


def check_fmu(path: str | Path) -> list[str]:
    """Every conformance problem found in an FMU, as one message each (empty: conformant).

    Parameters
    ----------
    path : path
        The ``.fmu`` file.
    """
    path = Path(path)
    if not path.is_file():
        return [f"no such file: {path}"]
    if not zipfile.is_zipfile(path):
        return [f"{path} is not an FMU: an FMU is a zip archive"]
    problems = list(validate_fmu(str(path)))
    if problems:
        return problems
    md = read_model_description(str(path))
    if md.coSimulation is None:
        problems.append("no CoSimulation element: not a co-simulation FMU")
        return problems
    cs = md.coSimulation
    if cs.canSerializeFMUstate and not cs.canGetAndSetFMUstate:
        problems.append("canSerializeFMUstate is true but canGetAndSetFMUstate is false (§4.3.1)")
    if md.defaultExperiment is None:
        problems.append("no DefaultExperiment")
    listed = {u.variable.name for u in md.outputs}
    initial = {u.variable.name for u in md.initialUnknowns}
    defined = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        if not v.description:
            problems.append(f"variable {v.name} has no description")
        if v.causality == "output":
            if v.name not in listed:
                problems.append(f"output {v.name} is missing from ModelStructure/Outputs")
            if v.initial in (None, "approx", "calculated") and v.name not in initial:
                problems.append(f"output {v.name} is missing from ModelStructure/InitialUnknowns")
        if v.unit and v.unit not in defined:
            problems.append(f"variable {v.name}: unit '{v.unit}' has no UnitDefinition")
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
    if cs.needsExecutionTool and "documentation/externalDependencies.txt" not in names:
        problems.append("needsExecutionTool is true but documentation/externalDependencies.txt "
                        "is missing (§2.3)")
    if not any(n.startswith("binaries/") and n.endswith(f"/{cs.modelIdentifier}.so") for n in names) \
            and not any(n.startswith("sources/") for n in names):
        problems.append(f"no Linux binary binaries/linux64/{cs.modelIdentifier}.so and no sources")
    return problems
