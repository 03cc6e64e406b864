"""
The fleet table: a row per bag, its columns, the journal of finished rows, CSV and parquet.

Every column is named and explained in docs/interfaces.md section 3.6. A finished
bag's row is appended to the journal ``fleet-rows.jsonl`` (one JSON line, flushed to
disk) as soon as its task returns; ``fleet.csv`` and ``fleet.parquet`` are rebuilt
from the journal, each written under a temporary name and renamed into place, so
either is always a whole table. A rerun reads the journal to skip the bags done.

The fatigue counts: each row has every signal's DEL at every Wöhler exponent, and the
journal keeps the row's damage sums (``fatigue``: cycles, largest range and D_m = sum
n S^m per signal), from which ``machines.csv`` and ``machines.parquet`` give each
machine's total: the damage sums of its bags added (never their DELs averaged), the
DEL of the total and, with S-N curves, Miner's sum.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
import csv
from decimal import Decimal
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from rps_force_monitor.bag.reports import ReplaySummary
from rps_force_monitor.cli.outputs import remove_stale_partials
from rps_force_monitor.monitoring.diagnostics import LOAD_KEYS
from rps_force_monitor.monitoring.fatigue import (
    DEFAULT_EXPONENTS, equivalent_load, exponent_label, miner_sum, SignalFatigue, SIGNALS,
    SnCurve, sum_fatigue)

__all__ = ['COLUMNS', 'JOURNAL', 'LOAD_COLUMNS', 'Row', 'STATUS_ERROR', 'STATUS_OK',
           'STATUS_NOTHING_SOLVED', 'STATUS_REFUSALS', 'append_journal', 'columns',
           'fatigue_of', 'machine_columns',
           'machine_rows', 'read_csv', 'read_journal', 'seconds', 'summary_columns',
           'time_above',
           'write_tables']

Row = dict[str, Any]

STATUS_OK, STATUS_REFUSALS, STATUS_ERROR = 'ok', 'refusals', 'error'
STATUS_NOTHING_SOLVED = 'nothing_solved'  # replayed, but not one cycle solved
JOURNAL = 'fleet-rows.jsonl'
# (name, type): str, int or float; a missing value is None (an empty CSV cell, a parquet null).
_HEAD: list[tuple[str, type]] = [
    ('bag', str), ('machine', str), ('status', str), ('error', str),
    ('start_s', Decimal), ('end_s', Decimal), ('cycles', int), ('solved', int), ('refused', int),
    ('refusals', str), ('time_jumps', int), ('wrenches', int), ('wrenches_rejected', int),
    ('condition_number_max', float), ('contacts', int), ('peak_fraction', float),
    ('peak_load', str)]
# Per load of LOAD_KEYS, in its order.
LOAD_COLUMNS: list[tuple[str, type]] = [
    ('peak', float), ('peak_stamp_ns', int), ('peak_fraction', float),
    ('above_warn_s', float), ('above_error_s', float)]
_TAIL: list[tuple[str, type]] = [
    ('output', str), ('size_bytes', int), ('mtime_ns', int), ('options_hash', str),
    ('replay_s', float)]


def columns(exponents: Sequence[float] = DEFAULT_EXPONENTS) -> list[tuple[str, type]]:
    """Return the table's columns: with every signal's DEL at each of ``exponents``."""
    return _HEAD + [(f'{key}_{suffix}', kind) for key in LOAD_KEYS
                    for suffix, kind in LOAD_COLUMNS] + [
        (f'{s.name}_del_m{exponent_label(m)}', float) for s in SIGNALS for m in exponents
    ] + _TAIL


COLUMNS: list[tuple[str, type]] = columns()
_TYPES = dict(COLUMNS)
_EXACT = [name for name, kind in COLUMNS if kind is Decimal]
_MACHINE_HEAD: list[tuple[str, type]] = [
    ('machine', str), ('bags', int), ('solved', int), ('duration_s', Decimal),
    ('miner_max', float), ('miner_max_signal', str)]


def machine_columns(exponents: Sequence[float] = DEFAULT_EXPONENTS) -> list[tuple[str, type]]:
    """Return the columns of ``machines.csv``: a machine's totals, signal by signal."""
    out = list(_MACHINE_HEAD)
    for s in SIGNALS:
        out += [(f'{s.name}_cycles', float), (f'{s.name}_max_range', float)]
        for m in exponents:
            out += [(f'{s.name}_damage_m{exponent_label(m)}', float),
                    (f'{s.name}_del_m{exponent_label(m)}', float)]
        out.append((f'{s.name}_miner', float))
    return out


