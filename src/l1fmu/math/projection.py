"""The Pomet-Praly projection operator, for vectors, per-channel intervals and per-channel balls.

With ``f(θ) = ((ε + 1) θᵀθ − θ_max²) / (ε θ_max²)`` the set ``f ≤ 1`` is the ball
``‖θ‖ ≤ θ_max`` (invariant under ``θ̇ = Γ Proj(θ, y)``) and ``f ≤ 0`` the inner ball
``‖θ‖ ≤ θ_max / √(1 + ε)``, where the operator is the identity. The paper's eq. (14) lacks the
``+1`` and the factor ``f`` in the correction; see docs/paper-notes.md.

``proj_into``, ``proj_1`` and ``proj_interval`` are the allocation-free forms the controller
kernels call.
"""

from __future__ import annotations

import numpy as np
from .jit import jit


@jit
def proj_1(theta, y, theta_max, eps):
    """``Proj(θ, y)`` (see ``proj``) for a one-element estimate, as scalars.

    The same bits as ``proj`` of one-element arrays: ``np.dot`` of one-element vectors is
    ``0 + a b``, which differs from ``a b`` only in the sign of a zero, and that cannot change
    the result.
    """
    scale = eps * theta_max * theta_max
    f = ((eps + 1.0) * (theta * theta) - theta_max * theta_max) / scale
    if f > 0.0:
        grad = (2.0 * (eps + 1.0) / scale) * theta
        g_dot_y = grad * y
        if g_dot_y > 0.0:
            return y - (f * g_dot_y / (grad * grad)) * grad
    return y


@jit
def proj_into(theta, y, theta_max, eps, grad):
    """``y ← Proj(θ, y)`` (see ``proj``), in place and without allocating.

    Parameters
    ----------
    theta, y : ndarray
        Current estimate and unprojected update direction, same shape; ``y`` is overwritten.
    theta_max, eps : float
        As in ``proj``.
    grad : ndarray
        Scratch, same shape as ``theta`` (holds ``∇f`` when the shell is reached).
    """
    if theta.shape[0] == 1:
        y[0] = proj_1(theta[0], y[0], theta_max, eps)
        return
    scale = eps * theta_max * theta_max
    f = ((eps + 1.0) * np.dot(theta, theta) - theta_max * theta_max) / scale
    if f > 0.0:
        c = 2.0 * (eps + 1.0) / scale
        for j in range(theta.shape[0]):
            grad[j] = c * theta[j]
        g_dot_y = np.dot(grad, y)
        if g_dot_y > 0.0:
            k = f * g_dot_y / np.dot(grad, grad)
            for j in range(y.shape[0]):
                y[j] = y[j] - k * grad[j]


@jit
def proj(theta, y, theta_max, eps):
    """Projection of the update direction ``y`` for the estimate ``theta`` (vectors).

    Parameters
    ----------
    theta, y : ndarray
        Current estimate and unprojected update direction, same shape.
    theta_max : float
        Radius of the admissible ball (units of ``theta``).
    eps : float
        Projection tolerance ε > 0: the operator acts in the shell between ``θ_max/√(1+ε)``
        and ``θ_max``.

    Returns
    -------
    ndarray
        ``Proj(θ, y)``.
    """
    out = y.copy()
    proj_into(theta, out, theta_max, eps, np.empty_like(theta))
    return out


@jit
def proj_scalar(theta, y, centre, half_width, eps):
    """Projection of a scalar update onto the interval ``centre ± half_width``."""
    d = theta - centre
    scale = eps * half_width * half_width
    f = ((eps + 1.0) * d * d - half_width * half_width) / scale
    if f > 0.0 and d * y > 0.0:
        return y * (1.0 - f)
    return y


@jit
def proj_interval(theta, y, lower, upper, eps):
    """Projection of a scalar update onto the interval ``[lower, upper]``."""
    return proj_scalar(theta, y, 0.5 * (upper + lower), 0.5 * (upper - lower), eps)


@jit
def proj_channels(theta, y, lower, upper, eps):
    """Element-wise interval projection: channel ``i`` is kept in ``[lower[i], upper[i]]``.

    Parameters
    ----------
    theta, y, lower, upper : ndarray
        Estimates, update directions and interval bounds, one entry per channel.
    eps : float
        Projection tolerance ε > 0.

    Returns
    -------
    ndarray
        The projected update, per channel.
    """
    out = np.empty_like(y)
    for i in range(y.shape[0]):
        out[i] = proj_interval(theta[i], y[i], lower[i], upper[i], eps)
    return out
