"""Shared fixtures: FMUs exported once per test session into a temporary folder."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import fmpy
import pytest

from l1fmu.fmi.export import export, fmu_path


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory) -> Path:
    """A folder with every l1fmu component exported as an FMU (with the native loader)."""
    folder = tmp_path_factory.mktemp("fmus")
    export(out=folder)
    return folder


@pytest.fixture(scope="session")
def fmu_file(fmu_dir):
    """Path of the exported FMU of a component type."""
    return lambda component_type: fmu_path(component_type, fmu_dir)


@pytest.fixture(scope="session")
def native_host(tmp_path_factory) -> Path:
    """The C host of tests/fixtures/fmi_host.c, compiled with the system C compiler."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.fail("no C compiler on this machine: the native-host tests need one")
    out = tmp_path_factory.mktemp("host") / "fmi_host"
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run([cc, "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", f"-I{headers}", "-o",
                    str(out), str(Path(__file__).parent / "fixtures" / "fmi_host.c"), "-ldl",
                    "-lpthread", "-lm"], check=True)
    return out


@pytest.fixture(autouse=True)
def _working_folder_survives():
    """Fail the test that leaves the process in a removed (or another) working folder.

    The working folder is the process's: a test that leaves it removed makes every later
    relative path, numba compile and FMU load of the session fail, far from the cause.
    """
    before = os.getcwd()
    yield
    try:
        after = os.getcwd()
    except FileNotFoundError:
        os.chdir(before)
        pytest.fail(f"the test left the process in a removed working folder (was {before})")
    if after != before:
        os.chdir(before)
        pytest.fail(f"the test left the process in {after} (was {before})")
