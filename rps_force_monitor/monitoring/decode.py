"""
The replay's inputs decoded in bulk from their CDR bytes, as NumPy arrays.

ROS-free: the deserialiser is a callable, ``deserialise(raw, msgtype)`` (rosbags'
``deserialize_cdr`` in the replay), and it stays the authority on what the bytes mean.
A chunk of one topic's messages is grouped by length into one byte matrix per length.
The first message of a group not yet explained is deserialised and its *layout*
learned: where its stamp and its float64 numbers lie in its bytes, as CDR lays them
out. The layout is proven by a probe, a copy of the message with distinct sentinels
in those places, which must deserialise to exactly those sentinels and the same
strings. Every row of the group whose other bytes (the encapsulation header, the
strings, the sequence counts, the padding: everything but the stamp and the numbers)
equal the learned message's then deserialises to the same strings and counts with its
own stamp and numbers, which are read out of the matrix's columns for all of those
rows at once. What is left is learned in turn.

A message that cannot be a template (big-endian CDR, a layout the probe refutes) is
deserialised alone and joins the run of its values; so is everything once a chunk has
taught :data:`LAYOUT_BUDGET` layouts, which bounds what comparing costs a chunk of
all different layouts to that many passes over it. Whatever ``deserialise`` raises for
a corrupt message propagates unchanged.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import dataclasses
import struct
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ['JOINT_STATE', 'JointStateRun', 'LAYOUT_BUDGET', 'WRENCH_STAMPED', 'WrenchRun',
           'decode_joint_states', 'decode_wrenches']

JOINT_STATE = 'sensor_msgs/msg/JointState'
WRENCH_STAMPED = 'geometry_msgs/msg/WrenchStamped'
# Layouts learned per call before the rest is deserialised message by message: a driver
# has one, and each costs a comparison with every message left.
LAYOUT_BUDGET = 16

Deserialise = Callable[[bytes, str], Any]
_Key = tuple[Any, ...]  # what a run's messages share: its strings and counts

_HEADER = 4  # the encapsulation header; CDR aligns relative to the byte after it
_CDR_LE = b'\x00\x01'
_STAMP = slice(_HEADER, _HEADER + 8)  # builtin_interfaces/Time: int32 sec, uint32 nanosec
_BILLION = 1_000_000_000
_TIME = struct.Struct('<iI')
# The probe's stamp: a negative sec (its sign must survive) and a nanosec, both distinct.
_PROBE_SEC = -0x3A5CE1F7
_PROBE_NANOSEC = 0x2F1D9B63


@dataclasses.dataclass(frozen=True, eq=False)
class JointStateRun:
    """
    The sensor_msgs/JointState messages of one layout in a chunk, field by field.

    ``index`` (m,) is where each was in the chunk, ascending; ``stamp_ns`` (m,) its
    header stamp (sec * 10**9 + nanosec); ``positions`` (m, P) and ``velocities``
    (m, V) its numbers, bit for bit. ``names`` and ``frame_id`` are every one's. P and
    V are whatever the messages carried (V is 0 without velocities, and either may
    differ from the count of names); ``efforts`` (m, E) likewise (``wrench_source:
    efforts`` reads them; read always, so that their bytes never split a layout).
    """

    index: npt.NDArray[np.intp]
    stamp_ns: npt.NDArray[np.int64]
    frame_id: str
    names: tuple[str, ...]
    positions: npt.NDArray[np.float64]
    velocities: npt.NDArray[np.float64]
    efforts: npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True, eq=False)
class WrenchRun:
    """
    The geometry_msgs/WrenchStamped messages of one frame id in a chunk.

    ``index`` (m,) is where each was in the chunk, ascending; ``stamp_ns`` (m,) its
    header stamp; ``values`` (m, 6) its force x, y, z then torque x, y, z, bit for bit.
    """

    index: npt.NDArray[np.intp]
    stamp_ns: npt.NDArray[np.int64]
    frame_id: str
    values: npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class _Shape:
    """Where a message's values say its numbers lie, and where its last field ends."""

    regions: tuple[tuple[int, int], ...]  # (body offset, count) of every float64 field
    end: int  # body offset past the last field


