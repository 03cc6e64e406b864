"""
``rps-bag-play`` and ``rps-bag-record``: rosbags in and out of a live ROS 2 graph.

There is no rosbag2 command line here, so the package brings the two halves a
replay into the live node needs. The player publishes a bag's messages with their
original timing (or faster, slower) and ``/clock``; the recorder writes what the
node publishes into a new bag. Both move serialised messages as they are (CDR bytes
straight from and to rosbags), so nothing is converted on the way.
"""

from __future__ import annotations

from collections.abc import Sequence
import importlib
import os
from pathlib import Path
import signal
import sys
import time
from typing import Any

from rps_force_monitor.bags import BagError, output_topic, OUTPUT_TYPES, STORAGES
from rps_force_monitor.cli import ArgumentParser, UsageError

__all__ = ['play_main', 'record_main']


def _message_class(msgtype: str) -> Any:
    package, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


def _keep_dds_on_this_host() -> None:
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


def play_main(argv: Sequence[str] | None = None) -> int:
    """Publish a bag's messages with their recorded timing; return the exit status."""
    parser = ArgumentParser(prog='rps-bag-play', description=play_main.__doc__)
    parser.add_argument('bag', type=Path, metavar='BAG')
    parser.add_argument('--rate', type=float, default=1.0,
                        help='playback speed factor (default 1: the recorded timing)')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC', help='only these topics')
    parser.add_argument('--clock', type=float, default=100.0, metavar='HZ',
                        help='publish /clock at this rate, 0 for none (default 100)')
    parser.add_argument('--wait-for-subscribers', type=float, default=10.0, metavar='S',
                        help='wait up to S seconds for every topic to have a subscriber')
    try:
        args = parser.parse_args(argv)
        if not args.rate > 0:
            raise UsageError(f'--rate {args.rate}: must be > 0')
        return _play(args)
    except (UsageError, BagError) as err:
        print(f'ERROR: {err}', file=sys.stderr)
        return 2


def _play(args: Any) -> int:
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError

    _keep_dds_on_this_host()
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    if not args.bag.exists():
        raise BagError(f'bag {str(args.bag)!r} does not exist')
    try:
        reader = Reader(args.bag)
        reader.open()
    except (ReaderError, OSError, ValueError) as err:
        raise BagError(f'bag {str(args.bag)!r} cannot be read: {err}') from err
    connections = [c for c in reader.connections if not args.topics or c.topic in args.topics]
    if not connections:
        raise BagError(f'bag {str(args.bag)!r} has none of the topics {args.topics}')
    rclpy.init()
    node = rclpy.create_node('rps_bag_player')
    # Reliable, so that a best-effort subscriber and a reliable one can both listen.
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    publishers = {c.id: node.create_publisher(_message_class(c.msgtype), c.topic, qos)
                  for c in connections}
    clock = node.create_publisher(Clock, '/clock', 10) if args.clock > 0 else None
    deadline = time.monotonic() + args.wait_for_subscribers
    while time.monotonic() < deadline and not all(
            p.get_subscription_count() for p in publishers.values()):
        time.sleep(0.05)
    time.sleep(0.5 if args.wait_for_subscribers else 0.0)  # discovery settles on both sides
    sent = 0
    try:
        start_wall, start_bag, next_clock = time.monotonic(), None, 0.0
        for connection, log_time, raw in reader.messages(connections):
            start_bag = log_time if start_bag is None else start_bag
            due = start_wall + (log_time - start_bag) * 1e-9 / args.rate
            while (left := due - time.monotonic()) > 0:
                if clock is not None and time.monotonic() >= next_clock:
                    now = start_bag + int((time.monotonic() - start_wall) * args.rate * 1e9)
                    clock.publish(_clock(Clock, now))
                    next_clock = time.monotonic() + 1.0 / args.clock
                time.sleep(min(left, 0.001))
            if clock is not None and time.monotonic() >= next_clock:
                clock.publish(_clock(Clock, log_time))
                next_clock = time.monotonic() + 1.0 / args.clock
            publishers[connection.id].publish(bytes(raw))
            sent += 1
    except (ReaderError, OSError, ValueError, KeyError) as err:
        raise BagError(f'bag {str(args.bag)!r} is corrupt: {err}') from err
    finally:
        reader.close()
        time.sleep(0.2)  # let the last reliable samples leave
        node.destroy_node()
        rclpy.try_shutdown()
    print(f'rps-bag-play: published {sent} messages on {len(publishers)} topics')
    return 0


def _clock(clock_type: Any, stamp: int) -> Any:
    from builtin_interfaces.msg import Time
    sec, nanosec = divmod(stamp, 1_000_000_000)
    return clock_type(clock=Time(sec=sec, nanosec=nanosec))


def record_main(argv: Sequence[str] | None = None) -> int:
    """Record the force monitor's outputs (or other topics) into a new bag."""
    parser = ArgumentParser(prog='rps-bag-record', description=record_main.__doc__)
    parser.add_argument('output', type=Path, metavar='OUTPUT_BAG')
    parser.add_argument('--namespace', default='', help="the monitor's namespace")
    parser.add_argument('--storage', choices=sorted(STORAGES), default='sqlite3')
    parser.add_argument('--duration', type=float, default=0.0, metavar='S',
                        help='stop after S seconds (default: at SIGINT or SIGTERM)')
    try:
        args = parser.parse_args(argv)
        if args.output.exists():
            raise BagError(f'output bag {str(args.output)!r} exists already: not overwriting')
        return _record(args)
    except (UsageError, BagError) as err:
        print(f'ERROR: {err}', file=sys.stderr)
        return 2


def _record(args: Any) -> int:
    from rosbags.rosbag2 import Writer

    from rps_force_monitor.bags import typestore

    _keep_dds_on_this_host()
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from rps_force_monitor.node import spin_until

    rclpy.init()
    node = rclpy.create_node('rps_bag_recorder', namespace=args.namespace or '/')
    writer = Writer(args.output, version=Writer.VERSION_LATEST,
                    storage_plugin=STORAGES[args.storage])
    writer.open()
    store = typestore()
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    counts: dict[str, int] = {}
    subscriptions = []
    for topic, msgtype in OUTPUT_TYPES.items():
        name = output_topic(topic, args.namespace)
        connection = writer.add_connection(name, msgtype, typestore=store)

        def record(raw: bytes, connection: Any = connection, name: str = name) -> None:
            writer.write(connection, time.time_ns(), raw)
            counts[name] = counts.get(name, 0) + 1
        subscriptions.append(node.create_subscription(_message_class(msgtype), name, record,
                                                      qos, raw=True))
    stop = False

    def on_signal(*_: object) -> None:
        nonlocal stop
        stop = True
    signal.signal(signal.SIGTERM, on_signal)
    print('rps-bag-record: recording', flush=True)
    deadline = time.monotonic() + args.duration if args.duration > 0 else None
    executor = EventsExecutor()
    executor.add_node(node)
    try:
        spin_until(executor, lambda: stop or (deadline is not None
                                              and time.monotonic() >= deadline))
    finally:
        executor.shutdown()
        writer.close()
        node.destroy_node()
        rclpy.try_shutdown()
    print(f'rps-bag-record: wrote {sum(counts.values())} messages to {args.output}')
    return 0


if __name__ == '__main__':  # pragma: no cover
    sys.exit(play_main())
