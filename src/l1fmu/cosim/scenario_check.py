"""Validation of a scenario dict: every problem listed with its place (key path, and line and
column in the TOML text when it is given), the validated ``Scenario`` built when there is
none."""

from __future__ import annotations

import functools
import math
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from .. import components
from ..components.controllers import scenario_parameters
from ..errors import L1fmuError, Problem, ScenarioError
from ..metrics.evaluate import MetricSpec
from ..metrics.measures import METRICS, OPTIONS, problems
from ..timegrid import TIME_TOLERANCE
from .assembly import dependency_graph
from .ordering import REAL_TYPES, feedthrough_loop, loop_message, variable_namer
from .scenario_model import ComponentSpec, Scenario
from .slave import Port, ports_of, resolve_ports
from .tomlpos import Entry, KeyPath, positions
from .transforms import CONNECTION_KEYS, combine, conversion, fmu_units, si_unit, split_names

TOP_KEYS = {"title", "description", "connections", "experiment", "algorithm", "components",
            "events", "record", "metrics", "export"}
COMPONENT_KEYS = {"type", "fmu", "parameters", "step_multiple"}
EVENT_ACTIONS = ("override", "bias", "reset")
ALGORITHMS = ("gauss-seidel", "jacobi")
RECORDABLE = ("Real", "Integer", "Boolean", "Enumeration")
"""Types of the variables ``[record]`` takes (results.csv holds numbers: Boolean as 0 or 1)."""


