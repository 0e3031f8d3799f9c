"""Cost of one 1 ms communication step of the ROV plant versus a bare numpy rhs evaluation.

Prints microseconds per ``RovPlant.step`` (all RK4 sub-steps in one compiled call) for
``rk4_step = 1e-3`` (1 sub-step) and ``2.5e-4`` (4 sub-steps), the cost of one evaluation of
the same right-hand side as plain Python/numpy (``rhs.py_func``), and their ratio. Run with
``python benchmarks/bench_rov_step.py``.
"""

from __future__ import annotations

import timeit

import numpy as np

from l1fmu.components.kernel import substeps
from l1fmu.components.rov import RovPlant, kernel, rhs

H = 1e-3


def per_call_us(fn, repeat: int = 5, number: int = 20000) -> float:
    """Best of ``repeat`` timings of ``number`` calls, in microseconds per call."""
    return min(timeit.repeat(fn, repeat=repeat, number=number)) / number * 1e6


def plant(rk4_step: float) -> RovPlant:
    """A Minerva plant in motion, compiled and warmed up."""
    rov = RovPlant(rk4_step=rk4_step, eta0=[0, 0, 0, 0.1, 0.2, 0.3],
                   nu0=[0.5, -0.2, 0.1, 0.05, -0.04, 0.1])
    rov.enter_initialization(0.0)
    rov.exit_initialization()
    rov.v("tau")[:] = [100.0, -50.0, 20.0, 5.0, -3.0, 8.0]
    rov.step(0.0, H)
    return rov


def main() -> None:
    rov = plant(1e-3)
    u = np.concatenate([rov.v("tau"), rov.v("tau_d")])
    bare = per_call_us(lambda: rhs.py_func(0.0, rov.x, u, rov._p), number=2000)
    print(f"bare numpy rhs evaluation (rhs.py_func, 1 call): {bare:8.2f} us")
    for rk4_step in (1e-3, 2.5e-4):
        rov = plant(rk4_step)
        n = substeps(H, rk4_step)
        step = per_call_us(lambda: rov.step(0.0, H))
        compiled = per_call_us(lambda: kernel(0.0, H, rov.values, rov.x, rov.p))
        print(f"rk4_step = {rk4_step:g} s ({n} sub-step{'s' if n > 1 else ''}): "
              f"component.step {step:6.2f} us, compiled kernel {compiled:6.2f} us per 1 ms step; "
              f"step / bare rhs = {step / bare:.3f}")


if __name__ == "__main__":
    main()
