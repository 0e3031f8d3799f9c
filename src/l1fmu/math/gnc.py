"""Textbook guidance-navigation-control helpers for marine craft (Fossen 2021 notation).

Plain numpy functions with the names of Fossen's *PythonVehicleSimulator* ``lib/gnc.py``
(``Smtrx``, ``Rzyx``, ``Tzyx``, ``m2c``, ``gvect``, ...), written from the textbook equations
(T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed., Wiley
2021, ch. 2-4). Frames: NED for position, zyx Euler angles ``(phi, theta, psi)``, body axes
forward-starboard-down. Quaternions are unit and scalar first, ``q = [eta, eps1, eps2, eps3]``.

They are not used in any time-critical loop. ``Rzyx``, ``Tzyx`` and ``Jzyx`` are the compiled
kinematics of :mod:`l1fmu.math.kinematics` (the kernels' one copy) returned as arrays.
"""

from __future__ import annotations

import numpy as np

from .kinematics import COS_PITCH_MIN, euler_rate, rotation


def Smtrx(a: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix ``S(a)`` with ``S(a) b = a x b``.

    Parameters
    ----------
    a : array_like, shape (3,)

    Returns
    -------
    ndarray, shape (3, 3)
    """
    a1, a2, a3 = np.asarray(a, dtype=float)
    return np.array([[0.0, -a3, a2],
                     [a3, 0.0, -a1],
                     [-a2, a1, 0.0]])


def Rzyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """Rotation matrix body -> NED for zyx Euler angles (rad): ``R = Rz(psi) Ry(theta) Rx(phi)``.

    The compiled :func:`l1fmu.math.kinematics.rotation` as an array.
    """
    return np.array(rotation(float(phi), float(theta), float(psi)))


def Tzyx(phi: float, theta: float) -> np.ndarray:
    """Euler-rate transform ``[phi, theta, psi]' = T(phi, theta) [p, q, r]`` (rad).

    The compiled :func:`l1fmu.math.kinematics.euler_rate` as an array.

    Raises
    ------
    ValueError
        Where the kernels' guard acts, ``|cos(theta)| < COS_PITCH_MIN`` (theta = +-90 deg).
    """
    if abs(np.cos(theta)) < COS_PITCH_MIN:
        raise ValueError("Tzyx is singular at theta = +-90 deg")
    return np.array(euler_rate(float(phi), float(theta)))


def Jzyx(eta: np.ndarray) -> np.ndarray:
    """Kinematic transform ``eta' = J(eta) nu`` = ``diag(Rzyx, Tzyx)``, shape (6, 6).

    Parameters
    ----------
    eta : array_like, shape (6,)
        ``[x, y, z, phi, theta, psi]`` (m, rad).
    """
    phi, theta, psi = np.asarray(eta, dtype=float)[3:6]
    J = np.zeros((6, 6))
    J[:3, :3] = Rzyx(phi, theta, psi)
    J[3:, 3:] = Tzyx(phi, theta)
    return J


def m2c(M: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """Coriolis-centripetal matrix ``C(nu)`` from a 6x6 inertia matrix, skew-symmetric form.

    ``C = [[0, -S(M11 nu1 + M12 nu2)], [-S(M11 nu1 + M12 nu2), -S(M21 nu1 + M22 nu2)]]``
    (Fossen 2021, Thm. 3.2 / eq. 6.43) with ``M`` symmetrised first, so ``C = -C'`` and
    ``nu' C(nu) nu = 0``. Linear in ``M``: ``m2c(M_RB + M_A) = C_RB + C_A``.

    Parameters
    ----------
    M : array_like, shape (6, 6)
        Rigid-body and/or added inertia (kg, kg m, kg m^2).
    nu : array_like, shape (6,)
        Body velocity ``[u, v, w, p, q, r]`` (m/s, rad/s).

    Returns
    -------
    ndarray, shape (6, 6)
    """
    M = 0.5 * (np.asarray(M, dtype=float) + np.asarray(M, dtype=float).T)
    nu = np.asarray(nu, dtype=float)
    a = M[:3, :3] @ nu[:3] + M[:3, 3:] @ nu[3:]
    b = M[3:, :3] @ nu[:3] + M[3:, 3:] @ nu[3:]
    C = np.zeros((6, 6))
    C[:3, 3:] = -Smtrx(a)
    C[3:, :3] = -Smtrx(a)
    C[3:, 3:] = -Smtrx(b)
    return C


def gvect(W: float, B: float, theta: float, phi: float, r_bg: np.ndarray,
          r_bb: np.ndarray) -> np.ndarray:
    """Restoring forces and moments ``g(eta)`` of a submerged body (Fossen 2021, eq. 4.6).

    Parameters
    ----------
    W, B : float
        Weight and buoyancy (N).
    theta, phi : float
        Pitch and roll (rad).
    r_bg, r_bb : array_like, shape (3,)
        Centre of gravity and of buoyancy in body axes (m).

    Returns
    -------
    ndarray, shape (6,)
        Enters the equations of motion as ``M nu' + ... + g(eta) = tau`` (N, N m).
    """
    xg, yg, zg = np.asarray(r_bg, dtype=float)
    xb, yb, zb = np.asarray(r_bb, dtype=float)
    sth, cth = np.sin(theta), np.cos(theta)
    sphi, cphi = np.sin(phi), np.cos(phi)
    return np.array([
        (W - B) * sth,
        -(W - B) * cth * sphi,
        -(W - B) * cth * cphi,
        -(yg * W - yb * B) * cth * cphi + (zg * W - zb * B) * cth * sphi,
        (zg * W - zb * B) * sth + (xg * W - xb * B) * cth * cphi,
        -(xg * W - xb * B) * cth * sphi - (yg * W - yb * B) * sth,
    ])


def euler2q(phi: float, theta: float, psi: float) -> np.ndarray:
    """Unit quaternion ``[eta, eps1, eps2, eps3]`` of zyx Euler angles (rad), ``eta >= 0``."""
    c1, s1 = np.cos(0.5 * phi), np.sin(0.5 * phi)
    c2, s2 = np.cos(0.5 * theta), np.sin(0.5 * theta)
    c3, s3 = np.cos(0.5 * psi), np.sin(0.5 * psi)
    q = np.array([c1 * c2 * c3 + s1 * s2 * s3,
                  s1 * c2 * c3 - c1 * s2 * s3,
                  c1 * s2 * c3 + s1 * c2 * s3,
                  c1 * c2 * s3 - s1 * s2 * c3])
    return q if q[0] >= 0.0 else -q


def q2euler(q: np.ndarray) -> np.ndarray:
    """zyx Euler angles ``[phi, theta, psi]`` (rad) of a unit quaternion; theta in [-pi/2, pi/2]."""
    e0, e1, e2, e3 = np.asarray(q, dtype=float) / np.linalg.norm(q)
    phi = np.arctan2(2.0 * (e0 * e1 + e2 * e3), 1.0 - 2.0 * (e1 * e1 + e2 * e2))
    theta = np.arcsin(np.clip(2.0 * (e0 * e2 - e3 * e1), -1.0, 1.0))
    psi = np.arctan2(2.0 * (e0 * e3 + e1 * e2), 1.0 - 2.0 * (e2 * e2 + e3 * e3))
    return np.array([phi, theta, psi])


def Rquat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix body -> NED of a unit quaternion: ``R = I + 2 eta S(eps) + 2 S(eps)^2``."""
    q = np.asarray(q, dtype=float)
    S = Smtrx(q[1:])
    return np.eye(3) + 2.0 * q[0] * S + 2.0 * S @ S


def Tquat(q: np.ndarray) -> np.ndarray:
    """Quaternion rate transform ``q' = T(q) w`` with ``w`` the body angular rate, shape (4, 3).

    Equal to ``1/2 q (x) [0, w]`` (Hamilton product).
    """
    e0, e1, e2, e3 = np.asarray(q, dtype=float)
    return 0.5 * np.array([[-e1, -e2, -e3],
                           [e0, -e3, e2],
                           [e3, e0, -e1],
                           [-e2, e1, e0]])