class Validator:
    """One validation of a scenario dict: ``run`` collects every problem, each placed at its
    key path and, when the TOML ``text`` is given, at its line (``problem``).

    Parameters
    ----------
    source : str
        Name used in messages.
    text : str
        The TOML text the dict was parsed from, or ``""``.
    base_dir : Path
        Folder that relative FMU paths are resolved against.
    """

    def __init__(self, source: str, text: str, base_dir: Path):
        self.source = source
        self.text = text
        self.base_dir = base_dir
        self.problems: list[Problem] = []
        self.declared: list[str] = []    # every component name, valid or not
        self.invalid: set[str] = set()   # declared but unusable: references to them go unchecked
        self.attempted: set[tuple[str, str]] = set()
        self.maybe_fed: set[str] = set()  # components an unreadable connection may lead into
        self.transforms: dict[int, tuple[float, float]] = {}

    @functools.cached_property
    def where(self) -> dict[KeyPath, Entry]:
        """The place of every key in the text: scanned at the first problem, as a valid
        scenario needs none."""
        return positions(self.text) if self.text else {}

    @functools.cached_property
    def crowded(self) -> set[tuple[KeyPath, int]]:
        """(array, line) pairs of the arrays with more than one element on that line."""
        elements = Counter((path[:-1], entry.key.line) for path, entry in self.where.items()
                           if path and isinstance(path[-1], int))
        return {key for key, n in elements.items() if n > 1}

    def problem(self, path: KeyPath, message: str) -> None:
        """Record a problem at a key path, placed at the most specific position known."""
        place = _place(path)
        for n in range(len(path), 0, -1):
            entry = self.where.get(path[:n])
            if entry is not None:
                line, column = entry.key
                crowded = isinstance(path[n - 1], int) and (path[:n - 1], line) in self.crowded
                place += f" (line {line}, column {column})" if crowded else f" (line {line})"
                break
        self.problems.append(Problem(place, message))

    def known_keys(self, table: dict, path: KeyPath, known) -> None:
        """One problem per key of ``table`` not in ``known`` (``path``: where the table is)."""
        for key in table:
            if key not in known:
                self.problem(path + (key,), f"unknown key (known: {', '.join(known)})")

    def run(self, data: dict[str, Any]) -> Scenario:
        """The validated scenario of ``data``; raises ``ScenarioError`` listing every problem."""
        self.known_keys(data, (), sorted(TOP_KEYS))
        start, stop, step = self._experiment(data.get("experiment"))
        comps = self._components(data.get("components"))
        n_steps = (_whole_steps(start, stop, step)
                   if start is not None and stop is not None and step is not None else 0)
        for spec in comps.values():
            if n_steps and n_steps % spec.step_multiple:
                self.problem(("components", spec.name, "step_multiple"),
                             f"{spec.step_multiple} does not divide the {n_steps} steps of the "
                             "experiment")
        algorithm, order = self._algorithm(data.get("algorithm", {}))
        connections = self._connections(data.get("connections", []), comps)
        self._unconnected_inputs(comps, connections)
        if algorithm == "gauss-seidel" and not self.problems:
            self._feedthrough_loop(comps, connections)
        span = (start, stop) if start is not None and stop is not None else None
        events = self._events(data.get("events", []), comps, span)
        record, decimation = self._record(data.get("record", {}), comps)
        metrics = self._metrics(data.get("metrics", []), comps, record)
        exported = self._export(data.get("export", {}), comps)
        if self.problems:
            raise ScenarioError(self.source, self.problems)
        assert start is not None and stop is not None and step is not None  # else a problem
        return Scenario(self.source, str(data.get("title", "")), start, stop, step, algorithm,
                        order, comps, connections, events, record, decimation, metrics,
                        self.base_dir, self.transforms, exported)

    # ---- sections -----------------------------------------------------------------------
    def _experiment(self, exp: Any) -> tuple[float | None, float | None, float | None]:
        """Start, stop and step; None for each that is missing or wrong."""
        if not isinstance(exp, dict):
            self.problem(("experiment",), "missing [experiment] table with start, stop and step")
            return None, None, None
        self.known_keys(exp, ("experiment",), ("start", "stop", "step"))
        vals: dict[str, float | None] = {}
        for key, default in (("start", 0.0), ("stop", None), ("step", None)):
            value = exp.get(key, default)
            vals[key] = None
            if value is None:
                self.problem(("experiment", key), "missing")
            elif not _is_real(value):
                self.problem(("experiment", key), f"must be a number of seconds, got {value!r}")
            else:
                vals[key] = float(value)
        start, stop, step = vals["start"], vals["stop"], vals["step"]
        if step is not None and step <= 0:
            self.problem(("experiment", "step"), f"must be positive, got {step}")
            step = None
        if start is not None and stop is not None and stop <= start:
            self.problem(("experiment", "stop"), f"must be after start ({start} s), got {stop}")
            stop = None
        if (start is not None and stop is not None and step is not None
                and not _whole_steps(start, stop, step)):
            self.problem(("experiment", "step"), f"stop - start = {stop - start} s is not a "
                         f"whole number of steps of {step} s")
        return start, stop, step

    def _components(self, comps: Any) -> dict[str, ComponentSpec]:
        out: dict[str, ComponentSpec] = {}
        if not isinstance(comps, dict) or not comps:
            self.problem(("components",), "missing: at least one [components.NAME] table")
            return out
        self.declared = list(comps)
        for name, spec in comps.items():
            path = ("components", name)
            if not isinstance(spec, dict):
                self.problem(path, "must be a table")
                self.invalid.add(name)
                continue
            self.known_keys(spec, path, sorted(COMPONENT_KEYS))
            multiple = spec.get("step_multiple", 1)
            if isinstance(multiple, bool) or not isinstance(multiple, int) or multiple < 1:
                self.problem(path + ("step_multiple",),
                             f"must be a positive integer, got {multiple!r}")
                multiple = 1
            params = spec.get("parameters", {})
            if not isinstance(params, dict):
                self.problem(path + ("parameters",), "must be a table")
                params = {}
            result = self._component_ports(spec, params, path)
            if result is None:
                self.invalid.add(name)
                continue
            ctype, fmu, ports, groups, params = result
            out[name] = ComponentSpec(name, ctype, fmu, params, multiple, ports, groups)
        return out

    def parameters(self, spec: ComponentSpec, table: dict[str, Any]) -> dict[str, Any]:
        """The parameters a ``[components.NAME.parameters]`` table gives the validated
        component ``spec``, as it takes them; a problem for each value it refuses."""
        path = ("components", spec.name)
        if spec.fmu is None:
            return self._type_parameters(spec.component_type, table, path)
        self._fmu_parameters(spec.ports, spec.groups, table, path)
        return table

    def _type_parameters(self, ctype: str, params: dict[str, Any], path: KeyPath
                         ) -> dict[str, Any]:
        """``parameters`` of an l1fmu component type (``path``: the component's table)."""
        # sub-tables per controller type and nominal = <set> (components.controllers)
        params, places, found = scenario_parameters(ctype, params)
        for key, message in found:
            self.problem(path + ("parameters",) + key, message)
        # each refused value and each inconsistency, at the key of the parameter at fault
        for pname, message in components.get(ctype)().parameter_problems(params):
            self.problem(path + ("parameters",) + places.get(pname, ()), message)
        return params

    def _fmu_parameters(self, ports: dict[str, Port], groups: dict[str, list[str]],
                        params: dict[str, Any], path: KeyPath) -> None:
        """``parameters`` of an FMU file component (``path``: the component's table)."""
        for pname in params:
            try:
                named = resolve_ports(ports, groups, pname)
            except KeyError:
                self.problem(path + ("parameters", pname), f"the FMU has no variable '{pname}'")
                continue
            if any(p.causality not in ("parameter", "input") for p in named):
                self.problem(path + ("parameters", pname),
                             f"'{pname}' is an {named[0].causality}, not a parameter or input")
                continue
            self._fmu_values(named, params[pname], path + ("parameters", pname))

    def _component_ports(self, spec, params, path):
        has_type, has_fmu = "type" in spec, "fmu" in spec
        if has_type == has_fmu:
            self.problem(path, "give exactly one of 'type' (an l1fmu component) or 'fmu' "
                         "(a path to an FMU file)")
            return None
        if has_type:
            try:
                cls = components.get(str(spec["type"]))
            except KeyError as exc:
                self.problem(path + ("type",), exc.args[0])
                return None
            params = self._type_parameters(str(spec["type"]), params, path)
            # a class is hashable; mypy checks Component.__hash__, the instances' method
            ports, groups = _class_ports(cls)  # type: ignore[arg-type]
            return (str(spec["type"]), None, dict(ports), {k: list(v) for k, v in groups.items()},
                    params)
        fmu = (self.base_dir / str(spec["fmu"])).resolve()
        if not fmu.is_file():
            self.problem(path + ("fmu",), f"no FMU file at {fmu}")
            return None
        from .fmu import read_ports
        try:
            ports, groups = read_ports(fmu)
        except L1fmuError as exc:
            self.problem(path + ("fmu",), str(exc))
            return None
        self._fmu_parameters(ports, groups, params, path)
        return None, fmu, ports, groups, params

    def _fmu_values(self, ports: list[Port], value: Any, path: KeyPath) -> None:
        """One problem per value that an FMU's declared type or bounds refuse:
        a list gives one value per element (each placed at its own element), a single value
        is set to every element."""
        from .fmu import value_problem

        if isinstance(value, list):
            if len(value) != len(ports):
                self.problem(path, f"needs one value or a list of {len(ports)} (one per element), "
                             f"got a list of {len(value)}")
                return
            for i, (port, v) in enumerate(zip(ports, value)):
                message = value_problem(port, v)
                if message:
                    self.problem(path + (i,), message)
            return
        for port in ports:
            message = value_problem(port, value)
            if message:
                self.problem(path, message)
                return

    def _algorithm(self, alg: Any):
        if not isinstance(alg, dict):
            self.problem(("algorithm",), "must be a table")
            return "gauss-seidel", None
        self.known_keys(alg, ("algorithm",), ("kind", "order"))
        kind = alg.get("kind", "gauss-seidel")
        if kind not in ALGORITHMS:
            self.problem(("algorithm", "kind"), f"{kind!r} is not one of {', '.join(ALGORITHMS)}")
            kind = "gauss-seidel"
        order = alg.get("order")
        if order is None:
            return kind, None
        path: KeyPath = ("algorithm", "order")
        if isinstance(order, list):
            listed: set[str] = set()
            for i, name in enumerate(order):
                if not isinstance(name, str) or name not in self.declared or name in listed:
                    path += (i,)
                    break
                listed.add(name)
            else:
                if len(listed) == len(self.declared):
                    return kind, order
        self.problem(path, f"must list every component exactly once ({', '.join(self.declared)})")
        return kind, None

    def _endpoint(self, text: str, comps, path: KeyPath):
        comp, _, var = text.strip().partition(".")
        if not var:
            self.problem(path, f"'{text.strip()}' must be COMPONENT.VARIABLE")
            return None
        if comp in self.invalid or not self.declared:
            return None
        if comp not in comps:
            self.problem(path, f"unknown component '{comp}' (known: {', '.join(self.declared)})")
            return None
        try:
            return comp, var, comps[comp].resolve(var)
        except KeyError:
            self.problem(path, f"component '{comp}' has no variable '{var}'")
            return None

    def _scalar(self, text: str, comps, path: KeyPath) -> bool:
        """Whether ``text`` names one Real scalar element (problems only for known components)."""
        found = self._endpoint(text, comps, path)
        if found is not None and (len(found[2]) != 1 or found[2][0].type != "Real"):
            self.problem(path, f"'{text}' must name one Real scalar element")
            return False
        return found is not None

    def _connections(self, conns: Any, comps) -> list[tuple[str, str, str, str]]:
        """The scalar connections; their transforms (other than the identity) go to
        ``self.transforms``, by index in the list returned."""
        out: list[tuple[str, str, str, str]] = []
        if not isinstance(conns, list):
            self.problem(("connections",), "must be a list of \"a.out -> b.in\" strings or "
                         "{ from = ..., to = ... } tables")
            self.maybe_fed.update(comps)
            return out
        seen: dict[tuple[str, str], str] = {}
        for i, entry in enumerate(conns):
            path: KeyPath = ("connections", i)
            parsed = self._connection_entry(entry, path)
            if parsed is None:
                self.maybe_fed.update(comps)
                continue
            (left, lpath), (right, rpath), gain, offset, suppress = parsed
            src = self._endpoints(left, comps, lpath)
            dst = self._endpoints(right, comps, rpath)
            if dst is None:
                for text in [right] if isinstance(right, str) else right:
                    target = str(text).strip().partition(".")[0]
                    if target in comps:
                        self.maybe_fed.add(target)
                    elif target not in self.invalid:
                        self.maybe_fed.update(comps)
                continue
            self.attempted.update((c, p.name) for c, p in dst)
            if src is None:
                continue
            if len(src) != len(dst):
                self.problem(path, f"size mismatch: {_named(left)} has {len(src)} element(s), "
                             f"{_named(right)} has {len(dst)}")
                continue
            gains = self._per_element(gain, len(dst), path + ("gain",))
            offsets = self._per_element(offset, len(dst), path + ("offset",))
            if gains is None or offsets is None:
                continue
            problem = None
            links: list[tuple[tuple[str, str, str, str], tuple[float, float]]] = []
            for (sc, sp), (dc, dp), g, o in zip(src, dst, gains, offsets):
                converted, why = None, None
                if sp.unit and dp.unit and sp.unit != dp.unit and not suppress:
                    converted, why = _unit_conversion(comps[sc], sp, comps[dc], dp)
                if sp.causality != "output":
                    problem = f"{sc}.{sp.name} is an {sp.causality}, not an output"
                elif dp.causality != "input":
                    problem = f"{dc}.{dp.name} is an {dp.causality}, not an input"
                elif sp.type != "Real" or dp.type != "Real":
                    problem = "only Real variables can be connected"
                elif why:
                    problem = (f"unit mismatch: {sc}.{sp.name} is in {sp.unit}, "
                               f"{dc}.{dp.name} in {dp.unit}: {why}")
                elif (dc, dp.name) in seen:
                    problem = f"input {dc}.{dp.name} is already connected by {seen[(dc, dp.name)]}"
                elif any(link[2:] == (dc, dp.name) for link, _ in links):
                    problem = f"input {dc}.{dp.name} is listed twice"
                if problem:
                    self.problem(path, problem)
                    break
                links.append(((sc, sp.name, dc, dp.name), combine(g, o, converted)))
            else:
                for link, transform in links:
                    seen[(link[2], link[3])] = f"connections[{i + 1}]"
                    if transform != (1.0, 0.0):
                        self.transforms[len(out)] = transform
                    out.append(link)
        return out

    def _connection_entry(self, entry: Any, path: KeyPath):
        """A connection's two sides (each with the path of its place), gain, offset and
        whether to convert units; None (with its problems) when it cannot be read."""
        if isinstance(entry, str):
            if entry.count("->") != 1:
                self.problem(path, f"{entry!r} must read \"a.out -> b.in\"")
                return None
            left, right = entry.split("->")
            return (left, path), (right, path), 1.0, 0.0, False
        if not isinstance(entry, dict):
            self.problem(path, f"{entry!r} must be a string \"a.out -> b.in\" or a table "
                         "{ from = \"a.out\", to = \"b.in\" }")
            return None
        self.known_keys(entry, path, CONNECTION_KEYS)
        ok = True
        sides = []
        for key in ("from", "to"):
            side = entry.get(key)
            if side is None:
                self.problem(path, f"missing '{key}'")
                ok = False
            elif not (isinstance(side, str) or (isinstance(side, list) and side
                                                and all(isinstance(s, str) for s in side))):
                self.problem(path + (key,), f"must be \"component.variable\" or a list of them, "
                             f"got {side!r}")
                ok = False
            sides.append((side, path + (key,)))
        for key, default in (("gain", 1.0), ("offset", 0.0)):
            value = entry.get(key, default)
            if not _is_numbers(value) or value == []:
                self.problem(path + (key,), f"must be a number or a list of numbers, got "
                             f"{value!r}")
                ok = False
        suppress = entry.get("suppress_unit_conversion", False)
        if not isinstance(suppress, bool):
            self.problem(path + ("suppress_unit_conversion",),
                         f"must be true or false, got {suppress!r}")
            ok = False
        if not ok or set(entry) - set(CONNECTION_KEYS):
            return None
        return (sides[0], sides[1], entry.get("gain", 1.0), entry.get("offset", 0.0),
                suppress)

    def _endpoints(self, side: str | list[str], comps, path: KeyPath):
        """The (component, port) pairs one side of a connection names, in order: a
        ``comp.var`` (all elements of a vector), a ``comp.[a, b, c]`` list, or a list of
        either (each placed at its own element); None when any is unknown."""
        texts = [(side, path)] if isinstance(side, str) else \
            [(text, path + (j,)) for j, text in enumerate(side)]
        found: list[tuple[str, Port]] | None = []
        for text, place in texts:
            names = split_names(text)
            if names is None:
                self.problem(place, f"'{text.strip()}' must be COMPONENT.VARIABLE or "
                             "COMPONENT.[VARIABLE, ...]")
                found = None
                continue
            comp, variables = names
            listed = text.strip().partition(".")[2].strip().startswith("[")
            for var in variables:
                hit = self._endpoint(f"{comp}.{var}" if listed else text, comps, place)
                if hit is None:
                    found = None
                elif found is not None:
                    found += [(hit[0], p) for p in hit[2]]
        return found

    def _per_element(self, value: Any, n: int, path: KeyPath) -> list[float] | None:
        """A gain or offset as one number per element: a number for all, or a list of ``n``."""
        if not isinstance(value, list):
            return [float(value)] * n
        if len(value) not in (1, n):
            self.problem(path, f"needs one number or a list of {n} (one per element), got a "
                         f"list of {len(value)}")
            return None
        return [float(v) for v in value] * (n if len(value) == 1 else 1)

    def _feedthrough_loop(self, comps: dict[str, ComponentSpec], connections) -> None:
        """An algebraic loop (``l1fmu.cosim.ordering.feedthrough_loop``), from the dependencies
        each component declares, as a problem of the connections."""
        names = list(comps)
        deps, conns = dependency_graph(comps, connections)
        loop = feedthrough_loop(conns, deps)
        if loop:
            self.problem(("connections",), loop_message(
                loop, deps, variable_namer([comps[n] for n in names])))

    def _unconnected_inputs(self, comps, connections) -> None:
        """Required inputs that no connection names (one that failed still counts as named,
        and a component an unreadable connection may lead into is not checked)."""
        connected = {(d, dv) for _, _, d, dv in connections} | self.attempted
        for name, spec in comps.items():
            missing = [p.name for p in spec.ports.values() if p.causality == "input"
                       and not p.optional and (name, p.name) not in connected]
            if missing and name not in self.maybe_fed:
                self.problem(("components", name),
                             "required input(s) not connected: " + ", ".join(missing))

    def _events(self, events: Any, comps, span: tuple[float, float] | None) -> list[dict[str, Any]]:
        """The timed events; each key of an entry is checked on its own."""
        out: list[dict[str, Any]] = []
        if not isinstance(events, list):
            self.problem(("events",), "must be an array of [[events]] tables")
            return out
        for i, ev in enumerate(events):
            path = ("events", i)
            if not isinstance(ev, dict):
                self.problem(path, "must be a table")
                continue
            self.known_keys(ev, path, ("time", "variable", "action", "value"))
            n_problems = len(self.problems)
            t: Any = ev.get("time")
            if span is not None and not (_is_real(t) and span[0] <= t <= span[1]):
                self.problem(path + ("time",),
                             f"must be a time within [{span[0]}, {span[1]}] s, got {t!r}")
            elif not _is_real(t):
                self.problem(path + ("time",), f"must be a number of seconds, got {t!r}")
            action = ev.get("action")
            if action not in EVENT_ACTIONS:
                self.problem(path + ("action",), f"{action!r} is not one of "
                             f"{', '.join(EVENT_ACTIONS)}")
            target = str(ev.get("variable", ""))
            found = self._endpoint(target, comps, path + ("variable",))
            ports = found[2] if found is not None else None
            if ports and any(p.type != "Real" for p in ports):
                self.problem(path + ("variable",), f"{target} is not a Real variable; events "
                             "change Real inputs and parameters only")
                ports = None
            elif ports and not all(p.causality == "input" or (p.causality == "parameter"
                                   and p.variability == "tunable") for p in ports):
                self.problem(path + ("variable",), f"{target} must be an input or a tunable "
                             "parameter")
                ports = None
            if "value" in ev or action in EVENT_ACTIONS:
                value = ev.get("value", 0.0 if action == "reset" else None)
                arr = np.asarray(value, dtype=float).ravel() if _is_numbers(value) else None
                if ports and (arr is None or arr.size not in (1, len(ports))):
                    self.problem(path + ("value",),
                                 f"needs 1 or {len(ports)} number(s), got {value!r}")
                elif arr is None:
                    self.problem(path + ("value",), f"needs numbers, got {value!r}")
                elif ports and action == "override":
                    self._event_bounds(ports, arr, path + ("value",))
            if found is not None and len(self.problems) == n_problems:
                assert ports is not None and arr is not None  # else a problem was noted
                out.append({"time": float(t), "component": found[0], "variable": target.strip(),
                            "ports": ports, "action": action,
                            "values": np.broadcast_to(arr, (len(ports),)).copy()})
        return out

    def _event_bounds(self, ports: list[Port], values: np.ndarray, path: KeyPath) -> None:
        """A problem for the first override value outside the bounds an FMU declares."""
        from .fmu import FmuPort, value_problem

        for port, v in zip(ports, np.broadcast_to(values, (len(ports),))):
            message = value_problem(port, float(v)) if isinstance(port, FmuPort) else None
            if message:
                self.problem(path, message)
                return

    def _record(self, rec: Any, comps) -> tuple[list[str], int]:
        if not isinstance(rec, dict):
            self.problem(("record",), "must be a table")
            return [], 1
        by_type = {k: v for k, v in rec.items() if k in components.names()}
        self.known_keys({k: v for k, v in rec.items() if k not in by_type}, ("record",),
                        ("variables", "decimation", "<a component type>"))
        decimation = rec.get("decimation", 1)
        if isinstance(decimation, bool) or not isinstance(decimation, int) or decimation < 1:
            self.problem(("record", "decimation"),
                         f"must be a positive integer, got {decimation!r}")
            decimation = 1
        names: list[str] = []
        requested = rec.get("variables")
        if requested is None:
            for cname, spec in comps.items():
                names += [f"{cname}.{p.name}" for p in spec.ports.values()
                          if p.causality == "output" and p.type in RECORDABLE]
            return names, decimation
        if not isinstance(requested, list):
            self.problem(("record", "variables"), "must be a list of variable names")
            return names, decimation
        for i, text in enumerate(requested):
            found = self._endpoint(str(text), comps, ("record", "variables", i))
            names += self._recordable(found, text, ("record", "variables", i))
        # [record] <type> = [...]: recorded where the component is of that type (a swap of
        # controllers keeps the scenario valid); the others are checked against that type
        for ctype, entries in by_type.items():
            if not isinstance(entries, list):
                self.problem(("record", ctype), "must be a list of variable names")
                continue
            for i, text in enumerate(entries):
                if self._of_type(str(text), ctype, comps, ("record", ctype, i)):
                    found = self._endpoint(str(text), comps, ("record", ctype, i))
                    names += self._recordable(found, text, ("record", ctype, i))
        return list(dict.fromkeys(names)), decimation

    def _export(self, table: Any, comps) -> list[str]:
        """``[export] outputs``: Real variables of the components, as element names."""
        if not isinstance(table, dict):
            self.problem(("export",), "must be a table")
            return []
        self.known_keys(table, ("export",), ("outputs",))
        requested = table.get("outputs", [])
        if not isinstance(requested, list):
            self.problem(("export", "outputs"), "must be a list of variable names")
            return []
        names: list[str] = []
        for i, text in enumerate(requested):
            found = self._endpoint(str(text), comps, ("export", "outputs", i))
            if found is not None and any(p.type not in REAL_TYPES for p in found[2]):
                self.problem(("export", "outputs", i), f"{str(text).strip()} is a "
                             f"{found[2][0].type}: the scenario FMU exposes Real variables")
            elif found is not None:
                names += [f"{found[0]}.{p.name}" for p in found[2]]
        return list(dict.fromkeys(names))

    def _recordable(self, found, text: object, path: KeyPath) -> list[str]:
        """The recorded names of an endpoint (``_endpoint``): numbers only, a String is a
        problem."""
        if found is None:
            return []
        if any(p.type not in RECORDABLE for p in found[2]):
            self.problem(path, f"{str(text).strip()} is a {found[2][0].type}: only numbers "
                         f"({', '.join(RECORDABLE)}) can be recorded")
            return []
        return [f"{found[0]}.{p.name}" for p in found[2]]

    def _of_type(self, text: str, ctype: str, comps, path: KeyPath) -> bool:
        """Whether the component of ``text`` (``comp.var``) is of type ``ctype``; if it is
        not, ``var`` is checked against that type's variables (a problem if it has none)."""
        comp, _, var = text.partition(".")
        if comp in comps and comps[comp].type == ctype:
            return True
        if comp not in comps and comp not in self.invalid:
            self.problem(path, f"unknown component '{comp}'")
        elif comp in comps:
            try:
                components.get(ctype).resolve(var)
            except KeyError as exc:
                self.problem(path, f"{ctype}: {exc.args[0]}")
        return False

    def _metrics(self, metrics: Any, comps, record: list[str]) -> list[MetricSpec]:
        out: list[MetricSpec] = []
        if not isinstance(metrics, list):
            self.problem(("metrics",), "must be an array of [[metrics]] tables")
            return out
        if not metrics:
            return out

        known_options = sorted({o for used in OPTIONS.values() for o in used})
        for i, m in enumerate(metrics):
            path = ("metrics", i)
            if not isinstance(m, dict):
                self.problem(path, "must be a table")
                continue
            n_problems = len(self.problems)
            signal = str(m.get("signal", ""))
            ctype = m.get("type")   # the metric applies where the signal's component has it
            if ctype is not None and ctype not in components.names():
                self.problem(path + ("type",), f"unknown component type {ctype!r}")
                continue
            if ctype is not None and not self._of_type(signal, ctype, comps, path + ("signal",)):
                continue
            ref = m.get("reference")
            resolved = self._scalar(signal, comps, path + ("signal",))
            if isinstance(ref, str):
                resolved = self._scalar(ref, comps, path + ("reference",)) and resolved
            elif ref is not None and not _is_real(ref):
                self.problem(path + ("reference",), f"must be a variable or a number, got {ref!r}")
            options = {k: v for k, v in m.items()
                       if k not in ("name", "signal", "reference", "metrics", "type")}
            for key, value in options.items():
                if key not in known_options:
                    self.problem(path + (key,), f"unknown metric option '{key}' "
                                 f"(known: {', '.join(known_options)})")
                elif not _is_real(value):
                    self.problem(path + (key,), f"must be a number, got {value!r}")
            names = m.get("metrics", list(METRICS))
            if not isinstance(names, list):
                self.problem(path + ("metrics",), "must be a list of metric names")
                continue
            given = [k for k in options if k in known_options]
            for j, metric in enumerate(names):
                for text in problems(str(metric), ref is not None, given):
                    self.problem(path + ("metrics", j), text)
            if resolved and len(self.problems) == n_problems:
                for sig in [signal] + ([ref] if isinstance(ref, str) else []):
                    full = _canonical(sig, comps)
                    if full not in record:
                        record.append(full)
                out.append(MetricSpec(str(m.get("name", signal)), _canonical(signal, comps),
                                      _canonical(ref, comps) if isinstance(ref, str) else ref,
                                      list(names), options))
        return out


