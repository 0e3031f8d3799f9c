"""6-DOF ROV plant in Fossen's form, integrated with a unit quaternion.

Equations of motion (Fossen 2021, eq. 6.2-6.4)::

    M nu' + C(nu) nu + (D_L + D_q |nu|) nu + g(eta) = omega tau + tau_d,    eta' = J(eta) nu

with ``eta = [x, y, z, phi, theta, psi]`` (NED, zyx Euler) and ``nu = [u, v, w, p, q, r]`` (body).
``M = M_RB + M_A`` with ``M_RB = [[m I, -m S(r_g)], [m S(r_g), I_o]]``, ``C = m2c(M, nu)``
(= C_RB + C_A, skew-symmetric), diagonal ``D_L`` and ``D_q``, and ``g(eta)`` from W, B, r_g, r_b
(``gvect``). Attitude is integrated as a unit quaternion, ``q' = 1/2 q (x) [0, w]``, renormalised
after every RK4 sub-step, so the plant has no Euler singularity; Euler angles are outputs only.

Parameter sets (see docs/paper-notes.md for the full account):

``minerva`` (default)
    NTNU ROV Minerva, S. M. Mo, "Development of a simulation platform for ROV systems", NTNU MSc
    thesis 2015 (as tabulated in the public ``enricoande/uuv`` repository): diagonal M_RB, M_A,
    D_L, D_q; r_g = [0, 0, 0.15] m, r_b = [0, 0, -0.12] m; the table's rotational inertias are
    taken as the inertia about the body origin ``I_o``.
``minerva_405``
    The same with m = 405 kg (the paper's Table 2 vehicle); inertias kept.
``rexrov``
    RexROV of the public uuv_simulator (``rexrov_description``): m = 1862.87 kg, principal
    inertias [525.39, 794.20, 691.23] kg m^2 (the small products of inertia are dropped), the
    full published 6x6 added mass (symmetrised, converted from uuv_simulator's FLU body axes to
    FRD by ``T M_A T``, ``T = diag(1, -1, -1, 1, -1, -1)``), linear damping
    [74.82, 69.48, 728.4, 268.8, 309.77, 105], quadratic damping
    [748.22, 992.53, 1821.01, 672, 774.44, 523.27], r_g = 0, r_b = [0, 0, -0.3] m.
``bluerov2_heavy``
    BlueROV2 Heavy, von Benzon et al., "An open-source benchmark simulator: control of a BlueROV2
    underwater robot", J. Mar. Sci. Eng. 10 (2022) 1898: m = 13.5 kg, inertias [0.26, 0.23, 0.37]
    kg m^2, added mass [6.36, 7.12, 18.68, 0.189, 0.135, 0.222], D_L [13.7, 0, 33, 0, 0.8, 0],
    D_q [141, 217, 190, 1.19, 0.47, 1.5], r_g = 0, r_b = [0, 0, -0.01] m.

Every set is neutrally buoyant by default (B = W = m g, g = 9.81 m/s^2); ``buoyancy_offset``
adds a net buoyancy. The published RexROV and BlueROV2 volumes give small net forces (a few
hundred N and about -1 N) that are deliberately not reproduced; set ``buoyancy_offset`` for them.
"""

from __future__ import annotations

import numpy as np
from numba import carray, cfunc

from ..math.gnc import euler2q
from ..math.integrators import make_rk4
from .base import RK4_STEP, Component, Variable
from .vehicles import GRAVITY, PARAMETER_SETS, RovModel, vehicle  # noqa: F401 (re-exported)
from ..math.jit import jit
from ..math.kinematics import euler_rate
from .kernel import KERNEL_OPTIONS, KERNEL_SIGNATURE, STATUS_BAD_SUBSTEP, finite_status, substeps
from .units import FORCE, POSE, RATE

# Layout of the flat parameter vector p of the compiled kernels.
P_MINV, P_M, P_DL, P_DQ, P_NET, P_MOM, P_GAIN, P_SIZE = 0, 36, 72, 78, 84, 85, 88, 89


