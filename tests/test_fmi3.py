"""FMI 3.0 co-simulation FMUs as components (#11 item 4): the C fixtures of tests/fixtures/fmi3,
a linear plant shaped like the Reference StateSpace (array ports u[1] -> y[1..2], matrices as
array parameters, structural sizes) and a block shaped like the Reference Feedthrough, under
our blf_1dof controller, on both engines and both master loops.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from c_plant import DELTA_EV, DELTA_EX, E_X0, STEP, H, write_fmu
from check_fmus import gain3_files
from fmi3_fixtures import build_feedthrough3, build_statespace, build_statespace2
from l1fmu.cli import main
from l1fmu.cosim import steploop
from l1fmu.cosim.master import SimulationFailed
from l1fmu.cosim.scenario import parse_scenario
from l1fmu.cosim.scenario_toml import to_toml
from l1fmu.cosim.ssp import write_ssp
from l1fmu.errors import L1fmuError, ScenarioError
from l1fmu.fmi.check import check_fmu
from l1fmu.runner import simulate

M, D = 2.0, 0.8            # the fixture's defaults: A = [[0, 1], [0, -D/M]], B = [[0], [1/M]]
X0 = [0.1, -0.05]          # away from rest: the controller must see it
STOP = 2.0


@pytest.fixture(scope="module")
def fmi3_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("fmi3")
    return {"ss3": build_statespace(out), "ss2": build_statespace2(out),
            "ft3": build_feedthrough3(out)}


@pytest.fixture
def chunks(monkeypatch) -> list:
    """The chunks of steps the master's compiled loop runs, as they run."""
    seen: list = []
    run = steploop.NativeLoop.run

    def counted(self, k0: int, k1: int, first_row: int) -> int:
        seen.append((k0, k1))
        return run(self, k0, k1, first_row)

    monkeypatch.setattr(steploop.NativeLoop, "run", counted)
    return seen


def loop_scenario(plant, stop: float = STOP, plant_parameters: dict | None = None,
                  record: list[str] | None = None, **extra) -> dict:
    """The StateSpace plant (a 1-DOF mass-damper, 2 kg and 0.8 N.s/m) under blf_1dof."""
    data = {
        "connections": ["ref.r -> ctrl.r", "plant.y[1] -> ctrl.eta", "plant.y[2] -> ctrl.nu",
                        "ctrl.tau -> plant.u"],
        "experiment": {"start": 0.0, "stop": stop, "step": H},
        "components": {
            "ref": {"type": "reference_1", "parameters": {"offset": [STEP]}},
            "plant": {"fmu": str(plant), "parameters": {"x0": X0, **(plant_parameters or {})}},
            "ctrl": {"type": "blf_1dof",
                     "parameters": {"M_nom": [M], "D_nom": [D], "delta_ex": [DELTA_EX],
                                    "delta_ev": [DELTA_EV], "e_x0": [E_X0]}},
        },
        "record": {"variables": record or ["plant.y", "ctrl.tau", "ctrl.e_x"]},
    }
    data.update(extra)
    return data


def zoh(h: float) -> tuple[np.ndarray, np.ndarray]:
    """The exact discretisation of x' = A x + B u with u held over h seconds."""
    a = np.array([[0.0, 1.0], [0.0, -D / M]])
    b = np.array([[0.0], [1.0 / M]])
    big = expm(np.block([[a, b], [np.zeros((1, 3))]]) * h)
    return big[:2, :2], big[:2, 2:]


