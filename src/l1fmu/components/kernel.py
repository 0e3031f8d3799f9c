"""The compiled step kernels every component advances with, and their status codes.

A kernel is a pure numba function ``kernel(t, h, values, x, p) -> status``: it advances the
component from ``t`` to ``t + h`` (s) with the inputs in ``values`` held, updating the
internal state ``x`` and the outputs in ``values`` in place. ``p`` holds whatever the kernel
needs besides (packed parameters and the offsets of its variables in ``values``), derived
by the component's ``_prepare``. A kernel never raises: it is compiled with
``error_model="numpy"`` (a division by zero gives inf, not an exception) and reports a
failure through its status, so the same code can run from C without the interpreter.

Each component module also compiles its kernel as a C callback (``native_kernel``) with
``KERNEL_SIGNATURE``; the FMU's native data plane calls that address directly.
"""

from __future__ import annotations

import math
from typing import Literal, Protocol, TypedDict

import numpy as np
from numba import types

from ..math.jit import jit
from ..timegrid import TIME_TOLERANCE


class Kernel(Protocol):
    """A compiled step ``kernel(t, h, values, x, p) -> status`` (t, h in s; status 0 is OK)."""

    def __call__(self, t: float, h: float, values: np.ndarray, x: np.ndarray, p: np.ndarray,
                 /) -> int: ...


KERNEL_SIGNATURE = types.int32(
    types.float64, types.float64,
    types.CPointer(types.float64), types.int64,
    types.CPointer(types.float64), types.int64,
    types.CPointer(types.float64), types.int64)
"""C signature ``int32 kernel(t, h, values, n_values, x, n_x, p, n_p)`` of a native kernel."""


class CFuncOptions(TypedDict):
    """Keyword options of ``numba.cfunc`` that the native kernels set."""

    cache: bool
    error_model: Literal["python", "numpy"]


KERNEL_OPTIONS: CFuncOptions = {"cache": True, "error_model": "numpy"}
"""numba ``cfunc`` options of every native kernel."""

STATUS_OK = 0
STATUS_NONFINITE = 1
STATUS_BAD_SUBSTEP = 2
STATUS_BARRIER = 3
STATUS_NEEDS_PREPARATION = -1

MESSAGES = {
    STATUS_NONFINITE: "the state or an output became non-finite",
    STATUS_BAD_SUBSTEP: "rk4_step must be positive and finite",
    STATUS_BARRIER: "a barrier constraint was violated at the previous communication point "
                    "(on_violation = \"stop\": the run stops there)",
    STATUS_NEEDS_PREPARATION: "the step needs a preparation the kernel cannot do",
}
"""What each failure status means; the native layer logs the same texts."""


class KernelFailure(RuntimeError):
    """A kernel returned a failure status.

    Attributes
    ----------
    status : int
        One of the ``STATUS_*`` codes.
    """

    def __init__(self, status: int, t: float) -> None:
        super().__init__(f"step from t = {t:.9g} s: {MESSAGES.get(status, f'status {status}')}")
        self.status = status


@jit
def substeps(h, dt_max):
    """Number of equal RK4 sub-steps for a step of ``h`` s with sub-steps at most ``dt_max``;
    0 when ``dt_max`` is not positive and finite."""
    if not (dt_max > 0.0 and dt_max < math.inf):
        return 0
    n = math.ceil(h / dt_max - TIME_TOLERANCE)
    return max(1, n)


@jit
def finite_status(a, b):
    """``STATUS_OK`` if every element of ``a`` and ``b`` is finite, else ``STATUS_NONFINITE``."""
    total = 0.0
    for i in range(a.shape[0]):
        total += a[i] * 0.0
    for i in range(b.shape[0]):
        total += b[i] * 0.0
    return STATUS_OK if total == 0.0 else STATUS_NONFINITE
