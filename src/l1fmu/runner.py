"""Run a scenario end to end: build the master, simulate, compute the metrics."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from .cosim.master import Result
from .cosim.scenario import Scenario, build_master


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
