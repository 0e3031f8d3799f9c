"""What initial-value propagation costs: ``Master._initialize`` against a bare initialisation.

The bare one is what a master needs without any propagation: every slave enters and leaves
initialisation mode and its outputs are read once. The difference is the propagation (one pass
in initialisation mode, inputs set and sources read again before each slave leaves, outputs
read after each leaves and once more). Measured on the ROV position task (scenarios/
rov_position_blf.toml: reference, ROV and BLF controller) on the FMU engine and in process,
each master freshly built and timed around the initialisation alone; medians of the repeats.

Run with ``python benchmarks/bench_init.py [--repeat 20] [--engine fmi direct]``; FMUs are
exported into ``fmus/`` when missing or stale.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from l1fmu.cosim.master import Master
from l1fmu.cosim.assembly import build_master
from l1fmu.cosim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "rov_position_blf.toml"


def bare_initialize(master: Master) -> None:
    """Enter and leave initialisation mode, read every output once: no propagation."""
    for slave in master.slaves:
        slave.enter_initialization(master.start, master.stop)
    for i, slave in enumerate(master.slaves):
        master._start_vals.append(slave.get_real(master._in_vrs[i]).copy())
    for slave in master.slaves:
        slave.exit_initialization()
    for i in range(len(master.slaves)):
        master._refresh(i)


def time_once(scenario, engine: str, initialize) -> float:
    """Seconds of one initialisation on a freshly built master."""
    master = build_master(scenario, engine)
    try:
        t0 = time.perf_counter()
        initialize(master)
        return time.perf_counter() - t0
    finally:
        master.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=20)
    parser.add_argument("--engine", nargs="+", default=["fmi", "direct"])
    args = parser.parse_args()
    scenario = load_scenario(SCENARIO)
    for engine in args.engine:
        time_once(scenario, engine, Master._initialize)   # warm-up: exports, caches, imports
        full, bare = [], []
        for _ in range(args.repeat):
            full.append(time_once(scenario, engine, Master._initialize))
            bare.append(time_once(scenario, engine, bare_initialize))
        f, b = statistics.median(full), statistics.median(bare)
        print(f"{engine:6s} initialisation with propagation {f * 1e3:8.3f} ms, bare "
              f"{b * 1e3:8.3f} ms, propagation adds {(f - b) * 1e3:8.3f} ms "
              f"(median of {args.repeat})")


if __name__ == "__main__":
    main()
