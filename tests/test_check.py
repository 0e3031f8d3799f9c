"""``l1fmu check`` gives each FMU the verdict its own FMI version gives it: problems for what the
standard requires (exit 1), warnings for what it recommends (exit 0), notes for the rest.

The FMUs are small C fixtures of ours built by tests/check_fmus.py: the FMI 2.0 rotary stage
(tests/fixtures/c_plant) and the FMI 3.0 gain (tests/fixtures/gain3), each also repackaged
with one deviation.
"""

from __future__ import annotations

import pytest
from fmpy.validation import validate_fmu

from check_fmus import gain3_files, gain3_library, stage_files, variant, without_descriptions
from l1fmu.cli import main
from l1fmu.fmi.check import check_fmu

LIB = "binaries/linux64/rotary_stage.so"
STAGE_VARIABLES = "torque, angle, rate, J, b, k, angle0, fail_at ..."


@pytest.fixture(scope="module")
def stage(tmp_path_factory) -> dict[str, bytes]:
    return stage_files(tmp_path_factory.mktemp("stage"))


@pytest.fixture(scope="module")
def gain3() -> dict[str, bytes]:
    return gain3_files()


def _verdict(path):
    found = check_fmu(path)
    return found.problems, found.warnings, found.notes


# ---- FMI 2.0 -----------------------------------------------------------------------------------
def test_a_conformant_fmi2_fmu_has_nothing_to_report(stage, tmp_path):
    found = check_fmu(variant(stage, tmp_path / "stage.fmu"))
    assert (found.fmi_version, found.problems, found.warnings, found.notes) == ("2.0", [], [], [])
    assert found.summary() == "ok (FMI 2.0)"


def test_variables_without_description_are_a_warning_not_a_problem(stage, tmp_path):
    """FMI 2.0 makes ``description`` optional (the Reference FMUs Dahlquist, Feedthrough and
    VanDerPol have none on some variables)."""
    path = variant(stage, tmp_path / "bare.fmu", without_descriptions)
    assert _verdict(path) == ([], [f"9 variable(s) without a description: {STAGE_VARIABLES}"], [])


def test_a_missing_default_experiment_is_a_warning(stage, tmp_path):
    path = variant(stage, tmp_path / "nodefault.fmu",
                   lambda text: text.replace(
                       '<DefaultExperiment startTime="0.0" stopTime="10.0" stepSize="0.001"/>', ""))
    assert _verdict(path) == ([], ["no DefaultExperiment"], [])


def test_missing_external_dependencies_of_a_tool_coupled_fmu_are_a_warning(stage, tmp_path):
    """FMI 2.0.3 says externalDependencies "should" describe what an FMU needing an execution
    tool depends on: a recommendation."""
    def needs_tool(text):
        return text.replace('needsExecutionTool="false"', 'needsExecutionTool="true"')

    path = variant(stage, tmp_path / "tool.fmu", needs_tool)
    assert _verdict(path) == ([], ["needsExecutionTool is true but documentation/"
                                   "externalDependencies.txt (or .html) is missing: nothing says "
                                   "what the FMU needs to run"], [])
    documented = variant(stage, tmp_path / "documented.fmu", needs_tool,
                         members={"documentation/externalDependencies.txt": b"a tool\n"})
    assert _verdict(documented) == ([], [], [])


def test_a_binary_that_is_no_shared_library_is_a_problem(stage, tmp_path):
    path = variant(stage, tmp_path / "broken.fmu",
                   members={LIB: b"\x7fELF but truncated"})
    problems, warnings, notes = _verdict(path)
    assert len(problems) == 1 and (warnings, notes) == ([], [])
    assert problems[0].startswith("binaries/linux64/rotary_stage.so: cannot be loaded: ")
    assert "rotary_stage.so" in problems[0].split("cannot be loaded: ")[1]


