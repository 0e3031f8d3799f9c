"""The one compiled copy of the zyx-Euler kinematics (``l1fmu.math.kinematics``).

Independent checks: R against the quaternion path and orthonormality, T⁻¹ against the angular
velocity ``S(ω) = Rᵀ Ṙ`` by finite differences of R, T against T⁻¹, ``d/dt J⁻¹`` against finite
differences. Then one test per removed copy: the kernels' old inline formulas, written out here
as they were, give the same numbers (bit-identical where the formula is the same, to rounding
where the old ROV grouped the products differently) at angles down to the guard, and the guard
itself.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from l1fmu.components.l1 import _measure_and_reference
from l1fmu.components.rov import _outputs
from l1fmu.math.gnc import Jzyx, Rquat, Tquat, Tzyx, euler2q, q2euler
from l1fmu.math.kinematics import (COS_PITCH_MIN, euler_rate, euler_rate_inverse,
                                   guarded_cos_pitch, jacobians_into, rotation)

RNG = np.random.default_rng(11)
HALF = math.pi / 2
# distances from ±90° pitch down to 2e-6 rad (|cos θ| ≥ 1e-6 keeps the guard inactive)
_NEAR = np.r_[-np.logspace(-1, np.log10(2e-6), 12), np.logspace(np.log10(2e-6), -1, 12)]
PITCHES = np.r_[HALF + _NEAR, -HALF + _NEAR, RNG.uniform(-3.1, 3.1, 12)]


def _angles():
    """(φ, θ, ψ) triples (rad): every pitch of PITCHES with random roll and yaw."""
    return [(RNG.uniform(-math.pi, math.pi), th, RNG.uniform(-math.pi, math.pi))
            for th in PITCHES]


def test_rotation_is_orthonormal_and_equals_the_quaternion_rotation():
    for phi, th, psi in _angles():
        R = np.array(rotation(phi, th, psi))
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(Rquat(euler2q(phi, th, psi)), R, atol=1e-14)


def test_euler_rate_inverse_is_the_angular_velocity_of_the_rotation():
    """``S(ω) = Rᵀ Ṙ`` along ``Θ(s) = Θ + s Θ̇``, Ṙ by central differences."""
    eps = 1e-6
    for phi, th, psi in _angles():
        a, rate = np.array([phi, th, psi]), RNG.normal(size=3)
        dR = (np.array(rotation(*(a + eps * rate))) - np.array(rotation(*(a - eps * rate)))) / (
            2 * eps)
        S = np.array(rotation(*a)).T @ dR
        omega = np.array([S[2, 1], S[0, 2], S[1, 0]])
        np.testing.assert_allclose(np.array(euler_rate_inverse(phi, th)) @ rate, omega,
                                   atol=1e-8)


def test_euler_rate_inverts_the_inverse_and_the_quaternion_flow():
    for phi, th, _ in _angles():
        T = np.array(euler_rate(phi, th))
        np.testing.assert_allclose(T @ np.array(euler_rate_inverse(phi, th)), np.eye(3),
                                   atol=1e-15 / max(abs(math.cos(th)), 1e-6) ** 2)
    for phi, th, psi in _angles()[-12:]:
        # away from the singularity: Euler angles after a short quaternion flow q' = T(q) ω
        w, eps = RNG.normal(size=3), 1e-7
        q = euler2q(phi, th, psi)
        e0 = q2euler(q)
        e1 = q2euler(q + eps * Tquat(q) @ w)
        d = (e1 - e0 + math.pi) % (2 * math.pi) - math.pi
        np.testing.assert_allclose(d / eps, np.array(euler_rate(*e0[:2])) @ w, rtol=1e-4,
                                   atol=1e-5)


def test_the_guard_keeps_T_finite_with_the_sign_of_cos_theta():
    for side in (1.0, -1.0):
        for th in (side * HALF, side * (HALF + 1e-9), side * (HALF - 1e-9)):
            c = math.cos(th)
            assert abs(c) < COS_PITCH_MIN
            assert guarded_cos_pitch(th) == math.copysign(COS_PITCH_MIN, c)
            T = np.array(euler_rate(0.3, th))
            assert np.isfinite(T).all() and np.abs(T).max() <= 1.0 / COS_PITCH_MIN
            assert T[2, 2] == math.cos(0.3) / math.copysign(COS_PITCH_MIN, c)
        # just outside the guard T is the plain formula
        th = side * (HALF - 2e-6)
        assert guarded_cos_pitch(th) == math.cos(th)
    with pytest.raises(ValueError):
        Tzyx(0.0, HALF - 1e-7)      # the numpy helper refuses where the kernels' guard acts


def test_jacobians_are_the_block_diagonals_and_the_rate_of_the_inverse():
    for phi, th, psi in _angles():
        eta = np.r_[RNG.normal(size=3), phi, th, psi]
        nu = RNG.normal(size=6)
        J, Ji, dJi = np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 6))
        jacobians_into(eta, nu, J, Ji, dJi)
        R = np.array(rotation(phi, th, psi))
        zero = np.zeros((3, 3))
        np.testing.assert_array_equal(J, np.block([[R, zero],
                                                   [zero, np.array(euler_rate(phi, th))]]))
        np.testing.assert_array_equal(Ji, np.block([[R.T, zero],
                                                    [zero, np.array(euler_rate_inverse(phi, th))]]))
        if abs(math.cos(th)) > 0.3:
            # d/dt J⁻¹ along η̇ = J ν, central differences of the numerical inverse
            eps = 1e-6
            etadot = J @ nu
            num = (np.linalg.inv(Jzyx(eta + eps * etadot))
                   - np.linalg.inv(Jzyx(eta - eps * etadot))) / (2 * eps)
            np.testing.assert_allclose(dJi, num, atol=1e-7)


# ---- the removed copies, as they were in the kernels ------------------------------------------
def _old_blf_kinematics(eta, nu):
    """``l1_blf._kinematics`` before the shared copy (guard 1e-6 on cos θ everywhere)."""
    J, Jinv, dJinv = np.zeros((6, 6)), np.zeros((6, 6)), np.zeros((6, 6))
    phi, th, psi = eta[3], eta[4], eta[5]
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(th), math.sin(th)
    cp, sp = math.cos(psi), math.sin(psi)
    if abs(ct) < 1e-6:
        ct = 1e-6 if ct >= 0.0 else -1e-6
    J[0, 0] = cp * ct
    J[0, 1] = -sp * cf + cp * st * sf
    J[0, 2] = sp * sf + cp * cf * st
    J[1, 0] = sp * ct
    J[1, 1] = cp * cf + sf * st * sp
    J[1, 2] = -cp * sf + st * sp * cf
    J[2, 0] = -st
    J[2, 1] = ct * sf
    J[2, 2] = ct * cf
    tt = st / ct
    J[3, 3], J[3, 4], J[3, 5] = 1.0, sf * tt, cf * tt
    J[4, 4], J[4, 5] = cf, -sf
    J[5, 4], J[5, 5] = sf / ct, cf / ct
    Jinv[3, 3], Jinv[3, 5] = 1.0, -st
    Jinv[4, 4], Jinv[4, 5] = cf, sf * ct
    Jinv[5, 4], Jinv[5, 5] = -sf, cf * ct
    w0, w1, w2 = nu[3], nu[4], nu[5]
    phid = w0 + J[3, 4] * w1 + J[3, 5] * w2
    thd = cf * w1 - sf * w2
    dJinv[3, 5] = -ct * thd
    dJinv[4, 4] = -sf * phid
    dJinv[4, 5] = cf * ct * phid - sf * st * thd
    dJinv[5, 4] = -cf * phid
    dJinv[5, 5] = -sf * ct * phid - cf * st * thd
    Jinv[:3, :3] = J[:3, :3].T
    for b in range(3):
        r0, r1, r2 = J[b, 0], J[b, 1], J[b, 2]
        dJinv[0, b] = -(w1 * r2 - w2 * r1)
        dJinv[1, b] = -(w2 * r0 - w0 * r2)
        dJinv[2, b] = -(w0 * r1 - w1 * r0)
    return J, Jinv, dJinv


def test_blf_kinematics_are_bit_identical_to_the_old_inline_copy():
    for phi, th, psi in _angles():
        eta, nu = np.r_[RNG.normal(size=3), phi, th, psi], RNG.normal(size=6)
        new = np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 6))
        jacobians_into(eta, nu, *new)
        for a, b in zip(new, _old_blf_kinematics(eta, nu)):
            np.testing.assert_array_equal(a, b)


def _old_l1_outer_loop(eta, e):
    """``l1._measure_and_reference``'s ``Rᵀ e_lin`` and ``T⁻¹ e_ang`` before the shared copy."""
    cf, sf = math.cos(eta[3]), math.sin(eta[3])
    ct, st = math.cos(eta[4]), math.sin(eta[4])
    cp, sp = math.cos(eta[5]), math.sin(eta[5])
    r00, r01, r02 = cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st
    r10, r11, r12 = sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf
    r20, r21, r22 = -st, ct * sf, ct * cf
    e0, e1, e2, e3, e4, e5 = e
    return np.array([r00 * e0 + r10 * e1 + r20 * e2, r01 * e0 + r11 * e1 + r21 * e2,
                     r02 * e0 + r12 * e1 + r22 * e2, e3 - st * e5, cf * e4 + ct * sf * e5,
                     -sf * e4 + ct * cf * e5])


