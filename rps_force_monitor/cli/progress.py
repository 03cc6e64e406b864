"""What the long commands' progress lines share (the replay's, the fleet's, the map's)."""

from __future__ import annotations

import math
import sys

from rps_force_monitor.core.compiled import cache_directory, on_first_compile

__all__ = ['announce_compiling', 'compiling_notice', 'duration']


def compiling_notice() -> str:
    """Return what a command says as its kernels start compiling."""
    return (f'compiling the kernels into {cache_directory()} (once after an install, an '
            'upgrade or a move to another processor, up to a minute; python -m '
            'rps_force_monitor.warm does it ahead)')


def announce_compiling(program: str) -> None:
    """From now on, say on stderr, as the wait starts, that the kernels compile now."""
    on_first_compile(lambda: print(f'{program}: {compiling_notice()}', file=sys.stderr,
                                   flush=True))


def duration(seconds: float) -> str:
    """Return a time left as ``h:mm:ss`` or ``m:ss``; ``?`` while unknown (infinite)."""
    if not math.isfinite(seconds):
        return '?'
    minutes, secs = divmod(int(round(seconds)), 60)
    hours, minutes = divmod(minutes, 60)
    return f'{hours}:{minutes:02d}:{secs:02d}' if hours else f'{minutes}:{secs:02d}'