def test_a_binary_without_the_fmi2_functions_is_a_problem(stage, tmp_path):
    """A valid library (the FMI 3.0 gain's) in the place of the FMI 2.0 binary."""
    library = gain3_library()
    path = variant(stage, tmp_path / "wrong.fmu", members={LIB: library})
    assert _verdict(path) == ([
        "binaries/linux64/rotary_stage.so: does not export fmi2GetTypesPlatform, fmi2GetVersion, "
        "fmi2SetDebugLogging, fmi2Instantiate, fmi2FreeInstance, fmi2SetupExperiment and 28 "
        "more"], [], [])


def test_binaries_only_for_another_platform_are_noted_and_none_at_all_is_a_problem(stage, tmp_path):
    elsewhere = variant(stage, tmp_path / "win.fmu",
                        members={LIB: None, "binaries/win64/rotary_stage.dll": b"MZ"})
    assert _verdict(elsewhere) == ([], [], [
        "binaries for win64 are not loaded on this machine",
        "no binary for this platform (binaries/linux64/rotary_stage.so): it cannot run here"])
    nothing = variant(stage, tmp_path / "empty.fmu", members={LIB: None})
    assert _verdict(nothing) == (["no binaries and no sources: nothing can run this FMU"], [], [])


# ---- FMI 3.0 -----------------------------------------------------------------------------------
def test_a_conformant_fmi3_fmu_with_an_alias_has_nothing_to_report(gain3, tmp_path):
    """``y_ft`` is an FMI 3 ``<Alias>`` of the output ``y``, not a variable of its own (fmpy
    0.3.32's model-structure validation wants it among the initial unknowns)."""
    path = variant(gain3, tmp_path / "gain.fmu")
    found = check_fmu(path)
    assert (found.fmi_version, found.problems, found.warnings, found.notes) == ("3.0", [], [], [])
    assert any("y_ft" in p for p in validate_fmu(str(path)))


def test_fmi3_model_structure_is_checked_by_fmi3_rules(gain3, tmp_path):
    path = variant(gain3, tmp_path / "nooutput.fmu",
                   lambda text: text.replace('<Output valueReference="3" dependencies="1"/>', ""))
    assert _verdict(path)[0] == ["output y is missing from the ModelStructure outputs"]


def test_dependencies_kinds_must_match_the_dependencies(stage, tmp_path):
    path = variant(stage, tmp_path / "kinds.fmu", lambda text: text.replace(
        '<Unknown index="2" dependencies="7"/>',
        '<Unknown index="2" dependencies="7" dependenciesKind="dependent dependent"/>'))
    problems = _verdict(path)[0]
    assert len(problems) == 1 and problems[0].startswith("the initial unknown angle (line ")
    assert problems[0].endswith("dependenciesKind does not match dependencies")


def test_an_fmi2_element_in_an_fmi3_fmu_is_a_schema_problem(gain3, tmp_path):
    path = variant(gain3, tmp_path / "mixed.fmu", lambda text: text.replace(
        "</ModelVariables>", '<ScalarVariable name="x" valueReference="9"><Real/>'
        "</ScalarVariable></ModelVariables>"))
    problems = _verdict(path)[0]
    assert len(problems) == 1 and "ScalarVariable" in problems[0]


def test_an_fmu_without_co_simulation_is_reported_as_information(gain3, tmp_path):
    """Model exchange only (like the Reference 3.0 Clocks): no conformance problem, but no
    component for a scenario. The binary exports the model-exchange functions."""
    path = variant(gain3, tmp_path / "me.fmu", lambda text: text.replace(
        "<CoSimulation", "<ModelExchange"))
    assert _verdict(path) == ([], [], [
        "no co-simulation interface (it has: model exchange): it cannot be a component of an "
        "l1fmu scenario"])


