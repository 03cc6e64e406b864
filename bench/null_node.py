#!/usr/bin/env python3
"""
The reference node of bench/bench_node.py: the live node's shape, without its work.

It subscribes to ``joint_states`` and ``platform_wrench`` with the live node's input
QoS (best effort, volatile, keep last 100) and, for each ``joint_states`` message,
publishes the live node's thirteen outputs (``actuator_forces``, the nine
``reactions/limb{i}_{revolute,prismatic,spherical}``, ``platform_pose``, ``overload``,
``peak_load_fraction``: the same topics, types, frame ids and array lengths, reliable
depth 10) as bytes serialised once at start-up, with the ``joint_states`` stamp patched
into every header (``overload`` and ``peak_load_fraction`` have none) so that latency
can be measured downstream. Like the live node, it publishes only to the
topics that have a subscriber (followed through its publishers' matched events),
freezes the start-up objects out of the garbage collector and spins rclpy's
EventsExecutor. It computes nothing: what it costs is the floor of any rclpy node
in the live node's place. It publishes no ``/diagnostics``, and is a plain node, not a
managed one (the live node's lifecycle adds services and ``<node>/transition_event``,
which bench_node.py leaves out, and nothing per cycle).

bench_node.py starts it as a process of its own, as it starts the live node::

    .venv/bin/python bench/null_node.py --ros-args -r __ns:=/NAMESPACE

and, against a live node with ``wrench_source: efforts``, with ``--efforts`` before
``--ros-args``: then ``estimated_wrench``, ``effort_residual`` and ``contact`` too.
"""

from __future__ import annotations

import gc
import struct
import sys
from typing import Any

from geometry_msgs.msg import PoseStamped, WrenchStamped
import rclpy
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rps_force_monitor.monitoring.messages import pose_frame, reaction_frames
from rps_force_monitor.params.tables import MONITOR_PARAMETERS
from rps_force_monitor.ros.spinning import spin_until
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Float64

NODE_NAME = 'null_force_monitor'
# docs/interfaces.md, section 2.2: the live node's QoS.
INPUT_QOS = QoSProfile(depth=100, reliability=qos_profile_sensor_data.reliability,
                       durability=qos_profile_sensor_data.durability,
                       history=qos_profile_sensor_data.history)
OUTPUT_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
# Every output starts with a std_msgs/Header: after the 4-byte CDR encapsulation
# header come the stamp's int32 sec and uint32 nanosec.
CDR_LITTLE_ENDIAN = b'\x00\x01'
STAMP = struct.Struct('<iI')
STAMP_AT = 4


def output_templates(efforts: bool = False) -> list[tuple[str, Any, bytes]]:
    """
    Return (topic, type, serialised message) of the thirteen outputs, in the node's order.

    ``efforts``: and the three of ``wrench_source: efforts`` after them.
    """
    joints = list(MONITOR_PARAMETERS['actuator_joints'].default)
    templates: list[tuple[str, Any, Any]] = [(
        'actuator_forces', JointState,
        JointState(name=joints, position=[0.36] * len(joints), effort=[28.5] * len(joints)))]
    for topic, frame_id, _, _ in reaction_frames():
        msg = WrenchStamped()
        msg.header.frame_id = frame_id
        msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = 12.5, 5.6, 28.5
        msg.wrench.torque.y, msg.wrench.torque.z = 1.31, -1.37
        templates.append((topic, WrenchStamped, msg))
    pose = PoseStamped()
    pose.header.frame_id = pose_frame()
    pose.pose.position.z, pose.pose.orientation.w = 0.35, 1.0
    templates.append(('platform_pose', PoseStamped, pose))
    templates.append(('overload', Bool, Bool(data=False)))
    templates.append(('peak_load_fraction', Float64, Float64(data=0.0)))
    if efforts:
        estimate = WrenchStamped()
        estimate.header.frame_id = 'platform'
        estimate.wrench.force.z, estimate.wrench.torque.x = -25.0, 0.5
        templates += [('estimated_wrench', WrenchStamped, estimate),
                      ('effort_residual', JointState,
                       JointState(name=joints, effort=[-8.3] * len(joints))),
                      ('contact', Bool, Bool(data=False))]
    serialised = []
    for topic, msg_type, msg in templates:
        data = serialize_message(msg)
        if data[:2] != CDR_LITTLE_ENDIAN:
            raise RuntimeError(f'{topic}: serialised as {data[:4]!r}, not little-endian CDR')
        serialised.append((topic, msg_type, data))
    return serialised


class _Output:
    """One output topic: its publisher, its bytes around the stamp, its subscriber count."""

    def __init__(self, node: Node, topic: str, msg_type: Any, data: bytes) -> None:
        self.stamped = hasattr(msg_type(), 'header')
        self.data = data  # as it is, without a header
        self.head, self.tail = data[:STAMP_AT], data[STAMP_AT + STAMP.size:]
        self.subscriptions = 0
        self.publisher = node.create_publisher(
            msg_type, topic, OUTPUT_QOS,
            event_callbacks=PublisherEventCallbacks(matched=self._matched))
        self.subscriptions = self.publisher.get_subscription_count()

    def _matched(self, info: Any) -> None:
        self.subscriptions = info.current_count


class NullForceMonitor(Node):
    """For each joint_states, publish the outputs' fixed bytes with its stamp; nothing else."""

    def __init__(self, efforts: bool = False) -> None:
        super().__init__(NODE_NAME)
        self.wrench: WrenchStamped | None = None
        self.outputs = [_Output(self, topic, msg_type, data)
                        for topic, msg_type, data in output_templates(efforts)]
        self.create_subscription(JointState, 'joint_states', self.joint_states_callback,
                                 INPUT_QOS)
        self.create_subscription(WrenchStamped, 'platform_wrench', self.platform_wrench_callback,
                                 INPUT_QOS)

    def platform_wrench_callback(self, msg: WrenchStamped) -> None:
        """Hold the wrench, as the live node does, and use it for nothing."""
        self.wrench = msg

    def joint_states_callback(self, msg: JointState) -> None:
        """Publish every output that has a subscriber, stamped with the message's stamp."""
        stamp = STAMP.pack(msg.header.stamp.sec, msg.header.stamp.nanosec)
        for output in self.outputs:
            if output.subscriptions:
                output.publisher.publish(output.head + stamp + output.tail if output.stamped
                                         else output.data)


def main() -> int:
    """Run the reference node until SIGINT or SIGTERM, as the live node's main does."""
    from rclpy.experimental import EventsExecutor

    rclpy.init(args=sys.argv)
    node = NullForceMonitor(efforts='--efforts' in sys.argv)
    gc.collect()
    gc.freeze()
    executor = EventsExecutor()
    executor.add_node(node)
    try:
        spin_until(executor, lambda: False)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
