"""Co-simulation speed on the 100 s x/y step sequence (Fig. 12-13), side by side in one run.

The scenario is ``scenarios/rov_xy_sequence_blf.toml`` plus the disturbance stand-in of the
disturbed scenarios (a ``disturbance_6`` into ``rov.tau_d``), so four blocks run: reference,
disturbance, ROV plant and BLF controller, at a 1 ms communication step. The FMUs' binary is
l1fmu's native layer: with the native data plane (the default) setReal, getReal and doStep run
in C through the component's compiled kernel; with ``L1FMU_DATA_PLANE=python`` (set here around
a run, since it is read when each instance finishes initialisation) every call goes through
Python. Measured here:

* l1fmu's master, in-process engine (components stepped directly);
* l1fmu's master, FMU engine (all four as FMUs through fmpy), Gauss-Seidel as the scenario says,
  native and python data plane;
* l1fmu's master, FMU engine, Jacobi (libcosim's ordering);
* libcosimpy on the same FMUs (``l1fmu ssp`` package, Jacobi), native data plane; and, over a
  shorter horizon (``--libcosim-python-stop``, default 10 s: the python path is slow there),
  native and python data plane side by side for the speed-up;
* the in-process and FMU engines again with the two sources at a 10 ms step (step multiple 10:
  the set-point table changes on the 10 ms grid, so the reference is exactly the same; the
  slow disturbance is held for 10 ms).

It prints wall time, real-time factor and µs per step of each, the ratios the co-simulation
performance issue targets (FMU engine real-time factor >= 50, FMU engine / in-process <= 1.2,
libcosim native / python speed-up >= 4), and a per-step breakdown of the FMU engine (time inside
setReal / doStep / getReal vs in the master) on both data planes. Wall times include each
run's initialisation and closing (under 0.1 s for the FMU engine; libcosim's loading is left
out), which weigh in at a short ``--stop``.
Run with ``python benchmarks/bench_cosim.py [--stop SECONDS] [--libcosim-python-stop SECONDS]``.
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

from l1fmu.cosim.assembly import build_master
from l1fmu.cosim.scenario import parse_scenario
from l1fmu.cosim.ssp import step_nanoseconds, write_ssp
from l1fmu.fmi.export import export
from l1fmu.fmi.native import data_plane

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


def run_master(sc, engine: str, fmu_dir: Path, plane: str = "native", compiled: bool = True,
               time_calls: bool = False):
    """Wall time (s) and timing of one run of l1fmu's master (``compiled``: its compiled
    loop where the slaves allow it; ``time_calls``: the time inside each kind of slave call
    measured, at the clock's own cost)."""
    with data_plane(plane):
        master = build_master(sc, engine, fmu_dir)
        master.compiled_loop = compiled
        master.time_calls = time_calls
        t0 = time.perf_counter()
        master.run()
        wall = time.perf_counter() - t0
    return wall, master.timing


