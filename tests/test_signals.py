"""SIGINT and SIGTERM never crash an l1fmu command (issue 10, item 3 "Signals").

Real processes: ``l1fmu run`` (FMU engine) on a 1000 s version of the Fig. 12-13 scenario, and
``l1fmu export``, each sent one signal, then checked: exit code exactly 130 (SIGINT) or 143
(SIGTERM), no traceback, one "interrupted by ..." line; results.csv (when the run had reached
its first communication point) with complete rows on the decimated grid, ending at the step
boundary the message names and equal to an uninterrupted reference run on the common times;
no FMU extraction folder (nor any other l1fmu temporary folder) left in TMPDIR; no half-written
file (``*.tmp``) left in the output folders.

When the signals are sent (seeded random, from ``SEED``): counted from the moment the process
has installed its handlers, read from ``/proc/<pid>/status`` (before the console script reaches
``l1fmu.cli.main``, some 0.1-0.3 s after exec, no Python program can handle SIGTERM), or from an
event seen from outside (the first FMU extraction folder in TMPDIR, the first ``.fmu.tmp``).
The long scenario cannot finish before any of these times on any plausible machine.

In-process tests cover what a process test only hits by chance: a signal inside a slave call
stops the master at the next step boundary, one during closing does not keep a slave open, and
one during FMU extraction or instantiation, or while an FMU file is written, leaves nothing.
"""

from __future__ import annotations

import csv
import json
import os
import random
import re
import signal
import subprocess
import sys
import time
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest

import l1fmu.cosim.fmu as fmu_module
from l1fmu.cli import main
from l1fmu.cosim.fmu import EXTRACT_PREFIX, FmuSlave
from l1fmu.cosim.master import Master
from l1fmu.cosim.recording import Recording
from l1fmu.interrupts import SIGNALS, Interrupted, handle_signal
from l1fmu import components
from l1fmu.cosim.scenario import load_scenario
from l1fmu.cosim.scenario_toml import to_toml
from l1fmu.cosim.slave import Port, Slave
from l1fmu.runfolder import ResultsStream
from l1fmu.runner import run_to_folder

ROOT = Path(__file__).resolve().parents[1]
L1FMU = Path(sys.executable).with_name("l1fmu")
SEED = 20250310
STOP = 1000.0         # s: far beyond any signal time (the run takes minutes)
REF_STOP = 4.0        # s: the uninterrupted reference run
TIMEOUT = 30.0        # s: for a process to reach an event or to exit after the signal
SIGNAL_NAMES = {signal.SIGINT: "SIGINT", signal.SIGTERM: "SIGTERM"}
WITH_RESULTS = re.compile(r"^interrupted by (SIGINT|SIGTERM) at t = (\S+) s; "
                          r"results up to (?:then|t = (\S+) s) are in (.+)$")
NO_RESULTS = re.compile(r"^interrupted by (SIGINT|SIGTERM) before the first communication "
                        r"point; no results written$")


# ---- fixtures -------------------------------------------------------------------------------
def _scenario(stop: float) -> dict:
    data = tomllib.loads((ROOT / "scenarios" / "rov_xy_sequence_blf.toml").read_text())
    data["experiment"]["stop"] = stop
    data["metrics"] = data["metrics"][:1]  # one metric: small full-rate buffers for 1000 s
    return data


