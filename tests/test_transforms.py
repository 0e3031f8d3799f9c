"""Connection transforms: gain and offset, unit conversion between declared units, and vector
<-> scalars connections in one line, each against the same system wired another way (a C
feedthrough block as adapter, the same plant in SI units, the wiring written element by
element), in both engines and through SSP in libcosim; every mistake in the syntax is a
scenario error at its place.

Plants: the C rotary stage (tests/c_plant.py; J φ̈ = torque − b φ̇ − k sin φ, here with k = 0
where units change), a variant of it that declares its angle in degrees and its torque in kN.m,
and axes6 (tests/c_fixtures.py: six damped masses with scalar names N, E, D, roll, pitch, yaw).
"""

from __future__ import annotations

import math
import warnings
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest

from c_fixtures import AXES6_INPUTS, AXES6_POSE, AXES6_RATE, build_axes6, build_feedthrough
from c_plant import SOURCE_DIR, build_c_fmu, build_c_plant, stage_scenario
from l1fmu.cli import main
from l1fmu.cosim.scenario import load_scenario, parse_scenario
from l1fmu.cosim.scenario_toml import to_toml
from l1fmu.cosim.ssp import SSD_NAME, write_ssp
from l1fmu.cosim.ssp_read import read_ssp
from l1fmu.cosim.transforms import UnitDefinition, conversion
from l1fmu.runner import simulate
from test_ssp import run_libcosim, run_master_on_libcosim_grid

STOP = 1.0       # s, long enough for the controller to move the stage well away from its start
SIGNALS = ["plant.angle", "plant.rate", "ctrl.tau[1]", "ctrl.e_x[1]", "ctrl.e_v[1]"]
DEG = math.pi / 180.0
KILO = 1e3
SENSOR_OFFSET = 0.05   # rad: the measured angle reads this much more than the stage's angle
GEAR = 2.0             # the stage gets twice the controller's torque


@pytest.fixture(scope="module")
def stage(tmp_path_factory) -> Path:
    return build_c_plant(tmp_path_factory.mktemp("stage"))


@pytest.fixture(scope="module")
def adapter(tmp_path_factory) -> Path:
    """The C block y = gain u + offset (its u → y has direct feedthrough)."""
    return build_feedthrough(tmp_path_factory.mktemp("adapter"))


def _stage_in(units: dict[str, str]) -> bytes:
    """The rotary stage's description with other units on its variables (name → unit), and
    their definitions (deg, deg/s, kN.m)."""
    xml = (SOURCE_DIR / "modelDescription.xml").read_text()
    old = {"torque": "N.m", "angle": "rad", "rate": "rad/s"}
    for name, unit in units.items():
        head = xml.index(f'<ScalarVariable name="{name}"')
        tail = xml.index("</ScalarVariable>", head)
        block = xml[head:tail].replace(f'unit="{old[name]}"', f'unit="{unit}"')
        xml = xml[:head] + block + xml[tail:]
    xml = xml.replace("<UnitDefinitions>", "<UnitDefinitions>\n"
                      f'    <Unit name="deg"><BaseUnit rad="1" factor="{DEG!r}"/></Unit>\n'
                      f'    <Unit name="deg/s"><BaseUnit rad="1" s="-1" factor="{DEG!r}"/></Unit>\n'
                      '    <Unit name="kN.m"><BaseUnit kg="1" m="2" s="-2" factor="1000"/></Unit>')
    return xml.encode()


@pytest.fixture(scope="module")
def stage_deg(tmp_path_factory) -> Path:
    """The same C stage, declaring angle in deg, rate in deg/s and torque in kN.m."""
    return build_c_fmu(tmp_path_factory.mktemp("stage_deg"), "rotary_stage",
                       SOURCE_DIR / "plant.c",
                       _stage_in({"angle": "deg", "rate": "deg/s", "torque": "kN.m"}))


