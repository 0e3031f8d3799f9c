"""Standard L1 adaptive controller (state feedback, unknown input gain), docs/paper-notes.md.

The plant is written as ``ẋ = A_m x + B (ω u_ad + θᵀφ(x) + σ)`` (paper eq. 11) and the controller is

* predictor ``x̂̇ = A_m x̂ + B (ω̂ u_ad + θ̂ᵀφ(x) + σ̂)``, ``x̂(t0) = x(t0)`` (eq. 12);
* adaptation, per input channel ``i`` and with ``g = (x̃ᵀ P B)ᵀ``, ``x̃ = x̂ − x``,
  ``A_mᵀP + PA_m = −Q`` (eq. 13, Pomet-Praly projection of docs/paper-notes.md)::

      θ̂̇_i = Γ_θ Proj(θ̂_i, −g_i φ)       ball ‖θ̂_i‖ ≤ θ_max,i
      σ̂̇_i = Γ_σ Proj(σ̂_i, −g_i)         interval |σ̂_i| ≤ σ_max,i
      ω̂̇_i = Γ_ω Proj(ω̂_i, −g_i u_ad,i)  interval [ω_l,i, ω_u,i]

* control law with ``D(s) = 1/s`` (eq. 15-16): ``u̇_ad = −K (ω̂ u_ad + θ̂ᵀφ + σ̂ − K_g r)``, i.e.
  the filter ``C(s) = ωk/(s + ωk)`` per channel, ``K_g = −diag(k_c) (C A_m⁻¹ B)⁻¹`` (eq. 16, 57).

The applied control is ``tau = u_m + u_ad`` with a known state feedback ``u_m = −K_m x`` that
places the nominal plant at ``A_m`` (zero for case study I, whose plant is already in A_m form).
The regressor is ``φ(x) = x`` (``regressor = "state"``) or ``φ = ‖x‖∞`` (eq. 11:
``"nu_inf"`` for the ROV, where x = ν; ``"x_inf"`` for the single link, where x = [φ, φ̇]; the
names of the BLF controller for the same quantities).
The estimates are clamped to their projection sets after every RK4 sub-step and inside the
stages (``_clamp``): a discrete-time safeguard against the stiff boundary correction of the
projection under large gains, inactive while the estimates are inside their sets.

Designs
-------
``L1Controller1`` (``l1_1dof``), case study I: ``x = [φ, φ̇]`` (inputs ``eta``, ``nu``),
``A_m = [[0, 1], [−K_p, A'_m]]`` (the BLF's reference model; defaults K_p = 1, A'_m = −1.4 give
the paper's ``[[0, 1], [−1, −1.4]]``), ``B = [0, 1]``, ``C = [1, 0]``, ``K_g = 1``; ``r`` is the
angle reference.

``L1Controller6`` (``l1_6dof``), the ROV comparison of the paper (eq. 56-58): velocity-level design
``x = ν``, ``A_m = diag(A'_m)`` (parameter ``A_m``, Table 2: −2 I), ``B = M_nom⁻¹``, ``C = I``,
``K_m = −D_L,nom − M_nom A_m`` (so ``A − B K_m = A_m`` for the nominal ``A = −M_nom⁻¹ D_L,nom``),
``Q = diag(q ⊙ M_nom²)`` and the filter bandwidths from the time constants of eq. 58,
``k_i = 1 / (ω̂_i(0) τ_i)``. ``task = "velocity"``: ``r`` is the body-velocity reference.
``task = "position"``: an outer kinematic loop turns the position reference into a velocity
reference, ``ν_ref = J(η)⁻¹ k_o (r − η)`` with ``k_o = K_p/(−A'_m)`` (angle errors wrapped to
(−π, π]), tracked by the velocity-level L1 loop, so that each axis follows the BLF's reference
model ``s² − A'_m s + K_p``: with ``A'_m = −2``, ``K_p = 1`` the critically damped
``s² + 2s + 1``. See docs/paper-notes.md.

Piecewise-constant adaptation (``adaptation = "piecewise_constant"``, docs/paper-notes.md, sampled
variant): with sample time ``T_s`` = the communication step ``h``, predictor
``x̂̇ = A_m x̂ + B ω₀ u_ad + σ̂`` (``σ̂ ∈ R^N``), ``σ̂(iT_s) = −Φ(T_s)⁻¹ e^{A_m T_s} x̃(iT_s)``,
``Φ(T_s) = A_m⁻¹(e^{A_m T_s} − I)``, control ``u̇_ad = −k (ω₀ u_ad + B⁺σ̂ − K_g r)``. Every update
is the exact discretisation (matrix exponentials, computed with scipy for the step ``h`` in use),
so with the zero-order hold of co-simulation the prediction error at the sample instants is
exactly ``x̃((i+1)T_s) = −∫₀^{T_s} e^{A_m(T_s−s)} σ_true ds`` (zero for a perfect model). θ̂ and ω̂
stay at their initial values in this mode.

Timing: ``initialize(t0)`` reads ``eta``, ``nu``, ``r`` at ``t0``; ``step(t, h)`` integrates the
continuous law over ``[t, t + h]`` with the inputs held (RK4 sub-steps from ``rk4_step``), the
predictor and the ω̂ law driven by the control applied over the step (``u_ad(t)``, which the plant
holds), and sets ``tau(t + h)``. The piecewise-constant law needs to know which instant the held
measurement belongs to: ``sample_timing = "end"`` (Gauss-Seidel, plant stepped first: the inputs
are ``x(t + h)``) or ``"start"`` (Jacobi: the inputs are ``x(t)``).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
from numba import carray, cfunc

from ..math.integrators import make_rk4_into
from ..math.jit import jit
from ..math.kinematics import euler_rate_inverse, rotation
from ..math.lti import l1_norm_condition
from ..math.projection import proj_1, proj_interval, proj_into
from .base import RK4_STEP, Component, Inconsistency, Variable
from .controllers import NOMINAL_DAMPING, NOMINAL_MASS
from .kernel import (KERNEL_OPTIONS, KERNEL_SIGNATURE, STATUS_BAD_SUBSTEP,
                     STATUS_NEEDS_PREPARATION, finite_status, substeps)
from .units import FORCE, POSE, RATE


#: ROV time constants of the paper's eq. 58 (s), per channel [u, v, w, p, q, r].
EQ58_TAU = (0.0025, 0.005, 0.005, 0.0025, 0.0014, 0.002)

_REGRESSORS = {"state": 0, "nu_inf": 1, "x_inf": 1}
_HEADER = 8  # p = [N, m, pd, mode, Γθ, Γσ, Γω, ε, A, B, PB, k, θmax, σmax, ωl, ωu]


# ---- compiled kernels ----------------------------------------------------------------------
@jit
def _regressor(u, n_x, mode, w, o):
    """The regressor ``φ`` of the measured state ``u[:n_x]`` into ``w[o:]``: the state itself
    (mode 0) or ``‖x‖∞`` (mode 1, with ``np.max``'s NaN propagation)."""
    if mode == 0:
        for c in range(n_x):
            w[o + c] = u[c]
        return
    big = abs(u[0])
    for c in range(1, n_x):
        if math.isnan(big):
            break
        v = abs(u[c])
        if math.isnan(v) or v > big:
            big = v
    w[o] = big


@jit
def _clamp(x, p):
    """Put estimates beyond their projection set back on its boundary, in place (θ̂_i
    radially, σ̂ and ω̂ by clipping).

    The continuous projection keeps the sets invariant; in discrete time a large ``Γ·y`` at the
    boundary makes the correction ``Γ y (1 − f)`` stiff (rate ``Γ|y| ∂f/∂θ``, e.g. 6e4 1/s for
    case I), and explicit RK4 then overshoots and chatters across the set. Clamping the RK4
    stages and the sub-step results turns that into the intended saturation; it is inactive
    while the estimates are inside their sets."""
    n_x, m, pd = int(p[0]), int(p[1]), int(p[2])
    o_k = _HEADER + n_x * n_x + 2 * n_x * m
    o_tm = o_k + m
    o_sm = o_tm + m
    o_wl = o_sm + m
    o_wu = o_wl + m
    o_th = n_x
    o_sg = o_th + m * pd
    o_om = o_sg + m
    for i in range(m):
        s = 0.0
        for j in range(pd):
            s += x[o_th + i * pd + j] ** 2
        rad = math.sqrt(s)
        if rad > p[o_tm + i]:
            f = p[o_tm + i] / rad
            for j in range(pd):
                x[o_th + i * pd + j] *= f
        x[o_sg + i] = min(max(x[o_sg + i], -p[o_sm + i]), p[o_sm + i])
        x[o_om + i] = min(max(x[o_om + i], p[o_wl + i]), p[o_wu + i])


@jit
def _rhs(t, x, u, p, dx, w):
    """Continuous L1 law into ``dx``. ``x = [x̂ (N), θ̂ (m·pd), σ̂ (m), ω̂ (m), u_ad (m)]``,
    ``u = [x measured (N), K_g r (m), u_ad applied over the step (m)]``; ``w`` is scratch of
    ``len(x) + 3 pd + 2 m``: room for the clamped ``x``, the regressor φ of ``u`` (set by the
    caller with ``_regressor``), then room for θ̂ᵀφ + σ̂, g (m each) and the projection (2 pd)."""
    n_x, m, pd = int(p[0]), int(p[1]), int(p[2])
    g_th, g_sg, g_om, eps = p[4], p[5], p[6], p[7]
    o_a = _HEADER
    o_b = o_a + n_x * n_x
    o_pb = o_b + n_x * m
    o_k = o_pb + n_x * m
    o_tm = o_k + m
    o_sm = o_tm + m
    o_wl = o_sm + m
    o_wu = o_wl + m
    o_rg = n_x
    o_ua = n_x + m
    o_th = n_x
    o_sg = o_th + m * pd
    o_om = o_sg + m
    o_u = o_om + m
    n = x.shape[0]
    o_phi = n
    o_est = o_phi + pd
    o_g = o_est + m
    o_y = o_g + m
    o_grad = o_y + pd
    # an RK4 stage may leave the projection sets: evaluate the law at the nearest admissible
    # estimates, w[:len(x)], so that the boundary acts as saturation instead of a stiff inward
    # kick (_clamp touches only the first len(x) entries)
    for j in range(n):
        w[j] = x[j]
    _clamp(w, p)
    # estimated lumped input per channel: θ̂ᵀφ + σ̂ (without the ω̂ u term)
    for i in range(m):
        s = w[o_sg + i]
        for j in range(pd):
            s += w[o_th + i * pd + j] * w[o_phi + j]
        w[o_est + i] = s
    # predictor
    for r in range(n_x):
        s = 0.0
        for c in range(n_x):
            s += p[o_a + r * n_x + c] * w[c]
        for i in range(m):
            s += p[o_b + r * m + i] * (w[o_om + i] * u[o_ua + i] + w[o_est + i])
        dx[r] = s
    # g = (x̃ᵀ P B)ᵀ
    for i in range(m):
        s = 0.0
        for r in range(n_x):
            s += (w[r] - u[r]) * p[o_pb + r * m + i]
        w[o_g + i] = s
    # θ̂: ball per channel
    for i in range(m):
        g = w[o_g + i]
        if pd == 1:
            # the scalar form of proj_into, without array views
            dx[o_th + i] = g_th * proj_1(w[o_th + i], -g * w[o_phi], p[o_tm + i], eps)
        else:
            for j in range(pd):
                w[o_y + j] = -g * w[o_phi + j]
            proj_into(w[o_th + i * pd:o_th + (i + 1) * pd], w[o_y:o_y + pd], p[o_tm + i], eps,
                      w[o_grad:o_grad + pd])
            for j in range(pd):
                dx[o_th + i * pd + j] = g_th * w[o_y + j]
    for i in range(m):
        g = w[o_g + i]
        sm = p[o_sm + i]
        om = w[o_om + i]
        dx[o_sg + i] = g_sg * proj_interval(w[o_sg + i], -g, -sm, sm, eps)
        dx[o_om + i] = g_om * proj_interval(om, -g * u[o_ua + i], p[o_wl + i], p[o_wu + i], eps)
        dx[o_u + i] = -p[o_k + i] * (om * w[o_u + i] + w[o_est + i] - u[o_rg + i])


_rk4 = make_rk4_into(_rhs)


@jit
def _measure_and_reference(inp, q, xm, ref):
    """Measured design state into ``xm`` and the (possibly outer-loop) reference of the L1
    loop into ``ref``.

    ``inp = [eta (n), nu (n), r (n)]``; ``q = [n, xsel, task, kp (n), K_m (m·N), K_g (m·m)]``.
    ``xsel``: 0 → x = [eta, nu]; 1 → x = nu. ``task``: 0 → r as is; 1 → ROV outer loop
    ``ν_ref = J(η)⁻¹ K_p (r − η)``.
    """
    n = int(q[0])
    xsel, task = int(q[1]), int(q[2])
    if xsel == 0:
        for i in range(2 * n):
            xm[i] = inp[i]
    else:
        for i in range(n):
            xm[i] = inp[n + i]
    if task == 0:
        for i in range(n):
            ref[i] = inp[2 * n + i]
        return
    # e = K_p (r − η), angle errors wrapped
    o_r = 2 * n
    e0 = (inp[o_r] - inp[0]) * q[3]
    e1 = (inp[o_r + 1] - inp[1]) * q[4]
    e2 = (inp[o_r + 2] - inp[2]) * q[5]
    d3, d4, d5 = inp[o_r + 3] - inp[3], inp[o_r + 4] - inp[4], inp[o_r + 5] - inp[5]
    e3 = math.atan2(math.sin(d3), math.cos(d3)) * q[6]
    e4 = math.atan2(math.sin(d4), math.cos(d4)) * q[7]
    e5 = math.atan2(math.sin(d5), math.cos(d5)) * q[8]
    # Rᵀ e_lin and T⁻¹ e_ang
    R = rotation(inp[3], inp[4], inp[5])
    for i in range(3):
        ref[i] = R[0][i] * e0 + R[1][i] * e1 + R[2][i] * e2
    Ti = euler_rate_inverse(inp[3], inp[4])
    for i in range(3):
        ref[3 + i] = Ti[i][0] * e3 + Ti[i][1] * e4 + Ti[i][2] * e5


@jit
def _write_outputs(xm, x, xt, ref, q, n_x, m, pd, out):
    """``out = [tau (m), x_hat (N), x_tilde (N), theta_hat (m·N), sigma_hat (m), omega_hat (m),
    r_inner (m)]``; θ̂_i fills the first ``pd`` columns of row ``i``; ``xt`` is x̃."""
    n = int(q[0])
    o_km = 3 + n
    o_th = n_x
    o_sg = o_th + m * pd
    o_om = o_sg + m
    o_u = o_om + m
    k = 0
    for i in range(m):
        s = x[o_u + i]
        for c in range(n_x):
            s -= q[o_km + i * n_x + c] * xm[c]
        out[k] = s
        k += 1
    for r in range(n_x):
        out[k] = x[r]
        k += 1
    for r in range(n_x):
        out[k] = xt[r]
        k += 1
    for i in range(m):
        for c in range(n_x):
            out[k] = x[o_th + i * pd + c] if c < pd else 0.0
            k += 1
    for i in range(m):
        out[k] = x[o_sg + i]
        k += 1
    for i in range(m):
        out[k] = x[o_om + i]
        k += 1
    for i in range(m):
        out[k] = ref[i]
        k += 1


@jit
def _reference_gain(ref, q, n_x, m, rg):
    """``K_g ref`` into ``rg``."""
    n = int(q[0])
    o_kg = 3 + n + m * n_x
    for i in range(m):
        s = 0.0
        for j in range(m):
            s += q[o_kg + i * m + j] * ref[j]
        rg[i] = s


@jit
def _advance(t, x, h, nsub, inp, p, q, out):
    """One communication step of the continuous law, ``x`` in place: RK4 over ``h`` then the
    outputs."""
    n_x, m, pd = int(p[0]), int(p[1]), int(p[2])
    n = x.shape[0]
    o_u = n_x + m * pd + 2 * m
    # [u_in = [xm, K_g r, u_ad] (N + 2m), ref (m), x̃ (N), scratch of _rhs (len(x) + 3 pd + 2m)]
    buf = np.empty(2 * n_x + 3 * m + n + 3 * pd + 2 * m)
    u_in = buf[:n_x + 2 * m]
    xm = buf[:n_x]
    ref = buf[n_x + 2 * m:n_x + 3 * m]
    xt = buf[n_x + 3 * m:2 * n_x + 3 * m]
    w = buf[2 * n_x + 3 * m:]
    _measure_and_reference(inp, q, xm, ref)
    _reference_gain(ref, q, n_x, m, buf[n_x:n_x + m])
    for i in range(m):
        u_in[n_x + m + i] = x[o_u + i]
    _regressor(u_in, n_x, int(p[3]), w, n)
    k = np.empty((5, n))
    dt = h / nsub
    for i in range(nsub):
        _rk4(t + i * dt, x, dt, 1, u_in, p, k, w)
        _clamp(x, p)
    for r in range(n_x):
        xt[r] = x[r] - xm[r]
    _write_outputs(xm, x, xt, ref, q, n_x, m, pd, out)


@jit
def _matched_sigma(x, mats, n_x, m, o_bp, o_sf, o_sg):
    """σ̂_m = B⁺σ̂ (the matched part the filter compensates), in place in ``x``."""
    for i in range(m):
        sm = 0.0
        for r in range(n_x):
            sm += mats[o_bp + i * n_x + r] * x[o_sf + r]
        x[o_sg + i] = sm


@jit
def _sample_sigma(x, xm, mats, n_x, m, o_g, o_bp, o_sf, o_sg):
    """The sampled law's update ``σ̂ = −Φ(T)⁻¹ e^{A_m T} x̃`` and its matched part, in place."""
    for r in range(n_x):
        s = 0.0
        for c in range(n_x):
            s -= mats[o_g + r * n_x + c] * (x[c] - xm[c])
        x[o_sf + r] = s
    _matched_sigma(x, mats, n_x, m, o_bp, o_sf, o_sg)


@jit
def _advance_pwc(x, inp, p, q, mats, at_end, out):
    """One sample of the piecewise-constant law (exact discretisation), ``x`` in place.

    ``x = [x̂ (N), θ̂ (m·pd), σ̂_m (m), ω̂ (m), u_ad (m), σ̂ (N)]``;
    ``mats = [E (N·N), Φ (N·N), Φ⁻¹E (N·N), B (N·m), B⁺ (m·N), decay (m), ω₀ (m)]``.
    """
    n_x, m, pd = int(p[0]), int(p[1]), int(p[2])
    o_e = 0
    o_phi = o_e + n_x * n_x
    o_g = o_phi + n_x * n_x
    o_b = o_g + n_x * n_x
    o_bp = o_b + n_x * m
    o_dec = o_bp + m * n_x
    o_w0 = o_dec + m
    o_sg = n_x + m * pd
    o_u = o_sg + 2 * m
    o_sf = o_u + m
    # [xm (N), ref (m), K_g r (m), x̃ (N), x̂ at the start (N), drive (N)]
    buf = np.empty(4 * n_x + 2 * m)
    xm = buf[:n_x]
    ref = buf[n_x:n_x + m]
    rg = buf[n_x + m:n_x + 2 * m]
    xt = buf[n_x + 2 * m:2 * n_x + 2 * m]
    o_xh = 2 * n_x + 2 * m
    o_dr = o_xh + n_x
    _measure_and_reference(inp, q, xm, ref)
    _reference_gain(ref, q, n_x, m, rg)
    for r in range(n_x):
        xt[r] = x[r] - xm[r]
    if not at_end:
        # the measurement belongs to the start of the step: update σ̂ first
        _sample_sigma(x, xm, mats, n_x, m, o_g, o_bp, o_sf, o_sg)
    else:
        # filter over the step, driven by the σ̂ held over it
        _matched_sigma(x, mats, n_x, m, o_bp, o_sf, o_sg)
    for r in range(n_x):
        buf[o_xh + r] = x[r]
    # x̂ ← E x̂ + Φ (B ω₀ u + σ̂)
    for r in range(n_x):
        s = x[o_sf + r]
        for i in range(m):
            s += mats[o_b + r * m + i] * mats[o_w0 + i] * x[o_u + i]
        buf[o_dr + r] = s
    for r in range(n_x):
        s = 0.0
        for c in range(n_x):
            s += (mats[o_e + r * n_x + c] * buf[o_xh + c]
                  + mats[o_phi + r * n_x + c] * buf[o_dr + c])
        x[r] = s
    for i in range(m):
        dec = mats[o_dec + i]
        w0 = mats[o_w0 + i]
        x[o_u + i] = dec * x[o_u + i] + (1.0 - dec) * (rg[i] - x[o_sg + i]) / w0
    if at_end:
        # the measurement belongs to the end of the step: new σ̂ from x̃(t + h)
        for r in range(n_x):
            xt[r] = x[r] - xm[r]
        _sample_sigma(x, xm, mats, n_x, m, o_g, o_bp, o_sf, o_sg)
    _write_outputs(xm, x, xt, ref, q, n_x, m, pd, out)


# ---- components -------------------------------------------------------------------------------
def _common_variables(n, n_x, x_units, sigma_unit, theta_shape, tau_unit, eta_unit, nu_unit,
                      defaults):
    """Variables shared by both designs (``n`` channels, ``n_x`` design states)."""
    return (
        Variable("regressor", "parameter", start=defaults["regressor"], type="String",
                 choices=defaults["regressor_choices"],
                 description="φ(x): state (φ = x, θ̂ has N entries per channel), or ‖x‖∞ (one θ̂ "
                             "per channel): nu_inf = ‖ν‖∞ (ROV, x = ν), x_inf = ‖[φ, φ̇]‖∞ "
                             "(single link)"),
        Variable("adaptation", "parameter", start="continuous", type="String",
                 choices=("continuous", "piecewise_constant"),
                 description="continuous: projection laws of eq. 13; piecewise_constant: "
                             "sampled law with T_s = communication step"),
        Variable("sample_timing", "parameter", start="end", type="String",
                 choices=("end", "start"),
                 description="piecewise_constant only: the held measurement is x(t+h) (end, "
                             "Gauss-Seidel plant first) or x(t) (start, Jacobi)"),
        Variable("gamma_theta", "parameter", "", defaults["gamma"][0], min=0.0,
                 description="Adaptation gain Γ_θ of the θ̂ law"),
        Variable("gamma_sigma", "parameter", "", defaults["gamma"][1], min=0.0,
                 description="Adaptation gain Γ_σ of the σ̂ law"),
        Variable("gamma_omega", "parameter", "", defaults["gamma"][2], min=0.0,
                 description="Adaptation gain Γ_ω of the ω̂ law"),
        Variable("theta_max", "parameter", "", defaults["theta_max"], (n,), min=1e-12,
                 description="Projection radius of θ̂_i (ball per channel)"),
        Variable("sigma_max", "parameter", sigma_unit, defaults["sigma_max"], (n,), min=1e-12,
                 description="Projection bound |σ̂_i| ≤ sigma_max_i"),
        Variable("omega_min", "parameter", "", 0.5, (n,), min=1e-9,
                 description="Lower bound ω_l of ω̂_i"),
        Variable("omega_max", "parameter", "", 2.0, (n,), min=1e-9,
                 description="Upper bound ω_u of ω̂_i"),
        Variable("proj_eps", "parameter", "", 0.1, min=1e-9, max=1e3,
                 description="Projection tolerance ε"),
        Variable("theta0", "parameter", "", 0.0, description="θ̂(t0), every element"),
        Variable("sigma0", "parameter", sigma_unit, 0.0, (n,), description="σ̂(t0)"),
        Variable("omega0", "parameter", "", 1.0, (n,), min=1e-9,
                 description="ω̂(t0); also ω₀ of the piecewise-constant law"),
        Variable("kc", "parameter", "", 1.0, (n,),
                 description="Scaling of K_g per channel (eq. 57); 1 gives unit DC gain"),
        RK4_STEP,
        Variable("eta", "input", eta_unit, 0.0, (n,), description="Position η"),
        Variable("nu", "input", nu_unit, 0.0, (n,), description="Velocity ν (body frame)"),
        Variable("r", "input", "", 0.0, (n,),
                 description="Reference: position or velocity per the task"),
        Variable("tau", "output", tau_unit, 0.0, (n,),
                 description="Control u_m + u_ad (generalised force)"),
        Variable("x_hat", "output", x_units, 0.0, (n_x,), description="Predictor state x̂"),
        Variable("x_tilde", "output", x_units, 0.0, (n_x,),
                 description="Prediction error x̃ = x̂ − x"),
        Variable("theta_hat", "output", "", 0.0, theta_shape,
                 description="θ̂ (row i: channel i; only the first column with the norm "
                             "regressor)"),
        Variable("sigma_hat", "output", sigma_unit, 0.0, (n,),
                 description="σ̂ (matched part B⁺σ̂ in piecewise_constant mode)"),
        Variable("omega_hat", "output", "", 1.0, (n,), description="ω̂"),
    )


# Layout of the kernel's p: a header, then the law's parameters, the controller constants and
# (piecewise-constant law) the step matrices, each as long as the header says.
(K_PWC, K_AT_END, K_RK4, K_IN, K_OUT, K_NPUB, K_NOUT, K_MATS_H, K_LP, K_LQ, K_LM,
 K_HEADER) = range(12)
INPUTS = ("eta", "nu", "r")
"""The kernel's ``inp`` (3n values), in this order."""
OUTPUTS = ("tau", "x_hat", "x_tilde", "theta_hat", "sigma_hat", "omega_hat", "nu_ref")
"""What ``_write_outputs`` writes, in this order; its last block, the inner loop's reference,
is published as ``nu_ref`` where that is declared (6-DOF) and dropped otherwise."""


@jit
def kernel(t, h, values, x, p):
    """One communication step of the controller (see ``kernel.py`` for the contract).

    The piecewise-constant law needs matrices for the step ``h``; for another ``h`` than the
    one they were computed for it returns ``STATUS_NEEDS_PREPARATION`` with nothing changed.
    """
    pwc = p[K_PWC] != 0.0
    if pwc and p[K_MATS_H] != h:
        return STATUS_NEEDS_PREPARATION
    o_p = K_HEADER
    o_q = o_p + int(p[K_LP])
    o_m = o_q + int(p[K_LQ])
    law, q, mats = p[o_p:o_q], p[o_q:o_m], p[o_m:o_m + int(p[K_LM])]
    o_in = int(p[K_IN])
    inp = values[o_in:o_in + 3 * int(q[0])]
    out = np.empty(int(p[K_NOUT]))
    if pwc:
        _advance_pwc(x, inp, law, q, mats, p[K_AT_END] != 0.0, out)
    else:
        steps = substeps(h, values[int(p[K_RK4])])
        if steps == 0:
            return STATUS_BAD_SUBSTEP
        _advance(t, x, h, steps, inp, law, q, out)
    o_out, n_pub = int(p[K_OUT]), int(p[K_NPUB])
    published = values[o_out:o_out + n_pub]
    published[:] = out[:n_pub]
    return finite_status(x, published)


@cfunc(KERNEL_SIGNATURE, **KERNEL_OPTIONS)
def native_kernel(t, h, values, n_values, x, n_x, p, n_p):
    """``kernel`` as a C callback for the FMU's native data plane."""
    return kernel(t, h, carray(values, n_values), carray(x, n_x), carray(p, n_p))


class _L1Controller(Component):
    """Shared machinery; subclasses define ``_design``."""

    n = 1
    default_step = 1e-3
    initial_feedthrough = True
    kernel = staticmethod(kernel)
    native_kernel = native_kernel

    def _design(self) -> dict:
        raise NotImplementedError

    # ---- design ---------------------------------------------------------------------------
    def check_parameters(self) -> list[Inconsistency]:
        """``Component.check_parameters`` and, per channel, ``omega_min < omega_max`` and, with
        continuous adaptation, ``omega0`` in ``[omega_min, omega_max]``. (A_m is Hurwitz and
        ``C A_m⁻¹ B`` regular by the declared bounds: ``A'_m < 0``, ``K_p > 0``.)"""
        problems = super().check_parameters()
        lo, hi, w0 = self.v("omega_min"), self.v("omega_max"), self.v("omega0")
        continuous = self.options["adaptation"] == "continuous"
        for i in range(len(lo)):
            suffix = f"[{i + 1}]"
            if not lo[i] < hi[i]:
                problems.append(Inconsistency(("omega_min", "omega_max"), (
                    f"'omega_min{suffix}' = {lo[i]:g} must be below "
                    f"'omega_max{suffix}' = {hi[i]:g}")))
            elif continuous and not lo[i] <= w0[i] <= hi[i]:
                problems.append(Inconsistency(("omega0", "omega_min", "omega_max", "adaptation"), (
                    f"'omega0{suffix}' = {w0[i]:g} must lie in [omega_min, omega_max] = "
                    f"[{lo[i]:g}, {hi[i]:g}] (continuous adaptation)")))
        return problems

    def design(self) -> dict:
        """Design matrices for the current parameters.

        Returns
        -------
        dict
            ``A`` (N×N), ``B`` (N×m), ``C`` (m×N, output of the K_g definition), ``Q``, ``P``,
            ``K_m`` (m×N), ``K_g`` (m×m), ``k`` (m,), ``xsel``, ``task``, ``kp`` (n,).

        Raises
        ------
        ParameterError
            If ``check_parameters`` finds a problem (inconsistent ω bounds, ...).
        """
        self.require_valid_parameters()
        return self._checked_design()

    def _checked_design(self) -> dict:
        """``design()`` for parameters that ``check_parameters`` accepted."""
        d = self._design()
        A, B, C = d["A"], d["B"], d["C"]
        d["K_g"] = np.diag(self.v("kc")) @ -np.linalg.inv(C @ np.linalg.solve(A, B))
        d["P"] = scipy.linalg.solve_continuous_lyapunov(A.T, -d["Q"])
        return d

    def lipschitz(self) -> float:
        """``L = max_i max_{‖θ_i‖₂ ≤ θ_max,i} ‖θ_i‖₁`` (``‖θᵀφ(x)‖∞ ≤ L ‖x‖∞`` over the set)."""
        n_x = self._design()["A"].shape[0]
        pd = n_x if self.options["regressor"] == "state" else 1
        return float(np.max(self.v("theta_max")) * math.sqrt(pd))

    def l1_condition(self, points: int = 5) -> float:
        """``max over ω ∈ [ω_l, ω_u] of ‖H(s)(I − C(s))‖_L1 · L`` for the current parameters.

        ``ω`` is swept over ``points`` values, every channel at the same fraction of its
        interval; ``L`` from ``lipschitz()``. Below 1 the L1 stability condition holds.
        """
        d = self.design()
        lo, hi = self.v("omega_min"), self.v("omega_max")
        L = self.lipschitz()
        return max(l1_norm_condition(d["A"], d["B"], d["k"], lo + f * (hi - lo), L)
                   for f in np.linspace(0.0, 1.0, points))

    # ---- life cycle -------------------------------------------------------------------------
    def _prepare(self) -> np.ndarray:
        d = self._checked_design()
        self._design_cache = d
        A, B = d["A"], d["B"]
        n_x, m = B.shape
        pd = n_x if self.options["regressor"] == "state" else 1
        self._dims = (n_x, m, pd)
        header = [n_x, m, pd, _REGRESSORS[str(self.options["regressor"])],
                  self.v("gamma_theta")[0], self.v("gamma_sigma")[0], self.v("gamma_omega")[0],
                  self.v("proj_eps")[0]]
        law = np.concatenate([header, A.ravel(), B.ravel(), (d["P"] @ B).ravel(), d["k"],
                              self.v("theta_max"), self.v("sigma_max"), self.v("omega_min"),
                              self.v("omega_max")]).astype(float)
        q = np.concatenate([[self.n, d["xsel"], d["task"]], d["kp"], d["K_m"].ravel(),
                            d["K_g"].ravel()]).astype(float)
        n_out = 4 * m + 2 * n_x + m * n_x
        inner = "nu_ref" in self._layout.slices
        published = self._layout.span(OUTPUTS if inner else OUTPUTS[:-1],
                                      n_out if inner else n_out - m)
        n_pub = published.stop - published.start
        pwc = self.options["adaptation"] == "piecewise_constant"
        n_mats = 3 * n_x * n_x + 2 * n_x * m + 2 * m if pwc else 0
        kp = np.concatenate([
            [float(pwc), float(self.options["sample_timing"] == "end"), self.offset("rk4_step"),
             self._layout.span(INPUTS, 3 * self.n).start, published.start, n_pub, n_out,
             math.nan, len(law), len(q), n_mats], law, q, np.zeros(n_mats)])
        self._p = kp[K_HEADER:K_HEADER + len(law)]
        self._q = kp[K_HEADER + len(law):K_HEADER + len(law) + len(q)]
        self._mats = kp[K_HEADER + len(law) + len(q):]
        return kp

    def _initialize(self, t0: float) -> None:
        d = self._design_cache
        n_x, m, pd = self._dims
        o_in = int(self.p[K_IN])
        xm, ref = np.empty(n_x), np.empty(m)
        _measure_and_reference(self.values[o_in:o_in + 3 * self.n], self._q, xm, ref)
        x = np.concatenate([xm, np.full(m * pd, self.v("theta0")[0]), self.v("sigma0"),
                            self.v("omega0"), np.zeros(m)])
        if self.p[K_PWC]:
            x = np.concatenate([x, d["B"] @ self.v("sigma0")])
        self.x = x
        out = np.empty(int(self.p[K_NOUT]))
        _write_outputs(xm, self.x, self.x[:n_x] - xm, ref, self._q, n_x, m, pd, out)
        o_out, n_pub = int(self.p[K_OUT]), int(self.p[K_NPUB])
        self.values[o_out:o_out + n_pub] = out[:n_pub]

    def _before_step(self, h: float) -> None:
        if self.p[K_PWC] and self.p[K_MATS_H] != h:
            d = self._design_cache
            A, B = d["A"], d["B"]
            E = scipy.linalg.expm(A * h)
            Phi = np.linalg.solve(A, E - np.eye(A.shape[0]))
            G = np.linalg.solve(Phi, E)
            w0 = self.v("omega0").copy()
            decay = np.exp(-d["k"] * w0 * h)
            self._mats[:] = np.concatenate([E.ravel(), Phi.ravel(), G.ravel(), B.ravel(),
                                            np.linalg.pinv(B).ravel(), decay, w0])
            self.p[K_MATS_H] = h


class L1Controller1(_L1Controller):
    """Standard L1 controller of case study I (single link), ``x = [φ, φ̇]``,
    ``A_m = [[0, 1], [−K_p, A'_m]]``; see the module docstring."""

    type_name = "l1_1dof"
    summary = "Standard L1 adaptive controller, single link (case study I)"
    n = 1
    VARIABLES = (
        Variable("task", "parameter", start="position", type="String", choices=("position",),
                 description="position: r is the angle reference, design state x = [φ, φ̇]"),
        Variable("K_p", "parameter", "1/s2", 1.0, (1,), min=1e-9,
                 description="Reference-model stiffness: A_m = [[0, 1], [−K_p, A'_m]]"),
        Variable("A_m", "parameter", "1/s", -1.4, (1,), max=-1e-9,
                 description="Reference-model damping A'_m (< 0): A_m = [[0, 1], [−K_p, A'_m]]"),
        Variable("k", "parameter", "", 60.0, (1,), min=1e-9,
                 description="Filter gain K of D(s) = 1/s: C(s) = ωk/(s + ωk)"),
        Variable("q", "parameter", "", 1.0, (2,), min=1e-12,
                 description="Diagonal of Q in A_mᵀP + PA_m = −Q"),
    ) + _common_variables(
        1, 2, ("rad", "rad/s"), "rad/s2", (2,), "N.m", "rad", "rad/s",
        {"regressor": "state", "regressor_choices": ("state", "x_inf"),
         "gamma": (1e4, 1e4, 1e4), "theta_max": 5.0, "sigma_max": 10.0})

    def _design(self) -> dict:
        A = np.array([[0.0, 1.0], [-self.v("K_p")[0], self.v("A_m")[0]]])
        return {"A": A, "B": np.array([[0.0], [1.0]]), "C": np.array([[1.0, 0.0]]),
                "Q": np.diag(self.v("q")), "K_m": np.zeros((1, 2)), "k": self.v("k").copy(),
                "xsel": 0, "task": 0, "kp": np.zeros(1)}


class L1Controller6(_L1Controller):
    """Standard L1 controller for the 6-DOF ROV, velocity-level design ``x = ν`` with the filter
    time constants of eq. 58 and an outer kinematic loop for the position task; see the module
    docstring."""

    type_name = "l1_6dof"
    summary = "Standard L1 adaptive controller, 6-DOF ROV (velocity-level design, eq. 56-58)"
    n = 6
    VARIABLES = (
        Variable("task", "parameter", start="velocity", type="String",
                 choices=("velocity", "position"),
                 description="velocity: r = ν reference; position: r = η reference through "
                             "ν_ref = J(η)⁻¹ K_p (r − η)"),
        Variable("A_m", "parameter", "1/s", -2.0, (6,), max=-1e-9,
                 description="Diagonal of A'_m (< 0): desired velocity dynamics, A_m = A'_m "
                             "(Table 2: −2)"),
        Variable("filter_tau", "parameter", "s", EQ58_TAU, (6,), min=1e-9,
                 description="Filter time constants τ_i of eq. 58: k_i = 1/(omega0_i τ_i)"),
        NOMINAL_MASS,
        NOMINAL_DAMPING,
        Variable("nominal_feedback", "parameter", start=True, type="Boolean",
                 description="Apply u_m = −K_m ν, K_m = −D_nom − M_nom A_m (else u_m = 0)"),
        Variable("q", "parameter", "", 1.0, (6,), min=1e-12,
                 description="Q = diag(q ⊙ M_nom²) (force-scaled Lyapunov weight)"),
        Variable("K_p", "parameter", "1/s2", 1.0, (6,), min=1e-9,
                 description="Reference-model stiffness of the position task: outer loop "
                             "ν_ref = J⁻¹ (K_p/−A'_m)(r − η), so η follows s² − A'_m s + K_p"),
    ) + _common_variables(
        6, 6, RATE, FORCE, (6, 6), FORCE, POSE, RATE,
        {"regressor": "nu_inf", "regressor_choices": ("nu_inf", "state"),
         "gamma": (5e5, 5e5, 0.5), "theta_max": 2000.0, "sigma_max": 5000.0}) + (
        Variable("nu_ref", "output", RATE, 0.0, (6,),
                 description="Velocity reference of the L1 loop (r, or the outer-loop ν_ref)"),
    )

    def _design(self) -> dict:
        a = self.v("A_m").copy()
        M = self.v("M_nom").copy()
        D = self.v("D_nom").copy()
        K_m = np.diag(-D - M * a) if self.options["nominal_feedback"] else np.zeros((6, 6))
        k = 1.0 / (self.v("omega0") * self.v("filter_tau"))
        return {"A": np.diag(a), "B": np.diag(1.0 / M), "C": np.eye(6),
                "Q": np.diag(self.v("q") * M ** 2), "K_m": K_m, "k": k,
                "xsel": 1, "task": 1 if self.options["task"] == "position" else 0,
                "kp": self.v("K_p") / -a}
