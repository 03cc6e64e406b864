"""The replay tests' mechanism: the paper's geometry with masses, offsets and short timeouts."""

from __future__ import annotations

from bag_helpers import REPLAY_PARAMS
import pytest
from rps_force_monitor import Mechanism


@pytest.fixture()
def params_file(tmp_path):
    path = tmp_path / 'params.yaml'
    path.write_text(REPLAY_PARAMS)
    return path


@pytest.fixture()
def mechanism(params_file):
    return Mechanism.from_params_file(params_file)
