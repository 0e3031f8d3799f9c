"""Single-link manipulator of case study I (paper eq. 54-55, with the two print errors corrected).

In state form, x = [φ, φ̇]:

    ẋ = A_m x + b (ω u + τ_d + θ(t)ᵀ x + σ(t)),   A_m = [[0, 1], [−1, −1.4]],  b = [0, 1]

with the paper's time-varying uncertainty

    θ(t) = [sin(0.5πt) + cos(πt),  −1 + 0.1 sin(3πt)],   σ(t) = cos(φ) + 2 sin(πt) + cos(1.4πt)

or, in ``constant`` mode, θ = ``theta_const`` and σ = ``sigma_const`` (no cos φ term), so that the
plant is time-invariant and a Lyapunov function of the closed loop can be checked for decrease.
``b = [0, 1]`` and ``D(t)φ`` (not ``D(t)φ̇``) are the corrections; see docs/paper-notes.md.
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray, cfunc

from ..math.integrators import make_rk4
from ..math.jit import jit
from .base import RK4_STEP, Component, Variable
from .kernel import KERNEL_OPTIONS, KERNEL_SIGNATURE, STATUS_BAD_SUBSTEP, finite_status, substeps

_TIME_VARYING, _CONSTANT = 0.0, 1.0
_MODES = {"time_varying": _TIME_VARYING, "constant": _CONSTANT}


@jit
def _uncertainty(t, phi, p):
    """True ``(θ1, θ2, σ)`` at time ``t`` and angle ``phi``; ``p`` as built by ``_params``."""
    if p[0] == _CONSTANT:
        return p[2], p[3], p[4]
    theta1 = math.sin(0.5 * math.pi * t) + math.cos(math.pi * t)
    theta2 = -1.0 + 0.1 * math.sin(3.0 * math.pi * t)
    sigma = math.cos(phi) + 2.0 * math.sin(math.pi * t) + math.cos(1.4 * math.pi * t)
    return theta1, theta2, sigma


@jit
def _rhs(t, x, u, p):
    """``ẋ`` for ``x = [φ, φ̇]``, ``u = [τ, τ_d]``, ``p = [mode, ω, θ_c1, θ_c2, σ_c]``."""
    theta1, theta2, sigma = _uncertainty(t, x[0], p)
    dx = np.empty(2)
    dx[0] = x[1]
    dx[1] = (-x[0] - 1.4 * x[1]
             + p[1] * u[0] + u[1] + theta1 * x[0] + theta2 * x[1] + sigma)
    return dx


@jit
def _outputs(t, x, p):
    """Outputs ``[φ, φ̇, θ1, θ2, σ]`` at time ``t``."""
    theta1, theta2, sigma = _uncertainty(t, x[0], p)
    return np.array([x[0], x[1], theta1, theta2, sigma])


_rk4 = make_rk4(_rhs)

# Layout of the kernel's p: the uncertainty mode, then the offsets in values of omega,
# theta_const, sigma_const, rk4_step, INPUTS and OUTPUTS.
K_MODE, K_OMEGA, K_THETA, K_SIGMA, K_RK4, K_U, K_Y = range(7)
INPUTS = ("tau", "tau_d")
"""The kernel's ``u`` (2 values), in this order."""
OUTPUTS = ("eta", "nu", "theta_true", "sigma_true")
"""What ``_outputs`` returns (5 values), in this order."""


@jit
def kernel(t, h, values, x, p):
    """One communication step of the plant (see ``kernel.py`` for the contract); the tunable
    ω, θ and σ are read from ``values`` at every step."""
    n = substeps(h, values[int(p[K_RK4])])
    if n == 0:
        return STATUS_BAD_SUBSTEP
    o_theta, o_u, o_y = int(p[K_THETA]), int(p[K_U]), int(p[K_Y])
    q = np.array([p[K_MODE], values[int(p[K_OMEGA])], values[o_theta], values[o_theta + 1],
                  values[int(p[K_SIGMA])]])
    x[:] = _rk4(t, x, h, n, values[o_u:o_u + 2], q)
    y = values[o_y:o_y + 5]
    y[:] = _outputs(t + h, x, q)
    return finite_status(x, y)


@cfunc(KERNEL_SIGNATURE, **KERNEL_OPTIONS)
def native_kernel(t, h, values, n_values, x, n_x, p, n_p):
    """``kernel`` as a C callback for the FMU's native data plane."""
    return kernel(t, h, carray(values, n_values), carray(x, n_x), carray(p, n_p))


class SingleLinkPlant(Component):
    """Single-link manipulator ``ẋ = A_m x + b (ω τ + τ_d + θᵀx + σ)``, x = [φ, φ̇].

    ``tau_d`` is a matched disturbance added to the effective input ``ω τ`` (it enters as the
    paper's σ does, i.e. already divided by the inertia J). ``theta_true`` and ``sigma_true``
    are the true uncertainties at the output time, for plotting against a controller's
    estimates.
    """

    type_name = "single_link"
    summary = "Single-link manipulator of case study I with time-varying or constant uncertainty"
    VARIABLES = (
        Variable("omega", "parameter", "", 1.5, variability="tunable",
                 description="Input gain ω = 1/J multiplying tau"),
        Variable("uncertainty", "parameter", start="time_varying", type="String",
                 choices=tuple(_MODES),
                 description="time_varying: the paper's θ(t), σ(t); constant: θ = theta_const, "
                             "σ = sigma_const"),
        Variable("theta_const", "parameter", ("1/s2", "1/s"), (1.0, -1.0), (2,),
                 variability="tunable",
                 description="θ in constant mode (default θ(0) of the time-varying profile)"),
        Variable("sigma_const", "parameter", "rad/s2", 0.5, variability="tunable",
                 description="σ in constant mode"),
        Variable("phi0", "parameter", "rad", 0.0, description="Initial angle φ(t0)"),
        Variable("phi_dot0", "parameter", "rad/s", 0.0, description="Initial rate φ̇(t0)"),
        RK4_STEP,
        Variable("tau", "input", "N.m", 0.0, (1,), optional=True,
                 description="Control torque u (zero when unconnected)"),
        Variable("tau_d", "input", "N.m", 0.0, (1,), optional=True,
                 description="Matched disturbance added to ω u (J-normalised, like σ)"),
        Variable("eta", "output", "rad", 0.0, (1,), description="Angle φ"),
        Variable("nu", "output", "rad/s", 0.0, (1,), description="Angular rate φ̇"),
        Variable("theta_true", "output", ("1/s2", "1/s"), 0.0, (2,),
                 description="True θ at the output time"),
        Variable("sigma_true", "output", "rad/s2", 0.0, (1,),
                 description="True σ at the output time"),
    )

    kernel = staticmethod(kernel)
    native_kernel = native_kernel

    def _prepare(self) -> np.ndarray:
        return np.array([_MODES[str(self.options["uncertainty"])], *(self.offset(name) for name in (
            "omega", "theta_const", "sigma_const", "rk4_step")), self._layout.span(INPUTS, 2).start,
            self._layout.span(OUTPUTS, 5).start], dtype=float)

    def _initialize(self, t0: float) -> None:
        self.x = np.array([self.v("phi0")[0], self.v("phi_dot0")[0]])
        q = np.array([self.p[K_MODE], self.v("omega")[0], *self.v("theta_const"),
                      self.v("sigma_const")[0]])
        o_y = int(self.p[K_Y])
        self.values[o_y:o_y + 5] = _outputs(t0, self.x, q)