def test_l1_outer_loop_is_bit_identical_to_the_old_inline_copy():
    kp = np.array([0.7, 1.1, 1.3, 0.9, 1.7, 0.5])
    q = np.r_[6, 0, 1, kp]           # n = 6, x = [eta, nu], position task
    for phi, th, psi in _angles():
        eta = np.r_[RNG.normal(size=3), phi, th, psi]
        r = eta + RNG.uniform(-0.5, 0.5, 6)         # angle errors below π: no wrap
        ref, xm = np.empty(6), np.empty(12)
        _measure_and_reference(np.r_[eta, RNG.normal(size=6), r], q, xm, ref)
        e = np.r_[(r[:3] - eta[:3]) * kp[:3],
                  [math.atan2(math.sin(d), math.cos(d)) for d in r[3:] - eta[3:]] * kp[3:]]
        np.testing.assert_array_equal(ref, _old_l1_outer_loop(eta, e))


def test_rov_euler_rates_agree_with_the_old_inline_copy():
    """Old: ``φ̇ = p + (sφ q + cφ r) sθ / cθ`` with the quaternion's sθ and a 1e-9 guard; the
    shared T groups the products as ``(sφ tθ) q + (cφ tθ) r``, so they agree to rounding (of the
    terms, which may cancel), and the guard moved to 1e-6."""
    for phi, th, psi in _angles():
        q = euler2q(phi, th, psi)
        x = np.r_[RNG.normal(size=3), q, RNG.normal(size=6)]
        out = np.empty(18)
        _outputs(x, out)
        sth = min(1.0, max(-1.0, 2.0 * (q[0] * q[2] - q[3] * q[1])))
        phi_o, th_o = out[3], out[4]
        cphi, sphi, cth = math.cos(phi_o), math.sin(phi_o), math.cos(th_o)
        wp, wq, wr = x[10:13]
        old = [wp + (sphi * wq + cphi * wr) * sth / cth, cphi * wq - sphi * wr,
               (sphi * wq + cphi * wr) / cth]
        scale = (abs(wp) + abs(wq) + abs(wr)) / abs(cth)
        np.testing.assert_allclose(out[15:18], old, rtol=0, atol=8 * np.finfo(float).eps * scale)
