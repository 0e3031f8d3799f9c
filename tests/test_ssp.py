"""SSP export: the package validates, lists everything, and libcosim runs it like our master.

libcosim (libcosimpy 0.0.6) runs ``write_ssp``'s package of the ROV position task (BLF
controller) and is compared with l1fmu's master in Jacobi mode on the FMU engine: same FMUs,
same parameters, same ordering (libcosim is Jacobi). The only difference left is time-grid
arithmetic: libcosim keeps integer nanoseconds and calls ``fmi2DoStep(t_k, h_k)`` with
``t_k = k·h_ns/1e9`` and ``h_k = t_{k+1} - t_k``, which is a few ulps of ``t`` away from the
master's ``t0 + k·h`` and constant ``h``. So

* with the master's slaves fed libcosim's ``(t_k, h_k)``, the two runs are bit-identical;
* as they are, every signal agrees to 1e-12 of its own peak (measured: <= 5e-15 over 5 s). The
  step is perturbed by up to ``ulp(t)/h`` ≈ 9e-13 relative at t = 5 s, h = 1 ms, with random sign
  from step to step; the closed loop is stable, so these roundings do not grow.
"""

from __future__ import annotations

import math
import sys
import warnings
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from l1fmu.cosim.assembly import build_master
from l1fmu.cosim.scenario import parse_scenario
from l1fmu.cosim.ssp import NS, SSD_NAME, step_nanoseconds, write_ssp
from l1fmu.errors import L1fmuError
from l1fmu.fmi.export import fmu_path
from l1fmu.runner import simulate

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from libcosimpy.CosimEnums import CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver

ROOT = Path(__file__).resolve().parents[1]
ROV_BLF = ROOT / "scenarios" / "rov_position_blf.toml"
HORIZON = 5.0            # s of the 20 s task: most of the transient (x, y reach 0.94 m)
SIGNALS = [f"rov.eta[{i}]" for i in range(1, 7)] + [f"rov.nu[{i}]" for i in range(1, 7)] \
    + [f"ctrl.tau[{i}]" for i in range(1, 7)]
REL_TOL = 1e-12          # of each signal's peak; see the module docstring

def rov_data() -> dict:
    """The ROV position task (BLF, Table 2) as a scenario dict."""
    return tomllib.loads(ROV_BLF.read_text())


def rov_scenario(stop: float = HORIZON, algorithm: str = "jacobi", **changes):
    """The task shortened to ``stop``, every step recorded; ``changes`` edit component params."""
    data = rov_data()
    data["experiment"] = dict(data["experiment"], stop=stop)
    data["algorithm"] = {"kind": algorithm}
    data["record"] = {"variables": ["rov.eta", "rov.nu", "ctrl.tau"], "decimation": 1}
    data.pop("metrics", None)
    data.pop("events", None)
    for key, value in changes.items():
        comp, _, param = key.partition("__")
        data["components"][comp].setdefault("parameters", {})[param] = value
    return parse_scenario(data, source="rov_position_blf", base_dir=ROOT / "scenarios")


def run_libcosim(ssp: Path, scenario, signals: list[str]):
    """Run an SSP package in libcosim to the scenario's stop time.

    Returns the step numbers (1 … n), the times (ns) and one column per signal, all from
    time-series observers: rows are the communication points after each step (the initial
    point is left out: libcosimpy 0.0.6 trims the last sample off a series that starts at step
    0, because it counts step numbers equal to 0 as unused slots).
    """
    log_output_level(CosimLogLevel.WARNING)
    execution = CosimExecution.from_ssp_file(str(ssp))      # step from the OSP annotation
    n = scenario.n_steps
    observer = CosimObserver.create_time_series(buffer_size=n + 1)
    assert execution.add_observer(observer)
    refs = []
    for signal in signals:
        comp, _, var = signal.partition(".")
        index = execution.slave_index_from_instance_name(comp)
        assert index is not None, f"libcosim has no slave '{comp}'"
        references = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
        refs.append((index, references[var]))
        assert observer.start_time_series(index, references[var], CosimVariableType.REAL)
    _, _, stop_ns = step_nanoseconds(scenario)
    assert execution.simulate_until(stop_ns)
    assert execution.status().current_time == stop_ns
    columns = []
    for index, ref in refs:
        times, steps, values = observer.time_series_real_samples(index, ref, from_step=1,
                                                                 sample_count=n)
        columns.append(values)
    del execution
    return np.array(steps), np.array(times), np.array(columns).T


