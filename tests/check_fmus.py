"""Small third-party FMUs for ``l1fmu check`` and for FMU failures in scenarios, each built
from C with the system compiler:

* FMI 2.0: the rotary stage of tests/fixtures/c_plant (``c_plant.build_c_plant``), repackaged
  with an edited ``modelDescription.xml`` or a replaced binary;
* FMI 3.0: the gain FMU of tests/fixtures/gain3 (``y = k u``, with an FMI 3 ``<Alias>``).
"""

from __future__ import annotations

import re
import zipfile
from pathlib import Path
from collections.abc import Callable

from c_plant import build_c_plant, compile_library, write_fmu

GAIN3_DIR = Path(__file__).resolve().parent / "fixtures" / "gain3"


def stage_files(folder: Path) -> dict[str, bytes]:
    """The archive members of the rotary-stage FMU (FMI 2.0), built into ``folder``."""
    with zipfile.ZipFile(build_c_plant(folder)) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


def gain3_library() -> bytes:
    """The shared library of the gain FMU (FMI 3.0 functions only)."""
    return compile_library([GAIN3_DIR / "gain.c", GAIN3_DIR / "stubs.c"])


def gain3_files() -> dict[str, bytes]:
    """The archive members of the gain FMU (FMI 3.0)."""
    return {"modelDescription.xml": (GAIN3_DIR / "modelDescription.xml").read_bytes(),
            "binaries/x86_64-linux/gain.so": gain3_library()}


def variant(files: dict[str, bytes], path: Path, edit: Callable[[str], str] | None = None,
            members: dict[str, bytes | None] | None = None) -> Path:
    """``files`` written to ``path`` with ``edit`` applied to modelDescription.xml and each of
    ``members`` (archive name -> content) replaced, or removed when None."""
    out = dict(files)
    if edit is not None:
        out["modelDescription.xml"] = edit(out["modelDescription.xml"].decode()).encode()
    for name, data in (members or {}).items():
        if data is None:
            out.pop(name)
        else:
            out[name] = data
    return write_fmu(path, out)


def without_descriptions(text: str) -> str:
    """A model description whose variables have no description (the FMU keeps its own)."""
    head, sep, tail = text.partition("<ModelVariables>")
    return head + sep + re.sub(r'\s+description="[^"]*"', "", tail)


TYPED_VARIABLES = """
    <ScalarVariable name="verbose" valueReference="0" causality="parameter" variability="fixed"
                    initial="exact" description="Boolean parameter (declared only)">
      <Boolean start="false"/>
    </ScalarVariable>
    <ScalarVariable name="label" valueReference="0" causality="parameter" variability="fixed"
                    initial="exact" description="String parameter (declared only)">
      <String start="stage"/>
    </ScalarVariable>
    <ScalarVariable name="mode" valueReference="1" causality="parameter" variability="fixed"
                    initial="exact" description="Enumeration parameter (declared only)">
      <Enumeration declaredType="Mode" start="1"/>
    </ScalarVariable>
  </ModelVariables>"""
MODE_TYPE = """<TypeDefinitions>
    <SimpleType name="Mode"><Enumeration><Item name="hold" value="1"/><Item name="track" value="2"/>
    </Enumeration></SimpleType>
  </TypeDefinitions>

  <LogCategories>"""


def with_typed_variables(text: str) -> str:
    """The rotary stage's model description with a Boolean, a String and an Enumeration
    parameter declared (the binary has no such variables: for scenario validation only) and a
    maximum of 10 N.m on the torque input."""
    text = text.replace("  </ModelVariables>", TYPED_VARIABLES, 1)
    text = text.replace("  <LogCategories>", MODE_TYPE, 1)
    return text.replace('<Real unit="N.m" start="0.0"/>', '<Real unit="N.m" start="0.0" max="10"/>')
