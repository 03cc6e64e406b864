"""
Salvage a bag its recorder left unfinished: its intact prefix, read record by record.

A recorder that dies (power lost, SIGKILL, a full disk) leaves an mcap without its
summary and end magic, often with its last chunk cut short, and rosbags refuses the
whole file. :class:`SalvagedMcap` reads such a file from its start instead, as the MCAP
specification lays the records out (schemas, channels and messages, inside chunks or
not), up to the last record that is whole, and the messages of a cut last chunk as far
as its bytes decompress. Damage before the end (a whole record that is wrong: a chunk
whose CRC or compression fails, an unknown opcode with more data after it) is not
salvaged: :class:`NotSalvageable` says so, and the caller reports rosbags' own error.

An sqlite3 bag whose file is shorter than its header says (:func:`sqlite_cut_short`:
the pages written last are missing) is read by :class:`SalvagedSqlite` row by row, in
the order the rows were written, until SQLite cannot go on.

Both offer what :class:`~rps_force_monitor.bag.storage.InputBag` reads of rosbags'
reader: ``connections`` (id, topic, msgtype, msgcount), ``start_time`` and
``end_time`` (ns, the end exclusive) and ``messages(connections)`` in the file's order.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Iterator
from functools import lru_cache
import mmap
from pathlib import Path
import struct
from typing import Any, NamedTuple
import zlib

import apsw
import lz4.frame  # type: ignore[import-untyped]

try:  # where rosbags takes zstd from
    from compression import zstd  # type: ignore[import-not-found]
except ImportError:
    from backports import zstd  # type: ignore[import-not-found,no-redef]

__all__ = ['NotSalvageable', 'SalvagedConnection', 'SalvagedMcap', 'SalvagedSqlite',
           'mcap_file_of', 'sqlite_cut_short']

MAGIC = b'\x89MCAP0\r\n'
_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_DATA_END = 0x0F
_KNOWN = range(0x01, 0x10)  # the specification's opcodes; 0x80 and up are private
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')
_MESSAGE_HEAD = struct.Struct('<HIQQ')  # channel, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct('<QQQI')  # start, end, uncompressed size, uncompressed CRC


class NotSalvageable(Exception):
    """The file is not an unfinished recording: damaged before its end, or whole."""


class SalvagedConnection(NamedTuple):
    """A channel of a salvaged bag, as InputBag reads rosbags' Connection."""

    id: int  # noqa: A003 (rosbags' Connection's name)
    topic: str
    msgtype: str
    msgcount: int


class _Cut(Exception):
    """The bytes end inside a record: the recorder stopped there."""


def mcap_file_of(path: Path) -> Path | None:
    """Return a bag's single mcap file (the path itself, or a folder's only one), else None."""
    if path.is_file():
        return path if path.suffix == '.mcap' else None
    files = sorted(path.glob('*.mcap')) if path.is_dir() else []
    return files[0] if len(files) == 1 else None


def _string(data: memoryview, at: int) -> tuple[str, int]:
    (n,), at = _U32.unpack_from(data, at), at + 4
    if at + n > len(data):
        raise _Cut
    return bytes(data[at:at + n]).decode(), at + n


