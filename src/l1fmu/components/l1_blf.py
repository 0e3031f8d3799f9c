"""L1 adaptive back-stepping controller with barrier Lyapunov functions (the paper's eq. 18-53).

Implemented as docs/paper-notes.md reads it (see docs/paper-notes.md for every erratum):
the paper's "predictor" x̂ is the *ideal* predictor, i.e. a reference model driven by ``r``,
which the plant tracks by BLF back-stepping; adaptation is driven by the velocity error. Per
axis ``i`` (diagonal μ):

1. Reference model. Position task (``task = "position"``)::

       η̈_d = −K_p (η_d − r) + A'_m η̇_d          (case I: K_p = 1, A'_m = −1.4)

   Velocity task (``task = "velocity"``; ``r`` is a body-velocity reference)::

       ν̇_ref = A'_m (ν_ref − r),   η̇_d = J(η) ν_ref

2. ``e_x = η_d − η``; ``ν_d = J(η)⁻¹(η̇_d + k_x e_x)``; ``e_v = ν_d − ν``, so that
   ``ė_x = −k_x e_x + J e_v``.
3. ``ν̇_d`` analytically, with ``d/dt J⁻¹ = diag(−S(ω) Rᵀ, ∂T⁻¹/∂φ φ̇ + ∂T⁻¹/∂θ θ̇)``;
   ``ξ_a = ν̇_d − A'_m ν`` (the paper's ``A'₁ξ``).
4. ``S_x = sec²(Λ e_x²)``, ``S_v = sec²(F e_v²)``, ``Λ = π/(2Δe_x²)``, ``F = π/(2Δe_v²)``; the tan
   argument is clamped at 0.9999·π/2 and a communication point with ``|e| ≥ Δ`` is counted.
5. ``u_ad = −θ̂ φ − σ̂ + μ̂ ξ_a + S_v⁻¹ Jᵀ S_x e_x + k_v e_v [+ K_g r]``, ``u_m = −K_m ν``,
   ``τ = ω̄ (u_m + u_ad)``.
6. ``θ̂̇ = Γ_θ Proj(θ̂, −S_v e_v φ)``, ``σ̂̇ = Γ_σ Proj(σ̂, −S_v e_v)``,
   ``μ̂̇ = Γ_μ Proj(μ̂, S_v e_v ξ_a)`` (Pomet-Praly, ``l1fmu.math.projection``).

With ``μ = M/(ω ω̄)`` per axis and the lumped uncertainty ``d = θᵀφ + σ`` defined by
``μ(ν̇ − A'_m ν) = u_ad + d``, the function

    V = Σ tan(Λe_x²)/(2Λ) + Σ μ tan(F e_v²)/(2F) + ‖θ̃‖²/2Γ_θ + ‖σ̃‖²/2Γ_σ + ‖μ̃‖²/2Γ_μ

has ``V̇ ≤ −Σ k_x S_x e_x² − Σ k_v S_v e_v² ≤ 0`` for constant θ, σ, μ. The controller outputs
the computable part ``V_blf`` (with μ̂ in place of μ); the tests build the full V from the
known true parameters.

``blf_1dof`` (single link, J = 1, regressor ``φ = [φ, φ̇]`` so θ̂ has two entries) and
``blf_6dof`` (ROV, J-aware, regressor ``φ = ‖ν‖∞`` or the paper's ``‖[η; ν]‖∞``, one θ̂ per
axis) share one compiled kernel.
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray, cfunc

from ..errors import ConstraintViolation
from ..math.integrators import make_rk4_into
from ..math.jit import jit
from ..math.kinematics import jacobians_into
from ..math.projection import proj_1, proj_into, proj_scalar
from .base import RK4_STEP, Component, Inconsistency, Variable
from .controllers import NOMINAL_DAMPING, NOMINAL_MASS
from .kernel import (KERNEL_OPTIONS, KERNEL_SIGNATURE, STATUS_BAD_SUBSTEP, STATUS_BARRIER,
                     STATUS_NEEDS_PREPARATION, finite_status, substeps)
from .units import ACCELERATION, FORCE, INERTIA, POSE, RATE


TAN_CLAMP = 0.9999 * 0.5 * math.pi
"""Largest tan argument Λe² (or Fe²) used; a crossing of the barrier is counted, not computed."""

_TASKS = {"position": 0.0, "velocity": 1.0}
_REGRESSORS = {"nu_inf": 0.0, "x_inf": 1.0, "state": 2.0}

# ---- layout of the flat parameter vector p -------------------------------------------------
P_N, P_TASK, P_REG, P_KG, P_WBAR, P_GTH, P_GSI, P_GMU, P_EPS, P_KIN, P_M = range(11)
P_RK4, P_IN, P_OUT, P_STOP, P_PY = range(11, 16)
"""The kernel's slots: offsets in values of rk4_step, of [eta, nu, r] and of the outputs from
tau on; 1 if on_violation is "stop"; 1 while the Python side runs the kernel (else a step that
violates a bound for the first time is handed back to it, see ``kernel``)."""
P_ARR = 16
"""Per-axis arrays start here, each n long, in the order of ``_ARRAYS``."""
_ARRAYS = ("k_x", "k_v", "A_m", "K_p", "Lam", "F", "K_m", "K_g", "sig_max", "mu_lo", "mu_hi",
           "d_ex", "d_ev", "th_max")
(A_KX, A_KV, A_AM, A_KP, A_LAM, A_F, A_KM, A_KG, A_SMAX, A_MULO, A_MUHI, A_DEX, A_DEV,
 A_THMAX) = range(14)

# ---- the tail of the state x: per-bound flags, the first violation, count, flag --------------
N_RECORD = 4
"""``[time (s), bound (1..2n: e_x[i] is i, e_v[i] is n + i), |e|, Δ]`` of the first violation."""
VIOLATION_OUTPUTS = ("violation", "violation_time", "violation_bound", "violation_error",
                     "violation_limit")
"""The outputs that say whether, when and where a bound was violated (``x``'s tail)."""
INPUTS = ("eta", "nu", "r")
"""The kernel's ``u`` (3n values), in this order."""
OUTPUTS = ("tau", "e_x", "e_v", "barrier_usage_x", "barrier_usage_v", "theta_hat", "sigma_hat",
           "mu_hat", "x_ref", "v_ref", "v_d", "u_ad", "v_d_dot", "position_error_coefficient",
           "V_blf") + VIOLATION_OUTPUTS
"""What ``_write_outputs`` writes (``_out_size`` values), in this order."""


@jit
def _tail(x, n):
    """Offset in ``x`` of the 2n per-bound flags (then the first violation, count, flag)."""
    return x.shape[0] - 2 * n - N_RECORD - 2


@jit
def _arr(p, k, i):
    """Element ``i`` of per-axis array ``k`` of ``p``."""
    n = int(p[P_N])
    return p[P_ARR + k * n + i]


@jit
def _row_dot(a, k, i, v, o):
    """``Σ_j a[k, i, j] v[o + j]``: row ``i`` of matrix ``k`` of ``a`` times ``v[o:o + n]``,
    summed in column order (no BLAS call)."""
    s = 0.0
    for j in range(a.shape[2]):
        s += a[k, i, j] * v[o + j]
    return s


# ---- the work vector of _rhs: n-vector k at offset k·n, then φ, y and ∇f (m each) ----------
(_ETADOT, _EX, _W, _C, _NUD, _NUDD, _VREF, _EV, _XI, _SX, _SV, _TX, _TV, _UAD, _TAU,
 _NV) = range(16)


@jit
def _workspace(p):
    """Scratch of ``_rhs``: ``(J, J⁻¹, d/dt J⁻¹)`` as ``(3, n, n)`` and the work vector."""
    n = int(p[P_N])
    return np.empty((3, n, n)), np.empty(_NV * n + 3 * int(p[P_M]))


@jit
def _held_terms(u, p, mats, w):
    """The terms that depend on the held inputs ``u`` only: ``J``, ``J⁻¹``, ``d/dt J⁻¹`` into
    ``mats``, ``η̇ = J ν`` and the regressor ``φ`` into the work vector ``w``."""
    n = int(p[P_N])
    if p[P_KIN] > 0.0:
        jacobians_into(u[0:n], u[n:2 * n], mats[0], mats[1], mats[2])
    else:
        for a in range(n):
            for b in range(n):
                mats[0, a, b] = 1.0 if a == b else 0.0
                mats[1, a, b] = mats[0, a, b]
                mats[2, a, b] = 0.0
    for i in range(n):
        w[_ETADOT * n + i] = _row_dot(mats, 0, i, u, n)
    o_phi = _NV * n
    if p[P_REG] == 2.0:
        w[o_phi] = u[0]
        w[o_phi + 1] = u[n]
    else:
        big = 0.0
        for i in range(n):
            big = max(big, abs(u[n + i]))
            if p[P_REG] == 1.0:
                big = max(big, abs(u[i]))
        w[o_phi] = big


@jit
def _rhs(t, x, u, p, dx, work):
    """``ẋ`` of the controller's internal ODE (inputs ``u`` held) into ``dx``.

    ``x``, ``u`` as in ``_evaluate``; ``work`` from ``_workspace``, with ``_held_terms`` of
    ``u`` in it, receives what ``_write_outputs`` needs. Returns True if a tan argument had to
    be clamped.
    """
    mats, w = work
    n = int(p[P_N])
    m = int(p[P_M])
    o_th = 2 * n
    o_si = o_th + n * m
    o_mu = o_si + n
    o_ed, o_ex, o_w, o_c = _ETADOT * n, _EX * n, _W * n, _C * n
    o_nud, o_nudd, o_vref, o_ev, o_xi = _NUD * n, _NUDD * n, _VREF * n, _EV * n, _XI * n
    o_sx, o_sv, o_tx, o_tv, o_uad, o_tau = _SX * n, _SV * n, _TX * n, _TV * n, _UAD * n, _TAU * n
    o_phi = _NV * n
    o_y = o_phi + m
    for i in range(n):
        w[o_ex + i] = x[i] - u[i]
    if p[P_KIN] > 0.0:
        # Euler angles are reported in (-pi, pi]: the attitude error is the wrapped difference
        for i in range(3, 6):
            w[o_ex + i] = (w[o_ex + i] + math.pi) % (2.0 * math.pi) - math.pi
    # reference model (into dx), ν_d and its derivative; vr = x[n:2n], r = u[2n:3n]
    if p[P_TASK] == 0.0:
        for i in range(n):
            kx = _arr(p, A_KX, i)
            dx[n + i] = -_arr(p, A_KP, i) * (x[i] - u[2 * n + i]) + _arr(p, A_AM, i) * x[n + i]
            dx[i] = x[n + i]
            w[o_w + i] = x[n + i] + kx * w[o_ex + i]
            w[o_c + i] = dx[n + i] + kx * (x[n + i] - w[o_ed + i])
        for i in range(n):
            w[o_nud + i] = _row_dot(mats, 1, i, w, o_w)
            w[o_nudd + i] = _row_dot(mats, 2, i, w, o_w) + _row_dot(mats, 1, i, w, o_c)
            w[o_vref + i] = _row_dot(mats, 1, i, x, n)
    else:
        for i in range(n):
            kx = _arr(p, A_KX, i)
            dx[n + i] = _arr(p, A_AM, i) * (x[n + i] - u[2 * n + i])
            dx[i] = _row_dot(mats, 0, i, x, n)
            w[o_w + i] = kx * w[o_ex + i]
            w[o_c + i] = kx * (dx[i] - w[o_ed + i])
        for i in range(n):
            w[o_nud + i] = x[n + i] + _row_dot(mats, 1, i, w, o_w)
            w[o_nudd + i] = (dx[n + i] + _row_dot(mats, 2, i, w, o_w)
                             + _row_dot(mats, 1, i, w, o_c))
            w[o_vref + i] = x[n + i]
    clamped = False
    for i in range(n):
        e_x = w[o_ex + i]
        e_v = w[o_nud + i] - u[n + i]
        w[o_ev + i] = e_v
        w[o_xi + i] = w[o_nudd + i] - _arr(p, A_AM, i) * u[n + i]
        # barrier factors
        ax = _arr(p, A_LAM, i) * e_x * e_x
        av = _arr(p, A_F, i) * e_v * e_v
        if ax > TAN_CLAMP:
            ax = TAN_CLAMP
            clamped = True
        if av > TAN_CLAMP:
            av = TAN_CLAMP
            clamped = True
        tx = math.tan(ax)
        tv = math.tan(av)
        w[o_tx + i] = tx
        w[o_tv + i] = tv
        w[o_sx + i] = 1.0 + tx * tx
        w[o_sv + i] = 1.0 + tv * tv
    wbar = p[P_WBAR]
    g_th, g_si, g_mu, eps = p[P_GTH], p[P_GSI], p[P_GMU], p[P_EPS]
    for i in range(n):
        coupling = 0.0
        for j in range(n):
            coupling += mats[0, j, i] * w[o_sx + j] * w[o_ex + j]
        th_phi = 0.0
        for j in range(m):
            th_phi += x[o_th + i * m + j] * w[o_phi + j]
        ua = (-th_phi - x[o_si + i] + x[o_mu + i] * w[o_xi + i] + coupling / w[o_sv + i]
              + _arr(p, A_KV, i) * w[o_ev + i])
        if p[P_KG] > 0.0:
            ua += _arr(p, A_KG, i) * u[2 * n + i]
        w[o_uad + i] = ua
        w[o_tau + i] = wbar * (-_arr(p, A_KM, i) * u[n + i] + ua)
    # estimate derivatives
    for i in range(n):
        s = w[o_sv + i] * w[o_ev + i]
        if m == 1:
            # the scalar form of proj_into, without array views
            dx[o_th + i] = g_th * proj_1(x[o_th + i], -s * w[o_phi], _arr(p, A_THMAX, i), eps)
        else:
            for j in range(m):
                w[o_y + j] = -s * w[o_phi + j]
            proj_into(x[o_th + i * m:o_th + (i + 1) * m], w[o_y:o_y + m], _arr(p, A_THMAX, i), eps,
                      w[o_y + m:o_y + 2 * m])
            for j in range(m):
                dx[o_th + i * m + j] = g_th * w[o_y + j]
        dx[o_si + i] = g_si * proj_scalar(x[o_si + i], -s, 0.0, _arr(p, A_SMAX, i), eps)
        lo, hi = _arr(p, A_MULO, i), _arr(p, A_MUHI, i)
        dx[o_mu + i] = g_mu * proj_scalar(x[o_mu + i], s * w[o_xi + i], 0.5 * (lo + hi),
                                           0.5 * (hi - lo), eps)
    for j in range(o_mu + n, x.shape[0]):
        dx[j] = 0.0    # the violation record changes between steps only
    return clamped


@jit
def _write_outputs(x, p, w, out):
    """The outputs (the ``out`` layout of ``_evaluate``) from state ``x`` and the work vector
    ``w`` that ``_rhs`` left at ``x``."""
    n = int(p[P_N])
    m = int(p[P_M])
    o_th = 2 * n
    o_mu = o_th + n * m + n
    V = 0.0
    for i in range(n):
        e_x, e_v = w[_EX * n + i], w[_EV * n + i]
        out[i] = w[_TAU * n + i]
        out[n + i] = e_x
        out[2 * n + i] = e_v
        out[3 * n + i] = abs(e_x) / _arr(p, A_DEX, i)
        out[4 * n + i] = abs(e_v) / _arr(p, A_DEV, i)
        V += (w[_TX * n + i] / (2.0 * _arr(p, A_LAM, i))
              + x[o_mu + i] * w[_TV * n + i] / (2.0 * _arr(p, A_F, i)))
    k = 5 * n
    for j in range(n * m + 2 * n):
        out[k + j] = x[o_th + j]
    k += n * m + 2 * n
    for i in range(n):
        out[k + i] = x[i]
        out[k + n + i] = w[_VREF * n + i]
        out[k + 2 * n + i] = w[_NUD * n + i]
        out[k + 3 * n + i] = w[_UAD * n + i]
        out[k + 4 * n + i] = w[_NUDD * n + i]
        out[k + 5 * n + i] = w[_SX * n + i] / w[_SV * n + i]
    k += 6 * n
    out[k] = V
    o_rec = _tail(x, n) + 2 * n
    out[k + 1] = x[o_rec + N_RECORD]
    for j in range(N_RECORD):
        out[k + 2 + j] = x[o_rec + j]


@jit
def _evaluate(x, u, p, dx, out):
    """The controller at one instant: state derivative into ``dx``, outputs into ``out``.

    ``x = [x_ref (n), v_ref (n), θ̂ (n m), σ̂ (n), μ̂ (n), bound violated yet (2n), first
    violation (N_RECORD), violations, flag]``, ``u = [η (n), ν (n), r (n)]``. Returns True if a
    tan argument had to be clamped. ``out``: the declared outputs from ``tau`` to
    ``violation_limit``, in declaration order.
    """
    work = _workspace(p)
    _held_terms(u, p, work[0], work[1])
    clamped = _rhs(0.0, x, u, p, dx, work)
    _write_outputs(x, p, work[1], out)
    return clamped


@jit
def _out_size(p):
    n = int(p[P_N])
    return 13 * n + n * int(p[P_M]) + 2 + N_RECORD


_rk4 = make_rk4_into(_rhs)


@jit
def _record_violations(t, x, p, out):
    """The barrier check at time ``t`` (s) on the outputs ``out``: a point with some
    ``|e_x,i| ≥ Δe_x,i`` or ``|e_v,i| ≥ Δe_v,i`` is counted, each bound's first violation is
    flagged, and the first violation of all is kept (of several bounds first violated at the
    same point, the most used one). Returns the number of bounds violated for the first time."""
    n = int(p[P_N])
    o_hit = _tail(x, n)
    o_rec = o_hit + 2 * n
    worst, fresh, hit = -1, 0, False
    for i in range(2 * n):      # usage |e|/Δ of e_x[1..n], then e_v[1..n]
        if out[3 * n + i] >= 1.0:
            hit = True
            if x[o_hit + i] == 0.0:
                x[o_hit + i] = 1.0
                fresh += 1
                if worst < 0 or out[3 * n + i] > out[3 * n + worst]:
                    worst = i
    if not hit:
        return 0
    x[o_rec + N_RECORD] += 1.0
    x[o_rec + N_RECORD + 1] = 1.0
    if worst >= 0 and x[o_rec + 1] == 0.0:
        x[o_rec] = t
        x[o_rec + 1] = worst + 1.0
        x[o_rec + 2] = abs(out[n + worst])      # e_x is out[n:2n], e_v out[2n:3n]
        x[o_rec + 3] = _arr(p, A_DEX, worst) if worst < n else _arr(p, A_DEV, worst - n)
    k = out.shape[0] - N_RECORD - 1
    out[k] = x[o_rec + N_RECORD]
    for j in range(N_RECORD):
        out[k + 1 + j] = x[o_rec + j]
    return fresh


@jit
def _clip(x, p):
    """Put the estimates back into their admissible sets after an RK4 sub-step.

    In continuous time the projection keeps θ̂, σ̂, μ̂ inside ‖θ̂_i‖ ≤ θ_max, |σ̂_i| ≤ σ_max,i,
    μ̂_i ∈ [lo_i, hi_i]; a fixed-step integrator can overshoot the thin boundary layer when
    Γ|y| h is comparable with the set's width. Clipping onto a closed convex set that contains
    the true value never increases the distance to it, so it cannot increase V.
    """
    n = int(p[P_N])
    m = int(p[P_M])
    o_th = 2 * n
    o_si = o_th + n * m
    o_mu = o_si + n
    for i in range(n):
        thmax = _arr(p, A_THMAX, i)
        s = 0.0
        for j in range(m):
            s += x[o_th + i * m + j] ** 2
        if s > thmax * thmax:
            scale = thmax / math.sqrt(s)
            for j in range(m):
                x[o_th + i * m + j] *= scale
        smax = _arr(p, A_SMAX, i)
        x[o_si + i] = min(smax, max(-smax, x[o_si + i]))
        x[o_mu + i] = min(_arr(p, A_MUHI, i), max(_arr(p, A_MULO, i), x[o_mu + i]))


@jit
def advance(t, x, h, steps, u, p, out):
    """RK4 over ``[t, t + h]`` with ``u`` held, ``x`` updated in place, then the outputs at
    ``t + h`` into ``out`` and the barrier check there (``_record_violations``).

    ``steps`` RK4 sub-steps, each followed by ``_clip``. Returns the number of bounds violated
    for the first time at ``t + h``.
    """
    work = _workspace(p)
    _held_terms(u, p, work[0], work[1])
    k = np.empty((5, x.shape[0]))
    dt = h / steps
    for i in range(steps):
        _rk4(t + i * dt, x, dt, 1, u, p, k, work)
        _clip(x, p)
    _rhs(t + h, x, u, p, k[0], work)
    _write_outputs(x, p, work[1], out)
    return _record_violations(t + h, x, p, out)


@jit
def kernel(t, h, values, x, p):
    """One communication step of the controller (see ``kernel.py`` for the contract).

    With ``on_violation = "stop"`` a step after a violated point is refused
    (``STATUS_BARRIER``, nothing changed). A step that violates a bound for the first time,
    run from C (``p[P_PY] = 0``), is undone and handed to the Python side
    (``STATUS_NEEDS_PREPARATION``), which runs it again and logs the violation: the native data
    plane has no logger of its own for the message.
    """
    n = int(p[P_N])
    if p[P_STOP] != 0.0 and x[x.shape[0] - 2] > 0.0:
        return STATUS_BARRIER
    steps = substeps(h, values[int(p[P_RK4])])
    if steps == 0:
        return STATUS_BAD_SUBSTEP
    o_in, o_out = int(p[P_IN]), int(p[P_OUT])
    out = values[o_out:o_out + _out_size(p)]
    native = p[P_PY] == 0.0
    if native:
        x_before, out_before = x.copy(), out.copy()
    else:
        x_before, out_before = x[:0], out[:0]
    fresh = advance(t, x, h, steps, values[o_in:o_in + 3 * n], p, out)
    status = finite_status(x, out)
    if status == 0 and native and fresh > 0:   # a failed step is the failure, not a violation
        x[:] = x_before
        out[:] = out_before
        return STATUS_NEEDS_PREPARATION
    return status


@cfunc(KERNEL_SIGNATURE, **KERNEL_OPTIONS)
def native_kernel(t, h, values, n_values, x, n_x, p, n_p):
    """``kernel`` as a C callback for the FMU's native data plane."""
    return kernel(t, h, carray(values, n_values), carray(x, n_x), carray(p, n_p))


def _declare(n: int, pose_unit, rate_unit, force_unit, mass_unit, defaults: dict,
             theta_names: int) -> tuple[Variable, ...]:
    """Variable list of a controller with ``n`` axes and ``theta_names`` θ̂ entries."""
    d = defaults
    vec = (n,) if n > 1 else (1,)
    return (
        Variable("task", "parameter", start="position", type="String", choices=tuple(_TASKS),
                 description="position: r is a position set-point; velocity: r is a body-velocity "
                             "reference"),
        Variable("regressor", "parameter", start=d["regressor"], type="String",
                 choices=d["regressor_choices"],
                 description="θ̂ regressor φ: nu_inf = ‖ν‖∞, x_inf = ‖[η; ν]‖∞ (the paper's), "
                             "state = [φ, φ̇] (single link)"),
        Variable("use_kg_r", "parameter", start=False, type="Boolean",
                 description="Add the paper's feed-forward K_g r to u_ad (eq. 44); breaks V̇ ≤ 0, "
                             "off by default"),
        Variable("on_violation", "parameter", start="stop", type="String",
                 choices=("stop", "continue"),
                 description="After a communication point with some |e| ≥ Δ: stop (the next "
                             "step fails) or continue (e.g. to study recovery); either way the "
                             "first violation of each bound is logged with status Error"),
        Variable("gamma_theta", "parameter", "", d["gamma"], min=0.0,
                 description="Adaptation gain Γ of the θ̂ law"),
        Variable("gamma_sigma", "parameter", "", d["gamma"], min=0.0,
                 description="Adaptation gain Γ of the σ̂ law"),
        Variable("gamma_mu", "parameter", "", d["gamma"], min=0.0,
                 description="Adaptation gain Γ of the μ̂ law"),
        Variable("A_m", "parameter", "1/s", d["A_m"], vec,
                 description="Diagonal of A'_m (< 0): desired velocity dynamics, reference-model "
                             "damping (position task) or pole (velocity task)", max=-1e-9),
        Variable("K_p", "parameter", "1/s2", d["K_p"], vec, min=1e-9,
                 description="Reference-model stiffness of the position task, "
                             "η̈_d = −K_p(η_d − r) + A'_m η̇_d"),
        Variable("omega_bar", "parameter", "", d["omega_bar"], min=1e-9,
                 description="Known input gain ω̄: τ = ω̄ (u_m + u_ad)"),
        Variable("delta_ex", "parameter", pose_unit, d["delta_ex"], vec, min=1e-9,
                 description="Position-error barrier Δe_x per axis"),
        Variable("delta_ev", "parameter", rate_unit, d["delta_ev"], vec, min=1e-9,
                 description="Velocity-error barrier Δe_v per axis"),
        Variable("k_x", "parameter", "1/s", d["k_x"], vec, min=1e-9,
                 description="Back-stepping gain k_x: ν_d = J⁻¹(η̇_d + k_x e_x)"),
        Variable("k_v", "parameter", "", d["k_v"], vec, min=0.0,
                 description="Velocity-error gain k_v (units of μ per s)"),
        *d["nominal"],
        Variable("mu_bounds", "parameter", "", (0.3, 3.0), (2,), min=1e-9,
                 description="μ̂ kept in [lower, upper]·M_nom/ω̄"),
        Variable("theta_max", "parameter", "", d["theta_max"], vec, min=1e-12,
                 description="Projection radius of θ̂_i (ball per axis)"),
        Variable("sigma_max", "parameter", force_unit, d["sigma_max"], vec, min=1e-12,
                 description="Projection bound |σ̂_i| ≤ sigma_max_i"),
        Variable("proj_eps", "parameter", "", 0.1, min=1e-9, max=1e3,
                 description="Projection tolerance ε"),
        Variable("theta0", "parameter", "", 0.0, description="θ̂(t0), every element"),
        Variable("sigma0", "parameter", force_unit, 0.0, vec, description="σ̂(t0)"),
        Variable("e_x0", "parameter", pose_unit, 0.0, vec,
                 description="Initial position error: the reference starts at η(t0) + e_x0"),
        Variable("dv0", "parameter", rate_unit, 0.0, vec,
                 description="Initial reference-velocity offset (η̇_d(0) − η̇(0), or "
                             "ν_ref(0) − ν(0) in the velocity task); 0 gives e_v(0) = "
                             "k_x J⁻¹ e_x(0)"),
        RK4_STEP,
        Variable("eta", "input", pose_unit, 0.0, vec, description="Measured position/attitude η"),
        Variable("nu", "input", rate_unit, 0.0, vec, description="Measured body velocity ν"),
        Variable("r", "input", "", 0.0, vec,
                 description="Reference: position set-point or body-velocity reference (task)"),
        Variable("tau", "output", force_unit, 0.0, vec, description="Control force/torque τ"),
        Variable("e_x", "output", pose_unit, 0.0, vec, description="Position error η_d − η"),
        Variable("e_v", "output", rate_unit, 0.0, vec, description="Velocity error ν_d − ν"),
        Variable("barrier_usage_x", "output", "", 0.0, vec, description="|e_x| / Δe_x"),
        Variable("barrier_usage_v", "output", "", 0.0, vec, description="|e_v| / Δe_v"),
        Variable("theta_hat", "output", "", 0.0, (theta_names,),
                 description="Estimate θ̂ (per axis; single link: [θ̂_φ, θ̂_φ̇])"),
        Variable("sigma_hat", "output", force_unit, 0.0, vec, description="Estimate σ̂"),
        Variable("mu_hat", "output", mass_unit, 0.0, vec, description="Estimate μ̂ (≈ M/(ω ω̄))"),
        Variable("x_ref", "output", pose_unit, 0.0, vec,
                 description="Reference-model position η_d"),
        Variable("v_ref", "output", rate_unit, 0.0, vec,
                 description="Reference-model velocity in body axes (J⁻¹η̇_d or ν_ref)"),
        Variable("v_d", "output", rate_unit, 0.0, vec,
                 description="Desired (virtual) velocity ν_d = J⁻¹(η̇_d + k_x e_x)"),
        Variable("u_ad", "output", force_unit, 0.0, vec, description="Adaptive control part u_ad"),
        Variable("v_d_dot", "output", ACCELERATION if n > 1 else "rad/s2",
                 0.0, vec,
                 description="Analytic dν_d/dt (includes d/dt J⁻¹); ξ_a = v_d_dot − A'_m ν"),
        Variable("position_error_coefficient", "output", "", 1.0, vec,
                 description="The paper's Fig. 4 coefficient S_x/S_v = sec²(Λe_x²)/sec²(Fe_v²) of "
                             "e_x in u_ad, per axis"),
        Variable("V_blf", "output", "", 0.0,
                 description="Σ tan(Λe_x²)/(2Λ) + Σ μ̂ tan(Fe_v²)/(2F): the barrier part of V"),
        Variable("violation", "output", "", 0.0,
                 description="Number of communication points with some |e| ≥ Δ (0 = never)"),
        Variable("violation_time", "output", "s", 0.0,
                 description="Time of the first violation (0 while violation_bound = 0)"),
        Variable("violation_bound", "output", "", 0.0,
                 description="Bound first violated: i for e_x[i], n + i for e_v[i]; 0 = none"),
        Variable("violation_error", "output", "", 0.0,
                 description="|e| of the first violation (unit of its bound)"),
        Variable("violation_limit", "output", "", 0.0,
                 description="Δ of the bound first violated (delta_ex[i] or delta_ev[i])"),
    )


class _BlfController(Component):
    """Shared implementation; see the module docstring."""

    n = 1
    m = 2
    kinematics = 0.0
    initial_feedthrough = True      # tau(t0) is computed from eta, nu, r at t0
    violation_outputs = VIOLATION_OUTPUTS

    kernel = staticmethod(kernel)
    native_kernel = native_kernel

    def __init__(self, **parameters: object) -> None:
        super().__init__(**parameters)
        self._u_index = self._layout.span(INPUTS, 3 * self.n)
        self._out_slice = self._layout.span(OUTPUTS, 13 * self.n + self.n * self.m + 2 + N_RECORD)

    # ---- parameters ---------------------------------------------------------------------
    def check_parameters(self) -> list[Inconsistency]:
        """``Component.check_parameters`` and: ``mu_bounds`` increasing, and the start inside
        the barriers (Theorem 1) as far as it depends on parameters alone: ``|e_x(0)| <
        delta_ex`` with ``e_x(0) = e_x0`` (angles wrapped) on every axis and, for the single
        link (J = 1), ``|e_v(0)| < delta_ev`` with ``e_v(0) = dv0 + k_x e_x0``. With J(η) the
        velocity error at the start depends on the measured η; initialisation checks it."""
        problems = super().check_parameters()
        lo, hi = self.v("mu_bounds")
        if not lo < hi:
            problems.append(Inconsistency(("mu_bounds",), f"'mu_bounds' must be increasing, got "
                                          f"[{lo:g}, {hi:g}]"))
        e_x = self.v("e_x0").copy()
        if self.kinematics:
            e_x[3:6] = (e_x[3:6] + math.pi) % (2.0 * math.pi) - math.pi
        dex = self.v("delta_ex")
        for i in np.flatnonzero(~(np.abs(e_x) < dex)):
            problems.append(Inconsistency(("e_x0", "delta_ex"), (
                f"the start is outside the barrier constraints: |e_x0[{i + 1}]| = "
                f"{abs(e_x[i]):.6g} must be below delta_ex[{i + 1}] = {dex[i]:.6g}")))
        if not self.kinematics:
            e_v = self.v("dv0") + self.v("k_x") * e_x
            dev = self.v("delta_ev")
            for i in np.flatnonzero(~(np.abs(e_v) < dev)):
                problems.append(Inconsistency(("dv0", "k_x", "e_x0", "delta_ev"), (
                    f"the start is outside the barrier constraints: |e_v(0)[{i + 1}]| = "
                    f"|dv0 + k_x e_x0| = {abs(e_v[i]):.6g} must be below delta_ev[{i + 1}] = "
                    f"{dev[i]:.6g}")))
        return problems

    def _params(self) -> np.ndarray:
        n, m = self.n, self.m
        v = self.v
        wbar = float(v("omega_bar")[0])
        am = v("A_m").copy()
        mnom = v("M_nom").copy()
        mu_nom = mnom / wbar
        lo, hi = v("mu_bounds")
        k_m = -(mnom * am + v("D_nom")) / wbar
        if self.options["task"] == "position":
            k_g = v("K_p") * mnom
        else:
            k_g = -am * mnom
        arrays = {
            "k_x": v("k_x"), "k_v": v("k_v"), "A_m": am, "K_p": v("K_p"),
            "Lam": math.pi / (2.0 * v("delta_ex") ** 2), "F": math.pi / (2.0 * v("delta_ev") ** 2),
            "K_m": k_m, "K_g": k_g, "sig_max": v("sigma_max"),
            "mu_lo": lo * mu_nom, "mu_hi": hi * mu_nom,
            "d_ex": v("delta_ex"), "d_ev": v("delta_ev"),
            "th_max": v("theta_max"),
        }
        p = np.zeros(P_ARR + len(_ARRAYS) * n)
        p[P_N], p[P_M], p[P_KIN] = n, m, self.kinematics
        p[P_TASK] = _TASKS[str(self.options["task"])]
        p[P_REG] = _REGRESSORS[str(self.options["regressor"])]
        p[P_KG] = 1.0 if self.options["use_kg_r"] else 0.0
        p[P_WBAR] = wbar
        p[P_GTH], p[P_GSI], p[P_GMU] = (float(v(g)[0]) for g in
                                         ("gamma_theta", "gamma_sigma", "gamma_mu"))
        p[P_EPS] = float(v("proj_eps")[0])
        p[P_RK4], p[P_IN] = self.offset("rk4_step"), self._u_index.start
        p[P_OUT] = self._out_slice.start
        p[P_STOP] = 1.0 if self.options["on_violation"] == "stop" else 0.0
        for k, name in enumerate(_ARRAYS):
            p[P_ARR + k * n:P_ARR + (k + 1) * n] = arrays[name]
        return p

    def model_constants(self) -> dict[str, np.ndarray]:
        """Derived constants (for tests and documentation): K_m, K_g, Λ, F, μ bounds.

        Raises
        ------
        ParameterError
            If ``check_parameters`` finds a problem.
        """
        self.require_valid_parameters()
        p = self._params()
        n = self.n
        get = {name: p[P_ARR + k * n:P_ARR + (k + 1) * n].copy() for k, name in enumerate(_ARRAYS)}
        return {"K_m": get["K_m"], "K_g": get["K_g"], "Lambda": get["Lam"], "F": get["F"],
                "mu_lower": get["mu_lo"], "mu_upper": get["mu_hi"]}

    # ---- life cycle ---------------------------------------------------------------------
    def _prepare(self) -> np.ndarray:
        self._p = self._params()
        return self._p

    def _initialize(self, t0: float) -> None:
        n, m = self.n, self.m
        u = self.values[self._u_index]
        eta, nu = u[:n], u[n:2 * n]
        J = np.eye(n)
        if self.kinematics:
            Ji, dJi = np.eye(n), np.zeros((n, n))
            jacobians_into(eta, nu, J, Ji, dJi)
        xr = eta + self.v("e_x0")
        if self.options["task"] == "position":
            vr = J @ nu + self.v("dv0")
        else:
            vr = nu + self.v("dv0")
        mu0 = self.v("M_nom") / float(self.v("omega_bar")[0])
        self.x = np.concatenate([xr, vr, np.full(n * m, self.v("theta0")[0]), self.v("sigma0"),
                                 mu0, np.zeros(2 * n + N_RECORD + 2)])
        out = self.values[self._out_slice]
        _evaluate(self.x, u, self._p, np.empty(self.x.size), out)
        self._check_start(out)

    def _check_start(self, out: np.ndarray) -> None:
        n = self.n
        e_x, e_v = out[n:2 * n], out[2 * n:3 * n]
        dex, dev = self.v("delta_ex"), self.v("delta_ev")
        bad = []
        for i in range(n):
            if not abs(e_x[i]) < dex[i]:
                bad.append(f"|e_x[{i + 1}]| = {abs(e_x[i]):.6g} >= delta_ex = {dex[i]:.6g}")
            if not abs(e_v[i]) < dev[i]:
                bad.append(f"|e_v[{i + 1}]| = {abs(e_v[i]):.6g} >= delta_ev = {dev[i]:.6g}")
        if bad:
            raise ConstraintViolation(
                f"{self.type_name}: the start is outside the barrier constraints (Theorem 1 "
                f"needs |e_x(0)| < delta_ex and |e_v(0)| < delta_ev on every axis): "
                + "; ".join(bad) + ". Reduce e_x0/dv0 (e_v(0) = k_x J^-1 e_x0 + dv0) or widen "
                "the barriers.")

    def advance(self, t: float, h: float) -> None:
        """``Component.advance``, logging the first violation of each bound (``log``).

        Raises
        ------
        ConstraintViolation
            For a step after a violated point with ``on_violation = "stop"``.
        """
        hits = self.x[_tail(self.x, self.n):][:2 * self.n].copy()
        self.p[P_PY] = 1.0
        try:
            super().advance(t, h)
        finally:
            self.p[P_PY] = 0.0
        fresh = np.flatnonzero(self.x[_tail(self.x, self.n):][:2 * self.n] > hits)
        if fresh.size and self.log is not None:
            out = self.values[self._out_slice]         # e_x is out[n:2n], e_v out[2n:3n]
            deltas = np.concatenate([self.v("delta_ex"), self.v("delta_ev")])
            for k in map(int, fresh):
                error, delta = abs(out[self.n + k]), deltas[k]
                self.log(f"{self.type_name}: barrier constraint violated at t = {self.time:.9g} s: "
                         f"{self.bound_text(k, error, delta)} (the first violation of this bound; "
                         f"on_violation = \"{self.options['on_violation']}\")")

    @classmethod
    def bound_name(cls, k: int) -> str:
        """``e_x[i]`` or ``e_v[i]`` for bound ``k`` (0-based: e_x[1..n], then e_v[1..n])."""
        return f"e_{'x' if k < cls.n else 'v'}[{k % cls.n + 1}]"

    @classmethod
    def bound_text(cls, k: int, error: float, limit: float) -> str:
        """``|e_x[i]| = error >= delta_ex[i] = limit`` for bound ``k``."""
        name = cls.bound_name(k)
        return f"|{name}| = {error:.6g} >= delta_{name.replace('_', '')} = {limit:.6g}"

    def raise_failure(self, status: int, t: float) -> None:
        if status != STATUS_BARRIER:
            super().raise_failure(status, t)
        rec = self.x[_tail(self.x, self.n) + 2 * self.n:][:N_RECORD]
        raise ConstraintViolation(
            f"{self.type_name}: step from t = {t:.9g} s refused: a barrier constraint was "
            f"violated at t = {rec[0]:.9g} s: {self.bound_text(int(rec[1]) - 1, rec[2], rec[3])} "
            "(on_violation = \"stop\")")


class BlfController1(_BlfController):
    """L1 adaptive back-stepping BLF controller for the single link (case study I), J = 1.

    Defaults: the case-I gains of docs/paper-notes.md (k_x = 1, k_v = 10, Δe_x = 0.5, Δe_v = 1.5,
    Γ = 1e4), the reference model of A_m (K_p = 1, A'_m = −1.4), J_nom = 1, D_nom = 1.4 (so
    K_m = 0), ω̄ = 1, ‖θ̂‖ ≤ 5, |σ̂| ≤ 10, regressor φ = [φ, φ̇].
    """

    type_name = "blf_1dof"
    summary = "L1 adaptive back-stepping controller with barrier Lyapunov functions, single link"
    n, m, kinematics = 1, 2, 0.0
    VARIABLES = _declare(1, "rad", "rad/s", "N.m", "kg.m2", dict(
        regressor="state", regressor_choices=("state",), gamma=1e4, A_m=-1.4, K_p=1.0,
        omega_bar=1.0, delta_ex=0.5, delta_ev=1.5, k_x=1.0, k_v=10.0, theta_max=5.0,
        sigma_max=10.0, nominal=(
            Variable("M_nom", "parameter", "kg.m2", 1.0, (1,), min=1e-9,
                     description="Nominal inertia J: μ̂(0) = M_nom/ω̄, bounds and K_m"),
            Variable("D_nom", "parameter", "N.m.s", 1.4, (1,),
                     description="Nominal linear damping, K_m = −(M_nom A'_m + D_nom)/ω̄"))),
        theta_names=2)


class BlfController6(_BlfController):
    """L1 adaptive back-stepping BLF controller for the 6-DOF ROV, J(η)-aware.

    Defaults: Table 2 (Γ = 5e5, A'_m = −2I, ω̄ = 1.1, Δe_x = 1.1, Δe_v = 0.9, k_x = 0.5,
    k_v = 850), K_p = I; nominal model M_nom = M_RB + 0.7 M_A, D_nom = 0.7 D_L of Minerva;
    |θ̂_i| ≤ 2000, |σ̂_i| ≤ 5000, μ̂_i ∈ [0.3, 3]·M_nom,i/ω̄; regressor ‖ν‖∞.
    """

    type_name = "blf_6dof"
    summary = "L1 adaptive back-stepping controller with barrier Lyapunov functions, 6-DOF ROV"
    n, m, kinematics = 6, 1, 1.0
    VARIABLES = _declare(6, POSE, RATE, FORCE, INERTIA, dict(
        regressor="nu_inf", regressor_choices=("nu_inf", "x_inf"), gamma=5e5, A_m=-2.0, K_p=1.0,
        omega_bar=1.1, delta_ex=1.1, delta_ev=0.9, k_x=0.5, k_v=850.0, theta_max=2000.0,
        sigma_max=5000.0, nominal=(NOMINAL_MASS, NOMINAL_DAMPING)), theta_names=6)
