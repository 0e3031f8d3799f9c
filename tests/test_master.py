"""The master's algorithm on mock slaves with known discrete solutions, and on real components."""

from __future__ import annotations

import signal

import numpy as np
import pytest

from l1fmu.cosim.assembly import build_master
from l1fmu.cosim.master import Event, Master, event_step
from l1fmu.cosim.ordering import Connection, Dependencies, dependency_order
from l1fmu.cosim.recording import Recording
from l1fmu.cosim.scenario import parse_scenario
from l1fmu.cosim.slave import Port, Slave
from l1fmu.errors import SlaveError
from l1fmu.cosim.master import SimulationFailed
from l1fmu.interrupts import Interrupted


class Mock(Slave):
    """A scalar block: ``mode="integrator"`` (y = x, x' = u, exact) or ``"gain"`` (y = g u,
    held)."""

    def __init__(self, name, mode, gain=1.0, x0=0.0, fail_at=None):
        self.name, self.mode, self.gain, self.x0, self.fail_at = name, mode, gain, x0, fail_at
        self.ports = {"u": Port("u", 0, "Real", "input", "continuous", "", 0.0),
                      "y": Port("y", 1, "Real", "output", "continuous", "", 0.0)}
        self.groups = {}
        self.vals = np.zeros(2)
        self.steps: list[tuple[float, float]] = []
        self.closed = 0

    def dependencies(self):
        """y is a state or held over the step; the gain's y at the start follows u."""
        return Dependencies({1: frozenset()}, {1: frozenset({0} if self.mode == "gain" else ())})

    def set_start(self, values):
        pass

    def enter_initialization(self, t0, stop):
        self.vals[1] = self.x0 if self.mode == "integrator" else 0.0

    def exit_initialization(self):
        self._out()

    def _out(self):
        if self.mode == "gain":
            self.vals[1] = self.gain * self.vals[0]

    def set_real(self, vrs, values):
        self.vals[vrs] = values
        if len(self.steps) == 0:
            self._out()

    def get_real(self, vrs):
        return self.vals[vrs].copy()

    def do_step(self, t, h):
        if self.fail_at is not None and t >= self.fail_at - 1e-12:
            raise SlaveError(self.name, "doStep", t, "Error", "deliberate")
        self.steps.append((t, h))
        if self.mode == "integrator":
            self.vals[1] += h * self.vals[0]
        else:
            self._out()

    def close(self):
        self.closed += 1


def _loop(algorithm, a=2.0, h=0.1, n=20, fail_at=None):
    plant = Mock("plant", "integrator", x0=1.0, fail_at=fail_at)
    ctrl = Mock("ctrl", "gain", gain=-a)
    conns = [Connection(0, 1, 1, 0), Connection(1, 1, 0, 0)]
    rec = Recording({0: np.array([1]), 1: np.array([1])}, ["plant.y", "ctrl.y"])
    master = Master([plant, ctrl], conns, 0.0, n * h, h, algorithm, recording=rec)
    return master, plant, ctrl


def test_gauss_seidel_matches_its_discrete_solution():
    a, h, n = 2.0, 0.1, 20
    master, plant, _ = _loop("gauss-seidel", a, h, n)
    res = master.run()
    expected = (1 - a * h) ** np.arange(n + 1)
    np.testing.assert_allclose(res["plant.y"], expected, rtol=0, atol=1e-14)
    assert plant.closed == 1


def test_jacobi_matches_its_discrete_solution():
    a, h, n = 2.0, 0.1, 20
    master, _, _ = _loop("jacobi", a, h, n)
    res = master.run()
    x = [1.0, 1.0 - a * h]
    for _ in range(n - 1):
        x.append(x[-1] - a * h * x[-2])
    np.testing.assert_allclose(res["plant.y"], x, rtol=0, atol=1e-14)
    assert not np.allclose(res["plant.y"], (1 - a * h) ** np.arange(n + 1))


