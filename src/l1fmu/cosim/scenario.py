"""Scenario files: loading, validation that lists every problem with its place, and building
a master from them.

A scenario is a TOML file (or the same structure as a dict)::

    title = "ROV released with an initial velocity"
    connections = ["ref.r -> ctrl.r", "rov.eta -> ctrl.eta"]   # vector shorthand

    [experiment]
    start = 0.0          # s
    stop = 20.0          # s
    step = 0.001         # communication step, s

    [algorithm]
    kind = "gauss-seidel"    # or "jacobi"
    order = ["rov", "ctrl"]  # optional Gauss-Seidel order

    [components.rov]
    type = "rov"             # an l1fmu component type, or: fmu = "path/to/plant.fmu"
    step_multiple = 1        # steps every k-th base step, with step k * step
    [components.rov.parameters]
    eta0 = [0, 0, 0, 0, 0, 0]

    [[events]]
    time = 5.0
    variable = "dist.amplitude"    # an input or a tunable parameter
    action = "override"            # override, bias or reset
    value = 2.0

    [record]
    variables = ["rov.eta"]        # default: every output of every component
    decimation = 10                # keep every 10th communication point

    [[metrics]]
    name = "surge"
    signal = "rov.eta[1]"
    reference = "ref.r[1]"         # a recorded variable or a number
    metrics = ["iae", "overshoot", "settling_time"]
"""

from __future__ import annotations

import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import components
from ..errors import L1fmuError, Problem, ScenarioError
from .master import Connection, Event, Master, Recording, event_step
from .slave import DirectSlave, Port, Slave, ports_of, resolve_ports

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

TOP_KEYS = {"title", "description", "connections", "experiment", "algorithm", "components",
            "events", "record", "metrics"}
COMPONENT_KEYS = {"type", "fmu", "parameters", "step_multiple"}
EVENT_ACTIONS = ("override", "bias", "reset")
ALGORITHMS = ("gauss-seidel", "jacobi")


@dataclass
class ComponentSpec:
    """One component instance of a scenario, validated."""

    name: str
    type: str | None
    fmu: Path | None
    parameters: dict[str, Any]
    step_multiple: int
    ports: dict[str, Port]
    groups: dict[str, list[str]]

    def resolve(self, name: str) -> list[Port]:
        """Ports named by an element or base name; raises ``KeyError``."""
        return resolve_ports(self.ports, self.groups, name)


@dataclass
class MetricSpec:
    """Metrics to compute on one recorded signal."""

    name: str
    signal: str
    reference: str | float | None
    metrics: list[str]
    options: dict[str, Any]


@dataclass
class Scenario:
    """A validated scenario. Build a master for it with ``build_master``."""

    source: str
    title: str
    start: float
    stop: float
    step: float
    algorithm: str
    order: list[str] | None
    components: dict[str, ComponentSpec]
    connections: list[tuple[str, str, str, str]]
    events: list[dict[str, Any]]
    record: list[str]
    decimation: int
    metrics: list[MetricSpec] = field(default_factory=list)
    base_dir: Path = Path(".")

    @property
    def n_steps(self) -> int:
        """Number of base communication steps."""
        return int(round((self.stop - self.start) / self.step))

    def to_dict(self) -> dict[str, Any]:
        """The scenario in canonical file form: connections and recorded variables expanded to
        scalar elements, FMU paths absolute. ``parse_scenario`` of it gives this scenario again.
        """
        comps: dict[str, Any] = {}
        for name, spec in self.components.items():
            entry: dict[str, Any] = {"type": spec.type} if spec.type else {"fmu": str(spec.fmu)}
            entry["step_multiple"] = spec.step_multiple
            entry["parameters"] = dict(spec.parameters)
            comps[name] = entry
        algorithm: dict[str, Any] = {"kind": self.algorithm}
        if self.order:
            algorithm["order"] = list(self.order)
        data: dict[str, Any] = {
            "title": self.title,
            "connections": [f"{s}.{sv} -> {d}.{dv}" for s, sv, d, dv in self.connections],
            "experiment": {"start": self.start, "stop": self.stop, "step": self.step},
            "algorithm": algorithm,
            "components": comps,
            "events": [{"time": e["time"], "variable": e["variable"], "action": e["action"],
                        "value": [float(v) for v in e["values"]]} for e in self.events],
            "record": {"variables": list(self.record), "decimation": self.decimation},
            "metrics": [{"name": m.name, "signal": m.signal, "metrics": list(m.metrics),
                         **({"reference": m.reference} if m.reference is not None else {}),
                         **m.options} for m in self.metrics],
        }
        return data


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file.

    Raises
    ------
    ScenarioError
        Listing every problem found, each with its place in the file.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(str(path), [Problem("file", f"cannot read: {exc.strerror}")]) from None
    except UnicodeDecodeError as exc:
        line = path.read_bytes()[:exc.start].count(b"\n") + 1
        raise ScenarioError(str(path), [Problem(f"file (line {line})",
                                                f"not UTF-8 text: byte 0x{exc.object[exc.start]:02x} "
                                                f"cannot be decoded")]) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(path), [Problem("file", f"not valid TOML: {exc}")]) from None
    return parse_scenario(data, source=str(path), text=text, base_dir=path.parent)


