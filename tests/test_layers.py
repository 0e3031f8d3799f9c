"""The import contract: l1fmu's modules form layers, and no module reaches up.

Every ``import`` of an l1fmu module is read from the source (module level and inside
functions alike; imports under ``if TYPE_CHECKING:`` are for annotations only and are not
counted), and checked against ``LAYERS``: a module imports only from its own layer or a lower
one, the module graph has no cycle, and no module uses another module's private (``_name``)
names. The checker is shown to catch each kind of breach on a small package of its own, and
the layer table in docs/architecture.md is the one this file generates.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "l1fmu"

LAYERS = [
    ("base", ["l1fmu", "l1fmu.errors", "l1fmu.interrupts", "l1fmu.paths", "l1fmu.notice",
              "l1fmu.tempdirs"]),
    ("numerics", ["l1fmu.math"]),
    ("blocks and measures", ["l1fmu.components", "l1fmu.metrics"]),
    ("FMI", ["l1fmu.fmi"]),
    ("co-simulation", ["l1fmu.cosim"]),
    ("runs", ["l1fmu.runfolder", "l1fmu.runner", "l1fmu.violations"]),
    ("studies", ["l1fmu.analysis", "l1fmu.sweep"]),
    ("commands", ["l1fmu.cli", "l1fmu.watchdog"]),
]
"""Bottom to top: a module belongs to the layer of its longest listed prefix."""


def module_name(path: Path, src: Path) -> str:
    parts = list(path.relative_to(src).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _type_checking_block(node: ast.AST) -> bool:
    test = getattr(node, "test", None)
    return isinstance(node, ast.If) and (
        (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
        or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"))


def _walk(node: ast.AST):
    """``ast.walk`` that skips ``if TYPE_CHECKING:`` blocks."""
    for child in ast.iter_child_nodes(node):
        if _type_checking_block(child):
            yield from (n for orelse in child.orelse for n in [orelse, *_walk(orelse)])
            continue
        yield child
        yield from _walk(child)


def imports(path: Path, src: Path, top: str) -> list[tuple[str, list[str], int]]:
    """``(module, names, line)`` of each import of a ``top`` module in the file at ``path``;
    for ``import a.b`` the names are empty."""
    me = module_name(path, src)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    found = []
    for node in _walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = [a.name for a in node.names]
            if target == top or target.startswith(top + "."):
                found.append((target, names, node.lineno))
        elif isinstance(node, ast.Import):
            found += [(a.name, [], node.lineno) for a in node.names
                      if a.name == top or a.name.startswith(top + ".")]
    return found


def _modules(src: Path, top: str) -> dict[str, Path]:
    return {module_name(p, src): p for p in sorted((src / top).rglob("*.py"))}


def _targets(target: str, names: list[str], modules) -> list[str]:
    """The modules an import uses: ``from l1fmu.fmi import boot`` uses ``l1fmu.fmi.boot``."""
    return [f"{target}.{n}" for n in names if f"{target}.{n}" in modules] or [target]


def _layer(module: str, layers) -> int:
    best, rank = -1, None
    for i, (_, prefixes) in enumerate(layers):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best:
                best, rank = len(prefix), i
    if rank is None:
        raise AssertionError(f"{module} is in no layer: add it to LAYERS")
    return rank


def breaches(src: Path, top: str, layers) -> list[str]:
    """Every breach of the contract in the package ``top`` under ``src``, one line each."""
    modules = _modules(src, top)
    out, graph = [], {m: set() for m in modules}
    for me, path in modules.items():
        rel = path.relative_to(src)
        for target, names, line in imports(path, src, top):
            private = [n for n in names if n.startswith("_") and not n.startswith("__")]
            if private and target != me:
                out.append(f"{rel}:{line}: {me} imports private {', '.join(private)} of {target}")
            for used in _targets(target, names, modules):
                if _layer(used, layers) > _layer(me, layers):
                    out.append(f"{rel}:{line}: {me} ({layers[_layer(me, layers)][0]}) reaches up "
                               f"to {used} ({layers[_layer(used, layers)][0]})")
                if used in modules and used != me and not me.startswith(used + "."):
                    graph[me].add(used)
        bound = {n for t, names, _ in imports(path, src, top) for n in names
                 if f"{t}.{n}" in modules}
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in bound and node.attr.startswith("_")
                    and not node.attr.startswith("__")):
                out.append(f"{rel}:{node.lineno}: {me} uses private {node.value.id}.{node.attr}")
    out += [f"import cycle: {' -> '.join(c)}" for c in _cycles(graph)]
    return out


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle through each strongly connected group of modules (Tarjan's algorithm)."""
    index, low, stack, on, groups = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                groups.append(sorted(group))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    cycles = []
    for group in groups:  # walk inside the group from its first module back to it
        path, members = [group[0]], set(group)
        while True:
            nxt = next(w for w in sorted(graph[path[-1]]) if w in members
                       and (w == group[0] or w not in path))
            path.append(nxt)
            if nxt == group[0]:
                break
        cycles.append(path)
    return cycles


