"""A third-party plant FMU (plain C, its own variable names) in l1fmu scenarios: conformance,
closed loop with our exported BLF controller FMU, failures mid-run (in-process and through the
CLI) and scenario errors on FMU components.

The plant is tests/fixtures/c_plant (a rotary stage J φ̈ = torque − b φ̇ − k sin φ), built by
tests/c_plant.py with the system C compiler.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
import sys
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import l1fmu.cosim.fmu as fmu_module
from c_plant import (DELTA_EV, DELTA_EX, FAIL_AT, FAILURES, STEP, H, build_c_plant,
                     stage_scenario)
from check_fmus import gain3_library, stage_files, variant, with_typed_variables
from l1fmu.cli import main
from l1fmu.cosim.fmu import FmuSlave
from l1fmu.cosim.master import SimulationFailed
from l1fmu.cosim.tomlpos import tomllib
from l1fmu.cosim.scenario import load_scenario, parse_scenario, with_parameters
from l1fmu.cosim.scenario_toml import to_toml
from l1fmu.errors import ScenarioError
from l1fmu.fmi.check import check_fmu
from l1fmu.runner import simulate

PYTHONFMU_PLANT = Path(__file__).parent / "fixtures" / "pythonfmu_plant" / "lag_stage.py"


@pytest.fixture(scope="session")
def c_plant(tmp_path_factory) -> Path:
    """The rotary-stage FMU compiled from C, once per session."""
    return build_c_plant(tmp_path_factory.mktemp("c_plant"))


@pytest.fixture(scope="session")
def pythonfmu_plant(tmp_path_factory) -> Path:
    """A pythonfmu FMU that is not ours (tests/fixtures/pythonfmu_plant), built by
    ``pythonfmu build``: pythonfmu's own binary, no l1fmu layer."""
    out = tmp_path_factory.mktemp("pythonfmu_plant")
    subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(PYTHONFMU_PLANT),
                    "-d", str(out)], check=True, capture_output=True, timeout=120)
    return out / "LagStage.fmu"


def _track_slaves(monkeypatch) -> tuple[list[FmuSlave], list[str]]:
    """Record every FmuSlave created and every folder its FMU was extracted to."""
    slaves: list[FmuSlave] = []
    folders: list[str] = []
    real_extract, real_init = fmu_module.extract, FmuSlave.__init__

    def extract(*args, **kwargs):
        folders.append(real_extract(*args, **kwargs))
        return folders[-1]

    def init(self, *args, **kwargs):
        slaves.append(self)
        real_init(self, *args, **kwargs)

    monkeypatch.setattr(fmu_module, "extract", extract)
    monkeypatch.setattr(FmuSlave, "__init__", init)
    return slaves, folders


def _assert_all_closed(slaves: list[FmuSlave], folders: list[str]) -> None:
    assert slaves and len(folders) == len(slaves)
    for slave in slaves:
        assert slave._unzipped is None and slave._fmu is None and not slave._instantiated
    assert not [f for f in folders if os.path.exists(f)]


# ---- the FMU itself ---------------------------------------------------------------------------
def test_c_plant_is_conformant_and_contains_no_python(c_plant):
    found = check_fmu(c_plant)
    assert (found.problems, found.warnings, found.notes) == ([], [], [])
    with zipfile.ZipFile(c_plant) as zf:
        names = zf.namelist()
        library = zf.read("binaries/linux64/rotary_stage.so")
    assert sorted(names) == ["binaries/linux64/rotary_stage.so", "modelDescription.xml"]
    assert not any(n.endswith((".py", ".pyc")) for n in names)
    assert b"libpython" not in library and b"Py_Initialize" not in library


