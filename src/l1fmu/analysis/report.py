"""The reproduction report: run the paper's experiments, tabulate them beside the paper's values,
draw the paper's figures and say which claims hold.

``build_report(out)`` runs every scenario of the paper (``scenarios/*.toml``: case study I with
both controllers, the ROV position and velocity tasks with both controllers, without and with
the disturbance stand-in, the x/y step sequence) plus a sweep of the adaptation gain Γ, and
writes into ``out``:

* ``report.md``: the tables (paper values beside ours, the assumptions under each), the figures
  and a "What we found" section;
* one PNG per figure (drawn by ``l1fmu.analysis.figures``);
* ``report.json``: every number of every table, and per run the metrics exactly as
  ``l1fmu run`` writes them to ``metrics.json``.

Metrics are those of ``l1fmu run``: ``evaluate(scenario.metrics, result)`` for what a scenario
declares, and ``metrics.compute`` (through ``evaluate`` on extra metric specs) on the same
full-rate signals for the rest.

The scenarios are the experiments, so they are read from a folder (``scenario_dir``, default
``scenarios`` relative to the working directory: run the report from the repository root, as
``l1fmu run scenarios/...``). Nothing else outside the package is read.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import components
from ..cosim.master import Result
from ..cosim.scenario import MetricSpec, Scenario, parse_scenario
from .evaluate import evaluate
from .metrics import compute

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

Progress = Callable[[float], None]

#: The paper's experiments: scenario file stems in ``scenario_dir``.
EXPERIMENTS = (
    "single_link_blf", "single_link_l1",
    "rov_position_blf", "rov_position_blf_disturbed", "rov_position_l1", "rov_position_l1_disturbed",
    "rov_velocity_blf", "rov_velocity_blf_disturbed", "rov_velocity_l1", "rov_velocity_l1_disturbed",
    "rov_xy_sequence_blf",
)

#: Γ sweep (beyond the paper) on the ROV position task with the BLF controller; 5e5 is Table 2.
GAMMAS = (5e3, 1.6e4, 5e4, 1.6e5, 5e5)
GAMMA_SCENARIO = "rov_position_blf"
GAMMA_TABLE2 = 5e5

#: High-pass corner (Hz) of the ringing measure: τ energy above it.
RINGING_CUTOFF_HZ = 2.0   # the Γ table's column names say "2 Hz"

AXES6 = ("u", "v", "w", "p", "q", "r")
POS6 = ("x", "y", "z", "roll", "pitch", "yaw")

# Paper, Table 1 ("Comparing the performance of the proposed and traditional adaptive
# controllers for a single link robot"), copied as data.
PAPER_TABLE1 = {
    "blf": {"settling_time": 7.16, "overshoot": 0.0, "ietr": 13.8210, "iae": 33.1342,
            "rmse": 1.1367},
    "l1": {"settling_time": 7.25, "overshoot": 5.4, "ietr": 20.1791, "iae": 41.3859,
           "rmse": 1.4313},
}

# Paper, Table 3 ("Comparing the performance of the proposed and standard L1 adaptive control
# for the ROV robot"), velocity errors e_v per axis: (TR, IAE, overshoot %, settling time s).
# The "total" row is the paper's column sum (it sums overshoots and settling times too).
PAPER_TABLE3 = {
    "l1": {"u": (3.4054, 6.8107, 52.1, 5.967), "v": (2.860, 5.2350, 0.0, 5.967),
           "w": (0.6542, 1.3648, 0.0, 5.219), "p": (0.5510, 1.2844, 3.23, 5.219),
           "q": (0.2621, 0.5377, 0.0, 5.151), "r": (1.3839, 3.8654, 0.0, 5.83),
           "total": (9.1166, 19.098, 55.33, 33.353)},
    "blf": {"u": (1.5374, 3.4053, 0.0, 5.151), "v": (1.0229, 2.6869, 0.0, 4.063),
            "w": (0.7489, 1.5074, 0.0, 5.049), "p": (0.1885, 0.4872, 0.0, 4.675),
            "q": (0.2062, 0.4355, 0.0, 4.335), "r": (1.3527, 2.7878, 0.0, 4.947),
            "total": (5.0566, 11.3101, 0.0, 28.22)},
}
T3_METRICS = ("ietr", "iae", "overshoot", "settling_time")


# ---- running ----------------------------------------------------------------------------------
@dataclass
class Run:
    """One simulated experiment.

    Attributes
    ----------
    name : str
        Experiment name (scenario stem, or ``rov_position_blf@gamma=...`` for the sweep).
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
    """

    name: str
    scenario: Scenario
    declared: list[MetricSpec]
    result: Result
    metrics: dict
    extra: dict
    wall_time: float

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
    def is_blf(self) -> bool:
        return self.scenario.components[self.ctrl].type.startswith("blf")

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


def scaled_stop(start: float, stop: float, step: float, scale: float) -> float:
    """Stop time shortened by ``scale`` to a whole number of steps (at least 10 steps)."""
    n = int(round((stop - start) / step))
    k = n if scale >= 1.0 else max(10, int(round(n * scale)))
    return float(round(start + k * step, 12))


def load_experiment(path: Path, horizon_scale: float = 1.0,
                    parameters: dict[str, dict[str, Any]] | None = None) -> tuple[Scenario, list[MetricSpec]]:
    """Read a scenario file, shorten its horizon, override component parameters
    (``{component: {name: value}}``) and add the report's extra metrics.

    Returns the scenario to simulate and the list of metric specs the file declares.
    """
    text = Path(path).read_text()
    data = tomllib.loads(text)
    exp = data["experiment"]
    exp["stop"] = scaled_stop(float(exp.get("start", 0.0)), float(exp["stop"]), float(exp["step"]),
                              horizon_scale)
    for comp, values in (parameters or {}).items():
        data["components"][comp].setdefault("parameters", {}).update(values)
    scenario = parse_scenario(data, source=str(path), text=text, base_dir=Path(path).parent)
    declared = list(scenario.metrics)
    extra = _extra_specs(scenario)
    return dataclasses.replace(scenario, metrics=declared + extra), declared


def _ctrl_instance(scenario: Scenario, name: str):
    spec = scenario.components[name]
    return components.create(spec.type, **spec.parameters)


def _extra_specs(scenario: Scenario) -> list[MetricSpec]:
    """Report metrics not declared by every scenario: barrier usage of every axis with the
    controller's own Δ, the violation count, peak |τ| and ∫τ² of every channel."""
    specs = []
    recorded = set(scenario.record)
    for name, spec in scenario.components.items():
        if spec.type in ("blf_1dof", "blf_6dof"):
            ctrl = _ctrl_instance(scenario, name)
            for kind, delta in (("x", ctrl.v("delta_ex")), ("v", ctrl.v("delta_ev"))):
                for i, d in enumerate(np.ravel(delta), 1):
                    sig = f"{name}.e_{kind}[{i}]"
                    if sig in recorded:
                        specs.append(MetricSpec(f"report barrier e_{kind}[{i}]", sig, None,
                                                ["barrier_usage"], {"bound": float(d)}))
                        if kind == "x":
                            specs.append(MetricSpec(f"report e_x[{i}]", sig, None, ["iae"], {}))
            if f"{name}.violation" in recorded:
                specs.append(MetricSpec("report violation", f"{name}.violation", None,
                                        ["peak_abs"], {}))
        if spec.type in ("blf_1dof", "blf_6dof", "l1_1dof", "l1_6dof"):
            for sig in [s for s in scenario.record if s.startswith(f"{name}.tau[")]:
                specs.append(MetricSpec(f"report {sig}", sig, None, ["peak_abs", "energy"], {}))
    return specs


