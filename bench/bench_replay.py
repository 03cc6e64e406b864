#!/usr/bin/env python3
"""
Benchmark rps-force-replay, whole process, against two rosbags processes that do less.

Writes a bag of ``--cycles`` joint_states with a platform_wrench each, in each
``--storage``, from pre-serialised template bytes (not timed), then times ``--repeat``
times, interleaved, three whole processes, each from spawn to exit, with its peak RSS
from ``os.wait4`` (ru_maxrss; spawned by a small stdlib-only process, as a child's
ru_maxrss starts at its parent's RSS):

* the replay: the installed ``rps-force-replay INPUT --output OUT --quiet --storage S``;
* the plain rosbags floor: this file run with ``--role floor`` by the same Python,
  importing rosbags and NumPy only: it reads and deserialises every input message and
  builds (one object at a time, with the cycle's stamp), serialises and writes the
  same outputs: the topics, types, message counts and log times the replay wrote,
  read from the replay's output bag before the timed part;
* the raw I/O limit: the same, with ``--role raw``: it reads the input messages
  without deserialising them and writes the replay's own output bytes (read back from
  its output bag before the timed part) with no serialisation.

So start-up (the interpreter, imports) is counted alike in the three. The floor and the
raw limit write /tf, overload and peak_load_fraction because and as often as the replay
does; they take their plan from a file (log times, topic ids; the raw one the bytes too)
that they load in their timed run. Prints medians, the ratios against the issue's
targets, cycles/s and peak RSS; ``--million`` also times one replay of 1,000,000 cycles
(mcap). Run with the project's environment: ``.venv/bin/python bench/bench_replay.py``.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
from pathlib import Path
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores

PLUGINS = {'sqlite3': StoragePlugin.SQLITE3, 'mcap': StoragePlugin.MCAP}
TARGETS = {'floor': 0.45, 'raw': 1.4, 'million_s': 90.0, 'million_rss_mb': 1000.0}
JOINT_STATE = 'sensor_msgs/msg/JointState'
WRENCH = 'geometry_msgs/msg/WrenchStamped'


# --- the input bag ---------------------------------------------------------------------

def make_input(path: Path, cycles: int, storage: str) -> float:
    """Write the input bag from template bytes; return the seconds it took."""
    started = time.perf_counter()
    from rps_force_monitor.core.mechanism import Mechanism
    from rps_force_monitor.params.share import share_directory
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))
    from bag_helpers import joint_state, STORE, wrench

    mechanism = Mechanism.from_params_file(share_directory() / 'config' / 'paper_3rps.yaml')
    t = np.arange(cycles) * 1e-3
    lengths = mechanism.inverse_kinematics(0.35 + 0.04 * np.sin(1.1 * t), 0.8 * t,
                                           np.radians(10.0) * np.abs(np.sin(0.5 * t))).lengths
    stamps = 10**12 + np.arange(cycles, dtype=np.int64) * 10**6
    mark = np.array([0.123456789, 0.234567891, 0.345678912])
    joint_template = bytes(STORE.serialize_cdr(joint_state(0, mark), JOINT_STATE))
    wrench_template = bytes(STORE.serialize_cdr(
        wrench(0, [1.0, 2.0, -60.0, 0, 0, 0.1]), WRENCH))
    at = joint_template.find(mark.tobytes())
    assert at > 0 and joint_template.count(mark.tobytes()) == 1

    def filled(template: bytes, header: np.ndarray, chunk: slice,
               positions: np.ndarray | None = None) -> np.ndarray:
        rows = np.tile(np.frombuffer(template, dtype=np.uint8), (len(header), 1))
        rows[:, 4:8] = (header // 10**9).astype('<i4').view(np.uint8).reshape(-1, 4)
        rows[:, 8:12] = (header % 10**9).astype('<u4').view(np.uint8).reshape(-1, 4)
        if positions is not None:
            rows[:, at:at + 24] = positions[chunk].astype('<f8').view(np.uint8).reshape(-1, 24)
        return rows

    with Writer(path, version=9, storage_plugin=PLUGINS[storage]) as writer:
        joints = writer.add_connection('/joint_states', JOINT_STATE, typestore=STORE)
        wrenches = writer.add_connection('/platform_wrench', WRENCH, typestore=STORE)
        for first in range(0, cycles, 50_000):
            chunk = slice(first, min(first + 50_000, cycles))
            wrench_rows = filled(wrench_template, stamps[chunk] - 1000, chunk)
            joint_rows = filled(joint_template, stamps[chunk], chunk, lengths)
            for k, stamp in enumerate(stamps[chunk].tolist()):
                writer.write(wrenches, stamp, wrench_rows[k].tobytes())
                writer.write(joints, stamp + 10_000, joint_rows[k].tobytes())
            if first == 0 or chunk.stop == cycles:  # the templates' bytes are rosbags' own
                for k in (0, len(joint_rows) - 1):
                    cycle = first + k
                    assert joint_rows[k].tobytes() == STORE.serialize_cdr(
                        joint_state(int(stamps[cycle]), lengths[cycle]), JOINT_STATE)
                    assert wrench_rows[k].tobytes() == STORE.serialize_cdr(wrench(
                        int(stamps[cycle]) - 1000, [1.0, 2.0, -60.0, 0, 0, 0.1]), WRENCH)
    return time.perf_counter() - started


# --- timing a whole process ------------------------------------------------------------

# The timed processes are spawned by this small stdlib-only process, not by the bench:
# a child's ru_maxrss starts at its parent's RSS at the spawn (Linux keeps the old
# mm's high-water mark across exec), and the bench itself holds hundreds of MB.
SPAWNER = """
import json, os, subprocess, sys, time
for line in sys.stdin:
    job = json.loads(line)
    with open(job['log'], 'wb') as stderr:
        started = time.perf_counter()
        process = subprocess.Popen(job['command'], stdin=subprocess.DEVNULL,
                                   stdout=subprocess.DEVNULL, stderr=stderr)
        _, status, usage = os.wait4(process.pid, 0)
        wall = time.perf_counter() - started
    process.returncode = os.waitstatus_to_exitcode(status)
    print(json.dumps([wall, usage.ru_maxrss, process.returncode]), flush=True)
