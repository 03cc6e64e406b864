#!/usr/bin/env python3
"""
Benchmark the live node at 1 kHz: driver, node and sink each in a process of its own.

The driver publishes ``platform_wrench`` and ``joint_states`` at ``--rate`` Hz for
``--duration`` s along a smooth motion, each stamped with the wall clock when it is
sent; the sink records when each ``actuator_forces`` arrives. Prints lost and
duplicated cycles, end-to-end latency percentiles and the node's CPU use.
Run with the project's environment: ``.venv/bin/python bench/bench_node.py``.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import numpy as np

ACTUATORS = ['limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic']
INERTIA_ARGS = ['-p', 'inertia_enabled:=true', '-p', 'platform_mass:=4.0',
                '-p', 'link_s_mass:=[1.0]', '-p', 'link_t_mass:=[0.8]',
                '-p', 'platform_inertia:=[0.06, 0.0, 0.0, 0.06, 0.0, 0.11]',
                '-p', 'link_s_inertia:=[0.01, 0.0, 0.0, 0.01, 0.0, 0.002]',
                '-p', 'link_t_inertia:=[0.008, 0.0, 0.0, 0.008, 0.0, 0.001]']


def _ros_env() -> dict[str, str]:
    """docs/interfaces.md: DDS on this host only, in a domain of this run's own."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))
    return env


