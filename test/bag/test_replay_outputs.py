"""
The replay's /tf, overload and peak_load_fraction, and its conditioned platform wrench.

Bags are written with rosbags and the outputs read back with the independent ``mcap``
reader (mcap + mcap-ros2-support) or rosbags. The expected numbers come from the API
(:meth:`Mechanism.inverse_kinematics` for the pose that made each cycle's lengths,
:meth:`Mechanism.solve` for its loads) and from definitions written out here: the leg
frames of docs/conventions.md, each load's fraction of its rating, and the first-order
low-pass of the platform wrench, never from an earlier replay.
"""

from __future__ import annotations

import math
import subprocess

from bag_helpers import (
    joint_state, MS, read_bag, REPLAY_PARAMS, stamp_of, T, T0, wrench, write_bag)
from helpers import installed_command, pip_only
import numpy as np
import pytest
from rps_force_monitor import Mechanism
from rps_force_monitor.bag.replay import replay
from rps_force_monitor.params.file import read_params_file

RATINGS = {'actuator_force_rating': 40.0, 'spherical_force_rating': 45.0,
           'prismatic_force_rating': 30.0, 'prismatic_moment_rating': 8.0,
           'revolute_force_rating': 60.0, 'revolute_moment_rating': 9.0}


def _params(tmp_path, extra: str):
    path = tmp_path / 'params.yaml'
    path.write_text(REPLAY_PARAMS + extra)
    return path, Mechanism.from_params_file(path)


