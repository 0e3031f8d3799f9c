"""What FMI adds to one ROV communication step, measured side by side in one run.

One step = set the 12 Real inputs (tau, tau_d), doStep(1 ms), get the 18 Real outputs (eta, nu,
eta_dot). Every FMU is the exported ROV FMU, whose binary is l1fmu's native layer: with the
native data plane (the default) setReal, getReal and doStep run in C and call the component's
compiled kernel; with ``L1FMU_DATA_PLANE=python`` (set here around each instance's
initialisation, where the switch is read) every call goes through Python. Measured in one
process:

* in-process: the component through the master's in-process backend (``DirectSlave``);
* FMU, l1fmu master: the FMU through ``FmuSlave`` (fmpy's ctypes prototypes called directly
  with preallocated arrays, as the master does), native and python data plane;
* FMU, fmpy API: the same FMU through fmpy's ``FMU2Slave.setReal/doStep/getReal``, native and
  python;
* the calls alone, through fmpy's ctypes prototypes: fmi2GetReal (18 outputs), fmi2SetReal
  (12 inputs), fmi2DoStep, next to the ctypes floor (the same prototypes bound to trivial C
  functions that return 0, compiled here with ``cc``) and to the ROV kernel alone (called from
  Python through its numba dispatcher, and its C callback through ctypes);
* the same FMU in the plain C host ``tests/fixtures/fmi_host.c`` (no Python in the host,
  started with ``env -i PATH=/usr/bin:/bin``): fmi2GetReal / fmi2SetReal in ns timed from C,
  doStep per step from the host's wall time (a long run minus a one-step run, so the life
  cycle cancels), and the throughput of two instances in two threads against one, each thread
  running the same number of steps (from the stepping alone, as above, where the two life
  cycles overlapping a little makes it approximate, and from the whole runs).

Run with ``python benchmarks/bench_fmi_step.py``; it exports the ROV FMU to a temporary folder.
The C parts are skipped, with a note, where no C compiler is found.
"""

from __future__ import annotations

import ctypes
import itertools
import shutil
import subprocess
import tempfile
import timeit
import zipfile
from pathlib import Path

import fmpy
import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from l1fmu import components
from l1fmu.components import rov
from l1fmu.cosim.fmu import FmuSlave
from l1fmu.cosim.slave import DirectSlave
from l1fmu.fmi.export import export
from l1fmu.fmi.native import DATA_PLANE_VARIABLE, data_plane

ROOT = Path(__file__).resolve().parents[1]
H = 1e-3
STEPS = 2000
"""Steps per timing of a whole step (best of REPEAT)."""
CALLS = 5000
"""Calls per timing of one call alone (best of CALL_REPEAT: many short timings, so that one
of them falls between the other processes' time slices on a shared machine)."""
REPEAT = 10
CALL_REPEAT = 20
HOST_STEPS = {"native": 4_000_000, "python": 100_000}
"""Steps of the long C-host runs per data plane (the short run has 1)."""
HOST_CALLS = {"native": 200_000, "python": 10_000}
HOST_REPEAT = 3
INPUT_VALUE = 10.0

_FLOOR_SOURCE = r"""
#include <stddef.h>
#include <stdint.h>
int floor_get(void *c, const unsigned *vr, size_t n, double *value) {
    (void)c; (void)vr; (void)n; (void)value; return 0;
}
int floor_step(void *c, double t, double h, int no_prior) {
    (void)c; (void)t; (void)h; (void)no_prior; return 0;
}
int32_t floor_kernel(double t, double h, double *v, int64_t nv, double *x, int64_t nx,
                     double *p, int64_t np) {
    (void)t; (void)h; (void)v; (void)nv; (void)x; (void)nx; (void)p; (void)np; return 0;
}
"""


def _vrs(cls, causality: str) -> np.ndarray:
    return np.array([s.value_reference for s in cls.scalar_variables()
                     if s.variable.causality == causality and s.variable.type == "Real"],
                    dtype=np.intp)


def _per_call_us(fn, number: int = CALLS, repeat: int = CALL_REPEAT) -> float:
    """Best of ``repeat`` timings of ``number`` calls, in µs per call."""
    return min(timeit.repeat(fn, repeat=repeat, number=number)) / number * 1e6


def _time_slave(slave, inputs, outputs, plane: str = "native") -> float:
    slave.enter_initialization(0.0, 1e6)
    with data_plane(plane):
        slave.exit_initialization()
    values = np.full(len(inputs), INPUT_VALUE)
    k = [0]

    def one_step():
        slave.set_real(inputs, values)
        slave.do_step(k[0] * H, H)
        slave.get_real(outputs)
        k[0] += 1

    return _per_call_us(one_step, STEPS, REPEAT)


