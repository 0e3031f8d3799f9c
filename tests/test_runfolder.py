"""The output folder of a run (issue 12, item 1): rows that read back exactly, a lock that
refuses a second run, run.json, and the recovery of a folder whose process was killed.

Killing real ``l1fmu run`` processes is tested in ``test_signals.py``; two runs at once in
``test_native.py``.
"""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from l1fmu.cli import main
from l1fmu.cosim.recording import Result
from l1fmu.cosim.scenario_toml import to_toml
from l1fmu.runfolder import (KILLED_REASON, PARTIAL, FolderInUse, ResultsStream, RunFolder,
                             csv_text, recover)
from l1fmu.runner import run_to_folder

doubles = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 5), st.integers(0, 4)), elements=doubles),
       arrays(np.float64, 5, elements=st.floats(-1e6, 1e6)))
def test_csv_rows_read_back_as_the_same_doubles(data, times):
    t = times[:len(data)]
    text = csv_text(t, data)
    rows = list(csv.reader(io.StringIO(text)))
    assert len(rows) == len(data) and text.endswith("\n")
    back = np.array([[float(v) for v in row] for row in rows]).reshape(len(data), -1)
    assert np.array_equal(back[:, 0], t)
    assert np.array_equal(back[:, 1:], data, equal_nan=True)
    for field, value in zip((row[0] for row in rows), t):
        # the time has as few digits as the shortest decimal that reads back (numpy's Dragon4)
        assert _digits(field) == _digits(np.format_float_scientific(value, unique=True)), field


def _digits(text: str) -> str:
    """The significant digits of a decimal number's text."""
    mantissa = text.lower().split("e")[0]
    return mantissa.replace("-", "").replace(".", "").strip("0") or "0"


def test_time_on_a_millisecond_grid_is_written_as_people_write_it():
    t = np.arange(4) * 0.01 * 3  # 0.03 * 3 = 0.09 and 0.06: no ...9999 tails
    text = csv_text(t, np.zeros((4, 1)))
    assert [line.split(",")[0] for line in text.splitlines()] == [repr(float(v)) for v in t]
    assert "99999" not in text and "00001" not in text


def _scenario_file(tmp_path, stop=0.05):
    data = {"title": "free decay", "experiment": {"start": 0.0, "stop": stop, "step": 0.01},
            "components": {"rov": {"type": "rov"}}, "connections": []}
    path = tmp_path / "s.toml"
    path.write_text(to_toml(data))
    return path


