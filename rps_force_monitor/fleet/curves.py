"""
The fleet's S-N curves (``--sn-curve FILE``): a curve per joint load kind or per signal.

A curve is N(S) = n_ref (s_ref / S)^m, S a range (peak to peak, as the rainflow counts
give it), ``s_ref`` the range that lasts ``n_ref`` cycles (default 1e6). The file is YAML,
a mapping of keys to ``{s_ref: ..., m: ..., n_ref: ...}``, or CSV with the columns
``key,s_ref,m`` and optionally ``n_ref``. A key is a signal
(:data:`~rps_force_monitor.monitoring.fatigue.SIGNALS`, ``limb1_revolute_torque_v``)
or a kind (:data:`~rps_force_monitor.monitoring.fatigue.KINDS`, ``revolute_torque``:
every limb and component of it); a signal's own key wins over its kind's. A signal
with neither has no Miner sum.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from rps_force_monitor.errors import ConfigError
from rps_force_monitor.monitoring.fatigue import KINDS, N_REF, SIGNALS, SnCurve

__all__ = ['curve_exponents', 'read_sn_curves', 'signal_curves']

_KEYS = {s.name for s in SIGNALS} | set(KINDS)


def read_sn_curves(path: Path) -> dict[str, SnCurve]:
    """Return the file's curves by key (signal or kind); ConfigError naming what is wrong."""
    where = f'--sn-curve {str(path)!r}'
    entries: dict[str, dict[str, Any]] = {}
    if path.suffix.lower() == '.csv':
        try:
            with path.open(newline='', encoding='utf-8') as stream:
                reader = csv.DictReader(stream)
                if not reader.fieldnames or not {'key', 's_ref', 'm'} <= set(reader.fieldnames):
                    raise ConfigError(f'{where}: a CSV needs the columns key, s_ref, m '
                                      '(and optionally n_ref)')
                for line in reader:
                    key = (line.get('key') or '').strip()
                    if key in entries:
                        raise ConfigError(f'{where}: key {key!r} given twice')
                    entries[key] = {k: v for k, v in line.items()
                                    if k != 'key' and v not in (None, '')}
        except OSError as err:
            raise ConfigError(f'{where}: {err.strerror or err}') from err
    else:
        from rps_force_monitor.params.file import read_yaml_file
        content = read_yaml_file(path, '--sn-curve')
        if not isinstance(content, dict) or not all(isinstance(v, dict)
                                                    for v in content.values()):
            raise ConfigError(f'{where}: expected a mapping of keys to '
                              '{s_ref: RANGE, m: EXPONENT[, n_ref: CYCLES]}')
        entries = {str(k): v for k, v in content.items()}
    if not entries:
        raise ConfigError(f'{where}: no curve')
    return {key: _curve(key, values, where) for key, values in entries.items()}


def _curve(key: str, values: dict[str, Any], where: str) -> SnCurve:
    if key not in _KEYS:
        raise ConfigError(f'{where}: unknown key {key!r}: a signal (limb1_revolute_torque_v, '
                          f'...) or one of {", ".join(KINDS)}')
    unknown = set(values) - {'s_ref', 'm', 'n_ref'}
    if unknown:
        raise ConfigError(f'{where}: {key}: unknown field(s) {", ".join(sorted(unknown))}')
    numbers: dict[str, float] = {}
    for field, default in (('s_ref', None), ('m', None), ('n_ref', N_REF)):
        raw = values.get(field, default)
        try:
            number = float(raw) if raw is not None and not isinstance(raw, bool) else math.nan
        except (TypeError, ValueError):
            number = math.nan
        if not (number > 0 and math.isfinite(number)):
            raise ConfigError(f'{where}: {key}: {field} must be a positive number, not {raw!r}')
        numbers[field] = number
    return SnCurve(numbers['s_ref'], numbers['m'], numbers['n_ref'])


def signal_curves(curves: dict[str, SnCurve]) -> dict[str, SnCurve]:
    """Return each signal's curve (its own, else its kind's); signals without one left out."""
    out = {}
    for s in SIGNALS:
        curve = curves.get(s.name, curves.get(s.kind))
        if curve is not None:
            out[s.name] = curve
    return out


def curve_exponents(curves: dict[str, SnCurve]) -> tuple[float, ...]:
    """Return the curves' exponents, each once, in file order."""
    return tuple(dict.fromkeys(c.m for c in curves.values()))
