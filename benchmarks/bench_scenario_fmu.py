"""The 100 s x/y mission (``scenarios/rov_xy_sequence_blf.toml``) as one FMU, side by side.

Measured, each as real-time factor (simulated seconds per wall second) over ``--stop`` seconds:

* the scenario FMU (``l1fmu export --scenario``) driven by fmpy at a 1 ms and a 10 ms host
  step, reading every output after every step (one fmi2GetReal of all of them), two ways: with
  fmpy's ``doStep``/``getReal`` (which build ctypes arrays from lists and back on every call:
  about 19 us for the mission's 114 outputs, whatever the FMU) and with fmpy's loaded FMI
  functions on arrays made once (what a compiled host pays);
* ``l1fmu run``'s master on the same scenario: in-process engine and FMU engine;
* fmpy's container FMU (``fmpy.container_fmu``) of the same three component FMUs, Jacobi as
  the container steps, connection types written as the container's loader wants them
  (``Float64``: fmpy writes FMI 2 ``Real``, which it then refuses), reading the same outputs,
  at both host steps; where it cannot be built or run, the reason is printed instead.

The issue's targets: the scenario FMU within 1.2x of the in-process engine at a 10 ms host
step, and faster than the container at every step. Wall times include instantiation and
initialisation. Every configuration runs once per round (the scenario FMU and the container
back to back at each host step), ``--repeat`` rounds one after the other; the best of each is
printed, and each target as the median of the rounds' own ratios, so a slow spell of the
machine does not fall on one side only. Run with
``python benchmarks/bench_scenario_fmu.py [--stop SECONDS] [--repeat N]``; on a loaded machine
label the figures "measured under load".
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import tempfile
import time
import zipfile
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2Real, fmi2True, fmi2ValueReference

from l1fmu.cosim.assembly import build_master
from l1fmu.cosim.scenario import load_scenario
from l1fmu.cosim.scenario_export import export_scenario
from l1fmu.fmi.export import export, fmu_path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "rov_xy_sequence_blf.toml"


def host_rtf(fmu: Path, model_identifier: str, stop: float, h: float, arrays: bool) -> float:
    """fmpy stepping ``fmu`` by ``h`` to ``stop``, reading every output after every step,
    through fmpy's list-based methods or (``arrays``) its loaded functions on arrays made once."""
    md = read_model_description(str(fmu))
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    unzipped = extract(str(fmu))
    wall = time.perf_counter()
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=model_identifier,
                      instanceName="bench")
    slave.instantiate(loggingOn=False)
    slave.setupExperiment(startTime=0.0, stopTime=stop)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    n = int(round(stop / h))
    if arrays:
        do_step, get_real = slave._functions["fmi2DoStep"], slave._functions["fmi2GetReal"]
        vrs, values = (fmi2ValueReference * len(outputs))(*outputs), (fmi2Real * len(outputs))()
        component, count = slave.component, len(outputs)
        for k in range(n):
            if do_step(component, k * h, h, fmi2True) or get_real(component, vrs, count, values):
                raise RuntimeError(f"{model_identifier}: a call failed at t = {k * h}")
    else:
        for k in range(n):
            slave.doStep(k * h, h)
            slave.getReal(outputs)
    slave.terminate()
    slave.freeInstance()
    return stop / (time.perf_counter() - wall)


