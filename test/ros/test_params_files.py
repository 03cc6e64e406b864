"""Several parameters files merge as rclpy merges them: the offline commands read as the node."""

from __future__ import annotations

import pytest
import rclpy
from rclpy.node import Node
from rps_force_monitor.params.file import read_params_files

FILES = {
    # The node's own section before the wildcard: the wildcard, later, wins.
    'own_first': 'rps_force_monitor:\n  ros__parameters:\n    x: 1.0\n    y: 1.0\n'
                 '/**:\n  ros__parameters:\n    y: 2.0\n',
    'fit': '/**:\n  ros__parameters:\n    x: 3.0\n',
    'wildcard_first': '/**:\n  ros__parameters:\n    z: 1.0\n'
                      'rps_force_monitor:\n  ros__parameters:\n    z: 5.0\n',
}


def _rclpy_values(paths):
    context = rclpy.Context()
    args = ['--ros-args'] + [a for path in paths for a in ('--params-file', str(path))]
    rclpy.init(args=args, context=context)
    try:
        node = Node('rps_force_monitor', context=context,
                    automatically_declare_parameters_from_overrides=True)
        try:
            return {name: node.get_parameter(name).value for name in ('x', 'y', 'z')
                    if node.has_parameter(name)}
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


@pytest.mark.parametrize('names', [
    ['own_first'], ['own_first', 'fit'], ['fit', 'own_first'], ['wildcard_first'],
    ['fit', 'wildcard_first'], ['own_first', 'wildcard_first', 'fit'],
])
def test_the_files_merge_as_rclpy_merges_them(tmp_path, names):
    paths = []
    for name in names:
        paths.append(tmp_path / f'{name}.yaml')
        paths[-1].write_text(FILES[name])
    assert read_params_files(paths) == _rclpy_values(paths)
