"""
Salvage a bag its recorder left unfinished: its intact prefix, read record by record.

A recorder that dies (power lost, SIGKILL, a full disk) leaves an mcap without its
summary and end magic, often with its last chunk cut short, and rosbags refuses the
whole file. :class:`SalvagedMcap` reads such a file from its start instead, as the MCAP
specification lays the records out (schemas, channels and messages, inside chunks or
not), up to the last record that is whole, and the messages of a cut last chunk as far
as its bytes decompress. Damage before the end is not salvaged (a record the data
section may not hold, a chunk whose CRC, size or compression fails or whose records do
not fill it, a message on a channel never announced): :class:`NotSalvageable` says so,
and the caller reports rosbags' own error.

An sqlite3 bag whose file is shorter than its header says (:func:`sqlite_cut_short`:
the pages written last are missing) is read by :class:`SalvagedSqlite` row by row, in
the order the rows were written, until SQLite reaches the cut (a stop before it, on a
damaged page, is refused).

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

from rps_force_monitor.bag.mcap_codecs import lz4, zstd, ZstdError

__all__ = ['MAGIC', 'NotSalvageable', 'SalvagedConnection', 'SalvagedMcap', 'SalvagedSqlite',
           'ZstdError', 'mcap_file_of', 'salvaged_reader', 'sqlite_cut_short']

MAGIC = b'\x89MCAP0\r\n'
_HEADER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x01, 0x03, 0x04, 0x05, 0x06
_MESSAGE_INDEX, _ATTACHMENT, _METADATA, _DATA_END = 0x07, 0x09, 0x0C, 0x0F
# What the specification lets the data section hold (the summary's records come after
# DataEnd), and a chunk: anything else there is damage, not a recorder that stopped.
_DATA_SECTION = {_SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _MESSAGE_INDEX, _ATTACHMENT, _METADATA}
_IN_CHUNK = {_SCHEMA, _CHANNEL, _MESSAGE}
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')
_MESSAGE_HEAD = struct.Struct('<HIQQ')  # channel, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct('<QQQI')  # start, end, uncompressed size, uncompressed CRC
_BLOCK = 1 << 20  # bytes looked at at once for a tail of zeros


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


def _string(data: bytes | memoryview, at: int) -> tuple[str, int]:
    (n,), at = _U32.unpack_from(data, at), at + 4
    if at + n > len(data):
        raise _Cut
    return bytes(data[at:at + n]).decode(), at + n


def _on(connections: Iterable[SalvagedConnection], messages: Iterable[tuple[int, int, bytes]]
        ) -> Iterator[tuple[SalvagedConnection, int, bytes]]:
    """Yield (connection, log time, CDR) of the messages (channel first) on these connections."""
    wanted = {c.id: c for c in connections}
    for channel, log_time, raw in messages:
        connection = wanted.get(channel)
        if connection is not None:
            yield connection, log_time, raw


class _Span:
    """Each channel's message count, and the first and last log times, of a read."""

    def __init__(self, messages: Iterable[tuple[int, int, bytes]]) -> None:
        self.counts: Counter[int] = Counter()
        first, last = None, None
        for channel, log_time, _ in messages:
            self.counts[channel] += 1
            first = log_time if first is None else min(first, log_time)
            last = log_time if last is None else max(last, log_time)
        self.start_time = 0 if first is None else first
        self.end_time = 0 if last is None else last + 1  # exclusive, as rosbags has it


