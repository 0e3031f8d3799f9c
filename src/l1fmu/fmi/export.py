"""``l1fmu export``: build every component into a self-contained FMI 2.0 co-simulation FMU.

Each FMU carries the l1fmu code it runs: the modules the adapter, the components and the
scenario FMU's slave import (``carried_files``; the same package in every l1fmu FMU), as a
package named by their digest, ``l1fmu_code_<digest>``, in ``resources/``, with the loader
``resources/l1fmu_boot.py`` (``boot``) and the build record ``resources/l1fmu_build.json``.
It never imports an l1fmu installed elsewhere: from its host it needs only CPython of the
export's minor version with numpy, scipy and numba (``RUNTIME_REQUIREMENTS``; pythonfmu's
Python side is in the FMU too; a scenario FMU with third-party FMUs inside needs fmpy).

An FMU is built by pythonfmu's ``FmuBuilder`` from a generated entry module ``l1fmu_<type>``
(module, class and identifier unique per FMU, so any set of them loads in one process), then
post-processed:

* ``modelDescription.xml`` is replaced by l1fmu's own (units, output dependencies,
  InitialUnknowns, DefaultExperiment, a GUID derived from the interface);
* the binary ``binaries/linux64/<id>.so`` is l1fmu's native layer (``native/layer.c``,
  compiled once per export); pythonfmu's library goes beside it as ``l1fmu_pythonfmu.so``, and
  pythonfmu's other platforms (win64) are left out;
* the carried package is copied into the FMU code cache and imported from there, and every
  kernel is compiled into numba's cache beside it before the FMUs are written, so that the
  first instantiation does not compile;
* ``documentation/`` gets an index and ``externalDependencies.txt``;
* the archive is written deterministically (sorted entries, fixed timestamps), so the same
  source and environment give the same FMU file.

``build_digest`` covers what an FMU runs (the carried code, the loader, the layer's source,
this module, pythonfmu's version, Python's minor version); an FMU whose recorded digest differs
from today's is stale (``l1fmu.fmi.folder.stale_fmus``). Exporting into
the default folder ``fmus`` also writes its ``README.md`` (``readme_text``).
"""

from __future__ import annotations

import ast
import contextlib
import fcntl
import hashlib
import html
import importlib.metadata
import json
import os
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path

from .. import __version__, components, tempdirs
from ..errors import L1fmuError
from ..interrupts import check_signals, deferred_signals
from ..notice import announce_if_slow
from ..paths import write_atomically
from . import boot
from .model_description import interface_guid, model_description_xml
from .native import WRAPPED_LIBRARY, BuildError, build_layer

PREFIX = "l1fmu_"
CODE_PREFIX = "l1fmu_code_"
BOOT_FILE = "l1fmu_boot.py"
DEFAULT_FOLDER = Path("fmus")
"""Where ``l1fmu export`` and ``l1fmu run`` put FMUs by default (relative to the working
folder); an export into it also writes its README.md."""
RUNTIME_REQUIREMENTS = {"numpy": "1.26", "scipy": "1.11", "numba": "0.59"}
"""What the carried code imports besides the standard library and pythonfmu (which the FMU
carries), with the minimum versions of pyproject.toml."""
_PACKAGE = Path(__file__).resolve().parents[1]
_CARRIED_ROOTS = ("fmi/adapter.py", "components/__init__.py", "cosim/scenario_fmu.py")
_CARRIED_DATA = ("cosim/steploop.c",)
_CARRIED_THIRD_PARTY = frozenset({"fmpy", "tomli"})
"""What the scenario FMU's code may import besides ``RUNTIME_REQUIREMENTS``: fmpy (for the
third-party FMUs inside it; required only then) and tomli (tomllib's stand-in on Python 3.10)."""
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


@dataclass(frozen=True)
class ExportedFmu:
    """One FMU written by ``export``."""

    component_type: str
    path: Path
    guid: str


