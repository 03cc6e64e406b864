"""
ROS 2 bags through ``rosbags``: the Jazzy typestore, the input reader and the output writer.

No ROS import: the replay tool runs without a sourced ROS. Messages are built with
the typestore's classes through the same :class:`~rps_force_monitor.messages.MessageTypes`
the live node fills with rclpy's.
"""

from __future__ import annotations

from collections.abc import Iterator
import dataclasses
from functools import lru_cache
from pathlib import Path
import shutil
import sqlite3
from typing import Any

import numpy as np
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.errors import ReaderError, WriterError
from rosbags.typesys import get_typestore, Stores

from rps_force_monitor.errors import RpsForceMonitorError
from rps_force_monitor.monitoring.messages import MessageTypes, OUTPUT_TOPICS

__all__ = ['absolute_namespace', 'BagError', 'InputBag', 'OutputBag', 'OUTPUT_TYPES',
           'STORAGES', 'message_types', 'output_topic', 'typestore']

JOINT_STATE = 'sensor_msgs/msg/JointState'
WRENCH_STAMPED = 'geometry_msgs/msg/WrenchStamped'
OUTPUT_TYPES = {topic: (JOINT_STATE if topic == 'actuator_forces' else
                        'geometry_msgs/msg/PoseStamped' if topic == 'platform_pose' else
                        WRENCH_STAMPED) for topic in OUTPUT_TOPICS}
OUTPUT_TYPES['diagnostics'] = 'diagnostic_msgs/msg/DiagnosticArray'
STORAGES = {'sqlite3': StoragePlugin.SQLITE3, 'mcap': StoragePlugin.MCAP}


def absolute_namespace(namespace: str) -> str:
    """Return a namespace as ROS resolves a node's: ``robot1`` and ``/robot1/`` are ``/robot1``."""
    return '/' + namespace.strip('/')


def output_topic(topic: str, namespace: str = '') -> str:
    """Return the full name of an output topic: /diagnostics is global, the rest namespaced."""
    if topic == 'diagnostics':
        return '/diagnostics'
    return f'{absolute_namespace(namespace).rstrip("/")}/{topic}'


class BagError(RpsForceMonitorError):
    """A bag that cannot be read or written as asked."""


@lru_cache(maxsize=1)
def typestore() -> Any:
    """Load the ROS 2 Jazzy typestore once (named explicitly: the bags are Jazzy's)."""
    return get_typestore(Stores.ROS2_JAZZY)


@lru_cache(maxsize=1)
def message_types() -> MessageTypes:
    """Return the message constructors of the Jazzy typestore."""
    t = typestore().types
    return MessageTypes(
        Time=t['builtin_interfaces/msg/Time'], Header=t['std_msgs/msg/Header'],
        Vector3=t['geometry_msgs/msg/Vector3'], Wrench=t['geometry_msgs/msg/Wrench'],
        WrenchStamped=t[WRENCH_STAMPED], Point=t['geometry_msgs/msg/Point'],
        Quaternion=t['geometry_msgs/msg/Quaternion'], Pose=t['geometry_msgs/msg/Pose'],
        PoseStamped=t['geometry_msgs/msg/PoseStamped'], JointState=t[JOINT_STATE],
        DiagnosticArray=t['diagnostic_msgs/msg/DiagnosticArray'],
        DiagnosticStatus=t['diagnostic_msgs/msg/DiagnosticStatus'],
        KeyValue=t['diagnostic_msgs/msg/KeyValue'],
        floats=lambda values: np.asarray(values, dtype=np.float64), level=int)


@dataclasses.dataclass
class InputBag:
    """The joint_states and platform_wrench messages of a bag, in the bag's order."""

    path: Path
    joint_topic: str
    wrench_topic: str
    storage: str = 'sqlite3'
    message_count: int = 0
    _reader: Any = None
    _connections: list[Any] = dataclasses.field(default_factory=list)

    def __enter__(self) -> InputBag:
        if not self.path.exists():
            raise BagError(f'input bag {str(self.path)!r} does not exist')
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except (ReaderError, sqlite3.Error, OSError, ValueError, KeyError) as err:
            raise BagError(f'input bag {str(self.path)!r} cannot be read: {err}') from err
        self.storage = _storage_of(self.path)
        found = {c.topic: c for c in self._reader.connections}
        wanted = {self.joint_topic: JOINT_STATE, self.wrench_topic: WRENCH_STAMPED}
        if self.joint_topic not in found:
            topics = ', '.join(sorted(found)) or 'none'
            raise BagError(f'input bag {str(self.path)!r} has no {self.joint_topic} topic '
                           f'(topics: {topics}); --joint-states-topic names another')
        for topic, msgtype in wanted.items():
            connection = found.get(topic)
            if connection is not None and connection.msgtype != msgtype:
                raise BagError(f'{topic} in {str(self.path)!r} carries {connection.msgtype}, '
                               f'expected {msgtype}')
        self._connections = [found[t] for t in wanted if t in found]
        self.message_count = sum(c.msgcount for c in self._connections)
        if not any(c.msgcount for c in self._connections if c.topic == self.joint_topic):
            raise BagError(f'input bag {str(self.path)!r} has no {self.joint_topic} messages')
        return self

    def __exit__(self, *exc: object) -> None:
        if self._reader is not None:
            self._reader.close()

    def messages(self) -> Iterator[tuple[str, int, Any]]:
        """Yield (topic, log time ns, message) in the bag's order."""
        store = typestore()
        try:
            for connection, timestamp, raw in self._reader.messages(self._connections):
                yield connection.topic, timestamp, store.deserialize_cdr(raw, connection.msgtype)
        except (ReaderError, sqlite3.Error, OSError, ValueError, KeyError, IndexError) as err:
            raise BagError(f'input bag {str(self.path)!r} is corrupt: {err}') from err


def _storage_of(path: Path) -> str:
    """Return the storage of a bag: a directory's files, or a storage file, say which."""
    suffixes = {p.suffix for p in path.iterdir()} if path.is_dir() else {path.suffix}
    return 'mcap' if '.mcap' in suffixes else 'sqlite3'


class OutputBag:
    """A new bag with the node's output topics; deleted again if writing fails."""

    def __init__(self, path: Path, storage: str, namespace: str = '') -> None:
        if path.exists():
            raise BagError(f'output bag {str(path)!r} exists already: not overwriting it')
        self.path = path
        try:
            self._writer = Writer(path, version=Writer.VERSION_LATEST,
                                  storage_plugin=STORAGES[storage])
            self._writer.open()
        except (WriterError, OSError) as err:
            raise BagError(f'output bag {str(path)!r} cannot be written: {err}') from err
        self._connections = {}
        store = typestore()
        for topic, msgtype in OUTPUT_TYPES.items():
            self._connections[topic] = (self._writer.add_connection(
                output_topic(topic, namespace), msgtype, typestore=store), msgtype)
        self.counts = dict.fromkeys(OUTPUT_TYPES, 0)

    def write(self, topic: str, timestamp: int, message: Any) -> None:
        connection, msgtype = self._connections[topic]
        self._writer.write(connection, timestamp, typestore().serialize_cdr(message, msgtype))
        self.counts[topic] += 1

    def close(self) -> None:
        self._writer.close()

    def abort(self) -> None:
        """Close and delete a partial output, so no shorter bag is ever left behind."""
        try:
            self._writer.close()
        except (WriterError, OSError, sqlite3.Error):
            pass
        shutil.rmtree(self.path, ignore_errors=True)
