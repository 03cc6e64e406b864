"""
The live node over real DDS: the monitor in its own process, a probe node in this one.

Each test starts the installed ``rps-force-monitor`` as a user would, with a
parameters file and a namespace of its own, and checks what comes out against the
core API solving the same inputs.
"""

from __future__ import annotations

import math
import subprocess
import textwrap

from helpers import installed_command, params_yaml, singular_tilt
import numpy as np
import pytest
from ros_helpers import (
    ACTUATORS, latest_status, MonitorProcess, Probe, stamp_ns, status_values, unique_namespace)
from rps_force_monitor import Mechanism
from rps_force_monitor.params.share import share_directory
from scipy.spatial.transform import Rotation
from visualization_msgs.msg import Marker

PARAMS = params_yaml(platform_mass=3.0, link_s_mass=[1.0, 1.2, 0.8], link_t_mass=[0.6],
                     platform_mass_centre=[0.01, 0.0, 0.02], length_offsets=[0.3, 0.3, 0.3],
                     wrench_timeout=0.05, diagnostics_period=0.2, sensor_frame_names=['ft_sensor'],
                     sensor_frames={'ft_sensor': {
                         'translation': [0.0, 0.02, -0.05],
                         'rotation_xyzw': [0.0, 0.0, 0.7071067811865476, 0.7071067811865476]}})
SECOND = 1_000_000_000
MS = 1_000_000


@pytest.fixture()
def params_file(tmp_path):
    path = tmp_path / 'monitor.yaml'
    path.write_text(PARAMS)
    return path


@pytest.fixture()
def monitor(params_file):
    started = []

    def start(*extra_args, params=params_file):
        namespace = unique_namespace()
        process = MonitorProcess(params, namespace, *extra_args)
        probe = Probe(namespace)
        started.append((process, probe))
        probe.wait_for_monitor()
        return probe
    yield start
    for process, probe in started:
        probe.close()
        code, _, err = process.stop()
        assert code == 0, err


def _poses(mechanism, n, seed):
    rng = np.random.default_rng(seed)
    return mechanism.inverse_kinematics(rng.uniform(0.28, 0.45, n), rng.uniform(-3, 3, n),
                                        rng.uniform(0.0, 0.3, n))


def _wrench_of(msg):
    f, t = msg.wrench.force, msg.wrench.torque
    return np.array([f.x, f.y, f.z, t.x, t.y, t.z])


def _assert_cycle_matches(outputs, expected, positions, velocities=None, prefix=''):
    forces = outputs['actuator_forces']
    assert list(forces.name) == ACTUATORS
    np.testing.assert_allclose(forces.position, positions, rtol=0, atol=1e-12)
    np.testing.assert_allclose(forces.velocity, [] if velocities is None else velocities,
                               atol=1e-12)
    scale = max(1.0, float(np.abs(expected.revolute).max()))
    np.testing.assert_allclose(forces.effort, expected.actuator_forces, rtol=0, atol=1e-9 * scale)
    for k in range(3):
        limb = f'limb{k + 1}'
        for joint, want, frame in (
                ('revolute', expected.revolute[k], f'{prefix}{limb}_leg_base'),
                ('prismatic', expected.prismatic[k], f'{prefix}{limb}_leg_base'),
                ('spherical', np.concatenate((expected.spherical[k], [0, 0, 0])),
                 f'{prefix}{limb}_leg_top')):
            msg = outputs[f'reactions/{limb}_{joint}']
            assert msg.header.frame_id == frame
            np.testing.assert_allclose(_wrench_of(msg), want, rtol=0, atol=1e-9 * scale,
                                       err_msg=f'{limb} {joint}')
    pose = outputs['platform_pose']
    assert pose.header.frame_id == f'{prefix}base'
    p, q = pose.pose.position, pose.pose.orientation
    np.testing.assert_allclose([p.x, p.y, p.z], expected.position, atol=1e-12)
    np.testing.assert_allclose([q.x, q.y, q.z, q.w], expected.orientation_xyzw, atol=1e-12)


