"""The report's experiments: which scenario runs with which overrides, and how a run is kept.

A *job* is a scenario file of ``scenario_dir`` with optional component-parameter overrides and
an optional communication step or stop time. ``jobs(scenario_dir)`` lists every run of the
report: the paper's scenarios (``EXPERIMENTS``; the BLF ones compared with an L1 run from a
matched start, ``MATCHED``), Table 2's asymmetric BLF start beside them, the paper's literal L1
configurations beside the tuned one, the Γ sweep and the step-size study of the L1 controller.
``COMPARISONS`` lists the BLF/L1 pairs the report compares.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from collections.abc import Callable

import numpy as np

from .. import components
from ..cosim.recording import Result
from ..cosim.scenario import parse_scenario
from ..cosim.scenario_model import Scenario
from ..cosim.tomlpos import tomllib
from ..metrics.evaluate import MetricSpec, evaluate
from ..runner import simulate

Progress = Callable[[float], None]

#: The paper's experiments: scenario file stems in ``scenario_dir``.
EXPERIMENTS = (
    "single_link_blf", "single_link_l1",
    "rov_position_blf", "rov_position_blf_disturbed",
    "rov_position_l1", "rov_position_l1_disturbed",
    "rov_velocity_blf", "rov_velocity_blf_disturbed",
    "rov_velocity_l1", "rov_velocity_l1_disturbed",
    "rov_xy_sequence_blf",
)

#: Table 2's initial position error e_x(0) of the BLF controller (a reference-model offset
#: that the standard L1 has no counterpart of). The BLF scenario files keep it (the paper's
#: set-up); the report's matched runs override it with ``MATCHED`` (both controllers from rest,
#: the BLF's initial errors from the plant's state and the reference only).
TABLE2_EX0 = [0.5, 0.5, 0.4, 0.0, 0.36, 0.4]
MATCHED = {"ctrl": {"e_x0": [0.0] * 6, "dv0": [0.0] * 6}}
#: The BLF scenarios compared with an L1 run: run matched under their own name.
MATCHED_BLF = ("rov_position_blf", "rov_position_blf_disturbed", "rov_velocity_blf",
               "rov_velocity_blf_disturbed")

#: (label, BLF run, L1 run, matched): the compared pairs; "matched" pairs share the plant's
#: initial state, the reference and the disturbance.
COMPARISONS = (
    ("case I", "single_link_blf", "single_link_l1", True),
    ("position", "rov_position_blf", "rov_position_l1", True),
    ("position, disturbed", "rov_position_blf_disturbed", "rov_position_l1_disturbed", True),
    ("velocity", "rov_velocity_blf", "rov_velocity_l1", True),
    ("velocity, disturbed", "rov_velocity_blf_disturbed", "rov_velocity_l1_disturbed", True),
    ("position, Table 2 e_x(0) for the BLF only", "rov_position_blf@table2_ex0", "rov_position_l1",
     False),
    ("velocity, Table 2 e_x(0) for the BLF only", "rov_velocity_blf@table2_ex0", "rov_velocity_l1",
     False),
)

#: Γ sweep (beyond the paper) on the ROV position task with the BLF controller; 5e5 is Table 2.
GAMMAS = (5e3, 1.6e4, 5e4, 1.6e5, 5e5)
GAMMA_SCENARIO = "rov_position_blf"
GAMMA_TABLE2 = 5e5

#: The L1 configurations of the velocity task: run name → what it is (their parameters are
#: read from the runs).
L1_ROWS = {
    "rov_velocity_l1@paper": "paper, literal",
    "rov_velocity_l1@paper_one_gamma": "paper, one Γ",
    "rov_velocity_l1": "tuned",
}

#: Step-size study of the L1 velocity task (communication step, s) over its first seconds.
STEP_SCENARIO = "rov_velocity_l1"
STEPS = (1e-3, 5e-4, 2.5e-4, 1.25e-4)
STEP_STOP = 2.0


@dataclass
class Job:
    """One run of the report: a scenario file and what the report changes in it."""

    name: str
    path: Path
    parameters: dict[str, dict[str, Any]] = field(default_factory=dict)
    step: float | None = None
    stop: float | None = None


@dataclass
class Run:
    """One simulated experiment.

    Attributes
    ----------
    name : str
        Run name (scenario stem, or ``stem@variant``).
    scenario : Scenario
        As simulated (shortened horizon, extra full-rate metric signals).
    declared : list of MetricSpec
        The metrics the scenario file declares.
    result : Result
    metrics : dict
        ``evaluate(declared, result)``: what ``l1fmu run`` writes to ``metrics.json``.
    extra : dict
        The report's own metrics (same ``evaluate``/``compute`` on the full-rate signals).
    wall_time : float
        s.
    overrides : dict
        The component parameters the report changed (``{component: {name: value}}``).
    """

    name: str
    scenario: Scenario
    declared: list[MetricSpec]
    result: Result
    metrics: dict
    extra: dict
    wall_time: float
    overrides: dict = field(default_factory=dict)

    def component(self, *types: str) -> str | None:
        """Name of the first component whose type is one of ``types``."""
        for name, spec in self.scenario.components.items():
            if spec.type in types:
                return name
        return None

    @property
    def plant(self) -> str:
        return self.component("rov", "single_link") or "plant"

    @property
    def ctrl(self) -> str:
        return self.component("blf_1dof", "blf_6dof", "l1_1dof", "l1_6dof") or "ctrl"

    @property
    def ctrl_type(self) -> str:
        """The controller's component type (the report's controllers are built-in types)."""
        kind = self.scenario.components[self.ctrl].type
        assert kind is not None, f"{self.name}: the controller is an FMU file"
        return kind

    @property
    def is_blf(self) -> bool:
        return self.ctrl_type.startswith("blf")

    def value(self, signal: str, metric: str) -> float | None:
        """A declared metric of ``signal`` (the first target that computes it)."""
        for spec in self.declared:
            if spec.signal == signal and metric in spec.metrics:
                return self.metrics[spec.name][metric]
        raise KeyError(f"{self.name}: no declared metric {metric} of {signal}")

    def signal(self, name: str, full: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """``(t, y)`` of a recorded signal: full rate if asked and kept, else as recorded."""
        r = self.result
        if full and r.full is not None and name in r.full.columns:
            return r.full.time, r.full[name]
        if name in r.columns:
            return r.time, r[name]
        if r.full is not None and name in r.full.columns:
            return r.full.time, r.full[name]
        raise KeyError(f"{self.name}: '{name}' was not recorded")

    def has(self, name: str) -> bool:
        return name in self.result.columns or (self.result.full is not None
                                               and name in self.result.full.columns)

    def conditions(self) -> dict:
        """What a fair comparison must share: the plant, the reference and the disturbance
        (type and every parameter value, defaults included), and the time grid."""
        out: dict[str, Any] = {"start": self.scenario.start, "stop": self.scenario.stop}
        for role, types in (("plant", ("rov", "single_link")),
                            ("reference", ("reference_1", "reference_6")),
                            ("disturbance", ("disturbance_1", "disturbance_6"))):
            name = self.component(*types)
            out[role] = None if name is None else {
                "type": self.scenario.components[name].type,
                "parameters": effective_parameters(self.scenario, name)}
        return out


def controller_instance(scenario: Scenario, name: str):
    """A fresh in-process instance of component ``name`` with the scenario's parameters."""
    spec = scenario.components[name]
    assert spec.type is not None, f"{name} is an FMU file, not a built-in component"
    return components.create(spec.type, **spec.parameters)