def _master_step(path: Path, inputs, outputs, plane: str) -> float:
    slave = FmuSlave("rov", path)
    try:
        return _time_slave(slave, inputs, outputs, plane)
    finally:
        slave.close()


def _pointer(a: np.ndarray, ctype):
    return a.ctypes.data_as(ctypes.POINTER(ctype))


def _time_fmpy(path: Path, inputs, outputs, plane: str) -> dict[str, float]:
    """fmpy's API step, then getReal, setReal and doStep alone through its ctypes prototypes."""
    md = read_model_description(str(path))
    folder = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0, stopTime=1e6)
    fmu.enterInitializationMode()
    with data_plane(plane):
        fmu.exitInitializationMode()
    vin, vout, values = inputs.tolist(), outputs.tolist(), [INPUT_VALUE] * len(inputs)
    ticks = itertools.count()

    def one_step():
        fmu.setReal(vin, values)
        fmu.doStep(next(ticks) * H, H)
        fmu.getReal(vout)

    f, c = fmu._functions, fmu.component
    get, set_, step = f["fmi2GetReal"], f["fmi2SetReal"], f["fmi2DoStep"]
    vin_a, vout_a = (np.ascontiguousarray(v, dtype=np.uint32) for v in (inputs, outputs))
    in_values, out_values = np.full(len(inputs), INPUT_VALUE), np.zeros(len(outputs))
    vin_p, vout_p = _pointer(vin_a, ctypes.c_uint), _pointer(vout_a, ctypes.c_uint)
    in_p, out_p = _pointer(in_values, ctypes.c_double), _pointer(out_values, ctypes.c_double)
    nin, nout = len(inputs), len(outputs)
    try:
        result = {"api": _per_call_us(one_step, STEPS, REPEAT)}
        assert get(c, vout_p, nout, out_p) == 0 and set_(c, vin_p, nin, in_p) == 0
        result["get"] = _per_call_us(lambda: get(c, vout_p, nout, out_p))
        result["set"] = _per_call_us(lambda: set_(c, vin_p, nin, in_p))
        result["step"] = _per_call_us(lambda: step(c, next(ticks) * H, H, 1))
        # A refused doStep (out of step with the FMU's time) would be timed as a refusal.
        assert step(c, next(ticks) * H, H, 1) == 0, "doStep was refused during the timing"
        assert np.isfinite(out_values).all()
        result["prototypes"] = (get, step)
        return result
    finally:
        fmu.terminate()
        fmu.freeInstance()
        shutil.rmtree(folder, ignore_errors=True)


def _build_floor(folder: Path, cc: str):
    """Trivial C functions with the signatures of fmi2GetReal, fmi2DoStep and a kernel."""
    source = folder / "floor.c"
    source.write_text(_FLOOR_SOURCE)
    library = folder / "floor.so"
    subprocess.run([cc, "-O2", "-shared", "-fPIC", "-o", str(library), str(source)], check=True)
    return ctypes.CDLL(str(library))


def _time_floor(lib, prototypes, kernel_c, inputs, outputs) -> dict[str, float]:
    get, step = prototypes
    f_get, f_step, f_kernel = lib.floor_get, lib.floor_step, lib.floor_kernel
    for mine, theirs in ((f_get, get), (f_step, step), (f_kernel, kernel_c)):
        mine.argtypes, mine.restype = theirs.argtypes, theirs.restype
    vout_a = np.ascontiguousarray(outputs, dtype=np.uint32)
    out_values = np.zeros(len(outputs))
    vout_p, out_p = _pointer(vout_a, ctypes.c_uint), _pointer(out_values, ctypes.c_double)
    n, c = len(outputs), ctypes.c_void_p(1)
    buf = np.zeros(4)
    bp = _pointer(buf, ctypes.c_double)
    ticks = itertools.count()
    return {
        "get": _per_call_us(lambda: f_get(c, vout_p, n, out_p)),
        "step": _per_call_us(lambda: f_step(c, next(ticks) * H, H, 1)),
        "kernel": _per_call_us(lambda: f_kernel(next(ticks) * H, H, bp, 4, bp, 4, bp, 4)),
    }