def model_identifier(component_type: str) -> str:
    """FMU model identifier of a component type (``rov`` → ``l1fmu_rov``)."""
    return PREFIX + component_type


def fmu_path(component_type: str, folder: Path) -> Path:
    """Where ``export`` writes the FMU of a component type."""
    return Path(folder) / f"{model_identifier(component_type)}.fmu"


EXPORT_LOCK = ".l1fmu-export.lock"
_held: set[str] = set()
"""The folders (resolved) whose export lock this process holds."""


@contextlib.contextmanager
def folder_lock(out: Path):
    """Hold the export lock of folder ``out`` (``.l1fmu-export.lock``, ``flock``): one process at
    a time writes FMUs into a folder, the others wait (saying so after 2 s). Re-entrant within
    a process. Readers need no lock: an FMU file appears in one rename, complete."""
    out = Path(out)
    key = str(out.resolve())
    if key in _held:  # an outer call of this process holds it
        yield
        return
    out.mkdir(parents=True, exist_ok=True)
    fd = os.open(out / EXPORT_LOCK, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            with announce_if_slow(f"waiting for another l1fmu process to finish exporting into "
                                  f"{out} ..."):
                fcntl.flock(fd, fcntl.LOCK_EX)
        _held.add(key)
        try:
            yield
        finally:
            _held.discard(key)
    finally:
        os.close(fd)


def _statements(nodes):
    """Every statement of ``nodes``, nested ones included (imports are statements)."""
    for node in nodes:
        yield node
        for field in ("body", "orelse", "finalbody", "handlers", "cases"):
            yield from _statements(getattr(node, field, ()))


def _imports(rel: str, source: bytes) -> tuple[set[str], set[str]]:
    """Modules of the package that the module ``rel`` imports relatively (as relative paths of
    their files, where they exist), and the top-level names it imports absolutely."""
    package = rel.split("/")[:-1]
    relative: set[str] = set()
    absolute: set[str] = set()
    for node in _statements(ast.parse(source).body):
        if isinstance(node, ast.Import):
            absolute.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            absolute.add((node.module or "").split(".")[0])  # always named at level 0
        elif isinstance(node, ast.ImportFrom):
            base = [part for part in package[:len(package) - node.level + 1]
                    + (node.module or "").split(".") if part]
            for target in (base, *(base + [alias.name] for alias in node.names)):
                if target:
                    relative.update(("/".join(target) + ".py", "/".join(target + ["__init__.py"])))
    return relative, absolute


def carried_files(root: Path = _PACKAGE) -> dict[str, bytes]:
    """The files of the l1fmu package (at ``root``) that an FMU runs: the adapter, every
    component module, the scenario FMU's slave (``cosim/scenario_fmu.py``: every l1fmu FMU
    carries the same package, so numba compiles its kernels once for all) and what they
    import, with their packages' ``__init__.py``, and the compiled loop's C source.

    Raises
    ------
    L1fmuError
        If one of them imports ``l1fmu`` absolutely (the carried copy would then run the
        installed package) or a third-party package outside ``RUNTIME_REQUIREMENTS``.
    """
    todo = list(_CARRIED_ROOTS) + sorted(p.relative_to(root).as_posix()
                                         for p in (root / "components").glob("*.py"))
    files: dict[str, bytes] = {}
    while todo:
        rel = todo.pop()
        if rel in files or not (root / rel).is_file():
            continue
        files[rel] = (root / rel).read_bytes()
        parts = rel.split("/")[:-1]
        todo += ["/".join(parts[:k] + ["__init__.py"]) for k in range(len(parts) + 1)]
        relative, absolute = _imports(rel, files[rel])
        todo += sorted(relative)
        foreign = absolute - set(sys.stdlib_module_names) - set(RUNTIME_REQUIREMENTS) - {
            "__future__", "pythonfmu"} - _CARRIED_THIRD_PARTY
        if foreign:
            raise L1fmuError(f"the FMUs cannot carry l1fmu/{rel}: it imports "
                             f"{', '.join(sorted(foreign))} (import l1fmu's own modules "
                             "relatively; other packages must be in RUNTIME_REQUIREMENTS)")
    files.update((rel, (root / rel).read_bytes()) for rel in _CARRIED_DATA)
    return dict(sorted(files.items()))


def _digest(*parts: bytes) -> str:
    h = hashlib.sha256()
    for part in parts:
        h.update(len(part).to_bytes(8, "little") + part)
    return h.hexdigest()


def code_package(files: dict[str, bytes]) -> str:
    """Name of the carried package of ``files``: ``l1fmu_code_`` and 16 hex digits of their
    digest."""
    return CODE_PREFIX + _digest(*(p for rel, data in files.items()
                                   for p in (rel.encode(), data)))[:16]


def _boot_name(root: Path = _PACKAGE) -> str:
    """Module name the FMUs give their loader: unique per loader source."""
    return "l1fmu_boot_" + _digest((root / "fmi" / "boot.py").read_bytes())[:16]


def build_digest(root: Path = _PACKAGE, files: dict[str, bytes] | None = None) -> str:
    """Digest of what an FMU exported from the l1fmu package at ``root`` runs: the carried
    code, the loader, the native layer's source, this module (the entry module,
    post-processing, documentation), pythonfmu's version and Python's minor version. The
    exporting environment is not part of it: an FMU exported from another environment runs
    the same and is not rebuilt. ``files``: the carried code, if not ``carried_files(root)``."""
    files = carried_files(root) if files is None else files
    return _digest(code_package(files).encode(), *(
        (root / rel).read_bytes()
        for rel in ("fmi/boot.py", "fmi/native/layer.c", "fmi/export.py")),
        importlib.metadata.version("pythonfmu").encode(), ("%d.%d" % sys.version_info[:2]).encode())


def build_info(digest: str, package: str,
               requirements: dict[str, str] | None = None) -> dict:
    """The build record written as ``resources/l1fmu_build.json``; ``requirements``: the
    packages (name → minimum version) the code needs, default ``RUNTIME_REQUIREMENTS``."""
    needed = RUNTIME_REQUIREMENTS if requirements is None else requirements
    return {"build": digest, "package": package, "python": "%d.%d" % sys.version_info[:2],
            "requirements": list(needed.items()), "exported_with": sys.executable,
            "l1fmu": __version__}


def read_build_info(fmu: Path) -> dict | None:
    """The build record of an FMU file, or None if it has none (not exported by this l1fmu)."""
    try:
        with zipfile.ZipFile(fmu) as zf:
            return json.loads(zf.read(f"resources/{boot.BUILD_INFO}"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None


def export(names: list[str] | None = None, out: Path = DEFAULT_FOLDER) -> list[ExportedFmu]:
    """Build FMUs of the named component types (default: all).

    Parameters
    ----------
    names : list of str, optional
        Component types (see ``l1fmu components``).
    out : path
        Destination folder, created if needed. For the default folder its README.md is
        written too.

    Raises
    ------
    L1fmuError
        For an unknown component type, or a failed build (the native layer needs a C
        compiler and Python's headers).
    """
    names = list(names) if names else components.names()
    unknown = [n for n in names if n not in components.names()]
    if unknown:
        raise L1fmuError(f"unknown component type(s) {', '.join(unknown)} "
                         f"(known: {', '.join(components.names())})")
    out = Path(out)
    results: list[ExportedFmu] = []
    with folder_lock(out):
        tmp = tempdirs.make("export")
        try:
            carried = _build_into(names, out, tmp, results)
            if out.resolve() == DEFAULT_FOLDER.resolve():
                text = readme_text(carried)
                write_atomically(out / "README.md",
                                 lambda p: p.write_text(text, encoding="utf-8"), ".md.tmp")
        finally:
            tempdirs.remove(tmp)
    return results


def load_carried(resources: Path, package: str):
    """The carried ``components`` package, imported (under its own name) from the FMU code
    cache, as the FMUs will import it; None if the cache cannot be used (the FMUs then compile
    their kernels at every instantiation, which is said on stderr)."""
    loaded = sys.modules.get(package + ".components")
    if loaded is not None:
        return loaded
    folder, why = boot.materialize(resources / package, package)
    if folder is None:
        print(f"warning: the FMU code cache {boot.cache_root()} cannot be used ({why}): the "
              "FMUs will compile their kernels at every instantiation", file=sys.stderr)
        return None
    boot.import_carried(package, folder)
    return sys.modules[package + ".components"]


def forget_carried(package: str) -> None:
    """Remove the carried package ``package`` (imported by ``load_carried``) from
    ``sys.modules``."""
    for module in [m for m in sys.modules if m == package or m.startswith(package + ".")]:
        del sys.modules[module]


def native_layer(tmp: Path) -> bytes:
    """The FMUs' binary, the native layer, compiled in the folder ``tmp``.

    Raises
    ------
    L1fmuError
        Without a C compiler or Python's headers.
    """
    from fmpy import __file__ as fmpy_init

    try:
        return build_layer(tmp / "layer.so", Path(fmpy_init).parent / "c-code").read_bytes()
    except BuildError as exc:
        raise L1fmuError(f"cannot export FMUs: {exc}") from None


def stage_code(staging: Path, files: dict[str, bytes],
               requirements: dict[str, str] | None = None) -> tuple[str, dict[str, bytes]]:
    """Write the resources every l1fmu FMU has into ``staging``: the carried code ``files`` as
    their package, the loader and the build record.

    Returns
    -------
    (str, dict)
        The package name, and the resources (path in ``resources/`` → bytes).
    """
    package = code_package(files)
    info = json.dumps(build_info(build_digest(files=files), package, requirements), indent=1,
                      sort_keys=True) + "\n"
    resources = {f"{package}/{rel}": data for rel, data in files.items()}
    resources[BOOT_FILE] = (_PACKAGE / "fmi" / "boot.py").read_bytes()
    resources[boot.BUILD_INFO] = info.encode()
    for rel, data in resources.items():
        (staging / rel).parent.mkdir(parents=True, exist_ok=True)
        (staging / rel).write_bytes(data)
    return package, resources


def build_fmu(script: Path, work: Path, target: Path, description: bytes, layer: bytes,
              resources: dict[str, bytes], project_files: tuple[Path, ...] = ()) -> None:
    """Build the FMU of the entry module ``script`` with pythonfmu and write it, post-processed,
    as ``target``.

    Parameters
    ----------
    script : path
        The entry module, in the staging folder beside the carried code.
    work : path
        An empty folder for the build; its ``documentation/`` (if any) goes into the FMU.
    target : path
        The FMU file written (atomically, deterministically).
    description : bytes
        The ``modelDescription.xml`` that replaces pythonfmu's.
    layer : bytes
        The native layer (``native_layer``), the FMU's binary.
    resources : dict
        Files of ``resources/`` (path → bytes), added after pythonfmu's.
    project_files : tuple of path
        Files pythonfmu copies beside the entry module while it builds (those its dummy
        instance reads).

    Raises
    ------
    L1fmuError
        When pythonfmu fails.
    """
    from pythonfmu import FmuBuilder

    mid = script.stem
    docs = work / "documentation"
    try:
        with deferred_signals():  # an interrupt inside zipfile's writing is garbled
            built = FmuBuilder.build_FMU(script, dest=work / "build", project_files=project_files,
                                         documentation_folder=docs if docs.is_dir() else None)
        check_signals()
    except Exception as exc:
        raise L1fmuError(f"pythonfmu could not build {mid}: {exc}") from exc
    finally:
        sys.modules.pop(mid, None)
    _post_process(Path(built), target, description, mid, layer, resources)


def _build_into(names: list[str], out: Path, tmp: Path, results: list[ExportedFmu]):
    """Build the FMUs of ``names`` in ``tmp`` and write them into ``out``; returns the
    ``components`` package they carry (or the installed one when the cache is unusable)."""
    layer = native_layer(tmp)
    staging = tmp / "resources"
    package, resources = stage_code(staging, carried_files())
    carried = load_carried(staging, package)
    if carried is not None:
        compile_kernels(carried, names)
    for name in names:
        mid = model_identifier(name)
        cls = (carried or components).get(name)
        guid = interface_guid(mid, cls)
        work = tmp / mid
        docs = work / "documentation"
        docs.mkdir(parents=True)
        # the entry module beside the carried code, as in the FMU: pythonfmu imports it
        script = staging / f"{mid}.py"
        script.write_text(entry_script(
            mid, package, f"FMU entry module generated by `l1fmu export` for the component "
            f"'{name}'", "_adapter.ComponentSlave",
            f"l1fmu component '{name}' as an FMI 2.0 co-simulation slave.",
            [f'component_type = "{name}"']))
        (docs / "index.html").write_text(_index_html(cls, mid))
        (docs / "externalDependencies.txt").write_text(external_dependencies(package))
        target = fmu_path(name, out)
        build_fmu(script, work, target, model_description_xml(cls, mid), layer, resources)
        results.append(ExportedFmu(name, target, guid))
    if carried is None:
        forget_carried(package)
    return carried or components


def compile_kernels(carried, names: list[str]) -> None:
    """Initialise and step each component of the carried package once, so that numba compiles
    (or loads) everything the FMUs run into its cache, beside the cached copy."""
    for name in names:
        with announce_if_slow(f"compiling what {name} runs (numba, once per version of "
                              "l1fmu's code) ..."):
            comp = carried.create(name)
            comp.enter_initialization(0.0)
            comp.exit_initialization()
            comp.step(0.0, comp.default_step)


def entry_script(mid: str, package: str, doc: str, base: str, class_doc: str,
                 body: list[str], imports: tuple[str, ...] = ()) -> str:
    """The source of an FMU's entry module ``mid``: it loads the carried code ``package`` with
    the FMU's loader (``_adapter`` is its ``fmi.adapter``; each of ``imports``, a module of the
    package, is imported as ``_`` + its last part) and defines class ``mid`` from ``base``
    with the class attribute lines ``body``."""
    lines = [f'"""{doc}: it loads\nthe FMU\'s own code (resources/{package}) with '
             f'resources/{BOOT_FILE}."""', "",
             "import importlib.util as _util\nimport os as _os\nimport sys as _sys", "",
             f'_BOOT = "{_boot_name()}"',
             "_boot = _sys.modules.get(_BOOT)",
             "if _boot is None:",
             "    _spec = _util.spec_from_file_location(",
             f'        _BOOT, _os.path.join(_os.path.dirname(__file__), "{BOOT_FILE}"))',
             "    _boot = _util.module_from_spec(_spec)",
             "    _spec.loader.exec_module(_boot)",
             "    _boot = _sys.modules.setdefault(_BOOT, _boot)",
             f'_adapter = _boot.load(__file__, "{mid}", "{package}")',
             "_adapter.hold_namespace(globals())"]
    if imports:
        lines.append("import importlib as _importlib  # noqa: E402 (after the loader)")
    lines += [f'_{m.rsplit(".", 1)[-1]} = _importlib.import_module("{package}.{m}")'
              for m in imports]
    lines += ["", "", f"class {mid}({base}):", f'    """{class_doc}"""', ""]
    lines += [f"    {line}" for line in body] + ["    boot_notes = tuple(_boot.NOTES)"]
    return "\n".join(lines) + "\n"


def _index_html(cls, mid: str) -> str:
    rows = []
    for var in cls.variables():
        unit = var.unit if isinstance(var.unit, str) else ", ".join(var.unit)
        shape = "×".join(map(str, var.shape)) or "scalar"
        rows.append(f"<tr><td>{html.escape(var.name)}</td><td>{var.causality}</td><td>{shape}</td>"
                    f"<td>{html.escape(unit)}</td><td>{html.escape(var.description)}</td></tr>")
    doc = html.escape((cls.__doc__ or "").strip())
    return (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{mid}</title></head>"
            f"<body>\n<h1>{mid}</h1>\n<p>{html.escape(cls.summary)}</p>\n<pre>{doc}</pre>\n"
            "<p>Built by l1fmu " + __version__ + " with pythonfmu. Inputs are held constant over "
            "each communication step; outputs are states or values held from the last step (no "
            "direct feedthrough). See externalDependencies.txt for what the FMU needs.</p>\n"
            "<table border=\"1\"><tr><th>variable</th><th>causality</th><th>shape</th><th>unit"
            "</th><th>description</th></tr>\n" + "\n".join(rows) + "\n</table>\n</body></html>\n")


def external_dependencies(package: str, requirements: dict[str, str] | None = None) -> str:
    """``documentation/externalDependencies.txt``: what the FMU carrying ``package`` needs
    (``requirements``: its packages, default ``RUNTIME_REQUIREMENTS``)."""
    needed = RUNTIME_REQUIREMENTS if requirements is None else requirements
    versions = []
    for dist in needed:
        try:
            found = f"exported with {importlib.metadata.version(dist)}"
        except importlib.metadata.PackageNotFoundError:
            found = "not installed at export"
        versions.append(f"  {dist} >= {needed[dist]} ({found})")
    minor = "%d.%d" % sys.version_info[:2]
    return "\n".join([
        "This FMU runs Python code: l1fmu " + __version__ + "'s modules it needs, carried in",
        f"resources/{package} and imported under that name (never an l1fmu installed",
        "elsewhere), and pythonfmu's Python side (resources/pythonfmu). It needs:",
        f"* CPython {minor} (exported with {sys.version.split()[0]} at {sys.executable})",
        "* these packages in the Python environment that runs it:",
        *versions,
        "",
        "Python hosts (fmpy, libcosimpy, ...) run it with their own interpreter. Native hosts (C",
        "programs, fmusim, ...): binaries/linux64/<id>.so, l1fmu's native layer, starts the first",
        "interpreter that can run it, of: the one named by the environment variable L1FMU_PYTHON",
        f"(only that one, if set); the exporting interpreter {sys.executable}, if it",
        f"still exists; each python{minor} on PATH. It needs a shared libpython (pyenv, Debian and",
        "conda Pythons have one). The choice is written to the FMI log; if no interpreter or",
        "package fits, fmi2Instantiate returns NULL and the log says what was tried.",
        "",
        "At its first instantiation on a machine the FMU copies its code into",
        f"$XDG_CACHE_HOME/l1fmu/fmu-code/{package} (default ~/.cache/...),",
        "where numba caches its compiled kernels (the first instantiation compiles them, unless",
        "this machine exported it).",
        "",
        "Platforms: linux64 only. The native layer serves fmi2SetReal, fmi2GetReal and",
        "fmi2DoStep without Python and forwards the rest to pythonfmu's library",
        f"(binaries/linux64/{WRAPPED_LIBRARY}).",
        "L1FMU_DATA_PLANE=python sends every call through Python (for comparisons).",
    ]) + "\n"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _start(var) -> str:
    if var.causality == "output":
        return ""
    values = var.start_values()
    if len(set(map(str, values))) == 1:
        return str(values[0])
    return ", ".join(map(str, values)) if len(values) <= 6 else "(per element, see the FMU)"


def _unit(var) -> str:
    units = [var.element_unit(i) for i in range(len(var.start_values()))] \
        if not isinstance(var.unit, str) else [var.unit]
    return ", ".join(units) if len(set(units)) > 1 else units[0]


_CAUSALITY_ORDER = {"input": 0, "output": 1, "parameter": 2}


def readme_text(package=components) -> str:
    """``fmus/README.md``: every FMU with its interface, how to build, run and check them,
    generated from the components of ``package`` (default: the installed ones)."""
    minimums = ", ".join(f"{n} >= {v}" for n, v in RUNTIME_REQUIREMENTS.items())
    lines = [
        "# FMUs",
        "",
        "<!-- Generated by `l1fmu export` (into this folder) from the components: do not edit. -->",
        "",
        "One FMI 2.0 co-simulation FMU per l1fmu component. The `.fmu` files are not tracked:",
        "build them here with `l1fmu export` (all, or `l1fmu export rov blf_6dof`), or let",
        "`l1fmu run` export the ones a scenario needs (it also rebuilds an FMU whose code, native",
        "layer or interface differs from what `l1fmu export` would build now). Exporting needs a C",
        "compiler and Python's headers.",
        "",
        "**What a host needs.** Each FMU carries the l1fmu code it runs; the host needs CPython",
        "of the minor version that exported it, with " + minimums + ", on",
        "Linux x86-64 (each FMU's `documentation/externalDependencies.txt` says exactly what).",
        "Python hosts (fmpy, libcosimpy) run it on their own interpreter. Native hosts (fmusim, a",
        "C program) start the first interpreter that can run it: `L1FMU_PYTHON` if set, else the",
        "exporting interpreter if it still exists, else each `python3.X` on `PATH`; the FMI log",
        "names the choice, or says what was tried when none fits (fmi2Instantiate then returns",
        "NULL). The first instantiation on a machine copies the code into",
        "`$XDG_CACHE_HOME/l1fmu/fmu-code/` (default `~/.cache`), where numba caches its kernels.",
        "",
        "**How to check them.** `l1fmu check fmus/*.fmu` runs fmpy's validation and the",
        "conformance checklist; `fmpy simulate fmus/l1fmu_rov.fmu` runs one.",
        "",
        "| FMU | type | what it is |",
        "|---|---|---|",
    ]
    for name in package.names():
        cls = package.get(name)
        lines.append(f"| `{model_identifier(name)}.fmu` | `{name}` | {_cell(cls.summary)} |")
    for name in package.names():
        cls = package.get(name)
        lines += ["", f"## {model_identifier(name)}.fmu", "", _cell(cls.summary), "",
                  "| variable | causality | type | shape | unit | start | description |",
                  "|---|---|---|---|---|---|---|"]
        for var in sorted(cls.variables(), key=lambda v: _CAUSALITY_ORDER[v.causality]):
            causality = var.causality if var.causality != "parameter" else \
                f"parameter ({var.variability or 'fixed'})"
            shape = "×".join(map(str, var.shape)) or "scalar"
            lines.append(f"| `{var.name}` | {causality} | {var.type} | {shape} | "
                         f"{_cell(_unit(var))} | {_cell(_start(var))} | {_cell(var.description)} |")
    return "\n".join(lines) + "\n"


def _post_process(built: Path, target: Path, description: bytes, mid: str, layer: bytes,
                  resources: dict[str, bytes]) -> None:
    with zipfile.ZipFile(built) as zin:
        entries = {info.filename: zin.read(info) for info in zin.infolist()
                   if not info.is_dir() and (not info.filename.startswith("binaries/")
                                             or info.filename.startswith("binaries/linux64/"))}
    entries.update((f"resources/{rel}", data) for rel, data in resources.items())
    entries["modelDescription.xml"] = description
    binary = f"binaries/linux64/{mid}.so"
    entries[f"binaries/linux64/{WRAPPED_LIBRARY}"] = entries.pop(binary)
    entries[binary] = layer

    def write(tmp: Path) -> None:
        with deferred_signals():
            with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
                for name in sorted(entries):
                    info = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
                    info.compress_type = zipfile.ZIP_DEFLATED
                    executable = name.endswith((".so", ".dll", ".dylib"))
                    info.external_attr = (0o755 if executable else 0o644) << 16
                    zout.writestr(info, entries[name])
        check_signals()  # before the rename: an interrupt removes the partial file

    # several processes may export into one folder at once: no reader sees a half-written FMU
    write_atomically(target, write, ".fmu.tmp")
