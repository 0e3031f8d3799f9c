"""The reproduction report: run the paper's experiments, tabulate them beside the paper's values,
draw the paper's figures and say which claims hold.

``build_report(out)`` runs every job of ``experiments.jobs`` (the paper's scenarios,
``scenarios/*.toml``: case study I with both controllers, the ROV position and velocity tasks
with both controllers from matched starts, without and with the disturbance stand-in, the x/y
step sequence; Table 2's asymmetric BLF start beside the matched one; the paper's literal L1
configurations; a sweep of the adaptation gain Γ; a step-size study of the L1 controller), and
writes into ``out``:

* ``report.md``: the tables (paper values beside ours, the assumptions under each), the figures
  and a "What we found" section (``l1fmu.analysis.claims``, from the tables only);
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

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import claims as claims_mod
from . import figures
from .experiments import (COMPARISONS, EXPERIMENTS, GAMMA_TABLE2, GAMMAS, L1_ROWS, STEPS,
                          Progress, Run, controller_instance, effective_parameters, gamma_name,
                          run_all, step_name)
from .formatting import markdown
from ..metrics.measures import compute
from .spectrum import CUTOFF_HZ, highpass, ringing

__all__ = ["EXPERIMENTS", "GAMMAS", "build_report", "write_report"]

#: Window (s) over which the ringing of τ is measured: the transient after the start.
RING_WINDOW = (0.0, 3.0)
#: High-pass corner (Hz) of the L1 chatter measure, and its window (s, after the start step).
CHATTER_HZ = 50.0
CHATTER_WINDOW = (0.1, 2.0)

AXES6 = ("u", "v", "w", "p", "q", "r")
TAU6 = ("X", "Y", "Z", "K", "M", "N")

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


# ---- tables -----------------------------------------------------------------------------------
def _sum(values):
    values = list(values)
    return None if any(v is None for v in values) else float(sum(values))


def _change(a, b):
    """Relative change of ``a`` against ``b``, %."""
    return None if a is None or b is None else 100.0 * (a - b) / b


def _table1(runs: dict[str, Run]) -> dict:
    metrics = [("settling_time", "Settling time (s), 2 % band"), ("overshoot", "Overshoot (%)"),
               ("ietr", "TR (IETR)"), ("iae", "IAE"), ("rmse", "RMSE")]
    blf, l1 = runs["single_link_blf"], runs["single_link_l1"]
    rows = []
    for key, label in metrics:
        ours_b = blf.value(f"{blf.plant}.eta[1]", key)
        ours_l = l1.value(f"{l1.plant}.eta[1]", key)
        pb, pl = PAPER_TABLE1["blf"][key], PAPER_TABLE1["l1"][key]
        rows.append({"metric": label, "key": key, "BLF (paper)": pb, "BLF (ours)": ours_b,
                     "L1 (paper)": pl, "L1 (ours)": ours_l,
                     "BLF vs L1 % (paper)": _change(pb, pl) if pl else None,
                     "BLF vs L1 % (ours)": _change(ours_b, ours_l) if ours_l else None})
    return {"title": "Table 1 analog: case study I, single link, unit step in φ",
            "columns": ["metric", "BLF (paper)", "BLF (ours)", "L1 (paper)", "L1 (ours)",
                        "BLF vs L1 % (paper)", "BLF vs L1 % (ours)"],
            "rows": rows}


T3_LABELS = {"ietr": "TR", "iae": "IAE", "overshoot": "overshoot %", "settling_time": "settling s"}
T3_CONTROLLERS = {"l1": "L1", "blf": "BLF"}


def _table3(runs: dict[str, Run], blf: str, l1: str, title: str, paper: bool) -> dict:
    """Rows per velocity axis and the total; keys ``"L1 TR"``, ``"BLF IAE (paper)"``, ..."""
    pair = {"l1": runs[l1], "blf": runs[blf]}
    rows = []
    ours: dict[str, dict[str, list]] = {c: {m: [] for m in T3_METRICS} for c in pair}
    for i, axis in enumerate(AXES6, 1):
        row: dict[str, Any] = {"axis": f"e_v {axis}"}
        for c, run in pair.items():
            for j, m in enumerate(T3_METRICS):
                v = run.value(f"{run.plant}.nu[{i}]", m)
                ours[c][m].append(v)
                key = f"{T3_CONTROLLERS[c]} {T3_LABELS[m]}"
                if paper:
                    row[key + " (paper)"] = PAPER_TABLE3[c][axis][j]
                row[key] = v
        rows.append(row)
    total: dict[str, Any] = {"axis": "total (Σ, as the paper)"}
    for c in pair:
        for j, m in enumerate(T3_METRICS):
            key = f"{T3_CONTROLLERS[c]} {T3_LABELS[m]}"
            if paper:
                total[key + " (paper)"] = PAPER_TABLE3[c]["total"][j]
            total[key] = _sum(ours[c][m])
    rows.append(total)
    groups = []
    for ms in (("ietr", "iae"), ("overshoot", "settling_time")):
        cols = ["axis"]
        for m in ms:
            for c in ("L1", "BLF"):
                if paper:
                    cols.append(f"{c} {T3_LABELS[m]} (paper)")
                cols.append(f"{c} {T3_LABELS[m]}")
        groups.append(cols)
    b_iae, l_iae = total["BLF IAE"], total["L1 IAE"]
    summary = {"Σ IAE BLF": b_iae, "Σ IAE L1": l_iae, "Σ IAE BLF vs L1 %": _change(b_iae, l_iae),
               "axes BLF lower": [a for a, r in zip(AXES6, rows) if r["BLF IAE"] < r["L1 IAE"]],
               "max BLF overshoot %": max(r["BLF overshoot %"] or 0.0 for r in rows[:6]),
               "blf": blf, "l1": l1}
    summary["number of axes BLF lower"] = len(summary["axes BLF lower"])
    if paper:
        pb, pl = PAPER_TABLE3["blf"]["total"][1], PAPER_TABLE3["l1"]["total"][1]
        summary.update({"Σ IAE BLF (paper)": pb, "Σ IAE L1 (paper)": pl,
                        "Σ IAE BLF vs L1 % (paper)": _change(pb, pl)})
    return {"title": title, "columns": groups[0] + groups[1][1:], "column_groups": groups,
            "rows": rows, "summary": summary}


def _table_position(runs: dict[str, Run]) -> dict:
    rows = []
    for name in ("rov_position_blf", "rov_position_blf_disturbed", "rov_position_l1",
                 "rov_position_l1_disturbed", "rov_position_blf@table2_ex0"):
        run = runs[name]
        for i, axis in ((1, "x"), (2, "y")):
            sig = f"{run.plant}.eta[{i}]"
            rows.append({"scenario": name, "axis": axis,
                         **{m: run.value(sig, m) for m in
                            ("ietr", "iae", "rmse", "overshoot", "settling_time")}})
    return {"title": "ROV position task (no paper table): x and y, unit steps",
            "columns": ["scenario", "axis", "ietr", "iae", "rmse", "overshoot", "settling_time"],
            "rows": rows}


def _table_lag(runs: dict[str, Run]) -> dict:
    """IAE against the set-point split into the reference model's lag (set-point − η_d) and
    the tracking error (η_d − η), each integrated from the full-rate signals."""
    rows = []
    for name in ("rov_position_blf", "rov_position_blf@table2_ex0", "rov_xy_sequence_blf"):
        run = runs[name]
        for i, axis in ((1, "x"), (2, "y")):
            rows.append({"scenario": name, "axis": axis,
                         "IAE set-point − plant": run.value(f"{run.plant}.eta[{i}]", "iae"),
                         "IAE set-point − reference model (lag)":
                             run.extra[f"report lag[{i}]"]["iae"],
                         "IAE reference model − plant (tracking)":
                             run.extra[f"report e_x[{i}]"]["iae"]})
    return {"title": "Where the position IAE comes from (BLF): reference-model lag and tracking "
                     "error, measured from the signals",
            "columns": ["scenario", "axis", "IAE set-point − plant",
                        "IAE set-point − reference model (lag)",
                        "IAE reference model − plant (tracking)"], "rows": rows}


def _table_xy(runs: dict[str, Run]) -> dict:
    run = runs["rov_xy_sequence_blf"]
    rows = []
    for i, a in ((1, "x"), (2, "y")):
        rows.append({"axis": a, **{m: run.value(f"{run.plant}.eta[{i}]", m)
                                   for m in ("ietr", "iae", "rmse")},
                     "IAE of e_x (vs reference model)": run.extra[f"report e_x[{i}]"]["iae"]})
    return {"title": "ROV x/y step sequence (Fig. 12-13), BLF: error against the set-point steps",
            "columns": ["axis", "ietr", "iae", "rmse", "IAE of e_x (vs reference model)"],
            "rows": rows}


def _table_constraints(runs: dict[str, Run]) -> dict:
    rows = []
    for name, run in runs.items():
        if not run.is_blf or "@gamma" in name:
            continue
        n = 6 if run.ctrl_type == "blf_6dof" else 1
        ux = [run.extra.get(f"report barrier e_x[{i}]", {}).get("barrier_usage")
              for i in range(1, n + 1)]
        uv = [run.extra.get(f"report barrier e_v[{i}]", {}).get("barrier_usage")
              for i in range(1, n + 1)]
        viol = run.extra.get("report violation", {}).get("peak_abs")
        row: dict[str, Any] = {"scenario": name}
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
    n = 6 if run.ctrl_type.endswith("6dof") else 1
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
        if "@gamma" in name or "@step" in name:
            continue
        rows.append({"scenario": name, "controller": "BLF" if run.is_blf else "L1", **_effort(run)})
    return {"title": "Control effort: peak |τ| and energy ∫τ² dt (forces X, Y, Z summed; "
                     "moments K, M, N summed)",
            "columns": ["scenario", "controller", "peak force", "energy force", "peak moment",
                        "energy moment"],
            "rows": rows}


def _table_energy_pairs(runs: dict[str, Run]) -> dict:
    rows = []
    for label, blf, l1, matched in COMPARISONS:
        eb, el = _effort(runs[blf]), _effort(runs[l1])
        one = len(eb["energy"]) == 1
        rows.append({"comparison": label, "start": "matched" if matched else "asymmetric",
                     "BLF run": blf, "L1 run": l1,
                     "energy BLF / L1 (forces)":
                         None if one else eb["energy force"] / el["energy force"],
                     "energy BLF / L1 (moments)": eb["energy moment"] / el["energy moment"],
                     "peak BLF / L1": max(eb["peak"]) / max(el["peak"]),
                     "BLF uses less energy": bool(sum(eb["energy"]) < sum(el["energy"]))})
    return {"title": "Energy claim: BLF against standard L1, same task",
            "columns": ["comparison", "start", "energy BLF / L1 (forces)",
                        "energy BLF / L1 (moments)", "peak BLF / L1", "BLF uses less energy"],
            "rows": rows}


def _table_comparisons(runs: dict[str, Run]) -> dict:
    """Every compared pair with what it shares (for the fairness test and the reader)."""
    rows = []
    for label, blf, l1, matched in COMPARISONS:
        cb, cl = runs[blf].conditions(), runs[l1].conditions()
        ctrl = effective_parameters(runs[blf].scenario, runs[blf].ctrl)
        rows.append({"comparison": label, "BLF run": blf, "L1 run": l1,
                     "start": "matched" if matched else "asymmetric (Table 2 e_x(0), BLF only)",
                     "same plant": cb["plant"] == cl["plant"],
                     "same reference": cb["reference"] == cl["reference"],
                     "same disturbance": cb["disturbance"] == cl["disturbance"],
                     "BLF e_x(0)": ctrl["e_x0"], "BLF dv0": ctrl["dv0"]})
    return {"title": "Compared pairs: matched conditions (headline) and Table 2's asymmetric start",
            "columns": ["comparison", "BLF run", "L1 run", "start", "same plant",
                        "same reference", "same disturbance"], "rows": rows}


def _table_l1_rows(runs: dict[str, Run]) -> dict:
    rows = []
    for name, what in L1_ROWS.items():
        run = runs[name]
        p = effective_parameters(run.scenario, run.ctrl)
        m_nom = np.asarray(p["M_nom"])
        q = np.asarray(p["q"])
        q_label = ("I" if np.allclose(q * m_nom ** 2, 1.0) else
                   "diag(M_nom²)" if np.allclose(q, 1.0) else "diag(q ⊙ M_nom²)")
        over = {a: run.value(f"{run.plant}.nu[{i}]", "overshoot") for i, a in enumerate(AXES6, 1)}
        settle = {a: run.value(f"{run.plant}.nu[{i}]", "settling_time")
                  for i, a in enumerate(AXES6, 1)}
        row = {"configuration": what, "run": name,
               "Q": q_label,
               "Γ_θ": p["gamma_theta"][0], "Γ_σ": p["gamma_sigma"][0], "Γ_ω": p["gamma_omega"][0],
               "Σ IAE": _sum(run.value(f"{run.plant}.nu[{i}]", "iae") for i in range(1, 7)),
               "not settled": ", ".join(a for a, v in settle.items() if v is None) or "none"}
        row.update({f"overshoot {a} %": over[a] for a in AXES6})
        row["max overshoot %"] = max(v or 0.0 for v in over.values())
        rows.append(row)
    return {"title": "Standard L1, ROV velocity task: the paper's configuration and the tuned one",
            "columns": ["configuration", "Q", "Γ_θ", "Γ_σ", "Γ_ω", "Σ IAE", "overshoot u %",
                        "overshoot p %", "overshoot q %", "max overshoot %", "not settled"],
            "rows": rows}


def _table_l1_condition(runs: dict[str, Run]) -> dict:
    rows = []
    for name in ("single_link_l1", "rov_position_l1", "rov_velocity_l1"):
        run = runs[name]
        ctrl = controller_instance(run.scenario, run.ctrl)
        lo, hi = float(ctrl.v("omega_min")[0]), float(ctrl.v("omega_max")[0])
        value = float(ctrl.l1_condition())
        rows.append({"configuration": name, "type": run.scenario.components[run.ctrl].type,
                     "L": float(ctrl.lipschitz()), "ω range": f"[{lo:g}, {hi:g}]",
                     "‖H(I−C)‖·L (worst ω)": value, "holds (< 1)": value < 1.0})
    return {"title": "L1-norm design condition ‖H(s)(I − C(s))‖_L1 · L < 1 of the standard L1",
            "columns": ["configuration", "type", "L", "ω range", "‖H(I−C)‖·L (worst ω)",
                        "holds (< 1)"],
            "rows": rows}


def _channel_ringing(run: Run, window, cutoff=CUTOFF_HZ) -> list:
    out = []
    for i in range(1, 7):
        t, tau = run.signal(f"{run.ctrl}.tau[{i}]", full=True)
        w = (window[0], min(window[1], float(t[-1])))
        out.append(ringing(t, tau, w, cutoff))
    return out


def _band(rings, share=0.05) -> tuple:
    """(lowest, highest) ringing frequency over the channels that ring with at least ``share``
    of the group's largest amplitude, and that amplitude."""
    top = max(r.amplitude for r in rings)
    f = [r.frequency for r in rings if r.amplitude >= share * top and math.isfinite(r.frequency)]
    return (min(f), max(f), top) if f and top > 0 else (None, None, top)


