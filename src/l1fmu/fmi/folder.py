"""A folder of l1fmu's FMUs: which are missing or stale, and exporting those before a run."""

from __future__ import annotations

import sys
from pathlib import Path

from ..paths import output_folder
from .export import DEFAULT_FOLDER, build_digest, export, fmu_path, folder_lock, read_build_info


def stale_fmus(component_types: list[str], folder: Path) -> dict[str, str]:
    """The FMUs of ``component_types`` in ``folder`` that ``l1fmu export`` would build
    differently now, each with the reason: missing, unreadable, or stale, where the build digest
    recorded in the FMU (``resources/l1fmu_build.json``) differs from today's
    (``l1fmu.fmi.export.build_digest``: its carried code, native layer, loader, pythonfmu's
    version or Python's minor version changed)."""
    digest = build_digest()
    todo = {}
    for ctype in dict.fromkeys(component_types):
        path = fmu_path(ctype, folder)
        if not path.is_file():
            todo[ctype] = "missing"
            continue
        info = read_build_info(path)
        if info is None:
            todo[ctype] = "stale: exported by an earlier l1fmu (no build record)"
        elif info.get("build") != digest:
            todo[ctype] = ("stale: its code or native layer differs from what `l1fmu export` "
                           "builds now")
    return todo


def ensure_fmus(component_types: list[str], fmu_dir: Path | None) -> dict[str, Path]:
    """FMUs of l1fmu component types in ``fmu_dir`` (default ``fmus``), exporting those missing
    or stale (``stale_fmus``) first, in one export.

    One process at a time exports into a folder (``l1fmu.fmi.export.folder_lock``): a process
    that finds another one exporting waits, then exports only what is still missing or stale.
    """
    folder = Path(fmu_dir) if fmu_dir is not None else DEFAULT_FOLDER
    paths = {t: fmu_path(t, folder) for t in dict.fromkeys(component_types)}
    if stale_fmus(list(paths), folder):
        output_folder(folder, "the FMU folder (--fmu-dir)")
        with folder_lock(folder):  # another process may be exporting them: wait, look again
            todo = stale_fmus(list(paths), folder)
            for ctype, reason in todo.items():
                print(f"exporting {paths[ctype]} ({reason})", file=sys.stderr)
            if todo:
                export(list(todo), folder)
    return paths
