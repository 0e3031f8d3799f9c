"""What FMI adds to one ROV communication step, measured side by side in one run.

One step = set the 12 Real inputs (tau, tau_d), doStep(1 ms), get the 18 Real outputs (eta, nu,
eta_dot). Measured three ways on the same machine in the same process:

* in-process: the component through the master's in-process backend (``DirectSlave``);
* FMU, l1fmu master: the exported FMU through ``FmuSlave`` (fmpy's ctypes prototypes called
  directly with preallocated arrays, as the master does);
* FMU, fmpy API: the same FMU through fmpy's ``FMU2Slave.setReal/doStep/getReal``.

Run with ``python benchmarks/bench_fmi_step.py``; it exports the ROV FMU to a temporary folder.
"""

from __future__ import annotations

import shutil
import tempfile
import timeit
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from l1fmu import components
from l1fmu.cosim.fmu import FmuSlave
from l1fmu.cosim.slave import DirectSlave
from l1fmu.fmi.export import export

H = 1e-3
STEPS = 5000


def _vrs(cls, causality: str) -> np.ndarray:
    return np.array([s.value_reference for s in cls.scalar_variables()
                     if s.variable.causality == causality and s.variable.type == "Real"],
                    dtype=np.intp)


def _time_slave(slave, inputs, outputs) -> float:
    slave.enter_initialization(0.0, 1e6)
    slave.exit_initialization()
    values = np.full(len(inputs), 10.0)
    k = [0]

    def one_step():
        slave.set_real(inputs, values)
        slave.do_step(k[0] * H, H)
        slave.get_real(outputs)
        k[0] += 1

    return min(timeit.repeat(one_step, repeat=5, number=STEPS)) / STEPS * 1e6


def _time_fmpy(path: Path, inputs, outputs) -> float:
    md = read_model_description(str(path))
    folder = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder,
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bench")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0, stopTime=1e6)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    vin, vout, values = inputs.tolist(), outputs.tolist(), [10.0] * len(inputs)
    k = [0]

    def one_step():
        fmu.setReal(vin, values)
        fmu.doStep(k[0] * H, H)
        fmu.getReal(vout)
        k[0] += 1

    try:
        return min(timeit.repeat(one_step, repeat=5, number=STEPS)) / STEPS * 1e6
    finally:
        fmu.terminate()
        fmu.freeInstance()
        shutil.rmtree(folder, ignore_errors=True)


def main() -> None:
    """Print µs per ROV step for each path and what FMI adds."""
    cls = components.get("rov")
    inputs, outputs = _vrs(cls, "input"), _vrs(cls, "output")
    with tempfile.TemporaryDirectory() as tmp:
        path = export(["rov"], Path(tmp))[0].path
        direct = _time_slave(DirectSlave("rov", cls()), inputs, outputs)
        fmu_slave = FmuSlave("rov", path)
        try:
            ours = _time_slave(fmu_slave, inputs, outputs)
        finally:
            fmu_slave.close()
        api = _time_fmpy(path, inputs, outputs)
    print(f"one ROV step (set {len(inputs)} inputs, doStep 1 ms, get {len(outputs)} outputs), "
          f"best of 5 x {STEPS} steps:")
    print(f"  in-process (DirectSlave)        {direct:7.1f} us")
    print(f"  FMU through l1fmu's FmuSlave    {ours:7.1f} us   FMI adds {ours - direct:6.1f} us "
          f"({ours / direct:.1f}x)")
    print(f"  FMU through fmpy FMU2Slave API  {api:7.1f} us   FMI adds {api - direct:6.1f} us "
          f"({api / direct:.1f}x)")


if __name__ == "__main__":
    main()