@pytest.mark.parametrize("engine", ["direct", "fmi"])
def test_statespace_plant_closes_the_loop_as_its_linear_system_does(fmi3_dir, fmu_dir, engine):
    """The recorded plant outputs are the exact zero-order-hold solution of the linear system
    driven by the recorded controller output (held over each step, as the master holds it),
    from the initial state x0 given as an array parameter; the barrier holds and the mass
    approaches the set-point."""
    res = simulate(parse_scenario(loop_scenario(fmi3_dir["ss3"])), engine, fmu_dir)
    y = np.column_stack([res["plant.y[1]"], res["plant.y[2]"]])
    tau = res["ctrl.tau[1]"]
    ad, bd = zoh(H)
    # Gauss-Seidel: y depends on u (ModelStructure), so the controller steps first and the
    # plant integrates [t_k, t_k+1] with the command the controller published at t_k+1
    x = np.array(X0)
    expected = [x]
    for k in range(len(tau) - 1):
        x = ad @ x + bd[:, 0] * tau[k + 1]
        expected.append(x)
    np.testing.assert_allclose(y, np.array(expected), rtol=0, atol=1e-10)
    assert y[0].tolist() == X0
    assert res["ctrl.e_x[1]"][0] == pytest.approx(E_X0, abs=1e-12)   # it saw x0
    assert np.abs(res["ctrl.e_x[1]"]).max() < DELTA_EX
    assert abs(y[-1, 0] - STEP) < 0.25 * abs(y[0, 0] - STEP)      # 0.4 m to 0.07 m in 2 s


def test_fmi3_plant_gives_the_bits_of_its_fmi2_twin_in_both_master_loops(fmi3_dir, fmu_dir,
                                                                           chunks, monkeypatch):
    """The same model exported as FMI 2.0 (scalar elements) and FMI 3.0 (arrays) gives the same
    bits, in the compiled loop (every component an FMU, or the controller in-process) and in
    the Python loop (the controller in-process)."""
    record = ["plant.y", "ctrl.tau", "ctrl.e_x", "ctrl.e_v"]
    ss2 = simulate(parse_scenario(loop_scenario(fmi3_dir["ss2"], record=record)), "fmi", fmu_dir)
    ss3 = simulate(parse_scenario(loop_scenario(fmi3_dir["ss3"], record=record)), "fmi", fmu_dir)
    assert chunks[-1] == (1000, 2000) and len(chunks) == 4   # both runs: 2 chunks of 1000 steps
    ss3_direct = simulate(parse_scenario(loop_scenario(fmi3_dir["ss3"], record=record)),
                          "direct")
    assert len(chunks) == 6
    monkeypatch.setenv(steploop.LOOP_VARIABLE, "python")
    ss3_python = simulate(parse_scenario(loop_scenario(fmi3_dir["ss3"], record=record)),
                          "direct")
    assert len(chunks) == 6
    assert ss2.columns == ss3.columns == ss3_direct.columns == ss3_python.columns
    np.testing.assert_array_equal(ss3.data, ss2.data)
    np.testing.assert_array_equal(ss3_direct.data, ss2.data)
    np.testing.assert_array_equal(ss3_python.data, ss2.data)
    assert np.ptp(ss3["plant.y[1]"]) > 0.3


def test_feedthrough_blocks_in_the_chain_change_no_bit(fmi3_dir):
    """The controller's command reaches the plant through one FMI 3.0 feedthrough (a Float64
    scalar) and the plant's outputs reach the controller through another (a Float64 array):
    the dependencies order them between, so the loop gives the bits of the direct one. The
    integer and Boolean inputs reach their outputs, and are recorded."""
    record = ["plant.y", "ctrl.tau"]
    direct = simulate(parse_scenario(loop_scenario(fmi3_dir["ss3"], record=record)), "direct")
    data = loop_scenario(fmi3_dir["ss3"], record=record + [
        "ft_u.Int8_output", "ft_u.Int32_output", "ft_u.Boolean_output"])
    data["connections"] = ["ref.r -> ctrl.r", "ctrl.tau -> ft_u.Float64_continuous_input",
                           "ft_u.Float64_continuous_output -> plant.u",
                           "plant.y -> ft_y.Float64_vector_input",
                           "ft_y.Float64_vector_output[1] -> ctrl.eta",
                           "ft_y.Float64_vector_output[2] -> ctrl.nu"]
    data["components"]["ft_y"] = {"fmu": str(fmi3_dir["ft3"])}
    data["components"]["ft_u"] = {"fmu": str(fmi3_dir["ft3"]), "parameters": {
        "Int8_input": -7, "Int32_input": 123456, "Boolean_input": True}}
    chained = simulate(parse_scenario(data), "direct")
    for name in direct.columns:
        np.testing.assert_array_equal(chained[name], direct[name], err_msg=name)
    assert set(chained["ft_u.Int8_output"]) == {-7.0}
    assert set(chained["ft_u.Int32_output"]) == {123456.0}
    assert set(chained["ft_u.Boolean_output"]) == {1.0}


