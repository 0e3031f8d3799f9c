"""The first Python an l1fmu FMU runs: it checks the host's Python and loads the FMU's own code.

Every FMU carries the l1fmu code it runs as a package of its own name, ``l1fmu_code_<digest>``
(in ``resources/``, digest of its files), and ships this module as ``resources/l1fmu_boot.py``
(standard library only). The FMU's entry module calls ``load``, which

* checks that this Python can run the code: the CPython minor version of the export and the
  packages of ``resources/l1fmu_build.json`` (numpy, scipy, numba at their minimum versions);
* copies the package once into the FMU code cache, ``$XDG_CACHE_HOME/l1fmu/fmu-code/<package>``
  (default ``~/.cache``), in one rename, so that numba's cache of its kernels (kept beside
  the sources) survives the FMU's extraction into a new folder for every instance; when the
  cache cannot be used the code runs from the extraction folder (numba then compiles at every
  instantiation, a note in ``NOTES`` says so);
* imports the package from there under its own name, never an ``l1fmu`` installed elsewhere.

When the code cannot run, ``load`` hands one line saying what is missing to the FMU's native
layer (``l1fmu_refuse``), which logs it as the reason fmi2Instantiate returns NULL.

Run as a script (``python l1fmu_boot.py RESOURCES``) it is the native layer's probe of a
candidate interpreter: it prints ``ok<TAB>executable<TAB>libpython`` or ``no<TAB>reason``.
"""

from __future__ import annotations

import ctypes
import importlib
import importlib.util
import json
import os
import platform
import shutil
import sys
import sysconfig
import tempfile
import threading
from pathlib import Path

BUILD_INFO = "l1fmu_build.json"
"""File in ``resources/`` with the build: digest, package, Python version, requirements."""

NOTES: list[str] = []
"""Warnings for the FMU's log (the adapter logs them at instantiation)."""

_LOCK = threading.RLock()


def cache_root() -> Path:
    """The FMU code cache: ``$XDG_CACHE_HOME/l1fmu/fmu-code``, default ``~/.cache/...``
    (a relative XDG_CACHE_HOME is ignored, as the XDG specification says)."""
    base = os.environ.get("XDG_CACHE_HOME", "")
    return (Path(base) if os.path.isabs(base) else Path.home() / ".cache") / "l1fmu" / "fmu-code"


def materialize(source: Path, package: str) -> tuple[Path | None, str | None]:
    """The cached copy of the package folder ``source``, made first if missing.

    Safe for concurrent processes: the copy is made under a temporary name and renamed into
    place; a process that loses the race uses the winner's copy.

    Returns
    -------
    (folder, None), or (None, why the cache cannot be used).
    """
    try:
        target = cache_root() / package
        if (target / "__init__.py").is_file():
            return target, None
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{package}.", dir=target.parent))
        try:
            shutil.copytree(source, tmp, dirs_exist_ok=True,
                            ignore=shutil.ignore_patterns("__pycache__"))
            os.chmod(tmp, 0o755)
            try:
                os.rename(tmp, target)
            except OSError:
                if not (target / "__init__.py").is_file():
                    raise
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return target, None
    except (OSError, RuntimeError) as exc:
        return None, str(exc)


def _version_key(version: str) -> tuple[int, ...]:
    """``"1.26.4"`` → (1, 26, 4); up to the first part that is not a plain number
    (``"2.0rc1"`` → (2, 0))."""
    key = []
    for part in version.split("."):
        n = 0
        while n < len(part) and part[n].isdigit():
            n += 1
        if n:
            key.append(int(part[:n]))
        if n == 0 or n < len(part):
            break
    return tuple(key)


def requirement_problem(info: dict) -> str | None:
    """Why this Python cannot run the FMU described by ``info`` (the build record), or None:
    every missing and every too old package, in one line."""
    exe = sys.executable or "this Python"
    have = "%d.%d" % sys.version_info[:2]
    if sys.implementation.name != "cpython" or have != info["python"]:
        return (f"{exe} is {sys.implementation.name} {platform.python_version()}, this FMU "
                f"needs CPython {info['python']}")
    from importlib import metadata

    missing, old = [], []
    for name, minimum in info["requirements"]:
        if importlib.util.find_spec(name) is None:
            missing.append(f"{name} >= {minimum}")
            continue
        try:
            version = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
        if _version_key(version) < _version_key(minimum):
            old.append(f"{name} >= {minimum} needed, {version} found")
    problems = [f"{', '.join(missing)} not importable from {exe}"] if missing else []
    problems += [f"{problem} by {exe}" for problem in old]
    return "; ".join(problems) or None


