"""
ROS 2 bags through ``rosbags``: the Jazzy typestore, the input reader and the output writer.

No ROS import: the replay tool runs without a sourced ROS. Messages are built with
the typestore's classes through the same
:class:`~rps_force_monitor.monitoring.messages.MessageTypes` the live node fills with
rclpy's.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
import contextlib
import dataclasses
from functools import lru_cache
from pathlib import Path
import shutil
import sqlite3
import struct
from typing import Any
import zlib

import apsw
import numpy as np
import numpy.typing as npt
from rosbags.rosbag2 import (
    CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer)
from rosbags.rosbag2.errors import ReaderError, WriterError
from rosbags.serde import SerdeError
from rosbags.typesys import get_typestore, Stores

from rps_force_monitor.bag.mcap_codecs import (
    compress_in_background, COMPRESSIONS, COMPRESSORS, DECOMPRESSORS, ZstdError)
from rps_force_monitor.bag.salvage import (
    MAGIC as _MCAP_MAGIC, salvaged_reader, SalvagedMcap, SalvagedSqlite)
from rps_force_monitor.errors import RpsForceMonitorError
from rps_force_monitor.monitoring.messages import (
    EFFORT_TOPICS, LOAD_TOPICS, MessageTypes, OUTPUT_TOPICS, TF_TOPIC)

__all__ = ['absolute_namespace', 'add_mcap_crcs', 'BagError', 'chunk_compression',
           'close_writer', 'COMPRESSIONS', 'EFFORT_TYPES', 'InputBag', 'open_writer',
           'OutputBag', 'OUTPUT_TYPES', 'REPLAY_TYPES', 'STORAGES', 'UNREADABLE', 'deserialise',
           'message_types', 'output_topic', 'serialise', 'storage_of', 'typestore']

JOINT_STATE = 'sensor_msgs/msg/JointState'
WRENCH_STAMPED = 'geometry_msgs/msg/WrenchStamped'
OUTPUT_TYPES = {topic: (JOINT_STATE if topic == 'actuator_forces' else
                        'geometry_msgs/msg/PoseStamped' if topic == 'platform_pose' else
                        WRENCH_STAMPED) for topic in OUTPUT_TOPICS}
OUTPUT_TYPES['diagnostics'] = 'diagnostic_msgs/msg/DiagnosticArray'
OUTPUT_TYPES.update({LOAD_TOPICS[0]: 'std_msgs/msg/Bool', LOAD_TOPICS[1]: 'std_msgs/msg/Float64'})
# OUTPUT_TYPES is what the live node always publishes (and rps-bag-record records); the
# replay writes besides the transforms ('tf', the absolute /tf) and, with
# publish_markers, the markers.
REPLAY_TYPES = {**OUTPUT_TYPES, 'tf': 'tf2_msgs/msg/TFMessage',
                'reaction_markers': 'visualization_msgs/msg/MarkerArray'}
# The estimate from the efforts (wrench_source: efforts; effort_residual alone with the
# sensor's cross-check): the node publishes them, the replay and the recorder add them.
EFFORT_TYPES = dict(zip(EFFORT_TOPICS, (WRENCH_STAMPED, JOINT_STATE, 'std_msgs/msg/Bool')))
STORAGES = {'sqlite3': StoragePlugin.SQLITE3, 'mcap': StoragePlugin.MCAP}


def absolute_namespace(namespace: str) -> str:
    """Return a namespace as ROS resolves a node's: ``robot1`` and ``/robot1/`` are ``/robot1``."""
    return '/' + namespace.strip('/')


def output_topic(topic: str, namespace: str = '') -> str:
    """Return the full name of an output topic: /diagnostics and /tf are global, the rest not."""
    if topic == 'diagnostics':
        return '/diagnostics'
    if topic == 'tf':
        return TF_TOPIC
    return f'{absolute_namespace(namespace).rstrip("/")}/{topic}'


