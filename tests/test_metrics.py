"""Metrics against signals with known analytic values."""

import math

import numpy as np
import pytest

from l1fmu.metrics.measures import (METRICS, barrier_usage, compute, control_energy, iae,
                                    ietr, overshoot_percent, peak_abs, problems, rmse,
                                    settling_time)

T = np.linspace(0.0, 20.0, 200_001)


def test_iae_and_ietr_of_decaying_exponential():
    e = np.exp(-T)
    exact = 1.0 - math.exp(-20.0)
    assert iae(T, e) == pytest.approx(exact, abs=1e-8)
    assert ietr(T, e) == pytest.approx(exact, abs=1e-8)
    assert ietr(T, -e) == pytest.approx(exact, abs=1e-8)


def test_iae_is_exact_across_a_zero_crossing_where_the_trapezoid_is_not():
    t, e = [0.0, 1.0], [-1.0, 1.0]
    assert iae(t, e) == pytest.approx(0.5)
    assert ietr(t, e) == pytest.approx(1.0)
    assert ietr(t, e, signed=True) == pytest.approx(0.0)


def test_signed_and_unsigned_ietr_of_a_sine():
    t = np.linspace(0.0, 2.0 * math.pi, 100_001)
    e = 2.0 * np.sin(t)
    assert ietr(t, e) == pytest.approx(8.0, rel=1e-8)
    assert ietr(t, e, signed=True) == pytest.approx(0.0, abs=1e-10)
    assert iae(t, e) == pytest.approx(8.0, rel=1e-8)


def test_rmse_of_a_sine():
    t = np.linspace(0.0, 5.0, 5000, endpoint=False)
    assert rmse(3.0 * np.sin(2.0 * math.pi * t)) == pytest.approx(3.0 / math.sqrt(2.0), rel=1e-12)


def _second_order_step(t, zeta, wn):
    wd = wn * math.sqrt(1.0 - zeta ** 2)
    return 1.0 - (np.exp(-zeta * wn * t) / math.sqrt(1.0 - zeta ** 2)
                  * np.sin(wd * t + math.acos(zeta)))


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_overshoot_of_underdamped_second_order_step(zeta):
    y = _second_order_step(T, zeta, 2.0)
    expected = 100.0 * math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta ** 2))
    assert overshoot_percent(T, y, 0.0, 1.0) == pytest.approx(expected, rel=1e-6)
    assert overshoot_percent(T, -y, 0.0, -1.0) == pytest.approx(expected, rel=1e-6)


def test_overshoot_is_zero_when_never_beyond_the_target():
    assert overshoot_percent(T, 1.0 - np.exp(-T), 0.0, 1.0) == 0.0


def test_overshoot_ignores_samples_before_the_step():
    y = np.where(T < 5.0, 3.0, 1.0 - np.exp(-(T - 5.0)))
    assert overshoot_percent(T, y, 0.0, 1.0, step_time=5.0) == 0.0
    assert overshoot_percent(T, y, 0.0, 1.0) == pytest.approx(200.0)


def test_settling_time_of_decaying_exponential_is_ln_50():
    assert settling_time(T, np.exp(-T), 0.0) == pytest.approx(math.log(50.0), abs=1e-7)
    assert settling_time(T, np.exp(-T), 0.0, band=0.05) == pytest.approx(math.log(20.0), abs=1e-7)


def test_settling_time_is_measured_from_the_step_time():
    y = np.where(T < 2.0, 0.0, 1.0 - np.exp(-(T - 2.0)))
    assert settling_time(T, y, 1.0, step_time=2.0) == pytest.approx(math.log(50.0), abs=1e-7)
    assert settling_time(T, y, 1.0, step_size=1.0) == pytest.approx(2.0 + math.log(50.0), abs=1e-7)


def test_not_settled_under_a_ripple_larger_than_the_band():
    y = 1.0 - np.exp(-T) + 0.05 * np.sin(5.0 * T)
    assert settling_time(T, y, 1.0, step_size=1.0) is None


def test_settled_from_the_start():
    assert settling_time(T, np.full(T.size, 1.0), 1.0, step_size=1.0) == 0.0


def test_peak_energy_and_barrier_usage():
    t = np.linspace(0.0, 4.0, 401)
    u = np.full(t.size, -3.0)
    assert peak_abs(u) == 3.0
    assert control_energy(t, u) == pytest.approx(36.0, rel=1e-12)
    e = 0.3 * np.sin(np.linspace(0.0, math.pi, 401))
    assert barrier_usage(e, 0.5) == pytest.approx(0.6, rel=1e-12)
    with pytest.raises(ValueError):
        barrier_usage(e, 0.0)


def test_two_dimensional_signals_give_one_value_per_column():
    e = np.column_stack([np.exp(-T), 2.0 * np.exp(-T)])
    np.testing.assert_allclose(iae(T, e), [1.0, 2.0], atol=1e-8)
    np.testing.assert_allclose(barrier_usage(e, [2.0, 4.0]), [0.5, 0.5])
    np.testing.assert_allclose(peak_abs(e), [1.0, 2.0])


def test_grid_mismatch_is_rejected():
    with pytest.raises(ValueError, match="samples"):
        iae([0.0, 1.0, 2.0], [1.0, 2.0])
    with pytest.raises(ValueError, match="non-decreasing"):
        ietr([0.0, 2.0, 1.0], [1.0, 2.0, 3.0])


def test_compute_dispatches_every_metric_to_its_function():
    r = np.ones(T.size)
    y = _second_order_step(T, 0.5, 2.0)
    expected = {
        "iae": (compute("iae", T, y, r), iae(T, y - r)),
        "ietr": (compute("ietr", T, y, r), ietr(T, y - r)),
        "ietr_signed": (compute("ietr_signed", T, y, r), ietr(T, y - r, signed=True)),
        "rmse": (compute("rmse", T, y, r), rmse(y - r)),
        "overshoot": (compute("overshoot", T, y, r), overshoot_percent(T, y, 0.0, 1.0)),
        "settling_time": (compute("settling_time", T, y, 1.0, band=0.05),
                          settling_time(T, y, 1.0, band=0.05)),
        "peak_abs": (compute("peak_abs", T, y, r), peak_abs(y - r)),
        "energy": (compute("energy", T, y), control_energy(T, y)),
        "barrier_usage": (compute("barrier_usage", T, y, r, bound=2.0), barrier_usage(y - r, 2.0)),
    }
    assert set(expected) == set(METRICS)  # a new metric needs its line here
    for name, (got, direct) in expected.items():
        assert got == pytest.approx(direct), name


def test_compute_rejects_unknown_names_options_and_missing_inputs():
    with pytest.raises(ValueError, match="known: iae, ietr"):
        compute("iea", T, np.exp(-T))
    with pytest.raises(ValueError, match="unknown metric option 'bnd'"):
        compute("iae", T, np.exp(-T), bnd=1.0)
    with pytest.raises(ValueError, match="needs the option bound"):
        compute("barrier_usage", T, np.exp(-T))
    with pytest.raises(ValueError, match="needs a reference"):
        compute("overshoot", T, np.exp(-T))
    assert problems("settling_time", True, ["band"]) == []
    assert len(problems("barrier_usage", False, ["bnd"])) == 2
