"""
The package's parameters: declared once, read from a ROS 2 parameters file, validated.

Every parameter is declared in :data:`PARAMETERS` with its type, default, range and
description: the mechanism's (:data:`MECHANISM_PARAMETERS`, read into
:class:`MechanismConfig`) and the monitoring cycle's (:data:`MONITOR_PARAMETERS`,
read into :class:`MonitorConfig`). The node declares its ROS parameters from the
same tables and hands their values to the same validation as the offline tools, so
the live node, the replay tool and the solve tool can never disagree about a key,
a value or a range.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import dataclasses
import difflib
import math
from pathlib import Path
import re
import sys
from typing import Any

import numpy as np
from rps_force_monitor.errors import ConfigError
import yaml

__all__ = [
    'MECHANISM_PARAMETERS',
    'MONITOR_PARAMETERS',
    'PARAMETERS',
    'MechanismConfig',
    'MonitorConfig',
    'ParameterSpec',
    'SensorFrame',
    'read_params_file',
    'share_directory',
]

NODE_NAME = 'rps_force_monitor'
_INF = math.inf


@dataclasses.dataclass(frozen=True)
class ParameterSpec:
    """One declared parameter: what it means and which values it admits."""

    name: str
    kind: str  # 'double', 'integer', 'bool', 'string', 'double_array' or 'string_array'
    default: Any  # None: required
    description: str
    minimum: float = -_INF
    maximum: float = _INF
    exclusive_minimum: bool = False
    lengths: tuple[int, ...] = ()  # admitted array lengths for 'double_array'
    read_only: bool = True

    def interval(self) -> str:
        """Return the admitted range in interval notation, ``(0, inf)`` say."""
        low = '(' if self.exclusive_minimum else '['
        high = ']' if math.isfinite(self.maximum) else ')'
        return f'{low}{self.minimum:g}, {self.maximum:g}{high}'


MECHANISM_PARAMETERS: dict[str, ParameterSpec] = {
    spec.name: spec
    for spec in (
        ParameterSpec('base_radius', 'double', None,
                      'Circumradius R of the base triangle A1 A2 A3 (m).',
                      minimum=0.0, exclusive_minimum=True),
        ParameterSpec('platform_radius', 'double', None,
                      'Circumradius r of the platform triangle a1 a2 a3 (m).',
                      minimum=0.0, exclusive_minimum=True),
        ParameterSpec('limb_angles_deg', 'double_array', [0.0, 240.0, 120.0],
                      'Angle theta_i of limb i about the base z axis (deg); the three must be '
                      '120 deg apart. The paper numbers them (0, 240, 120).',
                      lengths=(3,)),
        ParameterSpec('link_s_length', 'double', None,
                      'Length l_s of link s, from the R joint at A_i along the leg (m).',
                      minimum=0.0, exclusive_minimum=True),
        ParameterSpec('link_t_length', 'double', None,
                      'Length l_t of link t, from the S joint at a_i back along the leg (m).',
                      minimum=0.0, exclusive_minimum=True),
        ParameterSpec('leg_length_range', 'double_array', [],
                      'Stroke of the actuators: the leg lengths L_i admitted, [min, max] (m); '
                      'a length outside is refused as beyond_stroke. Default [0, l_s + l_t]: '
                      'the two links of a leg must overlap to be connected.',
                      minimum=0.0, lengths=(0, 2)),
        ParameterSpec('platform_mass', 'double', 0.0, 'Mass of the platform (kg).',
                      minimum=0.0),
        ParameterSpec('link_s_mass', 'double_array', [0.0],
                      'Mass of link s (kg): one value for all limbs or one per limb.',
                      minimum=0.0, lengths=(1, 3)),
        ParameterSpec('link_t_mass', 'double_array', [0.0],
                      'Mass of link t (kg): one value for all limbs or one per limb.',
                      minimum=0.0, lengths=(1, 3)),
        ParameterSpec('platform_mass_centre', 'double_array', [0.0, 0.0, 0.0],
                      'Mass centre of the platform in platform coordinates (m).',
                      lengths=(3,)),
        ParameterSpec('link_s_mass_centre', 'double_array', [],
                      'Mass centre of link s in leg-frame axes from A_i (m): three values for '
                      'all limbs or nine (limb by limb). Default (0, 0, l_s / 2).',
                      lengths=(0, 3, 9)),
        ParameterSpec('link_t_mass_centre', 'double_array', [],
                      'Mass centre of link t in leg-frame axes from a_i (m): three values for '
                      'all limbs or nine (limb by limb). Default (0, 0, -l_t / 2).',
                      lengths=(0, 3, 9)),
        ParameterSpec('platform_inertia', 'double_array', [0.0] * 6,
                      'Inertia tensor of the platform about its mass centre in platform axes, '
                      'URDF order [ixx, ixy, ixz, iyy, iyz, izz] (kg m^2).', lengths=(6,)),
        ParameterSpec('link_s_inertia', 'double_array', [0.0] * 6,
                      'Inertia tensor of link s about its mass centre in leg-frame axes, URDF '
                      'order (kg m^2): six values for all limbs or eighteen (limb by limb).',
                      lengths=(6, 18)),
        ParameterSpec('link_t_inertia', 'double_array', [0.0] * 6,
                      'Inertia tensor of link t about its mass centre in leg-frame axes, URDF '
                      'order (kg m^2): six values for all limbs or eighteen (limb by limb).',
                      lengths=(6, 18)),
        ParameterSpec('gravity', 'double_array', [0.0, 0.0, -9.81],
                      'Gravitational acceleration in base axes (m/s^2).', lengths=(3,)),
        ParameterSpec('condition_number_limit', 'double', 1000.0,
                      'Poses whose platform main-pair system has a 1-norm condition number '
                      'above this are refused as singular.', minimum=1.0,
                      exclusive_minimum=True),
        ParameterSpec('fk_tolerance', 'double', 1e-12,
                      'Forward kinematics stops when every platform side closes to this (m).',
                      minimum=0.0, exclusive_minimum=True, maximum=1e-3),
        ParameterSpec('fk_max_iterations', 'integer', 50,
                      'Newton iterations forward kinematics may take before it gives up.',
                      minimum=1, maximum=1000),
    )
}

_RATING = 'Rated load for the diagnostics, 0 for none: '
MONITOR_PARAMETERS: dict[str, ParameterSpec] = {
    spec.name: spec
    for spec in (
        ParameterSpec('actuator_joints', 'string_array',
                      ['limb1_prismatic', 'limb2_prismatic', 'limb3_prismatic'],
                      'Names in joint_states of the three actuated prismatic joints, limb 1 '
                      'to 3.', lengths=(3,)),
        ParameterSpec('length_offsets', 'double_array', [0.0, 0.0, 0.0],
                      'Leg length L_i = joint position + offset_i (m).', lengths=(3,)),
        ParameterSpec('wrench_timeout', 'double', 0.05,
                      'A platform wrench is fresh for a cycle when its stamp is no older than '
                      "this before the cycle's joint_states stamp (s).", minimum=0.0),
        ParameterSpec('platform_wrench_required', 'bool', True,
                      'Refuse cycles without a fresh platform wrench; false: solve with gravity '
                      'alone until a wrench arrives, and with the last fresh one after.'),
        ParameterSpec('sensor_frame_names', 'string_array', [],
                      'Wrench sensor frames fixed on the platform, each given by '
                      'sensor_frames.<name>.translation (m, platform coordinates) and '
                      'sensor_frames.<name>.rotation_xyzw (R_platform_sensor).'),
        ParameterSpec('frame_prefix', 'string', '',
                      'Prefix of every published frame id (base, limb{i}_leg_top, ...).'),
        ParameterSpec('actuator_force_rating', 'double', 0.0, _RATING + 'actuators (N).',
                      minimum=0.0),
        ParameterSpec('spherical_force_rating', 'double', 0.0, _RATING + 'S joints (N).',
                      minimum=0.0),
        ParameterSpec('prismatic_force_rating', 'double', 0.0, _RATING + 'P joint forces (N).',
                      minimum=0.0),
        ParameterSpec('prismatic_moment_rating', 'double', 0.0,
                      _RATING + 'P joint moments about A_i (N m).', minimum=0.0),
        ParameterSpec('revolute_force_rating', 'double', 0.0, _RATING + 'R joint forces (N).',
                      minimum=0.0),
        ParameterSpec('revolute_moment_rating', 'double', 0.0,
                      _RATING + 'R joint moments (N m).', minimum=0.0),
        ParameterSpec('load_warn_fraction', 'double', 0.8,
                      'Diagnostics warn when a load exceeds this fraction of its rating.',
                      minimum=0.0, exclusive_minimum=True),
        ParameterSpec('load_error_fraction', 'double', 1.0,
                      'Diagnostics report an error above this fraction of a rating.',
                      minimum=0.0, exclusive_minimum=True),
        ParameterSpec('condition_number_warn', 'double', 100.0,
                      'Diagnostics warn above this condition number (near a singularity).',
                      minimum=1.0),
        ParameterSpec('diagnostics_period', 'double', 1.0,
                      'Seconds between two /diagnostics messages.', minimum=0.01,
                      maximum=3600.0),
        ParameterSpec('input_timeout', 'double', 0.5,
                      'joint_states older than this (node clock, s) are reported stale.',
                      minimum=0.0, exclusive_minimum=True),
        ParameterSpec('hardware_id', 'string', '3rps',
                      'hardware_id of the diagnostic statuses.'),
        ParameterSpec('inertia_enabled', 'bool', False,
                      "Add every body's inertia force and moment (d'Alembert) to the loads: "
                      'leg rates from joint_states velocities, or differentiated.'),
        ParameterSpec('acceleration_filter_time_constant', 'double', 0.005,
                      'Time constant of the first-order low-pass on the differentiated leg '
                      'rates that gives the leg accelerations (s); 0 for none.', minimum=0.0,
                      maximum=10.0),
        ParameterSpec('publish_markers', 'bool', False,
                      'Publish reaction forces as arrows (visualization_msgs/MarkerArray).'),
        ParameterSpec('marker_scale', 'double', 0.002,
                      'Arrow length per newton of the reaction markers (m/N).',
                      minimum=0.0, exclusive_minimum=True),
    )
}

PARAMETERS: dict[str, ParameterSpec] = {**MECHANISM_PARAMETERS, **MONITOR_PARAMETERS}

_SENSOR_FRAME_KEYS = ('translation', 'rotation_xyzw')


@dataclasses.dataclass(frozen=True)
class MechanismConfig:
    """
    The 3-RPS mechanism: geometry (SPEC.md section 1), mass properties and tolerances.

    Build it with :meth:`from_params` or :meth:`from_params_file`; the constructor
    validates every field and names the offending key.
    """

    base_radius: float
    platform_radius: float
    link_s_length: float
    link_t_length: float
    limb_angles_deg: tuple[float, float, float] = (0.0, 240.0, 120.0)
    leg_length_range: tuple[float, ...] = ()  # () -> (0, l_s + l_t)
    platform_mass: float = 0.0
    link_s_mass: tuple[float, float, float] = (0.0, 0.0, 0.0)
    link_t_mass: tuple[float, float, float] = (0.0, 0.0, 0.0)
    platform_mass_centre: tuple[float, float, float] = (0.0, 0.0, 0.0)
    link_s_mass_centre: tuple[tuple[float, float, float], ...] = ()
    link_t_mass_centre: tuple[tuple[float, float, float], ...] = ()
    platform_inertia: tuple[float, ...] = (0.0,) * 6
    link_s_inertia: tuple[tuple[float, ...], ...] = ((0.0,) * 6,) * 3
    link_t_inertia: tuple[tuple[float, ...], ...] = ((0.0,) * 6,) * 3
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    condition_number_limit: float = 1000.0
    fk_tolerance: float = 1e-12
    fk_max_iterations: int = 50

    def __post_init__(self) -> None:
        _check_fields(self, MECHANISM_PARAMETERS)
        self._check_limb_angles()
        self._check_leg_length_range()
        # Fill the link mass-centre defaults (SPEC.md section 1: mid-link).
        if not self.link_s_mass_centre:
            object.__setattr__(self, 'link_s_mass_centre',
                               ((0.0, 0.0, self.link_s_length / 2),) * 3)
        if not self.link_t_mass_centre:
            object.__setattr__(self, 'link_t_mass_centre',
                               ((0.0, 0.0, -self.link_t_length / 2),) * 3)
        for name in ('link_s_mass_centre', 'link_t_mass_centre'):
            value = getattr(self, name)
            if len(value) != 3 or any(len(row) != 3 for row in value):
                raise ConfigError(f'parameter {name!r} = {value!r}: expected three 3-vectors')
        _check_inertia('platform_inertia', self.platform_inertia)
        for name in ('link_s_inertia', 'link_t_inertia'):
            rows = getattr(self, name)
            if len(rows) != 3:
                raise ConfigError(f'parameter {name!r}: expected one tensor or three')
            for row in rows:
                _check_inertia(name, row)

    def _check_limb_angles(self) -> None:
        angles = self.limb_angles_deg
        if len(angles) != 3:
            raise ConfigError(f"parameter 'limb_angles_deg' = {list(angles)}: expected 3 values")
        for i in range(3):
            gap = (angles[(i + 1) % 3] - angles[i]) % 360.0
            if min(abs(gap - 120.0), abs(gap - 240.0)) > 1e-9:
                raise ConfigError(
                    f"parameter 'limb_angles_deg' = {list(angles)}: the limbs must be 120 deg "
                    'apart (a symmetric 3-RPS), for example [0, 240, 120]')

    def _check_leg_length_range(self) -> None:
        stroke = tuple(self.leg_length_range)
        if not stroke:  # the links of a leg overlap, or the leg comes apart
            stroke = (0.0, self.link_s_length + self.link_t_length)
        if len(stroke) != 2:
            raise ConfigError(f"parameter 'leg_length_range' = {list(stroke)}: expected 2 "
                              'values, [min, max] (m)')
        if not stroke[1] > stroke[0]:
            raise ConfigError(f"parameter 'leg_length_range' = {list(stroke)}: the maximum "
                              'must exceed the minimum')
        object.__setattr__(self, 'leg_length_range', (float(stroke[0]), float(stroke[1])))

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> MechanismConfig:
        """Build from a ``ros__parameters`` mapping; unknown keys near a known one are errors."""
        kwargs: dict[str, Any] = {}
        for name, value in _values(params, MECHANISM_PARAMETERS).items():
            if name in ('link_s_mass', 'link_t_mass'):
                value = tuple(value) * 3 if len(value) == 1 else tuple(value)
            elif name in ('link_s_mass_centre', 'link_t_mass_centre'):
                value = _per_limb_rows(value, 3)
            elif name in ('link_s_inertia', 'link_t_inertia'):
                value = _per_limb_rows(value, 6)
            elif isinstance(value, list):
                value = tuple(value)
            kwargs[name] = value
        return cls(**kwargs)

    @classmethod
    def from_params_file(cls, path: str | Path, *, node_name: str = NODE_NAME) -> MechanismConfig:
        """Read a standard ROS 2 parameters file (``/**:`` -> ``ros__parameters:``)."""
        return cls.from_params(read_params_file(path, node_name=node_name))


@dataclasses.dataclass(frozen=True)
class SensorFrame:
    """A wrench sensor frame fixed on the platform: p_platform = translation + R p_sensor."""

    translation: tuple[float, float, float]
    rotation_xyzw: tuple[float, float, float, float]


@dataclasses.dataclass(frozen=True)
class MonitorConfig:
    """
    The monitoring cycle's settings, shared by the live node and the replay tool.

    The fields are the keys of :data:`MONITOR_PARAMETERS`, plus ``sensor_frames``
    built from ``sensor_frame_names`` and the ``sensor_frames.<name>.*`` keys.
    """

    actuator_joints: tuple[str, str, str] = ('limb1_prismatic', 'limb2_prismatic',
                                             'limb3_prismatic')
    length_offsets: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wrench_timeout: float = 0.05
    platform_wrench_required: bool = True
    sensor_frame_names: tuple[str, ...] = ()
    frame_prefix: str = ''
    actuator_force_rating: float = 0.0
    spherical_force_rating: float = 0.0
    prismatic_force_rating: float = 0.0
    prismatic_moment_rating: float = 0.0
    revolute_force_rating: float = 0.0
    revolute_moment_rating: float = 0.0
    load_warn_fraction: float = 0.8
    load_error_fraction: float = 1.0
    condition_number_warn: float = 100.0
    diagnostics_period: float = 1.0
    input_timeout: float = 0.5
    hardware_id: str = '3rps'
    inertia_enabled: bool = False
    acceleration_filter_time_constant: float = 0.005
    publish_markers: bool = False
    marker_scale: float = 0.002
    sensor_frames: Mapping[str, SensorFrame] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_fields(self, MONITOR_PARAMETERS)
        if len(set(self.actuator_joints)) != 3 or not all(self.actuator_joints):
            raise ConfigError(f"parameter 'actuator_joints' = {list(self.actuator_joints)}: "
                              'expected three distinct, non-empty joint names')
        if self.load_error_fraction < self.load_warn_fraction:
            raise ConfigError(f"parameter 'load_error_fraction' = {self.load_error_fraction}: "
                              f"must not be below 'load_warn_fraction' = "
                              f'{self.load_warn_fraction}')
        for name in self.sensor_frame_names:
            if name in ('platform', 'base', ''):
                raise ConfigError(f"parameter 'sensor_frame_names': {name!r} is built in and "
                                  'cannot be redefined')
            if name not in self.sensor_frames:
                raise ConfigError(f"parameter 'sensor_frames.{name}.translation' is missing "
                                  f"for the sensor frame {name!r} of 'sensor_frame_names'")
        for name, frame in self.sensor_frames.items():
            q = frame.rotation_xyzw
            if len(frame.translation) != 3 or len(q) != 4 or not all(
                    map(math.isfinite, tuple(frame.translation) + tuple(q))):
                raise ConfigError(f'sensor frame {name!r}: translation needs 3 finite values, '
                                  'rotation_xyzw 4')
            norm = math.sqrt(sum(x * x for x in q))
            if abs(norm - 1.0) > 1e-6:
                raise ConfigError(f"parameter 'sensor_frames.{name}.rotation_xyzw' = "
                                  f'{list(q)}: not a unit quaternion (norm {norm:.6g})')

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> MonitorConfig:
        """Build from a ``ros__parameters`` mapping (flattened: ``a.b`` keys)."""
        kwargs: dict[str, Any] = {}
        for name, value in _values(params, MONITOR_PARAMETERS).items():
            kwargs[name] = tuple(value) if isinstance(value, list) else value
        frames = {}
        for name in kwargs.get('sensor_frame_names', ()):
            specs = sensor_frame_parameters(name)
            if any(spec.default is None and key not in params for key, spec in specs.items()):
                continue  # __post_init__ names the missing key
            translation, rotation = (_coerce(spec, params.get(key, spec.default), key)
                                     for key, spec in specs.items())
            frames[name] = SensorFrame(tuple(translation), tuple(rotation))  # type: ignore
        return cls(sensor_frames=frames, **kwargs)

    @classmethod
    def from_params_file(cls, path: str | Path, *, node_name: str = NODE_NAME) -> MonitorConfig:
        """Read a standard ROS 2 parameters file (``/**:`` -> ``ros__parameters:``)."""
        return cls.from_params(read_params_file(path, node_name=node_name))


def _per_limb_rows(values: Sequence[float], width: int) -> tuple[tuple[float, ...], ...]:
    """Split a flat list into rows of ``width``: one row for all limbs, or one per limb."""
    rows = [tuple(values[k:k + width]) for k in range(0, len(values), width)]
    return tuple(rows * 3 if len(rows) == 1 else rows)


def inertia_matrix(urdf: Sequence[float]) -> list[list[float]]:
    """Return the symmetric 3x3 tensor of URDF-ordered [ixx, ixy, ixz, iyy, iyz, izz]."""
    ixx, ixy, ixz, iyy, iyz, izz = urdf
    return [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]


def _check_inertia(name: str, urdf: Sequence[float]) -> None:
    """Check a tensor is physical: positive semi-definite, its principal moments a triangle."""
    if len(urdf) != 6:
        raise ConfigError(f'parameter {name!r}: expected 6 values per tensor, got {len(urdf)}')
    moments = sorted(float(x) for x in np.linalg.eigvalsh(np.array(inertia_matrix(urdf))))
    scale = max(abs(moments[-1]), 1e-12)
    if moments[0] < -1e-9 * scale or moments[2] > moments[0] + moments[1] + 1e-9 * scale:
        raise ConfigError(f'parameter {name!r} = {list(urdf)}: not a physical inertia tensor '
                          f'(principal moments {", ".join(f"{m:.4g}" for m in moments)} must be '
                          '>= 0, none larger than the sum of the other two)')


def sensor_frame_parameters(name: str) -> dict[str, ParameterSpec]:
    """Return the two parameters of one sensor frame, translation (required) then rotation."""
    translation, rotation = (f'sensor_frames.{name}.{key}' for key in _SENSOR_FRAME_KEYS)
    return {
        translation: ParameterSpec(translation, 'double_array', None,
                                   f'Origin of sensor frame {name} in platform coordinates (m).',
                                   lengths=(3,)),
        rotation: ParameterSpec(rotation, 'double_array', [0.0, 0.0, 0.0, 1.0],
                                f'R_platform_sensor of sensor frame {name}, unit quaternion '
                                '(x, y, z, w).', lengths=(4,)),
    }


# Parameters every ROS 2 node has (rclpy declares them); a parameters file may set them.
ROS_PARAMETERS: dict[str, ParameterSpec] = {
    spec.name: spec
    for spec in (
        ParameterSpec('use_sim_time', 'bool', False,
                      'Take the time from /clock (a replay publishing it) instead of the system '
                      'clock.'),
        ParameterSpec('start_type_description_service', 'bool', True,
                      'Offer the type_description service of the node (ROS 2).'),
    )
}


def _spec_of(key: str) -> ParameterSpec | None:
    """Return the spec of a typed key: the package's, a ROS node's or a sensor frame's."""
    spec = PARAMETERS.get(key) or ROS_PARAMETERS.get(key)
    parts = key.split('.')
    if spec is None and len(parts) == 3 and parts[0] == 'sensor_frames':
        spec = sensor_frame_parameters(parts[1]).get(key)
    return spec


def _check_known(key: str, params: Mapping[str, Any] | None = None) -> None:
    """
    Refuse a key no part of the node reads, with the nearest known key when there is one.

    ``qos_overrides.*`` are rclpy's (the node checks those of its own topics). With
    ``params``, a sensor frame's keys are known only when ``sensor_frame_names`` lists it.
    """
    if key.startswith('qos_overrides.'):
        return
    parts = key.split('.')
    frame = parts[1] if len(parts) == 3 and parts[0] == 'sensor_frames' else None
    if frame is not None and parts[2] in _SENSOR_FRAME_KEYS:
        listed = (params or {}).get('sensor_frame_names') or ()
        if params is None or not isinstance(listed, (list, tuple)) or frame in listed:
            return  # a mistyped sensor_frame_names is refused as such
        raise ConfigError(f'parameter {key!r} is not known: {frame!r} is not in '
                          "'sensor_frame_names'")
    if _spec_of(key) is not None:
        return
    candidates = ([f'sensor_frames.{frame}.{name}' for name in _SENSOR_FRAME_KEYS]
                  if frame is not None else [*PARAMETERS, *ROS_PARAMETERS])
    close = difflib.get_close_matches(key, candidates, n=1, cutoff=0.75)
    raise ConfigError(f'parameter {key!r} is not known'
                      + (f': did you mean {close[0]!r}?' if close else ''))


def _values(params: Mapping[str, Any], table: Mapping[str, ParameterSpec]) -> dict[str, Any]:
    """Coerce the values of ``table``'s keys; any key no part of the node reads is an error."""
    values: dict[str, Any] = {}
    for key, raw in params.items():
        if key in table:
            if raw is not None:  # a ROS parameter declared without a value
                values[key] = _coerce(table[key], raw)
        elif key not in PARAMETERS and key not in ROS_PARAMETERS:
            _check_known(key, params)
    missing = [s.name for s in table.values() if s.default is None and s.name not in values]
    if missing:
        raise ConfigError(f'missing required parameter(s): {", ".join(missing)}')
    return values


def check_parameter_types(params: Mapping[str, Any], source: str) -> None:
    """
    Check one source's keys and the type of each value, before any other source overrides it.

    ``source`` (``"parameters file 'a.yaml'"``, ``'-p base_radius:=abc'``) ends the
    message. Ranges and the relations between keys are checked on the merged values.
    """
    for key, raw in params.items():
        try:
            _check_known(key)
            spec = _spec_of(key)
            if spec is not None:
                _coerce(spec, raw, key)
        except ConfigError as err:
            raise ConfigError(f'{err} ({source})') from err


def _check_fields(record: Any, table: Mapping[str, ParameterSpec]) -> None:
    """Range-check every numeric field of a configuration record against its spec."""
    for spec in table.values():
        value = getattr(record, spec.name)
        if spec.kind in ('double', 'integer'):
            _check_range(spec, value, value)
        elif spec.kind == 'double_array':
            for item in _flatten(value):
                _check_range(spec, item, value)


def share_directory() -> Path:
    """
    Return the package's installed share directory (``config/`` lives there).

    The ament index when ROS is sourced, else the Python environment's prefix, where
    a plain ``pip install`` puts the same data files.
    """
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(NODE_NAME))
    except (ImportError, LookupError, OSError, ValueError):
        return Path(sys.prefix) / 'share' / NODE_NAME


EXECUTABLES = ('force_monitor', 'rps-force-monitor')  # the node's, as setup.py installs them


def read_params_file(path: str | Path, *, node_name: str = NODE_NAME) -> dict[str, Any]:
    """
    Return the ``ros__parameters`` that apply to ``node_name`` in a ROS 2 parameters file.

    Sections apply in ROS 2's order: the ``/**`` wildcard first, then the node's own
    name (with or without a leading slash or namespace), each overriding the last.
    The file is read as rcl reads it (:func:`load_params_file`).
    """
    sections = load_params_file(path)
    where = f'parameters file {str(path)!r}'
    check_section_names(sections, where, f'/{node_name}')
    merged: dict[str, Any] = {}
    matched = False
    for section in ('/**', '**'):
        if section in sections:
            merged.update(sections[section])
            matched = True
    for section, params in sections.items():
        if section.rstrip('/').rsplit('/', 1)[-1] == node_name:
            merged.update(params)
            matched = True
    if not matched:
        raise ConfigError(f"{where} has no '/**' or {node_name!r} section with "
                          "'ros__parameters'")
    return merged


def load_params_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """
    Read a ROS 2 parameters file as rcl does: ``{section: {parameter: value}}``.

    Sections keep rcl's names, nested namespace levels joined with ``/``
    (``robot1: {rps_force_monitor: ...}`` is ``robot1/rps_force_monitor``), in file
    order; nested parameter mappings become dotted names. Scalars are typed by rcl's
    rules, not YAML 1.1's (``1e-3`` is a double, ``null`` a string), and what rcl
    refuses is refused here, naming the file: an empty value, a list that mixes types.
    """
    where = f'parameters file {str(path)!r}'
    try:
        text = Path(path).read_text(encoding='utf-8')
    except OSError as err:
        raise ConfigError(f'{where}: {err.strerror or err}') from err
    except UnicodeDecodeError as err:
        raise ConfigError(f'{where} is not UTF-8 text: {err.reason}') from err
    try:
        root = yaml.compose(text, Loader=_RclLoader)
    except yaml.YAMLError as err:
        raise ConfigError(f'{where} is not valid YAML: {_yaml_problem(err)}') from err
    if not isinstance(root, yaml.MappingNode):
        raise ConfigError(f"{where}: expected a mapping of node names to 'ros__parameters'")
    sections: dict[str, dict[str, Any]] = {}
    _read_sections(root, [], sections, where)
    return sections


def parse_parameter_value(text: str, key: str, source: str) -> Any:
    """Type the value of a ``-p KEY:=VALUE`` rule as rcl does (a YAML scalar or flow list)."""
    try:
        node = yaml.compose(text, Loader=_RclLoader)
    except yaml.YAMLError as err:
        raise ConfigError(f'{source}: not a YAML value: {_yaml_problem(err)}') from err
    if node is None:
        raise ConfigError(f'parameter {key!r} has no value ({source})')
    return _parameter_value(node, key, source)


def section_applies(section: str, fqn: str) -> bool:
    """
    Say whether rcl applies a parameters file's section to the node named ``fqn``.

    As rclpy matches them: the section's name made absolute, ``/*`` standing for one
    namespace level or name and ``/**`` for any number, must match the whole name
    (``rps_force_monitor`` applies to ``/rps_force_monitor``, not to
    ``/robot1/rps_force_monitor``).
    """
    name = section if section.startswith('/') else f'/{section}'
    try:
        return re.fullmatch(name.replace('/*', r'(/\w+)'), fqn) is not None
    except re.error:
        return False


def check_section_names(sections: Mapping[str, Any], where: str, fqn: str) -> None:
    """
    Refuse a section named after the executable, and a section name rcl cannot read.

    ``force_monitor`` and ``rps-force-monitor`` name the executable; rcl looks for the
    node's name (``fqn``'s last part) and silently passes over any other section.
    """
    namespace, _, node_name = fqn.rpartition('/')
    use = f'{node_name}:' if not namespace else f'{fqn}:'
    for section in sections:
        last = section.rstrip('/').rsplit('/', 1)[-1]
        if last in EXECUTABLES and last != node_name and not section_applies(section, fqn):
            raise ConfigError(f'{where}: section {section!r} names the executable; the node '
                              f"is {node_name!r} (use {use!r} or '/**:')")
        if not _valid_section_name(section):
            raise ConfigError(f'{where}: section {section!r} is not a node name rcl can read '
                              "(letters, digits and '_' in names and namespaces, or the "
                              "wildcards '*' and '**')")


def check_sections_apply(sections: Mapping[str, Any], where: str, fqn: str) -> None:
    """Explain a file none of whose sections applies to ``fqn`` but one names its node."""
    if any(section_applies(section, fqn) for section in sections):
        return
    node_name = fqn.rsplit('/', 1)[-1]
    for section in sections:
        if section.rstrip('/').rsplit('/', 1)[-1] == node_name:
            raise ConfigError(f'{where}: section {section!r} does not apply to the node '
                              f"{fqn!r} (use '{fqn}:' or '/**:')")


_NAME = re.compile(r'[A-Za-z_][A-Za-z0-9_]*|\*\*?')


def _valid_section_name(section: str) -> bool:
    """Say whether rcl takes a section name: namespace and name tokens, or wildcards."""
    if section in ('/**', '/*'):
        return True
    tokens = (section[1:] if section.startswith('/') else section).split('/')
    return all(_NAME.fullmatch(token) for token in tokens)


class _RclLoader(yaml.SafeLoader):  # type: ignore[misc]
    """Compose YAML with its plain scalars untyped: rcl types them (:func:`_rcl_scalar`)."""

    def resolve(self, kind: Any, value: Any, implicit: Any) -> Any:
        if kind is yaml.ScalarNode:
            return _UNTYPED
        return super().resolve(kind, value, implicit)


_UNTYPED = '!rcl'
_STRING_TAG = 'tag:yaml.org,2002:str'


def _yaml_problem(err: yaml.YAMLError) -> str:
    """Say what is wrong in a YAML text in one line, with its lines and columns."""
    parts = []
    for text, mark in ((getattr(err, 'context', None), getattr(err, 'context_mark', None)),
                       (getattr(err, 'problem', None) or str(err),
                        getattr(err, 'problem_mark', None))):
        if text:
            where = f' (line {mark.line + 1}, column {mark.column + 1})' if mark else ''
            parts.append(f'{text}{where}')
    return ' '.join(': '.join(parts).split())


def _read_sections(node: Any, names: list[str], sections: dict[str, dict[str, Any]],
                   where: str) -> None:
    """Walk the node-name levels of a parameters file down to each ``ros__parameters``."""
    for key_node, value in node.value:
        key = str(key_node.value)
        name = '/'.join(names)
        if key == 'ros__parameters':
            if not names:
                raise ConfigError(f"{where}: 'ros__parameters' must be under a node name "
                                  "('/**:' or 'rps_force_monitor:')")
            if not isinstance(value, yaml.MappingNode):
                raise ConfigError(f"{where}: section {name!r} has no 'ros__parameters' "
                                  'mapping')
            sections.setdefault(name, {}).update(_parameters(value, '', where))
        elif isinstance(value, yaml.MappingNode):
            _read_sections(value, [*names, key], sections, where)
        else:
            raise ConfigError(f'{where}: section {name or key!r} has no '
                              "'ros__parameters' mapping")


def _parameters(node: Any, prefix: str, where: str) -> dict[str, Any]:
    """Turn nested mappings into dotted names, as rcl reads a parameters file."""
    flat: dict[str, Any] = {}
    for key_node, value in node.value:
        name = f'{prefix}{key_node.value}'
        if isinstance(value, yaml.MappingNode):
            flat.update(_parameters(value, name + '.', where))
        else:
            flat[name] = _parameter_value(value, name, where)
    return flat


def _parameter_value(node: Any, key: str, where: str) -> Any:
    line = f'line {node.start_mark.line + 1}'
    if isinstance(node, yaml.ScalarNode):
        value = _rcl_scalar(node)
        if value is None:
            raise ConfigError(f'{where}: parameter {key!r} has no value ({line}; an empty '
                              "string is '')")
        return value
    if isinstance(node, yaml.SequenceNode) and all(
            isinstance(item, yaml.ScalarNode) for item in node.value):
        values = [_rcl_scalar(item) for item in node.value]
        kinds = list(dict.fromkeys(_KIND_NAMES[type(v)] for v in values))
        if None in values:
            raise ConfigError(f'{where}: parameter {key!r} has an empty list item ({line})')
        if len(kinds) > 1:
            raise ConfigError(f'{where}: parameter {key!r} = {values!r}: mixes '
                              f'{" and ".join(kinds)} values, which ROS 2 refuses in one list '
                              f'({line}; write 0.0, not 0, among decimals)')
        return values
    raise ConfigError(f'{where}: parameter {key!r}: expected a value or a list of values '
                      f'({line})')


_KIND_NAMES = {bool: 'boolean', int: 'integer', float: 'double', str: 'string',
               type(None): 'empty'}
_TRUE = ('y', 'Y', 'yes', 'Yes', 'YES', 'true', 'True', 'TRUE', 'on', 'On', 'ON')
_FALSE = ('n', 'N', 'no', 'No', 'NO', 'false', 'False', 'FALSE', 'off', 'Off', 'OFF')
_INTEGER = re.compile(r'[+-]?(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)')
_DECIMAL = re.compile(r'[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?')
_HEX_FLOAT = re.compile(r'[+-]?0[xX]([0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)'
                        r'([pP][+-]?[0-9]+)?')
_NOT_A_NUMBER = re.compile(r'[+-]?(inf(inity)?|nan(\([0-9A-Za-z_]*\))?)', re.IGNORECASE)
_YAML_SPECIALS = {f'{sign}.{word}' for sign in ('', '+', '-') for word in ('inf', 'Inf', 'INF')}
_YAML_SPECIALS |= {'.nan', '.NaN', '.NAN'}


def _rcl_scalar(node: Any) -> bool | int | float | str | None:
    """
    Type a YAML scalar as rcl's parameter parser does; None for an empty plain value.

    rcl (``get_value`` of rcl_yaml_param_parser) takes a quoted or ``!!str`` scalar
    as a string; otherwise a boolean if it is one of YAML 1.1's words, an integer if
    C's ``strtoll`` reads all of it (hexadecimal and octal too), a double if
    ``strtod`` does (``1e-3``, ``inf``, ``nan``, ``.inf``), and a string if neither.
    """
    text = str(node.value)
    if node.tag == _STRING_TAG or node.style in ("'", '"'):
        return text
    if not text:
        return None
    if text in _TRUE or text in _FALSE:
        return text in _TRUE
    match = _INTEGER.fullmatch(text)
    if match:
        digits = match.group(1)
        base = 16 if digits[:2] in ('0x', '0X') else 8 if digits.startswith('0') else 10
        value = int(digits[2:] if base == 16 else digits, base)
        value = -value if text.startswith('-') else value
        if -2 ** 63 <= value < 2 ** 63:
            return value
    if text in _YAML_SPECIALS:
        return float(text.replace('.', ''))
    if _NOT_A_NUMBER.fullmatch(text):
        return float(text.split('(')[0])
    if _DECIMAL.fullmatch(text) or _HEX_FLOAT.fullmatch(text):
        number = float.fromhex(text) if _HEX_FLOAT.fullmatch(text) else float(text)
        # strtod's ERANGE: out of the double's range, rcl keeps the text as a string.
        mantissa = re.split('[eEpP]', text.lstrip('+-'))[0]
        if math.isinf(number) or (0 < abs(number) < sys.float_info.min) or (
                number == 0 and mantissa.strip('0.xX')):
            return text
        return number
    return text


def _coerce(spec: ParameterSpec, raw: Any, key: str | None = None) -> Any:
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


def _flatten(value: Any) -> list[float]:
    if isinstance(value, (list, tuple)):
        return [x for item in value for x in _flatten(item)]
    return [value]


def _check_range(spec: ParameterSpec, item: Any, whole: Any) -> None:
    if not isinstance(item, (int, float)) or isinstance(item, bool):
        raise ConfigError(f'parameter {spec.name!r} = {whole!r}: expected a number')
    if not math.isfinite(item):
        raise ConfigError(f'parameter {spec.name!r} = {whole!r}: must be finite')
    below = item <= spec.minimum if spec.exclusive_minimum else item < spec.minimum
    if below or item > spec.maximum:
        raise ConfigError(f'parameter {spec.name!r} = {whole!r}: allowed range is '
                          f'{spec.interval()}')
