"""
``rps-force-monitor`` on the command line: its parameters checked as rcl reads them, its help.

Every test runs the installed executable as a user would (a real process; those
that start the node talk to it over real DDS, on this host only). Each refusal
must be one ``ERROR:`` line that names the key, the value or the file.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import textwrap

from helpers import installed_command
import pytest
from ros_helpers import MonitorProcess, Probe, unique_namespace
from rps_force_monitor.params.tables import MECHANISM_PARAMETERS, MONITOR_PARAMETERS

GEOMETRY = """\
    base_radius: 0.4
    platform_radius: 0.3
    link_s_length: 0.3
    link_t_length: 0.3
"""
PARAMS = '/**:\n  ros__parameters:\n' + GEOMETRY


def _file(tmp_path, text, name='params.yaml'):
    path = tmp_path / name
    path.write_text(text)
    return path


def _monitor(*args, env=None):
    return subprocess.run([installed_command('rps-force-monitor'), *args], capture_output=True,
                          text=True, timeout=60, check=False, env=env)


def _one_error_line(run):
    """Return the only line on stderr, which must be an ``ERROR:`` line."""
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('ERROR: '), run.stderr
    return lines[0]


def _started(params_file, *args):
    """Start the monitor, read its parameters back over DDS, and stop it."""
    namespace = unique_namespace('args')
    process = MonitorProcess(params_file, namespace, *args)
    probe = Probe(namespace)
    try:
        probe.wait_for_monitor()
        return probe.monitor_parameters(['base_radius', 'wrench_timeout', 'publish_markers',
                                         'fk_tolerance'])
    finally:
        probe.close()
        code, _, err = process.stop()
        assert code == 0, err


# Finding 1: a typed override that does not parse must be refused, wherever it comes from.
# rcl keeps one slot per type for a key and rclpy reads the slots in a fixed order
# (bool, integer, double, string, arrays), so the file's double 0.4 hid a later -p string.
@pytest.mark.parametrize(('file_lines', 'args', 'key', 'value'), [
    ('', ['-p', 'base_radius:=abc'], 'base_radius', "'abc'"),
    ('    platform_mass: 2.0\n', ['-p', 'platform_mass:=[1, 2]'], 'platform_mass', '[1, 2]'),
    ('    publish_markers: false\n', ['-p', 'publish_markers:=maybe'], 'publish_markers',
     "'maybe'"),
    ('    wrench_timeout: abc\n', ['-p', 'wrench_timeout:=0.1'], 'wrench_timeout', "'abc'"),
    ('', ['-p', 'use_sim_time:=abc'], 'use_sim_time', "'abc'"),
    ('', ['-p', 'qos_overrides./joint_states.subscription.depth:=abc'],
     'qos_overrides./joint_states.subscription.depth', "'abc'"),
    ('', ['-p', 'qos_overrides./joint_states.subscription.reliability:=sometimes'],
     'qos_overrides./joint_states.subscription.reliability', "'sometimes'"),
])
def test_an_override_that_does_not_parse_is_refused(tmp_path, file_lines, args, key, value):
    path = _file(tmp_path, PARAMS + file_lines)
    run = _monitor('--ros-args', '--params-file', str(path), *args)
    assert run.returncode == 1, run.stderr
    line = _one_error_line(run)
    assert f"'{key}'" in line and value in line


def test_an_earlier_value_of_another_type_cannot_hide_a_later_one(tmp_path):
    # rclpy would run with the integer 1 of -p, not the file's later 0.4.
    path = _file(tmp_path, PARAMS)
    run = _monitor('--ros-args', '-p', 'base_radius:=1', '--params-file', str(path))
    assert run.returncode == 1, run.stderr
    line = _one_error_line(run)
    assert "'base_radius'" in line and 'same type' in line


def test_overrides_typed_as_rcl_types_them_reach_the_node(tmp_path):
    """1e-3 is a double to rcl (a string to YAML 1.1): it must not be refused."""
    path = _file(tmp_path, PARAMS + '    fk_tolerance: 1e-10\n    publish_markers: false\n')
    values = _started(path, '-p', 'wrench_timeout:=1e-3', '-p', 'base_radius:=0.5',
                      '-p', 'publish_markers:=true')
    assert values == {'base_radius': 0.5, 'wrench_timeout': 0.001, 'publish_markers': True,
                      'fk_tolerance': 1e-10}


# Finding 2: an unknown key is an error, far from every known key too.
@pytest.mark.parametrize(('lines', 'args', 'message'), [
    ('    foo_bar_baz: 1\n', [], "parameter 'foo_bar_baz' is not known"),
    ('', ['-p', 'foo_bar_baz:=1'], "parameter 'foo_bar_baz' is not known"),
    ('    sensor_frame_names: [ft]\n    sensor_frames:\n      ft:\n'
     '        translation: [0.0, 0.0, 0.1]\n        rotation: [0.0, 0.0, 0.0, 1.0]\n', [],
     "'sensor_frames.ft.rotation' is not known: did you mean 'sensor_frames.ft.rotation_xyzw'?"),
    ('    sensor_frames:\n      ft:\n        translation: [0.0, 0.0, 0.1]\n', [],
     "'sensor_frames.ft.translation' is not known: 'ft' is not in 'sensor_frame_names'"),
])
def test_unknown_keys_are_refused(tmp_path, lines, args, message):
    path = _file(tmp_path, PARAMS + lines)
    run = _monitor('--ros-args', '--params-file', str(path), *args)
    assert run.returncode == 1, run.stderr
    assert message in _one_error_line(run)


def test_keys_every_ros_node_has_are_allowed(tmp_path):
    path = _file(tmp_path, PARAMS + textwrap.indent(textwrap.dedent("""\
        use_sim_time: false
        start_type_description_service: true
        qos_overrides:
          /elsewhere/joint_states:
            subscription:
              depth: 20
        """), '    '))
    assert _started(path)['base_radius'] == 0.4


def test_the_offline_commands_refuse_unknown_keys_too(tmp_path):
    path = _file(tmp_path, PARAMS + '    foo_bar_baz: 1\n')
    run = subprocess.run([installed_command('rps-force-solve'), '--params-file', str(path),
                          '--lengths', '0.4', '0.4', '0.4'], capture_output=True, text=True,
                         timeout=60, check=False)
    assert run.returncode == 2, run.stdout
    assert "parameter 'foo_bar_baz' is not known" in _one_error_line(run)


@pytest.mark.parametrize(('lines', 'code', 'message'), [
    ('    fk_tolerance: 1e-9\n', 0, ''),  # a double to rcl, a string to YAML 1.1
    ('    gravity: [0, 0, -9.81]\n', 2, "'gravity' = [0, 0, -9.81]: mixes integer and double"),
    ('    platform_mass: null\n', 2, "'platform_mass' = 'null': expected a number"),
])
def test_the_offline_commands_read_a_file_as_the_node_does(tmp_path, lines, code, message):
    path = _file(tmp_path, PARAMS + lines)
    run = subprocess.run([installed_command('rps-force-solve'), '--params-file', str(path),
                          '--lengths', '0.4', '0.4', '0.4'], capture_output=True, text=True,
                         timeout=60, check=False)
    assert run.returncode == code, run.stderr
    if message:
        assert message in _one_error_line(run)


# Finding 3: a section named after the executable (or another namespace) is explained.
@pytest.mark.parametrize(('section', 'args', 'code', 'message'), [
    ('force_monitor', [], 1,
     "section 'force_monitor' names the executable; the node is 'rps_force_monitor' "
     "(use 'rps_force_monitor:' or '/**:')"),
    ('rps-force-monitor', [], 2,
     "section 'rps-force-monitor' names the executable; the node is 'rps_force_monitor' "
     "(use 'rps_force_monitor:' or '/**:')"),
    ('rps_force_monitor', ['-r', '__ns:=/robot1'], 1,
     "section 'rps_force_monitor' does not apply to the node '/robot1/rps_force_monitor' "
     "(use '/robot1/rps_force_monitor:' or '/**:')"),
])
def test_a_section_for_another_name_is_explained(tmp_path, section, args, code, message):
    path = _file(tmp_path, f'{section}:\n  ros__parameters:\n' + GEOMETRY)
    run = _monitor('--ros-args', '--params-file', str(path), *args)
    assert run.returncode == code, run.stderr
    line = _one_error_line(run)
    assert message in line and str(path) in line


def test_the_offline_commands_explain_an_executable_section(tmp_path):
    path = _file(tmp_path, 'force_monitor:\n  ros__parameters:\n' + GEOMETRY)
    run = subprocess.run([installed_command('rps-force-solve'), '--params-file', str(path),
                          '--lengths', '0.4', '0.4', '0.4'], capture_output=True, text=True,
                         timeout=60, check=False)
    assert run.returncode == 2, run.stdout
    assert "section 'force_monitor' names the executable" in _one_error_line(run)


# Finding 4: a parameters file rcl cannot read is one ERROR line naming the file and why.
@pytest.mark.parametrize(('text', 'message'), [
    (None, 'No such file or directory'),
    ('/**:\n  ros__parameters:\n    base_radius: [0.4\n', 'is not valid YAML'),
    (PARAMS + '    gravity: [0, 0, -9.81]\n', "'gravity' = [0, 0, -9.81]: mixes integer"),
    (PARAMS + '    hardware_id:\n', "parameter 'hardware_id' has no value"),
])
def test_a_file_rcl_cannot_read_is_one_error_line(tmp_path, text, message):
    path = tmp_path / 'params.yaml'
    if text is not None:
        path.write_text(text)
    run = _monitor('--ros-args', '--params-file', str(path))
    assert run.returncode == 2, run.stderr
    line = _one_error_line(run)
    assert message in line and str(path) in line


def test_malformed_ros_arguments_are_one_error_line(tmp_path):
    run = _monitor('--ros-args', '--params-file', str(_file(tmp_path, PARAMS)), '-p', 'nothing')
    assert run.returncode == 2, run.stderr
    assert "'-p nothing'" in _one_error_line(run)


def test_arguments_before_ros_args_are_refused(tmp_path):
    run = _monitor('--params-file', str(_file(tmp_path, PARAMS)))
    assert run.returncode == 2, run.stderr
    assert '--ros-args' in _one_error_line(run)


# Point 6: the node answers --help with its usage, topics and parameters, without rclpy.
HELP_TOPICS = [
    ('joint_states', 'sensor_msgs/msg/JointState'),
    ('platform_wrench', 'geometry_msgs/msg/WrenchStamped'),
    ('actuator_forces', 'sensor_msgs/msg/JointState'),
    *((f'reactions/limb{i}_{j}', 'geometry_msgs/msg/WrenchStamped') for i in (1, 2, 3)
      for j in ('revolute', 'prismatic', 'spherical')),
    ('platform_pose', 'geometry_msgs/msg/PoseStamped'),
    ('overload', 'std_msgs/msg/Bool'),
    ('peak_load_fraction', 'std_msgs/msg/Float64'),
    ('/tf', 'tf2_msgs/msg/TFMessage'),
    ('reaction_markers', 'visualization_msgs/msg/MarkerArray'),
    ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray'),
]


def _parameter_block(text, name):
    """Return the help's entry of one parameter: its line and its indented description."""
    lines = text.splitlines()
    start = next(k for k, line in enumerate(lines) if line.split()[:1] == [name])
    end = next((k for k in range(start + 1, len(lines))
                if not lines[k].startswith('      ')), len(lines))
    return ' '.join(' '.join(lines[start:end]).split())