def pack_parameters(model: RovModel, added_mass_scale: float = 1.0,
                    linear_damping_scale: float = 1.0, quadratic_damping_scale: float = 1.0,
                    net_buoyancy_scale: float = 1.0, buoyancy_offset: float = 0.0,
                    restoring_scale: float = 1.0, input_gain: float = 1.0) -> np.ndarray:
    """Flat float64 parameter vector ``p`` of ``rhs`` for a model and its uncertainty factors.

    Layout: ``M^-1`` (36, row-major), ``M`` (36, symmetrised), ``D_L`` (6), ``D_q`` (6),
    ``s (W - B)`` (1, N), ``s (W r_g - B r_b)`` (3, N m), ``omega`` (1), where
    ``B = W + net_buoyancy_scale * buoyancy_offset`` and ``s = restoring_scale``.
    """
    M = model.M_RB + added_mass_scale * model.M_A
    M = 0.5 * (M + M.T)
    B = model.W + net_buoyancy_scale * buoyancy_offset
    p = np.empty(P_SIZE)
    p[P_MINV:P_M] = np.linalg.inv(M).ravel()
    p[P_M:P_DL] = M.ravel()
    p[P_DL:P_DQ] = linear_damping_scale * model.D_L
    p[P_DQ:P_NET] = quadratic_damping_scale * model.D_q
    p[P_NET] = restoring_scale * (model.W - B)
    p[P_MOM:P_GAIN] = restoring_scale * (model.W * model.r_g - B * model.r_b)
    p[P_GAIN] = input_gain
    return p


@jit
def rhs(t, x, u, p):
    """State derivative of the plant.

    Parameters
    ----------
    t : float
        Time (s); the plant is autonomous.
    x : ndarray, shape (13,)
        ``[x, y, z (m), q0, q1, q2, q3, u, v, w (m/s), p, q, r (rad/s)]``.
    u : ndarray, shape (12,)
        ``[tau (6), tau_d (6)]`` in body axes (N, N m).
    p : ndarray, shape (89,)
        Packed parameters, see ``pack_parameters``.

    Returns
    -------
    ndarray, shape (13,)
    """
    dx = np.empty(13)
    f = np.empty(12)
    q0, q1, q2, q3 = x[3], x[4], x[5], x[6]
    vu, vv, vw, wp, wq, wr = x[7], x[8], x[9], x[10], x[11], x[12]
    r20 = 2.0 * (q1 * q3 - q0 * q2)
    r21 = 2.0 * (q2 * q3 + q0 * q1)
    r22 = 1.0 - 2.0 * (q1 * q1 + q2 * q2)
    dx[0] = (1.0 - 2.0 * (q2 * q2 + q3 * q3)) * vu + 2.0 * (q1 * q2 - q0 * q3) * vv \
        + 2.0 * (q1 * q3 + q0 * q2) * vw
    dx[1] = 2.0 * (q1 * q2 + q0 * q3) * vu + (1.0 - 2.0 * (q1 * q1 + q3 * q3)) * vv \
        + 2.0 * (q2 * q3 - q0 * q1) * vw
    dx[2] = r20 * vu + r21 * vv + r22 * vw
    dx[3] = -0.5 * (q1 * wp + q2 * wq + q3 * wr)
    dx[4] = 0.5 * (q0 * wp - q3 * wq + q2 * wr)
    dx[5] = 0.5 * (q3 * wp + q0 * wq - q1 * wr)
    dx[6] = 0.5 * (-q2 * wp + q1 * wq + q0 * wr)
    # momentum h = M nu into f[6:12]
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += p[P_M + 6 * i + j] * x[7 + j]
        f[6 + i] = s
    a0, a1, a2, b0, b1, b2 = f[6], f[7], f[8], f[9], f[10], f[11]
    net = p[P_NET]
    m0, m1, m2 = p[P_MOM], p[P_MOM + 1], p[P_MOM + 2]
    gain = p[P_GAIN]
    # f = C(nu) nu + g(eta) with C nu = [w x a, v x a + w x b], g = -[net k, mom x k], k = R' e3
    f[0] = wq * a2 - wr * a1 - net * r20
    f[1] = wr * a0 - wp * a2 - net * r21
    f[2] = wp * a1 - wq * a0 - net * r22
    f[3] = vv * a2 - vw * a1 + wq * b2 - wr * b1 - (m1 * r22 - m2 * r21)
    f[4] = vw * a0 - vu * a2 + wr * b0 - wp * b2 - (m2 * r20 - m0 * r22)
    f[5] = vu * a1 - vv * a0 + wp * b1 - wq * b0 - (m0 * r21 - m1 * r20)
    for i in range(6):
        nu_i = x[7 + i]
        f[i] = gain * u[i] + u[6 + i] - f[i] - (p[P_DL + i] + p[P_DQ + i] * abs(nu_i)) * nu_i
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += p[P_MINV + 6 * i + j] * f[j]
        dx[7 + i] = s
    return dx


