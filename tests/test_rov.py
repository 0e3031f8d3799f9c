"""Physics checks of the 6-DOF ROV plant and of the GNC helpers it is built from."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from l1fmu.components import create
from l1fmu.components.rov import PARAMETER_SETS, RovPlant, pack_parameters, rhs, vehicle
from l1fmu.errors import ParameterError
from l1fmu.math.gnc import Jzyx, Rquat, Rzyx, Tquat, Tzyx, euler2q, gvect, m2c, q2euler

RNG = np.random.default_rng(20240611)
NU0 = np.array([0.4, -0.3, 0.2, 0.3, -0.25, 0.35])


def run(plant: RovPlant, seconds: float, h: float = 1e-3, record=None) -> list:
    """Initialise and step ``plant``; returns ``record(plant)`` after every step."""
    plant.enter_initialization(0.0)
    plant.exit_initialization()
    out = []
    for k in range(int(round(seconds / h))):
        plant.step(k * h, h)
        if record is not None:
            out.append(record(plant))
    return out


def kinetic_energy(plant: RovPlant) -> float:
    nu = plant.v("nu")
    return 0.5 * nu @ plant.model.M @ nu


@pytest.mark.parametrize("name", PARAMETER_SETS)
def test_inertia_is_symmetric_positive_definite(name):
    M = vehicle(name).M
    np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-12 * np.abs(M).max())
    assert np.linalg.eigvalsh(M).min() > 0.0


@pytest.mark.parametrize("name", PARAMETER_SETS)
def test_coriolis_does_no_work(name):
    M = vehicle(name).M
    for _ in range(20):
        nu = RNG.normal(size=6)
        C = m2c(M, nu)
        assert abs(nu @ C @ nu) <= 1e-12 * (nu @ M @ nu)
        np.testing.assert_allclose(C, -C.T, atol=1e-12 * np.abs(C).max())


def test_minerva_sets_differ_only_in_mass():
    a, b = vehicle("minerva"), vehicle("minerva_405")
    assert (a.M_RB[0, 0], b.M_RB[0, 0]) == (460.0, 405.0)
    np.testing.assert_array_equal(a.M_RB[3:, 3:], b.M_RB[3:, 3:])
    np.testing.assert_array_equal(a.M_A, b.M_A)


@pytest.mark.parametrize("name", PARAMETER_SETS)
def test_compiled_rhs_matches_textbook_equations(name):
    model = vehicle(name)
    scales = dict(added_mass_scale=0.8, linear_damping_scale=1.3, quadratic_damping_scale=0.7,
                  net_buoyancy_scale=1.5, buoyancy_offset=0.02 * model.W, restoring_scale=1.0,
                  input_gain=0.6)
    p = pack_parameters(model, **scales)
    M = model.M_RB + 0.8 * model.M_A
    W, B = model.W, model.W + 1.5 * 0.02 * model.W
    for _ in range(5):
        eta = np.concatenate([RNG.normal(size=3), RNG.uniform(-1.2, 1.2, size=3)])
        nu, tau, tau_d = RNG.normal(size=6), RNG.normal(size=6), RNG.normal(size=6)
        x = np.concatenate([eta[:3], euler2q(*eta[3:]), nu])
        dx = rhs(0.0, x, np.concatenate([tau, tau_d]), p)
        D = np.diag(1.3 * model.D_L + 0.7 * model.D_q * np.abs(nu))
        g = gvect(W, B, eta[4], eta[3], model.r_g, model.r_b)
        nu_dot = np.linalg.solve(M, 0.6 * tau + tau_d - m2c(M, nu) @ nu - D @ nu - g)
        np.testing.assert_allclose(dx[7:], nu_dot, rtol=1e-9, atol=1e-9 * np.abs(nu_dot).max())
        np.testing.assert_allclose(dx[:3], Rzyx(*eta[3:]) @ nu[:3], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(dx[3:7], Tquat(x[3:7]) @ nu[3:], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(rhs.py_func(0.0, x, np.concatenate([tau, tau_d]), p), dx,
                                   rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", PARAMETER_SETS)
def test_energy_is_conserved_without_damping_and_restoring(name):
    plant = RovPlant(parameter_set=name, nu0=NU0, eta0=[1, 2, 3, 0.2, -0.3, 0.5],
                     linear_damping_scale=0, quadratic_damping_scale=0, restoring_scale=0)
    plant.initialize(0.0)
    e0 = kinetic_energy(plant)
    energies = np.array(run(plant, 10.0, record=kinetic_energy))
    assert np.abs(energies / e0 - 1.0).max() < 1e-7
    assert np.abs(plant.v("nu") - NU0).max() > 1e-2  # the motion is not trivial


@pytest.mark.parametrize("name", PARAMETER_SETS)
def test_energy_never_increases_with_damping(name):
    plant = RovPlant(parameter_set=name, nu0=NU0, restoring_scale=0)
    plant.initialize(0.0)
    e0 = kinetic_energy(plant)
    energies = np.array([e0] + run(plant, 5.0, record=kinetic_energy))
    assert np.diff(energies).max() <= 1e-12 * e0
    assert energies[-1] < 0.5 * e0


def test_neutral_vehicle_at_rest_stays_at_rest():
    plant = RovPlant()
    run(plant, 5.0)
    assert np.abs(plant.v("eta")).max() == 0.0
    assert np.abs(plant.v("nu")).max() == 0.0


def test_roll_perturbation_is_restored():
    plant = RovPlant(eta0=[0, 0, 0, 0.1, 0, 0])
    roll = np.array(run(plant, 20.0, record=lambda c: c.v("eta")[3]))
    assert np.abs(roll).max() <= 0.1 + 1e-12
    assert roll.min() < 0.05  # it swings back under the metacentric moment
    assert abs(roll[-1]) < 0.02


def test_net_buoyancy_lifts_the_vehicle():
    plant = RovPlant(buoyancy_offset=50.0, net_buoyancy_scale=2.0, rk4_step=2e-3)
    run(plant, 2.0, h=2e-3)
    assert plant.v("nu")[2] < 0.0 and plant.v("eta")[2] < 0.0  # z points down


def test_input_gain_scales_tau():
    # diagonal M, linear damping only: surge is a linear system, so nu scales with omega
    plants = [RovPlant(parameter_set="bluerov2_heavy", input_gain=w, quadratic_damping_scale=0)
              for w in (1.0, 0.5)]
    for plant in plants:
        plant.initialize(0.0)
        plant.v("tau")[:] = [10.0, 0, 0, 0, 0, 0]
        for k in range(100):
            plant.step(k * 1e-3, 1e-3)
    u1, u2 = plants[0].v("nu")[0], plants[1].v("nu")[0]
    assert u1 > 0 and u2 == pytest.approx(0.5 * u1, rel=1e-12)


def test_surge_decay_matches_analytic_solution():
    model = vehicle("bluerov2_heavy")  # r_g = 0, so M is diagonal and surge decouples
    m, d, u0 = model.M_RB[0, 0] + model.M_A[0, 0], model.D_L[0], 0.5
    plant = RovPlant(parameter_set="bluerov2_heavy", nu0=[u0, 0, 0, 0, 0, 0],
                     quadratic_damping_scale=0)
    t = np.arange(1, 3001) * 1e-3
    samples = np.array(run(plant, 3.0, record=lambda c: np.concatenate([c.v("eta"), c.v("nu")])))
    np.testing.assert_allclose(samples[:, 6], u0 * np.exp(-d * t / m), rtol=1e-10)
    np.testing.assert_allclose(samples[:, 0], u0 * m / d * (1 - np.exp(-d * t / m)), rtol=1e-10)
    assert np.abs(samples[:, [1, 2, 3, 4, 5, 7, 8, 9, 10, 11]]).max() == 0.0


def test_minerva_small_surge_decay_matches_coupled_linear_solution():
    model = vehicle("minerva")  # M_RB couples surge and pitch through m z_g
    nu0 = np.array([1e-4, 0, 0, 0, 0, 0])  # small enough for C(nu) nu = O(nu^2) to vanish
    plant = RovPlant(nu0=nu0, quadratic_damping_scale=0, restoring_scale=0)
    run(plant, 2.0)
    expected = expm(-np.linalg.solve(model.M, np.diag(model.D_L)) * 2.0) @ nu0
    assert abs(expected[4]) > 1e-6  # the coupling is visible
    np.testing.assert_allclose(plant.v("nu"), expected, atol=1e-9)


def test_kinematics_identity_and_orthonormality():
    np.testing.assert_array_equal(Jzyx(np.zeros(6)), np.eye(6))
    for _ in range(20):
        phi, psi = RNG.uniform(-np.pi, np.pi, size=2)
        theta = RNG.uniform(-1.5, 1.5)
        R = Rzyx(phi, theta, psi)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(Rquat(euler2q(phi, theta, psi)), R, atol=1e-14)
        T = Tzyx(phi, theta)
        w = RNG.normal(size=3)
        eps = 1e-7
        a = np.array([phi, theta, psi])
        b = q2euler(euler2q(*a) + eps * Tquat(euler2q(*a)) @ w)
        np.testing.assert_allclose((b - a) / eps, T @ w, rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError):
        Tzyx(0.0, np.pi / 2)


def test_euler_quaternion_round_trip():
    for _ in range(50):
        a = np.array([RNG.uniform(-np.pi, np.pi), RNG.uniform(-1.55, 1.55),
                      RNG.uniform(-np.pi, np.pi)])
        q = euler2q(*a)
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(q2euler(q), a, atol=1e-12)
        plant = RovPlant(eta0=np.concatenate([[0, 0, 0], a]))
        plant.initialize(0.0)
        np.testing.assert_allclose(plant.v("eta")[3:], a, atol=1e-12)


def test_pitch_through_ninety_degrees():
    plant = RovPlant(parameter_set="minerva", eta0=[0, 0, 0, 0, np.radians(89.9), 0],
                     nu0=[0, 0, 0, 0, 3.0, 0])
    run(plant, 2.0)
    assert np.all(np.isfinite(plant.v("eta"))) and np.all(np.isfinite(plant.v("eta_dot")))
    # diagonal M (r_g = 0) and no damping or restoring: a pure pitch rotation at 2 rad/s
    plant = RovPlant(parameter_set="bluerov2_heavy", eta0=[0, 0, 0, 0, np.radians(89.9), 0],
                     nu0=[0, 0, 0, 0, 2.0, 0], linear_damping_scale=0, quadratic_damping_scale=0,
                     restoring_scale=0)
    pitch = np.array(run(plant, 3.0, record=lambda c: c.v("eta")[4]))
    assert np.all(np.isfinite(pitch)) and np.all(np.isfinite(plant.v("eta_dot")))
    assert np.linalg.norm(plant.x[3:7]) == pytest.approx(1.0, abs=1e-15)
    # sin(theta) follows sin(theta0 + 2 t) through +-90 deg
    t = np.arange(1, 3001) * 1e-3
    np.testing.assert_allclose(np.sin(pitch), np.sin(np.radians(89.9) + 2.0 * t), atol=1e-9)


def test_ports_and_units():
    names = {v.name: v for v in RovPlant.variables()}
    for name in ("tau", "tau_d"):
        assert names[name].causality == "input" and names[name].shape == (6,)
        assert names[name].unit == ("N", "N", "N", "N.m", "N.m", "N.m")
    assert names["eta"].unit == ("m", "m", "m", "rad", "rad", "rad")
    assert names["nu"].unit == names["eta_dot"].unit == ("m/s",) * 3 + ("rad/s",) * 3
    assert all(v.description for v in RovPlant.variables())
    assert isinstance(create("rov"), RovPlant)


def test_misspelled_parameter_raises():
    with pytest.raises(ParameterError, match="added_mass_scale"):
        RovPlant(added_mas_scale=1.2)
    with pytest.raises(ParameterError):
        RovPlant(parameter_set="minerva405")