def test_outputs_equal_the_api_and_carry_the_input_stamp(monitor, params_file):
    """All eleven topics, as the node's templates serialise them, with and without velocities."""
    probe = monitor('-p', 'frame_prefix:=cell_2/')
    reference = Mechanism.from_params_file(params_file)
    poses = _poses(reference, 15, seed=1)
    rng = np.random.default_rng(2)
    for k in range(15):
        stamp = 1000 * SECOND + k * 10 * MS + k  # nanoseconds too
        wrench = rng.normal(0.0, [20, 20, 40, 3, 3, 3])
        # Echoed velocities, or none: actuator_forces has two layouts.
        velocities = rng.normal(0.0, 0.01, 3) if k % 3 else None
        positions = poses.lengths[k] - 0.3  # length_offsets
        probe.send_wrench(stamp - 2 * MS, wrench, 'cell_2/base')
        probe.spin_until(lambda: False, 0.01)
        probe.send_joints(stamp, positions, velocities=() if velocities is None else velocities)
        outputs = probe.wait_cycle(stamp)
        # The base frame's torque is about O (docs/interfaces.md).
        expected = reference.solve(poses.lengths[k], wrench, platform_wrench_frame='base')
        _assert_cycle_matches(outputs, expected, positions, velocities, prefix='cell_2/')
        assert all(stamp_ns(m) == stamp for m in outputs.values())


def test_subscribers_that_leave_and_come_back_get_every_output(monitor, params_file):
    """The node skips topics nobody takes; it must notice subscribers coming and going."""
    probe = monitor('-p', 'diagnostics_period:=60.0')  # the matched events alone, no refresh
    reference = Mechanism.from_params_file(params_file)
    poses = _poses(reference, 3, seed=5)

    def cycle(k):
        stamp = 1000 * SECOND + k * 10 * MS
        probe.send_wrench(stamp - 2 * MS, [1.0, 2.0, -30.0, 0.1, 0.2, 0.3], 'base')
        probe.spin_until(lambda: False, 0.01)
        probe.send_joints(stamp, poses.lengths[k] - 0.3)
        return stamp

    probe.wait_cycle(cycle(0))
    probe.unsubscribe_outputs()
    probe.sync()  # the monitor has seen them go: their unmatched events are queued
    gone = cycle(1)
    probe.spin_until(lambda: False, 0.5)
    assert probe.outputs_at(gone) == {}
    probe.subscribe_outputs()
    probe.wait_for_monitor()
    outputs = probe.wait_cycle(cycle(2))
    expected = reference.solve(poses.lengths[2], [1.0, 2.0, -30.0, 0.1, 0.2, 0.3],
                               platform_wrench_frame='base')
    _assert_cycle_matches(outputs, expected, poses.lengths[2] - 0.3)


def test_platform_and_sensor_frames(monitor, params_file):
    probe = monitor()
    reference = Mechanism.from_params_file(params_file)
    pose = _poses(reference, 1, seed=3)
    lengths = pose.lengths[0]
    rotation = pose.rotation[0]
    wrench = np.array([5.0, -3.0, -60.0, 1.0, 2.0, -0.5])
    stamp = 2000 * SECOND
    # In the platform frame: platform axes, torque about c.
    probe.send_wrench(stamp, wrench, 'platform')
    probe.spin_until(lambda: False, 0.02)
    probe.send_joints(stamp, lengths - 0.3)
    in_base = np.concatenate((rotation @ wrench[:3], rotation @ wrench[3:]))
    _assert_cycle_matches(probe.wait_cycle(stamp), reference.solve(lengths, in_base),
                          lengths - 0.3)
    # In the sensor frame: rotated 90 deg about z and offset on the platform.
    stamp += 10 * MS
    probe.send_wrench(stamp, wrench, 'ft_sensor')
    probe.spin_until(lambda: False, 0.02)
    probe.send_joints(stamp, lengths - 0.3)
    sensor = Rotation.from_quat([0, 0, math.sqrt(0.5), math.sqrt(0.5)]).as_matrix()
    force_p = sensor @ wrench[:3]
    torque_p = sensor @ wrench[3:] + np.cross([0.0, 0.02, -0.05], force_p)
    in_base = np.concatenate((rotation @ force_p, rotation @ torque_p))
    _assert_cycle_matches(probe.wait_cycle(stamp), reference.solve(lengths, in_base),
                          lengths - 0.3)


