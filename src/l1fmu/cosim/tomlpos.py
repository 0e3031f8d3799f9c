"""Where each key and value of a TOML text is: a position map for error messages.

``tomllib`` gives values but no positions. ``positions`` scans the text once more and records,
for every key path, the line and column of the key and of its value. It relies on the text
being valid TOML (check it with ``tomllib.loads`` first) and does not validate anything.

A key path is a tuple of table keys (``str``) and array indices (``int``, from 0, for the
entries of ``[[a]]`` arrays of tables and for array elements), the same steps that index the
dict ``tomllib.loads`` returns::

    ("components", "rov", "parameters", "eta0")      eta0 = [...] under [components.rov.parameters]
    ("components", "rov", "parameters", "eta0", 2)   its third element
    ("events", 1, "time")                            time = ... in the second [[events]]
"""

from __future__ import annotations

import bisect
import re
import sys
from typing import NamedTuple

if sys.version_info >= (3, 11):  # the one place that chooses the TOML parser
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

KeyPath = tuple[str | int, ...]

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_BASIC_STRING = re.compile(r'"(?:[^"\\\n]|\\.)*"')     # one line; an escape skips any character
_LITERAL_STRING = re.compile(r"'[^'\n]*'")
_ML_BASIC_STRING = re.compile(r'"""(?:[^"\\]|\\.|"(?!""))*"""(?:"{1,2}(?!"))?', re.S)
_ML_LITERAL_STRING = re.compile(r"'''(?:[^']|'(?!''))*'''(?:'{1,2}(?!'))?")
_SCALAR_END = re.compile(r"[,\]}#\r\n]|\Z")             # numbers, booleans and dates end there
_BLANK = re.compile(r"(?:[ \t\r\n]|#[^\n]*)*")           # whitespace, newlines and comments
_SPACE = re.compile(r"[ \t]*")


class Position(NamedTuple):
    """A place in the text: 1-based line and column (in characters)."""

    line: int
    column: int


class Entry(NamedTuple):
    """Where a key path is written.

    ``key`` is the key's position (for a table header: its last key; for an array element:
    the element), ``value`` where its value starts (for a table header: the ``[``; for a
    table only implied by a longer key: the key again).
    """

    key: Position
    value: Position


def positions(text: str) -> dict[KeyPath, Entry]:
    """Map every key path of a TOML text to the positions of its key and value.

    Tables that are only implied (``a`` of ``[a.b]`` or of ``a.b = 1``) get the place where
    they are first named. Keys inside inline tables and elements of arrays (also nested ones)
    get paths of their own.

    Parameters
    ----------
    text : str
        TOML text that ``tomllib`` accepts.

    Returns
    -------
    dict
        ``{key path: Entry(key=Position, value=Position)}``, in the order of the text.
    """
    return _Scanner(text).run()


class _Scanner:
    def __init__(self, text: str):
        self.text = text
        self.i = 0
        self.newlines = [m.start() for m in re.finditer("\n", text)]
        self.found: dict[KeyPath, Entry] = {}
        self.counts: dict[KeyPath, int] = {}     # entries of each [[array of tables]] so far

    def pos(self, offset: int) -> Position:
        line = bisect.bisect_left(self.newlines, offset)
        start = self.newlines[line - 1] + 1 if line else 0
        return Position(line + 1, offset - start + 1)

    def skip(self, pattern: re.Pattern[str]) -> None:
        match = pattern.match(self.text, self.i)
        assert match is not None, "the text is valid TOML (the precondition of positions)"
        self.i = match.end()

    def run(self) -> dict[KeyPath, Entry]:
        table: KeyPath = ()
        while True:
            self.skip(_BLANK)
            if self.i >= len(self.text):
                return self.found
            if self.text[self.i] == "[":
                table = self.header()
            else:
                self.key_value(table)

    def header(self) -> KeyPath:
        """``[a.b]`` or ``[[a.b]]`` at ``self.i``: record it, return the path of its table."""
        bracket = self.pos(self.i)
        array = self.text.startswith("[[", self.i)
        self.i += 2 if array else 1
        keys = self.keys()
        self.i += 2 if array else 1
        path: KeyPath = ()
        for key, offset in keys[:-1]:
            path += (key,)
            self.found.setdefault(path, Entry(self.pos(offset), self.pos(offset)))
            if path in self.counts:                  # [[path]] before: into its last entry
                path += (self.counts[path] - 1,)
        key, offset = keys[-1]
        path += (key,)
        entry = Entry(self.pos(offset), bracket)
        if array:
            self.found.setdefault(path, entry)
            self.counts[path] = self.counts.get(path, 0) + 1
            path += (self.counts[path] - 1,)
        self.found[path] = entry
        return path

    def keys(self) -> list[tuple[str, int]]:
        """A dotted key at ``self.i``: each part with its offset; stops after its whitespace."""
        parts = []
        while True:
            self.skip(_SPACE)
            start = self.i
            if self.text[start] in "\"'":
                pattern = _BASIC_STRING if self.text[start] == '"' else _LITERAL_STRING
                self.skip(pattern)
                key = tomllib.loads("k = " + self.text[start:self.i])["k"]
            else:
                self.skip(_BARE_KEY)
                key = self.text[start:self.i]
            parts.append((key, start))
            self.skip(_SPACE)
            if self.text[self.i] != ".":
                return parts
            self.i += 1

    def key_value(self, table: KeyPath) -> None:
        """``a.b = value`` at ``self.i``, in the table ``table``."""
        keys = self.keys()
        self.i += 1                                  # the "="
        self.skip(_SPACE)
        path = table
        for key, offset in keys[:-1]:
            path += (key,)
            self.found.setdefault(path, Entry(self.pos(offset), self.pos(offset)))
        path += (keys[-1][0],)
        self.found[path] = Entry(self.pos(keys[-1][1]), self.pos(self.i))
        self.value(path)

    def value(self, path: KeyPath) -> None:
        """Skip the value at ``self.i``, recording the keys and elements inside it."""
        text, start = self.text, self.i
        if text[start] == "[":
            self.i += 1
            n = 0
            while True:
                self.skip(_BLANK)
                if text[self.i] == "]":
                    break
                element = path + (n,)
                self.found[element] = Entry(self.pos(self.i), self.pos(self.i))
                self.value(element)
                n += 1
                self.skip(_BLANK)
                if text[self.i] == ",":
                    self.i += 1
            self.i += 1
        elif text[start] == "{":
            self.i += 1
            while True:
                self.skip(_BLANK)
                if text[self.i] == "}":
                    break
                self.key_value(path)
                self.skip(_BLANK)
                if text[self.i] == ",":
                    self.i += 1
            self.i += 1
        elif text.startswith('"""', start):
            self.skip(_ML_BASIC_STRING)
        elif text.startswith("'''", start):
            self.skip(_ML_LITERAL_STRING)
        elif text[start] == '"':
            self.skip(_BASIC_STRING)
        elif text[start] == "'":
            self.skip(_LITERAL_STRING)
        else:
            end = _SCALAR_END.search(text, start)
            assert end is not None, "the pattern matches at the end of the text"
            self.i = end.start()
