#!/usr/bin/env python3
"""
Benchmark the live node under a recorder's load, against a do-nothing reference node.

Three processes per measurement: a *driver* publishes ``platform_wrench`` and
``joint_states`` at ``--rate`` Hz for ``--duration`` s along a smooth motion, each
stamped with the wall clock when it is sent; the *node*; and a *sink* that, as a C++
recorder does, takes the node's outputs as serialised bytes (``raw=True``
subscriptions, so that the sink is not the bottleneck) and notes when each arrives.
The sink finds the outputs in the node's graph (``get_publisher_names_and_types_by_node``):
by default all of them but ``/rosout``, ``/parameter_events``, ``/diagnostics`` and the
lifecycle's ``<node>/transition_event`` (``actuator_forces``, the nine ``reactions/...``,
``platform_pose``, ``overload``, ``peak_load_fraction``, and ``reaction_markers`` when
enabled), each with its publisher's reliability and durability; ``--outputs
actuator_forces`` takes that one alone. ``overload`` (std_msgs/Bool) and
``peak_load_fraction`` (std_msgs/Float64) carry no header, hence no stamp: they are
counted, not matched to cycles (their count against the cycles sent is printed). A receipt is timed
when the sink's callback runs, so a sink that falls behind adds its own backlog: its
CPU, and the driver's lateness on the core they share under ``--pin-cores``, tell
when it does. (The rmw's source and reception timestamps would split the latency,
but this rclpy's EventsExecutor fails on callbacks that take a MessageInfo.)

Two nodes are measured one after the other, with the same driver and sink:

- *real*: the installed entry point, ``.venv/bin/rps-force-monitor --ros-args
  --params-file .../paper_3rps.yaml -r __ns:=/NS ...``, as a user runs it;
- *reference*: ``bench/null_node.py``, the same topics, types and QoS with no work
  (it publishes pre-serialised outputs with the input's stamp patched in).

For each node it prints: the node's CPU use (% of one core, and ms per cycle
delivered, which stays comparable when a node saturates its core), the driver's and
the sink's, everything else's on the machine and the hypervisor's steal (this
script does not control the machine: those say how much of it the run had); cycles
lost and duplicated, by stamp, on ``actuator_forces`` and on any output; the latency
from the driver's send to the sink's receipt of ``actuator_forces`` and of a
cycle's last output (p50, p90, p99, max); the driver's lateness against its
schedule (p50, p99, max, and sends over one period late); the node's resident
memory (VmRSS, sampled every 10 s) when the driver starts, after the first minute
(runs longer than a minute) and at the end, and its slope after the first minute;
then the ratios real/reference of CPU, CPU per cycle and p99 latency. ``--repeat N``
measures both nodes N times and prints medians; ``--json`` prints every figure of
every run as JSON instead. A benchmark, not a test: nothing here passes or fails on
a time.

Run with the project's environment, e.g.::

    .venv/bin/python bench/bench_node.py --pin-cores
    .venv/bin/python bench/bench_node.py --pin-cores --outputs actuator_forces
    .venv/bin/python bench/bench_node.py --pin-cores --duration 600   # RSS over 10 min
    .venv/bin/python bench/bench_node.py --pin-cores --efforts   # wrench_source efforts
"""

from __future__ import annotations

import argparse
import array
import dataclasses
import gc
import importlib
import json
import os
from pathlib import Path
import select
import signal
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from typing import Any, Callable

import numpy as np

ACTUATORS = ['limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic']
INERTIA_ARGS = ['-p', 'inertia_enabled:=true', '-p', 'platform_mass:=4.0',
                '-p', 'link_s_mass:=[1.0]', '-p', 'link_t_mass:=[0.8]',
                '-p', 'platform_inertia:=[0.06, 0.0, 0.0, 0.06, 0.0, 0.11]',
                '-p', 'link_s_inertia:=[0.01, 0.0, 0.0, 0.01, 0.0, 0.002]',
                '-p', 'link_t_inertia:=[0.008, 0.0, 0.0, 0.008, 0.0, 0.001]']
EFFORTS_ARGS = ['-p', 'wrench_source:=efforts', '-p', 'tool_point:=[0.03, -0.02, 0.12]']
# Not the node's outputs: rcl's own topics, and the 1 Hz domain-wide /diagnostics
# (the reference node has none); and a lifecycle node's <node>/transition_event.
EXCLUDED_TOPICS = ('/diagnostics', '/parameter_events', '/rosout')
EXCLUDED_SUFFIX = '/transition_event'
FOCUS_TOPIC = 'actuator_forces'
INPUT_TOPICS = ('joint_states', 'platform_wrench')
STAMP = struct.Struct('<iI')  # header.stamp, after the 4-byte CDR encapsulation header
SINK_DEPTH = 1000  # a second of backlog per topic at 1 kHz before the sink itself drops
RSS_PERIOD = 10.0  # s between the node's VmRSS samples
SETTLE = 1.0  # s for discovery to settle on every side before the first send
BENCH_DIR = Path(__file__).resolve().parent


