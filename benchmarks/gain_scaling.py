"""How the BLF controller's adaptation gain Γ and velocity gain k_v scale with the vehicle.

Runs the ROV position task (scenarios/rov_position_blf.toml: Table 2's gains and e_x(0)) on a
parameter set with its own nominal model (``nominal = <set>``), for several Γ (all three laws),
in-process, and prints per run: the ringing of τ (the spectrum's largest peak above 0.5 Hz and
the largest |high-passed τ|, over every axis, in the windows 0.5-5 s and 5-10 s, by
``l1fmu.analysis.spectrum.ringing``), the σ̂-adaptation mode that the error loop
``μ ë_v + k_v ė_v + Γ e_v = 0`` predicts on the heaviest axis (``f = √(Γ/μ)/2π``,
``ζ = k_v/(2√(Γ μ))``, ``μ = M_nom/ω̄``), the largest barrier usage, and |η − r| at the end.

    python benchmarks/gain_scaling.py [--sets minerva rexrov] [--gammas 5e3 5e4 5e5] [--stop 10]
    python benchmarks/gain_scaling.py --sets bluerov2_heavy --scale-kv

``--scale-kv`` sets k_v per axis to Table 2's 850 times M_nom/M_nom(Minerva) (the same
k_v/μ, i.e. the same velocity-loop bandwidth, as Table 2 on Minerva).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from l1fmu.analysis.spectrum import ringing
from l1fmu.components.vehicles import nominal_model
from l1fmu.cosim.scenario import parse_scenario
from l1fmu.runner import simulate

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
CUTOFF_HZ = 0.5     # the position loop's own dynamics are near 0.16 Hz (double pole at -1 rad/s)


def run(parameter_set: str, gamma: float, stop: float, scale_kv: bool) -> dict:
    data = tomllib.loads((ROOT / "scenarios" / "rov_position_blf.toml").read_text())
    data["experiment"]["stop"] = stop
    data["metrics"] = []
    data["record"] = {"variables": ["ref.r", "rov.eta", "ctrl.tau", "ctrl.barrier_usage_x",
                                    "ctrl.barrier_usage_v"]}
    data["components"]["rov"]["parameters"]["parameter_set"] = parameter_set
    ctrl = data["components"]["ctrl"]["parameters"]
    ctrl["nominal"] = parameter_set
    ctrl["on_violation"] = "continue"
    for law in ("gamma_theta", "gamma_sigma"):
        ctrl[law] = gamma
    ctrl["blf_6dof"]["gamma_mu"] = gamma
    m_nom = nominal_model(parameter_set)[0]
    k_v = np.array(ctrl["blf_6dof"]["k_v"])
    if scale_kv:
        k_v = k_v * m_nom / nominal_model("minerva")[0]
        ctrl["blf_6dof"]["k_v"] = k_v.tolist()
    mu = m_nom / ctrl["blf_6dof"]["omega_bar"]
    res = simulate(parse_scenario(data))
    t = res.time
    out = {"set": parameter_set, "gamma": gamma}
    for label, window in (("early", (0.5, 5.0)), ("late", (5.0, stop))):
        rings = [ringing(t, res[f"ctrl.tau[{i}]"], window, cutoff=CUTOFF_HZ) for i in range(1, 7)]
        worst = max(rings, key=lambda r: r.amplitude)
        out[label] = (worst.frequency, worst.amplitude)
    heavy = int(np.argmax(mu))
    out["mode_hz"] = math.sqrt(gamma / mu[heavy]) / (2 * math.pi)
    out["zeta"] = k_v[heavy] / (2 * math.sqrt(gamma * mu[heavy]))
    out["usage"] = max(float(np.max(res[f"ctrl.barrier_usage_{w}[{i}]"]))
                       for w in "xv" for i in range(1, 7))
    out["end_error"] = max(abs(res[f"rov.eta[{i}]"][-1] - res[f"ref.r[{i}]"][-1])
                           for i in range(1, 7))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", nargs="+", default=["minerva", "rexrov"])
    parser.add_argument("--gammas", nargs="+", type=float, default=[5e3, 5e4, 5e5])
    parser.add_argument("--stop", type=float, default=10.0)
    parser.add_argument("--scale-kv", action="store_true")
    args = parser.parse_args()
    print("| set | Γ | predicted mode Hz / ζ | ringing 0.5-5 s: Hz, max |τ_hp| | ringing 5-10 s: "
          "Hz, max |τ_hp| | max barrier usage | max |η − r| at the end |")
    print("|---|---|---|---|---|---|---|")
    for name in args.sets:
        for gamma in args.gammas:
            r = run(name, gamma, args.stop, args.scale_kv)
            print(f"| {name} | {gamma:g} | {r['mode_hz']:.3g} / {r['zeta']:.2g} | "
                  f"{r['early'][0]:.3g}, {r['early'][1]:.4g} | {r['late'][0]:.3g}, "
                  f"{r['late'][1]:.4g} | {r['usage']:.3g} | {r['end_error']:.3g} |", flush=True)


if __name__ == "__main__":
    main()
