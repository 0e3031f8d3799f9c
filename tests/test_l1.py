"""Standard L1 adaptive controller (components/l1.py): closed-loop behaviour and design checks.

Every closed-loop test runs a scenario of ``scenarios/`` (or a dict variant of one) in-process.
"""

import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from l1fmu.metrics.measures import iae, overshoot_percent, settling_time
from l1fmu.components.l1 import L1Controller1, L1Controller6
from l1fmu.math.lti import l1_norm, l1_norm_condition
from l1fmu.cosim.scenario import load_scenario, parse_scenario
from l1fmu.runner import simulate

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
A_M = np.array([[0.0, 1.0], [-1.0, -1.4]])
B = np.array([0.0, 1.0])


def _case1(ctrl=None, plant=None, stop=30.0, step=1e-3, kind="gauss-seidel"):
    data = {
        "experiment": {"start": 0.0, "stop": stop, "step": step},
        "algorithm": {"kind": kind},
        "components": {
            "ref": {"type": "reference_1", "parameters": {"offset": [1.0]}},
            "plant": {"type": "single_link", "parameters": plant or {}},
            "ctrl": {"type": "l1_1dof", "parameters": ctrl or {}},
        },
        "connections": ["ref.r -> ctrl.r", "plant.eta -> ctrl.eta", "plant.nu -> ctrl.nu",
                        "ctrl.tau -> plant.tau"],
    }
    if kind == "gauss-seidel":
        data["algorithm"]["order"] = ["ref", "plant", "ctrl"]
    return simulate(parse_scenario(data))


def _stack(res, name, n):
    return np.column_stack([res[f"{name}[{i}]"] for i in range(1, n + 1)])


@pytest.fixture(scope="module")
def case1():
    return simulate(load_scenario(SCENARIOS / "single_link_l1.toml"))


def test_case1_prediction_error_within_the_l1_bound(case1):
    """‖x̃‖ stays below the a-priori bound of Hovakimyan & Cao (2010, sect. 2.2, time-varying θ,
    σ and unknown ω): ‖x̃‖∞ ≤ sqrt(θ_m / (λ_min(P) Γ)) with
    θ_m = 4 max‖θ‖² + 4 σ_b² + (ω_u − ω_l)² + 4 λ_max(P)/λ_min(Q) (max‖θ‖ d_θ + σ_b d_σ),
    max‖θ‖ = 5, σ_b = 10 (the projection sets), d_θ = sup‖θ̇‖ = π√1.25 + 0.3π (eq. 55),
    d_σ = sup|σ̇| ≤ sup|φ̇| + 2π + 1.4π with sup|φ̇| ≤ 1 (checked in the same run). That gives
    about 0.56. The bound is loose; the measured peak is 0.023 (at the start, before the
    estimates have caught up), so the test also holds it to 0.05 and, after 1 s, to 0.015."""
    t = case1.time
    xt = np.linalg.norm(_stack(case1, "ctrl.x_tilde", 2), axis=1)
    assert np.max(np.abs(case1["plant.nu[1]"])) <= 1.0
    P = scipy.linalg.solve_continuous_lyapunov(A_M.T, -np.eye(2))
    lam = np.linalg.eigvalsh(P)
    d_theta = math.pi * math.sqrt(1.25) + 0.3 * math.pi
    d_sigma = 1.0 + 3.4 * math.pi
    theta_m = 4 * 25 + 4 * 100 + 1.5 ** 2 + 4 * lam[-1] * (5 * d_theta + 10 * d_sigma)
    bound = math.sqrt(theta_m / (lam[0] * 1e4))
    assert 0.5 < bound < 0.6
    assert xt.max() < bound
    assert xt.max() < 0.05
    assert xt[t > 1.0].max() < 0.015


def test_case1_tracking_error_small_and_metrics(case1):
    """φ tracks the ideal design response y_id = c(sI − A_m)⁻¹b K_g r (ζ = 0.7, ω_n = 1) to within
    0.03 at all times: the uncertainty enters through (1 − C(s)), about |s/(s + 90)| ≈ 0.035 at
    the π rad/s of σ(t), so its residual is a ripple of ~0.017 rad. Step metrics (30 s,
    1 ms): overshoot 5.9 %, 2 % settling 6.2 s, IAE 1.76 (docs/paper-notes.md prototype: 5.85 %,
    6.19 s, 1.75)."""
    t, y = case1.time, case1["plant.eta[1]"]
    system = scipy.signal.StateSpace(A_M, B.reshape(2, 1), [[1.0, 0.0]], [[0.0]])
    _, y_ideal = scipy.signal.step(system, T=t)
    assert np.max(np.abs(y - y_ideal)) < 0.03
    assert np.max(np.abs(y[t >= 10.0] - 1.0)) < 0.02
    assert overshoot_percent(t, y, 0.0, 1.0) == pytest.approx(5.9, abs=0.5)
    assert settling_time(t, y, 1.0) == pytest.approx(6.2, abs=0.5)
    assert iae(t, y - 1.0) == pytest.approx(1.76, abs=0.1)