def test_a_second_run_into_a_folder_in_use_is_refused_at_once(tmp_path):
    scenario = _scenario_file(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    with RunFolder(out, scenario, engine="direct"):
        record = json.loads((out / "run.json").read_text())
        assert record["status"] == "running" and record["pid"] > 0
        with pytest.raises(FolderInUse,
                           match=rf"in use by another l1fmu run \(pid {record['pid']}"):
            RunFolder(out, scenario).__enter__()
        other = subprocess.run([sys.executable, "-m", "l1fmu.cli", "run", str(scenario), "--out",
                                str(out), "--engine", "direct"], capture_output=True, text=True)
        assert other.returncode == 2 and "Traceback" not in other.stderr
        assert other.stderr.startswith(f"error: --out {out} is in use by another l1fmu run")
        assert json.loads((out / "run.json").read_text())["pid"] == record["pid"]  # untouched
    report = run_to_folder(scenario, out, engine="direct")  # free again
    record = json.loads((out / "run.json").read_text())
    assert record["status"] == "done" and record["exit_code"] == 0 and record["reason"] is None
    assert record["rows"] == len(report.result.time) == 6 and record["last_time_s"] == 0.05


def test_run_json_describes_the_run(tmp_path):
    import hashlib

    scenario = _scenario_file(tmp_path)
    assert main(["run", str(scenario), "--out", str(tmp_path / "out"), "--engine", "direct"]) == 0
    record = json.loads((tmp_path / "out" / "run.json").read_text())
    assert record["scenario"] == str(scenario.resolve())
    assert record["scenario_sha256"] == hashlib.sha256(scenario.read_bytes()).hexdigest()
    assert record["engine"] == "direct" and record["title"] == "free decay"
    assert record["versions"]["numpy"] == np.__version__
    assert record["started"] < record["ended"] and record["wall_time_s"] >= 0
    assert not (tmp_path / "out" / PARTIAL).exists()


def test_a_failed_run_says_so_in_run_json(tmp_path):
    """A NaN initial state: the ROV's first step fails; the row at t = 0 is kept."""
    scenario = tmp_path / "bad.toml"
    scenario.write_text(to_toml({"experiment": {"start": 0.0, "stop": 0.05, "step": 0.01},
                                 "components": {"rov": {"type": "rov", "parameters": {
                                     "nu0": [1e300, 0, 0, 0, 0, 0]}}}}))
    assert main(["run", str(scenario), "--out", str(tmp_path / "out"), "--engine", "direct"]) == 1
    record = json.loads((tmp_path / "out" / "run.json").read_text())
    assert (record["status"], record["exit_code"]) == ("failed", 1)
    assert "component 'rov' failed" in record["reason"]
    with open(tmp_path / "out" / "results.csv") as f:
        assert len(list(csv.reader(f))) - 1 == record["rows"]


def test_a_signal_while_the_watchdog_starts_leaves_run_json_interrupted(tmp_path, monkeypatch):
    """SIGTERM raised (by the handler) while the watchdog process is being started: the run
    never began its ``with`` body, and run.json used to stay "running" with no watchdog to
    mend it (seen once under load)."""
    import signal

    from l1fmu import runfolder
    from l1fmu.interrupts import Interrupted

    def interrupted_start(folder, lock_fd):
        raise Interrupted(signal.SIGTERM)
    monkeypatch.setattr(runfolder, "_start_watchdog", interrupted_start)
    scenario = _scenario_file(tmp_path)
    with pytest.raises(Interrupted):
        with RunFolder(tmp_path, scenario):
            pytest.fail("the body must not run")
    record = json.loads((tmp_path / "run.json").read_text())
    assert (record["status"], record["exit_code"]) == ("interrupted", 143)
    monkeypatch.undo()
    with RunFolder(tmp_path, scenario):  # and the folder is free again
        pass


def test_a_new_run_replaces_the_previous_results_when_it_starts(tmp_path):
    scenario = _scenario_file(tmp_path)
    out = tmp_path / "out"
    run_to_folder(scenario, out, engine="direct")
    with RunFolder(out, scenario):
        assert not (out / "results.csv").exists() and not (out / "metrics.json").exists()


def _stream_rows(out, rows: int, cut: int):
    """A partial results file of ``rows`` rows, cut ``cut`` bytes before its end, and a
    run.json that still says running (as a killed run leaves them)."""
    result = Result(["a.x", "a.y"], np.arange(rows) * 0.1, np.arange(2.0 * rows).reshape(rows, 2))
    stream = ResultsStream(out)
    stream.update(result, force=True)
    stream._file.close()
    path = out / PARTIAL
    path.write_bytes(path.read_bytes()[:len(path.read_bytes()) - cut])
    (out / "run.json").write_text(json.dumps({"status": "running", "pid": 1}))
    return result


@pytest.mark.parametrize("cut", [0, 1, 5])
def test_recover_keeps_the_complete_rows_of_a_killed_run(tmp_path, cut):
    result = _stream_rows(tmp_path, 7, cut)
    assert recover(tmp_path)
    with open(tmp_path / "results.csv") as f:
        rows = list(csv.reader(f))
    kept = 7 if cut == 0 else 6  # a cut inside the last row drops it, never half of it
    assert rows[0] == ["time", "a.x", "a.y"] and len(rows) == kept + 1
    assert np.array_equal(np.array(rows[1:], dtype=float),
                          np.column_stack([result.time, result.data])[:kept])
    record = json.loads((tmp_path / "run.json").read_text())
    assert (record["status"], record["reason"], record["rows"]) == (
        "interrupted", KILLED_REASON, kept)
    assert record["last_time_s"] == result.time[kept - 1]
    assert json.loads((tmp_path / "metrics.json").read_text()) == {}
    assert not recover(tmp_path)  # once only: the run is no longer "running"


def test_recover_leaves_a_finished_run_alone(tmp_path):
    scenario = _scenario_file(tmp_path)
    run_to_folder(scenario, tmp_path / "out", engine="direct")
    before = {p.name: p.read_bytes() for p in (tmp_path / "out").iterdir()}
    assert not recover(tmp_path / "out")
    assert {p.name: p.read_bytes() for p in (tmp_path / "out").iterdir()} == before
