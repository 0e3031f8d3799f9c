"""Run a scenario end to end: build the master, simulate, compute the metrics."""

from __future__ import annotations

import json
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from .analysis.evaluate import evaluate
from .cosim.master import SIGNALS, Interrupted, Result, SimulationFailed, deferred_signals
from .cosim.scenario import Scenario, build_master, load_scenario


def simulate(scenario: Scenario, engine: str = "direct", fmu_dir: Path | None = None,
             progress: Callable[[float], None] | None = None, *,
             fmus: dict[str, Path] | None = None) -> Result:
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
    fmus : dict, optional
        ``fmi`` engine: the FMU file of each l1fmu component type, already checked by
        ``l1fmu.cosim.fmu.ensure_fmus`` (else it runs here).

    Raises
    ------
    l1fmu.cosim.master.SimulationFailed
        With the results recorded up to the failure.
    l1fmu.cosim.master.Interrupted
        On SIGINT or SIGTERM (with l1fmu's handler installed): with the results recorded up
        to the step boundary where the run stopped, or none if it had not started.
    """
    if engine == "fmi" and fmus is None:  # exporting a missing FMU stops at once on a signal
        from .cosim.fmu import ensure_fmus

        fmus = ensure_fmus([s.type for s in scenario.components.values() if s.type], fmu_dir)
    # building (extraction, instantiation, start values) and running only note a signal: the
    # run stops at a step boundary; no signal lands inside an FMU call or its log callback
    with deferred_signals():
        master = build_master(scenario, engine, fmu_dir, fmus=fmus)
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
    An interrupted run (SIGINT or SIGTERM with l1fmu's handler installed, see
    ``l1fmu.cosim.master.handle_signal``) writes ``results.csv`` up to the step boundary where
    it stopped and an empty ``metrics.json`` (``{}``, as for a failed run: metrics of a cut
    horizon would mislead), then raises ``Interrupted`` with ``saved`` set to the csv. A run
    interrupted before its first communication point writes nothing. The files are written
    completely (a signal meanwhile is noted and raised afterwards) and each replaced at once.

    Raises
    ------
    l1fmu.errors.ScenarioError
        When the file has problems (nothing is simulated).
    l1fmu.cosim.master.Interrupted
        After writing what was recorded, when the run was interrupted.
    """
    scenario = load_scenario(path)
    out.mkdir(parents=True, exist_ok=True)
    fmus = None
    if engine == "fmi":  # a missing FMU is exported first; an interrupt stops that at once
        from .cosim.fmu import ensure_fmus

        fmus = ensure_fmus([s.type for s in scenario.components.values() if s.type], fmu_dir)
    with deferred_signals():  # from here on a signal stops the run at a step boundary
        t0 = time.perf_counter()
        failure = interrupted = None
        try:
            result = simulate(scenario, engine, fmu_dir, progress, fmus=fmus)
        except SimulationFailed as exc:
            failure, result = exc, exc.result
        except Interrupted as exc:
            if exc.result is None:
                raise
            interrupted, result = exc, exc.result
        wall = time.perf_counter() - t0
        _write_atomically(out / "results.csv", result.to_csv)
        metrics = evaluate(scenario.metrics, result) if failure is None and interrupted is None \
            else {}
        _write_atomically(out / "metrics.json",
                          lambda p: p.write_text(json.dumps(metrics, indent=2) + "\n"))
        if interrupted is None and failure is None and SIGNALS.pending is not None:
            interrupted = Interrupted(SIGNALS.take(), result, scenario.stop)  # after the last step
        if interrupted is not None:
            interrupted.saved = out / "results.csv"
            raise interrupted
    return RunReport(scenario, result, metrics, scenario.n_steps, wall, failure)


def _write_atomically(path: Path, write: Callable[[Path], None]) -> None:
    """``write(tmp)`` beside ``path`` (a name of this process's own), then rename: ``path`` is
    never half-written, whoever else writes it at the same time."""
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f"{path.name}.", suffix=".tmp")
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        os.chmod(tmp, 0o644)
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
