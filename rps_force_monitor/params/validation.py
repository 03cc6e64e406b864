"""Parameter values checked against their tables: types, ranges, unknown keys, inertia."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import difflib
import math
from typing import Any

import numpy as np
from rps_force_monitor.errors import ConfigError, MissingParameterError
from rps_force_monitor.params.tables import (
    PARAMETERS, ParameterSpec, ROS_PARAMETERS, SENSOR_FRAME_KEYS, sensor_frame_parameters)


def per_limb_rows(values: Sequence[float], width: int) -> tuple[tuple[float, ...], ...]:
    """Split a flat list into rows of ``width``: one row for all limbs, or one per limb."""
    rows = [tuple(values[k:k + width]) for k in range(0, len(values), width)]
    return tuple(rows * 3 if len(rows) == 1 else rows)


def inertia_matrix(urdf: Sequence[float]) -> list[list[float]]:
    """Return the symmetric 3x3 tensor of URDF-ordered [ixx, ixy, ixz, iyy, iyz, izz]."""
    ixx, ixy, ixz, iyy, iyz, izz = urdf
    return [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]


# Relative to the largest principal moment: how far rounding in a tensor's given digits
# may take a moment below zero or past the sum of the other two (a rod's tensor, say,
# meets the triangle inequality with equality).
INERTIA_TOLERANCE = 1e-9


def check_inertia(name: str, urdf: Sequence[float]) -> None:
    """Check a tensor is physical: positive semi-definite, its principal moments a triangle."""
    if len(urdf) != 6:
        raise ConfigError(f'parameter {name!r}: expected 6 values per tensor, got {len(urdf)}')
    moments = sorted(float(x) for x in np.linalg.eigvalsh(np.array(inertia_matrix(urdf))))
    slack = INERTIA_TOLERANCE * abs(moments[-1])  # 0 for a massless body's zero tensor
    if moments[0] < -slack or moments[2] > moments[0] + moments[1] + slack:
        raise ConfigError(f'parameter {name!r} = {list(urdf)}: not a physical inertia tensor '
                          f'(principal moments {", ".join(f"{m:.4g}" for m in moments)} must be '
                          '>= 0, none larger than the sum of the other two)')


def spec_of(key: str) -> ParameterSpec | None:
    """Return the spec of a typed key: the package's, a ROS node's or a sensor frame's."""
    spec = PARAMETERS.get(key) or ROS_PARAMETERS.get(key)
    parts = key.split('.')
    if spec is None and len(parts) == 3 and parts[0] == 'sensor_frames':
        spec = sensor_frame_parameters(parts[1]).get(key)
    return spec


def check_known(key: str, params: Mapping[str, Any] | None = None) -> None:
    """
    Refuse a key no part of the node reads, with the nearest known key when there is one.

    ``qos_overrides.*`` are rclpy's (the node checks those of its own topics). With
    ``params``, a sensor frame's keys are known only when ``sensor_frame_names`` lists it.
    """
    if key.startswith('qos_overrides.'):
        return
    parts = key.split('.')
    frame = parts[1] if len(parts) == 3 and parts[0] == 'sensor_frames' else None
    if frame is not None and parts[2] in SENSOR_FRAME_KEYS:
        listed = (params or {}).get('sensor_frame_names') or ()
        if params is None or not isinstance(listed, (list, tuple)) or frame in listed:
            return  # a mistyped sensor_frame_names is refused as such
        raise ConfigError(f'parameter {key!r} is not known: {frame!r} is not in '
                          "'sensor_frame_names'")
    if spec_of(key) is not None:
        return
    candidates = ([f'sensor_frames.{frame}.{name}' for name in SENSOR_FRAME_KEYS]
                  if frame is not None else [*PARAMETERS, *ROS_PARAMETERS])
    close = difflib.get_close_matches(key, candidates, n=1, cutoff=0.75)
    raise ConfigError(f'parameter {key!r} is not known'
                      + (f': did you mean {close[0]!r}?' if close else ''))


