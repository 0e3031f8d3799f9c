"""Build the third-party C plant FMU of tests/fixtures/c_plant (a rotary positioning stage).

The FMU contains no Python: ``modelDescription.xml`` and one shared library compiled from
``plant.c`` with the system C compiler against fmpy's FMI 2.0 headers. Used by
tests/test_third_party.py and tests/test_steploop.py, which share ``stage_scenario``; runnable by
hand too::

    python tests/c_plant.py /tmp/out      # writes /tmp/out/rotary_stage.fmu
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy

H = 1e-3
STEP = 0.5            # rad, the set-point
DELTA_EX = 0.5        # rad, position-error barrier of the controller
DELTA_EV = 0.5        # rad/s, velocity-error barrier (tighter than the blf_1dof default 1.5)
E_X0 = 0.4            # rad, initial position error: the barrier starts 80 % used
FAIL_AT = 0.5         # s
FAILURES = {  # fail_mode: (call, status, time of the failure in the message, s)
    1: ("fmi2DoStep", "fmi2Discard", "0.5"),
    2: ("fmi2DoStep", "fmi2Error", "0.5"),
    3: ("fmi2DoStep", "fmi2Fatal", "0.5"),
    4: ("fmi2GetReal", "non-finite value", "0.501"),   # the output read after the 0.5 s step
}



SOURCE_DIR = Path(__file__).resolve().parent / "fixtures" / "c_plant"
MODEL_IDENTIFIER = "rotary_stage"
_ZIP_TIME = (2020, 1, 1, 0, 0, 0)


def _compiler() -> str:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise RuntimeError("no C compiler (cc or gcc) on PATH: the C plant FMU cannot be built")
    return cc


def compile_library(sources: list[Path]) -> bytes:
    """A shared library compiled with warnings as errors against fmpy's FMI headers and the
    headers beside the sources."""
    headers = [f"-I{Path(fmpy.__file__).parent / 'c-code'}",
               *(f"-I{folder}" for folder in dict.fromkeys(Path(s).parent for s in sources))]
    with tempfile.TemporaryDirectory() as tmp:
        lib = Path(tmp) / "lib.so"
        subprocess.run([_compiler(), "-shared", "-fPIC", "-O2", "-std=c99", "-Wall", "-Wextra",
                        "-Werror", *headers, "-o", str(lib), *map(str, sources), "-lm"],
                       check=True, capture_output=True, text=True)
        return lib.read_bytes()


def write_fmu(path: Path, files: dict[str, bytes]) -> Path:
    """A zip archive of ``files`` (archive name -> content) with fixed timestamps."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for arcname, data in files.items():
            info = zipfile.ZipInfo(arcname, _ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, data)
    return path


def build_c_plant(dest_dir: str | Path) -> Path:
    """Compile ``plant.c`` and zip ``dest_dir/rotary_stage.fmu``; return its path."""
    return build_c_fmu(dest_dir, MODEL_IDENTIFIER, SOURCE_DIR / "plant.c",
                       (SOURCE_DIR / "modelDescription.xml").read_bytes())


def build_c_fmu(dest_dir: str | Path, model_identifier: str, source: Path | list[Path],
                model_description: bytes) -> Path:
    """Compile C files (warnings as errors) into ``dest_dir/<model_identifier>.fmu``.

    The archive holds ``modelDescription.xml`` and the binary,
    ``binaries/linux64/<model_identifier>.so`` (FMI 2.0) or
    ``binaries/x86_64-linux/<model_identifier>.so`` (an FMI 3.0 model description), with fixed
    timestamps (the zip is reproducible for one compiler output). Headers next to the sources
    and fmpy's FMI 2.0 and 3.0 headers are on the include path.
    """
    dest_dir = Path(dest_dir)
    dest_dir.mkdir(parents=True, exist_ok=True)
    version = ET.fromstring(model_description).get("fmiVersion", "")
    platform = "x86_64-linux" if version.startswith("3.") else "linux64"
    sources = [source] if isinstance(source, Path) else source
    return write_fmu(dest_dir / f"{model_identifier}.fmu", {
        "modelDescription.xml": model_description,
        f"binaries/{platform}/{model_identifier}.so": compile_library(sources)})


if __name__ == "__main__":  # pragma: no cover
    print(build_c_plant(sys.argv[1] if len(sys.argv) > 1 else "."))


def stage_scenario(plant: Path, stop: float, plant_parameters: dict | None = None) -> dict:
    """The rotary stage under our blf_1dof controller, stepping to STEP rad at t = 0.

    The plant's own names are wired to the controller's ports by the connections; the
    controller's nominal model is the plant's datasheet (M_nom = J, D_nom = b).
    """
    return {
        "title": "Third-party rotary stage (C FMU) under the BLF controller",
        "connections": ["ref.r -> ctrl.r", "plant.angle -> ctrl.eta", "plant.rate -> ctrl.nu",
                        "ctrl.tau -> plant.torque"],
        "experiment": {"start": 0.0, "stop": stop, "step": H},
        "algorithm": {"kind": "gauss-seidel", "order": ["ref", "plant", "ctrl"]},
        "components": {
            "ref": {"type": "reference_1", "parameters": {"offset": [STEP]}},
            "plant": {"fmu": str(plant),
                      "parameters": {"J": 2.0, "b": 0.8, "k": 1.5, "angle0": 0.0,
                                     **(plant_parameters or {})}},
            "ctrl": {"type": "blf_1dof",
                     "parameters": {"M_nom": [2.0], "D_nom": [0.8], "delta_ex": [DELTA_EX],
                                    "delta_ev": [DELTA_EV], "e_x0": [E_X0]}},
        },
    }
