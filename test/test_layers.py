"""The layers' one-way imports, checked in a fresh interpreter as a user would import them."""

from __future__ import annotations

import ast
import json
from pathlib import Path
import subprocess
import sys

import pytest

FORBIDDEN = ('rclpy', 'rosbags', 'yaml', 'matplotlib')
# Imports the modules with the forbidden ones made unimportable: Numba tries PyYAML for
# its own configuration and does without; the package's modules must do without all four.
PROBE = """
import json, sys
for blocked in sys.argv[1].split(','):
    sys.modules[blocked] = None
for module in sys.argv[2:]:
    __import__(module)
print(json.dumps(sorted({name.split('.')[0] for name in sys.modules
                         if sys.modules[name] is not None})))
"""


def _loaded(*modules: str, blocked: tuple[str, ...] = ()) -> set[str]:
    # From /: python -c puts the current folder first on sys.path, and from the checkout
    # that would import the source tree instead of the installed package.
    run = subprocess.run([sys.executable, '-c', PROBE, ','.join(blocked), *modules],
                         capture_output=True, text=True, timeout=120, check=False, cwd='/')
    assert run.returncode == 0, run.stderr
    return set(json.loads(run.stdout))


@pytest.mark.parametrize('modules', [
    ('rps_force_monitor.core.mechanism', 'rps_force_monitor.core.full_system',
     'rps_force_monitor.core.mobility'),
    ('rps_force_monitor.monitoring.cycle', 'rps_force_monitor.monitoring.diagnostics',
     'rps_force_monitor.monitoring.messages', 'rps_force_monitor.monitoring.inputs',
     'rps_force_monitor.monitoring.wire', 'rps_force_monitor.monitoring.decode',
     'rps_force_monitor.monitoring.fatigue', 'rps_force_monitor.monitoring.live',
     'rps_force_monitor.monitoring.node_cycle', 'rps_force_monitor.monitoring.rainflow'),
    ('rps_force_monitor.params.records', 'rps_force_monitor.params.validation'),
    ('rps_force_monitor.cli.solve',),
    ('rps_force_monitor.analysis.load_map', 'rps_force_monitor.analysis.picture',
     'rps_force_monitor.cli.map', 'rps_force_monitor.analysis.identification',
     'rps_force_monitor.cli.identify'),
], ids=['core', 'monitoring', 'params', 'solve', 'map'])
def test_the_core_and_the_cycle_load_no_ros_bags_yaml_or_plots(modules):
    loaded = _loaded(*modules, blocked=FORBIDDEN)
    assert 'numpy' in loaded  # the probe did import something real
    assert not loaded & set(FORBIDDEN), sorted(loaded & set(FORBIDDEN))


def test_the_facade_and_the_entry_points_load_only_the_standard_library():
    """Commands take their signals before NumPy, Numba, rosbags or rclpy load (entry.py)."""
    loaded = _loaded('rps_force_monitor', 'rps_force_monitor.entry',
                     'rps_force_monitor.cli.outputs')
    assert 'rps_force_monitor' in loaded
    assert not loaded & {'numpy', 'numba', 'rosbags', 'rclpy', 'yaml'}, sorted(loaded)


def test_the_bag_layer_loads_no_rclpy_and_the_ros_layer_no_rosbags():
    bag = _loaded('rps_force_monitor.bag.replay', 'rps_force_monitor.bag.storage')
    assert 'rosbags' in bag and 'rclpy' not in bag
    ros = _loaded('rps_force_monitor.ros.node', 'rps_force_monitor.ros.demo')
    assert 'rclpy' in ros and 'rosbags' not in ros


def test_the_fleet_layer_loads_no_rclpy_and_ray_pyarrow_matplotlib_only_when_used():
    fleet = _loaded('rps_force_monitor.fleet.cli', 'rps_force_monitor.fleet.runner')
    assert 'rosbags' in fleet
    assert not fleet & {'rclpy', 'ray', 'pyarrow', 'matplotlib'}, sorted(fleet)