"""


class Spawner:
    """Run commands to their end from a small process; time them and take their peak RSS."""

    def __init__(self) -> None:
        self.process = subprocess.Popen([sys.executable, '-c', SPAWNER], stdin=subprocess.PIPE,
                                        stdout=subprocess.PIPE, text=True)

    def timed(self, command: list[str], log: Path) -> tuple[float, float]:
        """Return the command's wall time from spawn to exit (s) and its peak RSS (MB)."""
        assert self.process.stdin is not None and self.process.stdout is not None
        self.process.stdin.write(json.dumps({'command': command, 'log': str(log)}) + '\n')
        self.process.stdin.flush()
        wall, max_rss_kib, code = json.loads(self.process.stdout.readline())
        if code != 0:
            raise SystemExit(f'{command[0]} ... exited {code}:\n'
                             + log.read_text(errors='replace')[-3000:])
        return wall, max_rss_kib / 1024.0

    def close(self) -> None:
        """End the spawner (its input closed, it returns)."""
        assert self.process.stdin is not None
        self.process.stdin.close()
        self.process.wait(timeout=10)


SPAWN: Spawner | None = None


def timed(command: list[str], log: Path) -> tuple[float, float]:
    """Run a command to its end (by the spawner); return its wall time (s) and peak RSS (MB)."""
    assert SPAWN is not None
    return SPAWN.timed(command, log)


def replay_command() -> str:
    beside = Path(sys.executable).parent / 'rps-force-replay'
    found = str(beside) if beside.exists() else shutil.which('rps-force-replay')
    if not found:
        raise SystemExit('rps-force-replay is not installed beside this Python nor on PATH')
    return found


def counts_of(bag: Path) -> dict[str, tuple[str, int]]:
    """Return topic: (msgtype, messages) of a bag, from its metadata."""
    with Reader(bag) as reader:
        return {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}


def write_plan(replayed: Path, work: Path) -> dict[str, Any]:
    """Read the replay's output once (not timed): what the floor and the raw limit write."""
    topics = counts_of(replayed)
    names = sorted(topics)
    ids = {name: k for k, name in enumerate(names)}
    times, topic_ids, sizes, chunks, templates = [], [], [], [], {}
    with Reader(replayed) as reader:
        for connection, log_time, raw in reader.messages():
            times.append(log_time)
            topic_ids.append(ids[connection.topic])
            sizes.append(len(raw))
            chunks.append(raw)
            templates.setdefault(connection.topic, base64.b64encode(raw).decode())
    order = np.argsort(np.asarray(times, dtype=np.int64), kind='stable')
    np.save(work / 'plan_times.npy', np.asarray(times, dtype=np.int64)[order])
    np.save(work / 'plan_topics.npy', np.asarray(topic_ids, dtype=np.int16)[order])
    ends = np.cumsum(np.asarray(sizes, dtype=np.int64)[order])
    np.save(work / 'plan_ends.npy', ends)
    with (work / 'plan_bytes.bin').open('wb') as stream:
        for k in order.tolist():
            stream.write(chunks[k])
    plan = {'topics': [[name, topics[name][0]] for name in names], 'templates': templates,
            'messages': len(times)}
    (work / 'plan.json').write_text(json.dumps(plan))
    return plan