def test_c_plant_integrates_the_stage_equation(c_plant):
    """Open loop under a constant torque: RK4 with sub-steps of at most 1e-4 s agrees with a
    tight reference solution, and one long step equals many short ones."""
    from scipy.integrate import solve_ivp

    J, b, k, torque, angle0, T = 2.0, 0.8, 1.5, 1.0, 0.2, 2.0

    def run(h: float) -> np.ndarray:
        slave = FmuSlave("plant", c_plant)
        try:
            slave.set_start({"J": J, "b": b, "k": k, "angle0": angle0})
            slave.enter_initialization(0.0, T)
            slave.set_real(np.array([0]), np.array([torque]))
            slave.exit_initialization()
            n = int(round(T / h))
            for i in range(n):
                slave.do_step(i * h, h)
            return slave.get_real(np.array([1, 2])).copy()
        finally:
            slave.close()

    exact = solve_ivp(lambda t, x: [x[1], (torque - b * x[1] - k * math.sin(x[0])) / J],
                      (0.0, T), [angle0, 0.0], method="DOP853", rtol=1e-13, atol=1e-13).y[:, -1]
    np.testing.assert_allclose(run(H), exact, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(run(0.1), run(1e-4))   # 0.1 s = 1000 sub-steps of 1e-4 s
    assert abs(exact[0] - angle0) > 0.1, "the comparison must see the stage move"


# ---- closed loop with our controller FMU --------------------------------------------------------
def test_blf_controller_fmu_positions_the_c_plant_within_its_barriers(c_plant, fmu_dir,
                                                                      monkeypatch):
    slaves, folders = _track_slaves(monkeypatch)
    scenario = parse_scenario(stage_scenario(c_plant, stop=12.0))
    result = simulate(scenario, engine="fmi", fmu_dir=fmu_dir)
    assert {type(s).__name__ for s in slaves} == {"FmuSlave"} and len(slaves) == 3
    _assert_all_closed(slaves, folders)

    t, angle = result.time, result["plant.angle"]
    e_x, e_v = result["ctrl.e_x[1]"], result["ctrl.e_v[1]"]
    assert np.isfinite(result.data).all()
    # BLF constraints at every communication point: |e_x| < Δe_x, |e_v| < Δe_v
    assert np.abs(e_x).max() < DELTA_EX and np.abs(e_v).max() < DELTA_EV
    usage_x, usage_v = result["ctrl.barrier_usage_x[1]"], result["ctrl.barrier_usage_v[1]"]
    np.testing.assert_allclose(usage_x, np.abs(e_x) / DELTA_EX, rtol=1e-12)
    assert 0.79 < usage_x.max() < 1.0, "the barrier starts 80 % used (e_x0 = 0.4 of 0.5 rad)"
    assert usage_v.max() < 1.0
    assert result["ctrl.violation"].max() == 0.0
    # convergence to the set-point (measured: 2.8e-4 rad after 8 s, 5e-6 rad at 12 s)
    assert np.abs(angle[t >= 8.0] - STEP).max() < 1e-3
    assert abs(angle[-1] - STEP) < 1e-4
    assert abs(result["plant.rate"][-1]) < 1e-3
    assert angle.max() < STEP * 1.02, "at most 2 % overshoot"


# ---- failures mid-run --------------------------------------------------------------------------
@pytest.mark.parametrize("mode", sorted(FAILURES))
def test_a_failing_plant_stops_the_run_with_partial_results(c_plant, fmu_dir, monkeypatch, mode):
    call, status, when = FAILURES[mode]
    slaves, folders = _track_slaves(monkeypatch)
    scenario = parse_scenario(stage_scenario(c_plant, stop=1.0,
                                        plant_parameters={"fail_at": FAIL_AT, "fail_mode": mode}))
    with pytest.raises(SimulationFailed) as info:
        simulate(scenario, engine="fmi", fmu_dir=fmu_dir)
    err = info.value.error
    assert (err.component, err.call, err.status) == ("plant", call, status)
    assert err.time == pytest.approx(float(when), abs=1e-9)
    text = str(info.value)
    assert text.startswith(f"component 'plant' failed in {call} at t = {when} s: {status}")
    if mode == 4:
        assert "angle is not finite" in text

    result = info.value.result
    assert result.time[0] == 0.0 and result.time[-1] == pytest.approx(FAIL_AT, abs=1e-9)
    assert len(result.time) == round(FAIL_AT / H) + 1
    finite = np.isfinite(result.data)
    assert finite[:, [c != "plant.angle" for c in result.columns]].all()
    assert finite.all(), "the NaN is caught before it is recorded"
    assert result["plant.angle"][-1] > 0.05, "the stage was moving before the failure"
    _assert_all_closed(slaves, folders)


@pytest.mark.parametrize("mode", sorted(FAILURES))
def test_the_failure_message_carries_the_plants_own_log_line(c_plant, fmu_dir, mode):
    scenario = parse_scenario(stage_scenario(c_plant, stop=1.0,
                                        plant_parameters={"fail_at": FAIL_AT, "fail_mode": mode}))
    with pytest.raises(SimulationFailed) as info:
        simulate(scenario, engine="fmi", fmu_dir=fmu_dir)
    label = {1: "Discard", 2: "Error", 3: "Fatal", 4: "Warning"}[mode]
    assert (f"FMU log: [{label}] logStatus{label}: rotary_stage: injected failure "
            f"(fail_mode {mode}") in str(info.value)


@pytest.mark.parametrize("mode", sorted(FAILURES))
def test_the_cli_reports_a_failing_plant_and_writes_the_results_so_far(c_plant, fmu_dir,
                                                                        tmp_path, mode):
    call, status, when = FAILURES[mode]
    path = tmp_path / "stage.toml"
    path.write_text(to_toml(stage_scenario(c_plant, stop=1.0,
                                       plant_parameters={"fail_at": FAIL_AT, "fail_mode": mode})))
    out, tmp = tmp_path / "out", tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp)}   # where fmpy extracts the FMUs
    proc = subprocess.run([sys.executable, "-m", "l1fmu.cli", "run", str(path), "--out", str(out),
                           "--engine", "fmi", "--fmu-dir", str(fmu_dir)],
                          capture_output=True, text=True, env=env, timeout=120)
    assert f"component 'plant' failed in {call} at t = {when} s: {status}" in proc.stderr
    assert f"results up to t = 0.5 s are in {out / 'results.csv'}" in proc.stderr
    assert "Traceback" not in proc.stderr
    with open(out / "results.csv") as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(out / "results.csv", delimiter=",", skiprows=1)
    assert header[:4] == ["time", "ref.r[1]", "plant.angle", "plant.rate"]
    assert data[0, 0] == 0.0 and data[-1, 0] == pytest.approx(FAIL_AT, abs=1e-9)
    assert data.shape == (round(FAIL_AT / H) + 1, len(header)) and np.isfinite(data).all()
    assert json.loads((out / "metrics.json").read_text()) == {}
    assert list(tmp.iterdir()) == [], "every FMU extraction folder is removed"
    assert proc.returncode == 1, proc.stderr


