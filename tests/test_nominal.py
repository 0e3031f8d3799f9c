"""Nominal models by name: ``nominal = "<parameter set>"`` sets M_nom and D_nom by the rule
M_nom = diag(M_RB) + 0.7 diag(M_A), D_nom = 0.7 D_L (docs/paper-notes.md), in both controllers;
explicit values override it."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from l1fmu.components.vehicles import nominal_model
from l1fmu.cosim.scenario import parse_scenario
from l1fmu.errors import ScenarioError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]

# RexROV from its published data (uuv_simulator rexrov_description): mass, principal inertias,
# the diagonal of the added mass (the FLU -> FRD conversion keeps it), linear damping
REXROV_M_NOM = [1862.87 + 0.7 * 779.79, 1862.87 + 0.7 * 1222.0, 1862.87 + 0.7 * 3659.9,
                525.39 + 0.7 * 534.9, 794.20 + 0.7 * 842.69, 691.23 + 0.7 * 224.32]
REXROV_D_NOM = [0.7 * 74.82, 0.7 * 69.48, 0.7 * 728.4, 0.7 * 268.8, 0.7 * 309.77, 0.7 * 105.0]


def _ctrl(ctype: str, **params) -> dict:
    data = tomllib.loads((ROOT / "scenarios" / "rov_position_blf.toml").read_text())
    data["components"]["ctrl"]["type"] = ctype
    data["components"]["ctrl"]["parameters"].update(params)
    return parse_scenario(data).components["ctrl"].parameters


@pytest.mark.parametrize("ctype", ["blf_6dof", "l1_6dof"])
def test_nominal_rexrov_gives_exactly_the_vectors_of_the_rule(ctype):
    params = _ctrl(ctype, nominal="rexrov")
    np.testing.assert_array_equal(params["M_nom"], REXROV_M_NOM)
    np.testing.assert_array_equal(params["D_nom"], REXROV_D_NOM)
    assert "nominal" not in params


def test_the_shared_rule_gives_the_old_minerva_constants():
    """The Minerva nominal model was written out in l1.py, l1_blf.py and the scenarios."""
    old_m = (460.0 + 0.7 * 293.0, 460.0 + 0.7 * 302.0, 460.0 + 0.7 * 326.0,
             105.26 + 0.7 * 52.0, 104.02 + 0.7 * 52.0, 50.31 + 0.7 * 57.0)
    old_d = (0.7 * 29.0, 0.7 * 41.0, 0.7 * 254.0, 0.7 * 34.0, 0.7 * 59.0, 0.7 * 45.0)
    m, d = nominal_model("minerva")
    np.testing.assert_array_equal(m, old_m)
    np.testing.assert_array_equal(d, old_d)
    scenario_literals = ([665.1, 671.4, 688.2, 141.66, 140.42, 90.21],
                         [20.3, 28.7, 177.8, 23.8, 41.3, 31.5])        # the old scenarios' values
    np.testing.assert_allclose(m, scenario_literals[0], rtol=1e-15)
    np.testing.assert_allclose(d, scenario_literals[1], rtol=1e-15)


def test_minerva_405_changes_only_the_translational_mass():
    m405, d405 = nominal_model("minerva_405")
    m, d = nominal_model("minerva")
    np.testing.assert_array_equal(m405[:3], m[:3] - 55.0)
    np.testing.assert_array_equal(m405[3:], m[3:])
    np.testing.assert_array_equal(d405, d)


def test_explicit_values_override_the_named_model():
    params = _ctrl("blf_6dof", nominal="bluerov2_heavy", **{"M_nom[3]": 99.0})
    m, d = nominal_model("bluerov2_heavy")
    assert params["M_nom"] == m.tolist() and params["M_nom[3]"] == 99.0
    assert list(params).index("M_nom") < list(params).index("M_nom[3]")   # the element wins
    params = _ctrl("l1_6dof", nominal="bluerov2_heavy", D_nom=[1.0] * 6)
    assert params["D_nom"] == [1.0] * 6 and params["M_nom"] == m.tolist()


def test_a_bad_nominal_is_a_scenario_error_at_its_key():
    with pytest.raises(ScenarioError) as info:
        _ctrl("blf_6dof", nominal="nautilus")
    assert "components.ctrl.parameters.nominal" in str(info.value)
    assert "'nominal' = 'nautilus' is not one of minerva, minerva_405, rexrov, bluerov2_heavy" \
        in str(info.value)
    data = tomllib.loads((ROOT / "scenarios" / "single_link_blf.toml").read_text())
    data["components"]["ctrl"]["parameters"]["nominal"] = "minerva"
    with pytest.raises(ScenarioError, match="only 6-DOF controllers take it, not blf_1dof"):
        parse_scenario(data)