# --- the two processes that do less than the replay (--role) ---------------------------

def run_role(role: str, source: Path, target: Path, storage: str, work: Path) -> None:
    """Be the floor or the raw limit: read ``source``, write the plan's outputs to ``target``."""
    plan = json.loads((work / 'plan.json').read_text())
    store = get_typestore(Stores.ROS2_JAZZY)
    times = np.load(work / 'plan_times.npy').tolist()
    topic_ids = np.load(work / 'plan_topics.npy').tolist()
    with Writer(target, version=Writer.VERSION_LATEST, storage_plugin=PLUGINS[storage]) as writer:
        connections = [writer.add_connection(name, msgtype, typestore=store)
                       for name, msgtype in plan['topics']]
        msgtypes = [msgtype for _, msgtype in plan['topics']]
        total, k = len(times), 0
        if role == 'raw':
            ends = np.load(work / 'plan_ends.npy').tolist()
            data = (work / 'plan_bytes.bin').read_bytes()
            begin = 0
            with Reader(source) as reader:
                for _, log_time, _raw in reader.messages():
                    while k < total and times[k] <= log_time:
                        writer.write(connections[topic_ids[k]], times[k], data[begin:ends[k]])
                        begin = ends[k]
                        k += 1
                while k < total:
                    writer.write(connections[topic_ids[k]], times[k], data[begin:ends[k]])
                    begin = ends[k]
                    k += 1
            return
        templates = [store.deserialize_cdr(base64.b64decode(plan['templates'][name]), msgtype)
                     if name in plan['templates'] else None for name, msgtype in plan['topics']]
        builders = [_builder(store.types, msgtype) for msgtype in msgtypes]
        stamp = (0, 0)
        with Reader(source) as reader:
            for connection, log_time, raw in reader.messages():
                message = store.deserialize_cdr(raw, connection.msgtype)
                if connection.msgtype == JOINT_STATE:
                    stamp = (message.header.stamp.sec, message.header.stamp.nanosec)
                while k < total and times[k] <= log_time:
                    topic = topic_ids[k]
                    out = builders[topic](templates[topic], stamp)
                    writer.write(connections[topic], times[k],
                                 store.serialize_cdr(out, msgtypes[topic]))
                    k += 1
            while k < total:
                topic = topic_ids[k]
                out = builders[topic](templates[topic], stamp)
                writer.write(connections[topic], times[k],
                             store.serialize_cdr(out, msgtypes[topic]))
                k += 1


def _builder(t: Any, msgtype: str) -> Any:
    """Return build(template, (sec, nanosec)): a new message of the template's values."""
    def header(h: Any, stamp: tuple[int, int]) -> Any:
        return t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](
            sec=stamp[0], nanosec=stamp[1]), frame_id=h.frame_id)

    def vector(v: Any, kind: str = 'geometry_msgs/msg/Vector3') -> Any:
        return t[kind](x=v.x, y=v.y, z=v.z)

    def quaternion(q: Any) -> Any:
        return t['geometry_msgs/msg/Quaternion'](x=q.x, y=q.y, z=q.z, w=q.w)

    def joint_state(m: Any, stamp: tuple[int, int]) -> Any:
        return t[JOINT_STATE](header=header(m.header, stamp), name=list(m.name),
                              position=m.position.copy(), velocity=m.velocity.copy(),
                              effort=m.effort.copy())

    def wrench(m: Any, stamp: tuple[int, int]) -> Any:
        return t[WRENCH](header=header(m.header, stamp), wrench=t['geometry_msgs/msg/Wrench'](
            force=vector(m.wrench.force), torque=vector(m.wrench.torque)))

    def pose(m: Any, stamp: tuple[int, int]) -> Any:
        return t['geometry_msgs/msg/PoseStamped'](
            header=header(m.header, stamp), pose=t['geometry_msgs/msg/Pose'](
                position=vector(m.pose.position, 'geometry_msgs/msg/Point'),
                orientation=quaternion(m.pose.orientation)))

    def transforms(m: Any, stamp: tuple[int, int]) -> Any:
        return t['tf2_msgs/msg/TFMessage'](transforms=[t['geometry_msgs/msg/TransformStamped'](
            header=header(x.header, stamp), child_frame_id=x.child_frame_id,
            transform=t['geometry_msgs/msg/Transform'](
                translation=vector(x.transform.translation),
                rotation=quaternion(x.transform.rotation))) for x in m.transforms])

    def copy(m: Any, stamp: tuple[int, int]) -> Any:  # /diagnostics, markers: the template
        return m

    return {JOINT_STATE: joint_state, WRENCH: wrench,
            'geometry_msgs/msg/PoseStamped': pose, 'tf2_msgs/msg/TFMessage': transforms,
            'std_msgs/msg/Bool': lambda m, _: t['std_msgs/msg/Bool'](data=m.data),
            'std_msgs/msg/Float64': lambda m, _: t['std_msgs/msg/Float64'](data=m.data),
            }.get(msgtype, copy)


