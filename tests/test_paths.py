"""Output-path and input-file mistakes: exit 2, one clear line, no traceback, nothing run; and
files written whole (``write_atomically``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from l1fmu.paths import write_atomically
from notices import error_lines

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "rov_free_decay.toml"


def _l1fmu(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(Path(sys.executable).with_name("l1fmu")), *args],
                          capture_output=True, text=True, timeout=300, cwd=cwd)


@pytest.fixture
def a_file(tmp_path) -> Path:
    path = tmp_path / "taken"
    path.write_text("a file, not a folder")
    return path


CASES = {
    "run --out a file": (lambda f, d: ["run", str(SCENARIO), "--out", str(f)],
                         "error: --out {f} is a file, not a folder"),
    "run --out under a file": (lambda f, d: ["run", str(SCENARIO), "--out", str(f / "sub")],
                               "error: --out {f}/sub lies under {f}, which is a file"),
    "run --out nowhere": (lambda f, d: ["run", str(SCENARIO), "--out", "/proc/l1fmu-out"],
                          "error: --out /proc/l1fmu-out cannot be written into: "),
    "run --fmu-dir a file": (lambda f, d: ["run", str(SCENARIO), "--out", str(d / "out"),
                                           "--fmu-dir", str(f)],
                             "error: the FMU folder (--fmu-dir) {f} is a file, not a folder"),
    "export --out a file": (lambda f, d: ["export", "rov", "--out", str(f)],
                            "error: --out {f} is a file, not a folder"),
    "ssp -o a folder": (lambda f, d: ["ssp", str(SCENARIO), "-o", str(d)],
                        "error: -o {d} is a folder, not a file"),
    "report --out a file": (lambda f, d: ["report", "--out", str(f), "--scenarios",
                                          str(ROOT / "scenarios")],
                            "error: --out {f} is a file, not a folder"),
    "report away from its scenarios": (lambda f, d: ["report", "--out", str(d / "out")],
                                       "error: --scenarios scenarios lacks 11 of the paper's "
                                       "scenario files (single_link_blf.toml, single_link_l1.toml, "
                                       "rov_position_blf.toml, ...): start `l1fmu report` in the "
                                       "repository root or pass --scenarios FOLDER"),
    "sweep --out a file": (lambda f, d: ["sweep", str(SCENARIO), "--vary", "rov.input_gain=1,2",
                                         "--out", str(f)],
                           "error: --out {f} is a file, not a folder"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_path_mistake_is_an_input_error_with_one_line(case, a_file, tmp_path):
    args, expected = CASES[case]
    proc = _l1fmu(*args(a_file, tmp_path), cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = error_lines(proc.stderr)
    assert len(lines) == 1 and lines[0].startswith(expected.format(f=a_file, d=tmp_path)), lines
    assert a_file.read_text() == "a file, not a folder"
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left in (["taken"], ["out", "taken"]), "nothing was run or written"
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").iterdir())


def test_a_scenario_that_is_not_utf8_is_an_input_error_with_its_line(tmp_path):
    path = tmp_path / "latin1.toml"
    text = SCENARIO.read_text().replace('title = "ROV free decay',
                                        'title = "Véhicule: ROV free decay')
    path.write_bytes(text.encode("latin-1"))
    proc = _l1fmu("run", str(path), "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert "file (line 1): not UTF-8 text: byte 0xe9 cannot be decoded" in proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "out" / "results.csv").exists()


def test_a_failed_write_leaves_the_old_file_and_no_partial_one(tmp_path):
    target = tmp_path / "data.json"
    target.write_text("old")

    def write(tmp):
        tmp.write_text("half")
        raise KeyboardInterrupt  # as a signal handler raises
    with pytest.raises(KeyboardInterrupt):
        write_atomically(target, write)
    assert [p.name for p in tmp_path.iterdir()] == ["data.json"] and target.read_text() == "old"
    assert write_atomically(target, lambda tmp: tmp.write_text("new"), mode=0o600) == target
    assert target.read_text() == "new" and target.stat().st_mode & 0o777 == 0o600

