"""
Without the ``ros`` extra: every command's ``--help``, and each ROS command's one line.

The environment is built as ``pip install .`` without extras builds one: a virtual
environment holding exactly the distributions the package requires (its
``install_requires``, followed through theirs), linked from the project's own
environment rather than downloaded again, and its installed data files. No import is
blocked or faked: rclpy and the message packages are simply not there.
"""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys

from helpers import linked_environment, required_distributions
import pytest
import rps_force_monitor.entry as entry

# Every console script, as setup.py's entry points name it, with the function it runs.
COMMANDS = {'rps-force-monitor': 'monitor', 'rps-force-demo': 'demo', 'rps-bag-play': 'play',
            'rps-bag-record': 'record', 'rps-force-replay': 'replay', 'rps-force-fleet': 'fleet',
            'rps-force-identify': 'identify', 'rps-force-map': 'map_',
            'rps-force-solve': 'solve'}


@pytest.fixture(scope='module')
def bare(tmp_path_factory) -> Path:
    """Return the Python of an environment with the package and its requirements only."""
    root = tmp_path_factory.mktemp('without_ros')
    python = linked_environment(root / 'venv', required_distributions(['rps_force_monitor']))
    share = Path(sys.prefix) / 'share' / 'rps_force_monitor'
    (root / 'venv' / 'share').mkdir(exist_ok=True)
    (root / 'venv' / 'share' / 'rps_force_monitor').symlink_to(share)
    assert subprocess.run([python, '-c', 'import rclpy'], capture_output=True).returncode == 1
    assert subprocess.run([python, '-c', 'import sensor_msgs'], capture_output=True
                          ).returncode == 1
    return python


def _command(python: Path, name: str, *args: str) -> subprocess.CompletedProcess[str]:
    """Run a console script as pip writes it: its entry point's function, its name argv[0]."""
    script = (f'import sys; sys.argv[0] = {name!r}; '
              f'from rps_force_monitor.entry import {COMMANDS[name]}; '
              f'sys.exit({COMMANDS[name]}())')
    return subprocess.run([str(python), '-c', script, *args], capture_output=True, text=True,
                          timeout=120, check=False, cwd='/', env=dict(os.environ))


@pytest.mark.parametrize('name', sorted(COMMANDS))
def test_every_command_helps_without_ros(bare, name):
    run = _command(bare, name, '--help')
    assert run.returncode == 0 and run.stderr == '', run.stderr
    assert run.stdout.startswith(f'usage: {name}'), run.stdout[:200]


@pytest.mark.parametrize('name, args', [
    ('rps-force-monitor', []),
    ('rps-force-monitor', ['--ros-args', '-p', 'autostart:=false']),
    ('rps-force-demo', ['--duration', '1']),
    ('rps-bag-record', ['OUT']),
])
def test_a_ros_command_says_in_one_line_how_to_get_ros(bare, tmp_path, name, args):
    run = _command(bare, name, *[str(tmp_path / a) if a == 'OUT' else a for a in args])
    assert run.returncode == entry.EXIT_NO_ROS and run.stdout == '', run.stdout
    assert run.stderr.count('\n') == 1 and 'Traceback' not in run.stderr, run.stderr
    assert run.stderr.startswith(f'ERROR: {name} needs ROS 2, which is not installed here '
                                 "(No module named '"), run.stderr
    assert "pip install '.[ros]'" in run.stderr and 'ROS 2 Jazzy installation' in run.stderr
    assert not (tmp_path / 'OUT').exists() and not list(tmp_path.iterdir())


def test_play_names_the_message_package_and_the_extra(bare, tmp_path):
    from bag_helpers import joint_state, T0, write_bag
    bag = write_bag(tmp_path / 'in', [('/joint_states', T0, joint_state(T0, [0.3] * 3))])
    run = _command(bare, 'rps-bag-play', str(bag))
    assert run.returncode == 2 and run.stderr.count('\n') == 1, run.stderr
    assert run.stderr.startswith('ERROR: /joint_states carries sensor_msgs/msg/JointState, '
                                 "which is not installed here: No module named 'sensor_msgs'")
    assert "pip install '.[ros]'" in run.stderr


def test_the_offline_commands_run_without_ros(bare, tmp_path):
    """The solve and the replay need no ROS: they run in the same environment."""
    run = _command(bare, 'rps-force-solve', '--lengths', '0.5', '0.5', '0.5')
    assert run.returncode == 0, run.stderr
    assert 'condition number 4.137' in run.stdout
    from bag_helpers import joint_state, T0, wrench, write_bag
    bag = write_bag(tmp_path / 'in', [('/platform_wrench', T0, wrench(T0, [0, 0, -50, 0, 0, 0])),
                                      ('/joint_states', T0, joint_state(T0, [0.5] * 3))])
    run = _command(bare, 'rps-force-replay', str(bag), '--output', str(tmp_path / 'out'))
    assert run.returncode == 0, run.stderr
    assert 'cycles read 1, solved 1' in run.stdout
