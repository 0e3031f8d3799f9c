"""The blocks of l1fmu, by the name a scenario or ``l1fmu export`` uses for them."""

from __future__ import annotations

import sys
from importlib import import_module

from ..notice import announce_if_slow
from .base import Component, Inconsistency, ScalarVariable, Variable

_REGISTRY = {
    "rov": ("rov", "RovPlant"),
    "single_link": ("single_link", "SingleLinkPlant"),
    "l1_1dof": ("l1", "L1Controller1"),
    "l1_6dof": ("l1", "L1Controller6"),
    "blf_1dof": ("l1_blf", "BlfController1"),
    "blf_6dof": ("l1_blf", "BlfController6"),
    "reference_1": ("signals", "Reference1"),
    "reference_6": ("signals", "Reference6"),
    "disturbance_1": ("signals", "Disturbance1"),
    "disturbance_6": ("signals", "Disturbance6"),
}


def names() -> list[str]:
    """Names of every registered component type."""
    return list(_REGISTRY)


def get(name: str) -> type[Component]:
    """Component class registered under ``name``; raises ``KeyError`` with the known names."""
    try:
        module, cls = _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown component type '{name}' (known: {', '.join(_REGISTRY)})") from None
    path = f"{__name__}.{module}"
    if path not in sys.modules:
        with announce_if_slow(f"compiling the kernels of {name} (numba, once per copy of this "
                              "code: later runs load them from its cache) ..."):
            import_module(path)
    return getattr(sys.modules[path], cls)


def create(name: str, **parameters: object) -> Component:
    """Instantiate the component type ``name`` with the given parameters."""
    return get(name)(**parameters)


__all__ = ["Component", "Inconsistency", "ScalarVariable", "Variable", "create", "get", "names"]
