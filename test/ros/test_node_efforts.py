"""
``wrench_source: efforts`` over DDS: the live node and the replay agree message for message.

The monitor runs as a user starts it, in a process of its own; the probe here feeds it
1 kHz ``joint_states`` whose efforts are what the drives would measure under gravity
and a tool force at ``tool_point`` (the sensor-fed solve of that force, plus 0.5 N of
noise), with a 60 N force step (about 20 N on each actuator), and efforts missing,
non-finite or on a refused pose along the way. It sends each message once the monitor
has answered the last (``contact`` goes out every cycle), so that none is lost, and
writes the same messages to a bag that ``rps-force-replay --wrench-source efforts``
replays. DDS stays on this host (conftest.py).
"""

from __future__ import annotations

import math
import subprocess

from bag_helpers import joint_state, output_values, read_bag, stamp_of, wrench, write_bag
from helpers import installed_command, params_yaml
import numpy as np
from ros_helpers import (
    ACTUATORS, DEADLINE, EFFORT_OUTPUTS, latest_status, MonitorProcess, Probe, stamp_ns,
    status_values, unique_namespace)
from rps_force_monitor import Mechanism

MS = 1_000_000
T0 = 3 * 10**12
TOOL_POINT = [0.03, -0.02, 0.12]
N = 400
STEP_AT = 200  # the cycle the 60 N tool force begins at
NO_EFFORT, NAN_EFFORT, NAN_POSITION = 80, 81, 300


def _params(tmp_path):
    path = tmp_path / 'params.yaml'
    path.write_text(params_yaml(
        platform_mass=2.0, link_t_mass=[0.4], wrench_source='efforts', tool_point=TOOL_POINT,
        observer_gain=50.0, contact_threshold=[10.0], contact_release=[5.0],
        diagnostics_period=0.2))
    return path


def _inputs(mechanism):
    """Return the N cycles: (stamp, positions, velocities, efforts) from the sensor-fed solve."""
    rng = np.random.default_rng(24)
    t = np.arange(N) * 1e-3
    heights = 0.35 + 0.01 * np.sin(2 * math.pi * t)
    poses = mechanism.inverse_kinematics(heights, 0.5 * np.sin(math.pi * t), 0.1 + 0.0 * t)
    cycles = []
    for k in range(N):
        force = np.array([0.0, 0.0, -60.0]) if k >= STEP_AT else np.zeros(3)
        wrench = np.r_[force, np.cross(TOOL_POINT, force)]
        solution = mechanism.solve(poses.lengths[k], wrench, platform_wrench_frame='platform')
        efforts = list(solution.actuator_forces + rng.normal(scale=0.5, size=3))
        positions = list(poses.lengths[k])
        if k == NO_EFFORT:
            efforts = []
        elif k == NAN_EFFORT:
            efforts[1] = math.nan
        elif k == NAN_POSITION:
            positions[0] = math.nan
        cycles.append((T0 + k * MS, positions, (0.0, 0.0, 0.0), efforts))
    return cycles


def test_live_efforts_outputs_equal_the_replay_message_for_message(tmp_path):
    params = _params(tmp_path)
    mechanism = Mechanism.from_params_file(params)
    cycles = _inputs(mechanism)
    namespace = unique_namespace('efforts')
    monitor = MonitorProcess(params, namespace)
    probe = Probe(namespace, efforts=True)
    try:
        probe.wait_for_monitor()
        assert probe.spin_until(lambda: all(
            probe.subscription(t).get_publisher_count() > 0 for t in EFFORT_OUTPUTS),
            DEADLINE), 'the efforts outputs never appeared'
        probe.sync()
        for k, (stamp, positions, velocities, efforts) in enumerate(cycles):
            probe.send_joints(stamp, positions, velocities=velocities, efforts=efforts)
            assert probe.spin_until(lambda k=k: len(probe.received['contact']) > k), (
                f'no contact output for cycle {k}')
        # The last cycle's estimate, and a report after it.
        last = cycles[-1][0]
        assert probe.spin_until(lambda: any(stamp_ns(m) == last
                                            for m in probe.received['estimated_wrench']))
        reports = len(probe.received['/diagnostics'])
        assert probe.spin_until(lambda: len(probe.received['/diagnostics']) > reports + 1)
        efforts_status = status_values(latest_status(probe, ': efforts'))
        inputs_status = status_values(latest_status(probe, ': inputs'))
    finally:
        probe.close()
        code, _, err = monitor.stop()
    assert code == 0, err

    # Refusals, each with its reason, and the contact's onset on /diagnostics.
    assert inputs_status['refused_no_effort'] == '1'
    assert inputs_status['refused_non_finite_input'] == '2'
    assert efforts_status['contacts'] == '1' and efforts_status['contact'] == 'true'
    onset = int(efforts_status['contact_onset_stamp_ns'])
    assert cycles[STEP_AT][0] <= onset <= cycles[STEP_AT + 30][0]
    direction = [float(x) for x in efforts_status['contact_peak_direction'].split()]
    np.testing.assert_allclose(direction, [0.0, 0.0, -1.0], atol=0.05)

    bag = write_bag(tmp_path / 'in', [
        ('/joint_states', stamp, joint_state(stamp, q, velocities=qd, efforts=e))
        for stamp, q, qd, e in cycles])
    replay = subprocess.run(
        [installed_command('rps-force-replay'), str(bag), '--output', str(tmp_path / 'out'),
         '--params-file', str(params), '--wrench-source', 'efforts', '--namespace', namespace],
        capture_output=True, text=True, timeout=300, check=False)
    assert replay.returncode == 3, replay.stderr  # three cycles refused
    assert 'contacts 1 (from the efforts)' in replay.stdout, replay.stdout
    offline = read_bag(tmp_path / 'out')

    for topic in ('estimated_wrench', 'effort_residual', 'actuator_forces'):
        live = probe.received[topic]
        replayed = [m for _, m in offline[f'{namespace}/{topic}']]
        assert [stamp_ns(m) for m in live] == [stamp_of(m) for m in replayed], topic
        # Every cycle but the three refused at the input or the efforts.
        assert len(live) == N - 3, topic
        for a, b in zip(live, replayed):
            np.testing.assert_allclose(output_values(a), output_values(b), rtol=0, atol=1e-9,
                                       err_msg=topic)
    live_contact = [m.data for m in probe.received['contact']]
    assert live_contact == [m.data for _, m in offline[f'{namespace}/contact']]
    assert len(live_contact) == N and not any(live_contact[:STEP_AT])
    assert all(live_contact[STEP_AT + 30:])
    # The estimate recovers the tool force once the observer has settled (5/K = 100 ms).
    estimated = {stamp_ns(m): output_values(m) for m in probe.received['estimated_wrench']}
    settled = np.array([estimated[cycles[k][0]] for k in range(STEP_AT + 100, N)
                        if cycles[k][0] in estimated])
    np.testing.assert_allclose(settled[:, :3].mean(axis=0), [0.0, 0.0, -60.0], atol=1.0)


