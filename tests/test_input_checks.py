"""Every check a component makes on its parameters runs when the parameters are given.

A mistake in a scenario's parameters (a wrong type or shape, a table not in ascending time, an
L1 design matrix outside its bounds, inconsistent ω bounds, a BLF start outside its barriers, ...)
ends ``l1fmu run`` with exit code 2 and one ``error:`` message naming the parameter, before
anything runs: never a traceback, never exit 1 ("a run failed"). Through an FMU, where
parameters are set one by one, the same checks run at initialisation and give fmi2Error.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from fmpy.fmi1 import FMICallException

from l1fmu import components
from l1fmu.cli import main
from l1fmu.errors import ParameterError
from l1fmu.fmi.export import export, fmu_path

from fmu_helpers import close_fmu, log_capture, open_fmu, set_parameters

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def _scenario(tmp_path: Path, name: str, component: str, **values: str) -> Path:
    """A copy of ``scenarios/<name>.toml`` with ``key = value`` (TOML text) set in the
    parameter table of ``component``: a line of the same key is replaced, else one is added."""
    lines = (SCENARIOS / f"{name}.toml").read_text().splitlines()
    start = lines.index(f"[components.{component}.parameters]") + 1
    end = next((i for i in range(start, len(lines)) if lines[i].startswith("[")), len(lines))
    for key, value in values.items():
        found = [i for i in range(start, end) if lines[i].split("=")[0].strip() == key]
        if found:
            lines[found[0]] = f"{key} = {value}"
        else:
            lines.insert(start, f"{key} = {value}")
            end += 1
    path = tmp_path / f"{name}_edited.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


MISTAKES = [
    # (scenario, component, edits, the parameter the message names, a phrase of it)
    ("single_link_l1", "ref", {"step_count": "[1, 2]"}, "step_count", "expects an integer"),
    ("single_link_l1", "ref", {"step_count": "2.0"}, "step_count", "expects an integer"),
    ("single_link_l1", "ref", {"step_count": "true"}, "step_count", "expects an integer"),
    ("single_link_l1", "ctrl", {"proj_eps": '"0.1"'}, "proj_eps", "expects a number"),
    ("single_link_l1", "ctrl", {"q": '["1", "1"]'}, "q", "expects a number"),
    ("single_link_l1", "ctrl", {"q": "[true, false]"}, "q", "expects a number"),
    ("single_link_l1", "ctrl", {"K_p": "[[1.0, 2.0]]"}, "K_p", "expects 1 value(s)"),
    ("single_link_l1", "ctrl", {"k": "[[60.0]]"}, "k", "expects 1 value(s)"),
    ("single_link_l1", "ctrl", {"regressor": "1"}, "regressor", "expects a string"),
    ("single_link_l1", "ref", {"step_count": "3", "step_times": "[0, 2, 1, 0, 0, 0, 0, 0]"},
     "step_times", "must be ascending"),
    ("single_link_l1", "ctrl", {"A_m": "[0.5]"}, "A_m", "above its maximum"),   # not Hurwitz
    ("single_link_l1", "ctrl", {"K_p": "[0.0]"}, "K_p", "below its minimum"),
    ("single_link_l1", "ctrl", {"omega_min": "[3.0]"}, "omega_min[1]", "must be below"),
    ("single_link_l1", "ctrl", {"omega0": "[2.5]"}, "omega0[1]", "must lie in"),
    ("single_link_blf", "ctrl", {"mu_bounds": "[3.0, 0.3]"}, "mu_bounds", "must be increasing"),
    ("single_link_blf", "ctrl", {"e_x0": "[0.6]"}, "e_x0[1]", "outside the barrier"),
    ("single_link_blf", "ctrl", {"dv0": "[1.5]"}, "dv0 + k_x e_x0", "outside the barrier"),
    ("rov_position_blf", "ctrl", {"e_x0": "[0.5, 0.5, 1.2, 0.0, 0.36, 0.4]"}, "e_x0[3]",
     "outside the barrier"),
]


@pytest.mark.parametrize("name, component, edits, parameter, phrase", MISTAKES,
                         ids=[f"{m[0]}-{'-'.join(m[2])}-{m[4].split()[-1]}" for m in MISTAKES])
def test_a_parameter_mistake_is_an_input_error_before_anything_runs(
        tmp_path, capsys, name, component, edits, parameter, phrase):
    path = _scenario(tmp_path, name, component, **edits)
    out = tmp_path / "out"
    code = main(["run", str(path), "--engine", "direct", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    assert sum(line.startswith("error:") for line in err.splitlines()) == 1, err
    assert parameter in err and phrase in err
    assert f"components.{component}.parameters" in err
    assert not (out / "results.csv").exists() and not (out / "metrics.json").exists()


def test_the_console_script_reports_a_list_for_an_integer_without_a_traceback(tmp_path):
    path = _scenario(tmp_path, "single_link_l1", "ref", step_count="[1, 2]")
    proc = subprocess.run([str(Path(sys.executable).with_name("l1fmu")), "run", str(path),
                           "--engine", "direct", "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "'step_count' expects an integer, got [1, 2]" in proc.stderr


def test_construction_lists_every_problem_at_once():
    """Each problem with the parameter at fault, as a list (nothing splits a message); the
    construction's error lists the same problems."""
    parameters = {"proj_eps": "x", "gain": 1.0, "A_m": [0.5], "omega_min": [3.0]}
    problems = components.get("l1_1dof")().parameter_problems(parameters)
    assert [name for name, _ in problems] == ["proj_eps", "gain", "A_m", "omega_min"]
    messages = [message for _, message in problems]
    assert messages[0].startswith("'proj_eps' expects a number")
    assert messages[1].startswith("unknown variable 'gain'")
    assert messages[2] == "'A_m' = 0.5 is above its maximum -1e-09"
    assert messages[3] == "'omega_min[1]' = 3 must be below 'omega_max[1]' = 2"
    with pytest.raises(ParameterError) as info:
        components.create("l1_1dof", **parameters)
    assert str(info.value) == "l1_1dof: " + "; ".join(messages)


