"""SSP both ways, three engines: ``l1fmu run FILE.ssp`` reproduces the scenario the package
was written from, and libcosim (libcosimpy) and Ecos (ecospy) run the same package like our
Jacobi master, with every component's parameters applied.

Ecos advances time by ``t += h`` and ``step_until`` stops one step short, so it is stepped a
counted number of steps and its results are compared value by value, step by step.
"""

from __future__ import annotations

import json
import warnings
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from l1fmu.cli import main
from l1fmu.cosim.scenario import load_scenario, parse_scenario
from l1fmu.cosim.scenario_toml import to_toml
from l1fmu.cosim.ssp import L1FMU_ANNOTATION, NS, PARAMETER_SET, SSD_NAME, write_ssp
from l1fmu.cosim.ssp_read import read_ssp
from l1fmu.cosim.tomlpos import tomllib
from l1fmu.runner import simulate
from test_ssp import run_libcosim

try:  # ecospy's native library needs Debian's libtbb12 (.ci/run installs it)
    from ecospy import EcosSimulation
except OSError as exc:  # pragma: no cover - a machine without libtbb12
    raise ImportError(f"ecospy cannot load its native library ({exc}): apt-get install libtbb12"
                      ) from exc

ROOT = Path(__file__).resolve().parents[1]
ROV6 = [f"rov.eta[{i}]" for i in range(1, 7)] + [f"ctrl.tau[{i}]" for i in range(1, 7)]
CASES = {  # paper scenario -> horizon s, signals compared, libcosim's tolerance
    "rov_position_blf": (2.0, ROV6, 1e-12),
    "rov_position_l1": (2.0, ROV6, 1e-10),
    "single_link_blf": (3.0, ["link.eta[1]", "link.nu[1]", "ctrl.tau[1]"], 1e-12),
    "single_link_l1": (3.0, ["plant.eta[1]", "plant.nu[1]", "ctrl.tau[1]"], 1e-12),
}
"""libcosim's tolerance, of each signal's peak: its nanosecond grid perturbs each step h_k by up
to ulp(t)/h ≈ 1e-12 relative (tests/test_ssp.py); the L1 controller's fast adaptation carries
that into τ, measured up to 2.8e-11 of a channel's peak (τ_M) over the 2 s of the ROV task."""
ECOS_TOL = 1e-11  # of each signal's peak: Ecos's t += h is n·ulp(t) off t0 + k h after n steps
#                  (< 1e-12 s here), which the time-varying θ(t), σ(t) of case I feel
CHANGES = {  # parameters that the paper scenarios leave on their defaults, given values of their
    #          own, so that an engine ignoring a component's parameters would show
    "rov_position_blf": [("rov", "linear_damping_scale", 1.3)],
    "rov_position_l1": [("rov", "linear_damping_scale", 1.3)],
    "single_link_blf": [("link", "omega", 1.2), ("ctrl", "k_x", 1.5)],
    "single_link_l1": [("plant", "omega", 1.2), ("ctrl", "k", 45.0)],
}


def _data(name: str, stop: float, algorithm: str | None = None) -> dict:
    data = tomllib.loads((ROOT / "scenarios" / f"{name}.toml").read_text())
    data["experiment"] = dict(data["experiment"], stop=stop)
    data.pop("events", None)
    if algorithm is not None:  # compared with other engines: every step recorded
        data["algorithm"] = {"kind": algorithm}
        data["record"] = dict(data.get("record", {}), decimation=1)
        for component, parameter, value in CHANGES[name]:
            data["components"][component].setdefault("parameters", {})[parameter] = value
    return data


def _package(tmp_path, fmu_dir, name: str, algorithm: str | None = None):
    stop = CASES[name][0]
    scenario = parse_scenario(_data(name, stop, algorithm), source=name,
                              base_dir=ROOT / "scenarios")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Gauss-Seidel written to SSP warns (tests/test_ssp.py)
        return scenario, write_ssp(scenario, tmp_path / f"{name}.ssp", fmu_dir)


def run_ecos(ssp: Path, scenario, signals: list[str]) -> np.ndarray:
    """Ecos on a package, ``scenario.n_steps`` steps; one row per step, one column per signal."""
    sim = EcosSimulation(step_size=scenario.step, ssp_path=str(ssp))
    try:
        sim.init(parameter_set=PARAMETER_SET)
        rows = []
        for _ in range(scenario.n_steps):
            sim.step(1)
            rows.append([sim.get_real(s.replace(".", "::", 1)) for s in signals])
        return np.array(rows)
    finally:
        sim.terminate()
        sim.free()


def _after_each_step(result, signals) -> np.ndarray:
    return np.column_stack([result[s] for s in signals])[1:]


@pytest.mark.parametrize("name", list(CASES))
def test_run_of_the_package_gives_the_results_of_its_scenario(name, fmu_dir, tmp_path):
    """Gauss-Seidel, order, records and metrics come back through l1fmu's annotation."""
    stop = CASES[name][0]
    toml = tmp_path / f"{name}.toml"
    data = _data(name, stop)
    toml.write_text(to_toml(data))
    scenario = load_scenario(toml)
    assert scenario.algorithm == "gauss-seidel" and scenario.metrics
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ssp = write_ssp(scenario, tmp_path / f"{name}.ssp", fmu_dir)
    for source, out in ((toml, "from_toml"), (ssp, "from_ssp")):
        assert main(["run", str(source), "--out", str(tmp_path / out), "--fmu-dir", str(fmu_dir),
                     "--quiet"]) == 0
    a, b = (tmp_path / "from_toml" / "results.csv"), (tmp_path / "from_ssp" / "results.csv")
    assert a.read_text() == b.read_text()
    metrics = [json.loads((tmp_path / o / "metrics.json").read_text())
               for o in ("from_toml", "from_ssp")]
    assert metrics[0] == metrics[1] and metrics[0]


