"""The scenario FMU (``l1fmu export --scenario``): a whole scenario's master inside one FMI 2.0
co-simulation FMU, run by fmpy and by the plain C host, against ``l1fmu run`` of the same
scenario (the FMU engine, which records every output at every point here)."""

from __future__ import annotations

import dataclasses
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException

from c_plant import build_c_plant, stage_scenario
from fmu_helpers import close_fmu, host_process, log_capture, native_env, open_fmu
from test_steploop import disturbed_scenario

from l1fmu.cli import main
from l1fmu.cosim import steploop
from l1fmu.cosim.scenario import load_scenario, parse_scenario
from l1fmu.cosim.scenario_toml import to_toml
from l1fmu.cosim.scenario_export import export_scenario
from l1fmu.fmi.check import check_fmu
from l1fmu.runner import simulate

ROOT = Path(__file__).resolve().parents[1]
PAPER = ["rov_position_blf", "rov_xy_sequence_blf", "single_link_blf", "single_link_l1"]
STOP = {"disturbed": 1.2, "stage": 0.6}   # s: past every event of the disturbed scenario
DEFAULT_STOP = 0.4                        # s, of the paper scenarios (shortened by the host)


@pytest.fixture(scope="module")
def scenario_files(tmp_path_factory) -> dict[str, Path]:
    """The paper scenarios, the disturbed ROV task with multi-rate and timed events, and the
    C rotary stage under the BLF controller (plant failure switched off: fail_at past stop)."""
    folder = tmp_path_factory.mktemp("scenarios")
    files = {name: ROOT / "scenarios" / f"{name}.toml" for name in PAPER}
    plant = build_c_plant(folder)
    stage = stage_scenario(plant, stop=1.0, plant_parameters={"fail_at": 100.0, "fail_mode": 2})
    open_stage = {"experiment": stage["experiment"],   # nothing connected: nothing read per step
                  "components": {"plant": {**stage["components"]["plant"], "parameters": {
                      **stage["components"]["plant"]["parameters"], "fail_mode": 4}}}}
    own = {"disturbed": disturbed_scenario("gauss-seidel", stop=STOP["disturbed"]),
           "stage": stage, "open_stage": open_stage}
    for name, data in own.items():
        files[name] = folder / f"{name}.toml"
        files[name].write_text(to_toml(data))
    return files


@pytest.fixture(scope="module")
def scenario_fmus(scenario_files, fmu_dir, tmp_path_factory) -> dict[str, Path]:
    """Each scenario exported as one FMU (after the component FMUs: same numba cache)."""
    folder = tmp_path_factory.mktemp("scenario-fmus")
    return {name: export_scenario(path, folder) for name, path in scenario_files.items()}


def _reference(path: Path, stop: float, fmu_dir: Path):
    """``l1fmu run`` of the scenario up to ``stop``, every point recorded."""
    scenario = dataclasses.replace(load_scenario(path), stop=stop, decimation=1)
    return simulate(scenario, "fmi", fmu_dir)


def _outputs(fmu: Path) -> tuple[list[str], list[int]]:
    md = read_model_description(str(fmu))
    outs = [v for v in md.modelVariables if v.causality == "output"]
    return [v.name for v in outs], [v.valueReference for v in outs]


def _vr(fmu: Path, name: str) -> int:
    md = read_model_description(str(fmu))
    return next(v.valueReference for v in md.modelVariables if v.name == name)


def _host_run(fmu: Path, stop: float, h: float, sets: dict[int, float] | None = None,
              opened: Callable[[], None] | None = None):
    """fmpy as the host: outputs at t = 0 and after each step of ``h`` (``opened()`` called
    once the FMU is instantiated)."""
    _, vrs = _outputs(fmu)
    slave, unzipped = open_fmu(fmu)
    try:
        if opened is not None:
            opened()
        slave.setupExperiment(startTime=0.0, stopTime=stop)
        slave.enterInitializationMode()
        for vr, value in (sets or {}).items():
            slave.setReal([vr], [value])
        slave.exitInitializationMode()
        rows = [slave.getReal(vrs)]
        for k in range(int(round(stop / h))):
            slave.doStep(k * h, h)
            rows.append(slave.getReal(vrs))
    finally:
        close_fmu(slave, unzipped)
    return np.array(rows)