def layer_table(src: Path = PACKAGE.parent, top: str = "l1fmu", layers=LAYERS) -> str:
    """The import graph by layer, as a Markdown table: each layer, its modules, and the lower
    layers it imports from."""
    modules = _modules(src, top)
    rows = ["| layer | modules | imports from |", "|---|---|---|"]
    for rank, (name, prefixes) in enumerate(reversed(layers)):
        rank = len(layers) - 1 - rank
        used = sorted({_layer(u, layers) for m, p in modules.items()
                       if _layer(m, layers) == rank
                       for t, names, _ in imports(p, src, top)
                       for u in _targets(t, names, modules)} - {rank})
        rows.append(f"| {name} | {', '.join(f'`{p}`' for p in prefixes)} | "
                    f"{', '.join(layers[u][0] for u in used) or '-'} |")
    return "\n".join(rows)


def test_no_module_reaches_up_no_cycle_no_private_names():
    assert breaches(PACKAGE.parent, "l1fmu", LAYERS) == []


def test_architecture_doc_shows_the_layers_as_they_are():
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    begin, end = "<!-- layers:begin -->\n", "\n<!-- layers:end -->"
    assert begin in text and end in text
    shown = text.split(begin, 1)[1].split(end, 1)[0]
    assert shown == layer_table(), "docs/architecture.md's layer table is stale:\n" + layer_table()


@pytest.fixture
def toy(tmp_path):
    """A package ``toy`` with a bottom module ``low`` and a top module ``high``."""
    pkg = tmp_path / "toy"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "low.py").write_text("def _hidden():\n    pass\n\n\ndef shown():\n    pass\n")
    (pkg / "high.py").write_text("from .low import shown\n")
    layers = [("bottom", ["toy", "toy.low"]), ("top", ["toy.high"])]
    return tmp_path, pkg, layers


def test_the_checker_passes_a_clean_package(toy):
    src, _, layers = toy
    assert breaches(src, "toy", layers) == []


def test_the_checker_catches_an_import_that_reaches_up_even_inside_a_function(toy):
    src, pkg, layers = toy
    (pkg / "low.py").write_text("def f():\n    from .high import shown\n    return shown\n")
    found = breaches(src, "toy", layers)
    assert any(b.startswith("toy/low.py:2: toy.low (bottom) reaches up to toy.high (top)")
               for b in found), found
    assert any(b.startswith("import cycle: toy.high -> toy.low -> toy.high")
               or b.startswith("import cycle: toy.low -> toy.high -> toy.low")
               for b in found), found


def test_the_checker_ignores_annotations_only_imports(toy):
    src, pkg, layers = toy
    (pkg / "low.py").write_text("from typing import TYPE_CHECKING\n\nif TYPE_CHECKING:\n"
                                "    from .high import shown\n")
    assert breaches(src, "toy", layers) == []


def test_the_checker_catches_private_names_imported_or_used(toy):
    src, pkg, layers = toy
    (pkg / "high.py").write_text("from . import low\nfrom .low import _hidden\n\n"
                                 "low._hidden()\n")
    found = breaches(src, "toy", layers)
    assert "toy/high.py:2: toy.high imports private _hidden of toy.low" in found
    assert "toy/high.py:4: toy.high uses private low._hidden" in found


def test_the_checker_catches_a_cycle_inside_one_layer(toy):
    src, pkg, layers = toy
    (pkg / "low.py").write_text("from . import other\n")
    (pkg / "other.py").write_text("from . import low\n")
    layers = [("bottom", ["toy"]), ("top", ["toy.high"])]
    assert "import cycle: toy.low -> toy.other -> toy.low" in breaches(src, "toy", layers)


def test_the_command_starts_without_numba_fmpy_or_the_components():
    """``l1fmu --help``, ``l1fmu components | head`` and every command's argument errors answer
    at once: the CLI module imports none of the heavy packages (numba's import alone takes
    longer than the CLI's whole start-up)."""
    code = ("import sys, l1fmu.cli; print(sorted(m for m in ('numba', 'fmpy', 'l1fmu.components',"
            " 'distributed', 'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
