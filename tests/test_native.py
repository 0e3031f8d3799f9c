"""The native data plane of the FMUs: the same results as the Python path, honest statuses in a
native host, safe log messages, threads, states that travel between processes, kernels that
never need the interpreter, and whole processes that exit cleanly."""

from __future__ import annotations

import ctypes
import json
import os
import shutil
import subprocess
import sys
import threading
import time
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from numba import cfunc

from l1fmu import components
from l1fmu.components.kernel import KERNEL_SIGNATURE, MESSAGES, STATUS_NONFINITE
from l1fmu.fmi.native import DATA_PLANE_VARIABLE

from fmu_helpers import (H, SOURCE_PARAMETERS, close_fmu, log_capture, native_env, open_fmu,
                         output_vrs, run_fmu, run_in_process)
from notices import error_lines

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = Path(__file__).parent / "fixtures"
NATIVE_ENV = native_env()


def _vr(name: str, element: str) -> int:
    return components.get(name).resolve(element)[0].value_reference


@pytest.mark.parametrize("name", components.names())
def test_native_and_python_data_planes_give_bit_identical_outputs(fmu_file, monkeypatch, name):
    cls = components.get(name)
    runs = {}
    for plane in ("native", "python"):
        monkeypatch.setenv(DATA_PLANE_VARIABLE, plane)
        fmu, unzipped = open_fmu(fmu_file(name))
        try:
            runs[plane] = run_fmu(fmu, cls, 300, SOURCE_PARAMETERS.get(name, {}))
        finally:
            close_fmu(fmu, unzipped)
    np.testing.assert_array_equal(runs["native"], runs["python"])
    expected = run_in_process(cls, 300, SOURCE_PARAMETERS.get(name, {}))
    np.testing.assert_allclose(runs["native"], expected, rtol=0, atol=1e-12)
    assert np.ptp(expected, axis=0).max() > 0


def test_a_paper_scenario_is_bit_identical_on_both_data_planes(fmu_dir, monkeypatch, tmp_path):
    from l1fmu.cosim.scenario import load_scenario
    from l1fmu.runner import simulate

    text = (ROOT / "scenarios" / "rov_position_blf.toml").read_text()
    path = tmp_path / "short.toml"
    path.write_text(text.replace("stop = 20.0", "stop = 2.0"))
    results = {}
    for plane in ("native", "python"):
        monkeypatch.setenv(DATA_PLANE_VARIABLE, plane)
        results[plane] = simulate(load_scenario(path), engine="fmi", fmu_dir=fmu_dir)
    native, python = results["native"], results["python"]
    assert native.columns == python.columns and len(native.time) == len(python.time) > 100
    np.testing.assert_array_equal(native.data, python.data)
    direct = simulate(load_scenario(path), engine="direct")
    np.testing.assert_allclose(native.data, direct.data, rtol=0, atol=1e-12)


WITH_INPUTS = [n for n in components.names()
               if any(v.causality == "input" for v in components.get(n).variables())]