def test_dependency_order_puts_sources_first_and_breaks_cycles_by_listing():
    # 0 plant <-> 1 ctrl, 2 reference -> ctrl, 3 disturbance -> plant
    conns = [Connection(0, 0, 1, 0), Connection(1, 0, 0, 0), Connection(2, 0, 1, 1),
             Connection(3, 0, 0, 1)]
    assert dependency_order(4, conns) == [2, 3, 0, 1]
    assert dependency_order(3, [Connection(0, 0, 1, 0), Connection(1, 0, 2, 0)]) == [0, 1, 2]
    assert dependency_order(2, [Connection(1, 0, 0, 0)]) == [1, 0]


def test_multi_rate_steps_on_multiples_with_long_steps():
    fast = Mock("fast", "integrator")
    slow = Mock("slow", "gain")
    master = Master([fast, slow], [Connection(0, 1, 1, 0)], 0.0, 1.2, 0.1,
                    step_multiples=[1, 4])
    master.run()
    assert len(fast.steps) == 12
    assert [t for t, _ in slow.steps] == pytest.approx([0.0, 0.4, 0.8])
    assert all(h == pytest.approx(0.4) for _, h in slow.steps)


class Clock(Mock):
    """Outputs its own time: shows when the master publishes a slave's outputs."""

    def do_step(self, t, h):
        self.steps.append((t, h))
        self.vals[1] = t + h


@pytest.mark.parametrize("algorithm", ["gauss-seidel", "jacobi"])
def test_slow_outputs_are_published_when_the_master_reaches_their_time(algorithm):
    slow = Clock("slow", "clock")
    fast = Mock("fast", "integrator")
    rec = Recording({1: np.array([1])}, ["fast.y"])
    res = Master([slow, fast], [Connection(0, 1, 1, 0)], 0.0, 1.2, 0.1, algorithm,
                 step_multiples=[4, 1], recording=rec).run()
    # fast integrates the slow clock's published value. Jacobi: the value at t_k, so 0 on
    # steps 0-3, 0.4 on 4-7, 0.8 on 8-11. Gauss-Seidel (slow first): the value at t_{k+1} once
    # the slow clock has reached it, so one step earlier; never a value from beyond t_{k+1}.
    increments = np.diff(res["fast.y"]) / 0.1
    expected = [0] * 4 + [0.4] * 4 + [0.8] * 4
    if algorithm == "gauss-seidel":
        expected = [0] * 3 + [0.4] * 4 + [0.8] * 4 + [1.2]
    np.testing.assert_allclose(increments, expected, atol=1e-12)


def test_time_is_an_integer_step_counter():
    fast = Mock("fast", "integrator")
    Master([fast], [], 0.0, 1000 * 0.001, 0.001).run()
    assert fast.steps[-1][0] == 0.0 + 999 * 0.001


def test_events_apply_at_the_first_grid_point_at_or_after_their_time():
    assert event_step(0.35, 0.0, 0.1) == 4
    assert event_step(0.3, 0.0, 0.1) == 3
    plant = Mock("plant", "integrator")
    ev = [Event(4, 0, (0,), "override", (1.0,), True), Event(7, 0, (0,), "bias", (2.0,), True),
          Event(9, 0, (0,), "reset", (0.0,), True)]
    rec = Recording({0: np.array([1])}, ["plant.y"])
    res = Master([plant], [], 0.0, 1.2, 0.1, events=ev, recording=rec).run()
    # u = 0 on steps 0-3, 1 on 4-6, 1 + 2 on 7-8, back to 0 (reset) from 9 on
    increments = np.diff(res["plant.y"]) / 0.1
    np.testing.assert_allclose(increments, [0, 0, 0, 0, 1, 1, 1, 3, 3, 0, 0, 0], atol=1e-12)


def test_failure_keeps_results_and_closes_every_slave():
    master, plant, ctrl = _loop("gauss-seidel", fail_at=0.5)
    with pytest.raises(SimulationFailed) as info:
        master.run()
    err = info.value
    assert err.error.component == "plant" and err.error.call == "doStep"
    assert err.error.time == pytest.approx(0.5)
    assert len(err.result.time) == 6 and err.result.time[-1] == pytest.approx(0.5)
    assert not np.isnan(err.result.data).any()
    assert plant.closed == 1 and ctrl.closed == 1


