"""The data model of a scenario: its components (``ComponentSpec``) and the whole
(``Scenario``), as validation (``scenario_check``) builds them."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import L1fmuError
from ..metrics.evaluate import MetricSpec
from .ordering import Algorithm
from .slave import Port, resolve_ports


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

    @property
    def component_type(self) -> str:
        """The l1fmu component type of a component that is not an FMU file."""
        if self.type is None:
            raise L1fmuError(f"{self.name} is an FMU file, not an l1fmu component type")
        return self.type


@dataclass
class Scenario:
    """A validated scenario. Build a master for it with ``build_master``."""

    source: str
    title: str
    start: float
    stop: float
    step: float
    algorithm: Algorithm
    order: list[str] | None
    components: dict[str, ComponentSpec]
    connections: list[tuple[str, str, str, str]]
    events: list[dict[str, Any]]
    record: list[str]
    decimation: int
    metrics: list[MetricSpec] = field(default_factory=list)
    base_dir: Path = Path(".")
    transforms: dict[int, tuple[float, float]] = field(default_factory=dict)
    """Factor and offset of each scalar connection (by index in ``connections``) that is not
    the identity: its input is ``factor * output + offset``."""
    export_outputs: list[str] = field(default_factory=list)
    """``[export] outputs``: the outputs of the scenario's FMU (docs/scenario-fmu.md); empty:
    the recorded Real variables."""

    @property
    def component_types(self) -> list[str]:
        """The l1fmu component type of each component that is not an FMU file."""
        return [s.type for s in self.components.values() if s.type]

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
            "connections": [self._connection_entry(k) for k in range(len(self.connections))],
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
        if self.export_outputs:
            data["export"] = {"outputs": list(self.export_outputs)}
        return data

    def _connection_entry(self, k: int) -> str | dict[str, Any]:
        """Scalar connection ``k`` in file form: a string, or a table with its transform (unit
        conversion included, hence not converted again)."""
        s, sv, d, dv = self.connections[k]
        if k not in self.transforms:
            return f"{s}.{sv} -> {d}.{dv}"
        factor, offset = self.transforms[k]
        return {"from": f"{s}.{sv}", "to": f"{d}.{dv}", "gain": factor, "offset": offset,
                "suppress_unit_conversion": True}