class BagError(RpsForceMonitorError):
    """A bag that cannot be read or written as asked."""


@lru_cache(maxsize=1)
def typestore() -> Any:
    """Load the ROS 2 Jazzy typestore once (named explicitly: the bags are Jazzy's)."""
    return get_typestore(Stores.ROS2_JAZZY)


def serialise(message: Any) -> bytes:
    """Serialise a message of the typestore to CDR: what the templates are built from."""
    return bytes(typestore().serialize_cdr(message, message.__msgtype__))


def deserialise(data: bytes, msg_type: Any) -> Any:
    """Deserialise CDR bytes as ``msg_type``, a class of the typestore."""
    return typestore().deserialize_cdr(data, msg_type.__msgtype__)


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
        floats=lambda values: np.asarray(values, dtype=np.float64), level=int,
        TransformStamped=t['geometry_msgs/msg/TransformStamped'],
        Transform=t['geometry_msgs/msg/Transform'], TFMessage=t['tf2_msgs/msg/TFMessage'],
        Bool=t['std_msgs/msg/Bool'], Float64=t['std_msgs/msg/Float64'], Marker=_marker,
        MarkerArray=t['visualization_msgs/msg/MarkerArray'], ColorRGBA=t['std_msgs/msg/ColorRGBA'])


def _marker(**fields: Any) -> Any:
    """Build a visualization_msgs/Marker of the typestore, the fields not given as ROS's."""
    t = typestore().types
    empty = np.zeros(0, dtype=np.uint8)
    defaults = {
        'lifetime': t['builtin_interfaces/msg/Duration'](sec=0, nanosec=0),
        'frame_locked': False, 'colors': [], 'texture_resource': '', 'uv_coordinates': [],
        'text': '', 'mesh_resource': '', 'mesh_use_embedded_materials': False,
        'texture': t['sensor_msgs/msg/CompressedImage'](header=fields['header'], format='',
                                                        data=empty),
        'mesh_file': t['visualization_msgs/msg/MeshFile'](filename='', data=empty)}
    return t['visualization_msgs/msg/Marker'](**{**defaults, **fields})


# What rosbags 0.11 raises on a damaged storage file besides its own ReaderError and
# SerdeError, each seen by fuzzing (tests/test_replay_fuzz.py; some 20,000 truncated, zeroed
# and flipped cases of sqlite3 and mcap bags by hand): its sqlite3 reader is apsw, which
# raises apsw.Error (CorruptError, SQLError); its mcap reader hands lengths and offsets of
# garbage to struct (struct.error) and to read() and seek() (OverflowError past ssize_t,
# MemoryError for a length beyond memory); a NULL blob reaches the CDR decoder as None
# (TypeError); text of garbage fails to decode (UnicodeDecodeError, a ValueError), and a
# name of garbage is looked up (KeyError), an index of garbage too (IndexError); a
# compressed mcap chunk of garbage fails in lz4 (RuntimeError) or zstd (ZstdError).
# OSError: a disk that cannot be read. The try blocks hold only rosbags calls, so none of
# these can hide a defect of this package; rps-bag-play reads through the same list.
UNREADABLE = (ReaderError, SerdeError, apsw.Error, struct.error, OverflowError, MemoryError,
              TypeError, ValueError, KeyError, IndexError, RuntimeError, ZstdError, OSError)


def _reason(err: BaseException) -> str:
    """Return an error's text on one line (YAML errors span several); its type if it has none."""
    return ' '.join(str(err).split()) or type(err).__name__  # MemoryError() says nothing


