"""The CLI's own behaviour: progress lines when stderr is not a terminal, and a reader that
goes away (``l1fmu components | head``)."""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import l1fmu.cli as cli
from l1fmu.cli import Progress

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
