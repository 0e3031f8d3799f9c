"""The tables of docs/paper-notes.md, generated from a report's ``report.json``.

Each table sits between ``<!-- report:NAME -->`` and ``<!-- /report:NAME -->`` in the notes;
``render(doc)`` gives every table by name and ``update(notes, doc)`` rewrites the blocks, so
the notes cannot go stale against the report (``tests/test_notes.py`` checks that they match
the committed ``docs/report/report.json``)::

    python -m l1fmu.analysis.notes docs/report/report.json docs/paper-notes.md
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from .formatting import markdown, num

AXES6 = ("u", "v", "w", "p", "q", "r")
BLOCK = re.compile(r"(<!-- report:(?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- /report:(?P=name) -->)",
                   re.S)


def _rows(doc: dict, table: str, key: str) -> dict:
    return {r[key]: r for r in doc["tables"][table]["rows"]}


def _peaks(doc: dict, run: str) -> str:
    r = _rows(doc, "effort", "scenario")[run]
    return ", ".join(num(v, 4) for v in r["peak"])


def _l1(doc: dict) -> dict:
    t1 = _rows(doc, "table1", "key")
    rows = [{"run": "case I unit step (single_link_l1)",
             "overshoot %": t1["overshoot"]["L1 (ours)"],
             "settling s": t1["settling_time"]["L1 (ours)"], "IAE": t1["iae"]["L1 (ours)"],
             "peak τ": _peaks(doc, "single_link_l1")}]
    for name in ("rov_position_l1", "rov_position_l1_disturbed"):
        p = [r for r in doc["tables"]["position"]["rows"] if r["scenario"] == name]
        rows.append({"run": f"ROV position x / y ({name})",
                     "overshoot %": " / ".join(num(r["overshoot"], 3) for r in p),
                     "settling s": " / ".join(num(r["settling_time"], 3, "settling") for r in p),
                     "IAE": " / ".join(num(r["iae"], 4) for r in p), "peak τ": _peaks(doc, name)})
    for name, table in (("rov_velocity_l1", "table3"), ("rov_velocity_l1_disturbed",
                                                        "table3_disturbed")):
        t = _rows(doc, table, "axis")
        rows.append({"run": f"ROV velocity ({name})",
                     "overshoot %": max(t[f"e_v {a}"]["L1 overshoot %"] or 0 for a in AXES6),
                     "settling s": max(t[f"e_v {a}"]["L1 settling s"] or 0 for a in AXES6),
                     "IAE": t["total (Σ, as the paper)"]["L1 IAE"], "peak τ": _peaks(doc, name)})
    return {"columns": ["run", "overshoot %", "settling s", "IAE", "peak τ"], "rows": rows}


def _l1_configurations(doc: dict) -> dict:
    t = doc["tables"]["l1_rows"]
    return {"columns": t["columns"], "rows": t["rows"]}


def _blf(doc: dict) -> dict:
    t1 = _rows(doc, "table1", "key")
    cons = _rows(doc, "constraints", "scenario")
    rows = [{"run": "case I unit step (single_link_blf)",
             "overshoot %": t1["overshoot"]["BLF (ours)"],
             "settling s": t1["settling_time"]["BLF (ours)"], "IAE": t1["iae"]["BLF (ours)"],
             "barrier e_x / e_v": f"{num(cons['single_link_blf']['max e_x'], 3)} / "
                                  f"{num(cons['single_link_blf']['max e_v'], 3)}",
             "peak τ": _peaks(doc, "single_link_blf")}]
    for name in ("rov_position_blf", "rov_position_blf_disturbed", "rov_position_blf@table2_ex0"):
        p = [r for r in doc["tables"]["position"]["rows"] if r["scenario"] == name]
        rows.append({"run": f"ROV position x / y ({name})",
                     "overshoot %": " / ".join(num(r["overshoot"], 3) for r in p),
                     "settling s": " / ".join(num(r["settling_time"], 3, "settling") for r in p),
                     "IAE": " / ".join(num(r["iae"], 4) for r in p),
                     "barrier e_x / e_v": f"{num(cons[name]['max e_x'], 3)} / "
                                          f"{num(cons[name]['max e_v'], 3)}",
                     "peak τ": _peaks(doc, name)})
    for name, table in (("rov_velocity_blf", "table3"),
                        ("rov_velocity_blf_disturbed", "table3_disturbed"),
                        ("rov_velocity_blf@table2_ex0", "table3_asymmetric")):
        t = _rows(doc, table, "axis")
        rows.append({"run": f"ROV velocity ({name})",
                     "overshoot %": max(t[f"e_v {a}"]["BLF overshoot %"] or 0 for a in AXES6),
                     "settling s": max(t[f"e_v {a}"]["BLF settling s"] or 0 for a in AXES6),
                     "IAE": t["total (Σ, as the paper)"]["BLF IAE"],
                     "barrier e_x / e_v": f"{num(cons[name]['max e_x'], 3)} / "
                                          f"{num(cons[name]['max e_v'], 3)}",
                     "peak τ": _peaks(doc, name)})
    xy = _rows(doc, "xy_sequence", "axis")
    rows.append({"run": "ROV x/y sequence (rov_xy_sequence_blf), x / y",
                 "IAE": f"{num(xy['x']['iae'], 4)} / {num(xy['y']['iae'], 4)}",
                 "barrier e_x / e_v": f"{num(cons['rov_xy_sequence_blf']['max e_x'], 3)} / "
                                      f"{num(cons['rov_xy_sequence_blf']['max e_v'], 3)}",
                 "peak τ": _peaks(doc, "rov_xy_sequence_blf")})
    return {"columns": ["run", "overshoot %", "settling s", "IAE", "barrier e_x / e_v", "peak τ"],
            "rows": rows}


def _lag(doc: dict) -> dict:
    t = doc["tables"]["lag"]
    return {"columns": t["columns"], "rows": t["rows"]}


def render(doc: dict) -> dict[str, str]:
    """Every generated table of the notes, by block name, as Markdown."""
    return {name: markdown(fn(doc)) for name, fn in (
        ("l1-measured", _l1), ("l1-configurations", _l1_configurations),
        ("blf-measured", _blf), ("blf-lag", _lag))}


def blocks(text: str) -> dict[str, str]:
    """The generated blocks of a notes text, by name (their Markdown, without the markers)."""
    return {m["name"]: m["body"].strip() for m in BLOCK.finditer(text)}


def update(notes: Path, doc: dict) -> None:
    """Rewrite the generated blocks of ``notes`` from ``doc``."""
    tables = render(doc)
    text = Path(notes).read_text()
    Path(notes).write_text(BLOCK.sub(lambda m: m[1] + tables[m["name"]] + "\n" + m[4], text))


if __name__ == "__main__":
    update(Path(sys.argv[2]), json.loads(Path(sys.argv[1]).read_text()))