@dataclasses.dataclass(frozen=True)
class _Layout:
    """A learned message: the bytes its layout's messages share, and where their numbers are."""

    key: _Key
    mask: npt.NDArray[np.uint64]  # per 8-byte word, the bits compared: all but stamp and numbers
    words: npt.NDArray[np.uint64]  # the learned message's words, masked
    read: tuple[tuple[int, int], ...]  # (first byte, count) of each array a run keeps


@dataclasses.dataclass(frozen=True)
class _Kind:
    """One input type: how its values lay its bytes out, and what a run keeps of them."""

    msgtype: str
    shape: Callable[[Any], _Shape]
    key: Callable[[Any], _Key]  # the run a message belongs to
    numbers: Callable[[Any], list[Sequence[float]]]  # every float64 field, in order
    read: tuple[int, ...]  # the fields of ``numbers`` a run keeps
    probe: Callable[[Any], _Key]  # what besides the numbers a probe must give back


def _align(pos: int, size: int) -> int:
    return pos + (-pos) % size


def _string(pos: int, value: str) -> int:
    """Return where a CDR string at ``pos`` ends: uint32 length with its NUL, bytes, NUL."""
    return _align(pos, 4) + 4 + len(value.encode()) + 1


def _floats(pos: int, count: int, regions: list[tuple[int, int]]) -> int:
    """Place a float64[] at ``pos``: its count, then (only if any) 8-aligned numbers."""
    pos = _align(pos, 4) + 4
    if count:
        pos = _align(pos, 8)
    regions.append((pos, count))
    return pos + 8 * count


def _joint_state_shape(msg: Any) -> _Shape:
    regions: list[tuple[int, int]] = []
    pos = _string(8, msg.header.frame_id)
    pos = _align(pos, 4) + 4
    for name in msg.name:
        pos = _string(pos, name)
    for values in (msg.position, msg.velocity, msg.effort):
        pos = _floats(pos, len(values), regions)
    return _Shape(tuple(regions), pos)


def _wrench_shape(msg: Any) -> _Shape:
    # Wrench is two Vector3s of three float64s each: six consecutive 8-aligned numbers.
    pos = _align(_string(8, msg.header.frame_id), 8)
    return _Shape(((pos, 6),), pos + 48)


def _joint_state_key(msg: Any) -> _Key:
    return (msg.header.frame_id, tuple(msg.name), len(msg.position), len(msg.velocity),
            len(msg.effort))


_JOINT_STATE = _Kind(
    JOINT_STATE, _joint_state_shape, _joint_state_key,
    lambda msg: [msg.position, msg.velocity, msg.effort],
    (0, 1, 2), _joint_state_key)
_WRENCH = _Kind(
    WRENCH_STAMPED, _wrench_shape, lambda msg: (msg.header.frame_id,),
    lambda msg: [[msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z,
                  msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z]],
    (0,), lambda msg: (msg.header.frame_id,))


def _sentinels(count: int) -> npt.NDArray[np.float64]:
    """Return ``count`` distinct finite float64s whose bytes nothing else in a message has."""
    mantissas = (np.arange(1, count + 1, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15)
                 >> np.uint64(12)) & np.uint64((1 << 52) - 1)
    return (mantissas | np.uint64(0x4000_0000_0000_0000)).view(np.float64)


