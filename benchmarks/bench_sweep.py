"""Throughput of ``l1fmu.sweep.run_sweep`` with 1 and 2 local Dask workers, same runs.

For each worker count a ``LocalCluster`` (one thread per worker process) is started and every
worker is warmed with one run of its own (imports, numba's cached code, the first FMU
instances), then the same sweep (``--runs`` runs of the ROV position task with the BLF
controller, shortened to ``--stop`` s, FMU engine) is timed end to end through ``run_sweep``
against that cluster (planning, submission, the runs, runs.jsonl, results.csv, summary.md).
Prints runs/minute for each, and the scaling efficiency ``throughput_2 / (2 throughput_1)``.

A run's CPU time well below its wall time means other processes took the core.

Run with ``python benchmarks/bench_sweep.py [--runs 16] [--stop 2] [--repeat 1] [--no-reuse]``. The
machine's load average is printed with each figure: other processes on a shared 2-core machine
take cores away from the second worker.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def short_scenario(folder: Path, stop: float) -> Path:
    text = (ROOT / "scenarios" / "rov_position_blf.toml").read_text()
    if "\nstop = 20.0\n" not in text:
        sys.exit("rov_position_blf.toml no longer has 'stop = 20.0'; update the benchmark")
    path = folder / "rov_position_blf_short.toml"
    path.write_text(text.replace("\nstop = 20.0\n", f"\nstop = {stop!r}\n"))
    return path


def _spin(n: int) -> float:
    t0 = time.perf_counter()
    x = 0
    for i in range(n):
        x += i * i % 7
    return time.perf_counter() - t0


def machine_scaling(n: int = 6_000_000) -> float:
    """What two processes get from the machine right now: the wall time of one CPU-bound loop
    alone over the mean wall time of the same loop in two processes at once (1.0 = two free
    cores)."""
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(2) as pool:
        pool.map(_spin, [1000, 1000])
        alone = min(pool.apply(_spin, (n,)) for _ in range(2))
        together = max(pool.map(_spin, [n, n]))
    return alone / together


def warm(client, scenario: Path, fmus: dict) -> None:
    """One run on each worker, in its task thread (so its FMU instance pool is warm too)."""
    from l1fmu.sweep.runner import _task
    from l1fmu.sweep.spec import make_plan
    from l1fmu.sweep.worker import execute

    plan = make_plan(scenario, ["ctrl.gamma_theta=1e5"])
    task = _task(plan, plan.runs[0], "fmi", fmus, None, None, True)
    futures = [client.submit(execute, task, workers=[w], allow_other_workers=False, pure=False)
               for w in client.scheduler_info()["workers"]]
    for f in futures:
        assert f.result()["status"] == "ok", f.result()


def measure(n_workers: int, scenario: Path, varies: list[str], samples: int, fmu_dir: Path,
            fmus: dict, work: Path, repeat: int, reuse: bool) -> tuple[float, int, float]:
    from distributed import Client, LocalCluster

    from l1fmu.sweep import run_sweep

    best = float("inf")
    with LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        warm(client, scenario, fmus)
        for r in range(repeat):
            load = os.getloadavg()[0]
            out = work / f"w{n_workers}_r{r}"
            t0, c0 = time.perf_counter(), time.process_time()
            report = run_sweep(scenario, varies, samples=samples, seed=1, out=out,
                               scheduler=cluster.scheduler_address, fmu_dir=fmu_dir, plots=False,
                               reuse_instances=reuse)
            wall = time.perf_counter() - t0
            client_cpu = time.process_time() - c0
            ok = report.count("ok")
            if ok != len(report.plan.runs):
                sys.exit(f"{len(report.plan.runs) - ok} run(s) failed: see {out}/summary.md")
            mean_run = sum(rec["wall_time"] for rec in report.records) / ok
            cpu = sum(rec["cpu_time"] for rec in report.records) / ok
            print(f"  {n_workers} worker(s), try {r + 1}: {ok} runs in {wall:6.2f} s "
                  f"= {60 * ok / wall:6.1f} runs/min (per run in the worker: {mean_run:.2f} s "
                  f"wall, {cpu:.2f} s CPU; client and scheduler {client_cpu:.2f} s CPU; load "
                  f"average before {load:.2f})")
            best = min(best, wall)
    return best, ok, mean_run


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=16, help="runs per measurement (even)")
    ap.add_argument("--stop", type=float, default=2.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=1, help="measurements per worker count (best)")
    ap.add_argument("--no-reuse", action="store_true",
                    help="a fresh FMU instance for every run (no fmi2Reset reuse)")
    args = ap.parse_args()
    from l1fmu.fmi.folder import ensure_fmus

    with tempfile.TemporaryDirectory(prefix="bench_sweep_") as tmp:
        work = Path(tmp)
        scenario = short_scenario(work, args.stop)
        fmu_dir = work / "fmus"
        fmus = {t: str(p.resolve()) for t, p in
                ensure_fmus(["reference_6", "rov", "blf_6dof"], fmu_dir).items()}
        samples = max(1, args.runs // 2)
        varies = ["ctrl.gamma_theta=5e4,5e5", "rov.added_mass_scale=uniform(0.8,1.2)"]
        print(f"sweep: {2 * samples} runs of {scenario.name} ({args.stop:g} s, "
              f"{int(round(args.stop / 0.001))} steps, FMU engine, instances "
              f"{'fresh per run' if args.no_reuse else 'reused'}), {os.cpu_count()} cores")
        before = machine_scaling()
        print(f"machine: two CPU-bound processes at once each run at {before:.2f} of one alone")
        results = {}
        for n in (1, 2):
            results[n] = measure(n, scenario, varies, samples, fmu_dir, fmus, work, args.repeat,
                                 not args.no_reuse)
        after = machine_scaling()
        print(f"machine (after): two CPU-bound processes at once each run at {after:.2f} of one "
              "alone")
    thr = {n: 60 * ok / wall for n, (wall, ok, _) in results.items()}
    eff = thr[2] / (2 * thr[1])
    print(f"\nthroughput: 1 worker {thr[1]:.1f} runs/min, 2 workers {thr[2]:.1f} runs/min")
    print(f"scaling efficiency throughput_2 / (2 throughput_1) = {eff:.2f} (target >= 0.8); "
          f"the machine's own, for plain CPU-bound processes: {before:.2f} before, "
          f"{after:.2f} after")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
