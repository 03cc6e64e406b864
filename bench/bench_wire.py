#!/usr/bin/env python3
"""
Benchmark the node's eleven outputs: template bytes (monitoring.wire) against message objects.

Prints, per cycle: the templates' fill in a tight loop (timeit); then, with a sink in a
process of its own subscribed to all eleven topics (or none with ``--no-sink``), the
CPU time of this thread over cycles paced at ``--rate`` Hz, for the old path (lay the
outputs out, fill eleven reused rclpy messages, publish them) and the new one (fill
the templates, publish the bytes), and for publishing alone. Run with the project's
environment: ``.venv/bin/python bench/bench_wire.py``.
"""

from __future__ import annotations

import argparse
import array
import os
import statistics
import subprocess
import sys
import time
import timeit
from typing import Any, Callable

NAMESPACE = '/bench_wire'
JOINTS = ('limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic')


def _types() -> dict[str, Any]:
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from rps_force_monitor.monitoring.messages import OUTPUT_TOPICS
    from sensor_msgs.msg import JointState
    special = {'actuator_forces': JointState, 'platform_pose': PoseStamped}
    return {topic: special.get(topic, WrenchStamped) for topic in OUTPUT_TOPICS}


def sink() -> None:
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    rclpy.init()
    node = rclpy.create_node('bench_wire_sink', namespace=NAMESPACE)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    subscriptions = [node.create_subscription(t, topic, lambda msg: None, qos)
                     for topic, t in _types().items()]
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, RuntimeError):  # SIGINT, possibly inside a take
        pass
    del subscriptions


def _paced(fn: Callable[[], Any], cycles: int, rate: float, rounds: int) -> list[float]:
    """Return this thread's CPU time per cycle (us) of each round of cycles paced at rate."""
    out = []
    for _ in range(rounds):
        start = time.thread_time()
        for _ in range(cycles):
            fn()
            time.sleep(1.0 / rate)
        out.append((time.thread_time() - start) / cycles * 1e6)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--no-sink', action='store_true', help='publish to nobody')
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--cycles', type=int, default=2000)
    parser.add_argument('--rounds', type=int, default=7)
    parser.add_argument('--role', choices=['bench', 'sink'], default='bench')
    args = parser.parse_args()
    if args.role == 'sink':
        sink()
        return
    env = dict(os.environ)  # docs/interfaces.md: DDS on this host, in a domain of our own
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
    os.environ.update(env)

    from builtin_interfaces.msg import Time
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message, serialize_message
    from rps_force_monitor import Mechanism
    from rps_force_monitor.monitoring.cycle import Solved
    from rps_force_monitor.monitoring.messages import (
        cycle_outputs, output_messages, OUTPUT_TOPICS, time_of)
    from rps_force_monitor.monitoring.wire import OutputWire
    from rps_force_monitor.params.share import share_directory
    from rps_force_monitor.ros.outputs import RCLPY_TYPES

    mechanism = Mechanism.from_params_file(share_directory() / 'config' / 'paper_3rps.yaml')
    solution = mechanism.solve([0.36, 0.37, 0.38], [1.0, 2.0, -30.0, 0.1, 0.2, 0.3])
    solved = Solved(1_718_000_000_123_456_789, (0.06, 0.07, 0.08), (0.01, 0.02, 0.03),
                    solution)
    wire = OutputWire(RCLPY_TYPES, serialize_message, deserialize_message, JOINTS)

    def fill() -> list[bytes]:
        octets, spans = wire.fill(solved)
        return [octets[first:end] for _, first, end in spans]

    for name, fn in (('fill the templates', lambda: wire.fill(solved)),
                     ('fill and cut the eleven bytes', fill),
                     ('lay out (cycle_outputs)', lambda: cycle_outputs(solved, JOINTS))):
        times = [t / 20000 * 1e6 for t in timeit.Timer(fn, timer=time.thread_time).repeat(
            number=20000, repeat=9)]
        print(f'tight loop: {name:38s} median {statistics.median(times):6.1f} us, '
              f'min {min(times):6.1f} us')

    process = None if args.no_sink else subprocess.Popen(
        [sys.executable, __file__, '--role', 'sink'], env=env)
    rclpy.init()
    node = rclpy.create_node('bench_wire', namespace=NAMESPACE)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    publishers = [node.create_publisher(t, topic, qos) for topic, t in _types().items()]
    try:
        deadline = time.monotonic() + 20.0
        while process and time.monotonic() < deadline and not all(
                p.get_subscription_count() for p in publishers):
            time.sleep(0.05)
        time.sleep(1.0)
        publish = [p.publish for p in publishers]
        # The old node: eleven rclpy messages made once, refilled and published per cycle.
        messages = [msg for _, msg in output_messages(RCLPY_TYPES, cycle_outputs(
            solved, JOINTS))]
        joints, wrenches, pose = messages[0], messages[1:10], messages[10]

        def objects() -> None:
            outputs = cycle_outputs(solved, JOINTS)
            stamp = time_of(Time, outputs.stamp_ns)
            joints.header.stamp = stamp
            joints.position = array.array('d', outputs.positions)
            joints.velocity = array.array('d', outputs.velocities)
            joints.effort = array.array('d', outputs.efforts)
            publish[0](joints)
            for k, (msg, reaction) in enumerate(zip(wrenches, outputs.reactions)):
                msg.header.stamp = stamp
                force, torque = msg.wrench.force, msg.wrench.torque
                force.x, force.y, force.z = reaction.force
                torque.x, torque.y, torque.z = reaction.torque
                publish[1 + k](msg)
            pose.header.stamp = stamp
            position, orientation = pose.pose.position, pose.pose.orientation
            position.x, position.y, position.z = outputs.position
            orientation.x, orientation.y, orientation.z, orientation.w = outputs.orientation_xyzw
            publish[10](pose)

        def templates() -> None:
            octets, spans = wire.fill(solved)
            for topic, first, end in spans:
                publish[topic](octets[first:end])

        data = fill()
        print(f'paced at {args.rate:g} Hz, {"no" if process is None else "a"} sink in '
              'another process: CPU time of this thread per cycle')
        for name, fn in (('objects: lay out, fill, publish eleven', objects),
                         ('templates: fill, publish eleven bytes', templates),
                         ('publish eleven messages only', lambda: [
                             p(m) for p, m in zip(publish, messages)]),
                         ('publish eleven bytes only', lambda: [
                             p(d) for p, d in zip(publish, data)])):
            times = _paced(fn, args.cycles, args.rate, args.rounds)
            print(f'  {name:42s} median {statistics.median(times):7.1f} us, '
                  f'min {min(times):7.1f} us')
        assert len(OUTPUT_TOPICS) == len(data) == 11
    finally:
        node.destroy_node()
        rclpy.shutdown()
        if process is not None:
            process.send_signal(2)
            process.wait(10)


if __name__ == '__main__':
    main()
