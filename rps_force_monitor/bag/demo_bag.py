"""
The demo's simulated 3-RPS, recorded: a bag to try ``rps-force-replay`` and its kin on.

The scripted motion (heave and a precessing tilt) carrying a payload, and a tool force
that comes and goes, as ``rps-force-demo`` plays them live: here written with rosbags
as ``/joint_states`` (sensor_msgs/JointState, the three actuated joints' positions,
the leg lengths of the paper's mechanism) and ``/platform_wrench``
(geometry_msgs/WrenchStamped, frame ``base``), each cycle's wrench 0.1 ms before its
joint states, at a fixed start time. No ROS is needed.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from rps_force_monitor.core.mechanism import Mechanism

__all__ = ['PAYLOAD_KG', 'START_NS', 'motion', 'process_force', 'write_demo_bag']

PAYLOAD_KG = 8.0
START_NS = 1_700_000_000 * 1_000_000_000  # the bag's first stamp (2023-11-14)
ACTUATED = ['limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic']


def motion(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Height (m), tilt azimuth and tilt (rad) of the scripted motion at times t (s)."""
    return (0.34 + 0.04 * np.sin(1.3 * t), 0.9 * t, math.radians(9.0) * (1 - np.cos(0.8 * t)))


def process_force(t: float) -> np.ndarray:
    """Payload weight plus a tool force that comes and goes, base axes (N, N m at c)."""
    push = 25.0 * max(0.0, math.sin(2.1 * t)) ** 2
    return np.array([push, 0.4 * push, -9.81 * PAYLOAD_KG - 0.5 * push, 0.0, 0.3, 0.1 * push])


def write_demo_bag(path: Path, mechanism: Mechanism, *, duration: float, rate: float,
                   storage: str = 'mcap') -> int:
    """Write the simulated machine's inputs, ``duration`` s at ``rate`` Hz; return the cycles."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores

    from rps_force_monitor.monitoring.messages import time_of

    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    joint_type, wrench_type = 'sensor_msgs/msg/JointState', 'geometry_msgs/msg/WrenchStamped'
    header, vector = types['std_msgs/msg/Header'], types['geometry_msgs/msg/Vector3']
    time_type, wrench_of = types['builtin_interfaces/msg/Time'], types['geometry_msgs/msg/Wrench']
    period_ns = round(1e9 / rate)
    times = np.arange(int(duration * rate)) * (period_ns * 1e-9)
    lengths = mechanism.inverse_kinematics(*motion(times)).lengths
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(path, version=Writer.VERSION_LATEST, storage_plugin=plugin) as writer:
        joints = writer.add_connection('/joint_states', joint_type, typestore=store)
        wrenches = writer.add_connection('/platform_wrench', wrench_type, typestore=store)
        for tick, (t, row) in enumerate(zip(times.tolist(), lengths)):
            stamp = START_NS + tick * period_ns
            ahead = stamp - 100_000  # the wrench's stamp and log time
            f = process_force(t).tolist()
            wrench = types[wrench_type](
                header=header(stamp=time_of(time_type, ahead), frame_id='base'),
                wrench=wrench_of(force=vector(x=f[0], y=f[1], z=f[2]),
                                 torque=vector(x=f[3], y=f[4], z=f[5])))
            writer.write(wrenches, ahead, store.serialize_cdr(wrench, wrench_type))
            state = types[joint_type](
                header=header(stamp=time_of(time_type, stamp), frame_id=''),
                name=ACTUATED, position=np.array(row, dtype=np.float64),
                velocity=np.zeros(0), effort=np.zeros(0))
            writer.write(joints, stamp, store.serialize_cdr(state, joint_type))
    return len(times)
