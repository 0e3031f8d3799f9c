"""The one time tolerance (``l1fmu.timegrid.TIME_TOLERANCE``): decimal times that binary floating
point rounds are counted as the whole steps they are, a real difference (10 ns at 1 s, a
millionth of a step) is not absorbed, and the FMU's native layer uses the same value."""

from __future__ import annotations

import re
from fractions import Fraction
from pathlib import Path

import pytest

from l1fmu.components.kernel import substeps
from l1fmu.cosim.master import event_step
from l1fmu.cosim.scenario import parse_scenario
from l1fmu.errors import ScenarioError
from l1fmu.timegrid import TIME_TOLERANCE

LAYER_C = Path(__file__).resolve().parents[1] / "src" / "l1fmu" / "fmi" / "native" / "layer.c"


def test_rounded_decimal_times_count_as_the_whole_steps_they_are():
    h = 0.1 + 0.2                    # 0.30000000000000004: 3.0000000000000004 steps of 0.1
    assert Fraction(h) / Fraction(0.1) > 3
    assert substeps(h, 0.1) == 3
    assert event_step(h, 0.0, 0.1) == 3
    assert event_step(sum([0.001] * 1000), 0.0, 0.001) == 1000      # 1.0000000000000007


def test_a_real_difference_is_not_absorbed():
    assert substeps(0.003 + 1e-9, 0.001) == 4          # a millionth of a sub-step more
    assert event_step(0.001 + 1e-9, 0.0, 0.001) == 2
    data = {"experiment": {"start": 0.0, "stop": 1.0 + 1e-8, "step": 0.001},
            "components": {"ref": {"type": "reference_1"}}}
    with pytest.raises(ScenarioError, match="not a whole number of steps"):
        parse_scenario(data)
    data["experiment"]["stop"] = sum([0.001] * 1000)
    assert parse_scenario(data).n_steps == 1000


def test_the_native_layer_uses_the_same_tolerance():
    match = re.search(r"^#define TIME_EPS (\S+)$", LAYER_C.read_text(), re.M)
    assert match is not None
    assert float(match.group(1)) == TIME_TOLERANCE
