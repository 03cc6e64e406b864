"""
A parameter dump of the running node loads back, into the node and the offline tools.

The dump is written exactly as ``ros2 param dump`` writes it (ros2cli's
``ros2param/verb/dump.py``, which this environment lacks): the names from the node's
``list_parameters`` service, sorted, their values from ``get_parameters``, dotted names
nested, ``yaml.dump(..., default_flow_style=False)`` under ``/<node>: ros__parameters:``.
"""

from __future__ import annotations

import subprocess

from bag_helpers import joint_state, wrench, write_bag
from helpers import installed_command, params_yaml
import numpy as np
from rcl_interfaces.srv import ListParameters
from rclpy.parameter import PARAMETER_SEPARATOR_STRING
from ros_helpers import MonitorProcess, Probe, unique_namespace
from rps_force_monitor import Mechanism
import yaml

GIVEN = {
    'link_s_mass': [0.4, 0.5, 0.6], 'link_t_mass': [0.3], 'platform_mass': 2,
    'platform_inertia': [0.01, 0.0, 0.0, 0.01, 0.0, 0.02],
    'sensor_frame_names': ['ft'],
    'sensor_frames': {'ft': {'translation': [0.0, 0.0, 0.04]}},
    'actuator_force_rating': 300.0, 'contact_threshold': [12.0, 13.0, 14.0],
    'wrench_bias': [0.5, 0.0, -0.2, 0.0, 0.0, 0.01], 'wrench_bias_frame': 'ft',
    'diagnostics_period': 0.5,
}  # leg_length_range and the mass centres stay at their defaults: empty arrays


def _insert(tree, key, value):
    """ros2cli's DumpVerb.insert_dict: a dotted name becomes nested mappings."""
    head, _, rest = key.partition(PARAMETER_SEPARATOR_STRING)
    if rest:
        _insert(tree.setdefault(head, {}), rest, value)
    else:
        tree[key] = value


def _dump_of_monitor(params, namespace):
    """Start the monitor with ``params``; return its dump and values, after a clean stop."""
    process = MonitorProcess(params, namespace)
    probe = Probe(namespace)
    try:
        dumped = _dump(probe)
    finally:
        probe.close()
        code, _, err = process.stop()
    assert code == 0 and 'ERROR' not in err, err
    return dumped


def _dump(probe):
    """Return the node's parameters as ``ros2 param dump`` prints them, and as values."""
    names = sorted(probe.call(ListParameters, 'list_parameters', ListParameters.Request(),
                              idempotent=True).result.names)
    values = probe.monitor_parameters(names)
    tree: dict = {}
    for name in names:
        _insert(tree, name, values[name])
    fqn = f'{probe.node.get_namespace()}/rps_force_monitor'
    return yaml.dump({fqn: {'ros__parameters': tree}}, default_flow_style=False), values


def _run(*argv):
    run = subprocess.run([installed_command(argv[0]), *argv[1:]], capture_output=True,
                         text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    return run.stdout


def test_a_dump_of_the_running_node_loads_back_unchanged(tmp_path):
    given = tmp_path / 'given.yaml'
    given.write_text(params_yaml(**GIVEN))
    namespace = unique_namespace('dump')
    text, first = _dump_of_monitor(given, namespace)
    # Every parameter has a value of its type: nothing is written as null.
    assert None not in first.values(), [k for k, v in first.items() if v is None]
    assert first['leg_length_range'] == [] and first['link_s_mass_centre'] == []
    assert first['platform_mass'] == 2.0 and isinstance(first['platform_mass'], float)
    assert first['sensor_frames.ft.rotation_xyzw'] == [0.0, 0.0, 0.0, 1.0]
    dump = tmp_path / 'dump.yaml'
    dump.write_text(text)

    # Into the node: it starts from its own dump, and dumps the same again.
    again, second = _dump_of_monitor(dump, namespace)
    assert second == first
    assert again == text

    # Into the offline tools: the same mechanism and monitor as from the file given.
    assert Mechanism.from_params_file(dump).config == Mechanism.from_params_file(given).config
    solve = ('rps-force-solve', '--lengths', '0.45', '0.5', '0.48', '--platform-wrench',
             '3', '-2', '-60', '0.4', '0.1', '-0.2', '--json')
    assert _run(*solve, '--params-file', str(dump)) == _run(*solve, '--params-file', str(given))
    mechanism = Mechanism.from_params_file(given)
    messages = []
    for k in range(20):
        stamp = 1_000_000_000 + k * 10_000_000
        lengths = mechanism.inverse_kinematics(0.4 + 0.002 * k, 0.3 * k, 0.05).lengths[0]
        messages.append(('/platform_wrench', stamp - 1_000_000,
                         wrench(stamp - 1_000_000, [1.0, -2.0, -30.0, 0.1, 0.0, 0.0], 'ft')))
        messages.append(('/joint_states', stamp, joint_state(stamp, np.asarray(lengths))))
    bag = write_bag(tmp_path / 'in', messages)
    tables = []
    for params in (dump, given):
        csv = tmp_path / f'{params.stem}.csv'
        _run('rps-force-replay', str(bag), '--params-file', str(params), '--output',
             str(tmp_path / f'out_{params.stem}'), '--csv', str(csv), '--quiet')
        tables.append(csv.read_text())
    assert tables[0] == tables[1]
    assert len(tables[0].splitlines()) == 21  # a header, and every cycle solved