def parse_scenario(data: dict[str, Any], source: str = "<scenario>", text: str = "",
                   base_dir: Path | str = ".") -> Scenario:
    """Validate a scenario given as a dict (the parsed TOML).

    Parameters
    ----------
    data : dict
        The scenario structure (see the module docstring).
    source : str
        Name used in messages.
    text : str
        The file text, used only to add line numbers to problems.
    base_dir : path
        Folder that relative FMU paths are resolved against.
    """
    v = _Validator(source, text, Path(base_dir))
    return v.run(data)


class _Validator:
    def __init__(self, source: str, text: str, base_dir: Path):
        self.source = source
        self.lines = text.splitlines()
        self.base_dir = base_dir
        self.problems: list[Problem] = []
        self.invalid: set[str] = set()
        self.attempted: set[tuple[str, str]] = set()

    def problem(self, place: str, message: str, needle: str | None = None, after: int = 0) -> None:
        line = self._line_of(needle, after) if needle else None
        self.problems.append(Problem(f"{place} (line {line})" if line else place, message))

    def known_keys(self, table: dict, place: str, known, needle: str | None = None) -> None:
        """One problem per key of ``table`` not in ``known`` (``place``: where the table is)."""
        for key in table:
            if key not in known:
                self.problem(f"{place}.{key}" if place else key,
                             f"unknown key (known: {', '.join(known)})",
                             needle if needle is not None else key)

    def _line_of(self, needle: str, after: int = 0) -> int | None:
        """First line after line ``after`` that contains ``needle`` (1-based), or None."""
        for i, line in enumerate(self.lines[after:], after + 1):
            if needle in line:
                return i
        return None

    def run(self, data: dict[str, Any]) -> Scenario:
        self.known_keys(data, "", sorted(TOP_KEYS))
        start, stop, step = self._experiment(data.get("experiment"))
        comps = self._components(data.get("components"))
        n_steps = _whole_steps(start, stop, step)
        for spec in comps.values():
            if n_steps and spec.step_multiple and n_steps % spec.step_multiple:
                self.problem(f"components.{spec.name}.step_multiple",
                             f"{spec.step_multiple} does not divide the {n_steps} steps of the "
                             "experiment", "step_multiple")
        algorithm, order = self._algorithm(data.get("algorithm", {}), comps)
        connections = self._connections(data.get("connections", []), comps)
        self._unconnected_inputs(comps, connections)
        events = self._events(data.get("events", []), comps, start, stop)
        record, decimation = self._record(data.get("record", {}), comps)
        metrics = self._metrics(data.get("metrics", []), comps, record)
        if self.problems:
            raise ScenarioError(self.source, self.problems)
        return Scenario(self.source, str(data.get("title", "")), start, stop, step, algorithm,
                        order, comps, connections, events, record, decimation, metrics,
                        self.base_dir)

    # ---- sections -----------------------------------------------------------------------
    def _experiment(self, exp: Any) -> tuple[float, float, float]:
        if not isinstance(exp, dict):
            self.problem("experiment", "missing [experiment] table with start, stop and step")
            return 0.0, 0.0, 0.0
        self.known_keys(exp, "experiment", ("start", "stop", "step"))
        vals = {}
        for key, default in (("start", 0.0), ("stop", None), ("step", None)):
            value = exp.get(key, default)
            if value is None:
                self.problem(f"experiment.{key}", "missing")
                vals[key] = 0.0
            elif not _is_real(value):
                self.problem(f"experiment.{key}", f"must be a number of seconds, got {value!r}", key)
                vals[key] = 0.0
            else:
                vals[key] = float(value)
        start, stop, step = vals["start"], vals["stop"], vals["step"]
        if "step" in exp and _is_real(exp["step"]) and step <= 0:
            self.problem("experiment.step", f"must be positive, got {step}", "step")
        elif "stop" in exp and _is_real(exp["stop"]) and stop <= start:
            self.problem("experiment.stop", f"must be after start ({start} s), got {stop}", "stop")
        elif step > 0 and not _whole_steps(start, stop, step):
            self.problem("experiment.step", f"stop - start = {stop - start} s is not a whole "
                         f"number of steps of {step} s", "step")
        return start, stop, step

    def _components(self, comps: Any) -> dict[str, ComponentSpec]:
        out: dict[str, ComponentSpec] = {}
        if not isinstance(comps, dict) or not comps:
            self.problem("components", "missing: at least one [components.NAME] table")
            return out
        for name, spec in comps.items():
            place = f"components.{name}"
            needle = f"[components.{name}]"
            if not isinstance(spec, dict):
                self.problem(place, "must be a table", needle)
                self.invalid.add(name)
                continue
            self.known_keys(spec, place, sorted(COMPONENT_KEYS), needle)
            multiple = spec.get("step_multiple", 1)
            if isinstance(multiple, bool) or not isinstance(multiple, int) or multiple < 1:
                self.problem(f"{place}.step_multiple",
                             f"must be a positive integer, got {multiple!r}", needle)
                multiple = 1
            params = spec.get("parameters", {})
            if not isinstance(params, dict):
                self.problem(f"{place}.parameters", "must be a table", needle)
                params = {}
            result = self._component_ports(name, spec, params, place, needle)
            if result is None:
                self.invalid.add(name)
                continue
            ctype, fmu, ports, groups = result
            out[name] = ComponentSpec(name, ctype, fmu, params, multiple, ports, groups)
        return out

    def _component_ports(self, name, spec, params, place, needle):
        has_type, has_fmu = "type" in spec, "fmu" in spec
        if has_type == has_fmu:
            self.problem(place, "give exactly one of 'type' (an l1fmu component) or 'fmu' "
                         "(a path to an FMU file)", needle)
            return None
        if has_type:
            try:
                cls = components.get(str(spec["type"]))
            except KeyError as exc:
                self.problem(f"{place}.type", exc.args[0], needle)
                return None
            try:
                cls(**params)
            except L1fmuError as exc:
                for part in str(exc).split(": ", 1)[-1].split("; "):
                    self.problem(f"{place}.parameters", part, needle)
            ports, groups = ports_of(cls)
            return str(spec["type"]), None, ports, groups
        fmu = (self.base_dir / str(spec["fmu"])).resolve()
        if not fmu.is_file():
            self.problem(f"{place}.fmu", f"no FMU file at {fmu}", needle)
            return None
        from .fmu import read_ports
        try:
            ports, groups = read_ports(fmu)
        except L1fmuError as exc:
            self.problem(f"{place}.fmu", str(exc), needle)
            return None
        for pname in params:
            try:
                found = resolve_ports(ports, groups, pname)
            except KeyError:
                self.problem(f"{place}.parameters.{pname}", f"the FMU has no variable '{pname}'",
                             needle)
                continue
            if any(p.causality not in ("parameter", "input") for p in found):
                self.problem(f"{place}.parameters.{pname}",
                             f"'{pname}' is an {found[0].causality}, not a parameter or input",
                             needle)
        return None, fmu, ports, groups

    def _algorithm(self, alg: Any, comps: dict[str, ComponentSpec]):
        if not isinstance(alg, dict):
            self.problem("algorithm", "must be a table")
            return "gauss-seidel", None
        self.known_keys(alg, "algorithm", ("kind", "order"))
        kind = alg.get("kind", "gauss-seidel")
        if kind not in ALGORITHMS:
            self.problem("algorithm.kind", f"{kind!r} is not one of {', '.join(ALGORITHMS)}", "kind")
            kind = "gauss-seidel"
        order = alg.get("order")
        if order is not None:
            if not isinstance(order, list) or sorted(map(str, order)) != sorted(comps):
                self.problem("algorithm.order", "must list every component exactly once "
                             f"({', '.join(comps)})", "order")
                order = None
        return kind, order

    def _endpoint(self, text: str, comps, place: str, needle: str, after: int = 0):
        comp, _, var = text.strip().partition(".")
        if not var:
            self.problem(place, f"'{text.strip()}' must be COMPONENT.VARIABLE", needle, after)
            return None
        if comp in self.invalid:
            return None
        if comp not in comps:
            self.problem(place, f"unknown component '{comp}' (known: {', '.join(comps)})",
                         needle, after)
            return None
        try:
            return comp, var, comps[comp].resolve(var)
        except KeyError:
            self.problem(place, f"component '{comp}' has no variable '{var}'", needle, after)
            return None

    def _connections(self, conns: Any, comps) -> list[tuple[str, str, str, str]]:
        out = []
        if not isinstance(conns, list):
            self.problem("connections", "must be a list of \"a.out -> b.in\" strings")
            return out
        seen: dict[tuple[str, str], str] = {}
        cursor = 0
        for i, text in enumerate(conns):
            place = f"connections[{i + 1}]"
            cursor = self._line_of(str(text), cursor) or cursor
            after = cursor - 1 if cursor else 0
            if not isinstance(text, str) or text.count("->") != 1:
                self.problem(place, f"{text!r} must read \"a.out -> b.in\"", str(text), after)
                continue
            left, right = text.split("->")
            src = self._endpoint(left, comps, place, text, after)
            dst = self._endpoint(right, comps, place, text, after)
            if dst is not None:
                self.attempted.update((dst[0], p.name) for p in dst[2])
            if src is None or dst is None:
                continue
            (sc, _, sports), (dc, _, dports) = src, dst
            if len(sports) != len(dports):
                self.problem(place, f"size mismatch: {left.strip()} has {len(sports)} element(s), "
                             f"{right.strip()} has {len(dports)}", text, after)
                continue
            ok = True
            for sp, dp in zip(sports, dports):
                if sp.causality != "output":
                    self.problem(place, f"{sc}.{sp.name} is an {sp.causality}, not an output", text, after)
                    ok = False
                    break
                if dp.causality != "input":
                    self.problem(place, f"{dc}.{dp.name} is an {dp.causality}, not an input", text, after)
                    ok = False
                    break
                if sp.type != "Real" or dp.type != "Real":
                    self.problem(place, "only Real variables can be connected", text, after)
                    ok = False
                    break
                if sp.unit and dp.unit and sp.unit != dp.unit:
                    self.problem(place, f"unit mismatch: {sc}.{sp.name} is in {sp.unit}, "
                                 f"{dc}.{dp.name} in {dp.unit}", text, after)
                    ok = False
                    break
                key = (dc, dp.name)
                if key in seen:
                    self.problem(place, f"input {dc}.{dp.name} is already connected by "
                                 f"{seen[key]}", text, after)
                    ok = False
                    break
            if ok:
                for sp, dp in zip(sports, dports):
                    seen[(dc, dp.name)] = place
                    out.append((sc, sp.name, dc, dp.name))
        return out

    def _unconnected_inputs(self, comps, connections) -> None:
        """Required inputs that no connection names (one that failed still counts as named)."""
        connected = {(d, dv) for _, _, d, dv in connections} | self.attempted
        for name, spec in comps.items():
            missing = [p.name for p in spec.ports.values()
                       if p.causality == "input" and not p.optional and (name, p.name) not in connected]
            if missing:
                self.problem(f"components.{name}", "required input(s) not connected: "
                             + ", ".join(missing), f"[components.{name}]")

    def _events(self, events: Any, comps, start: float, stop: float) -> list[dict[str, Any]]:
        out = []
        if not isinstance(events, list):
            self.problem("events", "must be an array of [[events]] tables")
            return out
        for i, ev in enumerate(events):
            place = f"events[{i + 1}]"
            if not isinstance(ev, dict):
                self.problem(place, "must be a table")
                continue
            self.known_keys(ev, place, ("time", "variable", "action", "value"), "")
            t = ev.get("time")
            if not _is_real(t) or not start <= float(t) <= stop:
                self.problem(f"{place}.time", f"must be a time within [{start}, {stop}] s, got {t!r}")
                continue
            action = ev.get("action")
            if action not in EVENT_ACTIONS:
                self.problem(f"{place}.action", f"{action!r} is not one of {', '.join(EVENT_ACTIONS)}")
                continue
            target = ev.get("variable", "")
            found = self._endpoint(str(target), comps, f"{place}.variable", str(target))
            if found is None:
                continue
            comp, var, ports = found
            if any(p.type != "Real" for p in ports):
                self.problem(f"{place}.variable", f"{target} is not a Real variable; events "
                             "change Real inputs and parameters only", str(target))
                continue
            kinds = {(p.causality, p.variability) for p in ports}
            if not all(c == "input" or (c == "parameter" and v == "tunable") for c, v in kinds):
                self.problem(f"{place}.variable", f"{target} must be an input or a tunable "
                             "parameter", str(target))
                continue
            value = ev.get("value", 0.0 if action == "reset" else None)
            arr = np.asarray(value, dtype=float).ravel() if _is_numbers(value) else None
            if arr is None or arr.size not in (1, len(ports)):
                self.problem(f"{place}.value", f"needs 1 or {len(ports)} number(s), got {value!r}")
                continue
            out.append({"time": float(t), "component": comp, "variable": str(target).strip(),
                        "ports": ports, "action": action,
                        "values": np.broadcast_to(arr, (len(ports),)).copy()})
        return out

    def _record(self, rec: Any, comps) -> tuple[list[str], int]:
        if not isinstance(rec, dict):
            self.problem("record", "must be a table")
            return [], 1
        self.known_keys(rec, "record", ("variables", "decimation"), "")
        decimation = rec.get("decimation", 1)
        if isinstance(decimation, bool) or not isinstance(decimation, int) or decimation < 1:
            self.problem("record.decimation", f"must be a positive integer, got {decimation!r}")
            decimation = 1
        names: list[str] = []
        requested = rec.get("variables")
        if requested is None:
            for cname, spec in comps.items():
                names += [f"{cname}.{p.name}" for p in spec.ports.values()
                          if p.causality == "output" and p.type == "Real"]
            return names, decimation
        for i, text in enumerate(requested):
            found = self._endpoint(str(text), comps, f"record.variables[{i + 1}]", str(text))
            if found is not None:
                names += [f"{found[0]}.{p.name}" for p in found[2] if p.type == "Real"]
        return list(dict.fromkeys(names)), decimation

    def _metrics(self, metrics: Any, comps, record: list[str]) -> list[MetricSpec]:
        out: list[MetricSpec] = []
        if not isinstance(metrics, list):
            self.problem("metrics", "must be an array of [[metrics]] tables")
            return out
        if not metrics:
            return out
        from ..analysis.metrics import METRICS, problems

        for i, m in enumerate(metrics):
            place = f"metrics[{i + 1}]"
            if not isinstance(m, dict):
                self.problem(place, "must be a table")
                continue
            ok = True
            signal = str(m.get("signal", ""))
            found = self._endpoint(signal, comps, f"{place}.signal", signal)
            if found is None or len(found[2]) != 1 or found[2][0].type != "Real":
                if found is not None:
                    self.problem(f"{place}.signal", f"'{signal}' must name one Real scalar element")
                ok = False
            ref = m.get("reference")
            if isinstance(ref, str):
                rfound = self._endpoint(ref, comps, f"{place}.reference", ref)
                if rfound is None or len(rfound[2]) != 1 or rfound[2][0].type != "Real":
                    if rfound is not None:
                        self.problem(f"{place}.reference",
                                     f"'{ref}' must name one Real scalar element")
                    ok = False
            elif ref is not None and not _is_real(ref):
                self.problem(f"{place}.reference", f"must be a variable or a number, got {ref!r}")
                ok = False
            names = m.get("metrics", list(METRICS))
            options = {k: v for k, v in m.items() if k not in ("name", "signal", "reference", "metrics")}
            if not isinstance(names, list):
                self.problem(f"{place}.metrics", "must be a list of metric names")
                continue
            for metric in names:
                for text in problems(str(metric), ref is not None, options):
                    self.problem(f"{place}.metrics", text)
                    ok = False
            if ok:
                for sig in [signal] + ([ref] if isinstance(ref, str) else []):
                    full = _canonical(sig, comps)
                    if full not in record:
                        record.append(full)
                out.append(MetricSpec(str(m.get("name", signal)), _canonical(signal, comps),
                                      _canonical(ref, comps) if isinstance(ref, str) else ref,
                                      list(names), options))
        return out


