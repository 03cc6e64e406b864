"""
The launch file, as far as it can be checked without ROS 2's ``launch`` (not on PyPI).

It is installed in the package's share folder, parses, and names the installed
executable, the package and a configuration file that exists in the install space;
it declares the ``namespace`` argument and gives it to the node. ``ros2 launch`` itself
runs it only in a ROS 2 installation (README.md).
"""

from __future__ import annotations

import ast
from pathlib import Path

from helpers import installed_command
import pytest
from rps_force_monitor.params.share import share_directory
from rps_force_monitor.params.tables import EXECUTABLES

SOURCE = Path(__file__).resolve().parents[1] / 'launch' / 'force_monitor.launch.py'


@pytest.fixture(scope='module')
def installed():
    path = share_directory() / 'launch' / 'force_monitor.launch.py'
    assert path.is_file(), f'launch file not installed: {path}'
    return path


@pytest.fixture(scope='module')
def tree(installed):
    return ast.parse(installed.read_text(encoding='utf-8'), filename=str(installed))


def _constants(tree):
    """Return the module's NAME = constant (or os.path.join of constants) assignments."""
    values = {}
    for node in tree.body:
        if not (isinstance(node, ast.Assign) and len(node.targets) == 1):
            continue
        value = node.value
        if isinstance(value, ast.Constant):
            values[node.targets[0].id] = value.value
        elif isinstance(value, ast.Call) and ast.unparse(value.func) == 'os.path.join':
            assert all(isinstance(a, ast.Constant) for a in value.args), ast.unparse(value)
            values[node.targets[0].id] = str(Path(*(a.value for a in value.args)))
    return values


def _calls(tree, name):
    return [node for node in ast.walk(tree) if isinstance(node, ast.Call)
            and getattr(node.func, 'id', getattr(node.func, 'attr', None)) == name]


def _keywords(call, constants):
    """Return a call's keyword arguments: constants and names evaluated, the rest as nodes."""
    out = {}
    for keyword in call.keywords:
        value = keyword.value
        if isinstance(value, ast.Constant):
            out[keyword.arg] = value.value
        elif isinstance(value, ast.Name) and value.id in constants:
            out[keyword.arg] = constants[value.id]
        else:
            out[keyword.arg] = value
    return out


def test_the_installed_launch_file_is_the_source_one(installed):
    if SOURCE.is_file():  # colcon test runs from the source folder, pip's install too
        assert installed.read_text(encoding='utf-8') == SOURCE.read_text(encoding='utf-8')


def test_it_starts_the_installed_executable_of_the_package(tree):
    constants = _constants(tree)
    (node,) = _calls(tree, 'Node')
    arguments = _keywords(node, constants)
    assert arguments['package'] == 'rps_force_monitor'
    assert arguments['executable'] in EXECUTABLES and arguments['executable'] == 'force_monitor'
    assert Path(installed_command(arguments['executable'])).is_file()
    assert {'generate_launch_description'} <= {
        n.name for n in tree.body if isinstance(n, ast.FunctionDef)}


def test_its_configuration_exists_in_the_install_space(tree):
    constants = _constants(tree)
    path = share_directory() / constants['CONFIGURATION']
    assert path.is_file(), path
    assert path.name == 'paper_3rps.yaml'
    (share_call,) = _calls(tree, 'get_package_share_directory')
    assert _constants(tree)[share_call.args[0].id] == share_directory().name


def test_it_declares_a_namespace_argument_and_gives_it_to_the_node(tree):
    declared = {call.args[0].value: _keywords(call, {}) for call in
                _calls(tree, 'DeclareLaunchArgument')}
    assert set(declared) == {'namespace', 'params_file', 'autostart'}
    assert declared['namespace']['default_value'] == ''
    assert declared['autostart']['default_value'] == 'true'
    (node,) = _calls(tree, 'Node')
    namespace = _keywords(node, {})['namespace']
    assert isinstance(namespace, ast.Call) and namespace.func.id == 'LaunchConfiguration'
    assert namespace.args[0].value == 'namespace'
    parameters = _keywords(node, {})['parameters']
    used = {c.args[0].value for c in ast.walk(parameters) if isinstance(c, ast.Call)}
    assert used == {'params_file', 'autostart'}