def test_every_bad_input_is_reported_and_survived(monitor, params_file):
    probe = monitor()
    reference = Mechanism.from_params_file(params_file)
    good = _poses(reference, 1, seed=4).lengths[0]
    wrench = np.array([0.0, 0.0, -50.0, 0.0, 0.0, 0.0])
    t = 3000 * SECOND

    def good_cycle(stamp, send_wrench=True):
        if send_wrench:
            probe.send_wrench(stamp - MS, wrench)
            probe.spin_until(lambda: False, 0.02)
        probe.send_joints(stamp, good - 0.3)
        outputs = probe.wait_cycle(stamp)
        _assert_cycle_matches(outputs, reference.solve(good, wrench, platform_wrench_frame='base'),
                              good - 0.3)

    def bad_cycle(stamp, positions, names=None, velocities=()):
        probe.send_joints(stamp, positions, names=names, velocities=velocities)

    # Before any wrench: no_wrench.
    bad_cycle(t, good - 0.3)
    good_cycle(t + 1 * MS)
    bad_cycle(t + 2 * MS, [math.nan, 0.06, 0.06])
    good_cycle(t + 3 * MS, send_wrench=False)
    bad_cycle(t + 4 * MS, good[:2] - 0.3, names=ACTUATORS[:2])
    good_cycle(t + 5 * MS, send_wrench=False)
    bad_cycle(t + 6 * MS, good[:2] - 0.3)  # three names, two positions
    good_cycle(t + 7 * MS, send_wrench=False)
    bad_cycle(t + 8 * MS, good - 0.3, velocities=[0.1, math.inf, 0.0])
    probe.send_wrench(t + 9 * MS, wrench, 'tool0')  # an unknown frame: not taken
    probe.send_wrench(t + 9 * MS, [math.nan] * 6, 'base')
    probe.spin_until(lambda: False, 0.02)
    bad_cycle(t + 200 * MS, good - 0.3)  # the held wrench is now 195 ms old: stale
    good_cycle(t + 201 * MS)
    bad_cycle(t + 202 * MS, [-0.2, 0.2, 0.2])  # (0.1, 0.5, 0.5): unreachable, within the stroke
    good_cycle(t + 203 * MS, send_wrench=False)
    singular = reference.inverse_kinematics(0.35, 0.0, singular_tilt(reference)).lengths[0]
    bad_cycle(t + 204 * MS, singular - 0.3)
    good_cycle(t + 205 * MS, send_wrench=False)
    # Time goes backwards (a bag restarted): reset, then go on.
    good_cycle(t - 10 * SECOND)
    good_cycle(t - 10 * SECOND + MS, send_wrench=False)
    refused_stamps = [t, t + 2 * MS, t + 4 * MS, t + 6 * MS, t + 8 * MS, t + 200 * MS,
                      t + 202 * MS, t + 204 * MS]
    for stamp in refused_stamps:
        assert probe.outputs_at(stamp) == {}, f'cycle {stamp} published numbers'

    expected = {'refused_no_wrench': '1', 'refused_non_finite_input': '2',
                'refused_missing_joint': '1', 'refused_mismatched_arrays': '1',
                'refused_stale_wrench': '1', 'refused_unreachable': '1',
                'refused_singular': '1', 'wrench_rejected_unknown_frame': '1',
                'wrench_rejected_non_finite': '1', 'time_jumps': '1', 'cycles_solved': '9'}

    def reported():
        status = latest_status(probe, ': inputs')
        return status is not None and all(status_values(status).get(k) == v
                                          for k, v in expected.items())
    assert probe.spin_until(reported), status_values(latest_status(probe, ': inputs'))
    inputs = latest_status(probe, ': inputs')
    assert inputs.hardware_id == '3rps'
    assert float(status_values(inputs)['joint_states_rate_hz']) >= 0.0
    kinematics = status_values(latest_status(probe, ': kinematics'))
    assert kinematics['fk_failures'] == '1' and kinematics['singular_poses'] == '1'


