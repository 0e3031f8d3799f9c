"""The 6-DOF kinematics of zyx Euler angles, compiled: ``η̇ = J(η) ν``, ``J = diag(R(Θ), T(Θ))``.

The one copy used by the compiled kernels (``rov``, ``l1_6dof``, ``blf_6dof``; numba inlines
these ``@jit`` functions into them) and by the numpy helpers of :mod:`l1fmu.math.gnc`.
``η = [x, y, z, φ, θ, ψ]`` (m, rad) in NED, ``ν = [u, v, w, p, q, r]`` (m/s, rad/s) in body
axes (Fossen 2021, eq. 2.18-2.41). Matrices are returned as tuples of rows, which numba keeps
in registers.
"""

from __future__ import annotations

import math

from .jit import jit

COS_PITCH_MIN = 1e-6
"""The one singularity guard: ``|cos θ|`` below this is taken as ``±COS_PITCH_MIN`` in ``T(Θ)``.

``T(Θ)`` has ``1/cos θ`` entries and is singular at θ = ±90° (gimbal lock). The guard bounds
its entries by 1e6, so a kernel that passes the singularity gives finite numbers (the native
data plane runs without the interpreter and reports a non-finite value as a failed step). Where
it does not act, ``T`` is still accurate to about 1e-10 relative: θ near 90° carries an absolute
rounding of about 1e-16 rad (half an ulp of π/2), which is a relative error of at most 1e-10 in
``1/cos θ`` for ``|cos θ| ≥ 1e-6``. Within the guard (``|90° − |θ|| < 1e-6`` rad) the Euler
rates are not meaningful anyway. ``R(Θ)`` and ``T(Θ)⁻¹`` have no singularity and no guard.
See docs/paper-notes.md ("Euler-angle singularity").
"""


@jit
def guarded_cos_pitch(theta):
    """``cos θ`` kept at least ``COS_PITCH_MIN`` from zero, with its sign (θ in rad)."""
    c = math.cos(theta)
    if abs(c) < COS_PITCH_MIN:
        c = COS_PITCH_MIN if c >= 0.0 else -COS_PITCH_MIN
    return c


@jit
def rotation(phi, theta, psi):
    """``R(Θ) = Rz(ψ) Ry(θ) Rx(φ)``, body -> NED, as three rows (angles in rad)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return ((cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st),
            (sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf),
            (-st, ct * sf, ct * cf))


@jit
def euler_rate(phi, theta):
    """``T(Θ)`` with ``[φ̇, θ̇, ψ̇] = T(Θ) [p, q, r]``, as three rows, guarded by ``COS_PITCH_MIN``."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct = guarded_cos_pitch(theta)
    tt = math.sin(theta) / ct
    return ((1.0, sf * tt, cf * tt),
            (0.0, cf, -sf),
            (0.0, sf / ct, cf / ct))


@jit
def euler_rate_inverse(phi, theta):
    """``T(Θ)⁻¹`` with ``[p, q, r] = T(Θ)⁻¹ [φ̇, θ̇, ψ̇]``, as three rows (no singularity)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    return ((1.0, 0.0, -st),
            (0.0, cf, sf * ct),
            (0.0, -sf, cf * ct))


@jit
def jacobians_into(eta, nu, J, Jinv, dJinv):
    """Fill ``J(η)``, ``J(η)⁻¹`` and ``d/dt J(η)⁻¹`` (6x6 arrays) for body velocity ``ν``.

    ``J = diag(R, T)``, ``J⁻¹ = diag(Rᵀ, T⁻¹)`` (``J⁻¹`` is the exact inverse where the guard of
    ``T`` does not act); ``d/dt Rᵀ = −S(ω) Rᵀ`` and ``d/dt T⁻¹ = ∂T⁻¹/∂φ φ̇ + ∂T⁻¹/∂θ θ̇`` with
    ``[φ̇, θ̇, ψ̇] = T ω``.
    """
    phi, theta = eta[3], eta[4]
    R = rotation(phi, theta, eta[5])
    T = euler_rate(phi, theta)
    Ti = euler_rate_inverse(phi, theta)
    J[:, :] = 0.0
    Jinv[:, :] = 0.0
    dJinv[:, :] = 0.0
    for a in range(3):
        for b in range(3):
            J[a, b] = R[a][b]
            Jinv[a, b] = R[b][a]
            J[3 + a, 3 + b] = T[a][b]
            Jinv[3 + a, 3 + b] = Ti[a][b]
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    w0, w1, w2 = nu[3], nu[4], nu[5]
    phid = w0 + T[0][1] * w1 + T[0][2] * w2
    thd = cf * w1 - sf * w2
    dJinv[3, 5] = -ct * thd
    dJinv[4, 4] = -sf * phid
    dJinv[4, 5] = cf * ct * phid - sf * st * thd
    dJinv[5, 4] = -cf * phid
    dJinv[5, 5] = -sf * ct * phid - cf * st * thd
    # d/dt Rᵀ = −S(ω) Rᵀ, with S(ω) v = ω × v: column b of it is −ω × (row b of R)
    for b in range(3):
        r0, r1, r2 = R[b]
        dJinv[0, b] = -(w1 * r2 - w2 * r1)
        dJinv[1, b] = -(w2 * r0 - w0 * r2)
        dJinv[2, b] = -(w0 * r1 - w1 * r0)
