"""``l1fmu sweep``: the sub-command (added to the ``l1fmu`` parser by ``l1fmu.cli``).

Exit codes follow ``l1fmu run``: 0 every run ok, 1 some runs failed or timed out (all recorded),
2 a mistake in the input (raised as L1fmuError and printed by ``l1fmu.cli.main``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub) -> argparse.ArgumentParser:
    """Add the ``sweep`` sub-command to an ``add_subparsers()`` object."""
    p = sub.add_parser("sweep", help="run a parameter sweep or Monte-Carlo study of a scenario "
                       "on Dask (local worker processes or a cluster)",
                       description="Run a scenario many times with varied parameters. Results "
                       "are appended to OUT/runs.jsonl as runs finish; the same command again "
                       "skips runs already ok and retries failed ones.")
    p.add_argument("scenario", help="path to a scenarios/*.toml file")
    p.add_argument("--vary", action="append", default=[], metavar="NAME=SPEC",
                   help="component.parameter (or element, ctrl.k_v[1]) = a grid 5e3,5e4,5e5 | "
                        "linspace(a,b,n) | geomspace(a,b,n) | uniform(a,b) | loguniform(a,b) | "
                        "normal(mu,sigma); repeat for several")
    p.add_argument("--samples", type=int, default=None,
                   help="draws of the random variations per grid point (required with one)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random draws (default 0)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None,
                       help="local worker processes, one thread each (default 2)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="an existing Dask scheduler: tcp://host:8786 or a scheduler file")
    p.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="wall-time limit of one run, s (checked every 1000 steps)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--engine", choices=("fmi", "direct"), default="fmi",
                   help="fmi (default): components as FMUs; direct: in-process")
    p.add_argument("--fmu-dir", default="fmus", help="folder of the exported FMUs (default: fmus)")
    p.add_argument("--no-retry-failed", action="store_true",
                   help="on a re-run, also skip runs that failed or timed out")
    p.add_argument("--no-plots", action="store_true", help="do not write plots/*.png")
    p.set_defaults(func=run)
    return p


def _progress(stream=sys.stderr):
    from .report import first_cause

    def show(done: int, total: int, rec: dict) -> None:
        values = " ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                          for k, v in rec["parameters"].items())
        wall = f"{rec['wall_time']:.2f} s" if rec.get("wall_time") is not None else "-"
        stream.write(f"[{done}/{total}] {rec['status']:7s} {rec['id']} {wall:>8s}  {values}\n")
        if rec["status"] != "ok" and rec.get("error"):
            stream.write(f"          {first_cause(rec['error'], 160)}\n")
        stream.flush()
    return show


def run(args: argparse.Namespace) -> int:
    from ..paths import output_folder
    from .runner import run_sweep

    report = run_sweep(args.scenario, args.vary, samples=args.samples, seed=args.seed,
                       out=output_folder(args.out, "--out"), workers=args.workers,
                       scheduler=args.scheduler,
                       timeout=args.timeout, engine=args.engine, fmu_dir=Path(args.fmu_dir),
                       progress=_progress(), retry_failed=not args.no_retry_failed,
                       plots=not args.no_plots)
    total = len(report.plan.runs)
    print(f"{total} runs: {report.count('ok')} ok, {report.count('failed')} failed, "
          f"{report.count('timeout')} timed out ({report.ran} run now, {report.skipped} skipped "
          f"as finished before) in {report.wall_time:.1f} s")
    print("wrote " + ", ".join(str(f) for f in [report.out / "runs.jsonl", *report.files]))
    return 0 if report.count("ok") == total else 1
