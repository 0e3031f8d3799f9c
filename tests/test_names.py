"""The one parser of structured names reads back what ``Variable.element_names`` writes."""

import pytest

from l1fmu import components
from l1fmu.names import split_element


@pytest.mark.parametrize("name", components.names())
def test_every_element_name_of_every_component_splits_into_its_base_and_indices(name):
    for var in components.get(name).VARIABLES:
        names = var.element_names()
        if not var.shape:
            assert names == [var.name] and split_element(var.name) is None
            continue
        split = [split_element(n) for n in names]
        assert {base for base, _ in split} == {var.name}
        indices = [ix for _, ix in split]
        expected = ([(i + 1,) for i in range(var.shape[0])] if len(var.shape) == 1 else
                    [(i + 1, j + 1) for i in range(var.shape[0]) for j in range(var.shape[1])])
        assert indices == expected  # 1-based, row-major


def test_names_that_are_no_elements():
    assert split_element("tau") is None
    assert split_element("tau[]") is None
    assert split_element("tau[a]") is None
    assert split_element("tau[1,2,3]") is None
    assert split_element("der(x)[2]") == ("der(x)", (2,))  # any base, as FMI allows
