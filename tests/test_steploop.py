"""The master's compiled loop against its Python loop: the same calls on the same buffers, so the
same bits, with events, multi-rate, decimation and both orderings, and the same failures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from l1fmu.cosim import steploop
from l1fmu.cosim.master import SimulationFailed
from l1fmu.cosim.assembly import build_master
from l1fmu.cosim.scenario import load_scenario, parse_scenario
from l1fmu.cosim.slave import DirectSlave
from l1fmu.cosim.tomlpos import tomllib

from c_plant import FAILURES, build_c_plant, stage_scenario

ROOT = Path(__file__).resolve().parents[1]


def disturbed_scenario(algorithm: str, stop: float = 1.5) -> dict:
    """The disturbed ROV position task, shortened, with a slow disturbance (step multiple 3),
    timed events on an input and on a tunable parameter, and a decimated recording."""
    data = tomllib.loads((ROOT / "scenarios" / "rov_position_blf_disturbed.toml").read_text())
    data["experiment"]["stop"] = stop
    data["algorithm"] = {"kind": algorithm}
    data["components"]["dist"]["step_multiple"] = 3
    data["events"] = [
        {"time": 0.2, "variable": "rov.tau_d[1]", "action": "override", "value": 150.0},
        {"time": 0.5, "variable": "rov.tau_d[2]", "action": "bias", "value": -80.0},
        {"time": 0.8, "variable": "rov.tau_d[1]", "action": "reset", "value": 0.0},
        {"time": 1.0, "variable": "ref.offset[3]", "action": "override", "value": 0.2},
    ]
    data["record"] = {"variables": ["rov.eta", "ctrl.tau", "ctrl.e_x", "dist.tau_d"],
                      "decimation": 7}
    return data


def _run(scenario, fmu_dir: Path, compiled: bool, monkeypatch,
         engine: str = "fmi") -> tuple[object, int]:
    """The run's result (or its SimulationFailed) and how many chunks the compiled loop took."""
    calls = []
    original = steploop.NativeLoop.run

    def counted(self, k0, k1, first_row):
        calls.append((k0, k1))
        return original(self, k0, k1, first_row)

    monkeypatch.setattr(steploop.NativeLoop, "run", counted)
    master = build_master(scenario, engine, fmu_dir)
    master.compiled_loop = compiled
    try:
        return master.run(), len(calls)
    except SimulationFailed as exc:
        return exc, len(calls)


def _same(a, b) -> None:
    assert a.columns == b.columns and np.array_equal(a.time, b.time)
    np.testing.assert_array_equal(a.data, b.data)
    assert a.full.columns == b.full.columns
    np.testing.assert_array_equal(a.full.data, b.full.data)


@pytest.mark.parametrize("engine", ["fmi", "direct"])  # FMUs; in-process kernels
@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_the_compiled_loop_gives_the_python_loops_bits(fmu_dir, monkeypatch, algorithm, engine):
    scenario = parse_scenario(disturbed_scenario(algorithm))
    compiled, chunks = _run(scenario, fmu_dir, True, monkeypatch, engine)
    python, none = _run(scenario, fmu_dir, False, monkeypatch, engine)
    assert chunks >= 5 and none == 0, "the events and the chunk size cut the run in chunks"
    _same(compiled, python)
    assert len(compiled.time) == 1500 // 7 + 1 and len(compiled.full.time) == 1501
    assert np.ptp(compiled["rov.eta[1]"]) > 0.01 and np.ptp(compiled["dist.tau_d[2]"]) > 0


@pytest.mark.parametrize("engine", ["fmi", "direct"])
def test_a_paper_scenario_is_the_same_through_the_compiled_loop(fmu_dir, monkeypatch, engine):
    scenario = load_scenario(ROOT / "scenarios" / "rov_xy_sequence_blf.toml")
    compiled, chunks = _run(scenario, fmu_dir, True, monkeypatch, engine)
    python, _ = _run(scenario, fmu_dir, False, monkeypatch, engine)
    assert chunks == 100
    _same(compiled, python)


def test_the_piecewise_constant_law_prepares_its_matrices_from_the_compiled_loop(monkeypatch):
    """The piecewise-constant L1 law needs matrices for the step: its kernel hands the first
    step to Python (``STATUS_NEEDS_PREPARATION``), which prepares them; the rest runs in C,
    with the bits of the Python loop."""
    data = tomllib.loads((ROOT / "scenarios" / "single_link_l1.toml").read_text())
    data["experiment"]["stop"] = 2.0
    data["components"]["ctrl"]["parameters"]["adaptation"] = "piecewise_constant"
    scenario = parse_scenario(data)
    handed: list = []
    original = DirectSlave.do_step

    def counted(self, t, h):
        handed.append(self.name)
        return original(self, t, h)

    monkeypatch.setattr(DirectSlave, "do_step", counted)
    compiled, chunks = _run(scenario, None, True, monkeypatch, "direct")
    in_c = handed.copy()
    python, _ = _run(scenario, None, False, monkeypatch, "direct")
    assert chunks > 0 and in_c == ["ctrl"]      # once, for the first step
    assert len(handed) - len(in_c) == len(scenario.components) * (len(python.full.time) - 1)
    _same(compiled, python)


