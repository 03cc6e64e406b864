"""
Hold the outputs' serialised CDR (rps_force_monitor.monitoring.wire) to the message objects.

Three references, each independent of the templates: rosbags' CDR serialiser (pure
Python, zero padding) byte for byte; rclpy's ``serialize_message``, byte for byte
except its alignment padding, which it leaves as heap garbage (and, for a JointState,
8 bytes of it past the end) where the templates write zeros; and what a subscriber
receives over DDS when the message objects themselves are published. The live node's
outputs against the API are in test_node.py.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rps_force_monitor.bag.storage import deserialise, message_types, serialise, typestore
from rps_force_monitor.core.results import ROW, Solution
from rps_force_monitor.monitoring.cycle import Solved
from rps_force_monitor.monitoring.messages import (
    cycle_outputs, effort_messages, EFFORT_TOPICS, output_messages, OUTPUT_TOPICS)
from rps_force_monitor.monitoring.wire import ALL_OUTPUTS, EffortWire, OutputWire, TemplateError
from rps_force_monitor.ros.outputs import raw_publish, RCLPY_TYPES

JOINTS = ('leg_a', 'leg_b', 'leg_c')
SECOND = 1_000_000_000


def _wire(prefix='', serialise=serialize_message, deserialise=deserialize_message,
          joints=JOINTS):
    return OutputWire(RCLPY_TYPES, serialise, deserialise, joints, prefix)


def _numbers(rng, shape):
    """Floats of every magnitude and sign, with a few of the awkward ones."""
    values = rng.normal(0.0, 1.0, shape) * 10.0 ** rng.integers(-300, 300, shape)
    flat = values.reshape(-1)
    specials = np.array([0.0, -0.0, 5e-324, -1.7976931348623157e308, 1.0])
    picks = rng.random(flat.size) < 0.1
    flat[picks] = rng.choice(specials, picks.sum())
    return values


def _random_cycle(rng, velocities):
    # A row as the kernel writes it, every number drawn (the wire reads the solution's
    # numbers from its row).
    solution = Solution(lengths=rng.uniform(0.3, 0.5, 3), row=_numbers(rng, ROW))
    stamp = int(rng.integers(-2**31, 2**31)) * SECOND + int(rng.integers(0, SECOND))
    return Solved(stamp_ns=stamp, positions=tuple(_numbers(rng, 3).tolist()),
                  velocities=tuple(_numbers(rng, 3).tolist()) if velocities else None,
                  solution=solution)


def _unsigned(solved):
    """Return the same cycle with -0.0 written as 0.0, as every output writes it."""
    return Solved(stamp_ns=solved.stamp_ns,
                  positions=tuple(x + 0.0 for x in solved.positions),
                  velocities=None if solved.velocities is None else tuple(
                      x + 0.0 for x in solved.velocities),
                  solution=Solution(lengths=solved.solution.lengths,
                                    row=solved.solution.row + 0.0))


@pytest.mark.parametrize('prefix', ['', 'robot1/', 'werkzelle_\u00fc/'])
def test_bytes_equal_the_serialisers_of_the_message_objects(prefix):
    wire = _wire(prefix)
    store, bag_types = typestore(), message_types()
    rng = np.random.default_rng(len(prefix))
    for k in range(150):
        solved = _random_cycle(rng, velocities=k % 3 != 0)
        encoded = wire.encode(solved)
        assert [OUTPUT_TOPICS[i] for i, _ in encoded] == list(OUTPUT_TOPICS)
        outputs = cycle_outputs(_unsigned(solved), JOINTS, prefix)
        rclpy_messages = output_messages(RCLPY_TYPES, outputs)
        bag_messages = output_messages(bag_types, outputs)
        for (_, data), (topic, msg), (_, bag_msg) in zip(encoded, rclpy_messages, bag_messages):
            assert type(data) is bytes
            # rosbags writes zero padding and nothing past the end: byte for byte.
            assert data == bytes(store.serialize_cdr(bag_msg, bag_msg.__msgtype__)), topic
            # rclpy's serialiser: the same bytes wherever the template's are not zero
            # padding; nothing but garbage past the template's end.
            theirs = serialize_message(msg)
            assert len(theirs) in (len(data), len(data) + 8), topic
            differ = [i for i, (a, b) in enumerate(zip(data, theirs)) if a != b]
            assert all(data[i] == 0 for i in differ), (topic, differ)
            assert deserialize_message(data, type(msg)) == msg, topic


def test_rosbags_serialiser_builds_the_same_templates_for_the_replay():
    """The module is ROS-free: with rosbags' CDR functions it writes the same bytes."""
    store = typestore()
    bags = OutputWire(message_types(), lambda msg: store.serialize_cdr(msg, msg.__msgtype__),
                      lambda data, msg_type: store.deserialize_cdr(data, msg_type.__msgtype__),
                      JOINTS, 'robot1/')
    wire = _wire('robot1/')
    rng = np.random.default_rng(13)
    for k in range(20):
        solved = _random_cycle(rng, velocities=k % 2 == 0)
        assert bags.encode(solved) == wire.encode(solved)


