"""What streaming ``results.csv`` costs, side by side in one run.

The 100 s x/y mission of ``bench_cosim.py`` (reference, disturbance, ROV, BLF controller as
four FMUs, FMU engine), recording every output of every component, at the scenario's
decimation (20) and at every step (decimation 1). Each case is run three times, interleaved:

* **memory**: the master's run alone, results kept in memory (no file);
* **at the end**: the same, then the whole ``results.csv`` written once (how ``l1fmu run``
  wrote it before streaming: same text, one write);
* **streamed**: rows appended every ``FLUSH_INTERVAL_S`` of wall time while the run goes,
  flushed and fsynced, the complete file renamed at the end (``l1fmu run`` today).

It prints the median wall time of each and the ratios: the cost of streaming is streamed /
at the end; the cost of writing text at all is at the end / memory.
Run with ``python benchmarks/bench_results.py [--stop SECONDS]``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from bench_cosim import scenario

from l1fmu.cosim.assembly import build_master
from l1fmu.fmi.export import export
from l1fmu.runfolder import FLUSH_INTERVAL_S, ResultsStream


def run(sc, fmu_dir: Path, folder: Path, mode: str) -> float:
    """Wall time (s) of one run in ``mode`` (memory, at the end, streamed)."""
    master = build_master(sc, "fmi", fmu_dir)
    stream = ResultsStream(folder, float("inf") if mode == "at the end" else FLUSH_INTERVAL_S)
    t0 = time.perf_counter()
    result = master.run(on_rows=None if mode != "streamed" else stream.update)
    if mode != "memory":
        stream.close(result)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--stop", type=float, default=100.0, help="horizon, s (default 100)")
    args = parser.parse_args()
    modes = ("memory", "at the end", "streamed")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        fmu_dir = tmp / "fmus"
        export(["reference_6", "disturbance_6", "rov", "blf_6dof"], fmu_dir)
        for decimation in (20, 1):
            sc = scenario(args.stop, "gauss-seidel")
            sc.decimation = decimation
            times: dict[str, list[float]] = {m: [] for m in modes}
            for _ in range(3):
                for mode in modes:
                    times[mode].append(run(sc, fmu_dir, tmp, mode))
            med = {m: statistics.median(v) for m, v in times.items()}
            rows = sc.n_steps // decimation + 1
            size = (tmp / "results.csv").stat().st_size / 1e6
            print(f"decimation {decimation}: {rows} rows x {len(sc.record) + 1} columns, "
                  f"results.csv {size:.1f} MB")
            for mode in modes:
                print(f"  {mode:11s} {med[mode]:7.3f} s  (runs: "
                      f"{', '.join(f'{t:.3f}' for t in times[mode])})")
            print(f"  streaming cost: streamed / at the end = "
                  f"{med['streamed'] / med['at the end']:.3f}"
                  f" ({100 * (med['streamed'] / med['at the end'] - 1):+.1f} %; target < +2 %)")
            print(f"  text output: at the end / memory = {med['at the end'] / med['memory']:.2f}")


if __name__ == "__main__":
    main()
