"""The exported FMUs: conformance, agreement with the in-process components, native hosts,
several instances in one process, state rollback, refused calls and export determinism."""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from l1fmu import components
from l1fmu.fmi.check import check_fmu
from l1fmu.fmi.export import export
from l1fmu.fmi.model_description import interface_guid
from l1fmu.components.base import Variable

H = 1e-3
SOURCE_PARAMETERS = {
    "reference_1": {"amplitude": 1.0, "frequency": 2.0, "step_count": 1, "step_times[1]": 0.1,
                    "step_values[1,1]": 0.5},
    "reference_6": {"amplitude": 1.0, "frequency": [1, 2, 3, 4, 5, 6], "step_count": 2,
                    "step_times[1]": 0.05, "step_times[2]": 0.15, "step_values[3,2]": 2.0},
    "disturbance_1": {"amplitudes": [[1.0, 0.5, 0.0]], "frequencies": [[3.0, 7.0, 0.0]]},
    "disturbance_6": {"amplitudes": 2.0, "frequencies": 5.0, "phases": 0.3, "bias": 1.0},
}
"""Parameters that make the outputs of the input-less sources move."""


def _input_pattern(cls, k: int) -> tuple[list[int], list[float]]:
    """Time-varying, smooth, small values for every Real input at step ``k``."""
    vrs, values = [], []
    for s in cls.scalar_variables():
        if s.variable.causality == "input":
            vrs.append(s.value_reference)
            values.append(0.1 * np.sin(0.5 * k * H + s.value_reference))
    return vrs, values


def _output_vrs(cls) -> list[int]:
    return [s.value_reference for s in cls.scalar_variables()
            if s.variable.causality == "output" and s.variable.type == "Real"]


def _run_in_process(cls, steps: int, parameters: dict | None = None) -> np.ndarray:
    comp = cls(**(parameters or {}))
    out_offsets = comp.real_offsets(np.array(_output_vrs(cls)))
    comp.enter_initialization(0.0)
    vrs, vals = _input_pattern(cls, 0)
    comp.set_values(comp.real_offsets(np.array(vrs, dtype=np.intp)), vals)
    comp.exit_initialization()
    rows = [comp.values[out_offsets].copy()]
    for k in range(steps):
        vrs, vals = _input_pattern(cls, k)
        comp.set_values(comp.real_offsets(np.array(vrs, dtype=np.intp)), vals)
        comp.step(k * H, H)
        rows.append(comp.values[out_offsets].copy())
    return np.array(rows)


def _open(path: Path, name: str = "inst") -> tuple[FMU2Slave, str]:
    md = read_model_description(str(path))
    unzipped = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    fmu.instantiate(loggingOn=True)
    return fmu, unzipped


def _run_fmu(fmu: FMU2Slave, cls, steps: int, parameters: dict | None = None) -> np.ndarray:
    for name, value in (parameters or {}).items():
        elements = cls.resolve(name)
        vrs = [e.value_reference for e in elements]
        if elements[0].variable.type == "Integer":
            fmu.setInteger(vrs, [int(value)] * len(vrs))
        else:
            fmu.setReal(vrs, list(np.broadcast_to(np.asarray(value, float).ravel(), (len(elements),))))
    out = _output_vrs(cls)
    fmu.setupExperiment(startTime=0.0, stopTime=steps * H)
    fmu.enterInitializationMode()
    fmu.setReal(*_input_pattern(cls, 0))
    fmu.exitInitializationMode()
    rows = [fmu.getReal(out)]
    for k in range(steps):
        fmu.setReal(*_input_pattern(cls, k))
        fmu.doStep(k * H, H)
        rows.append(fmu.getReal(out))
    return np.array(rows)


def _close(fmu: FMU2Slave, unzipped: str) -> None:
    fmu.terminate()
    fmu.freeInstance()
    shutil.rmtree(unzipped, ignore_errors=True)


@pytest.mark.parametrize("name", components.names())
def test_fmu_is_conformant(fmu_file, name):
    assert check_fmu(fmu_file(name)) == []


@pytest.mark.parametrize("name", components.names())
def test_fmu_matches_the_in_process_component(fmu_file, name):
    cls = components.get(name)
    parameters = SOURCE_PARAMETERS.get(name, {})
    fmu, unzipped = _open(fmu_file(name))
    try:
        got = _run_fmu(fmu, cls, 200, parameters)
    finally:
        _close(fmu, unzipped)
    expected = _run_in_process(cls, 200, parameters)
    assert got.shape == expected.shape
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    assert np.ptp(expected, axis=0).max() > 0, "the comparison must see outputs that change"


