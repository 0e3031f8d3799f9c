"""Typed errors of l1fmu, each carrying what a user needs to fix the cause."""

from __future__ import annotations

from dataclasses import dataclass


class L1fmuError(Exception):
    """Base class of every error l1fmu raises on purpose."""


class ParameterError(L1fmuError, ValueError):
    """A component was given an unknown parameter name or an invalid value."""


@dataclass(frozen=True)
class Problem:
    """One problem found in a scenario file.

    Parameters
    ----------
    place : str
        Where in the file, as a key path (``connections[2]``) and, where known, a line.
    message : str
        What is wrong.
    """

    place: str
    message: str

    def __str__(self) -> str:
        return f"{self.place}: {self.message}"


class ScenarioError(L1fmuError):
    """A scenario file has one or more problems; all of them are listed."""

    def __init__(self, source: str, problems: list[Problem]):
        self.source = source
        self.problems = list(problems)
        lines = [f"{source}: {len(self.problems)} problem(s)"]
        lines += [f"  {p}" for p in self.problems]
        super().__init__("\n".join(lines))


class SlaveError(L1fmuError):
    """A component (in-process or FMU) failed during a co-simulation call.

    Parameters
    ----------
    component : str
        Instance name in the scenario.
    call : str
        The call that failed (``doStep``, ``getReal``, ...).
    time : float
        Simulation time of the call, s.
    status : str
        FMI status name or exception type.
    detail : str
        The component's own message or log lines.
    """

    def __init__(self, component: str, call: str, time: float, status: str, detail: str = ""):
        self.component = component
        self.call = call
        self.time = time
        self.status = status
        self.detail = detail
        msg = f"component '{component}' failed in {call} at t = {time:.6g} s: {status}"
        if detail:
            msg += f"\n{detail}"
        super().__init__(msg)


class ConstraintViolation(L1fmuError):
    """A barrier constraint was violated or a run was started outside the bounds."""
