"""What a sweep runs: ``--vary`` specifications, the run plan, run ids, and applying a run's
values to a scenario.

A variation is ``NAME=SPEC``. ``NAME`` is ``component.parameter`` of the scenario, a base name
(``ctrl.gamma_theta``, ``ctrl.k_v`` sets every element) or an element (``ctrl.k_v[1]``,
``ref.step_values[2,3]``). ``SPEC`` is one of

* a grid: ``5e3,5e4,5e5`` (numbers; for Boolean and String parameters ``true,false`` or
  ``nu_inf,norm``), ``linspace(a,b,n)`` or ``geomspace(a,b,n)``;
* a distribution: ``uniform(a,b)``, ``loguniform(a,b)`` (0 < a < b), ``normal(mu,sigma)``.

Planning (``plan``): grid variables form a Cartesian product (the first ``--vary`` varies
slowest). Random variables are drawn ``samples`` times per grid point; with no grid variable
that is ``samples`` runs in total. Sample ``j`` uses the same random values at every grid point
(common random numbers: grid values are compared on the same perturbed plants), and the value
of a random variable depends only on the seed, the sample index ``j`` and the variable's name
(numpy ``Generator`` seeded by ``SeedSequence(seed, spawn_key=(j, crc32(name)))``). So the draws
do not depend on the worker, on the order of the ``--vary`` options, on other variables, or on
``samples``: raising ``--samples`` keeps the earlier runs (same ids) and adds new ones.

Every run has an id: a hash of the scenario file's bytes and the run's parameter values. A
re-run with the same scenario file and values finds its earlier result by this id.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
import math
import re
import zlib
from copy import deepcopy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from collections.abc import Sequence

import numpy as np

from ..cosim.tomlpos import tomllib
from ..errors import L1fmuError, Problem, ScenarioError
from ..names import split_element

DISTRIBUTIONS = ("uniform", "loguniform", "normal")
GRID_FUNCTIONS = ("linspace", "geomspace")
_CALL = re.compile(r"^([A-Za-z_]\w*)\((.*)\)$")
_WORD = re.compile(r"^[A-Za-z_][\w.\-]*$")
_MAX_GRID = 100_000


def _is_parameter_name(name: str) -> bool:
    """Whether ``name`` is ``component.parameter``, ``...[i]`` or ``...[i,j]``."""
    component, _, variable = name.partition(".")
    element = split_element(variable)
    return component.isidentifier() and (element[0] if element else variable).isidentifier()


class VaryError(L1fmuError):
    """A ``--vary`` option that cannot be parsed.

    Attributes
    ----------
    problem : l1fmu.errors.Problem
        Where (``--vary 'TEXT'``) and what is wrong.
    """

    def __init__(self, text: str, message: str):
        self.problem = Problem(f"--vary {text!r}", message)
        super().__init__(str(self.problem))


@dataclass(frozen=True)
class Vary:
    """One varied parameter.

    Attributes
    ----------
    name : str
        ``component.parameter`` (``ctrl.k_v[1]``).
    kind : str
        ``grid``, ``uniform``, ``loguniform`` or ``normal``.
    values : tuple
        Grid values (``grid`` only).
    args : tuple of float
        Distribution parameters: ``(a, b)`` or ``(mu, sigma)``.
    text : str
        The specification as given (``ctrl.gamma_theta=5e3,5e4``).
    """

    name: str
    kind: str
    values: tuple = ()
    args: tuple[float, ...] = ()
    text: str = ""

    @property
    def component(self) -> str:
        return self.name.partition(".")[0]

    @property
    def parameter(self) -> str:
        return self.name.partition(".")[2]

    @property
    def random(self) -> bool:
        return self.kind != "grid"

    def draw(self, seed: int, sample: int) -> float:
        """The value of sample ``sample``: a function of the seed, the sample and the name only."""
        ss = np.random.SeedSequence(seed, spawn_key=(sample, zlib.crc32(self.name.encode())))
        rng = np.random.Generator(np.random.PCG64(ss))
        a, b = self.args
        if self.kind == "uniform":
            return float(rng.uniform(a, b))
        if self.kind == "loguniform":
            return float(math.exp(rng.uniform(math.log(a), math.log(b))))
        return float(rng.normal(a, b))


@dataclass(frozen=True)
class Run:
    """One run of a sweep.

    Attributes
    ----------
    index : int
        Position in the plan.
    id : str
        Hash of the scenario file and the parameter values (16 hex digits).
    parameters : dict
        Value of every varied name, in ``--vary`` order.
    """

    index: int
    id: str
    parameters: dict[str, Any] = field(hash=False)


def parse_vary(spec: str) -> Vary:
    """Parse ``NAME=SPEC`` (see the module docstring).

    Raises
    ------
    VaryError
        On bad syntax, with the offending part and what is expected.
    """
    text = spec.strip()
    name, eq, body = text.partition("=")
    name, body = name.strip(), body.strip()
    if not eq or not name or not body:
        raise VaryError(text, "expected NAME=SPEC, e.g. ctrl.gamma_theta=5e3,5e4 or "
                        "rov.added_mass_scale=uniform(0.8,1.2)")
    if not _is_parameter_name(name):
        raise VaryError(text, f"'{name}' is not component.parameter (an element is "
                        "component.parameter[i] or [i,j], e.g. ctrl.k_v[1])")
    call = _CALL.match(body)
    if call:
        func, inner = call.group(1), call.group(2)
        args = [a.strip() for a in inner.split(",")] if inner.strip() else []
        known = DISTRIBUTIONS + GRID_FUNCTIONS
        if func not in known:
            raise VaryError(text, f"unknown function '{func}' (known: {', '.join(known)}, "
                            "or a comma-separated grid)")
        parsed = [_number(a) for a in args]
        nums = [n for n in parsed if n is not None]
        if len(nums) != len(parsed):
            bad = [a for a, n in zip(args, parsed) if n is None]
            raise VaryError(text, f"{func}() takes numbers, got {', '.join(map(repr, bad))}")
        if func in GRID_FUNCTIONS:
            return Vary(name, "grid", _grid_function(text, func, nums), (), text)
        if len(nums) != 2:
            raise VaryError(text, f"{func}() takes 2 numbers, got {len(nums)}")
        a, b = (float(n) for n in nums)
        if func == "uniform" and not a < b:
            raise VaryError(text, "uniform(a,b) needs a < b")
        if func == "loguniform" and not 0 < a < b:
            raise VaryError(text, "loguniform(a,b) needs 0 < a < b")
        if func == "normal" and not b > 0:
            raise VaryError(text, "normal(mu,sigma) needs sigma > 0")
        return Vary(name, func, (), (a, b), text)
    if "(" in body or ")" in body:
        raise VaryError(text, f"'{body}' is neither a grid nor FUNCTION(args) "
                        f"(known: {', '.join(DISTRIBUTIONS + GRID_FUNCTIONS)})")
    items = [item.strip() for item in body.split(",")]
    values: list[Any] = []
    for item in items:
        num = _number(item)
        if num is not None:
            values.append(num)
        elif item.lower() in ("true", "false"):
            values.append(item.lower() == "true")
        elif _WORD.match(item):
            values.append(item)
        else:
            raise VaryError(text, f"grid value {item!r} is not a number, true/false or a word")
    if len(set(map(repr, values))) != len(values):
        raise VaryError(text, "a grid value is repeated")
    return Vary(name, "grid", tuple(values), (), text)


def _number(text: str) -> float | int | None:
    value: float | int
    try:
        value = int(text)
    except ValueError:
        try:
            value = float(text)
        except ValueError:
            return None
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _grid_function(text: str, func: str, nums: list) -> tuple:
    if len(nums) != 3 or not float(nums[2]).is_integer() or nums[2] < 1:
        raise VaryError(text, f"{func}(a,b,n) takes two numbers and a count n >= 1")
    a, b, n = float(nums[0]), float(nums[1]), int(nums[2])
    if func == "geomspace" and not (a > 0 and b > 0):
        raise VaryError(text, "geomspace(a,b,n) needs a > 0 and b > 0")
    values = np.linspace(a, b, n) if func == "linspace" else np.geomspace(a, b, n)
    return tuple(float(v) for v in values)


# ---- validation against a scenario ------------------------------------------------------
def _normalise(value: Any, vtype: str) -> Any:
    """A grid value in the parameter's type; raises ValueError."""
    if vtype == "Real":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError("expects a number")
        return float(value)
    if vtype in ("Integer", "Enumeration"):
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not float(value).is_integer():
            raise ValueError("expects an integer")
        return int(value)
    if vtype == "Boolean":
        if not isinstance(value, bool):
            raise ValueError("expects true or false")
        return value
    if not isinstance(value, str):
        raise ValueError("expects a word (String parameter)")
    return value


