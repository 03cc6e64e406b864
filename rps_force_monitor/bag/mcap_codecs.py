"""
The chunk compressions of an mcap file: what the output bags are written with.

An mcap chunk holds its records compressed as a whole, with the compression's name
(``zstd``, ``lz4``, or empty for none) in the chunk record, and a CRC32 of the
uncompressed records. rosbags 0.11 writes zstd chunks of about 1 MiB (its
``CompressionMode.STORAGE``) and reads zstd and lz4 ones; zstd is taken where rosbags
takes it from (``compression.zstd``, ``backports.zstd`` before Python 3.14) and lz4 from
the ``lz4`` package's frame format, as the mcap specification names them.
"""

from __future__ import annotations

from collections.abc import Callable

import lz4.frame  # type: ignore[import-untyped]

try:  # where rosbags takes zstd from
    from compression import zstd  # type: ignore[import-not-found]
except ImportError:
    from backports import zstd  # type: ignore[import-not-found,no-redef]

__all__ = ['COMPRESSIONS', 'COMPRESSORS', 'DECOMPRESSORS', 'ZstdError', 'lz4', 'zstd']

ZstdError = zstd.ZstdError
# The choices of --compression: a chunk's compression, or none.
COMPRESSIONS = ('zstd', 'lz4', 'none')
COMPRESSORS: dict[str, Callable[[bytes | memoryview], bytes]] = {
    'zstd': zstd.compress,  # level 3, as rosbags and the mcap CLI write
    'lz4': lz4.frame.compress,
}
DECOMPRESSORS: dict[str, Callable[[bytes | memoryview], bytes]] = {
    'zstd': zstd.decompress,
    'lz4': lz4.frame.decompress,
}
