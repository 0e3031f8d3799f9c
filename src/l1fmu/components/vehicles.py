"""The ROV parameter sets as data, and the nominal model a controller derives from them.

The physical data of each set (sources in ``l1fmu.components.rov`` and docs/paper-notes.md) is
plain numpy, so that the controllers can derive their nominal model from it without importing
the plant's kernels.

The nominal-model rule (docs/paper-notes.md, "Nominal models by name")::

    M_nom = diag(M_RB) + 0.7 diag(M_A),    D_nom = 0.7 D_L

``M_RB`` about the body origin (its diagonal: m, m, m and the inertias ``I_o``), ``M_A`` the
added mass, ``D_L`` the linear damping; off-diagonal terms (``m S(r_g)``, coupled added mass)
and the quadratic damping are left to the adaptation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..math.gnc import Smtrx

ADDED_MASS_FRACTION = 0.7
"""Share of the added mass in the nominal inertia (control-spec 3: added mass is the least
well known part of M)."""
DAMPING_FRACTION = 0.7
"""Share of the linear damping in the nominal damping."""

GRAVITY = 9.81
"""Acceleration of gravity (m/s^2)."""

PARAMETER_SETS = ("minerva", "minerva_405", "rexrov", "bluerov2_heavy")

_REXROV_ADDED_MASS_FLU = np.array([
    [779.79, -6.8773, -103.32, 8.5426, -165.54, -7.8033],
    [-6.8773, 1222.0, 51.29, 409.44, -5.8488, 62.726],
    [-103.32, 51.29, 3659.9, 6.1112, -386.42, 10.774],
    [8.5426, 409.44, 6.1112, 534.9, -10.027, 21.019],
    [-165.54, -5.8488, -386.42, -10.027, 842.69, -1.1162],
    [-7.8033, 62.726, 10.775, 21.019, -1.1162, 224.32],
])


@dataclass(frozen=True)
class RovModel:
    """Nominal physical data of one parameter set (before uncertainty scaling).

    Attributes
    ----------
    name : str
    m : float
        Mass (kg).
    inertia : ndarray, shape (3, 3)
        Rigid-body inertia about the body origin ``I_o`` (kg m^2).
    M_A : ndarray, shape (6, 6)
        Added mass, symmetric (kg, kg m, kg m^2).
    D_L, D_q : ndarray, shape (6,)
        Diagonal linear (N s/m, N m s) and quadratic (N s^2/m^2, N m s^2) damping.
    r_g, r_b : ndarray, shape (3,)
        Centres of gravity and buoyancy in body axes (m).
    """

    name: str
    m: float
    inertia: np.ndarray
    M_A: np.ndarray
    D_L: np.ndarray
    D_q: np.ndarray
    r_g: np.ndarray
    r_b: np.ndarray

    @property
    def W(self) -> float:
        """Weight ``m g`` (N)."""
        return self.m * GRAVITY

    @property
    def M_RB(self) -> np.ndarray:
        """Rigid-body inertia about the body origin, ``[[m I, -m S(r_g)], [m S(r_g), I_o]]``."""
        S = Smtrx(self.r_g)
        return np.block([[self.m * np.eye(3), -self.m * S], [self.m * S, self.inertia]])

    @property
    def M(self) -> np.ndarray:
        """Total inertia ``M_RB + M_A``, shape (6, 6)."""
        return self.M_RB + self.M_A


def vehicle(parameter_set: str) -> RovModel:
    """Nominal data of a parameter set (one of ``PARAMETER_SETS``)."""
    if parameter_set in ("minerva", "minerva_405"):
        return RovModel(
            parameter_set, 460.0 if parameter_set == "minerva" else 405.0,
            np.diag([105.26, 104.02, 50.31]), np.diag([293.0, 302.0, 326.0, 52.0, 52.0, 57.0]),
            np.array([29.0, 41.0, 254.0, 34.0, 59.0, 45.0]),
            np.array([292.0, 584.0, 635.0, 84.0, 148.0, 100.0]),
            np.array([0.0, 0.0, 0.15]), np.array([0.0, 0.0, -0.12]))
    if parameter_set == "rexrov":
        T = np.diag([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])
        M_A = T @ (0.5 * (_REXROV_ADDED_MASS_FLU + _REXROV_ADDED_MASS_FLU.T)) @ T
        return RovModel(
            parameter_set, 1862.87, np.diag([525.39, 794.20, 691.23]), M_A,
            np.array([74.82, 69.48, 728.4, 268.8, 309.77, 105.0]),
            np.array([748.22, 992.53, 1821.01, 672.0, 774.44, 523.27]),
            np.zeros(3), np.array([0.0, 0.0, -0.3]))
    if parameter_set == "bluerov2_heavy":
        return RovModel(
            parameter_set, 13.5, np.diag([0.26, 0.23, 0.37]),
            np.diag([6.36, 7.12, 18.68, 0.189, 0.135, 0.222]),
            np.array([13.7, 0.0, 33.0, 0.0, 0.8, 0.0]),
            np.array([141.0, 217.0, 190.0, 1.19, 0.47, 1.5]),
            np.zeros(3), np.array([0.0, 0.0, -0.01]))
    raise KeyError(f"unknown ROV parameter set '{parameter_set}' "
                   f"(known: {', '.join(PARAMETER_SETS)})")


def nominal_model(parameter_set: str) -> tuple[np.ndarray, np.ndarray]:
    """The nominal model of a parameter set by the documented rule (module docstring).

    Returns
    -------
    M_nom : ndarray, shape (6,)
        ``diag(M_RB) + 0.7 diag(M_A)`` (kg ×3, kg m^2 ×3).
    D_nom : ndarray, shape (6,)
        ``0.7 D_L`` (N s/m ×3, N m s ×3).

    Raises
    ------
    KeyError
        For an unknown parameter set.
    """
    model = vehicle(parameter_set)
    return (np.diag(model.M_RB) + ADDED_MASS_FRACTION * np.diag(model.M_A),
            DAMPING_FRACTION * model.D_L)
