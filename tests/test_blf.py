"""L1 adaptive back-stepping BLF controller (blf_1dof, blf_6dof): Lyapunov function, barriers,
refusal of starts outside the barriers, tracking, swapping blocks by scenario edits, and the
kernel's analytic derivatives.

The Lyapunov function of docs/paper-notes.md needs the true θ, σ, μ, which only the test knows:

* single link, ``uncertainty = "constant"``: with ``τ = ω̄ u_ad`` (K_m = 0) and
  ``μ = 1/(ω ω̄)``, ``μ(φ̈ − A'_m φ̇) = u_ad + θᵀ[φ, φ̇] + σ`` exactly, with
  ``θ = μ (θ_c1 − 1, θ_c2 − 1.4 − A'_m)``, ``σ = μ σ_c`` (constants), so V must not increase;
* ROV: its lumped uncertainty ``d = μ(ν̇ − A'_m ν) − u_ad`` (Coriolis, damping, restoring
  forces, the off-diagonal inertia) is state-dependent. Taking ``θ = 0``, ``σ = d(t)``,
  ``μ = diag(M)/(ω ω̄)``, the same algebra gives ``V̇ = −Σ k_x S_x e_x² − Σ k_v S_v e_v² +
  (d − σ̂)ᵀ ḋ / Γ_σ`` (minus the projection's contribution, ≤ 0): V may rise only by the
  last term, which the test evaluates from the recorded trajectory.
"""

from __future__ import annotations

import copy
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from l1fmu import components
from l1fmu.cosim.master import SimulationFailed
from l1fmu.cosim.scenario import load_scenario, parse_scenario
from l1fmu.errors import ConstraintViolation, ParameterError, SlaveError
from l1fmu.runner import simulate

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
ROV_SCENARIOS = ["rov_position_blf", "rov_position_blf_disturbed", "rov_velocity_blf",
                 "rov_velocity_blf_disturbed", "rov_xy_sequence_blf"]
TABLE2_EX0 = np.array([0.5, 0.5, 0.4, 0.0, 0.36, 0.4])
TABLE2_EV0 = np.array([0.25, 0.25, 0.2, 0.0, 0.18, 0.2])


def _load_dict(name: str) -> dict:
    with open(SCENARIOS / f"{name}.toml", "rb") as fh:
        return tomllib.load(fh)


def _ctrl_parameters(data: dict) -> dict:
    """The controller's parameters as the scenario gives them (its sub-table, nominal model)."""
    return dict(parse_scenario(data).components["ctrl"].parameters)


def _cols(res, name: str, n: int) -> np.ndarray:
    return np.column_stack([res[f"{name}[{i + 1}]"] for i in range(n)])


_RESULTS: dict[str, object] = {}


def _scenario_result(name: str):
    """Run a scenario file once per test session (several tests read the same run)."""
    if name not in _RESULTS:
        _RESULTS[name] = simulate(load_scenario(SCENARIOS / f"{name}.toml"))
    return _RESULTS[name]


# ---- Lyapunov function ---------------------------------------------------------------------
def _single_link_constant(h: float, stop: float, e_x0: float, dv0: float):
    sc = {
        "experiment": {"start": 0.0, "stop": stop, "step": h},
        "algorithm": {"order": ["ref", "link", "ctrl"]},
        "components": {
            "ref": {"type": "reference_1", "parameters": {"offset": [1.0]}},
            "link": {"type": "single_link",
                     "parameters": {"uncertainty": "constant", "omega": 1.5,
                                    "theta_const": [1.0, -1.0], "sigma_const": 0.5,
                                    "rk4_step": h}},
            "ctrl": {"type": "blf_1dof",
                     "parameters": {"e_x0": [e_x0], "dv0": [dv0], "rk4_step": h}},
        },
        "connections": ["ref.r -> ctrl.r", "link.eta -> ctrl.eta", "link.nu -> ctrl.nu",
                        "ctrl.tau -> link.tau"],
    }
    return simulate(parse_scenario(sc))


def _single_link_V(res):
    omega, wbar, am, gamma = 1.5, 1.0, -1.4, 1e4
    mu = 1.0 / (omega * wbar)
    theta = mu * np.array([1.0 - 1.0, -1.0 - 1.4 - am])
    sigma = mu * 0.5
    lam, F = math.pi / (2 * 0.5 ** 2), math.pi / (2 * 1.5 ** 2)
    ex, ev = res["ctrl.e_x[1]"], res["ctrl.e_v[1]"]
    blf = np.tan(lam * ex ** 2) / (2 * lam) + mu * np.tan(F * ev ** 2) / (2 * F)
    adapt = ((res["ctrl.theta_hat[1]"] - theta[0]) ** 2
             + (res["ctrl.theta_hat[2]"] - theta[1]) ** 2
             + (res["ctrl.sigma_hat[1]"] - sigma) ** 2
             + (res["ctrl.mu_hat[1]"] - mu) ** 2) / (2 * gamma)
    return blf + adapt


