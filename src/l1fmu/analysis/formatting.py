"""How the report writes numbers and tables (shared by the report, its claims, its figures and
the generated tables of docs/paper-notes.md)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: A table cell that a row does not have.
MISSING = object()


def sci(g: float) -> str:
    """5000 → "5e3", 16000 → "1.6e4"."""
    e = int(math.floor(math.log10(abs(g)))) if g else 0
    return f"{g / 10 ** e:g}e{e}"


def num(v: Any, digits: int = 4, column: str = "") -> str:
    """A number as the report prints it (``digits`` significant digits; "not settled" for a
    missing settling time, "–" for a missing value)."""
    if v is MISSING:
        return "–"
    if v is None:
        return "not settled" if "settling" in column else "–"
    if column.startswith("Γ"):
        return sci(float(v))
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


def markdown(table: dict) -> str:
    """A Markdown table of ``table["columns"]`` over ``table["rows"]`` (dicts)."""
    cols = table["columns"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for row in table["rows"]:
        lines.append("| " + " | ".join(num(row.get(c, MISSING), column=c) for c in cols) + " |")
    return "\n".join(lines)
