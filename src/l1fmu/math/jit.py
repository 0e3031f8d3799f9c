"""The one numba decorator of l1fmu's compiled code."""

from __future__ import annotations

from numba import njit

jit = njit(cache=True, error_model="numpy")
"""Compiled and cached, and never raising: ``error_model="numpy"`` makes a division by zero
give inf or nan instead of an exception, so the code can run from C without the interpreter
(the FMU's native data plane)."""