def run_libcosim(sc, fmu_dir: Path, folder: Path, plane: str = "native") -> float:
    """Wall time (s) of libcosim running the same FMUs from an SSP package (loading excluded)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ssp = write_ssp(sc, folder / f"bench_{plane}.ssp", fmu_dir)
    log_output_level(CosimLogLevel.ERROR)
    with data_plane(plane):
        execution = CosimExecution.from_ssp_file(str(ssp))
        _, _, stop_ns = step_nanoseconds(sc)
        t0 = time.perf_counter()
        assert execution.simulate_until(stop_ns)
        wall = time.perf_counter() - t0
        del execution
    return wall


def main() -> None:
    """Run the measurements and print the comparison."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop", type=float, default=100.0, help="horizon in s (default 100)")
    parser.add_argument("--libcosim-python-stop", type=float, default=10.0,
                        help="horizon in s of the libcosim native vs python comparison "
                             "(default 10; at most --stop)")
    args = parser.parse_args()
    short_stop = min(args.libcosim_python_stop, args.stop)
    with tempfile.TemporaryDirectory() as tmp:
        fmu_dir = Path(tmp)
        export(["reference_6", "disturbance_6", "rov", "blf_6dof"], fmu_dir)
        gs = scenario(args.stop, "gauss-seidel")
        jac = scenario(args.stop, "jacobi")
        jac_short = scenario(short_stop, "jacobi")
        steps, short_steps = gs.n_steps, jac_short.n_steps
        direct, _ = run_master(gs, "direct", fmu_dir)
        fmi, _ = run_master(gs, "fmi", fmu_dir)
        fmi_loop, _ = run_master(gs, "fmi", fmu_dir, compiled=False)
        fmi_py, _ = run_master(gs, "fmi", fmu_dir, "python", compiled=False)
        timing, timing_loop, timing_py = (
            run_master(gs, "fmi", fmu_dir, plane, compiled, time_calls=True)[1]
            for plane, compiled in (("native", True), ("native", False), ("python", False)))
        fmi_jacobi, _ = run_master(jac, "fmi", fmu_dir)
        cosim = run_libcosim(jac, fmu_dir, fmu_dir)
        cosim_short = run_libcosim(jac_short, fmu_dir, fmu_dir)
        cosim_short_py = run_libcosim(jac_short, fmu_dir, fmu_dir, "python")
        slow_sources = scenario(args.stop, "gauss-seidel", source_multiple=10)
        direct_mr, _ = run_master(slow_sources, "direct", fmu_dir)
        fmi_mr, _ = run_master(slow_sources, "fmi", fmu_dir)
    sim = args.stop
    print(f"x/y step sequence + disturbance, {sim:g} s at 1 ms ({steps} steps), 4 blocks:")
    rows = [("l1fmu master, in-process", direct, sim, steps),
            ("l1fmu master, FMUs (Gauss-Seidel)", fmi, sim, steps),
            ("l1fmu master, FMUs (G-S), Python loop", fmi_loop, sim, steps),
            ("l1fmu master, FMUs (G-S), Python loop+plane", fmi_py, sim, steps),
            ("l1fmu master, FMUs (Jacobi)", fmi_jacobi, sim, steps),
            ("libcosimpy, same FMUs (Jacobi)", cosim, sim, steps),
            (f"libcosimpy, first {short_stop:g} s", cosim_short, short_stop, short_steps),
            (f"libcosimpy, first {short_stop:g} s, python plane", cosim_short_py, short_stop,
             short_steps),
            ("in-process, sources at 10 ms", direct_mr, sim, steps),
            ("FMUs, sources at 10 ms", fmi_mr, sim, steps)]
    for label, wall, horizon, n in rows:
        print(f"  {label:42s} {wall:7.2f} s  {horizon / wall:6.1f}x real time  "
              f"{wall / n * 1e6:7.1f} us/step")
    ratios = [
        ("FMU engine real-time factor", sim / fmi, "(target >= 50)"),
        ("FMU engine / in-process", fmi / direct, "(target <= 1.2)"),
        ("libcosim native / python plane speed-up", cosim_short_py / cosim_short,
         f"(target >= 4; over the first {short_stop:g} s)"),
        ("FMU engine speed-up over Python loop+plane", fmi_py / fmi, "(the path before)"),
        ("compiled loop speed-up (native plane)", fmi_loop / fmi, ""),
        ("FMU engine (Jacobi) / libcosim", fmi_jacobi / cosim, "(target <= 1)"),
    ]
    for label, value, target in ratios:
        print(f"  {label:42s} {value:6.2f}  {target}".rstrip())
    print(f"  with the reference and disturbance at a 10 ms step: FMU engine {sim / fmi_mr:.1f}x "
          f"real time, {fmi_mr / direct_mr:.2f} x in-process")
    for label, t in (("compiled loop", timing), ("Python loop", timing_loop),
                     ("Python loop+plane", timing_py)):
        per = {k: getattr(t, k) / steps * 1e6 for k in ("set_real", "do_step", "get_real")}
        print(f"  FMU engine per step, {label} (calls timed): "
              + ", ".join(f"{k} {v:.1f} us" for k, v in per.items())
              + f", master {t.master / steps * 1e6:.1f} us (total {t.total / steps * 1e6:.1f} us)")


if __name__ == "__main__":
    main()