def _time_kernel() -> tuple[dict[str, float], object]:
    """The ROV kernel alone on an initialised plant: numba dispatcher, and its cfunc via ctypes."""
    plant = components.get("rov")()
    plant.enter_initialization(0.0)
    plant.exit_initialization()
    plant.v("tau")[:] = INPUT_VALUE
    plant.v("tau_d")[:] = INPUT_VALUE
    values, x, p = plant.values, plant.x, plant.p
    kernel, kernel_c = rov.kernel, rov.native_kernel.ctypes
    vp, xp, pp = (_pointer(a, ctypes.c_double) for a in (values, x, p))
    nv, nx, np_ = len(values), len(x), len(p)
    ticks = itertools.count()
    assert kernel(0.0, H, values, x, p) == 0 and kernel_c(0.0, H, vp, nv, xp, nx, pp, np_) == 0
    result = {
        "jit": _per_call_us(lambda: kernel(next(ticks) * H, H, values, x, p)),
        "cfunc": _per_call_us(lambda: kernel_c(next(ticks) * H, H, vp, nv, xp, nx, pp, np_)),
    }
    assert np.isfinite(values).all() and np.isfinite(x).all()
    return result, kernel_c


# ---- the plain C host ------------------------------------------------------------------------
def _build_host(folder: Path, cc: str) -> tuple[Path | None, str]:
    host = folder / "fmi_host"
    headers = Path(fmpy.__file__).parent / "c-code"
    proc = subprocess.run([cc, "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{headers}",
                           "-o", str(host), str(ROOT / "tests" / "fixtures" / "fmi_host.c"),
                           "-ldl", "-lpthread", "-lm"], check=False, capture_output=True, text=True)
    if proc.returncode != 0:
        return None, proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else "failed"
    return host, ""