def _column_type(name: str) -> type:
    """Return a column's type: those of both tables, a signal's numbers float."""
    kind = _TYPES.get(name) or dict(_MACHINE_HEAD).get(name)
    if kind is not None:
        return kind
    return float if any(name.startswith(s.name + '_') for s in SIGNALS) else str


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
        'status': (STATUS_NOTHING_SOLVED if summary.nothing_solved else STATUS_OK
                   if summary.complete else STATUS_REFUSALS),
        'error': '; '.join(filter(None, [summary.salvaged, summary.wrong_setup and
                                         f'wrong setup? {summary.wrong_setup}'])),
        'cycles': summary.joint_states, 'solved': summary.solved, 'refused': refused,
        'refusals': ';'.join(f'{reason}:{n}' for reason, n in sorted(summary.refused.items())),
        'time_jumps': summary.time_jumps, 'wrenches': summary.wrenches,
        'wrenches_rejected': sum(summary.wrenches_rejected.values()),
        'condition_number_max': _finite(summary.condition_number_max),
        'contacts': None if summary.contacts is None else len(summary.contacts)}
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
    if summary.fatigue:
        for signal in summary.fatigue:
            for m, value in zip(signal.exponents, signal.equivalent_loads()):
                row[f'{signal.name}_del_m{exponent_label(m)}'] = value
        first = summary.fatigue[0]
        row['fatigue'] = {'exponents': list(first.exponents), 'n_ref': first.n_ref,
                          'signals': {s.name: [s.cycles, s.max_range, *s.damage]
                                      for s in summary.fatigue}}
    return row


def fatigue_of(row: Row) -> list[SignalFatigue] | None:
    """Return a row's fatigue counts (from its ``fatigue`` field), None when it has none."""
    payload = row.get('fatigue')
    if not isinstance(payload, dict):
        return None
    exponents = tuple(float(m) for m in payload['exponents'])
    signals = payload['signals']
    return [SignalFatigue(s.name, s.unit, s.kind, float(signals[s.name][0]),
                          float(signals[s.name][1]), exponents,
                          tuple(float(d) for d in signals[s.name][2:]),
                          float(payload['n_ref'])) for s in SIGNALS]


def machine_rows(rows: Iterable[Row], exponents: Sequence[float] = DEFAULT_EXPONENTS,
                 curves: dict[str, SnCurve] | None = None) -> list[Row]:
    """
    Return a row per machine: its bags' fatigue counts added, sorted by machine.

    Bags in ``error`` (or without counts) are left out. Per signal: the cycles and the
    damage sums D_m of its bags added, the largest range, DEL_m = (D_m / N_ref)^(1/m)
    of the added sums, and with a curve (``curves`` by signal) Miner's sum
    D_m / (n_ref s_ref^m) at the curve's exponent; ``miner_max`` is the largest.
    """
    wanted = tuple(float(m) for m in exponents)
    parts: dict[str, list[tuple[Row, list[SignalFatigue]]]] = {}
    for row in rows:
        counts = fatigue_of(row) if row.get('status') != STATUS_ERROR else None
        if counts is not None:
            parts.setdefault(str(row.get('machine') or ''), []).append((row, counts))
    out = []
    for machine in sorted(parts):
        bags = parts[machine]
        total = sum_fatigue(counts for _, counts in bags)
        spans = [Decimal(r['end_s']) - Decimal(r['start_s']) for r, _ in bags
                 if r.get('start_s') is not None and r.get('end_s') is not None]
        machine_row: Row = {'machine': machine, 'bags': len(bags),
                            'solved': sum(int(r.get('solved') or 0) for r, _ in bags),
                            'duration_s': sum(spans) if spans else None}
        worst: tuple[float, str] | None = None
        for signal in total:
            at = {m: k for k, m in enumerate(signal.exponents)}
            machine_row[f'{signal.name}_cycles'] = signal.cycles
            machine_row[f'{signal.name}_max_range'] = signal.max_range
            for m in wanted:
                label = exponent_label(m)
                damage = signal.damage[at[m]] if m in at else None
                machine_row[f'{signal.name}_damage_m{label}'] = damage
                machine_row[f'{signal.name}_del_m{label}'] = (
                    None if damage is None else equivalent_load(damage, m, signal.n_ref))
            curve = (curves or {}).get(signal.name)
            miner = (miner_sum(signal.damage[at[curve.m]], curve)
                     if curve is not None and curve.m in at else None)
            machine_row[f'{signal.name}_miner'] = miner
            if miner is not None and (worst is None or miner > worst[0]):
                worst = (miner, signal.name)
        machine_row['miner_max'], machine_row['miner_max_signal'] = (
            worst if worst is not None else (None, ''))
        out.append(machine_row)
    return out