_rk4 = make_rk4(rhs)


@jit
def _outputs(x, out):
    """Write ``eta``, ``nu`` and ``eta_dot`` (18 values) of state ``x`` into ``out``."""
    q0, q1, q2, q3 = x[3], x[4], x[5], x[6]
    phi = np.arctan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    stheta = min(1.0, max(-1.0, 2.0 * (q0 * q2 - q3 * q1)))
    theta = np.arcsin(stheta)
    psi = np.arctan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
    for i in range(3):
        out[i] = x[i]
    out[3], out[4], out[5] = phi, theta, psi
    for i in range(6):
        out[6 + i] = x[7 + i]
    vu, vv, vw, wp, wq, wr = x[7], x[8], x[9], x[10], x[11], x[12]
    out[12] = (1.0 - 2.0 * (q2 * q2 + q3 * q3)) * vu + 2.0 * (q1 * q2 - q0 * q3) * vv \
        + 2.0 * (q1 * q3 + q0 * q2) * vw
    out[13] = 2.0 * (q1 * q2 + q0 * q3) * vu + (1.0 - 2.0 * (q1 * q1 + q3 * q3)) * vv \
        + 2.0 * (q2 * q3 - q0 * q1) * vw
    out[14] = 2.0 * (q1 * q3 - q0 * q2) * vu + 2.0 * (q2 * q3 + q0 * q1) * vv \
        + (1.0 - 2.0 * (q1 * q1 + q2 * q2)) * vw
    T = euler_rate(phi, theta)
    for i in range(3):
        out[15 + i] = T[i][0] * wp + T[i][1] * wq + T[i][2] * wr


@jit
def advance(t, x, h, n, u, p, out):
    """``n`` RK4 sub-steps over ``h`` s with renormalisation, then the outputs into ``out``.

    Returns the new state (13,); ``u`` is held constant (zero-order hold).
    """
    dt = h / n
    for i in range(n):
        x = _rk4(t + i * dt, x, dt, 1, u, p)
        norm = np.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
        for k in range(3, 7):
            x[k] /= norm
    _outputs(x, out)
    return x


# Layout of the kernel's p: offsets of rk4_step, INPUTS and OUTPUTS in values, then the packed
# parameters.
K_RK4, K_U, K_OUT, K_PACKED = 0, 1, 2, 3
INPUTS = ("tau", "tau_d")
"""The kernel's ``u`` (12 values), in this order."""
OUTPUTS = ("eta", "nu", "eta_dot")
"""What ``_outputs`` writes (18 values), in this order."""


@jit
def kernel(t, h, values, x, p):
    """One communication step of the plant (see ``kernel.py`` for the contract)."""
    n = substeps(h, values[int(p[K_RK4])])
    if n == 0:
        return STATUS_BAD_SUBSTEP
    o_u, o_out = int(p[K_U]), int(p[K_OUT])
    out = values[o_out:o_out + 18]
    x[:] = advance(t, x, h, n, values[o_u:o_u + 12], p[K_PACKED:], out)
    return finite_status(x, out)


@cfunc(KERNEL_SIGNATURE, **KERNEL_OPTIONS)
def native_kernel(t, h, values, n_values, x, n_x, p, n_p):
    """``kernel`` as a C callback for the FMU's native data plane."""
    return kernel(t, h, carray(values, n_values), carray(x, n_x), carray(p, n_p))


