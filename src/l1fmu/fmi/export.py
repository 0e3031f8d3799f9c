"""``l1fmu export``: build every component into a standalone FMI 2.0 co-simulation FMU.

Each FMU is built by pythonfmu's ``FmuBuilder`` from a generated two-line module (a subclass of
``ComponentSlave`` named after the model identifier ``l1fmu_<type>``, so module, class and
identifier are unique per FMU and any set of them loads in one process), then post-processed:

* ``modelDescription.xml`` is replaced by l1fmu's own (units, output dependencies,
  InitialUnknowns, DefaultExperiment, a GUID derived from the interface);
* the binary ``binaries/linux64/<id>.so`` is l1fmu's native layer (``native/layer.c``,
  compiled once per export against this environment's libpython); pythonfmu's library goes
  beside it as ``l1fmu_pythonfmu.so``, and pythonfmu's other platforms (win64) are left out,
  since the FMU's Python side runs only where it was exported;
* every compiled kernel is compiled and cached before the FMUs are written, so that the
  first instantiation does not compile;
* ``documentation/`` gets an index and ``externalDependencies.txt``;
* the archive is written deterministically (sorted entries, fixed timestamps), so the same
  source and environment give the same FMU file.

The FMU imports the installed ``l1fmu`` package, numpy and numba of the environment that
exported it; it refuses to instantiate when that l1fmu describes another interface.
"""

from __future__ import annotations

import contextlib
import fcntl
import html
import importlib.metadata
import os
import sys
import sysconfig
import zipfile
from dataclasses import dataclass
from pathlib import Path

from .. import __version__, components, tempdirs
from ..errors import L1fmuError
from ..notice import announce_if_slow
from ..paths import temporary_sibling
from .model_description import interface_guid, model_description_xml
from .native import WRAPPED_LIBRARY, BuildError, build_layer

PREFIX = "l1fmu_"
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_DEPENDENCIES = ("numpy", "scipy", "numba", "pythonfmu")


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
_held: dict[str, list[int]] = {}
"""Folder -> [descriptor of its locked export lock, depth], for the locks this process holds."""


@contextlib.contextmanager
def folder_lock(out: Path):
    """Hold the export lock of folder ``out`` (``.l1fmu-export.lock``, ``flock``): one process at
    a time writes FMUs into a folder, the others wait (saying so after 2 s). Re-entrant within
    a process. Readers need no lock: an FMU file appears in one rename, complete."""
    out = Path(out)
    key = str(out.resolve())
    if key in _held:
        _held[key][1] += 1
        try:
            yield
        finally:
            _held[key][1] -= 1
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
        _held[key] = [fd, 1]
        try:
            yield
        finally:
            del _held[key]
    finally:
        os.close(fd)


def export(names: list[str] | None = None, out: Path = Path("fmus")) -> list[ExportedFmu]:
    """Build FMUs of the named component types (default: all).

    Parameters
    ----------
    names : list of str, optional
        Component types (see ``l1fmu components``).
    out : path
        Destination folder, created if needed.

    Raises
    ------
    L1fmuError
        For an unknown component type, or a failed build (the native layer needs a C
        compiler, Python's headers and a shared libpython).
    """
    names = list(names) if names else components.names()
    unknown = [n for n in names if n not in components.names()]
    if unknown:
        raise L1fmuError(f"unknown component type(s) {', '.join(unknown)} "
                         f"(known: {', '.join(components.names())})")
    out = Path(out)
    results = []
    with folder_lock(out):
        tmp = tempdirs.make("export")
        try:
            _build_into(names, out, tmp, results)
        finally:
            tempdirs.remove(tmp)
    return results


def _build_into(names: list[str], out: Path, tmp: Path, results: list[ExportedFmu]) -> None:
    """Build the FMUs of ``names`` in ``tmp`` and write them into ``out``."""
    from fmpy import __file__ as fmpy_init
    from pythonfmu import FmuBuilder

    try:
        layer = build_layer(tmp / "layer.so", Path(fmpy_init).parent / "c-code")
    except BuildError as exc:
        raise L1fmuError(f"cannot export FMUs: {exc}") from None
    _compile_kernels(names)
    for name in names:
        mid = model_identifier(name)
        cls = components.get(name)
        guid = interface_guid(mid, cls)
        work = tmp / mid
        work.mkdir()
        script = work / f"{mid}.py"
        script.write_text(_script(name, mid, guid))
        docs = work / "documentation"
        docs.mkdir()
        (docs / "index.html").write_text(_index_html(cls, mid))
        (docs / "externalDependencies.txt").write_text(_external_dependencies())
        try:
            built = FmuBuilder.build_FMU(script, dest=work / "build", documentation_folder=docs)
        except Exception as exc:
            raise L1fmuError(f"pythonfmu could not build {mid}: {exc}") from exc
        finally:
            sys.modules.pop(mid, None)
        target = fmu_path(name, out)
        _post_process(Path(built), target, cls, mid, layer.read_bytes())
        results.append(ExportedFmu(name, target, guid))