def _signal_scenario(algorithm="gauss-seidel"):
    return parse_scenario({
        "experiment": {"start": 0.0, "stop": 2.0, "step": 0.01},
        "algorithm": {"kind": algorithm},
        "components": {
            "ref": {"type": "reference_1", "parameters": {"amplitude": 1.0, "frequency": 3.0}},
            "dist": {"type": "disturbance_1",
                     "parameters": {"amplitudes": [[0.5, 0.0, 0.0]], "frequencies": [[2.0, 0, 0]]}},
        },
    })


def test_runs_are_deterministic_and_sources_exact_on_the_grid():
    a = build_master(_signal_scenario()).run()
    b = build_master(_signal_scenario()).run()
    assert np.array_equal(a.data, b.data) and np.array_equal(a.time, b.time)
    np.testing.assert_allclose(a["ref.r[1]"], np.sin(3.0 * a.time), atol=1e-15)
    np.testing.assert_allclose(a["dist.tau_d[1]"], 0.5 * np.sin(2.0 * a.time), atol=1e-15)


def test_decimated_recording_is_the_full_recording_subsampled():
    import dataclasses

    full = build_master(_signal_scenario()).run()
    decimated_scenario = dataclasses.replace(_signal_scenario(), decimation=3)
    decimated = build_master(decimated_scenario).run()
    assert np.array_equal(decimated.data, full.data[::3])
    assert np.array_equal(decimated.time, full.time[::3])


def test_ctrl_c_keeps_the_results_and_closes_every_slave():
    class Interrupting(Mock):
        def do_step(self, t, h):
            if t >= 0.3 - 1e-12:
                raise KeyboardInterrupt
            super().do_step(t, h)

    plant = Interrupting("plant", "integrator", x0=1.0)
    rec = Recording({0: np.array([1])}, ["plant.y"])
    with pytest.raises(Interrupted) as info:  # Python's default handler: an interrupt by SIGINT
        Master([plant], [], 0.0, 1.0, 0.1, recording=rec).run()
    assert (info.value.signum, info.value.exit_code) == (signal.SIGINT, 130)
    assert info.value.t == pytest.approx(0.3)
    assert info.value.result.time[-1] == pytest.approx(0.3) and len(info.value.result.time) == 4
    assert plant.closed == 1


def test_in_process_slaves_reset_for_another_run_give_the_bits_of_new_ones():
    """``Slave.terminate`` and ``reset`` (what a pool of reused slaves relies on): a used
    in-process slave refuses a second run's fixed parameters until it is reset; after the reset
    the run is a new slave's, bit for bit, although an event of the first run changed a
    tunable parameter (``dist.bias[1]``) that the scenario does not set."""
    from test_steploop import disturbed_scenario

    from l1fmu.cosim.assembly import create_slave

    data = disturbed_scenario("gauss-seidel", stop=0.6)
    data["events"] = [{"time": 0.3, "variable": "dist.bias[1]", "action": "override",
                       "value": 50.0}]
    scenario = parse_scenario(data)
    kept: dict = {}

    def reused(spec, fmus):
        return kept.setdefault(spec.name, create_slave(spec, fmus))

    fresh = build_master(scenario).run()
    first = build_master(scenario, slave_factory=reused).run()
    assert first["dist.tau_d[1]"][-1] - fresh["dist.tau_d[1]"][0] > 40.0   # the bias acted
    with pytest.raises(SlaveError, match="failed in setStart at t = 0 s: ParameterError"):
        build_master(scenario, slave_factory=reused).run()
    assert all(slave.terminate() for slave in kept.values())
    for slave in kept.values():
        slave.reset()
    again = build_master(scenario, slave_factory=reused).run()
    np.testing.assert_array_equal(first.data, fresh.data)
    np.testing.assert_array_equal(again.data, fresh.data)