def run_master_on_libcosim_grid(scenario, fmu_dir: Path):
    """Our Jacobi master on the FMU engine, each doStep given libcosim's ``(t_k, h_k)``."""
    master = build_master(scenario, "fmi", fmu_dir)
    master.compiled_loop = False   # the grid is imposed by wrapping each slave's Python do_step
    start_ns, step_ns, _ = step_nanoseconds(scenario)

    def on_grid(do_step):
        def step(t, h):
            k = round((t - scenario.start) / scenario.step)
            t_k = (start_ns + k * step_ns) / 1e9
            return do_step(t_k, (start_ns + (k + 1) * step_ns) / 1e9 - t_k)
        return step

    for slave in master.slaves:
        slave.do_step = on_grid(slave.do_step)
    return master.run()


def columns(result, signals) -> np.ndarray:
    """Recorded signals after each step (row 0, the initial point, left out)."""
    return np.column_stack([result[s] for s in signals])[1:]


@pytest.fixture(scope="module")
def rov_run(fmu_dir, tmp_path_factory):
    """The ROV task over HORIZON: the scenario, its package, libcosim's and our results."""
    scenario = rov_scenario()
    ssp = write_ssp(scenario, tmp_path_factory.mktemp("ssp") / "rov_position_blf.ssp", fmu_dir)
    steps, times, lib = run_libcosim(ssp, scenario, SIGNALS)
    ours = columns(simulate(scenario, "fmi", fmu_dir), SIGNALS)
    return scenario, ssp, steps, times, lib, ours


# ---- the package ----------------------------------------------------------------------------
def _schema(name: str):
    from lxml import etree
    import fmpy

    return etree, etree.XMLSchema(file=str(Path(fmpy.__file__).parent / "ssp" / "schema" / name))