def effective_parameters(scenario: Scenario, name: str) -> dict[str, Any]:
    """Every parameter of component ``name`` as it runs (defaults included), JSON-ready.

    ``rk4_step`` is left out: it is the plant's integration step, not a condition of the
    experiment.
    """
    inst = controller_instance(scenario, name)
    out = {}
    for var in type(inst).variables():
        if var.causality != "parameter" or var.name == "rk4_step":
            continue
        out[var.name] = (inst.options[var.name] if var.name in inst.options
                         else inst.v(var.name).tolist())
    return out


def scaled_stop(start: float, stop: float, step: float, scale: float) -> float:
    """Stop time shortened by ``scale`` to a whole number of steps (at least 10 steps)."""
    n = int(round((stop - start) / step))
    k = n if scale >= 1.0 else max(10, int(round(n * scale)))
    return float(round(start + k * step, 12))


def load_experiment(path: Path, horizon_scale: float = 1.0,
                    parameters: dict[str, dict[str, Any]] | None = None,
                    step: float | None = None,
                    stop: float | None = None) -> tuple[Scenario, list[MetricSpec]]:
    """Read a scenario file, set its step and stop time, shorten its horizon, override
    component parameters (``{component: {name: value}}``) and add the report's extra metrics.

    Returns the scenario to simulate and the list of metric specs the file declares.
    """
    text = Path(path).read_text()
    data = tomllib.loads(text)
    exp = data["experiment"]
    if step is not None:
        exp["step"] = step
    if stop is not None:
        exp["stop"] = stop
    exp["stop"] = scaled_stop(float(exp.get("start", 0.0)), float(exp["stop"]), float(exp["step"]),
                              horizon_scale)
    for comp, values in (parameters or {}).items():
        data["components"][comp].setdefault("parameters", {}).update(values)
    scenario = parse_scenario(data, source=str(path), text=text, base_dir=Path(path).parent)
    declared = list(scenario.metrics)
    return dataclasses.replace(scenario, metrics=declared + extra_specs(scenario)), declared


