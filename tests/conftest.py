"""Shared fixtures: FMUs exported once per test session into a temporary folder."""

from __future__ import annotations

from pathlib import Path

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
