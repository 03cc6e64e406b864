"""One lint truth: the ament linters a ROS user's ``colcon test`` runs, and mypy on the core."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = [str(ROOT / p) for p in ('rps_force_monitor', 'test', 'bench', 'launch', 'setup.py')
           if (ROOT / p).exists()]


@pytest.mark.linter
def test_flake8():
    from ament_flake8.main import main_with_errors
    rc, errors = main_with_errors(argv=SOURCES)
    assert rc == 0, f'Found {len(errors)} code style errors / warnings:\n' + '\n'.join(errors)


@pytest.mark.linter
def test_pep257():
    from ament_pep257.main import main
    assert main(argv=SOURCES) == 0, 'Found code style errors / warnings'


@pytest.mark.linter
def test_mypy_strict_on_the_core():
    from mypy import api
    stdout, stderr, status = api.run(['--config-file', str(ROOT / 'setup.cfg'),
                                      '--cache-dir', '/dev/null',
                                      str(ROOT / 'rps_force_monitor')])
    assert status == 0, stdout + stderr