@pytest.mark.parametrize("name", list(CASES))
def test_libcosim_and_ecos_agree_with_the_jacobi_master_with_every_parameter_applied(
        name, fmu_dir, tmp_path):
    scenario, ssp = _package(tmp_path, fmu_dir, name, "jacobi")
    _, signals, libcosim_tol = CASES[name]
    ours = _after_each_step(simulate(scenario, "fmi", fmu_dir), signals)
    ecos = run_ecos(ssp, scenario, signals)
    _, _, lib = run_libcosim(ssp, scenario, signals)
    peak = np.abs(ours).max(axis=0)
    assert ecos.shape == lib.shape == ours.shape
    if name.startswith("rov"):  # time-invariant: Ecos's t += h changes nothing
        np.testing.assert_array_equal(ecos, ours)
    assert np.all(np.abs(ecos - ours).max(axis=0) <= ECOS_TOL * peak)
    assert np.all(np.abs(lib - ours).max(axis=0) <= libcosim_tol * peak)
    # an engine that left one component on its defaults would be far off: each component's
    # parameters change these signals
    assert all(spec.parameters for spec in scenario.components.values())
    for component in scenario.components:
        data = _data(name, CASES[name][0], "jacobi")
        data["components"][component].pop("parameters", None)
        defaults = parse_scenario(data, source=name, base_dir=ROOT / "scenarios")
        off = _after_each_step(simulate(defaults, "direct"), signals)
        assert np.abs(off - ours).max() > 1e-3 * peak.max(), component


def test_a_package_without_l1fmus_annotation_runs_jacobi_and_records_every_output(
        fmu_dir, tmp_path):
    """Another tool's package: SSP has no ordering and no recording, so the master runs it as
    libcosim and Ecos do (Jacobi) and records every Real output."""
    scenario, ssp = _package(tmp_path, fmu_dir, "single_link_blf")  # Gauss-Seidel
    foreign = tmp_path / "foreign.ssp"
    _rewrite_ssd(ssp, foreign, lambda root: _drop_annotation(root, L1FMU_ANNOTATION))
    read = read_ssp(foreign)
    assert read.algorithm == "jacobi" and read.metrics == []
    outputs = {f"{c}.{p.name}" for c, spec in read.components.items()
               for p in spec.ports.values() if p.causality == "output" and p.type == "Real"}
    assert set(read.record) == outputs
    data = scenario.to_dict()
    data["algorithm"], data["record"] = {"kind": "jacobi"}, {}
    jacobi = parse_scenario(data, source="single_link_blf")
    signals = CASES["single_link_blf"][1]
    np.testing.assert_array_equal(_after_each_step(simulate(read, "fmi"), signals),
                                  _after_each_step(simulate(jacobi, "fmi", fmu_dir), signals))


def test_a_package_the_master_cannot_run_lists_every_problem_with_its_place(
        fmu_dir, tmp_path, capsys):
    _, ssp = _package(tmp_path, fmu_dir, "single_link_blf")

    def damage(root):
        experiment = root.find("ssd:DefaultExperiment", NS)
        experiment.remove(experiment.find("ssd:Annotations", NS))  # no step, no settings
        system = root.find("ssd:System", NS)
        connection = system.find("ssd:Connections/ssd:Connection", NS)
        ET.SubElement(connection, f"{{{NS['ssc']}}}IntegerMappingTransformation")
        ET.SubElement(connection, f"{{{NS['ssd']}}}LinearTransformation", factor="2.0")
        component = system.find("ssd:Elements/ssd:Component[@name='link']", NS)
        component.set("source", "elsewhere/plant.fmu")
        parameter = root.find(".//ssv:Parameter", NS)
        real = parameter[0]
        real.set("value", "fast")
    bad = tmp_path / "bad.ssp"
    _rewrite_ssd(ssp, bad, damage)
    code = main(["run", str(bad), "--out", str(tmp_path / "out"), "--fmu-dir", str(fmu_dir)])
    err = capsys.readouterr().err
    assert code == 2
    assert "SystemStructure.ssd: DefaultExperiment: the package gives no communication step" in err
    assert "SystemStructure.ssd: component 'link': source 'elsewhere/plant.fmu' is not in " \
           "the package" in err
    assert "IntegerMappingTransformation cannot run in l1fmu's master: it connects Real " \
           "variables only" in err
    assert "LinearTransformation in the ssd namespace is not SSP 1.0 (it is " \
           "ssc:LinearTransformation)" in err
    assert "not a Real value: 'fast'" in err
    assert "Traceback" not in err
    assert not any((tmp_path / "out").glob("*"))  # nothing ran


def _drop_annotation(root, kind: str) -> None:
    annotations = root.find("ssd:DefaultExperiment/ssd:Annotations", NS)
    for annotation in annotations.findall("ssc:Annotation", NS):
        if annotation.get("type") == kind:
            annotations.remove(annotation)


def _rewrite_ssd(source: Path, target: Path, edit) -> None:
    """A copy of a package with its SSD edited by ``edit(root)``."""
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(target, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == SSD_NAME:
                root = ET.fromstring(data)
                edit(root)
                data = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
            zout.writestr(info, data)
