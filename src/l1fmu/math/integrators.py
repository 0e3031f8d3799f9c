"""Fixed-step integrators compiled with numba.

``make_rk4(rhs)`` turns a compiled right-hand side ``rhs(t, x, u, p) -> dx/dt`` into a compiled
stepper ``step(t, x, h, n, u, p) -> x(t + h)`` that takes ``n`` classical RK4 sub-steps with the
input ``u`` held constant (zero-order hold). One call per communication step keeps the Python
overhead at about a microsecond.
"""

from __future__ import annotations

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
        ``step(t, x, h, n, u, p)``: the state after ``n`` equal sub-steps covering ``h`` seconds.
    """

    @njit(error_model="numpy")
    def step(t, x, h, n, u, p):
        dt = h / n
        for i in range(n):
            ti = t + i * dt
            k1 = rhs(ti, x, u, p)
            k2 = rhs(ti + 0.5 * dt, x + 0.5 * dt * k1, u, p)
            k3 = rhs(ti + 0.5 * dt, x + 0.5 * dt * k2, u, p)
            k4 = rhs(ti + dt, x + dt * k3, u, p)
            x = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return x

    return step
