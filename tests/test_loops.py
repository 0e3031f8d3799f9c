"""Algebraic loops: feedthrough comes from each FMU's ModelStructure dependencies.

Two instances of tests/fixtures/init_order/feedthrough.c (``y = gain u + offset`` with
``dependencies="1"``, ``z = u`` of the last communication point with ``dependencies=""``):

* ``a.y -> b.u, b.y -> a.u`` is a loop of direct feedthrough: a scenario error under
  Gauss-Seidel (exit 2, the loop named), and under Jacobi a run with one step of delay on each
  connection, checked against that recurrence;
* ``a.y -> b.u, b.z -> a.u`` goes through a held output: no loop, it runs under Gauss-Seidel,
  checked against its recurrence; without declared dependencies it is a loop again, and the
  message says to declare them.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from c_fixtures import build_feedthrough
from l1fmu.cosim.fmu import FmuSlave
from l1fmu.cosim.master import Master
from l1fmu.cosim.ordering import AlgebraicLoop, Connection
from l1fmu.cosim.scenario import parse_scenario
from l1fmu.cosim.scenario_toml import to_toml
from l1fmu.errors import ScenarioError
from l1fmu.runner import simulate

L1FMU = Path(sys.executable).with_name("l1fmu")
GA, CA = 0.5, 1.0       # a: y = 0.5 u + 1
GB, CB = -2.0, 0.25     # b: y = -2 u + 0.25
H, N = 0.1, 12


@pytest.fixture(scope="module")
def feedthrough(tmp_path_factory) -> Path:
    return build_feedthrough(tmp_path_factory.mktemp("feedthrough"))


@pytest.fixture(scope="module")
def undeclared(tmp_path_factory) -> Path:
    return build_feedthrough(tmp_path_factory.mktemp("undeclared"), declare_dependencies=False)


def pair(fmu: Path, back: str, kind: str = "gauss-seidel") -> dict:
    """a and b in a loop: a.y -> b.u and b.<back> -> a.u."""
    return {
        "title": "two feedthrough blocks",
        "connections": ["a.y -> b.u", f"b.{back} -> a.u"],
        "experiment": {"start": 0.0, "stop": N * H, "step": H},
        "algorithm": {"kind": kind},
        "components": {"a": {"fmu": str(fmu), "parameters": {"gain": GA, "offset": CA}},
                       "b": {"fmu": str(fmu), "parameters": {"gain": GB, "offset": CB}}},
    }


def test_a_feedthrough_loop_is_a_scenario_error_that_names_it(feedthrough, tmp_path):
    path = tmp_path / "loop.toml"
    path.write_text(to_toml(pair(feedthrough, "y")))
    proc = subprocess.run([str(L1FMU), "run", str(path), "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "connections (line 2): algebraic loop: a.y -> b.u (which b.y depends on), " \
           "b.y -> a.u (which a.y depends on)" in proc.stderr
    assert 'kind = "jacobi"' in proc.stderr
    assert not (tmp_path / "out" / "results.csv").exists()


def test_the_same_loop_runs_under_jacobi_with_one_step_of_delay(feedthrough):
    """Each output after a step is its block's function of the other's output before it:
    y_a[k+1] = GA y_b[k] + CA, y_b[k+1] = GB y_a[k] + CB; z holds the input of the step."""
    res = simulate(parse_scenario(pair(feedthrough, "y", "jacobi")), "fmi")
    ya, yb, za, zb = (res[n] for n in ("a.y", "b.y", "a.z", "b.z"))
    # at the start b left initialisation last, with a's output after a left: b.y = GB a.y + CB
    assert yb[0] == pytest.approx(GB * ya[0] + CB, abs=1e-15)
    assert zb[0] == ya[0]
    expect_a, expect_b = [ya[0]], [yb[0]]
    for _ in range(N):
        expect_a, expect_b = (expect_a + [GA * expect_b[-1] + CA],
                              expect_b + [GB * expect_a[-1] + CB])
    np.testing.assert_allclose(ya, expect_a, rtol=0, atol=1e-12)
    np.testing.assert_allclose(yb, expect_b, rtol=0, atol=1e-12)
    np.testing.assert_allclose(za[1:], yb[:-1], rtol=0, atol=0)
    np.testing.assert_allclose(zb[1:], ya[:-1], rtol=0, atol=0)
    assert np.ptp(ya) > 1.0   # GA GB = -1: the loop keeps oscillating, nothing is trivially flat


def test_a_loop_through_a_held_output_runs_under_gauss_seidel(feedthrough):
    """a.y -> b.u, b.z -> a.u: b's z is u of the last communication point, so in Gauss-Seidel
    order (a, b) z_b[k+1] = y_a[k+1] = GA z_b[k] + CA, a geometric approach to CA / (1 - GA)."""
    res = simulate(parse_scenario(pair(feedthrough, "z")), "fmi")
    ya, zb = res["a.y"], res["b.z"]
    expect = [zb[0]]
    for _ in range(N):
        expect.append(GA * expect[-1] + CA)
    np.testing.assert_allclose(zb, expect, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ya[1:], zb[1:], rtol=0, atol=0)
    assert zb[-1] == pytest.approx(CA / (1 - GA), abs=1e-3)


def test_undeclared_dependencies_make_it_a_loop_and_the_message_says_to_declare_them(undeclared):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(pair(undeclared, "z"))
    text = str(info.value)
    assert "a.y -> b.u (which b.z depends on), b.z -> a.u (which a.y depends on)" in text
    assert "a.y, b.z declare no dependencies" in text or "b.z, a.y declare no dependencies" in text
    assert 'dependencies=""' in text


def test_the_master_refuses_a_loop_given_to_it_directly(feedthrough):
    """The same check without a scenario file: Master itself raises AlgebraicLoop."""
    a, b = FmuSlave("a", feedthrough), FmuSlave("b", feedthrough)
    try:
        loop = [Connection(0, 1, 1, 0), Connection(1, 1, 0, 0)]
        with pytest.raises(AlgebraicLoop) as info:
            Master([a, b], loop, 0.0, 1.0, 0.1)
        assert info.value.loop == loop
        Master([a, b], loop, 0.0, 1.0, 0.1, algorithm="jacobi")   # accepted
    finally:
        a.close()
        b.close()


def test_gauss_seidel_steps_a_feedthrough_block_after_its_source(feedthrough, tmp_path):
    """A proportional controller made of the feedthrough block, listed before the plant it
    reads: the master steps the plant first, so the command at every communication point is
    the block's function of the angle at that same point (listed order would make it one step
    late)."""
    from c_fixtures import build_late_init_plant

    plant = build_late_init_plant(tmp_path)
    data = {
        "connections": ["plant.angle -> p.u", "p.y -> plant.torque"],
        "experiment": {"start": 0.0, "stop": 1.0, "step": 0.01},
        "components": {"p": {"fmu": str(feedthrough), "parameters": {"gain": -4.0, "offset": 1.0}},
                       "plant": {"fmu": str(plant), "parameters": {"angle0": 0.3}}},
    }
    res = simulate(parse_scenario(data), "fmi")
    angle, command = res["plant.angle"], res["p.y"]
    np.testing.assert_allclose(command, -4.0 * angle + 1.0, rtol=0, atol=1e-15)
    assert np.ptp(angle) > 0.03   # it moves: the invariant is not one of constants