@pytest.mark.parametrize('flag', ['--help', '-h'])
def test_help_lists_usage_topics_and_parameters(flag):
    # An unparsable ROS_DOMAIN_ID makes rclpy.init fail: help must not start rclpy.
    run = _monitor(flag, env={**os.environ, 'ROS_DOMAIN_ID': 'not-a-number'})
    assert run.returncode == 0, run.stderr
    text = run.stdout
    assert 'rps-force-monitor [--ros-args --params-file FILE -p KEY:=VALUE -r __ns:=/NS ...]' in (
        text)
    assert 'ros2 run rps_force_monitor force_monitor [--ros-args ...]' in text
    for topic, msg_type in HELP_TOPICS:
        assert any(line.split()[1:3] == [topic, msg_type] for line in text.splitlines()
                   if line.startswith(('  in ', '  out '))), topic
    for name, spec in {**MECHANISM_PARAMETERS, **MONITOR_PARAMETERS}.items():
        block = _parameter_block(text, name)
        assert ' '.join(spec.description.split()) in block, name
        assert spec.kind in block, name
    assert 'double, required, range (0, 100]' in _parameter_block(text, 'base_radius')
    assert 'double, default 0.05, range [0, 3600]' in _parameter_block(text, 'wrench_timeout')
    assert 'integer, default 50, range [1, 1000]' in _parameter_block(text, 'fk_max_iterations')
    assert 'bool, default false' in _parameter_block(text, 'publish_markers')
    assert ('string_array, default [limb1_prismatic, limb2_prismatic, limb3_prismatic], '
            '3 values') in _parameter_block(text, 'actuator_joints')
    assert 'sensor_frames.<name>.translation' in text
    # Which parameters can be set while running, the services and the lifecycle.
    for name, spec in {**MECHANISM_PARAMETERS, **MONITOR_PARAMETERS}.items():
        block = _parameter_block(text, name)
        assert ('set while running' in block) == spec.live, name
        assert ('set while unconfigured' in block) == (not spec.live and not spec.read_only), name
    assert 'read at start-up' in _parameter_block(text, 'autostart')
    assert 'read once at start-up' not in text
    lines = [line.strip() for line in text.splitlines()]
    assert '~/reset' in lines and '~/zero_wrench' in lines
    assert 'lifecycle (lifecycle_msgs services ~/get_state, ~/change_state, ...):' in lines
    assert 'With autostart (the default) the node configures and activates itself' in (
        ' '.join(text.split()))


def test_help_names_the_topics_the_node_has(paper_params_file):
    """The help's topic table against the running node's graph, over DDS."""
    run = _monitor('--help')
    listed = {tuple(line.split()[1:3]) for line in run.stdout.splitlines()
              if line.startswith(('  in ', '  out '))}
    assert listed == set(HELP_TOPICS)
    namespace = unique_namespace('help')
    process = MonitorProcess(paper_params_file, namespace, '-p', 'publish_markers:=true')
    probe = Probe(namespace)
    try:
        probe.wait_for_monitor()
        graph = probe.monitor_topics()
    finally:
        probe.close()
        code, _, err = process.stop()
        assert code == 0, err
    # /tf needs tf2_msgs, which a ROS 2 installation has and PyPI does not: the node
    # publishes it where it can import it.
    tf_here = importlib.util.find_spec('tf2_msgs') is not None
    absolute = {(topic if topic.startswith('/') else f'{namespace}/{topic}', msg_type)
                for topic, msg_type in HELP_TOPICS if topic != '/tf' or tf_here}
    assert absolute <= graph, absolute - graph
