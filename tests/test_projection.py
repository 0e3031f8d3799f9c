"""The Pomet-Praly projection: identity inside the inner set, the inequality the Lyapunov
arguments use, and invariance of the bound set under integration."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from l1fmu.math.projection import proj, proj_channels, proj_scalar

EPS = 0.1
finite = st.floats(-1e3, 1e3, allow_nan=False)


def vectors(n: int):
    return st.lists(finite, min_size=n, max_size=n).map(np.array)


def _scaled(v: np.ndarray, radius: float) -> np.ndarray:
    """``v`` moved to norm ``radius`` (any direction for a zero vector)."""
    norm = np.linalg.norm(v)
    return np.full_like(v, radius / np.sqrt(len(v))) if norm == 0 else v * (radius / norm)


@settings(max_examples=300, deadline=None)
@given(vectors(3), vectors(3), st.floats(0.0, 0.999), st.floats(0.1, 50.0))
def test_identity_inside_the_inner_set(direction, y, fraction, theta_max):
    # strictly inside: on the inner boundary itself f(θ) = 0 holds only up to rounding
    theta = _scaled(direction, fraction * theta_max / np.sqrt(1 + EPS))
    assert np.array_equal(proj(theta, y, theta_max, EPS), y)


def test_identity_inside_and_on_the_inner_boundary_for_200_seeds():
    """The property of ``test_identity_inside_the_inner_set`` under 200 different seeds (it was
    flaky when it compared exactly on the boundary): strictly inside, exactly the identity; on
    the inner boundary, the identity up to round-off (f(θ) = 0 holds only to about 1e-15)."""
    for seed in range(200):
        rng = np.random.default_rng(seed)
        theta_max = rng.uniform(0.1, 50.0)
        inner = theta_max / np.sqrt(1 + EPS)
        for _ in range(20):
            y = rng.uniform(-1e3, 1e3, size=3)
            inside = _scaled(rng.normal(size=3), rng.uniform(0.0, 0.999) * inner)
            assert np.array_equal(proj(inside, y, theta_max, EPS), y), seed
            boundary = _scaled(rng.normal(size=3), inner)
            assert np.allclose(proj(boundary, y, theta_max, EPS), y, rtol=1e-12,
                               atol=1e-12 * np.abs(y).max()), seed


@settings(max_examples=500, deadline=None)
@given(vectors(4), vectors(4), vectors(4), st.floats(0.0, 1.0), st.floats(0.0, 1.0),
       st.floats(0.1, 50.0))
def test_the_projection_never_helps_the_parameter_error_grow(d_hat, d_star, y, r_hat, r_star,
                                                             theta_max):
    theta_hat = _scaled(d_hat, r_hat * theta_max)                  # anywhere in the ball
    theta_star = _scaled(d_star, r_star * theta_max / np.sqrt(1 + EPS))   # inside the inner set
    lhs = (theta_hat - theta_star) @ (proj(theta_hat, y, theta_max, EPS) - y)
    assert lhs <= 1e-9 * (1 + np.abs(y).sum() * theta_max)


@settings(max_examples=300, deadline=None)
@given(finite, finite, st.floats(-5, 5), st.floats(0.1, 10.0), finite)
def test_the_interval_version_has_the_same_property(theta, star, centre, half, y):
    theta = centre + np.clip(theta / 1e3, -1, 1) * half
    star = centre + np.clip(star / 1e3, -1, 1) * half / np.sqrt(1 + EPS)
    lhs = (theta - star) * (proj_scalar(theta, y, centre, half, EPS) - y)
    assert lhs <= 1e-9 * (1 + abs(y) * half)
    channels = proj_channels(np.array([theta]), np.array([y]), np.array([centre - half]),
                             np.array([centre + half]), EPS)
    # proj_channels takes the bounds, so centre and half-width are recomputed: round-off only
    assert np.isclose(channels[0], proj_scalar(theta, y, centre, half, EPS), rtol=1e-12,
                      atol=1e-12 * abs(y))


def _rk4(f, x, dt):
    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_the_ball_is_invariant_under_an_outward_push():
    """Continuous-time invariance, integrated with steps much shorter than the time to cross
    the projection shell (Γ|y|·dt ≈ 1 % of its width: explicit steps that jump across the thin
    shell can leave the ball, which is why the controllers also clip after each step)."""
    rng = np.random.default_rng(3)
    theta_max, gamma, dt = 2.0, 5.0, 1e-3
    for _ in range(5):
        push = rng.normal(size=3)
        theta = _scaled(rng.normal(size=3), 0.5)
        peak = 0.0
        for _ in range(3000):
            theta = _rk4(lambda th: gamma * proj(th, push, theta_max, EPS), theta, dt)
            peak = max(peak, np.linalg.norm(theta))
        assert peak <= theta_max * (1 + 1e-6)
        assert peak > theta_max / np.sqrt(1 + EPS), "the push reached the projection shell"


def test_the_interval_is_invariant_under_a_push_either_way():
    lower, upper, dt = np.array([0.5, -3.0]), np.array([2.0, 1.0]), 1e-3
    for sign in (1.0, -1.0):
        x = np.array([1.0, 0.0])
        for _ in range(3000):
            x = _rk4(lambda v: 2.0 * proj_channels(v, sign * np.array([0.5, 0.7]), lower, upper,
                                                   EPS), x, dt)
            assert np.all(x >= lower - 1e-9) and np.all(x <= upper + 1e-9)
        assert np.allclose(x, upper if sign > 0 else lower, atol=0.05 * (upper - lower))
