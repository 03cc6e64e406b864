"""
``rps-bag-record``: what a live monitor publishes, and reads, into a new rosbag.

The other half of a replay into the live node (the player is
:mod:`~rps_force_monitor.bridge.player`): the recorder writes what the node publishes,
and with ``--inputs`` what it reads, into a new bag, moving serialised messages as they
are (CDR bytes straight to rosbags), so nothing is converted on the way.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator, Sequence
import contextlib
import math
from pathlib import Path
import signal
import sys
import time
from types import FrameType
from typing import Any

from rps_force_monitor.bag.storage import (
    absolute_namespace, BagError, chunk_compression, close_writer, EFFORT_TYPES, JOINT_STATE,
    open_writer, output_topic, OUTPUT_TYPES, STORAGES, typestore, WRENCH_STAMPED)
from rps_force_monitor.bridge.shared import (
    check_namespace, import_message_class, keep_dds_on_this_host, name_reason)
from rps_force_monitor.cli.arguments import add_compression, ArgumentParser, UsageError
from rps_force_monitor.cli.outputs import check_output, StagedOutput

__all__ = ['INPUT_TYPES', 'record_main']

# The monitor's inputs, relative to its namespace (--inputs records them).
INPUT_TYPES = {'joint_states': JOINT_STATE, 'platform_wrench': WRENCH_STAMPED}

RECORD_EPILOG = """\
Records the monitor's outputs in its namespace (actuator_forces, reactions/...,
platform_pose, and /diagnostics; estimated_wrench, effort_residual and contact
when it publishes them); --inputs adds its inputs joint_states and
platform_wrench, so that the recording replays with rps-force-replay; --topics
adds any other topics, with the types their publishers have in the graph (a
relative name is in the namespace). SIGINT (Ctrl-C) or SIGTERM is the normal
stop: the bag is closed and kept. It is written in a staging folder beside
OUTPUT_BAG and moved into place only then.

