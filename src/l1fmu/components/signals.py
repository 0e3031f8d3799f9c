"""Signal sources: a reference generator and a disturbance generator.

Both are pure functions of time, so their outputs have no direct feedthrough and are exact at
every communication point (no integration).
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray, cfunc

from ..math.jit import jit
from .base import Component, Inconsistency, Variable
from .kernel import KERNEL_OPTIONS, KERNEL_SIGNATURE, finite_status
from .units import FORCE


@jit
def _reference(t, count, offset, amplitude, frequency, phase, step_times, step_values, r):
    """Write ``r(t)`` of a reference generator (see ``ReferenceGenerator``) into ``r``."""
    j = -1
    for k in range(count):
        if step_times[k] <= t:
            j = k
    for i in range(r.shape[0]):
        value = offset[i] + amplitude[i] * math.sin(frequency[i] * t + phase[i])
        if j >= 0:
            value += step_values[i, j]
        r[i] = value


@jit
def _disturbance(t, amplitude, bias, amplitudes, frequencies, phases, tau_d):
    """Write ``d(t)`` of a disturbance generator (see ``DisturbanceGenerator``) into ``tau_d``."""
    for i in range(tau_d.shape[0]):
        total = bias[i]
        for k in range(amplitudes.shape[1]):
            total += amplitudes[i, k] * math.sin(frequencies[i, k] * t + phases[i, k])
        tau_d[i] = amplitude[0] * total


@jit
def reference_kernel(t, h, values, x, p):
    """Outputs of a reference generator at ``t + h``; ``p`` = [channels, table, step_count,
    offsets of offset, amplitude, frequency, phase, step_times, step_values, r]."""
    n, k, count = int(p[0]), int(p[1]), int(p[2])
    o = p[3:].astype(np.int64)
    r = values[o[6]:o[6] + n]
    _reference(t + h, count, values[o[0]:o[0] + n], values[o[1]:o[1] + n], values[o[2]:o[2] + n],
               values[o[3]:o[3] + n], values[o[4]:o[4] + k],
               values[o[5]:o[5] + n * k].reshape((n, k)), r)
    return finite_status(r, x)


@jit
def disturbance_kernel(t, h, values, x, p):
    """Outputs of a disturbance generator at ``t + h``; ``p`` = [channels, terms, offsets of
    amplitude, bias, amplitudes, frequencies, phases, tau_d]."""
    n, k = int(p[0]), int(p[1])
    o = p[2:].astype(np.int64)
    tau_d = values[o[5]:o[5] + n]
    _disturbance(t + h, values[o[0]:o[0] + 1], values[o[1]:o[1] + n],
                 values[o[2]:o[2] + n * k].reshape((n, k)),
                 values[o[3]:o[3] + n * k].reshape((n, k)),
                 values[o[4]:o[4] + n * k].reshape((n, k)), tau_d)
    return finite_status(tau_d, x)


@cfunc(KERNEL_SIGNATURE, **KERNEL_OPTIONS)
def native_reference_kernel(t, h, values, n_values, x, n_x, p, n_p):
    """``reference_kernel`` as a C callback for the FMU's native data plane."""
    return reference_kernel(t, h, carray(values, n_values), carray(x, n_x), carray(p, n_p))


@cfunc(KERNEL_SIGNATURE, **KERNEL_OPTIONS)
def native_disturbance_kernel(t, h, values, n_values, x, n_x, p, n_p):
    """``disturbance_kernel`` as a C callback for the FMU's native data plane."""
    return disturbance_kernel(t, h, carray(values, n_values), carray(x, n_x), carray(p, n_p))