class SalvagedMcap:
    """
    The intact prefix of an mcap, read from its start (the file mapped, not loaded).

    ``note`` says how the file ends (``'no summary'``, ``'cut in a chunk at byte N of
    M'``, ...). The messages come in the order written (a recorder's is its log times'),
    where rosbags merges the chunks by log time. Raises :class:`NotSalvageable` for a
    file that is whole (rosbags' error was something else) or damaged before its end.
    """

    def __init__(self, path: Path) -> None:
        self.path, self.is_open, self.note = path, False, ''
        with path.open('rb') as stream:
            try:  # the mapping outlives the file object
                self._map = mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ)
            except (ValueError, OSError) as err:  # an empty file cannot be mapped
                raise NotSalvageable(f'the file cannot be mapped: {err}') from err
        self.is_open = True
        self._schemas: dict[int, str] = {}
        self._channels: dict[int, tuple[str, int]] = {}  # id: (topic, schema id)
        try:
            span = _Span(self._records(keep=False))
        except BaseException:
            self.close()
            raise
        self.connections = [
            SalvagedConnection(key, topic, self._schemas.get(schema, ''), span.counts[key])
            for key, (topic, schema) in sorted(self._channels.items())]
        self.message_count = sum(span.counts.values())
        self.start_time, self.end_time = span.start_time, span.end_time

    def messages(self, connections: Iterable[SalvagedConnection]
                 ) -> Iterator[tuple[SalvagedConnection, int, bytes]]:
        """Yield (connection, log time, raw CDR) of these connections, in the file's order."""
        return _on(connections, self._records(keep=True))

    def close(self) -> None:
        """Release the mapping."""
        if self.is_open:
            self.is_open = False
            self._map.close()

    def _zeros_to_end(self, at: int) -> bool:
        """Return whether every byte from ``at`` on is zero: space allocated, never written."""
        for block in range(at, len(self._map), _BLOCK):
            if self._map[block:block + _BLOCK].strip(b'\0'):
                return False
        return True

    def _records(self, keep: bool) -> Iterator[tuple[int, int, bytes]]:
        """
        Yield every message (channel, log time, CDR or b'') of the intact prefix.

        Reads the mapping by copies and ``unpack_from`` only: no view of it outlives a
        record, so that it closes whatever stops the reading.
        """
        data, size = self._map, len(self._map)
        if data[:8] != MAGIC or size < 9 or data[8] != _HEADER:
            raise NotSalvageable('no mcap magic and header at its start')
        if size >= 16 and data[size - 8:] == MAGIC:
            raise NotSalvageable('the file is whole: what rosbags refused is not its end')
        at, header = 8, True
        while True:
            if at == size:
                self.note = f'no summary: the file ends after the record at byte {at}'
                return
            if at + 9 > size:
                self.note = f'cut at byte {size}, in a record header'
                return
            op, (length,) = data[at], _U64.unpack_from(data, at + 1)
            body, end = at + 9, at + 9 + length
            if op == 0 and self._zeros_to_end(at):
                self.note = f'cut at byte {at}: zeros from there to the end at byte {size}'
                return
            if op == _DATA_END:
                self.note = 'its data whole, its summary cut'
                return
            if not (op in _DATA_SECTION or header):
                raise NotSalvageable(f'a record of opcode {op:#x} in the data, at byte {at}')
            header = False
            if end > size:
                if op == _CHUNK:
                    yield from self._chunk(data[body:size], keep, cut=True)
                    self.note = f'cut at byte {size}, in a chunk that began at byte {at}'
                else:
                    self.note = f'cut at byte {size}, in a record that began at byte {at}'
                return
            if op == _CHUNK:
                yield from self._chunk(data[body:end], keep, cut=False)
            elif op in _IN_CHUNK:
                yield from self._plain(op, data[body:end], keep)
            at = end

    def _plain(self, op: int, record: bytes | memoryview, keep: bool
               ) -> Iterator[tuple[int, int, bytes]]:
        """Read a whole schema, channel or message record."""
        try:
            if op == _SCHEMA:
                (key,) = _U16.unpack_from(record, 0)
                name, _ = _string(record, 2)
                self._schemas[key] = name
            elif op == _CHANNEL:
                key, schema = struct.unpack_from('<HH', record, 0)
                topic, _ = _string(record, 4)
                self._channels[key] = topic, schema
            else:
                channel, _, log_time, _ = _MESSAGE_HEAD.unpack_from(record, 0)
                if channel not in self._channels:
                    raise NotSalvageable(f'a message on channel {channel}, never announced')
                yield channel, log_time, bytes(record[_MESSAGE_HEAD.size:]) if keep else b''
        except (struct.error, UnicodeDecodeError, _Cut) as err:
            raise NotSalvageable(f'a malformed record (opcode {op:#x})') from err

    def _chunk(self, record: bytes, keep: bool, cut: bool) -> Iterator[tuple[int, int, bytes]]:
        """Read a chunk's records; of a cut chunk, those its bytes still hold whole."""
        try:
            _, _, size, crc = _CHUNK_HEAD.unpack_from(record, 0)
            compression, at = _string(record, _CHUNK_HEAD.size)
            (length,), at = _U64.unpack_from(record, at), at + 8
        except (struct.error, UnicodeDecodeError, _Cut) as err:
            if cut:  # cut before its first record
                return
            raise NotSalvageable('a malformed chunk') from err
        if at + length != len(record) and not (cut and at + length > len(record)):
            # A whole chunk's records fill it; a cut one's run past the cut, or its own
            # length, not the file, is what is wrong.
            raise NotSalvageable('a chunk whose records do not fill its record')
        records = memoryview(self._decompressed(record[at:at + length], compression, size,
                                                crc, cut))
        inner = 0
        while inner + 9 <= len(records):
            op, (n,) = records[inner], _U64.unpack_from(records, inner + 1)
            if op not in _IN_CHUNK:
                if cut and not bytes(records[inner:]).strip(b'\0'):
                    return  # the cut chunk's zeros
                raise NotSalvageable(f'a record of opcode {op:#x} in a chunk')
            if inner + 9 + n > len(records):
                if cut:
                    return
                raise NotSalvageable('a chunk whose records overrun it')
            yield from self._plain(op, records[inner + 9:inner + 9 + n], keep)
            inner += 9 + n
        if inner != len(records) and not cut:
            raise NotSalvageable('a chunk whose records overrun it')

    @staticmethod
    def _decompressed(data: bytes, compression: str, size: int, crc: int, cut: bool) -> bytes:
        """Return a chunk's records; a cut chunk's as far as its bytes decompress."""
        try:
            if compression == '':
                out = data
            elif compression == 'zstd':
                out = zstd.ZstdDecompressor().decompress(data) if cut else zstd.decompress(data)
            elif compression == 'lz4':
                out = lz4.frame.LZ4FrameDecompressor().decompress(data) if cut else \
                    lz4.frame.decompress(data)
            else:
                raise NotSalvageable(f'a chunk compressed with {compression!r}')
        except (RuntimeError, ZstdError) as err:
            if cut:
                return b''
            raise NotSalvageable(f'a chunk that does not decompress ({compression})') from err
        if not cut and (len(out) != size or (crc and zlib.crc32(out) != crc)):
            raise NotSalvageable('a chunk whose CRC or size does not match')
        return out


