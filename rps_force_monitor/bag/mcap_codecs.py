"""
The chunk compressions of an mcap file: what the output bags are written with.

An mcap chunk holds its records compressed as a whole, with the compression's name
(``zstd``, ``lz4``, or empty for none) in the chunk record, and a CRC32 of the
uncompressed records. rosbags 0.11 writes zstd chunks of about 1 MiB (its
``CompressionMode.STORAGE``) and reads zstd and lz4 ones; zstd is taken where rosbags
takes it from (``compression.zstd``, ``backports.zstd`` before Python 3.14) and lz4 from
the ``lz4`` package's frame format, as the mcap specification names them.

zstd is written at level 6, not rosbags' 3: a replay's output then takes 588 bytes a
cycle instead of 611 (of which 224 are the chunks' message indexes, which no level
compresses), at a quarter of level 3's speed; :func:`compress_in_background` moves that
cost off the replay's thread (bench/bench_compression.py measures both).
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
import functools
from io import BytesIO
from typing import Any

import lz4.frame  # type: ignore[import-untyped]
from rosbags.rosbag2.storage_mcap import PendingChunk

try:  # where rosbags takes zstd from
    from compression import zstd  # type: ignore[import-not-found]
except ImportError:
    from backports import zstd  # type: ignore[import-not-found,no-redef]

__all__ = ['COMPRESSIONS', 'COMPRESSORS', 'DECOMPRESSORS', 'ZSTD_LEVEL', 'ZstdError',
           'compress_in_background', 'lz4', 'zstd']

ZstdError = zstd.ZstdError
# The choices of --compression: a chunk's compression, or none.
COMPRESSIONS = ('zstd', 'lz4', 'none')
ZSTD_LEVEL = 6  # the smallest output of levels 1 to 9 on a replay's chunks (module doc)
COMPRESSORS: dict[str, Callable[[bytes | memoryview], bytes]] = {
    'zstd': functools.partial(zstd.compress, level=ZSTD_LEVEL),
    'lz4': lz4.frame.compress,
}
DECOMPRESSORS: dict[str, Callable[[bytes | memoryview], bytes]] = {
    'zstd': zstd.decompress,
    'lz4': lz4.frame.decompress,
}


def compress_in_background(chunks: Any, compressor: Callable[[bytes], bytes]) -> None:
    """
    Make rosbags' mcap writer ``chunks`` compress each chunk on a thread of its own.

    zstd and lz4 release the GIL, so a chunk compresses on another core while the
    replay solves and fills the next one. The records are still written by rosbags' own
    ``close_chunk``, in order, on the caller's thread: a chunk whose compression has
    finished is written at the next chunk's close, and :meth:`close` waits for the last.
    At most two chunks (about 2 MiB) are held. An error of the compressor is raised
    where the chunk is written.
    """
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix='mcap-chunks')
    pending: list[tuple[Any, Future[bytes]]] = []
    write_chunk = type(chunks).close_chunk
    finish = chunks.close

    def write(chunk: Any, compressed: Future[bytes]) -> None:
        current, chunks.chunk = chunks.chunk, chunk
        data = compressed.result()
        chunks.compressor = lambda _: data
        try:
            write_chunk(chunks)  # rosbags' records around the compressed bytes
        finally:
            chunks.chunk = current

    def close_chunk() -> None:
        chunk = chunks.chunk
        chunks.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))
        pending.append((chunk, pool.submit(compressor, chunk.bio.getvalue())))
        while pending and (len(pending) > 1 or pending[0][1].done()):
            write(*pending.pop(0))

    def close(*args: Any, **kwargs: Any) -> Any:
        if chunks.chunk.bio.tell():
            close_chunk()
        while pending:
            write(*pending.pop(0))
        pool.shutdown()
        return finish(*args, **kwargs)

    chunks.close_chunk = close_chunk
    chunks.close = close
