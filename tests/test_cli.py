"""The CLI's own behaviour: progress lines when stderr is not a terminal, a reader that goes
away (``l1fmu components | head``), and the success path of each command through ``cli.main``
against a second, independent path (the API, the other engine, the files it wrote)."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

import l1fmu.cli as cli
from l1fmu import components
from l1fmu.cli import Progress
from l1fmu.cosim.scenario import load_scenario
from l1fmu.cosim.scenario_toml import to_toml
from l1fmu.metrics.evaluate import evaluate
from l1fmu.runner import simulate

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

L1FMU = Path(sys.executable).with_name("l1fmu")


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_progress_off_a_terminal_is_one_line_every_interval(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(cli.time, "perf_counter", clock)
    stream = io.StringIO()
    progress = Progress("job", delay=2.0, stream=stream, interval=5.0)
    for k in range(101):  # a 10 s job, reported every 0.1 s
        clock.now = 100.0 + k * 0.1
        progress(k / 100)
    lines = stream.getvalue().splitlines()
    # silent for the first 2 s, then at 2 s, 7 s, and the end
    assert [line.split()[1] for line in lines] == ["20.0%", "70.0%", "100.0%"]
    assert all(line.startswith("job: ") and "\r" not in line for line in lines)
    assert "8.0 s left" in lines[0]


def test_progress_quiet_and_short_jobs_say_nothing(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(cli.time, "perf_counter", clock)
    quiet, short = io.StringIO(), io.StringIO()
    for stream, enabled, seconds in ((quiet, False, 10.0), (short, True, 1.5)):
        progress = Progress("job", stream=stream, enabled=enabled)
        for k in range(11):
            clock.now = 100.0 + k * seconds / 10
            progress(k / 10)
    assert quiet.getvalue() == "" and short.getvalue() == ""


def test_a_reader_that_goes_away_ends_the_command_quietly():
    proc = subprocess.Popen([str(L1FMU), "components", "-v"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    assert proc.stdout.readline().startswith(b"rov ")
    proc.stdout.close()  # as `head -1` does
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141, err  # 128 + SIGPIPE, as the shell reports
    assert "Traceback" not in err and "BrokenPipe" not in err


# ---- the success path of every command, through cli.main ------------------------------------
SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def _short(tmp_path: Path, name: str, stop: float) -> Path:
    """A shipped scenario cut to ``stop`` seconds, written beside the test's files."""
    data = tomllib.loads((SCENARIOS / f"{name}.toml").read_text(encoding="utf-8"))
    data["experiment"]["stop"] = stop
    path = tmp_path / f"{name}.toml"
    path.write_text(to_toml(data), encoding="utf-8")
    return path


def _csv(path: Path) -> tuple[list[str], np.ndarray]:
    with path.open() as fh:
        header = fh.readline().strip().split(",")
    return header, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def test_run_writes_what_the_in_process_simulation_gives_and_prints_its_metrics(tmp_path, capsys):
    path = _short(tmp_path, "single_link_blf", 2.0)
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--engine", "direct", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    scenario = load_scenario(path)
    result = simulate(scenario, "direct")  # the same run, by the API
    header, data = _csv(out / "results.csv")
    assert header == ["time", *result.columns]
    np.testing.assert_array_equal(data[:, 0], result.time)
    np.testing.assert_array_equal(data[:, 1:], result.data)
    assert data[-1, 0] == pytest.approx(2.0)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics == evaluate(scenario.metrics, result)
    for target, values in metrics.items():  # the summary table prints each metric
        row = next(line for line in printed.splitlines() if line.startswith(target + " "))
        for value in values.values():
            assert (f"{value:.5g}" if value is not None else "not settled") in row, row
    record = json.loads((out / "run.json").read_text())
    assert (record["status"], record["exit_code"], record["rows"]) == ("done", 0, len(data))
    assert f"wrote {out / 'results.csv'}" in printed


def test_run_through_fmus_gives_the_in_process_results(fmu_dir, tmp_path):
    path = _short(tmp_path, "rov_position_blf", 1.0)
    for engine in ("direct", "fmi"):
        assert cli.main(["run", str(path), "--engine", engine, "--fmu-dir", str(fmu_dir),
                         "--out", str(tmp_path / engine), "--quiet"]) == 0
    direct, fmi = _csv(tmp_path / "direct" / "results.csv"), _csv(tmp_path / "fmi" / "results.csv")
    assert direct[0] == fmi[0]
    np.testing.assert_allclose(fmi[1], direct[1], rtol=0, atol=1e-12)
    assert np.ptp(direct[1][:, 1:], axis=0).max() > 0  # the comparison sees signals that move


def test_components_lists_every_type_and_every_variable_with_its_unit(capsys):
    assert cli.main(["components"]) == 0
    listed = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in listed] == components.names()
    assert [line.split(None, 1)[1] for line in listed] == [
        components.get(n).summary for n in components.names()]
    assert cli.main(["components", "-v"]) == 0
    blocks: dict[str, list[str]] = {}
    for line in capsys.readouterr().out.splitlines():
        if not line.startswith(" "):
            blocks[line.split()[0]] = []
        else:
            blocks[list(blocks)[-1]].append(line.split(None, 2))
    assert list(blocks) == components.names()
    for name, rows in blocks.items():
        variables = components.get(name).VARIABLES
        assert [(r[0], r[1]) for r in rows] == [(v.causality, v.name) for v in variables]
        for row, var in zip(rows, variables):
            unit = var.unit if isinstance(var.unit, str) else ",".join(var.unit)
            assert f"[{unit}]" in row[2], row


