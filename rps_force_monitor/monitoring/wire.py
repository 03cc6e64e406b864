"""
The outputs of a solved cycle as serialised CDR, written into templates (docs/interfaces.md).

ROS-free: the serialiser and the deserialiser are callables (rclpy's
``serialize_message`` and ``deserialize_message`` in the node; rosbags' CDR functions
can be given as well), and the messages are built by
:func:`~rps_force_monitor.monitoring.messages.output_messages`, the same function
that builds the message objects, so the layout and the content of the bytes cannot
drift from them.

At construction, for each layout of each output (``actuator_forces`` with and without
echoed velocities, each reaction, ``platform_pose``), a reference cycle whose every
number is a distinct sentinel is laid out and serialised, and the byte offset of each
sentinel is found (exactly once, else :class:`TemplateError`). The serialised
reference is walked field by field as CDR lays it out, so that its alignment padding,
which serialisers leave as their buffer held it, can be zeroed and anything past its
last field cut off: that is the template, and the offsets are where each cycle's
numbers go. The templates are then checked with a second cycle of ordinary values:
their bytes must equal the serialiser's for that cycle's message objects, padding
aside, and deserialise back to the same fields. Each cycle then copies its numbers
into a preallocated buffer holding every template back to back, in one gather, and
cuts the bytes of the topics asked for out of it. A chunk of cycles (the replay's) is
written from the same templates at once: a row per cycle holding the wanted ones, its
numbers copied in by column blocks, each message cut out of its row as bytes.
"""

from __future__ import annotations

import array
from collections.abc import Callable, Sequence
import dataclasses
import struct
from typing import Any

import numpy as np
import numpy.typing as npt

from rps_force_monitor.core import results
from rps_force_monitor.core.compiled import kernel
from rps_force_monitor.core.results import Solution
from rps_force_monitor.errors import RpsForceMonitorError
from rps_force_monitor.monitoring.frames import FrameTransform
from rps_force_monitor.monitoring.messages import (
    cycle_outputs, effort_messages, load_messages, MessageTypes, output_messages, OUTPUT_TOPICS,
    tf_message)
from rps_force_monitor.monitoring.records import Solved

__all__ = ['ALL_OUTPUTS', 'EffortWire', 'FillPlan', 'LoadWire', 'OutputWire', 'TemplateError',
           'TfWire', 'fill_words', 'writable']

ALL_OUTPUTS = (1 << len(OUTPUT_TOPICS)) - 1  # a ``wanted`` mask: bit i is OUTPUT_TOPICS[i]

# Where each number of a cycle sits in the per-cycle source vector (one 8-byte word each).
# Word 0 is the stamp: builtin_interfaces/Time's sec (int32) then nanosec (uint32), which
# CDR writes as one 8-aligned word at the start of every message body.
_STAMP = 0
_FIELDS: tuple[tuple[str, int, tuple[int, ...]], ...] = (
    ('positions', 1, (3,)), ('velocities', 4, (3,)), ('actuator_forces', 7, (3,)),
    ('spherical', 10, (3, 3)), ('prismatic', 19, (3, 6)), ('revolute', 37, (3, 6)),
    ('position', 55, (3,)), ('orientation_xyzw', 58, (4,)))
_WORDS = 62
# The actuator forces to the orientation, as the kernel's row (core.results) lays them out.
_ROW_NUMBERS = slice(results.ACTUATOR.start, results.ORIENTATION.stop)
_NUMBERS = slice(7, _WORDS)
_NUMBERS_START, _ROW_START = _NUMBERS.start, _ROW_NUMBERS.start  # for fill_words
_ROW_SLICES = {'actuator_forces': results.ACTUATOR, 'spherical': results.SPHERICAL,
               'prismatic': results.PRISMATIC, 'revolute': results.REVOLUTE,
               'position': results.POSITION, 'orientation_xyzw': results.ORIENTATION}
assert all(start - _NUMBERS.start == _ROW_SLICES[name].start
           for name, start, _ in _FIELDS[2:]), 'the source vector must follow the row'
_VELOCITIES = range(4, 7)

_CDR_LE = b'\x00\x01\x00\x00'  # the encapsulation header of little-endian plain CDR
_HEADER = len(_CDR_LE)
_BILLION = 1_000_000_000
_INT32 = 1 << 31
_TIME = struct.Struct('<iI')  # builtin_interfaces/Time: sec, nanosec

# The reference cycle's stamp: distinct bytes, a valid int32 sec and nanosec < 10**9.
_STAMP_SEC = 0x3A5CE1F7
_STAMP_NANOSEC = 0x2F1D9B63
# A second cycle, of ordinary values, checks the templates.
_CHECK_STAMP_NS = 1_718_000_000 * _BILLION + 123_456_789
_CHECK_SEED = 20240607


def _sentinels(count: int = _WORDS) -> npt.NDArray[np.float64]:
    """
    Return one sentinel per source word (word 0, the stamp's, unused); ``count`` of them.

    Finite float64s of one binade whose 52 mantissa bits are a multiplicative hash of
    the word's index, so that no two share a byte pattern with each other or with what
    else a message holds (lengths, ASCII names, zeros).
    """
    mantissas = [((k * 0x9E3779B97F4A7C15) >> 12) & ((1 << 52) - 1) for k in range(count)]
    bits = np.array([0x4000_0000_0000_0000 | m for m in mantissas], dtype='<u8')
    return bits.view('<f8')


def _word_names() -> list[str]:
    names = ['stamp']
    for field, _, shape in _FIELDS:
        names += [f'{field}[{", ".join(map(str, index))}]' for index in np.ndindex(*shape)]
    return names


