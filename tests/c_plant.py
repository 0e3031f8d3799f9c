"""Build the third-party C plant FMU of tests/fixtures/c_plant (a rotary positioning stage).

The FMU contains no Python: ``modelDescription.xml`` and one shared library compiled from
``plant.c`` with the system C compiler against fmpy's FMI 2.0 headers. Used by
tests/test_third_party.py; runnable by hand too::

    python tests/c_plant.py /tmp/out      # writes /tmp/out/rotary_stage.fmu
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import fmpy

SOURCE_DIR = Path(__file__).resolve().parent / "fixtures" / "c_plant"
MODEL_IDENTIFIER = "rotary_stage"
_ZIP_TIME = (2020, 1, 1, 0, 0, 0)


def _compiler() -> str:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise RuntimeError("no C compiler (cc or gcc) on PATH: the C plant FMU cannot be built")
    return cc


def build_c_plant(dest_dir: str | Path) -> Path:
    """Compile ``plant.c`` and zip ``dest_dir/rotary_stage.fmu``; return its path.

    The archive holds ``modelDescription.xml`` and ``binaries/linux64/rotary_stage.so``, with
    fixed timestamps (the zip is reproducible for one compiler output).
    """
    dest_dir = Path(dest_dir)
    dest_dir.mkdir(parents=True, exist_ok=True)
    headers = Path(fmpy.__file__).parent / "c-code"
    with tempfile.TemporaryDirectory() as tmp:
        lib = Path(tmp) / f"{MODEL_IDENTIFIER}.so"
        subprocess.run([_compiler(), "-shared", "-fPIC", "-O2", "-std=c99", "-Wall", "-Wextra",
                        "-Werror", f"-I{headers}", "-o", str(lib), str(SOURCE_DIR / "plant.c"),
                        "-lm"], check=True, capture_output=True, text=True)
        fmu = dest_dir / f"{MODEL_IDENTIFIER}.fmu"
        with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as zf:
            for arcname, path in (("modelDescription.xml", SOURCE_DIR / "modelDescription.xml"),
                                  (f"binaries/linux64/{MODEL_IDENTIFIER}.so", lib)):
                info = zipfile.ZipInfo(arcname, _ZIP_TIME)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, path.read_bytes())
    return fmu


if __name__ == "__main__":  # pragma: no cover
    print(build_c_plant(sys.argv[1] if len(sys.argv) > 1 else "."))