def test_diagnostics_report_loads_against_ratings(monitor, params_file, tmp_path):
    rated = tmp_path / 'rated.yaml'
    rated.write_text(PARAMS + '    actuator_force_rating: 40.0\n'
                     '    revolute_force_rating: 1000.0\n')
    probe = monitor(params=rated)
    reference = Mechanism.from_params_file(rated)
    lengths = _poses(reference, 1, seed=5).lengths[0]
    wrench = np.array([0.0, 0.0, -150.0, 0.0, 0.0, 0.0])
    stamp = 4000 * SECOND
    probe.send_wrench(stamp, wrench)
    probe.spin_until(lambda: False, 0.02)
    probe.send_joints(stamp, lengths - 0.3)
    probe.wait_cycle(stamp)
    expected = reference.solve(lengths, wrench, platform_wrench_frame='base')
    peak = np.abs(expected.actuator_forces).max()
    assert peak > 40.0  # over the rating: an error

    def loads_error():
        status = latest_status(probe, ': loads')
        return status is not None and status.level == b'\x02'
    assert probe.spin_until(loads_error)
    values = status_values(latest_status(probe, ': loads'))
    worst = max(float(values[f'limb{i}_actuator_force']) for i in (1, 2, 3))
    assert worst == pytest.approx(peak, rel=1e-5)
    assert float(values['limb1_actuator_force_fraction']) == pytest.approx(
        abs(expected.actuator_forces[0]) / 40.0, rel=1e-5)


def test_inputs_go_stale_without_joint_states(monitor):
    probe = monitor()

    def stale():
        status = latest_status(probe, ': inputs')
        return status is not None and status.level == b'\x03'
    assert probe.spin_until(stale)
    assert 'no joint_states received' in latest_status(probe, ': inputs').message


def test_inertia_from_joint_state_velocities(monitor, tmp_path):
    dynamic = tmp_path / 'dynamic.yaml'
    dynamic.write_text(PARAMS + '    inertia_enabled: true\n'
                       '    acceleration_filter_time_constant: 0.0\n'
                       '    link_t_inertia: [0.01, 0.0, 0.0, 0.01, 0.0, 0.002]\n')
    probe = monitor(params=dynamic)
    reference = Mechanism.from_params_file(dynamic)
    poses = _poses(reference, 6, seed=9)
    rng = np.random.default_rng(10)
    previous = None
    for k in range(6):
        stamp = 6000 * SECOND + k * 10 * MS
        velocities = rng.normal(0.0, 0.2, 3)
        probe.send_wrench(stamp, [0, 0, -40, 0, 0, 0])
        probe.spin_until(lambda: False, 0.02)
        probe.send_joints(stamp, poses.lengths[k] - 0.3, velocities=velocities)
        outputs = probe.wait_cycle(stamp)
        # Rates as sent; with no filter, accelerations the backward difference of rates.
        accels = np.zeros(3) if previous is None else (velocities - previous) / 0.01
        previous = velocities
        reference.reset()
        expected = reference.solve(poses.lengths[k], [0, 0, -40, 0, 0, 0],
                                   platform_wrench_frame='base', leg_rates=velocities,
                                   leg_accelerations=accels)
        _assert_cycle_matches(outputs, expected, poses.lengths[k] - 0.3, velocities)


def test_markers_show_the_reaction_forces(monitor, params_file):
    probe = monitor('-p', 'publish_markers:=true', '-p', 'marker_scale:=0.01')
    reference = Mechanism.from_params_file(params_file)
    poses = _poses(reference, 1, seed=6)
    lengths = poses.lengths[0]
    stamp = 5000 * SECOND
    probe.send_wrench(stamp, [0, 0, -40, 0, 0, 0])
    probe.spin_until(lambda: False, 0.02)
    probe.send_joints(stamp, lengths - 0.3)
    probe.wait_cycle(stamp)
    assert probe.spin_until(lambda: probe.received['reaction_markers'])
    markers = probe.received['reaction_markers'][-1].markers
    # Nine reaction arrows, then the three legs and the platform's outline as line strips.
    assert len(markers) == 13 and all(m.header.frame_id == 'base' for m in markers)
    assert [m.type for m in markers] == [Marker.ARROW] * 9 + [Marker.LINE_STRIP] * 4
    points = {m.ns: np.array([[p.x, p.y, p.z] for p in m.points]) for m in markers[9:]}
    tops = poses.sphere_centres[0]  # inverse kinematics: independent of the node's FK
    for k in range(3):
        np.testing.assert_allclose(points[f'limb{k + 1}_leg'],
                                   [reference.geometry.base_joints[k], tops[k]], atol=1e-9)
    np.testing.assert_allclose(points['platform'], tops[[0, 1, 2, 0]], atol=1e-9)
    expected = reference.solve(lengths, [0, 0, -40, 0, 0, 0], platform_wrench_frame='base')
    actuator = next(m for m in markers if m.ns == 'limb2_actuator')
    start, end = actuator.points
    arrow = np.array([end.x - start.x, end.y - start.y, end.z - start.z])
    assert np.linalg.norm(arrow) == pytest.approx(0.01 * abs(expected.actuator_forces[1]),
                                                  rel=1e-9)