# ---- the command -------------------------------------------------------------------------------
def test_the_command_exits_1_only_for_problems_and_prints_every_finding(stage, gain3, tmp_path,
                                                                        capsys):
    bare = variant(stage, tmp_path / "bare.fmu", without_descriptions)
    me = variant(gain3, tmp_path / "me.fmu", lambda t: t.replace("<CoSimulation", "<ModelExchange"))
    assert main(["check", str(bare), str(me)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out == [f"{bare}: ok, 1 warning(s) (FMI 2.0)",
                   f"  warning: 9 variable(s) without a description: {STAGE_VARIABLES}",
                   f"{me}: ok (FMI 3.0)",
                   "  note: no co-simulation interface (it has: model exchange): it cannot be a "
                   "component of an l1fmu scenario"]
    broken = variant(stage, tmp_path / "broken.fmu", members={LIB: b"junk"})
    assert main(["check", str(bare), str(broken)]) == 1
    out = capsys.readouterr().out
    assert f"{broken}: 1 problem(s) (FMI 2.0)\n  problem: binaries/linux64/rotary_stage.so: " \
           "cannot be loaded: " in out


# ---- archives that are no FMU, and a broken model structure ------------------------------------
def test_what_is_no_fmu_at_all_is_one_problem_and_nothing_else(stage, tmp_path):
    text = tmp_path / "notes.fmu"
    text.write_text("not a zip archive")
    no_xml = variant(stage, tmp_path / "noxml.fmu", members={"modelDescription.xml": None})
    broken = variant(stage, tmp_path / "broken.fmu", lambda t: t.replace("</ModelStructure>", ""))
    old = variant(stage, tmp_path / "fmi1.fmu", lambda t: t.replace('fmiVersion="2.0"',
                                                                      'fmiVersion="1.0"'))
    assert _verdict(tmp_path / "missing.fmu") == ([f"no such file: {tmp_path / 'missing.fmu'}"],
                                                  [], [])
    assert _verdict(text) == ([f"{text} is not an FMU: an FMU is a zip archive"], [], [])
    assert _verdict(no_xml) == (["no modelDescription.xml at the root of the archive"], [], [])
    problems = _verdict(broken)[0]
    assert len(problems) == 1
    assert problems[0].startswith("modelDescription.xml is not well-formed XML: ")
    assert _verdict(old) == (["fmiVersion '1.0': l1fmu check knows FMI 2.0 and 3.0"], [], [])


def test_serializing_a_state_that_cannot_be_got_is_a_problem(stage, tmp_path):
    """FMI 2.0: canSerializeFMUstate requires canGetAndSetFMUstate."""
    path = variant(stage, tmp_path / "serialize.fmu", lambda t: t.replace(
        'canGetAndSetFMUstate="true"', 'canGetAndSetFMUstate="false"'))
    assert ("co-simulation: canSerializeFMUstate is true but canGetAndSetFMUstate is false"
            in _verdict(path)[0])


def test_model_structure_lists_must_be_the_outputs_and_initial_unknowns(stage, tmp_path):
    """The rotary stage's outputs are angle (2) and rate (3); torque (1) is its input and J (4)
    a fixed parameter, neither an output nor an initial unknown."""
    def edit(text):
        head, _, tail = text.partition("<InitialUnknowns>")
        head = head.replace('<Unknown index="3" dependencies=""/>',
                            '<Unknown index="1" dependencies=""/>')
        tail = tail.replace('<Unknown index="3" dependencies=""/>',
                            '<Unknown index="4" dependencies=""/>')
        return head + "<InitialUnknowns>" + tail

    problems = _verdict(variant(stage, tmp_path / "structure.fmu", edit))[0]
    for expected in ("output rate is missing from the ModelStructure outputs",
                     "ModelStructure lists torque as an output, but it is not one",
                     "rate is missing from the ModelStructure initial unknowns",
                     "ModelStructure lists J as an initial unknown, which the standard does not "
                     "allow"):
        assert expected in problems, problems


def test_shipped_sources_are_noted(stage, tmp_path):
    path = variant(stage, tmp_path / "sources.fmu", members={"sources/plant.c": b"int x;\n"})
    assert _verdict(path) == ([], [], ["ships sources (l1fmu does not compile them)"])