def _columns(result, signals=SIGNALS) -> np.ndarray:
    return np.column_stack([result[s] for s in signals])


def _with_adapters(data: dict, adapter: Path, links: dict[str, tuple[str, str, float, float]],
                   order: list[str]) -> dict:
    """``data`` with each named connection replaced by source -> adapter -> target."""
    data = dict(data, components=dict(data["components"]), algorithm={"order": order})
    conns = list(data["connections"])
    for name, (source, target, gain, offset) in links.items():
        conns.remove(f"{source} -> {target}")
        conns += [f"{source} -> {name}.u", f"{name}.y -> {target}"]
        data["components"][name] = {"fmu": str(adapter),
                                    "parameters": {"gain": gain, "offset": offset}}
    data["connections"] = conns
    return data


# ---- unit conversion ------------------------------------------------------------------------
def _unit(name, factor=1.0, offset=0.0, **exponents) -> UnitDefinition:
    order = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
    return UnitDefinition(name, tuple(exponents.get(b, 0) for b in order), factor, offset)


def test_conversions_follow_the_fmi_base_unit_definitions():
    """FMI 2.0: value in the base unit = factor * value + offset."""
    newton = _unit("N", kg=1, m=1, s=-2)
    kilonewton = _unit("kN", 1000.0, kg=1, m=1, s=-2)
    kelvin, celsius = _unit("K", K=1), _unit("degC", 1.0, 273.15, K=1)
    fahrenheit = _unit("degF", 5 / 9, 273.15 - 32 * 5 / 9, K=1)

    def convert(value, source, target):
        factor, offset = conversion(source, target)
        return factor * value + offset

    assert convert(2.5, kilonewton, newton) == 2500.0
    assert convert(2500.0, newton, kilonewton) == 2.5
    assert convert(100.0, celsius, kelvin) == pytest.approx(373.15, abs=1e-12)
    assert convert(373.15, kelvin, celsius) == pytest.approx(100.0, abs=1e-12)
    assert convert(212.0, fahrenheit, celsius) == pytest.approx(100.0, abs=1e-12)
    assert convert(-40.0, celsius, fahrenheit) == pytest.approx(-40.0, abs=1e-12)
    assert convert(180.0, _unit("deg", DEG, rad=1), _unit("rad", rad=1)) == math.pi
    with pytest.raises(ValueError, match=r"different base units \(kg.m/s2 and K\)"):
        conversion(newton, kelvin)


# ---- gain and offset ------------------------------------------------------------------------
def _gain_offset(stage: Path) -> dict:
    """The stage under the BLF controller, seen through a sensor that reads SENSOR_OFFSET too
    much, driven through a GEAR:1 gear."""
    data = stage_scenario(stage, stop=STOP)
    data["connections"] = ["ref.r -> ctrl.r",
                           {"from": "plant.angle", "to": "ctrl.eta", "offset": SENSOR_OFFSET},
                           "plant.rate -> ctrl.nu",
                           {"from": "ctrl.tau", "to": "plant.torque", "gain": GEAR}]
    return data


def test_gain_and_offset_are_the_system_wired_through_an_adapter(stage, adapter, fmu_dir):
    scenario = parse_scenario(_gain_offset(stage))
    assert sorted(scenario.transforms.values()) == [(1.0, SENSOR_OFFSET), (GEAR, 0.0)]
    ours = simulate(scenario, "direct")
    plain = stage_scenario(stage, stop=STOP)
    wired = parse_scenario(_with_adapters(plain, adapter, {
        "sensor": ("plant.angle", "ctrl.eta", 1.0, SENSOR_OFFSET),
        "gear": ("ctrl.tau", "plant.torque", GEAR, 0.0)},
        ["ref", "plant", "sensor", "ctrl", "gear"]))
    np.testing.assert_array_equal(_columns(ours), _columns(simulate(wired, "direct")))
    # the FMU engine (its compiled loop applies the transforms) gives the same bits
    np.testing.assert_array_equal(ours.data, simulate(scenario, "fmi", fmu_dir).data)
    # the controller saw the sensor's reading, and the stage moved under the geared torque
    e_x = ours["ctrl.e_x[1]"]
    untouched = simulate(parse_scenario(plain), "direct")
    assert np.abs(e_x - untouched["ctrl.e_x[1]"]).max() > 1e-3
    assert ours["plant.angle"][-1] > 0.1


