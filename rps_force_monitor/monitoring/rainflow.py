"""
Rainflow counting (ASTM E1049-85, 5.4.4), compiled: the ``rainflow`` package's, as arrays.

:func:`count_cycles` gives what ``rainflow.extract_cycles(series)`` (version 3)
yields, in the same order: each cycle's range, its count (1 for a full cycle, 0.5
for a half one) and its start and end indices, the package's indices included (a
reversal after repeated values is indexed at the last repeat). The package is pure
Python, a microsecond or more a turning point; noisy loads have a turning point
every other sample, so the fatigue counts of a replay cost as much as its solves.
The package stays the tests' reference.
"""

from __future__ import annotations

import time

import numpy as np
import numpy.typing as npt

from rps_force_monitor.core.compiled import kernel
from rps_force_monitor.core.screws import FloatArray

__all__ = ['count_cycles', 'reversals', 'warm_up']

IntArray = npt.NDArray[np.int64]


@kernel
def reversals(series: FloatArray, index: IntArray, value: FloatArray) -> int:
    """
    Write the ``rainflow`` package's reversals of ``series`` out; return how many.

    Their indices into ``index`` and their values into ``value`` (each at least
    ``len(series)`` long): the first and the last points, and every point where the
    slope changes sign, repeated values skipped; none for fewer than two points.
    """
    n = len(series)
    if n < 2:
        return 0
    x = series[1]
    slope = x - series[0]
    index[0], value[0] = 0, series[0]
    found = 1
    for k in range(2, n):
        after = series[k]
        if after == x:
            continue
        next_slope = after - x
        if slope * next_slope < 0:
            index[found], value[found] = k - 1, x
            found += 1
        x, slope = after, next_slope
    index[found], value[found] = n - 1, series[n - 1]
    return found + 1


@kernel
def count_cycles(series: FloatArray, ranges: FloatArray, counts: FloatArray,
                 starts: IntArray, ends: IntArray) -> int:
    """
    Count the cycles of ``series`` into the four arrays (each ``len(series)`` long).

    Returns how many. ASTM E1049-85 5.4.4 on the reversals, three points at a time:
    X the latest range, Y the one before it; while X >= Y, Y is a half cycle if it
    holds the starting point (which is dropped), else a full cycle (its two points
    dropped); at the end, the remaining ranges are half cycles.
    """
    n = len(series)
    index, value = np.empty(n, dtype=np.int64), np.empty(n)
    found = reversals(series, index, value)
    # The points not yet counted are index/value[bottom:top]: a deque in place.
    bottom, top, cycles = 0, 0, 0
    for k in range(found):
        index[top], value[top] = index[k], value[k]
        top += 1
        while top - bottom >= 3:
            latest = abs(value[top - 1] - value[top - 2])
            before = abs(value[top - 2] - value[top - 3])
            if latest < before:
                break
            if top - bottom == 3:  # Y holds the starting point: a half cycle
                first, count = bottom, 0.5
                bottom += 1
            else:  # a full cycle: drop its two points, keep the latest
                first, count = top - 3, 1.0
            ranges[cycles], counts[cycles] = before, count
            starts[cycles], ends[cycles] = index[first], index[first + 1]
            cycles += 1
            if count == 1.0:
                index[top - 3], value[top - 3] = index[top - 1], value[top - 1]
                top -= 2
    for first in range(bottom, top - 1):
        ranges[cycles], counts[cycles] = abs(value[first] - value[first + 1]), 0.5
        starts[cycles], ends[cycles] = index[first], index[first + 1]
        cycles += 1
    return cycles


def warm_up() -> float:
    """Compile :func:`count_cycles`, or load it from the cache; return the seconds."""
    start = time.perf_counter()
    series = np.array([0.0, 1.0, -1.0, 2.0])
    count_cycles(series, np.empty(4), np.empty(4), np.empty(4, dtype=np.int64),
                 np.empty(4, dtype=np.int64))
    return time.perf_counter() - start