def test_single_link_constant_uncertainty_V_never_increases():
    """Case I plant with constant θ, σ: V of docs/paper-notes.md is non-increasing.

    Start with e_x(0) = 0.3 rad and e_v(0) = k_x e_x(0) + 0.5 = 0.8 rad/s (inside 0.5 and 1.5).
    Tolerance 1e-9 V(0): at a 0.5 ms communication step the largest rise measured is at
    round-off level (< 1e-15 V(0)); the zero-order-hold coupling of plant and controller is the
    only discretisation error left and is far below that tolerance here. (At 1 ms the same
    start gives rises of ~2e-3 V(0) during the first 60 ms, while the σ̂ adaptation mode of
    ≈ 136 rad/s settles; see docs/paper-notes.md.)
    """
    res = _single_link_constant(5e-4, 10.0, 0.3, 0.5)
    V = _single_link_V(res)
    assert res["ctrl.e_v[1]"][0] == pytest.approx(0.8)
    rises = np.diff(V)
    assert rises.max() <= 1e-9 * V[0], (rises.max(), res.time[np.argmax(rises)])
    assert V[-1] < 0.01 * V[0]
    # once the estimates are inside their projection sets (after the first ~0.2 s here), V̇ is
    # exactly −k_x S_x e_x² − k_v S_v e_v²: check the integrated identity to 0.5 %
    lam, F = math.pi / (2 * 0.5 ** 2), math.pi / (2 * 1.5 ** 2)
    ex, ev = res["ctrl.e_x[1]"], res["ctrl.e_v[1]"]
    diss = (1.0 * (1 + np.tan(lam * ex ** 2) ** 2) * ex ** 2
            + 10.0 * (1 + np.tan(F * ev ** 2) ** 2) * ev ** 2)
    i = np.searchsorted(res.time, 0.5)
    dissipated = np.sum(0.5 * (diss[i + 1:] + diss[i:-1]) * np.diff(res.time[i:]))
    assert V[-1] - V[i] == pytest.approx(-dissipated, rel=5e-3)
    # the controller's own barrier part uses μ̂ for μ: check the output against its definition
    v_blf = (np.tan(lam * ex ** 2) / (2 * lam)
             + res["ctrl.mu_hat[1]"] * np.tan(F * ev ** 2) / (2 * F))
    np.testing.assert_allclose(res["ctrl.V_blf"], v_blf, rtol=1e-12, atol=1e-15)
    coef = (1 + np.tan(lam * ex ** 2) ** 2) / (1 + np.tan(F * ev ** 2) ** 2)
    np.testing.assert_allclose(res["ctrl.position_error_coefficient[1]"], coef, rtol=1e-12)