def test_an_events_bias_adds_to_the_transformed_value(stage, fmu_dir):
    """A bias b on the input from t = 0 is the connection's offset raised by b (to rounding),
    in both loops alike."""
    bias = 0.02
    data = _gain_offset(stage)
    data["events"] = [{"time": 0.0, "variable": "ctrl.eta", "action": "bias", "value": bias}]
    biased = parse_scenario(data)
    ours = simulate(biased, "direct")
    np.testing.assert_array_equal(ours.data, simulate(biased, "fmi", fmu_dir).data)
    raised = _gain_offset(stage)
    raised["connections"][1]["offset"] = SENSOR_OFFSET + bias
    shifted = _columns(simulate(parse_scenario(raised), "direct"))
    np.testing.assert_allclose(_columns(ours), shifted, rtol=0, atol=1e-11)
    assert np.abs(_columns(ours) - _columns(simulate(parse_scenario(_gain_offset(stage)),
                                                     "direct"))).max() > 1e-3


def test_the_canonical_file_keeps_each_transform(stage, tmp_path):
    """``Scenario.to_dict`` writes a transformed connection as a table whose factor holds the
    unit conversion too (so it is not converted again), and reads back the same scenario."""
    data = _gain_offset(stage)
    data["connections"][2] = {"from": "plant.rate", "to": "ctrl.nu", "gain": [0.5]}
    scenario = parse_scenario(data)
    path = tmp_path / "canonical.toml"
    path.write_text(to_toml(scenario.to_dict()))
    back = load_scenario(path)
    assert back.connections == scenario.connections and back.transforms == scenario.transforms
    assert sorted(back.transforms.values()) == [(0.5, 0.0), (1.0, SENSOR_OFFSET), (GEAR, 0.0)]


# ---- unit conversion ------------------------------------------------------------------------
def _deg_data(stage_deg: Path) -> dict:
    """The stage in deg, deg/s and kN.m with the physical J and b of the SI stage (k = 0: the
    unit changes sin φ)."""
    return stage_scenario(stage_deg, STOP, {"J": 2.0 * DEG / KILO, "b": 0.8 * DEG / KILO,
                                            "k": 0.0})


def test_a_unit_conversion_is_the_system_wired_through_an_adapter(stage, stage_deg, adapter,
                                                                  fmu_dir):
    scenario = parse_scenario(_deg_data(stage_deg))
    assert sorted(scenario.transforms.values()) == [(1 / KILO, 0.0), (DEG, 0.0), (DEG, 0.0)]
    ours = simulate(scenario, "direct")
    wired = parse_scenario(_with_adapters(_deg_data(stage_deg), adapter, {
        "to_rad": ("plant.angle", "ctrl.eta", DEG, 0.0),
        "to_rad_s": ("plant.rate", "ctrl.nu", DEG, 0.0),
        "to_knm": ("ctrl.tau", "plant.torque", 1 / KILO, 0.0)},
        ["ref", "plant", "to_rad", "to_rad_s", "ctrl", "to_knm"]))
    np.testing.assert_array_equal(_columns(ours), _columns(simulate(wired, "direct")))
    np.testing.assert_array_equal(ours.data, simulate(scenario, "fmi", fmu_dir).data)
    # the same physics in SI units: the controller's signals agree to rounding
    si = simulate(parse_scenario(stage_scenario(stage, STOP, {"k": 0.0})), "direct")
    ctrl = ["ctrl.tau[1]", "ctrl.e_x[1]", "ctrl.e_v[1]"]
    np.testing.assert_allclose(_columns(ours, ctrl), _columns(si, ctrl), rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours["plant.angle"] * DEG, si["plant.angle"], rtol=0, atol=1e-12)


