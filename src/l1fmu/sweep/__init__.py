"""Parameter sweeps and Monte-Carlo studies of a scenario, run on Dask distributed.

::

    from l1fmu.sweep import run_sweep
    report = run_sweep("scenarios/rov_position_blf.toml",
                       ["ctrl.gamma_theta=5e3,5e4,5e5", "rov.added_mass_scale=uniform(0.8,1.2)"],
                       samples=20, seed=1, out="out/sweep_blf", workers=2)

* ``spec``: ``parse_vary`` (``NAME=SPEC``), ``plan`` (the runs, their ids and values).
* ``runner``: ``run_sweep`` (local cluster or an existing scheduler; ``runs.jsonl``; re-runs
  skip finished runs).
* ``worker``: one run inside a worker (timeout, failures recorded, FMU instances reused).
* ``report``: ``results.csv``, ``summary.md``, plots.

See docs/sweeps.md.
"""

from .runner import RunStore, SweepReport, run_sweep
from .spec import (Plan, Run, Vary, VaryError, apply_parameters, make_plan, parse_vary, plan,
                   run_id)

__all__ = ["Plan", "Run", "RunStore", "SweepReport", "Vary", "VaryError", "apply_parameters",
           "make_plan", "parse_vary", "plan", "run_id", "run_sweep"]
