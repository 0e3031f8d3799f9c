"""Structured scalar names as FMI 2.0 writes them (``tau[1]``, ``step_values[2,3]``): the one
parser for the scenario, the FMU backend and the sweep (``Variable.element_names`` writes them)."""

from __future__ import annotations

import re

_ELEMENT = re.compile(r"^(.*)\[(\d+)(?:,(\d+))?\]$")


def split_element(name: str) -> tuple[str, tuple[int, ...]] | None:
    """The base name and the 1-based indices of an element name, or None for a plain name.

    ``"tau[1]"`` gives ``("tau", (1,))``, ``"A[2,3]"`` gives ``("A", (2, 3))``.
    """
    match = _ELEMENT.match(name)
    if match is None:
        return None
    rest = (int(match.group(3)),) if match.group(3) is not None else ()
    return match.group(1), (int(match.group(2)), *rest)