def to_toml(data: dict[str, Any]) -> str:
    """Write a scenario dict (``Scenario.to_dict`` or a parsed file) as TOML text."""
    lines: list[str] = []
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    arrays_of_tables = {k: v for k, v in data.items()
                        if isinstance(v, list) and v and all(isinstance(i, dict) for i in v)}
    for key, value in data.items():
        if key in tables or key in arrays_of_tables or value == []:
            continue
        if isinstance(value, list) and all(isinstance(v, str) for v in value):
            lines += [f"{_toml_key(key)} = [", *(f"    {_toml_value(v)}," for v in value), "]"]
        else:
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
    for key, value in tables.items():
        _toml_table(lines, [key], value)
    for key, items in arrays_of_tables.items():
        for item in items:
            lines += ["", f"[[{_toml_key(key)}]]"]
            lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in item.items()]
    return "\n".join(lines).strip() + "\n"


def _toml_table(lines: list[str], path: list[str], table: dict[str, Any]) -> None:
    lines += ["", f"[{'.'.join(_toml_key(p) for p in path)}]"]
    subtables = {k: v for k, v in table.items() if isinstance(v, dict)}
    lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in table.items() if k not in subtables]
    for key, value in subtables.items():
        _toml_table(lines, path + [key], value)


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else _toml_value(key)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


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
    return n if abs(start + n * step - stop) <= 1e-9 * max(1.0, abs(stop)) else 0