def test_the_efforts_bytes_equal_the_serialisers_of_the_message_objects():
    """estimated_wrench, effort_residual and contact, from rclpy's and rosbags' templates."""
    store, bag_types = typestore(), message_types()
    live = EffortWire(RCLPY_TYPES, serialize_message, deserialize_message, JOINTS,
                      'robot1/platform')
    bags = EffortWire(bag_types, serialise, deserialise, JOINTS, 'robot1/platform')
    rng = np.random.default_rng(24)
    for k in range(100):
        stamp = int(rng.integers(-2**31, 2**31)) * SECOND + int(rng.integers(0, SECOND))
        residual, wrench, contact = _numbers(rng, 3), _numbers(rng, 6), bool(k % 2)
        encoded = live.encode(stamp, residual, wrench, contact)
        assert bags.encode(stamp, residual, wrench, contact) == encoded
        assert [topic for topic, _ in encoded] == list(EFFORT_TOPICS)
        for (topic, data), (_, msg), (_, bag_msg) in zip(
                encoded, effort_messages(RCLPY_TYPES, stamp, JOINTS, 'robot1/platform',
                                         residual + 0.0, wrench + 0.0, contact),
                effort_messages(bag_types, stamp, JOINTS, 'robot1/platform', residual + 0.0,
                                wrench + 0.0, contact)):
            assert data == bytes(store.serialize_cdr(bag_msg, bag_msg.__msgtype__)), topic
            assert deserialize_message(data, type(msg)) == msg, topic
    # Each left out when the cycle has none of it.
    assert [t for t, _ in live.encode(SECOND, None, None, False)] == ['contact']
    assert live.encode(SECOND, [1.0, 2.0, 3.0], None, None)[0][0] == 'effort_residual'


def test_a_padded_layout_zeroes_what_rclpy_leaves_as_garbage():
    """The templates must not carry rclpy's heap garbage: its padding is never theirs."""
    wire = _wire('robot1/')  # 'robot1/limb1_leg_base' leaves 7 bytes of padding
    solved = _random_cycle(np.random.default_rng(3), velocities=True)
    data = dict(wire.encode(solved))[OUTPUT_TOPICS.index('reactions/limb1_revolute')]
    # The frame id's length at 12, its 21 characters and NUL from 16, padding to 44.
    assert data[16:37] == b'robot1/limb1_leg_base' and data[37:44] == bytes(7)
    assert len(data) == 44 + 48


def test_wanted_topics_only_and_the_layout_follows_the_velocities():
    wire = _wire()
    rng = np.random.default_rng(7)
    moving, still = _random_cycle(rng, True), _random_cycle(rng, False)
    everything = dict(wire.encode(moving))
    assert wire.encode(moving, 0) == []
    pose = OUTPUT_TOPICS.index('platform_pose')
    assert wire.encode(moving, 1 << pose) == [(pose, everything[pose])]
    some = (1 << 0) | (1 << 4) | (1 << 10)
    assert wire.encode(moving, some) == [(k, everything[k]) for k in (0, 4, 10)]
    joints = wire.encode(still, 1)
    message = deserialize_message(joints[0][1], type(RCLPY_TYPES.JointState()))
    assert list(message.velocity) == [] and list(message.name) == list(JOINTS)
    assert dict(wire.encode(moving, ALL_OUTPUTS)) == everything  # nothing left over


def test_a_stamp_beyond_int32_seconds_is_refused_not_wrapped():
    """Refuse what rclpy's serialiser would wrap (2**31 s to -2**31 s): no input stamp can be."""
    wire = _wire()
    solved = _random_cycle(np.random.default_rng(5), velocities=False)
    for stamp in (2**31 * SECOND, -2**31 * SECOND - 1):
        with pytest.raises(ValueError, match='seconds out of the int32 range'):
            wire.encode(Solved(stamp, solved.positions, None, solved.solution))
    octets, spans = wire.fill(solved, 1)
    assert [(0, octets[a:b]) for _, a, b in spans] == wire.encode(solved, 1)


def _pose_corrupted(change):
    """Return rclpy's serialiser with ``change`` made to every platform_pose's bytes."""
    def serialise(msg):
        data = serialize_message(msg)
        return change(data) if hasattr(msg, 'pose') else data
    return serialise