@pytest.mark.parametrize("loop", ["python", "native"])
def test_one_element_of_an_fmi3_array_input_is_set_without_touching_the_others(
        fmi3_dir, fmu_dir, chunks, monkeypatch, loop):
    """FMI 3.0 sets an array whole: element 1 follows its connection, element 2 keeps the value
    the scenario gave it until an event overrides it, and each output element shows its own."""
    data = {"experiment": {"start": 0.0, "stop": 0.01, "step": H},
            "components": {
                "ref": {"type": "reference_1", "parameters": {"offset": [0.25]}},
                "ft": {"fmu": str(fmi3_dir["ft3"]),
                       "parameters": {"Float64_vector_input": [0.0, 7.5]}}},
            "connections": ["ref.r[1] -> ft.Float64_vector_input[1]"],
            "events": [{"time": 0.005, "variable": "ft.Float64_vector_input[2]",
                        "action": "override", "value": 3.0}],
            "record": {"variables": ["ref.r", "ft.Float64_vector_output"]}}
    monkeypatch.setenv(steploop.LOOP_VARIABLE, loop)
    res = simulate(parse_scenario(data), "direct", fmu_dir)
    assert chunks == ([(0, 5), (5, 10)] if loop == "native" else [])    # chunks end at events
    np.testing.assert_array_equal(res["ft.Float64_vector_output[1]"], res["ref.r[1]"])
    assert set(res["ref.r[1]"]) == {0.25}
    np.testing.assert_array_equal(res["ft.Float64_vector_output[2]"],
                                  [7.5] * 6 + [3.0] * 5)     # overridden from the step at 5 ms


def test_an_fmi3_alias_is_a_port_of_its_variable(tmp_path):
    """The FMI 3.0 gain (y = k u, k = 3 here) has an <Alias> y_ft of y: recorded, it shows y."""
    gain = write_fmu(tmp_path / "gain.fmu", gain3_files())
    data = {"experiment": {"start": 0.0, "stop": 0.003, "step": H},
            "components": {"ref": {"type": "reference_1", "parameters": {"offset": [0.5]}},
                           "gain": {"fmu": str(gain), "parameters": {"k": 3.0}}},
            "connections": ["ref.r -> gain.u"],
            "record": {"variables": ["gain.y", "gain.y_ft"]}}
    res = simulate(parse_scenario(data), "direct")
    assert set(res["gain.y"]) == set(res["gain.y_ft"]) == {1.5}


def test_integer_and_boolean_parameters_of_an_fmi3_plant_are_applied(fmi3_dir):
    """integrate = false holds the state at x0 (y = C x0 throughout); the Int32 output counts
    the steps; substeps (a UInt8) changes the RK4 sub-steps: the outputs change, by under
    1e-9 (RK4 truncation, in the closed loop)."""
    frozen = simulate(parse_scenario(loop_scenario(
        fmi3_dir["ss3"], stop=0.05, plant_parameters={"integrate": False},
        record=["plant.y", "plant.steps"])), "direct")
    assert set(frozen["plant.y[1]"]) == {X0[0]} and set(frozen["plant.y[2]"]) == {X0[1]}
    np.testing.assert_array_equal(frozen["plant.steps"], np.arange(51))
    runs = [simulate(parse_scenario(loop_scenario(
        fmi3_dir["ss3"], stop=0.05, plant_parameters={"substeps": n})), "direct")
        for n in (1, 200)]
    y = [np.column_stack([r["plant.y[1]"], r["plant.y[2]"]]) for r in runs]
    assert not np.array_equal(y[0], y[1])
    np.testing.assert_allclose(y[0], y[1], rtol=0, atol=1e-9)


@pytest.mark.parametrize("engine, loop", [("fmi", "native"), ("direct", "native"),
                                          ("direct", "python")])
