"""
``rps-bag-play``: a rosbag's messages into a live ROS 2 graph.

There is no rosbag2 command line here, so the package brings the two halves a
replay into the live node needs: this player, and the recorder
(:mod:`~rps_force_monitor.bridge.recorder`). The player publishes a bag's messages with
their original timing (or faster, slower) and ``/clock``, moving serialised messages as
they are (CDR bytes straight from rosbags), so nothing is converted on the way.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterator, Sequence
import contextlib
import dataclasses
import math
from pathlib import Path
import sys
import time
from typing import Any

from rps_force_monitor.bag.storage import absolute_namespace, BagError, typestore, UNREADABLE
from rps_force_monitor.bridge.shared import (
    check_namespace, import_message_class, keep_dds_on_this_host)
from rps_force_monitor.cli.arguments import ArgumentParser, UsageError
from rps_force_monitor.cli.outputs import stop_on_signals, Terminated
from rps_force_monitor.monitoring.messages import time_of

__all__ = ['play_main']

PLAY_EPILOG = """\
Before playing, it waits up to --wait-for-subscribers seconds until every topic it
plays has --subscribers subscribers, saying on stderr which have too few; it plays
anyway when the wait ends. Messages go out reliable, as stored (CDR bytes), each
checked to decode first.

Exit status: 0 played; 2 bad arguments, or a missing, unreadable or corrupt bag
(one ERROR: line); 130 stopped by SIGINT (Ctrl-C), 143 by SIGTERM."""


@dataclasses.dataclass
class _Progress:
    total: int | None = None
    sent: int = 0

    def __str__(self) -> str:
        if self.total is None:
            return 'before playing'
        return f'after {self.sent} of {self.total} messages'


def play_main(argv: Sequence[str] | None = None) -> int:
    """Publish a bag's messages with their recorded timing (and /clock) into the graph."""
    parser = ArgumentParser(prog='rps-bag-play', description=play_main.__doc__,
                            epilog=PLAY_EPILOG,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('bag', type=Path, metavar='BAG',
                        help='a bag folder, or its .db3 / .mcap file')
    parser.add_argument('--rate', type=float, default=1.0,
                        help='playback speed factor (default 1: the recorded timing)')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC', help='only these topics')
    parser.add_argument('--clock', type=float, default=100.0, metavar='HZ',
                        help='publish /clock at this rate, 0 for none (default 100)')
    parser.add_argument('--wait-for-subscribers', type=float, default=10.0, metavar='S',
                        help='wait up to S seconds for every topic to have its subscribers '
                        '(default 10)')
    parser.add_argument('--subscribers', type=int, default=1, metavar='N',
                        help='the subscribers to wait for on every topic (default 1; 2 for '
                        'the monitor and rps-bag-record --inputs)')
    parser.add_argument('--namespace', default='/', metavar='NS',
                        help='publish every topic of the bag inside NS (robot1: /joint_states '
                             'goes out as /robot1/joint_states), as a monitor run with '
                             '-r __ns:=/NS listens; /clock stays global (default /)')
    progress = _Progress()
    try:
        with stop_on_signals():
            args = parser.parse_args(argv)
            if not (math.isfinite(args.rate) and args.rate > 0):
                raise UsageError(f'--rate {args.rate}: must be > 0')
            for option, value in (('--clock', args.clock),
                                  ('--wait-for-subscribers', args.wait_for_subscribers)):
                if not (math.isfinite(value) and value >= 0):
                    raise UsageError(f'{option} {value}: must be >= 0')
            if args.subscribers < 1:
                raise UsageError(f'--subscribers {args.subscribers}: must be >= 1')
            return _play(args, progress)
    except Terminated as err:
        print(f'rps-bag-play: stopped by {err} {progress}', file=sys.stderr)
        return err.exit_status
    except (UsageError, BagError) as err:
        print(f'ERROR: {err}', file=sys.stderr)
        return 2


def _play(args: Any, progress: _Progress) -> int:
    from rosbags.rosbag2 import Reader

    with contextlib.ExitStack() as stack:
        if not (args.bag.exists() or args.bag.is_symlink()):
            raise BagError(f'bag {str(args.bag)!r} does not exist')
        reader = _reading(args.bag, 'cannot be read', lambda: Reader(args.bag))
        _reading(args.bag, 'cannot be read', reader.open)
        stack.callback(reader.close)
        connections = _connections(reader, args.topics, args.bag)
        classes = {c.id: import_message_class(c.topic, c.msgtype) for c in connections}

        keep_dds_on_this_host()
        import rclpy
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from rosgraph_msgs.msg import Clock

        # rclpy's own handlers would shut the context down under our feet; SIGINT and
        # SIGTERM raise Terminated here instead (stop_on_signals).
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        stack.callback(rclpy.try_shutdown)
        node = rclpy.create_node('rps_bag_player')
        stack.callback(node.destroy_node)
        # Reliable, so that a best-effort subscriber and a reliable one can both listen.
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        # The bag's topics, made relative and put in the namespace (a valid one, checked).
        namespace = absolute_namespace(args.namespace)
        check_namespace(namespace)
        prefix = namespace.rstrip('/')
        names = {c.topic: f'{prefix}/{c.topic.lstrip("/")}' for c in connections}
        by_topic = {names[c.topic]: node.create_publisher(classes[c.id], names[c.topic], qos)
                    for c in connections}
        publishers = {c.id: by_topic[names[c.topic]] for c in connections}
        clock = node.create_publisher(Clock, '/clock', 10) if args.clock > 0 else None
        _wait_for_subscribers(by_topic, args.wait_for_subscribers, args.subscribers)

        progress.total = sum(c.msgcount for c in connections)
        print(f'rps-bag-play: playing {progress.total} messages on {len(by_topic)} topics '
              f'from {args.bag}', flush=True)
        store = typestore()
        start_wall, start_bag, next_clock = time.monotonic(), None, 0.0
        for connection, log_time, raw in _messages(reader, connections, args.bag):
            if connection.msgtype in store.types:  # a custom type cannot be checked
                _reading(args.bag, f'has a message on {connection.topic} at log time '
                         f'{log_time} that does not decode as {connection.msgtype}',
                         lambda: store.deserialize_cdr(raw, connection.msgtype))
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
            progress.sent += 1
        time.sleep(0.2)  # let the last reliable samples leave
    print(f'rps-bag-play: published {progress.sent} messages on {len(by_topic)} topics')
    return 0


def _reading(bag: Path, what: str, call: Callable[[], Any]) -> Any:
    """Call into rosbags on a bag's data; what a damaged bag raises becomes one BagError."""
    try:
        return call()
    except UNREADABLE as err:
        raise BagError(f'bag {str(bag)!r} {what}: {type(err).__name__}: {err}') from err


def _messages(reader: Any, connections: list[Any], bag: Path) -> Iterator[tuple[Any, int, Any]]:
    """Yield the reader's (connection, log time, raw) with its errors made BagErrors."""
    messages = reader.messages(connections)
    while True:
        item = _reading(bag, 'is corrupt', lambda: next(messages, None))
        if item is None:
            return
        yield item


def _connections(reader: Any, topics: list[str] | None, bag: Path) -> list[Any]:
    """Return the connections to play: all, or those of the topics asked for (all found)."""
    found = {c.topic for c in reader.connections}
    if topics:
        missing = [t for t in topics if t not in found]
        if missing:
            raise BagError(f'bag {str(bag)!r} has no topic {", ".join(missing)} '
                           f'(topics: {", ".join(sorted(found)) or "none"})')
    connections = [c for c in reader.connections if not topics or c.topic in topics]
    if not connections:
        raise BagError(f'bag {str(bag)!r} has no topics')
    for c in connections:
        others = {d.msgtype for d in connections if d.topic == c.topic} - {c.msgtype}
        if others:
            raise BagError(f'{c.topic} in {str(bag)!r} carries several types: '
                           f'{", ".join(sorted(others | {c.msgtype}))}')
    return connections


def _wait_for_subscribers(publishers: dict[str, Any], seconds: float, count: int) -> None:
    """Wait up to ``seconds`` until every topic has ``count`` subscribers, saying so on stderr."""
    if seconds <= 0:
        return

    def lonely() -> list[str]:
        return [t for t, p in publishers.items() if p.get_subscription_count() < count]
    what = 'a subscriber' if count == 1 else f'{count} subscribers'
    short = 'no subscriber' if count == 1 else f'fewer than {count} subscribers'
    start = time.monotonic()
    waiting = lonely()
    if waiting:
        print(f'rps-bag-play: waiting up to {seconds:g} s for {what} on {", ".join(waiting)}',
              file=sys.stderr, flush=True)
    while waiting and time.monotonic() < start + seconds:
        time.sleep(0.05)
        waiting = lonely()
    if waiting:
        print(f'rps-bag-play: still {short} on {", ".join(waiting)} after {seconds:g} s: '
              'playing anyway', file=sys.stderr, flush=True)
    else:
        print(f'rps-bag-play: every topic has {what} after {time.monotonic() - start:.1f} s: '
              'playing', file=sys.stderr, flush=True)
    time.sleep(0.5)  # discovery settles on both sides


def _clock(clock_type: Any, stamp: int) -> Any:
    from builtin_interfaces.msg import Time
    return clock_type(clock=time_of(Time, stamp))
