"""The package in a normal colcon workspace: it builds, installs where ros2 run looks, and runs."""

from __future__ import annotations

import os
from pathlib import Path
import re
import shutil
import subprocess

from helpers import installed_command, linked_environment, required_distributions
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


# package.xml's rosdep keys that are not ROS packages, as the pip distributions that
# provide them; a ROS package is the distribution that provides its Python module here.
_PIP_OF_ROSDEP = {'python3-numpy': 'numpy', 'python3-numba': 'numba', 'python3-yaml': 'PyYAML',
                  'python3-matplotlib': 'matplotlib', 'python3-pytest': 'pytest',
                  'python3-scipy': 'scipy', 'python3-mypy': 'mypy',
                  'python3-packaging': 'packaging',
                  'python3-colcon-common-extensions': 'colcon-common-extensions'}
# What package.xml's comment names as pip-only exec dependencies (no rosdep key).
_PIP_ONLY_EXEC = ('rosbags', 'apsw', 'lz4')
# ROS packages PyPI has no wheel of: the launch file's, and tf2_msgs (which the suite builds
# into the project's environment when it can: then it is linked like the rest).
_NOT_ON_PYPI = {'launch', 'launch_ros', 'tf2_msgs'}


def _package_xml_distributions():
    """Return the distributions package.xml's dependencies are here, and its comments' text."""
    from importlib.metadata import packages_distributions
    import xml.etree.ElementTree as ElementTree
    tree = ElementTree.parse(ROOT / 'package.xml')
    keys = [e.text for e in tree.getroot() if e.tag.endswith('depend')]
    provided = packages_distributions()
    names, missing = [], []
    for key in keys:
        if key in _PIP_OF_ROSDEP:
            names.append(_PIP_OF_ROSDEP[key])
        elif key in provided:
            names.append(provided[key][0])
        else:
            missing.append(key)
    text = (ROOT / 'package.xml').read_text(encoding='utf-8')
    return names, set(missing), text


def test_colcon_test_runs_with_package_xml_dependencies_only(tmp_path):
    """
    An environment of package.xml's dependencies alone: colcon test collects the whole suite.

    As ``rosdep install`` then ``colcon test`` would on a ROS machine: the distributions
    package.xml names (and what they require; rclpy with its DDS), the pip-only ones its
    comment names, setuptools to build, linked from the project's environment. Nothing
    else: rainflow, mcap, pyarrow and the rest of setup.py's test extra are not there,
    and the tests that need them skip, saying so.
    """
    names, missing, text = _package_xml_distributions()
    assert {'launch', 'launch_ros'} <= missing <= _NOT_ON_PYPI
    assert all(name in text for name in _PIP_ONLY_EXEC)
    python = linked_environment(tmp_path / 'venv', required_distributions(
        [*names, *_PIP_ONLY_EXEC, 'setuptools'], extras={'ros_jazzy_rclpy': 'fastrtps'}))
    absent = subprocess.run([python, '-c', 'import rainflow'], capture_output=True)
    assert absent.returncode == 1  # the test extra is not there
    ws = tmp_path / 'ws'
    shutil.copytree(ROOT, ws / 'src' / 'rps_force_monitor', ignore=_SKIP)
    colcon = [str(python), '-c', 'import sys; from colcon_core.command import main; '
              'sys.exit(main())']
    env = {**os.environ, 'PATH': f'{python.parent}:{os.environ["PATH"]}'}
    env.pop('PYTHONPATH', None)
    build = subprocess.run([*colcon, 'build', '--event-handlers', 'console_direct-'], cwd=ws,
                           capture_output=True, text=True, timeout=300, env=env)
    assert build.returncode == 0, build.stdout + build.stderr

    def colcon_test(*pytest_args):
        quoted = ' '.join(f'"{a}"' for a in colcon)
        return subprocess.run(
            ['bash', '-c', f'. "{ws}/install/setup.sh" && {quoted} test --packages-select '
             'rps_force_monitor --event-handlers console_direct+ --pytest-args '
             + ' '.join(pytest_args)], cwd=ws, capture_output=True, text=True, timeout=600,
            env=env)
    collected = colcon_test('--collect-only', '-q')
    assert collected.returncode == 0, collected.stdout[-3000:] + collected.stderr[-3000:]
    assert 'error' not in collected.stdout.lower().split('collected')[-1], collected.stdout[-3000:]
    count = int(re.search(r'(\d+) tests? collected', collected.stdout).group(1))
    assert count > 700, collected.stdout[-2000:]
    # Run: the table of the paper passes, the fatigue tests skip naming rainflow.
    run = colcon_test('-rs', 'test/core/test_table1.py', 'test/monitoring/test_fatigue.py')
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert 'rainflow is not installed: pip install rainflow' in run.stdout, run.stdout[-3000:]
    assert re.search(r'\d+ passed, 1 skipped', run.stdout), run.stdout[-2000:]
