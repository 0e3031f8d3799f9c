"""Initialisation in dependency order, with a third-party plant that publishes its initial state
only when it leaves initialisation mode (tests/fixtures/init_order/late_init_plant.c).

The issue's reproduction, on one axis: the plant starts at ``angle0 = -0.3`` rad; a master that
reads the plant in initialisation mode gives the BLF controller η = 0, so its reference starts at
``0 + e_x0`` instead of ``angle0 + e_x0``, the tracking error jumps to ``e_x0 - angle0 = 0.7``
rad, past the barrier ``delta_ex = 0.5``, and the stage never reaches the set-point.

The SSP export of the same task, run by libcosim (which makes every FMU leave initialisation
mode at once), still starts the controller that way; ``write_ssp`` names the outputs concerned.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from c_fixtures import build_feedthrough, build_late_init_plant
from c_plant import DELTA_EV, DELTA_EX, E_X0, STEP, build_c_plant, stage_scenario
from l1fmu.cosim.assembly import build_master
from l1fmu.cosim.scenario import parse_scenario
from l1fmu.cosim.slave import component_dependencies, description_dependencies
from l1fmu.cosim.ssp import write_ssp
from l1fmu.components import get
from l1fmu.runner import simulate

ANGLE0 = -0.3     # rad: away from the origin and from the set-point STEP = 0.5 rad
STOP = 8.0        # s: the closed loop settles within 0.01 rad of STEP by then


@pytest.fixture(scope="module")
def late_plant(tmp_path_factory):
    return build_late_init_plant(tmp_path_factory.mktemp("late_init"))


def late_scenario(plant, stop: float = STOP, ctrl_first: bool = False,
                  on_violation: str = "stop", **algorithm):
    """The rotary-stage task of tests/c_plant.py on the late-publishing plant (no ``order``:
    the master derives it), the controller listed first if asked."""
    data = stage_scenario(plant, stop)
    data["components"]["plant"]["parameters"] = {"J": 2.0, "b": 0.8, "angle0": ANGLE0}
    data["components"]["ctrl"]["parameters"]["on_violation"] = on_violation
    data["algorithm"] = algorithm or {"kind": "gauss-seidel"}
    if ctrl_first:
        comps = data["components"]
        data["components"] = {k: comps[k] for k in ("ctrl", "ref", "plant")}
    return parse_scenario(data)


def test_the_fixture_publishes_its_initial_state_only_after_initialisation(late_plant, tmp_path):
    """Through fmpy's own wrapper (not l1fmu's master): angle reads 0 in initialisation mode
    and angle0 once it is left."""
    md = read_model_description(str(late_plant))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(late_plant), str(tmp_path)),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plant")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu.instantiate()
    try:
        fmu.setReal([vr["angle0"]], [ANGLE0])
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        assert fmu.getReal([vr["angle"]]) == [0.0]
        fmu.exitInitializationMode()
        assert fmu.getReal([vr["angle"]]) == [ANGLE0]
        fmu.terminate()
    finally:
        fmu.freeInstance()
        fmu.freeLibrary()


@pytest.mark.parametrize("engine,ctrl_first", [("direct", False), ("direct", True),
                                               ("fmi", False)])
def test_the_controller_starts_from_the_plants_true_initial_state(late_plant, fmu_dir, engine,
                                                                  ctrl_first):
    """The controller's reference starts at angle0 + e_x0 (the BLF's definition), the barriers
    hold over the whole run and the stage settles on the set-point, whichever component the
    scenario lists first."""
    scenario = late_scenario(late_plant, ctrl_first=ctrl_first)
    res = simulate(scenario, engine, fmu_dir)
    assert res["plant.angle"][0] == ANGLE0
    assert res["ctrl.x_ref[1]"][0] == pytest.approx(ANGLE0 + E_X0, abs=1e-12)
    assert res["ctrl.e_x[1]"][0] == pytest.approx(E_X0, abs=1e-12)
    assert np.abs(res["ctrl.e_x[1]"]).max() < DELTA_EX
    assert np.abs(res["ctrl.e_v[1]"]).max() < DELTA_EV
    assert abs(res["plant.angle"][-1] - STEP) < 1e-2


def test_the_initialisation_order_follows_initial_unknowns(late_plant):
    """Plant before controller at initialisation (the controller's initial tau depends on eta;
    the plant's initial angle on angle0 only), although the controller is listed first."""
    scenario = late_scenario(late_plant, ctrl_first=True)
    master = build_master(scenario, "direct")
    try:
        names = [master.slaves[i].name for i in master.init_order]
        assert names.index("plant") < names.index("ctrl")
        assert names.index("ref") < names.index("ctrl")
    finally:
        master.close()


def test_dependencies_come_from_model_structure(tmp_path):
    """The feedthrough fixture declares y <- u and z <- nothing; without the attributes both
    depend on u, and say so as assumed."""
    md = read_model_description(str(build_feedthrough(tmp_path / "declared")))
    deps = description_dependencies(md)
    assert deps.step == {1: frozenset({0}), 2: frozenset()}
    assert deps.initial == {1: frozenset({0}), 2: frozenset({0})}
    assert not deps.assumed and not deps.assumed_initial
    md = read_model_description(str(build_feedthrough(tmp_path / "undeclared", False)))
    deps = description_dependencies(md)
    assert deps.step == {1: frozenset({0}), 2: frozenset({0})}
    assert deps.assumed == {1, 2}


def test_our_components_declare_what_their_fmus_declare(fmu_file):
    """The in-process dependencies of a controller and a plant equal those read from their
    exported FMUs' ModelStructure."""
    for ctype in ("blf_1dof", "single_link", "reference_1"):
        from_fmu = description_dependencies(read_model_description(str(fmu_file(ctype))))
        from_class = component_dependencies(get(ctype))
        assert from_class.step == from_fmu.step
        assert from_class.initial == from_fmu.initial


# ---- the SSP export, run by libcosim -------------------------------------------------------
def _first_errors(scenario, fmu_dir, tmp_path):
    """e_x[1] after the first step in libcosim's run of the package and in our Jacobi master's,
    and the warnings ``write_ssp`` gave."""
    from test_ssp import run_libcosim

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ssp = write_ssp(scenario, tmp_path / "task.ssp", fmu_dir)
    _, _, lib = run_libcosim(ssp, scenario, ["ctrl.e_x[1]"])
    ours = simulate(scenario, "fmi", fmu_dir)["ctrl.e_x[1]"]
    return lib[0, 0], ours[1], [str(w.message) for w in caught]


def test_the_ssp_export_names_outputs_that_libcosim_reads_too_early(late_plant, fmu_dir, tmp_path):
    """libcosim makes every FMU leave initialisation mode at once: its controller starts from
    the plant at the origin (e_x = e_x0 - angle0 after the first step, past the barrier), ours
    from angle0 (e_x = e_x0); write_ssp says so, naming both plant outputs and their values."""
    # libcosim's controller crosses its barrier at once: let it go on, to read that error
    scenario = late_scenario(late_plant, stop=0.01, on_violation="continue", kind="jacobi")
    lib, ours, said = _first_errors(scenario, fmu_dir, tmp_path)
    assert lib == pytest.approx(E_X0 - ANGLE0, abs=1e-3) and abs(lib) > DELTA_EX
    assert ours == pytest.approx(E_X0, abs=1e-3)
    late = [m for m in said if "leaves initialisation mode" in m]
    assert len(late) == 1
    assert "plant.angle (0 -> -0.3)" in late[0] and "plant.rate" not in late[0]   # rate0 = 0


def test_a_plant_that_publishes_in_initialisation_mode_starts_libcosim_right(fmu_dir, tmp_path):
    """The rotary stage of tests/c_plant.py shows angle0 in initialisation mode: no warning,
    and libcosim's controller starts where ours does."""
    plant = build_c_plant(tmp_path / "stage")
    data = stage_scenario(plant, 0.01, {"angle0": ANGLE0})
    data["algorithm"] = {"kind": "jacobi"}
    lib, ours, said = _first_errors(parse_scenario(data), fmu_dir, tmp_path)
    assert ours == pytest.approx(E_X0, abs=1e-3)
    assert lib == pytest.approx(ours, abs=1e-9)
    assert not [m for m in said if "leaves initialisation mode" in m]
