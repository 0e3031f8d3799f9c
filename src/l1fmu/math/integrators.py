"""Fixed-step integrators compiled with numba.

``make_rk4(rhs)`` turns a compiled right-hand side ``rhs(t, x, u, p) -> dx/dt`` into a compiled
stepper ``step(t, x, h, n, u, p) -> x(t + h)`` that takes ``n`` classical RK4 sub-steps with the
input ``u`` held constant (zero-order hold). One call per communication step keeps the Python
overhead at about a microsecond.

``make_rk4_into(rhs)`` is the allocation-free form for a right-hand side that writes into a
given array, ``rhs(t, x, u, p, dx, work)``: its stepper advances ``x`` in place with the stages
in caller-provided scratch. Both evaluate the same expressions, element by element, so they
give the same bits.
"""

from __future__ import annotations

import numpy as np
from numba import njit


def make_rk4(rhs):
    """Compile an RK4 stepper for a compiled right-hand side.

    Parameters
    ----------
    rhs : numba dispatcher
        ``rhs(t, x, u, p)`` returning ``dx/dt`` as a new float64 array.

    Returns
    -------
    numba dispatcher
        ``step(t, x, h, n, u, p)``: the state after ``n`` equal sub-steps covering ``h`` seconds
        (a new array).
    """

    @njit(error_model="numpy")
    def step(t, x, h, n, u, p):
        dt = h / n
        x = x.copy()
        xs = np.empty_like(x)
        for i in range(n):
            ti = t + i * dt
            k1 = rhs(ti, x, u, p)
            for j in range(x.shape[0]):
                xs[j] = x[j] + 0.5 * dt * k1[j]
            k2 = rhs(ti + 0.5 * dt, xs, u, p)
            for j in range(x.shape[0]):
                xs[j] = x[j] + 0.5 * dt * k2[j]
            k3 = rhs(ti + 0.5 * dt, xs, u, p)
            for j in range(x.shape[0]):
                xs[j] = x[j] + dt * k3[j]
            k4 = rhs(ti + dt, xs, u, p)
            for j in range(x.shape[0]):
                x[j] = x[j] + (dt / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        return x

    return step


def make_rk4_into(rhs):
    """Compile an in-place RK4 stepper for a right-hand side that writes into an array.

    Parameters
    ----------
    rhs : numba dispatcher
        ``rhs(t, x, u, p, dx, work)`` writing ``dx/dt`` into ``dx`` (a return value is
        ignored); ``work`` is passed through, as its scratch.

    Returns
    -------
    numba dispatcher
        ``step(t, x, h, n, u, p, k, work)``: ``x`` advanced in place by ``n`` equal sub-steps
        covering ``h`` seconds; ``k`` is ``(5, len(x))`` scratch for the stages.
    """

    @njit(error_model="numpy")
    def step(t, x, h, n, u, p, k, work):
        dt = h / n
        k1, k2, k3, k4, xs = k[0], k[1], k[2], k[3], k[4]
        for i in range(n):
            ti = t + i * dt
            rhs(ti, x, u, p, k1, work)
            for j in range(x.shape[0]):
                xs[j] = x[j] + 0.5 * dt * k1[j]
            rhs(ti + 0.5 * dt, xs, u, p, k2, work)
            for j in range(x.shape[0]):
                xs[j] = x[j] + 0.5 * dt * k2[j]
            rhs(ti + 0.5 * dt, xs, u, p, k3, work)
            for j in range(x.shape[0]):
                xs[j] = x[j] + dt * k3[j]
            rhs(ti + dt, xs, u, p, k4, work)
            for j in range(x.shape[0]):
                x[j] = x[j] + (dt / 6.0) * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])

    return step
