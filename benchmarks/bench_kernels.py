"""Cost of one 1 ms step of every component's compiled kernel, called four ways side by side.

Every component type of ``l1fmu.components.names()`` is built with its default parameters,
initialised at t = 0 and stepped once (so anything a 1 ms step needs is prepared); then one
call of its kernel ``kernel(t, h, values, x, p)`` (t advancing by 1 ms per call) is timed:

* ``component.step``: the in-process path (``Component.step``: step checks, the kernel through
  its numba dispatcher, the clock);
* the kernel through its numba dispatcher, from Python;
* its C callback (``native_kernel``, what the FMU's native data plane calls) through ctypes
  (``native_kernel.ctypes``), next to the ctypes floor of that signature (an empty numba cfunc
  of the same signature);
* the C callback called from C: a loop in a tiny C library, compiled here with ``cc``, calling
  its address (skipped, with a note, where no C compiler is found). This is the kernel's own
  cost, what the native data plane pays per doStep besides its checks.

No floating-point operation count is given: this machine exposes no hardware counters to
``perf``, numba does not show the code of cached kernels, and valgrind's ``lackey`` takes about
ten minutes per process here and counts scalar SSE arithmetic among its vector operations.

Run with ``python benchmarks/bench_kernels.py``.
"""

from __future__ import annotations

import ctypes
import itertools
import shutil
import subprocess
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np
from numba import cfunc

from l1fmu import components
from l1fmu.components.kernel import KERNEL_SIGNATURE

H = 1e-3
CALLS = 5000
"""Calls per timing from Python (best of REPEAT)."""
REPEAT = 20
C_SECONDS = 0.05
"""Target duration of one timing of the C loop (best of REPEAT)."""

_LOOP_SOURCE = r"""
#include <stdint.h>
typedef int32_t (*kernel_fn)(double, double, double *, int64_t, double *, int64_t, double *,
                             int64_t);
int32_t run_kernel(void *address, int64_t n, double t0, double h, double *v, int64_t nv,
                   double *x, int64_t nx, double *p, int64_t np) {
    kernel_fn kernel = (kernel_fn)address;
    int32_t worst = 0;
    for (int64_t i = 0; i < n; i++) {
        int32_t status = kernel(t0 + (double)i * h, h, v, nv, x, nx, p, np);
        if (status)
            worst = status;
    }
    return worst;
}
"""

@cfunc(KERNEL_SIGNATURE)
def _empty_kernel(t, h, values, n_values, x, n_x, p, n_p):
    """The ctypes floor of the kernel signature: does nothing."""
    return 0


def _per_call_us(fn, number: int = CALLS) -> float:
    """Best of REPEAT timings of ``number`` calls, in µs per call."""
    return min(timeit.repeat(fn, repeat=REPEAT, number=number)) / number * 1e6


def _pointer(a: np.ndarray):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def _build_loop(folder: Path):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None
    source = folder / "loop.c"
    source.write_text(_LOOP_SOURCE)
    library = folder / "loop.so"
    subprocess.run([cc, "-O2", "-shared", "-fPIC", "-o", str(library), str(source)], check=True)
    run = ctypes.CDLL(str(library)).run_kernel
    p = ctypes.POINTER(ctypes.c_double)
    run.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_double, ctypes.c_double,
                    p, ctypes.c_int64, p, ctypes.c_int64, p, ctypes.c_int64]
    run.restype = ctypes.c_int32
    return run


def _time_c(run, address: int, buffers) -> tuple[float, int]:
    """ns per call of the kernel at ``address`` from a C loop, and the worst status seen."""
    t0 = [1.0]

    def timed(n: int) -> tuple[float, int]:
        start = time.perf_counter()
        status = run(address, n, t0[0], H, *buffers)
        t0[0] += n * H
        return time.perf_counter() - start, status

    n, (wall, _) = 1000, timed(1000)
    n = max(1000, int(n * C_SECONDS / max(wall, 1e-9)))
    results = [timed(n) for _ in range(REPEAT)]
    return min(w for w, _ in results) / n * 1e9, max((s for _, s in results), key=abs)


def _component(name: str):
    comp = components.get(name)()
    comp.enter_initialization(0.0)
    comp.exit_initialization()
    comp.step(0.0, H)
    return comp


def _measure(name: str, run) -> dict:
    comp = _component(name)
    cls = type(comp)
    values, x, p = comp.values, comp.x, comp.p
    kernel, kernel_c = cls.kernel, cls.native_kernel.ctypes
    c_args = (_pointer(values), len(values), _pointer(x), len(x), _pointer(p), len(p))
    ticks = itertools.count(2)
    row = {"sizes": (len(values), len(x), len(p))}
    row["step"] = _per_call_us(lambda: comp.step(next(ticks) * H, H))
    row["jit"] = _per_call_us(lambda: kernel(next(ticks) * H, H, values, x, p))
    row["cfunc"] = _per_call_us(lambda: kernel_c(next(ticks) * H, H, *c_args))
    statuses = {kernel(next(ticks) * H, H, values, x, p), kernel_c(next(ticks) * H, H, *c_args)}
    if run is not None:
        row["c_ns"], status = _time_c(run, cls.native_kernel.address, c_args)
        statuses.add(status)
    row["status"] = max(statuses, key=abs)
    row["finite"] = bool(np.isfinite(values).all() and np.isfinite(x).all())
    return row


def main() -> None:
    """Print µs per kernel call of every component, each way."""
    names = components.names()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        run = _build_loop(tmp)
        floor_c = _empty_kernel.ctypes
        buf = np.zeros(4)
        bp = _pointer(buf)
        floor = _per_call_us(lambda: floor_c(0.0, H, bp, 4, bp, 4, bp, 4))
        floor_in_c = _time_c(run, _empty_kernel.address, (bp, 4, bp, 4, bp, 4))[0] \
            if run is not None else None
        rows = {name: _measure(name, run) for name in names}

    print(f"one kernel call per 1 ms step (default parameters, initialised), best of {REPEAT}; "
          f"us per call except 'from C' (ns):")
    header = (f"  {'component':14s} {'values/x/p':>11s} {'component.step':>14s} "
              f"{'dispatcher':>10s} {'cfunc ctypes':>12s} {'from C, ns':>10s} "
              f"{'dispatcher - C':>14s}")
    print(header)
    for name, r in rows.items():
        c_ns = r.get("c_ns")
        line = (f"  {name:14s} {'/'.join(map(str, r['sizes'])):>11s} {r['step']:14.3f} "
                f"{r['jit']:10.3f} {r['cfunc']:12.3f} "
                + (f"{c_ns:10.1f} {r['jit'] - c_ns * 1e-3:14.3f}" if c_ns is not None
                   else f"{'-':>10s} {'-':>14s}"))
        if r["status"] != 0 or not r["finite"]:
            line += f"   (status {r['status']}{', non-finite values' if not r['finite'] else ''})"
        print(line)
    print(f"  ctypes floor of the kernel signature (empty cfunc): {floor:.3f} us through ctypes"
          + (f", {floor_in_c:.1f} ns from C" if floor_in_c is not None else ""))
    if run is None:
        print("  'from C' skipped: no C compiler (cc or gcc) found")
    total_c = sum(r.get("c_ns", np.nan) for r in rows.values())
    print(f"  all {len(rows)} kernels once: {total_c / 1e3:.2f} us from C, "
          f"{sum(r['jit'] for r in rows.values()):.2f} us through the dispatchers, "
          f"{sum(r['step'] for r in rows.values()):.2f} us through component.step")


if __name__ == "__main__":
    main()