def _moving(mechanism, n, seed, *, period=MS, frame_id='base'):
    """Cycles every ``period`` ns with a fresh wrench each (base axes, torque about O)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * period * 1e-9
    poses = mechanism.inverse_kinematics(0.33 + 0.04 * np.sin(9 * t), 40 * t,
                                         0.22 * np.abs(np.sin(25 * t)))
    messages, cycles = [], []
    for k in range(n):
        stamp = T0 + k * period
        load = rng.normal(0, [15, 15, 30, 3, 3, 2])
        lead = stamp - MS // 5
        messages.append(('/platform_wrench', lead, wrench(lead, load, frame_id)))
        messages.append(('/joint_states', stamp, joint_state(stamp, poses.lengths[k] - 0.3)))
        cycles.append((stamp, poses.lengths[k], load, k))
    return messages, cycles, poses


def _rotate(q, vector):
    """Rotate ``vector`` by the unit quaternion q = (x, y, z, w): q v q*."""
    u = np.asarray(q[:3], dtype=float)
    v = np.asarray(vector, dtype=float)
    return v + 2.0 * np.cross(u, np.cross(u, v) + q[3] * v)


def _conventions_frames(mechanism, poses, k):
    """Per limb (A_i, a_i, u_i, v_i, w_i) of pose k, from conventions.md sections 3 to 5."""
    config = mechanism.config
    out = []
    for i, angle in enumerate(np.radians(config.limb_angles_deg)):
        n = np.array([math.cos(angle), math.sin(angle), 0.0])
        u = np.array([math.sin(angle), -math.cos(angle), 0.0])
        base_joint = config.base_radius * n
        sphere = poses.position[k] + poses.rotation[k] @ (config.platform_radius * n)
        w = (sphere - base_joint) / np.linalg.norm(sphere - base_joint)
        out.append((i + 1, base_joint, sphere, u, np.cross(w, u), w))
    return out


def _fraction(solution):
    """Return the largest fraction of its rating any load reaches (norms, as documented)."""
    worst = 0.0
    for k in range(3):
        loads = {'actuator_force_rating': abs(solution.actuator_forces[k]),
                 'spherical_force_rating': np.linalg.norm(solution.spherical[k]),
                 'prismatic_force_rating': np.linalg.norm(solution.prismatic[k][:3]),
                 'prismatic_moment_rating': np.linalg.norm(solution.prismatic[k][3:]),
                 'revolute_force_rating': np.linalg.norm(solution.revolute[k][:3]),
                 'revolute_moment_rating': np.linalg.norm(solution.revolute[k][3:])}
        worst = max(worst, max(float(v) / RATINGS[key] for key, v in loads.items()))
    return worst


def _read_mcap(bag):
    make_reader = pip_only('mcap.reader').make_reader
    DecoderFactory = pip_only('mcap_ros2.decoder').DecoderFactory

    (mcap_file,) = bag.glob('*.mcap')
    out: dict[str, list] = {}
    with mcap_file.open('rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append((schema.name, message.log_time, decoded))
    return out


def test_tf_and_loads_in_an_mcap_read_by_the_mcap_reader(tmp_path):
    ratings = ''.join(f'    {key}: {value}\n' for key, value in RATINGS.items())
    params, mechanism = _params(tmp_path, ratings + "    frame_prefix: 'cell/'\n"
                                "    base_frame: 'world'\n    platform_frame: 'top'\n"
                                '    load_error_fraction: 1.2\n    load_warn_fraction: 0.9\n')
    # The wrench comes in the renamed base frame, with the prefix.
    messages, cycles, poses = _moving(mechanism, 150, seed=11, frame_id='cell/world')
    source = write_bag(tmp_path / 'in', messages, storage='mcap')
    summary = replay(source, tmp_path / 'out', params=read_params_file(params),
                     namespace='robot1')
    assert summary.solved == 150
    topics = _read_mcap(tmp_path / 'out')
    tf, pose_messages = topics['/tf'], topics['/robot1/platform_pose']
    overload, peak = topics['/robot1/overload'], topics['/robot1/peak_load_fraction']
    assert len(tf) == len(pose_messages) == len(overload) == len(peak) == 150
    assert {m[0] for m in tf} == {'tf2_msgs/msg/TFMessage'}
    assert {m[0] for m in overload} == {'std_msgs/msg/Bool'}
    assert {m[0] for m in peak} == {'std_msgs/msg/Float64'}
    flags = []
    for (stamp, lengths, load, k), (_, tf_log, message), (_, _, pose), (_, load_log, flag), \
            (_, _, fraction) in zip(cycles, tf, pose_messages, overload, peak):
        assert tf_log == load_log == stamp  # logged with the cycle's joint_states
        transforms = message.transforms
        assert [(t.header.frame_id, t.child_frame_id) for t in transforms] == [
            ('cell/world', 'cell/top')] + [('cell/world', f'cell/limb{i}_leg_{end}')
                                           for i in (1, 2, 3) for end in ('base', 'top')]
        assert all(stamp_of(t) == stamp for t in transforms)
        assert stamp_of(pose) == stamp and pose.header.frame_id == 'cell/world'
        # base -> platform is platform_pose exactly, and the pose that made the lengths.
        top = transforms[0].transform
        p, q = pose.pose.position, pose.pose.orientation
        translation = [top.translation.x, top.translation.y, top.translation.z]
        rotation = [top.rotation.x, top.rotation.y, top.rotation.z, top.rotation.w]
        assert translation == [p.x, p.y, p.z] and rotation == [q.x, q.y, q.z, q.w]
        np.testing.assert_allclose(translation, poses.position[k], atol=1e-9)
        np.testing.assert_allclose(rotation, poses.orientation_xyzw[k], atol=1e-9)
        for i, base_joint, sphere, u, v, w in _conventions_frames(mechanism, poses, k):
            for t, origin in ((transforms[2 * i - 1], base_joint), (transforms[2 * i], sphere)):
                tr, ro = t.transform.translation, t.transform.rotation
                np.testing.assert_allclose([tr.x, tr.y, tr.z], origin, atol=1e-9)
                quaternion = [ro.x, ro.y, ro.z, ro.w]
                for axis, expected in zip(np.eye(3), (u, v, w)):
                    np.testing.assert_allclose(_rotate(quaternion, axis), expected, atol=1e-9)
        want = _fraction(mechanism.solve(lengths, load, platform_wrench_frame='base'))
        assert fraction.data == pytest.approx(want, rel=1e-9, abs=1e-12)
        assert flag.data is (want > 1.2)
        flags.append(flag.data)
    assert any(flags) and not all(flags)  # both kinds of cycle were there


def test_tf_period_by_stamps_and_publish_tf_false(tmp_path):
    params, mechanism = _params(tmp_path, '    tf_period: 0.01\n')
    messages, cycles, _ = _moving(mechanism, 60, seed=4, period=3 * MS)  # a cycle every 3 ms
    restarted = messages + [(topic, log + 10**9, msg) for topic, log, msg in messages]
    source = write_bag(tmp_path / 'in', restarted)  # the same stamps again: time goes back
    run = subprocess.run([installed_command('rps-force-replay'), str(source), '--output',
                          str(tmp_path / 'out'), '--params-file', str(params)],
                         capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 3, run.stderr  # the time jump
    topics = read_bag(tmp_path / 'out')
    stamps = [stamp for stamp, *_ in cycles]
    due, last = [], None
    for stamp in stamps + stamps:
        if last is None or stamp < last or stamp - last >= 10 * MS:
            due.append(stamp)
            last = stamp
    assert [stamp_of(m.transforms[0]) for _, m in topics['/tf']] == due
    assert len(due) == 2 * 15  # 0, 12, 24, ... ms of each pass
    assert len(topics['/overload']) == len(topics['/peak_load_fraction']) == 120
    assert all(not m.data for _, m in topics['/overload'])  # no ratings: never overloaded
    assert all(m.data == 0.0 for _, m in topics['/peak_load_fraction'])
    assert '/tf 30' in run.stdout and '/overload 120' in run.stdout, run.stdout
    assert '/reactions/* (9 topics) 1080' in run.stdout

    params.write_text(REPLAY_PARAMS + '    publish_tf: false\n')
    replay(source, tmp_path / 'no_tf', params=read_params_file(params))
    no_tf = read_bag(tmp_path / 'no_tf')
    assert '/tf' not in no_tf and len(no_tf['/peak_load_fraction']) == 120


def test_markers_with_publish_markers_read_by_the_mcap_reader(tmp_path):
    params, mechanism = _params(tmp_path, '    publish_markers: true\n'
                                '    marker_scale: 0.01\n')
    messages, cycles, poses = _moving(mechanism, 20, seed=5)
    source = write_bag(tmp_path / 'in', messages, storage='mcap')
    replay(source, tmp_path / 'out', params=read_params_file(params))
    markers = _read_mcap(tmp_path / 'out')['/reaction_markers']
    assert len(markers) == 20
    for (stamp, lengths, load, k), (schema, log_time, message) in zip(cycles, markers):
        assert schema == 'visualization_msgs/msg/MarkerArray' and log_time == stamp
        shown = message.markers
        assert [m.type for m in shown] == [0] * 9 + [4] * 4  # ARROW, then LINE_STRIP
        assert all(m.header.frame_id == 'base' and stamp_of(m) == stamp for m in shown)
        expected = mechanism.solve(lengths, load, platform_wrench_frame='base')
        for i, base_joint, sphere, u, v, w in _conventions_frames(mechanism, poses, k):
            arrow = next(m for m in shown if m.ns == f'limb{i}_actuator')
            start, end = (np.array([p.x, p.y, p.z]) for p in arrow.points)
            np.testing.assert_allclose(end - start, 0.01 * expected.actuator_forces[i - 1] * w,
                                       atol=1e-9)
            leg = next(m for m in shown if m.ns == f'limb{i}_leg')
            np.testing.assert_allclose([[p.x, p.y, p.z] for p in leg.points],
                                       [base_joint, sphere], atol=1e-9)
        outline = next(m for m in shown if m.ns == 'platform')
        np.testing.assert_allclose([[p.x, p.y, p.z] for p in outline.points],
                                   poses.sphere_centres[k][[0, 1, 2, 0]], atol=1e-9)
    replay(source, tmp_path / 'plain', params=read_params_file(_params(tmp_path, '')[0]))
    assert '/reaction_markers' not in _read_mcap(tmp_path / 'plain')


def test_help_lists_the_outputs():
    run = subprocess.run([installed_command('rps-force-replay'), '--help'], capture_output=True,
                         text=True, timeout=60, check=False)
    assert run.returncode == 0
    text = ' '.join(run.stdout.split())
    for topic in ('actuator_forces', 'platform_pose', 'overload', 'peak_load_fraction', '/tf',
                  '/diagnostics'):
        assert topic in text, topic


def test_bias_and_low_pass_of_the_platform_wrench(tmp_path):
    """
    The solved forces are the API's for the de-biased, low-passed wrench, filtered here.

    Readings in the platform frame, unevenly spaced, some cycles with two readings,
    and the bag played twice in a row (time goes back: the filter restarts). The
    filter, by its definition: y = x - b at the first reading and whenever the stamp
    goes back, else y += (1 - exp(-dt / tau)) (x - b - y), dt from the header stamps.
    """
    tau, bias = 0.004, np.array([1.5, -2.0, 4.0, 0.2, -0.1, 0.3])
    params, mechanism = _params(tmp_path, f'    wrench_filter_time_constant: {tau}\n'
                                f'    wrench_bias: {bias.tolist()}\n'
                                "    wrench_bias_frame: 'platform'\n")
    rng = np.random.default_rng(21)
    n = 120
    t = np.cumsum(rng.uniform(0.4e-3, 3e-3, n))  # each reading after the last cycle
    poses = mechanism.inverse_kinematics(0.34 + 0.03 * np.sin(30 * t), 50 * t,
                                         0.2 * np.abs(np.sin(20 * t)))
    messages, readings, cycles = [], [], []
    for k in range(n):
        stamp = T0 + int(round(t[k] * 1e9))
        for extra in ((300_000, 100_000) if k % 4 == 1 else (100_000,)):
            reading = rng.normal(0, [20, 20, 40, 3, 3, 3]) + [0, 0, -30, 0, 0, 0]
            messages.append(('/platform_wrench', stamp - extra,
                             wrench(stamp - extra, reading, frame_id='platform')))
            readings.append((stamp - extra, reading))
        messages.append(('/joint_states', stamp, joint_state(stamp, poses.lengths[k] - 0.3)))
        cycles.append((stamp, poses.lengths[k], len(readings) - 1))
    span = messages[-1][1] - messages[0][1] + 10**8
    source = write_bag(tmp_path / 'in', messages + [(topic, log + span, m)
                                                    for topic, log, m in messages])
    summary = replay(source, tmp_path / 'out', params=read_params_file(params))
    assert summary.solved == 2 * n and summary.time_jumps == 1

    filtered, y, last = [], None, None
    for stamp, reading in readings + readings:
        x = reading - bias
        if y is None or stamp < last:
            y = x
        else:
            y = y + (1.0 - math.exp(-(stamp - last) * 1e-9 / tau)) * (x - y)
        filtered.append(y)
        last = stamp
    forces = read_bag(tmp_path / 'out')['/actuator_forces']
    assert len(forces) == 2 * n
    moved = 0.0
    for (stamp, lengths, index), (_, msg) in zip(cycles + [(s, L, i + len(readings))
                                                           for s, L, i in cycles], forces):
        assert stamp_of(msg) == stamp
        want = mechanism.solve(lengths, filtered[index], platform_wrench_frame='platform')
        np.testing.assert_allclose(msg.effort, want.actuator_forces, rtol=0,
                                   atol=1e-9 * max(1.0, float(np.abs(want.actuator_forces).max())))
        raw = mechanism.solve(lengths, readings[index % len(readings)][1],
                              platform_wrench_frame='platform')
        moved = max(moved, float(np.abs(raw.actuator_forces - want.actuator_forces).max()))
    assert moved > 1.0  # the bias and the filter really changed the forces


def test_a_stamp_beyond_the_int32_seconds_fails_with_nothing_written(
        tmp_path, params_file, mechanism):
    """A header stamp whose nanoseconds carry it past 2**31 - 1 s cannot be written back."""
    lengths = mechanism.inverse_kinematics(0.35, 0.0, 0.1).lengths[0]
    late = T['builtin_interfaces/msg/Time'](sec=2**31 - 1, nanosec=1_500_000_000)
    messages = []
    for k in range(5):
        stamp = T0 + k * MS
        message, load = joint_state(stamp, lengths - 0.3), wrench(stamp, [0, 0, -20, 0, 0, 0])
        if k == 3:  # the wrench too, so that the cycle is solved
            message.header.stamp = load.header.stamp = late
        messages += [('/platform_wrench', stamp - 1000, load), ('/joint_states', stamp, message)]
    source = write_bag(tmp_path / 'in', messages)
    run = subprocess.run([installed_command('rps-force-replay'), str(source), '--output',
                          str(tmp_path / 'out'), '--params-file', str(params_file)],
                         capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 2 and 'Traceback' not in run.stderr, run.stderr
    last = run.stderr.strip().splitlines()[-1]
    assert last.startswith('ERROR: output bag') and 'int32' in last, last
    assert not (tmp_path / 'out').exists()


@pytest.mark.parametrize('prefix', ['', 'cell/'])
def test_templates_write_the_serialisers_bytes(prefix):
    """TfWire, LoadWire and OutputWire (base_frame) with rosbags' CDR: the serialiser's bytes."""
    from rps_force_monitor.bag.storage import deserialise, message_types, serialise
    from rps_force_monitor.core.results import ROW, Solution
    from rps_force_monitor.monitoring.cycle import Solved
    from rps_force_monitor.monitoring.frames import FrameTransform, transform_frames
    from rps_force_monitor.monitoring.messages import (
        cycle_outputs, load_messages, output_messages, tf_message)
    from rps_force_monitor.monitoring.wire import LoadWire, OutputWire, TfWire

    types = message_types()
    parent, children = transform_frames(prefix, 'world', 'top')
    tf_wire = TfWire(types, serialise, deserialise, parent, children)
    loads = LoadWire(types, serialise, deserialise)
    joints = ['a', 'b', 'c']
    wire = OutputWire(types, serialise, deserialise, joints, prefix, base_frame='world')
    rng = np.random.default_rng(5)
    for _ in range(30):
        stamp = int(rng.integers(0, 2**31 - 1)) * 10**9 + int(rng.integers(0, 10**9))
        values = rng.normal(0, 3, (7, 7))
        transforms = [FrameTransform(parent, child, tuple(row[:3]), tuple(row[3:]))
                      for child, row in zip(children, values.tolist())]
        assert tf_wire.encode(stamp, values) == serialise(tf_message(types, stamp, transforms))
        fraction, limit = float(rng.uniform(0, 2)), float(rng.uniform(0.5, 1.5))
        assert list(loads.encode(fraction, limit)) == [
            serialise(m) for _, m in load_messages(types, fraction, limit)]
        solved = Solved(stamp, tuple(rng.normal(size=3)), None,
                        Solution(np.ones(3), rng.normal(size=ROW)))
        messages = output_messages(types, cycle_outputs(solved, joints, prefix,
                                                        base_frame='world'))
        assert messages[-1][1].header.frame_id == prefix + 'world'
        assert [data for _, data in wire.encode(solved)] == [serialise(m) for _, m in messages]
