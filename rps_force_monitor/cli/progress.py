"""What the long commands' progress lines share (the replay's, the fleet's, the map's)."""

from __future__ import annotations

import math

__all__ = ['duration']


def duration(seconds: float) -> str:
    """Return a time left as ``h:mm:ss`` or ``m:ss``; ``?`` while unknown (infinite)."""
    if not math.isfinite(seconds):
        return '?'
    minutes, secs = divmod(int(round(seconds)), 60)
    hours, minutes = divmod(minutes, 60)
    return f'{hours}:{minutes:02d}:{secs:02d}' if hours else f'{minutes}:{secs:02d}'
