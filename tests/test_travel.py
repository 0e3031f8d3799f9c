"""FMUs that travel: they carry their own code, run where the exporting environment is gone, in
a Python environment without l1fmu, refuse clearly where a package is missing, ignore a changed
installed l1fmu, are rebuilt when their build differs, and come out of a wheel install; and
fmus/README.md agrees with the interfaces.

The environments are made without downloading anything: venvs without pip whose path file
points at this environment's site-packages (the runtime packages), which does not make l1fmu
importable (its editable install is a path file there, which a plain path entry does not run).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

import l1fmu
from l1fmu import components
from l1fmu.fmi.folder import ensure_fmus, stale_fmus
from l1fmu.errors import L1fmuError
from l1fmu.fmi import boot
from l1fmu.fmi.export import (DEFAULT_FOLDER, RUNTIME_REQUIREMENTS, build_digest,
                              carried_files, export, fmu_path, read_build_info, readme_text)

from fmu_helpers import (H, close_fmu, host_process, native_env, open_fmu, output_vrs, run_fmu,
                         run_in_process)

ROOT = Path(__file__).resolve().parents[1]
SITE = Path(np.__file__).resolve().parents[1]
"""This environment's site-packages: the runtime packages the other environments borrow."""
SOURCE = Path(l1fmu.__file__).resolve().parents[1]
MINOR = "%d.%d" % sys.version_info[:2]
STEPS = 200


