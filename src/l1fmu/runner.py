"""Run a scenario end to end: build the master, simulate, compute the metrics."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from .analysis.evaluate import evaluate
from .cosim.master import Result, SimulationFailed
from .cosim.scenario import Scenario, build_master, load_scenario


def simulate(scenario: Scenario, engine: str = "direct", fmu_dir: Path | None = None,
             progress: Callable[[float], None] | None = None) -> Result:
    """Simulate a validated scenario and return the recorded signals.

    Parameters
    ----------
    scenario : Scenario
    engine : {"direct", "fmi"}
        In-process components or FMUs through fmpy.
    fmu_dir : path, optional
        Folder with the FMUs of l1fmu components (``fmi`` engine).
    progress : callable, optional
        Called with the completed fraction in [0, 1].

    Raises
    ------
    l1fmu.cosim.master.SimulationFailed
        With the results recorded up to the failure.
    """
    master = build_master(scenario, engine, fmu_dir)
    return master.run(progress)


@dataclass
class RunReport:
    """Outcome of ``run_to_folder``.

    Attributes
    ----------
    scenario : Scenario
    result : Result
        Everything recorded (up to the failure, if any).
    metrics : dict
        Per target, metrics by name (empty after a failure).
    steps : int
        Base communication steps of the experiment.
    wall_time : float
        Wall-clock time of the simulation, s.
    failure : SimulationFailed or None
    """

    scenario: Scenario
    result: Result
    metrics: dict
    steps: int
    wall_time: float
    failure: SimulationFailed | None = None

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return (self.scenario.stop - self.scenario.start) / max(self.wall_time, 1e-12)


def run_to_folder(path: str | Path, out: Path, engine: str = "direct", fmu_dir: Path | None = None,
                  progress: Callable[[float], None] | None = None) -> RunReport:
    """Load a scenario, simulate it and write ``results.csv`` and ``metrics.json`` into ``out``.

    A failing run still writes everything recorded up to the failure; the report carries it.

    Raises
    ------
    l1fmu.errors.ScenarioError
        When the file has problems (nothing is simulated).
    """
    scenario = load_scenario(path)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    failure = None
    try:
        result = simulate(scenario, engine, fmu_dir, progress)
    except SimulationFailed as exc:
        failure, result = exc, exc.result
    wall = time.perf_counter() - t0
    result.to_csv(out / "results.csv")
    metrics = evaluate(scenario.metrics, result) if failure is None else {}
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    return RunReport(scenario, result, metrics, scenario.n_steps, wall, failure)
