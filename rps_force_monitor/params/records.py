"""The validated, frozen configuration records the core and the monitoring cycle take."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
import dataclasses
import math
from pathlib import Path
from typing import Any

from rps_force_monitor.errors import ConfigError
from rps_force_monitor.params.tables import (
    MECHANISM_PARAMETERS, MONITOR_PARAMETERS, NODE_NAME, sensor_frame_parameters)
from rps_force_monitor.params.validation import (
    check_fields, check_inertia, coerce, known_values, per_limb_rows, spec_of)


# deg: the limbs must be 120 deg apart for the zero-torsion inverse kinematics to hold;
# this admits angles typed with a few decimals of rounding, nothing a design could differ by.
LIMB_ANGLE_TOLERANCE = 1e-9
# A sensor frame's rotation must be a unit quaternion: six digits of a typed quaternion
# (a value read off a CAD tool, say) are enough, a sloppier one is a mistake to report.
QUATERNION_NORM_TOLERANCE = 1e-6
# The choices of the effort-based estimate's string parameters.
WRENCH_SOURCES = ('sensor', 'efforts')
EFFORT_MODELS = ('tool_force', 'heave_tilt')


def per_actuator(values: tuple[float, ...]) -> tuple[float, float, float]:
    """Return a one-or-three-values parameter as three values, actuator by actuator."""
    return (values[0],) * 3 if len(values) == 1 else (values[0], values[1], values[2])


@dataclasses.dataclass(frozen=True)
class MechanismConfig:
    """
    The 3-RPS mechanism: geometry (docs/conventions.md), mass properties and tolerances.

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
        check_fields(self, MECHANISM_PARAMETERS)
        self._check_limb_angles()
        self._check_leg_length_range()
        # Fill the link mass-centre defaults (docs/conventions.md: mid-link).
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
        check_inertia('platform_inertia', self.platform_inertia)
        for name in ('link_s_inertia', 'link_t_inertia'):
            rows = getattr(self, name)
            if len(rows) != 3:
                raise ConfigError(f'parameter {name!r}: expected one tensor or three')
            for row in rows:
                check_inertia(name, row)

    def _check_limb_angles(self) -> None:
        angles = self.limb_angles_deg
        if len(angles) != 3:
            raise ConfigError(f"parameter 'limb_angles_deg' = {list(angles)}: expected 3 values")
        for i in range(3):
            gap = (angles[(i + 1) % 3] - angles[i]) % 360.0
            if min(abs(gap - 120.0), abs(gap - 240.0)) > LIMB_ANGLE_TOLERANCE:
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
        for name, value in known_values(params, MECHANISM_PARAMETERS).items():
            if name in ('link_s_mass', 'link_t_mass'):
                value = tuple(value) * 3 if len(value) == 1 else tuple(value)
            elif name in ('link_s_mass_centre', 'link_t_mass_centre'):
                value = per_limb_rows(value, 3)
            elif name in ('link_s_inertia', 'link_t_inertia'):
                value = per_limb_rows(value, 6)
            elif isinstance(value, list):
                value = tuple(value)
            kwargs[name] = value
        return cls(**kwargs)

    @classmethod
    def from_params_file(cls, path: str | Path, *, node_name: str = NODE_NAME) -> MechanismConfig:
        """Read a standard ROS 2 parameters file (``/**:`` -> ``ros__parameters:``)."""
        from rps_force_monitor.params.file import read_params_file  # YAML only when asked
        return cls.from_params(read_params_file(path, node_name=node_name))


@dataclasses.dataclass(frozen=True)
class SensorFrame:
    """A wrench sensor frame fixed on the platform: p_platform = translation + R p_sensor."""

    translation: tuple[float, float, float]
    rotation_xyzw: tuple[float, float, float, float]


