"""The package in a normal colcon workspace: it builds, installs where ros2 run looks, and runs."""

from __future__ import annotations

import os
from pathlib import Path
import re
import shutil
import subprocess

from helpers import installed_command
import numpy as np
import pytest
from ros_helpers import MonitorProcess, Probe, unique_namespace
from rps_force_monitor import Mechanism

ROOT = Path(__file__).resolve().parents[1]
_SKIP = shutil.ignore_patterns('.venv', '.git', 'build', 'install', 'log', '__pycache__',
                               '*.egg-info', '.mypy_cache')


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    ws = tmp_path_factory.mktemp('colcon_ws')
    shutil.copytree(ROOT, ws / 'src' / 'rps_force_monitor', ignore=_SKIP)
    run = subprocess.run([installed_command('colcon'), 'build', '--event-handlers',
                          'console_direct-'], cwd=ws, capture_output=True, text=True,
                         timeout=300, check=False)
    assert run.returncode == 0, run.stdout + run.stderr
    # The kernels' cache is per installed source file: a new install compiles them afresh,
    # tens of seconds, as a ROS user's first start would. Once here, as the README tells a
    # colcon user to, not within a test's wait for the node.
    warm = subprocess.run(_in_workspace(ws, 'python3 -m rps_force_monitor.warm'),
                          capture_output=True, text=True, timeout=900, check=False, cwd=ws,
                          env=_venv_path())
    assert warm.returncode == 0, warm.stderr
    assert 'compiled kernels ready in' in warm.stderr, warm.stderr
    return ws


def _venv_path():
    """Return the environment with the project's virtual environment first on PATH."""
    return {**os.environ,
            'PATH': f'{Path(installed_command("colcon")).parent}:' + os.environ['PATH']}


def _in_workspace(ws, command):
    """
    Wrap a shell command: the workspace sourced first, as in a ROS user's terminal.

    Arguments appended to the list reach the command as ``"$@"``.
    """
    return ['bash', '-c', f'. "{ws}/install/setup.sh" && {command}', 'in-workspace']


def test_executables_and_data_land_where_ros_expects(workspace):
    prefix = workspace / 'install' / 'rps_force_monitor'
    executable = prefix / 'lib' / 'rps_force_monitor' / 'force_monitor'
    assert executable.is_file() and os.access(executable, os.X_OK)
    assert (prefix / 'share' / 'rps_force_monitor' / 'package.xml').is_file()
    assert (prefix / 'share' / 'rps_force_monitor' / 'config' / 'paper_3rps.yaml').is_file()
    assert (prefix / 'share' / 'rps_force_monitor' / 'launch'
            / 'force_monitor.launch.py').is_file()
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
            / 'rps_force_monitor').is_file()
    run = subprocess.run(_in_workspace(workspace, (
        'python3 -c "import rps_force_monitor, rps_force_monitor.params.share as c; '
        'print(rps_force_monitor.__file__); print(c.share_directory())"')),
        capture_output=True, text=True, timeout=60, check=False, cwd=workspace,
        env=_venv_path())
    assert run.returncode == 0, run.stderr
    module_file, share = run.stdout.split()
    # The workspace's copy is the one imported, and the ament index finds its share folder.
    assert module_file.startswith(str(prefix))
    assert share == str(prefix / 'share' / 'rps_force_monitor')


def test_installed_executable_runs_with_its_installed_config(workspace):
    prefix = workspace / 'install' / 'rps_force_monitor'
    config = prefix / 'share' / 'rps_force_monitor' / 'config' / 'paper_3rps.yaml'
    namespace = unique_namespace('colcon')
    process = MonitorProcess(config, namespace, command=_in_workspace(
        workspace, f'exec "{prefix}/lib/rps_force_monitor/force_monitor" "$@"'))
    probe = Probe(namespace)
    try:
        probe.wait_for_monitor()
        reference = Mechanism.from_params_file(config)
        lengths = reference.inverse_kinematics(0.35, 0.0, 0.0).lengths[0]
        stamp = 10**12
        probe.send_wrench(stamp, [10, 5, -78.2, 3, 4, 2], 'platform')  # level: same axes
        probe.spin_until(lambda: False, 0.05)
        probe.send_joints(stamp, lengths)
        outputs = probe.wait_cycle(stamp)
        np.testing.assert_allclose(outputs['actuator_forces'].effort,
                                   reference.solve(lengths, [10, 5, -78.2, 3, 4, 2],
                                                   platform_wrench_frame='platform'
                                                   ).actuator_forces, atol=1e-9)
    finally:
        probe.close()
        code, _, err = process.stop()
    assert code == 0, err


def test_colcon_test_tests_the_installed_package(workspace):
    """``colcon test`` runs pytest from the source folder; the suite tests the install space."""
    colcon = installed_command('colcon')
    run = subprocess.run(_in_workspace(workspace, (
        f'"{colcon}" test --packages-select rps_force_monitor --event-handlers console_direct- '
        '--pytest-args test/core/test_table1.py test/cli/test_solve_command.py')),
        cwd=workspace, capture_output=True, text=True, timeout=600, check=False)
    assert run.returncode == 0, run.stdout + run.stderr
    result = subprocess.run([colcon, 'test-result', '--all', '--verbose'], cwd=workspace,
                            capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    tests, errors, failures = map(int, re.search(
        r'(\d+) tests, (\d+) errors?, (\d+) failures?', result.stdout).groups())
    assert tests >= 10 and errors == 0 and failures == 0, result.stdout