def known_values(params: Mapping[str, Any], table: Mapping[str, ParameterSpec]) -> dict[str, Any]:
    """Coerce the values of ``table``'s keys; any key no part of the node reads is an error."""
    values: dict[str, Any] = {}
    for key, raw in params.items():
        if key in table:
            if raw is not None:  # a ROS parameter declared without a value
                values[key] = coerce(table[key], raw)
        elif key not in PARAMETERS and key not in ROS_PARAMETERS:
            check_known(key, params)
    missing = [s.name for s in table.values() if s.default is None and s.name not in values]
    if missing:
        raise MissingParameterError(f'missing required parameter(s): {", ".join(missing)}')
    return values


def check_parameter_types(params: Mapping[str, Any], source: str) -> None:
    """
    Check one source's keys and the type of each value, before any other source overrides it.

    ``source`` (``"parameters file 'a.yaml'"``, ``'-p base_radius:=abc'``) ends the
    message. Ranges and the relations between keys are checked on the merged values.
    """
    for key, raw in params.items():
        try:
            check_known(key)
            spec = spec_of(key)
            if spec is not None:
                coerce(spec, raw, key)
        except ConfigError as err:
            raise ConfigError(f'{err} ({source})') from err


def check_fields(record: Any, table: Mapping[str, ParameterSpec]) -> None:
    """Range-check every numeric field of a configuration record against its spec."""
    for spec in table.values():
        value = getattr(record, spec.name)
        _check_numbers(spec, value, value)


def coerce(spec: ParameterSpec, raw: Any, key: str | None = None) -> Any:
    key = key or spec.name

    def number(x: Any) -> float:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise ConfigError(f'parameter {key!r} = {raw!r}: expected a number')
        return float(x)

    if spec.kind == 'integer':
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise ConfigError(f'parameter {key!r} = {raw!r}: expected an integer')
        return raw
    if spec.kind == 'double':
        return number(raw)
    if spec.kind == 'bool':
        if not isinstance(raw, bool):
            raise ConfigError(f'parameter {key!r} = {raw!r}: expected true or false')
        return raw
    if spec.kind == 'string':
        if not isinstance(raw, str):
            raise ConfigError(f'parameter {key!r} = {raw!r}: expected a string')
        return raw
    if spec.kind == 'string_array':
        if not isinstance(raw, (list, tuple)) or not all(isinstance(x, str) for x in raw):
            raise ConfigError(f'parameter {key!r} = {raw!r}: expected a list of strings')
        values: list[Any] = list(raw)
    elif isinstance(raw, (int, float)) and not isinstance(raw, bool):
        values = [number(raw)]
    elif isinstance(raw, (list, tuple)):
        values = [number(x) for x in raw]
    else:
        raise ConfigError(f'parameter {key!r} = {raw!r}: expected a list of numbers')
    if spec.lengths and len(values) not in spec.lengths:
        allowed = ' or '.join(str(n) for n in spec.lengths)
        raise ConfigError(f'parameter {key!r} = {raw!r}: expected {allowed} values, '
                          f'got {len(values)}')
    return values


def check_value(spec: ParameterSpec, raw: Any, key: str | None = None) -> Any:
    """Coerce one value and check its range, alone (the relations between keys are not)."""
    value = coerce(spec, raw, key)
    _check_numbers(spec, value, raw, key)
    return value


def _check_numbers(spec: ParameterSpec, value: Any, whole: Any, key: str | None = None) -> None:
    """Range-check a number, or each number of an array (nested or not), against its spec."""
    if spec.kind in ('double', 'integer'):
        _check_range(spec, value, whole, key)
    elif spec.kind == 'double_array':
        for item in _flatten(value):
            _check_range(spec, item, whole, key)


def _flatten(value: Any) -> list[float]:
    if isinstance(value, (list, tuple)):
        return [x for item in value for x in _flatten(item)]
    return [value]


def _check_range(spec: ParameterSpec, item: Any, whole: Any, key: str | None = None) -> None:
    key = key or spec.name
    if not isinstance(item, (int, float)) or isinstance(item, bool):
        raise ConfigError(f'parameter {key!r} = {whole!r}: expected a number')
    if not math.isfinite(item):
        raise ConfigError(f'parameter {key!r} = {whole!r}: must be finite')
    below = item <= spec.minimum if spec.exclusive_minimum else item < spec.minimum
    if below or item > spec.maximum:
        raise ConfigError(f'parameter {key!r} = {whole!r}: allowed range is '
                          f'{spec.interval()}')