@pytest.mark.parametrize(('change', 'message'), [
    (lambda data: data[:-8] + bytes(8),
     'the sentinel of orientation_xyzw[3] occurs 0 times in the serialised outputs '
     '(with velocities: nowhere), expected exactly once'),
    (lambda data: data + data[-8:],
     'the sentinel of orientation_xyzw[3] occurs 2 times in the serialised outputs '
     '(with velocities: platform_pose byte 76, platform_pose byte 84), expected exactly once'),
    (lambda data: data[:4] + bytes(8) + data[12:],
     'platform_pose (with velocities): the stamp sentinel occurs 0 times in its serialised '
     'bytes, expected once'),
    (lambda data: data + data[4:12],
     'platform_pose (with velocities): the stamp sentinel occurs 2 times'),
    (lambda data: b'\x00\x00' + data[2:],
     'platform_pose: the serialiser wrote encapsulation 00000000, not little-endian CDR'),
    (lambda data: data[:12] + b'\x06' + data[13:],
     'platform_pose: platform_pose.header.frame_id expected at byte 12 as 05000000626173650'
     '0, the serialiser wrote 060000006261736500'),
], ids=['number-missing', 'number-twice', 'stamp-missing', 'stamp-twice', 'big-endian',
        'misplaced'])
def test_a_sentinel_not_found_exactly_once_is_refused(change, message):
    with pytest.raises(TemplateError) as caught:
        _wire(serialise=_pose_corrupted(change))
    assert message in str(caught.value)


def test_the_build_time_check_refuses_a_template_the_serialiser_does_not_follow():
    def frame_follows_the_force(msg):
        """Serialise with a frame id that depends on a number: no template can follow it."""
        data = serialize_message(msg)
        if hasattr(msg, 'wrench') and msg.wrench.force.x < 0.0:
            data = data.replace(b'limb', b'LIMB')
        return data

    follows = (r'^reactions/limb\d_\w+: the template filled with a check cycle differs from '
               "the serialiser's bytes from byte 16 on")
    with pytest.raises(TemplateError, match=follows):
        _wire(serialise=frame_follows_the_force)

    def rounding(data, msg_type):
        msg = deserialize_message(data, msg_type)
        if hasattr(msg, 'pose'):
            msg.pose.position.y = float(np.float32(msg.pose.position.y))
        return msg

    with pytest.raises(TemplateError, match='platform_pose: the .*deserialises with other values '
                                            r'in platform_pose\.pose\.position\.y'):
        _wire(deserialise=rounding)


def test_bytes_equal_what_publishing_the_message_objects_sends():
    """
    Over DDS in this process: a raw subscriber's bytes from the objects and from the wire.

    The wire's bytes go out as the node sends them, through :func:`raw_publish`: on this
    rclpy, its publisher handle's ``publish_raw``.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from ros_helpers import unique_namespace

    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node('wire_probe', namespace=unique_namespace('wire'), context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    received, publishers = {}, {}
    types = {'actuator_forces': RCLPY_TYPES.JointState,
             'platform_pose': RCLPY_TYPES.PoseStamped}
    try:
        # One pair of topics per layout: a publisher's payloads are recycled, and a topic
        # whose layout changes carries the last payload's bytes in its padding.
        for velocities in (True, False):
            for topic in OUTPUT_TOPICS:
                msg_type = types.get(topic, RCLPY_TYPES.WrenchStamped)
                for source in ('objects', 'wire'):
                    name = f'{source}_{int(velocities)}/{topic}'
                    publishers[name] = node.create_publisher(msg_type, name, qos)
                    received[name] = []
                    node.create_subscription(msg_type, name, received[name].append, qos,
                                             raw=True)
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and not all(
                p.get_subscription_count() for p in publishers.values()):
            executor.spin_once(timeout_sec=0.01)
        sends = {name: raw_publish(publisher) for name, publisher in publishers.items()}
        assert all(send.__name__ == 'publish_raw' for send in sends.values())
        wire = _wire('cell/')
        rng = np.random.default_rng(11)
        for k in range(20):
            velocities = k % 2 == 0
            solved = _random_cycle(rng, velocities)
            messages = output_messages(RCLPY_TYPES, cycle_outputs(_unsigned(solved), JOINTS,
                                                                  'cell/'))
            for (_, data), (topic, msg) in zip(wire.encode(solved), messages):
                publishers[f'objects_{int(velocities)}/{topic}'].publish(msg)
                sends[f'wire_{int(velocities)}/{topic}'](data)
            executor.spin_once(timeout_sec=0)
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and sum(map(len, received.values())) < 20 * 22:
            executor.spin_once(timeout_sec=0.01)
        for velocities in (True, False):
            for topic in OUTPUT_TOPICS:
                objects = received[f'objects_{int(velocities)}/{topic}']
                assert len(objects) == 10, topic
                assert received[f'wire_{int(velocities)}/{topic}'] == objects, topic
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)


def test_raw_publish_falls_back_to_publish_without_a_raw_handle():
    """An rclpy whose publisher handle has no publish_raw (a stand-in: none such is here)."""
    class Publisher:
        handle = object()

        def publish(self, msg):
            return msg

    publisher = Publisher()
    assert raw_publish(publisher) == publisher.publish