# --- the driver ------------------------------------------------------------------------

def bench_storage(storage: str, cycles: int, repeat: int, work: Path) -> dict[str, Any]:
    source = work / f'input_{storage}'
    print(f'{storage}: writing {cycles:,} cycles ...', file=sys.stderr, flush=True)
    generation = make_input(source, cycles, storage)
    me = [sys.executable, str(Path(__file__).resolve())]
    runs: dict[str, list[tuple[float, float]]] = {'replay': [], 'floor': [], 'raw': []}
    written: dict[str, tuple[str, int]] = {}
    for k in range(repeat):
        out = work / f'replay_{storage}'
        runs['replay'].append(timed([replay_command(), str(source), '--output', str(out),
                                     '--quiet', '--storage', storage], work / 'replay.log'))
        if k == 0:
            written = counts_of(out)
            write_plan(out, work)
        shutil.rmtree(out)
        for role in ('floor', 'raw'):
            target = work / f'{role}_{storage}'
            runs[role].append(timed(me + ['--role', role, str(source), str(target), str(work),
                                          '--storage', storage], work / f'{role}.log'))
            if k == 0:  # the same topics and counts as the replay's
                got = counts_of(target)
                assert got == written, (role, got, written)
            shutil.rmtree(target)
        print(f'{storage}: run {k + 1}/{repeat}: replay {runs["replay"][-1][0]:.2f} s, floor '
              f'{runs["floor"][-1][0]:.2f} s, raw {runs["raw"][-1][0]:.2f} s',
              file=sys.stderr, flush=True)
    shutil.rmtree(source)
    median = {name: statistics.median(w for w, _ in samples) for name, samples in runs.items()}
    return {'storage': storage, 'cycles': cycles, 'input_seconds': generation,
            'messages_in': 2 * cycles, 'messages_out': sum(n for _, n in written.values()),
            'written': {topic: n for topic, (_, n) in written.items()},
            'samples': {name: [{'seconds': w, 'peak_rss_mb': m} for w, m in samples]
                        for name, samples in runs.items()},
            'median_seconds': median,
            'peak_rss_mb': {name: max(m for _, m in samples) for name, samples in runs.items()},
            'replay_per_floor': median['replay'] / median['floor'],
            'replay_per_raw': median['replay'] / median['raw'],
            'cycles_per_second': cycles / median['replay']}


def bench_million(work: Path) -> dict[str, Any]:
    cycles = 1_000_000
    source, out = work / 'input_million', work / 'replay_million'
    print('mcap: writing 1,000,000 cycles ...', file=sys.stderr, flush=True)
    generation = make_input(source, cycles, 'mcap')
    print(f'mcap: written in {generation:.1f} s; replaying once ...', file=sys.stderr,
          flush=True)
    seconds, rss = timed([replay_command(), str(source), '--output', str(out), '--quiet',
                          '--storage', 'mcap'], work / 'million.log')
    messages = sum(n for _, n in counts_of(out).values())
    shutil.rmtree(out)
    shutil.rmtree(source)
    return {'cycles': cycles, 'input_seconds': generation, 'seconds': seconds,
            'cycles_per_second': cycles / seconds, 'peak_rss_mb': rss, 'messages_out': messages}