# ---- scenario errors on FMU components ---------------------------------------------------------
def test_wiring_mistakes_with_an_fmu_are_all_reported_with_their_place(c_plant, tmp_path):
    data = stage_scenario(c_plant, stop=1.0)
    data["connections"] += ["plant.angle -> ctrl.tau",    # output to output
                            "plant.angel -> ctrl.eta",    # no such FMU variable
                            "plant.rate -> ctrl.eta"]     # rad/s into rad
    expected = [
        ("connections[5]", "ctrl.tau[1] is an output, not an input"),
        ("connections[6]", "component 'plant' has no variable 'angel'"),
        ("connections[7]", "unit mismatch: plant.rate is in rad/s, ctrl.eta[1] in rad: they "
                           "cannot be converted: different base units (rad/s and rad)"),
    ]
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, source="wiring")
    assert [(p.place, p.message) for p in info.value.problems] == expected

    path = tmp_path / "wiring.toml"
    path.write_text(to_toml(data))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    problems = info.value.problems
    assert [p.message for p in problems] == [m for _, m in expected]
    lines = path.read_text().splitlines()
    for problem, (place, _), text in zip(problems, expected, data["connections"][4:]):
        assert problem.place.startswith(place + " (line ")
        assert text in lines[int(problem.place.split("line ")[1].rstrip(")")) - 1]


