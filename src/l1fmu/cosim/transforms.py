"""Connection transforms: the linear transformation a connection may carry, unit conversion
between declared units, and the endpoint syntax of a scenario connection.

A connection sets its input to ``factor * output + offset`` (SSP's ``LinearTransformation``).
Between two declared units of the same base unit the master converts, by the FMI 2.0
``UnitDefinitions`` (``BaseUnit`` exponents, ``factor`` and ``offset``: a value in the base unit
is ``factor * value + offset``); a scenario's ``gain`` and ``offset`` then apply to the
converted value, in the input's unit. Units of l1fmu components are SI symbols
(``l1fmu.fmi.model_description.base_units``); an FMU's units come from its own definitions,
and an SI symbol it does not define is read as SI.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

from ..fmi.model_description import base_units

BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
"""The base units of FMI 2.0 ``BaseUnit`` exponents, in its order."""

CONNECTION_KEYS = ("from", "to", "gain", "offset", "suppress_unit_conversion")
"""Keys of a connection written as an inline table."""


@dataclass(frozen=True)
class UnitDefinition:
    """A unit as FMI 2.0 defines it: base-unit exponents and ``base = factor * value + offset``.

    Attributes
    ----------
    name : str
        The unit's symbol (``kN``).
    exponents : tuple of int
        Exponent of each of ``BASE_UNITS``.
    factor, offset : float
        Conversion to the base unit.
    """

    name: str
    exponents: tuple[int, ...]
    factor: float = 1.0
    offset: float = 0.0

    @property
    def base(self) -> str:
        """The base unit as a symbol (``kg.m/s2``; ``1`` for none)."""
        up = [f"{b}{e if e != 1 else ''}" for b, e in zip(BASE_UNITS, self.exponents) if e > 0]
        down = [f"{b}{-e if e != -1 else ''}" for b, e in zip(BASE_UNITS, self.exponents)
                if e < 0]
        return (".".join(up) or "1") + ("/" + ".".join(down) if down else "")


def si_unit(symbol: str) -> UnitDefinition | None:
    """An SI symbol (``N.m``, ``rad/s``) as a unit definition, or None for another symbol."""
    try:
        exponents = base_units(symbol)
    except ValueError:
        return None
    return UnitDefinition(symbol, tuple(exponents.get(b, 0) for b in BASE_UNITS))


@functools.cache
def _fmu_units(path: str, mtime_ns: int) -> dict[str, UnitDefinition]:
    from fmpy import read_model_description

    units = {}
    for unit in read_model_description(path).unitDefinitions:
        base = unit.baseUnit
        if unit.name and base is not None:
            units[unit.name] = UnitDefinition(unit.name,
                                              tuple(int(getattr(base, b)) for b in BASE_UNITS),
                                              float(base.factor), float(base.offset))
    return units


def fmu_units(path: Path) -> dict[str, UnitDefinition]:
    """The units an FMU file defines (``UnitDefinitions`` entries with a ``BaseUnit``)."""
    return _fmu_units(str(path), Path(path).stat().st_mtime_ns)


def conversion(source: UnitDefinition, target: UnitDefinition) -> tuple[float, float]:
    """``(factor, offset)`` that turn a value in ``source`` into the same quantity in ``target``.

    Raises
    ------
    ValueError
        If the two have different base units.
    """
    if source.exponents != target.exponents:
        raise ValueError(f"different base units ({source.base} and {target.base})")
    return source.factor / target.factor, (source.offset - target.offset) / target.factor


def combine(gain: float, offset: float, converted: tuple[float, float] | None
            ) -> tuple[float, float]:
    """Factor and offset of ``gain * convert(u) + offset`` (``converted``: the conversion's
    factor and offset, None for none)."""
    if converted is None:
        return gain, offset
    return gain * converted[0], gain * converted[1] + offset


def split_names(text: str) -> tuple[str, list[str]] | None:
    """``comp.var`` as ``(comp, [var])`` and ``comp.[a, b, c]`` as ``(comp, [a, b, c])``; None
    when a list form is not closed or names an empty element."""
    comp, _, rest = text.strip().partition(".")
    rest = rest.strip()
    if not rest.startswith("["):
        return comp.strip(), [rest]
    if not rest.endswith("]"):
        return None
    names = [n.strip() for n in rest[1:-1].split(",")]
    if not all(names):
        return None
    return comp.strip(), names

