"""Building a master from a validated scenario: its slaves (in-process components or FMUs),
connections, events and recording, and the order the master initialises them in."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from .. import components
from ..errors import L1fmuError
from ..fmi.folder import ensure_fmus
from ..names import split_element
from .master import Event, Master, event_step
from .ordering import Connection, dependency_order, initial_strength
from .recording import Recording
from .scenario_model import ComponentSpec, Scenario
from .slave import DirectSlave, Port, Slave, component_dependencies


def dependency_graph(comps: dict[str, ComponentSpec], connections):
    """The master's view of validated components: their dependencies, in listing order, and
    the scalar connections by index and value reference."""
    index = {n: i for i, n in enumerate(comps)}
    deps = [_spec_dependencies(spec) for spec in comps.values()]
    conns = [Connection(index[s], comps[s].ports[sv].value_reference,
                        index[d], comps[d].ports[dv].value_reference)
             for s, sv, d, dv in connections]
    return deps, conns


def initialization_order(scenario: Scenario) -> list[str]:
    """Component names in the order the master initialises them (``Master.init_order``): each
    after the components its initial outputs depend on (``InitialUnknowns``)."""
    names = list(scenario.components)
    deps, conns = dependency_graph(scenario.components, scenario.connections)
    return [names[i] for i in dependency_order(len(names), conns, initial_strength(deps))]


def _spec_dependencies(spec: ComponentSpec):
    """The output dependencies of a validated component: its class's, or its FMU's."""
    if spec.fmu is None:
        return component_dependencies(components.get(spec.component_type))
    from fmpy import read_model_description

    from .fmu import fmu_dependencies

    return fmu_dependencies(read_model_description(str(spec.fmu)))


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
        fmus = ensure_fmus(scenario.component_types, fmu_dir)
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
                            index[d], scenario.components[d].ports[dv].value_reference,
                            *scenario.transforms.get(k, (1.0, 0.0)))
                 for k, (s, sv, d, dv) in enumerate(scenario.connections)]
        events = []
        for ev in scenario.events:
            ports = ev["ports"]
            is_input = ports[0].causality == "input"
            values = ev["values"]
            if ev["action"] == "reset" and not is_input:
                spec = scenario.components[ev["component"]]
                values = np.array([start_value(spec, p) for p in ports])
            events.append(Event(event_step(ev["time"], scenario.start, scenario.step),
                                index[ev["component"]], tuple(p.value_reference for p in ports),
                                ev["action"], tuple(float(v) for v in values), is_input))
        metric_signals = [m.signal for m in scenario.metrics]
        metric_signals += [m.reference for m in scenario.metrics if isinstance(m.reference, str)]
        recording = Recording(decimation=scenario.decimation,
                              full_rate=list(dict.fromkeys(metric_signals)))
        guarded = [f"{n}.{v}" for n, spec in scenario.components.items() if spec.type
                   for v in components.get(spec.type).violation_outputs]
        recording.full_rate = list(dict.fromkeys(recording.full_rate + guarded))
        by_comp: dict[int, list[str]] = {}
        typed: dict[tuple[int, str], list[str]] = {}   # non-Real: recorded after the Real ones
        for full in dict.fromkeys(scenario.record + guarded):
            comp, _, var = full.partition(".")
            kind = scenario.components[comp].ports[var].type
            if kind == "Real":
                by_comp.setdefault(index[comp], []).append(var)
            else:
                typed.setdefault((index[comp], kind), []).append(var)
        for i, variables in by_comp.items():
            ports = scenario.components[names[i]].ports
            recording.vrs[i] = np.array([ports[v].value_reference for v in variables],
                                        dtype=np.intp)
            recording.names += [f"{names[i]}.{v}" for v in variables]
        for (i, kind), variables in typed.items():
            ports = scenario.components[names[i]].ports
            recording.typed.append((i, kind, np.array([ports[v].value_reference
                                                       for v in variables], dtype=np.intp)))
            recording.names += [f"{names[i]}.{v}" for v in variables]
        order = [index[n] for n in scenario.order] if scenario.order else None
        return Master(slaves, conns, scenario.start, scenario.stop, scenario.step,
                      scenario.algorithm, [scenario.components[n].step_multiple for n in names],
                      order, events, recording)
    except BaseException:
        for slave in slaves:
            slave.close()
        raise


def start_value(spec: ComponentSpec, port: Port) -> float:
    """A parameter's value at the start of a run: the scenario's, else the declared start."""
    if port.name in spec.parameters:
        return float(spec.parameters[port.name])
    element = split_element(port.name)
    if element is not None and element[0] in spec.parameters:
        base = np.asarray(spec.parameters[element[0]], dtype=float).ravel()
        members = spec.groups[element[0]]
        return float(np.broadcast_to(base, (len(members),))[members.index(port.name)])
    return float(port.start)


def create_slave(spec: ComponentSpec, fmus: dict[str, Path]) -> Slave:
    """The slave of one scenario component: an FMU (a file component, or an l1fmu type listed
    in ``fmus``) or the in-process component."""
    path = spec.fmu if spec.fmu is not None else fmus.get(spec.component_type)
    if path is not None:
        from .fmu import FmuSlave

        return FmuSlave(spec.name, path)
    return DirectSlave(spec.name, components.create(spec.component_type))
