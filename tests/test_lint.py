"""The linters in CI: ruff and mypy, as pyproject.toml configures them, report nothing.

Each is also shown to catch what its configuration asks for on a small file of its own (a line
one column over the limit, an error in the body of an unannotated function), so that a clean
report means a checked tree and not a configuration that was never read.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "pyproject.toml"
BIN = Path(sys.executable).parent  # ruff and mypy come with the test extras, in this venv


def _run(tool: str, *args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / tool), *args], cwd=cwd, capture_output=True, text=True,
                          timeout=600)


def test_ruff_reports_nothing():
    proc = _run("ruff", "check", "--output-format", "concise", "src", "tests", "benchmarks")
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_mypy_reports_nothing():
    proc = _run("mypy")  # the files and options of [tool.mypy]
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.startswith("Success: no issues found"), proc.stdout


def test_ruff_flags_a_line_over_100_columns_and_not_one_of_100(tmp_path):
    at_limit = "x = [" + "1, " * 31 + "1]"
    over = "y = [" + "1, " * 31 + "12]"
    assert (len(at_limit), len(over)) == (100, 101)
    source = tmp_path / "sample.py"
    source.write_text(f"import os\n{at_limit}\n{over}\n")
    proc = _run("ruff", "check", "--no-cache", "--config", str(CONFIG), "--output-format",
                "concise", source.name, cwd=tmp_path)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    found = sorted(line.split(" ", 2)[:2] for line in proc.stdout.splitlines()
                   if line.startswith("sample.py:"))
    assert found == [["sample.py:1:8:", "F401"], ["sample.py:3:101:", "E501"]], proc.stdout


def test_mypy_checks_the_body_of_an_unannotated_function(tmp_path):
    source = tmp_path / "sample.py"
    source.write_text("def count():\n    return len(None)\n")
    proc = _run("mypy", "--config-file", str(CONFIG), source.name, cwd=tmp_path)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert 'sample.py:2: error: Argument 1 to "len" has incompatible type "None"' in proc.stdout
