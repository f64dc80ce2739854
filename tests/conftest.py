"""Shared fixtures: the valve FMU, built once per test session (or $VALVE_FMU)."""

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
for folder in (ROOT / "src", ROOT / "fmu_src"):  # without `pip install -e .`
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))


@pytest.fixture(scope="session")
def valve_fmu(tmp_path_factory):
    """Path of the FMU: $VALVE_FMU if set, else a fresh build in a temporary folder."""
    given = os.environ.get("VALVE_FMU")
    if given:
        path = Path(given)
        if not path.is_file():
            pytest.fail(f"VALVE_FMU={given} is not a file")
        return path
    from valve_tools.packaging.build import build_fmu
    return build_fmu(tmp_path_factory.mktemp("fmu") / "valve.fmu")
