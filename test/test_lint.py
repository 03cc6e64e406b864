"""One lint truth: the ament linters a ROS user's ``colcon test`` runs, and mypy on the core."""

from __future__ import annotations

from pathlib import Path
import re
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = [str(ROOT / p) for p in ('rps_force_monitor', 'test', 'bench', 'launch', 'setup.py')
           if (ROOT / p).exists()]


@pytest.mark.linter
def test_flake8():
    # In a process of its own: flake8 forks its workers, and a fork of this process,
    # whose earlier tests left DDS and executor threads in it, can deadlock on a lock
    # one of them held (it did, once in a run).
    run = subprocess.run([sys.executable, '-m', 'ament_flake8.main', *SOURCES],
                         capture_output=True, text=True, timeout=600, check=False)
    found = [line for line in run.stdout.splitlines() if re.match(r'\S+:\d+:\d+: ', line)]
    assert run.returncode == 0, '\n'.join(['code style errors / warnings:', *found,
                                           run.stdout if not found else '', run.stderr])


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