def test_model_structure_declares_no_direct_feedthrough(fmu_file):
    md = read_model_description(str(fmu_file("blf_6dof")))
    assert md.outputs and all(u.dependencies == [] for u in md.outputs)
    init = {u.variable.name: u for u in md.initialUnknowns}
    assert "tau[1]" in init and any(d.name == "eta[1]" for d in init["tau[1]"].dependencies)
    md = read_model_description(str(fmu_file("rov")))
    rov_init = {u.variable.name: u for u in md.initialUnknowns}
    assert not any(d.causality == "input" for d in rov_init["eta[1]"].dependencies)
    units = {u.name for u in md.unitDefinitions}
    assert {"m", "rad", "N", "N.m", "m/s", "rad/s"} <= units


def test_all_fmus_load_together_and_two_instances_keep_their_own_parameters(fmu_file):
    opened = []
    try:
        for name in components.names():
            opened.append((name, *_open(fmu_file(name), name)))
        rov = components.get("rov")
        slow = {"nu0": [0.2, 0, 0, 0, 0, 0.1]}
        fast = {"nu0": [1.0, 0.5, 0, 0, 0, -0.3], "parameter_set": "minerva"}
        a, ua = _open(fmu_file("rov"), "rov_a")
        b, ub = _open(fmu_file("rov"), "rov_b")
        opened += [("rov", a, ua), ("rov", b, ub)]
        got_a = _run_fmu(a, rov, 100, slow)
        got_b = _run_fmu(b, rov, 100, {"nu0": fast["nu0"]})
        np.testing.assert_allclose(got_a, _run_in_process(rov, 100, slow), rtol=0, atol=1e-12)
        np.testing.assert_allclose(got_b, _run_in_process(rov, 100, {"nu0": fast["nu0"]}),
                                   rtol=0, atol=1e-12)
        assert not np.allclose(got_a, got_b)
        for name, fmu, _ in opened[:len(components.names())]:
            cls = components.get(name)
            assert np.isfinite(_run_fmu(fmu, cls, 5)).all()
    finally:
        for _, fmu, unzipped in opened:
            _close(fmu, unzipped)


@pytest.mark.parametrize("name", ["rov", "blf_6dof", "l1_6dof"])
def test_state_rollback_and_serialization_are_exact(fmu_file, name):
    cls = components.get(name)
    fmu, unzipped = _open(fmu_file(name))
    out = _output_vrs(cls)
    try:
        fmu.setupExperiment(startTime=0.0, stopTime=1.0)
        fmu.enterInitializationMode()
        fmu.setReal(*_input_pattern(cls, 0))
        fmu.exitInitializationMode()

        def advance(k0, k1):
            for k in range(k0, k1):
                fmu.setReal(*_input_pattern(cls, k))
                fmu.doStep(k * H, H)
            return fmu.getReal(out)

        advance(0, 100)
        state = fmu.getFMUstate()
        blob = fmu.serializeFMUstate(state)
        first = advance(100, 300)
        fmu.setFMUstate(state)
        again = advance(100, 300)
        fmu.setFMUstate(fmu.deSerializeFMUstate(blob))
        third = advance(100, 300)
        fmu.freeFMUstate(state)
        assert first == again == third
    finally:
        _close(fmu, unzipped)


_KEEP_ALIVE: list = []
"""fmpy's varargs logger proxy keeps a process-wide pointer to the last logger installed: a
capture callback must outlive the test that installed it."""


def _log_capture():
    from fmpy import calloc, free
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
    from fmpy.logging import addLoggerProxy
    import ctypes

    lines: list[str] = []
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(
        lambda env, inst, status, cat, msg: lines.append(msg.decode()))
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(ctypes.byref(callbacks))
    _KEEP_ALIVE.append(callbacks)
    return callbacks, lines


def _refused(call, *args) -> None:
    """``call(*args)`` returns fmi2Error (not Discard, not Fatal)."""
    with pytest.raises(FMICallException) as info:
        call(*args)
    assert info.value.status == 3, f"status {info.value.status}, expected fmi2Error"