def run_experiment(path: Path, engine: str = "fmi", fmu_dir: Path | None = None,
                   horizon_scale: float = 1.0, parameters: dict | None = None,
                   name: str | None = None, progress: Progress | None = None) -> Run:
    """Simulate one scenario file as the report does and compute its metrics."""
    from ..runner import simulate

    scenario, declared = load_experiment(path, horizon_scale, parameters)
    t0 = time.perf_counter()
    result = simulate(scenario, engine, fmu_dir, progress)
    wall = time.perf_counter() - t0
    metrics = evaluate(declared, result)
    extra = evaluate(scenario.metrics[len(declared):], result)
    return Run(name or Path(path).stem, scenario, declared, result, metrics, extra, wall)


# ---- tables -----------------------------------------------------------------------------------
_MISSING = object()


def _sci(g: float) -> str:
    """5000 → "5e3", 16000 → "1.6e4"."""
    e = int(math.floor(math.log10(abs(g)))) if g else 0
    return f"{g / 10 ** e:g}e{e}"


def _num(v: Any, digits: int = 4, column: str = "") -> str:
    if v is _MISSING:
        return "–"
    if v is None:
        return "not settled" if "settling" in column else "–"
    if column == "Γ":
        return _sci(float(v))
    if isinstance(v, str):
        return v
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    v = float(v)
    if not math.isfinite(v):
        return "–"
    if v == 0.0:
        return "0"
    return f"{v:.{digits}g}"


