"""What a sweep run spends on its scenario before it builds a master, per run: parsing and
validating the TOML dict with the run's values (``parse_scenario``, what workers did) against
replacing the varied components' parameters in the scenario parsed once
(``l1fmu.sweep.spec.varied_scenario``, what they do now).

The ROV position task with the BLF controller, varying one parameter of each of its two
components. The two ways are timed in alternating rounds, and the best round of each is
printed with the machine's load average.

Run with ``python benchmarks/bench_sweep_scenario.py [--runs 30] [--rounds 5]``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from l1fmu.cosim.scenario import parse_scenario
from l1fmu.cosim.tomlpos import tomllib
from l1fmu.sweep.spec import apply_parameters, varied_scenario

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=30, help="runs per round")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    path = ROOT / "scenarios" / "rov_position_blf.toml"
    text = path.read_text()
    data = tomllib.loads(text)
    base = parse_scenario(data, str(path), text, path.parent)
    runs = [{"ctrl.gamma_theta": 1e4 * (1 + k), "rov.added_mass_scale": 0.9 + 0.01 * k}
            for k in range(args.runs)]

    def full() -> None:
        for params in runs:
            parse_scenario(apply_parameters(tomllib.loads(text), params), str(path), text,
                           path.parent)

    def reused() -> None:
        for params in runs:
            varied_scenario(base, data, params, text)

    best = {"parse per run": float("inf"), "parsed once": float("inf")}
    for _ in range(args.rounds):
        for name, way in (("parse per run", full), ("parsed once", reused)):
            t0 = time.perf_counter()
            way()
            best[name] = min(best[name], (time.perf_counter() - t0) / args.runs)
    print(f"load average {os.getloadavg()[0]:.2f}; best of {args.rounds} rounds of "
          f"{args.runs} runs")
    for name, seconds in best.items():
        print(f"  {name:14s} {seconds * 1e3:7.2f} ms per run")


if __name__ == "__main__":
    main()