def test_ssd_validates_and_lists_every_component_and_connection(rov_run, fmu_dir):
    scenario, ssp, *_ = rov_run
    with zipfile.ZipFile(ssp) as z:
        names = z.namelist()
        ssd_bytes = z.read(SSD_NAME)
        payload = {n: z.read(n) for n in names if n.startswith("resources/")}
    assert names[0] == SSD_NAME
    etree, schema = _schema("SystemStructureDescription.xsd")
    doc = etree.fromstring(ssd_bytes)
    assert schema.validate(doc), schema.error_log
    # inline parameter sets are only laxly checked by the SSD 1.0 schema: validate them too
    _, ssv_schema = _schema("SystemStructureParameterValues.xsd")
    sets = doc.findall(f".//{{{NS['ssv']}}}ParameterSet")
    assert len(sets) == 3
    for pset in sets:
        assert ssv_schema.validate(etree.ElementTree(pset)), ssv_schema.error_log

    root = ET.fromstring(ssd_bytes)
    q = lambda tag: "{%s}%s" % (NS[tag.split(":")[0]], tag.split(":")[1])  # noqa: E731
    comps = {c.get("name"): c for c in root.iter(q("ssd:Component"))}
    assert set(comps) == set(scenario.components)
    order = list(comps)   # initialisation order: the controller after what it measures
    assert order.index("rov") < order.index("ctrl") and order.index("ref") < order.index("ctrl")
    for name, spec in scenario.components.items():
        source = comps[name].get("source")
        assert payload[source] == fmu_path(spec.type, fmu_dir).read_bytes()
        connectors = {c.get("name"): c.get("kind") for c in comps[name].iter(q("ssd:Connector"))}
        assert {n for n, p in spec.ports.items() if p.causality in ("input", "output")} \
            <= set(connectors)
        n_values = sum(len(spec.resolve(p)) for p in spec.parameters)
        assert len(comps[name].findall(f".//{q('ssv:Parameter')}")) == n_values
    conns = [(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
              c.get("endConnector")) for c in root.iter(q("ssd:Connection"))]
    assert conns == list(scenario.connections) and len(conns) == 24
    for src, sv, dst, dv in conns:
        assert comps[src].find(f".//{q('ssd:Connector')}[@name='{sv}']").get("kind") == "output"
        assert comps[dst].find(f".//{q('ssd:Connector')}[@name='{dv}']").get("kind") == "input"
    exp = root.find(q("ssd:DefaultExperiment"))
    assert float(exp.get("startTime")) == 0.0 and float(exp.get("stopTime")) == HORIZON
    algo = exp.find(f"{q('ssd:Annotations')}/{q('ssc:Annotation')}/{q('osp:Algorithm')}/"
                    f"{q('osp:FixedStepAlgorithm')}")
    assert algo is not None and float(algo.get("baseStepSize")) == scenario.step
    # strings and booleans are bound with their own types
    values = {p.get("name"): p[0] for p in root.iter(q("ssv:Parameter"))}
    assert values["parameter_set"].tag == q("ssv:String")
    assert values["parameter_set"].get("value") == "minerva"
    assert values["task"].tag == q("ssv:String")
    assert values["use_kg_r"].tag == q("ssv:Boolean")


def test_fmu_file_components_are_copied_as_they_are(fmu_file, tmp_path):
    plant = tmp_path / "some_plant.fmu"
    plant.write_bytes(fmu_file("rov").read_bytes())
    data = rov_data()
    data["components"]["rov"] = {"fmu": str(plant),
                                 "parameters": data["components"]["rov"].get("parameters", {})}
    data["algorithm"] = {"kind": "jacobi"}
    data.pop("metrics", None)
    data.pop("record", None)
    scenario = parse_scenario(data, source="plant_fmu", base_dir=tmp_path)
    ssp = write_ssp(scenario, tmp_path / "plant.ssp", fmu_file("rov").parent)
    with zipfile.ZipFile(ssp) as z:
        assert z.read("resources/some_plant.fmu") == plant.read_bytes()
        root = ET.fromstring(z.read(SSD_NAME))
    sources = {c.get("name"): c.get("source")
               for c in root.iter("{%s}Component" % NS["ssd"])}
    assert sources["rov"] == "resources/some_plant.fmu"


# ---- libcosim against our master -----------------------------------------------------------
def test_libcosim_uses_the_scenario_step_and_time_grid(rov_run):
    scenario, _, steps, times, lib, _ = rov_run
    n = scenario.n_steps
    _, step_ns, _ = step_nanoseconds(scenario)
    assert step_ns == 1_000_000
    assert np.array_equal(steps, np.arange(1, n + 1))
    assert np.array_equal(times, np.arange(1, n + 1) * step_ns)
    assert lib.shape == (n, len(SIGNALS)) and np.isfinite(lib).all()


def test_libcosim_agrees_with_the_jacobi_master(rov_run):
    scenario, _, _, _, lib, ours = rov_run
    peak = np.abs(ours).max(axis=0)
    error = np.abs(lib - ours).max(axis=0) / peak
    report = ", ".join(f"{s} {e:.1e}" for s, e in zip(SIGNALS, error))
    print(f"\nlibcosim vs Jacobi master, max |diff| / peak over {HORIZON} s: {report}")
    assert error.max() <= REL_TOL, report
    # the comparison is not vacuous: the vehicle moved and the controller worked
    assert peak[0] > 0.5 and peak[12] > 1000.0


