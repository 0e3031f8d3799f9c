"""Build the small C FMUs of tests/fixtures/init_order: a plant that publishes its initial state
only when initialisation mode is left (``late_init_plant``) and a direct-feedthrough block
(``feedthrough``). Used by tests/test_init_order.py and tests/test_loops.py; runnable by hand::

    python tests/c_fixtures.py /tmp/out     # writes late_init_plant.fmu and feedthrough.fmu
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


if __name__ == "__main__":  # pragma: no cover
    out = sys.argv[1] if len(sys.argv) > 1 else "."
    print(build_late_init_plant(out), build_feedthrough(out))