Exit status: 0 recorded (a WARNING: line names the topics that had no message);
1 none of the topics had a message (/diagnostics alone does not count), no bag
written; 2 bad arguments, an existing OUTPUT_BAG without --force, or a bag that
cannot be written (one ERROR: line)."""


class _StopRequest:
    """
    SIGINT or SIGTERM noted, for the spin loop to end on (the recorder's normal stop).

    Not an exception as elsewhere: raised inside a subscription callback it would
    cut a bag write in half. rclpy's own handlers are off (``rclpy.init``), so the
    signal reaches only this one.
    """

    def __init__(self) -> None:
        self.signal: str | None = None

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        self.signal = signal.Signals(signum).name

    @contextlib.contextmanager
    def installed(self) -> Iterator[_StopRequest]:
        previous = {s: signal.signal(s, self) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield self
        finally:
            for signum, old in previous.items():
                signal.signal(signum, old)


def record_main(argv: Sequence[str] | None = None) -> int:
    """Record the force monitor's outputs (and inputs, and other topics) into a new bag."""
    parser = ArgumentParser(prog='rps-bag-record', description=record_main.__doc__,
                            epilog=RECORD_EPILOG,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('output', type=Path, metavar='OUTPUT_BAG',
                        help='the bag folder to write (its folder must exist)')
    parser.add_argument('--namespace', default='/',
                        help="the monitor's namespace (default /; robot1 means /robot1)")
    parser.add_argument('--inputs', action='store_true',
                        help="also record the monitor's inputs joint_states and "
                        'platform_wrench')
    parser.add_argument('--topics', nargs='+', default=[], metavar='TOPIC',
                        help='also record these topics, typed as their publishers are')
    parser.add_argument('--storage', choices=sorted(STORAGES), default='sqlite3',
                        help='the bag storage (default sqlite3)')
    add_compression(parser)
    parser.add_argument('--duration', type=float, default=0.0, metavar='S',
                        help='stop after S seconds (default: at SIGINT or SIGTERM)')
    parser.add_argument('--force', action='store_true',
                        help='replace an existing OUTPUT_BAG (once the recording succeeded)')
    with _StopRequest().installed() as stop:
        try:
            args = parser.parse_args(argv)
            if not (math.isfinite(args.duration) and args.duration >= 0):
                raise UsageError(f'--duration {args.duration}: must be >= 0')
            check_output(args.output, option='OUTPUT_BAG', force=args.force, bag=True)
            args.compression = chunk_compression(args.storage, args.compression)
            return _record(args, stop)
        except (UsageError, BagError) as err:
            print(f'ERROR: {err}', file=sys.stderr)
            return 2


def _record(args: Any, stop: _StopRequest) -> int:
    keep_dds_on_this_host()
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    from rps_force_monitor.ros.spinning import spin_until

    namespace = absolute_namespace(args.namespace)
    named = _topic_names(args.topics, namespace)
    inputs = {f'{namespace.rstrip("/")}/{t}': msgtype for t, msgtype in INPUT_TYPES.items()}
    with contextlib.ExitStack() as stack:
        # Without rclpy's handlers SIGINT and SIGTERM only set the stop request.
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        stack.callback(rclpy.try_shutdown)
        node = rclpy.create_node('rps_bag_recorder', namespace=namespace)
        stack.callback(node.destroy_node)
        staged = stack.enter_context(StagedOutput(args.output))
        recorder = _Recorder(node, staged.temporary, args.storage, args.compression)
        stack.callback(recorder.close)
        for topic, msgtype in OUTPUT_TYPES.items():
            recorder.subscribe(output_topic(topic, namespace), msgtype)
        for topic, msgtype in EFFORT_TYPES.items():  # the node's with efforts alone
            recorder.subscribe(output_topic(topic, namespace), msgtype, optional=True)
        for topic, msgtype in inputs.items() if args.inputs else ():
            # The monitor hears its inputs best effort (sensor data), and a best-effort
            # subscription matches a reliable publisher as well as a best-effort one.
            recorder.subscribe(topic, msgtype, reliable=False)
        for topic in named:
            recorder.expect(topic)
        if recorder.expected:
            node.create_timer(0.1, recorder.discover)
        executor = EventsExecutor()
        stack.callback(executor.shutdown)
        executor.add_node(node)
        until = f'for {args.duration:g} s' if args.duration > 0 else 'until SIGINT or SIGTERM'
        print(f'rps-bag-record: recording {len(recorder.asked)} topics into {args.output} '
              f'{until}', flush=True)
        deadline = time.monotonic() + args.duration if args.duration > 0 else math.inf
        try:
            spin_until(executor, lambda: stop.signal is not None or recorder.error is not None
                       or time.monotonic() >= deadline)
        except ExternalShutdownException:
            pass  # the context shut down (rclpy's own handlers are off): stop as at a signal
        executor.shutdown()
        recorder.close()
        if recorder.error is not None:
            raise recorder.error
        status = 0 if recorder.recorded_any() else 1
        if status == 0:
            staged.commit()
    if status != 0:
        print(f'ERROR: {recorder.nothing_recorded(namespace)}', file=sys.stderr)
        return status
    for line in recorder.warnings():
        print(line, file=sys.stderr)
    print(f'rps-bag-record: wrote {recorder.total} messages on {len(recorder.counts)} '
          f'topics to {args.output}')
    return 0


def _topic_names(topics: Sequence[str], namespace: str) -> list[str]:
    """Return topic names made full in the namespace; UsageError on an invalid one."""
    from rclpy.exceptions import InvalidTopicNameException
    from rclpy.expand_topic_name import expand_topic_name
    from rclpy.validate_full_topic_name import validate_full_topic_name

    check_namespace(namespace)
    names = []
    for topic in topics:
        try:
            name = expand_topic_name(topic, 'rps_bag_recorder', namespace)
            validate_full_topic_name(name)
        except (InvalidTopicNameException, ValueError) as err:
            raise UsageError(f'--topics {topic!r}: {name_reason(err)}') from err
        names.append(name)
    return names


class _Recorder:
    """The subscriptions and the bag writer of one recording, and what each topic got."""

    def __init__(self, node: Any, path: Path, storage: str, compression: str) -> None:
        from rosbags.rosbag2.errors import WriterError

        self.node = node
        self.asked: list[str] = []
        self.optional: set[str] = set()  # asked, but silent without a warning
        self.expected: list[str] = []  # named topics not yet found in the graph
        self.counts: dict[str, int] = {}
        self.error: BagError | None = None
        self._notes: list[str] = []
        self._subscriptions: list[Any] = []
        self._last_time = 0
        self._path, self._storage = path, storage
        self._writer = open_writer(path, storage, compression)
        self._write_errors = (WriterError, OSError)
        self._open = True

    @property
    def total(self) -> int:
        """Return how many messages were written."""
        return sum(self.counts.values())

    def subscribe(self, topic: str, msgtype: str, *, reliable: bool = True,
                  transient_local: bool = False, optional: bool = False) -> None:
        """Record ``topic`` from now on (``optional``: no warning if it stays silent)."""
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        message_class = import_message_class(topic, msgtype)
        if topic not in self.asked:
            self.asked.append(topic)
        if optional:
            self.optional.add(topic)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE if reliable
                         else ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if transient_local
                         else DurabilityPolicy.VOLATILE)
        connection = self._writer.add_connection(topic, msgtype, typestore=typestore())
        self.counts[topic] = 0

        def record(raw: bytes) -> None:
            if not self._open:
                return
            # Arrival order is bag order: log times never go backwards.
            self._last_time = max(time.time_ns(), self._last_time + 1)
            try:
                self._writer.write(connection, self._last_time, raw)
            except self._write_errors as err:
                self.error = BagError(f'the bag cannot be written: {err}')
                return
            self.counts[topic] += 1
        self._subscriptions.append(self.node.create_subscription(
            message_class, topic, record, qos, raw=True))

    def expect(self, topic: str) -> None:
        """Record ``topic`` once a publisher of it shows up in the graph, typed as it is."""
        if topic not in self.asked:
            self.asked.append(topic)
            self.expected.append(topic)

    def discover(self) -> None:
        """Subscribe to the expected topics that have publishers now."""
        from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

        for topic in list(self.expected):
            publishers = self.node.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            self.expected.remove(topic)
            types = sorted({p.topic_type for p in publishers})
            if len(types) > 1:
                self._notes.append(f'WARNING: {topic} has publishers of several types '
                                   f'({", ".join(types)}): not recorded')
                continue
            if types[0] not in typestore().types:
                self._notes.append(f'WARNING: {topic} carries {types[0]}, unknown to the '
                                   'Jazzy typestore: not recorded')
                continue
            try:
                self.subscribe(topic, types[0], reliable=all(
                    p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers),
                    transient_local=all(p.qos_profile.durability
                                        == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers))
            except BagError as err:
                self._notes.append(f'WARNING: {err}: not recorded')
                continue
            print(f'rps-bag-record: found {topic} ({types[0]}): recording it', file=sys.stderr,
                  flush=True)

    def close(self) -> None:
        """Stop recording and close the bag (its metadata written); again is a no-op."""
        if not self._open:
            return
        self._open = False
        for subscription in self._subscriptions:
            self.node.destroy_subscription(subscription)
        self._subscriptions.clear()
        try:
            close_writer(self._writer, self._path, self._storage)  # as the replay's: CRCs
        except self._write_errors as err:
            self.error = self.error or BagError(f'the bag cannot be closed: {err}')

    def recorded_any(self) -> bool:
        """Say whether a topic asked for had a message (/diagnostics alone does not count)."""
        return any(n for t, n in self.counts.items() if t != '/diagnostics')

    def nothing_recorded(self, namespace: str) -> str:
        """Say which topics had no message, in one line."""
        diagnostics = self.counts.get('/diagnostics', 0)
        only = f' (only {diagnostics} on /diagnostics)' if diagnostics else ''
        return (f'recorded no message on any of the {len(self.asked)} topics asked for: '
                f'{", ".join(self.asked)}{only}; no bag written (is rps-force-monitor running '
                f'in namespace {namespace}, and fed?)')

    def warnings(self) -> list[str]:
        """Return the WARNING lines: topics not recorded, topics that had no message."""
        silent = [t for t in self.asked if not self.counts.get(t) and t not in self.optional]
        return self._notes + ([f'WARNING: no message on {", ".join(silent)}'] if silent else [])