@dataclasses.dataclass
class InputBag:
    """
    The joint_states and platform_wrench messages of a bag, in the bag's order, checked.

    Opening checks that the joint_states topic is there with messages, and the platform
    wrench topic too unless ``wrench_required`` is false (then :attr:`wrench_missing`
    says what is missing: ``'topic'`` or ``'messages'``), each of its expected type.
    Reading checks every message against what the bag's metadata promises, which
    catches much damage the storage cannot see: its log time within the bag's span, and
    the count of every topic, so that no cycle is ever silently lost.
    """

    path: Path
    joint_topic: str
    wrench_topic: str
    wrench_required: bool = True
    storage: str = 'sqlite3'
    message_count: int = 0
    wrench_missing: str = ''
    # Set when the bag was unfinished (its recorder died) and its intact part was read:
    # how it ended and how much was read, for the WARNING line.
    salvaged: str = ''
    _salvage_note: str = ''
    _reader: Any = None
    _connections: list[Any] = dataclasses.field(default_factory=list)

    def __enter__(self) -> InputBag:
        if not self.path.exists():
            raise BagError(f'input bag {str(self.path)!r} does not exist')
        if self.path.is_dir() and not (self.path / 'metadata.yaml').is_file():
            raise BagError(f'input bag {str(self.path)!r} is a folder without the '
                           'metadata.yaml of a ROS 2 bag')
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except UNREADABLE as err:
            self._reader = self._salvaged(err)
        try:
            self._check_topics()
        except BaseException:
            self.__exit__()
            raise
        return self

    def _salvaged(self, err: BaseException) -> SalvagedMcap | SalvagedSqlite:
        """Return the intact part of an unfinished bag rosbags refused, or raise its error."""
        reader = salvaged_reader(self.path)
        if reader is None:
            raise BagError(f'input bag {str(self.path)!r} cannot be read: {_reason(err)}') \
                from err
        self._salvage_note = reader.note
        return reader

    def _check_topics(self) -> None:
        self.storage = storage_of(self.path)
        found: dict[str, list[Any]] = {}
        for connection in self._reader.connections:
            found.setdefault(connection.topic, []).append(connection)
        topics = ', '.join(sorted(found)) or 'none'
        joints = self._topic(found, self.joint_topic, JOINT_STATE, '--joint-states-topic',
                             "the joint states' topic")
        if not joints:
            raise BagError(f'input bag {str(self.path)!r} has no {self.joint_topic} topic '
                           f'(topics: {topics}); --joint-states-topic names another')
        wrenches = self._topic(found, self.wrench_topic, WRENCH_STAMPED,
                               '--platform-wrench-topic', "the platform wrench's topic")
        if not any(c.msgcount for c in joints):
            raise BagError(f'input bag {str(self.path)!r} has no {self.joint_topic} messages')
        if not any(c.msgcount for c in wrenches):
            if self.wrench_required:
                what = 'messages' if wrenches else f'topic (topics: {topics})'
                raise BagError(
                    f'input bag {str(self.path)!r} has no {self.wrench_topic} {what}; '
                    '--platform-wrench-topic names another, or platform_wrench_required: '
                    'false solves with gravity alone')
            self.wrench_missing = 'messages' if wrenches else 'topic'
        # The two topics differ: the same name cannot be of both types.
        self._connections = joints + wrenches
        self.message_count = sum(c.msgcount for c in self._connections)

    def _topic(self, found: dict[str, list[Any]], topic: str, msgtype: str, option: str,
               what: str) -> list[Any]:
        connections = found.get(topic, [])
        carried = sorted({c.msgtype for c in connections} - {msgtype})
        if carried:
            raise BagError(f'{topic} in {str(self.path)!r} carries {", ".join(carried)}, '
                           f'expected {msgtype} ({option} names {what})')
        return connections

    def __exit__(self, *exc: object) -> None:
        reader, self._reader = self._reader, None
        if reader is not None and reader.is_open:
            with contextlib.suppress(*UNREADABLE):  # closing: the first error was reported
                reader.close()

    @property
    def start_ns(self) -> int:
        """Return the bag's start: the log time of its first message, ns."""
        return int(self._reader.start_time)

    @property
    def joint_count(self) -> int:
        """Return how many joint_states messages the bag's metadata lists."""
        return sum(c.msgcount for c in self._connections if c.topic == self.joint_topic)

    def chunks(self, size: int) -> Iterator[RawChunk]:
        """
        Yield the messages in the bag's order, raw, ``size`` at a time; raise BagError if damaged.

        Reading checks every message against what the bag's metadata promises (its log
        time within the bag's span, every topic's count); the raw bytes are decoded by
        the caller, a chunk at a time.
        """
        start, end = self._reader.start_time, self._reader.end_time
        stream = self._reader.messages(self._connections)
        counts: Counter[int] = Counter()
        joints = {c.id for c in self._connections if c.topic == self.joint_topic}
        done, last = False, start
        while not done:
            is_joint: list[bool] = []
            times: list[int] = []
            raws: list[bytes] = []
            try:
                for connection, timestamp, raw in stream:
                    if not start <= timestamp < end:
                        raise BagError(
                            f'input bag {str(self.path)!r} is corrupt: a {connection.topic} '
                            f'message logged at {timestamp} ns, outside the span of the bag '
                            f'[{start}, {end}) ns')
                    counts[connection.id] += 1
                    last = timestamp
                    is_joint.append(connection.id in joints)
                    times.append(timestamp)
                    raws.append(raw)
                    if len(raws) >= size:
                        break
                else:
                    done = True
            except UNREADABLE as err:
                raise BagError(f'input bag {str(self.path)!r} is corrupt: {_reason(err)}') \
                    from err
            if raws:
                flags = np.array(is_joint, dtype=bool)
                yield RawChunk(flags, np.array(times, dtype=np.int64),
                               [r for r, j in zip(raws, is_joint) if j],
                               [r for r, j in zip(raws, is_joint) if not j])
        if self._salvage_note:
            read = sum(counts.values())
            self.salvaged = (f'input bag {str(self.path)!r} is unfinished '
                             f'({self._salvage_note}): read its intact part, {read} messages '
                             f'of the topics replayed, {(last - start) * 1e-9:.3f} s of the bag')
            return
        for connection in self._connections:
            if counts[connection.id] != connection.msgcount:
                raise BagError(f'input bag {str(self.path)!r} is corrupt: its metadata lists '
                               f'{connection.msgcount} {connection.topic} messages, its storage '
                               f'gave {counts[connection.id]}')