class TemplateError(RpsForceMonitorError):
    """A serialiser whose output cannot be made a template, or whose template fails its check."""


def _solved(values: npt.NDArray[np.float64], stamp_ns: int, velocities: bool) -> Solved:
    """Make a cycle of the numbers in ``values``, laid out as the source vector."""
    def field(name: str) -> npt.NDArray[np.float64]:
        _, start, shape = next(f for f in _FIELDS if f[0] == name)
        return values[start:start + int(np.prod(shape))].reshape(shape).copy()

    row = np.zeros(results.ROW)
    row[_ROW_NUMBERS] = values[_NUMBERS]
    solution = Solution(lengths=np.ones(3), row=row)
    return Solved(stamp_ns=stamp_ns,
                  positions=tuple(field('positions').tolist()),  # type: ignore[arg-type]
                  velocities=(tuple(field('velocities').tolist())  # type: ignore[arg-type]
                              if velocities else None),
                  solution=solution)


def _occurrences(data: bytes, pattern: bytes) -> list[int]:
    found: list[int] = []
    start = data.find(pattern)
    while start >= 0:
        found.append(start)
        start = data.find(pattern, start + 1)
    return found


def _field_names(msg: Any) -> list[str] | None:
    """Return the fields of an rclpy or a rosbags message; None for anything else."""
    if dataclasses.is_dataclass(msg) and not isinstance(msg, type):
        # rosbags declares __msgtype__ among them; a ROS field name starts with a letter.
        return [f.name for f in dataclasses.fields(msg) if f.name[0].isalpha()]
    fields = getattr(type(msg), 'get_fields_and_field_types', None)
    return list(fields()) if fields is not None else None


def _differences(expected: Any, got: Any, path: str) -> list[str]:
    """Name every field where ``got`` differs from ``expected`` (floats compared exactly)."""
    names = _field_names(expected)
    if names is not None:
        if _field_names(got) != names:
            return [f'{path} (a {type(got).__name__})']
        return [d for name in names
                for d in _differences(getattr(expected, name), getattr(got, name),
                                      f'{path}.{name}')]
    if isinstance(expected, (str, bytes)):
        return [] if isinstance(got, type(expected)) and got == expected else [path]
    if isinstance(expected, (int, float)):
        return [] if isinstance(got, (int, float)) and got == expected else [path]
    try:
        expected, got = list(expected), list(got)
    except TypeError:
        return [] if expected == got else [path]
    if len(expected) != len(got):
        return [f'{path} (length {len(got)}, expected {len(expected)})']
    return [d for k, (e, g) in enumerate(zip(expected, got))
            for d in _differences(e, g, f'{path}[{k}]')]


class _Walk:
    """
    Explain a serialiser's bytes for a message, field by field, as XCDR1 lays them out.

    CDR leaves alignment padding undefined, and serialisers leave it as their buffer
    held it: rclpy's ``serialize_message`` returns heap garbage there (and, for a
    JointState, 8 bytes of it past the end), where publishing the message object
    writes zeros. So every byte must be explained: strings (length, UTF-8, NUL) and
    sequence counts at 4-byte boundaries, float64s at 8-byte boundaries, the stamp's
    two 32-bit integers where its sentinel was found, all with the bytes the message's
    values encode to; what lies between is padding, and the message ends after its
    last field. Anything else (another type, another encoding) is a TemplateError.
    """

    def __init__(self, data: bytes, topic: str, stamps: Sequence[int]) -> None:
        self.data, self.topic = data, topic
        self.stamps = tuple(stamps)
        self.pos = _HEADER
        self.padding: list[int] = []

    def _align(self, size: int) -> None:
        aligned = self.pos + (_HEADER - self.pos) % size
        self.padding.extend(range(self.pos, aligned))
        self.pos = aligned

    def _expect(self, size: int, encoded: bytes, what: str) -> None:
        self._align(size)
        found = self.data[self.pos:self.pos + len(encoded)]
        if found != encoded:
            raise TemplateError(f'{self.topic}: {what} expected at byte {self.pos} as '
                                f'{encoded.hex()}, the serialiser wrote {found.hex()}')
        self.pos += len(encoded)

    def field(self, value: Any, path: str) -> None:
        names = _field_names(value)
        if names is not None:
            for name in names:
                self.field(getattr(value, name), f'{path}.{name}')
        elif isinstance(value, str):
            encoded = value.encode()
            self._expect(4, struct.pack('<I', len(encoded) + 1) + encoded + b'\0', path)
        elif isinstance(value, bool):  # a bool is an int: asked first
            self._expect(1, bytes([value]), path)
        elif isinstance(value, float):
            self._expect(8, struct.pack('<d', value), path)
        elif isinstance(value, int):
            # Only the stamps' sec (int32) and nanosec (uint32) are integers here; their
            # width is known from where the stamps' sentinels were found.
            self._align(4)
            if not any(s <= self.pos < s + 8 for s in self.stamps):
                raise TemplateError(f'{self.topic}: {path} is an integer outside the stamp: '
                                    'no template can place it')
            self._expect(4, struct.pack('<i' if self.pos in self.stamps else '<I', value), path)
        elif isinstance(value, (list, tuple, array.array, np.ndarray)):
            self._expect(4, struct.pack('<I', len(value)), f'{path} (its length)')
            for k, item in enumerate(value):
                self.field(item, f'{path}[{k}]')
        else:
            raise TemplateError(f'{self.topic}: {path} is a {type(value).__name__}: no '
                                'template can place it')


@dataclasses.dataclass(frozen=True)
class _Template:
    """Where one layout of one topic sits in the buffer, and what each cycle writes into it."""

    start: int  # byte offset in the buffer, 4 mod 8: the body's 8-aligned words are aligned
    size: int
    words: tuple[tuple[int, int], ...]  # (source word, buffer word) of every number
    padding: tuple[int, ...]  # offsets of the alignment padding (zero in the template)


