"""
The running node's /tf over real DDS: the seven transforms of every cycle, as documented.

docs/interfaces.md section 2.3: with ``publish_tf``, every ``tf_period`` s of cycle
stamps, one tf2_msgs/TFMessage of seven transforms stamped with the cycle's stamp,
parent ``<frame_prefix><base_frame>``, children the platform (equal to
``platform_pose``) and per limb ``limb{i}_leg_base`` at A_i and ``limb{i}_leg_top`` at
a_i, both with axes (u_i, v_i, w_i). The leg frames are rebuilt here from the
geometry alone, as docs/conventions.md section 5 says a reader can: A_i = R n_i,
u_i = n_i x z, a_i = c + R_base_platform p_i, w_i = (a_i - A_i) / |a_i - A_i|,
v_i = w_i x u_i.

PyPI has no tf2_msgs: ./scripts/test builds it into the environment first
(scripts/build_tf2_msgs.sh, from tools/tf2_msgs). Where it cannot (no compiler, no
cmake) these tests skip with the script's reason.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
import sys

import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import MonitorProcess, Probe, stamp_ns, unique_namespace
from rps_force_monitor import Mechanism
from rps_force_monitor.monitoring import messages


def _tf_message_type():
    """Return tf2_msgs' TFMessage, or skip the module with the reason it is missing."""
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError:
        mark = Path(sys.prefix) / 'tf2_msgs-unavailable'  # scripts/build_tf2_msgs.sh's
        reason = (mark.read_text().strip() if mark.is_file() else
                  'tf2_msgs is not installed (scripts/build_tf2_msgs.sh builds it)')
        pytest.skip(f'/tf: {reason}', allow_module_level=True)
    return TFMessage


TFMessage = _tf_message_type()
# The type hash of a ROS 2 Jazzy distribution's tf2_msgs/msg/TFMessage.
JAZZY_TF_HASH = 'RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087'
BASE_RADIUS, PLATFORM_RADIUS = 0.4, 0.3
LIMB_ANGLES_DEG = (30.0, 270.0, 150.0)  # not the defaults: the frames must follow them
PARAMS = f"""\
/**:
  ros__parameters:
    base_radius: {BASE_RADIUS}
    platform_radius: {PLATFORM_RADIUS}
    limb_angles_deg: {list(LIMB_ANGLES_DEG)}
    link_s_length: 0.25
    link_t_length: 0.3
    platform_mass: 3.0
    link_s_mass: [1.0, 1.2, 0.8]
    link_t_mass: [0.6]
    length_offsets: [0.3, 0.3, 0.3]
    platform_wrench_required: false
"""
SECOND = 1_000_000_000
MS = 1_000_000
PREFIX = 'cell_7/'
_STAMPS = itertools.count(1000 * SECOND + 123, 10 * MS)  # nanoseconds too


class TfProbe(Probe):
    """The suite's probe, also on the absolute /tf: the messages by their stamp."""

    def __init__(self, namespace: str) -> None:
        super().__init__(namespace)
        self.tf: list = []
        self.tf_subscription = self.node.create_subscription(
            TFMessage, '/tf', self.tf.append,
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))

    def tf_at(self, stamp: int) -> list:
        """Return the /tf messages whose first transform carries ``stamp``."""
        return [m for m in self.tf if m.transforms and stamp_ns(m.transforms[0]) == stamp]


@pytest.fixture(scope='module')
def params_file(tmp_path_factory):
    path = tmp_path_factory.mktemp('tf') / 'monitor.yaml'
    path.write_text(PARAMS)
    return path


@pytest.fixture(scope='module')
def reference(params_file):
    return Mechanism.from_params_file(params_file)


