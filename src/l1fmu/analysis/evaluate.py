"""Metrics of a scenario run: evaluate the scenario's ``[[metrics]]`` on its recorded result."""

from __future__ import annotations

import math

from ..cosim.master import Result
from ..cosim.scenario import MetricSpec
from .metrics import compute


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