def test_an_inconsistency_with_a_refused_value_is_not_reported():
    """omega_min = "x" is refused, so omega_min keeps 0.5: comparing it with omega_max = 0.4
    would report a value the user did not give."""
    comp = components.create("l1_1dof")
    problems = comp.parameter_problems({"omega_min": "x", "omega_max[1]": 0.4})
    assert [name for name, _ in problems] == ["omega_min"]
    assert comp.parameter_problems({"omega_max[1]": 0.4}) == [
        ("omega_max[1]", "'omega_min[1]' = 0.5 must be below 'omega_max[1]' = 0.4")]


def test_a_value_written_directly_is_checked_at_initialisation():
    ref = components.create("reference_1", step_count=2)
    ref.v("step_times")[:2] = [1.0, 0.5]
    with pytest.raises(ParameterError, match="'step_times' must be ascending"):
        ref.initialize(0.0)
    ref.v("step_times")[:2] = [0.5, 1.0]
    ref.initialize(0.0)
    plant = components.create("single_link")
    plant.v("rk4_step")[0] = float("nan")
    with pytest.raises(ParameterError, match="'rk4_step' must be finite"):
        plant.initialize(0.0)


@pytest.fixture(scope="module")
def two_fmus(tmp_path_factory) -> Path:
    """A folder with the FMUs of reference_1 and l1_1dof."""
    folder = tmp_path_factory.mktemp("fmus")
    export(["reference_1", "l1_1dof"], folder)
    return folder


@pytest.mark.parametrize("name, parameters, needle", [
    ("reference_1", {"step_count": 3, "step_times": [0.0, 2.0, 1.0, 0, 0, 0, 0, 0]},
     "'step_times' must be ascending"),
    ("l1_1dof", {"omega_min": 3.0}, "'omega_min[1]' = 3 must be below"),
    ("l1_1dof", {"omega0": 2.5}, "must lie in [omega_min, omega_max]"),
])
def test_an_fmu_checks_parameters_set_through_fmi_at_initialisation(two_fmus, name, parameters,
                                                                     needle):
    """Set one by one through fmi2Set*, the values are checked by ExitInitializationMode,
    which returns fmi2Error with the problem in the log; the same values set consistently
    initialise."""
    cls = components.get(name)
    for good in (False, True):
        callbacks, lines = log_capture()
        fmu, unzipped = open_fmu(fmu_path(name, two_fmus), callbacks=callbacks)
        try:
            set_parameters(fmu, cls, parameters if not good else {})
            fmu.setupExperiment(startTime=0.0, stopTime=1.0)
            fmu.enterInitializationMode()
            if good:
                fmu.exitInitializationMode()
                continue
            with pytest.raises(FMICallException) as info:
                fmu.exitInitializationMode()
            assert info.value.status == 3, "fmi2Error expected"
            assert any(needle in line for line in lines), lines
        finally:
            close_fmu(fmu, unzipped)