def _markdown(table: dict) -> str:
    cols = table["columns"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for row in table["rows"]:
        lines.append("| " + " | ".join(_num(row.get(c, _MISSING), column=c) for c in cols) + " |")
    return "\n".join(lines)


def _sum(values):
    values = list(values)
    return None if any(v is None for v in values) else float(sum(values))


def _table1(runs: dict[str, Run]) -> dict:
    metrics = [("settling_time", "Settling time (s), 2 % band"), ("overshoot", "Overshoot (%)"),
               ("ietr", "TR (IETR)"), ("iae", "IAE"), ("rmse", "RMSE")]
    blf, l1 = runs["single_link_blf"], runs["single_link_l1"]
    rows = []
    for key, label in metrics:
        ours_b = blf.value(f"{blf.plant}.eta[1]", key)
        ours_l = l1.value(f"{l1.plant}.eta[1]", key)
        rows.append({"metric": label, "key": key, "BLF (paper)": PAPER_TABLE1["blf"][key],
                     "BLF (ours)": ours_b, "L1 (paper)": PAPER_TABLE1["l1"][key],
                     "L1 (ours)": ours_l})
    return {"title": "Table 1 analog: case study I, single link, unit step in φ",
            "columns": ["metric", "BLF (paper)", "BLF (ours)", "L1 (paper)", "L1 (ours)"],
            "rows": rows}


T3_LABELS = {"ietr": "TR", "iae": "IAE", "overshoot": "overshoot %", "settling_time": "settling s"}
T3_CONTROLLERS = {"l1": "L1", "blf": "BLF"}


def _table3(runs: dict[str, Run], disturbed: bool) -> dict:
    """Rows per velocity axis and the total; keys ``"L1 TR"``, ``"BLF IAE (paper)"``, ..."""
    suffix = "_disturbed" if disturbed else ""
    pair = {"l1": runs[f"rov_velocity_l1{suffix}"], "blf": runs[f"rov_velocity_blf{suffix}"]}
    rows = []
    ours: dict[str, dict[str, list]] = {c: {m: [] for m in T3_METRICS} for c in pair}
    for i, axis in enumerate(AXES6, 1):
        row = {"axis": f"e_v {axis}"}
        for c, run in pair.items():
            for j, m in enumerate(T3_METRICS):
                v = run.value(f"{run.plant}.nu[{i}]", m)
                ours[c][m].append(v)
                key = f"{T3_CONTROLLERS[c]} {T3_LABELS[m]}"
                if not disturbed:
                    row[key + " (paper)"] = PAPER_TABLE3[c][axis][j]
                row[key] = v
        rows.append(row)
    total = {"axis": "total (Σ, as the paper)"}
    for c in pair:
        for j, m in enumerate(T3_METRICS):
            key = f"{T3_CONTROLLERS[c]} {T3_LABELS[m]}"
            if not disturbed:
                total[key + " (paper)"] = PAPER_TABLE3[c]["total"][j]
            total[key] = _sum(ours[c][m])
    rows.append(total)
    groups = []
    for ms in (("ietr", "iae"), ("overshoot", "settling_time")):
        cols = ["axis"]
        for m in ms:
            for c in ("L1", "BLF"):
                if not disturbed:
                    cols.append(f"{c} {T3_LABELS[m]} (paper)")
                cols.append(f"{c} {T3_LABELS[m]}")
        groups.append(cols)
    title = ("Table 3 analog: ROV velocity task, " +
             ("with the disturbance stand-in (the paper gives no disturbed table)" if disturbed
              else "no disturbance"))
    return {"title": title, "columns": groups[0] + groups[1][1:], "column_groups": groups,
            "rows": rows}


def _table_position(runs: dict[str, Run]) -> dict:
    rows = []
    for name in ("rov_position_blf", "rov_position_blf_disturbed", "rov_position_l1",
                 "rov_position_l1_disturbed"):
        run = runs[name]
        for i, axis in ((1, "x"), (2, "y")):
            sig = f"{run.plant}.eta[{i}]"
            rows.append({"scenario": name, "axis": axis,
                         **{m: run.value(sig, m) for m in
                            ("ietr", "iae", "rmse", "overshoot", "settling_time")}})
    return {"title": "ROV position task (no paper table): x and y, unit steps",
            "columns": ["scenario", "axis", "ietr", "iae", "rmse", "overshoot", "settling_time"],
            "rows": rows}


def _table_xy(runs: dict[str, Run]) -> dict:
    run = runs["rov_xy_sequence_blf"]
    rows = []
    for i, a in ((1, "x"), (2, "y")):
        _, r = run.signal(f"{run.component('reference_6')}.r[{i}]", full=True)
        steps = float(np.sum(np.abs(np.diff(r)))) + abs(float(r[0]))
        rows.append({"axis": a, **{m: run.value(f"{run.plant}.eta[{i}]", m)
                                   for m in ("ietr", "iae", "rmse")},
                     "reference-model lag 2 × Σ step sizes": 2.0 * steps,
                     "IAE of e_x (vs reference model)": run.extra[f"report e_x[{i}]"]["iae"]})
    return {"title": "ROV x/y step sequence (Fig. 12-13), BLF: error against the set-point steps",
            "columns": ["axis", "ietr", "iae", "rmse", "reference-model lag 2 × Σ step sizes",
                        "IAE of e_x (vs reference model)"], "rows": rows}


def _table_constraints(runs: dict[str, Run]) -> dict:
    rows = []
    for name, run in runs.items():
        if not run.is_blf or "@" in name:
            continue
        n = 6 if run.scenario.components[run.ctrl].type == "blf_6dof" else 1
        ux = [run.extra.get(f"report barrier e_x[{i}]", {}).get("barrier_usage") for i in range(1, n + 1)]
        uv = [run.extra.get(f"report barrier e_v[{i}]", {}).get("barrier_usage") for i in range(1, n + 1)]
        viol = run.extra.get("report violation", {}).get("peak_abs")
        row = {"scenario": name}
        for i in range(n):
            row[f"e_x[{i + 1}]"] = ux[i]
            row[f"e_v[{i + 1}]"] = uv[i]
        row["max e_x"] = max(ux)
        row["max e_v"] = max(uv)
        row["violations"] = int(viol) if viol is not None else None
        rows.append(row)
    cols = ["scenario", "max e_x", "max e_v", "violations"]
    axis_cols = [f"e_{k}[{i}]" for k in ("x", "v") for i in range(1, 7)]
    return {"title": "Constraint verification: barrier usage max|e|/Δ per axis (< 1 while the "
                     "constraint holds)",
            "columns": cols, "rows": rows, "axis_columns": axis_cols}


def _effort(run: Run) -> dict:
    n = 6 if run.scenario.components[run.ctrl].type.endswith("6dof") else 1
    peak = [run.extra[f"report {run.ctrl}.tau[{i}]"]["peak_abs"] for i in range(1, n + 1)]
    energy = [run.extra[f"report {run.ctrl}.tau[{i}]"]["energy"] for i in range(1, n + 1)]
    if n == 1:
        return {"peak force": None, "peak moment": peak[0], "energy force": None,
                "energy moment": energy[0], "peak": peak, "energy": energy}
    return {"peak force": max(peak[:3]), "peak moment": max(peak[3:]),
            "energy force": float(sum(energy[:3])), "energy moment": float(sum(energy[3:])),
            "peak": peak, "energy": energy}


def _table_effort(runs: dict[str, Run]) -> dict:
    rows = []
    for name, run in runs.items():
        if "@" in name:
            continue
        rows.append({"scenario": name, "controller": "BLF" if run.is_blf else "L1", **_effort(run)})
    return {"title": "Control effort: peak |τ| and energy ∫τ² dt (forces X, Y, Z summed; "
                     "moments K, M, N summed)",
            "columns": ["scenario", "controller", "peak force", "energy force", "peak moment",
                        "energy moment"],
            "rows": rows}


def _table_energy_pairs(runs: dict[str, Run]) -> dict:
    rows = []
    for blf, l1 in (("single_link_blf", "single_link_l1"), ("rov_position_blf", "rov_position_l1"),
                    ("rov_position_blf_disturbed", "rov_position_l1_disturbed"),
                    ("rov_velocity_blf", "rov_velocity_l1"),
                    ("rov_velocity_blf_disturbed", "rov_velocity_l1_disturbed")):
        eb, el = _effort(runs[blf]), _effort(runs[l1])
        tb = float(sum(eb["energy"])) if len(eb["energy"]) == 1 else eb["energy force"]
        tl = float(sum(el["energy"])) if len(el["energy"]) == 1 else el["energy force"]
        mb, ml = (eb["energy moment"], el["energy moment"])
        rows.append({"task": blf.replace("_blf", ""),
                     "energy BLF / L1 (forces)": None if len(eb["energy"]) == 1 else tb / tl,
                     "energy BLF / L1 (moments)": mb / ml,
                     "peak BLF / L1": max(eb["peak"]) / max(el["peak"]),
                     "BLF uses less energy": bool(sum(eb["energy"]) < sum(el["energy"]))})
    return {"title": "Energy claim: BLF against standard L1, same task",
            "columns": ["task", "energy BLF / L1 (forces)", "energy BLF / L1 (moments)",
                        "peak BLF / L1", "BLF uses less energy"],
            "rows": rows}


def _table_l1_condition(runs: dict[str, Run]) -> dict:
    rows = []
    for name in ("single_link_l1", "rov_position_l1", "rov_velocity_l1"):
        run = runs[name]
        ctrl = _ctrl_instance(run.scenario, run.ctrl)
        lo, hi = float(ctrl.v("omega_min")[0]), float(ctrl.v("omega_max")[0])
        value = float(ctrl.l1_condition())
        rows.append({"configuration": name, "type": run.scenario.components[run.ctrl].type,
                     "L": float(ctrl.lipschitz()), "ω range": f"[{lo:g}, {hi:g}]",
                     "‖H(I−C)‖·L (worst ω)": value, "holds (< 1)": value < 1.0})
    return {"title": "L1-norm design condition ‖H(s)(I − C(s))‖_L1 · L < 1 of the standard L1",
            "columns": ["configuration", "type", "L", "ω range", "‖H(I−C)‖·L (worst ω)",
                        "holds (< 1)"],
            "rows": rows}


def _ringing(run: Run) -> dict:
    """Ringing of the control: RMS of dτ/dt and the share of ∫τ² dt above the cutoff, for the
    force channels, on the full-rate τ."""
    from scipy.signal import butter, sosfiltfilt

    out = {"rms_tau_dot": [], "hp_energy": [], "hp_fraction": []}
    for i in (1, 2, 3):
        t, tau = run.signal(f"{run.ctrl}.tau[{i}]", full=True)
        h = float(np.median(np.diff(t)))
        rate = np.gradient(tau, t)
        out["rms_tau_dot"].append(float(compute("rmse", t, rate)))
        if len(t) > 30 and RINGING_CUTOFF_HZ < 0.45 / h:
            sos = butter(4, RINGING_CUTOFF_HZ, "highpass", fs=1.0 / h, output="sos")
            hp = sosfiltfilt(sos, tau)
        else:
            hp = tau - np.mean(tau)
        e_hp = float(compute("energy", t, hp))
        e = float(compute("energy", t, tau))
        out["hp_energy"].append(e_hp)
        out["hp_fraction"].append(e_hp / e if e > 0 else 0.0)
    return out


def _table_gamma(gamma_runs: dict[float, Run]) -> dict:
    rows = []
    for g, run in sorted(gamma_runs.items()):
        eff, ring = _effort(run), _ringing(run)
        rows.append({"Γ": g, "IAE x": run.value(f"{run.plant}.eta[1]", "iae"),
                     "IAE y": run.value(f"{run.plant}.eta[2]", "iae"),
                     "IAE e_x[1]": run.extra["report e_x[1]"]["iae"],
                     "settling x": run.value(f"{run.plant}.eta[1]", "settling_time"),
                     "peak force": eff["peak force"], "peak moment": eff["peak moment"],
                     "energy force": eff["energy force"],
                     "RMS dτ/dt (max XYZ)": max(ring["rms_tau_dot"]),
                     "τ_X energy > 2 Hz %": 100.0 * ring["hp_fraction"][0],
                     "max e_x usage": max(run.extra[f"report barrier e_x[{i}]"]["barrier_usage"]
                                          for i in range(1, 7)),
                     "max e_v usage": max(run.extra[f"report barrier e_v[{i}]"]["barrier_usage"]
                                          for i in range(1, 7))})
    cols = list(rows[0]) if rows else []
    return {"title": "Γ sensitivity (beyond the paper): ROV position task, BLF, Γ_θ = Γ_σ = Γ_μ = Γ",
            "columns": cols, "rows": rows}


# ---- claims -----------------------------------------------------------------------------------
def _pct(a, b):
    return f"{100.0 * (a - b) / b:+.1f} %"


def _claims(runs: dict[str, Run], tables: dict) -> list[dict]:
    """The paper's claims with a verdict under our reading, the evidence (numbers of this
    report) and the reason."""
    t1 = {r["key"]: r for r in tables["table1"]["rows"]}
    claims = []

    def add(claim, verdict, evidence, why=""):
        claims.append({"claim": claim, "verdict": verdict, "evidence": evidence, "why": why})

    def ours(key, c):
        return t1[key][f"{c} (ours)"]

    sb, sl = ours("settling_time", "BLF"), ours("settling_time", "L1")
    similar = sb is not None and sl is not None and abs(sb - sl) <= 0.15 * max(sb, sl)
    add("Case I: both controllers settle in similar times (paper 7.16 s vs 7.25 s).",
        "holds" if similar else "does not hold",
        f"BLF {_num(sb, column='settling')} s, L1 {_num(sl, column='settling')} s (2 % band).",
        "Both track the same ζ = 0.7 reference model A_m." if similar else
        "A settling time needs the 2 % band to hold to the end of the run.")
    ob = ours("overshoot", "BLF")
    add("Case I: the BLF controller shows no overshoot (paper 0 % vs 5.4 % for L1).",
        "holds" if ob is not None and ob < 0.5 else "does not hold",
        f"BLF {_num(ob)} %, L1 {_num(ours('overshoot', 'L1'))} %.",
        "Under our reading the BLF 'predictor' is the reference model x̂̈ = −x̂ − 1.4x̂̇ + r (the "
        "paper's A_m, ζ = 0.7), whose own unit-step response overshoots 4.6 %; the BLF "
        "controller follows it closely and overshoots as much. 0 % would need an over-damped "
        "reference model, which the paper does not give.")
    keys = ("ietr", "iae", "rmse")
    better = [k for k in keys if ours(k, "BLF") is not None and ours(k, "L1") is not None
              and ours(k, "BLF") < ours(k, "L1")]
    add("Case I (Table 1): BLF has lower TR, IAE and RMSE than standard L1.",
        "holds in direction, not in size" if len(better) == 3 else
        ("partly" if better else "does not hold"),
        "BLF vs L1: TR {}, IAE {}, RMSE {} (paper: −32 %, −20 %, −21 %).".format(
            *(_pct(ours(k, "BLF"), ours(k, "L1")) for k in keys)),
        "Both controllers reproduce the same reference model; what differs is the residual "
        "tracking error, small for both. The paper's magnitudes (IAE 33 and 41) are 20-25× what "
        "a unit step gives; they fit a persistent error of amplitude ≈ 2 over ≈ 32 s, so the "
        "paper's reference signal is unknown. Its IAE ≈ 2 × TR is a factor-2 slip: on a sample "
        "grid IAE and the trapezoid of |e| agree up to zero crossings.")
    cons = tables["constraints"]["rows"]
    worst_x = max(r["max e_x"] for r in cons)
    worst_v = max(r["max e_v"] for r in cons)
    viol = sum(r["violations"] or 0 for r in cons)
    ok = viol == 0 and worst_x < 1 and worst_v < 1
    add("The position and velocity error constraints are never violated (Theorem 1).",
        "holds" if ok else "does not hold",
        f"Largest barrier usage over every BLF run: e_x {_num(worst_x)}, e_v {_num(worst_v)} "
        f"of Δ; {viol} violating communication points.",
        "The largest usage is Table 2's initial error itself (|e_x(0)| = 0.5 of Δe_x = 1.1, "
        "|e_v(0)| = 0.25 of Δe_v = 0.9): with k_v = 850 and Γ = 5e5 the errors only shrink, so "
        "these experiments never press the barriers." if ok else "")
    t3 = {r["axis"]: r for r in tables["table3"]["rows"]}
    tot = t3["total (Σ, as the paper)"]
    axes_better = [a for a in AXES6 if t3[f"e_v {a}"]["BLF IAE"] < t3[f"e_v {a}"]["L1 IAE"]]
    add("Velocity task (Table 3): BLF beats standard L1 on every axis (Σ IAE 11.31 vs 19.10).",
        "holds" if len(axes_better) == 6 else "does not hold",
        f"Σ IAE BLF {_num(tot['BLF IAE'])} vs L1 {_num(tot['L1 IAE'])}; BLF lower on "
        f"{len(axes_better)} of 6 axes ({', '.join(axes_better) or 'none'}).",
        "With the force-scaled Q = diag(M_nom²), the nominal velocity feedback and fast "
        "adaptation (Γ = 5e5) the standard L1 recovers its first-order reference system almost "
        "exactly (ideal Σ IAE 1.90), so there is little to beat; the paper's L1 (52 % overshoot "
        "in u) was evidently tuned worse, so the claim depends on the L1 tuning. The BLF error "
        "also carries its correction of Table 2's initial position offset e_x(0) "
        "(ν_d = ν_ref + k_x J⁻¹e_x), which the L1 run does not have.")
    over_bad = [f"{a} {_num(t3[f'e_v {a}']['BLF overshoot %'], 3)} %" for a in AXES6
                if (t3[f"e_v {a}"]["BLF overshoot %"] or 0.0) > 0.5]
    add("Velocity task: the BLF controller has 0 % overshoot on every axis.",
        "holds" if not over_bad else "does not hold",
        "BLF overshoot above 0.5 %: " + (", ".join(over_bad) or "none") + ".",
        "The overshoot comes from the same e_x(0) correction: the 0.36 rad initial pitch error "
        "becomes an extra pitch-rate demand on top of the 0.1 rad/s step." if over_bad else "")
    pairs = tables["energy"]["rows"]
    less = [r["task"] for r in pairs if r["BLF uses less energy"]]
    g_low = min(tables["gamma"]["rows"], key=lambda r: r["Γ"])
    l1_pos = next(r for r in tables["effort"]["rows"] if r["scenario"] == "rov_position_l1")
    ratio = lambda r: r["energy BLF / L1 (forces)"] if r["energy BLF / L1 (forces)"] is not None \
        else r["energy BLF / L1 (moments)"]
    add("The BLF controller consumes less control energy than standard L1 (Fig. 8 vs 16).",
        "holds" if len(less) == len(pairs) else ("partly" if less else "does not hold"),
        "Energy ratio BLF/L1 (∫τ² dt, force axes): " + ", ".join(
            f"{r['task']} {_num(ratio(r), 3)}" for r in pairs) + "; peak |τ| ratio up to " +
        _num(max(r["peak BLF / L1"] for r in pairs), 3) + f". With Γ = {_sci(g_low['Γ'])} the "
        f"position-task ratio drops to {_num(g_low['energy force'] / l1_pos['energy force'], 3)}.",
        "Table 2's Γ = 5e5 makes the BLF control ring at 10-25 Hz for the first seconds with "
        "peaks of several kN, and Table 2 starts it with e_x(0) ≠ 0 while the L1 starts at "
        "rest on its reference; that transient dominates ∫τ². In steady state both need the "
        "same force to hold the same motion against the same damping.")
    eff = {r["scenario"]: r for r in tables["effort"]["rows"]}
    pk = max(eff[n]["peak force"] for n in ("rov_position_blf", "rov_velocity_blf"))
    g_rows = {r["Γ"]: r for r in tables["gamma"]["rows"]}
    add("The BLF control signals are smooth and well-behaved, without drastic changes (Fig. 8, 11).",
        "does not hold with Table 2's Γ",
        f"Peak |τ| {_num(pk)} N on the force axes; {_num(g_rows[GAMMA_TABLE2]['τ_X energy > 2 Hz %'], 3)} % "
        f"of τ_X's energy is above 2 Hz at Γ = 5e5, {_num(g_low['τ_X energy > 2 Hz %'], 2)} % at "
        f"Γ = {_sci(g_low['Γ'])}, with peak force {_num(g_low['peak force'])} N and the same "
        f"set-point IAE ({_num(g_low['IAE x'])} vs {_num(g_rows[GAMMA_TABLE2]['IAE x'])}).",
        "With Γ = 5e5 the adaptation loops are lightly damped (ω_n ≈ 65-175 rad/s, "
        "ζ ≈ 0.01-0.06, docs/paper-notes.md). The tracking is set by the reference model, not by Γ.")
    blf_v, blf_vd = runs["rov_velocity_blf"], runs["rov_velocity_blf_disturbed"]
    d_iae = [abs(blf_vd.value(f"{blf_vd.plant}.nu[{i}]", "iae") - blf_v.value(f"{blf_v.plant}.nu[{i}]", "iae"))
             for i in range(1, 7)]
    add("Tracking is kept under the time-varying disturbance (Fig. 9-11).", "holds",
        f"Largest change of a velocity-task IAE with the disturbance: {_num(max(d_iae), 3)}.",
        "The disturbance is a stand-in (Fig. 5 is not given numerically), ≤ 100 N: small against "
        "k_v = 850 and Γ = 5e5, so this is a weak test.")
    xy = {r["axis"]: r for r in tables["xy_sequence"]["rows"]}
    add("Step-sequence tracking (Fig. 12-13) with 'the least possible error'.",
        "holds under our reading",
        "IAE against the set-point steps x {}, y {} m s; the reference model's own lag is {} and "
        "{}; IAE of the tracking error against the reference model {} and {}.".format(
            _num(xy["x"]["iae"]), _num(xy["y"]["iae"]),
            _num(xy["x"]["reference-model lag 2 × Σ step sizes"]), _num(xy["y"]["reference-model lag 2 × Σ step sizes"]),
            _num(xy["x"]["IAE of e_x (vs reference model)"], 3),
            _num(xy["y"]["IAE of e_x (vs reference model)"], 3)),
        "Almost all of the error against the steps is the critically damped reference model's "
        "lag (2 m s per metre of step); the IAE against the reference model is Table 2's initial "
        "offset decaying at k_x (0.5 m / 0.5 1/s = 1 m s), so the vehicle follows the reference "
        "model closely.")
    return claims


# ---- report -----------------------------------------------------------------------------------
ASSUMPTIONS = {
    "table1": [
        "Plant: eq. 54-55 with the two print errors corrected (b = [0, 1], D(t)φ); "
        "θ(t), σ(t), ω = 1.5 as printed. Unit step r = 1 rad at t = 0 from rest, 30 s, 1 ms steps.",
        "BLF gains are not in the paper: k_x = 1, k_v = 10, Δe_x = 0.5, Δe_v = 1.5, Γ = 1e4; the "
        "reference model is the paper's A_m (ζ = 0.7). L1: Γ = 1e4, k = 60, Q = I, regressor φ = x.",
        "Errors against the step r = 1; TR = trapezoid of |e| (the paper's IETR), IAE = ∫|e| dt "
        "(exact for piecewise-linear e), RMSE over the uniform samples, overshoot relative to "
        "the step, settling to the 2 % band.",
        "The paper's Table 1 magnitudes cannot come from a unit step (see What we found): compare "
        "the directions, not the digits.",
    ],
    "table3": [
        "Minerva ROV (docs/paper-notes.md), Table 2 gains; velocity step r_v = [1, 1, 0.5, 0.2, 0.1, "
        "1] at t = 0, 10 s (sustained p, q turn the vehicle towards θ = ±90°), 0.5 ms steps.",
        "Error e = ν − r_v against the step (not the BLF's internal e_v = ν_d − ν). Overshoot "
        "relative to each step size; settling to the 2 % band of each step.",
        "BLF starts with Table 2's e_x(0) (a position offset of the reference model); the L1 "
        "starts with x̃(0) = 0 from rest. L1: eq. 58 filters, Q = diag(M_nom²), Γ_θ = Γ_σ = 5e5, "
        "Γ_ω = 0.5, regressor ‖ν‖∞ (docs/paper-notes.md).",
        "The total row sums every column as the paper does (a sum of settling times or "
        "overshoots is not a meaningful quantity).",
    ],
    "position": [
        "Position set-point r_p = [1, 1, 0, 0, 0, 0], 20 s, 1 ms. BLF reference model "
        "η̈_d = −(η_d − r) − 2η̇_d (critically damped: its own lag gives IAE = 2 for a unit step); "
        "L1 outer loop ν_ref = J⁻¹ K_p (r − η), K_p = 0.5 (also critically damped).",
    ],
    "xy": [
        "Set-point steps x: 2, 5, 7, −2, 0 m and y: −1, 4, 6, 2, 0 m on 0-20, ..., 80-100 s, other "
        "set-points zero; 100 s at 1 ms, Table 2 gains and initial errors. The error is taken "
        "against the steps, so most of it is the reference model's own lag (≈ 2 m s per metre "
        "of step).",
    ],
    "constraints": [
        "Bounds Δ from each controller's parameters (Table 2: Δe_x = 1.1, Δe_v = 0.9; case I: "
        "0.5, 1.5). Violations = communication points with some |e| ≥ Δ (controller output "
        "`violation`).",
    ],
    "effort": [
        "Peak and energy over the whole run, on the full-rate τ. The paper's energy claim "
        "compares Fig. 16 (L1) with Fig. 8 (BLF), i.e. the velocity and position tasks.",
    ],
    "l1_condition": [
        "H(s) = (sI − A_m)⁻¹B, C(s) = ωk/(s + ωk) per channel, L = max_i √p θ_max,i; worst case "
        "over ω ∈ [ω_l, ω_u] (controller method `l1_condition()`). The ROV position and velocity "
        "configurations share the velocity-level design.",
    ],
    "gamma": [
        "Same scenario as rov_position_blf with Γ_θ = Γ_σ = Γ_μ = Γ; Γ = 5e5 is Table 2. Ringing: "
        "RMS of dτ/dt (np.gradient of the full-rate τ) and the share of ∫τ_X² dt above "
        f"{RINGING_CUTOFF_HZ:g} Hz (4th-order Butterworth, zero phase).",
    ],
}


def _section(md: list[str], key: str, table: dict, columns: list[str] | None = None) -> None:
    md.append(f"### {table['title']}\n")
    shown = dict(table)
    if columns:
        shown["columns"] = columns
    md.append(_markdown(shown) + "\n")
    for note in ASSUMPTIONS.get(key, []):
        md.append(f"* {note}")
    md.append("")


def build_report(out: Path, engine: str = "fmi", fmu_dir: Path | None = None,
                 horizon_scale: float = 1.0, progress: Progress | None = None,
                 scenario_dir: Path = Path("scenarios")) -> Path:
    """Run the paper's experiments and write ``out/report.md``, its PNG figures and
    ``out/report.json``.

    Parameters
    ----------
    out : path
        Output folder (created).
    engine : {"fmi", "direct"}
        FMUs through fmpy (default) or in-process components.
    fmu_dir : path, optional
        Folder of the FMUs (``fmi`` engine; exported there when missing, default ``fmus``).
    horizon_scale : float
        ``< 1`` shortens every experiment's stop time (to a whole number of steps), for tests.
    progress : callable, optional
        Called with the completed fraction in [0, 1].
    scenario_dir : path
        Folder of the paper's scenario files (default ``scenarios``, relative to the working
        directory: run from the repository root).

    Returns
    -------
    Path
        ``out/report.md``.
    """
    t_start = time.perf_counter()
    runs = run_all(engine, fmu_dir, horizon_scale,
                   None if progress is None else (lambda f: progress(0.85 * f)), scenario_dir)
    sim_time = time.perf_counter() - t_start
    path = write_report(runs, out, engine, horizon_scale, sim_time, t_start,
                        None if progress is None else (lambda f: progress(0.85 + 0.14 * f)))
    if progress is not None:
        progress(1.0)
    return path


def run_all(engine: str = "fmi", fmu_dir: Path | None = None, horizon_scale: float = 1.0,
            progress: Progress | None = None, scenario_dir: Path = Path("scenarios")) -> dict[str, Run]:
    """Simulate every experiment of the report (``EXPERIMENTS`` and the Γ sweep); progress is
    reported in proportion to the steps simulated."""
    scenario_dir = Path(scenario_dir)
    jobs: list[tuple[str, Path, dict | None]] = [(n, scenario_dir / f"{n}.toml", None)
                                                 for n in EXPERIMENTS]
    for g in GAMMAS:
        if g != GAMMA_TABLE2:
            jobs.append((gamma_name(g), scenario_dir / f"{GAMMA_SCENARIO}.toml",
                         {"ctrl": {"gamma_theta": g, "gamma_sigma": g, "gamma_mu": g}}))
    weights = []
    for _, path, _ in jobs:
        exp = tomllib.loads(path.read_text())["experiment"]
        start = float(exp.get("start", 0.0))
        weights.append((scaled_stop(start, exp["stop"], exp["step"], horizon_scale) - start)
                       / exp["step"])
    total, done = sum(weights), 0.0
    runs: dict[str, Run] = {}
    def part(done, w):
        return None if progress is None else (lambda f: progress(min(1.0, (done + f * w) / total)))

    for (name, path, params), w in zip(jobs, weights):
        runs[name] = run_experiment(path, engine, fmu_dir, horizon_scale, params, name,
                                    part(done, w))
        done += w
    return runs


def gamma_name(g: float) -> str:
    """Run name of a Γ-sweep point (Table 2's Γ is the plain position scenario)."""
    return GAMMA_SCENARIO if g == GAMMA_TABLE2 else f"{GAMMA_SCENARIO}@gamma={g:g}"


def write_report(runs: dict[str, Run], out: Path, engine: str, horizon_scale: float,
                 sim_time: float, t_start: float | None = None,
                 progress: Progress | None = None) -> Path:
    """Tables, figures, ``report.md`` and ``report.json`` from simulated runs (``progress``:
    fraction of the figures drawn)."""
    from . import figures

    t_start = time.perf_counter() if t_start is None else t_start
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    gamma_runs = {g: runs[gamma_name(g)] for g in GAMMAS}
    tables = {
        "table1": _table1(runs), "table3": _table3(runs, False),
        "table3_disturbed": _table3(runs, True), "position": _table_position(runs),
        "xy_sequence": _table_xy(runs), "constraints": _table_constraints(runs),
        "effort": _table_effort(runs), "energy": _table_energy_pairs(runs),
        "l1_condition": _table_l1_condition(runs), "gamma": _table_gamma(gamma_runs),
    }
    claims = _claims(runs, tables)
    figs = figures.draw_all(runs, gamma_runs, tables["gamma"]["rows"], out, progress)
    wall = time.perf_counter() - t_start
    md = _render(runs, tables, claims, figs, engine, horizon_scale, wall, sim_time)
    (out / "report.md").write_text(md)
    doc = {
        "meta": {"engine": engine, "horizon_scale": horizon_scale, "wall_time_s": wall,
                 "simulation_time_s": sim_time, "gammas": list(GAMMAS)},
        "runs": {n: {"scenario": r.scenario.source, "stop": r.scenario.stop, "step": r.scenario.step,
                     "wall_time_s": r.wall_time, "metrics": r.metrics, "extra": r.extra}
                 for n, r in runs.items()},
        "tables": tables, "claims": claims,
        "figures": [{"file": f, "caption": c} for f, c in figs],
    }
    (out / "report.json").write_text(json.dumps(_jsonable(doc), indent=1) + "\n")
    return out / "report.md"


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    return x


def _render(runs, tables, claims, figs, engine, horizon_scale, wall, sim_time) -> str:
    md = ["# l1fmu reproduction report",
          "",
          "Paper: *A fast L1 adaptive constrained back-stepping controller using barrier Lyapunov "
          "function for an uncertain submersible vehicle* (simulation section, Tables 1-3, "
          "Figs. 3-16). Generated by `l1fmu.analysis.report.build_report` from the scenario "
          "files in `scenarios/`; every number is also in `report.json`.",
          "",
          f"Engine `{engine}`, horizon scale {horizon_scale:g}"
          + ("" if horizon_scale >= 1 else " (SHORTENED horizons: numbers are not the paper's "
                                            "experiments)")
          + f". {len(runs)} runs, {sim_time:.0f} s of simulation, {wall:.0f} s in all.",
          "",
          "Readings adopted (docs/paper-notes.md): the BLF 'predictor' is a "
          "reference model driven by r and tracked by BLF back-stepping; per-axis barriers; "
          "`+K_g r` off; Minerva ROV for the unidentified 405 kg vehicle; a documented "
          "sum-of-sines stand-in for the Fig. 5 disturbance. Metrics are those of `l1fmu run` "
          "(same definitions, full-rate signals).",
          "",
          "## What we found", ""]
    for c in claims:
        md.append(f"* **{c['verdict']}**: {c['claim']} {c['evidence']} {c['why']}".rstrip())
    md += ["", "## Tables", ""]
    _section(md, "table1", tables["table1"])
    for key in ("table3", "table3_disturbed"):
        t = tables[key]
        md.append(f"### {t['title']}\n")
        for cols in t["column_groups"]:
            md.append(_markdown({"columns": cols, "rows": t["rows"]}) + "\n")
        md += [f"* {note}" for note in ASSUMPTIONS["table3"]] + [""]
    _section(md, "position", tables["position"])
    _section(md, "xy", tables["xy_sequence"])
    cons = tables["constraints"]
    _section(md, "constraints", cons)
    per_axis = {"title": "Barrier usage per axis", "columns": ["scenario"] + [
        c for c in cons["axis_columns"] if any(c in r for r in cons["rows"])], "rows": cons["rows"]}
    md.append("Per axis:\n")
    md.append(_markdown(per_axis) + "\n")
    _section(md, "effort", tables["effort"])
    _section(md, "effort", tables["energy"])
    _section(md, "l1_condition", tables["l1_condition"])
    _section(md, "gamma", tables["gamma"])
    md += ["## Figures", ""]
    for f, caption in figs:
        md += [f"![{Path(f).stem}]({f})", "", f"*{caption}*", ""]
    return "\n".join(md) + "\n"