def _compile_kernels(names: list[str]) -> None:
    """Initialise and step each component once in-process, so that numba compiles (or loads)
    everything the FMUs run into its cache, where the FMUs' interpreter finds it."""
    for name in names:
        comp = components.create(name)
        with announce_if_slow(f"compiling what {name} runs at initialisation (numba, once) ..."):
            comp.enter_initialization(0.0)
            comp.exit_initialization()
            comp.step(0.0, comp.default_step)


def _script(name: str, mid: str, guid: str) -> str:
    return (f'"""FMU entry module generated by `l1fmu export` for the component \'{name}\'."""\n\n'
            "import l1fmu.fmi.adapter as _adapter\n\n"
            "_adapter.hold_namespace(globals())\n\n\n"
            f"class {mid}(_adapter.ComponentSlave):\n"
            f'    """l1fmu component \'{name}\' as an FMI 2.0 co-simulation slave."""\n\n'
            f'    component_type = "{name}"\n'
            f'    built_guid = "{guid}"\n')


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


def _external_dependencies() -> str:
    versions = []
    for dist in ("l1fmu", *_DEPENDENCIES):
        try:
            versions.append(f"  {dist} {importlib.metadata.version(dist)}")
        except importlib.metadata.PackageNotFoundError:
            versions.append(f"  {dist} (not installed)")
    return "\n".join([
        "This FMU runs Python code. It needs:",
        f"* CPython {sys.version_info.major}.{sys.version_info.minor} (exported with "
        f"{sys.version.split()[0]} at {sys.executable})",
        "* these packages installed in the Python environment that loads it:",
        *versions,
        "The FMU contains no model code of its own: its module imports the installed l1fmu,",
        "and refuses to instantiate if that l1fmu describes a different interface (re-export).",
        "",
        "Platforms: linux64 only (the Python side runs where it was exported).",
        "binaries/linux64/<id>.so is l1fmu's native layer: it serves fmi2SetReal, fmi2GetReal",
        "and fmi2DoStep without Python and forwards the rest to pythonfmu's library",
        f"(binaries/linux64/{WRAPPED_LIBRARY}).",
        "Python hosts (fmpy, libcosimpy, ...) run it with their own interpreter. Native hosts",
        "(C programs, fmusim, ...): the layer loads libpython "
        f"({sysconfig.get_config_var('LIBDIR')}/{sysconfig.get_config_var('INSTSONAME')})",
        "and starts the interpreter of the exporting environment "
        f"({sys.executable}); set the environment variable L1FMU_PYTHON to another",
        "python executable (with l1fmu installed) to use that one instead.",
        "L1FMU_DATA_PLANE=python sends every call through Python (for comparisons).",
    ]) + "\n"


def _post_process(built: Path, target: Path, cls, mid: str, layer: bytes) -> None:
    with zipfile.ZipFile(built) as zin:
        entries = {info.filename: zin.read(info) for info in zin.infolist()
                   if not info.is_dir() and (not info.filename.startswith("binaries/")
                                             or info.filename.startswith("binaries/linux64/"))}
    entries["modelDescription.xml"] = model_description_xml(cls, mid)
    binary = f"binaries/linux64/{mid}.so"
    entries[f"binaries/linux64/{WRAPPED_LIBRARY}"] = entries.pop(binary)
    entries[binary] = layer
    # a name of this process's own (several processes may export into one folder at once),
    # renamed into place when complete: no reader ever sees a half-written FMU
    tmp_target = temporary_sibling(target, ".fmu.tmp")
    try:
        with zipfile.ZipFile(tmp_target, "w", zipfile.ZIP_DEFLATED) as zout:
            for name in sorted(entries):
                info = zipfile.ZipInfo(name, date_time=_ZIP_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = (0o755 if name.endswith((".so", ".dll", ".dylib")) else 0o644) << 16
                zout.writestr(info, entries[name])
        os.chmod(tmp_target, 0o644)
        tmp_target.replace(target)
    except BaseException:
        tmp_target.unlink(missing_ok=True)
        raise
