"""
``rps-force-demo``: the monitor beside a simulated 3-RPS, live in the terminal.

Starts ``rps-force-monitor`` in a process of its own with the paper's mechanism,
then plays a simulated machine in this one: a scripted motion (heave and a
precessing tilt) carrying a payload, published as ``joint_states`` and
``platform_wrench`` over DDS. It prints the actuator forces and the most loaded
joints as they arrive, and a summary at the end. Everything stays on this host
(docs/interfaces.md). With ``--bag OUT`` it records the same simulated machine into a
bag instead (no ROS needed), to try the replay on; with ``--bag OUT --excite`` a motion of
free contact with the drives' efforts, to try ``rps-force-identify`` on.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time
from typing import Any

import numpy as np

from rps_force_monitor.bag.demo_bag import motion, PAYLOAD_KG, process_force
from rps_force_monitor.cli.arguments import add_compression, ArgumentParser, UsageError
from rps_force_monitor.cli.outputs import (
    check_output, commit_all, report_terminated, StagedOutput, stop_on_signals, Terminated)
from rps_force_monitor.core.mechanism import Mechanism
from rps_force_monitor.monitoring.messages import REACTION_TOPICS, stamp_ns, time_of
from rps_force_monitor.monitoring.node_cycle import warm_up_monitor
from rps_force_monitor.params.share import paper_params_file

__all__ = ['main']

# Cycles the simulated machine may send before their actuator forces are back: fewer than
# the monitor's output history (10) holds, and many times the latency of a machine that
# keeps up (one cycle).
MAX_AHEAD = 8
RATINGS = {'actuator_force': 150.0, 'spherical_force': 150.0, 'prismatic_force': 60.0,
           'prismatic_moment': 10.0, 'revolute_force': 150.0, 'revolute_moment': 10.0}


def _keep_dds_on_this_host() -> None:
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('ROS_DOMAIN_ID', str(10 + os.getpid() % 90))


def _monitor_command() -> list[str]:
    here = Path(sys.argv[0]).resolve().parent / 'rps-force-monitor'
    found = str(here) if here.exists() else shutil.which('rps-force-monitor')
    return [found] if found else [sys.executable, '-m', 'rps_force_monitor.ros.node']


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def _end_with_parent() -> None:
    """In the monitor's process before it starts: end it if the demo dies (SIGKILL too)."""
    if sys.platform.startswith('linux'):
        import ctypes
        pr_set_pdeathsig = 1
        ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM)


