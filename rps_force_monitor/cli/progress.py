"""What the long commands' progress lines share (the replay's, the fleet's, the map's)."""

from __future__ import annotations

import math
import sys

from rps_force_monitor.core.compiled import cache_directory, cache_is_empty

__all__ = ['announce_compiling', 'duration']


def announce_compiling(program: str) -> None:
    """Say on stderr, before the wait, that the kernels compile now: the cache is empty."""
    if cache_is_empty():
        print(f'{program}: compiling the kernels into {cache_directory()} (once after an '
              'install or an upgrade, up to a minute; python -m rps_force_monitor.warm does '
              'it ahead)', file=sys.stderr, flush=True)


def duration(seconds: float) -> str:
    """Return a time left as ``h:mm:ss`` or ``m:ss``; ``?`` while unknown (infinite)."""
    if not math.isfinite(seconds):
        return '?'
    minutes, secs = divmod(int(round(seconds)), 60)
    hours, minutes = divmod(minutes, 60)
    return f'{hours}:{minutes:02d}:{secs:02d}' if hours else f'{minutes}:{secs:02d}'
