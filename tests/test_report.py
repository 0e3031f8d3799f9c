"""The reproduction report (``l1fmu.analysis.report``) on shortened horizons: every file it lists
exists, and its metrics are those ``l1fmu run`` (``run_to_folder``) writes."""

from __future__ import annotations

import json
import re
import struct
import sys
from pathlib import Path

import pytest

from l1fmu.analysis.experiments import COMPARISONS, jobs, run_experiment, scaled_stop
from l1fmu.analysis.report import build_report
from l1fmu.runner import run_to_folder

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
SCALE = 0.05
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def short_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    fractions: list[float] = []
    path = build_report(out, engine="direct", horizon_scale=SCALE, progress=fractions.append,
                        scenario_dir=SCENARIOS)
    return path, json.loads((out / "report.json").read_text()), fractions


def shortened(name: str, folder: Path) -> Path:
    """The scenario file with its stop time shortened and its controller parameters
    overridden exactly as the report does."""
    job = next(j for j in jobs(SCENARIOS) if j.name == name)
    text = job.path.read_text()
    for key, value in job.parameters.get("ctrl", {}).items():
        text = re.sub(rf"^{key}\s*=.*$\n", "", text, flags=re.M)
        text = text.replace("[components.ctrl.parameters]\n",
                            f"[components.ctrl.parameters]\n{key} = {json.dumps(value)}\n", 1)
    exp = tomllib.loads(text)["experiment"]
    stop = scaled_stop(float(exp.get("start", 0.0)), float(exp["stop"]), float(exp["step"]), SCALE)
    text, n = re.subn(r"^stop\s*=.*$", f"stop = {stop!r}", text, count=1, flags=re.M)
    assert n == 1
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


def same(a, b):
    """Metric dicts equal (``None`` for "not settled"; floats to round-off)."""
    assert a.keys() == b.keys()
    for target in a:
        assert a[target].keys() == b[target].keys(), target
        for m, v in a[target].items():
            w = b[target][m]
            if v is None or w is None:
                assert v is None and w is None, (target, m, v, w)
            else:
                assert v == pytest.approx(w, rel=1e-12, abs=1e-15), (target, m)


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, f"{path.name} is not a PNG"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_every_listed_figure_is_a_png(short_report):
    path, doc, _ = short_report
    md = path.read_text()
    images = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert len(images) >= 17                       # paper Figs. 3-16 and the Γ sweep
    assert sorted(images) == sorted(f["file"] for f in doc["figures"])
    for name in images:
        png = path.parent / name
        assert png.is_file(), name
        assert png.stat().st_size > 10_000, name
        width, height = png_size(png)
        assert width >= 500 and height >= 300, (name, width, height)
    for needed in ("fig03", "fig04", "fig05", "fig06", "fig07", "fig08", "fig09", "fig10",
                   "fig11", "fig12", "fig13", "fig14", "fig15", "fig16", "fig_gamma"):
        assert any(n.startswith(needed) for n in images), needed


def test_every_table_is_in_the_markdown(short_report):
    path, doc, _ = short_report
    md = path.read_text()
    for key in ("table1", "table3", "table3_disturbed", "table3_asymmetric", "l1_rows",
                "comparisons", "position", "lag", "xy_sequence", "constraints", "effort", "energy",
                "ringing", "chatter", "l1_condition", "gamma"):
        table = doc["tables"][key]
        assert f"### {table['title']}" in md, key
        assert table["rows"], key
    assert "## What we found" in md
    assert len(doc["claims"]) >= 8
    assert set(doc["runs"]) == {job.name for job in jobs(SCENARIOS)}
    assert all(r["stop"] < 31 * SCALE + 1e-9 or "xy" in n for n, r in doc["runs"].items())


def test_progress_rises_to_one(short_report):
    _, _, fractions = short_report
    assert fractions and fractions[-1] == 1.0
    assert all(0.0 <= f <= 1.0 for f in fractions)
    assert all(b >= a - 1e-12 for a, b in zip(fractions, fractions[1:]))


@pytest.mark.parametrize("name", ["single_link_blf", "single_link_l1", "rov_velocity_l1",
                                  "rov_velocity_blf_disturbed", "rov_position_blf"])
def test_report_metrics_are_those_of_l1fmu_run(short_report, tmp_path, name):
    _, doc, _ = short_report
    run = run_to_folder(shortened(name, tmp_path), tmp_path / "out", engine="direct")
    assert run.failure is None
    written = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert doc["runs"][name]["stop"] == pytest.approx(run.scenario.stop, abs=1e-12)
    same(doc["runs"][name]["metrics"], written)