@pytest.mark.parametrize("name", PAPER + ["disturbed"])
def test_the_scenario_fmu_is_l1fmu_run_bit_for_bit_at_1_and_10_ms(name, scenario_fmus,
                                                                   scenario_files, fmu_dir):
    stop = STOP.get(name, DEFAULT_STOP)
    ref = _reference(scenario_files[name], stop, fmu_dir)
    names, _ = _outputs(scenario_fmus[name])
    assert set(names) <= set(ref.columns) and len(names) > 0
    expected = np.column_stack([ref[n] for n in names])
    assert len(expected) == round(stop / 1e-3) + 1 and np.ptp(expected, axis=0).max() > 0
    np.testing.assert_array_equal(_host_run(scenario_fmus[name], stop, 1e-3), expected)
    np.testing.assert_array_equal(_host_run(scenario_fmus[name], stop, 1e-2), expected[::10])


def test_a_string_parameter_set_by_the_host_is_the_scenario_with_that_value(scenario_fmus,
                                                                           fmu_dir, tmp_path):
    """The single link's ``uncertainty`` (a String the scenario sets) is a fixed String
    parameter of the FMU: set to ``constant`` before initialisation it gives ``l1fmu run``'s
    bits of the scenario edited so; a value outside its choices fails initialisation naming
    the component; after initialisation it is refused."""
    fmu = scenario_fmus["single_link_blf"]
    md = read_model_description(str(fmu))
    var = next(v for v in md.modelVariables if v.name == "link.uncertainty")
    assert (var.type, var.causality, var.variability, var.start) == \
        ("String", "parameter", "fixed", "time_varying")
    names, vrs = _outputs(fmu)
    stop = DEFAULT_STOP
    edited = load_scenario(ROOT / "scenarios" / "single_link_blf.toml")
    edited.components["link"].parameters["uncertainty"] = "constant"
    path = tmp_path / "constant.toml"
    path.write_text(to_toml(edited.to_dict()))
    ref = _reference(path, stop, fmu_dir)
    default = _reference(ROOT / "scenarios" / "single_link_blf.toml", stop, fmu_dir)
    expected = np.column_stack([ref[n] for n in names])
    assert np.abs(expected - np.column_stack([default[n] for n in names])).max() > 1e-6

    def host(value: str) -> tuple[np.ndarray, list[str]]:
        callbacks, lines = log_capture()
        slave, unzipped = open_fmu(fmu, callbacks=callbacks)
        rows = []
        try:
            slave.setupExperiment(startTime=0.0, stopTime=stop)
            slave.enterInitializationMode()
            slave.setString([var.valueReference], [value])
            slave.exitInitializationMode()
            assert slave.getString([var.valueReference]) == [value.encode()]
            rows.append(slave.getReal(vrs))
            for k in range(int(round(stop / 1e-3))):
                slave.doStep(k * 1e-3, 1e-3)
                rows.append(slave.getReal(vrs))
            with pytest.raises(FMICallException):
                slave.setString([var.valueReference], ["time_varying"])
        except FMICallException:
            if value == "constant":
                raise
        finally:
            close_fmu(slave, unzipped)
        return np.array(rows), lines

    rows, _ = host("constant")
    np.testing.assert_array_equal(rows, expected)
    _, lines = host("nonsense")
    assert any("initialisation failed: component 'link' failed in setStart" in line
               and "nonsense" in line for line in lines), lines


def test_a_third_party_fmu_inside_matches_l1fmu_run(scenario_fmus, scenario_files, fmu_dir):
    stop = STOP["stage"]
    ref = _reference(scenario_files["stage"], stop, fmu_dir)
    names, _ = _outputs(scenario_fmus["stage"])
    assert "plant.angle" in names
    expected = np.column_stack([ref[n] for n in names])
    np.testing.assert_array_equal(_host_run(scenario_fmus["stage"], stop, 1e-3), expected)


def test_a_failing_inner_fmu_is_an_error_naming_it_and_stops_the_fmu(native_host,
                                                                     scenario_fmus, tmp_path):
    """The C host (fmpy's logger proxy is one per process: the inner FMU's takes it over)."""
    fmu = scenario_fmus["stage"]
    proc = host_process(native_host, fmu, tmp_path / "stage", 100,
                        {_vr(fmu, "plant.fail_at"): 0.05}, [], native_env())
    assert proc.returncode == 3, "a doStep returns Error"
    failure = next(line for line in proc.stderr.splitlines() if "doStep at t =" in line)
    assert " 3 logStatusError] doStep at t = 0.05 failed: component 'plant' failed in " \
        "fmi2DoStep at t = 0.05 s" in failure


