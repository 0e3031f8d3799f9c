"""The one units module (``l1fmu.components.units``): its tuples are dimensionally consistent
(velocity = position / s, acceleration = velocity / s, force = inertia · acceleration = damping ·
velocity), and the 6-DOF blocks declare their vectors with them and with no other mixed unit
tuple."""

from __future__ import annotations

import re
from collections import Counter

import pytest

from l1fmu import components
from l1fmu.components import units

_BASE = {"kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "rad": {},
         "N": {"kg": 1, "m": 1, "s": -2}}
"""SI dimensions of the unit symbols the blocks use; the radian is dimensionless."""


def _dimension(unit: str) -> Counter:
    """Exponents of kg, m, s of an FMI unit name such as ``N.s/m`` or ``kg.m2``."""
    dims: Counter = Counter()
    numerator, _, denominator = unit.partition("/")
    for part, sign in ((numerator, 1), (denominator, -1)):
        for factor in filter(None, part.split(".")):
            symbol, power = re.fullmatch(r"([A-Za-z]+)(\d*)", factor).groups()
            for base, exp in _BASE[symbol].items():
                dims[base] += sign * exp * int(power or 1)
    return Counter({k: v for k, v in dims.items() if v})


def _times(*dims: Counter) -> Counter:
    total: Counter = Counter()
    for d in dims:
        total.update(d)
    return Counter({k: v for k, v in total.items() if v})


PER_SECOND = Counter({"s": -1})


@pytest.mark.parametrize("axis", range(6))
def test_the_tuples_are_dimensionally_consistent(axis):
    pose, rate, acceleration, force = (_dimension(u[axis]) for u in (
        units.POSE, units.RATE, units.ACCELERATION, units.FORCE))
    inertia, damping = _dimension(units.INERTIA[axis]), _dimension(units.DAMPING[axis])
    assert rate == _times(pose, PER_SECOND)
    assert acceleration == _times(rate, PER_SECOND)
    assert force == _times(inertia, acceleration)
    assert force == _times(damping, rate)
    assert force == ({"kg": 1, "m": 1, "s": -2} if axis < 3 else {"kg": 1, "m": 2, "s": -2})


@pytest.mark.parametrize("name", ["rov", "l1_6dof", "blf_6dof", "disturbance_6"])
def test_six_dof_blocks_declare_their_mixed_unit_vectors_from_the_units_module(name):
    shared = {units.POSE, units.RATE, units.ACCELERATION, units.FORCE, units.INERTIA,
              units.DAMPING}
    mixed = {v.name: v.unit for v in components.get(name).variables()
             if isinstance(v.unit, tuple) and len(set(v.unit)) > 1}
    assert mixed, name
    assert {k: u for k, u in mixed.items() if u not in shared} == {}