def _start(params_file, *extra_args):
    """Start a monitor and a probe; return them once the probe has had a /tf from it."""
    namespace = unique_namespace('tf')
    process = MonitorProcess(params_file, namespace, *extra_args)
    probe = TfProbe(namespace)
    try:
        probe.wait_for_monitor()
        # /tf is published only to matched subscribers, counted by the node from its
        # matched events: a cycle whose /tf arrives says the node has heard of ours.
        assert probe.spin_until(lambda: probe.tf_subscription.get_publisher_count() > 0,
                                20.0), 'no /tf publisher'
        for _ in range(20):
            stamp = next(_STAMPS)
            _send(probe, stamp, (0.5, 0.5, 0.5))
            if probe.spin_until(lambda: probe.tf_at(stamp), 2.0):
                return process, probe
        raise AssertionError('the node never published /tf to the probe')
    except BaseException:
        probe.close()
        process.stop()
        raise


@pytest.fixture(scope='module')
def live(params_file):
    """Start one monitor without a frame prefix for the module, and a probe beside it."""
    process, probe = _start(params_file)
    yield probe
    probe.close()
    code, _, err = process.stop()
    assert code == 0, err


def _lengths(reference, k):
    rng = np.random.default_rng(k)
    return reference.inverse_kinematics(rng.uniform(0.3, 0.42), rng.uniform(-3, 3),
                                        rng.uniform(0.05, 0.25)).lengths[0]


def _send(probe, stamp, lengths):
    """Send one joint_states and wait for its cycle's eleven outputs; return them."""
    probe.send_joints(stamp, np.asarray(lengths) - 0.3)  # length_offsets
    return probe.wait_cycle(stamp)


def _tf_of_cycle(probe, stamp, lengths):
    """Send one cycle, wait for its /tf; return its outputs and its first /tf message."""
    outputs = _send(probe, stamp, lengths)
    assert probe.spin_until(lambda: probe.tf_at(stamp), 10.0), f'no /tf of cycle {stamp}'
    return outputs, probe.tf_at(stamp)[0]


def _published_none(probe, stamps, then_stamp, lengths):
    """
    Check that the cycles of ``stamps`` (sent) have no /tf, by one that must follow them.

    /tf is reliable and from one writer, so in order: once the /tf of ``then_stamp``
    (sent after them) has arrived, theirs would have.
    """
    _tf_of_cycle(probe, then_stamp, lengths)
    assert [s for s in stamps if probe.tf_at(s)] == []


def _quaternion_matrix(q):
    """Return the rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _vector(v):
    return np.array([v.x, v.y, v.z])


def _quaternion(q):
    return np.array([q.x, q.y, q.z, q.w])


def _leg_frames(position, orientation):
    """
    Rebuild the six leg frames from the pose and the geometry (docs/conventions.md 3-5).

    Return per limb (A_i, a_i, R_base_leg with the columns u_i, v_i, w_i).
    """
    rotation = _quaternion_matrix(orientation)
    frames = []
    for theta in np.radians(LIMB_ANGLES_DEG):
        n = np.array([math.cos(theta), math.sin(theta), 0.0])
        base_joint = BASE_RADIUS * n
        u = np.cross(n, [0.0, 0.0, 1.0])
        top = position + rotation @ (PLATFORM_RADIUS * n)  # p_i = r n_i in the platform
        w = (top - base_joint) / np.linalg.norm(top - base_joint)
        v = np.cross(w, u)
        frames.append((base_joint, top, np.column_stack((u, v, w))))
    return frames


def _check_cycle(tf, outputs, stamp, lengths, expected, prefix=''):
    """Check one cycle's /tf against its platform_pose, the API and the conventions."""
    assert len(tf.transforms) == 7
    children = [f'{prefix}platform'] + [f'{prefix}limb{i}_leg_{end}' for i in (1, 2, 3)
                                        for end in ('base', 'top')]
    assert [t.child_frame_id for t in tf.transforms] == children
    assert {t.header.frame_id for t in tf.transforms} == {f'{prefix}base'}
    assert [stamp_ns(t) for t in tf.transforms] == [stamp] * 7

    pose = outputs['platform_pose']
    assert pose.header.frame_id == f'{prefix}base' and stamp_ns(pose) == stamp
    position = np.array([pose.pose.position.x, pose.pose.position.y, pose.pose.position.z])
    orientation = _quaternion(pose.pose.orientation)
    platform = tf.transforms[0].transform
    np.testing.assert_allclose(_vector(platform.translation), position, rtol=0, atol=1e-12)
    np.testing.assert_allclose(_quaternion(platform.rotation), orientation, rtol=0, atol=1e-12)
    np.testing.assert_allclose(position, expected.position, rtol=0, atol=1e-12)
    np.testing.assert_allclose(orientation, expected.orientation_xyzw, rtol=0, atol=1e-12)

    for i, (base_joint, top, axes) in enumerate(_leg_frames(position, orientation)):
        leg_base, leg_top = (tf.transforms[1 + 2 * i].transform,
                             tf.transforms[2 + 2 * i].transform)
        np.testing.assert_allclose(_vector(leg_base.translation), base_joint, rtol=0,
                                   atol=1e-12, err_msg=f'A_{i + 1}')
        np.testing.assert_allclose(_vector(leg_top.translation), top, rtol=0, atol=1e-12,
                                   err_msg=f'a_{i + 1}')
        assert np.linalg.norm(top - base_joint) == pytest.approx(lengths[i], abs=1e-12)
        for transform in (leg_base, leg_top):
            q = _quaternion(transform.rotation)
            assert q[3] >= 0.0 and np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
            np.testing.assert_allclose(_quaternion_matrix(q), axes, rtol=0, atol=1e-12,
                                       err_msg=f'R_base_leg of limb {i + 1}')