def test_rov_V_rises_only_by_the_uncertainty_rate_term():
    """ROV, position task, no disturbance, Table 2 gains, 1 ms: ΔV_k ≤ R_k at every step.

    ``R_k = (d − σ̂)ᵀ Δd / Γ_σ`` (trapezoid over the step) is the only term of V̇ that is not
    ≤ 0 for a plant whose lumped uncertainty varies with the state. Tolerance 1e-6 V(0):
    the measured maximum of ΔV_k − R_k is −2e-8 (the dissipation always dominates the
    discretisation error of the trapezoid and of the zero-order hold).
    """
    from l1fmu.components import rov as rov_mod
    from l1fmu.math.gnc import euler2q

    data = _load_dict("rov_position_blf")
    data["experiment"]["stop"] = 5.0
    data["metrics"] = []
    data["record"] = {"decimation": 1, "variables": [
        "rov.eta", "rov.nu", "ctrl.tau", "ctrl.e_x", "ctrl.e_v", "ctrl.theta_hat",
        "ctrl.sigma_hat", "ctrl.mu_hat", "ctrl.u_ad"]}
    res = simulate(parse_scenario(data))
    pars = _ctrl_parameters(data)
    wbar, am, gamma = pars["omega_bar"], np.array(pars["A_m"]), pars["gamma_sigma"]
    assert pars["gamma_theta"] == pars["gamma_mu"] == gamma
    k_x, k_v = np.array(pars["k_x"]), np.array(pars["k_v"])
    lam = math.pi / (2 * np.array(pars["delta_ex"]) ** 2)
    F = math.pi / (2 * np.array(pars["delta_ev"]) ** 2)
    eta, nu, tau = _cols(res, "rov.eta", 6), _cols(res, "rov.nu", 6), _cols(res, "ctrl.tau", 6)
    ex, ev = _cols(res, "ctrl.e_x", 6), _cols(res, "ctrl.e_v", 6)
    th, sg = _cols(res, "ctrl.theta_hat", 6), _cols(res, "ctrl.sigma_hat", 6)
    mu_hat, u_ad = _cols(res, "ctrl.mu_hat", 6), _cols(res, "ctrl.u_ad", 6)

    p = rov_mod.pack_parameters(rov_mod.vehicle("minerva"))
    mu = np.diag(p[rov_mod.P_M:rov_mod.P_DL].reshape(6, 6)) / (1.0 * wbar)
    d = np.empty_like(nu)
    for k in range(len(res.time)):
        x = np.concatenate([eta[k, :3], euler2q(*eta[k, 3:]), nu[k]])
        nu_dot = rov_mod.rhs(0.0, x, np.concatenate([tau[k], np.zeros(6)]), p)[7:]
        d[k] = mu * (nu_dot - am * nu[k]) - u_ad[k]
    V = (np.sum(np.tan(lam * ex ** 2) / (2 * lam) + mu * np.tan(F * ev ** 2) / (2 * F), axis=1)
         + (np.sum(th ** 2, 1) + np.sum((d - sg) ** 2, 1) + np.sum((mu - mu_hat) ** 2, 1))
         / (2 * gamma))
    s_tilde = 0.5 * ((d - sg)[1:] + (d - sg)[:-1])
    R = np.sum(s_tilde * np.diff(d, axis=0), axis=1) / gamma
    excess = np.diff(V) - R
    assert excess.max() <= 1e-6 * V[0], (excess.max(), res.time[np.argmax(excess)])
    assert V[-1] < 0.3 * V[0]
    # integrated form: V falls at least by the dissipation minus the rate term (projection and
    # clipping of the estimates only add to the fall; with Γ = 5e5 μ̂ meets its bounds early)
    Sx, Sv = 1 + np.tan(lam * ex ** 2) ** 2, 1 + np.tan(F * ev ** 2) ** 2
    diss = np.sum(k_x * Sx * ex ** 2 + k_v * Sv * ev ** 2, axis=1)
    dissipated = np.sum(0.5 * (diss[1:] + diss[:-1]) * np.diff(res.time))
    assert V[-1] - V[0] <= -dissipated + R.sum() + 1e-3 * V[0]


# ---- barriers --------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ROV_SCENARIOS)
def test_rov_scenarios_respect_the_barriers_from_table2_errors(name):
    res = _scenario_result(name)
    pars = _ctrl_parameters(_load_dict(name))
    np.testing.assert_allclose(_cols(res, "ctrl.e_x", 6)[0], TABLE2_EX0, atol=1e-12)
    np.testing.assert_allclose(_cols(res, "ctrl.e_v", 6)[0], TABLE2_EV0, atol=1e-12)
    ex, ev = np.abs(_cols(res, "ctrl.e_x", 6)), np.abs(_cols(res, "ctrl.e_v", 6))
    assert np.all(ex < np.array(pars["delta_ex"])), ex.max(axis=0)
    assert np.all(ev < np.array(pars["delta_ev"])), ev.max(axis=0)
    # the controller checks every communication point (recording is decimated)
    assert res["ctrl.violation"][-1] == 0.0
    assert np.max(_cols(res, "ctrl.barrier_usage_x", 6)) < 1.0
    assert np.max(_cols(res, "ctrl.barrier_usage_v", 6)) < 1.0


def test_case_I_respects_the_barriers():
    res = _scenario_result("single_link_blf")
    assert np.all(np.abs(res["ctrl.e_x[1]"]) < 0.5)
    assert np.all(np.abs(res["ctrl.e_v[1]"]) < 1.5)
    assert res["ctrl.violation"][-1] == 0.0
    # and it tracks the unit step: 2 % band by 10 s, the reference model's ~4.6 % overshoot
    t, y = res.time, res["link.eta[1]"]
    assert np.all(np.abs(y[t >= 10.0] - 1.0) < 0.02)
    assert y.max() < 1.07


