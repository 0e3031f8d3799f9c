"""Scenario files: reading one into a validated ``Scenario`` (``load_scenario``,
``parse_scenario``).

The data model is ``scenario_model``, the validation ``scenario_check``, writing TOML
``scenario_toml`` and building a master ``assembly``.

A scenario is a TOML file (or the same structure as a dict)::

    title = "ROV released with an initial velocity"
    connections = [
        "ref.r -> ctrl.r",
        "rov.eta -> ctrl.eta",                          # vector shorthand: every element
        "rov.[nu[1], nu[2], nu[3], nu[4], nu[5], nu[6]] -> ctrl.nu",     # listed elements
        { from = "ctrl.tau", to = "rov.tau", gain = 1.0, offset = 0.0 },  # gain * u + offset
    ]                            # units of one base unit are converted (cosim.transforms)

    [experiment]
    start = 0.0          # s
    stop = 20.0          # s
    step = 0.001         # communication step, s

    [algorithm]
    kind = "gauss-seidel"    # or "jacobi"
    order = ["rov", "ctrl"]  # optional Gauss-Seidel order

    [components.rov]
    type = "rov"             # an l1fmu component type, or: fmu = "path/to/plant.fmu"
    step_multiple = 1        # steps every k-th base step, with step k * step
    [components.rov.parameters]
    eta0 = [0, 0, 0, 0, 0, 0]

    [[events]]
    time = 5.0
    variable = "dist.amplitude"    # an input or a tunable parameter
    action = "override"            # override, bias or reset
    value = 2.0

    [record]
    variables = ["rov.eta"]        # default: every output of every component
    decimation = 10                # keep every 10th communication point

    [export]
    outputs = ["rov.eta"]          # outputs of the scenario's FMU (default: the recorded ones)

    [[metrics]]
    name = "surge"
    signal = "rov.eta[1]"
    reference = "ref.r[1]"         # a recorded variable or a number
    metrics = ["iae", "overshoot", "settling_time"]
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from ..errors import L1fmuError, Problem, ScenarioError
from ..interrupts import deferred_signals
from .scenario_check import Validator
from .scenario_model import Scenario
from .tomlpos import tomllib


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file.

    Raises
    ------
    ScenarioError
        Listing every problem found, each with its place in the file.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(str(path), [Problem("file", f"cannot read: {exc.strerror}")]) from None
    except UnicodeDecodeError as exc:
        line = path.read_bytes()[:exc.start].count(b"\n") + 1
        byte = exc.object[exc.start]
        raise ScenarioError(str(path), [Problem(f"file (line {line})",
                                                f"not UTF-8 text: byte 0x{byte:02x} "
                                                f"cannot be decoded")]) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(path), [Problem("file", f"not valid TOML: {exc}")]) from None
    return parse_scenario(data, source=str(path), text=text, base_dir=path.parent)


def parse_scenario(data: dict[str, Any], source: str = "<scenario>", text: str = "",
                   base_dir: Path | str = ".") -> Scenario:
    """Validate a scenario given as a dict (the parsed TOML).

    Parameters
    ----------
    data : dict
        The scenario structure (see the module docstring).
    source : str
        Name used in messages.
    text : str
        The TOML text ``data`` was parsed from, if any: problems then name their line in it
        (and their column, for an element of an array that shares its line with another).
    base_dir : path
        Folder that relative FMU paths are resolved against.
    """
    v = Validator(source, text, Path(base_dir))
    # validation builds components, which can make numba compile (llvmlite calls back into
    # Python through ctypes): a signal handler raising there would be printed and swallowed,
    # so a signal is only noted here and raised after validation, as Interrupted
    with deferred_signals():
        return v.run(data)


def with_parameters(scenario: Scenario, tables: dict[str, dict[str, Any]], text: str = ""
                    ) -> Scenario:
    """A validated scenario with the parameters of some of its components replaced.

    Only what parameters affect is checked again: each given component's parameter checks, as
    ``parse_scenario`` runs them. The result is the scenario ``parse_scenario`` gives for the
    scenario's dict with these tables in place (a sweep run, without parsing it again).

    Parameters
    ----------
    scenario : Scenario
        The scenario as parsed (``load_scenario``, ``parse_scenario``).
    tables : dict
        Per component name, its whole ``[components.NAME.parameters]`` table as a file gives
        it (controller sub-tables and ``nominal`` included).
    text : str
        The TOML text ``scenario`` was parsed from, if any: problems then name their line.

    Raises
    ------
    ScenarioError
        Listing every problem of the new tables, as ``parse_scenario`` lists them.
    L1fmuError
        If a name in ``tables`` is not a component of the scenario.
    """
    unknown = [name for name in tables if name not in scenario.components]
    if unknown:
        raise L1fmuError(f"{scenario.source} has no component {', '.join(unknown)} "
                         f"(known: {', '.join(scenario.components)})")
    v = Validator(scenario.source, text, scenario.base_dir)
    comps = dict(scenario.components)
    with deferred_signals():  # parameter checks build components (see parse_scenario)
        for name, spec in comps.items():
            if name in tables:
                comps[name] = replace(spec, parameters=v.parameters(spec, tables[name]))
    if v.problems:
        raise ScenarioError(scenario.source, v.problems)
    return replace(scenario, components=comps)
