"""The ringing estimator (``l1fmu.analysis.spectrum``) on synthetic signals."""

from __future__ import annotations

import numpy as np
import pytest

from l1fmu.analysis.spectrum import peak_frequency, ringing


@pytest.mark.parametrize("f0, zeta", [(4.3, 0.05), (11.0, 0.02), (27.5, 0.1), (140.0, 0.01),
                                      (6.7, 0.2)])
def test_damped_sine_frequency_to_2_percent(f0, zeta):
    t = np.arange(0.0, 2.0, 5e-4)
    w0 = 2 * np.pi * f0
    wd = w0 * np.sqrt(1 - zeta ** 2)
    u = 300.0 + 40.0 * t + 500.0 * np.exp(-zeta * w0 * t) * np.sin(wd * t + 0.3)
    r = ringing(t, u)
    assert r.frequency == pytest.approx(wd / (2 * np.pi), rel=0.02)
    assert 0.5 * 500 < r.amplitude < 1.1 * 500


def test_the_largest_of_two_tones_wins_and_the_band_limits_the_search():
    t = np.arange(0.0, 1.0, 1e-3)
    u = 3.0 * np.sin(2 * np.pi * 9.0 * t) + 1.0 * np.sin(2 * np.pi * 60.0 * t)
    assert peak_frequency(t, u) == pytest.approx(9.0, rel=0.02)
    assert peak_frequency(t, u, f_min=30.0) == pytest.approx(60.0, rel=0.02)


def test_a_window_selects_the_part_that_rings():
    t = np.arange(0.0, 4.0, 1e-3)
    u = np.where(t < 2.0, np.sin(2 * np.pi * 5.0 * t), 0.2 * np.sin(2 * np.pi * 20.0 * t))
    assert ringing(t, u, window=(2.2, 4.0)).frequency == pytest.approx(20.0, rel=0.02)
    assert ringing(t, u, window=(0.2, 1.8)).frequency == pytest.approx(5.0, rel=0.02)


def test_a_constant_has_no_ringing():
    t = np.arange(0.0, 1.0, 1e-3)
    r = ringing(t, np.full_like(t, 7.0))
    assert np.isnan(r.frequency) and r.amplitude == pytest.approx(0.0, abs=1e-9)


def test_a_slow_step_response_has_no_ringing_peak_above_the_corner():
    t = np.arange(0.0, 3.0, 1e-3)
    u = 800.0 * (1.0 - np.exp(-2.0 * t))          # first order, 0.3 Hz corner: no ringing
    assert np.isnan(ringing(t, u).frequency)
