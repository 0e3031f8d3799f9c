"""Metrics of a scenario run: a scenario's ``[[metrics]]`` requests, evaluated on its recorded
result."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from .measures import compute

if TYPE_CHECKING:
    from ..cosim.recording import Result


@dataclass
class MetricSpec:
    """Metrics to compute on one recorded signal (a ``[[metrics]]`` table of a scenario).

    Attributes
    ----------
    name : str
        The target's name in ``metrics.json``.
    signal : str
        The recorded column (``component.variable[i]``).
    reference : str, float or None
        A recorded column or a constant the signal is compared with.
    metrics : list of str
        Names from ``l1fmu.metrics.measures.METRICS``.
    options : dict
        Keyword options of the metrics (``OPTIONS``).
    """

    name: str
    signal: str
    reference: str | float | None
    metrics: list[str]
    options: dict[str, Any]


def evaluate(specs: list[MetricSpec], result: Result) -> dict[str, dict[str, float | None]]:
    """Compute every requested metric.

    Parameters
    ----------
    specs : list of MetricSpec
        The scenario's metric targets.
    result : Result
        Recorded signals; metrics use its full-rate part (every communication point) where
        the run kept one.

    Returns
    -------
    dict
        For each target name, its metrics by name (``None`` where a settling band never held).
    """
    out: dict[str, dict[str, float | None]] = {}
    if result.full is not None and len(result.full.columns):
        result = result.full
    for spec in specs:
        signal = result[spec.signal]
        reference = result[spec.reference] if isinstance(spec.reference, str) else spec.reference
        values = {}
        for name in spec.metrics:
            value = compute(name, result.time, signal, reference, **spec.options)
            values[name] = None if value is None else float(value)
        out[spec.name] = values
    return out


def format_summary(metrics: dict[str, dict[str, float | None]]) -> str:
    """A plain-text table: one row per target, one column per metric."""
    if not metrics:
        return "(no metrics requested)"
    names = list(dict.fromkeys(m for values in metrics.values() for m in values))
    width = max(8, *(len(t) for t in metrics))
    lines = [f"{'target':{width}s} " + " ".join(f"{n:>13s}" for n in names)]
    for target, values in metrics.items():
        cells = []
        for n in names:
            v = values.get(n, math.nan) if n in values else math.nan
            cells.append(f"{'not settled':>13s}" if v is None and n == "settling_time"
                         else f"{'':>13s}" if v is None or (isinstance(v, float) and math.isnan(v))
                         else f"{v:13.5g}")
        lines.append(f"{target:{width}s} " + " ".join(cells))
    return "\n".join(lines)