def _check(scenario, varies: Sequence[Vary], data: dict, text: str
           ) -> tuple[list[Vary], list[Problem]]:
    """Check every varied name (and every grid value) against the scenario. Returns the
    variations that passed, with grid values in the parameters' types, and every problem."""
    problems: list[Problem] = []
    out: list[Vary] = []
    seen: dict[tuple[str, tuple[str, ...]], str] = {}  # (component, elements) -> --vary name
    for v in varies:
        place = f"--vary {v.name}"
        if v.component not in scenario.components:
            problems.append(Problem(place, f"unknown component '{v.component}' (known: "
                                    f"{', '.join(scenario.components)})"))
            continue
        spec = scenario.components[v.component]
        try:
            ports = spec.resolve(v.parameter)
        except KeyError:
            members = spec.groups.get(_base(v.parameter))
            if members and "[" in v.parameter:
                problems.append(Problem(place, f"'{_base(v.parameter)}' has the elements "
                                        f"{members[0]} ... {members[-1]}"))
                continue
            params = sorted({_base(p.name) for p in spec.ports.values()
                             if p.causality == "parameter"})
            close = difflib.get_close_matches(_base(v.parameter), params, n=1)
            hint = f"did you mean '{close[0]}'? " if close else ""
            problems.append(Problem(place, f"component '{v.component}' has no parameter "
                                    f"'{v.parameter}' ({hint}parameters: {', '.join(params)})"))
            continue
        if any(p.causality != "parameter" for p in ports):
            problems.append(Problem(place, f"'{v.parameter}' is an {ports[0].causality}, not a "
                                    "parameter"))
            continue
        clash = [other for (comp, p), other in seen.items() if comp == v.component
                 and set(p) & {pp.name for pp in ports}]
        if clash:
            problems.append(Problem(place, f"overlaps {clash[0]} (the same element varied twice)"))
            continue
        seen[(v.component, tuple(p.name for p in ports))] = v.name
        vtype = ports[0].type
        if v.random:
            if vtype != "Real":
                problems.append(Problem(place, f"{v.kind}() needs a Real parameter; "
                                        f"'{v.parameter}' is {vtype} (give a grid)"))
                continue
            out.append(v)
            continue
        values = []
        for value in v.values:
            try:
                values.append(_normalise(value, vtype))
            except ValueError as exc:
                problems.append(Problem(place, f"value {value!r}: '{v.parameter}' ({vtype}) {exc}"))
        if len(values) != len(v.values):
            continue
        bad = False
        for value in values:
            try:
                varied_scenario(scenario, data, {v.name: value}, text)
            except ScenarioError as exc:
                for p in exc.problems:
                    problems.append(Problem(place, f"value {value!r}: {p}"))
                bad = True
        if not bad:
            out.append(Vary(v.name, "grid", tuple(values), (), v.text))
    return out, problems