def machine() -> dict[str, Any]:
    from importlib.metadata import PackageNotFoundError, version
    out: dict[str, Any] = {'cores': os.cpu_count(), 'python': platform.python_version(),
                           'platform': platform.platform(), 'load_average': os.getloadavg()}
    for package in ('rps_force_monitor', 'rosbags', 'numpy', 'mcap'):
        try:
            out[package] = version(package)
        except PackageNotFoundError:
            out[package] = 'not installed'
    return out


def _verdict(value: float, target: float) -> str:
    return f'{"met" if value <= target else "MISSED"} (target <= {target:g})'


def print_table(report: dict[str, Any]) -> None:
    m = report['machine']
    print(f'machine: {m["cores"]} cores, load average {m["load_average"][0]:.2f} at the start;'
          f' Python {m["python"]}, rps_force_monitor {m["rps_force_monitor"]}, rosbags '
          f'{m["rosbags"]}, numpy {m["numpy"]}, mcap {m["mcap"]}')
    print(f'whole processes (spawn to exit), medians of {report["repeat"]}; peak RSS: the '
          'largest of the runs')
    header = (f'{"storage":8s} {"cycles":>9s} {"msgs out":>9s} {"replay s":>9s} '
              f'{"floor s":>8s} {"raw s":>7s} {"r/floor":>8s} {"r/raw":>6s} {"cycles/s":>9s} '
              f'{"RSS MB r/f/w":>14s}')
    print(header)
    print('-' * len(header))
    for row in report['storages']:
        s, rss = row['median_seconds'], row['peak_rss_mb']
        print(f'{row["storage"]:8s} {row["cycles"]:9,d} {row["messages_out"]:9,d} '
              f'{s["replay"]:9.2f} {s["floor"]:8.2f} {s["raw"]:7.2f} '
              f'{row["replay_per_floor"]:8.2f} {row["replay_per_raw"]:6.2f} '
              f'{row["cycles_per_second"]:9,.0f} '
              f'{rss["replay"]:4.0f}/{rss["floor"]:.0f}/{rss["raw"]:.0f}')
    for row in report['storages']:
        print(f'{row["storage"]}: replay / floor {row["replay_per_floor"]:.2f} '
              f'{_verdict(row["replay_per_floor"], TARGETS["floor"])}; replay / raw '
              f'{row["replay_per_raw"]:.2f} {_verdict(row["replay_per_raw"], TARGETS["raw"])};'
              f' input written in {row["input_seconds"]:.1f} s (not timed)')
    million = report.get('million')
    if million:
        print(f'1,000,000 cycles, mcap, one run: {million["seconds"]:.1f} s '
              f'{_verdict(million["seconds"], TARGETS["million_s"])}, '
              f'{million["cycles_per_second"]:,.0f} cycles/s, peak RSS '
              f'{million["peak_rss_mb"]:.0f} MB '
              f'({"met" if million["peak_rss_mb"] < TARGETS["million_rss_mb"] else "MISSED"}'
              f', target < 1 GB); {million["messages_out"]:,} messages written; input written '
              f'in {million["input_seconds"]:.1f} s (not timed)')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--cycles', type=int, default=100_000)
    parser.add_argument('--storage', nargs='+', choices=sorted(PLUGINS),
                        default=['sqlite3', 'mcap'])
    parser.add_argument('--repeat', type=int, default=3, help='runs of each; medians')
    parser.add_argument('--million', action='store_true',
                        help='also time one replay of 1,000,000 cycles (mcap)')
    parser.add_argument('--json', action='store_true',
                        help='print the report (every sample) as JSON instead of the table')
    parser.add_argument('--workdir', type=Path, help='where the bags go (default: a temporary '
                                                     'folder, removed at the end)')
    parser.add_argument('--role', choices=('floor', 'raw'), help=argparse.SUPPRESS)
    parser.add_argument('paths', nargs='*', type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role:  # a timed child: SOURCE TARGET WORK
        source, target, work = args.paths
        run_role(args.role, source, target, args.storage[0], work)
        return
    global SPAWN
    SPAWN = Spawner()  # first, while this process is small
    work = Path(tempfile.mkdtemp(prefix='bench_replay_', dir=args.workdir))
    try:
        report: dict[str, Any] = {'machine': machine(), 'repeat': args.repeat,
                                  'targets': TARGETS}
        report['storages'] = [bench_storage(storage, args.cycles, args.repeat, work)
                              for storage in args.storage]
        if args.million:
            report['million'] = bench_million(work)
    finally:
        SPAWN.close()
        shutil.rmtree(work, ignore_errors=True)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print_table(report)


if __name__ == '__main__':
    main()