@kernel
def fill_words(source: npt.NDArray[np.float64], source_words: npt.NDArray[np.uint64],
               buffer: npt.NDArray[np.uint64], sources: npt.NDArray[np.intp],
               destinations: npt.NDArray[np.intp], row: npt.NDArray[np.float64], sec: int,
               nanosec: int, positions: tuple[float, float, float],
               velocities: tuple[float, float, float], measured: bool) -> None:
    """
    Write one cycle into the source vector, and its words into the templates' buffer.

    Word 0 is the stamp (int32 sec, uint32 nanosec, little-endian), words 1 to 3 the
    positions, 4 to 6 the velocities when ``measured``, then the row's numbers
    (:data:`_NUMBERS`); then word ``sources[i]`` goes to ``buffer[destinations[i]]``.
    One call: at 1 kHz, what NumPy's and struct's calls of the same cost.
    """
    source_words[0] = np.uint64((sec & 0xFFFFFFFF) | (nanosec << 32))
    for j in range(3):  # + 0.0 turns -0.0 into 0.0: no output carries a negative zero
        source[1 + j] = positions[j] + 0.0
        if measured:
            source[4 + j] = velocities[j] + 0.0
    for k in range(_NUMBERS_START, _WORDS):
        source[k] = row[_ROW_START + k - _NUMBERS_START] + 0.0
    for i in range(sources.shape[0]):
        buffer[destinations[i]] = source_words[sources[i]]


@dataclasses.dataclass(frozen=True)
class FillPlan:
    """
    What one cycle of one layout, for one set of wanted topics, writes and cuts out.

    ``arguments`` are :func:`fill_words`' first five (the wire's source vector, its
    words, the templates' buffer, and this plan's sources and destinations), for a
    compiled caller that fills as :meth:`OutputWire.fill` does.
    """

    arguments: tuple[npt.NDArray[np.float64], npt.NDArray[np.uint64], npt.NDArray[np.uint64],
                     npt.NDArray[np.intp], npt.NDArray[np.intp]]
    spans: tuple[tuple[int, int, int], ...]  # (index in OUTPUT_TOPICS, first byte, end)


@dataclasses.dataclass(frozen=True)
class _Batch:
    """A chunk's row: the wanted templates back to back, and the blocks each cycle copies in."""

    row: npt.NDArray[np.uint64]  # the templates, each starting at 4 mod 8 as in the buffer
    blocks: tuple[tuple[int, int, int], ...]  # (first source word, first row word, count)
    spans: tuple[tuple[int, int, int], ...]  # (index in OUTPUT_TOPICS, first byte, end)


def _blocks(pairs: Sequence[tuple[int, int]]) -> tuple[tuple[int, int, int], ...]:
    """
    Merge (source word, destination word) pairs into runs of consecutive words.

    A Vector3's, a wrench's or a pose's numbers are consecutive words in the source
    and in the message alike: copying a column block per run, for a whole chunk, costs
    a few slice assignments where a gather would cost one index per number and cycle.
    """
    blocks: list[list[int]] = []
    for source, destination in sorted(pairs, key=lambda pair: pair[1]):
        if blocks and source == blocks[-1][0] + blocks[-1][2] \
                and destination == blocks[-1][1] + blocks[-1][2]:
            blocks[-1][2] += 1
        else:
            blocks.append([source, destination, 1])
    return tuple((s, d, k) for s, d, k in blocks)


def writable(stamp_ns: int) -> bool:
    """Return whether a stamp's seconds fit a message's int32 (its nanoseconds always fit)."""
    return -_INT32 * _BILLION <= stamp_ns < _INT32 * _BILLION


def _out_of_range(stamp_ns: int) -> ValueError:
    return ValueError(f'stamp {stamp_ns} ns: seconds out of the int32 range')


def _stamp_words(stamp_ns: npt.ArrayLike) -> npt.NDArray[np.uint64]:
    """
    Return each stamp as CDR writes it, one little-endian word: int32 sec | uint32 nanosec << 32.

    Seconds that do not fit int32 raise ValueError naming the first such stamp, as
    the single-cycle methods refuse them (rather than wrap them as a serialiser would).
    """
    stamps = np.asarray(stamp_ns, dtype=np.int64).reshape(-1)
    sec, nanosec = np.divmod(stamps, _BILLION)  # floored, as divmod is for one stamp
    wrong = np.flatnonzero((sec < -2**31) | (sec >= 2**31))
    if wrong.size:
        raise _out_of_range(int(stamps[wrong[0]]))
    words: npt.NDArray[np.uint64] = ((sec & 0xFFFF_FFFF) | (nanosec << 32)).view('<u8')
    return words


def _cut(octets: npt.NDArray[np.uint8], first: int, end: int) -> list[bytes]:
    """Return ``[first, end)`` of each row of a chunk's bytes (a row per cycle) as bytes."""
    # As one void item per row, which tolist() turns into bytes three times faster than
    # slicing a bytes object per message does.
    block = np.ascontiguousarray(octets[:, first:end]).view(f'V{end - first}')
    cut: list[bytes] = block.reshape(-1).tolist()
    return cut


def _rows(count: int, name: str, values: npt.ArrayLike,
          shape: tuple[int, ...]) -> npt.NDArray[np.float64]:
    """Return ``values`` as float64 of shape ``(count, *shape)``, or raise ValueError."""
    array = np.asarray(values, dtype=np.float64)
    if array.shape != (count, *shape):
        raise ValueError(f'{name} of shape {array.shape}, expected {(count, *shape)}')
    return array