# ---- typed values of FMU variables -------------------------------------------------------------
@pytest.fixture(scope="module")
def typed_plant(tmp_path_factory) -> Path:
    """The rotary stage declaring a Boolean, a String and an Enumeration parameter too."""
    folder = tmp_path_factory.mktemp("typed")
    return variant(stage_files(folder), folder / "typed.fmu", with_typed_variables)


TYPE_MISTAKES = {  # parameter: (value, message)
    "fail_mode": ("abc", "fail_mode is an Integer: it needs an integer, got 'abc'"),
    "J": ("heavy", "J is a Real: it needs a finite number, got 'heavy'"),
    "b": (-0.5, "b = -0.5 is below its minimum 0"),
    "verbose": (3, "verbose is a Boolean: it needs true or false, got 3"),
    "label": (5, "label is a String: it needs a string, got 5"),
    "mode": ("fast",
             "mode is an Enumeration (Mode): 'fast' is none of its items (1 hold, 2 track)"),
}


def test_every_type_mistake_in_fmu_parameters_is_reported_with_its_place(typed_plant, tmp_path):
    """Before: 'abc' for an Integer ended in a traceback, a string for a Real went through."""
    data = stage_scenario(typed_plant, stop=1.0,
                          plant_parameters={k: v for k, (v, _) in TYPE_MISTAKES.items()})
    data["events"] = [{"time": 0.5, "variable": "plant.torque", "action": "override",
                       "value": 50.0}]
    path = tmp_path / "typed.toml"
    path.write_text(to_toml(data))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    lines = path.read_text().splitlines()
    got = {}
    for problem in info.value.problems:
        place, line = problem.place.split(" (line ")
        got[place] = problem.message
        key = place.rsplit(".", 1)[1]
        assert lines[int(line.rstrip(")")) - 1].startswith(f"{key} = ")
    assert got == {**{f"components.plant.parameters.{k}": m for k, (_, m) in TYPE_MISTAKES.items()},
                   "events[1].value": "torque = 50.0 is above its maximum 10"}


def test_fmu_parameters_replaced_in_a_parsed_scenario_are_checked_as_a_parse_checks_them(
        typed_plant, tmp_path):
    """with_parameters (a sweep run) on an FMU-file component: the same problems, text and
    lines as parse_scenario of the dict with the new table; a good table is taken as given."""
    path = tmp_path / "typed_ok.toml"
    path.write_text(to_toml(stage_scenario(typed_plant, stop=1.0)))
    text = path.read_text()
    data = tomllib.loads(text)
    base = parse_scenario(data, str(path), text, tmp_path)
    table = {**data["components"]["plant"].get("parameters", {}),
             **{k: v for k, (v, _) in TYPE_MISTAKES.items()}}
    data["components"]["plant"]["parameters"] = table
    with pytest.raises(ScenarioError) as parsed:
        parse_scenario(data, str(path), text, tmp_path)
    with pytest.raises(ScenarioError) as replaced:
        with_parameters(base, {"plant": table}, text)
    assert len(replaced.value.problems) == len(TYPE_MISTAKES)
    assert str(replaced.value) == str(parsed.value)
    good = {"J": 0.02, "mode": "track"}
    assert with_parameters(base, {"plant": good}).components["plant"].parameters == good