class ReferenceGenerator(Component):
    """Per-channel reference
    ``r_i(t) = offset_i + step_i(t) + amplitude_i sin(frequency_i t + phase_i)``.

    ``step_i(t)`` is the value ``step_values[i, j]`` of the last table entry ``j`` whose time
    ``step_times[j] <= t`` (entries beyond ``step_count`` are ignored), zero before the first.
    The paper's x/y step sequences of Fig. 12 are a table of five entries.
    """

    channels = 1
    table = 8
    summary = "Reference generator: constant, step-sequence table and sine per channel"

    @classmethod
    def declare(cls, channels: int, table: int) -> tuple[Variable, ...]:
        """Variable list for a given number of channels and table length."""
        n, k = channels, table
        return (
            Variable("offset", "parameter", "", 0.0, (n,), description="Constant part per channel",
                     variability="tunable"),
            Variable("step_count", "parameter", "", 0, type="Integer", min=0, max=k,
                     description=f"Number of used step-table entries (at most {k})"),
            Variable("step_times", "parameter", "s", 0.0, (k,),
                     description="Times of the step-table entries, ascending"),
            Variable("step_values", "parameter", "", 0.0, (n, k),
                     description="Step-table values [channel, entry]"),
            Variable("amplitude", "parameter", "", 0.0, (n,), variability="tunable",
                     description="Sine amplitude per channel"),
            Variable("frequency", "parameter", "rad/s", 0.0, (n,), variability="tunable",
                     description="Sine angular frequency per channel"),
            Variable("phase", "parameter", "rad", 0.0, (n,), variability="tunable",
                     description="Sine phase per channel"),
            Variable("r", "output", "", 0.0, (n,), description="Reference per channel"),
        )

    kernel = staticmethod(reference_kernel)
    native_kernel = native_reference_kernel

    def check_parameters(self) -> list[Inconsistency]:
        """``Component.check_parameters`` and: the used table entries are in ascending time."""
        problems = super().check_parameters()
        count = int(self.options["step_count"])
        times = self.v("step_times")[:count]
        down = np.flatnonzero(np.diff(times) < 0)
        if len(down):
            j = int(down[0]) + 1
            problems.append(Inconsistency(("step_times", "step_count"), (
                f"'step_times' must be ascending over the step_count = {count} used entries, "
                f"but step_times[{j + 1}] = {times[j]:g} comes after step_times[{j}] = "
                f"{times[j - 1]:g}")))
        return problems

    def _prepare(self) -> np.ndarray:
        count = int(self.options["step_count"])
        return np.array([self.channels, self.table, count, *(self.offset(name) for name in (
            "offset", "amplitude", "frequency", "phase", "step_times", "step_values", "r"))],
            dtype=float)

    def _initialize(self, t0: float) -> None:
        reference_kernel(t0, 0.0, self.values, self.x, self.p)


class DisturbanceGenerator(Component):
    """Per-channel sum of sines ``d_i(t) = amplitude (bias_i + sum_k a_ik sin(w_ik t + p_ik))``.

    The default table is zero; the paper's Fig. 5 profile is not given numerically, and its
    documented stand-in (see docs/paper-notes.md) is set by the scenarios.
    """

    channels = 1
    terms = 3
    summary = "Disturbance generator: bias plus a sum of sines per channel"

    @classmethod
    def declare(cls, channels: int, terms: int) -> tuple[Variable, ...]:
        """Variable list for a given number of channels and sine terms per channel.

        Six channels carry a generalised force (N, N, N, N.m, N.m, N.m), one a torque (N.m).
        """
        n, k = channels, terms
        unit = FORCE if n == 6 else "N.m"
        return (
            Variable("amplitude", "parameter", "", 1.0, variability="tunable",
                     description="Overall scale of the disturbance (1 = as tabulated)"),
            Variable("bias", "parameter", unit, 0.0, (n,), variability="tunable",
                     description="Constant part per channel (N or N m)"),
            Variable("amplitudes", "parameter", "", 0.0, (n, k), variability="tunable",
                     description="Sine amplitudes [channel, term] (N or N m)"),
            Variable("frequencies", "parameter", "rad/s", 0.0, (n, k), variability="tunable",
                     description="Sine angular frequencies [channel, term]"),
            Variable("phases", "parameter", "rad", 0.0, (n, k), variability="tunable",
                     description="Sine phases [channel, term]"),
            Variable("tau_d", "output", unit, 0.0, (n,),
                     description="Disturbance force/torque per channel (N or N m)"),
        )

    kernel = staticmethod(disturbance_kernel)
    native_kernel = native_disturbance_kernel

    def _prepare(self) -> np.ndarray:
        return np.array([self.channels, self.terms, *(self.offset(name) for name in (
            "amplitude", "bias", "amplitudes", "frequencies", "phases", "tau_d"))], dtype=float)

    def _initialize(self, t0: float) -> None:
        disturbance_kernel(t0, 0.0, self.values, self.x, self.p)


def _variant(base: type[ReferenceGenerator | DisturbanceGenerator], name: str, channels: int,
             size: int) -> type[Component]:
    return type(f"{base.__name__}{channels}", (base,), {
        "type_name": name, "channels": channels,
        "VARIABLES": base.declare(channels, size),
        "__doc__": f"{base.__doc__}\n\n    Variant with {channels} channel(s).",
        "__module__": __name__,
    })


Reference1 = _variant(ReferenceGenerator, "reference_1", 1, ReferenceGenerator.table)
Reference6 = _variant(ReferenceGenerator, "reference_6", 6, ReferenceGenerator.table)
Disturbance1 = _variant(DisturbanceGenerator, "disturbance_1", 1, DisturbanceGenerator.terms)
Disturbance6 = _variant(DisturbanceGenerator, "disturbance_6", 6, DisturbanceGenerator.terms)