def _record(args: Any) -> int:
    """Write the simulated machine into the bag ``args.bag``, staged; say how to replay it."""
    from rosbags.rosbag2 import WriterError

    from rps_force_monitor.bag.demo_bag import write_demo_bag, write_excite_bag
    from rps_force_monitor.bag.storage import BagError

    mechanism = Mechanism.from_params_file(paper_params_file())
    write = write_excite_bag if args.excite else write_demo_bag
    try:
        with stop_on_signals(), StagedOutput(args.bag) as bag:
            cycles = write(bag.temporary, mechanism, duration=args.duration, rate=args.rate,
                           storage=args.storage, compression=args.compression)
            commit_all([bag])
    except Terminated as err:
        return report_terminated('rps-force-demo', err)
    except (WriterError, BagError, OSError) as err:
        print(f'ERROR: --bag {str(args.bag)!r}: {err}', file=sys.stderr)
        return 1
    if args.excite:
        print(f'rps-force-demo: wrote {args.bag} ({args.storage}): {cycles} cycles at '
              f"{args.rate:g} Hz of the paper's 3-RPS in free motion, carrying a payload its "
              "parameters file does not hold, with its drives' efforts; identify it with\n"
              f'  rps-force-identify {args.bag} --inertia --output fit.yaml')
        return 0
    print(f'rps-force-demo: wrote {args.bag} ({args.storage}): {cycles} cycles of the '
          f"paper's 3-RPS carrying {PAYLOAD_KG:g} kg at {args.rate:g} Hz; replay it with\n"
          f'  rps-force-replay {args.bag} --output {args.bag}-replayed --csv cycles.csv')
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the demo; return its exit status."""
    parser = ArgumentParser(prog='rps-force-demo', description=__doc__.split('\n\n')[1])
    parser.add_argument('--duration', type=float,
                        help='seconds (default 6; with --excite 20)')
    parser.add_argument('--rate', type=float,
                        help='joint_states rate, Hz (default 200; with --excite 1000)')
    parser.add_argument('--bag', type=Path, metavar='OUT',
                        help='record the simulated machine into the bag OUT (it must not '
                             'exist) instead of running it live: /joint_states and '
                             '/platform_wrench, no ROS needed; replay it with rps-force-replay')
    parser.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap',
                        help="with --bag: the bag's storage (default mcap)")
    add_compression(parser)
    parser.add_argument('--excite', action='store_true',
                        help='with --bag: record a motion to identify the machine from '
                             "instead (every leg both ways at several speeds, the drives' "
                             'efforts in /joint_states, a payload the parameters file does '
                             'not hold, friction): for rps-force-identify')
    parser.add_argument('--force', action='store_true',
                        help='with --bag: replace the bag OUT if it exists')
    try:
        args = parser.parse_args(argv)
        if args.excite and args.bag is None:
            raise UsageError('--excite records a bag: give --bag OUT')
        if args.duration is None:
            args.duration = 20.0 if args.excite else 6.0
        if args.rate is None:
            args.rate = 1000.0 if args.excite else 200.0
        for name in ('duration', 'rate'):
            if not 0 < getattr(args, name) < math.inf:
                raise UsageError(f'--{name} {getattr(args, name)}: must be a positive number')
        if args.bag is not None:
            check_output(args.bag, option='--bag', force=args.force, bag=True)
            from rps_force_monitor.bag.storage import BagError, chunk_compression
            try:
                chunk_compression(args.storage, args.compression)
            except BagError as err:
                raise UsageError(str(err)) from err
            if args.bag.exists() and not (args.bag / 'metadata.yaml').is_file():
                raise UsageError(f'--bag {str(args.bag)!r} exists and is not a bag (no '
                                 'metadata.yaml): not replacing it')
    except UsageError as err:
        print(f'ERROR: {err}', file=sys.stderr)
        return 2
    if args.bag is not None:
        return _record(args)
    _keep_dds_on_this_host()

    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
    from rclpy.task import Future
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState

    config = paper_params_file()
    mechanism = Mechanism.from_params_file(config)
    # Compile the kernels into their cache now (the first run after an install takes tens
    # of seconds), so that the monitor starts from the cache within the wait below.
    print('rps-force-demo: preparing the compiled kernels', flush=True)
    seconds = warm_up_monitor(mechanism, api=False)
    if seconds > 2.0:
        print(f'rps-force-demo: compiled them in {seconds:.0f} s, once for this install',
              flush=True)
    namespace = f'/rps_demo_{os.getpid()}'
    ratings = [arg for name, value in RATINGS.items()
               for arg in ('-p', f'{name}_rating:={value}')]
    monitor = subprocess.Popen(
        _monitor_command() + ['--ros-args', '--params-file', str(config),
                              '-r', f'__ns:={namespace}', '-p', 'diagnostics_period:=0.5',
                              '-p', 'wrench_timeout:=0.02', *ratings],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        preexec_fn=_end_with_parent)
    # SIGTERM (a terminal closed, a CI job cancelled) ends the demo as Ctrl-C does, through
    # the clean-up below that stops the monitor.
    signal.signal(signal.SIGTERM, _interrupt)
    rclpy.init()
    node = rclpy.create_node('simulated_3rps', namespace=namespace)
    # The EventsExecutor takes every message as it comes, at a fraction of the
    # SingleThreadedExecutor's cost per message: with that one, this process fell behind
    # the monitor's ten outputs per cycle on a loaded machine and lost reactions.
    executor = EventsExecutor()
    executor.add_node(node)
    never = Future()

    def spin_for(seconds: float) -> None:
        executor.spin_until_future_complete(never, timeout_sec=max(seconds, 1e-4))

    received: list[tuple[int, float, Any]] = []
    sent: dict[int, float] = {}
    # The monitor's reaction messages, by stamp: the demo shows the monitor's numbers.
    reactions: dict[int, dict[str, Any]] = {}
    forces: dict[int, tuple[int, float, Any]] = {}
    # The latest cycle whose actuator forces and nine reactions have all arrived.
    complete: list[tuple[int, float, Any]] = []
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)

    def check_complete(stamp: int) -> None:
        if stamp in forces and len(reactions.get(stamp, ())) == len(REACTION_TOPICS) and (
                not complete or stamp > complete[-1][0]):
            complete[:] = [forces[stamp]]

    def on_forces(msg: JointState) -> None:
        stamp = stamp_ns(msg.header.stamp)
        received.append((stamp, time.monotonic(), list(msg.effort)))
        forces[stamp] = received[-1]
        check_complete(stamp)

    def on_reaction(topic: str) -> Any:
        def record(msg: WrenchStamped) -> None:
            stamp = stamp_ns(msg.header.stamp)
            reactions.setdefault(stamp, {})[topic] = msg
            check_complete(stamp)
        return record

    node.create_subscription(JointState, 'actuator_forces', on_forces, reliable)
    for topic in REACTION_TOPICS:
        node.create_subscription(WrenchStamped, topic, on_reaction(topic), reliable)
    joints = node.create_publisher(JointState, 'joint_states', qos_profile_sensor_data)
    wrenches = node.create_publisher(WrenchStamped, 'platform_wrench', qos_profile_sensor_data)

    print(f"rps-force-demo: the paper's 3-RPS (R = {mechanism.config.base_radius} m, "
          f'r = {mechanism.config.platform_radius} m) carrying {PAYLOAD_KG:g} kg, '
          f'joint_states at {args.rate:g} Hz for {args.duration:g} s')
    deadline = time.monotonic() + 20.0
    while joints.get_subscription_count() == 0 and time.monotonic() < deadline:
        spin_for(0.05)
        if monitor.poll() is not None:
            print(f'ERROR: the monitor exited: {monitor.stderr.read() if monitor.stderr else ""}',
                  file=sys.stderr)
            return 1
    spin_for(1.0)  # let discovery settle on the monitor's side too

    period = 1.0 / args.rate
    # The whole script at once: one vectorised inverse kinematics rather than one per tick,
    # so that a loaded machine delays the ticks but never thins them out.
    script = mechanism.inverse_kinematics(*motion(np.arange(int(args.duration * args.rate))
                                                  * period)).lengths.tolist()
    start = time.monotonic()
    next_print = start + 0.5
    header = (f'{"t (s)":>6} {"A1 (N)":>8} {"A2 (N)":>8} {"A3 (N)":>8}   most loaded joints '
              '(% of rating)')
    print(header)
    try:
        for tick, lengths in enumerate(script):
            spin_for(start + tick * period - time.monotonic())
            # A machine too loaded to keep up slows the script down rather than let the
            # monitor's input queue or its outputs' history overflow (cycles lost).
            give_up = time.monotonic() + 2.0
            while len(sent) - len(received) > MAX_AHEAD and time.monotonic() < give_up:
                spin_for(0.001)
            now = time.monotonic()
            stamp = time.time_ns()
            wrench = process_force(tick * period)
            w = WrenchStamped()
            w.header.stamp = time_of(Time, stamp)
            w.header.frame_id = 'base'
            (w.wrench.force.x, w.wrench.force.y, w.wrench.force.z, w.wrench.torque.x,
             w.wrench.torque.y, w.wrench.torque.z) = (float(x) for x in wrench)
            wrenches.publish(w)
            j = JointState()
            j.header.stamp = w.header.stamp
            j.name = ['limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic']
            j.position = lengths
            joints.publish(j)
            sent[stamp] = now
            if now >= next_print and complete:
                _print_live(complete[-1], reactions, start)
                next_print += 0.5
        # The last outputs are still on their way: wait for them, up to a few seconds on a
        # loaded machine.
        end = time.monotonic() + 5.0
        while time.monotonic() < end and (len(received) < len(sent) or not complete
                                          or complete[-1][0] < max(sent)):
            spin_for(0.05)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: stop the monitor, say what came back
        print('rps-force-demo: interrupted', flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        monitor.send_signal(signal.SIGINT)
        try:
            monitor.wait(timeout=10)
        except subprocess.TimeoutExpired:
            monitor.kill()
    _print_summary(sent, received, reactions)
    return 0 if received else 1


def _fractions(effort: list[float], messages: dict[str, Any]) -> dict[str, float]:
    """Load of each joint as a fraction of its rating, from the monitor's messages."""
    fractions: dict[str, float] = {}
    for k in range(3):
        limb = f'limb{k + 1}'
        fractions[f'{limb}_actuator'] = abs(effort[k]) / RATINGS['actuator_force']
        for joint in ('revolute', 'prismatic', 'spherical'):
            msg = messages.get(f'reactions/{limb}_{joint}')
            if msg is None:
                continue
            f, m = msg.wrench.force, msg.wrench.torque
            force = math.sqrt(f.x ** 2 + f.y ** 2 + f.z ** 2) / RATINGS[f'{joint}_force']
            moment = (math.sqrt(m.x ** 2 + m.y ** 2 + m.z ** 2)
                      / RATINGS.get(f'{joint}_moment', math.inf))
            fractions[f'{limb}_{joint}'] = max(force, moment)
    return fractions