@dataclasses.dataclass(frozen=True)
class RawChunk:
    """Consecutive messages of a bag, raw: which are joint_states, their log times, the bytes."""

    is_joint: npt.NDArray[np.bool_]  # (N,) in the bag's order; the others are wrenches
    log_times: npt.NDArray[np.int64]  # (N,) ns
    joint_states: list[bytes]  # the joint_states' CDR, in order
    wrenches: list[bytes]  # the platform wrenches' CDR, in order


def storage_of(path: Path) -> str:
    """Return the storage of a bag: a directory's files, or a storage file, say which."""
    suffixes = {p.suffix for p in path.iterdir()} if path.is_dir() else {path.suffix}
    return 'mcap' if '.mcap' in suffixes else 'sqlite3'


def chunk_compression(storage: str, compression: str | None) -> str:
    """
    Return an output bag's chunk compression, one of :data:`COMPRESSIONS`.

    None gives the default: ``zstd`` for an mcap, as ``ros2 bag record`` and Foxglove
    write theirs, and ``none`` for sqlite3, which has no chunks: rosbag2 compresses a
    sqlite3 bag only file by file or message by message, which few readers take, so a
    compression asked for it is refused.
    """
    if compression is None:
        return 'zstd' if storage == 'mcap' else 'none'
    if compression not in COMPRESSIONS:
        raise BagError(f'compression {compression!r}: expected one of {", ".join(COMPRESSIONS)}')
    if storage != 'mcap' and compression != 'none':
        raise BagError(f'compression {compression}: a {storage} bag has no chunks to compress '
                       '(rosbag2 compresses those only file by file or message by message); '
                       'write mcap (--storage mcap) or choose --compression none')
    return compression