def extra_specs(scenario: Scenario) -> list[MetricSpec]:
    """Report metrics not declared by every scenario: barrier usage of every axis with the
    controller's own Δ, the violation count, the IAE of e_x and of the reference model against
    the set-point (its lag), peak |τ| and ∫τ² of every channel."""
    specs = []
    recorded = set(scenario.record)
    ref = next((n for n, s in scenario.components.items()
                if s.type in ("reference_1", "reference_6")), None)
    for name, spec in scenario.components.items():
        if spec.type in ("blf_1dof", "blf_6dof"):
            ctrl = controller_instance(scenario, name)
            for kind, delta in (("x", ctrl.v("delta_ex")), ("v", ctrl.v("delta_ev"))):
                for i, d in enumerate(np.ravel(delta), 1):
                    sig = f"{name}.e_{kind}[{i}]"
                    if sig in recorded:
                        specs.append(MetricSpec(f"report barrier e_{kind}[{i}]", sig, None,
                                                ["barrier_usage"], {"bound": float(d)}))
                        if kind == "x":
                            specs.append(MetricSpec(f"report e_x[{i}]", sig, None, ["iae"], {}))
                        lag = f"{name}.x_ref[{i}]"
                        if kind == "x" and ref is not None and lag in recorded:
                            specs.append(MetricSpec(f"report lag[{i}]", lag, f"{ref}.r[{i}]",
                                                    ["iae"], {}))
            if f"{name}.violation" in recorded:
                specs.append(MetricSpec("report violation", f"{name}.violation", None,
                                        ["peak_abs"], {}))
        if spec.type in ("blf_1dof", "blf_6dof", "l1_1dof", "l1_6dof"):
            for sig in [s for s in scenario.record if s.startswith(f"{name}.tau[")]:
                specs.append(MetricSpec(f"report {sig}", sig, None, ["peak_abs", "energy"], {}))
    return specs