def _base(name: str) -> str:
    return name.split("[", 1)[0]


def apply_parameters(data: dict, parameters: dict[str, Any]) -> dict:
    """A copy of the scenario dict with the varied values set.

    A base name replaces the scenario's value and any element entries of it; an element name
    is added after the scenario's entries, so it overrides the element the scenario gave.
    """
    data = deepcopy(data)
    comps = data.get("components", {})
    for full, value in parameters.items():
        comp, _, param = full.partition(".")
        params = comps.setdefault(comp, {}).setdefault("parameters", {})
        if "[" not in param:
            for key in [k for k in params if _base(k) == param and k != param]:
                del params[key]
        params.pop(param, None)
        params[param] = value
    return data


def varied_scenario(scenario, data: dict, parameters: dict[str, Any], text: str = ""):
    """The scenario of a run: ``scenario`` (validated from ``data``, the dict of ``text``)
    with the run's values, as ``parse_scenario`` gives it for ``apply_parameters(data,
    parameters)``; only the varied components are checked again (``with_parameters``).

    Raises
    ------
    l1fmu.errors.ScenarioError
        For each value a component refuses, as ``parse_scenario`` lists it.
    """
    from ..cosim.scenario import with_parameters

    applied = apply_parameters(data, parameters)["components"]
    varied = dict.fromkeys(name.partition(".")[0] for name in parameters)
    return with_parameters(scenario, {c: applied[c]["parameters"] for c in varied}, text)


