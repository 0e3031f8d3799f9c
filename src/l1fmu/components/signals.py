"""Signal sources: a reference generator and a disturbance generator.

Both are pure functions of time, so their outputs have no direct feedthrough and are exact at
every communication point (no integration).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .base import Component, Variable

GENERALISED_FORCE_UNITS = ("N", "N", "N", "N.m", "N.m", "N.m")


class ReferenceGenerator(Component):
    """Per-channel reference ``r_i(t) = offset_i + step_i(t) + amplitude_i sin(frequency_i t + phase_i)``.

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

    def _initialize(self, t0: float) -> None:
        count = int(self.options["step_count"])
        times = self.v("step_times")[:count]
        if np.any(np.diff(times) < 0):
            raise ValueError("step_times must be ascending")
        self._views = tuple(self.v(name) for name in
                            ("offset", "amplitude", "frequency", "phase", "step_times",
                             "step_values", "r"))
        self._evaluate(t0)

    def _step(self, t: float, h: float) -> None:
        self._evaluate(t + h)

    def _evaluate(self, t: float) -> None:
        _reference(t, int(self.options["step_count"]), *self._views)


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
        unit = GENERALISED_FORCE_UNITS if n == 6 else "N.m"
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

    def _initialize(self, t0: float) -> None:
        self._views = tuple(self.v(name) for name in
                            ("amplitude", "bias", "amplitudes", "frequencies", "phases", "tau_d"))
        self._evaluate(t0)

    def _step(self, t: float, h: float) -> None:
        self._evaluate(t + h)

    def _evaluate(self, t: float) -> None:
        _disturbance(t, *self._views)


@njit(cache=True)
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


@njit(cache=True)
def _disturbance(t, amplitude, bias, amplitudes, frequencies, phases, tau_d):
    """Write ``d(t)`` of a disturbance generator (see ``DisturbanceGenerator``) into ``tau_d``."""
    for i in range(tau_d.shape[0]):
        total = bias[i]
        for k in range(amplitudes.shape[1]):
            total += amplitudes[i, k] * math.sin(frequencies[i, k] * t + phases[i, k])
        tau_d[i] = amplitude[0] * total


def _variant(base: type[Component], name: str, channels: int, size: int) -> type[Component]:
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
