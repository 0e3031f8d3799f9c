"""docs/paper-notes.md's generated tables match the committed report (docs/report/report.json)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

from l1fmu.analysis.notes import blocks, render

ROOT = Path(__file__).resolve().parents[1]
DOC = json.loads((ROOT / "docs" / "report" / "report.json").read_text())


def test_paper_notes_tables_are_those_of_report_json():
    notes = blocks((ROOT / "docs" / "paper-notes.md").read_text())
    tables = render(DOC)
    assert set(notes) == set(tables)
    for name, table in tables.items():
        assert notes[name] == table.strip(), name


def test_a_changed_report_changes_the_tables():
    doc = copy.deepcopy(DOC)
    before = render(doc)
    doc["tables"]["l1_rows"]["rows"][0]["Σ IAE"] *= 1.5
    doc["tables"]["effort"]["rows"][0]["peak"][0] *= 2.0
    after = render(doc)
    assert after["l1-configurations"] != before["l1-configurations"]
    assert (after["l1-measured"] != before["l1-measured"]
            or after["blf-measured"] != before["blf-measured"])
