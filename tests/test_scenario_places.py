"""Places of scenario problems: the TOML position map, and one mistake at every line of every
shipped scenario named at exactly that line, without cascaded problems."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from l1fmu.cosim.scenario import parse_scenario
from l1fmu.cosim.tomlpos import positions
from l1fmu.errors import ScenarioError

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
SHIPPED = sorted(SCENARIOS.glob("*.toml"))

# ---- tomlpos ------------------------------------------------------------------------------------
TRICKY = [
    '# a comment: key = "value" [table]',                           # 1
    'title = "a # not a comment [x] = y"   # trailing = comment',   # 2
    '"quoted \\"key\\"" = \'C:\\path [not] # kept\'',               # 3
    "'lit.key' = 1",                                                # 4
    'a . "b.c" .d = 2',                                             # 5
    'text = """',                                                   # 6
    'inside = "not a key" \\""" [x]',                               # 7
    '""still text"""',                                              # 8
    "lit = '''",                                                    # 9
    "[not.a.table]",                                                # 10
    "end = 3 ''' # comment",                                        # 11
    "when = 1979-05-27 07:32:00  # a date with a space",            # 12
    "arr = [",                                                      # 13
    "  1, # comment ] [ ,",                                         # 14
    '  [2, "]", 3],',                                               # 15
    '  { k = "v", n.m = [4] },',                                    # 16
    "]",                                                            # 17
    "inline = { x = 1, y = { z = [5, 6] } }",                       # 18
    "",                                                             # 19
    '[ tab . "sub.t" ]   # header with spaces and a quoted key',    # 20
    'key = "b\\"s"',                                                # 21
    "",                                                             # 22
    "[[ev]]",                                                       # 23
    "t = 1.0",                                                      # 24
    "[[ ev ]]",                                                     # 25
    "t = 2.0",                                                      # 26
    "[ev.sub]",                                                     # 27
    "u = 3",                                                        # 28
    "[[ev.list]]",                                                  # 29
    "w = [ 4, 5, ]",                                                # 30
]
TEXT = "\n".join(TRICKY) + "\n"


def at(line: int, needle: str, nth: int = 0) -> tuple[int, int]:
    """(line, column) of the ``nth`` occurrence of ``needle`` on line ``line`` of TRICKY."""
    starts = [m.start() for m in re.finditer(re.escape(needle), TRICKY[line - 1])]
    return line, starts[nth] + 1


@pytest.fixture(scope="module")
def where():
    assert tomllib.loads(TEXT)   # valid TOML: the precondition of positions()
    return positions(TEXT)


@pytest.mark.parametrize("path, key, value", [
    (("title",), at(2, "title"), at(2, '"a #')),
    (('quoted "key"',), at(3, '"quoted'), at(3, "'C:")),
    (("lit.key",), at(4, "'lit"), at(4, "1")),
    (("a",), at(5, "a"), at(5, "a")),
    (("a", "b.c"), at(5, '"b.c"'), at(5, '"b.c"')),
    (("a", "b.c", "d"), at(5, "d"), at(5, "2")),
    (("text",), at(6, "text"), at(6, '"""')),
    (("lit",), at(9, "lit"), at(9, "'''")),
    (("when",), at(12, "when"), at(12, "1979")),
    (("arr",), at(13, "arr"), at(13, "[")),
    (("arr", 0), at(14, "1"), at(14, "1")),
    (("arr", 1), at(15, "["), at(15, "[")),
    (("arr", 1, 0), at(15, "2"), at(15, "2")),
    (("arr", 1, 1), at(15, '"]"'), at(15, '"]"')),
    (("arr", 1, 2), at(15, "3"), at(15, "3")),
    (("arr", 2), at(16, "{"), at(16, "{")),
    (("arr", 2, "k"), at(16, "k"), at(16, '"v"')),
    (("arr", 2, "n", "m"), at(16, "m"), at(16, "[4]")),
    (("arr", 2, "n", "m", 0), at(16, "4"), at(16, "4")),
    (("inline", "x"), at(18, "x"), at(18, "1")),
    (("inline", "y"), at(18, "y"), at(18, "{", 1)),
    (("inline", "y", "z", 1), at(18, "6"), at(18, "6")),
    (("tab",), at(20, "tab"), at(20, "tab")),
    (("tab", "sub.t"), at(20, '"sub.t"'), at(20, "[")),
    (("tab", "sub.t", "key"), at(21, "key"), at(21, '"b')),
    (("ev",), at(23, "ev"), at(23, "[[")),
    (("ev", 0), at(23, "ev"), at(23, "[[")),
    (("ev", 0, "t"), at(24, "t"), at(24, "1.0")),
    (("ev", 1), at(25, "ev"), at(25, "[[")),
    (("ev", 1, "t"), at(26, "t"), at(26, "2.0")),
    (("ev", 1, "sub"), at(27, "sub"), at(27, "[")),
    (("ev", 1, "sub", "u"), at(28, "u"), at(28, "3")),
    (("ev", 1, "list", 0), at(29, "list"), at(29, "[[")),
    (("ev", 1, "list", 0, "w", 1), at(30, "5"), at(30, "5")),
])
def test_positions_of_keys_and_values(where, path, key, value):
    assert (where[path].key, where[path].value) == (key, value)