def get_real_cost(fmu: Path, model_identifier: str,
                  calls: int = 5000) -> tuple[float, float, int]:
    """Microseconds per fmi2GetReal of every output of ``fmu`` (initialised, at t = 0):
    through fmpy's ``getReal`` (lists in and out) and its loaded function on arrays made once;
    and how many outputs."""
    md = read_model_description(str(fmu))
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                      modelIdentifier=model_identifier, instanceName="cost")
    slave.instantiate(loggingOn=False)
    slave.setupExperiment(startTime=0.0, stopTime=1.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    get_real, component = slave._functions["fmi2GetReal"], slave.component
    vrs, values = (fmi2ValueReference * len(outputs))(*outputs), (fmi2Real * len(outputs))()
    t0 = time.perf_counter()
    for _ in range(calls):
        slave.getReal(outputs)
    t1 = time.perf_counter()
    for _ in range(calls):
        get_real(component, vrs, len(outputs), values)
    t2 = time.perf_counter()
    slave.terminate()
    slave.freeInstance()
    return (t1 - t0) / calls * 1e6, (t2 - t1) / calls * 1e6, len(outputs)


def master_rtf(engine: str, stop: float, fmu_dir: Path) -> float:
    """``l1fmu run``'s master on the scenario (recording as the scenario says)."""
    scenario = dataclasses.replace(load_scenario(SCENARIO), stop=stop)
    wall = time.perf_counter()
    build_master(scenario, engine, fmu_dir).run()
    return stop / (time.perf_counter() - wall)


def build_container(fmu_dir: Path, out: Path) -> Path:
    """fmpy's container FMU of the scenario's component FMUs, every recorded output exposed,
    stepping them at the scenario's step (a host step of 10 ms is 10 of them)."""
    from fmpy.container_fmu import Configuration
    from fmpy.container_fmu.cli import create_container_fmu
    from fmpy.container_fmu.config import Component, Connection
    from fmpy.model_description import CoSimulation, DefaultExperiment, ModelDescription

    scenario = load_scenario(SCENARIO)
    comps, variables = {}, {}
    for name, spec in scenario.components.items():
        path = fmu_path(spec.component_type, fmu_dir)
        md = read_model_description(str(path))
        comps[name] = Component(name=name, filename=path, modelDescription=md)
        variables[name] = {v.name: v for v in md.modelVariables}
    container = ModelDescription()
    container.fmiVersion, container.modelName = "2.0", "container"
    container.guid = "{00000000-0000-0000-0000-000000000017}"
    container.coSimulation = CoSimulation()
    container.coSimulation.modelIdentifier = "container_fmu"
    container.coSimulation.fixedInternalStepSize = scenario.step
    container.defaultExperiment = DefaultExperiment(startTime="0", stopTime=str(scenario.stop),
                                                    stepSize=str(scenario.step))
    units = {u.name: u for c in comps.values() for u in c.modelDescription.unitDefinitions}
    container.unitDefinitions = [units[n] for n in sorted(units)]
    mappings = {}
    for full in scenario.record:
        name, _, port = full.partition(".")
        inner = variables[name][port]
        outer = dataclasses.replace(inner, name=full, causality="output") \
            if dataclasses.is_dataclass(inner) else inner
        container.modelVariables.append(outer)
        mappings[outer] = [(comps[name], inner)]
    connections = [Connection(comps[s], [variables[s][sv]], comps[d], [variables[d][dv]])
                   for s, sv, d, dv in scenario.connections]
    config = Configuration(parallelDoStep=False, modelDescription=container,
                           components=list(comps.values()), connections=connections,
                           variableMappings=mappings)
    target = out / "container.fmu"
    (out / "unzipped").mkdir(exist_ok=True)
    create_container_fmu(config, out / "unzipped", target)
    _patch_types(target)
    return target


def _patch_types(fmu: Path) -> None:
    """Connection types ``Real`` -> ``Float64`` in ``resources/container.json`` (the loader of
    fmpy 0.3.32 accepts only FMI 3 names)."""
    with zipfile.ZipFile(fmu) as zf:
        entries = {i.filename: zf.read(i) for i in zf.infolist() if not i.is_dir()}
    config = json.loads(entries["resources/container.json"])
    for c in config["connections"]:
        c["variableType"] = {"Real": "Float64"}.get(c["variableType"], c["variableType"])
    entries["resources/container.json"] = json.dumps(config, indent=1).encode()
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in entries.items():
            zf.writestr(name, data)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--stop", type=float, default=100.0, help="simulated seconds")
    parser.add_argument("--repeat", type=int, default=5,
                        help="rounds; each runs every configuration once")
    args = parser.parse_args()
    hosts = [(f"{h * 1000:g} ms, {'arrays' if arrays else 'fmpy lists'}", h, arrays)
             for arrays in (False, True) for h in (1e-3, 1e-2)]
    inproc, fmi = "l1fmu run, in-process engine", "l1fmu run, FMU engine"
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        export(["reference_6", "rov", "blf_6dof"], folder)
        fmu = export_scenario(SCENARIO, folder)
        mid = read_model_description(str(fmu)).coSimulation.modelIdentifier
        runs = {inproc: lambda: master_rtf("direct", args.stop, folder),
                fmi: lambda: master_rtf("fmi", args.stop, folder)}
        try:
            container = build_container(folder, folder)
        except Exception as exc:  # the container is fmpy's: report how it fails
            print(f"fmpy container: failed: {type(exc).__name__}: {exc}")
            container = None
        for label, h, arrays in hosts:   # each pair back to back: a slow spell hits both
            runs[f"scenario FMU, host step {label}"] = \
                lambda h=h, arrays=arrays: host_rtf(fmu, mid, args.stop, h, arrays)
            if container is not None:
                runs[f"fmpy container, host step {label}"] = lambda h=h, arrays=arrays: \
                    host_rtf(container, "container_fmu", args.stop, h, arrays)
        lists_us, arrays_us, n_outputs = get_real_cost(fmu, mid)
        samples: dict[str, list[float]] = {label: [] for label in runs}
        for _ in range(args.repeat):
            for label, run in runs.items():
                samples[label].append(run())
    print(f"\n{args.stop:g} s of the x/y mission; real-time factor, best of {args.repeat} "
          "interleaved rounds (higher is faster)")
    for label, rtfs in samples.items():
        print(f"  {label:48s} {max(rtfs):8.1f}x")
    print(f"\none fmi2GetReal of the scenario FMU's {n_outputs} outputs: "
          f"{lists_us:.1f} us through fmpy's getReal, {arrays_us:.1f} us on arrays made once")
    print("\ntargets, as the median (lowest-highest) of the rounds' own ratios: scenario FMU / "
          "container (above 1); in-process / scenario FMU at 10 ms (at most 1.2)")

    def ratio(top: str, bottom: str) -> str:
        values = sorted(a / b for a, b in zip(samples[top], samples[bottom]))
        return f"{statistics.median(values):.2f} ({values[0]:.2f}-{values[-1]:.2f})"

    for label, _, _ in hosts:
        ours, theirs = f"scenario FMU, host step {label}", f"fmpy container, host step {label}"
        line = f"  host step {label:18s} vs container " + \
            (ratio(ours, theirs) if theirs in samples else "-")
        if label.startswith("10 ms"):
            line += f", in-process / scenario FMU {ratio(inproc, ours)}"
        print(line)


if __name__ == "__main__":
    main()
