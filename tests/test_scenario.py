"""Scenario files: every mistake gets its own message with its place; valid files round-trip."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from l1fmu.cosim.scenario import load_scenario, parse_scenario
from l1fmu.cosim.scenario_toml import to_toml
from l1fmu.errors import ScenarioError

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"

GOOD = """\
title = "ROV with a BLF controller"
connections = [
    "ref.r -> ctrl.r",
    "rov.eta -> ctrl.eta",
    "rov.nu -> ctrl.nu",
    "ctrl.tau -> rov.tau",
]

[experiment]
start = 0.0
stop = 1.0
step = 0.001

[components.ref]
type = "reference_6"
[components.ref.parameters]
offset = [1.0, 1.0, 0.0, 0.0, 0.0, 0.0]

[components.rov]
type = "rov"

[components.ctrl]
type = "blf_6dof"
"""


def problems_of(text: str) -> list[str]:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(tomllib.loads(text), source="t.toml", text=text)
    return [str(p) for p in info.value.problems]


def test_the_good_scenario_is_valid():
    scenario = parse_scenario(tomllib.loads(GOOD), source="t.toml", text=GOOD)
    assert len(scenario.connections) == 24
    assert scenario.n_steps == 1000


@pytest.mark.parametrize("edit, place, message, line_of", [
    (("ref.r -> ctrl.r", "rf.r -> ctrl.r"), "connections[1]", "unknown component 'rf'",
     "rf.r -> ctrl.r"),
    (("rov.eta -> ctrl.eta", "rov.etaa -> ctrl.eta"), "connections[2]",
     "component 'rov' has no variable 'etaa'", "rov.etaa"),
    (("rov.nu -> ctrl.nu", "rov.nu[1] -> ctrl.nu"), "connections[3]",
     "size mismatch: rov.nu[1] has 1 element(s), ctrl.nu has 6", "rov.nu[1]"),
    (("ctrl.tau -> rov.tau", "ctrl.tau -> rov.tau\",\n    \"ctrl.tau -> rov.tau"),
     "connections[5]", "input rov.tau[1] is already connected by connections[4]", None),
    (("    \"rov.nu -> ctrl.nu\",\n", ""), "components.ctrl",
     "required input(s) not connected: nu[1], nu[2], nu[3], nu[4], nu[5], nu[6]",
     "[components.ctrl]"),
    (("type = \"rov\"", "type = \"rov\"\nstep_multiple = 0"), "components.rov.step_multiple",
     "must be a positive integer, got 0", "step_multiple = 0"),
    (("type = \"rov\"", "type = \"rov\"\nstep_multiple = 3"), "components.rov.step_multiple",
     "3 does not divide the 1000 steps of the experiment", "step_multiple"),
    (("ctrl.tau -> rov.tau", "rov.tau -> ctrl.r"), "connections[4]",
     "rov.tau[1] is an input, not an output", "rov.tau -> ctrl.r"),
    (("rov.nu -> ctrl.nu", "rov.eta -> ctrl.nu"), "connections[3]",
     "unit mismatch: rov.eta[1] is in m, ctrl.nu[1] in m/s", "rov.eta -> ctrl.nu"),
    (("offset = [1.0", "ofset = [1.0"), "components.ref.parameters.ofset",
     "unknown variable 'ofset' (did you mean 'offset'", "ofset"),
    (("offset = [1.0, 1.0, 0.0, 0.0, 0.0, 0.0]", "offset = [1.0, 1.0]"),
     "components.ref.parameters.offset", "'offset' expects 6 value(s), got 2", "offset ="),
    (("type = \"blf_6dof\"", "type = \"blf_7dof\""), "components.ctrl.type",
     "unknown component type 'blf_7dof'", "blf_7dof"),
    (("step = 0.001", "step = 0.003"), "experiment.step",
     "is not a whole number of steps of 0.003 s", "step = 0.003"),
    (("title", "titel"), "titel", "unknown key", "titel"),
])
def test_each_mistake_has_its_own_message_and_place(edit, place, message, line_of):
    old, new = edit
    assert old in GOOD
    text = GOOD.replace(old, new, 1)
    lines = text.splitlines()
    if line_of is None:
        line = max(i for i, text_line in enumerate(lines, 1)
                   if "ctrl.tau -> rov.tau" in text_line)
    else:
        line = next(i for i, text_line in enumerate(lines, 1) if line_of in text_line)
    found = problems_of(text)
    assert len(found) == 1, found
    assert found[0].startswith(f"{place} (line {line}): ") and message in found[0], found


def test_every_problem_is_listed_at_once():
    text = (GOOD.replace("ref.r -> ctrl.r", "ref.r -> ctl.r")
                .replace("rov.eta -> ctrl.eta", "rov.etaa -> ctrl.eta")
                .replace("type = \"rov\"", "type = \"rov\"\nstep_multiple = 3"))
    text += '\n[[events]]\ntime = 5.0\nvariable = "rov.added_mass_scale"\naction = "boost"\n'
    found = problems_of(text)
    assert len(found) == 6, found
    assert any("unknown component 'ctl'" in p for p in found)
    assert any("no variable 'etaa'" in p for p in found)
    assert any("does not divide" in p for p in found)
    assert any(p.startswith("events[1].time") for p in found)
    assert any(p.startswith("events[1].action") for p in found)
    assert any(p.startswith("events[1].variable") for p in found)
    assert not any("required input(s) not connected" in p for p in found), \
        "the input the misspelt connection leads into is not reported a second time"


REFERS_TO_ROV = """
[algorithm]
order = ["ref", "rov", "ctrl"]

