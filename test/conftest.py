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


# The longest test files, longest first, from `./scripts/test --durations=0`. In parallel
# each file runs on one worker (--dist loadfile) in the order collected
# (--no-loadscope-reorder): these start first, so that the run ends on short files, not
# on one worker finishing a long one while the other has nothing left.
LONGEST_FIRST = (
    'fleet/test_fleet.py', 'bridge/test_bag_tools.py', 'bag/test_replay_safety.py',
    'ros/test_node_quiet_stop.py', 'test_colcon.py', 'test_readme.py', 'cli/test_warm.py',
    'ros/test_node.py', 'ros/test_node_command.py', 'test_lint.py', 'core/test_compiled.py',
    'cli/test_identify_command.py', 'cli/test_solve_command.py',
    'analysis/test_identification.py', 'cli/test_pose_command.py', 'bag/test_replay.py',
    'ros/test_demo.py', 'cli/test_start_signals.py')


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Put the files of :data:`LONGEST_FIRST` first, in its order; the rest as collected."""
    rank = {SOURCE_TREE / 'test' / name: k for k, name in enumerate(LONGEST_FIRST)}
    missing = [str(path) for path in rank if not path.is_file()]
    if missing:
        raise pytest.UsageError(f'LONGEST_FIRST names no test file: {missing}')
    items.sort(key=lambda item: rank.get(item.path, len(rank)))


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