class SalvagedMcap:
    """
    The intact prefix of an mcap, read from its start (the file mapped, not loaded).

    ``note`` says how the file ends (``'no summary'``, ``'cut in a chunk at byte N of
    M'``, ...). Raises :class:`NotSalvageable` for a file that is whole (rosbags' error
    was something else) or damaged before its end.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file = path.open('rb')
        try:
            self._data = memoryview(mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ))
        except ValueError as err:  # an empty file cannot be mapped
            self._file.close()
            raise NotSalvageable('the file is empty') from err
        self.is_open, self.note = True, ''
        self._schemas: dict[int, str] = {}
        self._channels: dict[int, tuple[str, int]] = {}  # id: (topic, schema id)
        counts: Counter[int] = Counter()
        first, last = None, None
        try:
            for channel, log_time, _ in self._records(keep=False):
                counts[channel] += 1
                first = log_time if first is None else min(first, log_time)
                last = log_time if last is None else max(last, log_time)
        except BaseException:
            self.close()
            raise
        self.connections = [
            SalvagedConnection(key, topic, self._schemas.get(schema, ''), counts[key])
            for key, (topic, schema) in sorted(self._channels.items())]
        self.message_count = sum(counts.values())
        self.start_time = 0 if first is None else first
        self.end_time = 0 if last is None else last + 1

    def messages(self, connections: Iterable[SalvagedConnection]
                 ) -> Iterator[tuple[SalvagedConnection, int, bytes]]:
        """Yield (connection, log time, raw CDR) of these connections, in the file's order."""
        wanted = {c.id: c for c in connections}
        for channel, log_time, raw in self._records(keep=True):
            connection = wanted.get(channel)
            if connection is not None:
                yield connection, log_time, raw

    def close(self) -> None:
        """Release the mapping and the file."""
        if self.is_open:
            self.is_open = False
            mapped = self._data.obj
            self._data.release()
            mapped.close()  # type: ignore[attr-defined]
            self._file.close()

    def _records(self, keep: bool) -> Iterator[tuple[int, int, bytes]]:
        """Yield every message (channel, log time, CDR or b'') of the intact prefix."""
        data, size = self._data, len(self._data)
        if bytes(data[:8]) != MAGIC:
            raise NotSalvageable('no mcap magic at its start')
        if size >= 16 and bytes(data[size - 8:]) == MAGIC:
            raise NotSalvageable('the file is whole: what rosbags refused is not its end')
        at = 8
        while True:
            if at == size:
                self.note = f'no summary: the file ends after the record at byte {at}'
                return
            if at + 9 > size:
                self.note = f'cut at byte {size}, in a record header'
                return
            op, (length,) = data[at], _U64.unpack_from(data, at + 1)
            body, end = at + 9, at + 9 + length
            if op == 0 and not any(data[at:]):  # a tail the writer allocated but never wrote
                self.note = f'cut at byte {at}: zeros from there to the end at byte {size}'
                return
            if op not in _KNOWN and op < 0x80:
                raise NotSalvageable(f'an unknown record (opcode {op:#x}) at byte {at}')
            if end > size:
                if op == _CHUNK:
                    yield from self._chunk(data[body:size], keep, cut=True)
                    self.note = f'cut at byte {size}, in a chunk that began at byte {at}'
                else:
                    self.note = f'cut at byte {size}, in a record that began at byte {at}'
                return
            record = data[body:end]
            if op == _FOOTER or op == _DATA_END:
                self.note = 'its data whole, its summary cut'
                return
            if op == _CHUNK:
                yield from self._chunk(record, keep, cut=False)
            else:
                yield from self._plain(op, record, keep)
            at = end

    def _plain(self, op: int, record: memoryview, keep: bool
               ) -> Iterator[tuple[int, int, bytes]]:
        """Read a whole record other than a chunk: a schema, a channel or a message."""
        try:
            if op == _SCHEMA:
                (key,) = _U16.unpack_from(record, 0)
                name, _ = _string(record, 2)
                self._schemas[key] = name
            elif op == _CHANNEL:
                key, schema = struct.unpack_from('<HH', record, 0)
                topic, _ = _string(record, 4)
                self._channels[key] = topic, schema
            elif op == _MESSAGE:
                channel, _, log_time, _ = _MESSAGE_HEAD.unpack_from(record, 0)
                yield channel, log_time, bytes(record[_MESSAGE_HEAD.size:]) if keep else b''
        except (struct.error, UnicodeDecodeError, _Cut) as err:
            raise NotSalvageable(f'a malformed record (opcode {op:#x})') from err

    def _chunk(self, record: memoryview, keep: bool, cut: bool
               ) -> Iterator[tuple[int, int, bytes]]:
        """Read a chunk's records; of a cut chunk, those its bytes still hold whole."""
        try:
            _, _, size, crc = _CHUNK_HEAD.unpack_from(record, 0)
            compression, at = _string(record, _CHUNK_HEAD.size)
            (length,), at = _U64.unpack_from(record, at), at + 8
        except (struct.error, UnicodeDecodeError, _Cut) as err:
            if cut:  # cut before its first record
                return
            raise NotSalvageable('a malformed chunk') from err
        compressed = record[at:at + length]
        if not cut and len(compressed) != length:
            raise NotSalvageable('a chunk longer than its record')
        records = memoryview(self._decompressed(compressed, compression, size, crc, cut))
        inner = 0
        while inner + 9 <= len(records):
            op, (n,) = records[inner], _U64.unpack_from(records, inner + 1)
            if inner + 9 + n > len(records):
                if cut:
                    return
                raise NotSalvageable('a chunk whose records overrun it')
            yield from self._plain(op, records[inner + 9:inner + 9 + n], keep)
            inner += 9 + n
        if inner != len(records) and not cut:
            raise NotSalvageable('a chunk whose records overrun it')

    @staticmethod
    def _decompressed(data: memoryview, compression: str, size: int, crc: int,
                      cut: bool) -> bytes:
        """Return a chunk's records; a cut chunk's as far as its bytes decompress."""
        try:
            if compression == '':
                out = bytes(data)
            elif compression == 'zstd':
                out = zstd.ZstdDecompressor().decompress(bytes(data)) if cut else \
                    zstd.decompress(bytes(data))
            elif compression == 'lz4':
                out = lz4.frame.LZ4FrameDecompressor().decompress(bytes(data)) if cut else \
                    lz4.frame.decompress(bytes(data))
            else:
                raise NotSalvageable(f'a chunk compressed with {compression!r}')
        except (RuntimeError, zstd.ZstdError) as err:
            if cut:
                return b''
            raise NotSalvageable(f'a chunk that does not decompress ({compression})') from err
        if not cut and (len(out) != size or (crc and zlib.crc32(out) != crc)):
            raise NotSalvageable('a chunk whose CRC or size does not match')
        return out


