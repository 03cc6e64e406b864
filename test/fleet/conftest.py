"""The fleet tests' parameters (the replay tests' mechanism with ratings) and bags."""

from __future__ import annotations

from fleet_helpers import FLEET_PARAMS, write_fleet
import pytest
from rps_force_monitor import Mechanism


@pytest.fixture()
def params_file(tmp_path):
    path = tmp_path / 'params.yaml'
    path.write_text(FLEET_PARAMS)
    return path


@pytest.fixture()
def mechanism(params_file):
    return Mechanism.from_params_file(params_file)


@pytest.fixture()
def fleet(tmp_path, mechanism):
    """Three good bags under tmp_path/archive, by machine."""
    return write_fleet(tmp_path / 'archive', mechanism)
