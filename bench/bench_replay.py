#!/usr/bin/env python3
"""
Benchmark rps-force-replay against the floor any rosbags replay has: reading and writing.

Writes a bag of ``--cycles`` joint_states with a platform_wrench each (``--storage``),
then times, in the same run: (1) the whole replay, and (2) only reading and
deserialising the same inputs and building, serialising and writing the same output
messages (taken from the replay's own output) with rosbags. Prints medians and the
ratio. The replay writes the templates' bytes (monitoring.wire) and serialises no output
message but /diagnostics, so it can beat this floor. Run with the project's
environment: ``.venv/bin/python bench/bench_replay.py``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import shutil
import statistics
import sys
import tempfile
import time

import numpy as np
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rps_force_monitor.bag.replay import replay
from rps_force_monitor.bag.storage import message_types, output_topic, REPLAY_TYPES, typestore
from rps_force_monitor.core.mechanism import Mechanism
from rps_force_monitor.params.file import read_params_file
from rps_force_monitor.params.share import share_directory

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'test'))
from bag_helpers import joint_state, wrench, write_bag  # noqa: E402, I100


def make_input(path: Path, cycles: int, storage: str) -> None:
    mechanism = Mechanism.from_params_file(share_directory() / 'config' / 'paper_3rps.yaml')
    t = np.arange(cycles) * 1e-3
    lengths = mechanism.inverse_kinematics(0.35 + 0.04 * np.sin(1.1 * t), 0.8 * t,
                                           np.radians(10.0) * np.abs(np.sin(0.5 * t))).lengths

    def messages():
        for k in range(cycles):
            stamp = 10**12 + k * 10**6
            yield '/platform_wrench', stamp, wrench(stamp - 1000, [1.0, 2.0, -60.0, 0, 0, 0.1])
            yield '/joint_states', stamp + 10_000, joint_state(stamp, lengths[k])
    write_bag(path, messages(), storage=storage)


def load_outputs(reference: Path) -> list:
    store = typestore()
    with Reader(reference) as reader:
        return [(c.topic, t, store.deserialize_cdr(raw, c.msgtype))
                for c, t, raw in reader.messages()]


def io_floor(source: Path, outputs: list, target: Path, storage: str) -> float:
    """Time reading the inputs and building, serialising and writing the same outputs."""
    store, types = typestore(), message_types()
    start = time.perf_counter()
    with Reader(source) as reader:
        for connection, _, raw in reader.messages():
            store.deserialize_cdr(raw, connection.msgtype)
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(target, version=9, storage_plugin=plugin) as writer:
        connections = {}
        for topic, msgtype in REPLAY_TYPES.items():
            name = output_topic(topic)
            connections[name] = (writer.add_connection(name, msgtype, typestore=store), msgtype)
        for topic, log_time, msg in outputs:
            connection, msgtype = connections[topic]
            data = store.serialize_cdr(_rebuild(types, msg), msgtype)
            writer.write(connection, log_time, data)
    return time.perf_counter() - start


def _rebuild(types, msg):
    """Construct the message anew, as a writer that has only the values must."""
    kind = type(msg).__name__
    if kind.endswith('Bool'):
        return types.Bool(data=msg.data)
    if kind.endswith('Float64'):
        return types.Float64(data=msg.data)
    if kind.endswith('TFMessage'):
        return types.TFMessage(transforms=[types.TransformStamped(
            header=types.Header(stamp=types.Time(sec=t.header.stamp.sec,
                                                 nanosec=t.header.stamp.nanosec),
                                frame_id=t.header.frame_id),
            child_frame_id=t.child_frame_id, transform=types.Transform(
                translation=types.Vector3(x=t.transform.translation.x,
                                          y=t.transform.translation.y,
                                          z=t.transform.translation.z),
                rotation=types.Quaternion(x=t.transform.rotation.x, y=t.transform.rotation.y,
                                          z=t.transform.rotation.z, w=t.transform.rotation.w)))
            for t in msg.transforms])
    h = types.Header(stamp=types.Time(sec=msg.header.stamp.sec,
                                      nanosec=msg.header.stamp.nanosec),
                     frame_id=msg.header.frame_id)
    if kind.endswith('WrenchStamped'):
        f, t = msg.wrench.force, msg.wrench.torque
        return types.WrenchStamped(header=h, wrench=types.Wrench(
            force=types.Vector3(x=f.x, y=f.y, z=f.z), torque=types.Vector3(x=t.x, y=t.y, z=t.z)))
    if kind.endswith('JointState'):
        return types.JointState(header=h, name=list(msg.name), position=msg.position.copy(),
                                velocity=msg.velocity.copy(), effort=msg.effort.copy())
    if kind.endswith('PoseStamped'):
        p, q = msg.pose.position, msg.pose.orientation
        return types.PoseStamped(header=h, pose=types.Pose(
            position=types.Point(x=p.x, y=p.y, z=p.z),
            orientation=types.Quaternion(x=q.x, y=q.y, z=q.z, w=q.w)))
    return msg  # diagnostics: a handful


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--cycles', type=int, default=20000)
    parser.add_argument('--storage', choices=('sqlite3', 'mcap'), default='sqlite3')
    parser.add_argument('--repeats', type=int, default=5)
    args = parser.parse_args()
    params = read_params_file(share_directory() / 'config' / 'paper_3rps.yaml')
    work = Path(tempfile.mkdtemp(prefix='bench_replay_'))
    try:
        source = work / 'input'
        make_input(source, args.cycles, args.storage)
        replays, floors = [], []
        for k in range(args.repeats):
            out = work / f'replay{k}'
            start = time.perf_counter()
            summary = replay(source, out, params=params)
            replays.append(time.perf_counter() - start)
            floors.append(io_floor(source, load_outputs(out), work / f'floor{k}', args.storage))
            assert summary.solved == args.cycles
        r, f = statistics.median(replays), statistics.median(floors)
        print(f'machine: {os.cpu_count()} cores; {args.cycles} cycles ({2 * args.cycles} input '
              f'messages, {sum(summary.written.values())} output messages), {args.storage}')
        print(f'replay: median {r:.2f} s = {args.cycles / r:,.0f} cycles/s')
        print(f'read inputs + write the same outputs with rosbags: median {f:.2f} s')
        print(f'ratio replay / I/O floor: {r / f:.2f}')
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == '__main__':
    main()