def run_id(text: str, parameters: dict[str, Any]) -> str:
    """Stable id of a run: hash of the scenario file text and the parameter values."""
    payload = json.dumps(sorted(parameters.items()), separators=(",", ":"))
    digest = hashlib.sha256(text.encode() + b"\0" + payload.encode())
    return digest.hexdigest()[:16]


@dataclass
class Plan:
    """A validated sweep: the scenario (text, parsed dict, where it came from) and its runs."""

    source: str
    text: str
    data: dict
    base_dir: Path
    varies: list[Vary]
    runs: list[Run]
    samples: int | None
    seed: int
    scenario: Any = None  # the unvaried Scenario, validated


def make_plan(scenario: str | Path, varies: Sequence[Vary | str], samples: int | None = None,
              seed: int = 0) -> Plan:
    """Read the scenario, validate the variations and list the runs (see ``plan``)."""
    from ..cosim.scenario import load_scenario

    path = Path(scenario)
    problems: list[Problem] = []
    parsed: list[Vary] = []
    for v in varies:
        try:
            parsed.append(v if isinstance(v, Vary) else parse_vary(v))
        except VaryError as exc:
            problems.append(exc.problem)
    names = [v.name for v in parsed]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        problems.append(Problem("--vary", f"{', '.join(dupes)} given more than once"))
    rand = [v for v in parsed if v.random]
    if rand and samples is None:
        problems.append(Problem("--samples", f"random variation(s) "
                                f"{', '.join(v.name for v in rand)} need a number of samples "
                                "(--samples N)"))
    if samples is not None and (isinstance(samples, bool) or not isinstance(samples, int)
                                or samples < 1):
        problems.append(Problem("--samples", f"must be a positive integer, got {samples!r}"))
    try:
        base = load_scenario(path)
    except ScenarioError as exc:
        raise ScenarioError(exc.source, exc.problems + problems) from None
    text = path.read_text()
    data = tomllib.loads(text)
    base_dir = path.parent.resolve()
    checked, found = _check(base, [v for v in parsed if v.name not in dupes], data, text)
    if problems or found:
        raise ScenarioError(str(path), problems + found)
    grid = [v for v in checked if not v.random]
    n_grid = math.prod(len(v.values) for v in grid)
    n_samples = samples if rand and samples is not None else 1  # checked above: rand needs it
    if n_grid * n_samples > _MAX_GRID:
        raise L1fmuError(f"the sweep has {n_grid * n_samples} runs (more than {_MAX_GRID})")
    runs: list[Run] = []
    draws = [{v.name: v.draw(seed, j) for v in rand} for j in range(n_samples)] if rand else [{}]
    for combo in itertools.product(*(v.values for v in grid)):
        fixed = dict(zip((v.name for v in grid), combo))
        for drawn in draws:
            params = {v.name: fixed[v.name] if v.name in fixed else drawn[v.name]
                      for v in checked}
            runs.append(Run(len(runs), run_id(text, params), params))
    return Plan(str(path), text, data, base_dir, checked, runs, samples, seed, base)


def plan(scenario: str | Path, varies: Sequence[Vary | str], samples: int | None = None,
         seed: int = 0) -> list[Run]:
    """The runs of a sweep.

    Parameters
    ----------
    scenario : path
        The scenario file (its bytes go into every run id).
    varies : list of Vary or str
        Variations, parsed or as ``NAME=SPEC`` strings.
    samples : int, optional
        Draws of the random variables per grid point (required when there is one); ignored
        when every variation is a grid.
    seed : int
        Seed of the random draws.

    Raises
    ------
    l1fmu.errors.ScenarioError
        Listing every problem of the scenario and of the variations at once: bad
        ``NAME=SPEC`` syntax, unknown components or parameters, wrong types, invalid grid
        values, a missing or invalid ``samples``.
    l1fmu.errors.L1fmuError
        When the sweep has too many runs.
    """
    return make_plan(scenario, varies, samples, seed).runs