@functools.cache
def _class_ports(cls) -> tuple[dict[str, Port], dict[str, list[str]]]:
    """``ports_of`` a component class, computed once (callers copy the dicts they keep)."""
    return ports_of(cls)


def _unit_conversion(src: ComponentSpec, sp: Port, dst: ComponentSpec, dp: Port
                     ) -> tuple[tuple[float, float] | None, str | None]:
    """Factor and offset from ``sp``'s unit to ``dp``'s and None, or None and why there are
    none (``l1fmu.cosim.transforms``)."""
    units = []
    for spec, port in ((src, sp), (dst, dp)):
        unit = fmu_units(spec.fmu).get(port.unit) if spec.fmu is not None else None
        unit = unit or si_unit(port.unit)
        if unit is None:
            return None, (f"{spec.name} defines no unit '{port.unit}' (UnitDefinitions) and it "
                          "is no SI symbol, so it cannot be converted")
        units.append(unit)
    try:
        return conversion(units[0], units[1]), None
    except ValueError as exc:
        return None, f"they cannot be converted: {exc}"


def _named(side: str | list[str]) -> str:
    """One side of a connection as written, for messages."""
    return side.strip() if isinstance(side, str) else "[" + ", ".join(side) + "]"


def _place(path: KeyPath) -> str:
    """A key path as written in messages: ``events[2].time`` for ``("events", 1, "time")``."""
    place = ""
    for step in path:
        if isinstance(step, int):
            place += f"[{step + 1}]"
        else:
            place += f".{step}" if place else step
    return place


def _canonical(text: str, comps) -> str:
    comp, _, var = text.partition(".")
    return f"{comp}.{comps[comp].resolve(var)[0].name}"


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _is_numbers(value: Any) -> bool:
    if _is_real(value):
        return True
    return isinstance(value, list) and all(_is_real(v) for v in value)


def _whole_steps(start: float, stop: float, step: float) -> int:
    if step <= 0 or stop <= start:
        return 0
    n = int(round((stop - start) / step))
    return n if abs(start + n * step - stop) <= TIME_TOLERANCE * max(1.0, abs(stop)) else 0