def _run_host(host: Path, folder: Path, md, inputs, outputs, plane: str, threads: int,
              steps: int) -> dict[str, float]:
    """One run of the C host; its stderr figures (wall_s, get_ns, set_ns)."""
    args = [str(host), f"--threads={threads}",
            f"--time={HOST_CALLS[plane]}," + ",".join(map(str, inputs)),
            str(folder), md.coSimulation.modelIdentifier, md.guid, repr(H), str(steps)]
    for vr in inputs:
        args += [str(vr), repr(INPUT_VALUE)]
    args += ["--", *map(str, outputs)]
    env = {"PATH": "/usr/bin:/bin"}
    if plane == "python":
        env[DATA_PLANE_VARIABLE] = "python"
    proc = subprocess.run(args, check=False, capture_output=True, text=True, env=env,
                          timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(f"fmi_host exited with {proc.returncode}: {proc.stderr.strip()}")
    got = np.array([float(v) for v in proc.stdout.split()])
    assert got.size == threads * len(outputs) and np.isfinite(got).all()
    figures = {}
    for line in proc.stderr.splitlines():
        key, _, value = line.partition(" ")
        if key in ("wall_s", "get_ns", "set_ns"):
            figures[key] = float(value)
    return figures


def _time_host(host: Path, path: Path, tmp: Path, inputs, outputs) -> dict[str, dict]:
    """Per data plane: get/set ns, doStep ns per step with 1 and 2 threads, wall times."""
    folder = tmp / "rov_extracted"
    with zipfile.ZipFile(path) as zf:
        zf.extractall(folder)
    md = read_model_description(str(path))
    results = {}
    for plane in ("native", "python"):
        n = HOST_STEPS[plane]
        best: dict[tuple[int, int], dict[str, float]] = {}
        for _ in range(HOST_REPEAT):
            for threads in (1, 2):
                for steps in (1, n):
                    run = _run_host(host, folder, md, inputs, outputs, plane, threads, steps)
                    old = best.setdefault((threads, steps), run)
                    for key, value in run.items():
                        old[key] = min(old[key], value)
        per_step = {k: (best[(k, n)]["wall_s"] - best[(k, 1)]["wall_s"]) / (n - 1) * 1e9
                    for k in (1, 2)}
        results[plane] = {
            "steps": n, "get_ns": best[(1, n)]["get_ns"], "set_ns": best[(1, n)]["set_ns"],
            "step_ns": per_step, "wall": {k: best[(k, n)]["wall_s"] for k in (1, 2)},
            "life_cycle": {k: best[(k, 1)]["wall_s"] for k in (1, 2)},
        }
    return results


def main() -> None:
    """Print µs per ROV step for each path, the calls alone and the C host's figures."""
    cls = components.get("rov")
    inputs, outputs = _vrs(cls, "input"), _vrs(cls, "output")
    cc = shutil.which("cc") or shutil.which("gcc")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        path = export(["rov"], tmp)[0].path
        direct = _time_slave(DirectSlave("rov", cls()), inputs, outputs)
        master = {plane: _master_step(path, inputs, outputs, plane)
                  for plane in ("native", "python")}
        api = {plane: _time_fmpy(path, inputs, outputs, plane) for plane in ("native", "python")}
        kernel, kernel_c = _time_kernel()
        floor = host = None
        note = "no C compiler (cc or gcc) found"
        if cc is not None:
            floor = _time_floor(_build_floor(tmp, cc), api["native"]["prototypes"], kernel_c,
                                inputs, outputs)
            host_exe, note = _build_host(tmp, cc)
            if host_exe is not None:
                host = _time_host(host_exe, path, tmp, inputs, outputs)

    nin, nout = len(inputs), len(outputs)
    print(f"one ROV step (set {nin} inputs, doStep 1 ms, get {nout} outputs), "
          f"best of {REPEAT} x {STEPS} steps:")
    print(f"  in-process (DirectSlave)                   {direct:7.2f} us")
    rows = [("FMU, l1fmu FmuSlave, native plane", master["native"]),
            ("FMU, l1fmu FmuSlave, python plane", master["python"]),
            ("FMU, fmpy FMU2Slave API, native plane", api["native"]["api"]),
            ("FMU, fmpy FMU2Slave API, python plane", api["python"]["api"])]
    for label, us in rows:
        print(f"  {label:42s} {us:7.2f} us   FMI adds {us - direct:6.2f} us "
              f"({us / direct:.2f}x in-process)")
    print(f"  FmuSlave python plane / native plane       "
          f"{master['python'] / master['native']:6.2f}x")
    print(f"  fmpy API python plane / native plane       "
          f"{api['python']['api'] / api['native']['api']:6.2f}x")

    print(f"calls alone through fmpy's ctypes prototypes, best of {CALL_REPEAT} x {CALLS} calls:")
    fl = floor or {}
    for key, label, floor_key in (("get", f"fmi2GetReal ({nout} outputs)", "get"),
                                  ("set", f"fmi2SetReal ({nin} inputs)", "get"),
                                  ("step", "fmi2DoStep (1 ms)", "step")):
        nat, py = api["native"][key], api["python"][key]
        over = f"   {nat - fl[floor_key]:+6.3f} us over the ctypes floor" if fl else ""
        print(f"  {label:28s} native {nat:7.3f} us{over}   python {py:7.3f} us "
              f"({py / nat:5.1f}x native)")
    if fl:
        print(f"  ctypes floor: trivial C function, fmi2GetReal's prototype {fl['get']:7.3f} us, "
              f"fmi2DoStep's {fl['step']:7.3f} us, the kernel's {fl['kernel']:7.3f} us")
    print(f"  ROV kernel alone: numba dispatcher {kernel['jit']:7.3f} us, its cfunc through "
          f"ctypes {kernel['cfunc']:7.3f} us"
          + (f" ({kernel['cfunc'] - fl['kernel']:+.3f} us over its floor)" if fl else ""))
    step = api["native"]["step"]
    if fl:
        layer = (step - fl["step"]) - (kernel["cfunc"] - fl["kernel"])
        print(f"  => native fmi2GetReal is within {api['native']['get'] - fl['get']:.3f} us of the "
              f"bare ctypes call; native fmi2DoStep is within {step - kernel['cfunc']:+.3f} us of "
              f"the kernel's cfunc through ctypes ({layer:+.3f} us with each call's ctypes floor "
              f"taken off) and {step - kernel['jit']:+.3f} us of the kernel through its dispatcher")
    else:
        print(f"  => native fmi2DoStep is within {step - kernel['cfunc']:+.3f} us of the kernel's "
              f"cfunc through ctypes, {step - kernel['jit']:+.3f} us of its dispatcher")

    if host is None:
        print(f"C host (tests/fixtures/fmi_host.c): skipped: {note}")
        return
    print(f"C host (tests/fixtures/fmi_host.c, env -i PATH=/usr/bin:/bin), best of {HOST_REPEAT} "
          "runs:")
    for plane, r in host.items():
        one, two = r["step_ns"][1], r["step_ns"][2]
        print(f"  {plane} plane: fmi2GetReal ({nout}) {r['get_ns']:9.1f} ns, fmi2SetReal ({nin}) "
              f"{r['set_ns']:9.1f} ns, doStep {one:9.1f} ns/step "
              f"(({r['wall'][1]:.3f} s - {r['life_cycle'][1]:.3f} s) / {r['steps'] - 1})")
        print(f"    2 threads x {r['steps']} steps: {two:9.1f} ns/step per instance; "
              f"throughput 2 threads / 1 thread {2 * one / two:5.2f} (stepping only), "
              f"{2 * r['wall'][1] / r['wall'][2]:5.2f} (whole runs, life cycle included)")


if __name__ == "__main__":
    main()