def _venv(path: Path, *paths: Path) -> Path:
    """A venv at ``path`` (no pip) whose site-packages has a path file with ``paths``; its
    python."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(path)], check=True)
    site = path / "lib" / f"python{MINOR}" / "site-packages"
    (site / "borrowed.pth").write_text("".join(f"{p}\n" for p in paths))
    return path / "bin" / "python"


def _run(python: Path, code: str, *args, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([str(python), "-c", code, *map(str, args)], capture_output=True,
                          text=True, timeout=600, env=env)


@pytest.fixture(scope="module")
def runtime_python(tmp_path_factory) -> Path:
    """Python of an environment with the runtime packages (this one's site-packages) but no
    l1fmu."""
    python = _venv(tmp_path_factory.mktemp("envs") / "B", SITE)
    assert _run(python, "import numba, scipy, fmpy").returncode == 0
    assert "No module named 'l1fmu'" in _run(python, "import l1fmu").stderr
    return python


@pytest.fixture(scope="module")
def python_without_numba(tmp_path_factory) -> Path:
    """Python of an environment with every package of this one but numba (and l1fmu)."""
    base = tmp_path_factory.mktemp("envs")
    site = base / "site"
    site.mkdir()
    for entry in SITE.iterdir():
        if not entry.name.startswith(("numba", "l1fmu", "__editable__")):
            (site / entry.name).symlink_to(entry)
    python = _venv(base / "B2", site)
    assert _run(python, "import numpy, fmpy").returncode == 0
    assert "No module named 'numba'" in _run(python, "import numba").stderr
    return python


def _host(host: Path, fmu: Path, folder: Path, env: dict, sets: dict[int, float],
          outputs: list[int]) -> subprocess.CompletedProcess:
    """The C host on ``fmu`` (extracted into ``folder``) for STEPS steps."""
    return host_process(host, fmu, folder, STEPS, sets, outputs, env)


_FMPY_SCRIPT = r'''
import ctypes, json, sys
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.logging import addLoggerProxy

path, steps, h = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
sets, outputs = json.loads(sys.argv[4]), json.loads(sys.argv[5])
log = []
callbacks = fmi2CallbackFunctions()
callbacks.logger = fmi2CallbackLoggerTYPE(
    lambda env, inst, status, cat, msg: log.append([status, msg.decode()]))
callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
addLoggerProxy(ctypes.byref(callbacks))
md = read_model_description(path)
fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                modelIdentifier=md.coSimulation.modelIdentifier, instanceName="py")
try:
    fmu.instantiate(loggingOn=True, callbacks=callbacks)
except Exception as exc:
    print(json.dumps({"failed": str(exc), "log": log}))
    sys.exit(0)
for vr, value in sets:
    fmu.setReal([vr], [value])
fmu.setupExperiment(startTime=0.0, stopTime=steps * h)
fmu.enterInitializationMode()
fmu.exitInitializationMode()
for k in range(steps):
    fmu.doStep(k * h, h)
print(json.dumps({"outputs": fmu.getReal(outputs), "log": log}))
fmu.terminate()
fmu.freeInstance()
'''


def _fmpy(python: Path, fmu: Path, sets: dict[int, float], outputs: list[int]) -> dict:
    """The FMU through fmpy in a process of ``python``: its outputs after STEPS steps (or why
    it failed) and its log lines [status, text]."""
    proc = _run(python, _FMPY_SCRIPT, fmu, STEPS, H, json.dumps(list(sets.items())),
                json.dumps(outputs))
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _rov_io() -> tuple[dict[int, float], list[int]]:
    rov = components.get("rov")
    sets = {rov.resolve("tau[1]")[0].value_reference: 200.0,
            rov.resolve("tau[6]")[0].value_reference: 30.0,
            rov.resolve("nu0[2]")[0].value_reference: -0.2}
    return sets, output_vrs(rov)


def _values(proc: subprocess.CompletedProcess) -> list[float]:
    assert proc.returncode == 0, proc.stderr[-3000:]
    return [float(line) for line in proc.stdout.split()]


def _log_lines(stderr: str, needle: str) -> list[str]:
    return [line for line in stderr.splitlines() if needle in line]


def test_an_fmu_runs_bit_identically_after_its_venv_is_deleted(native_host, runtime_python,
                                                               fmu_dir, tmp_path):
    # fmu_dir: the session's export has put this code into the cache, so nothing compiles here
    exporter = _venv(tmp_path / "A", SOURCE, SITE)
    proc = _run(exporter, "import sys; from l1fmu.cli import main; sys.exit(main(sys.argv[1:]))",
                "export", "rov", "--out", tmp_path / "exported")
    assert proc.returncode == 0, proc.stderr[-3000:]
    fmu = tmp_path / "exported" / "l1fmu_rov.fmu"
    assert read_build_info(fmu)["exported_with"] == str(exporter)
    sets, outputs = _rov_io()
    before = _host(native_host, fmu, tmp_path / "x0", native_env(), sets, outputs)
    chosen = _log_lines(before.stderr, "l1fmu: Python ")
    assert len(chosen) == 1 and str(exporter.parent) in chosen[0], before.stderr
    assert chosen[0].endswith("(the interpreter that exported this FMU)")
    assert "compiled" not in before.stderr, "the export compiled what the FMU runs"

    shutil.rmtree(tmp_path / "A")
    moved = tmp_path / "elsewhere" / "l1fmu_rov.fmu"
    moved.parent.mkdir()
    shutil.move(fmu, moved)
    path = f"{runtime_python.parent}:/usr/bin:/bin"
    after = _host(native_host, moved, tmp_path / "x1", native_env(PATH=path), sets, outputs)
    chosen = _log_lines(after.stderr, "l1fmu: Python ")
    assert len(chosen) == 1 and str(runtime_python.parent) in chosen[0], after.stderr
    assert f"the first python{MINOR} on PATH that can run this FMU" in chosen[0]
    assert f"{exporter} (the interpreter that exported this FMU) does not exist" in chosen[0]
    in_python = _fmpy(runtime_python, moved, sets, outputs)
    assert _values(before) == _values(after) == in_python["outputs"], "bit for bit"
    assert np.abs(_values(after)).max() > 0.01, "the outputs moved"

    empty = tmp_path / "empty"
    empty.mkdir()
    nothing = _host(native_host, moved, tmp_path / "x1", native_env(PATH=str(empty)), sets,
                    outputs)
    assert nothing.returncode == 3 and "fmi2Instantiate returned NULL" in nothing.stderr
    refusal = _log_lines(nothing.stderr, "l1fmu:")
    assert len(refusal) == 1, nothing.stderr
    assert f"no Python can run this FMU (it needs CPython {MINOR}" in refusal[0]
    assert f"{exporter} (the interpreter that exported this FMU) does not exist" in refusal[0]
    assert f"no python{MINOR} on PATH ({empty})" in refusal[0]


def test_a_python_without_numba_gets_no_instance_and_one_line_naming_numba(
        native_host, python_without_numba, fmu_file, tmp_path):
    sets, outputs = _rov_io()
    env = native_env(L1FMU_PYTHON=str(python_without_numba))
    proc = _host(native_host, fmu_file("rov"), tmp_path / "x", env, sets, outputs)
    assert proc.returncode == 3 and "fmi2Instantiate returned NULL" in proc.stderr, proc.stderr
    lines = _log_lines(proc.stderr, "l1fmu:")
    assert len(lines) == 1, proc.stderr
    minimum = RUNTIME_REQUIREMENTS["numba"]
    assert f"l1fmu: L1FMU_PYTHON={python_without_numba} cannot run this FMU: numba >= {minimum} " \
           f"not importable from {python_without_numba.parent}" in lines[0]

    # the same in a Python host: the host's own interpreter lacks numba
    result = _fmpy(python_without_numba, fmu_file("rov"), sets, outputs)
    assert "Failed to instantiate" in result["failed"]
    errors = [text for status, text in result["log"] if status >= 3]
    assert len(errors) == 1, result["log"]
    assert errors[0].startswith(f"l1fmu: numba >= {minimum} not importable from "
                                f"{python_without_numba.parent}"), errors


def _other_minor_python() -> Path | None:
    """A CPython of another minor version on this machine (pyenv's or the system's), if any."""
    candidates = sorted(Path(sys.base_prefix).parent.glob("3.*/bin/python3.*"))
    candidates += sorted(Path("/usr/bin").glob("python3.*"))
    for exe in candidates:
        match = re.fullmatch(r"python3\.(\d+)", exe.name)
        if match and int(match.group(1)) >= 8 and exe.name != f"python{MINOR}" \
                and os.access(exe, os.X_OK):
            return exe
    return None


def test_a_python_of_another_minor_version_is_refused_by_name(native_host, fmu_file, tmp_path):
    other = _other_minor_python()
    if other is None:
        pytest.skip("no CPython of another minor version on this machine")
    sets, outputs = _rov_io()
    proc = _host(native_host, fmu_file("rov"), tmp_path / "x", native_env(L1FMU_PYTHON=str(other)),
                 sets, outputs)
    assert proc.returncode == 3, proc.stderr
    lines = _log_lines(proc.stderr, "l1fmu:")
    assert len(lines) == 1, proc.stderr
    assert f"L1FMU_PYTHON={other} cannot run this FMU: {other} is cpython 3." in lines[0]
    assert lines[0].endswith(f", this FMU needs CPython {MINOR}")


_CHANGED_SCRIPT = r'''
import json, sys
sys.path.insert(0, sys.argv[1])
import l1fmu
from l1fmu import components
from l1fmu.fmi.folder import stale_fmus
from fmu_helpers import close_fmu, open_fmu, run_fmu, run_in_process

path, folder = sys.argv[2], sys.argv[3]
cls = components.get("reference_1")
fmu, unzipped = open_fmu(path)
try:
    from_fmu = run_fmu(fmu, cls, 50, {"amplitude": 1.0})
finally:
    close_fmu(fmu, unzipped)
print(json.dumps({"l1fmu": l1fmu.__file__, "stale": stale_fmus(["reference_1"], folder),
                  "fmu": from_fmu.tolist(),
                  "in_process": run_in_process(cls, 50, {"amplitude": 1.0}).tolist()}))
'''


def test_a_changed_installed_l1fmu_does_not_change_an_exported_fmu(runtime_python, fmu_dir,
                                                                   fmu_file, tmp_path):
    changed = tmp_path / "changed"
    shutil.copytree(SOURCE / "l1fmu", changed / "l1fmu",
                    ignore=shutil.ignore_patterns("__pycache__"))
    signals = changed / "l1fmu" / "components" / "signals.py"
    text = signals.read_text()
    anchor = "value = offset[i] + amplitude[i]"
    assert anchor in text, "the test changes this line of the reference generator"
    signals.write_text(text.replace(anchor, "value = 1.0 + offset[i] + amplitude[i]"))
    env = {**os.environ, "PYTHONPATH": str(changed)}
    proc = _run(runtime_python, _CHANGED_SCRIPT, Path(__file__).parent, fmu_file("reference_1"),
                fmu_dir, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["l1fmu"].startswith(str(changed))
    cls = components.get("reference_1")
    original = run_in_process(cls, 50, {"amplitude": 1.0})
    np.testing.assert_array_equal(np.array(result["in_process"]) - 1.0, original)
    fmu, unzipped = open_fmu(fmu_file("reference_1"))
    try:
        here = run_fmu(fmu, cls, 50, {"amplitude": 1.0})
    finally:
        close_fmu(fmu, unzipped)
    np.testing.assert_array_equal(np.array(result["fmu"]), here)
    assert result["stale"] == {"reference_1": "stale: its code or native layer differs from "
                                              "what `l1fmu export` builds now"}
    assert stale_fmus(["reference_1"], fmu_dir) == {}


def test_a_changed_layer_or_loader_makes_a_new_build_and_run_reexports_stale_fmus(
        fmu_file, tmp_path, capsys):
    copy = tmp_path / "copy"
    shutil.copytree(SOURCE / "l1fmu", copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert build_digest(copy) == build_digest()
    for rel in ("fmi/native/layer.c", "fmi/boot.py"):
        original = (copy / rel).read_bytes()
        (copy / rel).write_bytes(original + b"\n")
        assert build_digest(copy) != build_digest(), rel
        (copy / rel).write_bytes(original)

    folder = tmp_path / "fmus"
    folder.mkdir()
    with zipfile.ZipFile(fmu_file("reference_1")) as zin, \
            zipfile.ZipFile(fmu_path("reference_1", folder), "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename.endswith(boot.BUILD_INFO):
                data = json.dumps({**json.loads(data), "build": "0" * 64}).encode()
            zout.writestr(info, data)
    with zipfile.ZipFile(fmu_file("reference_6")) as zin, \
            zipfile.ZipFile(fmu_path("reference_6", folder), "w") as zout:
        for info in zin.infolist():
            if not info.filename.endswith(boot.BUILD_INFO):
                zout.writestr(info, zin.read(info))
    ensure_fmus(["reference_1", "reference_6"], folder)
    err = capsys.readouterr().err
    assert f"exporting {fmu_path('reference_1', folder)} (stale: its code or native layer" in err
    assert (f"exporting {fmu_path('reference_6', folder)} "
            "(stale: exported by an earlier l1fmu") in err
    for name in ("reference_1", "reference_6"):
        assert fmu_path(name, folder).read_bytes() == fmu_file(name).read_bytes()
    ensure_fmus(["reference_1", "reference_6"], folder)
    assert "exporting" not in capsys.readouterr().err


def test_code_that_imports_l1fmu_absolutely_cannot_be_carried(tmp_path):
    copy = tmp_path / "l1fmu"
    shutil.copytree(SOURCE / "l1fmu", copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert "fmi/adapter.py" in carried_files(copy) and "cli.py" not in carried_files(copy)
    rov = copy / "components" / "rov.py"
    rov.write_text(rov.read_text() + "\nimport l1fmu.cosim\n")
    with pytest.raises(L1fmuError, match="l1fmu/components/rov.py: it imports l1fmu"):
        carried_files(copy)


def test_an_unusable_code_cache_runs_the_fmu_from_its_folder_with_a_warning(
        native_host, fmu_file, tmp_path):
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    cls = components.get("reference_1")
    amplitude = cls.resolve("amplitude")[0].value_reference
    outputs = output_vrs(cls)
    proc = _host(native_host, fmu_file("reference_1"), tmp_path / "x",
                 native_env(XDG_CACHE_HOME=str(blocker)), {amplitude: 1.0}, outputs)
    warned = _log_lines(proc.stderr, "the FMU code cache")
    assert len(warned) == 1 and f"{blocker}/l1fmu/fmu-code cannot be used" in warned[0], proc.stderr
    normal = _host(native_host, fmu_file("reference_1"), tmp_path / "y", native_env(),
                   {amplitude: 1.0}, outputs)
    assert _values(proc) == _values(normal)
    assert "the FMU code cache" not in normal.stderr


def test_two_processes_filling_an_empty_code_cache_at_once_share_one_copy(native_host, fmu_file,
                                                                         tmp_path):
    cache = tmp_path / "cache"
    cls = components.get("reference_1")
    sets, outputs = {cls.resolve("amplitude")[0].value_reference: 1.0}, output_vrs(cls)
    with ThreadPoolExecutor(2) as pool:
        procs = list(pool.map(lambda k: _host(native_host, fmu_file("reference_1"),
                                              tmp_path / f"x{k}",
                                              native_env(XDG_CACHE_HOME=str(cache)), sets,
                                              outputs), range(2)))
    assert _values(procs[0]) == _values(procs[1])
    package = read_build_info(fmu_file("reference_1"))["package"]
    assert [p.name for p in (cache / "l1fmu" / "fmu-code").iterdir()] == [package]


def test_a_wheel_of_the_repository_exports_fmus_that_a_native_host_runs(native_host, fmu_file,
                                                                       tmp_path):
    tree = tmp_path / "tree"
    shutil.copytree(ROOT / "src", tree / "src",
                    ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, tree / name)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check"]
    built = subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-w",
                            str(tmp_path / "wheels"), str(tree)], capture_output=True, text=True,
                           timeout=600)
    assert built.returncode == 0, built.stdout[-2000:] + built.stderr[-2000:]
    wheel = next((tmp_path / "wheels").glob("l1fmu-*.whl"))
    with zipfile.ZipFile(wheel) as zf:
        assert {"l1fmu/fmi/native/layer.c", "l1fmu/fmi/boot.py",
                "l1fmu/cosim/steploop.c"} <= set(zf.namelist())
    env = tmp_path / "W"
    python = _venv(env)
    installed = subprocess.run([*pip, "--python", str(python), "install", "--no-deps",
                                "--no-index", str(wheel)], capture_output=True, text=True,
                               timeout=600)
    assert installed.returncode == 0, installed.stderr[-2000:]
    site = env / "lib" / f"python{MINOR}" / "site-packages"
    (site / "borrowed.pth").write_text(f"{SITE}\n")
    where = _run(python, "import l1fmu; print(l1fmu.__file__)")
    assert where.stdout.startswith(str(site / "l1fmu")), where.stdout + where.stderr
    exported = subprocess.run([str(env / "bin" / "l1fmu"), "export", "rov", "--out",
                               str(tmp_path / "fmus")], capture_output=True, text=True,
                              timeout=600)
    assert exported.returncode == 0, exported.stderr[-3000:]
    assert "warning" not in exported.stderr, exported.stderr
    sets, outputs = _rov_io()
    from_wheel = _host(native_host, tmp_path / "fmus" / "l1fmu_rov.fmu", tmp_path / "x",
                       native_env(), sets, outputs)
    assert str(env) in from_wheel.stderr and "the interpreter that exported this FMU" in \
        from_wheel.stderr
    here = _host(native_host, fmu_file("rov"), tmp_path / "y", native_env(), sets, outputs)
    assert _values(from_wheel) == _values(here)


def _readme_sections(text: str) -> dict[str, dict[str, tuple[str, str]]]:
    """``## <fmu>`` sections of fmus/README.md: variable → (causality, units)."""
    sections: dict[str, dict[str, tuple[str, str]]] = {}
    current = None
    for line in text.splitlines():
        if line.startswith("## "):
            current = sections.setdefault(line[3:], {})
        elif current is not None and line.startswith("| `"):
            cells = [c.strip() for c in line.strip("|").split(" | ")]
            current[cells[0].strip("`")] = (cells[1].split(" ")[0], cells[4])
    return sections


def test_fmus_readme_is_generated_from_the_components_and_agrees_with_the_fmus(fmu_dir):
    text = (ROOT / "fmus" / "README.md").read_text()
    assert text == readme_text(), "fmus/README.md is out of date: run `l1fmu export`"
    sections = _readme_sections(text)
    assert sorted(sections) == sorted(f"l1fmu_{n}.fmu" for n in components.names())
    for name in components.names():
        md = read_model_description(str(fmu_path(name, fmu_dir)))
        exported: dict[str, tuple[str, list[str]]] = {}
        for v in md.modelVariables:
            base = v.name.split("[")[0]
            causality, units = exported.setdefault(base, (v.causality, []))
            units.append(v.unit or (v.declaredType.unit if v.declaredType else None) or "")
        listed = sections[f"l1fmu_{name}.fmu"]
        assert sorted(listed) == sorted(exported), name
        for base, (causality, units) in exported.items():
            assert listed[base][0] == causality, (name, base)
            shown = listed[base][1].split(", ") if listed[base][1] else [""]
            assert shown == units or (len(shown) == 1 and set(units) == set(shown)), (name, base)


def test_an_export_into_the_default_folder_writes_its_readme(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    export(["reference_1"])
    assert (tmp_path / DEFAULT_FOLDER / "README.md").read_text() == readme_text()
    export(["reference_1"], out=tmp_path / "elsewhere")
    assert not (tmp_path / "elsewhere" / "README.md").exists()