@pytest.mark.parametrize("value, message", [
    (2.7, "fail_mode is an Integer: it needs an integer, got 2.7"),
    (7, "fail_mode = 7 is above its maximum 4"),
    (True, "fail_mode is an Integer: it needs an integer, got True"),
    (2**31, "fail_mode is an Integer: 2147483648 is outside the 32-bit range"),
    ([1, 2], "needs one value or a list of 1 (one per element), got a list of 2"),
    ([2.5], "fail_mode is an Integer: it needs an integer, got 2.5"),
])
def test_no_integer_is_truncated_or_taken_from_another_type(typed_plant, value, message):
    data = stage_scenario(typed_plant, stop=1.0, plant_parameters={"fail_mode": value})
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    element = "[1]" if value == [2.5] else ""   # a list's wrong element is placed at itself
    assert [(p.place, p.message) for p in info.value.problems] == [
        (f"components.plant.parameters.fail_mode{element}", message)]


def test_enumeration_items_are_accepted_by_name_and_by_value(typed_plant):
    for value in ("track", 2, 1.0):
        parse_scenario(stage_scenario(typed_plant, stop=1.0, plant_parameters={"mode": value}))
    with pytest.raises(ScenarioError, match=r"mode is an Enumeration \(Mode\): 3 is none"):
        parse_scenario(stage_scenario(typed_plant, stop=1.0, plant_parameters={"mode": 3}))


def test_an_integral_float_for_an_integer_reaches_the_fmu_exactly(c_plant):
    """fail_mode = 2.0 is 2 (fmi2Error at the failure), not refused and not truncated."""
    scenario = parse_scenario(stage_scenario(c_plant, stop=1.0, plant_parameters={
        "fail_at": FAIL_AT, "fail_mode": 2.0}))
    with pytest.raises(SimulationFailed) as info:
        simulate(scenario, engine="direct")
    assert info.value.error.status == "fmi2Error"


def test_the_cli_reports_a_type_mistake_without_a_traceback(c_plant, tmp_path, capsys):
    path = tmp_path / "abc.toml"
    path.write_text(to_toml(stage_scenario(c_plant, stop=0.01, plant_parameters={
        "fail_mode": "abc"})))
    assert main(["run", str(path), "--engine", "direct", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path}: 1 problem(s)\n  components.plant.parameters.fail_mode "
                          "(line ") and "it needs an integer, got 'abc'" in err, err


# ---- plant binaries -----------------------------------------------------------------------------
LIBRARY = "binaries/linux64/rotary_stage.so"


def test_a_plant_without_a_linux_binary_is_an_input_error_naming_the_component(tmp_path, capsys):
    files = stage_files(tmp_path)
    plant = variant(files, tmp_path / "win.fmu",
                    members={LIBRARY: None, "binaries/win64/rotary_stage.dll": b"MZ"})
    path = tmp_path / "win.toml"
    path.write_text(to_toml(stage_scenario(plant, stop=0.01)))
    assert main(["run", str(path), "--engine", "direct", "--out", str(tmp_path / "out"),
                 "--quiet"]) == 2
    err = capsys.readouterr().err
    line = next(i for i, text in enumerate(path.read_text().splitlines(), 1)
                if text.startswith("fmu = "))
    assert err == (f"error: {path}: 1 problem(s)\n  components.plant.fmu (line {line}): {plant} "
                   f"has no binary for this platform ({LIBRARY}; it has binaries for win64)\n")