def _print_live(last: tuple[int, float, Any], reactions: dict[int, dict[str, Any]],
                start: float) -> None:
    stamp, arrival, effort = last
    top = sorted(_fractions(effort, reactions.get(stamp, {})).items(), key=lambda kv: -kv[1])[:3]
    shown = ', '.join(f'{name} {fraction:.0%}' for name, fraction in top)
    print(f'{arrival - start:6.2f} {effort[0]:8.2f} {effort[1]:8.2f} {effort[2]:8.2f}   {shown}',
          flush=True)


def _print_summary(sent: dict[int, float], received: list[tuple[int, float, Any]],
                   reactions: dict[int, dict[str, Any]]) -> None:
    stamps = {r[0] for r in received}
    latencies = sorted((arrival - sent[stamp]) * 1e3 for stamp, arrival, _ in received
                       if stamp in sent)
    print('\nsummary')
    print(f'  cycles sent {len(sent)}, solved and received {len(stamps)}, '
          f'missing {len(set(sent) - stamps)}')
    if not received:
        print('  the monitor published nothing')
        return
    print(f'  latency joint_states -> actuator_forces: median {latencies[len(latencies) // 2]:.2f}'
          f' ms, max {latencies[-1]:.2f} ms')
    efforts = np.array([r[2] for r in received])
    for k in range(3):
        peak = int(np.argmax(np.abs(efforts[:, k])))
        print(f'  actuator {k + 1}: {efforts[:, k].min():7.2f} to {efforts[:, k].max():7.2f} N '
              f'(peak |A| {abs(efforts[peak, k]):.2f} N)')
    peaks: dict[str, tuple[float, float]] = {}
    first = min(sent.values())
    for stamp, arrival, effort in received:
        for joint, fraction in _fractions(effort, reactions.get(stamp, {})).items():
            if fraction > peaks.get(joint, (0.0, 0.0))[0]:
                peaks[joint] = (fraction, arrival - first)
    top = sorted(peaks.items(), key=lambda kv: -kv[1][0])[:4]
    print('  most loaded joints (peak, % of rating): '
          + ', '.join(f'{j} {f:.0%} at {t:.2f} s' for j, (f, t) in top))


if __name__ == '__main__':  # pragma: no cover
    sys.exit(main())
