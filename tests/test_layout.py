"""Kernel blocks from the declared variables (``_Layout.span``): each kernel names the variables
it reads or writes as one view, in its order; the Python side takes the view's offset from the
declaration and refuses a declaration that would scramble it."""

from __future__ import annotations

import numpy as np
import pytest

from l1fmu import components
from l1fmu.components.base import Component, Variable

BLOCKS = {
    "rov": ("rov", [("tau", "tau_d"), ("eta", "nu", "eta_dot")]),
    "single_link": ("single_link", [("tau", "tau_d"), ("eta", "nu", "theta_true", "sigma_true")]),
    "l1_1dof": ("l1", [("eta", "nu", "r"), ("tau", "x_hat", "x_tilde", "theta_hat", "sigma_hat",
                                            "omega_hat")]),
    "l1_6dof": ("l1", [("eta", "nu", "r"), ("tau", "x_hat", "x_tilde", "theta_hat", "sigma_hat",
                                            "omega_hat", "nu_ref")]),
    "blf_6dof": ("l1_blf", [("eta", "nu", "r"), ("tau", "e_x", "e_v", "barrier_usage_x",
                                                "barrier_usage_v", "theta_hat", "sigma_hat",
                                                "mu_hat", "x_ref", "v_ref", "v_d", "u_ad",
                                                "v_d_dot", "position_error_coefficient", "V_blf",
                                                "violation", "violation_time", "violation_bound",
                                                "violation_error", "violation_limit")]),
}


class _Toy(Component):
    type_name = "toy"
    VARIABLES = (Variable("a", "output", "", 0.0, (2,)), Variable("b", "output", "", 0.0),
                 Variable("flag", "parameter", start=False, type="Boolean"),
                 Variable("c", "output", "", 0.0, (3,)))


def test_span_is_the_declared_block_and_lists_every_problem():
    layout = _Toy._get_layout()
    assert layout.span(("a", "b"), 3) == slice(0, 3)
    assert layout.span(("b", "c"), 4) == slice(2, 6)        # a non-Real variable takes no room
    with pytest.raises(TypeError) as err:
        layout.span(("b", "a", "c"), 6)
    assert "'a' does not follow directly" in str(err.value)
    assert "'c' does not follow directly" in str(err.value)
    with pytest.raises(TypeError, match="hold 3 values, the kernel expects 4"):
        layout.span(("a", "b"), 4)
    with pytest.raises(TypeError, match="'flag' is not a Real variable"):
        layout.span(("b", "flag"), 1)


def _swapped(cls: type[Component], first: str, second: str) -> type[Component]:
    """``cls`` with the declarations of ``first`` and ``second`` exchanged."""
    variables = list(cls.VARIABLES)
    names = [v.name for v in variables]
    i, j = names.index(first), names.index(second)
    variables[i], variables[j] = variables[j], variables[i]
    return type(f"Swapped{cls.__name__}", (cls,), {"VARIABLES": tuple(variables)})


@pytest.mark.parametrize("name", list(BLOCKS))
def test_the_kernels_read_and_write_their_declared_blocks(name):
    """The kernel's blocks are what the class declares (this list is written from the kernels'
    code, apart from it), and a declaration with two of a block's variables exchanged is
    refused before a step instead of scrambling them."""
    module_name, blocks = BLOCKS[name]
    cls = components.get(name)
    module = __import__(f"l1fmu.components.{module_name}", fromlist=["INPUTS", "OUTPUTS"])
    declared = {module.INPUTS, module.OUTPUTS, module.OUTPUTS[:-1]}
    assert all(block in declared for block in blocks)
    c = cls()
    c.initialize(0.0)
    for block in blocks:
        sl = [c._layout.slices[n] for n in block]
        assert all(a.stop == b.start for a, b in zip(sl, sl[1:]))
        bad = _swapped(cls, block[-2], block[-1])
        with pytest.raises(TypeError, match="must be declared in this order"):
            bad().initialize(0.0)


def test_the_blf_reports_its_errors_by_name_and_refuses_them_exchanged():
    """The kernel writes e_x then e_v; declared so, each output holds its own error (e_x(0) is
    e_x0, e_v(0) is not); declared the other way round, construction is refused."""
    cls = components.get("blf_6dof")
    good = cls(e_x0=[0.5, 0.5, 0.4, 0.0, 0.36, 0.4], dv0=[0.1] * 6)
    good.initialize(0.0)
    e_x, e_v = good.v("e_x").copy(), good.v("e_v").copy()
    assert not np.allclose(e_x, e_v)
    np.testing.assert_allclose(e_x, [0.5, 0.5, 0.4, 0.0, 0.36, 0.4], atol=1e-15)
    bad = _swapped(cls, "e_x", "e_v")
    with pytest.raises(TypeError, match="'e_v' does not follow directly"):
        bad(e_x0=[0.5] * 6)