@pytest.mark.parametrize("parameter, status, log", [
    ("fail_step", "fmi3Error",
     "FMU log: [Error] logStatusError: statespace: failing on purpose in step 250"),
    ("stop_step", "terminateSimulation requested", ""),
])
def test_a_failing_or_ending_fmi3_step_names_component_call_time_status_and_log(
        fmi3_dir, fmu_dir, chunks, monkeypatch, engine, loop, parameter, status, log):
    """fmi3DoStep fails in step 250 (fmi3Error, with a log line), or returns fmi3OK with
    terminateSimulation there: the run stops in that step (its outputs are not read) and says
    where, in both master loops, with the rows up to its start."""
    scenario = parse_scenario(loop_scenario(fmi3_dir["ss3"], stop=0.5,
                                            plant_parameters={parameter: 250}))
    monkeypatch.setenv(steploop.LOOP_VARIABLE, loop)
    with pytest.raises(SimulationFailed) as info:
        simulate(scenario, engine, fmu_dir)
    assert chunks == ([(0, 500)] if loop == "native" else [])
    err = info.value.error
    assert (err.component, err.call, err.status) == ("plant", "fmi3DoStep", status)
    assert err.time == pytest.approx(249 * H, abs=1e-12)      # step 250 starts at 0.249 s
    assert log in err.detail
    assert len(info.value.result.time) == 250     # t = 0 and the 249 completed steps


def test_fmi3_value_mistakes_are_scenario_errors_with_their_places(fmi3_dir, tmp_path, capsys):
    data = loop_scenario(fmi3_dir["ss3"], plant_parameters={
        "substeps": 300, "integrate": 3, "fail_step": 2.5, "m": 2, "x0": [0.0, "a"]})
    data["components"]["ft"] = {"fmu": str(fmi3_dir["ft3"]), "parameters": {"Int8_input": 128}}
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    got = {p.place: p.message for p in info.value.problems}
    place = "components.plant.parameters."
    assert got == {
        place + "substeps": "substeps is an UInt8: 300 is outside its range 0..255",
        place + "integrate": "integrate is a Boolean: it needs true or false, got 3",
        place + "fail_step": "fail_step is an Integer: it needs an integer, got 2.5",
        place + "m": "'m' is an structuralParameter, not a parameter or input",
        place + "x0[2]": "x0[2] is a Real: it needs a finite number, got 'a'",
        "components.ft.parameters.Int8_input":
            "Int8_input is an Int8: 128 is outside its range -128..127",
    }
    path = tmp_path / "bad.toml"
    path.write_text(to_toml(data))
    assert main(["run", str(path), "--engine", "direct", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path}: 6 problem(s)\n") and "Traceback" not in err


def test_an_fmi3_algebraic_loop_is_named_from_its_model_structure(fmi3_dir):
    data = {"experiment": {"start": 0.0, "stop": 0.01, "step": H},
            "components": {"a": {"fmu": str(fmi3_dir["ft3"])}, "b": {"fmu": str(fmi3_dir["ft3"])}},
            "connections": ["a.Float64_continuous_output -> b.Float64_continuous_input",
                            "b.Float64_continuous_output -> a.Float64_continuous_input"]}
    with pytest.raises(ScenarioError, match=r"algebraic loop: a\.Float64_continuous_output -> "
                                            r"b\.Float64_continuous_input"):
        parse_scenario(data)
    data["algorithm"] = {"kind": "jacobi"}
    res = simulate(parse_scenario(data), "direct")
    assert set(res["a.Float64_continuous_output"]) == {0.0}


def test_ssp_export_refuses_an_fmi3_component_and_check_passes_it(fmi3_dir, fmu_dir, tmp_path):
    """libcosim (libcosimpy 0.0.6) refuses FMI 3.0 FMUs ("Unsupported FMI version"), so the
    export says so instead of writing a package no SSP engine of the tests runs; `l1fmu check`
    finds nothing wrong with the fixtures."""
    data = loop_scenario(fmi3_dir["ss3"], algorithm={"kind": "jacobi"})
    with pytest.raises(L1fmuError, match=r"components\.plant is an FMI 3\.0 FMU: libcosim"):
        write_ssp(parse_scenario(data), tmp_path / "ss.ssp", fmu_dir)
    assert not (tmp_path / "ss.ssp").exists()
    for fmu in (fmi3_dir["ss3"], fmi3_dir["ft3"]):
        found = check_fmu(fmu)
        assert (found.fmi_version, found.problems, found.warnings) == ("3.0", [], [])