def test_export_then_check_passes_and_check_fails_a_damaged_copy(tmp_path, capsys):
    assert cli.main(["export", "reference_1", "--out", str(tmp_path)]) == 0
    fmu = tmp_path / "l1fmu_reference_1.fmu"
    guid = ET.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml")).get("guid")
    assert capsys.readouterr().out.split() == [str(fmu), guid]
    assert cli.main(["check", str(fmu)]) == 0
    assert capsys.readouterr().out.strip() == f"{fmu}: ok (FMI 2.0)"  # no warning, no note
    damaged = tmp_path / "damaged.fmu"
    damaged.write_bytes(fmu.read_bytes()[: fmu.stat().st_size // 2])
    assert cli.main(["check", str(fmu), str(damaged)]) == 1
    printed = capsys.readouterr().out
    assert f"{fmu}: ok (FMI 2.0)" in printed and f"{damaged}: " in printed
    assert f"{damaged}: ok" not in printed


def test_ssp_writes_the_scenario_components_and_connections(fmu_dir, tmp_path):
    path = _short(tmp_path, "rov_position_blf", 1.0)
    package = tmp_path / "task.ssp"
    assert cli.main(["ssp", str(path), "-o", str(package), "--fmu-dir", str(fmu_dir)]) == 0
    scenario = load_scenario(path)
    with zipfile.ZipFile(package) as zf:
        ssd = ET.fromstring(zf.read("SystemStructure.ssd"))
        names = set(zf.namelist())
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription"}
    elements = {c.get("name"): c.get("source") for c in ssd.iterfind(".//ssd:Component", ns)}
    assert set(elements) == set(scenario.components)
    assert all(source in names for source in elements.values())
    wired = {(c.get("startElement"), c.get("endElement"))
             for c in ssd.iterfind(".//ssd:Connection", ns)}
    assert wired == {(a, b) for a, _, b, _ in scenario.connections}


# ---- the other paths of the commands ------------------------------------------------------------
class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_on_a_terminal_redraws_one_bar_and_ends_it(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(cli.time, "perf_counter", clock)
    stream = _Terminal()
    progress = Progress("job", delay=0.0, stream=stream)
    for k in (0, 1, 2):
        clock.now = 100.0 + k
        progress(k / 4)
    progress.end_line()                    # cut short at 50 %: the next message starts afresh
    text = stream.getvalue()
    frames = text.split("\r")[1:]
    assert len(frames) == 3 and text.endswith("\n") and text.count("\n") == 1
    assert frames[-1].startswith(f"job [{'#' * 15}{'.' * 15}]  50.0%")
    assert "2.0 s left" in frames[-1]      # 2 s for the first half: 2 s for the second


def test_the_interrupt_line_says_where_the_results_are(tmp_path):
    import signal
    from types import SimpleNamespace

    from l1fmu.interrupts import Interrupted

    exc = Interrupted(signal.SIGTERM, SimpleNamespace(time=np.array([0.0, 0.1, 0.2])),
                      0.1 + 0.1)            # the master's step boundary, rounded otherwise
    exc.saved = tmp_path / "results.csv"
    assert cli.interrupt_message(exc).endswith(
        f" at t = 0.2 s; results up to then are in {exc.saved}")
    exc.t = 0.25
    assert cli.interrupt_message(exc).endswith(
        f" at t = 0.25 s; results up to t = 0.2 s are in {exc.saved}")
    nothing = Interrupted(signal.SIGINT)
    nothing.note = "before the first communication point"
    assert cli.interrupt_message(nothing).endswith(" before the first communication point")


def test_a_run_that_fails_says_why_and_where_the_results_up_to_then_are(tmp_path, capsys):
    """A reference that overflows: 1e308 (1 + sin(ωt)) exceeds the largest double (1.797e308)
    once sin(ωt) > 0.797; with ω = 300 rad/s sin(0.9) = 0.783 at 3 ms, sin(1.2) = 0.932 at 4 ms,
    so the step to 4 ms fails and the results up to 3 ms stay."""
    path = tmp_path / "overflow.toml"
    path.write_text('[experiment]\nstart = 0.0\nstop = 0.01\nstep = 0.001\n\n'
                    '[components.ref]\ntype = "reference_1"\n[components.ref.parameters]\n'
                    'offset = [1e308]\namplitude = [1e308]\nfrequency = [300.0]\n',
                    encoding="utf-8")
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--engine", "direct", "--out", str(out), "-q"]) == 1
    err = capsys.readouterr().err.splitlines()
    header, data = _csv(out / "results.csv")
    assert data[-1, 0] == pytest.approx(0.003) and np.isfinite(data).all()
    assert err[0].startswith("error: ") and "ref" in err[0]
    assert err[-1] == f"results up to t = 0.003 s are in {out / 'results.csv'}"
