"""The paper's claims get the verdict their definition gives: each verdict flips when the table
value it rests on crosses the line the claim draws (the committed report's tables, edited)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from l1fmu.analysis.claims import claims

REPORT = json.loads((Path(__file__).resolve().parents[1] / "docs" / "report" / "report.json")
                    .read_text(encoding="utf-8"))


def _verdict(tables: dict, opening: str) -> str:
    found = [c["verdict"] for c in claims(tables) if c["claim"].startswith(opening)]
    assert len(found) == 1, opening
    return found[0]


def _row(tables: dict, table: str, key: str, value: str) -> dict:
    return next(r for r in tables[table]["rows"] if r[key] == value)


@pytest.fixture
def tables():
    return copy.deepcopy(REPORT["tables"])


def test_the_committed_report_says_what_its_tables_give():
    assert [(c["claim"], c["verdict"]) for c in claims(REPORT["tables"])] == \
        [(c["claim"], c["verdict"]) for c in REPORT["claims"]]


@pytest.mark.parametrize("blf, l1, verdict", [(6.0, 6.5, "holds"), (6.0, 6.9, "holds"),
                                              (6.0, 7.2, "does not hold"),
                                              (None, 6.0, "does not hold")])
def test_similar_settling_means_within_15_percent(tables, blf, l1, verdict):
    row = _row(tables, "table1", "key", "settling_time")
    row["BLF (ours)"], row["L1 (ours)"] = blf, l1
    assert _verdict(tables, "Case I: both controllers settle in similar times") == verdict


@pytest.mark.parametrize("overshoot, verdict", [(0.0, "holds"), (0.4, "holds"),
                                                (0.6, "does not hold"), (4.6, "does not hold")])
def test_no_overshoot_means_under_half_a_percent(tables, overshoot, verdict):
    _row(tables, "table1", "key", "overshoot")["BLF (ours)"] = overshoot
    assert _verdict(tables, "Case I: the BLF controller shows no overshoot") == verdict


@pytest.mark.parametrize("signs, verdict", [((-1, -1, -1), "holds in direction, not in size"),
                                            ((-1, 1, 1), "partly"),
                                            ((1, 1, 1), "does not hold")])
def test_table1_direction_counts_the_metrics_where_blf_is_lower(tables, signs, verdict):
    for key, sign in zip(("ietr", "iae", "rmse"), signs):
        _row(tables, "table1", "key", key)["BLF vs L1 % (ours)"] = 10.0 * sign
    assert _verdict(tables, "Case I (Table 1): BLF has lower TR, IAE and RMSE") == verdict


@pytest.mark.parametrize("edit, verdict", [({}, "holds"), ({"violations": 3}, "does not hold"),
                                           ({"max e_x": 1.01}, "does not hold"),
                                           ({"max e_v": 1.0}, "does not hold")])
def test_constraints_hold_only_without_a_violation_and_below_the_barriers(tables, edit, verdict):
    tables["constraints"]["rows"][0].update(edit)
    assert _verdict(tables, "The position and velocity error constraints are never") == verdict
