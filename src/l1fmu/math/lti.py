"""Linear time-invariant systems: the L1 (peak-to-peak) norm of a stable system and the L1
adaptive controller's design condition on it (docs/paper-notes.md), for the controllers'
``check_parameters`` and their tests."""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg


def l1_norm(a, b, c, d=None, points=200, decades=40.0):
    """L1 (peak-to-peak) norm ``max_i Σ_j ∫₀^∞ |g_ij(t)| dt (+ |d_ij|)`` of a stable system.

    The impulse response ``C e^{At} B`` is propagated exactly (matrix exponential steps) on a
    piecewise-uniform grid: on each segment the step is ``1/(points · max|λ|)`` over the modes
    still alive there (a mode counts as dead once ``e^{Re λ t} < e^{-decades}``), up to the time
    the slowest mode is dead; ``|g|`` is integrated by the trapezoidal rule. The relative error
    is about ``points⁻²`` per zero crossing of ``g`` plus ``e^{-decades}`` of truncated tail.

    Parameters
    ----------
    a, b, c : array_like
        State-space matrices (n×n, n×m, p×n); ``a`` must be Hurwitz.
    d : array_like, optional
        Feedthrough (p×m).
    points : int
        Grid points per time constant ``1/|λ|`` of the fastest live mode.
    decades : float
        Horizon as ``e``-foldings of the slowest mode.

    Returns
    -------
    float
    """
    a, b, c = (np.atleast_2d(np.asarray(v, dtype=float)) for v in (a, b, c))
    lam = np.linalg.eigvals(a)
    if np.any(lam.real >= 0.0):
        raise ValueError(f"l1_norm needs a Hurwitz matrix, eigenvalues {lam}")
    dead = decades / -lam.real
    bounds = np.unique(np.concatenate(([0.0], dead)))
    state = b.copy()
    prev = c @ state
    total = np.zeros((c.shape[0], b.shape[1]))
    for t0, t1 in zip(bounds[:-1], bounds[1:]):
        alive = dead >= t1 - 1e-12 * t1
        rate = np.max(np.abs(lam[alive]))
        steps = max(1, int(math.ceil((t1 - t0) * points * rate)))
        dt = (t1 - t0) / steps
        block = min(steps, 256)
        powers = np.empty((block,) + a.shape)       # Φ¹ … Φ^block, Φ = e^{A dt}
        powers[0] = scipy.linalg.expm(a * dt)
        for i in range(1, block):
            powers[i] = powers[i - 1] @ powers[0]
        done = 0
        while done < steps:
            count = min(block, steps - done)
            states = powers[:count] @ state             # x at the next `count` grid points
            vals = np.abs(c @ states)                   # |g| there, shape (count, p, m)
            total += dt * (0.5 * np.abs(prev) + vals[:-1].sum(axis=0) + 0.5 * vals[-1])
            prev, state = vals[-1], states[-1]
            done += count
    if d is not None:
        total += np.abs(np.atleast_2d(np.asarray(d, dtype=float)))
    return float(np.max(total.sum(axis=1)))


def l1_norm_condition(a_m, b, k, omega=1.0, lipschitz=1.0, points=200):
    """The L1 design condition ``‖H(s)(I − C(s))‖_L1 · L`` (must be < 1), docs/paper-notes.md.

    ``H(s) = (sI − A_m)⁻¹B`` and ``C(s) = diag(ω_i k_i / (s + ω_i k_i))`` (the filter that
    ``D(s) = 1/s`` gives). The L1 norm is computed by ``l1_norm`` on the realisation
    ``[[A_m, −B], [0, −Ω]], [[B], [Ω]], [I, 0]`` with ``Ω = diag(ω k)``.

    Parameters
    ----------
    a_m : array_like, shape (N, N)
        Hurwitz design matrix.
    b : array_like, shape (N, m) or (N,)
    k : float or array_like, shape (m,)
        Filter gains of ``D(s) = 1/s`` (1/s per unit of ω).
    omega : float or array_like, shape (m,)
        Input gain at which to evaluate (the worst case is usually the lower bound ω_l).
    lipschitz : float
        ``L`` with ``‖θᵀφ(x)‖∞ ≤ L ‖x‖∞`` over the projection set.

    Returns
    -------
    float
    """
    a_m = np.atleast_2d(np.asarray(a_m, dtype=float))
    b = np.asarray(b, dtype=float)
    b = b.reshape(-1, 1) if b.ndim == 1 else b
    n_x, m = b.shape
    w = np.broadcast_to(np.asarray(omega, dtype=float) * np.asarray(k, dtype=float), (m,))
    a = np.block([[a_m, -b], [np.zeros((m, n_x)), -np.diag(w)]])
    bb = np.vstack([b, np.diag(w)])
    cc = np.hstack([np.eye(n_x), np.zeros((n_x, m))])
    return l1_norm(a, bb, cc, points=points) * float(lipschitz)
