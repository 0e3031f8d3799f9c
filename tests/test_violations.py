"""Barrier violations are never silent: the controller logs them, ``l1fmu run`` ends with its
own exit code and a summary line, metrics.json and run.json record them, sweeps fail the run.

The run: the ROV position task (Table 2, which starts inside the barriers), with a surge force
of 5e4 N added at t = 1 s. That is ten times what σ̂ may absorb (|σ̂| ≤ 5000 N), so the
velocity error e_v[1] leaves its barrier Δe_v = 0.9 m/s some 15 ms later. Every expectation
about when and where is read from the recorded signals, not from the controller's record.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from l1fmu.cli import main
from l1fmu.cosim.master import SimulationFailed
from l1fmu.cosim.scenario import parse_scenario
from l1fmu.cosim.scenario_toml import to_toml
from l1fmu.runner import simulate
from l1fmu.sweep.worker import execute

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
DELTA_EX, DELTA_EV = 1.1, 0.9
STOP = 1.5


def _pushed(on_violation: str | None = None) -> dict:
    data = tomllib.loads((ROOT / "scenarios" / "rov_position_blf.toml").read_text())
    data["experiment"]["stop"] = STOP
    data["metrics"] = [m for m in data["metrics"] if m["name"] == "x"]
    data["record"] = {"variables": ["ctrl.e_x", "ctrl.e_v"]}
    data["events"] = [{"time": 1.0, "variable": "rov.tau_d[1]", "action": "bias", "value": 5e4}]
    if on_violation is not None:
        data["components"]["ctrl"]["parameters"]["on_violation"] = on_violation
    return data


def _write(tmp_path: Path, data: dict) -> Path:
    path = tmp_path / "pushed.toml"
    path.write_text(to_toml(data))
    return path


def _outside(rows: dict) -> np.ndarray:
    """Per recorded row: whether some |e_x,i| ≥ Δe_x or |e_v,i| ≥ Δe_v."""
    e_x = np.column_stack([rows[f"ctrl.e_x[{i}]"] for i in range(1, 7)])
    e_v = np.column_stack([rows[f"ctrl.e_v[{i}]"] for i in range(1, 7)])
    return (np.abs(e_x) >= DELTA_EX).any(axis=1) | (np.abs(e_v) >= DELTA_EV).any(axis=1)


def _csv(path: Path) -> dict:
    table = np.genfromtxt(path, delimiter=",", names=True, deletechars="")
    return {name: table[name] for name in table.dtype.names}


def _first_from_signals(rows: dict) -> tuple[float, str, float]:
    """Time, bound and |e| of the first violation, from the recorded signals alone."""
    k = int(np.argmax(_outside(rows)))
    worst = max(((abs(rows[f"ctrl.e_{w}[{i}]"][k]) / d, f"e_{w}[{i}]")
                 for w, d in (("x", DELTA_EX), ("v", DELTA_EV)) for i in range(1, 7)))
    return float(rows["time"][k]), worst[1], abs(float(rows[f"ctrl.{worst[1]}"][k]))


def test_stop_by_default_exit_code_summary_and_records(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["run", str(_write(tmp_path, _pushed())), "--out", str(out), "--engine", "direct",
                 "--quiet"])
    err = capsys.readouterr().err
    assert code == 3
    rows = _csv(out / "results.csv")
    outside = _outside(rows)
    t_first, bound, error = _first_from_signals(rows)
    assert 1.0 < t_first < 1.1 and bound == "e_v[1]"
    # the run stopped at the violated point: it is the last row, and the only one outside
    assert rows["time"][-1] == pytest.approx(t_first) and outside.sum() == 1 and outside[-1]
    line = next(ln for ln in err.splitlines() if ln.startswith("violated: "))
    assert line == (f"violated: ctrl: barrier constraints violated at 1 of {int(STOP * 1000)} "
                    f"communication points, first at t = {t_first:.6g} s: |e_v[1]| = {error:.6g} "
                    f">= delta_ev[1] = 0.9; the run stopped there (on_violation = \"stop\")")
    record = json.loads((out / "metrics.json").read_text())["violations"]["ctrl"]
    assert record["count"] == 1 and record["on_violation"] == "stop"
    assert record["first"]["time"] == pytest.approx(t_first, abs=1e-12)
    assert record["first"]["bound"] == "e_v[1]" and record["first"]["limit"] == DELTA_EV
    assert record["first"]["error"] == pytest.approx(error, rel=1e-12)
    run = json.loads((out / "run.json").read_text())
    assert run["status"] == "violated" and run["exit_code"] == 3 and "e_v[1]" in run["reason"]


def test_continue_runs_to_the_end_and_still_says_it_violated(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["run", str(_write(tmp_path, _pushed("continue"))), "--out", str(out),
                 "--engine", "direct", "--quiet"])
    captured = capsys.readouterr()
    assert code == 3
    rows = _csv(out / "results.csv")
    assert rows["time"][-1] == pytest.approx(STOP)
    outside = _outside(rows)
    t_first, _, _ = _first_from_signals(rows)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["x"]["iae"] > 0                      # the run's metrics are there
    record = metrics["violations"]["ctrl"]
    assert record["count"] == outside.sum() > 100       # every violated point is counted
    assert record["first"]["time"] == pytest.approx(t_first, abs=1e-12)
    assert f"violated at {outside.sum()} of 1500 communication points" in captured.err
    assert "the run went on (on_violation = \"continue\")" in captured.err
    assert "iae" in captured.out                        # the metrics are printed as usual
    assert json.loads((out / "run.json").read_text())["status"] == "violated"


def test_through_fmus_the_fmu_logs_the_violation_with_status_error(fmu_dir):
    """The native data plane hands the violating step to the Python side, which logs it through
    the FMI logger (status Error); the step after it is refused (fmi2Error)."""
    scenario = parse_scenario(_pushed())
    with pytest.raises(SimulationFailed) as info:
        simulate(scenario, "fmi", fmu_dir)
    err = info.value.error
    rows = {"time": info.value.result.time,
            **{c: info.value.result[c] for c in info.value.result.columns}}
    t_first, bound, error = _first_from_signals(rows)
    assert err.component == "ctrl" and err.call == "fmi2DoStep" and err.status == "fmi2Error"
    assert err.time == pytest.approx(t_first)
    assert (f"[Error] logStatusError: blf_6dof: barrier constraint violated at "
            f"t = {t_first:.9g} s: |e_v[1]| = {error:.6g} >= delta_ev[1] = 0.9") in err.detail


def test_a_violating_sweep_run_is_a_failed_run_with_its_reason(tmp_path):
    """Both policies: the run is failed, the reason names the bound (sweep worker, in-process)."""
    for policy in ("stop", "continue"):
        text = to_toml(_pushed(policy))
        record = execute({"id": policy, "index": 0, "parameters": {}, "text": text,
                          "source": "pushed.toml", "base_dir": str(tmp_path), "engine": "direct",
                          "fmus": {}, "fmu_dir": None, "timeout": None, "reuse": False,
                          "sweep": "t"})
        assert record["status"] == "failed" and record["error_type"] == "BarrierViolation"
        assert "first at t = 1.0" in record["error"] and "|e_v[1]|" in record["error"]
        assert record["metrics"] == {}
