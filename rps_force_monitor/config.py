"""
The mechanism's configuration: declared once, read from a ROS 2 parameters file, validated.

Every parameter the package reads is declared in :data:`PARAMETERS` with its type,
default, range and description. The core validates a parameters file against this
table, and the ROS node declares its parameters from the same table, so the two
can never disagree about a key or a range.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import dataclasses
import difflib
import math
from pathlib import Path
import sys
from typing import Any

from rps_force_monitor.errors import ConfigError
import yaml

__all__ = [
    'PARAMETERS',
    'MechanismConfig',
    'ParameterSpec',
    'read_params_file',
    'share_directory',
]

NODE_NAME = 'rps_force_monitor'
_INF = math.inf


@dataclasses.dataclass(frozen=True)
class ParameterSpec:
    """One declared parameter: what it means and which values it admits."""

    name: str
    kind: str  # 'double', 'double_array' or 'integer'
    default: Any  # None: required
    description: str
    minimum: float = -_INF
    maximum: float = _INF
    exclusive_minimum: bool = False
    lengths: tuple[int, ...] = ()  # admitted array lengths for 'double_array'
    read_only: bool = True


PARAMETERS: dict[str, ParameterSpec] = {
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

# Parameters every ROS node has; a shared parameters file may set them.
_ROS_PARAMETERS = frozenset({'use_sim_time', 'start_type_description_service'})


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
    platform_mass: float = 0.0
    link_s_mass: tuple[float, float, float] = (0.0, 0.0, 0.0)
    link_t_mass: tuple[float, float, float] = (0.0, 0.0, 0.0)
    platform_mass_centre: tuple[float, float, float] = (0.0, 0.0, 0.0)
    link_s_mass_centre: tuple[tuple[float, float, float], ...] = ()
    link_t_mass_centre: tuple[tuple[float, float, float], ...] = ()
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    condition_number_limit: float = 1000.0
    fk_tolerance: float = 1e-12
    fk_max_iterations: int = 50

    def __post_init__(self) -> None:
        for spec in PARAMETERS.values():
            value = getattr(self, spec.name)
            if spec.kind == 'double_array':
                flat = _flatten(value)
                for item in flat:
                    _check_range(spec, item, value)
            else:
                _check_range(spec, value, value)
        self._check_limb_angles()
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

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> MechanismConfig:
        """Build from a ``ros__parameters`` mapping; unknown keys near a known one are errors."""
        values: dict[str, Any] = {}
        for key, raw in params.items():
            if key in PARAMETERS:
                values[key] = _coerce(PARAMETERS[key], raw)
            elif key not in _ROS_PARAMETERS and not key.startswith('qos_overrides'):
                close = difflib.get_close_matches(key, PARAMETERS, n=1, cutoff=0.8)
                if close:
                    raise ConfigError(
                        f'parameter {key!r} is not known: did you mean {close[0]!r}?')
        missing = [s.name for s in PARAMETERS.values()
                   if s.default is None and s.name not in values]
        if missing:
            raise ConfigError(f'missing required parameter(s): {", ".join(missing)}')
        kwargs: dict[str, Any] = {}
        for name, value in values.items():
            if name in ('link_s_mass', 'link_t_mass'):
                value = tuple(value) * 3 if len(value) == 1 else tuple(value)
            elif name in ('link_s_mass_centre', 'link_t_mass_centre'):
                rows = [tuple(value[k:k + 3]) for k in range(0, len(value), 3)]
                value = tuple(rows * 3 if len(rows) == 1 else rows)
            elif isinstance(value, list):
                value = tuple(value)
            kwargs[name] = value
        return cls(**kwargs)

    @classmethod
    def from_params_file(cls, path: str | Path, *, node_name: str = NODE_NAME) -> MechanismConfig:
        """Read a standard ROS 2 parameters file (``/**:`` -> ``ros__parameters:``)."""
        return cls.from_params(read_params_file(path, node_name=node_name))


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


def read_params_file(path: str | Path, *, node_name: str = NODE_NAME) -> dict[str, Any]:
    """
    Return the ``ros__parameters`` that apply to ``node_name`` in a ROS 2 parameters file.

    Sections apply in ROS 2's order: the ``/**`` wildcard first, then the node's own
    name (with or without a leading slash or namespace), each overriding the last.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding='utf-8')
    except OSError as err:
        raise ConfigError(f'parameters file {str(path)!r}: {err.strerror or err}') from err
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f'parameters file {str(path)!r} is not valid YAML: {err}') from err
    if not isinstance(document, dict):
        raise ConfigError(f'parameters file {str(path)!r}: expected a mapping of node names '
                          "to 'ros__parameters'")
    merged: dict[str, Any] = {}
    matched = False
    for section in ('/**', '**'):
        matched |= _merge_section(document, section, merged, path)
    for section, _ in document.items():
        name = str(section).rstrip('/').rsplit('/', 1)[-1]
        if name == node_name:
            matched |= _merge_section(document, section, merged, path)
    if not matched:
        raise ConfigError(f"parameters file {str(path)!r} has no '/**' or {node_name!r} section "
                          "with 'ros__parameters'")
    return merged


def _merge_section(document: dict[Any, Any], section: str, merged: dict[str, Any],
                   path: Path) -> bool:
    body = document.get(section)
    if body is None:
        return False
    if not isinstance(body, dict) or not isinstance(body.get('ros__parameters'), dict):
        raise ConfigError(f'parameters file {str(path)!r}: section {section!r} has no '
                          "'ros__parameters' mapping")
    merged.update(body['ros__parameters'])
    return True


def _coerce(spec: ParameterSpec, raw: Any) -> Any:
    def number(x: Any) -> float:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise ConfigError(f'parameter {spec.name!r} = {raw!r}: expected a number')
        return float(x)

    if spec.kind == 'integer':
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise ConfigError(f'parameter {spec.name!r} = {raw!r}: expected an integer')
        return raw
    if spec.kind == 'double':
        return number(raw)
    if isinstance(raw, (int, float)) and not isinstance(raw, bool):
        raw_list: Sequence[Any] = [raw]
    elif isinstance(raw, (list, tuple)):
        raw_list = raw
    else:
        raise ConfigError(f'parameter {spec.name!r} = {raw!r}: expected a list of numbers')
    values = [number(x) for x in raw_list]
    if spec.lengths and len(values) not in spec.lengths:
        allowed = ' or '.join(str(n) for n in spec.lengths)
        raise ConfigError(f'parameter {spec.name!r} = {raw!r}: expected {allowed} values, '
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
        low = '(' if spec.exclusive_minimum else '['
        high = ']' if math.isfinite(spec.maximum) else ')'
        raise ConfigError(f'parameter {spec.name!r} = {whole!r}: allowed range is '
                          f'{low}{spec.minimum:g}, {spec.maximum:g}{high}')
