"""
A bag's chunk as the input step's events: decoded in bulk, laid out for the cycle.

The replay and the identification read a bag the same way: each chunk's raw messages
decoded by :mod:`~rps_force_monitor.monitoring.decode` (the messages of one layout at
once), then laid out as the events of :mod:`~rps_force_monitor.monitoring.inputs` with
the actuator joints' positions, velocities and efforts picked by the cycle.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from rps_force_monitor.bag.chunk_writer import IntArray
from rps_force_monitor.bag.storage import BagError, RawChunk, typestore, UNREADABLE
from rps_force_monitor.core.screws import FloatArray
from rps_force_monitor.monitoring import inputs
from rps_force_monitor.monitoring.cycle import MonitorCycle
from rps_force_monitor.monitoring.decode import (
    decode_joint_states, decode_wrenches, JointStateRun, WrenchRun)

__all__ = ['bag_deserialiser', 'chunk_events']


def bag_deserialiser(path: Path) -> Callable[[bytes, str], Any]:
    """Return rosbags' deserialiser for a bag's messages; BagError names a damaged one."""
    store = typestore()

    def decoded(raw: bytes, msgtype: str) -> Any:
        try:
            return store.deserialize_cdr(raw, msgtype)
        except UNREADABLE as err:  # the bytes', not the decoder's: the bag is damaged
            raise BagError(f'input bag {str(path)!r} is corrupt: '
                           f'{" ".join(str(err).split()) or type(err).__name__}') from err
    return decoded


Events = tuple[IntArray, FloatArray, list[WrenchRun], list[JointStateRun], FloatArray]


def chunk_events(cycle: MonitorCycle, chunk: RawChunk,
                 deserialise: Callable[[bytes, str], Any]) -> Events:
    """
    Decode a chunk in bulk and lay it out as the input step's events (monitoring.inputs).

    Returns the events, their values, the runs they were decoded from and each event's
    actuator efforts (NaN where it has none to take: a wrench, none or not one per name).
    """
    n = len(chunk.log_times)
    events = np.zeros((n, 3), dtype=np.int64)
    values = np.zeros((n, inputs.EVENT_FLOATS))
    efforts = np.full((n, 3), np.nan)
    joint_rows, wrench_rows = np.flatnonzero(chunk.is_joint), np.flatnonzero(~chunk.is_joint)
    wrench_runs = decode_wrenches(chunk.wrenches, deserialise)
    joint_runs = decode_joint_states(chunk.joint_states, deserialise)
    for wrench_run in wrench_runs:
        at = wrench_rows[wrench_run.index]
        events[at, 0] = inputs.WRENCH
        events[at, 1] = wrench_run.stamp_ns
        events[at, 2] = cycle.frame_code(wrench_run.frame_id)
        values[at] = wrench_run.values
    for run in joint_runs:
        at = joint_rows[run.index]
        velocities = run.velocities.shape[1]
        code, picked, _ = cycle.pick(run.names, run.positions.shape[1], velocities)
        events[at, 0] = inputs.JOINTS_WITH_VELOCITIES if velocities else inputs.JOINTS
        events[at, 1] = run.stamp_ns
        events[at, 2] = code
        if code == inputs.PREPARED:
            values[at, :3] = run.positions[:, picked]
            if velocities:
                values[at, 3:] = run.velocities[:, picked]
            if run.efforts.shape[1] == len(run.names):
                efforts[at] = run.efforts[:, picked]
    return events, values, wrench_runs, joint_runs, efforts