@pytest.mark.parametrize("binary, reason", [
    (b"\x7fELF, truncated", "file too short"),
    ("the FMI 3.0 gain's library", "undefined symbol: fmi2"),
])
def test_a_plant_with_a_broken_binary_stops_the_run_before_it_starts(tmp_path, capsys, binary,
                                                                     reason):
    if isinstance(binary, str):
        binary = gain3_library()
    plant = variant(stage_files(tmp_path), tmp_path / "broken.fmu", members={LIBRARY: binary})
    path = tmp_path / "broken.toml"
    path.write_text(to_toml(stage_scenario(plant, stop=0.01)))
    cwd = os.getcwd()
    out = tmp_path / "out"
    assert main(["run", str(path), "--engine", "direct", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: component 'plant': {LIBRARY} of {plant} cannot be loaded: "
                          f"{reason}") and err.count("\n") == 1, err
    assert os.getcwd() == cwd, "fmpy's failed load leaves the working directory unchanged"
    assert not (out / "results.csv").exists()
    assert json.loads((out / "run.json").read_text())["status"] == "failed"


# ---- someone else's pythonfmu FMU: no crash at exit -------------------------------------------
def _lag_stage_data(plant: Path) -> dict:
    """ref (in-process with --engine direct) drives the pythonfmu plant with 1 N.m for 0.05 s."""
    return {
        "title": "third-party pythonfmu plant", "connections": ["ref.r[1] -> plant.torque"],
        "experiment": {"start": 0.0, "stop": 0.05, "step": 0.01},
        "components": {"ref": {"type": "reference_1", "parameters": {"offset": [1.0]}},
                       "plant": {"fmu": str(plant), "parameters": {"J": 2.0, "b": 0.8}}},
        "record": {"variables": ["plant.angle", "plant.rate", "plant.steps", "plant.moving"]}}


def _lag_stage_scenario(plant: Path, folder: Path) -> Path:
    path = folder / "lag.toml"
    path.write_text(to_toml(_lag_stage_data(plant)))
    return path


def _lag_stage_expected() -> np.ndarray:
    """angle, rate, steps and moving of the pythonfmu plant at 0, 0.01, ..., 0.05 s under
    1 N.m: explicit Euler of J w' = 1 - b w, angle' = w from rest (J = 2, b = 0.8)."""
    angle = rate = 0.0
    rows = [(0.0, 0.0, 0, False)]
    for k in range(1, 6):
        angle, rate = angle + 0.01 * rate, rate + 0.01 * (1.0 - 0.8 * rate) / 2.0
        rows.append((angle, rate, k, rate > 0.01))
    return np.array(rows, dtype=float)


@pytest.mark.stress
def test_twenty_runs_with_a_third_party_pythonfmu_plant_never_abort_at_exit(pythonfmu_plant,
                                                                            tmp_path):
    """Before the exit fix was armed for pythonfmu FMUs that are not ours, such runs aborted at
    exit ("corrupted double-linked list", rc 134) in 2 of 22 runs: 20 runs catch that with 85 %
    chance; the valgrind probe below is the sure check."""
    scenario = _lag_stage_scenario(pythonfmu_plant, tmp_path)

    def run(i: int) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "l1fmu.cli", "run", str(scenario), "--out",
                               str(tmp_path / f"out{i}"), "--engine", "direct", "--quiet"],
                              capture_output=True, text=True, timeout=300)

    with ThreadPoolExecutor(2) as pool:
        procs = list(pool.map(run, range(20)))
    assert [p.returncode for p in procs] == [0] * 20, [p.stderr for p in procs if p.returncode]
    assert not [p.stderr for p in procs if "corrupted" in p.stderr or "free()" in p.stderr]
    for i in (0, 19):   # what ran is the plant, its Integer and Boolean outputs recorded
        with open(tmp_path / f"out{i}" / "results.csv") as fh:
            assert fh.readline().strip() == "time,plant.angle,plant.rate,plant.steps,plant.moving"
        data = np.loadtxt(tmp_path / f"out{i}" / "results.csv", delimiter=",", skiprows=1)
        np.testing.assert_allclose(data[:, 1:], _lag_stage_expected(), rtol=1e-15, atol=0)


@pytest.mark.parametrize("engine", ["direct", "fmi"])
def test_non_real_outputs_are_recorded_by_default_and_on_request(pythonfmu_plant, fmu_dir, engine):
    """Before, [record] dropped Integer and Boolean variables without a word. (With every
    component an FMU, the master steps in Python to read them.)"""
    data = _lag_stage_data(pythonfmu_plant)
    del data["record"]
    result = simulate(parse_scenario(data), engine=engine, fmu_dir=fmu_dir)
    assert result.columns == ["ref.r[1]", "plant.angle", "plant.rate", "plant.steps",
                              "plant.moving"]
    np.testing.assert_allclose(result.data[:, 1:], _lag_stage_expected(), rtol=1e-15, atol=0)
    data["record"] = {"variables": ["plant.moving", "plant.rate"]}
    result = simulate(parse_scenario(data), engine=engine, fmu_dir=fmu_dir)
    assert result.columns == ["plant.rate", "plant.moving"]
    np.testing.assert_array_equal(result["plant.moving"], _lag_stage_expected()[:, 3])


