"""
Fatigue from load histories: turning points as they stream, rainflow counts, DEL, Miner.

The signals are the three actuator forces and every signed component of every joint
reaction in its leg frame (:data:`SIGNALS`, named as the replay's CSV columns), 42 in
all: the prismatic force's w component and the revolute moment's u component are left
out, as they are zero by construction (the actuator force is reported on its own, the
R joint carries no moment about its axis). Signed, never magnitudes: a magnitude
rectifies every reversal, so a sine of amplitude F would count 2n ranges of F instead
of n ranges of 2F.

Each signal's history is reduced, chunk by chunk, to its turning points
(:class:`TurningPoints`: repeated values dropped, a point kept where the slope changes
sign, the first and the last point kept, as ASTM E1049-85 and the ``rainflow``
package's ``reversals`` define them). The turning points are counted as the
``rainflow`` package's ``extract_cycles`` counts them (ASTM E1049-85, 5.4.4; compiled,
:func:`~rps_force_monitor.monitoring.rainflow.count_cycles`), and the counting is
streamed too (:class:`RainflowStream`): the cycles the count closes are added to the
sums at once, and only the residue (the turning points no closed cycle has used yet,
whose ranges decrease strictly) is kept and counted again with the next turning points.
The residue is counted as half cycles at the end only. So memory holds the residue and
one chunk's turning points, whatever the length of the history, and the counts are
those of counting the whole history at once.

Per signal and Wöhler exponent m the damage sum D_m = sum n_i S_i^m over the ranges
S_i (half cycles n = 0.5), which adds across histories, and the range-based
damage-equivalent load DEL_m = (D_m / N_ref)^(1/m), N_ref = 1e6 by default. With an
S-N curve N(S) = N_ref,c (S_ref / S)^m (S a range), Miner's sum is
D_m / (N_ref,c S_ref^m). A constant history counts as the package counts it: one half
cycle of range 0, no damage.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
import dataclasses
import math

import numpy as np
import numpy.typing as npt

from rps_force_monitor.core.results import ACTUATOR, PRISMATIC, REVOLUTE, SPHERICAL
from rps_force_monitor.monitoring.rainflow import count_cycles

__all__ = ['DEFAULT_EXPONENTS', 'FatigueCounter', 'KINDS', 'N_REF', 'RainflowStream',
           'SIGNALS', 'Signal', 'SignalFatigue', 'SnCurve', 'TurningPoints',
           'equivalent_load', 'exponent_label', 'miner_sum', 'sum_fatigue']

N_REF = 1e6
DEFAULT_EXPONENTS = (3.0, 5.0, 10.0)
FloatArray = npt.NDArray[np.float64]
_AXES = ('u', 'v', 'w')


@dataclasses.dataclass(frozen=True)
class Signal:
    """One counted signal: its name (as the replay's CSV column), unit, kind, kernel column."""

    name: str
    unit: str
    kind: str  # one of KINDS
    column: int  # in the kernel's row (core.results)


def _signals() -> tuple[Signal, ...]:
    out = [Signal(f'limb{i + 1}_actuator_force', 'N', 'actuator_force', ACTUATOR.start + i)
           for i in range(3)]
    for i in range(3):
        limb = f'limb{i + 1}'
        out += [Signal(f'{limb}_spherical_force_{a}', 'N', 'spherical_force',
                       SPHERICAL.start + 3 * i + j) for j, a in enumerate(_AXES)]
        for joint, start in (('prismatic', PRISMATIC.start), ('revolute', REVOLUTE.start)):
            for j in range(6):
                if (joint, j) in (('prismatic', 2), ('revolute', 3)):
                    continue  # zero by construction: P force w, R moment u
                quantity = 'force' if j < 3 else 'torque'
                out.append(Signal(f'{limb}_{joint}_{quantity}_{_AXES[j % 3]}',
                                  'N' if j < 3 else 'N m', f'{joint}_{quantity}',
                                  start + 6 * i + j))
    return tuple(out)


SIGNALS = _signals()
KINDS = ('actuator_force', 'spherical_force', 'prismatic_force', 'prismatic_torque',
         'revolute_force', 'revolute_torque')
_COLUMNS = np.array([s.column for s in SIGNALS], dtype=np.intp)


def exponent_label(m: float) -> str:
    """Return the text of a Wöhler exponent in column names: ``3``, ``3.5``."""
    return f'{m:g}'


def equivalent_load(damage_sum: float, m: float, n_ref: float = N_REF) -> float:
    """Return the damage-equivalent range (D / N_ref)^(1/m) of a damage sum D = sum n S^m."""
    return (damage_sum / n_ref) ** (1.0 / m) if damage_sum > 0 else 0.0


class TurningPoints:
    """
    One signal's turning points, streamed: :meth:`add` each chunk, then :meth:`finish`.

    The points returned, joined, are the values of ``rainflow.reversals`` of the whole
    history: the first point, every point where the slope changes sign (repeated values
    dropped) and the last point. The last turning point and the last value after it are
    carried from chunk to chunk, so that a reversal at a chunk's end is judged with the
    next chunk's values.
    """

    def __init__(self) -> None:
        # [the last turning point given, the last value after it (different)] or [first].
        self._tail: FloatArray = np.zeros(0)
        self._many = False  # more than one value seen: the last one is a point

    def add(self, values: npt.ArrayLike) -> FloatArray:
        """Take the next values of the history; return the turning points they confirm."""
        v = np.asarray(values, dtype=np.float64).ravel()
        if not v.size:
            return np.zeros(0)
        first = not self._tail.size
        self._many = self._many or not first or v.size > 1
        x = np.concatenate((self._tail, v)) if not first else v
        keep = np.empty(len(x), dtype=bool)
        keep[0] = True
        np.not_equal(x[1:], x[:-1], out=keep[1:])
        x = x[keep]
        rising = np.diff(x) > 0
        turns = np.flatnonzero(rising[:-1] != rising[1:]) + 1  # interior points only
        points = x[turns]
        if first:
            points = np.concatenate((x[:1], points))
        last = x[turns[-1]] if len(turns) else x[0]
        self._tail = np.array([last, x[-1]]) if len(x) > 1 else x[:1].copy()
        return points

    def finish(self) -> FloatArray:
        """
        Return the history's last point when it is still to be given (a 0- or 1-array).

        A constant history of two values or more ends in its last point, equal to its
        first, as ``rainflow.reversals`` gives it: one half cycle of range 0.
        """
        if len(self._tail) == 2:
            out = self._tail[1:].copy()
        elif len(self._tail) == 1 and self._many:
            out = self._tail.copy()
        else:
            out = np.zeros(0)
        self._tail = out[-1:] if len(out) else self._tail
        self._many = False  # given: a second finish gives nothing
        return out


class RainflowStream:
    """
    One signal's rainflow count over its turning points, given a chunk at a time.

    :func:`~rps_force_monitor.monitoring.rainflow.count_cycles` (the ``rainflow``
    package's ``extract_cycles``) counts the residue and the new turning points; what it
    counts before the history's end is kept (full cycles, and the half cycles it closes
    from the starting point), and the half cycles it gives at the end (the residue, a
    chain of points of strictly decreasing ranges ending at the last point) are not:
    those points are the new residue, counted again with the next turning points. The
    count runs when the points waiting reach ``compact_at`` or twice the residue, so
    the work stays linear in the turning points; :meth:`finish` counts what is left, the
    residue as half cycles. ``record`` keeps every (range, count) for tests.
    """

    def __init__(self, exponents: Sequence[float] = DEFAULT_EXPONENTS, *,
                 compact_at: int = 4096, record: bool = False) -> None:
        self.exponents = np.asarray(exponents, dtype=np.float64)
        self.damage = np.zeros(len(self.exponents))
        self.cycles = 0.0
        self.max_range = 0.0
        self.compact_at = max(2, compact_at)
        self.recorded: list[tuple[float, float]] | None = [] if record else None
        self._residue: FloatArray = np.zeros(0)
        self._waiting: list[FloatArray] = []
        self._waiting_count = 0

    def add(self, points: FloatArray) -> None:
        """Take the next turning points (each a reversal after the last one given)."""
        if not len(points):
            return
        self._waiting.append(points)
        self._waiting_count += len(points)
        if self._waiting_count >= max(self.compact_at, 2 * len(self._residue)):
            self._count(final=False)

    def finish(self) -> None:
        """Count what is left: the residue's ranges as half cycles."""
        self._count(final=True)

    def _count(self, final: bool) -> None:
        series = np.concatenate([self._residue, *self._waiting])
        self._waiting, self._waiting_count = [], 0
        if len(series) < 2:
            self._residue = series
            return
        ranges, counts = np.empty(len(series)), np.empty(len(series))
        starts, ends = np.empty(len(series), dtype=np.int64), np.empty(len(series), dtype=np.int64)
        total = count_cycles(series, ranges, counts, starts, ends)
        kept = total
        if not final:  # leave out the end's half cycles: the chain back from the last point
            kept -= 1
            start = starts[kept]
            while kept > 0:
                previous = kept - 1
                if (counts[previous] != 0.5 or ends[previous] != start
                        or not ranges[previous] > ranges[kept]):
                    break
                kept = previous
                start = starts[kept]
            self._residue = np.concatenate((series[starts[kept:total]], series[-1:]))
        else:
            self._residue = np.zeros(0)
        ranges, counts = ranges[:kept], counts[:kept]
        if not len(ranges):
            return
        if self.recorded is not None:
            self.recorded += list(zip(ranges.tolist(), counts.tolist()))
        self.cycles += float(np.sum(counts))
        self.max_range = max(self.max_range, float(np.max(ranges)))
        self.damage += np.sum(counts[:, None] * ranges[:, None] ** self.exponents[None, :],
                              axis=0)


@dataclasses.dataclass(frozen=True)
class SignalFatigue:
    """One signal's count: cycles (half ones 0.5), largest range, D_m = sum n S^m per m."""

    name: str
    unit: str
    kind: str
    cycles: float
    max_range: float
    exponents: tuple[float, ...]
    damage: tuple[float, ...]  # per exponent, in order
    n_ref: float = N_REF

    def equivalent_loads(self) -> tuple[float, ...]:
        """Return DEL_m = (D_m / N_ref)^(1/m) for every exponent, in order."""
        return tuple(equivalent_load(d, m, self.n_ref)
                     for d, m in zip(self.damage, self.exponents))


class FatigueCounter:
    """
    Every signal's streamed rainflow count: :meth:`add_rows` each chunk, then :meth:`results`.

    The rows are the kernel's rows of the solved cycles, in the history's order; a
    cycle that is not there (refused) is simply absent from every history.
    """

    def __init__(self, exponents: Sequence[float] = DEFAULT_EXPONENTS, *,
                 n_ref: float = N_REF, compact_at: int = 4096) -> None:
        self.exponents = tuple(float(m) for m in exponents)
        if not self.exponents or not all(m > 0 and math.isfinite(m) for m in self.exponents):
            raise ValueError(f'Wöhler exponents must be positive numbers: {exponents!r}')
        self.n_ref = float(n_ref)
        self._points = [TurningPoints() for _ in SIGNALS]
        self._counts = [RainflowStream(self.exponents, compact_at=compact_at) for _ in SIGNALS]
        self._results: list[SignalFatigue] | None = None

    def add_rows(self, rows: FloatArray) -> None:
        """Add the next solved cycles' kernel rows (K, ROW)."""
        if len(rows):
            self.add(np.asarray(rows)[:, _COLUMNS])

    def add(self, signals: FloatArray) -> None:
        """Add the next samples of every signal (K, len(SIGNALS)), SIGNALS in order."""
        columns = np.ascontiguousarray(np.asarray(signals, dtype=np.float64).T)
        for points, counts, column in zip(self._points, self._counts, columns):
            counts.add(points.add(column))

    def results(self) -> list[SignalFatigue]:
        """Finish every count (once) and return each signal's, SIGNALS in order."""
        if self._results is None:
            for points, counts in zip(self._points, self._counts):
                counts.add(points.finish())
                counts.finish()
            self._results = [
                SignalFatigue(s.name, s.unit, s.kind, c.cycles, c.max_range, self.exponents,
                              tuple(float(d) for d in c.damage), self.n_ref)
                for s, c in zip(SIGNALS, self._counts)]
        return self._results


def sum_fatigue(parts: Iterable[Sequence[SignalFatigue]]) -> list[SignalFatigue]:
    """
    Return the signals' counts over several histories: cycles and damage sums added.

    DELs are never averaged: the sum's DEL is that of the added damage sums. Every part
    must have the same signals and exponents.
    """
    total: list[SignalFatigue] | None = None
    for part in parts:
        if total is None:
            total = list(part)
            continue
        if [(s.name, s.exponents) for s in part] != [(s.name, s.exponents) for s in total]:
            raise ValueError('fatigue counts of different signals or exponents cannot be added')
        total = [dataclasses.replace(a, cycles=a.cycles + b.cycles,
                                     max_range=max(a.max_range, b.max_range),
                                     damage=tuple(x + y for x, y in zip(a.damage, b.damage)))
                 for a, b in zip(total, part)]
    return total or []


@dataclasses.dataclass(frozen=True)
class SnCurve:
    """An S-N curve N(S) = n_ref (s_ref / S)^m: ``s_ref`` the range (not amplitude) at n_ref."""

    s_ref: float
    m: float
    n_ref: float = N_REF


def miner_sum(damage_sum: float, curve: SnCurve) -> float:
    """Return Miner's sum sum n_i / N(S_i) = D_m / (n_ref s_ref^m), D_m = sum n S^m at m."""
    return float(damage_sum / (curve.n_ref * curve.s_ref ** curve.m))