def test_seven_transforms_per_cycle_equal_the_pose_and_the_leg_frames(live, reference):
    probe = live
    stamps = []
    for k in range(12):
        stamps.append(next(_STAMPS))
        lengths = _lengths(reference, k)
        outputs, tf = _tf_of_cycle(probe, stamps[-1], lengths)
        _check_cycle(tf, outputs, stamps[-1], lengths, reference.solve(lengths))
    # One message per cycle: /tf is reliable and from one writer, so in order, and a
    # second message of a cycle would have come before the next cycle's.
    _tf_of_cycle(probe, next(_STAMPS), lengths)
    assert [len(probe.tf_at(s)) for s in stamps] == [1] * len(stamps)


def test_tf_is_tf2_msgs_of_a_ros_distribution(live):
    """The monitor's /tf endpoint has the type name and hash a Jazzy installation has."""
    (info,) = [i for i in live.node.get_publishers_info_by_topic('/tf')
               if i.node_namespace == live.node.get_namespace()]
    assert info.topic_type == 'tf2_msgs/msg/TFMessage'
    assert str(info.topic_type_hash) == JAZZY_TF_HASH


def _due(stamps, period_ns, last):
    """Return the stamps the documented rule makes due, the last due stamp before them given."""
    due = []
    for stamp in stamps:
        if last is None or period_ns == 0 or stamp < last or stamp - last >= period_ns:
            due.append(stamp)
            last = stamp
    return due


def test_tf_period_thins_the_cycles_by_their_stamps(live, reference):
    probe = live
    lengths = _lengths(reference, 20)
    last_due = next(_STAMPS)  # a cycle published with period 0: the last one due
    _tf_of_cycle(probe, last_due, lengths)
    assert [r.successful for r in probe.set_monitor_parameters({'tf_period': 0.02})] == [True]
    try:
        start = last_due + 15 * MS  # the first cycle comes before a period has passed
        # Every 7 ms, then time goes back (a bag restarted): that cycle is due at once.
        stamps = [start + k * 7 * MS for k in range(16)] + [start + 3 * MS, start + 10 * MS]
        for stamp in stamps:
            _send(probe, stamp, lengths)
        due = _due(stamps, 20 * MS, last_due)
        assert 4 < len(due) < len(stamps)
        assert probe.spin_until(lambda: all(probe.tf_at(s) for s in due), 10.0), (
            f'missing /tf of {[s for s in due if not probe.tf_at(s)]}')
        # A cycle due under the rule after the last one, by which every /tf has come.
        then = stamps[-1] + 20 * MS
        _tf_of_cycle(probe, then, lengths)
        assert [s for s in stamps if probe.tf_at(s)] == due
    finally:
        probe.set_monitor_parameters({'tf_period': 0.0})
    for _ in range(2):  # period 0 again: every cycle
        stamp = next(_STAMPS) + 500 * SECOND
        _tf_of_cycle(probe, stamp, lengths)


