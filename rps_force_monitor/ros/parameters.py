"""
The live node's parameters: declared from the tables, read back, checked where rclpy cannot.

Every parameter comes from the tables of :mod:`rps_force_monitor.params` (the offline
tools' too) and is declared with its description, its range (:func:`descriptor_range`)
and its mutability; :class:`NodeParameters` declares them on the node and reads them
back, with the overrides rclpy refused or nobody declared, for the shared validation.
A new parameter is a row of those tables, not a change of the node.
"""

from __future__ import annotations

import array
import math
import sys
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, ReliabilityPolicy
from rps_force_monitor.errors import ConfigError
from rps_force_monitor.params.tables import (
    MECHANISM_PARAMETERS, MONITOR_PARAMETERS, ParameterSpec, sensor_frame_parameters)
from rps_force_monitor.ros.arguments import QOS_POLICIES

__all__ = ['NodeParameters', 'descriptor_range', 'parameter_value']

_DOUBLE_MAX = sys.float_info.max
_INT64 = (-(1 << 63), (1 << 63) - 1)


def _range_text(spec: ParameterSpec) -> str:
    if spec.kind not in ('double', 'integer', 'double_array'):
        return ''
    if spec.minimum == -math.inf and spec.maximum == math.inf:
        return 'any finite value'
    text = f'range {spec.interval()}'
    return text + (', each value' if spec.kind == 'double_array' else '')


def descriptor_range(spec: ParameterSpec) -> dict[str, Any]:
    """
    Return the descriptor fields that give a numeric parameter's range to ROS tools.

    rcl's ranges are closed and finite, so an exclusive minimum becomes the next double
    above it, and an infinite side the largest finite double (which makes rclpy refuse
    inf and NaN, as the tables do). rclpy checks a range only for a value of the
    range's own type (a double against ``floating_point_range``), and admits a double
    within 1e-6 (relative) of a bound: the tables' check, on every value, is the exact
    one, and ``additional_constraints`` states the exact interval. For a double array
    the range is each value's (rclpy does not check arrays).
    """
    if spec.kind in ('double', 'double_array'):
        low = (-_DOUBLE_MAX if spec.minimum == -math.inf else
               math.nextafter(spec.minimum, math.inf) if spec.exclusive_minimum
               else float(spec.minimum))
        high = _DOUBLE_MAX if spec.maximum == math.inf else float(spec.maximum)
        return {'floating_point_range': [FloatingPointRange(from_value=low, to_value=high,
                                                            step=0.0)]}
    if spec.kind == 'integer':
        low = _INT64[0] if spec.minimum == -math.inf else int(spec.minimum) + int(
            spec.exclusive_minimum)
        high = _INT64[1] if spec.maximum == math.inf else int(spec.maximum)
        return {'integer_range': [IntegerRange(from_value=low, to_value=high, step=1)]}
    return {}


def parameter_value(value: Any) -> Any:
    """Return a parameter's value as the tables take it: arrays as lists."""
    return list(value) if isinstance(value, (array.array, tuple)) else value


class NodeParameters:
    """
    The parameters of one node: declared at construction, read back for each configuration.

    ``refused_overrides`` are the overrides whose declaration rclpy refused (out of the
    descriptor's range): declared with their default, and configured with the value
    given, so that the tables' check names it as the offline tools do.
    """

    def __init__(self, node: Node) -> None:
        self.node = node
        self.refused_overrides: dict[str, Any] = {}
        self.declared = self._declare()

    def _declare(self) -> list[str]:
        """Declare every parameter with its description, range and mutability; return names."""
        def declare(name: str, spec: ParameterSpec) -> None:
            default = spec.default if spec.default not in (None, []) else None
            descriptor = ParameterDescriptor(
                description=spec.description + (' Required.' if spec.default is None else ''),
                additional_constraints=_range_text(spec), read_only=spec.read_only,
                dynamic_typing=True,  # types are checked by the shared validation
                **descriptor_range(spec))
            try:
                self.node.declare_parameter(name, default, descriptor)
            except InvalidParameterValueException:  # out of the descriptor's range
                self.refused_overrides[name] = self.overrides()[name].value
                self.node.declare_parameter(name, default, descriptor, ignore_override=True)
            names.append(name)

        names: list[str] = []
        for name, spec in {**MECHANISM_PARAMETERS, **MONITOR_PARAMETERS}.items():
            declare(name, spec)
        frames = self.value('sensor_frame_names')
        if isinstance(frames, list) and all(isinstance(frame, str) for frame in frames):
            for frame in frames:
                for name, spec in sensor_frame_parameters(frame).items():
                    declare(name, spec)
        return names

    def value(self, name: str) -> Any:
        """Return a declared parameter's value as given (an override rclpy refused included)."""
        if name in self.refused_overrides:
            return self.refused_overrides[name]
        return parameter_value(self.node.get_parameter(name).value)

    def values(self) -> dict[str, Any]:
        """Return every parameter value the node was given, for the shared validation."""
        values = {name: self.value(name) for name in self.declared}
        values = {name: value for name, value in values.items() if value is not None}
        # rclpy ignores overrides nobody declares; pass their names on so that the shared
        # validation can catch a misspelt key ('platform_radiu' for 'platform_radius').
        for name, parameter in self.overrides().items():
            values.setdefault(name, parameter.value)
        return values

    def overrides(self) -> dict[str, Any]:
        """
        Return every parameter override the node was given, declared or not.

        rclpy has no public route to the overrides nobody declares (declaring every key
        from them would clash with the typed, read-only declarations), so this reads
        ``Node._parameter_overrides``, here only. It raises if rclpy renames it, rather
        than letting a misspelt key pass unseen; the parameter tests catch both.
        """
        overrides = getattr(self.node, '_parameter_overrides', None)
        if not isinstance(overrides, dict):
            raise RuntimeError('this rclpy keeps no Node._parameter_overrides: the check for '
                               'unknown parameters needs another route to the overrides')
        return overrides

    def check_qos_overrides(self, topics: list[str]) -> None:
        """
        Check the qos_overrides.* of the node's subscriptions before rclpy applies them.

        rclpy raises on a mistyped or unknown policy value, a traceback at start-up, and
        passes over a policy it does not override: each is a ConfigError naming the key.
        """
        choices = {'history': [p.name.lower() for p in HistoryPolicy if p.name != 'UNKNOWN'],
                   'reliability': [p.name.lower() for p in ReliabilityPolicy
                                   if p.name != 'UNKNOWN']}
        overrides = self.overrides()
        for topic in topics:
            prefix = f'qos_overrides.{self.node.resolve_topic_name(topic)}.subscription.'
            for name, parameter in overrides.items():
                if not name.startswith(prefix):
                    continue
                policy, value = name[len(prefix):], parameter.value
                if policy not in QOS_POLICIES:
                    raise ConfigError(f'parameter {name!r} is not known: the node takes only '
                                      f'{", ".join(QOS_POLICIES[:-1])} and {QOS_POLICIES[-1]} '
                                      f'for {topic}')
                if policy == 'depth':
                    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                        raise ConfigError(f'parameter {name!r} = {value!r}: expected an '
                                          'integer >= 0')
                elif not isinstance(value, str) or value.lower() not in choices[policy]:
                    raise ConfigError(f'parameter {name!r} = {value!r}: expected one of '
                                      f'{", ".join(choices[policy])}')

    @staticmethod
    def changes(parameters: list[Parameter]) -> dict[str, Any]:
        """Return the parameters of MONITOR_PARAMETERS among ``parameters``, as values."""
        return {p.name: parameter_value(p.value) for p in parameters
                if p.name in MONITOR_PARAMETERS}
