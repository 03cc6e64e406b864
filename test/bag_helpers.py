"""Bags the tests write themselves with rosbags (no committed binaries)."""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

from helpers import params_yaml
import numpy as np
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.typesys import get_typestore, Stores
from rps_force_monitor.monitoring.messages import stamp_ns, time_of

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
JOINT_STATE = 'sensor_msgs/msg/JointState'
WRENCH = 'geometry_msgs/msg/WrenchStamped'
MS = 1_000_000
T0 = 5_000 * 1_000_000_000
# The replay tests' parameters (test/bag/conftest.py writes them for each test).
REPLAY_PARAMS = params_yaml(platform_mass=2.5, link_t_mass=[0.5], length_offsets=[0.3, 0.3, 0.3],
                            wrench_timeout=0.005, diagnostics_period=0.1)
ACTUATORS = ['limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic']


def header(stamp: int, frame_id: str = ''):
    return T['std_msgs/msg/Header'](stamp=time_of(T['builtin_interfaces/msg/Time'], stamp),
                                    frame_id=frame_id)


def joint_state(stamp: int, positions, names=None, velocities=(), efforts=()):
    return T[JOINT_STATE](header=header(stamp), name=list(ACTUATORS if names is None else names),
                          position=np.asarray(positions, dtype=float),
                          velocity=np.asarray(velocities, dtype=float),
                          effort=np.asarray(efforts, dtype=float))


def wrench(stamp: int, values, frame_id: str = 'base'):
    v = [float(x) for x in values]
    vec = T['geometry_msgs/msg/Vector3']
    return T[WRENCH](header=header(stamp, frame_id), wrench=T['geometry_msgs/msg/Wrench'](
        force=vec(x=v[0], y=v[1], z=v[2]), torque=vec(x=v[3], y=v[4], z=v[5])))


def write_bag(path: Path, messages: Iterable[tuple[str, int, object]], *,
              storage: str = 'sqlite3', types: dict[str, str] | None = None,
              zstd_chunks: bool = False) -> Path:
    """
    Write (topic, log time, message) triples; ``types`` maps topic -> msgtype.

    A message given as ``bytes`` is written as it is: a payload that is not CDR. With
    ``zstd_chunks`` an mcap's chunks are zstd-compressed.
    """
    types = types or {'/joint_states': JOINT_STATE, '/platform_wrench': WRENCH}
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    writer = Writer(path, version=9, storage_plugin=plugin)
    if zstd_chunks:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        connections = {topic: writer.add_connection(topic, msgtype, typestore=STORE)
                       for topic, msgtype in types.items()}
        for topic, log_time, message in messages:
            raw = (message if isinstance(message, bytes)
                   else STORE.serialize_cdr(message, types[topic]))
            writer.write(connections[topic], log_time, raw)
    return path


def storage_file(bag: Path) -> Path:
    """Return the one storage file (.db3 or .mcap) of a bag folder."""
    (found,) = [p for p in bag.iterdir() if p.suffix in ('.db3', '.mcap')]
    return found


def damage(data: bytes, kind: str, offset: int, size: int = 16) -> bytes:
    """Truncate at ``offset``, zero ``size`` bytes there, or flip every bit of one byte."""
    if kind == 'truncate':
        return data[:offset]
    damaged = bytearray(data)
    if kind == 'zero':
        damaged[offset:offset + size] = bytes(len(damaged[offset:offset + size]))
    elif kind == 'flip':
        damaged[offset] ^= 0xFF
    else:
        raise ValueError(f'unknown damage {kind!r}')
    return bytes(damaged)


def read_bag(path: Path) -> dict[str, list[tuple[int, object]]]:
    """Every message of a bag by topic: (log time, message)."""
    out: dict[str, list[tuple[int, object]]] = {}
    with Reader(path) as reader:
        for connection, log_time, raw in reader.messages():
            out.setdefault(connection.topic, []).append(
                (log_time, STORE.deserialize_cdr(raw, connection.msgtype)))
    return out


def stamp_of(message) -> int:
    return stamp_ns(message.header.stamp)


def output_values(msg):
    """Return the numbers of an output message: positions and efforts, a pose, a wrench."""
    if hasattr(msg, 'effort'):
        return np.concatenate((msg.position, msg.effort))
    if hasattr(msg, 'pose'):
        p, q = msg.pose.position, msg.pose.orientation
        return [p.x, p.y, p.z, q.x, q.y, q.z, q.w]
    f, t = msg.wrench.force, msg.wrench.torque
    return [f.x, f.y, f.z, t.x, t.y, t.z]