def open_writer(path: Path, storage: str, compression: str) -> Writer:
    """Open rosbags' writer of a new bag at ``path`` with chunks compressed as given."""
    try:
        writer = Writer(path, version=Writer.VERSION_LATEST, storage_plugin=STORAGES[storage])
        if compression != 'none':
            writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        writer.open()
    except (WriterError, OSError, sqlite3.Error) as err:
        raise BagError(f'bag {str(path)!r} cannot be written: {err}') from err
    if compression != 'none':
        # rosbags' mcap writer compresses its chunks with zstd only: its codec, two
        # attributes of rosbags 0.11's McapWriter, is set here.
        chunks = writer.storage
        chunks.compression = compression  # type: ignore[union-attr]
        compress_in_background(chunks, COMPRESSORS[compression])
    return writer


def close_writer(writer: Writer, path: Path, storage: str) -> None:
    """Close an :func:`open_writer` bag at ``path``: its metadata, and an mcap's CRCs."""
    writer.close()
    if storage == 'mcap':
        add_mcap_crcs(path / f'{path.name}.mcap')


class OutputBag:
    """
    A new bag with output topics; deleted again if writing fails.

    ``topics`` maps each topic (relative, as :func:`output_topic` takes it) to its
    message type, by default the node's (:data:`OUTPUT_TYPES`). An mcap's chunks (about
    1 MiB of records each) are compressed as :func:`chunk_compression` says, and it is
    closed with the CRCs rosbags leaves out (:func:`add_mcap_crcs`).
    """

    def __init__(self, path: Path, storage: str, namespace: str = '',
                 topics: dict[str, str] | None = None, compression: str | None = None) -> None:
        topics = OUTPUT_TYPES if topics is None else topics
        self.compression = chunk_compression(storage, compression)
        if path.exists():
            raise BagError(f'output bag {str(path)!r} exists already: not overwriting it')
        self.path = path
        self.storage = storage
        self._writer = open_writer(path, storage, self.compression)
        try:
            self._connections = {}
            store = typestore()
            for topic, msgtype in topics.items():
                self._connections[topic] = (self._writer.add_connection(
                    output_topic(topic, namespace), msgtype, typestore=store), msgtype)
        except (WriterError, OSError, sqlite3.Error) as err:
            self.abort()
            raise BagError(f'output bag {str(path)!r} cannot be written: {err}') from err
        except BaseException:
            self.abort()
            raise
        self.counts = dict.fromkeys(topics, 0)

    def write(self, topic: str, timestamp: int, message: Any) -> None:
        """Serialise a message of the topic's type and write it at ``timestamp`` (ns)."""
        self.write_raw(topic, timestamp, typestore().serialize_cdr(message,
                                                                   self._connections[topic][1]))

    def write_raw(self, topic: str, timestamp: int, data: bytes | memoryview) -> None:
        """Write a message already serialised (CDR, its encapsulation header first)."""
        connection, _ = self._connections[topic]
        try:
            self._writer.write(connection, timestamp, data)
        except (WriterError, OSError, sqlite3.Error, struct.error) as err:
            # struct.error: a stamp that does not fit its field (an mcap log time before
            # 1970, a header stamp past 2106): the input's numbers cannot be written back.
            raise BagError(f'output bag {str(self.path)!r} cannot be written: {topic} at '
                           f'{timestamp} ns: {err}') from err
        self.counts[topic] += 1

    def write_cycles(self, times: list[int],
                     columns: list[tuple[str, list[bytes | None]]]) -> None:
        """
        Write many cycles' messages, cycle by cycle in ``columns`` order; None: no message.

        ``columns`` are (topic, one message per cycle); each cycle's are logged at its
        time in ``times``, which never decrease. The messages go to rosbags' storage
        writer directly, and what ``Writer.write`` keeps for the metadata (the count
        per connection, the first and last log time) is kept here a chunk at a time:
        its checks (the bag open, the connection one of its own, no per-message
        compression) hold for every connection made here.
        """
        if not times:
            return
        writer = self._writer
        assert writer.storage is not None, 'the bag is open'
        store = writer.storage.write
        pairs = [(topic, self._connections[topic][0], data) for topic, data in columns]
        log_time, topic = 0, ''
        try:
            for j, log_time in enumerate(times):
                for topic, connection, data in pairs:
                    message = data[j]
                    if message is not None:
                        store(connection, log_time, message)
        except (WriterError, OSError, sqlite3.Error, struct.error) as err:
            raise BagError(f'output bag {str(self.path)!r} cannot be written: {topic} at '
                           f'{log_time} ns: {err}') from err
        writer.min_timestamp = min(writer.min_timestamp, times[0])
        writer.max_timestamp = max(writer.max_timestamp, times[-1])
        for topic, connection, data in pairs:
            written = len(data) - data.count(None)
            writer.counts[connection.id] += written
            self.counts[topic] += written

    def close(self) -> None:
        """Finish the bag: its index and metadata, and for an mcap its CRCs."""
        try:
            close_writer(self._writer, self.path, self.storage)
        except (WriterError, OSError, sqlite3.Error) as err:
            raise BagError(f'output bag {str(self.path)!r} cannot be written: {err}') from err

    def abort(self) -> None:
        """Close and delete a partial output, so no shorter bag is ever left behind."""
        with contextlib.suppress(WriterError, OSError, sqlite3.Error):
            self._writer.abort()
        shutil.rmtree(self.path, ignore_errors=True)