def test_estimates_stay_in_projection_sets_with_constant_uncertainty():
    """θ, σ, ω constant (single_link ``uncertainty = "constant"``: θ = [1, −1], σ = 0.5, ω = 1.5).

    Starting sets: ω̂ runs into its upper bound 2 (the step is not persistently exciting, so
    the estimates need not converge to the truth) and must stay there; x̃ → 0 (V̇ ≤ −x̃ᵀQx̃).
    Tight sets that exclude the truth (‖θ̂‖ ≤ 1 < ‖θ‖, |σ̂| ≤ 0.3, ω̂ ≤ 1.2): every estimate is
    pressed against its boundary and must not leave it."""
    tol = 1e-9
    res = _case1(plant={"uncertainty": "constant"}, stop=20.0)
    theta = np.linalg.norm(_stack(res, "ctrl.theta_hat", 2), axis=1)
    omega = res["ctrl.omega_hat[1]"]
    assert theta.max() <= 5.0 + tol and np.abs(res["ctrl.sigma_hat[1]"]).max() <= 10.0 + tol
    assert omega.min() >= 0.5 - tol and omega.max() <= 2.0 + tol
    assert omega.max() > 1.95                      # the projection was active
    assert np.linalg.norm(_stack(res, "ctrl.x_tilde", 2), axis=1)[-1000:].max() < 1e-6
    assert abs(res["plant.eta[1]"][-1] - 1.0) < 1e-4

    tight = {"theta_max": [1.0], "sigma_max": [0.3], "omega_min": [0.5], "omega_max": [1.2]}
    res = _case1(tight, plant={"uncertainty": "constant"}, stop=10.0)
    theta = np.linalg.norm(_stack(res, "ctrl.theta_hat", 2), axis=1)
    sigma, omega = res["ctrl.sigma_hat[1]"], res["ctrl.omega_hat[1]"]
    assert theta.max() <= 1.0 + tol and theta.max() > 0.99
    assert np.abs(sigma).max() <= 0.3 + tol and np.abs(sigma).max() > 0.29
    assert omega.min() >= 0.5 - tol and omega.max() <= 1.2 + tol and omega.max() > 1.19
    assert np.all(np.isfinite(res["ctrl.tau[1]"]))


def test_l1_norm_matches_closed_forms():
    """‖1/(s+3)‖ = 1/3; ‖1/(s+1) − 1/(s+2)‖ = 1/2 (positive impulse response); the damped
    oscillator e^{−ζt} sin(ωt)/ω has L1 norm coth(πζ/2ω) / (ζ² + ω²)."""
    assert l1_norm([[-3.0]], [[1.0]], [[1.0]]) == pytest.approx(1 / 3, rel=1e-5)
    two = l1_norm(np.diag([-1.0, -2.0]), [[1.0], [1.0]], [[1.0, -1.0]])
    assert two == pytest.approx(0.5, rel=1e-5)
    z, w = 0.3, 3.0
    a = np.array([[0.0, 1.0], [-(z * z + w * w), -2 * z]])
    exact = 1.0 / ((z * z + w * w) * math.tanh(math.pi * z / (2 * w)))
    assert l1_norm(a, [[0.0], [1.0]], [[1.0, 0.0]]) == pytest.approx(exact, rel=1e-5)
    assert l1_norm([[-1.0]], [[1.0]], [[1.0]], d=[[2.0]]) == pytest.approx(3.0, rel=1e-5)


def test_l1_condition_holds_for_the_starting_gains():
    """‖H(s)(1 − C(s))‖_L1 · L < 1 at every ω ∈ [0.5, 2] for k = 60, L = √2 · 5 (the θ̂ ball):
    about 0.51 (worst at ω_l = 0.5, filter bandwidth 30 rad/s). A slow filter (k = 10) breaks it;
    the ROV design with the eq. 58 filters and |θ̂_i| ≤ 2000 satisfies it."""
    ctrl = L1Controller1()
    assert ctrl.lipschitz() == pytest.approx(5.0 * math.sqrt(2.0))
    value = ctrl.l1_condition()
    assert value == pytest.approx(0.508, abs=0.01)
    assert value < 1.0
    assert value == pytest.approx(
        l1_norm_condition(A_M, B, 60.0, omega=0.5, lipschitz=5.0 * math.sqrt(2.0)), rel=1e-9)
    assert L1Controller1(k=[10.0]).l1_condition() > 1.0
    assert L1Controller6().l1_condition() < 1.0


