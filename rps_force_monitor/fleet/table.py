"""
The fleet table: a row per bag, its columns, the journal of finished rows, CSV and parquet.

Every column is named and explained in docs/interfaces.md section 3.6. A finished
bag's row is appended to the journal ``fleet-rows.jsonl`` (one JSON line, flushed to
disk) as soon as its task returns; ``fleet.csv`` and ``fleet.parquet`` are rebuilt
from the journal, each written under a temporary name and renamed into place, so
either is always a whole table. A rerun reads the journal to skip the bags done.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
import csv
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from rps_force_monitor.bag.replay import ReplaySummary
from rps_force_monitor.monitoring.diagnostics import LOAD_KEYS

__all__ = ['COLUMNS', 'JOURNAL', 'LOAD_COLUMNS', 'Row', 'STATUS_ERROR', 'STATUS_OK',
           'STATUS_REFUSALS', 'append_journal', 'read_csv', 'read_journal', 'summary_columns',
           'time_above', 'write_tables']

Row = dict[str, Any]

STATUS_OK, STATUS_REFUSALS, STATUS_ERROR = 'ok', 'refusals', 'error'
JOURNAL = 'fleet-rows.jsonl'
# (name, type): str, int or float; a missing value is None (an empty CSV cell, a parquet null).
_HEAD: list[tuple[str, type]] = [
    ('bag', str), ('machine', str), ('status', str), ('error', str),
    ('start_s', float), ('end_s', float), ('cycles', int), ('solved', int), ('refused', int),
    ('refusals', str), ('time_jumps', int), ('wrenches', int), ('wrenches_rejected', int),
    ('condition_number_max', float), ('peak_fraction', float), ('peak_load', str)]
# Per load of LOAD_KEYS, in its order.
LOAD_COLUMNS: list[tuple[str, type]] = [
    ('peak', float), ('peak_stamp_ns', int), ('peak_fraction', float),
    ('above_warn_s', float), ('above_error_s', float)]
_TAIL: list[tuple[str, type]] = [
    ('output', str), ('size_bytes', int), ('mtime_ns', int), ('options_hash', str),
    ('replay_s', float)]
COLUMNS: list[tuple[str, type]] = _HEAD + [
    (f'{key}_{suffix}', kind) for key in LOAD_KEYS for suffix, kind in LOAD_COLUMNS] + _TAIL
_TYPES = dict(COLUMNS)


def time_above(solved_t: np.ndarray, refused_t: np.ndarray, loads: np.ndarray,
               limits: Sequence[float | None]) -> list[float | None]:
    """
    Return, for each load, the seconds its solved cycles spent above its limit.

    Every cycle (``joint_states`` message, solved or refused) holds from its log time
    to the next cycle's, in the bag's order; the last cycle holds the median of those
    periods (0 for a bag of one cycle). A load's time above is the sum of the holds of
    the solved cycles whose magnitude exceeds its limit; a limit of None (no rating)
    gives None. ``solved_t`` and ``refused_t`` in s, ``loads`` (n, len(limits)).
    """
    if not any(limit is not None for limit in limits):
        return [None] * len(limits)
    times = np.concatenate((np.asarray(solved_t, dtype=np.float64),
                            np.asarray(refused_t, dtype=np.float64)))
    order = np.argsort(times, kind='stable')  # solved before refused at equal times
    periods = np.diff(times[order])
    last = float(np.median(periods)) if len(periods) else 0.0
    holds = np.empty(len(times))
    holds[order] = np.append(periods, last)
    solved_holds = holds[:len(solved_t)]
    values = np.asarray(loads, dtype=np.float64)
    above: list[float | None] = [
        None if limit is None else float(np.sum(solved_holds[values[:, k] > limit]))
        for k, limit in enumerate(limits)]
    return above


def summary_columns(summary: ReplaySummary) -> Row:
    """Return the columns a replay's summary gives (counts, peaks, fractions, times above)."""
    series = summary.series
    refused = sum(summary.refused.values())
    row: Row = {
        'status': STATUS_REFUSALS if refused or summary.time_jumps else STATUS_OK,
        'error': '',
        'cycles': summary.joint_states, 'solved': summary.solved, 'refused': refused,
        'refusals': ';'.join(f'{reason}:{n}' for reason, n in sorted(summary.refused.items())),
        'time_jumps': summary.time_jumps, 'wrenches': summary.wrenches,
        'wrenches_rejected': sum(summary.wrenches_rejected.values()),
        'condition_number_max': _finite(summary.condition_number_max)}
    ratings = [series.ratings.get(key, 0.0) for key in LOAD_KEYS]
    above: dict[str, list[float | None]] = {
        name: time_above(series.solved_t, series.refused_t, series.loads,
                         [fraction * r if r > 0 else None for r in ratings])
        for name, fraction in (('warn', series.warn_fraction), ('error', series.error_fraction))}
    worst: tuple[float, str] | None = None
    for k, key in enumerate(LOAD_KEYS):
        peak = summary.peaks.get(key)
        fraction = (peak[0] / ratings[k] if peak is not None and ratings[k] > 0 else None)
        if fraction is not None and (worst is None or fraction > worst[0]):
            worst = (fraction, key)
        row.update({f'{key}_peak': None if peak is None else float(peak[0]),
                    f'{key}_peak_stamp_ns': None if peak is None else int(peak[1]),
                    f'{key}_peak_fraction': fraction,
                    f'{key}_above_warn_s': above['warn'][k],
                    f'{key}_above_error_s': above['error'][k]})
    row['peak_fraction'], row['peak_load'] = worst if worst is not None else (None, '')
    return row