def run_experiment(path: Path, engine: str = "fmi", fmu_dir: Path | None = None,
                   horizon_scale: float = 1.0, parameters: dict | None = None,
                   name: str | None = None, progress: Progress | None = None,
                   step: float | None = None, stop: float | None = None) -> Run:
    """Simulate one scenario file as the report does and compute its metrics."""
    scenario, declared = load_experiment(path, horizon_scale, parameters, step, stop)
    t0 = time.perf_counter()
    result = simulate(scenario, engine, fmu_dir, progress)
    wall = time.perf_counter() - t0
    metrics = evaluate(declared, result)
    extra = evaluate(scenario.metrics[len(declared):], result)
    return Run(name or Path(path).stem, scenario, declared, result, metrics, extra, wall,
               parameters or {})


def gamma_name(g: float) -> str:
    """Run name of a Γ-sweep point (Table 2's Γ is the plain position scenario)."""
    return GAMMA_SCENARIO if g == GAMMA_TABLE2 else f"{GAMMA_SCENARIO}@gamma={g:g}"


def step_name(h: float) -> str:
    """Run name of a point of the L1 step-size study."""
    return f"{STEP_SCENARIO}@step={h:g}"


def jobs(scenario_dir: Path = Path("scenarios")) -> list[Job]:
    """Every run of the report, in order."""
    d = Path(scenario_dir)
    out = [Job(n, d / f"{n}.toml", MATCHED if n in MATCHED_BLF else {}) for n in EXPERIMENTS]
    for stem in ("rov_position_blf", "rov_velocity_blf"):
        out.append(Job(f"{stem}@table2_ex0", d / f"{stem}.toml",
                       {"ctrl": {"e_x0": TABLE2_EX0, "dv0": [0.0] * 6}}))
    l1_path = d / "rov_velocity_l1.toml"
    scenario, _ = load_experiment(l1_path)
    m_nom = controller_instance(scenario, "ctrl").v("M_nom")
    q_identity = (1.0 / m_nom ** 2).tolist()            # Q = diag(q ⊙ M_nom²) = I
    out.append(Job("rov_velocity_l1@paper", l1_path, {"ctrl": {"q": q_identity}}))
    out.append(Job("rov_velocity_l1@paper_one_gamma", l1_path,
                   {"ctrl": {"q": q_identity, "gamma_omega": 5e5}}))
    for g in GAMMAS:
        if g != GAMMA_TABLE2:
            out.append(Job(gamma_name(g), d / f"{GAMMA_SCENARIO}.toml",
                           {"ctrl": {**MATCHED["ctrl"], "gamma_theta": g, "gamma_sigma": g,
                                     "gamma_mu": g}}))
    for h in STEPS:
        out.append(Job(step_name(h), d / f"{STEP_SCENARIO}.toml", step=h, stop=STEP_STOP))
    return out


def run_all(engine: str = "fmi", fmu_dir: Path | None = None, horizon_scale: float = 1.0,
            progress: Progress | None = None,
            scenario_dir: Path = Path("scenarios")) -> dict[str, Run]:
    """Simulate every job of the report; progress is reported in proportion to the steps
    simulated."""
    todo = jobs(scenario_dir)
    weights = []
    for job in todo:
        exp = tomllib.loads(job.path.read_text())["experiment"]
        start, step = float(exp.get("start", 0.0)), float(job.step or exp["step"])
        stop = float(job.stop if job.stop is not None else exp["stop"])
        weights.append((scaled_stop(start, stop, step, horizon_scale) - start) / step)
    total, done = sum(weights), 0.0
    runs: dict[str, Run] = {}

    def part(done, w):
        return None if progress is None else (lambda f: progress(min(1.0, (done + f * w) / total)))

    for job, w in zip(todo, weights):
        runs[job.name] = run_experiment(job.path, engine, fmu_dir, horizon_scale, job.parameters,
                                        job.name, part(done, w), job.step, job.stop)
        done += w
    return runs