def _table_ringing(runs: dict[str, Run]) -> dict:
    """Ringing band of τ from its spectrum (``spectrum.ringing``) in the first seconds."""
    rows = []
    names = ["rov_position_blf", "rov_position_blf@table2_ex0", "rov_velocity_blf",
             "rov_velocity_blf@table2_ex0", "rov_position_l1", "rov_velocity_l1",
             "rov_velocity_l1@paper", "rov_velocity_l1@paper_one_gamma"]
    names += [gamma_name(g) for g in GAMMAS if g != GAMMA_TABLE2]
    for name in names:
        rings = _channel_ringing(runs[name], RING_WINDOW)
        row = {"run": name}
        for part, sl, unit in (("force", slice(0, 3), "N"), ("moment", slice(3, 6), "N m")):
            lo, hi, amp = _band(rings[sl])
            row[f"{part} band low Hz"] = lo
            row[f"{part} band high Hz"] = hi
            row[f"{part} ringing peak {unit}"] = amp
        row.update({f"τ_{TAU6[i]} Hz": r.frequency for i, r in enumerate(rings)})
        rows.append(row)
    return {"title": f"Ringing of τ (above {CUTOFF_HZ:g} Hz, "
                     f"{RING_WINDOW[0]:g}-{RING_WINDOW[1]:g} s): "
                     "spectral peak per channel, band over the channels that ring",
            "columns": ["run", "force band low Hz", "force band high Hz", "force ringing peak N",
                        "moment band low Hz", "moment band high Hz", "moment ringing peak N m"],
            "rows": rows}


