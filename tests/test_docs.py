"""The commands in the README and docs work when pasted: every ``bash`` block is valid bash,
and every ``l1fmu`` command in them parses with the real argument parser."""

from __future__ import annotations

import re
import shlex
import subprocess
from pathlib import Path

import pytest

from l1fmu.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"^```bash\n(.*?)^```", re.S | re.M)


def _blocks():
    for doc in DOCS:
        for i, match in enumerate(BLOCK.finditer(doc.read_text(encoding="utf-8"))):
            yield pytest.param(match.group(1), id=f"{doc.name}-{i + 1}")


@pytest.mark.parametrize("block", list(_blocks()))
def test_a_bash_block_is_valid_bash_and_its_l1fmu_commands_parse(block):
    check = subprocess.run(["bash", "-n"], input=block, capture_output=True, text=True)
    assert check.returncode == 0, check.stderr
    joined = block.replace("\\\n", " ")
    for line in joined.splitlines():
        words = shlex.split(line, comments=True)
        for command in _split_commands(words):
            if command and Path(command[0]).name == "l1fmu":
                try:
                    build_parser().parse_args(command[1:])
                except SystemExit as exc:
                    pytest.fail(f"`{' '.join(command)}` does not parse (exit {exc.code})")


def _split_commands(words: list[str]) -> list[list[str]]:
    """Words split at ``&&``, ``;`` and ``|``."""
    commands: list[list[str]] = [[]]
    for word in words:
        if word in ("&&", ";", "|", "||"):
            commands.append([])
        else:
            commands[-1].append(word)
    return commands


def test_every_referenced_doc_exists():
    """Each ``docs/*.md`` named in the README, the docs, the scenarios or the source is there."""
    named = re.compile(r"\bdocs/[\w.-]+\.md\b")
    sources = [*DOCS, *(ROOT / "scenarios").glob("*.toml"), *(ROOT / "src").rglob("*.py")]
    missing = sorted({f"{path.relative_to(ROOT)}: {ref}" for path in sources
                      for ref in named.findall(path.read_text(encoding="utf-8"))
                      if not (ROOT / ref).is_file()})
    assert missing == []