_ELEMENT = re.compile(r"^(.*)\[(\d+(?:,\d+)?)\]$")


def build_master(scenario: Scenario, engine: str = "direct", fmu_dir: Path | None = None, *,
                 fmus: dict[str, Path] | None = None,
                 slave_factory: Callable[[ComponentSpec, dict[str, Path]], Slave] | None = None
                 ) -> Master:
    """Create the slaves of a scenario on an engine and wire them into a master.

    Parameters
    ----------
    scenario : Scenario
    engine : {"direct", "fmi"}
        ``direct`` steps l1fmu components in-process; ``fmi`` runs them as FMUs through fmpy.
        Components given by an FMU file always run as FMUs.
    fmu_dir : path, optional
        Where the FMUs of l1fmu components are (``fmi`` engine; exported when missing).
    fmus : dict, optional
        ``fmi`` engine: the FMU file of each l1fmu component type, already checked (skips
        ``ensure_fmus``).
    slave_factory : callable, optional
        ``factory(spec, fmus) -> Slave`` instead of ``create_slave`` (e.g. to reuse instances).
    """
    names = list(scenario.components)
    if engine not in ("direct", "fmi"):
        raise L1fmuError(f"unknown engine '{engine}' (known: direct, fmi)")
    if engine == "direct":
        fmus = {}
    elif fmus is None:
        from .fmu import ensure_fmus

        fmus = ensure_fmus([s.type for s in scenario.components.values() if s.type], fmu_dir)
    factory = slave_factory or create_slave
    slaves: list[Slave] = []
    try:
        for name in names:
            slaves.append(factory(scenario.components[name], fmus))
        index = {n: i for i, n in enumerate(names)}
        for name, slave in zip(names, slaves):
            spec = scenario.components[name]
            slave.set_start(spec.parameters)
        conns = [Connection(index[s], scenario.components[s].ports[sv].value_reference,
                            index[d], scenario.components[d].ports[dv].value_reference)
                 for s, sv, d, dv in scenario.connections]
        events = []
        for ev in scenario.events:
            ports = ev["ports"]
            is_input = ports[0].causality == "input"
            values = ev["values"]
            if ev["action"] == "reset" and not is_input:
                spec = scenario.components[ev["component"]]
                values = np.array([_start_value(spec, p) for p in ports])
            events.append(Event(event_step(ev["time"], scenario.start, scenario.step),
                                index[ev["component"]], tuple(p.value_reference for p in ports),
                                ev["action"], tuple(float(v) for v in values), is_input))
        metric_signals = [m.signal for m in scenario.metrics]
        metric_signals += [m.reference for m in scenario.metrics if isinstance(m.reference, str)]
        recording = Recording(decimation=scenario.decimation,
                              full_rate=list(dict.fromkeys(metric_signals)))
        by_comp: dict[int, list[str]] = {}
        for full in scenario.record:
            comp, _, var = full.partition(".")
            by_comp.setdefault(index[comp], []).append(var)
        for i, variables in by_comp.items():
            ports = scenario.components[names[i]].ports
            recording.vrs[i] = np.array([ports[v].value_reference for v in variables], dtype=np.intp)
            recording.names += [f"{names[i]}.{v}" for v in variables]
        order = [index[n] for n in scenario.order] if scenario.order else None
        return Master(slaves, conns, scenario.start, scenario.stop, scenario.step,
                      scenario.algorithm, [scenario.components[n].step_multiple for n in names],
                      order, events, recording)
    except BaseException:
        for slave in slaves:
            slave.close()
        raise


def _start_value(spec: ComponentSpec, port: Port) -> float:
    """A parameter's value at the start of a run: the scenario's, else the declared start."""
    if port.name in spec.parameters:
        return float(spec.parameters[port.name])
    match = _ELEMENT.match(port.name)
    if match and match.group(1) in spec.parameters:
        base = np.asarray(spec.parameters[match.group(1)], dtype=float).ravel()
        members = spec.groups[match.group(1)]
        return float(np.broadcast_to(base, (len(members),))[members.index(port.name)])
    return float(port.start)


def create_slave(spec: ComponentSpec, fmus: dict[str, Path]) -> Slave:
    """The slave of one scenario component: an FMU (a file component, or an l1fmu type listed
    in ``fmus``) or the in-process component."""
    if spec.fmu is not None or spec.type in fmus:
        from .fmu import FmuSlave

        return FmuSlave(spec.name, spec.fmu if spec.fmu is not None else fmus[spec.type])
    return DirectSlave(spec.name, components.create(spec.type))
