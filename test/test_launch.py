"""
The launch file, as far as it can be checked without ROS 2's ``launch`` (not on PyPI).

It is installed in the package's share folder, parses, and names the installed
executable, the package and a configuration file that exists in the install space. Run
against stand-ins for ``launch`` and ``launch_ros`` (which PyPI lacks: the only mock
here, and why), it describes a LifecycleNode whose command line, as launch_ros builds
it, starts the real node with the namespace, the parameters file, ``autostart``,
``use_sim_time`` and the inputs' remappings given. ``ros2 launch`` itself runs it only
in a ROS 2 installation (README.md).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
import sys
import types

from helpers import installed_command
import pytest
from rps_force_monitor.params.share import share_directory
from rps_force_monitor.params.tables import EXECUTABLES
import yaml

SOURCE = Path(__file__).resolve().parents[1] / 'launch' / 'force_monitor.launch.py'


@pytest.fixture(scope='module')
def installed():
    path = share_directory() / 'launch' / 'force_monitor.launch.py'
    assert path.is_file(), f'launch file not installed: {path}'
    return path


def test_the_installed_launch_file_is_the_source_one(installed):
    if SOURCE.is_file():  # colcon test runs from the source folder, pip's install too
        assert installed.read_text(encoding='utf-8') == SOURCE.read_text(encoding='utf-8')


# --- the launch file run against stand-ins for launch and launch_ros -------------------
# PyPI has neither, so these record what the file builds; the command line is then the
# one launch_ros makes of a node action (launch_ros/actions/node.py: the executable,
# then --ros-args, -r __node:= and -r __ns:=, a parameters file per file and per
# mapping, -r FROM:=TO per remapping), and runs here as the real node.


class _Substitution:

    def __init__(self, name):
        self.name = name


class _Recorded:

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _ParameterValue:

    def __init__(self, value, *, value_type=None):
        self.value, self.value_type = value, value_type


def _stand_ins(share):
    modules = {name: types.ModuleType(name) for name in (
        'ament_index_python', 'ament_index_python.packages', 'launch', 'launch.actions',
        'launch.substitutions', 'launch_ros', 'launch_ros.actions',
        'launch_ros.parameter_descriptions')}
    modules['ament_index_python.packages'].get_package_share_directory = lambda name: str(
        share)
    modules['launch'].LaunchDescription = lambda entities: list(entities)
    modules['launch.actions'].DeclareLaunchArgument = type('DeclareLaunchArgument',
                                                           (_Recorded,), {})
    modules['launch.substitutions'].LaunchConfiguration = _Substitution
    modules['launch_ros.actions'].LifecycleNode = type('LifecycleNode', (_Recorded,), {})
    modules['launch_ros.parameter_descriptions'].ParameterValue = _ParameterValue
    return modules


def _described(installed, monkeypatch):
    for name, module in _stand_ins(share_directory()).items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location('force_monitor_launch', installed)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    entities = module.generate_launch_description()
    declared = {e.args[0]: e.kwargs['default_value'] for e in entities
                if type(e).__name__ == 'DeclareLaunchArgument'}
    (node,) = [e for e in entities if type(e).__name__ == 'LifecycleNode']
    return declared, node.kwargs


def _evaluate(value, arguments):
    if isinstance(value, _Substitution):
        return arguments[value.name]
    if isinstance(value, _ParameterValue):
        text = _evaluate(value.value, arguments)
        assert value.value_type is bool
        return {'true': True, 'false': False}[text.lower()]
    return value


def _command(node, arguments, tmp_path):
    """Return the node's command line, as launch_ros builds it from the action's arguments."""
    argv = [installed_command(node['executable']), '--ros-args',
            '-r', f'__node:={node["name"]}',
            '-r', f'__ns:={_evaluate(node["namespace"], arguments)}']
    for k, entry in enumerate(node['parameters']):
        if isinstance(entry, dict):
            values = {key: _evaluate(value, arguments) for key, value in entry.items()}
            path = tmp_path / f'launch_params_{k}.yaml'
            path.write_text(yaml.safe_dump({'/**': {'ros__parameters': values}}))
            entry = str(path)
        argv += ['--params-file', _evaluate(entry, arguments)]
    for source, target in node['remappings']:
        argv += ['-r', f'{source}:={_evaluate(target, arguments)}']
    return argv


def test_it_describes_the_installed_lifecycle_node_with_its_arguments(installed, monkeypatch):
    declared, node = _described(installed, monkeypatch)
    assert node['package'] == 'rps_force_monitor'
    assert node['executable'] in EXECUTABLES and node['executable'] == 'force_monitor'
    assert node['name'] == 'rps_force_monitor'
    assert Path(installed_command(node['executable'])).is_file()
    assert declared == {'namespace': '', 'autostart': 'true', 'use_sim_time': 'false',
                        'joint_states': 'joint_states', 'platform_wrench': 'platform_wrench',
                        'params_file': str(share_directory() / 'config' / 'paper_3rps.yaml')}
    assert Path(declared['params_file']).is_file()


def test_the_node_it_describes_runs_with_every_argument(installed, monkeypatch, tmp_path):
    """Namespace, remappings, use_sim_time and autostart reach the running node over DDS."""
    from lifecycle_msgs.srv import GetState
    from ros_helpers import DEADLINE, MonitorProcess, Probe, unique_namespace
    declared, node = _described(installed, monkeypatch)
    namespace = unique_namespace('launch')
    arguments = {**declared, 'namespace': namespace, 'autostart': 'false',
                 'use_sim_time': 'true', 'joint_states': f'{namespace}/arm/joint_states'}
    argv = _command(node, arguments, tmp_path)
    process = MonitorProcess(None, namespace, command=argv)
    probe = Probe(namespace)
    try:
        assert probe.lifecycle_state() == 'unconfigured'  # autostart:=false
        assert probe.monitor_parameters(['use_sim_time', 'autostart']) == {
            'use_sim_time': True, 'autostart': False}
        assert probe.change_state('configure')

        def subscribed():
            topics = dict(probe.node.get_subscriber_names_and_types_by_node(
                'rps_force_monitor', namespace))
            return {f'{namespace}/arm/joint_states', f'{namespace}/platform_wrench'} <= set(
                topics)
        assert probe.spin_until(subscribed, DEADLINE)
        assert probe.call(GetState, 'get_state', idempotent=True).current_state.label == (
            'inactive')
    finally:
        probe.close()
        code, _, err = process.stop()
    assert code == 0, err