def test_the_sensors_cross_check_live_equals_the_replay_and_flags_a_bias(tmp_path):
    """A sensor reading 15 N more than the drives carry: effort_residual, and a WARN."""
    path = tmp_path / 'params.yaml'
    path.write_text(params_yaml(platform_mass=2.0, link_t_mass=[0.4], wrench_timeout=10.0,
                                consistency_threshold=3.0, consistency_duration=0.05,
                                diagnostics_period=0.2))
    mechanism = Mechanism.from_params_file(path)
    rng = np.random.default_rng(25)
    n = 150
    poses = mechanism.inverse_kinematics(0.35 + 0.0 * np.arange(n), np.zeros(n),
                                         0.05 + np.arange(n) * 1e-4)
    true = np.array([2.0, -1.0, -20.0, 0.0, 0.0, 0.0])  # in the base frame: torque about O
    reading = true + [0.0, 0.0, -15.0, 0.0, 0.0, 0.0]
    stamps = [T0 + k * MS for k in range(n)]
    efforts = [mechanism.solve(poses.lengths[k], true, platform_wrench_frame='base')
               .actuator_forces + rng.normal(scale=0.5, size=3) for k in range(n)]
    namespace = unique_namespace('crosscheck')
    monitor = MonitorProcess(path, namespace)
    probe = Probe(namespace, efforts=True)
    try:
        probe.wait_for_monitor()
        assert probe.spin_until(
            lambda: probe.subscription('effort_residual').get_publisher_count() > 0)
        # The wrench held before the first joint_states: /diagnostics shows its age once
        # the monitor has it (sent again each second until then: best effort).

        def wrench_held():
            status = latest_status(probe, ': inputs')
            return status is not None and status_values(status)['platform_wrench_age_s'] != 'inf'
        for _ in range(int(DEADLINE)):
            if wrench_held():
                break
            probe.send_wrench(T0 - MS, reading)
            probe.spin_until(wrench_held, 1.0)
        assert wrench_held(), 'the monitor never took the platform wrench'
        for k in range(n):
            probe.send_joints(stamps[k], poses.lengths[k], efforts=efforts[k])
            assert probe.spin_until(lambda k=k: len(probe.received['effort_residual']) > k)
        reports = len(probe.received['/diagnostics'])
        assert probe.spin_until(lambda: len(probe.received['/diagnostics']) > reports + 1)
        status = latest_status(probe, ': efforts')
    finally:
        probe.close()
        code, _, err = monitor.stop()
    assert code == 0, err
    assert status.level == b'\x01' and 'disagree on' in status.message, status.message
    assert all(joint in status.message for joint in ACTUATORS), status.message

    bag = write_bag(tmp_path / 'in', [('/platform_wrench', T0 - MS, wrench(T0 - MS, reading))] + [
        ('/joint_states', stamps[k], joint_state(stamps[k], poses.lengths[k], efforts=efforts[k]))
        for k in range(n)])
    replay = subprocess.run(
        [installed_command('rps-force-replay'), str(bag), '--output', str(tmp_path / 'out'),
         '--params-file', str(path), '--namespace', namespace, '--quiet'],
        capture_output=True, text=True, timeout=300, check=False)
    assert replay.returncode == 0, replay.stderr
    replayed = [m for _, m in read_bag(tmp_path / 'out')[f'{namespace}/effort_residual']]
    live = probe.received['effort_residual']
    assert [stamp_ns(m) for m in live] == [stamp_of(m) for m in replayed] == stamps
    for a, b in zip(live, replayed):
        np.testing.assert_allclose(a.effort, b.effort, rtol=0, atol=1e-9)
    # The residual is what the bias asks of the drives, by the API, less the noise.
    biased = np.array([
        mechanism.solve(poses.lengths[k], reading, platform_wrench_frame='base').actuator_forces
        - mechanism.solve(poses.lengths[k], true, platform_wrench_frame='base').actuator_forces
        for k in range(n)])
    got = np.array([m.effort for m in live])
    assert np.abs(got + biased).max() < 2.5  # 5 sigma of the noise
    assert np.abs(biased).min() > 3.0  # every drive over the threshold