# ---- vector <-> scalars ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def axes6(tmp_path_factory) -> Path:
    return build_axes6(tmp_path_factory.mktemp("axes6"))


def _axes6_data(plant: Path, connections: list) -> dict:
    return {"connections": ["ref.r -> ctrl.r", *connections],
            "experiment": {"start": 0.0, "stop": 0.3, "step": 1e-3},
            "algorithm": {"order": ["ref", "plant", "ctrl"]},
            "components": {
                "ref": {"type": "reference_6", "parameters": {"offset": [1.0, 1.0, 0, 0, 0, 0.2]}},
                "plant": {"fmu": str(plant), "parameters": {"mass": [500.0, 550, 600, 80, 120, 90],
                                                            "damping": [50.0] * 6}},
                "ctrl": {"type": "blf_6dof", "parameters": {"task": "position",
                                                            "nominal": "minerva"}}}}


def test_six_scalars_in_one_line_are_the_eighteen_line_wiring(axes6):
    one = [f"plant.[{', '.join(AXES6_POSE)}] -> ctrl.eta",
           {"from": [f"plant.{n}" for n in AXES6_RATE], "to": "ctrl.nu"},
           f"ctrl.tau -> plant.[{', '.join(AXES6_INPUTS)}]"]
    lines = ([f"plant.{n} -> ctrl.eta[{i}]" for i, n in enumerate(AXES6_POSE, 1)]
             + [f"plant.{n} -> ctrl.nu[{i}]" for i, n in enumerate(AXES6_RATE, 1)]
             + [f"ctrl.tau[{i}] -> plant.{n}" for i, n in enumerate(AXES6_INPUTS, 1)])
    a = parse_scenario(_axes6_data(axes6, one))
    b = parse_scenario(_axes6_data(axes6, lines))
    assert len(_axes6_data(axes6, lines)["connections"]) == 19  # the issue's count
    assert a.connections == b.connections and len(a.connections) == 24
    ra, rb = simulate(a, "direct"), simulate(b, "direct")
    assert ra.columns == rb.columns
    np.testing.assert_array_equal(ra.data, rb.data)
    # every axis was driven: each force reached its own mass
    assert all(abs(ra[f"plant.{n}"][-1]) > 1e-4 for n in ("N", "E", "yaw"))