def test_table_numbers_come_from_the_runs(short_report, tmp_path):
    """Table 1 and Table 3 cells are the scenarios' declared metrics."""
    _, doc, _ = short_report
    t1 = {r["key"]: r for r in doc["tables"]["table1"]["rows"]}
    for key in ("iae", "ietr", "rmse", "overshoot", "settling_time"):
        assert t1[key]["BLF (ours)"] == doc["runs"]["single_link_blf"]["metrics"]["phi"][key]
        assert t1[key]["L1 (ours)"] == doc["runs"]["single_link_l1"]["metrics"]["phi"][key]
    t3 = {r["axis"]: r for r in doc["tables"]["table3"]["rows"]}
    l1 = doc["runs"]["rov_velocity_l1"]["metrics"]
    blf = doc["runs"]["rov_velocity_blf"]["metrics"]
    for axis in ("u", "v", "w", "p", "q", "r"):
        assert t3[f"e_v {axis}"]["L1 IAE"] == l1[axis]["iae"]
        assert t3[f"e_v {axis}"]["BLF TR"] == blf[axis]["ietr"]
        assert t3[f"e_v {axis}"]["BLF overshoot %"] == blf[f"{axis} step"]["overshoot"]
    assert t3["total (Σ, as the paper)"]["BLF IAE"] == pytest.approx(
        sum(blf[a]["iae"] for a in ("u", "v", "w", "p", "q", "r")))
    assert t3["e_v u"]["BLF IAE (paper)"] == 3.4053      # Table 3 of the paper, as data
    effort = {r["scenario"]: r for r in doc["tables"]["effort"]["rows"]}
    m = doc["runs"]["rov_position_blf"]["metrics"]
    assert effort["rov_position_blf"]["peak force"] == pytest.approx(
        max(m[f"tau[{i}]"]["peak_abs"] for i in (1, 2, 3)), rel=1e-12)
    assert effort["rov_position_blf"]["energy moment"] == pytest.approx(
        sum(m[f"tau[{i}]"]["energy"] for i in (4, 5, 6)), rel=1e-12)
    cons = {r["scenario"]: r for r in doc["tables"]["constraints"]["rows"]}
    assert cons["rov_position_blf"]["e_v[2]"] == pytest.approx(
        m["barrier e_v[2]"]["barrier_usage"], rel=1e-12)
    assert all(r["violations"] == 0 for r in cons.values())
    cond = {r["configuration"]: r for r in doc["tables"]["l1_condition"]["rows"]}
    assert cond["single_link_l1"]["‖H(I−C)‖·L (worst ω)"] == pytest.approx(0.508, abs=0.01)
    assert all(r["holds (< 1)"] for r in cond.values())


def test_fmi_engine_gives_the_metrics_of_l1fmu_run(fmu_dir, tmp_path):
    """One experiment through the FMUs, as the report runs it, against ``run_to_folder``."""
    name = "single_link_blf"
    run = run_experiment(SCENARIOS / f"{name}.toml", engine="fmi", fmu_dir=fmu_dir,
                         horizon_scale=SCALE)
    ref = run_to_folder(shortened(name, tmp_path), tmp_path / "out", engine="fmi", fmu_dir=fmu_dir)
    assert ref.failure is None
    same(run.metrics, json.loads((tmp_path / "out" / "metrics.json").read_text()))
    assert run.extra["report barrier e_v[1]"]["barrier_usage"] < 1.0


def test_compared_runs_share_plant_reference_and_disturbance(short_report):
    """Every matched pair ran with the same plant (initial state included), reference and
    disturbance, and the BLF had no private initial offset; the asymmetric pairs are labelled."""
    _, doc, _ = short_report
    labelled = {r["comparison"]: r for r in doc["tables"]["comparisons"]["rows"]}
    assert len(labelled) == len(COMPARISONS)
    for label, blf, l1, matched in COMPARISONS:
        a, b = doc["runs"][blf]["conditions"], doc["runs"][l1]["conditions"]
        for key in ("plant", "reference", "disturbance", "start", "stop"):
            assert a[key] == b[key], (label, key)
        assert doc["runs"][l1]["controller"]["type"].startswith("l1"), label
        ctrl = doc["runs"][blf]["controller"]
        assert ctrl["type"].startswith("blf"), label
        offset = any(v != 0.0 for v in ctrl["parameters"]["e_x0"] + ctrl["parameters"]["dv0"])
        assert offset is not matched, label
        assert labelled[label]["start"].startswith("matched" if matched else "asymmetric")
    assert any(not c[3] for c in COMPARISONS) and any(c[3] for c in COMPARISONS)


REFERENCE = re.compile(r"(Figs?\.|Tables?|eq\.|Theorem) \d+(?:(?:[-–]|, )\d+)*")
NUMBER = re.compile(r"(?<![\w.])[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?(?![\w.])")


def _numbers(x):
    if isinstance(x, dict):
        for v in x.values():
            yield from _numbers(v)
    elif isinstance(x, list):
        for v in x:
            yield from _numbers(v)
    elif isinstance(x, (int, float)) and not isinstance(x, bool):
        yield float(x)


def unmatched_numbers(section: str, doc: dict) -> list[str]:
    """Numbers of a text that no value of ``doc`` rounds to (at the digits the text shows)."""
    import numpy as np

    pool = np.sort(np.array(list(_numbers(doc))))
    text = REFERENCE.sub(" ", section.replace("−", "-"))
    text = re.sub(r"(\d)-(?=\d)", r"\1 ", text).replace("(0)", "")
    missing = []
    for token in NUMBER.findall(text):
        x = float(token)
        mantissa = re.sub(r"e.*", "", token.lstrip("+-")).replace(".", "").lstrip("0")
        if x == 0.0:
            ok = bool(np.any(pool == 0.0))
        else:
            half = 0.5 * 10.0 ** (np.floor(np.log10(abs(x))) - max(1, len(mantissa)) + 1)
            lo, hi = np.searchsorted(pool, [x - half * 1.000001, x + half * 1.000001])
            ok = hi > lo
        if not ok:
            missing.append(token)
    return missing


def what_we_found(md: str) -> str:
    return md.split("## What we found", 1)[1].split("\n## ", 1)[0]


def test_every_number_in_what_we_found_is_in_report_json(short_report):
    path, doc, _ = short_report
    section = what_we_found(path.read_text())
    assert len(NUMBER.findall(section)) > 50
    assert unmatched_numbers(section, doc) == []
    assert unmatched_numbers(section + " rings at 1234.5678 Hz", doc) == ["1234.5678"]


def test_committed_report_numbers_are_in_its_json():
    folder = Path(__file__).resolve().parents[1] / "docs" / "report"
    doc = json.loads((folder / "report.json").read_text())
    section = what_we_found((folder / "report.md").read_text())
    assert unmatched_numbers(section, doc) == []
    assert doc["meta"]["horizon_scale"] == 1.0