@pytest.mark.parametrize("plane,message", [
    ("native", f"doStep at t = 0 failed: {MESSAGES[STATUS_NONFINITE]}"),
    ("python", "doStep at t = 0.0 failed: KernelFailure: step from t = 0 s: "
               f"{MESSAGES[STATUS_NONFINITE]}"),
])
@pytest.mark.parametrize("name", WITH_INPUTS)
def test_a_failing_kernel_returns_error_and_the_fmu_stays_failed(fmu_file, monkeypatch, plane,
                                                                 message, name):
    # every input at 1e308 is finite (so the step is not refused) but overflows in the kernel;
    # the two paths word the failure differently, which also shows which one stepped
    monkeypatch.setenv(DATA_PLANE_VARIABLE, plane)
    callbacks, lines = log_capture()
    fmu, unzipped = open_fmu(fmu_file(name), callbacks=callbacks)
    inputs = [s.value_reference for s in components.get(name).scalar_variables()
              if s.variable.causality == "input"]
    try:
        fmu.setupExperiment(startTime=0.0, stopTime=1.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        fmu.setReal(inputs, [1e308] * len(inputs))
        for _ in range(2):
            with pytest.raises(FMICallException) as info:
                fmu.doStep(0.0, H)
            assert info.value.status == 3
        assert lines[-2] == message
        assert "the FMU failed earlier" in lines[-1]
        assert not [line for line in lines if "native layer" in line], "the layer was found"
    finally:
        close_fmu(fmu, unzipped)


HOSTILE = "%s%n%%%d %08x ünïcødé ✓"


def test_log_messages_reach_the_host_verbatim_whatever_they_contain(fmu_file):
    callbacks, lines = log_capture()
    fmu, unzipped = open_fmu(fmu_file("rov"), callbacks=callbacks)
    try:
        with pytest.raises(FMICallException):
            fmu.setString([_vr("rov", "parameter_set")], [HOSTILE])
        assert f"'parameter_set' = {HOSTILE!r} is not one of" in lines[-1]
    finally:
        close_fmu(fmu, unzipped)


def test_fmpy_with_its_own_logger_survives_a_hostile_string(fmu_file):
    script = (
        "import sys\nfrom fmpy import simulate_fmu\n"
        "try:\n"
        f"    simulate_fmu(sys.argv[1], stop_time=0.01, step_size=0.001, debug_logging=True,\n"
        f"                 start_values={{'parameter_set': {HOSTILE!r}}})\n"
        "except Exception as exc:\n"
        "    print('refused:', exc)\n")
    proc = subprocess.run([sys.executable, "-c", script, str(fmu_file("rov"))],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert HOSTILE in proc.stdout and "refused: fmi2SetString failed with status 3" in proc.stdout


def _extract(fmu: Path, tmp: Path) -> tuple[Path, str, str]:
    folder = tmp / fmu.stem
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(folder)
    md = read_model_description(str(fmu))
    return folder, md.coSimulation.modelIdentifier, md.guid


def _host(host: Path, *args) -> subprocess.CompletedProcess:
    return subprocess.run([str(host), *map(str, args)], capture_output=True, text=True,
                          env=NATIVE_ENV, timeout=120)


def test_a_controller_started_outside_its_barrier_fails_initialisation_with_error(
        native_host, fmu_file, tmp_path):
    folder, mid, guid = _extract(fmu_file("blf_6dof"), tmp_path)
    proc = _host(native_host, "--expect-init-error", folder, mid, guid, H, 10,
                 _vr("blf_6dof", "e_x0[1]"), 2.0)
    assert proc.returncode == 0, proc.stderr
    assert "start is outside the barrier constraints" in proc.stderr
    inside = _host(native_host, "--expect-init-error", folder, mid, guid, H, 10,
                   _vr("blf_6dof", "e_x0[1]"), 0.5)
    assert inside.returncode == 4, "a start inside the barrier initialises: OK, not Error"


def test_a_native_host_gets_error_for_nan_inputs_and_bad_steps(native_host, fmu_file, tmp_path):
    folder, mid, guid = _extract(fmu_file("rov"), tmp_path)
    proc = _host(native_host, f"--bad-calls={_vr('rov', 'tau[1]')}", folder, mid, guid, H, 20,
                 "--", _vr("rov", "eta[1]"))
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count("logStatusError] doStep") == 3
    assert "input tau[1] is not finite" in proc.stderr


def test_the_layer_does_not_link_libpython(fmu_file, tmp_path):
    """It finds the interpreter at run time (a libpython of the exporting environment linked in
    would tie the FMU to it, and load a second Python into a host of another build)."""
    layer = tmp_path / "layer.so"
    with zipfile.ZipFile(fmu_file("rov")) as zf:
        layer.write_bytes(zf.read("binaries/linux64/l1fmu_rov.so"))
    dynamic = subprocess.run(["readelf", "-d", str(layer)], capture_output=True, text=True,
                             check=True).stdout
    assert "(NEEDED)" in dynamic and "libpython" not in dynamic


def test_two_threads_of_a_native_host_step_two_instances_correctly(native_host, fmu_file,
                                                                    tmp_path):
    folder, mid, guid = _extract(fmu_file("rov"), tmp_path)
    outputs = output_vrs(components.get("rov"))
    args = [folder, mid, guid, H, 500, _vr("rov", "tau[1]"), 200.0, _vr("rov", "tau[6]"), 30.0,
            "--", *outputs]
    one = _host(native_host, "--threads=1", *args)
    two = _host(native_host, "--threads=2", *args)
    assert one.returncode == 0 and two.returncode == 0, one.stderr + two.stderr
    assert "instantiate_s " in one.stderr and "instantiate_s " in two.stderr
    single = np.array(one.stdout.split(), dtype=float)
    both = np.array(two.stdout.split(), dtype=float).reshape(2, -1)
    np.testing.assert_array_equal(both[0], single)
    np.testing.assert_array_equal(both[1], single)
    comp = components.create("rov")
    comp.enter_initialization(0.0)
    comp.exit_initialization()
    comp.v("tau")[[0, 5]] = [200.0, 30.0]
    for k in range(500):
        comp.step(k * H, H)
    np.testing.assert_allclose(single, comp.values[comp.real_offsets(np.array(outputs))],
                               rtol=0, atol=1e-12)


def test_two_python_threads_step_two_instances_each_with_its_own_result(fmu_file):
    rov = components.get("rov")
    parameters = {"a": {"nu0": [0.2, 0, 0, 0, 0, 0.1]},
                  "b": {"nu0": [1.0, 0.5, 0, 0, 0, -0.3], "parameter_set": "rexrov"}}
    results, errors = {}, []

    def work(label: str) -> None:
        try:
            fmu, unzipped = open_fmu(fmu_file("rov"), label)
            try:
                results[label] = run_fmu(fmu, rov, 2000, parameters[label])
            finally:
                close_fmu(fmu, unzipped)
        except Exception as exc:   # noqa: BLE001 - reported by the assertion below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(label,)) for label in parameters]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=300)
    assert not errors and set(results) == set(parameters)
    for label, params in parameters.items():
        np.testing.assert_allclose(results[label], run_in_process(rov, 2000, params),
                                   rtol=0, atol=1e-12)
    assert not np.allclose(results["a"], results["b"])


_STATE_SCRIPT = r'''
import json, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
from fmpy.fmi2 import FMU2Slave
from fmpy import extract, read_model_description
from l1fmu import components
from fmu_helpers import H, input_pattern, output_vrs, set_parameters

mode, path, name, k1, k2, state_file = sys.argv[2:8]
parameters = json.loads(sys.argv[8])
k1, k2 = int(k1), int(k2)
cls = components.get(name)
md = read_model_description(path)
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                modelIdentifier=md.coSimulation.modelIdentifier, instanceName=mode)
fmu.instantiate()
out = output_vrs(cls)


def advance(k0, k1):
    for k in range(k0, k1):
        fmu.setReal(*input_pattern(cls, k))
        fmu.doStep(k * H, H)


if mode != "fresh":
    set_parameters(fmu, cls, parameters)
    fmu.setupExperiment(startTime=0.0, stopTime=k2 * H)
    fmu.enterInitializationMode()
    fmu.setReal(*input_pattern(cls, 0))
    fmu.exitInitializationMode()
if mode == "save":
    advance(0, k1)
    with open(state_file, "wb") as f:
        f.write(bytes(fmu.serializeFMUstate(fmu.getFMUstate())))
else:
    with open(state_file, "rb") as f:
        blob = f.read()
    try:
        fmu.setFMUstate(fmu.deSerializeFMUstate(blob))
    except Exception as exc:
        print(json.dumps({"refused": str(exc)}))
        sys.exit(0)
advance(k1, k2)
print(json.dumps({"outputs": fmu.getReal(out)}))
fmu.terminate()
fmu.freeInstance()
'''


def _state_run(tmp_path: Path, mode: str, fmu: Path, name: str, state: Path,
               parameters: dict | None = None, k1: int = 150, k2: int = 400) -> dict:
    script = tmp_path / "state.py"
    script.write_text(_STATE_SCRIPT)
    proc = subprocess.run([sys.executable, str(script), str(Path(__file__).parent), mode, str(fmu),
                           name, str(k1), str(k2), str(state), json.dumps(parameters or {})],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("name", components.names())
def test_a_state_saved_in_one_process_continues_bit_identically_in_a_fresh_one(fmu_file, tmp_path,
                                                                               name):
    state = tmp_path / "state.bin"
    parameters = SOURCE_PARAMETERS.get(name, {})
    saved = _state_run(tmp_path, "save", fmu_file(name), name, state, parameters)
    restored = _state_run(tmp_path, "fresh", fmu_file(name), name, state)
    assert restored == saved
    assert saved["outputs"] != _state_run(tmp_path, "save", fmu_file(name), name, state,
                                          parameters, k1=150, k2=380)["outputs"]


def test_a_state_restores_its_own_fixed_parameters_and_a_foreign_state_is_refused(fmu_file,
                                                                                 tmp_path):
    state = tmp_path / "rexrov.bin"
    rexrov = {"parameter_set": "rexrov", "nu0": [0.5, 0, 0.1, 0, 0, 0.2]}
    saved = _state_run(tmp_path, "save", fmu_file("rov"), "rov", state, rexrov)
    into_minerva = _state_run(tmp_path, "initialised", fmu_file("rov"), "rov", state,
                              {"parameter_set": "minerva"})
    assert into_minerva == saved
    minerva = _state_run(tmp_path, "save", fmu_file("rov"), "rov", tmp_path / "m.bin",
                         {"parameter_set": "minerva", "nu0": rexrov["nu0"]})
    assert minerva != saved, "the vehicles differ, so restoring the parameters mattered"
    foreign = _state_run(tmp_path, "fresh", fmu_file("blf_6dof"), "blf_6dof", state)
    assert "fmi2SetFMUstate failed with status 3" in foreign["refused"]
    garbage = tmp_path / "garbage.bin"
    garbage.write_bytes(b"not a state")
    assert "status 3" in _state_run(tmp_path, "fresh", fmu_file("rov"), "rov", garbage)["refused"]


@pytest.fixture(scope="module")
def call_in_thread(tmp_path_factory):
    """``call_in_thread`` of tests/fixtures/kernel_thread.c, loaded with the GIL held (PyDLL)."""
    cc = shutil.which("cc") or shutil.which("gcc")
    out = tmp_path_factory.mktemp("kernel_thread") / "kernel_thread.so"
    subprocess.run([cc, "-shared", "-fPIC", "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", "-o",
                    str(out), str(FIXTURES / "kernel_thread.c"), "-lpthread"], check=True)
    fn = ctypes.PyDLL(str(out)).call_in_thread
    P = ctypes.POINTER(ctypes.c_double)
    fn.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, P, ctypes.c_int64, P,
                   ctypes.c_int64, P, ctypes.c_int64, ctypes.c_double,
                   ctypes.POINTER(ctypes.c_int32)]
    fn.restype = ctypes.c_int

    def call(address: int, t: float, h: float, values, x, p, timeout: float = 10.0) -> int | None:
        status = ctypes.c_int32(99)
        arrays = [np.ascontiguousarray(a, dtype=float) for a in (values, x, p)]
        ptrs = [a.ctypes.data_as(P) for a in arrays]
        rc = fn(address, t, h, ptrs[0], len(arrays[0]), ptrs[1], len(arrays[1]), ptrs[2],
                len(arrays[2]), timeout, ctypes.byref(status))
        return status.value if rc == 0 else None

    return call


@cfunc(KERNEL_SIGNATURE)
def _raising_kernel(t, h, values, n_values, x, n_x, p, n_p):
    return int(1.0 / (values[0] * 0.0))


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_the_thread_check_sees_a_kernel_that_needs_the_interpreter(call_in_thread):
    # numba's default error model raises ZeroDivisionError, which takes the GIL: the call times out
    assert call_in_thread(_raising_kernel.address, 0.0, H, np.ones(1), np.zeros(1), np.zeros(1),
                          timeout=1.0) is None
    time.sleep(0.5)   # the stray thread gets the GIL now and reports its exception in this test


@pytest.mark.parametrize("name", components.names())
def test_every_kernel_returns_a_status_from_another_thread_while_the_gil_is_held(call_in_thread,
                                                                                 name):
    comp = components.create(name)
    comp.enter_initialization(0.0)
    comp.exit_initialization()
    address = type(comp).native_kernel.address
    for fill in (np.nan, np.inf, 0.0):
        values = np.full_like(comp.values, fill)
        status = call_in_thread(address, 0.0, H, values, comp.x.copy(), comp.p.copy())
        assert status is not None, f"{name}: the kernel did not return with {fill} inputs"
        again = type(comp).kernel(0.0, H, np.full_like(comp.values, fill), comp.x.copy(),
                                  comp.p.copy())
        assert status == again, "the C callback and the Python call agree"
        if fill != 0.0 or "rk4_step" in comp._layout.slices:
            assert status != 0, f"{name}: {fill} everywhere must be reported as a failure"


def _short_scenario(tmp_path: Path) -> Path:
    text = (ROOT / "scenarios" / "rov_position_blf.toml").read_text()
    path = tmp_path / "short.toml"
    path.write_text(text.replace("stop = 20.0", "stop = 0.05"))
    return path


@pytest.mark.stress
def test_twenty_runs_through_fmus_all_exit_cleanly(fmu_dir, tmp_path):
    """pythonfmu's double release at exit crashed 2 of 22 runs before the fix: 20 clean runs
    catch a crash that frequent with 85 % chance (the sure check of the fix is the valgrind
    probe in test_third_party.py; 50 runs took 83 s of the suite's 15 min)."""
    scenario = _short_scenario(tmp_path)
    exe = Path(sys.executable).with_name("l1fmu")

    def run(k: int) -> tuple[int, str]:
        proc = subprocess.run([str(exe), "run", str(scenario), "--out", str(tmp_path / f"o{k}"),
                               "--fmu-dir", str(fmu_dir)], capture_output=True, text=True,
                              timeout=300)
        return proc.returncode, proc.stderr[-500:]

    with ThreadPoolExecutor(os.cpu_count() or 2) as pool:
        outcomes = list(pool.map(run, range(20)))
    failed = [(k, rc, err) for k, (rc, err) in enumerate(outcomes) if rc != 0]
    assert not failed, f"{len(failed)} of 20 runs failed, first: {failed[0]}"


@pytest.mark.stress
def test_two_threads_instantiating_at_once_both_get_their_instance(native_host, fmu_file,
                                                                   tmp_path):
    """Both threads of the host instantiate the same FMU at the same moment, so both import
    its Python module at once (before the layer serialised instantiation, 6 of 40 processes
    failed: "partially initialized module 'l1fmu.components.rov'")."""
    folder, mid, guid = _extract(fmu_file("rov"), tmp_path)
    args = ["--threads=2", folder, mid, guid, H, 5, _vr("rov", "tau[1]"), 200.0, "--",
            _vr("rov", "eta[1]")]
    with ThreadPoolExecutor(os.cpu_count() or 2) as pool:
        outcomes = list(pool.map(lambda _: _host(native_host, *args), range(20)))
    failed = [p.stderr for p in outcomes if p.returncode != 0]
    assert not failed, f"{len(failed)} of 20 failed:\n{failed[0][-600:]}"


@pytest.mark.stress
def test_twenty_native_host_processes_all_exit_cleanly(native_host, fmu_file, tmp_path):
    folder, mid, guid = _extract(fmu_file("rov"), tmp_path)
    args = [folder, mid, guid, H, 50, _vr("rov", "tau[1]"), 10.0, "--", _vr("rov", "eta[1]")]
    with ThreadPoolExecutor(os.cpu_count() or 2) as pool:
        outcomes = list(pool.map(lambda _: _host(native_host, *args), range(20)))
    codes = [p.returncode for p in outcomes]
    worst = outcomes[codes.index(max(codes, key=abs))]
    assert codes == [0] * 20, f"exit codes {sorted(set(codes))}: {worst.stderr[-500:]}"
    assert len({p.stdout for p in outcomes}) == 1


def _parallel(commands: list[list[str]], env: dict) -> list[subprocess.CompletedProcess]:
    with ThreadPoolExecutor(len(commands)) as pool:
        return list(pool.map(lambda cmd: subprocess.run(cmd, capture_output=True, text=True,
                                                        env=env, timeout=600), commands))


def test_two_exports_into_one_folder_at_once_both_succeed_with_identical_fmus(tmp_path):
    exe = str(Path(sys.executable).with_name("l1fmu"))
    names = ["reference_6", "rov", "blf_6dof"]
    alone = tmp_path / "alone"
    export = [exe, "export", *names, "--out", str(alone)]
    assert _parallel([export], dict(os.environ))[0].returncode == 0
    for k in range(3):
        folder = tmp_path / f"fmus{k}"
        procs = _parallel([[exe, "export", *names, "--out", str(folder)]] * 2, dict(os.environ))
        assert [p.returncode for p in procs] == [0, 0], procs[0].stderr + procs[1].stderr
        assert sorted(p.name for p in folder.iterdir()) == sorted(
            [".l1fmu-export.lock", *(f"l1fmu_{n}.fmu" for n in names)])
        for n in names:
            fmu = f"l1fmu_{n}.fmu"
            assert (folder / fmu).read_bytes() == (alone / fmu).read_bytes()


def test_two_runs_at_once_on_a_fresh_fmu_folder_both_succeed_or_one_is_refused(tmp_path):
    """Two runs on a fresh FMU folder both export what they need and succeed; two runs into one
    --out: the second to start is refused at once (exit 2, one line), or both succeed one after
    the other; the folder always holds one complete run."""
    exe = str(Path(sys.executable).with_name("l1fmu"))
    scenario = _short_scenario(tmp_path)
    for k in range(3):
        fmus = tmp_path / f"fmus{k}"
        procs = _parallel([[exe, "run", str(scenario), "--out", str(tmp_path / f"out{k}_{j}"),
                            "--fmu-dir", str(fmus), "--quiet"] for j in range(2)], dict(os.environ))
        assert [p.returncode for p in procs] == [0, 0], procs[0].stderr + procs[1].stderr
        exported = [sum(line.startswith("exporting ") for line in p.stderr.splitlines())
                    for p in procs]  # not "waiting for another l1fmu process to finish exporting"
        assert sorted(exported) == [0, 3], exported  # one exports, the other waits and uses them
        first, second = ((tmp_path / f"out{k}_{j}" / "results.csv").read_text() for j in range(2))
        assert first == second and len(first.splitlines()) == 50 // 10 + 2  # header, t = 0
        assert not list(fmus.glob("*.tmp"))
    shared = tmp_path / "shared"
    refused = 0
    for _ in range(3):
        procs = _parallel([[exe, "run", str(scenario), "--out", str(shared), "--fmu-dir",
                            str(tmp_path / "fmus0"), "--quiet"]] * 2, dict(os.environ))
        codes = sorted(p.returncode for p in procs)
        assert codes in ([0, 0], [0, 2]), procs[0].stderr + procs[1].stderr
        if codes == [0, 2]:
            refused += 1
            err = error_lines(next(p.stderr for p in procs if p.returncode == 2))
            assert len(err) == 1, err
            assert err[0].startswith(f"error: --out {shared} is in use by another l1fmu run (pid ")
        assert (shared / "results.csv").read_text() == first, "complete, never two runs mixed"
        assert json.loads((shared / "run.json").read_text())["status"] == "done"
        assert sorted(p.name for p in shared.iterdir()) == [".l1fmu-run.lock", "metrics.json",
                                                            "results.csv", "run.json"]
    print(f"one of two runs refused in {refused} of 3 tries")