# ---- refusal of starts outside the barriers ---------------------------------------------------
def test_start_outside_the_position_barrier_is_a_parameter_error():
    """e_x(0) = e_x0 (angles wrapped) depends on parameters only: refused at construction."""
    params = _ctrl_parameters(_load_dict("rov_position_blf"))
    params["e_x0"] = [1.2, 0.5, 0.4, 0.0, 0.36, 0.4]
    with pytest.raises(ParameterError, match=r"barrier constraints: \|e_x0\[1\]\| = 1\.2 must be "
                       r"below delta_ex\[1\] = 1\.1"):
        components.create("blf_6dof", **params)
    params["e_x0"] = [0.5, 0.5, 0.4, 2.0 * math.pi, 0.36, 0.4]     # wraps to 0: inside
    components.create("blf_6dof", **params)


def test_start_outside_the_velocity_barrier_is_refused_at_initialisation():
    """With J(η), e_v(0) = J(η)⁻¹(dv0 + k_x e_x0) depends on the measured η: checked there."""
    data = _load_dict("rov_position_blf")
    data["experiment"]["stop"] = 0.01
    data["components"]["ctrl"]["parameters"]["dv0"] = [0.0, 0.0, 0.0, 0.0, 0.0, 0.8]
    with pytest.raises(SimulationFailed) as info:       # e_v,6(0) = 0.2 + 0.8 ≥ 0.9
        simulate(parse_scenario(data))
    err = info.value.error
    assert isinstance(err, SlaveError)
    assert err.component == "ctrl" and err.status == "ConstraintViolation"
    assert "outside the barrier constraints" in str(info.value)
    assert "e_v[6]" in str(info.value)
    # directly, the component raises the typed error
    ctrl = components.create("blf_6dof", **_ctrl_parameters(data))
    with pytest.raises(ConstraintViolation, match=r"outside the barrier"):
        ctrl.initialize(0.0)


def test_case_I_start_outside_is_a_parameter_error():
    """J = 1: e_x(0) = e_x0 and e_v(0) = dv0 + k_x e_x0, both known from the parameters."""
    with pytest.raises(ParameterError, match=r"\|e_x0\[1\]\| = 0\.5 must be below"):
        components.create("blf_1dof", e_x0=[0.5])          # |e_x(0)| = Δe_x: not inside
    with pytest.raises(ParameterError, match=r"\|e_v\(0\)\[1\]\| = \|dv0 \+ k_x e_x0\| = 1\.6 "):
        components.create("blf_1dof", e_x0=[0.4], dv0=[1.2])  # 1.2 + 1 * 0.4 ≥ Δe_v = 1.5
    components.create("blf_1dof", e_x0=[0.49]).initialize(0.0)  # just inside: accepted


def test_a_value_set_after_construction_is_checked_at_initialisation():
    """Values written into ``values`` (as fmi2SetReal does) are checked when initialising."""
    ctrl = components.create("blf_1dof")
    ctrl.v("e_x0")[0] = 0.7
    ctrl.v("mu_bounds")[:] = [2.0, 1.0]
    with pytest.raises(ParameterError) as info:
        ctrl.initialize(0.0)
    assert "mu_bounds" in str(info.value) and "e_x0[1]" in str(info.value)


def test_crossing_is_counted_logged_once_per_bound_and_stops_by_default():
    """A jump of the measured angle to 0.7 rad puts |e_x| beyond Δe_x = 0.5 (e_x = x_ref − η
    with x_ref ≈ 0): "continue" counts every violated point, logs the bound's first violation
    once and keeps it in the outputs; the default "stop" refuses the next step."""
    ctrl = components.create("blf_1dof", on_violation="continue")
    logged = []
    ctrl.log = logged.append
    ctrl.initialize(0.0)
    ctrl.exit_initialization()
    ctrl.step(0.0, 1e-3)
    assert ctrl.v("violation")[0] == 0.0 and ctrl.v("violation_bound")[0] == 0.0 and not logged
    ctrl.v("eta")[0] = 0.7
    ctrl.step(1e-3, 1e-3)
    e_x = ctrl.v("e_x")[0]
    assert abs(e_x) > 0.5 and np.all(np.isfinite(ctrl.v("tau")))      # tan argument clamped
    assert ctrl.v("violation")[0] == 1.0
    assert ctrl.v("violation_time")[0] == pytest.approx(2e-3)
    assert ctrl.v("violation_bound")[0] == 1.0                           # e_x[1]
    assert ctrl.v("violation_error")[0] == pytest.approx(abs(e_x), rel=1e-12)
    assert ctrl.v("violation_limit")[0] == 0.5
    assert len(logged) == 1 and "t = 0.002 s" in logged[0] and "|e_x[1]|" in logged[0] \
        and "delta_ex[1] = 0.5" in logged[0]
    ctrl.step(2e-3, 1e-3)
    assert ctrl.v("violation")[0] == 2.0 and len(logged) == 1          # the same bound again
    assert ctrl.v("violation_time")[0] == pytest.approx(2e-3)          # the first one is kept
    strict = components.create("blf_1dof")
    strict.initialize(0.0)
    strict.exit_initialization()
    strict.v("eta")[0] = 0.7
    strict.step(0.0, 1e-3)                                             # the violated point
    x, values = strict.x.copy(), strict.values.copy()
    with pytest.raises(ConstraintViolation, match=r"violated at t = 0\.001 s: \|e_x\[1\]\|"):
        strict.step(1e-3, 1e-3)
    np.testing.assert_array_equal(strict.x, x)                         # refused: nothing changed
    np.testing.assert_array_equal(strict.values, values)


