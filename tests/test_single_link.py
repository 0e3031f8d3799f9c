"""Single-link plant against an independent scipy solution of the same ODE."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from l1fmu import components
from l1fmu.components.single_link import SingleLinkPlant
from l1fmu.errors import ParameterError

A_M = np.array([[0.0, 1.0], [-1.0, -1.4]])
B = np.array([0.0, 1.0])


def _theta(t):
    return np.array([math.sin(0.5 * math.pi * t) + math.cos(math.pi * t),
                     -1.0 + 0.1 * math.sin(3.0 * math.pi * t)])


def _sigma(t, phi):
    return math.cos(phi) + 2.0 * math.sin(math.pi * t) + math.cos(1.4 * math.pi * t)


def _reference(t0, x0, times, omega, u, tau_d):
    def f(t, x):
        return A_M @ x + B * (omega * u + tau_d + _theta(t) @ x + _sigma(t, x[0]))

    sol = solve_ivp(f, (t0, times[-1]), x0, method="DOP853", t_eval=times, rtol=1e-10, atol=1e-12)
    assert sol.success
    return sol.y.T


def _simulate(plant, t0, h, n, u=0.0, tau_d=0.0):
    plant.v("tau")[0] = u
    plant.v("tau_d")[0] = tau_d
    plant.enter_initialization(t0)
    plant.exit_initialization()
    rows = [plant.values.copy()]
    for k in range(n):
        plant.step(t0 + k * h, h)
        rows.append(plant.values.copy())
    return np.array(rows)


def _column(plant, name):
    return plant._layout.slices[name]


@pytest.mark.parametrize("t0, omega, u, tau_d", [(0.0, 1.5, 0.0, 0.0), (1.3, 2.0, 0.4, -0.3)])
def test_matches_independent_solve_ivp(t0, omega, u, tau_d):
    plant = SingleLinkPlant(omega=omega, phi0=0.5, phi_dot0=-0.2, rk4_step=1e-3)
    h, n = 0.01, 500
    rows = _simulate(plant, t0, h, n, u, tau_d)
    times = t0 + h * np.arange(n + 1)
    expected = _reference(t0, [0.5, -0.2], times, omega, u, tau_d)
    x = np.column_stack([rows[:, _column(plant, "eta")], rows[:, _column(plant, "nu")]])
    assert np.max(np.abs(x - expected)) < 1e-6
    np.testing.assert_allclose(rows[:, _column(plant, "theta_true")],
                               [_theta(t) for t in times], atol=1e-12)
    np.testing.assert_allclose(rows[:, _column(plant, "sigma_true")][:, 0],
                               [_sigma(t, phi) for t, phi in zip(times, x[:, 0])], atol=1e-12)


def test_constant_mode_is_time_invariant():
    params = dict(uncertainty="constant", theta_const=[0.3, -0.5], sigma_const=0.7,
                  phi0=0.2, phi_dot0=0.1)
    early = _simulate(SingleLinkPlant(**params), 0.0, 0.01, 300, u=0.2)
    late = _simulate(SingleLinkPlant(**params), 7.3, 0.01, 300, u=0.2)
    np.testing.assert_allclose(early, late, rtol=0.0, atol=1e-12)
    plant = SingleLinkPlant(**params)
    np.testing.assert_array_equal(early[:, _column(plant, "theta_true")],
                                  np.tile([0.3, -0.5], (301, 1)))
    np.testing.assert_array_equal(early[:, _column(plant, "sigma_true")], 0.7)


def test_outputs_at_t0_equal_the_initial_conditions():
    plant = SingleLinkPlant(phi0=0.4, phi_dot0=-1.1)
    plant.initialize(0.7)
    assert plant.v("eta")[0] == 0.4
    assert plant.v("nu")[0] == -1.1
    np.testing.assert_allclose(plant.v("theta_true"), _theta(0.7), atol=1e-15)
    assert plant.v("sigma_true")[0] == pytest.approx(_sigma(0.7, 0.4), abs=1e-15)


def test_misspelled_or_invalid_parameters_raise():
    with pytest.raises(ParameterError, match="omega"):
        SingleLinkPlant(omgea=1.5)
    with pytest.raises(ParameterError, match="time_varying"):
        SingleLinkPlant(uncertainty="constnat")


def test_registered_and_snapshot_restores_exactly():
    plant = components.create("single_link", phi0=0.3)
    assert isinstance(plant, SingleLinkPlant)
    plant.initialize(0.0)
    plant.step(0.0, 0.05)
    snapshot = plant.get_state()
    plant.step(0.05, 0.05)
    after = plant.values.copy()
    plant.set_state(snapshot)
    plant.step(0.05, 0.05)
    np.testing.assert_array_equal(plant.values, after)