def _table_chatter(runs: dict[str, Run]) -> dict:
    """L1 velocity task: τ content above ``CHATTER_HZ`` against the communication step."""
    rows = []
    for h in STEPS:
        run = runs[step_name(h)]
        rings = _channel_ringing(run, CHATTER_WINDOW, CHATTER_HZ)
        k = int(np.argmax([r.amplitude for r in rings]))
        rows.append({"step ms": 1e3 * h, "channel": f"τ_{TAU6[k]}",
                     "frequency Hz": rings[k].frequency, "peak above 50 Hz": rings[k].amplitude,
                     "stop s": run.scenario.stop})
    return {"title": f"Chatter of the standard L1 (velocity task): τ above {CHATTER_HZ:g} Hz, "
                     f"{CHATTER_WINDOW[0]:g} s to the end, against the communication step",
            "columns": ["step ms", "channel", "frequency Hz", "peak above 50 Hz", "stop s"],
            "rows": rows}


def _table_gamma(gamma_runs: dict[float, Run]) -> dict:
    rows = []
    for g, run in sorted(gamma_runs.items()):
        eff = _effort(run)
        rates, shares = [], []
        for i in (1, 2, 3):
            t, tau = run.signal(f"{run.ctrl}.tau[{i}]", full=True)
            rates.append(float(compute("rmse", t, np.gradient(tau, t))))
            e = float(compute("energy", t, tau))
            shares.append(float(compute("energy", t, highpass(t, tau))) / e if e > 0 else 0.0)
        rows.append({"Γ": g, "IAE x": run.value(f"{run.plant}.eta[1]", "iae"),
                     "IAE y": run.value(f"{run.plant}.eta[2]", "iae"),
                     "IAE e_x[1]": run.extra["report e_x[1]"]["iae"],
                     "settling x": run.value(f"{run.plant}.eta[1]", "settling_time"),
                     "peak force": eff["peak force"], "peak moment": eff["peak moment"],
                     "energy force": eff["energy force"],
                     "RMS dτ/dt (max XYZ)": max(rates),
                     "τ_X energy > 2 Hz %": 100.0 * shares[0],
                     "max e_x usage": max(run.extra[f"report barrier e_x[{i}]"]["barrier_usage"]
                                          for i in range(1, 7)),
                     "max e_v usage": max(run.extra[f"report barrier e_v[{i}]"]["barrier_usage"]
                                          for i in range(1, 7))})
    cols = list(rows[0]) if rows else []
    return {"title": "Γ sensitivity (beyond the paper): ROV position task, BLF, "
                     "Γ_θ = Γ_σ = Γ_μ = Γ",
            "columns": cols, "rows": rows}