class RovPlant(Component):
    """6-DOF ROV (Fossen form) with quaternion attitude; see the module docstring.

    Internal state ``x`` (13): NED position (m), unit quaternion body -> NED (scalar first),
    body velocity ``nu`` (m/s, rad/s). Outputs are functions of the state only (no direct
    feedthrough from ``tau``).
    """

    type_name = "rov"
    summary = "6-DOF ROV plant (Fossen form, quaternion attitude, selectable parameter sets)"
    VARIABLES = (
        Variable("parameter_set", "parameter", start="minerva", type="String",
                 choices=PARAMETER_SETS,
                 description="Vehicle data: minerva (460 kg), minerva_405 (405 kg), rexrov, "
                             "bluerov2_heavy"),
        Variable("added_mass_scale", "parameter", "", 1.0, min=0.0,
                 description="Factor on the added-mass matrix M_A"),
        Variable("linear_damping_scale", "parameter", "", 1.0, min=0.0,
                 description="Factor on the linear damping D_L"),
        Variable("quadratic_damping_scale", "parameter", "", 1.0, min=0.0,
                 description="Factor on the quadratic damping D_q"),
        Variable("buoyancy_offset", "parameter", "N", 0.0,
                 description="Nominal net buoyancy B - W (0 = neutral)"),
        Variable("net_buoyancy_scale", "parameter", "", 1.0,
                 description="Factor on the net buoyancy: B = W + net_buoyancy_scale * "
                             "buoyancy_offset"),
        Variable("restoring_scale", "parameter", "", 1.0, min=0.0,
                 description="Factor on the whole restoring vector g(eta) (0 removes gravity "
                             "and buoyancy)"),
        Variable("input_gain", "parameter", "", 1.0,
                 description="Input-gain factor omega on tau (actuator effectiveness)"),
        Variable("eta0", "parameter", POSE, 0.0, (6,),
                 description="Initial NED position and zyx Euler angles "
                             "[x, y, z, phi, theta, psi]"),
        Variable("nu0", "parameter", RATE, 0.0, (6,),
                 description="Initial body velocity [u, v, w, p, q, r]"),
        RK4_STEP,
        Variable("tau", "input", FORCE, 0.0, (6,), optional=True,
                 description="Generalised control force in body axes [X, Y, Z, K, M, N]"),
        Variable("tau_d", "input", FORCE, 0.0, (6,), optional=True,
                 description="External disturbance force in body axes, added to omega * tau"),
        Variable("eta", "output", POSE, 0.0, (6,),
                 description="NED position and zyx Euler angles [x, y, z, phi, theta, psi] "
                             "(theta in [-pi/2, pi/2])"),
        Variable("nu", "output", RATE, 0.0, (6,),
                 description="Body velocity [u, v, w, p, q, r]"),
        Variable("eta_dot", "output", RATE, 0.0, (6,),
                 description="NED position rates and Euler-angle rates J(eta) nu (Euler rates "
                             "are unbounded near theta = +-90 deg)"),
    )

    kernel = staticmethod(kernel)
    native_kernel = native_kernel

    def _prepare(self) -> np.ndarray:
        u, out = self._layout.span(INPUTS, 12), self._layout.span(OUTPUTS, 18)
        self._u, self._out = self.values[u], self.values[out]
        self.model = vehicle(str(self.options["parameter_set"]))
        scalar = {name: float(self.v(name)[0]) for name in (
            "added_mass_scale", "linear_damping_scale", "quadratic_damping_scale",
            "net_buoyancy_scale", "buoyancy_offset", "restoring_scale", "input_gain")}
        p = np.concatenate([[self.offset("rk4_step"), u.start, out.start],
                            pack_parameters(self.model, **scalar)])
        self._p = p[K_PACKED:]
        return p

    def _initialize(self, t0: float) -> None:
        eta0 = self.v("eta0")
        self.x = np.concatenate([eta0[:3], euler2q(*eta0[3:]), self.v("nu0")])
        _outputs(self.x, self._out)