def test_an_in_process_failure_in_the_compiled_loop_is_the_python_loops_failure(monkeypatch):
    """A pushed BLF controller with ``on_violation = "stop"``: its first violation goes to
    Python to be logged, its next step is refused there (``ConstraintViolation``); the message,
    the log and every row before are those of the Python loop."""
    data = tomllib.loads((ROOT / "scenarios" / "rov_position_blf.toml").read_text())
    data["experiment"]["stop"] = 1.5
    data["metrics"] = []
    data["events"] = [{"time": 1.0, "variable": "rov.tau_d[1]", "action": "bias", "value": 5e4}]
    scenario = parse_scenario(data)
    logs = []
    original = DirectSlave.close

    def closing(self):
        logs.append(list(self.log))
        return original(self)

    monkeypatch.setattr(DirectSlave, "close", closing)
    compiled, chunks = _run(scenario, None, True, monkeypatch, "direct")
    python, _ = _run(scenario, None, False, monkeypatch, "direct")
    assert chunks == 2 and isinstance(compiled, SimulationFailed)
    assert "barrier constraint was violated" in str(compiled)
    assert compiled.error.component == "ctrl" and compiled.error.call == "doStep"
    assert str(compiled) == str(python)
    assert logs[:len(logs) // 2] == logs[len(logs) // 2:] and any(logs)
    _same(compiled.result, python.result)


@pytest.fixture(scope="module")
def stage(tmp_path_factory) -> Path:
    return build_c_plant(tmp_path_factory.mktemp("c_plant"))


@pytest.mark.parametrize("engine", ["fmi", "direct"])  # the controller as FMU; in-process
@pytest.mark.parametrize("mode", sorted(FAILURES))
def test_a_failure_in_the_compiled_loop_is_the_python_loops_failure(stage, fmu_dir, monkeypatch,
                                                                     mode, engine):
    scenario = parse_scenario(stage_scenario(stage, stop=1.0,
                                             plant_parameters={"fail_at": 0.5, "fail_mode": mode}))
    compiled, chunks = _run(scenario, fmu_dir, True, monkeypatch, engine)
    python, _ = _run(scenario, fmu_dir, False, monkeypatch, engine)
    assert chunks == 1 and isinstance(compiled, SimulationFailed)
    call, status, when = FAILURES[mode]
    assert f"component 'plant' failed in {call} at t = {when} s: {status}" in str(compiled)
    assert str(compiled) == str(python)
    _same(compiled.result, python.result)


def test_an_unusable_cache_folder_keeps_the_python_loop_with_a_note(monkeypatch, tmp_path,
                                                                    capsys):
    blocked = tmp_path / "file"
    blocked.write_text("a file where the cache folder would be")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocked))
    monkeypatch.setattr(steploop, "_LIBRARY", [])
    assert steploop.library() is None
    assert "the master's compiled loop is not available" in capsys.readouterr().err
    monkeypatch.setenv(steploop.LOOP_VARIABLE, "python")
    monkeypatch.setattr(steploop, "_LIBRARY", [])
    assert steploop.library() is None and capsys.readouterr().err == ""


@pytest.mark.parametrize("engine", ["direct", "fmi"])
def test_stepping_in_pieces_gives_the_bits_of_one_run(fmu_dir, engine):
    """initialize + advance_to in uneven pieces (across events and chunk ends) is ``run``."""
    scenario = parse_scenario(disturbed_scenario("gauss-seidel"))
    whole = build_master(scenario, engine, fmu_dir).run()
    master = build_master(scenario, engine, fmu_dir)
    try:
        master.initialize()
        for k in (1, 8, 200, 201, 1199, 1500):
            master.advance_to(k)
            assert master.step_index == k
            assert master.results().full.time[-1] == pytest.approx(k * scenario.step)
        with pytest.raises(ValueError, match="cannot step from step 1500 to step 1501"):
            master.advance_to(1501)
        pieces = master.results()
    finally:
        master.close()
    _same(pieces, whole)


@pytest.mark.parametrize("engine", ["direct", "fmi"])  # component snapshots; FMU states
def test_a_state_rolls_back_and_restores_into_a_fresh_master_exactly(fmu_dir, engine):
    """get_state at a step between events; rollback and a fresh master (state pickled) both
    continue with the bits of one run (through FMUs: each FMU's serialized state)."""
    import pickle

    scenario = parse_scenario(disturbed_scenario("gauss-seidel"))
    whole = build_master(scenario, engine, fmu_dir).run()
    master = build_master(scenario, engine, fmu_dir)
    master.initialize()
    master.advance_to(650)
    saved = pickle.dumps(master.get_state())
    master.advance_to(1100)
    master.set_state(pickle.loads(saved))
    assert master.step_index == 650 and len(master.results().full.time) == 651
    master.advance_to(1500)
    _same(master.results(), whole)
    master.close()
    fresh = build_master(scenario, engine, fmu_dir)
    fresh.set_state(pickle.loads(saved))
    fresh.advance_to(1500)
    _same(fresh.results(), whole)
    fresh.close()
