"""Shared fixtures: the installed package, its paper configuration and seeded random states."""

from __future__ import annotations

import os
from pathlib import Path
import sys

import pytest

SOURCE_TREE = Path(__file__).resolve().parents[1]
# `colcon test` runs `python -m pytest` from the source folder, which puts that folder
# first on sys.path: take it off, so that the package under test is the installed one
# (the workspace's install space, or the project's virtual environment).
sys.path[:] = [p for p in sys.path if Path(p or '.').resolve() != SOURCE_TREE]

import rps_force_monitor  # noqa: E402 (after the path is mended)
from rps_force_monitor import Mechanism  # noqa: E402
from rps_force_monitor.params.share import share_directory  # noqa: E402

# DDS stays on this host, in a domain of this run's own (docs/interfaces.md). Set before
# any test imports rclpy; the processes the tests start inherit it.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
if os.environ.get('PYTEST_XDIST_WORKER', '').startswith('gw'):
    # A DDS domain of its own for each parallel worker (pytest-xdist's gw0, gw1, ...): its
    # nodes and probes never discover another worker's, nor fill its participant ids.
    _worker = int(os.environ['PYTEST_XDIST_WORKER'][2:])
    os.environ['ROS_DOMAIN_ID'] = str(10 + (int(os.environ['ROS_DOMAIN_ID']) - 9 + _worker) % 90)


def pytest_sessionstart(session: pytest.Session) -> None:
    """Refuse to test the source tree by accident: the suite checks the installed package."""
    package_dir = Path(rps_force_monitor.__file__).resolve().parent
    if package_dir == SOURCE_TREE / 'rps_force_monitor':
        raise pytest.UsageError(
            'rps_force_monitor was imported from the source tree, not the installed package: '
            'run ./scripts/test, or colcon test in a workspace where it is built')


@pytest.fixture(scope='session')
def paper_params_file() -> Path:
    path = share_directory() / 'config' / 'paper_3rps.yaml'
    assert path.is_file(), f'installed config missing: {path}'
    return path


@pytest.fixture()
def paper(paper_params_file: Path) -> Mechanism:
    return Mechanism.from_params_file(paper_params_file)


@pytest.fixture()
def heavy() -> Mechanism:
    """Give the paper's geometry masses, off-centre mass centres and full inertia tensors."""
    from helpers import heavy_config
    return Mechanism(heavy_config())