@pytest.mark.parametrize("kind, timing", [("gauss-seidel", "end"), ("jacobi", "start")])
def test_piecewise_constant_law_is_exact_at_sample_instants(kind, timing):
    """With θ = 0 and constant σ the lumped uncertainty b((ω − ω₀)u + σ) is constant on every
    sample interval (u is held by the co-simulation's zero-order hold), so the sampled law
    σ̂(iT) = −Φ(T)⁻¹e^{A_m T}x̃(iT) cancels the propagated error exactly and
    x̃((i+1)T) = −Φ(T) b ((ω − ω₀) τ(iT) + σ), Φ(T) = A_m⁻¹(e^{A_m T} − I), at every sample,
    whatever the history. T = h = 10 ms, ω = 1.5, ω₀ = 1, σ = 0.5. Under Jacobi the controller
    samples x(t) (``sample_timing = "start"``) and reports x̃ one step later."""
    h, omega, sigma = 0.01, 1.5, 0.5
    res = _case1({"adaptation": "piecewise_constant", "sample_timing": timing},
                 {"uncertainty": "constant", "theta_const": [0.0, 0.0], "sigma_const": sigma,
                  "omega": omega}, stop=5.0, step=h, kind=kind)
    E = scipy.linalg.expm(A_M * h)
    Phi = np.linalg.solve(A_M, E - np.eye(2))
    xt = _stack(res, "ctrl.x_tilde", 2)
    predicted = -np.outer((omega - 1.0) * res["ctrl.tau[1]"] + sigma, Phi @ B)
    lag = 1 if kind == "gauss-seidel" else 2
    err = xt[lag:] - predicted[:-lag]
    scale = np.abs(xt).max()
    assert scale > 1e-3
    assert np.abs(err).max() < 1e-10 * scale
    # and the loop still tracks: the sampled law is a working controller
    assert abs(res["plant.eta[1]"][-1] - 1.0) < 0.1


def test_rov_position_task_within_two_percent_by_20_s():
    """Standard L1 + outer loop ν_ref = J⁻¹K_p(r − η) on Minerva, unit steps in x and y, 1 ms:
    critically damped (s² + 2s + 1 per axis): settles (2 %) in about 5.8 s, no overshoot,
    IAE 2.0 per axis; the other axes stay below 1 mm / 1 mrad."""
    res = simulate(load_scenario(SCENARIOS / "rov_position_l1.toml"))
    t = res.time
    for i in (1, 2):
        y = res[f"rov.eta[{i}]"]
        ts = settling_time(t, y, 1.0)
        assert ts is not None and ts < 20.0
        assert ts == pytest.approx(5.8, abs=0.5)
        assert np.max(np.abs(y[t >= ts] - 1.0)) <= 0.02
        assert abs(y[-1] - 1.0) < 0.02
        assert overshoot_percent(t, y, 0.0, 1.0) < 2.0
        assert iae(t, y - 1.0) == pytest.approx(2.0, abs=0.1)
    for i in (3, 4, 5, 6):
        assert np.max(np.abs(res[f"rov.eta[{i}]"])) < 1e-3


def test_snapshot_restores_the_controller_exactly():
    """All evolving numeric state lives in ``x`` (plus ``values``): a restored snapshot replays
    the same steps bit for bit, in both adaptation modes."""
    for params in ({"task": "velocity"}, {"task": "position", "adaptation": "piecewise_constant"}):
        ctrl = L1Controller6(**params)
        ctrl.v("r")[:] = [1.0, 1.0, 0.5, 0.2, 0.1, 1.0]
        ctrl.v("nu")[:] = [0.1, 0.0, 0.0, 0.0, 0.0, 0.0]
        ctrl.initialize(0.0)
        for k in range(20):
            ctrl.step(k * 1e-3, 1e-3)
        snap = ctrl.get_state()
        first = []
        for k in range(20, 40):
            ctrl.v("nu")[0] = 0.1 + 0.01 * k
            ctrl.step(k * 1e-3, 1e-3)
            first.append(ctrl.values.copy())
        ctrl.set_state(snap)
        for k in range(20, 40):
            ctrl.v("nu")[0] = 0.1 + 0.01 * k
            ctrl.step(k * 1e-3, 1e-3)
            np.testing.assert_array_equal(ctrl.values, first[k - 20])
