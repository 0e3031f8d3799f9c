"""The cost of an FMI 3.0 component in the master next to FMI 2.0, on the same plant exported both
ways: the StateSpace-like C fixture of tests/fixtures/fmi3 (FMI 3.0, arrays u[1] -> y[2]) and its
FMI 2.0 twin (the same model code, scalar elements), which compute the same bits.

Measured in one process, for each version:

* per call through ``FmuSlave`` from Python (what the master's Python loop calls): set u[1],
  doStep(1 ms), get y[1..2], in µs per call (best of REPEAT timings of CALLS calls);
* per communication step of a master run: two instances of the plant cross-connected
  (a.y[1] -> b.u, b.y[1] -> a.u; Jacobi, as the outputs depend on the inputs), STEPS steps,
  through the compiled loop and through the Python loop (``L1FMU_MASTER_LOOP=python``), in µs
  per step (best of REPEAT runs: ``Master.timing.total``, initialisation included, over the
  steps).

Each FMI 3.0 figure is printed next to the FMI 2.0 one, with their ratio (FMI 3.0 / FMI 2.0).
Run with ``python benchmarks/bench_fmi3.py``; it builds the fixtures in a temporary folder with
the system C compiler. On a shared machine label the figures "measured under load".
"""

from __future__ import annotations

import os
import sys
import tempfile
import timeit
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from fmi3_fixtures import build_statespace, build_statespace2  # noqa: E402

from l1fmu.cosim.fmu import FmuSlave  # noqa: E402
from l1fmu.cosim.assembly import build_master  # noqa: E402
from l1fmu.cosim.scenario import parse_scenario  # noqa: E402

H = 1e-3
CALLS = 5000
STEPS = 20000
REPEAT = 7


def per_call(path: Path) -> dict[str, float]:
    """µs per setReal, doStep and getReal of one instance, from Python."""
    slave = FmuSlave("plant", path)
    try:
        u, y = slave.resolve("u")[0].value_reference, [p.value_reference
                                                       for p in slave.resolve("y")]
        u_vr, y_vrs, value = np.array([u]), np.array(y), np.array([0.1])
        slave.enter_initialization(0.0, 1e9)
        slave.exit_initialization()
        t = [0.0]

        def step() -> None:
            slave.do_step(t[0], H)
            t[0] += H

        calls = {"setReal": lambda: slave.set_real(u_vr, value), "doStep": step,
                 "getReal": lambda: slave.get_real(y_vrs)}
        return {name: 1e6 * min(timeit.repeat(fn, number=CALLS, repeat=REPEAT)) / CALLS
                for name, fn in calls.items()}
    finally:
        slave.close()


def per_step(path: Path, loop: str) -> float:
    """µs per communication step of a master run of two cross-connected instances."""
    os.environ["L1FMU_MASTER_LOOP"] = loop
    scenario = parse_scenario({
        "experiment": {"start": 0.0, "stop": STEPS * H, "step": H},
        "algorithm": {"kind": "jacobi"},
        "components": {"a": {"fmu": str(path), "parameters": {"x0": [0.1, 0.0]}},
                       "b": {"fmu": str(path)}},
        "connections": ["a.y[1] -> b.u[1]", "b.y[1] -> a.u[1]"],
        "record": {"variables": ["a.y[1]"], "decimation": 100}})
    best = np.inf
    for _ in range(REPEAT):
        master = build_master(scenario, "direct")
        master.run()
        best = min(best, master.timing.total)
    return 1e6 * best / STEPS


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        fmus = {"FMI 2.0": build_statespace2(tmp), "FMI 3.0": build_statespace(tmp)}
        calls = {v: per_call(p) for v, p in fmus.items()}
        steps = {v: {loop: per_step(p, loop) for loop in ("native", "python")}
                 for v, p in fmus.items()}
    print("per call through FmuSlave, µs       FMI 2.0   FMI 3.0   ratio")
    for name in ("setReal", "doStep", "getReal"):
        a, b = calls["FMI 2.0"][name], calls["FMI 3.0"][name]
        print(f"  {name:<34}{a:8.3f}  {b:8.3f}  {b / a:6.2f}")
    print("per master step, two instances, µs   FMI 2.0   FMI 3.0   ratio")
    for loop in ("native", "python"):
        a, b = steps["FMI 2.0"][loop], steps["FMI 3.0"][loop]
        print(f"  {loop + ' loop':<34}{a:8.3f}  {b:8.3f}  {b / a:6.2f}")


if __name__ == "__main__":
    main()