def _learn(kind: _Kind, raw: bytes, msg: Any, deserialise: Deserialise) -> _Layout | None:
    """Return the layout of a deserialised message, or None if its bytes cannot be a template."""
    if bytes(raw[:2]) != _CDR_LE:
        return None
    shape = kind.shape(msg)
    if _HEADER + shape.end > len(raw):
        return None
    # The probe: the message with sentinels in its stamp and its numbers, which must
    # deserialise to exactly those, and to the same strings and counts.
    probe = bytearray(raw)
    probe[_STAMP] = _TIME.pack(_PROBE_SEC, _PROBE_NANOSEC)
    sentinels = _sentinels(sum(count for _, count in shape.regions))
    placed, used = [], 0
    for offset, count in shape.regions:
        placed.append(sentinels[used:used + count])
        used += count
        probe[_HEADER + offset:_HEADER + offset + 8 * count] = placed[-1].tobytes()
    try:
        back = deserialise(bytes(probe), kind.msgtype)
    except Exception:  # noqa: B902 (our probe, not the bag's bytes: a misread layout)
        return None
    numbers = kind.numbers(back)
    if (int(back.header.stamp.sec), int(back.header.stamp.nanosec)) != (
            _PROBE_SEC, _PROBE_NANOSEC) or kind.probe(back) != kind.probe(msg) \
            or len(numbers) != len(placed) or any(
                np.asarray(got, dtype=np.float64).tobytes() != want.tobytes()
                for got, want in zip(numbers, placed)):
        return None
    # Compared: every byte but the stamp's and the numbers', the padding among them;
    # in 8-byte words of the message padded with zeros, as _decode stacks them.
    octets = np.zeros(_padded(len(raw)), dtype=np.uint8)
    octets[:len(raw)] = np.frombuffer(raw, dtype=np.uint8)
    mask = np.zeros_like(octets)
    mask[:len(raw)] = 0xFF
    mask[_STAMP] = 0
    for offset, count in shape.regions:
        mask[_HEADER + offset:_HEADER + offset + 8 * count] = 0
    words = mask.view('<u8')
    read = tuple((_HEADER + shape.regions[k][0], shape.regions[k][1]) for k in kind.read)
    return _Layout(kind.key(msg), words, octets.view('<u8') & words, read)


def _padded(size: int) -> int:
    return size + (-size) % 8


_Piece = tuple[npt.NDArray[np.intp], npt.NDArray[np.int64],
               tuple[npt.NDArray[np.float64], ...]]


def _stamps(octets: npt.NDArray[np.uint8]) -> npt.NDArray[np.int64]:
    """Return the stamps (ns) of rows of a byte matrix from their 8 stamp bytes."""
    pairs = np.ascontiguousarray(octets).view('<i4')
    stamps: npt.NDArray[np.int64] = (pairs[:, 0].astype(np.int64) * _BILLION
                                     + pairs[:, 1].view('<u4'))
    return stamps


class _Alone:
    """The messages of a chunk decoded one by one by the deserialiser, gathered by run."""

    def __init__(self, kind: _Kind) -> None:
        self.kind = kind
        self.runs: dict[_Key, tuple[list[int], list[int], list[list[Any]]]] = {}

    def add(self, index: int, msg: Any) -> None:
        kind, stamp = self.kind, msg.header.stamp
        indices, stamps, arrays = self.runs.setdefault(
            kind.key(msg), ([], [], [[] for _ in kind.read]))
        indices.append(index)
        stamps.append(int(stamp.sec) * _BILLION + int(stamp.nanosec))
        numbers = kind.numbers(msg)
        for column, k in zip(arrays, kind.read):
            column.append(numbers[k])

    def pieces(self) -> list[tuple[_Key, _Piece]]:
        """Return one piece per run, its arrays stacked once (its key fixes their lengths)."""
        return [(key, (np.array(indices, dtype=np.intp), np.array(stamps, dtype=np.int64),
                       tuple(np.array(column, dtype=np.float64).reshape(len(indices), -1)
                             for column in arrays)))
                for key, (indices, stamps, arrays) in self.runs.items()]