def test_package_xml_declares_every_ros_package_the_code_imports():
    """A ROS user's rosdep installs what package.xml names: every ROS import must be there."""
    import ast
    from pathlib import Path
    import xml.etree.ElementTree as ElementTree

    root = Path(__file__).resolve().parents[1]
    declared = {e.text for e in ElementTree.parse(root / 'package.xml').getroot()
                if e.tag in ('depend', 'exec_depend')}
    imported = set()
    for path in (root / 'rps_force_monitor').rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
            if isinstance(node, ast.ImportFrom) and node.module and not node.level:
                imported.add(node.module.split('.')[0])
            elif isinstance(node, ast.Import):
                imported |= {alias.name.split('.')[0] for alias in node.names}
    ros = {name for name in imported if name in _ROS_PACKAGES}
    assert {'rclpy', 'sensor_msgs'} <= ros  # the scan found the ROS imports
    assert ros <= declared, sorted(ros - declared)


def _import_graph(root: Path) -> dict[str, set[str]]:
    """Each module of the package and the package's modules it imports, at any level."""
    paths = {}
    for path in (root / 'rps_force_monitor').rglob('*.py'):
        parts = list(path.relative_to(root).with_suffix('').parts)
        package = parts[:-1]  # where a relative import starts, for a module or an __init__
        if parts[-1] == '__init__':
            parts = parts[:-1]
        paths['.'.join(parts)] = (path, package)
    graph = {}
    for name, (path, package) in paths.items():
        imported = set()
        # ast.walk: the imports inside functions count too (a lazy import is still a loop).
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
            if isinstance(node, ast.ImportFrom):
                base = package[:len(package) - node.level + 1] if node.level else []
                module = '.'.join(base + ([node.module] if node.module else []))
                named = [module] + [f'{module}.{alias.name}' for alias in node.names]
            elif isinstance(node, ast.Import):
                named = [alias.name for alias in node.names]
            else:
                continue
            imported |= {other for other in named if other in paths and other != name}
        graph[name] = imported
    return graph


def _a_loop(graph: dict[str, set[str]]) -> list[str]:
    """Return a loop of imports in the graph (its modules in order, the first last too), or []."""
    done: set[str] = set()
    path: list[str] = []

    def visit(module: str) -> list[str]:
        if module in path:
            return path[path.index(module):] + [module]
        if module in done:
            return []
        path.append(module)
        for other in sorted(graph[module]):
            loop = visit(other)
            if loop:
                return loop
        path.pop()
        done.add(module)
        return []

    for module in sorted(graph):
        loop = visit(module)
        if loop:
            return loop
    return []


def test_no_modules_of_the_package_import_each_other_in_a_loop():
    """The import graph, read statically with function-level imports, has no cycle."""
    graph = _import_graph(Path(__file__).resolve().parents[1])
    assert 'rps_force_monitor.monitoring.records' in graph['rps_force_monitor.monitoring.cycle']
    assert sum(map(len, graph.values())) > 100  # the scan found the package's imports
    assert _a_loop(graph) == [], ' -> '.join(_a_loop(graph))
    # The check would see one: the circle the monitoring layer once had.
    looped = {**graph, 'rps_force_monitor.monitoring.records':
              graph['rps_force_monitor.monitoring.records'] | {
                  'rps_force_monitor.monitoring.cycle'}}
    assert set(_a_loop(looped)) == {'rps_force_monitor.monitoring.records',
                                    'rps_force_monitor.monitoring.cycle'}


# The ROS 2 packages this code could import (rosdep keys of the same name).
_ROS_PACKAGES = frozenset({
    'rclpy', 'rcl_interfaces', 'ament_index_python', 'builtin_interfaces', 'std_msgs',
    'sensor_msgs', 'geometry_msgs', 'diagnostic_msgs', 'visualization_msgs', 'rosgraph_msgs',
    'lifecycle_msgs', 'std_srvs', 'tf2_msgs', 'rosidl_runtime_py', 'rosbag2_py'})