class _WholePagesFile(apsw.VFSFile):  # type: ignore[misc]
    """A database file read no further than its last whole page."""

    def __init__(self, name: str, flags: list[int], page: int) -> None:
        super().__init__('', name, flags)
        size = super().xFileSize()
        self.limit = size - size % page

    def xRead(self, amount: int, offset: int) -> bytes:  # noqa: N802 (apsw's name)
        # Short of the limit SQLite zero-fills: a page of zeros is no b-tree page, so
        # reading stops there with an error instead of taking half a page's rows.
        if offset >= self.limit:
            return b''
        data: bytes = super().xRead(min(amount, self.limit - offset), offset)
        return data

    def xFileSize(self) -> int:  # noqa: N802 (apsw's name)
        return self.limit


class _WholePages(apsw.VFS):  # type: ignore[misc]
    """The default file system, each file cut to its whole pages (a cut page's rows are junk)."""

    name = 'rps_force_monitor_whole_pages'

    def __init__(self) -> None:
        super().__init__(self.name, base='')

    def xOpen(self, name: Any, flags: list[int]) -> _WholePagesFile:  # noqa: N802
        path = name if isinstance(name, str) else name.filename()
        with open(path, 'rb') as stream:
            header = stream.read(18)
        page = struct.unpack_from('>H', header, 16)[0] if len(header) == 18 else 1
        return _WholePagesFile(name, flags, 65536 if page == 1 else page)


@lru_cache(maxsize=1)
def _whole_pages() -> _WholePages:
    return _WholePages()


def sqlite_cut_short(path: Path) -> str:
    """
    Return how an sqlite3 bag's file is cut short ('' when it is not).

    The header (bytes 28-31, valid while bytes 92-95 equal the change counter at 24-27)
    gives the database's size in pages; a file shorter than that lost its last pages.
    """
    files = [path] if path.is_file() else sorted(path.glob('*.db3'))
    for file in files:
        with file.open('rb') as stream:
            header = stream.read(100)
        if len(header) < 100 or not header.startswith(b'SQLite format 3\0'):
            continue
        page = struct.unpack_from('>H', header, 16)[0]
        page = 65536 if page == 1 else page
        pages, counter, valid_for = (struct.unpack_from('>I', header, k)[0] for k in (28, 24, 92))
        size = file.stat().st_size
        if counter == valid_for and size < pages * page:
            return f'{file.name} cut at byte {size} of {pages * page}'
    return ''


class SalvagedSqlite:
    """
    The rows of an sqlite3 bag cut short, in the order they were written, while SQLite reads.

    ``note`` says where the file is cut. Raises :class:`NotSalvageable` when the file is
    not cut short (rosbags' error was something else) or not even its topics can be read.
    """

    def __init__(self, path: Path) -> None:
        files = [path] if path.is_file() else sorted(path.glob('*.db3'))
        cut = sqlite_cut_short(files[0]) if len(files) == 1 else ''
        if not cut:
            raise NotSalvageable('not a single sqlite3 file cut short')
        self.path, self.note, self.is_open = files[0], cut, True
        try:
            self._db = apsw.Connection(str(self.path), flags=apsw.SQLITE_OPEN_READONLY,
                                       vfs=_whole_pages().name)
            # Else SQLite refuses a file shorter than its header's page count outright.
            self._db.execute('PRAGMA writable_schema=ON')
            topics = list(self._db.execute('SELECT id, name, type FROM topics'))
        except apsw.Error as err:
            raise NotSalvageable(f'its topics cannot be read: {err}') from err
        counts: Counter[int] = Counter()
        first, last = None, None
        for topic, log_time, _ in self._rows('SELECT topic_id, timestamp, NULL'):
            counts[topic] += 1
            first = log_time if first is None else min(first, log_time)
            last = log_time if last is None else max(last, log_time)
        self.connections = [SalvagedConnection(key, name, msgtype, counts[key])
                            for key, name, msgtype in topics]
        self.message_count = sum(counts.values())
        self.start_time = 0 if first is None else first
        self.end_time = 0 if last is None else last + 1

    def _rows(self, select: str) -> Iterator[tuple[int, int, bytes]]:
        """Yield the messages table's rows by rowid (as written) until SQLite stops."""
        try:
            yield from self._db.execute(f'{select} FROM messages ORDER BY id')
        except apsw.Error:  # the first page that is not there
            return

    def messages(self, connections: Iterable[SalvagedConnection]
                 ) -> Iterator[tuple[SalvagedConnection, int, bytes]]:
        """Yield (connection, log time, raw CDR) of these connections, as written."""
        wanted = {c.id: c for c in connections}
        for topic, log_time, raw in self._rows('SELECT topic_id, timestamp, data'):
            connection = wanted.get(topic)
            if connection is not None:
                yield connection, log_time, raw

    def close(self) -> None:
        """Close the database."""
        if self.is_open:
            self.is_open = False
            self._db.close()