def _decode(kind: _Kind, raws: Sequence[bytes],
            deserialise: Deserialise) -> list[tuple[_Key, _Piece]]:
    """Return the (run key, piece) of every set of ``raws`` that decodes alike."""
    count = len(raws)
    out: list[tuple[_Key, _Piece]] = []
    if not count:
        return out
    sizes = np.fromiter(map(len, raws), dtype=np.intp, count=count)
    if sizes.min() == sizes.max():  # a driver's: one length, so one group in chunk order
        groups = [np.arange(count)]
    else:
        order = np.argsort(sizes, kind='stable')
        groups = np.split(order, np.flatnonzero(np.diff(sizes[order])) + 1)
    budget = LAYOUT_BUDGET
    alone = _Alone(kind)
    for group in groups:
        # The group's messages as rows of 8-byte words, each padded with zeros.
        size = int(sizes[group[0]])
        padding = bytes(_padded(size) - size)
        chosen = raws if len(group) == count else [raws[i] for i in group.tolist()]
        words = np.frombuffer(padding.join(chosen) + padding,
                              dtype='<u8').reshape(len(group), -1)
        pending = np.arange(len(group))
        while pending.size:
            first = int(group[pending[0]])
            msg = deserialise(raws[first], kind.msgtype)
            layout = _learn(kind, raws[first], msg, deserialise) if budget else None
            if layout is None:
                alone.add(first, msg)
                pending = pending[1:]
                continue
            budget -= 1
            rows = words if pending.size == len(group) else words[pending]
            match = ((rows & layout.mask) == layout.words).all(axis=1)
            if not match.all():
                rows = rows[match]
            octets = rows.view(np.uint8)
            arrays = tuple(np.ascontiguousarray(octets[:, at:at + 8 * n]).view('<f8')
                           if n else np.empty((len(rows), 0)) for at, n in layout.read)
            out.append((layout.key, (group[pending[match]], _stamps(octets[:, _STAMP]), arrays)))
            pending = pending[~match]
    return out + alone.pieces()


def _runs(pieces: list[tuple[_Key, _Piece]]) -> list[tuple[_Key, _Piece]]:
    """Join the pieces of each run, its messages in chunk order; runs by their first message."""
    grouped: dict[_Key, list[_Piece]] = {}
    for key, piece in pieces:
        grouped.setdefault(key, []).append(piece)
    runs = []
    for key, parts in grouped.items():
        index = np.concatenate([p[0] for p in parts])
        order = np.argsort(index, kind='stable')
        stamps = np.concatenate([p[1] for p in parts])[order]
        arrays = tuple(np.concatenate(columns)[order] for columns in zip(*(p[2] for p in parts)))
        runs.append((key, (index[order], stamps, arrays)))
    runs.sort(key=lambda run: int(run[1][0][0]))
    return runs


def decode_joint_states(raws: Sequence[bytes],
                        deserialise: Deserialise) -> list[JointStateRun]:
    """
    Decode a chunk of sensor_msgs/JointState CDR messages into runs of one layout each.

    ``raws`` are the messages' bytes, each with its encapsulation header, as a bag
    stores them; ``deserialise(raw, msgtype)`` is the reference deserialiser. Every
    message is in exactly one run, with the stamp, names and numbers ``deserialise``
    gives it; the runs are in the order of their first messages. What ``deserialise``
    raises for a corrupt message propagates.
    """
    runs = []
    for (frame_id, names, *_), (index, stamps, (positions, velocities, efforts)) in _runs(
            _decode(_JOINT_STATE, raws, deserialise)):
        runs.append(JointStateRun(index, stamps, frame_id, names, positions, velocities,
                                  efforts))
    return runs


def decode_wrenches(raws: Sequence[bytes], deserialise: Deserialise) -> list[WrenchRun]:
    """
    Decode a chunk of geometry_msgs/WrenchStamped CDR messages into runs of one frame id each.

    As :func:`decode_joint_states`: every message in exactly one run, with the stamp,
    the frame id and the six numbers ``deserialise`` gives it, runs in the order of
    their first messages.
    """
    return [WrenchRun(index, stamps, str(frame_id), values)
            for (frame_id,), (index, stamps, (values,)) in _runs(
                _decode(_WRENCH, raws, deserialise))]