def test_text_inside_strings_and_comments_makes_no_keys(where):
    assert not {p for p in where if p[0] in ("inside", "end", "not", "key", "x", "k")}
    assert ("text",) in where and ("lit",) in where


def test_windows_line_ends_give_the_same_positions(where):
    assert positions(TEXT.replace("\n", "\r\n")) == where


def leaves(value, path=()):
    """Paths of the values of a parsed TOML document that hold no further keys or elements."""
    if isinstance(value, dict) and value:
        for key, item in value.items():
            yield from leaves(item, path + (key,))
    elif isinstance(value, list) and value:
        for i, item in enumerate(value):
            yield from leaves(item, path + (i,))
    else:
        yield path


def leaf_paths(where):
    return {p for p in where if not any(len(q) > len(p) and q[:len(p)] == p for q in where)}


@pytest.mark.parametrize("text", [TEXT] + [p.read_text() for p in SHIPPED],
                         ids=["tricky"] + [p.stem for p in SHIPPED])
def test_positions_and_tomllib_know_the_same_values(text):
    assert leaf_paths(positions(text)) == set(leaves(tomllib.loads(text)))


# ---- one mistake at each line of each shipped scenario ------------------------------------------
FREE_TEXT = {"title", "description", "name"}      # any value is right
KEY_LINE = re.compile(r"^\s*([A-Za-z0-9_]+)\s*=\s*(.*)$")
STRING = re.compile(r'"[^"\\]*"')
PLACE = re.compile(r"\(line (\d+)(?:, column (\d+))?\)$")


def mistakes(text: str):
    """``(new text, line, column, what)`` for each injected mistake: every key's value replaced
    by a value of a wrong type, and each element of a string array by an unknown name (with
    its column where the line holds more than one element, else None).

    Found with a line-by-line reading of the simple layout of the shipped files: ``key = value``
    on one line, arrays continued on later lines until their brackets balance."""
    lines = text.splitlines()
    n = 0
    while n < len(lines):
        match = KEY_LINE.match(lines[n])
        n += 1
        if not match:
            continue
        key, value = match.groups()
        if value.startswith('"""'):
            while '"""' not in lines[n]:
                n += 1
            n += 1
            continue
        first, value_col = n, match.start(2)
        if value.startswith("["):
            depth = lines[n - 1].count("[") - lines[n - 1].count("]")
            while depth:
                depth += lines[n].count("[") - lines[n].count("]")
                n += 1
            rest = lines[n - 1][lines[n - 1].rindex("]") + 1:]
            head = lines[first - 1][:value_col]
            yield _join(lines[:first - 1], [head + '"@@bad"' + rest], lines[n:]), first, None, \
                f"{key} = a string"
            for line in range(first, n + 1):
                elements = list(STRING.finditer(lines[line - 1]))
                for element in elements:
                    edited = list(lines)
                    edited[line - 1] = (edited[line - 1][:element.start()] + '"@@bad"'
                                        + edited[line - 1][element.end():])
                    column = element.start() + 1 if len(elements) > 1 else None
                    yield _join(edited), line, column, f"{key} element {element[0]}"
        elif key not in FREE_TEXT:
            literal = STRING.match(value)
            end = value_col + (literal.end() if literal else len(value.split()[0]))
            wrong = ['"@@bad"']
            if literal and key != "reference":   # a reference may be a number
                wrong.append("7")
            for bad in wrong:
                edited = list(lines)
                edited[first - 1] = edited[first - 1][:value_col] + bad + edited[first - 1][end:]
                yield _join(edited), first, None, f"{key} = {bad}"


def _join(*parts):
    return "\n".join(line for part in parts for line in part) + "\n"


CASES = [(path, case) for path in SHIPPED for case in mistakes(path.read_text())]


def test_the_mistakes_cover_every_shipped_scenario():
    assert {path for path, _ in CASES} == set(SHIPPED)
    assert len(CASES) > 20 * len(SHIPPED)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_one_mistake_is_one_problem_at_its_line(path):
    failures = []
    for text, line, column, what in (case for p, case in CASES if p == path):
        try:
            parse_scenario(tomllib.loads(text), source=path.name, text=text, base_dir=SCENARIOS)
        except ScenarioError as exc:
            found = [str(p) for p in exc.problems]
            places = [PLACE.search(p.place) for p in exc.problems]
            if len(found) != 1 or places[0] is None or int(places[0][1]) != line:
                failures.append(f"line {line}, {what}: {found}")
            elif column is not None and places[0][2] != str(column):
                failures.append(f"line {line}, column {column}, {what}: {found}")
        else:
            failures.append(f"line {line}, {what}: accepted")
    assert not failures, "\n".join(failures)
