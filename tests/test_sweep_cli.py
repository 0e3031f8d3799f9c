"""``l1fmu sweep`` as a user meets it: Ctrl-C and SIGTERM, an unreachable scheduler, every
``--vary`` mistake at once, and no Dask scratch folder left in the temporary folder.

Runs use the single-link L1 scenario with the in-process engine (no FMUs to export).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from l1fmu.cli import main
from l1fmu.errors import L1fmuError
from l1fmu.sweep import run_sweep

ROOT = Path(__file__).resolve().parents[1]
L1FMU = str(Path(sys.executable).with_name("l1fmu"))


def _scenario(folder: Path, stop: float) -> Path:
    text = (ROOT / "scenarios" / "single_link_l1.toml").read_text()
    assert "\nstop = 30.0\n" in text
    path = folder / "single_link_short.toml"
    path.write_text(text.replace("\nstop = 30.0\n", f"\nstop = {stop}\n"))
    return path


def _closed_port() -> int:
    """A loopback port nothing listens on (bound once by this process, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _default_signals() -> None:
    """In the child before it runs: SIGINT as a terminal's foreground job has it (a test run in
    a background job would pass SIGINT on ignored, and l1fmu keeps an ignored SIGINT ignored)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _group_gone(pgid: int, wait: float = 20.0) -> bool:
    """Whether every process of group ``pgid`` has ended (within ``wait`` s)."""
    deadline = time.monotonic() + wait
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.1)
    return False


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_to_the_process_group_stops_the_sweep_with_one_line(tmp_path, signum, code):
    """As Ctrl-C on a terminal does, the signal goes to the whole process group, the local
    cluster's worker processes included: only the sweep takes it, stops, closes the cluster and
    says so in one line; no worker prints a traceback, none stays behind, and no Dask scratch
    folder is left in the temporary folder."""
    scenario = _scenario(tmp_path, 20.0)
    out, tmp = tmp_path / "out", tmp_path / "tmp"
    tmp.mkdir()
    proc = subprocess.Popen(
        [L1FMU, "sweep", str(scenario), "--vary", "ctrl.k=40,50,60,70,80,90,100,110",
         "--engine", "direct", "--workers", "2", "--out", str(out), "--no-plots"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        env=dict(os.environ, TMPDIR=str(tmp)), preexec_fn=_default_signals)
    try:
        deadline = time.monotonic() + 180
        runs = out / "runs.jsonl"
        while not (runs.is_file() and runs.read_text().endswith("\n")):  # one run has finished
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no run finished within 180 s"
            time.sleep(0.1)
        os.killpg(proc.pid, signum)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == code, stderr
    assert "Traceback" not in stderr and "distributed." not in stderr, stderr
    lines = [line for line in stderr.splitlines() if not line.startswith(("[", "compiling"))]
    name = signal.Signals(signum).name
    assert len(lines) == 1 and lines[0].startswith(f"interrupted by {name} after "), stderr
    finished = len((out / "runs.jsonl").read_text().splitlines())
    assert 1 <= finished < 8 and f"after {finished} of 8 runs" in lines[0]
    assert _group_gone(proc.pid), "a process of the sweep outlived it"
    assert list(tmp.iterdir()) == []


def test_a_finished_sweep_leaves_nothing_in_the_temporary_folder(tmp_path):
    scenario = _scenario(tmp_path, 0.5)
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    proc = subprocess.run([L1FMU, "sweep", str(scenario), "--vary", "ctrl.k=50,60", "--engine",
                           "direct", "--workers", "2", "--out", str(tmp_path / "out"),
                           "--no-plots"], capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, TMPDIR=str(tmp)))
    assert proc.returncode == 0, proc.stderr
    assert "2 runs: 2 ok" in proc.stdout
    assert list(tmp.iterdir()) == []


def test_an_unreachable_scheduler_is_reported_with_its_address(tmp_path, capsys):
    """A real connection attempt to a closed port: exit 2 after the connect timeout (5 s), with
    a note once it takes 2 s, and an error naming the address and the refusal."""
    scenario = _scenario(tmp_path, 0.5)
    address = f"tcp://127.0.0.1:{_closed_port()}"
    started = time.monotonic()
    code = main(["sweep", str(scenario), "--vary", "ctrl.k=50,60", "--engine", "direct",
                 "--scheduler", address, "--out", str(tmp_path / "out")])
    elapsed = time.monotonic() - started
    err = capsys.readouterr().err
    print(f"unreachable scheduler reported after {elapsed:.2f} s")
    assert elapsed < 30, "hang guard"
    assert code == 2, err
    assert f"connecting to the Dask scheduler at {address}, for at most 5 s ..." in err
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert errors == [f"error: cannot connect to the Dask scheduler at {address} within 5 s: "
                      "ConnectionRefusedError: [Errno 111] Connection refused; check that the "
                      "scheduler runs and that the address is right"], err
    assert not (tmp_path / "out" / "runs.jsonl").exists()


def test_a_scheduler_option_that_is_no_address_nor_file_is_an_input_error(tmp_path, capsys):
    scenario = _scenario(tmp_path, 0.5)
    not_a_file = tmp_path / "scheduler.json"
    not_a_file.write_text(json.dumps({"type": "Scheduler"}))
    for option, needle in [(str(tmp_path / "missing.json"), "neither a scheduler file nor an "
                            "address like tcp://host:8786 (missing port number"),
                           (str(not_a_file), "not a Dask scheduler file (no 'address' in it")]:
        code = main(["sweep", str(scenario), "--vary", "ctrl.k=50,60", "--engine", "direct",
                     "--scheduler", option, "--out", str(tmp_path / "out")])
        err = capsys.readouterr().err
        assert code == 2 and f"error: --scheduler {option}: {needle}" in err, err


def test_a_scheduler_without_workers_is_reported(tmp_path):
    import dask
    from distributed import LocalCluster

    scenario = _scenario(tmp_path, 0.5)
    with dask.config.set({"temporary-directory": str(tmp_path)}), \
            LocalCluster(n_workers=0, processes=False, dashboard_address=":0") as cluster:
        with pytest.raises(L1fmuError, match=f"no Dask worker joined the Dask scheduler at "
                           f"{cluster.scheduler_address} within 0.5 s"):
            run_sweep(scenario, ["ctrl.k=50,60"], out=tmp_path / "out", engine="direct",
                      scheduler=cluster.scheduler_address, worker_timeout=0.5, plots=False)


def test_every_vary_mistake_is_listed_at_once(tmp_path, capsys):
    scenario = _scenario(tmp_path, 0.5)
    code = main(["sweep", str(scenario), "--vary", "ctrl.k=beta(1,2)", "--vary", "gain=1,2",
                 "--vary", "ctrl.kk=1,2", "--engine", "direct", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    assert sum(line.startswith("error:") for line in err.splitlines()) == 1, err
    assert f"{scenario}: 3 problem(s)" in err
    assert "--vary 'ctrl.k=beta(1,2)': unknown function 'beta'" in err
    assert "--vary 'gain=1,2': 'gain' is not component.parameter" in err
    assert "--vary ctrl.kk: component 'ctrl' has no parameter 'kk'" in err
    assert not (tmp_path / "out" / "runs.jsonl").exists()