# Cycles a chunk is written in at a time: their rows (a kilobyte each with every
# topic) stay in the cache between the copies into them and the cuts out of them.
_SLICE = 512

_Serialised = tuple[bytes, tuple[tuple[int, int], ...], tuple[int, ...]]


class OutputWire:
    """
    Serialise the outputs of solved cycles through templates checked against a serialiser.

    ``types`` are the message constructors :func:`output_messages` builds with,
    ``serialise(msg)`` returns the CDR bytes of a message (its 4-byte encapsulation
    header first) and ``deserialise(data, msg_type)`` reads them back as a
    ``msg_type``; ``frame_prefix`` and ``base_frame`` give the frame ids, as
    :func:`cycle_outputs` takes them. Construction raises :class:`TemplateError` when
    the serialiser is not little-endian CDR, when a number's sentinel or the stamp's is
    not found exactly once, when the serialiser's bytes do not read back as their
    message, or when the templates filled with a second cycle differ from the
    serialiser's bytes for it (padding aside) or do not deserialise to the same fields.
    """

    def __init__(self, types: MessageTypes, serialise: Callable[[Any], bytes],
                 deserialise: Callable[[bytes, Any], Any], actuator_joints: Sequence[str],
                 frame_prefix: str = '', base_frame: str = 'base') -> None:
        self._joints = tuple(actuator_joints)
        self._prefix = frame_prefix
        self._base = base_frame
        sentinels = _sentinels()
        indices: dict[_Serialised, int] = {}
        layouts: dict[tuple[bool, int], int] = {}
        for velocities in (True, False):
            serialised = self._serialised(types, serialise, deserialise, sentinels, velocities)
            for topic, template in enumerate(serialised):
                layouts[velocities, topic] = indices.setdefault(template, len(indices))
        # Every template starts at 4 mod 8, so that its body's float64s are aligned words.
        starts, end = [], 0
        for data, _, _ in indices:
            start = end + (_HEADER - end) % 8
            starts.append(start)
            end = start + len(data)
        self._buffer = np.zeros((end + 7) // 8, dtype='<u8')
        octets = self._buffer.view(np.uint8)
        unique = list(indices)
        for (data, _, _), start in zip(unique, starts):
            octets[start:start + len(data)] = np.frombuffer(data, dtype=np.uint8)
        self._templates: dict[tuple[bool, int], _Template] = {}
        for key, index in layouts.items():
            data, words, padding = unique[index]
            start = starts[index]
            self._templates[key] = _Template(
                start, len(data), tuple((w, (start + offset) // 8) for w, offset in words),
                padding)
        # The source vector: the stamp and the positions (velocities) are packed into it
        # from Python numbers, the rest assigned from the solution's arrays.
        self._source_bytes = bytearray(_WORDS * 8)
        self._source = np.frombuffer(self._source_bytes, dtype='<f8')
        self._source_words = self._source.view('<u8')
        self._plans: dict[tuple[bool, int], FillPlan] = {}
        self._batches: dict[tuple[bool, int], _Batch] = {}
        self._check(types, serialise, deserialise)

    def _serialised(self, types: MessageTypes, serialise: Callable[[Any], bytes],
                    deserialise: Callable[[bytes, Any], Any], sentinels: npt.NDArray[np.float64],
                    velocities: bool) -> list[_Serialised]:
        """Serialise the sentinel cycle; return each topic's template, (word, offset)s, padding."""
        names = _word_names()
        stamp = np.array([_STAMP_SEC | _STAMP_NANOSEC << 32], dtype='<u8').tobytes()
        wanted = [k for k in range(1, _WORDS) if velocities or k not in _VELOCITIES]
        solved = _solved(sentinels, _STAMP_SEC * _BILLION + _STAMP_NANOSEC, velocities)
        outputs = cycle_outputs(solved, self._joints, self._prefix, base_frame=self._base)
        messages = output_messages(types, outputs)
        if [topic for topic, _ in messages] != list(OUTPUT_TOPICS):
            raise TemplateError(f'output_messages gave topics {[t for t, _ in messages]}, '
                                f'expected {list(OUTPUT_TOPICS)}')
        layout = 'with' if velocities else 'without'
        located: list[tuple[str, Any, bytes, list[tuple[int, int]]]] = []
        found: dict[int, list[tuple[str, int]]] = {k: [] for k in wanted}
        for topic, msg in messages:
            data = _serialised_cdr(serialise, msg, topic)
            at = _occurrences(data, stamp)
            if len(at) != 1:
                raise TemplateError(f'{topic} ({layout} velocities): the stamp sentinel occurs '
                                    f'{len(at)} times in its serialised bytes, expected once')
            words = [(_STAMP, at[0])]
            for k in wanted:
                for offset in _occurrences(data, sentinels[k:k + 1].tobytes()):
                    found[k].append((topic, offset))
                    words.append((k, offset))
            for word, offset in words:
                if (offset - _HEADER) % 8:
                    raise TemplateError(f'{topic}: {names[word]} at byte {offset}, not on an '
                                        '8-byte boundary of the CDR body')
            located.append((topic, msg, data, words))
        for k, places in found.items():
            if len(places) != 1:
                where = ', '.join(f'{t} byte {o}' for t, o in places) or 'nowhere'
                raise TemplateError(f'the sentinel of {names[k]} occurs {len(places)} times in '
                                    f'the serialised outputs ({layout} velocities: {where}), '
                                    'expected exactly once')
        out = []
        for topic, msg, data, words in located:
            template, padding = _template(data, msg, topic, (words[0][1],), deserialise)
            out.append((template, tuple(words), tuple(padding)))
        return out

    def _check(self, types: MessageTypes, serialise: Callable[[Any], bytes],
               deserialise: Callable[[bytes, Any], Any]) -> None:
        """Fill the templates with a cycle of ordinary values and hold them to the serialiser."""
        values = np.random.default_rng(_CHECK_SEED).normal(0.0, 50.0, _WORDS)
        for velocities in (True, False):
            solved = _solved(values, _CHECK_STAMP_NS, velocities)
            outputs = cycle_outputs(solved, self._joints, self._prefix, base_frame=self._base)
            messages = output_messages(types, outputs)
            encoded = self.encode(solved)
            if [OUTPUT_TOPICS[k] for k, _ in encoded] != [t for t, _ in messages]:
                raise TemplateError(f'the templates gave {[k for k, _ in encoded]}, expected '
                                    'every output topic')
            for index, ((topic, msg), (_, data)) in enumerate(zip(messages, encoded)):
                template = self._templates[velocities, index]
                expected = bytearray(serialise(msg))
                for k in template.padding:
                    expected[k] = 0
                if data != expected[:template.size]:
                    first = next((k for k, (a, b) in enumerate(zip(data, expected)) if a != b),
                                 min(len(data), len(expected)))
                    raise TemplateError(
                        f'{topic}: the template filled with a check cycle differs from the '
                        f"serialiser's bytes from byte {first} on ({len(data)} bytes, the "
                        f'serialiser {len(expected)})')
                wrong = _differences(msg, deserialise(data, type(msg)), topic)
                if wrong:
                    raise TemplateError(f'{topic}: the filled template deserialises with other '
                                        f'values in {", ".join(wrong)}')

    def _plan(self, velocities: bool, wanted: int) -> FillPlan:
        sources, destinations, spans = [], [], []
        for topic in range(len(OUTPUT_TOPICS)):
            if not wanted >> topic & 1:
                continue
            template = self._templates[velocities, topic]
            for source, destination in template.words:
                sources.append(source)
                destinations.append(destination)
            spans.append((topic, template.start, template.start + template.size))
        plan = FillPlan((self._source, self._source_words, self._buffer,
                         np.array(sources, dtype=np.intp),
                         np.array(destinations, dtype=np.intp)), tuple(spans))
        self._plans[velocities, wanted] = plan
        return plan

    def encode(self, solved: Solved, wanted: int = ALL_OUTPUTS) -> list[tuple[int, bytes]]:
        """
        Return (index in OUTPUT_TOPICS, CDR bytes) of each wanted output of a solved cycle.

        ``wanted`` is a mask, bit i for ``OUTPUT_TOPICS[i]``; a topic not wanted costs
        nothing, and the reactions and the pose are not even laid out when none of them
        is wanted. The bytes are the serialiser's for the message objects
        :func:`output_messages` builds from :func:`cycle_outputs` of the same cycle,
        with zero padding.
        """
        octets, spans = self.fill(solved, wanted)
        return [(topic, octets[first:end]) for topic, first, end in spans]

    def fill(self, solved: Solved,
             wanted: int = ALL_OUTPUTS) -> tuple[bytes, tuple[tuple[int, int, int], ...]]:
        """
        Write a cycle into the templates; return their bytes and where each wanted one lies.

        The spans are (index in OUTPUT_TOPICS, first byte, end): ``octets[first:end]``
        is that topic's message, as :meth:`encode` returns it (which this saves a list
        of tuples per cycle).
        """
        velocities = solved.velocities
        plan = self.plan(bool(velocities), wanted)
        if not plan.spans:
            return b'', ()
        if not writable(solved.stamp_ns):
            raise _out_of_range(solved.stamp_ns)
        sec, nanosec = divmod(solved.stamp_ns, _BILLION)
        a, b, c = solved.positions
        positions = float(a), float(b), float(c)  # floats: one compiled signature
        if velocities:
            a, b, c = velocities
            moving = float(a), float(b), float(c)
        fill_words(*plan.arguments, solved.solution.row, sec, nanosec, positions,
                   moving if velocities else positions, bool(velocities))
        return self.octets(), plan.spans

    def plan(self, velocities: bool, wanted: int = ALL_OUTPUTS) -> FillPlan:
        """Return what :meth:`fill` writes for one layout (with ``velocities`` or not) and mask."""
        key = velocities, wanted & ALL_OUTPUTS
        return self._plans.get(key) or self._plan(*key)

    def octets(self) -> bytes:
        """Return the templates' bytes as the last fill left them (its spans cut them)."""
        return self._buffer.tobytes()

    def _batch(self, velocities: bool, wanted: int) -> _Batch:
        """Lay out the row of a chunk's cycle for one layout and one set of wanted topics."""
        # The buffer may hold the last cycle fill wrote: every word of it a template
        # takes from the source is overwritten, for every cycle of a chunk.
        octets = self._buffer.view(np.uint8)
        pieces, pairs, spans, end = [], [], [], 0
        for topic in range(len(OUTPUT_TOPICS)):
            if not wanted >> topic & 1:
                continue
            template = self._templates[velocities, topic]
            start = end + (_HEADER - end) % 8
            shift = (start - template.start) // 8  # both 4 mod 8: whole words apart
            pieces.append((start, octets[template.start:template.start + template.size]))
            pairs += [(source, word + shift) for source, word in template.words]
            end = start + template.size
            spans.append((topic, start, end))
        row = np.zeros((end + 7) // 8, dtype='<u8')
        for start, piece in pieces:
            row.view(np.uint8)[start:start + len(piece)] = piece
        batch = _Batch(row, _blocks(pairs), tuple(spans))
        self._batches[velocities, wanted] = batch
        return batch

    def fill_batch(self, stamp_ns: npt.ArrayLike, positions: npt.ArrayLike,
                   velocities: npt.ArrayLike | None, rows: npt.ArrayLike,
                   wanted: int = ALL_OUTPUTS) -> list[tuple[int, list[bytes]]]:
        """
        Write a chunk of solved cycles into the templates; return each wanted topic's messages.

        ``stamp_ns`` (n,) are the cycles' stamps, ``positions`` and ``velocities``
        (n, 3) the joint states they echo (``velocities`` None: none came, the layout
        without them), ``rows`` (n, :data:`~rps_force_monitor.core.results.ROW`) their
        solutions' rows. Returns (index in OUTPUT_TOPICS, the n messages' bytes) of
        each wanted topic, in topic order: cycle k's bytes are what :meth:`encode`
        gives for it. A stamp whose seconds do not fit int32 raises ValueError (naming
        the first), and so do arrays of other shapes.
        """
        key = velocities is not None, wanted & ALL_OUTPUTS
        batch = self._batches.get(key) or self._batch(*key)
        stamps = _stamp_words(stamp_ns)
        count = len(stamps)
        numbers = _rows(count, 'rows', rows, (results.ROW,))
        joints = _rows(count, 'positions', positions, (3,))
        if velocities is not None:
            joints = np.hstack([joints, _rows(count, 'velocities', velocities, (3,))])
        out: list[tuple[int, list[bytes]]] = [(topic, []) for topic, _, _ in batch.spans]
        for first in range(0, count, _SLICE) if batch.spans else ():
            part = slice(first, first + _SLICE)
            size = len(stamps[part])
            source = np.zeros((size, _WORDS), dtype='<f8')
            words = source.view('<u8')
            words[:, _STAMP] = stamps[part]
            source[:, 1:1 + joints.shape[1]] = joints[part] + 0.0  # no -0.0
            source[:, _NUMBERS] = numbers[part, _ROW_NUMBERS] + 0.0
            chunk = np.repeat(batch.row[np.newaxis], size, axis=0)
            for start, at, length in batch.blocks:
                chunk[:, at:at + length] = words[:, start:start + length]
            octets = chunk.view(np.uint8)
            for (_, messages), (_, begin, end) in zip(out, batch.spans):
                messages += _cut(octets, begin, end)
        return out


def _serialised_cdr(serialise: Callable[[Any], bytes], msg: Any, topic: str) -> bytes:
    """Return a serialiser's bytes for ``msg``; TemplateError unless little-endian plain CDR."""
    data = bytes(serialise(msg))
    if data[:_HEADER] != _CDR_LE:
        raise TemplateError(f'{topic}: the serialiser wrote encapsulation '
                            f'{data[:_HEADER].hex()}, not little-endian CDR ({_CDR_LE.hex()})')
    return data


def _template(data: bytes, msg: Any, topic: str, stamps: Sequence[int],
              deserialise: Callable[[bytes, Any], Any]) -> tuple[bytes, list[int]]:
    """
    Return a serialiser's bytes for ``msg`` cut after its last field, padding zeroed; where.

    ``data`` as :func:`_serialised_cdr` returns it: its encapsulation is checked there.
    """
    walk = _Walk(data, topic, stamps)
    walk.field(msg, topic)
    template = bytearray(data[:walk.pos])
    for k in walk.padding:
        template[k] = 0
    wrong = _differences(msg, deserialise(bytes(template), type(msg)), topic)
    if wrong:
        raise TemplateError(f'{topic}: the template deserialises with other values in '
                            f'{", ".join(wrong)}')
    return bytes(template), walk.padding


def _offsets_of(data: bytes, pattern: bytes, topic: str, what: str, count: int,
                align: int) -> list[int]:
    """Return where ``pattern`` is in ``data``: ``count`` times, ``align``-aligned in the body."""
    at = _occurrences(data, pattern)
    if len(at) != count:
        raise TemplateError(f'{topic}: the sentinel of {what} occurs {len(at)} times in its '
                            f'serialised bytes, expected {count}')
    for offset in at:
        if (offset - _HEADER) % align:
            raise TemplateError(f'{topic}: {what} at byte {offset}, not on a {align}-byte '
                                'boundary of the CDR body')
    return at


class TfWire:
    """
    Serialise a cycle's transforms as a tf2_msgs/TFMessage through a checked template.

    Built like :class:`OutputWire`: :func:`~rps_force_monitor.monitoring.messages.tf_message`
    of transforms from ``parent`` to ``children`` whose every number is a distinct
    sentinel, stamped with a sentinel stamp, is serialised; each number's offset (once)
    and the stamp's (once per transform) are found, the padding zeroed and the bytes
    cut after the last field; then a second set of ordinary values must give the
    serialiser's bytes (padding aside) and deserialise to the same fields, else
    :class:`TemplateError`. :meth:`encode` takes the numbers as
    :func:`~rps_force_monitor.monitoring.frames.transform_values` lays them out, and
    :meth:`encode_batch` a chunk of them.
    """

    def __init__(self, types: MessageTypes, serialise: Callable[[Any], bytes],
                 deserialise: Callable[[bytes, Any], Any], parent: str,
                 children: Sequence[str]) -> None:
        self._parent, self._children = parent, tuple(children)
        count = 7 * len(self._children)
        sentinels = _sentinels(count + 1)[1:]
        stamp = _STAMP_SEC * _BILLION + _STAMP_NANOSEC
        msg = tf_message(types, stamp, self._transforms(sentinels.reshape(-1, 7)))
        data = _serialised_cdr(serialise, msg, '/tf')
        stamp_bytes = _TIME.pack(_STAMP_SEC, _STAMP_NANOSEC)
        # A stamp is two 32-bit integers, 4-aligned; a float64 8-aligned in the body, so
        # that with the template at byte 4 of the buffer each number is one of its words.
        stamps = _offsets_of(data, stamp_bytes, '/tf', 'the stamp', len(self._children), 4)
        numbers = [(_offsets_of(data, sentinels[k:k + 1].tobytes(), '/tf', f'number {k}', 1,
                                8)[0] + _HEADER) // 8 for k in range(count)]
        template, padding = _template(data, msg, '/tf', stamps, deserialise)
        self._size = len(template)
        self._buffer = np.zeros((_HEADER + self._size + 7) // 8, dtype='<u8')
        self._view = memoryview(self._buffer.data).cast('B')
        self._view[_HEADER:_HEADER + self._size] = template
        self._stamps = tuple(offset + _HEADER for offset in stamps)
        self._numbers = np.array(numbers, dtype=np.intp)
        self._blank = self._buffer.copy()  # the template, which encode_batch starts from
        self._blocks = _blocks(list(enumerate(numbers)))
        values = np.random.default_rng(_CHECK_SEED).normal(0.0, 2.0, (len(self._children), 7))
        msg = tf_message(types, _CHECK_STAMP_NS, self._transforms(values))
        encoded = self.encode(_CHECK_STAMP_NS, values)
        expected = bytearray(serialise(msg))[:self._size]
        for k in padding:
            expected[k] = 0
        if encoded != bytes(expected):
            raise TemplateError('/tf: the template filled with a check cycle differs from the '
                                "serialiser's bytes")
        wrong = _differences(msg, deserialise(encoded, type(msg)), '/tf')
        if wrong:
            raise TemplateError(f'/tf: the filled template deserialises with other values in '
                                f'{", ".join(wrong)}')

    def _transforms(self, values: npt.NDArray[np.float64]) -> list[FrameTransform]:
        return [FrameTransform(self._parent, child, tuple(row[:3]),  # type: ignore[arg-type]
                               tuple(row[3:]))  # type: ignore[arg-type]
                for child, row in zip(self._children, values.tolist())]

    def encode(self, stamp_ns: int, values: npt.NDArray[np.float64]) -> bytes:
        """
        Return the CDR bytes of the TFMessage of ``values`` (one row per child) at ``stamp_ns``.

        The bytes are the serialiser's for :func:`tf_message` of the same transforms,
        with zero padding.
        """
        sec, nanosec = divmod(stamp_ns, _BILLION)
        try:
            stamp = _TIME.pack(sec, nanosec)
        except struct.error:
            raise _out_of_range(stamp_ns) from None
        view = self._view
        for at in self._stamps:
            view[at:at + 8] = stamp
        numbers = np.ascontiguousarray(values, dtype='<f8') + 0.0  # no -0.0
        self._buffer[self._numbers] = numbers.view('<u8').ravel()
        return bytes(view[_HEADER:_HEADER + self._size])

    def encode_batch(self, stamp_ns: npt.ArrayLike, values: npt.ArrayLike) -> list[bytes]:
        """
        Return the CDR bytes of a chunk of TFMessages: ``values`` (n, children, 7) at ``stamp_ns``.

        Message k is what :meth:`encode` gives for ``stamp_ns[k]`` and ``values[k]``;
        a stamp whose seconds do not fit int32 raises ValueError (naming the first).
        """
        stamps = _stamp_words(stamp_ns)
        count = len(stamps)
        children = len(self._children)
        numbers = _rows(count, 'values', values, (children, 7)).reshape(count, 7 * children) + 0.0
        chunk = np.repeat(self._blank[np.newaxis], count, axis=0)
        halves = chunk.view('<u4')
        for at in self._stamps:  # 4-aligned: sec and nanosec as two 32-bit columns
            halves[:, at // 4:at // 4 + 2] = stamps.view('<u4').reshape(count, 2)
        words = np.ascontiguousarray(numbers).view('<u8')
        for first, at, length in self._blocks:
            chunk[:, at:at + length] = words[:, first:first + length]
        return _cut(chunk.view(np.uint8), _HEADER, _HEADER + self._size)


class LoadWire:
    """
    The bytes of ``overload`` (std_msgs/Bool) and ``peak_load_fraction`` (std_msgs/Float64).

    The two Bool messages are the serialiser's own (checked to read back); the Float64
    is a template checked like :class:`OutputWire`'s.
    """

    def __init__(self, types: MessageTypes, serialise: Callable[[Any], bytes],
                 deserialise: Callable[[bytes, Any], Any]) -> None:
        sentinel = float(_sentinels(2)[1])
        flags: dict[bool, bytes] = {}
        for flag in (False, True):
            (topic, msg), _ = load_messages(types, sentinel, 0.5 if flag else 2 * sentinel)
            flags[flag] = _template(_serialised_cdr(serialise, msg, topic), msg, topic, (),
                                    deserialise)[0]
        self._flags = flags
        (_, _), (topic, msg) = load_messages(types, sentinel, 0.0)
        data = _serialised_cdr(serialise, msg, topic)
        (self._at,) = _offsets_of(data, struct.pack('<d', sentinel), topic, 'the fraction', 1,
                                  8)
        self._fraction = _template(data, msg, topic, (), deserialise)[0]
        for value in (0.0, 0.731, 1.25):
            (_, _), (_, msg) = load_messages(types, value, 1.0)
            got = self.encode(value, 1.0)[1]
            if got != bytes(serialise(msg))[:len(got)] or _differences(
                    msg, deserialise(got, type(msg)), topic):
                raise TemplateError(f'{topic}: the template filled with {value} differs from '
                                    "the serialiser's bytes")

    def encode(self, fraction: float, error_fraction: float) -> tuple[bytes, bytes]:
        """Return the bytes of ``overload`` and ``peak_load_fraction``, as load_messages builds."""
        fraction = float(fraction) + 0.0
        at = self._at
        return (self._flags[fraction > error_fraction],
                self._fraction[:at] + struct.pack('<d', fraction) + self._fraction[at + 8:])

    def encode_batch(self, fractions: npt.ArrayLike,
                     error_fraction: float) -> tuple[list[bytes], list[bytes]]:
        """Return the ``overload`` and the ``peak_load_fraction`` bytes of a chunk of fractions."""
        values = np.ascontiguousarray(fractions, dtype='<f8').reshape(-1) + 0.0
        flags = self._flags
        overload = [flags[over] for over in (values > float(error_fraction)).tolist()]
        chunk = np.repeat(np.frombuffer(self._fraction, dtype=np.uint8)[np.newaxis],
                          len(values), axis=0)
        chunk[:, self._at:self._at + 8] = values.view(np.uint8).reshape(-1, 8)
        return overload, _cut(chunk, 0, len(self._fraction))


class _NumbersTemplate:
    """
    One message of a fixed layout whose stamp and ``count`` float64 numbers change.

    ``build(stamp_ns, values)`` makes the message; built and checked as :class:`TfWire`
    is: sentinels found once each, the padding zeroed, the bytes cut after the last
    field, then a check cycle that must give the serialiser's bytes and read back.
    """

    def __init__(self, topic: str, build: Callable[[int, npt.NDArray[np.float64]], Any],
                 count: int, serialise: Callable[[Any], bytes],
                 deserialise: Callable[[bytes, Any], Any]) -> None:
        sentinels = _sentinels(count + 1)[1:]
        msg = build(_STAMP_SEC * _BILLION + _STAMP_NANOSEC, sentinels)
        data = _serialised_cdr(serialise, msg, topic)
        (self._stamp,) = _offsets_of(data, _TIME.pack(_STAMP_SEC, _STAMP_NANOSEC), topic,
                                     'the stamp', 1, 4)
        numbers = [_offsets_of(data, sentinels[k:k + 1].tobytes(), topic, f'number {k}', 1,
                               8)[0] for k in range(count)]
        if numbers != list(range(numbers[0], numbers[0] + 8 * count, 8)):
            raise TemplateError(f'{topic}: its numbers are not one run of float64')
        self._first, self._numbers = numbers[0], struct.Struct(f'<{count}d')
        template, padding = _template(data, msg, topic, [self._stamp], deserialise)
        self._template = template
        values = np.random.default_rng(_CHECK_SEED).normal(0.0, 20.0, count)
        msg = build(_CHECK_STAMP_NS, values)
        encoded = self.encode(_CHECK_STAMP_NS, values)
        expected = bytearray(serialise(msg))[:len(template)]
        for k in padding:
            expected[k] = 0
        if encoded != bytes(expected) or _differences(msg, deserialise(encoded, type(msg)),
                                                      topic):
            raise TemplateError(f'{topic}: the template filled with a check cycle differs from '
                                "the serialiser's bytes")

    def encode(self, stamp_ns: int, values: Sequence[float] | npt.NDArray[np.float64]) -> bytes:
        """Return the message's bytes with this stamp and these numbers."""
        out = bytearray(self._template)
        sec, nanosec = divmod(stamp_ns, _BILLION)
        try:
            out[self._stamp:self._stamp + 8] = _TIME.pack(sec, nanosec)
        except struct.error:
            raise _out_of_range(stamp_ns) from None
        self._numbers.pack_into(out, self._first, *(float(x) + 0.0 for x in values))
        return bytes(out)


class EffortWire:
    """
    The bytes of ``estimated_wrench``, ``effort_residual`` and ``contact``.

    Templates of what :func:`~rps_force_monitor.monitoring.messages.effort_messages`
    builds, checked against the serialiser as the other wires are; the node publishes
    them and the replay writes them, so both give the same bytes.
    """

    def __init__(self, types: MessageTypes, serialise: Callable[[Any], bytes],
                 deserialise: Callable[[bytes, Any], Any], actuator_joints: Sequence[str],
                 wrench_frame: str) -> None:
        joints = tuple(actuator_joints)

        def message(stamp: int, residual: Any, wrench: Any, contact: bool | None) -> Any:
            return effort_messages(types, stamp, joints, wrench_frame, residual, wrench,
                                   contact)[0][1]

        self._wrench = _NumbersTemplate(
            'estimated_wrench', lambda stamp, v: message(stamp, None, v, None), 6, serialise,
            deserialise)
        self._residual = _NumbersTemplate(
            'effort_residual', lambda stamp, v: message(stamp, v, None, None), 3, serialise,
            deserialise)
        self._contact = {}
        for flag in (False, True):
            msg = message(0, None, None, flag)
            self._contact[flag] = _template(_serialised_cdr(serialise, msg, 'contact'), msg,
                                            'contact', (), deserialise)[0]

    def encode(self, stamp_ns: int, residual: Sequence[float] | npt.NDArray[np.float64] | None,
               wrench: Sequence[float] | npt.NDArray[np.float64] | None,
               contact: bool | None) -> list[tuple[str, bytes]]:
        """Return (topic, bytes) of what a cycle has, in EFFORT_TOPICS order (None: left out)."""
        out = []
        if wrench is not None:
            out.append(('estimated_wrench', self._wrench.encode(stamp_ns, wrench)))
        if residual is not None:
            out.append(('effort_residual', self._residual.encode(stamp_ns, residual)))
        if contact is not None:
            out.append(('contact', self._contact[bool(contact)]))
        return out