def salvaged_reader(path: Path) -> SalvagedMcap | SalvagedSqlite | None:
    """
    Return a reader of an unfinished bag's intact part (an mcap or an sqlite3 file cut short).

    None when the bag is not one (whole, damaged before its end, of several files) or
    holds no message: then rosbags' own error is the one to give.
    """
    file = mcap_file_of(path)
    try:
        reader = SalvagedMcap(file) if file is not None else SalvagedSqlite(path)
    except (NotSalvageable, OSError, MemoryError):
        return None
    if not reader.message_count:
        reader.close()
        return None
    return reader


class SalvagedSqlite:
    """
    The rows of an sqlite3 bag cut short, in the order they were written, while SQLite reads.

    ``note`` says where the file is cut. Raises :class:`NotSalvageable` when the file is
    not cut short (rosbags' error was something else), when not even its topics can be
    read, or when SQLite stops on a page the cut did not take (damage before the end).
    Where rosbags orders the rows by log time, these come by rowid: as written, which
    for a recorder is the same.
    """

    def __init__(self, path: Path) -> None:
        files = _db3_files(path)
        cut = sqlite_cut_short(files[0]) if len(files) == 1 else ''
        if not cut:
            raise NotSalvageable('not a single sqlite3 file cut short')
        self.path, self.note, self.is_open = files[0], cut, False
        vfs = _whole_pages()
        try:
            self._db = apsw.Connection(str(self.path), flags=apsw.SQLITE_OPEN_READONLY,
                                       vfs=vfs.name)
        except apsw.Error as err:
            raise NotSalvageable(f'it cannot be opened: {err}') from err
        self.is_open = True
        try:
            topics = list(self._db.execute('SELECT id, name, type FROM topics'))
            self._file = vfs.opened[str(self.path.resolve())]
            span = _Span(self._rows('SELECT topic_id, timestamp, NULL'))
            if self._stopped is not None and not self._file.reached_cut:
                raise NotSalvageable(f'SQLite stopped before the cut: {self._stopped}')
        except (apsw.Error, KeyError) as err:
            self.close()
            raise NotSalvageable(f'its topics cannot be read: {err}') from err
        except BaseException:
            self.close()
            raise
        self.connections = [SalvagedConnection(key, name, msgtype, span.counts[key])
                            for key, name, msgtype in topics]
        self.message_count = sum(span.counts.values())
        self.start_time, self.end_time = span.start_time, span.end_time

    def _rows(self, select: str) -> Iterator[tuple[int, int, bytes]]:
        """Yield the messages table's rows by rowid (as written) until SQLite stops."""
        self._stopped: apsw.Error | None = None
        try:
            yield from self._db.execute(f'{select} FROM messages ORDER BY id')
        except apsw.Error as err:  # at the cut, the first page that is not there
            self._stopped = err

    def messages(self, connections: Iterable[SalvagedConnection]
                 ) -> Iterator[tuple[SalvagedConnection, int, bytes]]:
        """Yield (connection, log time, raw CDR) of these connections, as written."""
        return _on(connections, self._rows('SELECT topic_id, timestamp, data'))

    def close(self) -> None:
        """Close the database."""
        if self.is_open:
            self.is_open = False
            self._db.close()
            _whole_pages().opened.pop(str(self.path.resolve()), None)