def test_publish_tf_false_publishes_none(live, reference):
    probe = live
    lengths = _lengths(reference, 30)
    skipped = []
    assert [r.successful for r in probe.set_monitor_parameters({'publish_tf': False})] == [True]
    try:
        for k in range(6):
            skipped.append(next(_STAMPS) + 600 * SECOND)
            _send(probe, skipped[-1], _lengths(reference, 31 + k))  # solved, published
    finally:
        assert [r.successful for r in probe.set_monitor_parameters({'publish_tf': True})] == [
            True]
    _published_none(probe, skipped, skipped[-1] + 10 * MS, lengths)


def test_frame_prefix_names_every_frame(params_file, reference):
    """A monitor started with ``frame_prefix`` puts it before every frame id of /tf."""
    process, probe = _start(params_file, '-p', f'frame_prefix:={PREFIX}')
    try:
        for k in range(4):
            stamp = next(_STAMPS) + 700 * SECOND
            lengths = _lengths(reference, 40 + k)
            outputs, tf = _tf_of_cycle(probe, stamp, lengths)
            _check_cycle(tf, outputs, stamp, lengths, reference.solve(lengths), prefix=PREFIX)
    finally:
        probe.close()
        code, _, err = process.stop()
        assert code == 0, err


def _enable_tf(probe, lengths, offset):
    """Set ``publish_tf`` true and send cycles until one's /tf arrives; return its stamp."""
    assert [r.successful for r in probe.set_monitor_parameters({'publish_tf': True})] == [True]
    for _ in range(20):
        stamp = next(_STAMPS) + offset
        _send(probe, stamp, lengths)
        if probe.spin_until(lambda: probe.tf_at(stamp), 2.0):
            return stamp
    raise AssertionError('no /tf after publish_tf was set true')


def test_publish_tf_false_from_the_start_publishes_none(params_file, reference):
    """
    Started with ``publish_tf: false``, the node publishes no /tf until it is set true.

    /tf is reliable and from one writer, so in order: once the /tf of a cycle sent after
    the others has arrived, theirs would have. The second set of cycles comes after a /tf
    has arrived, so the node had matched the probe's subscription by then.
    """
    namespace = unique_namespace('tf_off')
    process = MonitorProcess(params_file, namespace, '-p', 'publish_tf:=false')
    probe = TfProbe(namespace)
    try:
        probe.wait_for_monitor()
        assert probe.spin_until(lambda: probe.tf_subscription.get_publisher_count() > 0,
                                20.0), 'no /tf publisher'
        lengths = _lengths(reference, 50)
        offset = 800 * SECOND
        skipped = [next(_STAMPS) + offset for _ in range(4)]
        for stamp in skipped:
            _send(probe, stamp, lengths)
        _enable_tf(probe, lengths, offset)
        assert probe.set_monitor_parameters({'publish_tf': False})[0].successful
        for _ in range(4):
            skipped.append(next(_STAMPS) + offset)
            _send(probe, skipped[-1], lengths)
        _enable_tf(probe, lengths, offset)
        assert [s for s in skipped if probe.tf_at(s)] == []
    finally:
        probe.close()
        code, _, err = process.stop()
        assert code == 0, err


def test_stamps_are_the_cycles_to_the_nanosecond(live, reference):
    """The stamps of /tf are the joint_states stamps, nanoseconds included."""
    probe = live
    lengths = _lengths(reference, 60)
    for odd in (1, 999_999_999):
        stamp = (next(_STAMPS) + 900 * SECOND) // SECOND * SECOND + odd
        _, tf = _tf_of_cycle(probe, stamp, lengths)
        assert {messages.stamp_ns(t.header.stamp) for t in tf.transforms} == {stamp}
