#!/usr/bin/env python3
"""
Benchmark the replay's bulk codecs: inputs decoded by chunk, outputs encoded by chunk.

Decoding (monitoring.decode) of ``--chunk`` joint_states (three joints, velocities)
and platform wrenches, little-endian with one layout (the fast path) and big-endian
(every message through rosbags' deserialiser), against rosbags' deserialiser message
by message; encoding (monitoring.wire) of as many cycles by ``fill_batch``,
``TfWire.encode_batch`` and ``LoadWire.encode_batch`` against the single-cycle
methods. Prints the median CPU time of ``--repeats`` runs (of 3 for the per-message
paths) in microseconds per message (per cycle for the encoders). Run with the
project's environment: ``.venv/bin/python bench/bench_codecs.py``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any, Callable

import numpy as np
from rps_force_monitor.bag.storage import deserialise, message_types, serialise, typestore
from rps_force_monitor.core.results import ROW, Solution
from rps_force_monitor.monitoring.cycle import Solved
from rps_force_monitor.monitoring.decode import (
    decode_joint_states, decode_wrenches, JOINT_STATE, WRENCH_STAMPED)
from rps_force_monitor.monitoring.frames import transform_frames
from rps_force_monitor.monitoring.messages import (
    cycle_outputs, joint_state_input, output_messages, wrench_input)
from rps_force_monitor.monitoring.wire import LoadWire, OutputWire, TfWire

JOINTS = ('limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic')
SECOND = 1_000_000_000


def _median_us(run: Callable[[], Any], count: int, repeats: int) -> float:
    """Return the median CPU time of ``run`` per message: the host is shared, its CPUs busy."""
    times = []
    for _ in range(repeats):
        start = time.process_time()
        run()
        times.append(time.process_time() - start)
    return statistics.median(times) / count * 1e6


def _inputs(count: int, little_endian: bool) -> tuple[list[bytes], list[bytes]]:
    store, types = typestore(), message_types()
    rng = np.random.default_rng(1)
    joints, wrenches = [], []
    for k in range(count):
        stamp = 1_718_000_000 * SECOND + k * 1_000_000
        outputs = cycle_outputs(Solved(stamp, tuple(rng.normal(0.4, 0.01, 3)),
                                       tuple(rng.normal(0, 0.1, 3)),
                                       Solution(np.ones(3), rng.normal(size=ROW))), JOINTS)
        (_, joint), (_, wrench) = output_messages(types, outputs)[:2]
        joint.effort = np.zeros(0)
        joints.append(bytes(store.serialize_cdr(joint, JOINT_STATE,
                                                little_endian=little_endian)))
        wrench.header.frame_id = 'platform'
        wrenches.append(bytes(store.serialize_cdr(wrench, WRENCH_STAMPED,
                                                  little_endian=little_endian)))
    return joints, wrenches


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--chunk', type=int, default=4096)
    parser.add_argument('--repeats', type=int, default=21)
    args = parser.parse_args()
    count, repeats = args.chunk, args.repeats
    store = typestore()
    cdr = store.deserialize_cdr
    print(f'decode, {count} messages a chunk (us per message):')
    for endian, little in (('little-endian', True), ('big-endian', False)):
        joints, wrenches = _inputs(count, little)
        for name, raws, decode, read, msgtype in (
                ('joint_states', joints, decode_joint_states, joint_state_input, JOINT_STATE),
                ('platform_wrench', wrenches, decode_wrenches, wrench_input, WRENCH_STAMPED)):
            bulk = _median_us(lambda: decode(raws, cdr), count, repeats if little else 3)
            each = _median_us(lambda: [read(cdr(raw, msgtype)) for raw in raws], count, 3)
            print(f'  {name:16s} {endian:14s} decode {bulk:6.3f}, deserialise and read '
                  f'one by one {each:6.2f}')
    types = message_types()
    wire = OutputWire(types, serialise, deserialise, JOINTS)
    tf = TfWire(types, serialise, deserialise, *transform_frames())
    loads = LoadWire(types, serialise, deserialise)
    rng = np.random.default_rng(2)
    stamps = 1_718_000_000 * SECOND + np.arange(count) * 1_000_000
    positions, velocities = rng.normal(0.4, 0.01, (count, 3)), rng.normal(0, 0.1, (count, 3))
    rows, values = rng.normal(size=(count, ROW)), rng.normal(size=(count, 7, 7))
    fractions = rng.uniform(0, 2, count)
    cycles = [Solved(int(stamps[k]), tuple(positions[k].tolist()),
                     tuple(velocities[k].tolist()), Solution(np.ones(3), rows[k]))
              for k in range(count)]
    print(f'encode, {count} cycles a chunk (us per cycle):')
    for name, bulk_run, single_run in (
            ('eleven outputs', lambda: wire.fill_batch(stamps, positions, velocities, rows),
             lambda: [wire.encode(c) for c in cycles]),
            ('eleven, no velocities', lambda: wire.fill_batch(stamps, positions, None, rows),
             lambda: [wire.encode(Solved(c.stamp_ns, c.positions, None, c.solution))
                      for c in cycles]),
            ('/tf (7 transforms)', lambda: tf.encode_batch(stamps, values),
             lambda: [tf.encode(int(stamps[k]), values[k]) for k in range(count)]),
            ('overload and peak', lambda: loads.encode_batch(fractions, 1.0),
             lambda: [loads.encode(f, 1.0) for f in fractions.tolist()])):
        bulk = _median_us(bulk_run, count, repeats)
        single = _median_us(single_run, count, 3)
        print(f'  {name:22s} batch {bulk:6.3f}, cycle by cycle {single:6.2f}')


if __name__ == '__main__':
    main()
