"""Barrier violations of a run: what each controller's violation outputs say at the end.

A controller that guards bounds (``Component.violation_outputs``, the BLF controllers) keeps
the count of violated communication points and its first violation in outputs that only grow
(``violation``, ``violation_time``, ``violation_bound``, ``violation_error``,
``violation_limit``); ``build_master`` records them at every point. Their last recorded values
are the whole story of the run, also of a run that stopped at the violation.
"""

from __future__ import annotations

from typing import Any

from . import components
from .cosim.master import SimulationFailed
from .cosim.recording import Result

EXIT_VIOLATED = 3
"""Exit code of ``l1fmu run`` when a barrier constraint was violated."""


def violations(scenario, result: Result) -> dict[str, dict[str, Any]]:
    """The violation record of each component that violated a bound in ``result``.

    Parameters
    ----------
    scenario : l1fmu.cosim.scenario_model.Scenario
    result : Result
        What the run recorded (up to its failure, if any).

    Returns
    -------
    dict
        Per component name: ``count`` (communication points with some ``|e| ≥ Δ``),
        ``on_violation`` (``stop`` or ``continue``) and ``first``: ``time`` (s), ``bound``
        (``e_x[i]`` or ``e_v[i]``), ``error`` ``|e|`` and ``limit`` ``Δ`` (in the bound's unit),
        ``text`` (the same in one phrase). Components without violations are left out.
    """
    full = result.full if result.full is not None else result
    out: dict[str, dict[str, Any]] = {}
    for name, spec in scenario.components.items():
        cls = components.get(spec.type) if spec.type else None
        if cls is None or not cls.violation_outputs or not len(full.time):
            continue
        last = {var: float(full[f"{name}.{var}"][-1]) for var in cls.violation_outputs}
        if last["violation"] <= 0.0:
            continue
        k = int(last["violation_bound"]) - 1
        policy = spec.parameters.get("on_violation", cls.variable("on_violation").start)
        out[name] = {
            "count": int(last["violation"]), "on_violation": policy,
            "first": {"time": last["violation_time"],
                      "bound": cls.bound_name(k),
                      "error": last["violation_error"], "limit": last["violation_limit"],
                      "text": cls.bound_text(k, last["violation_error"],
                                             last["violation_limit"])}}
    return out


def stopped_by_violation(found: dict[str, dict[str, Any]],
                         failure: SimulationFailed | None) -> bool:
    """Whether ``failure`` is the stop that ``on_violation = "stop"`` asked for (or there is no
    failure at all): then the run's outcome is its violation."""
    if failure is None:
        return True
    record = found.get(failure.error.component)
    return record is not None and record["on_violation"] == "stop"


def summary_lines(found: dict[str, dict[str, Any]], steps: int) -> list[str]:
    """One plain line per violating component, e.g. ``ctrl: barrier constraints violated at
    12 of 20000 communication points, first at t = 0.5 s: |e_x[1]| = 1.2 >= delta_ex[1] = 1.1;
    the run stopped there (on_violation = "stop")``."""
    lines = []
    for name, rec in found.items():
        first = rec["first"]
        then = "the run stopped there" if rec["on_violation"] == "stop" else "the run went on"
        lines.append(f"{name}: barrier constraints violated at {rec['count']} of {steps} "
                     f"communication points, first at t = {first['time']:.6g} s: "
                     f"{first['text']}; {then} (on_violation = \"{rec['on_violation']}\")")
    return lines