def test_libcosim_is_bit_identical_on_its_own_time_grid(rov_run, fmu_dir):
    scenario, _, _, _, lib, ours = rov_run
    on_grid = columns(run_master_on_libcosim_grid(scenario, fmu_dir), SIGNALS)
    assert np.array_equal(on_grid, lib)
    assert not np.array_equal(ours, lib)   # else the grid would not be the explanation


def test_string_and_boolean_parameters_reach_libcosim(rov_run, fmu_dir, tmp_path):
    """libcosim only logs a warning for a binding it cannot apply: check they took effect."""
    base = rov_run[4]
    scenario = rov_scenario(0.3, rov__parameter_set="rexrov", ctrl__regressor="x_inf",
                            ctrl__use_kg_r=True)
    ssp = write_ssp(scenario, tmp_path / "variant.ssp", fmu_dir)
    _, _, lib = run_libcosim(ssp, scenario, SIGNALS)
    assert np.array_equal(lib, columns(run_master_on_libcosim_grid(scenario, fmu_dir), SIGNALS))
    n = scenario.n_steps
    assert np.abs(lib[:, :6] - base[:n, :6]).max() > 1e-3


# ---- what SSP/libcosim cannot express ------------------------------------------------------
def _small(**extra) -> dict:
    data = {"experiment": {"start": 0.0, "stop": 1.0, "step": 0.01},
            "algorithm": {"kind": "jacobi"},
            "components": {"ref": {"type": "reference_6"}}}
    data.update(extra)
    return data


def test_rejects_events(tmp_path, fmu_dir):
    data = _small(events=[{"time": 0.5, "variable": "ref.offset[1]", "action": "override",
                           "value": 1.0}])
    scenario = parse_scenario(data)
    with pytest.raises(L1fmuError, match="timed event"):
        write_ssp(scenario, tmp_path / "x.ssp", fmu_dir)
    assert not (tmp_path / "x.ssp").exists()


def test_rejects_step_multiples(tmp_path, fmu_dir):
    data = _small()
    data["components"]["ref"]["step_multiple"] = 2
    with pytest.raises(L1fmuError, match="step_multiple = 2"):
        write_ssp(parse_scenario(data), tmp_path / "x.ssp", fmu_dir)


def test_rejects_steps_off_the_nanosecond_grid(tmp_path, fmu_dir):
    data = _small()
    data["experiment"]["step"] = 1.0 / 3.0
    with pytest.raises(L1fmuError, match="not a whole number of nanoseconds"):
        write_ssp(parse_scenario(data), tmp_path / "x.ssp", fmu_dir)


def test_steps_that_truncate_are_written_so_libcosim_reads_them_exactly(tmp_path, fmu_dir):
    """65 µs as a double times 1e9 is just below 65000: libcosim would truncate it to 64999 ns."""
    assert math.trunc(65e-6 * 1e9) == 64999
    data = _small()
    data["experiment"].update(stop=65e-5, step=65e-6)
    scenario = parse_scenario(data)
    ssp = write_ssp(scenario, tmp_path / "x.ssp", fmu_dir)
    with zipfile.ZipFile(ssp) as z:
        root = ET.fromstring(z.read(SSD_NAME))
    algo = next(root.iter("{%s}FixedStepAlgorithm" % NS["osp"]))
    assert math.trunc(float(algo.get("baseStepSize")) * 1e9) == 65_000
    steps, times, _ = run_libcosim(ssp, scenario, ["ref.r[1]"])
    assert np.array_equal(times, np.arange(1, 11) * 65_000)


def test_gauss_seidel_is_written_with_a_warning(tmp_path, fmu_dir):
    with pytest.warns(UserWarning, match="Jacobi"):
        write_ssp(parse_scenario(_small(algorithm={"kind": "gauss-seidel"})),
                  tmp_path / "gs.ssp", fmu_dir)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        write_ssp(parse_scenario(_small()), tmp_path / "j.ssp", fmu_dir)

