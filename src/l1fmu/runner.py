"""Run a scenario end to end: build the master, simulate, compute the metrics."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Callable

from .cosim.assembly import build_master
from .cosim.master import SimulationFailed
from .cosim.recording import Result
from .cosim.scenario import load_scenario
from .cosim.scenario_model import Scenario
from .cosim.ssp_read import read_ssp
from .fmi.folder import ensure_fmus
from .interrupts import SIGNALS, Interrupted, deferred_signals
from .metrics.evaluate import evaluate
from .paths import folder_place
from .runfolder import METRICS, RunFolder, write_json
from .violations import EXIT_VIOLATED, stopped_by_violation, summary_lines, violations


def simulate(scenario: Scenario, engine: str = "direct", fmu_dir: Path | None = None,
             progress: Callable[[float], None] | None = None, *,
             fmus: dict[str, Path] | None = None,
             on_rows: Callable[[Result], None] | None = None) -> Result:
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
        ``l1fmu.fmi.folder.ensure_fmus`` (else it runs here).
    on_rows : callable, optional
        Called now and then with everything recorded so far (``Master.run``).

    Raises
    ------
    l1fmu.cosim.master.SimulationFailed
        With the results recorded up to the failure.
    l1fmu.interrupts.Interrupted
        On SIGINT or SIGTERM (with l1fmu's handler installed): with the results recorded up
        to the step boundary where the run stopped, or none if it had not started.
    """
    if engine == "fmi" and fmus is None:  # exporting a missing FMU stops at once on a signal
        fmus = ensure_fmus(scenario.component_types, fmu_dir)
    # building (extraction, instantiation, start values) and running only note a signal: the
    # run stops at a step boundary; no signal lands inside an FMU call or its log callback
    with deferred_signals():
        master = build_master(scenario, engine, fmu_dir, fmus=fmus)
        return master.run(progress, on_rows)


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
    violations : dict
        Per controller that violated a bound, its record (``l1fmu.violations``).
    """

    scenario: Scenario
    result: Result
    metrics: dict
    steps: int
    wall_time: float
    failure: SimulationFailed | None = None
    violations: dict = field(default_factory=dict)

    @property
    def violated(self) -> bool:
        """Whether the run's outcome is a violated barrier: it violated one and either ended
        or was stopped by ``on_violation = "stop"`` (exit code ``EXIT_VIOLATED``)."""
        return bool(self.violations) and stopped_by_violation(self.violations, self.failure)

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return (self.scenario.stop - self.scenario.start) / max(self.wall_time, 1e-12)


def load(path: str | Path) -> Scenario:
    """A scenario file (TOML) or an SSP 1.0 package (``.ssp``, ``l1fmu.cosim.ssp_read``), as a
    validated scenario.

    Raises
    ------
    l1fmu.errors.ScenarioError
        Listing every problem with its place.
    """
    return read_ssp(path) if Path(path).suffix.lower() == ".ssp" else load_scenario(path)


def run_to_folder(path: str | Path, out: Path, engine: str = "direct", fmu_dir: Path | None = None,
                  progress: Callable[[float], None] | None = None) -> RunReport:
    """Load a scenario (or an SSP package, ``load``), simulate it and write ``results.csv``,
    ``metrics.json`` and ``run.json`` into ``out`` (see ``l1fmu.runfolder``).

    The run holds ``out`` for its whole life (a second run into it is refused), streams
    ``results.csv`` as it goes (a kill keeps every row up to the last flush) and records how it
    ended in ``run.json``. A failing run still writes everything recorded up to the failure;
    the report carries it. A run in which a controller violated a barrier constraint (stopped
    there by ``on_violation = "stop"``, or gone on) ends with status ``violated``, and
    ``metrics.json`` has its record under ``"violations"``. An interrupted run (SIGINT or
    SIGTERM with l1fmu's handler installed, see ``l1fmu.interrupts.handle_signal``) writes
    ``results.csv`` up to the step
    boundary where it stopped and an empty ``metrics.json`` (``{}``, as for a failed run:
    metrics of a cut horizon would mislead), then raises ``Interrupted`` with ``saved`` set to
    the csv. A run interrupted before its first communication point writes only ``run.json``.
    The files are completed (a signal meanwhile is noted and raised afterwards).

    Raises
    ------
    l1fmu.errors.ScenarioError
        When the file has problems (nothing is simulated, ``out`` is not touched).
    l1fmu.runfolder.FolderInUse
        When another run holds ``out``.
    l1fmu.interrupts.Interrupted
        After writing what was recorded, when the run was interrupted.
    """
    scenario = load(path)
    if engine == "fmi":
        folder_place(fmu_dir or "fmus", "the FMU folder (--fmu-dir)")
    out.mkdir(parents=True, exist_ok=True)
    with RunFolder(out, path, title=scenario.title, engine=engine) as folder:
        fmus = None
        if engine == "fmi":  # a missing FMU is exported first; an interrupt stops that at once
            fmus = ensure_fmus(scenario.component_types, fmu_dir)
        with deferred_signals():  # from here on a signal stops the run at a step boundary
            stream = folder.results()
            t0 = time.perf_counter()
            failure = interrupted = None
            try:
                result = simulate(scenario, engine, fmu_dir, progress, fmus=fmus,
                                  on_rows=stream.update)
            except SimulationFailed as exc:
                failure, result = exc, exc.result
            except Interrupted as exc:
                if exc.result is None:
                    raise
                interrupted, result = exc, exc.result
            wall = time.perf_counter() - t0
            stream.close(result)
            cut = failure is not None or interrupted is not None
            metrics = {} if cut else evaluate(scenario.metrics, result)
            found = violations(scenario, result)
            write_json(out / METRICS, {**metrics, "violations": found} if found else metrics)
            noted = SIGNALS.take() if interrupted is None and failure is None else None
            if noted is not None:  # after the last step
                interrupted = Interrupted(noted, result, scenario.stop)
            if interrupted is not None:
                folder.finish("interrupted", interrupted.exit_code, str(interrupted), stream)
                interrupted.saved = stream.final
                raise interrupted
            report = RunReport(scenario, result, metrics, scenario.n_steps, wall, failure, found)
            if report.violated:
                folder.finish("violated", EXIT_VIOLATED,
                              "; ".join(summary_lines(found, scenario.n_steps)), stream)
            elif failure is not None:
                folder.finish("failed", 1, str(failure), stream)
            else:
                folder.finish("done", 0, None, stream)
    return report
