"""What the two controllers share: the nominal-model declarations, and how a scenario's
parameter table becomes the parameters of one controller type.

Both controllers (``l1_*`` and ``blf_*``) use one vocabulary: a quantity they share has the
same name, unit and meaning in both (``A_m``, ``K_p``, ``M_nom``, ``D_nom``, ``gamma_theta``,
``gamma_sigma``, ``theta_max``, ``sigma_max``, ``proj_eps``, ``theta0``, ``sigma0``,
``regressor``, ``task``, ``rk4_step``). What only one of them has goes into a sub-table named by
its type, which applies only when that type is chosen::

    [components.ctrl.parameters]
    nominal = "rexrov"
    A_m = [-2.0, -2.0, -2.0, -2.0, -2.0, -2.0]
    [components.ctrl.parameters.blf_6dof]
    k_v = [850.0, 850.0, 850.0, 850.0, 850.0, 850.0]
    [components.ctrl.parameters.l1_6dof]
    filter_tau = [0.0025, 0.005, 0.005, 0.0025, 0.0014, 0.002]

so that changing ``type`` swaps the controller (a shared entry wins over a sub-table's entry of
the same name). ``nominal = "<parameter set>"`` sets ``M_nom`` and ``D_nom`` by the rule of
``l1fmu.components.vehicles.nominal_model``; vectors given explicitly override it.
"""

from __future__ import annotations

from typing import Any

from .base import Variable
from .units import DAMPING, INERTIA
from .vehicles import PARAMETER_SETS, nominal_model

_MINERVA = nominal_model("minerva")

NOMINAL_MASS = Variable(
    "M_nom", "parameter", INERTIA, tuple(_MINERVA[0]), (6,),
    min=1e-9, description="Nominal diagonal inertia (default: Minerva's, diag(M_RB) + 0.7 "
                          "diag(M_A)); set by nominal = <parameter set> in a scenario")
NOMINAL_DAMPING = Variable(
    "D_nom", "parameter", DAMPING,
    tuple(_MINERVA[1]), (6,),
    description="Nominal diagonal linear damping (default: Minerva's, 0.7 D_L); set by "
                "nominal = <parameter set> in a scenario")

SWAPS = {"l1_6dof": "blf_6dof", "blf_6dof": "l1_6dof", "l1_1dof": "blf_1dof",
         "blf_1dof": "l1_1dof"}
"""Each controller type and the one that replaces it by a change of ``type``."""

NOMINAL = "nominal"
"""The scenario key that names a parameter set for the nominal model (6-DOF controllers)."""

KeyPath = tuple


def scenario_parameters(type_name: str, table: dict[str, Any], others: bool = True
                        ) -> tuple[dict[str, Any], dict[str, KeyPath], list[tuple[KeyPath, str]]]:
    """The parameters that a scenario's table gives a component of type ``type_name``.

    Entries of the sub-table named ``type_name`` apply, then the shared entries (so a shared
    entry wins over the sub-table's: that is where sweeps and ``l1fmu report`` put the values
    they vary); a sub-table named by another controller type is checked against that type and
    left out; ``nominal`` becomes ``M_nom`` and ``D_nom`` (unless given), set first so that
    elements given explicitly override it; a shared entry that only the other controller
    knows is a problem with a hint.

    Parameters
    ----------
    type_name : str
        A registered component type.
    table : dict
        The ``[components.NAME.parameters]`` table as parsed.
    others : bool
        Check the sub-tables of other types too, as that type would take the table (each
        problem of a value in such a sub-table is reported).

    Returns
    -------
    parameters : dict
        Flat parameters by name, for ``Component.parameter_problems``.
    places : dict
        Per parameter name, its key path inside the table (``("blf_6dof", "k_v")``).
    problems : list of (tuple, str)
        Key path inside the table and message of each problem found here.
    """
    from . import get, names

    cls = get(type_name)
    known = names()
    shared = {k: v for k, v in table.items() if not isinstance(v, dict)}
    params: dict[str, Any] = {}
    places: dict[str, KeyPath] = {}
    problems: list[tuple[KeyPath, str]] = []
    for key, value in table.items():
        if not isinstance(value, dict):
            continue
        if key not in known:
            problems.append(((key,), f"a sub-table of parameters must be named by a component "
                                     f"type (it applies only to that type), not '{key}'"))
        elif key != type_name and others:
            flat, where, found = scenario_parameters(key, table, others=False)
            found += [(where.get(name, ()), message)
                      for name, message in get(key)().parameter_problems(flat)]
            problems += [(place, f"{key}: {message}") for place, message in found
                         if place[:1] == (key,)]
    own = table.get(type_name)
    for key, value in (own.items() if isinstance(own, dict) else ()):
        params[key], places[key] = value, (type_name, key)
    sibling = SWAPS.get(type_name)
    for key, value in shared.items():
        if key != NOMINAL and sibling is not None and not _knows(cls, key) \
                and _knows(get(sibling), key):
            problems.append(((key,), (
                f"'{key}' is a parameter of {sibling}, not of {type_name}: put it in "
                f"[...parameters.{sibling}] so that it applies only to {sibling}")))
            continue
        params.pop(key, None)    # a shared entry is applied last: it wins
        params[key], places[key] = value, (key,)
    if NOMINAL in params:
        at = places.pop(NOMINAL)
        choice = params.pop(NOMINAL)
        if not (_knows(cls, NOMINAL_MASS.name) and getattr(cls, "n", 0) == 6):
            problems.append((at, f"'{NOMINAL}' names a ROV parameter set: only 6-DOF "
                                    f"controllers take it, not {type_name}"))
        elif choice not in PARAMETER_SETS:
            problems.append((at, f"'{NOMINAL}' = {choice!r} is not one of "
                                    f"{', '.join(PARAMETER_SETS)}"))
        else:  # first, so that elements given explicitly (M_nom[3]) override
            derived = {var.name: value.tolist() for var, value in
                       zip((NOMINAL_MASS, NOMINAL_DAMPING), nominal_model(choice))
                       if var.name not in params}
            params = {**derived, **params}
            places.update({name: at for name in derived})
    return params, places, problems


def _knows(cls, name: str) -> bool:
    try:
        cls.resolve(name)
    except KeyError:
        return False
    return True