# ---- report -----------------------------------------------------------------------------------
ASSUMPTIONS = {
    "table1": [
        "Plant: eq. 54-55 with the two print errors corrected (b = [0, 1], D(t)φ); "
        "θ(t), σ(t), ω = 1.5 as printed. Unit step r = 1 rad at t = 0 from rest, 30 s, 1 ms steps.",
        "BLF gains are not in the paper: k_x = 1, k_v = 10, Δe_x = 0.5, Δe_v = 1.5, Γ = 1e4; "
        "the reference model is the paper's A_m (ζ = 0.7). L1: Γ = 1e4, k = 60, Q = I, "
        "regressor φ = x.",
        "Errors against the step r = 1; TR = trapezoid of |e| (the paper's IETR), IAE = ∫|e| dt "
        "(exact for piecewise-linear e), RMSE over the uniform samples, overshoot relative to "
        "the step, settling to the 2 % band.",
        "The paper's Table 1 magnitudes cannot come from a unit step (see What we found): compare "
        "the directions, not the digits.",
    ],
    "table3": [
        "Minerva ROV (docs/paper-notes.md), Table 2 gains; velocity step "
        "r_v = [1, 1, 0.5, 0.2, 0.1, 1] at t = 0, 10 s (sustained p, q turn the vehicle towards "
        "θ = ±90°), 0.5 ms steps.",
        "Error e = ν − r_v against the step (not the BLF's internal e_v = ν_d − ν). Overshoot "
        "relative to each step size; settling to the 2 % band of each step.",
        "Matched starts: both controllers from rest at the origin, the BLF with e_x(0) = 0, so "
        "its initial errors come from the plant's state and the reference (the L1: x̃(0) = 0). "
        "L1: eq. 58 filters, Q = diag(M_nom²), Γ_θ = Γ_σ = 5e5, Γ_ω = 0.5, regressor ‖ν‖∞ "
        "(docs/paper-notes.md).",
        "The total row sums every column as the paper does (a sum of settling times or "
        "overshoots is not a meaningful quantity).",
    ],
    "table3_disturbed": [
        "As the undisturbed table, with the sum-of-sines stand-in for Fig. 5 on both plants.",
    ],
    "table3_asymmetric": [
        "The BLF starts with Table 2's e_x(0) = [0.5, 0.5, 0.4, 0, 0.36, 0.4] (a reference-model "
        "offset, corrected through ν_d = ν_ref + k_x J⁻¹e_x), the L1 from rest: the set-up of "
        "the paper's Table 2, shown for comparison with the matched headline.",
    ],
    "comparisons": [
        "Plant, reference and disturbance compared on every parameter value the components run "
        "with (defaults included; the plant's integration step left out).",
    ],
    "l1_rows": [
        "Velocity task, matched start. Q = I is the paper's literal Lyapunov weight "
        "(q = 1/M_nom² in Q = diag(q ⊙ M_nom²)); the tuned Q = diag(M_nom²) makes every "
        "channel's adaptation loop equally fast (docs/paper-notes.md). Estimates are projected "
        "and clamped, so no configuration diverges.",
    ],
    "lag": [
        "From the recorded signals: set-point r, the BLF reference model η_d (`x_ref`) and the "
        "plant η, integrated as IAE on the full-rate grid.",
    ],
    "ringing": [
        "Per channel: τ through a 4th-order zero-phase Butterworth high-pass, then the largest "
        "peak of its amplitude spectrum (rectangular window, zero-padded FFT, parabolic "
        "refinement; `l1fmu.analysis.spectrum`). The band spans the channels whose ringing "
        "amplitude is at least 5 % of the largest in the group (forces X, Y, Z; moments K, M, N); "
        "a channel whose spectrum has no peak above the corner does not ring (–). The peak is "
        "the largest |high-passed τ| in the window, the start transient included (an upper bound "
        "of the ringing amplitude).",
    ],
    "chatter": [
        "The L1 velocity scenario over its first seconds at each communication step (the plant "
        "and controller sub-steps follow it); the channel with the largest content above the "
        "corner is shown.",
    ],
    "position": [
        "Position set-point r_p = [1, 1, 0, 0, 0, 0], 20 s, 1 ms. BLF reference model "
        "η̈_d = −(η_d − r) − 2η̇_d (critically damped: its own lag gives IAE = 2 for a unit step); "
        "L1 outer loop ν_ref = J⁻¹ K_p (r − η), K_p = 0.5 (also critically damped).",
    ],
    "xy": [
        "Set-point steps x: 2, 5, 7, −2, 0 m and y: −1, 4, 6, 2, 0 m on 0-20, ..., 80-100 s, other "
        "set-points zero; 100 s at 1 ms, Table 2 gains and initial errors (a BLF-only run: no "
        "comparison). The error is taken against the steps; the lag table splits it.",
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
        f"{CUTOFF_HZ:g} Hz (4th-order Butterworth, zero phase).",
    ],
}