def fixed_while_configured(names: Iterable[str]) -> list[str]:
    """Return those of ``names`` that cannot change while the node is configured."""
    return [name for name in names
            if name not in MONITOR_PARAMETERS or not MONITOR_PARAMETERS[name].live]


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
    base_frame: str = 'base'
    platform_frame: str = 'platform'
    wrench_bias: tuple[float, ...] = (0.0,) * 6
    wrench_bias_frame: str = ''
    zero_wrench_samples: int = 100
    wrench_filter_time_constant: float = 0.0
    publish_tf: bool = True
    tf_period: float = 0.0
    autostart: bool = True
    wrench_source: str = 'sensor'
    effort_model: str = 'tool_force'
    tool_point: tuple[float, float, float] = (0.0, 0.0, 0.1)
    actuator_friction_coulomb: tuple[float, float, float] = (0.0, 0.0, 0.0)
    actuator_friction_viscous: tuple[float, float, float] = (0.0, 0.0, 0.0)
    friction_velocity_deadband: float = 0.001
    actuator_effort_offsets: tuple[float, float, float] = (0.0, 0.0, 0.0)
    observer_gain: float = 50.0
    estimate_condition_limit: float = 100.0
    contact_threshold: tuple[float, ...] = (20.0,)
    contact_release: tuple[float, ...] = (10.0,)
    consistency_threshold: float = 0.0
    consistency_duration: float = 0.5
    sensor_frames: Mapping[str, SensorFrame] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        check_fields(self, MONITOR_PARAMETERS)
        if len(set(self.actuator_joints)) != 3 or not all(self.actuator_joints):
            raise ConfigError(f"parameter 'actuator_joints' = {list(self.actuator_joints)}: "
                              'expected three distinct, non-empty joint names')
        if self.load_error_fraction < self.load_warn_fraction:
            raise ConfigError(f"parameter 'load_error_fraction' = {self.load_error_fraction}: "
                              f"must not be below 'load_warn_fraction' = "
                              f'{self.load_warn_fraction}')
        if not self.base_frame or not self.platform_frame or (
                self.base_frame == self.platform_frame):
            raise ConfigError(f"parameters 'base_frame' = {self.base_frame!r} and "
                              f"'platform_frame' = {self.platform_frame!r}: expected two "
                              'distinct, non-empty frame names')
        if any(self.wrench_bias) and not self.wrench_bias_frame:
            raise ConfigError(f"parameter 'wrench_bias' = {list(self.wrench_bias)}: "
                              "'wrench_bias_frame' must name the frame of the readings it "
                              'applies to')
        for key, choices in (('wrench_source', WRENCH_SOURCES), ('effort_model', EFFORT_MODELS)):
            if getattr(self, key) not in choices:
                raise ConfigError(f'parameter {key!r} = {getattr(self, key)!r}: expected one of '
                                  f'{", ".join(choices)}')
        threshold, release = per_actuator(self.contact_threshold), per_actuator(
            self.contact_release)
        if any(r > t for r, t in zip(release, threshold)):
            raise ConfigError(f"parameter 'contact_release' = {list(self.contact_release)}: "
                              f"must not exceed 'contact_threshold' = "
                              f'{list(self.contact_threshold)}')
        for name in self.sensor_frame_names:
            if name in (self.platform_frame, self.base_frame, ''):
                raise ConfigError(f"parameter 'sensor_frame_names': {name!r} is built in and "
                                  'cannot be redefined')
            if name not in self.sensor_frames:
                raise ConfigError(f"parameter 'sensor_frames.{name}.translation' is missing "
                                  f"for the sensor frame {name!r} of 'sensor_frame_names'")
        if self.wrench_bias_frame:  # a bias no reading would ever lose is a typo
            known = [self.base_frame, self.platform_frame, *self.sensor_frame_names]
            if self.wrench_bias_frame.lstrip('/') not in {
                    n for name in known for n in (name, self.frame_prefix + name)}:
                raise ConfigError(f"parameter 'wrench_bias_frame' = "
                                  f'{self.wrench_bias_frame!r}: no such frame; expected '
                                  'base_frame, platform_frame or a sensor_frame_names entry: '
                                  f'{", ".join(map(repr, known))}')
        for name, frame in self.sensor_frames.items():
            q = frame.rotation_xyzw
            if len(frame.translation) != 3 or len(q) != 4 or not all(
                    map(math.isfinite, tuple(frame.translation) + tuple(q))):
                raise ConfigError(f'sensor frame {name!r}: translation needs 3 finite values, '
                                  'rotation_xyzw 4')
            norm = math.sqrt(sum(x * x for x in q))
            if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
                raise ConfigError(f"parameter 'sensor_frames.{name}.rotation_xyzw' = "
                                  f'{list(q)}: not a unit quaternion (norm {norm:.6g})')

    def retuned(self, changes: Mapping[str, Any]) -> MonitorConfig:
        """
        Return this configuration with ``changes`` (key -> value) applied, all or none.

        Only keys whose spec is not read-only may change; each value is coerced and
        range-checked by its table as at start-up, and the result is checked whole
        (the error fraction not below the warn fraction, say). Raises
        :class:`~rps_force_monitor.errors.ConfigError` naming the first bad key.
        """
        fixed = fixed_while_configured(changes)
        if fixed:
            what = 'is not known' if spec_of(fixed[0]) is None else 'is read-only'
            raise ConfigError(f'parameter {fixed[0]!r} {what}: only the ratings, fractions, '
                              'timeouts, filters, bias, markers and /tf settings can be '
                              'set while the node runs')
        kwargs: dict[str, Any] = {}
        for key, raw in changes.items():
            value = coerce(MONITOR_PARAMETERS[key], raw, key)
            kwargs[key] = tuple(value) if isinstance(value, list) else value
        return dataclasses.replace(self, **kwargs)

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> MonitorConfig:
        """Build from a ``ros__parameters`` mapping (flattened: ``a.b`` keys)."""
        kwargs: dict[str, Any] = {}
        for name, value in known_values(params, MONITOR_PARAMETERS).items():
            kwargs[name] = tuple(value) if isinstance(value, list) else value
        frames = {}
        for name in kwargs.get('sensor_frame_names', ()):
            specs = sensor_frame_parameters(name)
            if any(spec.default is None and key not in params for key, spec in specs.items()):
                continue  # __post_init__ names the missing key
            translation, rotation = (coerce(spec, params.get(key, spec.default), key)
                                     for key, spec in specs.items())
            frames[name] = SensorFrame(tuple(translation), tuple(rotation))  # type: ignore
        return cls(sensor_frames=frames, **kwargs)

    @classmethod
    def from_params_file(cls, path: str | Path, *, node_name: str = NODE_NAME) -> MonitorConfig:
        """Read a standard ROS 2 parameters file (``/**:`` -> ``ros__parameters:``)."""
        from rps_force_monitor.params.file import read_params_file  # YAML only when asked
        return cls.from_params(read_params_file(path, node_name=node_name))