@pytest.mark.parametrize("loop", ["native", "python"])
def test_a_non_finite_output_read_only_for_the_host_is_an_error_naming_it(
        native_host, scenario_fmus, tmp_path, loop):
    """The open-loop stage, its angle NaN from the step at 0.05 s on (fail_mode 4): no
    connection reads it, so only the fetch of every output before publishing finds it, in C
    (``l1fmu_handoff_step``) as in Python (``Master.current``), with the same words."""
    fmu = scenario_fmus["open_stage"]
    proc = host_process(native_host, fmu, tmp_path / "open", 100,
                        {_vr(fmu, "plant.fail_at"): 0.05}, [],
                        native_env(L1FMU_MASTER_LOOP=loop))
    assert proc.returncode == 3, "a doStep returns Error"
    failure = next(line for line in proc.stderr.splitlines() if "doStep at t =" in line)
    assert " 3 logStatusError] doStep at t = 0.05 failed: component 'plant' failed in " \
        "fmi2GetReal at t = 0.051 s: non-finite value" in failure
    assert "angle is not finite" in proc.stderr


def test_a_host_step_that_is_not_a_multiple_of_the_scenario_step_is_refused(scenario_fmus):
    fmu = scenario_fmus["single_link_l1"]
    callbacks, lines = log_capture()
    slave, unzipped = open_fmu(fmu, callbacks=callbacks)
    try:
        slave.setupExperiment(startTime=0.0, stopTime=1.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        with pytest.raises(FMICallException) as info:
            slave.doStep(0.0, 0.0015)
        slave.doStep(0.0, 0.002)   # nothing changed by the refusal: a good step goes on
    finally:
        close_fmu(slave, unzipped)
    assert info.value.status == 3
    assert any("the step 0.0015 s is not a whole multiple of the scenario's step 0.001 s" in line
               for line in lines)


def test_the_c_host_runs_it_without_preload_and_names_a_failing_component(
        native_host, scenario_fmus, scenario_files, fmu_dir, tmp_path):
    fmu = scenario_fmus["single_link_blf"]
    names, vrs = _outputs(fmu)
    ref = _reference(scenario_files["single_link_blf"], 0.3, fmu_dir)
    proc = host_process(native_host, fmu, tmp_path / "ok", 300, {}, vrs, native_env())
    assert proc.returncode == 0, proc.stderr
    got = np.array([float(line) for line in proc.stdout.split()])
    np.testing.assert_array_equal(got, [ref[n][-1] for n in names])
    outside = {_vr(scenario_fmus["stage"], "ctrl.e_x0[1]"): 0.6}   # the barrier is 0.5 rad
    proc = host_process(native_host, scenario_fmus["stage"], tmp_path / "bad", 10, outside, [],
                        native_env())
    assert proc.returncode == 3, "exitInitializationMode returns Error"
    assert "3 logStatusError] initialisation failed: component 'ctrl' failed in getReal at " \
        "t = 0 s" in proc.stderr
    assert "start is outside the barrier constraints: |e_x0[1]| = 0.6" in proc.stderr


def test_l1fmu_check_finds_no_problem_and_the_export_is_deterministic(scenario_fmus,
                                                                      scenario_files, tmp_path):
    for fmu in scenario_fmus.values():
        found = check_fmu(fmu)
        assert (found.fmi_version, found.problems) == ("2.0", []), fmu.name
    again = export_scenario(scenario_files["stage"], tmp_path)
    assert again.read_bytes() == scenario_fmus["stage"].read_bytes()


def _export_command(scenario: Path, out: Path) -> list[str]:
    return [str(Path(sys.executable).with_name("l1fmu")), "export", "--scenario", str(scenario),
            "--out", str(out)]


@pytest.fixture(scope="module")
def exported_alone(scenario_files, scenario_fmus, tmp_path_factory) -> tuple[Path, float]:
    """The single-link L1 scenario FMU written by the command alone (its build record names the
    interpreter the command runs on, so it is compared with the command's own exports), and
    the wall time that took (s)."""
    out = tmp_path_factory.mktemp("alone")
    start = time.monotonic()
    done = subprocess.run(_export_command(scenario_files["single_link_l1"], out),
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return out / scenario_fmus["single_link_l1"].name, time.monotonic() - start


def test_two_scenario_exports_into_one_folder_at_once_write_one_same_fmu(exported_alone,
                                                                        scenario_files, tmp_path):
    alone, _ = exported_alone
    out = tmp_path / "out"
    command = _export_command(scenario_files["single_link_l1"], out)
    with ThreadPoolExecutor(2) as pool:
        procs = list(pool.map(lambda c: subprocess.run(c, capture_output=True, text=True,
                                                       timeout=600), [command, command]))
    assert [p.returncode for p in procs] == [0, 0], procs[0].stderr + procs[1].stderr
    assert sorted(p.name for p in out.iterdir()) == [".l1fmu-export.lock", alone.name]
    assert (out / alone.name).read_bytes() == alone.read_bytes()


def test_a_scenario_export_killed_half_way_leaves_no_partial_fmu(exported_alone, scenario_files,
                                                                 tmp_path):
    """SIGKILL at 30, 60 and 90 % of an export's time: the folder holds the lock and nothing
    else, or the whole FMU (written whole or not at all); the next export writes the FMU of an
    uninterrupted one."""
    alone, seconds = exported_alone
    out = tmp_path / "out"
    command = _export_command(scenario_files["single_link_l1"], out)
    for fraction in (0.3, 0.6, 0.9):
        proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(fraction * seconds)
        proc.kill()
        assert proc.wait(timeout=60) in (-signal.SIGKILL, 0)
        left = sorted(p.name for p in out.iterdir()) if out.exists() else []
        assert left in ([], [".l1fmu-export.lock"], [".l1fmu-export.lock", alone.name]), left
        if alone.name in left:
            assert (out / alone.name).read_bytes() == alone.read_bytes()
            (out / alone.name).unlink()
    again = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert (out / alone.name).read_bytes() == alone.read_bytes()


def test_the_command_exports_and_refuses_a_bad_scenario_with_every_problem(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[experiment]\nstop = -1.0\nstep = 0.0\n[components.a]\ntype = "nope"\n')
    assert main(["export", "--scenario", str(bad), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "line 3" in err and "line 5" in err and "nope" in err
    assert main(["export", "rov", "--scenario", str(bad)]) == 2
    assert "either component types or --scenario" in capsys.readouterr().err


@pytest.mark.parametrize("loop", ["native", "python"])
def test_only_host_steps_with_an_event_ahead_reach_python(scenario_fmus, scenario_files,
                                                          fmu_dir, monkeypatch, loop):
    """The native layer runs a host doStep through the master's compiled loop; Python's do_step
    sees only the steps with a timed event within them (the disturbed task at 10 ms: events at
    0.2, 0.5, 0.8 and 1.0 s). Without the compiled loop every step goes to Python. The outputs
    are ``l1fmu run``'s bits either way."""
    fmu = scenario_fmus["disturbed"]
    stop, h = STOP["disturbed"], 0.01
    names, _ = _outputs(fmu)
    ref = _reference(scenario_files["disturbed"], stop, fmu_dir)
    monkeypatch.setenv(steploop.LOOP_VARIABLE, loop)
    seen: list[int] = []

    def count_python_steps() -> None:
        module = next(m for n, m in sys.modules.items()
                      if n.startswith("l1fmu_code_") and n.endswith(".cosim.scenario_fmu"))
        original = module.ScenarioSlave.do_step

        def counted(self, current_time, step_size):
            seen.append(round(current_time / h))
            return original(self, current_time, step_size)

        monkeypatch.setattr(module.ScenarioSlave, "do_step", counted)

    rows = _host_run(fmu, stop, h, opened=count_python_steps)
    n = int(round(stop / h))
    assert seen == ([20, 50, 80, 100] if loop == "native" else list(range(n)))
    np.testing.assert_array_equal(rows, np.column_stack([ref[name] for name in names])[::10])


def test_two_instances_stepped_in_turn_in_one_process_each_give_one_runs_bits(scenario_fmus):
    """Each instance has its own master, plan and handoff: two instances of the disturbed task
    in one process, stepped in turn at different host steps, give the rows of one alone."""
    fmu = scenario_fmus["disturbed"]
    _, vrs = _outputs(fmu)
    stop = STOP["disturbed"]
    alone = _host_run(fmu, stop, 0.01)
    a, a_dir = open_fmu(fmu, "a")
    b, b_dir = open_fmu(fmu, "b")
    try:
        for slave in (a, b):
            slave.setupExperiment(startTime=0.0, stopTime=stop)
            slave.enterInitializationMode()
            slave.exitInitializationMode()
        rows_a, rows_b = [a.getReal(vrs)], [b.getReal(vrs)]
        for k in range(int(round(stop / 0.01))):
            a.doStep(k * 0.01, 0.01)
            rows_a.append(a.getReal(vrs))
            for j in range(10):   # b at 1 ms, read at the same points
                b.doStep(k * 0.01 + j * 1e-3, 1e-3)
            rows_b.append(b.getReal(vrs))
    finally:
        close_fmu(a, a_dir)
        close_fmu(b, b_dir)
    np.testing.assert_array_equal(np.array(rows_a), alone)
    np.testing.assert_array_equal(np.array(rows_b), alone)


@pytest.mark.parametrize("name", ["disturbed", "stage"])
def test_rollback_and_a_fresh_instance_restore_are_exact(scenario_fmus, name):
    """The disturbed task (multi-rate, events at 0.5, 0.8 and 1.0 s after the saved 0.3 s), and
    the C rotary stage inside (its own serialized state, ``FmuSlave.get_state``)."""
    fmu = scenario_fmus[name]
    _, vrs = _outputs(fmu)
    stop, h = STOP[name], 0.01

    def steps(slave, k0: int, k1: int = int(round(stop / h))) -> np.ndarray:
        rows = []
        for k in range(k0, k1):
            slave.doStep(k * h, h)
            rows.append(slave.getReal(vrs))
        return np.array(rows)

    first, unzipped = open_fmu(fmu)
    try:
        first.setupExperiment(startTime=0.0, stopTime=stop)
        first.enterInitializationMode()
        first.exitInitializationMode()
        steps_before = steps(first, 0, 30)
        state = first.getFMUstate()
        data = first.serializeFMUstate(state)
        after = steps(first, 30)
        first.setFMUstate(state)
        rolled_back = steps(first, 30)
        first.freeFMUstate(state)
    finally:
        close_fmu(first, unzipped)
    fresh, unzipped = open_fmu(fmu, "fresh")
    try:
        fresh.setFMUstate(fresh.deSerializeFMUstate(data))
        restored = steps(fresh, 30)
    finally:
        close_fmu(fresh, unzipped)
    expected = _host_run(fmu, stop, h)
    np.testing.assert_array_equal(np.vstack([steps_before, after]), expected[1:])
    np.testing.assert_array_equal(rolled_back, after)
    np.testing.assert_array_equal(restored, after)
    assert read_model_description(str(fmu)).coSimulation.canSerializeFMUstate


def test_an_fmu_inside_without_serializable_state_leaves_the_scenario_fmu_without(tmp_path):
    """``canGetAndSetFMUstate`` of the scenario FMU: true with only in-process components or
    the stage (which declares it), false with the late-publishing plant (which does not)."""
    from c_fixtures import build_late_init_plant
    from test_init_order import late_scenario

    from l1fmu.cosim.scenario_fmu import has_state

    assert has_state(load_scenario(ROOT / "scenarios" / "single_link_blf.toml"))
    assert has_state(parse_scenario(stage_scenario(build_c_plant(tmp_path), stop=0.1)))
    assert not has_state(late_scenario(build_late_init_plant(tmp_path), stop=0.1))


def test_an_export_table_chooses_the_outputs_and_its_mistakes_have_places():
    import tomllib

    from l1fmu.cosim.scenario import parse_scenario
    from l1fmu.cosim.scenario_fmu import interface
    from l1fmu.errors import ScenarioError

    data = tomllib.loads((ROOT / "scenarios" / "single_link_blf.toml").read_text())
    data["export"] = {"outputs": ["link.eta", "ctrl.tau[1]"]}
    scenario = parse_scenario(data)
    outputs = [v.name for v in interface(scenario) if v.causality == "output"]
    assert outputs == ["link.eta[1]", "ctrl.tau[1]"]
    assert parse_scenario(scenario.to_dict()).export_outputs == outputs, "kept in canonical form"
    data["export"] = {"outputs": ["link.nope", "ctrl.task", "ghost.x"], "inputs": []}
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    text = str(info.value)
    for expected in ("export.inputs: unknown key",
                     "export.outputs[1]: component 'link' has no variable 'nope'",
                     "export.outputs[2]: ctrl.task is a String",
                     "export.outputs[3]: unknown component 'ghost'"):
        assert expected in text