def _ros_env() -> dict[str, str]:
    """docs/interfaces.md: DDS on this host only, in a domain of this run's own."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
    return env


def _cpu_seconds(pid: int) -> float:
    """User and system time of every thread of a process."""
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def _rss_mb(pid: int) -> float:
    """Return the resident memory (VmRSS) of a process, in MB (10^6 bytes)."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) * 1024 / 1e6
    raise RuntimeError(f'no VmRSS for process {pid}')


def _core_ticks() -> np.ndarray:
    """
    Return the clock ticks of every core from /proc/stat: rows of (busy, steal, all).

    Busy is user, nice, system, irq and softirq; steal is time the hypervisor gave
    another guest while this one's core wanted to run.
    """
    rows = []
    for line in Path('/proc/stat').read_text().splitlines():
        name, *values = line.split()
        if name.startswith('cpu') and name != 'cpu':
            user, nice, system, idle, iowait, irq, softirq, steal = map(int, values[:8])
            busy = user + nice + system + irq + softirq
            rows.append((busy, steal, busy + idle + iowait + steal))
    return np.array(rows, dtype=float)


# --- the driver and the sink, each run as a process of its own (--role) -------------


def driver(args: argparse.Namespace) -> None:
    """Publish the inputs on schedule; save each send's stamp and lateness to ``args.out``."""
    from geometry_msgs.msg import WrenchStamped
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from rps_force_monitor import Mechanism
    from rps_force_monitor.params.share import share_directory
    from sensor_msgs.msg import JointState

    mechanism = Mechanism.from_params_file(share_directory() / 'config' / 'paper_3rps.yaml')
    n = int(args.rate * args.duration)
    t = np.arange(n) / args.rate
    lengths = mechanism.inverse_kinematics(0.35 + 0.04 * np.sin(1.1 * t), 0.8 * t,
                                           np.radians(10.0) * np.abs(np.sin(0.5 * t))).lengths
    stamps = np.zeros(n, dtype=np.int64)
    lateness = np.zeros(n, dtype=np.int64)
    rclpy.init()
    node = rclpy.create_node('bench_driver', namespace=args.namespace)
    joints = node.create_publisher(JointState, 'joint_states', qos_profile_sensor_data)
    wrenches = node.create_publisher(WrenchStamped, 'platform_wrench', qos_profile_sensor_data)
    while joints.get_subscription_count() == 0 or (
            args.wrench and wrenches.get_subscription_count() == 0):
        time.sleep(0.05)
    time.sleep(SETTLE)
    # Messages are refilled, not rebuilt: publish() serialises at once.
    wrench = WrenchStamped()
    wrench.header.frame_id = 'base'
    wrench.wrench.force.z = -78.2
    joint_state = JointState(name=ACTUATORS)
    # With --efforts, the drives' forces: about the platform's weight shared, and a
    # wobble, so that no two cycles are the same.
    efforts = 30.0 + 2.0 * np.sin(np.outer(t, [3.0, 3.1, 3.2]))
    gc.collect()
    gc.freeze()
    print('ready', flush=True)
    period = round(1e9 / args.rate)
    start = time.monotonic_ns()
    for k in range(n):
        scheduled = start + k * period
        pause = scheduled - time.monotonic_ns()
        if pause > 0:
            time.sleep(pause * 1e-9)
        lateness[k] = time.monotonic_ns() - scheduled
        stamp = stamps[k] = time.time_ns()
        sec, nanosec = divmod(stamp, 1_000_000_000)
        if args.wrench:
            wrench.header.stamp.sec, wrench.header.stamp.nanosec = sec, nanosec
            wrenches.publish(wrench)
        joint_state.header.stamp.sec, joint_state.header.stamp.nanosec = sec, nanosec
        joint_state.position = lengths[k].tolist()
        if args.efforts:
            joint_state.effort = efforts[k].tolist()
        joints.publish(joint_state)
    elapsed = (time.monotonic_ns() - start) * 1e-9
    np.savez(args.out, stamps=stamps, lateness_ns=lateness, period_ns=period)
    print(json.dumps({'sent': n, 'elapsed_s': elapsed}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def _excluded(topic: str) -> bool:
    """Say whether a publisher's topic is not one of the node's outputs (EXCLUDED_TOPICS)."""
    return topic in EXCLUDED_TOPICS or topic.endswith(EXCLUDED_SUFFIX)


def _message_type(name: str) -> Any:
    """Import a message class from its type name, 'sensor_msgs/msg/JointState'."""
    package, kind, message = name.split('/')
    return getattr(importlib.import_module(f'{package}.{kind}'), message)


def _node_graph(node: Any, name: str, namespace: str) -> dict[str, Any]:
    """
    Return the publishers and input subscriptions of a remote node: type, reliability, durability.

    Topics are relative to ``namespace`` when under it. Empty until the node is discovered.
    """
    from rclpy.impl.implementation_singleton import rclpy_implementation

    def relative(topic: str) -> str:
        return topic[len(namespace) + 1:] if topic.startswith(namespace + '/') else topic

    def endpoint(topic: str, types: list[str], infos: list[Any]) -> dict[str, Any]:
        mine = [i for i in infos if (i.node_name, i.node_namespace) == (name, namespace)]
        qos = mine[0].qos_profile if mine else None
        return {'type': types[0] if len(types) == 1 else types,
                'reliability': qos.reliability.name.lower() if qos else None,
                'durability': qos.durability.name.lower() if qos else None}

    try:
        publishers = node.get_publisher_names_and_types_by_node(name, namespace)
        subscriptions = node.get_subscriber_names_and_types_by_node(name, namespace)
    except rclpy_implementation.NodeNameNonExistentError:
        return {'publishers': {}, 'subscriptions': {}}
    return {
        'publishers': {relative(topic): endpoint(topic, types,
                                                 node.get_publishers_info_by_topic(topic))
                       for topic, types in publishers},
        'subscriptions': {relative(topic): endpoint(topic, types,
                                                    node.get_subscriptions_info_by_topic(topic))
                          for topic, types in subscriptions if relative(topic) in INPUT_TOPICS}}


def sink(args: argparse.Namespace) -> None:
    """
    Take the node's outputs as bytes until SIGUSR1; save stamps and receipt times to ``args.out``.

    Prints one JSON line, the node's graph, when every subscription has matched.
    """
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rps_force_monitor.ros.spinning import spin_until

    rclpy.init()
    node = rclpy.create_node('bench_sink', namespace=args.namespace)
    executor = EventsExecutor()
    executor.add_node(node)
    graph: dict[str, Any] = {'publishers': {}}
    stable_since, deadline = time.monotonic(), time.monotonic() + 30.0

    def discovered() -> bool:
        """Wait for the node's graph to hold its outputs and inputs, unchanged for SETTLE s."""
        nonlocal graph, stable_since
        now = time.monotonic()
        if now > deadline:
            raise RuntimeError(f'the graph of {args.node_name} never settled: {graph}')
        latest = _node_graph(node, args.node_name, args.namespace)
        if latest != graph:
            graph, stable_since = latest, now
        complete = (FOCUS_TOPIC in graph['publishers'] and all(
            graph['publishers'][t]['reliability'] for t in graph['publishers'])
            and set(graph['subscriptions']) == set(INPUT_TOPICS))
        return complete and now - stable_since >= SETTLE

    spin_until(executor, discovered, step=0.1)
    outputs = sorted(t for t in graph['publishers'] if not _excluded(t))
    if args.outputs != 'all':
        wanted = args.outputs.split(',')
        missing = sorted(set(wanted) - set(outputs))
        if missing:
            raise RuntimeError(f'{args.node_name} does not publish {", ".join(missing)}; it '
                               f'publishes {", ".join(outputs)}')
        outputs = [t for t in outputs if t in wanted]
    # Arrays of int64, not lists of ints: 6.6 million messages in ten minutes.
    received = {topic: (array.array('q'), array.array('q')) for topic in outputs}

    def taker(stamps: array.array, receipts: array.array, stamped: bool
              ) -> Callable[[bytes], None]:
        unpack, append_stamp, append_receipt = STAMP.unpack_from, stamps.append, receipts.append

        def on_message(data: bytes) -> None:
            append_receipt(time.time_ns())
            sec, nanosec = unpack(data, 4)
            append_stamp(sec * 1_000_000_000 + nanosec)

        def on_unstamped(data: bytes) -> None:
            append_receipt(time.time_ns())
        return on_message if stamped else on_unstamped

    subscriptions = []
    stamped = []
    for topic in outputs:
        endpoint = graph['publishers'][topic]
        qos = QoSProfile(depth=SINK_DEPTH,
                         reliability=ReliabilityPolicy[endpoint['reliability'].upper()],
                         durability=DurabilityPolicy[endpoint['durability'].upper()])
        msg_type = _message_type(endpoint['type'])
        stamped.append(hasattr(msg_type(), 'header'))
        subscriptions.append(node.create_subscription(
            msg_type, topic if topic.startswith('/') else f'{args.namespace}/{topic}',
            taker(*received[topic], stamped[-1]),
            qos, raw=True))
    spin_until(executor, lambda: all(s.get_publisher_count() for s in subscriptions), step=0.05)
    gc.collect()
    gc.freeze()
    print(json.dumps({'graph': graph}), flush=True)
    stop = False

    def on_signal(*_: object) -> None:
        nonlocal stop
        stop = True
    signal.signal(signal.SIGUSR1, on_signal)
    spin_until(executor, lambda: stop)
    np.savez(args.out, topics=np.array(outputs), stamped=np.array(stamped, dtype=bool),
             **{f'stamps_{i}': np.frombuffer(received[t][0], dtype=np.int64)
                for i, t in enumerate(outputs)},
             **{f'receipts_{i}': np.frombuffer(received[t][1], dtype=np.int64)
                for i, t in enumerate(outputs)})
    print('done', flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


# --- measuring one node: the same code for the real one and the reference ------------


@dataclasses.dataclass(frozen=True)
class NodeUnderTest:
    """A node to measure: its label, its ROS name, and how to start it in a namespace."""

    label: str
    name: str
    command: Callable[[str], list[str]]


def nodes_under_test(args: argparse.Namespace) -> list[NodeUnderTest]:
    """Return the installed entry point, as a user runs it, and the reference node."""
    from null_node import NODE_NAME as NULL_NODE_NAME
    from rps_force_monitor.params.share import share_directory
    from rps_force_monitor.params.tables import NODE_NAME

    entry_point = Path(sys.executable).parent / 'rps-force-monitor'
    if not entry_point.exists():
        raise SystemExit(f'ERROR: {entry_point} is not installed: pip install the package first')
    config = share_directory() / 'config' / 'paper_3rps.yaml'
    extra = ['-p', f'platform_wrench_required:={str(args.wrench).lower()}'] + (
        INERTIA_ARGS if args.inertia else []) + (EFFORTS_ARGS if args.efforts else [])
    return [
        NodeUnderTest('real', NODE_NAME, lambda ns: [
            str(entry_point), '--ros-args', '--params-file', str(config), '-r', f'__ns:={ns}']
            + extra),
        NodeUnderTest('reference', NULL_NODE_NAME, lambda ns: [
            sys.executable, str(BENCH_DIR / 'null_node.py')]
            + (['--efforts'] if args.efforts else []) + ['--ros-args', '-r', f'__ns:={ns}'])]


class _Child:
    """A child process: its stdout read line by line with a timeout, its stderr in a file."""

    def __init__(self, name: str, command: list[str], folder: Path, cores: set[int] | None,
                 stdout: bool = True) -> None:
        self.name = name
        self.stderr_path = folder / f'{name}.stderr'
        with open(self.stderr_path, 'wb') as stderr:
            self.process = subprocess.Popen(
                command, env=_ros_env(), stdin=subprocess.DEVNULL, stderr=stderr,
                stdout=subprocess.PIPE if stdout else subprocess.DEVNULL, bufsize=0,
                preexec_fn=(lambda: os.sched_setaffinity(0, cores)) if cores else None)
        self.pid = self.process.pid
        self._buffer = b''

    def failure(self, what: str) -> RuntimeError:
        text = self.stderr_path.read_text(errors='replace').strip().splitlines()[-20:]
        return RuntimeError(f'{self.name}: {what}' + ''.join(f'\n  {line}' for line in text))

    def read_line(self, timeout: float) -> str | None:
        """Return the next line of stdout, or None after ``timeout`` s without one."""
        deadline = time.monotonic() + timeout
        while b'\n' not in self._buffer:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            if not select.select([self.process.stdout], [], [], remaining)[0]:
                return None
            chunk = os.read(self.process.stdout.fileno(), 65536)  # type: ignore[union-attr]
            if not chunk:
                raise self.failure(f'exited with status {self.process.wait()}')
            self._buffer += chunk
        line, self._buffer = self._buffer.split(b'\n', 1)
        return line.decode()

    def expect_line(self, timeout: float) -> str:
        line = self.read_line(timeout)
        if line is None:
            raise self.failure(f'nothing on stdout for {timeout:g} s')
        return line

    def stop(self, sig: int = signal.SIGINT) -> None:
        if self.process.poll() is None:
            self.process.send_signal(sig)
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


def _percentiles(values_ns: np.ndarray, prefix: str, quantiles: tuple[int, ...]) -> dict:
    if not values_ns.size:
        return {f'{prefix}_p{q}_ms': None for q in quantiles} | {f'{prefix}_max_ms': None}
    values = values_ns * 1e-6
    return {f'{prefix}_p{q}_ms': float(np.percentile(values, q)) for q in quantiles} | {
        f'{prefix}_max_ms': float(values.max())}


def analyse(sent: np.ndarray, lateness_ns: np.ndarray, period_ns: int,
            received: dict[str, tuple[np.ndarray, np.ndarray]],
            unstamped: dict[str, int] | None = None) -> dict[str, Any]:
    """
    Match every topic's stamps to the cycles sent; return losses, duplicates and latencies.

    A cycle is lost on a topic when none of its messages carries the cycle's stamp,
    duplicated by every further message with that stamp; its latency is from the send
    to the first receipt. A cycle's last output is the latest first receipt over every
    topic, for the cycles that reached every topic. ``unstamped``: the messages counted
    on each output without a header (the fewest goes in the figures).
    """
    unstamped = unstamped or {}
    order = np.argsort(sent, kind='stable')
    sent_sorted = sent[order]
    first = np.full((sent.size, len(received)), -1, dtype=np.int64)
    figures: dict[str, Any] = {'cycles_sent': int(sent.size)}
    duplicated = unknown = 0
    for column, (topic, (stamps, receipts)) in enumerate(received.items()):
        unique, index = np.unique(stamps, return_index=True)  # index: first receipt
        where = np.minimum(np.searchsorted(sent_sorted, unique), sent.size - 1)
        known = sent_sorted[where] == unique
        first[order[where[known]], column] = receipts[index[known]]
        duplicated += stamps.size - unique.size
        unknown += int((~known).sum())
        if topic == FOCUS_TOPIC:
            figures['focus_lost'] = int(sent.size - known.sum())
            figures['focus_duplicated'] = int(stamps.size - unique.size)
    complete = (first >= 0).all(axis=1)
    figures['any_lost'] = int(sent.size - complete.sum())
    figures['any_duplicated'] = int(duplicated)
    figures['unknown_stamps'] = unknown
    quantiles = (50, 90, 99)
    focus = first[:, list(received).index(FOCUS_TOPIC)]
    figures |= _percentiles(focus[focus >= 0] - sent[focus >= 0], 'latency_focus', quantiles)
    if len(received) > 1:
        figures |= _percentiles(first[complete].max(axis=1) - sent[complete], 'latency_last',
                                quantiles)
    figures |= _percentiles(lateness_ns, 'lateness', (50, 99))
    figures['late_sends'] = int((lateness_ns > period_ns).sum())
    figures['unstamped_received'] = min(unstamped.values()) if unstamped else None
    return figures


def measure(args: argparse.Namespace, target: NodeUnderTest, namespace: str,
            folder: Path) -> dict[str, Any]:
    """Start the node, the sink and the driver; measure one run; stop them; return its figures."""
    node_cores = others = None
    if args.pin_cores:
        cores = sorted(os.sched_getaffinity(0))
        if len(cores) > 1:
            node_cores, others = {cores[-1]}, set(cores[:-1])
    me = [sys.executable, str(Path(__file__).resolve()), '--namespace', namespace]
    children = []
    try:
        node = _Child(target.label, target.command(namespace), folder, node_cores, stdout=False)
        children.append(node)
        sink_child = _Child('sink', me + [
            '--role', 'sink', '--node-name', target.name, '--outputs', args.outputs,
            '--out', str(folder / 'sink.npz')], folder, others)
        children.append(sink_child)
        ready = json.loads(sink_child.expect_line(60))
        driver_child = _Child('driver', me + [
            '--role', 'driver', '--rate', str(args.rate), '--duration', str(args.duration),
            '--out', str(folder / 'driver.npz')] + ([] if args.wrench else ['--no-wrench'])
            + (['--efforts'] if args.efforts else []),
            folder, others)
        children.append(driver_child)
        if driver_child.expect_line(120) != 'ready':
            raise driver_child.failure('did not say ready')
        pids = {'node': node.pid, 'driver': driver_child.pid, 'sink': sink_child.pid}
        ticks = _core_ticks()
        cpu_start, start = {k: _cpu_seconds(p) for k, p in pids.items()}, time.monotonic()
        rss = [(0.0, _rss_mb(node.pid))]
        while True:
            next_sample = start + len(rss) * RSS_PERIOD
            line = driver_child.read_line(max(0.0, next_sample - time.monotonic()))
            if line is not None:
                break
            if node.process.poll() is not None:
                raise node.failure(f'exited with status {node.process.returncode} during the run')
            rss.append((time.monotonic() - start, _rss_mb(node.pid)))
            if time.monotonic() - start > args.duration + 120:
                raise driver_child.failure('still sending long after its duration')
        wall = time.monotonic() - start
        cpu = {k: 100 * (_cpu_seconds(p) - cpu_start[k]) / wall for k, p in pids.items()}
        ticks = _core_ticks() - ticks
        if wall - rss[-1][0] > 1.0:  # unless a sample was just taken
            rss.append((wall, _rss_mb(node.pid)))
        time.sleep(1.0)  # the last outputs in flight
        sink_child.process.send_signal(signal.SIGUSR1)
        if sink_child.expect_line(120) != 'done':
            raise sink_child.failure('did not say done')
    finally:
        for child in reversed(children):
            child.stop()
    sent = json.loads(line)
    with np.load(folder / 'driver.npz') as sends, np.load(folder / 'sink.npz') as taken:
        topics = [str(t) for t in taken['topics']]
        stamped = [bool(x) for x in taken['stamped']]
        figures = analyse(sends['stamps'], sends['lateness_ns'], int(sends['period_ns']),
                          {t: (taken[f'stamps_{i}'], taken[f'receipts_{i}'])
                           for i, t in enumerate(topics) if stamped[i]},
                          {t: int(taken[f'receipts_{i}'].size)
                           for i, t in enumerate(topics) if not stamped[i]})
    later = np.array([(t, mb) for t, mb in rss if t >= 60.0 - RSS_PERIOD / 2])
    # The least-squares slope over the samples from the first minute on.
    growth = float(np.polyfit(later[:, 0] / 60, later[:, 1], 1)[0]) if len(later) > 1 else None
    delivered = figures['cycles_sent'] - figures['focus_lost']
    others = 100 * (ticks[:, 0] / ticks[:, 2]).sum() - sum(cpu.values())
    figures |= {
        'cpu_percent': cpu['node'],
        # Comparable when a node saturates its core, where its CPU use is capped at 100 %.
        'cpu_ms_per_cycle': 10 * cpu['node'] * wall / delivered if delivered else None,
        'driver_cpu_percent': cpu['driver'],
        'sink_cpu_percent': cpu['sink'],
        # Everything else on the machine (this script's other process and the kernel's
        # interrupt work included) and the hypervisor's steal: how much of the machine
        # the benchmark did not have. None where the machine's own count (/proc/stat)
        # falls short of its processes' (some virtual machines and sandboxes): unknown.
        'others_cpu_percent': others if others > -1.0 else None,
        'steal_percent': 100 * ticks[:, 1].sum() / ticks[:, 2].sum(),
        'core_busy_percent': (100 * ticks[:, 0] / ticks[:, 2]).round(1).tolist(),
        'core_steal_percent': (100 * ticks[:, 1] / ticks[:, 2]).round(1).tolist(),
        'achieved_rate_hz': sent['sent'] / sent['elapsed_s'],
        'rss_start_mb': rss[0][1], 'rss_end_mb': rss[-1][1],
        'rss_1min_mb': float(later[0, 1]) if args.duration > 60 and len(later) else None,
        'rss_growth_mb_per_min': growth if args.duration > 60 else None,
        'rss_samples': [[round(t, 1), mb] for t, mb in rss],
        'topics': topics, 'graph': ready['graph']}
    return figures


# --- the report ----------------------------------------------------------------------


def medians(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """
    Take the median of every numeric figure over runs (None when a run lacks it).

    The topics and the graph are the first run's; the per-run series (RSS samples,
    per-core use) are left to the runs.
    """
    out: dict[str, Any] = {'topics': runs[0]['topics'], 'graph': runs[0]['graph']}
    for key, value in runs[0].items():
        values = [run.get(key) for run in runs]
        numbers = all(isinstance(v, (int, float)) for v in values)
        if key not in out and not isinstance(value, list):
            out[key] = statistics.median(values) if numbers else None
    return out


def _ratio(real: Any, reference: Any) -> float | None:
    return real / reference if real is not None and reference else None


def shape_differences(real: dict[str, Any], reference: dict[str, Any]) -> list[str]:
    """Where the reference node's graph differs from the real one's, outside EXCLUDED_TOPICS."""
    differences = []
    for side in ('publishers', 'subscriptions'):
        a, b = ({t: e for t, e in g[side].items() if not _excluded(t)}
                for g in (real, reference))
        for topic in sorted(set(a) | set(b)):
            if a.get(topic) != b.get(topic):
                differences.append(f'{side[:-1]} {topic}: real {a.get(topic)}, '
                                   f'reference {b.get(topic)}')
    return differences


ROWS = [  # label, keys joined by ' / ', format, ratio real/reference
    ('CPU of the node, % of one core', ('cpu_percent',), '{:.1f}', True),
    (f'    ms per cycle delivered to {FOCUS_TOPIC}', ('cpu_ms_per_cycle',), '{:.3f}', True),
    ('CPU of driver / sink, % of one core', ('driver_cpu_percent', 'sink_cpu_percent'),
     '{:.0f}', False),
    ('CPU of everything else, % of one core', ('others_cpu_percent',), '{:.0f}', False),
    ('steal by the hypervisor, % of the cores', ('steal_percent',), '{:.1f}', False),
    ('cycles sent', ('cycles_sent',), '{:.0f}', False),
    (f'cycles lost / duplicated, {FOCUS_TOPIC}', ('focus_lost', 'focus_duplicated'), '{:.0f}',
     False),
    ('cycles lost / duplicated, any output', ('any_lost', 'any_duplicated'), '{:.0f}', False),
    ('    messages on each unstamped output, fewest', ('unstamped_received',), '{:.0f}', False),
    (f'latency to {FOCUS_TOPIC}, ms: p50 / p90', ('latency_focus_p50_ms', 'latency_focus_p90_ms'),
     '{:.3f}', False),
    ('    p99', ('latency_focus_p99_ms',), '{:.3f}', True),
    ('    max', ('latency_focus_max_ms',), '{:.2f}', False),
    ('latency to the last output, ms: p50 / p90', ('latency_last_p50_ms', 'latency_last_p90_ms'),
     '{:.3f}', False),
    ('    p99', ('latency_last_p99_ms',), '{:.3f}', True),
    ('    max', ('latency_last_max_ms',), '{:.2f}', False),
    ('driver lateness, ms: p50 / p99 / max',
     ('lateness_p50_ms', 'lateness_p99_ms', 'lateness_max_ms'), '{:.2f}', False),
    ('driver sends over one period late', ('late_sends',), '{:.0f}', False),
    ('achieved rate, Hz', ('achieved_rate_hz',), '{:.1f}', False),
    ('node RSS, MB: start / 1 min / end', ('rss_start_mb', 'rss_1min_mb', 'rss_end_mb'),
     '{:.1f}', False),
    ('node RSS growth after 1 min, MB per minute', ('rss_growth_mb_per_min',), '{:+.3f}', False),
]


def print_report(args: argparse.Namespace, summary: dict[str, dict[str, Any]],
                 differences: list[str], runs: int) -> None:
    real, reference = summary['real'], summary['reference']
    inputs = 'joint_states and platform_wrench' if args.wrench else 'joint_states only'
    pinned = ('node on a core of its own, driver and sink on the other(s)' if args.pin_cores
              else 'not pinned')
    print(f'machine: {os.cpu_count()} cores; other work on it is not controlled (see the rows '
          '"everything else" and "steal")')
    print(f'driver: {inputs} at {args.rate:g} Hz for {args.duration:g} s; '
          + ('real node with the inertia terms; ' if args.inertia else '')
          + ('with efforts, wrench_source efforts; ' if args.efforts else '')
          + f'cores: {pinned}')
    print(f'sink: {len(real["topics"])} output(s) as bytes: {", ".join(real["topics"])} '
          f'(not taken: {", ".join(EXCLUDED_TOPICS)}, <node>{EXCLUDED_SUFFIX})')
    print('reference node: ' + ('the same topics, types and QoS as the real node'
                                if not differences else 'differs from the real node:'))
    for line in differences:
        print(f'  {line}')
    for label, side in (('real', real), ('reference', reference)):
        if side['unknown_stamps']:
            print(f'{label} node: {side["unknown_stamps"]:g} messages carried a stamp the driver '
                  'never sent')
    if runs > 1:
        print(f'medians of {runs} runs of each node, measured one after the other')
    table = [('', 'real', 'reference', 'real/ref')]
    for label, keys, fmt, with_ratio in ROWS:
        if all(real.get(k) is None for k in keys):
            continue
        cells = [' / '.join('-' if side.get(k) is None else fmt.format(side[k]) for k in keys)
                 for side in (real, reference)]
        ratio = _ratio(real[keys[0]], reference[keys[0]]) if with_ratio else None
        table.append((label, *cells, '' if ratio is None else f'{ratio:.2f}'))
    widths = [max(len(row[i]) for row in table) for i in range(4)]
    print()
    for row in table:
        print((f'{row[0]:{widths[0]}s}' + ''.join(
            f'   {cell:>{width}s}' for cell, width in zip(row[1:], widths[1:]))).rstrip())
    if real['any_lost'] or reference['any_lost']:
        print('\ncycles were lost: a node that cannot keep up has its CPU capped at its core and '
              'its latency\nat its input queue (100 messages), so compare CPU per cycle delivered '
              'rather than CPU or p99')


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--rate', type=float, default=1000.0,
                        help='joint_states (and platform_wrench) per second (default 1000)')
    parser.add_argument('--duration', type=float, default=30.0,
                        help='seconds the driver sends for, per node and run (default 30)')
    parser.add_argument('--repeat', type=int, default=1, metavar='N',
                        help='measure each node N times, one after the other, and print '
                             'medians (default 1)')
    parser.add_argument('--outputs', default='all',
                        help="'all' (default): every output the node publishes, found in its "
                             f"graph, but {', '.join(EXCLUDED_TOPICS)}; or a comma-separated "
                             f'list of topics relative to its namespace, which must name '
                             f'{FOCUS_TOPIC} (e.g. --outputs {FOCUS_TOPIC})')
    parser.add_argument('--inertia', action='store_true',
                        help='masses, inertia tensors and inertia_enabled on the real node')
    parser.add_argument('--efforts', action='store_true',
                        help='joint_states carry efforts and the real node estimates the '
                             'platform wrench from them (wrench_source efforts, no '
                             'platform_wrench sent): every output plus estimated_wrench, '
                             'effort_residual and contact')
    parser.add_argument('--pin-cores', action='store_true',
                        help='start the node on the last core alone and the driver and sink on '
                             'the others, as a 1 kHz deployment would (taskset -c 1 ...)')
    parser.add_argument('--no-wrench', dest='wrench', action='store_false',
                        help='publish joint_states only (the real node then runs on gravity '
                             'alone: platform_wrench_required false)')
    parser.add_argument('--json', action='store_true',
                        help='print every figure of every run, the medians and the ratios as '
                             'JSON instead of the table')
    parser.add_argument('--namespace', default=f'/bench_{os.getpid()}',
                        help='prefix of the namespaces of the runs (default /bench_PID)')
    # The script runs itself as the driver and the sink with these.
    parser.add_argument('--role', choices=('driver', 'sink'), help=argparse.SUPPRESS)
    parser.add_argument('--node-name', help=argparse.SUPPRESS)
    parser.add_argument('--out', help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.efforts:
        args.wrench = False
    if args.role == 'driver':
        return driver(args)
    if args.role == 'sink':
        return sink(args)
    if args.outputs != 'all' and FOCUS_TOPIC not in args.outputs.split(','):
        parser.error(f'--outputs must name {FOCUS_TOPIC}: its latency is the one measured')
    if args.repeat < 1 or args.duration <= 0 or args.rate <= 0:
        parser.error('--repeat, --duration and --rate must be positive')

    sys.path.insert(0, str(BENCH_DIR))
    targets = nodes_under_test(args)
    runs: dict[str, list[dict[str, Any]]] = {t.label: [] for t in targets}
    with tempfile.TemporaryDirectory(prefix='bench_node_') as tmp:
        for repeat in range(args.repeat):
            for target in targets:
                print(f'run {repeat + 1}/{args.repeat}: {target.label} node, '
                      f'{args.duration:g} s at {args.rate:g} Hz', file=sys.stderr, flush=True)
                folder = Path(tmp) / f'{target.label}{repeat}'
                folder.mkdir()
                runs[target.label].append(measure(
                    args, target, f'{args.namespace}_{target.label}{repeat}', folder))
    summary = {label: medians(figures) for label, figures in runs.items()}
    differences = shape_differences(summary['real']['graph'], summary['reference']['graph'])
    ratios = {key: _ratio(summary['real'].get(key), summary['reference'].get(key))
              for key in ('cpu_percent', 'cpu_ms_per_cycle', 'latency_focus_p99_ms',
                          'latency_last_p99_ms')}
    if args.json:
        print(json.dumps({'settings': {k: v for k, v in vars(args).items()
                                       if k not in ('role', 'node_name', 'out')},
                          'cores': os.cpu_count(), 'excluded_topics': list(EXCLUDED_TOPICS),
                          'runs': runs, 'medians': summary, 'ratios_real_to_reference': ratios,
                          'shape_differences': differences}, indent=1))
    else:
        print_report(args, summary, differences, args.repeat)


if __name__ == '__main__':
    main()