def libpython() -> str | None:
    """Path of this interpreter's shared libpython, or None (a static build)."""
    name = sysconfig.get_config_var("INSTSONAME") or ""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    if ".so" not in name:
        return None
    for folder in (libdir, os.path.join(libdir, sysconfig.get_config_var("MULTIARCH") or ""),
                   os.path.join(sys.base_prefix, "lib")):
        if os.path.isfile(os.path.join(folder, name)):
            return os.path.join(folder, name)
    return None


def probe(resources: Path) -> str:
    """The probe's answer line for this interpreter (see the module)."""
    try:
        info = json.loads((resources / BUILD_INFO).read_text())
    except (OSError, ValueError) as exc:
        return f"no\tcannot read {resources / BUILD_INFO}: {exc}"
    problem = requirement_problem(info)
    if problem is None and libpython() is None:
        problem = f"{sys.executable} has no shared libpython (a static build)"
    return f"no\t{problem}" if problem else f"ok\t{sys.executable}\t{libpython()}"


def _refuse(resources: Path, model_identifier: str, message: str):
    """Hand ``message`` to the FMU's native layer as the reason of the failing fmi2Instantiate,
    then raise ImportError (pythonfmu's instantiation then fails)."""
    layer = resources.parent / "binaries" / "linux64" / f"{model_identifier}.so"
    try:
        lib = ctypes.CDLL(str(layer), mode=os.RTLD_NOLOAD | os.RTLD_NOW)
    except OSError:
        lib = None
    if lib is not None:
        try:
            refuse = lib.l1fmu_refuse
            refuse.argtypes = [ctypes.c_char_p]
            refuse(message.encode(errors="replace"))
        except AttributeError:
            pass
        finally:
            import _ctypes

            _ctypes.dlclose(lib._handle)
    raise ImportError(message)


def import_carried(package: str, folder: Path):
    """Import ``package`` from ``folder`` (under its own name, wherever sys.path points) and
    return its ``fmi.adapter``; on failure nothing of it stays in ``sys.modules``."""
    spec = importlib.util.spec_from_file_location(package, folder / "__init__.py",
                                                  submodule_search_locations=[str(folder)])
    assert spec is not None and spec.loader is not None, "a .py file has a source loader"
    module = importlib.util.module_from_spec(spec)
    sys.modules[package] = module
    try:
        spec.loader.exec_module(module)
        return importlib.import_module(package + ".fmi.adapter")
    except BaseException:
        for name in [n for n in sys.modules if n == package or n.startswith(package + ".")]:
            del sys.modules[name]
        raise


def load(entry: str, model_identifier: str, package: str):
    """The carried ``fmi.adapter`` module of the FMU whose entry module is the file ``entry``.

    Raises
    ------
    ImportError
        With one line saying what is missing (also handed to the native layer).
    """
    with _LOCK:
        adapter = sys.modules.get(package + ".fmi.adapter")
        if adapter is not None:
            return adapter
        resources = Path(entry).parent
        try:
            info = json.loads((resources / BUILD_INFO).read_text())
        except (OSError, ValueError) as exc:
            _refuse(resources, model_identifier,
                    f"l1fmu: cannot read {resources / BUILD_INFO}: {exc}")
        problem = requirement_problem(info)
        if problem is not None:
            _refuse(resources, model_identifier, f"l1fmu: {problem}")
        folder, why = materialize(resources / package, package)
        if folder is None:
            folder = resources / package
            NOTES.append(f"the FMU code cache {cache_root()} cannot be used ({why}): the code "
                         "runs from the FMU's extraction folder, where numba compiles its "
                         "kernels at every instantiation")
        try:
            return import_carried(package, folder)
        except Exception as exc:
            _refuse(resources, model_identifier, f"l1fmu: importing the FMU's code with "
                    f"{sys.executable} failed: {type(exc).__name__}: {exc}")


if __name__ == "__main__":
    print(probe(Path(sys.argv[1])))
