"""The units of the 6-DOF vectors, per element, as the blocks declare them (FMI unit names).

One place for the per-axis unit tuples: position/attitude, velocity, acceleration, generalised
force, inertia and linear damping of ``[surge, sway, heave, roll, pitch, yaw]``.
"""

from __future__ import annotations

POSE = ("m", "m", "m", "rad", "rad", "rad")
"""``η = [x, y, z, φ, θ, ψ]``: NED position and zyx Euler angles."""
RATE = ("m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")
"""``ν = [u, v, w, p, q, r]`` (body axes), and ``η̇``."""
FORCE = ("N", "N", "N", "N.m", "N.m", "N.m")
"""``τ = [X, Y, Z, K, M, N]``: forces and moments (body axes)."""
ACCELERATION = ("m/s2", "m/s2", "m/s2", "rad/s2", "rad/s2", "rad/s2")
"""``ν̇`` (body axes)."""
INERTIA = ("kg", "kg", "kg", "kg.m2", "kg.m2", "kg.m2")
"""Diagonal of an inertia matrix: masses and moments of inertia."""
DAMPING = ("N.s/m", "N.s/m", "N.s/m", "N.m.s", "N.m.s", "N.m.s")
"""Diagonal of a linear damping matrix: force per velocity, moment per angular rate."""