def _cpu_seconds(pid: int) -> float:
    fields = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def driver(args: argparse.Namespace) -> None:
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
    rclpy.init()
    node = rclpy.create_node('bench_driver', namespace=args.namespace)
    joints = node.create_publisher(JointState, 'joint_states', qos_profile_sensor_data)
    wrenches = node.create_publisher(WrenchStamped, 'platform_wrench', qos_profile_sensor_data)
    while joints.get_subscription_count() == 0 or (
            args.wrench and wrenches.get_subscription_count() == 0):
        time.sleep(0.05)
    time.sleep(1.0)  # discovery settles on the node's side too
    print('ready', flush=True)
    period = 1.0 / args.rate
    start = time.monotonic()
    late = 0
    for k in range(n):
        next_tick = start + k * period
        pause = next_tick - time.monotonic()
        if pause > 0:
            time.sleep(pause)
        elif pause < -period:
            late += 1
        stamp = time.time_ns()
        w = WrenchStamped()
        w.header.stamp.sec, w.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        w.header.frame_id = 'base'
        w.wrench.force.z = -78.2
        if args.wrench:
            wrenches.publish(w)
        j = JointState()
        j.header.stamp = w.header.stamp
        j.name = ACTUATORS
        j.position = lengths[k].tolist()
        joints.publish(j)
    elapsed = time.monotonic() - start
    print(json.dumps({'sent': n, 'elapsed': elapsed, 'late': late}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def sink(args: argparse.Namespace) -> None:
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    latencies: list[int] = []
    stamps: set[int] = set()

    def on_forces(msg: JointState) -> None:
        now = time.time_ns()
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        latencies.append(now - stamp)
        stamps.add(stamp)

    rclpy.init()
    node = rclpy.create_node('bench_sink', namespace=args.namespace)
    subscription = node.create_subscription(
        JointState, 'actuator_forces', on_forces,
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    if args.all_outputs:  # a recorder's load: every output topic has a subscriber
        from geometry_msgs.msg import PoseStamped, WrenchStamped
        from rps_force_monitor.monitoring.messages import REACTION_TOPICS
        others = [node.create_subscription(WrenchStamped, topic, lambda msg: None, 100)
                  for topic in REACTION_TOPICS]
        others.append(node.create_subscription(PoseStamped, 'platform_pose', lambda msg: None,
                                               100))
    executor = EventsExecutor()
    executor.add_node(node)
    while subscription.get_publisher_count() == 0:
        executor.spin_once(timeout_sec=0.05)
    print('ready', flush=True)
    stop = False

    def on_signal(*_: object) -> None:
        nonlocal stop
        stop = True
    signal.signal(signal.SIGUSR1, on_signal)
    while not stop:
        executor.spin_once(timeout_sec=0.05)
    values = np.array(latencies, dtype=float) * 1e-6
    print(json.dumps({'received': len(latencies), 'unique': len(stamps),
                      'p50_ms': float(np.percentile(values, 50)) if values.size else None,
                      'p99_ms': float(np.percentile(values, 99)) if values.size else None,
                      'max_ms': float(values.max()) if values.size else None}), flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


def _readline(process: subprocess.Popen[str], timeout: float) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = process.stdout.readline() if process.stdout else ''
        if line:
            return line.strip()
        if process.poll() is not None:
            raise RuntimeError('process exited: '
                               + (process.stderr.read() if process.stderr else ''))
    raise RuntimeError('timed out waiting for a child process')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--duration', type=float, default=30.0)
    parser.add_argument('--role', choices=('driver', 'sink'))
    parser.add_argument('--namespace', default=f'/bench_{os.getpid()}')
    parser.add_argument('--all-outputs', action='store_true',
                        help='the sink subscribes to all eleven outputs, not actuator_forces only')
    parser.add_argument('--inertia', action='store_true',
                        help='masses, inertia tensors and inertia_enabled on the node')
    parser.add_argument('--pin-cores', action='store_true',
                        help='pin the node to the last core and driver and sink to the others, '
                             'as a 1 kHz deployment would')
    parser.add_argument('--no-wrench', dest='wrench', action='store_false',
                        help='publish joint_states only (the node then runs on gravity alone)')
    args = parser.parse_args()
    if args.role == 'driver':
        return driver(args)
    if args.role == 'sink':
        return sink(args)

    from rps_force_monitor.params.share import share_directory
    env = _ros_env()
    bin_dir = Path(sys.executable).parent
    config = share_directory() / 'config' / 'paper_3rps.yaml'
    node = subprocess.Popen([str(bin_dir / 'rps-force-monitor'), '--ros-args', '--params-file',
                             str(config), '-r', f'__ns:={args.namespace}', '-p',
                             f'platform_wrench_required:={str(args.wrench).lower()}']
                            + (INERTIA_ARGS if args.inertia else []),
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    me = [sys.executable, __file__, '--namespace', args.namespace, '--rate', str(args.rate),
          '--duration', str(args.duration)] + ([] if args.wrench else ['--no-wrench']) + (
              ['--all-outputs'] if args.all_outputs else [])
    sink_process = subprocess.Popen(me + ['--role', 'sink'], env=env, stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True)
    driver_process = subprocess.Popen(me + ['--role', 'driver'], env=env,
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if args.pin_cores and (os.cpu_count() or 1) > 1:
        cores = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(node.pid, {cores[-1]})
        for process in (sink_process, driver_process):
            os.sched_setaffinity(process.pid, set(cores[:-1]))
    try:
        _readline(sink_process, 30)
        _readline(driver_process, 30)
        pids = {'node': node.pid, 'driver': driver_process.pid, 'sink': sink_process.pid}
        cpu_start, wall_start = {k: _cpu_seconds(p) for k, p in pids.items()}, time.monotonic()
        sent = json.loads(_readline(driver_process, args.duration + 60))
        wall = time.monotonic() - wall_start
        cpu = {k: (_cpu_seconds(p) - cpu_start[k]) / wall for k, p in pids.items()}
        time.sleep(1.0)  # the last outputs in flight
        sink_process.send_signal(signal.SIGUSR1)
        got = json.loads(_readline(sink_process, 30))
    finally:
        for process in (driver_process, sink_process, node):
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
                try:
                    process.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    process.kill()
    print(f'machine: {os.cpu_count()} cores')
    print(f'driver: {sent["sent"]} cycles at {args.rate:g} Hz in {sent["elapsed"]:.2f} s '
          f'(achieved {sent["sent"] / sent["elapsed"]:.1f} Hz, {sent["late"]} sent late)')
    print(f'sink: {got["unique"]} cycles received, {sent["sent"] - got["unique"]} lost, '
          f'{got["received"] - got["unique"]} duplicated')
    print(f'latency joint_states sent -> actuator_forces received: p50 {got["p50_ms"]:.3f} ms, '
          f'p99 {got["p99_ms"]:.3f} ms, max {got["max_ms"]:.3f} ms')
    print(f'CPU, % of one core: node {100 * cpu["node"]:.0f}, driver {100 * cpu["driver"]:.0f}, '
          f'sink {100 * cpu["sink"]:.0f}')
    print(('inertia terms on; ' if args.inertia else '') + 'inputs: joint_states'
          + (' and platform_wrench' if args.wrench else ' only')
          + f' at {args.rate:g} Hz; sink subscribed to '
          + ('all eleven outputs' if args.all_outputs else 'actuator_forces')
          + ('; node pinned to a core of its own' if args.pin_cores else ''))


if __name__ == '__main__':
    main()
