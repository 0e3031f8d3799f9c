"""The position task on the heavy (RexROV, 1863 kg) and the light (BlueROV2 Heavy, 13.5 kg)
parameter sets, with nominal models by name and gains scaled from Minerva (docs/paper-notes.md,
"Gains that scale"): they converge, hold their barriers and do not ring.

Ringing is the high-passed τ (0.5 Hz corner: the position loop's own dynamics are near 0.16 Hz)
after 5 s, when the transient from Table 2's initial errors is over. Its bound is 2 % of the
axis's peak command, the 2 % band the tracking is held to: below it the ringing is small beside
what the controller commands anyway. Table 2's Γ = 5e5 and k_v on RexROV leave 608 N of it
between 5 and 10 s on the worst axis, the shipped gains 28 N, where the surge command peaks at
about 3.2 kN (``python benchmarks/gain_scaling.py``; docs/paper-notes.md).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from l1fmu.analysis.spectrum import ringing
from l1fmu.cosim.scenario import load_scenario
from l1fmu.runner import simulate

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", ["rov_position_blf_rexrov", "rov_position_blf_bluerov2_heavy"])
def test_scaled_gains_converge_hold_the_barriers_and_do_not_ring(name):
    res = simulate(load_scenario(ROOT / "scenarios" / f"{name}.toml"))   # stops on a violation
    t = res.time
    assert t[-1] == pytest.approx(20.0)
    assert res["ctrl.violation"][-1] == 0.0
    for w in "xv":
        assert max(np.max(res[f"ctrl.barrier_usage_{w}[{i}]"]) for i in range(1, 7)) < 1.0
    target = [1.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    late = t >= 15.0
    for i in range(1, 7):
        assert np.all(np.abs(res[f"rov.eta[{i}]"][late] - target[i - 1]) <= 0.02)
        tau = res[f"ctrl.tau[{i}]"]
        assert ringing(t, tau, (5.0, 20.0), cutoff=0.5).amplitude < 0.02 * np.max(np.abs(tau))
