"""The one tolerance for comparing times and counting steps.

Times are sums and products of decimal steps that binary floating point does not hold exactly
(``0.1 + 0.2 != 0.3``; 1000 steps of 0.001 s do not add up to 1.0), so "is ``stop - start`` a
whole number of steps", "is the FMU at ``t``", "how many sub-steps of at most ``dt`` fit in
``h``" and "at which step does an event at ``t`` apply" are decided to within ``TIME_TOLERANCE``.
"""

from __future__ import annotations

TIME_TOLERANCE = 1e-9
"""Relative tolerance of time comparisons: of ``max(1 s, |t|)`` for times, of one step for step
counts.

Why 1e-9: the rounding it must absorb is a few ulps per step, at most about ``n · 1.1e-16``
relative after ``n`` steps (1e-10 for a million steps). The differences it must keep are far
larger: a step count is off by a billionth of a step at most, and a time by a billionth of
``max(1 s, |t|)``, 1 µs at a 1000 s horizon, a thousandth of a 1 ms step. The FMU's native layer
(``fmi/native/layer.c``, ``TIME_EPS``) uses the same value for its doStep time check;
``tests/test_timegrid.py`` holds the two equal.
"""
