"""The exported FMUs: conformance, agreement with the in-process components, native hosts,
several instances in one process, state rollback, refused calls and export determinism."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from l1fmu import components
from l1fmu.cosim import fmu as fmu_module
from l1fmu.fmi.check import check_fmu
from l1fmu.fmi.export import export
from l1fmu.fmi.model_description import interface_guid
from l1fmu.components.base import Variable

from fmu_helpers import (H, SOURCE_PARAMETERS, close_fmu, input_pattern, log_capture, open_fmu,
                         output_vrs, run_fmu, run_in_process, run_native)

@pytest.mark.parametrize("name", components.names())
def test_fmu_is_conformant(fmu_file, name):
    found = check_fmu(fmu_file(name))  # no problem, none of the standard's recommendations missed
    assert (found.problems, found.warnings, found.notes) == ([], [], [])
    assert fmpy.supported_platforms(str(fmu_file(name))) == ["linux64"]


@pytest.mark.parametrize("name", components.names())
def test_fmu_matches_the_in_process_component(fmu_file, name):
    cls = components.get(name)
    parameters = SOURCE_PARAMETERS.get(name, {})
    fmu, unzipped = open_fmu(fmu_file(name))
    try:
        got = run_fmu(fmu, cls, 200, parameters)
    finally:
        close_fmu(fmu, unzipped)
    expected = run_in_process(cls, 200, parameters)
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
            opened.append((name, *open_fmu(fmu_file(name), name)))
        rov = components.get("rov")
        slow = {"nu0": [0.2, 0, 0, 0, 0, 0.1]}
        fast = {"nu0": [1.0, 0.5, 0, 0, 0, -0.3], "parameter_set": "minerva"}
        a, ua = open_fmu(fmu_file("rov"), "rov_a")
        b, ub = open_fmu(fmu_file("rov"), "rov_b")
        opened += [("rov", a, ua), ("rov", b, ub)]
        got_a = run_fmu(a, rov, 100, slow)
        got_b = run_fmu(b, rov, 100, {"nu0": fast["nu0"]})
        np.testing.assert_allclose(got_a, run_in_process(rov, 100, slow), rtol=0, atol=1e-12)
        np.testing.assert_allclose(got_b, run_in_process(rov, 100, {"nu0": fast["nu0"]}),
                                   rtol=0, atol=1e-12)
        assert not np.allclose(got_a, got_b)
        for name, fmu, _ in opened[:len(components.names())]:
            cls = components.get(name)
            assert np.isfinite(run_fmu(fmu, cls, 5)).all()
    finally:
        for _, fmu, unzipped in opened:
            close_fmu(fmu, unzipped)


@pytest.mark.parametrize("name", ["rov", "blf_6dof", "l1_6dof"])
def test_state_rollback_and_serialization_are_exact(fmu_file, name):
    cls = components.get(name)
    fmu, unzipped = open_fmu(fmu_file(name))
    out = output_vrs(cls)
    try:
        fmu.setupExperiment(startTime=0.0, stopTime=1.0)
        fmu.enterInitializationMode()
        fmu.setReal(*input_pattern(cls, 0))
        fmu.exitInitializationMode()

        def advance(k0, k1):
            for k in range(k0, k1):
                fmu.setReal(*input_pattern(cls, k))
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
        close_fmu(fmu, unzipped)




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
    callbacks, lines = log_capture()
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bad")
    fmu.instantiate(callbacks=callbacks, loggingOn=True)
    rov = components.get("rov")
    tau1, mass_scale, eta1, pset = (rov.resolve(n)[0].value_reference for n in (
        "tau[1]", "added_mass_scale", "eta[1]", "parameter_set"))
    try:
        _refused(fmu.setReal, [mass_scale], [-5.0])
        assert lines[-1] == ("setting added_mass_scale refused: 'added_mass_scale' = -5 is below "
                             "its minimum 0")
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
        close_fmu(fmu, unzipped)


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


@pytest.mark.parametrize("name", ["rov", "blf_6dof"])
def test_native_host_runs_the_fmu_without_preloading_python(native_host, fmu_file, tmp_path, name):
    cls = components.get(name)
    vrs, values = input_pattern(cls, 3)
    sets = dict(zip(vrs, values))
    parameters = {"nu0": [0.3, -0.2, 0.1, 0.05, 0.0, 0.1]} if name == "rov" else {}
    for pname, value in parameters.items():
        for element, v in zip(cls.resolve(pname), value):
            sets[element.value_reference] = v
    outputs = output_vrs(cls)
    got = run_native(native_host, fmu_file(name), tmp_path, 300, sets, outputs)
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
    assert check_fmu(text).problems == [f"{text} is not an FMU: an FMU is a zip archive"]
    missing = tmp_path / "missing.fmu"
    assert check_fmu(missing).problems == [f"no such file: {missing}"]


def _slave_opened_and_closed(path):
    fmu_module.FmuSlave("rov", path).close()


def _fmpy_opened_and_closed(path):
    close_fmu(*open_fmu(path))


@pytest.mark.parametrize("load", [_slave_opened_and_closed, _fmpy_opened_and_closed],
                         ids=["slave", "test-helper"])
def test_two_threads_loading_fmus_at_once_keep_the_working_folder(fmu_file, monkeypatch,
                                                                  tmp_path, load):
    """fmpy changes into the binary's folder while it loads one, and the working folder is the
    process's: two threads loading at once, each restoring what it found, left the process in
    the other's binary folder, which was removed with that instance (every later FMU load and
    numba compile of the process failed: "No such file or directory", in two CI runs; the
    second time from the tests' own helper, in a test that steps FMUs from two threads)."""
    real, loads = fmu_module.FMU2Slave, []

    def slow_load(*args, **kwargs):
        loads.append(1)
        os.chdir(tmp_path)  # as fmpy does around loading, for long enough to overlap
        time.sleep(0.2)
        return real(*args, **kwargs)
    monkeypatch.setattr(fmu_module, "FMU2Slave", slow_load)
    before = os.getcwd()
    with ThreadPoolExecutor(2) as pool:
        list(pool.map(load, [fmu_file("rov")] * 2))
    assert os.getcwd() == before
    assert len(loads) == 2  # both went through the one loader


def test_the_suite_fails_the_test_that_leaves_a_removed_working_folder(tmp_path):
    """The guard in conftest.py names the culprit, instead of the tests after it failing."""
    shutil.copy(Path(__file__).parent / "conftest.py", tmp_path)
    (tmp_path / "test_culprit.py").write_text(
        "import os, tempfile\n\n"
        "def test_culprit():\n"
        "    os.chdir(tempfile.mkdtemp())\n"
        "    os.rmdir(os.getcwd())\n\n"
        "def test_after():\n"
        "    assert os.path.abspath('x')\n")
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           str(tmp_path)], capture_output=True, text=True, cwd=tmp_path,
                          timeout=300)
    # the culprit errs in its teardown; the test after it runs in the restored folder
    assert "2 passed, 1 error" in proc.stdout, proc.stdout[-2000:]
    assert "ERROR test_culprit.py::test_culprit" in proc.stdout
    assert "Failed: the test left the process in a removed working folder" in proc.stdout
