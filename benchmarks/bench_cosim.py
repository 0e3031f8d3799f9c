"""Co-simulation speed on the 100 s x/y step sequence (Fig. 12-13), side by side in one run.

The scenario is ``scenarios/rov_xy_sequence_blf.toml`` plus the disturbance stand-in of the
disturbed scenarios (a ``disturbance_6`` into ``rov.tau_d``), so four blocks run: reference,
disturbance, ROV plant and BLF controller, at a 1 ms communication step. Measured here:

* l1fmu's master, in-process engine (components stepped directly);
* l1fmu's master, FMU engine (all four as FMUs through fmpy), Gauss-Seidel as the scenario says;
* l1fmu's master, FMU engine, Jacobi (libcosim's ordering);
* libcosimpy on the same FMUs (``l1fmu ssp`` package, Jacobi);
* the in-process and FMU engines again with the two sources at a 10 ms step (step multiple 10:
  the set-point table changes on the 10 ms grid, so the reference is exactly the same; the
  slow disturbance is held for 10 ms).

It prints wall time, real-time factor, the ratios the co-simulation issue targets, and a per-step
breakdown of the FMU engine (time inside setReal / doStep / getReal vs in the master).
Run with ``python benchmarks/bench_cosim.py [--stop SECONDS]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

from l1fmu.cosim.scenario import build_master, parse_scenario
from l1fmu.cosim.ssp import step_nanoseconds, write_ssp
from l1fmu.fmi.export import export

ROOT = Path(__file__).resolve().parents[1]
DISTURBANCE = {"type": "disturbance_6", "parameters": {
    "amplitudes": [[100.0, 0, 0], [100.0, 0, 0], [60.0, 0, 0], [20.0, 0, 0], [20.0, 0, 0],
                   [40.0, 0, 0]],
    "frequencies": [[0.5, 0, 0], [0.3, 0, 0], [0.4, 0, 0], [0.2, 0, 0], [0.25, 0, 0],
                    [0.5, 0, 0]],
    "phases": [[0.0, 0, 0], [1.5707963267948966, 0, 0], [0.0, 0, 0], [0.0, 0, 0],
               [1.5707963267948966, 0, 0], [0.0, 0, 0]]}}


def scenario(stop: float, algorithm: str, source_multiple: int = 1):
    """The benchmark scenario with the given horizon (s), ordering and sources' step multiple."""
    data = tomllib.loads((ROOT / "scenarios" / "rov_xy_sequence_blf.toml").read_text())
    data["experiment"]["stop"] = stop
    data["components"]["dist"] = dict(DISTURBANCE, step_multiple=source_multiple)
    data["components"]["ref"]["step_multiple"] = source_multiple
    data["connections"].append("dist.tau_d -> rov.tau_d")
    data["algorithm"] = {"kind": algorithm}
    data.pop("metrics", None)
    return parse_scenario(data, source="xy_sequence_disturbed", base_dir=ROOT / "scenarios")


def run_master(sc, engine: str, fmu_dir: Path):
    """Wall time (s) and timing of one run of l1fmu's master."""
    master = build_master(sc, engine, fmu_dir)
    t0 = time.perf_counter()
    master.run()
    return time.perf_counter() - t0, master.timing


def run_libcosim(sc, fmu_dir: Path, folder: Path) -> float:
    """Wall time (s) of libcosim running the same FMUs from an SSP package (loading excluded)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ssp = write_ssp(sc, folder / "bench.ssp", fmu_dir)
    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_ssp_file(str(ssp))
    _, _, stop_ns = step_nanoseconds(sc)
    t0 = time.perf_counter()
    assert execution.simulate_until(stop_ns)
    wall = time.perf_counter() - t0
    del execution
    return wall


def main() -> None:
    """Run the four measurements and print the comparison."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop", type=float, default=100.0, help="horizon in s (default 100)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        fmu_dir = Path(tmp)
        export(["reference_6", "disturbance_6", "rov", "blf_6dof"], fmu_dir)
        gs = scenario(args.stop, "gauss-seidel")
        jac = scenario(args.stop, "jacobi")
        steps = gs.n_steps
        direct, _ = run_master(gs, "direct", fmu_dir)
        fmi, timing = run_master(gs, "fmi", fmu_dir)
        fmi_jacobi, _ = run_master(jac, "fmi", fmu_dir)
        cosim = run_libcosim(jac, fmu_dir, fmu_dir)
        slow_sources = scenario(args.stop, "gauss-seidel", source_multiple=10)
        direct_mr, _ = run_master(slow_sources, "direct", fmu_dir)
        fmi_mr, _ = run_master(slow_sources, "fmi", fmu_dir)
    sim = args.stop
    print(f"x/y step sequence + disturbance, {sim:g} s at 1 ms ({steps} steps), 4 blocks:")
    rows = [("l1fmu master, in-process", direct), ("l1fmu master, FMUs (Gauss-Seidel)", fmi),
            ("l1fmu master, FMUs (Jacobi)", fmi_jacobi), ("libcosimpy, same FMUs (Jacobi)", cosim),
            ("in-process, sources at 10 ms", direct_mr), ("FMUs, sources at 10 ms", fmi_mr)]
    for label, wall in rows:
        print(f"  {label:36s} {wall:7.2f} s  {sim / wall:6.1f}x real time  "
              f"{wall / steps * 1e6:7.1f} us/step")
    print(f"  FMU engine / in-process         {fmi / direct:5.2f}  (target <= 2)")
    print(f"  FMU engine (Jacobi) / libcosim  {fmi_jacobi / cosim:5.2f}  (target <= 1)")
    print(f"  FMU engine real-time factor     {sim / fmi:5.1f}  (target >= 10); with the "
          f"reference and disturbance at a 10 ms step: {sim / fmi_mr:.1f} "
          f"({fmi_mr / direct_mr:.2f} x in-process)")
    per = {k: getattr(timing, k) / steps * 1e6 for k in ("set_real", "do_step", "get_real")}
    master_us = timing.master / steps * 1e6
    print("  FMU engine per step: " + ", ".join(f"{k} {v:.1f} us" for k, v in per.items())
          + f", master {master_us:.1f} us (total {timing.total / steps * 1e6:.1f} us)")


if __name__ == "__main__":
    main()