# ---- SSP ------------------------------------------------------------------------------------
@pytest.mark.parametrize("case", ["gain_offset", "units"])
def test_transforms_survive_the_ssp_round_trip_and_run_in_libcosim_and_ecos(
        case, stage, stage_deg, fmu_dir, tmp_path):
    data = _gain_offset(stage) if case == "gain_offset" else _deg_data(stage_deg)
    data["algorithm"] = {"kind": "jacobi"}
    scenario = parse_scenario(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ssp = write_ssp(scenario, tmp_path / f"{case}.ssp", fmu_dir)
    from lxml import etree

    schema = etree.XMLSchema(file=str(Path(fmpy.__file__).parent / "ssp" / "schema"
                                      / "SystemStructureDescription.xsd"))
    with zipfile.ZipFile(ssp) as z:   # the SSP 1.0 schema accepts the transformed connections
        assert schema.validate(etree.fromstring(z.read(SSD_NAME))), schema.error_log
    back = read_ssp(ssp)
    assert back.connections == scenario.connections and back.transforms == scenario.transforms
    ours = simulate(scenario, "fmi", fmu_dir)
    np.testing.assert_array_equal(_columns(ours), _columns(simulate(back, "fmi", fmu_dir)))
    # libcosim applies each LinearTransformation: on its nanosecond grid (tests/test_ssp.py) our
    # master, whose transforms change these signals (the tests above), gives its bits
    _, _, lib = run_libcosim(ssp, scenario, SIGNALS)
    np.testing.assert_array_equal(lib, _columns(run_master_on_libcosim_grid(scenario, fmu_dir))[1:])
    # so does Ecos: the system is time-invariant, so its t += h changes nothing, and it gives
    # the bits of our Jacobi master
    from test_ssp_engines import run_ecos   # needs ecospy's native library (libtbb12)
    np.testing.assert_array_equal(run_ecos(ssp, scenario, SIGNALS), _columns(ours)[1:])


# ---- mistakes -------------------------------------------------------------------------------
MISTAKES = [  # connection line, place, message
    ('{ from = "plant.angle" }', "connections[2]", "missing 'to'"),
    ('{ from = "plant.angle", to = "ctrl.eta", gian = 2.0 }', "connections[2].gian",
     "unknown key (known: from, to, gain, offset, suppress_unit_conversion)"),
    ('{ from = "plant.angle", to = "ctrl.eta", gain = "2" }', "connections[2].gain",
     "must be a number or a list of numbers, got '2'"),
    ('{ from = "plant.angle", to = "ctrl.eta", offset = nan }', "connections[2].offset",
     "must be a number or a list of numbers, got nan"),
    ('{ from = "plant.angle", to = "ctrl.eta", gain = [1.0, 2.0] }', "connections[2].gain",
     "needs one number or a list of 1 (one per element), got a list of 2"),
    ('{ from = "plant.angle", to = "ctrl.eta", suppress_unit_conversion = "yes" }',
     "connections[2].suppress_unit_conversion", "must be true or false, got 'yes'"),
    ('{ from = "plant.angle", to = 3 }', "connections[2].to",
     "must be \"component.variable\" or a list of them, got 3"),
    ('{ from = ["plant.angle", "plant.angel"], to = "ctrl.eta" }', "connections[2].from[2]",
     "component 'plant' has no variable 'angel'"),
    ('"plant.[angle, rate -> ctrl.eta"', "connections[2]",
     "'plant.[angle, rate' must be COMPONENT.VARIABLE or COMPONENT.[VARIABLE, ...]"),
    ('"plant.[angle, ] -> ctrl.eta"', "connections[2]",
     "'plant.[angle, ]' must be COMPONENT.VARIABLE or COMPONENT.[VARIABLE, ...]"),
    ('"plant.[angle, rate] -> ctrl.eta"', "connections[2]",
     "size mismatch: plant.[angle, rate] has 2 element(s), ctrl.eta has 1"),
    ('"plant.rate -> ctrl.eta"', "connections[2]",
     "unit mismatch: plant.rate is in rad/s, ctrl.eta[1] in rad: they cannot be converted: "
     "different base units (rad/s and rad)"),
    ("42", "connections[2]", "42 must be a string \"a.out -> b.in\" or a table"),
    ('{ from = ["plant.angle", "plant.angle"], to = ["ctrl.eta", "ctrl.eta"] }', "connections[2]",
     "input ctrl.eta[1] is listed twice"),
]


def _mistake_file(stage: Path, line: str, folder: Path) -> tuple[Path, int]:
    text = to_toml(stage_scenario(stage, stop=0.01))
    head, sep, tail = text.partition('    "plant.angle -> ctrl.eta",\n')
    assert sep
    path = folder / "mistake.toml"
    path.write_text(head + f"    {line},\n" + tail)
    return path, head.count("\n") + 1


@pytest.mark.parametrize("line, place, message", MISTAKES)
def test_every_mistake_in_a_connection_is_an_input_error_at_its_place(stage, tmp_path, capsys,
                                                                       line, place, message):
    path, number = _mistake_file(stage, line, tmp_path)
    assert main(["run", str(path), "--engine", "direct", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path}: 1 problem(s)\n  {place} (line {number}"), err
    assert message in err and "Traceback" not in err, err