@pytest.fixture(scope="module")
def long_run(tmp_path_factory, fmu_dir):
    """The long scenario file, its experiment, and the reference run's header and rows."""
    folder = tmp_path_factory.mktemp("signals")
    data = _scenario(STOP)
    path = folder / "long.toml"
    path.write_text(to_toml(data))
    ref = folder / "ref.toml"
    ref.write_text(to_toml(_scenario(REF_STOP)))
    tmp = folder / "ref_tmp"
    tmp.mkdir()
    proc = subprocess.run([str(L1FMU), "run", str(ref), "--out", str(folder / "ref_out"),
                           "--fmu-dir", str(fmu_dir)], capture_output=True, text=True, check=False,
                          env={**os.environ, "TMPDIR": str(tmp)}, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert list(tmp.iterdir()) == []  # an uninterrupted run leaves nothing either
    header, rows = _read_csv(folder / "ref_out" / "results.csv")
    return {"path": path, "start": data["experiment"]["start"], "stop": STOP,
            "step": data["experiment"]["step"], "decimation": data["record"]["decimation"],
            "header": header, "rows": rows, "fmu_dir": fmu_dir, "folder": folder}


@pytest.fixture
def handlers():
    """l1fmu's handler for SIGINT and SIGTERM in this process (as ``l1fmu.cli.main`` installs
    it), the previous ones restored afterwards."""
    previous = {s: signal.getsignal(s) for s in SIGNAL_NAMES}
    SIGNALS.reset()
    for s in SIGNAL_NAMES:
        signal.signal(s, handle_signal)
    yield
    for s, h in previous.items():
        signal.signal(s, h)
    SIGNALS.reset()


def _send_to_self(signum: int) -> None:
    """A real signal to this process, only while l1fmu's handler would take it (a test that
    fails must not kill pytest)."""
    assert signal.getsignal(signum) is handle_signal, "l1fmu's handler is not installed"
    os.kill(os.getpid(), signum)


# ---- process helpers ------------------------------------------------------------------------
def _caught(pid: int) -> set[int]:
    """Signals the process has a handler for (the kernel's SigCgt mask)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            mask = int(line.split()[1], 16)
            return {n for n in range(1, 65) if mask & (1 << (n - 1))}
    return set()


def _wait_until(proc: subprocess.Popen, ready, what: str) -> None:
    """Poll ``ready()`` every 0.5 ms; fail if the process ends first or it takes too long."""
    t0 = time.monotonic()
    while not ready():
        if proc.poll() is not None:
            _, err = proc.communicate()
            pytest.fail(f"the process ended (code {proc.returncode}) before {what}:\n{err}")
        if time.monotonic() - t0 > TIMEOUT:
            proc.kill()
            proc.communicate()
            pytest.fail(f"no {what} within {TIMEOUT} s")
        time.sleep(0.0005)


def _handlers_installed(proc: subprocess.Popen) -> None:
    def ready() -> bool:
        try:
            return {signal.SIGINT, signal.SIGTERM} <= _caught(proc.pid)
        except OSError:
            return False
    _wait_until(proc, ready, "the SIGINT and SIGTERM handlers")


def _appears(proc, folder: Path, match, what: str) -> None:
    _wait_until(proc, lambda: any(match(p.name) for p in folder.iterdir()), what)


def _start(args: list[str], tmp: Path) -> subprocess.Popen:
    return subprocess.Popen([str(L1FMU), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "TMPDIR": str(tmp)})


def _deliver(proc: subprocess.Popen, signum: int) -> tuple[int, str]:
    assert proc.poll() is None, "the process ended before the signal"
    proc.send_signal(signum)
    try:
        _, err = proc.communicate(timeout=TIMEOUT)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        pytest.fail(f"no exit within {TIMEOUT} s of {SIGNAL_NAMES[signum]}:\n{err}")
    return proc.returncode, err


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = list(reader)
    for i, row in enumerate(rows):
        assert len(row) == len(header), f"{path}: row {i + 1}: {len(row)} of {len(header)} fields"
    values = np.array([[float(v) for v in row] for row in rows])
    return header, values.reshape(len(rows), len(header))


def _interrupt_line(err: str, signum: int) -> str:
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    said = [line for line in lines if line.startswith("interrupted")]
    assert len(said) == 1 and lines[-1] == said[0], err
    assert said[0].startswith(f"interrupted by {SIGNAL_NAMES[signum]}"), err
    return said[0]


def _leftovers(tmp: Path) -> list[str]:
    """What is left in TMPDIR (the compiler of the FMUs' native layer keeps its own temporary
    files in the export's folder, so a signal that cuts it short leaves none here either)."""
    return sorted(p.name for p in tmp.iterdir())


def _check_fmu_folder(folder: Path) -> None:
    """No half-written FMU: no .tmp, and every .fmu is a complete archive."""
    assert not [p.name for p in folder.glob("*.tmp")]
    for fmu in folder.glob("*.fmu"):
        with zipfile.ZipFile(fmu) as zf:
            assert zf.testzip() is None and "modelDescription.xml" in zf.namelist(), fmu


def _check_run(code: int, err: str, signum: int, out: Path, tmp: Path,
               run: dict) -> float | None:
    """Every check of one interrupted run; the time of its last result row (None: no results)."""
    assert code == 128 + signum, f"exit code {code} after {SIGNAL_NAMES[signum]}:\n{err}"
    line = _interrupt_line(err, signum)
    assert _leftovers(tmp) == []
    assert not list(out.glob("*.tmp"))  # no half-written results.csv or metrics.json
    assert not (out / "results.csv.partial").exists()
    if (out / "run.json").exists():  # the run had taken its folder
        record = json.loads((out / "run.json").read_text())
        assert (record["status"], record["exit_code"]) == ("interrupted", code)
        assert record["reason"] == f"interrupted by {SIGNAL_NAMES[signum]}"
    if NO_RESULTS.match(line):
        assert not (out / "results.csv").exists() and not (out / "metrics.json").exists()
        return None
    assert (out / "run.json").exists()
    match = WITH_RESULTS.match(line)
    assert match, line
    assert Path(match.group(4)) == out / "results.csv"
    header, rows = _read_csv(out / "results.csv")
    assert header == run["header"]
    assert len(rows) >= 1 and np.isfinite(rows).all()
    t = rows[:, 0]
    h, dec = run["step"], run["decimation"]
    grid = run["start"] + np.arange(len(t)) * dec * h
    assert np.allclose(t, grid, rtol=0.0, atol=1e-9)       # increasing, on the recorded grid
    assert run["start"] <= t[-1] <= run["stop"]
    assert abs(t[-1] / h - round(t[-1] / h)) * h <= 1e-9  # a communication point
    at = float(match.group(2))
    upto = float(match.group(3)) if match.group(3) is not None else at
    assert abs(upto - t[-1]) <= 1e-9
    assert abs(at / h - round(at / h)) * h <= 1e-9 and t[-1] - 1e-9 <= at < t[-1] + dec * h
    common = min(len(rows), len(run["rows"]))
    assert np.array_equal(rows[:common], run["rows"][:common])  # the run's own values
    assert json.loads((out / "metrics.json").read_text()) == {}  # no metrics of a cut horizon
    return float(t[-1])


# ---- l1fmu run, real processes --------------------------------------------------------------
# phase: (deliveries, when). Signals alternate SIGINT, SIGTERM.
RUN_PHASES = {
    # right after the handlers: imports, scenario loading, FMU check
    "start": (4, "handlers + U(0, 0.4) s"),
    # during FMU extraction, instantiation, initialisation
    "extract": (6, "first l1fmu-fmu- folder + U(0, 0.15) s"),
    # while stepping (after the first streamed rows: on a loaded machine the start alone can
    # take over 3 s, and a fixed delay then missed the stepping in every delivery)
    "run": (4, "first streamed rows + U(0, 1.0) s"),
}


@pytest.mark.parametrize("phase", list(RUN_PHASES))
def test_run_interrupted(phase, long_run, tmp_path):
    rng = random.Random(f"{SEED}-{phase}")
    count, _ = RUN_PHASES[phase]
    outcomes = []
    for i in range(count):
        signum = (signal.SIGINT, signal.SIGTERM)[i % 2]
        tmp, out = tmp_path / f"tmp{i}", tmp_path / f"out{i}"
        tmp.mkdir()
        proc = _start(["run", str(long_run["path"]), "--out", str(out),
                       "--fmu-dir", str(long_run["fmu_dir"])], tmp)
        _handlers_installed(proc)
        if phase == "start":
            time.sleep(rng.uniform(0.0, 0.4))
        elif phase == "extract":
            _appears(proc, tmp, lambda n: n.startswith(EXTRACT_PREFIX), "an FMU extraction folder")
            time.sleep(rng.uniform(0.0, 0.15))
        else:
            _wait_until(proc, lambda: _streamed_rows(out) > 0, "the first streamed rows")
            time.sleep(rng.uniform(0.0, 1.0))
        code, err = _deliver(proc, signum)
        outcomes.append((SIGNAL_NAMES[signum], code,
                         _check_run(code, err, signum, out, tmp, long_run)))
    print(f"{phase}: {outcomes}")
    if phase == "run":  # every delivery came while stepping: each run kept its rows
        assert all(last is not None for *_, last in outcomes), outcomes


def _streamed_rows(out: Path) -> int:
    try:
        return max(0, (out / "results.csv.partial").read_bytes().count(b"\n") - 1)
    except OSError:
        return 0


def _run_json(out: Path, proc: subprocess.Popen | None = None) -> dict:
    """run.json once it no longer says "running" (the watchdog completes it after a kill)."""
    t0 = time.monotonic()
    while True:
        record = json.loads((out / "run.json").read_text())
        if record["status"] != "running" or time.monotonic() - t0 > TIMEOUT:
            return record
        time.sleep(0.01)


KILLS = 5


def test_run_killed_keeps_its_streamed_results_and_says_so(long_run, tmp_path):
    """SIGKILL at random moments of a long run through FMUs, once rows have been streamed:
    results.csv holds complete rows on the grid, equal to the reference run; run.json says
    interrupted; the watchdog removed the FMU extraction folders."""
    rng = random.Random(f"{SEED}-kill")
    for i in range(KILLS):
        tmp, out = tmp_path / f"tmp{i}", tmp_path / f"out{i}"
        tmp.mkdir()
        proc = _start(["run", str(long_run["path"]), "--out", str(out),
                       "--fmu-dir", str(long_run["fmu_dir"])], tmp)
        _wait_until(proc, lambda: _streamed_rows(out) > 0, "the first streamed rows")
        time.sleep(rng.uniform(0.0, 2.0))
        proc.kill()
        proc.communicate()
        record = _run_json(out)
        assert (record["status"], record["exit_code"]) == ("interrupted", None), record
        assert "without finishing" in record["reason"]
        header, rows = _read_csv(out / "results.csv")
        assert header == long_run["header"] and len(rows) == record["rows"] >= 1
        assert rows[-1, 0] == record["last_time_s"]
        grid = long_run["start"] + np.arange(len(rows)) * long_run["decimation"] * long_run["step"]
        assert np.allclose(rows[:, 0], grid, rtol=0.0, atol=1e-9)
        common = min(len(rows), len(long_run["rows"]))
        assert np.array_equal(rows[:common], long_run["rows"][:common])
        assert json.loads((out / "metrics.json").read_text()) == {}
        assert not (out / "results.csv.partial").exists()
        assert _leftovers(tmp) == []


def test_leftovers_of_a_run_killed_with_its_watchdog_are_removed_by_the_next_start(long_run,
                                                                                   tmp_path):
    """Kill the run and its watchdog: the extraction folders stay, until any l1fmu command
    starts; a folder in use by a live run is not touched."""
    tmp, out = tmp_path / "tmp", tmp_path / "out"
    tmp.mkdir()
    proc = _start(["run", str(long_run["path"]), "--out", str(out),
                   "--fmu-dir", str(long_run["fmu_dir"])], tmp)
    _wait_until(proc, lambda: _streamed_rows(out) > 0, "the first streamed rows")
    children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()
    watchdogs = [int(c) for c in children
                 if b"l1fmu.watchdog" in Path(f"/proc/{c}/cmdline").read_bytes()]
    assert len(watchdogs) == 1
    os.kill(watchdogs[0], signal.SIGKILL)
    proc.kill()
    proc.communicate()
    left = _leftovers(tmp)
    assert len(left) == 3 and all(n.startswith(EXTRACT_PREFIX) for n in left)
    live = _start(["run", str(long_run["path"]), "--out", str(tmp_path / "live"),
                   "--fmu-dir", str(long_run["fmu_dir"])], tmp)
    _wait_until(live, lambda: _streamed_rows(tmp_path / "live") > 0, "the live run's rows")
    in_use = set(_leftovers(tmp))
    assert len(in_use) == 3 and not in_use & set(left)  # the leftovers are gone
    assert subprocess.run([str(L1FMU), "components"], capture_output=True,
                          env={**os.environ, "TMPDIR": str(tmp)}).returncode == 0
    assert set(_leftovers(tmp)) == in_use  # the live run's folders stay
    code, _ = _deliver(live, signal.SIGTERM)
    assert code == 143 and _leftovers(tmp) == []


@pytest.mark.parametrize("trigger", ["export folder", "first .fmu.tmp"])
def test_run_interrupted_while_exporting_missing_fmus(trigger, long_run, tmp_path):
    """``l1fmu run`` with an empty --fmu-dir exports the scenario's three FMUs first."""
    rng = random.Random(f"{SEED}-run-export-{trigger}")
    signum = signal.SIGINT if trigger == "export folder" else signal.SIGTERM
    tmp, out, fmus = tmp_path / "tmp", tmp_path / "out", tmp_path / "fmus"
    tmp.mkdir()
    fmus.mkdir()
    proc = _start(["run", str(long_run["path"]), "--out", str(out), "--fmu-dir", str(fmus)], tmp)
    _handlers_installed(proc)
    if trigger == "export folder":
        _appears(proc, tmp, lambda n: n.startswith("l1fmu-export-"), "the export folder")
        time.sleep(rng.uniform(0.0, 0.3))
    else:
        _appears(proc, fmus, lambda n: n.endswith(".fmu.tmp"), "an FMU being written")
    code, err = _deliver(proc, signum)
    assert _check_run(code, err, signum, out, tmp, long_run) is None
    _check_fmu_folder(fmus)


# ---- l1fmu export, real processes -----------------------------------------------------------
@pytest.mark.parametrize("trigger", ["start", "compiling", "writing", "written"])
def test_export_interrupted(trigger, tmp_path):
    rng = random.Random(f"{SEED}-export-{trigger}")
    signum = signal.SIGTERM if trigger in ("start", "writing") else signal.SIGINT
    tmp, out = tmp_path / "tmp", tmp_path / "fmus"
    tmp.mkdir()
    out.mkdir()
    proc = _start(["export", "--out", str(out)], tmp)
    _handlers_installed(proc)
    if trigger == "start":
        time.sleep(rng.uniform(0.0, 0.15))
    elif trigger == "compiling":
        _appears(proc, tmp, lambda n: n.startswith("l1fmu-export-"), "the export folder")
        time.sleep(rng.uniform(0.0, 0.2))
    elif trigger == "writing":
        _appears(proc, out, lambda n: n.endswith(".fmu.tmp"), "an FMU being written")
    else:
        _appears(proc, out, lambda n: n.endswith(".fmu"), "a written FMU")
        time.sleep(rng.uniform(0.0, 0.1))
    code, err = _deliver(proc, signum)
    assert code == 128 + signum, f"exit code {code}:\n{err}"
    assert _interrupt_line(err, signum) == f"interrupted by {SIGNAL_NAMES[signum]}"
    assert _leftovers(tmp) == []
    _check_fmu_folder(out)
    if trigger in ("writing", "written"):
        assert len(list(out.glob("*.fmu"))) < 10  # the export was cut short, not finished


# ---- l1fmu sweep, real processes ------------------------------------------------------------
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_sweep_interrupted_while_the_workers_run(signum, long_run, tmp_path):
    """Two local worker processes run 1000 s runs when the client gets the signal: the runs
    stop, the workers close their FMU instances and exit, nothing is left in TMPDIR (Dask's
    scratch folder is an l1fmu temporary folder, removed with the cluster)."""
    rng = random.Random(f"{SEED}-sweep-{signum}")
    tmp, out = tmp_path / "tmp", tmp_path / "out"
    tmp.mkdir()
    proc = _start(["sweep", str(long_run["path"]), "--vary", "ctrl.k_x[1]=0.4,0.5,0.6",
                   "--workers", "2", "--out", str(out), "--fmu-dir", str(long_run["fmu_dir"]),
                   "--no-plots"], tmp)
    _handlers_installed(proc)
    _appears(proc, tmp, lambda n: n.startswith(EXTRACT_PREFIX), "a worker's FMU extraction")
    time.sleep(rng.uniform(0.0, 0.5))
    code, err = _deliver(proc, signum)
    assert code == 128 + signum, f"exit code {code}:\n{err}"
    assert _interrupt_line(err, signum) == (f"interrupted by {SIGNAL_NAMES[signum]} after 0 of 3 "
                                            f"runs; their records are in {out / 'runs.jsonl'}")
    assert "still alive" not in err  # no worker had to be killed
    assert _leftovers(tmp) == []  # Dask's scratch folder too
    runs = out / "runs.jsonl"  # written at the first finished run: none finished here
    assert not runs.exists() or runs.read_text() == ""
    assert json.loads((out / "sweep.json").read_text())["runs"] == 3


# ---- in process -----------------------------------------------------------------------------
class Counter(Slave):
    """y = number of steps taken; sends a signal to this process inside a chosen call."""

    def __init__(self, name: str, signal_at_step: int | None = None, signal_on_close=False):
        self.name = name
        self.ports = {"y": Port("y", 0, "Real", "output", "continuous", "", 0.0)}
        self.groups = {}
        self.steps = self.closed = 0
        self.signal_at_step, self.signal_on_close = signal_at_step, signal_on_close

    def set_start(self, values): pass
    def enter_initialization(self, t0, stop): pass
    def exit_initialization(self): pass
    def set_real(self, vrs, values): pass

    def get_real(self, vrs):
        return np.full(len(vrs), float(self.steps))

    def do_step(self, t, h):
        if self.steps == self.signal_at_step:
            _send_to_self(signal.SIGTERM)  # the handler runs here, inside the slave call
        self.steps += 1

    def close(self):
        self.closed += 1
        if self.signal_on_close and self.closed == 1:
            _send_to_self(signal.SIGINT)


@pytest.mark.parametrize("decimation", [1, 3])
def test_signal_inside_a_step_stops_the_master_at_the_next_step_boundary(handlers, decimation):
    first, second = Counter("a", signal_at_step=7), Counter("b")
    rec = Recording({0: np.array([0]), 1: np.array([0])}, ["a.y", "b.y"], decimation=decimation)
    master = Master([first, second], [], 0.0, 1.0, 0.01, recording=rec)
    with pytest.raises(Interrupted) as info:
        master.run()
    exc = info.value
    assert exc.signum == signal.SIGTERM and exc.exit_code == 143
    assert first.steps == second.steps == 8  # "b" finished the step in which "a" got it
    assert first.closed == second.closed == 1
    assert exc.t == pytest.approx(0.08, abs=1e-12)
    rows = 8 // decimation + 1
    assert len(exc.result.time) == rows
    assert exc.result.time[-1] == pytest.approx((rows - 1) * decimation * 0.01, abs=1e-12)
    assert np.array_equal(exc.result.data[:, 0], exc.result.data[:, 1])  # both at every row
    assert np.array_equal(exc.result.data[:, 0], np.arange(rows) * decimation)
    assert SIGNALS.pending is None


def test_signal_during_validation_is_raised_once_validation_is_done(handlers, monkeypatch,
                                                                    tmp_path):
    """Validation builds components, which can make numba compile; llvmlite then calls back
    into Python through ctypes, where an exception raised by the handler is printed and lost
    (seen in a clean-clone CI run: a traceback, then the run went on). The signal is noted and
    raised after every component was validated."""
    real, seen = components.get, []

    def get(name):
        if not seen:
            _send_to_self(signal.SIGTERM)  # the handler runs here, inside validation
        seen.append(name)
        return real(name)
    monkeypatch.setattr(components, "get", get)
    data = _scenario(1.0)
    path = tmp_path / "s.toml"
    path.write_text(to_toml(data))
    with pytest.raises(Interrupted) as info:
        load_scenario(path)
    assert info.value.signum == signal.SIGTERM
    # every component type, and the controller type of each per-type parameter sub-table
    assert set(seen) == {c["type"] for c in data["components"].values()} | {
        k for c in data["components"].values() for k, v in c.get("parameters", {}).items()
        if isinstance(v, dict)}


def test_signal_while_closing_closes_every_slave_then_interrupts(handlers):
    first, second = Counter("a", signal_on_close=True), Counter("b")
    rec = Recording({0: np.array([0])}, ["a.y"])
    with pytest.raises(Interrupted) as info:
        Master([first, second], [], 0.0, 0.1, 0.01, recording=rec).run()
    assert first.closed == second.closed == 1
    assert info.value.signum == signal.SIGINT and info.value.t == pytest.approx(0.1)
    assert len(info.value.result.time) == 11  # the run had finished: everything is kept


def _track(monkeypatch):
    folders: list[str] = []
    real = fmu_module.extract

    def extract(*args, **kwargs):
        folders.append(kwargs.get("unzipdir") or args[1])
        return real(*args, **kwargs)
    monkeypatch.setattr(fmu_module, "extract", extract)
    return folders


@pytest.mark.parametrize("during", ["extraction", "instantiation"])
def test_signal_while_an_fmu_is_loaded_leaves_no_folder(handlers, monkeypatch, fmu_file, during):
    folders = _track(monkeypatch)
    if during == "extraction":
        real = fmu_module.extract

        def extract(*args, **kwargs):
            _send_to_self(signal.SIGTERM)
            return real(*args, **kwargs)
        monkeypatch.setattr(fmu_module, "extract", extract)
    else:
        real_instantiate = FmuSlave._instantiate

        def instantiate(self, *args):
            _send_to_self(signal.SIGTERM)
            real_instantiate(self, *args)
            assert self._instantiated  # the signal did not cut instantiation short
        monkeypatch.setattr(FmuSlave, "_instantiate", instantiate)
    with pytest.raises(Interrupted) as info:
        FmuSlave("rov", fmu_file("rov"))
    assert info.value.signum == signal.SIGTERM
    assert folders and Path(folders[0]).name.startswith(EXTRACT_PREFIX)
    assert not os.path.exists(folders[0])
    assert SIGNALS.pending is None


def test_export_command_interrupted_while_writing_an_fmu_leaves_no_tmp(monkeypatch, tmp_path):
    """A real SIGTERM in the middle of writing the second FMU's archive, through cli.main."""
    real = zipfile.ZipFile.writestr
    seen: list[str] = []

    def writestr(self, info, data, *args, **kwargs):
        name = Path(self.filename).name
        if name.endswith(".fmu.tmp") and name not in seen:
            seen.append(name)
            if len(seen) == 2:
                assert Path(self.filename).exists()  # the half-written file is there now
                _send_to_self(signal.SIGTERM)
        return real(self, info, data, *args, **kwargs)
    monkeypatch.setattr(zipfile.ZipFile, "writestr", writestr)
    previous = signal.getsignal(signal.SIGTERM)
    assert main(["export", "rov", "single_link", "--out", str(tmp_path)]) == 143
    assert signal.getsignal(signal.SIGTERM) is previous  # restored
    assert [n.split(".")[0] for n in seen] == ["l1fmu_rov", "l1fmu_single_link"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [".l1fmu-export.lock", "l1fmu_rov.fmu"]
    _check_fmu_folder(tmp_path)


def test_signal_while_results_are_written_completes_them_then_interrupts(handlers, monkeypatch,
                                                                          tmp_path):
    """A signal after the last step, inside the writing of results.csv (direct engine)."""
    path = tmp_path / "short.toml"
    path.write_text(to_toml(_scenario(0.2)))
    real = ResultsStream.close

    def close(self, result):
        _send_to_self(signal.SIGINT)
        written = real(self, result)
        assert written.stat().st_size > 0  # written on, not cut short
        return written
    monkeypatch.setattr(ResultsStream, "close", close)
    out = tmp_path / "out"
    with pytest.raises(Interrupted) as info:
        run_to_folder(path, out, engine="direct")
    exc = info.value
    assert exc.signum == signal.SIGINT and exc.saved == out / "results.csv"
    assert exc.t == pytest.approx(0.2)
    _, rows = _read_csv(out / "results.csv")
    assert len(rows) == 11 and rows[-1, 0] == pytest.approx(0.2)  # 200 steps, decimation 20
    assert set(json.loads((out / "metrics.json").read_text())) == {"x"}  # the run had finished
    assert sorted(p.name for p in out.iterdir()) == [".l1fmu-run.lock", "metrics.json",
                                                     "results.csv", "run.json"]
    assert json.loads((out / "run.json").read_text())["status"] == "interrupted"
