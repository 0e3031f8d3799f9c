"""One vocabulary for both controllers: changing ``type`` swaps the controller of every shipped
ROV scenario, and the swapped scenario is valid (its parameters, records and metrics) and runs.

``rov_free_decay`` has no controller and is not swapped.
"""

from __future__ import annotations

import copy
import sys
from pathlib import Path

import numpy as np
import pytest

from l1fmu.cosim.scenario import parse_scenario
from l1fmu.errors import ScenarioError
from l1fmu.runner import simulate

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
SWAP = {"l1_6dof": "blf_6dof", "blf_6dof": "l1_6dof"}
CONTROLLED = sorted(p.stem for p in (ROOT / "scenarios").glob("rov_*.toml")
                    if tomllib.loads(p.read_text())["components"].get("ctrl", {}).get("type")
                    in SWAP)


def _load(name: str) -> dict:
    return tomllib.loads((ROOT / "scenarios" / f"{name}.toml").read_text())


def test_every_rov_scenario_with_a_controller_is_swapped():
    names = {p.stem for p in (ROOT / "scenarios").glob("rov_*.toml")}
    assert names - set(CONTROLLED) == {"rov_free_decay"}     # no controller to swap
    assert len(CONTROLLED) == 11


@pytest.mark.parametrize("name", CONTROLLED)
def test_swapped_controller_is_valid_runs_and_converges_within_2_percent_by_20_s(name):
    """The other controller, with the scenario's shared values and its own sub-table, holds
    the set-point (or velocity) within 2 % of the step at 19.9 s (10 s tasks: at 9.9 s)."""
    data = _load(name)
    data["components"]["ctrl"]["type"] = SWAP[data["components"]["ctrl"]["type"]]
    parse_scenario(copy.deepcopy(data))          # the whole swapped file is valid
    task = data["components"]["ctrl"]["parameters"]["task"]
    stop = min(20.0, data["experiment"]["stop"])
    data["experiment"]["stop"] = stop
    data["metrics"] = []
    data["record"] = {"variables": ["ref.r", "rov.eta", "rov.nu"]}
    res = simulate(parse_scenario(data))
    assert res.time[-1] == pytest.approx(stop)
    measured = "rov.eta" if task == "position" else "rov.nu"
    k = np.searchsorted(res.time, stop - 0.1)     # before the x/y sequence's step at 20 s
    r = np.array([res[f"ref.r[{i}]"][k] for i in range(1, 7)])
    y = np.array([res[f"{measured}[{i}]"][k] for i in range(1, 7)])
    # 2 % of each axis's step, and of the largest step on the axes without one
    band = 0.02 * np.where(r != 0.0, np.abs(r), np.abs(r).max())
    assert np.all(np.abs(y - r) <= band), (y - r, band)


@pytest.mark.parametrize("name, plant", [("single_link_l1", "plant"), ("single_link_blf", "link")])
def test_the_single_link_scenarios_swap_too(name, plant):
    """Case I: the other controller with the scenario's shared values and its own sub-table
    holds the unit step within 2 % from 10 s on."""
    data = _load(name)
    data["components"]["ctrl"]["type"] = {"l1_1dof": "blf_1dof",
                                          "blf_1dof": "l1_1dof"}[data["components"]["ctrl"]["type"]]
    parse_scenario(copy.deepcopy(data))
    data["metrics"] = []
    data["record"] = {"variables": [f"{plant}.eta"]}
    res = simulate(parse_scenario(data))
    assert np.all(np.abs(res[f"{plant}.eta[1]"][res.time >= 10.0] - 1.0) <= 0.02)


def test_a_parameter_of_the_other_controller_outside_its_sub_table_is_an_error_with_a_hint():
    data = _load("rov_position_blf")
    data["components"]["ctrl"]["parameters"]["filter_tau"] = [0.01] * 6
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    assert "'filter_tau' is a parameter of l1_6dof, not of blf_6dof: put it in " \
           "[...parameters.l1_6dof]" in str(info.value)


def test_a_sub_table_of_the_other_type_is_checked_but_not_applied():
    data = _load("rov_position_blf")
    data["components"]["ctrl"]["parameters"]["l1_6dof"]["filter_taus"] = [0.01] * 6
    data["components"]["ctrl"]["parameters"]["l1_6dof"]["k_v"] = [1.0] * 6   # BLF's name
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    text = str(info.value)
    assert "l1_6dof: unknown variable 'filter_taus' (did you mean 'filter_tau'" in text
    assert "l1_6dof: unknown variable 'k_v'" in text
    ok = _load("rov_position_blf")
    spec = parse_scenario(ok).components["ctrl"]
    assert "filter_tau" not in spec.parameters and spec.parameters["k_v"] == [850.0] * 6


def test_a_shared_entry_wins_over_the_sub_table():
    """Sweeps and the report set shared entries: they must override the sub-table's."""
    data = _load("rov_position_blf")
    data["components"]["ctrl"]["parameters"]["mu_bounds[1]"] = 0.5
    data["components"]["ctrl"]["parameters"]["k_v"] = 100.0
    params = parse_scenario(data).components["ctrl"].parameters
    assert list(params).index("mu_bounds[1]") > list(params).index("mu_bounds")
    assert params["k_v"] == 100.0