def _db3_files(path: Path) -> list[Path]:
    return [path] if path.is_file() else sorted(path.glob('*.db3'))


def _page_size(header: bytes) -> int:
    """Return an sqlite3 header's page size (bytes 16-17; 1 means 65536)."""
    page = struct.unpack_from('>H', header, 16)[0]
    return 65536 if page == 1 else page


class _WholePagesFile(apsw.VFSFile):  # type: ignore[misc]
    """
    A database file cut short, read no further than its last whole page.

    It claims the size its header gives, so that SQLite reads every page it needs and a
    page past the cut comes back as zeros (no b-tree page: SQLite stops there with an
    error) instead of being refused unread; :attr:`reached_cut` then tells a stop at the
    cut from one on a damaged page before it.
    """

    def __init__(self, name: Any, flags: list[int], header: bytes) -> None:
        super().__init__('', name, flags)
        size, page = super().xFileSize(), _page_size(header)
        self.limit = size - size % page
        self.claimed = max(self.limit, struct.unpack_from('>I', header, 28)[0] * page)
        self.reached_cut = False

    def xRead(self, amount: int, offset: int) -> bytes:  # noqa: N802 (apsw's name)
        if offset + amount > self.limit:
            self.reached_cut = True
        if offset >= self.limit:
            return b''  # SQLite zero-fills a short read
        data: bytes = super().xRead(min(amount, self.limit - offset), offset)
        return data

    def xFileSize(self) -> int:  # noqa: N802 (apsw's name)
        return self.claimed


class _WholePages(apsw.VFS):  # type: ignore[misc]
    """The default file system, each database read to its last whole page (see above)."""

    name = 'rps_force_monitor_whole_pages'

    def __init__(self) -> None:
        super().__init__(self.name, base='')
        self.opened: dict[str, _WholePagesFile] = {}

    def xOpen(self, name: Any, flags: list[int]) -> apsw.VFSFile:  # noqa: N802
        path = name if isinstance(name, str) or name is None else name.filename()
        if path is None or not flags[0] & _MAIN_DB:
            return apsw.VFSFile('', name, flags)  # a journal or a temporary file: as it is
        with open(path, 'rb') as stream:
            header = stream.read(100)
        if len(header) < 100:
            return apsw.VFSFile('', name, flags)
        file = _WholePagesFile(name, flags, header)
        self.opened[str(Path(path).resolve())] = file
        return file


_MAIN_DB = int(apsw.mapping_open_flags['SQLITE_OPEN_MAIN_DB'])


@lru_cache(maxsize=1)
def _whole_pages() -> _WholePages:
    return _WholePages()


def sqlite_cut_short(path: Path) -> str:
    """
    Return how an sqlite3 bag's file is cut short ('' when it is not).

    The header (bytes 28-31, valid while bytes 92-95 equal the change counter at 24-27)
    gives the database's size in pages; a file shorter than that lost its last pages.
    """
    for file in _db3_files(path):
        with file.open('rb') as stream:
            header = stream.read(100)
        if len(header) < 100 or not header.startswith(b'SQLite format 3\0'):
            continue
        pages, counter, valid_for = (struct.unpack_from('>I', header, k)[0] for k in (28, 24, 92))
        size = file.stat().st_size
        if counter == valid_for and size < pages * _page_size(header):
            return f'{file.name} cut at byte {size} of {pages * _page_size(header)}'
    return ''
