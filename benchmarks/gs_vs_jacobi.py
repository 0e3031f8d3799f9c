"""How far Gauss-Seidel and Jacobi orderings differ on the paper's scenarios.

For every scenario under ``scenarios/`` (or those named on the command line) this runs the
in-process engine twice, once with ``algorithm.kind = "gauss-seidel"`` (the scenario's order)
and once with ``"jacobi"`` (libcosim's ordering, one step of delay on every connection), every
communication point recorded, and prints

* the largest absolute difference of every recorded signal (the worst few by name, and
  ``max |Δη|`` over the pose elements where the scenario has a plant with ``eta``); angles
  (unit rad) are compared modulo 2π, since the yaw of the velocity tasks wraps at ±π,
* each metric of the scenario under both orderings and their difference.

Run with ``python benchmarks/gs_vs_jacobi.py [SCENARIO ...] [--keep-decimation] [--top N]``.
``--keep-decimation`` records at the scenario's own decimation (metrics exactly as
``l1fmu run`` prints them); by default every step is recorded.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

from l1fmu.metrics.evaluate import evaluate
from l1fmu.cosim.master import SimulationFailed
from l1fmu.cosim.scenario import load_scenario
from l1fmu.errors import L1fmuError
from l1fmu.runner import simulate

ROOT = Path(__file__).resolve().parents[1]


def run(scenario, algorithm: str):
    """Simulate in-process with the given ordering; returns the result and the wall time."""
    t0 = time.perf_counter()
    result = simulate(dataclasses.replace(scenario, algorithm=algorithm), "direct")
    return result, time.perf_counter() - t0


def _fmt(value) -> str:
    if value is None:
        return "not settled"
    return f"{value:.6g}"


def compare(path: Path, keep_decimation: bool, top: int) -> None:
    scenario = load_scenario(path)
    if not keep_decimation:
        scenario = dataclasses.replace(scenario, decimation=1)
    print(f"\n== {path.name}: {scenario.title}")
    print(f"   {scenario.stop - scenario.start:g} s at {scenario.step:g} s, recorded every "
          f"{scenario.decimation} step(s); scenario ordering {scenario.algorithm}")
    try:
        gs, t_gs = run(scenario, "gauss-seidel")
        ja, t_ja = run(scenario, "jacobi")
    except SimulationFailed as exc:
        print(f"   run failed: {exc}")
        return
    print(f"   wall time: Gauss-Seidel {t_gs:.1f} s, Jacobi {t_ja:.1f} s")
    diff = gs.data - ja.data
    for j, column in enumerate(gs.columns):   # angles: the difference modulo 2 pi (yaw wraps)
        comp, _, var = column.partition(".")
        port = scenario.components[comp].ports.get(var)
        if port is not None and port.unit == "rad":
            diff[:, j] = (diff[:, j] + np.pi) % (2 * np.pi) - np.pi
    diff = np.abs(diff)
    worst = np.nanmax(diff, axis=0)
    scale = np.nanmax(np.abs(gs.data), axis=0)
    order = np.argsort(-worst)
    print(f"   largest |GS - Jacobi| of the {len(gs.columns)} recorded signals:")
    for j in order[:top]:
        k = int(np.nanargmax(diff[:, j]))
        rel = worst[j] / scale[j] if scale[j] > 0 else math.nan
        print(f"     {gs.columns[j]:24s} {worst[j]:11.4g}  ({rel:8.2%} of its peak "
              f"{scale[j]:.4g}; at t = {gs.time[k]:.3f} s)")
    eta = [j for j, c in enumerate(gs.columns) if c.split(".", 1)[1].startswith("eta[")]
    if eta:
        j = max(eta, key=lambda j: worst[j])
        each = ", ".join(f"{gs.columns[i].split('.', 1)[1]} {worst[i]:.3g}" for i in eta)
        print(f"   max |Δη| = {worst[j]:.4g} ({gs.columns[j]}); per element: {each}")
    if scenario.metrics:
        m_gs, m_ja = evaluate(scenario.metrics, gs), evaluate(scenario.metrics, ja)
        print(f"   {'metric':32s} {'Gauss-Seidel':>14s} {'Jacobi':>14s} {'Jacobi - GS':>12s} "
              f"{'relative':>9s}")
        for target, values in m_gs.items():
            for name, a in values.items():
                b = m_ja[target][name]
                d = r = ""
                if a is not None and b is not None:
                    d = f"{b - a:12.4g}"
                    r = f"{(b - a) / abs(a):9.2%}" if a else ""
                label = f"{target} {name}"
                print(f"   {label:32s} {_fmt(a):>14s} {_fmt(b):>14s} {d:>12s} {r:>9s}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", type=Path,
                        help="scenario files (default: every scenarios/*.toml)")
    parser.add_argument("--keep-decimation", action="store_true",
                        help="record at the scenario's decimation instead of every step")
    parser.add_argument("--top", type=int, default=6, help="signals listed per scenario")
    args = parser.parse_args(argv)
    paths = args.scenarios or sorted((ROOT / "scenarios").glob("*.toml"))
    if not paths:
        print("no scenarios found", file=sys.stderr)
        return 1
    for path in paths:
        try:
            compare(path, args.keep_decimation, args.top)
        except L1fmuError as exc:
            print(f"\n== {path.name}: skipped: {exc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
