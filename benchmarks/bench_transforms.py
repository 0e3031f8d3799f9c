"""Cost of connection transforms in the master (docs/ports.md, "Connections").

The scenario of ``bench_cosim.py`` (x/y step sequence + disturbance: 4 FMUs, 1 ms step) runs on
the FMU engine, through the compiled loop and through the Python loop, alternately as written
(every connection the identity, which the master skips) and with every connection transformed
(factor 1, offset 1e-300: applied at every gather, shifting no value of these magnitudes).
Printed per step, the minimum over ``--repeat`` alternating runs: the master's own time (wall
time minus the time inside FMI calls) and the total.

Run with ``python benchmarks/bench_transforms.py [--stop S] [--repeat N]``. With another
version of l1fmu on the path (one without transforms) ``--identity-only`` times the scenario as
written only, for an A/B of the identity against that version.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from bench_cosim import run_master, scenario

from l1fmu.fmi.export import export


def main() -> None:
    """Run the alternating measurements and print the per-step minima."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop", type=float, default=10.0, help="horizon in s (default 10)")
    parser.add_argument("--repeat", type=int, default=5, help="runs of each (default 5)")
    parser.add_argument("--identity-only", action="store_true",
                        help="time the scenario as written only")
    args = parser.parse_args()
    plain = scenario(args.stop, "gauss-seidel")
    kinds = {"identity": plain}
    if not args.identity_only:
        shifted = scenario(args.stop, "gauss-seidel")
        shifted.transforms = {k: (1.0, 1e-300) for k in range(len(shifted.connections))}
        kinds["transformed"] = shifted
    best: dict[tuple[str, bool], tuple[float, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        fmu_dir = Path(tmp)
        export(["reference_6", "disturbance_6", "rov", "blf_6dof"], fmu_dir)
        for _ in range(args.repeat):
            for compiled in (True, False):
                for kind, sc in kinds.items():
                    _, timing = run_master(sc, "fmi", fmu_dir, compiled=compiled)
                    per_step = (timing.master / sc.n_steps, timing.total / sc.n_steps)
                    old = best.get((kind, compiled), (float("inf"), float("inf")))
                    best[kind, compiled] = (min(old[0], per_step[0]), min(old[1], per_step[1]))
    print(f"{len(plain.connections)} scalar connections, {plain.n_steps} steps, "
          f"minimum of {args.repeat} runs each:")
    for (kind, compiled), (master, total) in best.items():
        loop = "compiled loop" if compiled else "Python loop"
        print(f"  {loop:14s} {kind:12s} master {master * 1e6:7.2f} us/step, "
              f"total {total * 1e6:7.2f} us/step")


if __name__ == "__main__":
    main()
