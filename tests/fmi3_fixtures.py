"""Build the C FMUs of tests/fixtures/fmi3: an FMI 3.0 linear plant with array ports shaped like
the Reference StateSpace (``statespace``), its FMI 2.0 twin (``statespace2``, the same model with
scalar elements) and an FMI 3.0 feedthrough block shaped like the Reference Feedthrough
(``feedthrough3``). Used by tests/test_fmi3.py and benchmarks/bench_fmi3.py; runnable by hand::

    python tests/fmi3_fixtures.py /tmp/out
"""

from __future__ import annotations

import sys
from pathlib import Path

from c_plant import build_c_fmu

SOURCE_DIR = Path(__file__).resolve().parent / "fixtures" / "fmi3"
STUBS = SOURCE_DIR.parent / "gain3" / "stubs.c"
"""The FMI 3.0 functions a fixture does not define (weak symbols returning fmi3Error)."""


def build_statespace(dest_dir: str | Path) -> Path:
    """``dest_dir/statespace.fmu`` (FMI 3.0): x' = A x + B u, y = C x + D u, 1 input, 2 states,
    2 outputs."""
    return build_c_fmu(dest_dir, "statespace", [SOURCE_DIR / "statespace.c", STUBS],
                       (SOURCE_DIR / "statespace.xml").read_bytes())


def build_statespace2(dest_dir: str | Path) -> Path:
    """``dest_dir/statespace2.fmu``: the FMI 2.0 twin of ``statespace`` (the same bits)."""
    return build_c_fmu(dest_dir, "statespace2", SOURCE_DIR / "statespace2.c",
                       (SOURCE_DIR / "statespace2.xml").read_bytes())


def build_feedthrough3(dest_dir: str | Path) -> Path:
    """``dest_dir/feedthrough3.fmu`` (FMI 3.0): each output is its input."""
    return build_c_fmu(dest_dir, "feedthrough3", [SOURCE_DIR / "feedthrough.c", STUBS],
                       (SOURCE_DIR / "feedthrough.xml").read_bytes())


if __name__ == "__main__":  # pragma: no cover
    out = sys.argv[1] if len(sys.argv) > 1 else "."
    print(build_statespace(out), build_statespace2(out), build_feedthrough3(out))