def _finite(x: float) -> float | None:
    return None if math.isnan(x) else float(x)


def append_journal(folder: Path, row: Row,
                   exponents: Sequence[float] = DEFAULT_EXPONENTS) -> None:
    """Append a finished bag's row and its damage sums to the journal, on disk at return."""
    line = json.dumps({**{name: row.get(name) for name, _ in columns(exponents)},
                       'fatigue': row.get('fatigue')}, allow_nan=False,
                      default=_exact_text)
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
                for name in _EXACT:
                    if row.get(name) is not None:
                        row[name] = Decimal(str(row[name]))
                rows[row['bag']] = row
    return rows


def write_tables(folder: Path, rows: Iterable[Row], *, parquet: bool = True,
                 exponents: Sequence[float] = DEFAULT_EXPONENTS,
                 curves: dict[str, SnCurve] | None = None) -> list[str]:
    """
    Write ``fleet.csv`` and ``machines.csv`` (and their ``.parquet``) atomically.

    Bags sorted by bag, machines by machine (:func:`machine_rows`, ``curves`` by
    signal). Return the warnings to show: parquet is skipped, with one, when pyarrow is
    missing.
    """
    ordered = sorted(rows, key=lambda row: row['bag'])
    machines = machine_rows(ordered, exponents, curves)
    tables = [('fleet', columns(exponents), ordered),
              ('machines', machine_columns(exponents), machines)]
    for name, names, content in tables:
        _replace(folder / f'{name}.csv',
                 lambda path, n=names, c=content: _write_csv(path, c, n))
    if not parquet:
        return []
    try:
        import pyarrow  # noqa: F401 (only to say so when it is missing)
    except ImportError:
        return ['fleet.parquet and machines.parquet not written: pyarrow is not installed '
                '(pip install pyarrow; the fleet extra has it)']
    for name, names, content in tables:
        _replace(folder / f'{name}.parquet',
                 lambda path, n=names, c=content: _write_parquet(path, c, n))
    return []


def _replace(path: Path, write: Any) -> None:
    temporary = path.with_name(f'.{path.name}.partial-{os.getpid()}')
    remove_stale_partials(path)
    try:
        write(temporary)
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


def seconds(ns: int) -> Decimal:
    """Return a time in integer nanoseconds as exact seconds, nine decimals."""
    return Decimal(int(ns)).scaleb(-9)


def _exact_text(value: Any) -> str:
    """Return a Decimal's exact text for JSON (read back by the column's type)."""
    if isinstance(value, Decimal):
        return _cell(value)
    raise TypeError(f'{type(value).__name__} is not a column type')


def _cell(value: Any) -> str:
    if value is None:
        return ''
    if isinstance(value, float):
        return repr(value)  # the shortest text that reads back as the same double
    if isinstance(value, Decimal):
        return format(value, 'f')  # 1700000004.995000000, never 1.7E+9
    return str(value)


def _write_csv(path: Path, rows: list[Row], names: list[tuple[str, type]]) -> None:
    with path.open('x', newline='', encoding='utf-8') as stream:
        writer = csv.writer(stream, lineterminator='\n')
        writer.writerow([name for name, _ in names])
        for row in rows:
            writer.writerow([_cell(row.get(name)) for name, _ in names])
        stream.flush()
        os.fsync(stream.fileno())


def _write_parquet(path: Path, rows: list[Row], names: list[tuple[str, type]]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    kinds = {str: pa.string(), int: pa.int64(), float: pa.float64(),
             Decimal: pa.decimal128(38, 9)}  # seconds, to the nanosecond
    table = pa.table({name: pa.array([row.get(name) for row in rows], type=kinds[kind])
                      for name, kind in names})
    pq.write_table(table, path)


def read_csv(path: Path) -> list[Row]:
    """Read ``fleet.csv`` or ``machines.csv`` back, each cell as its column's type."""
    with path.open(newline='', encoding='utf-8') as stream:
        rows = list(csv.DictReader(stream))
    if not rows:
        return []
    kinds = {name: _column_type(name) for name in rows[0]}
    return [{name: (None if text == '' and kinds[name] is not str else kinds[name](text))
             for name, text in row.items()} for row in rows]