def add_mcap_crcs(path: Path) -> None:
    """
    Fill in the CRC32s of an mcap file that rosbags 0.11 writes as 0 ("none").

    rosbags' mcap writer has no option for them: each chunk's (of its uncompressed
    records, which a reader checks after it decodes the chunk), the data section's
    (in the Data End record) and the summary section's (in the Footer). Written in
    place: no offset moves. Read record by record, at most a chunk in memory: the file
    is never held whole (nor mapped, whose pages would count as the process's memory).
    """
    with path.open('r+b') as stream:
        running = zlib.crc32(stream.read(len(_MCAP_MAGIC)))
        offset = len(_MCAP_MAGIC)
        while True:  # the data section, record by record, up to its Data End record
            stream.seek(offset)
            head = stream.read(9)
            opcode, (length,) = head[0], struct.unpack_from('<Q', head, 1)
            body = offset + 9
            if opcode == 0x0F:  # Data End: the CRC of everything before it
                stream.seek(body)
                stream.write(struct.pack('<I', running))
                break
            record = bytearray(stream.read(length))
            if opcode == 0x06:  # Chunk: start, end, size (uint64), CRC (uint32), compression
                (size,) = struct.unpack_from('<I', record, 28)
                compression = bytes(record[32:32 + size])
                (records,) = struct.unpack_from('<Q', record, 32 + size)
                first = 40 + size
                data = memoryview(record)[first:first + records]
                records_crc = zlib.crc32(DECOMPRESSORS[compression.decode()](data)
                                         if compression else data)
                patch = struct.pack('<I', records_crc)
                record[24:28] = patch
                stream.seek(body + 24)
                stream.write(patch)
            running = zlib.crc32(record, zlib.crc32(head, running))
            offset = body + length
        # Footer (opcode, length, summary start, summary offset start, CRC), then the magic.
        end = stream.seek(0, 2)
        footer = end - len(_MCAP_MAGIC) - 29
        stream.seek(footer + 9)
        (summary,) = struct.unpack('<Q', stream.read(8))
        if summary:
            stream.seek(summary)
            crc = 0
            left = footer + 25 - summary
            while left > 0:
                block = stream.read(min(left, 1 << 20))
                crc = zlib.crc32(block, crc)
                left -= len(block)
            stream.seek(footer + 25)
            stream.write(struct.pack('<I', crc))