@pytest.mark.parametrize("plane", ["native", "python"])
def test_bad_calls_return_error_with_a_log_message_and_change_nothing(fmu_file, monkeypatch, plane):
    monkeypatch.setenv("L1FMU_DATA_PLANE", plane)
    path = fmu_file("rov")
    md = read_model_description(str(path))
    unzipped = extract(str(path))
    callbacks, lines = _log_capture()
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bad")
    fmu.instantiate(callbacks=callbacks, loggingOn=True)
    rov = components.get("rov")
    tau1, mass_scale, eta1, pset = (rov.resolve(n)[0].value_reference for n in (
        "tau[1]", "added_mass_scale", "eta[1]", "parameter_set"))
    try:
        _refused(fmu.setReal, [mass_scale], [-5.0])
        assert "added_mass_scale = -5.0 refused: outside its range [0.0, inf]" in lines[-1]
        _refused(fmu.setString, [pset], ["nosuchset"])
        assert "not one of minerva" in lines[-1]
        assert fmu.getReal([mass_scale]) == [1.0] and fmu.getString([pset]) == [b"minerva"]
        fmu.setupExperiment(startTime=0.0, stopTime=0.01)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        for h, needle in ((0.0, "must be positive"), (-1e-3, "must be positive"),
                          (0.02, "past the stop time")):
            _refused(fmu.doStep, 0.0, h)
            assert needle in lines[-1]
        _refused(fmu.doStep, 0.5, 1e-3)
        assert "FMU is at t = 0.0" in lines[-1]
        fmu.setReal([tau1], [float("nan")])
        _refused(fmu.doStep, 0.0, 1e-3)
        assert "tau[1]" in lines[-1] and "not finite" in lines[-1]
        fmu.setReal([tau1], [10.0])
        _refused(fmu.setReal, [mass_scale], [2.0])
        assert "fixed parameters" in lines[-1]
        _refused(fmu.setReal, [eta1], [5.0])
        assert "outputs cannot be set" in lines[-1]
        assert fmu.getReal([mass_scale, eta1]) == [1.0, 0.0], "refused calls change nothing"
        fmu.doStep(0.0, 1e-3)
        assert fmu.getReal([eta1])[0] > 0.0, "a valid step after refused calls works"
    finally:
        _close(fmu, unzipped)


def test_export_is_deterministic_and_the_guid_follows_the_interface(tmp_path, fmu_file):
    again = export(["rov", "blf_6dof"], out=tmp_path)
    for fmu in again:
        reference = fmu_file(fmu.component_type)
        assert fmu.path.read_bytes() == reference.read_bytes()
    rov = components.get("rov")
    changed = type("Changed", (rov,), {"VARIABLES": rov.VARIABLES + (
        Variable("extra", "output", "m", 0.0, description="an added output"),)})
    assert interface_guid("l1fmu_rov", changed) != interface_guid("l1fmu_rov", rov)
    assert interface_guid("l1fmu_rov", rov) == interface_guid("l1fmu_rov", components.get("rov"))


@pytest.fixture(scope="module")
def native_host(tmp_path_factory) -> Path:
    """The C host of tests/fixtures/fmi_host.c, compiled with the system C compiler."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.fail("no C compiler on this machine: the native-host tests need one")
    out = tmp_path_factory.mktemp("host") / "fmi_host"
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run([cc, "-O2", "-Wall", f"-I{headers}", "-o", str(out),
                    str(Path(__file__).parent / "fixtures" / "fmi_host.c"), "-ldl"], check=True)
    return out


def _run_native(host: Path, fmu: Path, tmp: Path, steps: int, sets: dict[int, float],
                outputs: list[int]) -> np.ndarray:
    folder = tmp / fmu.stem
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(folder)
    md = read_model_description(str(fmu))
    args = [str(host), str(folder), md.coSimulation.modelIdentifier, md.guid, repr(H), str(steps)]
    for vr, value in sets.items():
        args += [str(vr), repr(float(value))]
    args += ["--", *map(str, outputs)]
    env = {"PATH": "/usr/bin:/bin"}
    assert "LD_PRELOAD" not in env and "PYTHONPATH" not in env
    proc = subprocess.run(args, capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return np.array([float(line) for line in proc.stdout.split()])


@pytest.mark.parametrize("name", ["rov", "blf_6dof"])
def test_native_host_runs_the_fmu_without_preloading_python(native_host, fmu_file, tmp_path, name):
    cls = components.get(name)
    vrs, values = _input_pattern(cls, 3)
    sets = dict(zip(vrs, values))
    parameters = {"nu0": [0.3, -0.2, 0.1, 0.05, 0.0, 0.1]} if name == "rov" else {}
    for pname, value in parameters.items():
        for element, v in zip(cls.resolve(pname), value):
            sets[element.value_reference] = v
    outputs = _output_vrs(cls)
    got = _run_native(native_host, fmu_file(name), tmp_path, 300, sets, outputs)
    comp = cls(**parameters)
    comp.enter_initialization(0.0)
    comp.set_values(comp.real_offsets(np.array(vrs, dtype=np.intp)), values)
    comp.exit_initialization()
    for k in range(300):
        comp.step(k * H, H)
    expected = comp.values[comp.real_offsets(np.array(outputs))]
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    assert np.abs(expected).max() > 0


def test_check_reports_files_that_are_no_fmu(tmp_path):
    text = tmp_path / "plant.fmu"
    text.write_text("not a zip")
    assert check_fmu(text) == [f"{text} is not an FMU: an FMU is a zip archive"]
    assert check_fmu(tmp_path / "missing.fmu") == [f"no such file: {tmp_path / 'missing.fmu'}"]