# ---- tracking and scenario edits ---------------------------------------------------------------
def test_rov_position_task_within_2_percent_by_20_s():
    res = _scenario_result("rov_position_blf")
    t = res.time
    late = t >= 20.0 - 1e-9
    eta = _cols(res, "rov.eta", 6)
    target = np.array([1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    assert np.all(np.abs(eta[late] - target) <= 0.02)            # 2 % of the 1 m step
    # settled for good well before 20 s, and no overshoot (over-damped reference model)
    for i in (0, 1):
        outside = np.flatnonzero(np.abs(eta[:, i] - 1.0) > 0.02)
        assert t[outside[-1]] < 10.0
        assert eta[:, i].max() <= 1.0 + 1e-3


def test_swapping_controller_or_parameter_set_is_a_scenario_edit():
    base = _load_dict("rov_position_blf")
    base["experiment"]["stop"] = 8.0
    base["metrics"] = []
    base["record"] = {"decimation": 100, "variables": ["rov.eta"]}

    swapped = copy.deepcopy(base)
    swapped["components"]["ctrl"] = {"type": "l1_6dof", "parameters": {"task": "position"}}
    res = simulate(parse_scenario(swapped))
    assert abs(res["rov.eta[1]"][-1] - 1.0) < 0.05 and abs(res["rov.eta[2]"][-1] - 1.0) < 0.05

    heavier = copy.deepcopy(base)
    heavier["components"]["rov"]["parameters"]["parameter_set"] = "minerva_405"
    heavier["record"]["variables"] += ["ctrl.violation"]
    res = simulate(parse_scenario(heavier))
    assert res["ctrl.violation"][-1] == 0.0
    assert abs(res["rov.eta[1]"][-1] - 1.0) < 0.05

    back = copy.deepcopy(swapped)                                  # and back again
    back["components"]["ctrl"] = copy.deepcopy(base["components"]["ctrl"])
    assert parse_scenario(back).components["ctrl"].type == "blf_6dof"


# ---- kernel --------------------------------------------------------------------------------------
@pytest.mark.parametrize("task", ["position", "velocity"])
def test_analytic_desired_velocity_rate_matches_finite_differences(task):
    """v_d_dot (used in ξ_a) equals d/dt ν_d along η̇ = J(η)ν and the reference-model flow."""
    from l1fmu.components.l1_blf import _evaluate

    ctrl = components.create("blf_6dof", task=task, e_x0=list(TABLE2_EX0))
    ctrl.v("eta")[:] = [0.3, -0.2, 0.1, 0.2, -0.4, 1.0]
    ctrl.v("nu")[:] = [0.5, -0.3, 0.2, 0.3, -0.2, 0.4]
    ctrl.v("r")[:] = [1.0, 1.0, 0.5, 0.2, 0.1, 1.0]
    ctrl.initialize(0.0)
    x, p = ctrl.x.copy(), ctrl._p
    u = ctrl.values[ctrl._u_index].copy()
    sl = ctrl._layout.slices
    off = sl["tau"].start

    def evaluate(x, u):
        dx, out = np.empty(x.size), np.empty(sl["violation_limit"].stop - off)
        _evaluate(x, u, p, dx, out)
        return dx, out

    dx, out = evaluate(x, u)
    v_d_dot = out[sl["v_d_dot"].start - off:sl["v_d_dot"].stop - off]
    from l1fmu.math.gnc import Jzyx
    etadot = Jzyx(u[:6]) @ u[6:12]
    eps = 1e-6
    du = np.r_[etadot, np.zeros(12)]

    def vd(s):
        return evaluate(x + s * dx, u + s * du)[1][sl["v_d"].start - off:sl["v_d"].stop - off]
    np.testing.assert_allclose(v_d_dot, (vd(eps) - vd(-eps)) / (2 * eps), rtol=1e-6, atol=1e-7)


def test_snapshot_restores_the_trajectory_exactly():
    ctrl = components.create("blf_6dof", e_x0=list(TABLE2_EX0))
    ctrl.v("r")[:] = [1.0, 1.0, 0, 0, 0, 0]
    ctrl.initialize(0.0)
    ctrl.exit_initialization()
    for k in range(5):
        ctrl.step(k * 1e-3, 1e-3)
    snap = ctrl.get_state()
    for k in range(5, 10):
        ctrl.step(k * 1e-3, 1e-3)
    first = ctrl.values.copy()
    ctrl.set_state(snap)
    for k in range(5, 10):
        ctrl.step(k * 1e-3, 1e-3)
    np.testing.assert_array_equal(ctrl.values, first)


@pytest.mark.parametrize("task", ["position", "velocity"])
def test_control_and_adaptation_laws_match_an_independent_evaluation(task):
    """u_ad, τ and the estimate rates against docs/paper-notes.md written out in numpy."""
    from l1fmu.components.l1_blf import _evaluate
    from l1fmu.math.gnc import Jzyx

    ctrl = components.create("blf_6dof", task=task, e_x0=list(TABLE2_EX0), dv0=[0.1] * 6)
    eta = np.array([0.3, -0.2, 0.1, 0.2, -0.4, 1.0])
    nu = np.array([0.5, -0.3, 0.2, 0.3, -0.2, 0.4])
    ctrl.v("eta")[:], ctrl.v("nu")[:] = eta, nu
    ctrl.v("r")[:] = [1.0, 1.0, 0.5, 0.2, 0.1, 1.0]
    ctrl.initialize(0.0)
    rng = np.random.default_rng(7)
    x = ctrl.x.copy()
    x[12:18] = rng.uniform(-50, 50, 6)          # θ̂ (inside the inner projection set)
    x[18:24] = rng.uniform(-500, 500, 6)        # σ̂
    x[24:30] *= rng.uniform(0.8, 1.2, 6)        # μ̂
    u = ctrl.values[ctrl._u_index].copy()
    sl, off = ctrl._layout.slices, ctrl._layout.slices["tau"].start
    dx, out = np.empty(x.size), np.empty(sl["violation_limit"].stop - off)
    _evaluate(x, u, ctrl._p, dx, out)
    def get(name):
        return out[sl[name].start - off:sl[name].stop - off]

    c = ctrl.model_constants()
    wbar, am, kv = 1.1, -2.0, 850.0
    J = Jzyx(eta)
    e_x, e_v = get("e_x"), get("e_v")
    np.testing.assert_allclose(e_x, x[:6] - eta, atol=1e-14)          # no wrap needed here
    Sx = 1 + np.tan(c["Lambda"] * e_x ** 2) ** 2
    Sv = 1 + np.tan(c["F"] * e_v ** 2) ** 2
    xi = get("v_d_dot") - am * nu
    phi = np.max(np.abs(nu))
    th, sg, mu = x[12:18], x[18:24], x[24:30]
    u_ad = -th * phi - sg + mu * xi + (J.T @ (Sx * e_x)) / Sv + kv * e_v
    np.testing.assert_allclose(get("u_ad"), u_ad, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(get("tau"), wbar * (-c["K_m"] * nu + u_ad), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(c["K_m"], -(np.array(ctrl.v("M_nom")) * am + ctrl.v("D_nom")) / wbar)
    g = 5e5
    np.testing.assert_allclose(dx[12:18], g * (-Sv * e_v * phi), rtol=1e-12)
    np.testing.assert_allclose(dx[18:24], g * (-Sv * e_v), rtol=1e-12)
    np.testing.assert_allclose(dx[24:30], g * (Sv * e_v * xi), rtol=1e-12)
    # desired velocity: ν_d = J⁻¹(η̇_d + k_x e_x)
    etadot_d = x[6:12] if task == "position" else J @ x[6:12]
    np.testing.assert_allclose(get("v_d"), np.linalg.solve(J, etadot_d + 0.5 * e_x), atol=1e-12)