def _finite(x: float) -> float | None:
    return None if math.isnan(x) else float(x)


def append_journal(folder: Path, row: Row) -> None:
    """Append a finished bag's row to the journal, on disk before this returns."""
    line = json.dumps({name: row.get(name) for name, _ in COLUMNS}, allow_nan=False)
    with (folder / JOURNAL).open('a', encoding='utf-8') as stream:
        stream.write(line + '\n')
        stream.flush()
        os.fsync(stream.fileno())


def read_journal(folder: Path) -> dict[str, Row]:
    """Return the journal's rows by bag, the last one of each bag; a torn last line is skipped."""
    path = folder / JOURNAL
    rows: dict[str, Row] = {}
    if not path.is_file():
        return rows
    with path.open(encoding='utf-8') as stream:
        for line in stream:
            try:
                row = json.loads(line)
            except ValueError:  # a line cut short by a kill: that bag was not done
                continue
            if isinstance(row, dict) and isinstance(row.get('bag'), str):
                rows[row['bag']] = row
    return rows


def write_tables(folder: Path, rows: Iterable[Row], *, parquet: bool = True) -> list[str]:
    """
    Write ``fleet.csv`` (and ``fleet.parquet``) atomically, rows sorted by bag.

    Return the warnings to show: parquet is skipped, with one, when pyarrow is missing.
    """
    ordered = sorted(rows, key=lambda row: row['bag'])
    _replace(folder / 'fleet.csv', lambda path: _write_csv(path, ordered))
    if not parquet:
        return []
    try:
        import pyarrow  # noqa: F401 (only to say so when it is missing)
    except ImportError:
        return ['fleet.parquet not written: pyarrow is not installed (pip install '
                "'rps_force_monitor[fleet]')"]
    _replace(folder / 'fleet.parquet', lambda path: _write_parquet(path, ordered))
    return []


def _replace(path: Path, write: Any) -> None:
    temporary = path.with_name(f'.{path.name}.partial-{os.getpid()}')
    try:
        write(temporary)
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


def _cell(value: Any) -> str:
    if value is None:
        return ''
    if isinstance(value, float):
        return repr(value)  # the shortest text that reads back as the same double
    return str(value)


def _write_csv(path: Path, rows: list[Row]) -> None:
    with path.open('x', newline='', encoding='utf-8') as stream:
        writer = csv.writer(stream)
        writer.writerow([name for name, _ in COLUMNS])
        for row in rows:
            writer.writerow([_cell(row.get(name)) for name, _ in COLUMNS])
        stream.flush()
        os.fsync(stream.fileno())


def _write_parquet(path: Path, rows: list[Row]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    kinds = {str: pa.string(), int: pa.int64(), float: pa.float64()}
    table = pa.table({name: pa.array([row.get(name) for row in rows], type=kinds[kind])
                      for name, kind in COLUMNS})
    pq.write_table(table, path)


def read_csv(path: Path) -> list[Row]:
    """Read ``fleet.csv`` back, each cell as its column's type (None where empty)."""
    with path.open(newline='', encoding='utf-8') as stream:
        return [{name: (None if text == '' and _TYPES.get(name, str) is not str
                        else _TYPES.get(name, str)(text)) for name, text in row.items()}
                for row in csv.DictReader(stream)]