[[events]]
time = 0.5
variable = "rov.tau_d"
action = "bias"
value = 1.0

[record]
variables = ["rov.eta", "ctrl.tau"]

[[metrics]]
signal = "rov.eta[1]"
reference = "ref.r[1]"
metrics = ["iae"]
"""


def line_of(text: str, needle: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


@pytest.mark.parametrize("edit, place, message, at", [
    (("type = \"rov\"", "type = \"rvo\""), "components.rov.type",
     "unknown component type 'rvo'", "type = \"rvo\""),
    (("[components.rov]\ntype = \"rov\"", "[components]\nrov = 5"), "components.rov",
     "must be a table", "rov = 5"),
    (("type = \"rov\"", "fmu = \"no_such.fmu\""), "components.rov.fmu", "no FMU file at",
     "no_such.fmu"),
    (("type = \"rov\"", "type = \"rov\"\nfmu = \"rov.fmu\""), "components.rov",
     "give exactly one of 'type'", "[components.rov]"),
])
def test_a_bad_component_is_one_problem(edit, place, message, at):
    """Nothing that refers to the bad component is reported as well."""
    text = (GOOD + REFERS_TO_ROV).replace(*edit)
    found = problems_of(text)
    assert len(found) == 1, found
    assert found[0].startswith(f"{place} (line {line_of(text, at)}): ") and message in found[0]


def test_every_mistake_of_one_event_is_listed():
    text = GOOD + '''
[[events]]
time = 5.0
variable = "rov.tau_d"
action = "boost"
value = "a lot"
'''
    found = problems_of(text)
    assert sorted(found) == sorted([
        f"events[1].time (line {line_of(text, 'time = 5.0')}): "
        "must be a time within [0.0, 1.0] s, got 5.0",
        f"events[1].action (line {line_of(text, 'boost')}): "
        "'boost' is not one of override, bias, reset",
        f"events[1].value (line {line_of(text, 'a lot')}): needs 1 or 6 number(s), got 'a lot'",
    ])


def test_places_of_missing_keys_elements_and_tables():
    text = GOOD.replace("stop = 1.0\n", "") + REFERS_TO_ROV.replace('"rov", "ctrl"]',
                                                                  '"rvo", "ctrl"]')
    order = text.splitlines()[line_of(text, "order =") - 1]
    column = order.index('"rvo"') + 1
    assert sorted(problems_of(text)) == [
        f"algorithm.order[2] (line {line_of(text, 'order =')}, column {column}): "
        "must list every component exactly once (ref, rov, ctrl)",
        f"experiment.stop (line {line_of(text, '[experiment]')}): missing",
    ]
    no_table = GOOD.replace("[experiment]\nstart = 0.0\nstop = 1.0\nstep = 0.001\n", "")
    assert problems_of(no_table) == [
        "experiment: missing [experiment] table with start, stop and step"]


@pytest.mark.parametrize("event, message", [
    ({"time": 0.5, "variable": "rov.added_mass_scale", "action": "override", "value": 2.0},
     "must be an input or a tunable parameter"),
    ({"time": 0.5, "variable": "rov.tau_d", "action": "boost", "value": 1.0}, "is not one of"),
    ({"time": 0.5, "variable": "rov.tau_d", "action": "bias", "value": [1.0, 2.0]},
     "needs 1 or 6 number(s)"),
    ({"time": 2.0, "variable": "rov.tau_d", "action": "bias", "value": 1.0},
     "must be a time within [0.0, 1.0] s"),
])
def test_event_mistakes(event, message):
    data = tomllib.loads(GOOD)
    data["events"] = [event]
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    assert any(message in str(p) and str(p).startswith("events[1]") for p in info.value.problems)


def test_metric_mistakes_are_reported_before_running():
    data = tomllib.loads(GOOD)
    data["metrics"] = [{"signal": "rov.eta[1]", "metrics": ["iea"]},
                       {"signal": "rov.eta[1]", "metrics": ["overshoot"]},
                       {"signal": "rov.eta", "metrics": ["iae"]}]
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    text = [str(p) for p in info.value.problems]
    assert any(t.startswith("metrics[1].metrics") and "unknown metric 'iea'" in t for t in text)
    assert any(t.startswith("metrics[2].metrics") and "needs a reference" in t for t in text)
    assert any(t.startswith("metrics[3].signal") and "one Real scalar element" in t for t in text)


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.stem)
def test_every_shipped_scenario_round_trips(path):
    scenario = load_scenario(path)
    text = to_toml(scenario.to_dict())
    again = parse_scenario(tomllib.loads(text), source="again", base_dir=SCENARIOS)
    assert again.to_dict() == scenario.to_dict()


def test_the_cli_reports_bad_input_without_a_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD.replace("rov.eta -> ctrl.eta", "rov.etaa -> ctrl.eta"))
    proc = subprocess.run([sys.executable, "-m", "l1fmu.cli", "run", str(bad), "--engine", "direct",
                           "--out", str(tmp_path / "out")], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "connections[2] (line 4): component 'rov' has no variable 'etaa'" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "out" / "results.csv").exists()


@settings(max_examples=300, deadline=None)
@given(st.text())
def test_to_toml_writes_any_string_so_that_toml_reads_it_back(text):
    """Titles with newlines (a multi-line description), quotes, backslashes and control
    characters were written as invalid TOML."""
    assert tomllib.loads(to_toml({"title": text, "description": text}))["title"] == text