def test_use_sim_time_follows_clock(monitor):
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock
    probe = monitor('-p', 'use_sim_time:=true')
    # The monitor's /clock subscription, matched on both sides (wait_for_monitor's does not
    # cover it): no tick is lost.
    assert probe.spin_until(lambda: probe.clock.get_subscription_count() > 0)
    probe.sync()
    sim = 7_000_000 * SECOND
    for k in range(200):
        sec, nanosec = divmod(sim + k * 10 * MS, SECOND)
        probe.clock.publish(Clock(clock=Time(sec=sec, nanosec=nanosec)))
        probe.spin_until(lambda: False, 0.01)

    def own_stamps():
        return [stamp_ns(m) for m in probe.received['/diagnostics']
                if any(probe.node.get_namespace() in s.name for s in m.status)]
    # The timer runs on the simulated 2 s (period 0.2 s): its reports come, however late.
    assert probe.spin_until(lambda: own_stamps()), 'no diagnostics on simulated time'
    stamps = own_stamps()
    assert all(sim <= s <= sim + 3 * SECOND for s in stamps), stamps


@pytest.mark.parametrize(('text', 'code', 'message'), [
    ('/**:\n  ros__parameters:\n    base_radius: -0.4\n    platform_radius: 0.3\n'
     '    link_s_length: 0.3\n    link_t_length: 0.3\n', 1,
     "ERROR: parameter 'base_radius' = -0.4: allowed range is (0, 100]"),
    ('/**:\n  ros__parameters:\n    platform_radius: 0.3\n', 1,
     'ERROR: missing required parameter(s): base_radius, link_s_length, link_t_length'),
    ('/**:\n  ros__parameters:\n    base_radius: 0.4\n    platform_radiu: 0.3\n'
     '    link_s_length: 0.3\n    link_t_length: 0.3\n', 1,
     "ERROR: parameter 'platform_radiu' is not known: did you mean 'platform_radius'?"),
    ('/**:\n  ros__parameters:\n    base_radius: 0.4\n    platform_radius: 0.3\n'
     '    link_s_length: 0.3\n    link_t_length: 0.3\n    wrench_timeout: -1.0\n', 1,
     "ERROR: parameter 'wrench_timeout' = -1.0: allowed range is [0, 3600]"),
    ('/**:\n  ros__parameters:\n    base_radius: [0.4\n', 2, 'ERROR: failed to initialize rcl'),
])
def test_bad_parameters_file_exits_with_its_reason(tmp_path, text, code, message):
    path = tmp_path / 'bad.yaml'
    path.write_text(textwrap.dedent(text))
    run = subprocess.run([installed_command('rps-force-monitor'), '--ros-args', '--params-file',
                          str(path)], capture_output=True, text=True, timeout=30, check=False)
    assert run.returncode == code, run.stderr
    assert message in run.stderr


def test_no_parameters_file_says_which_to_give():
    run = subprocess.run([installed_command('rps-force-monitor')], capture_output=True,
                         text=True, timeout=30, check=False)
    assert run.returncode == 1, run.stderr
    lines = [line for line in run.stderr.splitlines() if line.startswith('ERROR:')]
    assert len(lines) == 1 and lines[0].startswith(
        'ERROR: missing required parameter(s): base_radius, platform_radius'), run.stderr
    example = share_directory() / 'config' / 'paper_3rps.yaml'
    assert '--ros-args --params-file FILE' in lines[0] and str(example) in lines[0]
    assert example.is_file()
