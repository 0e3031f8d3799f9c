"""Instantiation of every l1fmu FMU in a fresh process, warm and cold, in a native and a Python
host.

* native host: the plain C host ``tests/fixtures/fmi_host.c`` with ``PATH=/usr/bin:/bin`` (and
  this process's XDG_CACHE_HOME): ``instantiate`` is its fmi2Instantiate alone, ``process`` the
  whole process (loading the layer, which probes and starts the interpreter, instantiation,
  one 1 ms step, exit);
* Python host: fmpy's ``FMU2Slave.instantiate`` in a fresh process of this interpreter (fmpy
  and the extraction not counted), then a second instance of the same FMU in that process;
* warm: the FMU code cache holds the FMU's code with its compiled kernels (as after
  ``l1fmu export`` on this machine); cold: an empty cache (a new machine or environment: the
  first instantiation copies the code and numba compiles it), one fresh cache per FMU.

Run with ``python benchmarks/bench_fmu_instantiate.py [--names rov blf_6dof] [--repeat 3]
[--no-cold]``. It exports the FMUs into a temporary folder; warm figures are medians of the
repeats. Cold runs take a while (numba compiles each component, several seconds each).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import fmpy
from fmpy import read_model_description

from l1fmu import components
from l1fmu.fmi.export import export, fmu_path

ROOT = Path(__file__).resolve().parents[1]

_PYTHON_HOST = r'''
import json, sys, time
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

path = sys.argv[1]
md = read_model_description(path)
times = []
for k in range(2):
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName=f"i{k}")
    t0 = time.perf_counter()
    fmu.instantiate()
    times.append(time.perf_counter() - t0)
print(json.dumps(times))
'''


def _host_binary(folder: Path) -> Path:
    cc = shutil.which("cc") or shutil.which("gcc")
    out = folder / "fmi_host"
    subprocess.run([cc, "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror",
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-o", str(out),
                    str(ROOT / "tests" / "fixtures" / "fmi_host.c"), "-ldl", "-lpthread", "-lm"],
                   check=True)
    return out


def _env(cache: str | None) -> dict[str, str]:
    env = {"PATH": "/usr/bin:/bin"}
    if cache:
        env["XDG_CACHE_HOME"] = cache
    return env


def native(host: Path, fmu: Path, folder: Path, cache: str | None) -> tuple[float, float]:
    """(fmi2Instantiate, whole process) seconds of one C-host run on ``fmu``."""
    if not folder.exists():
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(folder)
    md = read_model_description(str(fmu))
    t0 = time.perf_counter()
    proc = subprocess.run([str(host), "--threads=1", str(folder), md.coSimulation.modelIdentifier,
                           md.guid, "0.001", "1", "--"], capture_output=True, text=True,
                          env=_env(cache), timeout=900)
    wall = time.perf_counter() - t0
    if proc.returncode:
        raise RuntimeError(f"{fmu.name}: the C host failed:\n{proc.stderr[-2000:]}")
    line = next(x for x in proc.stderr.splitlines() if x.startswith("instantiate_s "))
    return float(line.split()[1]), wall


def python(fmu: Path, cache: str | None) -> tuple[float, float]:
    """(first, second) fmpy instantiation seconds in a fresh process."""
    env = dict(os.environ)
    if cache:
        env["XDG_CACHE_HOME"] = cache
    proc = subprocess.run([sys.executable, "-c", _PYTHON_HOST, str(fmu)], capture_output=True,
                          text=True, env=env, timeout=900)
    if proc.returncode:
        raise RuntimeError(f"{fmu.name}: the fmpy host failed:\n{proc.stderr[-2000:]}")
    first, second = json.loads(proc.stdout.strip().splitlines()[-1])
    return first, second


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--names", nargs="*", default=components.names())
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--no-cold", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-instantiate-") as tmp:
        tmp = Path(tmp)
        export(args.names, out=tmp / "fmus")
        host = _host_binary(tmp)
        cache = os.environ.get("XDG_CACHE_HOME")
        print(f"{'FMU':<16} {'native warm':>12} {'(process)':>10} {'fmpy warm':>10} "
              f"{'2nd inst.':>10} {'native cold':>12} {'fmpy cold':>10}   (s)")
        for name in args.names:
            fmu = fmu_path(name, tmp / "fmus")
            runs = [native(host, fmu, tmp / f"x-{name}", cache) for _ in range(args.repeat)]
            in_python = [python(fmu, cache) for _ in range(args.repeat)]
            row = [statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs),
                   statistics.median(r[0] for r in in_python),
                   statistics.median(r[1] for r in in_python)]
            if not args.no_cold:
                row.append(native(host, fmu, tmp / f"c-{name}", str(tmp / f"cold-n-{name}"))[0])
                row.append(python(fmu, str(tmp / f"cold-p-{name}"))[0])
            cells = "".join(f"{v:>{w}.3f} " for v, w in zip(row, (12, 10, 10, 10, 12, 10)))
            print(f"{name:<16} {cells}", flush=True)
        print(f"\nwarm: median of {args.repeat}; native instantiate excludes loading the layer "
              "(the probe and the interpreter's start), which (process) includes")


if __name__ == "__main__":
    main()
