"""What the FMU tests share: input patterns, running an FMU through fmpy or a native host, and
capturing its log lines."""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.logging import addLoggerProxy

from l1fmu.cosim.fmu import load_fmu2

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


def input_pattern(cls, k: int) -> tuple[list[int], list[float]]:
    """Time-varying, smooth, small values for every Real input at step ``k``."""
    vrs, values = [], []
    for s in cls.scalar_variables():
        if s.variable.causality == "input":
            vrs.append(s.value_reference)
            values.append(0.1 * np.sin(0.5 * k * H + s.value_reference))
    return vrs, values


def output_vrs(cls) -> list[int]:
    return [s.value_reference for s in cls.scalar_variables()
            if s.variable.causality == "output" and s.variable.type == "Real"]


def run_in_process(cls, steps: int, parameters: dict | None = None) -> np.ndarray:
    comp = cls(**(parameters or {}))
    out_offsets = comp.real_offsets(np.array(output_vrs(cls)))
    comp.enter_initialization(0.0)
    vrs, vals = input_pattern(cls, 0)
    comp.set_values(comp.real_offsets(np.array(vrs, dtype=np.intp)), vals)
    comp.exit_initialization()
    rows = [comp.values[out_offsets].copy()]
    for k in range(steps):
        vrs, vals = input_pattern(cls, k)
        comp.set_values(comp.real_offsets(np.array(vrs, dtype=np.intp)), vals)
        comp.step(k * H, H)
        rows.append(comp.values[out_offsets].copy())
    return np.array(rows)


def open_fmu(path: Path, name: str = "inst", callbacks=None) -> tuple[FMU2Slave, str]:
    """An extracted, instantiated FMU (logging on) and its extraction folder."""
    md = read_model_description(str(path))
    unzipped = extract(str(path))
    fmu = load_fmu2(md, unzipped, name)
    fmu.instantiate(loggingOn=True, callbacks=callbacks)
    return fmu, unzipped


def set_parameters(fmu: FMU2Slave, cls, parameters: dict) -> None:
    """Set parameters by base or element name, each with the setter of its type."""
    for name, value in parameters.items():
        elements = cls.resolve(name)
        vrs = [e.value_reference for e in elements]
        kind = elements[0].variable.type
        if kind == "Integer":
            fmu.setInteger(vrs, [int(value)] * len(vrs))
        elif kind == "String":
            fmu.setString(vrs, [str(value)] * len(vrs))
        elif kind == "Boolean":
            fmu.setBoolean(vrs, [bool(value)] * len(vrs))
        else:
            fmu.setReal(vrs, list(np.broadcast_to(np.asarray(value, float).ravel(),
                                                  (len(elements),))))


def run_fmu(fmu: FMU2Slave, cls, steps: int, parameters: dict | None = None) -> np.ndarray:
    """Outputs at t = 0 and after each of ``steps`` steps, with ``input_pattern`` inputs."""
    set_parameters(fmu, cls, parameters or {})
    out = output_vrs(cls)
    fmu.setupExperiment(startTime=0.0, stopTime=steps * H)
    fmu.enterInitializationMode()
    fmu.setReal(*input_pattern(cls, 0))
    fmu.exitInitializationMode()
    rows = [fmu.getReal(out)]
    for k in range(steps):
        fmu.setReal(*input_pattern(cls, k))
        fmu.doStep(k * H, H)
        rows.append(fmu.getReal(out))
    return np.array(rows)


def close_fmu(fmu: FMU2Slave, unzipped: str) -> None:
    fmu.terminate()
    fmu.freeInstance()
    shutil.rmtree(unzipped, ignore_errors=True)

_KEEP_ALIVE: list = []
"""fmpy's varargs logger proxy keeps a process-wide pointer to the last logger installed: a
capture callback must outlive the test that installed it."""


def log_capture():
    lines: list[str] = []
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(
        lambda env, inst, status, cat, msg: lines.append(msg.decode()))
    callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(ctypes.byref(callbacks))
    _KEEP_ALIVE.append(callbacks)
    return callbacks, lines


def native_env(**extra: str) -> dict[str, str]:
    """What a native host gets: PATH=/usr/bin:/bin, no LD_PRELOAD, no PYTHONPATH, no virtual
    environment; XDG_CACHE_HOME if this process has one (where the FMUs' code and its compiled
    kernels are cached), and ``extra``."""
    env = {"PATH": "/usr/bin:/bin", **extra}
    if os.environ.get("XDG_CACHE_HOME"):
        env.setdefault("XDG_CACHE_HOME", os.environ["XDG_CACHE_HOME"])
    return env


def host_process(host: Path, fmu: Path, folder: Path, steps: int, sets: dict[int, float],
                 outputs: list[int], env: dict[str, str]) -> subprocess.CompletedProcess:
    """The C host on ``fmu`` (extracted into ``folder`` unless it is there) for ``steps``
    steps of H, setting ``sets`` (value reference -> value) and printing ``outputs``."""
    if not folder.exists():
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(folder)
    md = read_model_description(str(fmu))
    args = [str(host), str(folder), md.coSimulation.modelIdentifier, md.guid, repr(H), str(steps)]
    for vr, value in sets.items():
        args += [str(vr), repr(float(value))]
    return subprocess.run([*args, "--", *map(str, outputs)], capture_output=True, text=True,
                          env=env, timeout=300)


def run_native(host: Path, fmu: Path, tmp: Path, steps: int, sets: dict[int, float],
                outputs: list[int]) -> np.ndarray:
    proc = host_process(host, fmu, tmp / fmu.stem, steps, sets, outputs, native_env())
    assert proc.returncode == 0, proc.stderr
    return np.array([float(line) for line in proc.stdout.split()])