def _section(md: list[str], key: str, table: dict, columns: list[str] | None = None) -> None:
    md.append(f"### {table['title']}\n")
    shown = dict(table)
    if columns:
        shown["columns"] = columns
    md.append(markdown(shown) + "\n")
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


def write_report(runs: dict[str, Run], out: Path, engine: str, horizon_scale: float,
                 sim_time: float, t_start: float | None = None,
                 progress: Progress | None = None) -> Path:
    """Tables, figures, ``report.md`` and ``report.json`` from simulated runs (``progress``:
    fraction of the figures drawn)."""
    t_start = time.perf_counter() if t_start is None else t_start
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    gamma_runs = {g: runs[gamma_name(g)] for g in GAMMAS}
    tables = {
        "table1": _table1(runs),
        "table3": _table3(runs, "rov_velocity_blf", "rov_velocity_l1",
                          "Table 3 analog: ROV velocity task, no disturbance, matched starts "
                          "(both controllers from rest, no private offset)", True),
        "table3_disturbed": _table3(runs, "rov_velocity_blf_disturbed",
                                    "rov_velocity_l1_disturbed",
                                    "Table 3 analog: ROV velocity task, with the disturbance "
                                    "stand-in, matched starts (the paper gives no disturbed "
                                    "table)", False),
        "table3_asymmetric": _table3(runs, "rov_velocity_blf@table2_ex0", "rov_velocity_l1",
                                     "Table 3 analog, asymmetric start as in Table 2: the BLF "
                                     "starts with e_x(0), the L1 from rest (not a fair "
                                     "comparison; beside the matched one)", False),
        "l1_rows": _table_l1_rows(runs), "comparisons": _table_comparisons(runs),
        "position": _table_position(runs), "lag": _table_lag(runs),
        "xy_sequence": _table_xy(runs), "constraints": _table_constraints(runs),
        "effort": _table_effort(runs), "energy": _table_energy_pairs(runs),
        "ringing": _table_ringing(runs), "chatter": _table_chatter(runs),
        "l1_condition": _table_l1_condition(runs), "gamma": _table_gamma(gamma_runs),
    }
    claims = claims_mod.claims(tables)
    figs = figures.draw_all(runs, gamma_runs, tables["gamma"]["rows"], out, progress)
    wall = time.perf_counter() - t_start
    md = _render(runs, tables, claims, figs, engine, horizon_scale, wall, sim_time)
    (out / "report.md").write_text(md)
    doc = {
        "meta": {"engine": engine, "horizon_scale": horizon_scale, "wall_time_s": wall,
                 "simulation_time_s": sim_time, "gammas": list(GAMMAS)},
        "runs": {n: {"scenario": r.scenario.source, "stop": r.scenario.stop,
                     "step": r.scenario.step,
                     "overrides": r.overrides, "conditions": r.conditions(),
                     "controller": {"type": r.scenario.components[r.ctrl].type,
                                    "parameters": effective_parameters(r.scenario, r.ctrl)},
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
    _section(md, "comparisons", tables["comparisons"])
    for key in ("table3", "table3_disturbed", "table3_asymmetric"):
        t = tables[key]
        md.append(f"### {t['title']}\n")
        for cols in t["column_groups"]:
            md.append(markdown({"columns": cols, "rows": t["rows"]}) + "\n")
        md += [f"* {note}" for note in ASSUMPTIONS[key]] + [""]
    _section(md, "l1_rows", tables["l1_rows"])
    _section(md, "position", tables["position"])
    _section(md, "lag", tables["lag"])
    _section(md, "xy", tables["xy_sequence"])
    cons = tables["constraints"]
    _section(md, "constraints", cons)
    per_axis = {"title": "Barrier usage per axis", "columns": ["scenario"] + [
        c for c in cons["axis_columns"] if any(c in r for r in cons["rows"])], "rows": cons["rows"]}
    md.append("Per axis:\n")
    md.append(markdown(per_axis) + "\n")
    _section(md, "effort", tables["effort"])
    _section(md, "effort", tables["energy"])
    _section(md, "ringing", tables["ringing"])
    _section(md, "chatter", tables["chatter"])
    _section(md, "l1_condition", tables["l1_condition"])
    _section(md, "gamma", tables["gamma"])
    md += ["## Figures", ""]
    for f, caption in figs:
        md += [f"![{Path(f).stem}]({f})", "", f"*{caption}*", ""]
    return "\n".join(md) + "\n"