@pytest.mark.parametrize("engine", ["direct", "fmi"])
def test_an_integer_parameter_of_our_own_component_can_be_recorded(fmu_dir, engine):
    result = simulate(parse_scenario({
        "connections": [], "experiment": {"start": 0.0, "stop": 0.003, "step": 0.001},
        "components": {"ref": {"type": "reference_1", "parameters": {
            "step_count": 2, "step_times[1]": 0.001, "step_times[2]": 0.002,
            "step_values[1,1]": 1.0, "step_values[1,2]": 3.0}}},
        "record": {"variables": ["ref.step_count", "ref.r"]}}), engine=engine, fmu_dir=fmu_dir)
    assert result.columns == ["ref.r[1]", "ref.step_count"]
    np.testing.assert_array_equal(result.data, [[0, 2], [1, 2], [3, 2], [3, 2]])


def test_a_string_variable_cannot_be_recorded(typed_plant):
    data = stage_scenario(typed_plant, stop=1.0)
    data["record"] = {"variables": ["plant.angle", "plant.label", "plant.mode"]}
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    assert [(p.place, p.message) for p in info.value.problems] == [
        ("record.variables[2]", "plant.label is a String: only numbers (Real, Integer, Boolean, "
                                "Enumeration) can be recorded")]


def test_check_gives_a_pythonfmu_fmu_the_verdict_of_the_standard(pythonfmu_plant):
    """pythonfmu 0.7.0 lists no initial unknowns, although its outputs are initial="calculated"
    by default (FMI 2.0: they must be listed); descriptions, a DefaultExperiment and
    externalDependencies are only recommended."""
    found = check_fmu(pythonfmu_plant)
    assert found.problems == [f"{name} is missing from the ModelStructure initial unknowns"
                              for name in ("angle", "moving", "rate", "steps")]
    assert found.warnings == [
        "no DefaultExperiment",
        "7 variable(s) without a description: torque, angle, rate, steps, moving, J, b",
        "needsExecutionTool is true but documentation/externalDependencies.txt (or .html) is "
        "missing: nothing says what the FMU needs to run"]
    assert found.notes == ["binaries for win64 are not loaded on this machine"]


_EXIT_PROBE = """
import sys
from pathlib import Path
import l1fmu.cosim.fmu as fmu
if sys.argv[2] == "unarmed":
    fmu.arm_pythonfmu_exit_fix = lambda library: False
slave = fmu.FmuSlave("plant", Path(sys.argv[1]))
slave.enter_initialization(0.0, 1.0)
slave.exit_initialization()
slave.do_step(0.0, 0.01)
slave.close()
"""


@pytest.mark.stress
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="needs valgrind")
def test_the_exit_fix_removes_pythonfmus_use_after_free_at_exit(pythonfmu_plant, tmp_path):
    """Under valgrind, a process that ran a pythonfmu FMU reads freed memory at exit in
    pythonfmu's ``finalizePythonInterpreter`` (the second release) unless the fix is armed."""
    probe = tmp_path / "probe.py"
    probe.write_text(_EXIT_PROBE)

    def invalid_accesses(mode: str) -> str:
        proc = subprocess.run(["valgrind", "-q", sys.executable, str(probe), str(pythonfmu_plant),
                               mode], capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-2000:]
        blocks = re.split(r"^==\d+==\s*$", proc.stderr, flags=re.M)   # one per error
        return "".join(b for b in blocks if "finalizePythonInterpreter" in b)

    assert "Invalid" in invalid_accesses("unarmed"), "the probe must see the bug without the fix"
    assert invalid_accesses("armed") == ""
