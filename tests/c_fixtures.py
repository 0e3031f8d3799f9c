"""Build the small C FMUs of tests/fixtures/init_order: a plant that publishes its initial state
only when initialisation mode is left (``late_init_plant``), a direct-feedthrough block
(``feedthrough``) and a 6-DOF plant with scalar names (``axes6``). Used by
tests/test_init_order.py, tests/test_loops.py and tests/test_transforms.py; runnable by hand::

    python tests/c_fixtures.py /tmp/out     # writes late_init_plant.fmu, feedthrough.fmu, axes6.fmu
"""

from __future__ import annotations

import sys
from pathlib import Path

from c_plant import build_c_fmu

SOURCE_DIR = Path(__file__).resolve().parent / "fixtures" / "init_order"


def build_late_init_plant(dest_dir: str | Path) -> Path:
    """``dest_dir/late_init_plant.fmu``: J angle'' = torque - b angle', state published on exit."""
    return build_c_fmu(dest_dir, "late_init_plant", SOURCE_DIR / "late_init_plant.c",
                       (SOURCE_DIR / "late_init_plant.xml").read_bytes())


def build_feedthrough(dest_dir: str | Path, declare_dependencies: bool = True) -> Path:
    """``dest_dir/feedthrough.fmu``: y = gain u + offset (feedthrough), z = u delayed one step.

    With ``declare_dependencies=False`` the ModelStructure outputs carry no ``dependencies``
    attribute (FMI 2.0: each output then depends on every input, z included).
    """
    xml = (SOURCE_DIR / "feedthrough.xml").read_text()
    if not declare_dependencies:
        xml = xml.replace('<Unknown index="2" dependencies="1"/>', '<Unknown index="2"/>')
        xml = xml.replace('<Unknown index="3" dependencies=""/>', '<Unknown index="3"/>')
    return build_c_fmu(dest_dir, "feedthrough", SOURCE_DIR / "feedthrough.c", xml.encode())


AXES6_INPUTS = ("Fx", "Fy", "Fz", "Mx", "My", "Mz")
AXES6_POSE = ("N", "E", "D", "roll", "pitch", "yaw")
AXES6_RATE = ("u", "v", "w", "p", "q", "r")


def _axes6_description() -> bytes:
    """The model description of ``axes6.c``: its variables in value-reference order."""
    units = ("N",) * 3 + ("N.m",) * 3
    rows = [(n, "input", "continuous", u, ' start="0.0"') for n, u in zip(AXES6_INPUTS, units)]
    out_units = ("m",) * 3 + ("rad",) * 3 + ("m/s",) * 3 + ("rad/s",) * 3
    rows += [(n, "output", "continuous", u, "") for n, u in
             zip(AXES6_POSE + AXES6_RATE, out_units)]
    rows += [(f"{base}[{i}]", "parameter", "fixed", "", f' start="{start}"')
             for base, start in (("mass", 1.0), ("damping", 0.0)) for i in range(1, 7)]
    variables = []
    for vr, (name, causality, variability, unit, start) in enumerate(rows):
        initial = ' initial="exact"' if causality == "parameter" else \
            ' initial="calculated"' if causality == "output" else ""
        unit = f' unit="{unit}"' if unit else ""
        variables.append(f'    <ScalarVariable name="{name}" valueReference="{vr}" '
                         f'causality="{causality}" variability="{variability}"{initial} '
                         f'description="{name}"><Real{unit}{start}/></ScalarVariable>')
    outputs = range(7, 19)  # 1-based indices of the outputs
    parameters = " ".join(str(i) for i in range(19, 31))
    return "\n".join([
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<fmiModelDescription fmiVersion="2.0" modelName="axes6" '
        'guid="{3f9a2c1e-6b7d-4e0a-9c5b-8d2e1f4a7b60}" description="Six damped masses" '
        'generationTool="hand-written C" variableNamingConvention="structured" '
        'numberOfEventIndicators="0">',
        '  <CoSimulation modelIdentifier="axes6" canHandleVariableCommunicationStepSize="true"/>',
        '  <UnitDefinitions>',
        *(f'    <Unit name="{u}"><BaseUnit {b}/></Unit>' for u, b in (
            ("N", 'kg="1" m="1" s="-2"'), ("N.m", 'kg="1" m="2" s="-2"'), ("m", 'm="1"'),
            ("rad", 'rad="1"'), ("m/s", 'm="1" s="-1"'), ("rad/s", 'rad="1" s="-1"'))),
        '  </UnitDefinitions>',
        '  <ModelVariables>', *variables, '  </ModelVariables>',
        '  <ModelStructure>',
        '    <Outputs>', *(f'      <Unknown index="{i}" dependencies=""/>' for i in outputs),
        '    </Outputs>',
        '    <InitialUnknowns>',
        *(f'      <Unknown index="{i}" dependencies="{parameters}"/>' for i in outputs),
        '    </InitialUnknowns>',
        '  </ModelStructure>',
        '</fmiModelDescription>', ""]).encode()


def build_axes6(dest_dir: str | Path) -> Path:
    """``dest_dir/axes6.fmu``: six decoupled damped masses with scalar names (Fx..Mz in,
    N, E, D, roll, pitch, yaw and u..r out; ``mass`` and ``damping`` 6-vector parameters)."""
    return build_c_fmu(dest_dir, "axes6", SOURCE_DIR / "axes6.c", _axes6_description())


if __name__ == "__main__":  # pragma: no cover
    out = sys.argv[1] if len(sys.argv) > 1 else "."
    print(build_late_init_plant(out), build_feedthrough(out), build_axes6(out))
